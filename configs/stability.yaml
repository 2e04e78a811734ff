# Stability maps of the paper's loop: `tuner map configs/stability.yaml`
name: stability
simulation: {}              # paper mode
reference: {kp: 10.8, ki: 17.7, kd: 3.2}
unstable: {kp: 10.8, ki: 17.7, kd: 5.1}
maps:
  - name: kp-kd             # the paper's view: Kp and Kd at its Ki
    x: {axis: kp, range: [0.0, 30.0], points: 400}
    y: {axis: kd, range: [0.0, 6.0], points: 400}
    fixed: {ki: 17.7}
  - name: ki-kd             # Ki and Kd at the paper's Kp
    x: {axis: ki, range: [0.0, 40.0], points: 400}
    y: {axis: kd, range: [0.0, 6.0], points: 400}
    fixed: {kp: 10.8}
