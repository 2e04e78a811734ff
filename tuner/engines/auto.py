"""The ``auto`` engine: a seeded space-filling batch, a zoom, then local polishing.

Global then local, for objectives of a few gains:

1. **Global.** A scrambled Sobol sequence of ``samples`` points over the bounds (the
   start gains, when given, first) is evaluated in one batch: the batch simulator and
   the exact stability test price every point, the constraints are computed for all.
   The first half of the points fills the box uniformly; the second half is
   log-uniform over the ``decades`` below the upper bound of every parameter whose
   range starts at or near 0 (:func:`_spread`). Derived bounds span decades (a loop's
   ultimate gain, times a factor), and good gains of a loop inside another, or of a
   lightly damped plant, are often a small fraction of them: a uniform batch leaves
   that corner almost empty.
2. **Zoom.** The best points (feasible ones by cost, then the least infeasible) span
   a smaller box, enlarged by a quarter of its size; half as many Sobol points fill it.
3. **Polish.** From the best distinct points of both batches (``polish`` of them, each
   at least ``spacing`` apart in the scaled box) a local constrained search
   (:func:`tuner.engines._polish.polish`: the cost before the constraint
   price, every constraint's slack ``>= 0``; SLSQP, then COBYQA where SLSQP stalls) runs
   at most ``polish_budget`` evaluations; from the best point they reach, one more runs
   ``final_budget``, and again from its answer (up to ``restarts`` times) while a run
   improves the best cost by more than the check's tolerance: SLSQP's quasi-Newton
   model, built along a curved constraint, can stop it short, and a fresh start walks on.

The answer is the feasible point of lowest cost among everything evaluated (the
infeasible point of lowest priced cost when none is feasible); like every engine's
it is then re-simulated and checked (:func:`~tuner.engines._base.finish`).
"""

import numpy as np
from pydantic import Field

from tuner._schema import PositiveInt
from tuner.engines._base import CHECK_TOL, Engine, EngineSettings, Tracker, finish
from tuner.engines._polish import polish

__all__ = ["AutoEngine", "AutoSettings"]


def _default_samples(dimension):
    """Global batch size: 256 points for one free gain, four times more per gain more."""
    return min(256 * 4 ** (dimension - 1), 16384)


class AutoSettings(EngineSettings):
    """Global batch, zoom and local polish (the default engine of ``tuner tune``)."""

    samples: PositiveInt | None = Field(None, description=(
        "Points of the global Sobol batch; null = 256 x 4^(free gains - 1) (PI 1024, PID "
        "4096), at most 16384."))
    polish: PositiveInt = Field(3, description="Local searches, from the best distinct points.")
    polish_budget: PositiveInt = Field(100, description="Evaluations of each local search.")
    final_budget: PositiveInt = Field(300, description=(
        "Evaluations of a last local search from the best point the others found."))
    restarts: int = Field(2, ge=0, description=(
        "Further last searches, each from the answer of the one before, while one improves "
        "the best cost by more than the check's tolerance (1 %)."))
    spacing: float = Field(0.05, gt=0, lt=1, description=(
        "Least distance between two polish starts, as a fraction of each gain's range "
        "(largest over the gains)."))
    decades: float = Field(3.0, ge=0, le=12, description=(
        "Decades below each upper bound that the second half of the global batch covers "
        "log-uniformly (for parameters whose range starts at or near 0); 0 = the whole "
        "batch uniform."))


