"""Convex-concave PID design on the loop's frequency response (cvxpy).

Hast, Åström, Bernhardsson and Boyd, "PID design by convex-concave
optimization", European Control Conference 2013: maximise the integral gain
subject to a bound ``Ms`` on the sensitivity ``|S| = 1/|1 + L|`` (and
optionally ``Mks`` on the noise sensitivity ``|C*S|``) over a frequency grid.
"""

from typing import Annotated, Literal, Optional

import numpy as np
from pydantic import Field

from tuner._schema import NonNegative, Positive, PositiveInt, sequence
from tuner.result import FAILED
from tuner.engines._base import Engine, EngineSettings, Tracker, finish, gains_only
from tuner.frequency import frequency_grid, frequency_model
from tuner.defaults import GAINS
from tuner.interrupts import reraised_sigint
from tuner.objective import CONSTRAINT_TOL

__all__ = ["CvxpyEngine", "CvxpySettings"]

_SELECT = ("cost", "ms")
#: Redesigns at a lower level when the exact Ms of the design at the objective's bound
#: is above it (see CvxpyEngine._within_cap).
_TIGHTEN_ROUNDS = 3
_FINE_GRID = 20000  # off-grid check of max |S|: dense enough to see peaks between grid points


_MsValue = Annotated[float, Field(gt=1, allow_inf_nan=False)]


class CvxpySettings(EngineSettings):
    """Convex-concave PID design on the frequency response (Hast et al., ECC 2013)."""

    ms: _MsValue = Field(1.4, description="Sensitivity bound Ms (> 1); an ms constraint of the "
                                          "objective caps it and the sweep.")
    sweep: sequence(_MsValue) = Field([1.2, 1.6, 2.0], description=(
        "Further Ms values designed and compared in the time domain; [] for none."))
    select: Literal[_SELECT] = Field("cost", description=(
        "Report the lowest-cost design or the one at ms."))
    mks: Optional[Positive] = Field(None, description="Bound on |C*S| (none if null).")
    n_freq: Annotated[int, Field(ge=10)] = Field(200, description=(
        "Frequency grid points per scenario, log-spaced from 1e-4*pi/h to pi/h."))
    max_iter: PositiveInt = Field(30, description="Convex-concave iterations per Ms.")
    tol: Positive = Field(1e-6, description="Relative gain change that ends the iteration.")
    prox: NonNegative = Field(1e-3, description="Weight of the proximal term.")
    solver: Literal["CLARABEL", "SCS", "ECOS", "OSQP", "HIGHS"] = Field(
        "CLARABEL", description="cvxpy solver (OSQP and HIGHS cannot take the Mks cone).")


