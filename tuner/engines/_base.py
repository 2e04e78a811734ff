"""What every engine shares: evaluation bookkeeping and the final, verified result."""

import time

import numpy as np

from tuner.result import TuneResult

__all__ = ["Tracker", "check_number", "finish"]


class Tracker:
    """Counts evaluations and keeps the best point and the cost trace of one run.

    Engines evaluate through :meth:`evaluate` (batches) so that the count, the
    best-so-far and the trace are the same bookkeeping for every engine.
    """

    def __init__(self, objective, progress=None):
        self.objective = objective
        self.evaluations = 0
        self.best_cost = np.inf
        self.best_z = None
        self.trace = []
        self.path = []
        self.started = time.perf_counter()
        self._progress = progress

    def run(self, z):
        """Evaluate free-gain vectors ``z`` (shape ``(n, d)``), clipped to the bounds.

        Returns the objective's :class:`~tuner.objective.Evaluation` and records
        the evaluations, the best point and the trace.
        """
        z = self.objective.clip(np.atleast_2d(np.asarray(z, dtype=float)))
        ev = self.objective.evaluate(z)
        self.evaluations += z.shape[0]
        i = int(np.argmin(ev.cost))
        if ev.cost[i] < self.best_cost:
            self.best_cost = float(ev.cost[i])
            self.best_z = z[i].copy()
            kp, ki, kd = self.objective.full(self.best_z)
            self.path.append((self.evaluations, float(kp[0]), float(ki[0]), float(kd[0])))
        self.trace.append((self.evaluations, self.best_cost))
        if self._progress is not None:
            self._progress(self.evaluations, self.best_cost)
        return ev

    def evaluate(self, z):
        """Costs of the free-gain vectors ``z``; see :meth:`run`."""
        return self.run(z).cost

    def scalar(self, z):
        """Cost of one vector, for scalar optimisers."""
        return float(self.evaluate(z)[0])


def finish(tracker, engine, settings, seed, z=None, status="ok", message="", extra=None):
    """Build the engine's :class:`TuneResult`, re-simulating the chosen gains.

    Parameters
    ----------
    tracker : Tracker
    engine : str
    settings : dict
        The engine's settings.
    seed : int or None
    z : array_like, optional
        Point to report; default the tracker's best.
    """
    objective = tracker.objective
    z = tracker.best_z if z is None else objective.clip(np.asarray(z, dtype=float))
    wall = time.perf_counter() - tracker.started
    if z is None:
        return TuneResult(engine=engine, gains={}, cost=float("nan"), metrics={}, stable=False,
                          evaluations=tracker.evaluations, wall_time_s=wall, settings=settings,
                          seed=seed, trace=tuple(tracker.trace), path=tuple(tracker.path),
                          status="failed",
                          message=message or "no point evaluated", extra=extra or {})
    ev = objective.evaluate(np.atleast_2d(z))
    gains = objective.gains_dict(z)
    metrics = {name: m.to_dict() for name, m in objective.metrics_of(gains).items()}
    return TuneResult(engine=engine, gains=gains, cost=float(ev.cost[0]), metrics=metrics,
                      stable=bool(ev.stable[0]), feasible=bool(ev.feasible[0]),
                      evaluations=tracker.evaluations,
                      wall_time_s=wall, settings=settings, seed=seed, trace=tuple(tracker.trace),
                      path=tuple(tracker.path), status=status, message=message, extra=extra or {})


def check_number(name, value, low, *, strict):
    """``float(value)`` for a finite real number above ``low`` (or equal to it,
    unless ``strict``).

    Raises
    ------
    TypeError
        ``value`` is not an int or float (bools included).
    ValueError
        ``value`` is not finite or lies below the bound; the message names ``name``.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{name}: must be a number (got {type(value).__name__} {value!r})")
    if not (np.isfinite(value) and (value > low if strict else value >= low)):
        raise ValueError(f"{name}: must be a finite number {'>' if strict else '>='} {low} "
                         f"(got {value!r})")
    return float(value)
