# Benchmark plants of the PID literature, PI and PID for a unit step load disturbance.
# `tuner run configs/plants.yaml` (or `python -m tuner.studies.plants configs/plants.yaml`)
#
# The Åström–Hägglund test batch (K. J. Åström, T. Hägglund, "Benchmark systems for PID
# control", IFAC PID'00, and "Advanced PID Control", ISA 2006): every plant in consistent
# mode (dt_kin = h, its own h: about a tenth of the dominant time constant or delay, the
# delay a whole number of steps), tuned for the load-disturbance IAE under Ms <= 1.4 by
# every engine, beside SIMC, Ziegler-Nichols and (1/(s+1)^3) MATLAB pidtune's PI.
study: plants
name: plants
seed: 0
simulation:
  integral: trapezoid          # time-invariant: margins, Ms and PM are defined
  derivative: backward2        # (e_m - e_{m-1})/h, no filter
  ref: 0.0                     # the plant at rest ...
  disturbance: 1.0             # ... and a unit step load at the plant input from t = 0
objective:
  weights: {iae: 1.0}
  constraints: {ms: {max: 1.4}}
structures: [PI, PID]
# Every engine with its default settings; bounds and starts are derived from each plant
# as `tuner tune` derives them (the exact ultimate gain and period of the sampled P loop,
# the AMIGO and SIMC designs), so no case picks them by hand.
engines:
  - {name: auto}
  - {name: nelder-mead}
  - {name: optuna}
  - {name: casadi}
  - {name: cvxpy}
  - {name: classical}
plants:
  - name: lag3
    title: 1/(s+1)^3
    plant: {tf: {num: [1.0], den: [1.0, 3.0, 3.0, 1.0]}}
    h: 0.1
    horizon: 50.0
    reference:
      label: MATLAB pidtune
      structure: PI
      kp: 1.14
      ki: 0.454
      phase_margin: 60.0
      source: "MATLAB pidtune documentation example: pidtune(tf(1,[1 3 3 1]),'PI')"
      match: [[ms], [ms, phase_margin]]   # its own Ms; its own Ms and phase margin
  - name: lag4
    title: 1/(s+1)^4
    plant: {tf: {num: [1.0], den: [1.0, 4.0, 6.0, 4.0, 1.0]}}
    h: 0.1
    horizon: 60.0
  - name: dead-T0.1
    title: e^(-s)/(1+0.1s)
    plant: {tf: {num: [1.0], den: [0.1, 1.0]}, delay: 1.0}
    h: 0.1
    horizon: 30.0
  - name: dead-T1
    title: e^(-s)/(1+s)
    plant: {tf: {num: [1.0], den: [1.0, 1.0]}, delay: 1.0}
    h: 0.1
    horizon: 40.0
  - name: dead-T10
    title: e^(-s)/(1+10s)
    plant: {tf: {num: [1.0], den: [10.0, 1.0]}, delay: 1.0}
    h: 0.1
    horizon: 60.0
  - name: int-lag3
    title: 1/(s(s+1)^3)
    plant: {tf: {num: [1.0], den: [1.0, 3.0, 3.0, 1.0, 0.0]}}
    h: 0.1
    horizon: 120.0
  - name: rhp-zero
    title: (1-0.5s)/(s+1)^3
    plant: {tf: {num: [-0.5, 1.0], den: [1.0, 3.0, 3.0, 1.0]}}
    h: 0.1
    horizon: 50.0
  - name: damped
    title: 9/((s+1)(s^2+0.6s+9))
    plant: {tf: {num: [9.0], den: [1.0, 1.6, 9.6, 9.0]}}
    h: 0.05
    horizon: 40.0
  - name: unstable
    title: e^(-0.2s)/(s-1)
    plant: {tf: {num: [1.0], den: [1.0, -1.0]}, delay: 0.2}
    h: 0.02
    horizon: 30.0
