# One PI against a cascade of two PIs, tuned jointly: MATLAB's cascade example
# ("Design Cascade Control System") in tuner's sampled loop. `tuner run configs/cascade.yaml`
#
# The inner plant 3/(s+2) feeds the outer plant 10/(s+1)^3; a load step enters at the
# inner plant's input. MATLAB's single PI (Kp 0.0119, Ti 0.849, crossover 0.2 rad/s)
# against a single PI and a cascade tuned by tuner, both at an outer-loop Ms no higher
# than the MATLAB design's (ms_max: null computes it).
study: cascade
name: cascade
seed: 0
inner_plant: {tf: {num: [3.0], den: [1.0, 2.0]}}
outer_plant: {tf: {num: [10.0], den: [1.0, 3.0, 3.0, 1.0]}}
h: 0.05                  # s, both loops
horizon: 100.0           # s, each scenario
load: 1.0                # step at the inner plant's input
matlab: {kp: 0.0119, ti: 0.849}
weights: {load: 1.0, setpoint: 1.0}   # of the outer output's IAE
ms_max: null             # the MATLAB design's outer-loop Ms
inner_ms_max: 1.5
bounds:
  outer_kp: [0.0, 1.0]
  outer_ki: [0.0, 1.0]
  inner_kp: [0.0, 10.0]
  inner_ki: [0.0, 50.0]
engine: {name: auto, samples: 2048}
