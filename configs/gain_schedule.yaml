# Steering gains scheduled on speed against fixed gains: python-control's gain-scheduled
# vehicle steering example (steering-gainsched.py; Astrom & Murray, Feedback Systems,
# example 8.10) in tuner's sampled loop. `tuner run configs/gain_schedule.yaml`
#
# About the straight path at speed v the lateral position follows the steering angle as
# y'' = (v^2/l) phi. A PD on the measured position steers a 1 m lane change, the steering
# limited to 0.5 rad. Three designs: one (kp, kd) for every speed, kp and kd at the
# breakpoints (interpolated in speed), and python-control's formula (poles at omega 2,
# zeta 0.5 at every speed). The held-out speeds lie between the breakpoints; no design
# was tuned there.
study: gain_schedule
name: gain_schedule
seed: 0
wheelbase: 3.0                  # m, the example's
max_steer: 0.5                  # rad, the example's maxsteer
lane: 1.0                       # m, the example's yref
simulation: {h: 0.02, horizon: 8.0}
speeds: [4, 8, 12, 16]          # m/s: one scenario each, tuned jointly
held_out: [6, 10, 14]           # m/s: evaluated only
breakpoints: [4, 8, 12, 16]
smoothness: 0.0
bounds: {kp: [0.0, 3.0], kd: [0.0, 3.0]}
objective:
  weights: {iae: 1.0}           # lateral IAE, m*s
  constraints: {overshoot: {max: 5.0}}   # %, at every tuning speed
engine: {name: auto}
python_control: {omega: 2.0, zeta: 0.5}
