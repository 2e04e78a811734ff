# Tuning on the robot itself: `tuner ask configs/hardware.yaml --study runs/robot` prints the
# next gains to try; run them, log t,u,y,r at h, then
# `tuner tell --study runs/robot --trial N run.csv`. `tuner ask --study runs/robot --status`.
study: hardware
name: robot
seed: 0
simulation: {horizon: 15.0}      # each trial: a 1 m step for 15 s in the paper's loop
objective:
  weights: {iae: 1.0, overshoot: 0.01}
bounds: {kp: [0.0, 30.0], ki: [0.0, 40.0], kd: [0.0, 6.0]}
start: {kp: 6.0, ki: 4.0, kd: 0.5}   # the gains the robot runs now
safety:
  gain_margin_min: 2.0           # exact lifted gain margin on the known model (the robot, r 0.05)
  # model: runs/id/model.yaml    # or a plant identified by `tuner identify --out runs/id`
storage: sqlite