class CvxpyEngine(Engine):
    """PID by convex-concave optimisation of the frequency response.

    The loop is ``L = P*C`` with the sampled plant ``P(z)`` of
    :mod:`tuner.frequency` (any plant: the robot's ``g/(z - 1)`` with
    ``g = r*dt_kin``, a motor lag, an input delay) and the
    time-invariant controller ``C(z) = kp + ki*I(z) + kd*D(z)`` built from the
    steady-state stencils of :mod:`tuner.numerics`, e.g. the trapezoid integral
    ``I = h/2*(1 + z^{-1})/(1 - z^{-1})`` and the paper's 3-point derivative
    ``D = (3 - 4z^{-1} + z^{-2})/(2h)``. The paper's Simpson rule alternates
    with period 2 and has no transfer function: for the design it is
    approximated by the trapezoid rule; the answer is then verified in the time
    domain by the real (Simpson) simulator through the objective. The gains
    enter ``C`` affinely, so ``1 + L = a + A@z`` is affine in the free gains.

    Design problem at one ``Ms`` (all frequencies of the grid, every scenario)::

        maximise    k_target - prox*||(z - z_k)/(upper - lower)||^2
        subject to  Re(conj(u_k)*(1 + L)) >= 1/Ms           (|S| <= Ms)
                    |C| <= Mks*Re(conj(u_k)*(1 + L))         (|C*S| <= Mks, optional)
                    lower <= z <= upper

    ``|1 + L| >= 1/Ms`` is reverse-convex. With ``u_k = (1 + L_k)/|1 + L_k|``
    at the previous iterate, ``Re(conj(u_k)*(1 + L)) <= |1 + L|``, so the
    linearised constraints are an inner (conservative) approximation: every
    iterate satisfies the true constraints on the grid, and the problem is
    re-solved until the gains change by less than ``tol`` (relative) — the
    convex-concave procedure. ``k_target`` is ``ki`` when ki is free (Hast et
    al.: the integral gain sets the low-frequency load-disturbance rejection),
    else ``kp``, else ``kd``. The small proximal term only makes the solution
    unique where the target leaves the other gains undetermined; it vanishes
    at a fixed point. If a new iterate makes the design model unstable (the
    grid constraint cannot see encirclements), the step is halved back towards
    the previous, stable iterate.

    Start: ``start`` if given, else ``kp`` at 1 % of the gain at which P alone
    reaches the unit circle near the plant's phase crossover (the robot: ``g*kp =
    0.02``, a slow, stable P loop with ``max|S| = 2/(2 - 0.02)``), ``ki``, ``kd`` at their lower bounds,
    all clipped to the bounds, fixed gains at their values. If the start
    violates ``|S| <= Ms``, a first phase maximises the smallest
    ``Re(conj(u_k)*(1 + L))`` until it reaches ``1/Ms``. That phase does not
    enforce ``Mks``: a start violating it makes the first design step
    infeasible, reported as ``status=FAILED`` with cvxpy's status.

    Choice of the answer: the design is computed for every Ms in
    ``{ms} ∪ sweep``; every design (and the start) is simulated through the
    objective. ``select="cost"`` reports the design with the lowest
    time-domain cost, ``select="ms"`` the design at ``ms``. ``extra`` holds, per
    Ms, the achieved target gain, ``max|S|`` and ``max|C*S|`` on the grid and
    on a 20000-point grid, iterations, status and time-domain cost, and
    ``criterion_agrees``: whether the design criterion (larger ``k_target``)
    picks the same design as the time-domain cost and improves on the start.

    Settings: :class:`CvxpySettings` (``ms``, ``sweep``, ``select``, ``mks``,
    ``n_freq``, ``max_iter``, ``tol``, ``prox``, ``solver``; ``seed`` is accepted for
    the common interface, the design is deterministic; ``start`` must give a
    stable design model). Hast et al. use Ms = 1.4 and 2.0.

    References
    ----------
    M. Hast, K. J. Åström, B. Bernhardsson, S. Boyd, "PID design by
    convex-concave optimization", Proc. European Control Conference, 2013,
    pp. 4460-4465.
    """

    name = "cvxpy"
    #: A network's loops are designed loop by loop (:meth:`tune_network`), not jointly.
    tunes_networks = True
    loop_by_loop = True
    Settings = CvxpySettings

    def _prepare(self):
        import cvxpy as cp

        if self.solver not in cp.installed_solvers():
            raise ValueError(f"solver: {self.solver!r} is not installed; installed: "
                             f"{', '.join(cp.installed_solvers())}")

    @gains_only
    def tune(self, objective, progress=None):
        """Design by the convex-concave procedure; return a :class:`~tuner.result.TuneResult`.

        Parameters
        ----------
        objective : Objective or NetworkObjective
            A network's loops are designed loop by loop (:meth:`tune_network`).
        progress : callable, optional
            ``progress(evaluations, best_cost)`` after each time-domain batch.
        """
        if getattr(objective, "loops", None) is not None:
            return self.tune_network(objective, progress)
        tracker = Tracker(objective, progress)
        design = _Design.of_loop(objective, self)
        z0 = design.start_point(self.start)
        if design.radius(z0) >= 1.0:
            return finish(tracker, self.name, self.settings(), self.seed, status=FAILED,
                          message="start gains give an unstable design model",
                          extra={"start": objective.gains_dict(z0)})
        start_cost = float(tracker.costs(z0)[0])
        # an Ms constraint of the objective caps every design level at its bound
        cap = next((c.max for c in objective.constraints if c.metric == "ms" and c.max), None)
        target_ms = self.ms if cap is None else min(self.ms, cap)
        levels = sorted({v if cap is None else min(v, cap) for v in (self.ms,) + tuple(self.sweep)})
        designs = []
        for ms in levels:
            row = design.solve(ms, z0)
            row["cost"] = None
            if row["ok"]:
                ev = tracker.evaluate(np.atleast_2d(row["z"]))
                row["cost"] = float(ev.cost[0])
                if ms == cap:
                    row = self._within_cap(design, tracker, row, ev, cap)
            designs.append(row)
        good = [d for d in designs if d["ok"]]
        extra = {
            "target": design.target,
            "integral_rule_in_design": design.models[0].integral_rule,
            "start": objective.gains_dict(z0),
            "start_cost": start_cost,
            "designs": [_public(d, objective) for d in designs],
        }
        if not good:
            bad = next(d for d in designs if d["ms"] == target_ms)
            # the start was simulated, so the report still carries a verified point
            return finish(tracker, self.name, self.settings(), self.seed, z=z0, status=FAILED,
                          message=f"cvxpy: {bad['status']}", extra=extra)
        by_cost = min(good, key=lambda d: d["cost"])
        best_target = max(d["z"][design.target_index] for d in good)
        # designs within tol of the largest target are tied for the criterion (e.g. all at a bound)
        tied = [d for d in good if d["z"][design.target_index] >= best_target - self.tol * max(
            1.0, abs(best_target))]
        by_criterion = by_cost if by_cost in tied else tied[0]
        nominal = next((d for d in designs if d["ms"] == target_ms), None)
        if self.select == "cost" or nominal is None or not nominal["ok"]:
            chosen = by_cost
        else:
            chosen = nominal
        agrees = by_criterion is by_cost and by_cost["cost"] <= start_cost
        extra.update({
            "chosen_ms": chosen["ms"],
            "achieved_" + design.target: float(chosen["z"][design.target_index]),
            "max_abs_s": chosen["max_s"],
            "max_abs_s_fine": chosen["max_s_fine"],
            "max_abs_cs": chosen["max_cs"],
            "iterations": chosen["iterations"],
            "criterion_agrees": bool(agrees),
            "criterion_tied_ms": [d["ms"] for d in tied],
            "at_bounds": [g for i, g in enumerate(objective.free)
                          if chosen["z"][i] <= objective.lower[i] + 1e-9 * max(1.0, abs(objective.lower[i]))
                          or chosen["z"][i] >= objective.upper[i] - 1e-9 * max(1.0, abs(objective.upper[i]))],
            "criterion_note": _note(good, tied, by_criterion, by_cost, start_cost, design.target,
                                    best_target),
            "rank_correlation": _rank_correlation(
                [d["z"][design.target_index] for d in good], [-d["cost"] for d in good]),
        })
        message = chosen["status"] + ("" if chosen["converged"] else
                                      f"; not converged in {self.max_iter} iterations")
        return finish(tracker, self.name, self.settings(), self.seed, z=chosen["z"],
                      message=message, extra=extra)


    def tune_network(self, objective, progress=None):
        """Sequential loop closing, inner loops first, each loop by the convex design.

        The loops are taken as :func:`tuner.network_design.close_loops` takes them (on
        the first scenario's network, about its operating point for a nonlinear plant):
        each with the loops inside it closed at their designs and the others open. A
        loop's return ratio, opened at its controller's output, is linear in its own
        gains (:func:`tuner.network_analysis.loop_basis`), which is the form the design
        needs; its exact stability is the network's spectral radius. Each loop is
        designed at one ``Ms``: ``ms``, capped by the loop's ``loop.ms`` constraint where
        the objective has one (``sweep`` and ``select`` compare designs of one loop in the
        time domain, and are not used here; ``mks`` needs the controller alone, which the
        network form does not separate: refused). The gains are then checked as every
        engine's (:func:`~tuner.engines._base.finish`); the message says it went loop by
        loop.

        Parameters
        ----------
        objective : NetworkObjective
        progress : callable, optional
        """
        from tuner.network_analysis import loop_basis, stability
        from tuner.network_design import close_loops

        tracker = Tracker(objective, progress)
        if self.mks is not None:
            return finish(tracker, self.name, self.settings(), self.seed, status=FAILED,
                          message="mks: bounds |C S| of one loop; a network's loops are designed "
                                  "without it (leave mks null)")
        sc = objective.scenarios[0]
        net, op = sc.network, sc.operating_point
        caps = {c.loop: c.max for c in objective.constraints if c.name == "ms" and c.max}
        rows = []

        def design(name, ku, tu, free, gains):
            keys = {g: f"{name}.{g}" for g in GAINS}
            names = tuple(g for g in GAINS if g in free)
            fixed = {g: objective.fixed[keys[g]] for g in GAINS if g not in free}
            if not names:
                return fixed  # every gain of the loop held: nothing to design
            lower = np.array([objective.bounds[keys[g]][0] for g in names])
            upper = np.array([objective.bounds[keys[g]][1] for g in names])
            base = np.array([fixed.get(g, 0.0) for g in GAINS])
            cols = [GAINS.index(g) for g in names]

            def block(n):
                omega = frequency_grid(net.h, n)
                b = loop_basis(net, name, gains, omega, operating_point=op)
                zero = np.zeros((omega.size, len(names)))
                return 1.0 + b.T @ base, b[cols].T, np.zeros(omega.size), zero

            def radius(z):
                trial = dict(gains, **{keys[g]: float(v) for g, v in zip(names, z)})
                return stability(net, trial, operating_point=op).spectral_radius

            loop = _Design(self, names, lower, upper, fixed, [block(self.n_freq)],
                           [block(_FINE_GRID)], radius, 0.01 * ku)
            ms = min(self.ms, caps.get(name, np.inf))
            row = loop.solve(ms, loop.start_point(None))
            rows.append({"loop": name, "ku": ku, "tu": tu, "ms": ms, "ok": row["ok"],
                         "status": row["status"], "iterations": row["iterations"],
                         "max_abs_s": row["max_s"], "max_abs_s_fine": row["max_s_fine"],
                         "radius": row["radius"],
                         "gains": {keys[g]: float(v) for g, v in zip(names, row["z"])}})
            if not row["ok"]:
                raise _LoopFailed(f"loop {name}: {row['status']}")
            return dict(fixed, **dict(zip(names, row["z"])))

        try:
            scales = close_loops(net, design, fixed=objective.fixed, operating_point=op)
        except ValueError as exc:  # _LoopFailed, or a loop without an ultimate point
            return finish(tracker, self.name, self.settings(), self.seed, status=FAILED,
                          message=f"loop by loop, inner first: {exc}", extra={"loops": rows})
        gains = {p: v for loop in scales for p, v in loop.gains.items()}
        z = objective.free_vector(gains)
        tracker.evaluate(z[None, :])
        steps = ", then ".join(f"{r['loop']} at Ms {r['ms']:g} ({r['status']})" for r in rows)
        return finish(tracker, self.name, self.settings(), self.seed, z=z,
                      message=f"loop by loop, inner first (sequential loop closing): {steps}",
                      extra={"loop_by_loop": True, "loops": rows})

    @staticmethod
    def _within_cap(design, tracker, row, ev, cap):
        """The design at the objective's Ms bound (``ev``: its evaluation), redesigned at
        a lower level while the exact Ms (refined between frequencies) is above the
        bound: the design grid sees only its own frequencies. Each round lowers the
        level by twice the miss, from the last design, at most ``_TIGHTEN_ROUNDS``
        times."""
        level, best = cap, row
        best["designed_ms"] = cap
        for _ in range(_TIGHTEN_ROUNDS):
            miss = max((float(m["ms"][0]) - cap) / cap for m in ev.metrics.values()
                       if "ms" in m)
            if not CONSTRAINT_TOL < miss < np.inf:
                break
            level = level / (1.0 + 2.0 * miss)
            new = design.solve(level, best["z"])
            if not new["ok"]:
                break
            new["ms"], new["designed_ms"] = cap, level
            ev = tracker.evaluate(np.atleast_2d(new["z"]))
            new["cost"] = float(ev.cost[0])
            best = new
        return best


