"""Independent, deliberately slow transcription of SPEC section 1 (the paper's loop).

This is the test oracle: it recomputes the whole Simpson sum over the error
history at every step (O(n^2) per run), exactly as the SPEC words it, sharing no
code with ``tuner``.
"""

import numpy as np


def simpson_paper_integral(e, h, quirk=True):
    """The paper's integral of the error history ``e = [e_1 .. e_m]``."""
    m = len(e)
    if m == 1:
        return 0.0
    if m == 2:
        head = 2.0 * h / 3.0 * e[0] if quirk else 0.0
        return head + h / 2.0 * (e[0] + e[1])
    if m % 2 == 1:
        weights = np.full(m, 2.0)
        weights[1::2] = 4.0
        weights[0] = weights[-1] = 1.0
        return h / 3.0 * float(np.dot(weights, e))
    return simpson_paper_integral(e[:-1], h, quirk) + h / 2.0 * (e[-2] + e[-1])


def backward3(e, h):
    m = len(e)
    if m == 1:
        return 0.0
    if m == 2:
        return (e[1] - e[0]) / h
    return (e[-3] - 4.0 * e[-2] + 3.0 * e[-1]) / (2.0 * h)


def paper_loop(kp, ki, kd, h=0.01, steps=3000, dt_kin=0.02, r=0.05, ref=1.0, quirk=True):
    """Positions ``x_0 .. x_steps`` of the paper's loop."""
    x = [0.0]
    e = []
    for _ in range(steps):
        e.append(ref - x[-1])
        arr = np.asarray(e)
        w = kp * arr[-1] + ki * simpson_paper_integral(arr, h, quirk) + kd * backward3(arr, h)
        x.append(x[-1] + w * r * dt_kin)
    return np.asarray(x)
