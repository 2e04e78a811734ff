# Numerics: integral rule x derivative rule x controller step h at the paper's gains,
# exact Kd boundaries, derivative noise gain, cost per simulation, and the same PID
# as a python-control transfer function. `tuner run configs/numerics.yaml`
study: numerics
name: numerics
simulation: {}                       # paper mode otherwise (horizon 30 s, r 0.05)
gains: {kp: 10.8, ki: 17.7, kd: 3.2}
integral: [simpson-paper, simpson, trapezoid, rectangle]
derivative: [backward3, backward2]
h: [0.005, 0.01, 0.02]
kinematics: paper                    # dt_kin = 2h as in the paper's code ('consistent': dt_kin = h)
kd_range: [0.0, 20.0]
noise: {samples: 100000, seed: 0}
timing: {repeats: 5, batch: 256}
control: {h: 0.01, tol: 1.0e-9}