class AutoEngine(Engine):
    """Global then local search: Sobol batch, zoom, COBYQA polish (module docstring).

    Settings: :class:`AutoSettings` (``samples``, ``polish``, ``polish_budget``,
    ``final_budget``, ``restarts``, ``spacing``, ``decades``, ``seed``, ``start``).

    Examples
    --------
    >>> from tuner.objective import Objective, Scenario
    >>> from tuner.settings import make_settings
    >>> load = make_settings(plant={"tf": {"num": [1.0], "den": [1.0, 2.0, 1.0]}}, h=0.1,
    ...                      dt_kin=0.1, horizon=30.0, ref=0.0, disturbance=1.0,
    ...                      integral="trapezoid")
    >>> obj = Objective([Scenario("load", load)], weights={"iae": 1.0}, fixed={"kd": 0.0},
    ...                 bounds={"kp": (0, 5), "ki": (0, 5)}, constraints={"ms": {"max": 1.4}})
    >>> res = AutoEngine(seed=0, samples=256).tune(obj)
    >>> res.status, res.feasible, round(res.metrics["load"]["ms"], 6) <= 1.4
    ('ok', True, True)
    """

    tunes_networks = True
    name = "auto"
    Settings = AutoSettings

    def tune(self, objective, progress=None):
        """Minimise ``objective``; return a :class:`~tuner.result.TuneResult`."""
        from scipy.stats import qmc  # 1.1 s of import: not for every command that lists engines

        tracker = Tracker(objective, progress)
        d = objective.dimension
        lo, hi = objective.lower, objective.upper
        n = self.samples or _default_samples(d)
        points, evals = [], []

        def run(z, screen=False):
            ev = tracker.evaluate(z, screen=screen)
            points.append(objective.clip(np.atleast_2d(z)))
            evals.append(ev)
            return ev

        z = _spread(qmc.Sobol(d, scramble=True, seed=self.seed).random(n), lo, hi,
                    self.decades)
        if self.start is not None:
            z = np.vstack([objective.free_vector(self.start)[None, :], z])
        run(z, screen=True)
        # zoom: a box around the best points, filled as densely again
        z_all, merit = self._gather(points, evals)
        top = z_all[np.argsort(merit)[:max(16, n // 64)]]
        pad = np.maximum(0.25 * (top.max(axis=0) - top.min(axis=0)), 0.02 * (hi - lo))
        zlo, zhi = np.maximum(top.min(axis=0) - pad, lo), np.minimum(top.max(axis=0) + pad, hi)
        second = qmc.Sobol(d, scramble=True, seed=self.seed + 1).random(max(n // 2, 16))
        run(zlo + second * (zhi - zlo), screen=True)
        z_all, merit = self._gather(points, evals)
        starts = self._starts(z_all, merit, lo, hi)
        sampled, feasible = z_all.shape[0], int(np.sum(merit < _INFEASIBLE))
        # from here on every evaluation is exact: the screened values only chose starts
        points.clear()
        evals.clear()
        run(np.array(starts))
        runs = []
        for z0 in starts:
            runs.append(self._polish(objective, z0, self.polish_budget, run))
        # the most promising start gets the rest: SLSQP walks a curved constraint slowly
        z_all, merit = self._gather(points, evals)
        runs.append(self._polish(objective, z_all[int(np.argmin(merit))], self.final_budget, run))
        z_all, merit = self._gather(points, evals)
        for _ in range(self.restarts):
            before = float(np.min(merit))
            if before >= _INFEASIBLE:
                break  # nothing feasible to walk on from
            runs.append(self._polish(objective, z_all[int(np.argmin(merit))], self.final_budget,
                                     run))
            z_all, merit = self._gather(points, evals)
            if not before - float(np.min(merit)) > CHECK_TOL * abs(before):
                break
        best = z_all[int(np.argmin(merit))]
        extra = {"samples": n, "zoom_box": {g: [float(a), float(b)] for g, a, b in
                                            zip(objective.free, zlo, zhi)},
                 "feasible_points": feasible, "polish": runs}
        message = (f"{len(starts)} local search(es) from the best of {sampled} sampled points "
                   f"({feasible} feasible)")
        return finish(tracker, self.name, self.settings(), self.seed, z=best, message=message,
                      extra=extra)

    @staticmethod
    def _polish(objective, z0, budget, run):
        out = polish(objective, z0, budget=budget, evaluate=run)
        return {"start": objective.gains_dict(z0), "gains": objective.gains_dict(out.z),
                "cost": out.cost, "feasible": out.feasible, "evaluations": out.evaluations,
                "converged": out.converged}

    @staticmethod
    def _gather(points, evals):
        """Every evaluated point with a merit: the cost of a feasible, stable point;
        above every feasible cost, the priced cost of the others."""
        z = np.vstack(points)
        ok = np.concatenate([ev.stable & ev.feasible for ev in evals])
        base = np.concatenate([ev.base_cost for ev in evals])
        cost = np.concatenate([ev.cost for ev in evals])
        # within the objective's tolerance but over a bound: a hair behind the points
        # that meet every bound exactly (the violation buys about as much cost)
        over = np.concatenate([np.any(ev.slack < 0, axis=1) if ev.slack is not None
                               and ev.slack.size else np.zeros(ev.cost.shape, dtype=bool)
                               for ev in evals])
        merit = np.where(over, base * (1.0 + _OVER) + _OVER, base)
        return z, np.where(ok, merit, _INFEASIBLE + cost)

    def _starts(self, z, merit, lo, hi):
        """Up to ``polish`` points of best merit, pairwise at least ``spacing`` apart."""
        scale = hi - lo
        chosen = []
        for i in np.argsort(merit, kind="stable"):
            u = (z[i] - lo) / scale
            if all(np.max(np.abs(u - (c - lo) / scale)) >= self.spacing for c in chosen):
                chosen.append(z[i])
                if len(chosen) == self.polish:
                    break
        return chosen


def _spread(u, lo, hi, decades):
    """Points of the unit cube ``u`` (Sobol, rows) over the box ``[lo, hi]``: the first
    half uniform, the rest log-uniform over ``[hi 10^-decades, hi]`` in every
    coordinate whose range starts at or near 0 (``0 <= lo < hi 10^-1``; uniform in the
    others).

    Examples
    --------
    >>> import numpy as np
    >>> z = _spread(np.array([[0.5, 0.5], [0.5, 0.5]]), np.array([0.0, -1.0]),
    ...             np.array([10.0, 1.0]), 2.0)
    >>> np.round(z, 12).tolist()
    [[5.0, 0.0], [1.0, 0.0]]
    """
    z = lo + u * (hi - lo)
    wide = (lo >= 0) & (lo < 0.1 * hi)
    if decades > 0 and np.any(wide):
        k = u.shape[0] // 2
        floor = np.maximum(lo, hi * 10.0 ** -decades)
        logs = np.exp(np.log(floor) + u[k:] * (np.log(hi) - np.log(floor)))
        z[k:] = np.where(wide, logs, z[k:])
    return z


#: Merit offset of infeasible or unstable points: above any cost a feasible point has.
_INFEASIBLE = 1e12
#: Relative merit handicap of a point over a bound by less than the objective's tolerance.
_OVER = 1e-3
