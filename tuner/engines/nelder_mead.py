"""Bounded Nelder–Mead (scipy) with restarts from a seeded set of starts."""

import numpy as np
from scipy.optimize import minimize

from tuner.engines._base import Tracker, finish

__all__ = ["NelderMead"]


class NelderMead:
    """scipy's Nelder–Mead with bounds, restarted from seeded starts.

    Parameters
    ----------
    budget : int
        Maximum objective evaluations over all restarts.
    restarts : int
        Number of starts: the objective's reference gains (when given) first,
        then uniform draws inside the bounds.
    xatol, fatol : float
        scipy's convergence tolerances on the simplex.
    seed : int
        Seed of the random starts.
    start : dict, optional
        Gains to start from first (e.g. the paper's).
    """

    name = "nelder-mead"

    def __init__(self, *, budget=600, restarts=4, xatol=1e-4, fatol=1e-6, seed=0, start=None):
        if not isinstance(budget, int) or budget < 1:
            raise ValueError(f"budget: must be an integer >= 1 (got {budget!r})")
        if not isinstance(restarts, int) or restarts < 1:
            raise ValueError(f"restarts: must be an integer >= 1 (got {restarts!r})")
        self.budget, self.restarts = budget, restarts
        self.xatol, self.fatol, self.seed, self.start = xatol, fatol, seed, start

    def settings(self):
        """The engine's settings as a dict."""
        return {"budget": self.budget, "restarts": self.restarts, "xatol": self.xatol,
                "fatol": self.fatol, "start": self.start}

    def tune(self, objective, progress=None):
        """Minimise ``objective``; return a :class:`~tuner.result.TuneResult`."""
        tracker = Tracker(objective, progress)
        rng = np.random.default_rng(self.seed)
        lo, hi = objective.lower, objective.upper
        starts = []
        if self.start is not None:
            starts.append(objective.free_vector(self.start))
        while len(starts) < self.restarts:
            starts.append(rng.uniform(lo, hi))
        messages = []
        for x0 in starts:
            left = self.budget - tracker.evaluations
            if left <= 0:
                break
            res = minimize(tracker.scalar, np.clip(x0, lo, hi), method="Nelder-Mead",
                           bounds=list(zip(lo, hi)),
                           options={"maxfev": left, "xatol": self.xatol, "fatol": self.fatol})
            messages.append(res.message)
        return finish(tracker, self.name, self.settings(), self.seed,
                      message="; ".join(sorted(set(messages))))
