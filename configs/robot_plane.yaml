# The paper's robot following a hand in the plane: a distance loop and a heading loop,
# tuned jointly as P, PI and PID. `tuner run configs/robot_plane.yaml`
#
# The full differential drive (wheel radius 0.05 m as in the paper; the paper gives no
# track width, b = 0.1 m), each wheel within 20 rad/s (1 m/s). The hand starts 1 m ahead;
# the robot keeps 0.3 m from it. Distance error in m, bearing in rad.
study: robot_plane
name: robot_plane
seed: 0
robot: {r: 0.05, b: 0.1, w_max: 20.0}
follow: 0.3              # m
start: 1.0               # m ahead, where every path starts
h: 0.02                  # s, both loops
horizon: 15.0            # s per path
substeps: 4              # RK4 substeps of the kinematics per sample
paths:
  sidestep: {kind: sidestep, speed: 0.2, offset: 0.3, at: 3.0}
  circle: {kind: circle, radius: 0.8, period: 12.0}
  figure_eight: {kind: figure_eight, radius: 0.8, period: 15.0}
  recorded: {kind: csv, file: configs/data/hand_path.csv}
structures: [P, PI, PID]
weights: {distance: 1.0, heading: 0.2}   # of each loop's IAE
bounds:
  distance: {kp: [0.0, 100.0], ki: [0.0, 100.0], kd: [0.0, 10.0]}
  heading: {kp: [0.0, 100.0], ki: [0.0, 100.0], kd: [0.0, 10.0]}
constraints:
  distance.ms: {max: 1.6}      # each loop opened at its controller, the other closed (local)
  heading.ms: {max: 1.6}
  distance.peak_w: {max: 20.0} # rad/s: the commands stay within the wheels' range
  heading.peak_w: {max: 10.0}
operating_speed: 0.2     # m/s, the steady following of the local stability
engine: {name: auto, samples: 512}
