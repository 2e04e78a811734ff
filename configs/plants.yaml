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
# Budgets trimmed so that the whole study (11 cases x 2 structures x 5 engines) runs in
# well under 3 minutes on 2 shared cores: nelder-mead 240 evaluations from 2 starts (the
# plant's start, then a seeded draw; defaults 600 / 4), optuna 160 TPE trials (default
# 300), CasADi 1 IPOPT start of at most 60 iterations (defaults 3 / 200), cvxpy one
# design (no sweep) on 400 frequencies. cvxpy's ms 2.0 lies above every case's Ms bound,
# which caps it: it designs at each case's own bound (1.4, or pidtune's Ms).
engines:
  - {name: nelder-mead, budget: 240, restarts: 2}
  - {name: optuna, trials: 160, batch: 40}
  - {name: casadi, starts: 1, max_iter: 60}
  - {name: cvxpy, ms: 2.0, sweep: [], n_freq: 400}
  - {name: classical}
plants:
  - name: lag3
    title: 1/(s+1)^3
    plant: {tf: {num: [1.0], den: [1.0, 3.0, 3.0, 1.0]}}
    h: 0.1
    horizon: 50.0
    bounds: {kp: [0.0, 8.0], ki: [0.0, 10.0], kd: [0.0, 10.0]}
    start: {kp: 0.2, ki: 0.05, kd: 0.1}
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
    bounds: {kp: [0.0, 3.0], ki: [0.0, 1.5], kd: [0.0, 4.0]}
    start: {kp: 0.2, ki: 0.05, kd: 0.1}
  - name: dead-T0.1
    title: e^(-s)/(1+0.1s)
    plant: {tf: {num: [1.0], den: [0.1, 1.0]}, delay: 1.0}
    h: 0.1
    horizon: 30.0
    bounds: {kp: [0.0, 1.0], ki: [0.0, 1.2], kd: [0.0, 0.5]}
    start: {kp: 0.1, ki: 0.1, kd: 0.02}
  - name: dead-T1
    title: e^(-s)/(1+s)
    plant: {tf: {num: [1.0], den: [1.0, 1.0]}, delay: 1.0}
    h: 0.1
    horizon: 40.0
    bounds: {kp: [0.0, 2.0], ki: [0.0, 2.0], kd: [0.0, 1.0]}
    start: {kp: 0.1, ki: 0.1, kd: 0.02}
  - name: dead-T10
    title: e^(-s)/(1+10s)
    plant: {tf: {num: [1.0], den: [10.0, 1.0]}, delay: 1.0}
    h: 0.1
    horizon: 60.0
    bounds: {kp: [0.0, 12.0], ki: [0.0, 4.0], kd: [0.0, 10.0]}
    start: {kp: 1.0, ki: 0.1, kd: 0.2}
  - name: int-lag3
    title: 1/(s(s+1)^3)
    plant: {tf: {num: [1.0], den: [1.0, 3.0, 3.0, 1.0, 0.0]}}
    h: 0.1
    horizon: 120.0
    bounds: {kp: [0.0, 1.2], ki: [0.0, 0.2], kd: [0.0, 2.5]}
    start: {kp: 0.1, ki: 0.002, kd: 0.1}
  - name: rhp-zero
    title: (1-0.5s)/(s+1)^3
    plant: {tf: {num: [-0.5, 1.0], den: [1.0, 3.0, 3.0, 1.0]}}
    h: 0.1
    horizon: 50.0
    bounds: {kp: [0.0, 2.5], ki: [0.0, 1.2], kd: [0.0, 2.5]}
    start: {kp: 0.1, ki: 0.05, kd: 0.05}
  - name: damped
    title: 9/((s+1)(s^2+0.6s+9))
    plant: {tf: {num: [9.0], den: [1.0, 1.6, 9.6, 9.0]}}
    h: 0.05
    horizon: 40.0
    bounds: {kp: [0.0, 0.5], ki: [0.0, 2.0], kd: [0.0, 0.4]}
    start: {kp: 0.05, ki: 0.1, kd: 0.01}
  - name: unstable
    title: e^(-0.2s)/(s-1)
    plant: {tf: {num: [1.0], den: [1.0, -1.0]}, delay: 0.2}
    h: 0.02
    horizon: 30.0
    bounds: {kp: [0.0, 6.0], ki: [0.0, 1.5], kd: [0.0, 0.6]}
    start: {kp: 1.5, ki: 0.05, kd: 0.05}