class _Design:
    """The convex-concave subproblem of one loop, built once (DPP) and re-solved.

    ``blocks`` and ``fine`` hold ``(a, A, c, C)`` per model on the design grid and on
    the fine grid: ``1 + L = a + A @ z`` and the controller ``C = c + C @ z`` at the
    free gains ``z``; ``radius(z)`` is the loop's exact spectral radius there and
    ``first_kp`` the default start's ``kp`` (a slow, stable P loop)."""

    def __init__(self, engine, free, lower, upper, fixed, blocks, fine, radius, first_kp):
        import cvxpy as cp

        self.engine = engine
        self.free = tuple(free)
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.fixed = dict(fixed)
        self.target = next(g for g in ("ki", "kp", "kd") if g in self.free)
        self.target_index = self.free.index(self.target)
        self.a, self.amat, self.c, self.cmat = (np.concatenate([b[k] for b in blocks])
                                                for k in range(4))
        self.fine = [tuple(b) for b in fine]
        self.radius = radius
        self.first_kp = first_kp

        n, d = self.a.shape[0], len(self.free)
        self._z = cp.Variable(d)
        self._ur = cp.Parameter(n)
        self._ui = cp.Parameter(n)
        self._zk = cp.Parameter(d)
        self._inv_ms = cp.Parameter(nonneg=True)
        re = self.a.real + self.amat.real @ self._z
        im = self.a.imag + self.amat.imag @ self._z
        # Re(conj(u)*(1 + L)) <= |1 + L|: the linear lower bound of the reverse-convex term
        lin = cp.multiply(self._ur, re) + cp.multiply(self._ui, im)
        scale = self.upper - self.lower
        prox = engine.prox * cp.sum_squares(cp.multiply(1.0 / scale, self._z - self._zk))
        box = [self._z >= self.lower, self._z <= self.upper]
        cons = [lin >= self._inv_ms] + box
        if engine.mks is not None:
            cre = self.c.real + self.cmat.real @ self._z
            cim = self.c.imag + self.cmat.imag @ self._z
            cons.append(cp.norm(cp.vstack([cre, cim]), 2, axis=0) <= engine.mks * lin)
        self._design = cp.Problem(cp.Maximize(self._z[self.target_index] - prox), cons)
        # feasibility phase: push the worst linearised distance to -1 up to 1/Ms
        self._t = cp.Variable()
        self._phase1 = cp.Problem(cp.Maximize(self._t - prox),
                                  [lin >= self._t, self._t <= self._inv_ms] + box)

    @classmethod
    def of_loop(cls, objective, engine):
        """The design of a single-loop objective: each scenario's own frequency model
        (Simpson designs with the trapezoid rule)."""
        seen, models = set(), []
        for sc in objective.scenarios:
            model = frequency_model(sc.settings, approximate=True)
            if model.dynamics not in seen:
                seen.add(model.dynamics)
                models.append(model)
        fixed = np.array([objective.fixed.get(g, 0.0) for g in GAINS])
        cols = [GAINS.index(g) for g in objective.free]
        blocks, fine = [], []
        for model in models:
            blocks.append(cls._block(model, frequency_grid(model.h, engine.n_freq), fixed, cols))
            fine.append(cls._block(model, frequency_grid(model.h, _FINE_GRID), fixed, cols))

        def radius(z):
            gains = fixed.copy()
            gains[cols] = z
            return max(m.spectral_radius(gains) for m in models)

        # a slow, stable P loop: 1% of the gain at which P alone goes unstable
        # (the robot: g*kp = 0.02 with g = r*dt_kin)
        first_kp = 0.01 / max(m.dynamics.crossover_gain() for m in models)
        design = cls(engine, objective.free, objective.lower, objective.upper, objective.fixed,
                     blocks, fine, radius, first_kp)
        design.models = models
        return design

    @staticmethod
    def _block(model, omega, fixed, cols):
        p, b = model.response(omega)
        c0 = b.T @ fixed
        return 1.0 + p * c0, p[:, None] * b[cols].T, c0, b[cols].T

    def start_point(self, start):
        """Free-gain start vector: ``start``'s gains, else a slow, stable P loop
        (``first_kp``, the other free gains at their lower bounds)."""
        if start is not None:
            z = np.array([start.get(g, self.fixed.get(g, 0.0)) for g in self.free])
        else:
            z = np.array([self.first_kp if g == "kp" else self.lower[i]
                          for i, g in enumerate(self.free)])
        return np.clip(z, self.lower, self.upper)

    def margins(self, z, fine=False):
        """``(max |S|, max |C*S|)`` at ``z`` on the design grid or the fine grid."""
        if fine:
            parts = [(a + am @ z, c + cm @ z) for a, am, c, cm in self.fine]
            one_l = np.concatenate([p[0] for p in parts])
            cc = np.concatenate([p[1] for p in parts])
        else:
            one_l, cc = self.a + self.amat @ z, self.c + self.cmat @ z
        mag = np.abs(one_l)
        return float(np.max(1.0 / mag)), float(np.max(np.abs(cc) / mag))

    def _linearise(self, z):
        one_l = self.a + self.amat @ z
        u = one_l / np.abs(one_l)
        self._ur.value, self._ui.value = u.real, u.imag
        self._zk.value = z

    def _step(self, problem, z):
        """One convex-concave step from ``z``: (new z or None, cvxpy status)."""
        import cvxpy as cp

        self._linearise(z)
        try:
            # cvxpy drops a Ctrl-C that lands in Clarabel's update (PyO3 turns it into an
            # argument error, which cvxpy catches and solves afresh)
            with reraised_sigint():
                problem.solve(solver=self.engine.solver)
        except cp.error.SolverError as exc:
            return None, f"solver error: {exc}"
        if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or self._z.value is None:
            return None, str(problem.status)
        new = np.clip(np.asarray(self._z.value, dtype=float), self.lower, self.upper)
        # the grid constraint cannot see an encirclement of -1: halve back to stability
        t = 1.0
        while self.radius(z + t * (new - z)) >= 1.0 and t > 1e-6:
            t *= 0.5
        return z + t * (new - z), str(problem.status)

    def solve(self, ms, z0):
        """Run the procedure at one Ms from ``z0``; a dict describing the design."""
        self._inv_ms.value = 1.0 / ms
        z, status, iterations, converged = z0.copy(), "not run", 0, False
        smax, _ = self.margins(z)
        if smax > ms:
            for _ in range(self.engine.max_iter):
                iterations += 1
                new, status = self._step(self._phase1, z)
                if new is None:
                    return self._row(ms, z, False, iterations, False, f"phase 1: {status}")
                z = new
                if self.margins(z)[0] <= ms * (1 + 1e-9):
                    break
            else:
                return self._row(ms, z, False, iterations, False,
                                 f"phase 1: no gains with max|S| <= {ms} found")
        for _ in range(self.engine.max_iter):
            iterations += 1
            new, status = self._step(self._design, z)
            if new is None:
                return self._row(ms, z, False, iterations, False, status)
            change = np.max(np.abs(new - z) / np.maximum(1.0, np.abs(z)))
            gain = abs(new[self.target_index] - z[self.target_index]) / max(
                1.0, abs(z[self.target_index]))
            z = new
            if change < self.engine.tol:
                converged, status = True, status + "; gains converged"
                break
            if gain < self.engine.tol and iterations > 1:
                # a target pinned at its bound leaves the other gains to the solver's
                # tolerance, so the gains may creep while the criterion no longer moves
                converged, status = True, status + f"; {self.target} converged"
                break
        return self._row(ms, z, True, iterations, converged, status)

    def _row(self, ms, z, ok, iterations, converged, status):
        max_s, max_cs = self.margins(z)
        max_s_fine, max_cs_fine = self.margins(z, fine=True)
        return {"ms": ms, "z": z, "ok": ok, "iterations": iterations, "converged": converged,
                "status": status, "max_s": max_s, "max_cs": max_cs, "max_s_fine": max_s_fine,
                "max_cs_fine": max_cs_fine, "radius": self.radius(z)}


