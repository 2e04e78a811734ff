# The paper's setting: paper-mode loop, one step scenario, the paper's three
# criteria, wide bounds, and every engine. `tuner run configs/baseline.yaml`
name: baseline
seed: 0
simulation: {}            # paper mode: h 0.01, horizon 30, dt_kin 0.02, r 0.05, simpson-paper, backward3
scenarios:
  - name: step
objective:
  weights:
    overshoot: 1.0             # per %
    settling_time: 1.0         # per s
    steady_state_error: 100.0  # per m
  aggregate: sum
bounds:
  kp: [0.0, 30.0]
  ki: [0.0, 40.0]
  kd: [0.0, 6.0]
reference: {kp: 10.8, ki: 17.7, kd: 3.2}
engines:
  - name: nelder-mead
    budget: 600
    restarts: 4
  - name: optuna
    sampler: tpe
    trials: 300
    batch: 16
    storage: journal           # optuna.journal in the run folder (also: sqlite, memory, a URL)
  - name: casadi
    starts: 3
    max_iter: 200
  - name: cvxpy
    ms: 1.4
  - name: classical
    rule: best
