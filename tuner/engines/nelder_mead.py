"""Bounded Nelder–Mead (scipy) with restarts from a seeded set of starts."""

import numpy as np

from pydantic import Field

from tuner._schema import Positive, PositiveInt
from tuner.engines._base import Engine, EngineSettings, Tracker, finish

__all__ = ["NelderMead", "NelderMeadSettings"]


class NelderMeadSettings(EngineSettings):
    """scipy Nelder–Mead with bounds and seeded restarts."""

    budget: PositiveInt = Field(600, description="Maximum evaluations over all restarts.")
    restarts: PositiveInt = Field(4, description="Starts: the start (reference) gains when "
                                                 "given, then seeded uniform draws in the bounds.")
    xatol: Positive = Field(1e-4, description="scipy's simplex size tolerance.")
    fatol: Positive = Field(1e-6, description="scipy's cost tolerance.")


class NelderMead(Engine):
    """scipy's Nelder–Mead with bounds, restarted from seeded starts.

    Settings: :class:`NelderMeadSettings` (``budget``, ``restarts``, ``xatol``,
    ``fatol``, ``seed``, ``start``).
    """

    tunes_networks = True
    name = "nelder-mead"
    Settings = NelderMeadSettings

    def tune(self, objective, progress=None):
        """Minimise ``objective``; return a :class:`~tuner.result.TuneResult`."""
        from scipy.optimize import minimize  # imported here: not at every command's start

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
