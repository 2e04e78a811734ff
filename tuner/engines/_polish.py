"""A local constrained search from one point: the polish of the ``auto`` engine and the
check of every engine's answer (:func:`tuner.engines._base.finish`).

The search minimises the objective's cost before the constraint price
(:attr:`tuner.objective.Evaluation.base_cost`) subject to every constraint's signed
slack being ``>= 0`` (:attr:`~tuner.objective.Evaluation.slack`), in the box of the
free gains scaled to the unit cube, so that it walks along an active constraint (an
``Ms`` bound, say) instead of stalling on the kink a priced penalty puts there:

1. scipy's SLSQP with forward-difference gradients, each point and its ``d``
   neighbours evaluated in one batch (the batch simulator makes that nearly the price
   of one point);
2. where SLSQP stops without converging (a kink of the IAE where a sample of the
   error crosses zero can stop its line search), scipy's COBYQA, derivative-free,
   from SLSQP's best point.

The best feasible point evaluated is the answer, whatever the solvers report.
"""

import warnings
from dataclasses import dataclass

import numpy as np

__all__ = ["Polished", "polish"]

#: Costs handed to the solvers are capped here: an unstable point's price (1e4 and
#: more) would dominate their models; the cap still makes it the worst point seen.
_COST_CAP = 1e5
#: Forward-difference step in the scaled box (a fraction of each gain's range).
_STEP = 1e-7
#: SLSQP iterations; each costs one batch of d + 1 points and its line search.
_ITERATIONS = 100
#: Length of SLSQP's first step, as a fraction of the box.
_FIRST_STEP = 0.05
#: SLSQP stops when an iteration changes the cost by less than this fraction of it.
_FTOL = 1e-9
#: Fractions of the way from a point just over a bound to one within it that
#: :func:`_restore` tries.
_TOWARDS = np.geomspace(1e-5, 1.0, 16)


@dataclass(frozen=True)
class Polished:
    """Outcome of one local search.

    Attributes
    ----------
    z : ndarray, shape (d,)
        The best point it evaluated (free gains): the feasible one of lowest cost, or,
        when it met no feasible point, the one of lowest priced cost.
    cost : float
        The objective's (priced) cost there; equal to the base cost when feasible.
    feasible : bool
        Stable and every constraint met at ``z``.
    evaluations : int
        Points the search evaluated.
    converged : bool
        SLSQP reported convergence.
    """

    z: np.ndarray
    cost: float
    feasible: bool
    evaluations: int
    converged: bool


class _Points:
    """Evaluations of the scaled box, in batches, remembered (the solvers ask twice)."""

    def __init__(self, objective, evaluate, budget, enough=None):
        self.lo, self.width = objective.lower, objective.upper - objective.lower
        self.evaluate = evaluate
        self.budget = budget
        self.enough = -np.inf if enough is None else enough
        self.count = 0
        self.seen = {}  # u bytes -> (z, cost, base, feasible, slack)
        self.m = len(objective.constraints)

    def batch(self, us):
        """``(base costs, slacks)`` of the rows of ``us`` (capped, finite)."""
        new = [u for u in us if u.tobytes() not in self.seen]
        if new:
            z = self.lo + np.clip(np.array(new), 0.0, 1.0) * self.width
            ev = self.evaluate(z)
            self.count += len(new)
            slack = ev.slack if ev.slack is not None else np.zeros((len(new), 0))
            # an objective without constraints may leave the base cost out: it is the cost
            base = ev.cost if ev.base_cost is None else ev.base_cost
            for i, u in enumerate(new):
                s = np.clip(np.where(np.isfinite(slack[i]), slack[i], -1.0), -10.0, 10.0)
                self.seen[u.tobytes()] = (z[i], float(ev.cost[i]), float(base[i]),
                                          bool(ev.stable[i] and ev.feasible[i]), s)
                if self.seen[u.tobytes()][2] < self.enough and _strict(self.seen[u.tobytes()]):
                    self.budget = self.count  # found what was looked for: stop asking
        rows = [self.seen[u.tobytes()] for u in us]
        return (np.array([min(r[2], _COST_CAP) for r in rows]),
                np.array([r[4] for r in rows]).reshape(len(rows), self.m))

    def gradient(self, u):
        """Gradient of the cost and Jacobian of the slacks at ``u`` (forward differences,
        stepping inwards at an upper bound), in one batch with ``u`` itself."""
        d = u.shape[0]
        sign = np.where(u + _STEP <= 1.0, 1.0, -1.0)
        f, g = self.batch(np.vstack([u, u + np.diag(sign * _STEP)]))
        grad = (f[1:] - f[0]) / _STEP * sign
        jac = ((g[1:] - g[0]) / _STEP * sign[:, None]).T
        return grad, jac.reshape(self.m, d)

    def best(self):
        """The feasible record of lowest cost (those meeting every bound exactly first,
        then those within the objective's tolerance), else the lowest priced cost."""
        records = list(self.seen.values())
        feasible = [r for r in records if r[3]]
        strict = [r for r in feasible if not r[4].size or np.min(r[4]) >= 0.0]
        if strict or feasible:
            return min(strict or feasible, key=lambda r: r[2])
        return min(records, key=lambda r: r[1])

    @property
    def left(self):
        return self.budget - self.count


class _Budget(Exception):
    """The search has used its evaluations."""


