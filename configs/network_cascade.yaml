# Several loops from YAML (study: network): the cascade of configs/cascade.yaml written
# out as blocks joined by name, two PIs tuned jointly. `tuner run configs/network_cascade.yaml`
study: network
name: network_cascade
seed: 0
plant:
  blocks:
    - {sum: [u, d], output: v}                               # the load enters here
    - {tf: {num: [3.0], den: [1.0, 2.0]}, input: v, output: y1}
    - {tf: {num: [10.0], den: [1.0, 3.0, 3.0, 1.0]}, input: y1, output: y2}
  inputs: [u, d]
  outputs: [y1, y2]
controllers:
  - {name: outer, measures: y2, setpoint: r}
  - {name: inner, measures: y1, setpoint: outer, drives: u}
settings: {h: 0.05, horizon: 60.0}
scenarios:
  load: {signals: {r: 0.0, load: {step: {at: 5.0, size: 1.0}}}, inputs: {d: load}}
  setpoint: {signals: {r: {step: {at: 0.0, size: 1.0}}}, inputs: {d: 0.0}}
weights: {outer.iae: 1.0}
constraints:
  outer.ms: {max: 1.5}
  inner.ms: {max: 1.5}
bounds:
  outer.kp: [0.0, 1.0]
  outer.ki: [0.0, 1.0]
  inner.kp: [0.0, 10.0]
  inner.ki: [0.0, 50.0]
fixed: {outer.kd: 0.0, inner.kd: 0.0}
engine: {name: auto, samples: 512}
