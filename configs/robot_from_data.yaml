# From a logged step of the robot to gains, two ways: identify a model and tune on it, or
# VRFT from the same log; both checked on the true loop against its optimum.
# `tuner run configs/robot_from_data.yaml` (or `python -m tuner.studies.robot_from_data ...`),
# from the repository's folder.
study: robot_from_data
name: robot_from_data
data:                      # how configs/data/robot_step.csv was made (configs/data/make_robot_step.py)
  log: configs/data/robot_step.csv
  r: 0.052                 # m, the robot's true wheel radius (the designer believes nominal_r)
  step: 2.0                # rad/s, open-loop wheel-speed step
  step_time: 1.0           # s
  duration: 10.0           # s
  noise_std: 0.005         # m, distance sensor
  seed: 7
nominal_r: 0.05
simulation: {}             # the robot's loop: paper mode (h 0.01, dt_kin 0.02, simpson-paper, backward3)
objective:
  weights: {tracking: 1.0}
  # second order, damping 0.8, natural frequency 1.25 rad/s (2 % settling about 4 s)
  target: {model: {tf: {num: [1.5625], den: [1.0, 2.0, 1.5625]}}}
bounds: {kp: [0.0, 30.0], ki: [0.0, 40.0], kd: [0.0, 6.0]}
identify: {model: auto}
engine: {name: nelder-mead, budget: 4000, restarts: 4, xatol: 1.0e-7, fatol: 1.0e-14, seed: 0}
vrft: {prefilter: model}
