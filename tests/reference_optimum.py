"""An independent reference for the constrained optimum of an objective: a dense grid over
a box, then a zooming grid around its best feasible point (no engine, no solver).

Every point is evaluated by the objective itself (the problem's one definition: the batch
simulator and the exact frequency metrics, both checked elsewhere against slow forms and
python-control). The dense grid may screen the peaks from the frequency grid (good to
~1e-7); every zoom level is exact. A zoom level is a grid of ``zoom`` points per gain over
two cells of the previous level on each side of its best feasible point; while that
point lands on the edge of the zoomed box the box moves with it at the same cell size,
so the search walks along an active constraint before the cells shrink.
"""

import numpy as np


def grid_points(lo, hi, per_gain):
    axes = [np.linspace(a, b, per_gain) for a, b in zip(lo, hi)]
    return np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")], axis=1)


def best_feasible(objective, z, screen=False):
    """The feasible point of lowest cost among the rows of ``z`` (``None`` if none), and
    its cost."""
    ev = objective.evaluate(z, screen=screen)
    ok = ev.stable & ev.feasible
    if ev.slack is not None and ev.slack.size:
        ok &= np.all(ev.slack >= 0.0, axis=1)  # every bound met exactly
    if not ok.any():
        return None, np.inf
    i = int(np.argmin(np.where(ok, ev.base_cost, np.inf)))
    return z[i], float(ev.base_cost[i])


def reference_optimum(objective, lo, hi, per_gain, zoom=11, levels=8):
    """``(cost, z)`` of the best feasible point found in the box ``[lo, hi]``."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    z, _ = best_feasible(objective, grid_points(lo, hi, per_gain), screen=True)
    if z is None:
        return np.inf, None
    _, cost = best_feasible(objective, z[None, :])
    cell = (hi - lo) / (per_gain - 1)
    for _ in range(levels):
        for _ in range(_MOVES):
            # the same cells again, re-centred, while the best point walks off the box edge
            a, b = np.maximum(z - 2 * cell, lo), np.minimum(z + 2 * cell, hi)
            cand, c = best_feasible(objective, np.vstack([z[None, :], grid_points(a, b, zoom)]))
            if cand is None or c >= cost:
                break
            z, cost = cand, c
            edge = (np.isclose(z, a, rtol=0, atol=1e-12 * cell.max())
                    & (a > lo)) | (np.isclose(z, b, rtol=0, atol=1e-12 * cell.max()) & (b < hi))
            if not edge.any():
                break
        cell = 4 * cell / (zoom - 1)
    return cost, z


#: Re-centred grids of one cell size at most (a walk along an active constraint).
_MOVES = 30