def polish(objective, z0, *, budget, evaluate=None, ftol=_FTOL, enough=None):
    """Local search for the constrained minimum of ``objective`` from ``z0``.

    Parameters
    ----------
    objective : Objective
    z0 : array_like, shape (d,)
        Start (free gains), clipped to the bounds.
    budget : int
        Most evaluations (the last batch may pass it by ``d``).
    evaluate : callable, optional
        ``evaluate(z) -> Evaluation`` for a batch ``z`` of shape ``(n, d)``; default
        ``objective.evaluate`` (an engine passes its tracker's, to count them).
    ftol : float
        SLSQP stops when an iteration changes the cost by less than this fraction.
    enough : float, optional
        Stop as soon as a point meets every bound at a cost below this (a check that
        only needs to know whether something better exists).

    Returns
    -------
    Polished
    """
    from scipy.optimize import Bounds, minimize  # 0.6 s of import: not at every command's start

    points = _Points(objective, evaluate or objective.evaluate, budget, enough)
    d = objective.dimension
    u0 = np.clip((np.asarray(z0, dtype=float) - points.lo) / points.width, 0.0, 1.0)

    def value(u, i):
        # SLSQP asks for values at its line-search points and gradients at its iterates
        if points.left <= 0:
            raise _Budget
        f, g = points.batch(np.atleast_2d(np.asarray(u, dtype=float)))
        return f[0] if i is None else g[0]

    def gradient(u, i):
        if points.left <= 0:
            raise _Budget
        grad, jac = points.gradient(np.asarray(u, dtype=float))
        return grad if i is None else jac

    box = Bounds(np.zeros(d), np.ones(d))
    constraints = ([{"type": "ineq", "fun": lambda u: value(u, 0),
                     "jac": lambda u: gradient(u, 0)}] if objective.constraints else [])
    converged = False
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        try:
            # SLSQP's first step is minus the gradient (its first Hessian is the identity):
            # the cost is scaled so that this step is _FIRST_STEP of the box, not a jump
            # across it into the infeasible region
            slope = float(np.linalg.norm(gradient(u0, None)))
            scale = _FIRST_STEP / slope if np.isfinite(slope) and slope > 0 else 1.0
            # converged when a step changes the cost by less than _FTOL of it: the IAE's
            # kinks (an error sample crossing zero) make smaller changes noise
            ftol = ftol * scale * max(abs(value(u0, None)), 1e-12)
            res = minimize(lambda u: scale * value(u, None), u0,
                           jac=lambda u: scale * gradient(u, None), method="SLSQP", bounds=box,
                           constraints=constraints, options={"maxiter": _ITERATIONS, "ftol": ftol})
            converged = bool(res.success)
        except _Budget:
            pass
        if not converged and points.left > 2 * d + 1:
            _cobyqa(objective, points, box)
    if objective.constraints:
        _restore(points)
    z, cost, _, feasible, _ = points.best()
    return Polished(z=z, cost=cost, feasible=feasible, evaluations=points.count,
                    converged=converged)


def _restore(points, tries=3, factors=(1.001, 1.01, 1.1, 1.5, 2.0, 4.0)):
    """Move the cheapest nearly feasible points onto the feasible side.

    SLSQP's iterates meet the constraints only in the limit, often from outside: its
    last points may cost less than every point that meets the bounds and miss one by
    1e-6. Each of the ``tries`` cheapest such points takes a Newton step on its most
    violated constraint's slack (along that slack's finite-difference gradient),
    scaled by each of ``factors``, all in one batch.
    """
    records = list(points.seen.values())
    strict = [r for r in records if _strict(r)]
    ceiling = min((r[2] for r in strict), default=np.inf)
    near = sorted((r for r in records if r[2] < ceiling and not _strict(r)
                   and np.min(r[4]) > -1e-3 and r[1] < _COST_CAP), key=lambda r: r[2])
    anchor = min(strict, key=lambda r: r[2]) if strict else None
    for record in near[:tries]:
        u = np.clip((record[0] - points.lo) / points.width, 0.0, 1.0)
        j = int(np.argmin(record[4]))
        _, jac = points.gradient(u)
        g = jac[j]
        norm = float(g @ g)
        if np.isfinite(norm) and norm > 0.0:
            step = -record[4][j] / norm * g
            points.batch(np.clip(u[None, :] + np.array(factors)[:, None] * step[None, :],
                                 0.0, 1.0))
        if anchor is None or any(_strict(r) and r[2] <= record[2] * (1 + 1e-6)
                                 for r in points.seen.values()):
            continue
        # two peaks of |S| at one height make the slack a kink the step cannot see: walk
        # from the point towards the cheapest point that meets every bound, a little at a time
        a = (anchor[0] - points.lo) / points.width
        points.batch(u[None, :] + _TOWARDS[:, None] * (a - u)[None, :])


def _strict(record):
    """Stable and every constraint met without the objective's tolerance."""
    return record[3] and (not record[4].size or np.min(record[4]) >= 0.0)


def _cobyqa(objective, points, box):
    """COBYQA from the best point so far, with what is left of the budget."""
    from scipy.optimize import NonlinearConstraint, minimize

    z = points.best()[0]
    u0 = np.clip((z - points.lo) / points.width, 0.0, 1.0)

    def one(u, i):
        f, g = points.batch(np.atleast_2d(np.asarray(u, dtype=float)))
        return f[0] if i is None else g[0]

    kwargs = {}
    if objective.constraints:
        kwargs["constraints"] = NonlinearConstraint(lambda u: one(u, 0), 0.0, np.inf)
    minimize(lambda u: one(u, None), u0, method="COBYQA", bounds=box,
             options={"maxfev": int(points.left), "initial_tr_radius": 0.02,
                      "final_tr_radius": 1e-8, "feasibility_tol": 1e-9, "scale": False},
             **kwargs)
