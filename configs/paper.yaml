# The paper reproduced: its four response figures, its sin(t) check, every
# quantitative claim beside tuner's number, and the corrected modes.
# `tuner run configs/paper.yaml` (or `python -m tuner.studies.paper_figures configs/paper.yaml`)
study: paper_figures
name: paper
simulation: {}             # paper mode: h 0.01, dt_kin 0.02, horizon 30, simpson-paper, backward3
figures:
  - {name: kp5, kp: 5.0, ki: 17.7, kd: 3.2, caption: "Controller output signal at KP = 5, KI = 17.7 and KD = 3.2"}
  - {name: ki30, kp: 10.8, ki: 30.0, kd: 3.2, caption: "Controller output signal at KP = 10.8, KI = 30 and KD = 3.2"}
  - {name: kd51, kp: 10.8, ki: 17.7, kd: 5.1, caption: "Unstable output signal at KP = 10.8, KI = 17.7 and KD = 5.1"}
  - {name: final, kp: 10.8, ki: 17.7, kd: 3.2, caption: "Controller output signal at KP = 10.8, KI = 17.7 and KD = 3.2"}
claims:
  overshoot: 40.0          # % ("about 40 %", SPEC section 1)
  settling_time: 9.0       # s, 2 % band
  kd_unstable_above: 4.9
  rel_tol: 0.1             # "about": within 10 %
  boundary_rel_tol: 0.02   # "above 4.9": approximately if the exact boundary is within 2 % above
  kd_scan: [4.5, 5.2]      # 30 s simulations, the paper's way of seeing the boundary
  kd_scan_points: 141
modes:
  - name: simpson          # Simpson without the m = 2 quirk
    settings: {integral: simpson}
  - name: consistent-dt    # kinematic step equal to the controller step
    settings: {dt_kin: 0.01}
  - name: both
    settings: {integral: simpson, dt_kin: 0.01}
kd_range: [0.0, 20.0]      # searched for the exact Kd boundary (consistent dt halves the loop gain)
sin_check: {h: 0.01, end: 6.283185307179586, integral: simpson-paper, derivative: backward3, tol: 1.0e-3}
# The gains from the behaviour they produce: fit the loop's own response for the final gains
model_reference:
  tol: 1.0e-4
  engines:
    - {name: nelder-mead, budget: 3000, restarts: 2, xatol: 1.0e-8, fatol: 1.0e-16, seed: 0}
    - {name: casadi, starts: 1, max_iter: 300, tol: 1.0e-12, seed: 0}
# ... and the harder question: for which weights of the smooth metrics are they optimal?
inverse:
  noise_std: 0.01          # m, sensor noise of the w_std scenario
  seed: 0
  rel_step: 1.0e-4         # central differences
  check_step: 1.0e-3
  probe: 0.01              # the descent check moves the gains by 1 %
  residual_tol: 1.0e-3
