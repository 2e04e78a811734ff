# P-only versus PID: every structure tuned by the same engine and budget, per scenario.
# `tuner run configs/p_vs_pid.yaml` (or `python -m tuner.studies.p_vs_pid configs/p_vs_pid.yaml`)
#
# Weights, per unit: overshoot per %, settling_time per s, steady_state_error per m,
# iae per m*s, w_std per rad/s. Tracking scenarios (ramp, sine) are judged by IAE
# (and the final error): overshoot against a moving reference means nothing.
study: p_vs_pid
name: p_vs_pid
seed: 0
simulation: {}                 # paper mode: h 0.01, dt_kin 0.02, horizon 30
structures: [P, PI, PD, PID]
bounds: {kp: [0.0, 30.0], ki: [0.0, 40.0], kd: [0.0, 6.0]}   # the baseline study's bounds
reference: {kp: 10.8, ki: 17.7, kd: 3.2}
engine: {name: nelder-mead, budget: 200, restarts: 3}
warm_start: true
tolerance: 0.02                # "a simpler controller suffices" within 2 % of PID's cost
scenarios:
  - name: step                 # the paper's: hand held still 1 m away
    objective: {weights: {overshoot: 1.0, settling_time: 1.0, steady_state_error: 100.0}}
    key_metric: settling_time
  - name: ramp                 # hand walking away at 0.2 m/s
    settings: {reference_shape: ramp, ramp_speed: 0.2}
    objective: {weights: {iae: 10.0, steady_state_error: 100.0}}
    key_metric: steady_state_error
  - name: sine                 # hand moving back and forth, 0.2 m at 0.1 Hz
    settings: {reference_shape: sine, sine_amplitude: 0.2, sine_frequency: 0.1}
    objective: {weights: {iae: 10.0}}
    key_metric: iae
  - name: disturbance          # wheel slip: -1 rad/s bias on the wheel speed from t = 15 s
    settings: {disturbance: -1.0, disturbance_start: 15.0}
    objective: {weights: {settling_time: 1.0, steady_state_error: 100.0, iae: 10.0}}
    key_metric: steady_state_error
  - name: noise                # seeded distance-sensor noise, sigma = 5 mm
    settings: {noise_std: 0.005, seed: 1}
    objective: {weights: {overshoot: 1.0, settling_time: 1.0, steady_state_error: 100.0, w_std: 1.0}}
    key_metric: w_std
  - name: saturation           # wheel speed limited to 10 rad/s, clamping anti-windup
    settings: {w_max: 10.0, anti_windup: clamping}
    objective: {weights: {overshoot: 1.0, settling_time: 1.0, steady_state_error: 100.0}}
    key_metric: settling_time
  - name: lag                  # a slow motor (first-order lag 0.3 s): the plant gains a second pole
    settings: {motor_tau: 0.3}
    objective: {weights: {overshoot: 1.0, settling_time: 1.0, steady_state_error: 100.0}}
    key_metric: overshoot
  - name: robust               # the step over uncertain wheel radius and kinematic step, worst case
    objective:
      weights: {overshoot: 1.0, settling_time: 1.0, steady_state_error: 100.0}
      uncertainty: {samples: 8, seed: 0, robust: worst, r: [0.04, 0.06], dt_kin: [0.015, 0.025]}
    key_metric: settling_time
combined: {}                   # all scenarios, weight 1 each, each normalised by its best cost