class _LoopFailed(ValueError):
    """A loop of a network whose design found no gains."""


def _public(row, objective):
    out = {k: v for k, v in row.items() if k != "z"}
    out["gains"] = objective.gains_dict(row["z"])
    return out


def _note(good, tied, by_criterion, by_cost, start_cost, target, best_target):
    """The design criterion against the time-domain cost, within the Ms sweep only
    (the report compares the design with the other engines)."""
    def ms_list(rows):
        return ", ".join(f"{d['ms']:g}" for d in rows)

    text = f"within its Ms sweep ({ms_list(good)}), "
    cheapest = f"Ms={by_cost['ms']:g} (cost {by_cost['cost']:.4g})"
    if len(tied) == len(good) > 1:
        text += (f"every design reaches the same largest {target} ({best_target:.4g}), so the "
                 f"criterion does not choose; the lowest-cost one is {cheapest}")
    elif by_criterion is not by_cost:
        text += (f"its largest-{target} design, Ms={by_criterion['ms']:g} (cost "
                 f"{by_criterion['cost']:.4g}), is not its lowest-cost one, {cheapest}")
    elif len(tied) > 1:
        text += (f"the designs at Ms {ms_list(tied)} tie for the largest {target} "
                 f"({best_target:.4g}); the lowest-cost of them is {cheapest}")
    else:
        text += f"its largest-{target} design, {cheapest}, is also its lowest-cost one"
    if by_cost["cost"] > start_cost:
        text += f", and every design costs more than the start gains ({start_cost:.4g})"
    return text


def _rank_correlation(a, b):
    """Spearman rank correlation (ties broken by order); NaN for fewer than 2 points."""
    if len(a) < 2:
        return float("nan")
    ra = np.argsort(np.argsort(a)).astype(float)
    rb = np.argsort(np.argsort(b)).astype(float)
    if ra.std() == 0 or rb.std() == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])
