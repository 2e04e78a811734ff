"""CasADi engine: the loop unrolled symbolically, smooth surrogates, exact stability, IPOPT.

The closed loop of every scenario (and every sampled plant of a robust
objective) is written once as a symbolic one-step map ``step(state, gains,
inputs) -> (state', w)`` built from the very stencils the simulator uses
(:func:`tuner.numerics.stencil_table`), and unrolled over the ``N`` steps with
``Function.mapaccum``. The per-step inputs (stencil row, reference seen by the
controller, derivative-on-measurement correction, disturbance) are numeric
constants, so the graph depends on the gains only.

Surrogates of the objective's metrics
-------------------------------------
Let ``Delta = ref_N - x_0``, ``s = sign(Delta)``, ``e_k = ref_k - x_k`` and
``|a|_s = sqrt(a^2 + eps^2) - eps`` a smooth absolute value
(``eps = 1e-4*|Delta|``; ``1e-4`` rad/s for commands). ``LSE_b(v)`` is the
soft maximum ``log(sum exp(b*v))/b``; it exceeds ``max v`` by at most
``log(len(v))/b``. ``b`` is ``softmax_sharpness`` in the unit of the metric
(per %, per s, per rad/s).

=====================  ==========================================================
objective metric       surrogate
=====================  ==========================================================
overshoot (%)          ``LSE_b([0, 100*s*(x_k - ref_k)/|Delta|, k = 0..N])``
settling_time (s)      ``surrogate="itae"``: ``ln(1/band)*sqrt(ITAE_s/|Delta|)``,
                       exact for an exponential decay ``e = Delta*exp(-t/T)``
                       (ITAE ``= |Delta|*T^2``, settling ``= T*ln(1/band)``).
                       ``surrogate="band"``: ``LSE_b(t_{k+1}*sigmoid((|e_k|_s -
                       band*|Delta|)/(band_softness*band*|Delta|)))``, a soft
                       "last time outside the band".
steady_state_error     ``|e_N|_s``
iae, ise, itae         ``h*sum |e_k|_s``, ``h*sum e_k^2``, ``h*sum t_k*|e_k|_s``
                       (``k = 0..N-1``, as :mod:`tuner.metrics`)
effort                 ``h*sum |w_m|_s`` (weight ``weights["effort"] + effort_weight``)
peak_w                 ``LSE_b(|w_m|_s)``
w_std                  ``sqrt(var(w) + 1e-12)``
tracking               ``h*sum (x_k - x_target_k)^2`` (``k = 0..N-1``): already smooth,
                       exact (the objective's target response, :mod:`tuner.target`)
saturation             0: saturation is not supported, so it is exactly 0
rise_time, peak_time   not supported (``ValueError`` when weighted)
=====================  ==========================================================

Scenario costs are combined as the objective does: the mean over sampled
plants (or the worst, through epigraph variables), then the weighted sum over
scenarios (or the worst, again through an epigraph variable).

Exact stability as smooth constraints
-------------------------------------
The step map is affine in the state, so its Jacobian with respect to the state
at a stencil row is the loop's one-step matrix; the product over one period of
the stencils (2 steps for Simpson, 1 otherwise; SPEC section 4) is the
monodromy matrix ``M(gains)``. Its characteristic polynomial ``det(zI - M)``
comes from the Faddeev-LeVerrier recursion. With the integral gain fixed at 0
the running sum never feeds back and adds the eigenvalue exactly 1; that state
is dropped before the polynomial is formed. The roots are pushed inside the
circle of radius ``1 - margin`` by substituting ``z = (1 - margin)*zeta``; the
Schur-Cohn-Jury recursion ``q(z) = (a_n p(z) - a_0 p*(z))/z`` (division-free,
each level rescaled to unit coefficient norm) then gives one smooth inequality
``(a_n^2 - a_0^2)/(a_n^2 + a_0^2) >= 0`` per degree (Jury's ``|a_0| < |a_n|``,
scaled to [-1, 1]): all hold iff the spectral radius is at most ``1 - margin``.

When ``ki`` is free with lower bound 0 the stable set is split: as
``ki -> 0+`` the integral mode's eigenvalue tends to 1 and the margin cuts it
off, while at ``ki = 0`` that mode is excluded. The ``ki = 0`` face (P or PD)
is therefore solved too, from the same starts, with the integral state dropped.

Supported settings
------------------
Any reference (step, ramp, sine, csv), disturbance, measurement noise (the
simulator's seeded draw), derivative on error or measurement, derivative
filter, motor lag, every integral and derivative rule, sampled plants. Not
supported (``ValueError`` listing them): ``w_max`` (saturation and
anti-windup), ``accel_max`` and conventions other than ``"reference"``.

Verification
------------
IPOPT's answer from each start is re-simulated with the exact objective
(through :class:`~tuner.engines._base.Tracker`); the best verified point is
reported, with the exact cost and metrics.
"""

from dataclasses import dataclass
from typing import Annotated, Literal

import casadi as ca
import numpy as np
from pydantic import Field

from tuner._schema import Positive, PositiveInt
from tuner.result import FAILED
from tuner.engines._base import Engine, EngineSettings, Tracker, finish, tunes_only
from tuner.defaults import GAINS
from tuner.interrupts import reraised_sigint
from tuner.loop import describe, loop_inputs
from tuner.numerics import PERIOD, stencil_table
from tuner.schedule import interpolate, parameter_name
from tuner.metrics import step_scale

__all__ = ["CasadiEngine", "CasadiSettings", "SurrogateModel", "SURROGATES"]

SURROGATES = ("itae", "band")

#: Weighted metrics the surrogate can represent (saturation is exactly 0 here).
_SUPPORTED_METRICS = ("overshoot", "settling_time", "steady_state_error", "iae", "ise", "itae",
                      "effort", "peak_w", "w_std", "saturation", "tracking")

#: IPOPT return statuses whose point is worth verifying.
_USABLE_STATUS = ("Solve_Succeeded", "Solved_To_Acceptable_Level", "Maximum_Iterations_Exceeded",
                  "Maximum_CpuTime_Exceeded", "Maximum_WallTime_Exceeded",
                  "Search_Direction_Becomes_Too_Small", "Feasible_Point_Found")

#: Weight of ``(|L|^2 - 1)^2`` in the phase-margin constraint (see _constraint_values).
_PM_AWAY = 100.0

#: Every this many points of the frequency grid carry the frequency-domain constraints
#: in IPOPT (thousands of inequalities otherwise, most far from binding).
_GRID_STRIDE = 8

#: Re-solves of one start with tightened constraint bounds, when the exact frequency
#: metrics of IPOPT's answer miss a bound that holds on the frequency grid (a peak of
#: |S| between grid points: measured 1e-6 to 1.4e-4 relative on the plants study).
_TIGHTEN_ROUNDS = 3

# draws per random start before accepting an unstable one: starting IPOPT from an
# unstable point lets the 3000-step unrolled loop overflow on the first evaluation
_START_DRAWS = 200


@dataclass(frozen=True)
class SurrogateModel:
    """The symbolic problem of one objective, as CasADi functions of the free gains.

    Attributes
    ----------
    cost : casadi.Function
        ``z -> surrogate cost`` (free gains ``z`` in the order of
        ``objective.free``); epigraph variables for worst-case aggregates are
        eliminated here by taking the maximum directly (non-smooth only there).
    nlp_cost : casadi.Function
        ``(z, t) -> smooth surrogate`` with epigraph variables ``t``.
    epigraph : casadi.Function
        ``(z, t) -> constraints >= 0`` that tie ``t`` to the worst cases.
    n_aux : int
        Number of epigraph variables.
    stability : casadi.Function
        ``z -> Schur-Cohn-Jury values``; all ``>= 0`` iff every distinct plant's
        monodromy matrix has spectral radius ``<= 1 - margin``; followed by the
        smooth forms of the objective's constraints (see
        :func:`_constraint_values`), also ``>= 0`` where they hold.
    tightened : casadi.Function
        ``(z, tighten) -> `` the same with every constraint's bound tightened by
        the relative amount ``tighten`` (``stability`` is ``tighten = 0``).
    monodromy : tuple of casadi.Function
        ``gains (kp, ki, kd) -> M`` per distinct plant dynamics (integral state
        already dropped when ``ki`` is fixed at 0).
    aux_start : casadi.Function
        ``z -> t`` that makes the epigraph constraints hold with equality.
    """

    cost: ca.Function
    nlp_cost: ca.Function
    epigraph: ca.Function
    n_aux: int
    stability: ca.Function
    tightened: ca.Function
    monodromy: tuple
    aux_start: ca.Function


class CasadiSettings(EngineSettings):
    """The loop unrolled in CasADi, smooth surrogates, Jury constraints, IPOPT."""

    starts: PositiveInt = Field(3, description=(
        "IPOPT starts: the start (reference) gains when given, the classical designs "
        "(AMIGO, SIMC) where the plant has them, then seeded uniform draws in the bounds "
        "(stable ones preferred)."))
    max_iter: PositiveInt = Field(200, description="IPOPT iterations per start.")
    margin: Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)] = Field(
        1e-3, description="Stability margin: the monodromy matrix's eigenvalues kept inside "
                          "radius 1 - margin.")
    softmax_sharpness: Positive = Field(10.0, description=(
        "Sharpness b of the soft maxima, per unit of each metric (per %, s, rad/s); larger is "
        "closer to the maximum but less smooth."))
    surrogate: Literal[SURROGATES] = Field("itae", description="Smooth settling-time surrogate.")
    band_softness: Positive = Field(0.25, description=(
        "Width of the smoothed band indicator relative to the band (surrogate band)."))
    tol: Positive = Field(1e-6, description="IPOPT's convergence tolerance.")
    refine: bool = Field(True, description=(
        "Polish IPOPT's best verified answer on the exact objective (the local search of "
        "the auto engine): it removes the surrogate's bias and leaves a bound face where "
        "the exact cost improves off it."))
    refine_budget: PositiveInt = Field(200, description="Evaluations of that polish.")


class CasadiEngine(Engine):
    """Gradient-based tuning of a smooth surrogate with IPOPT, verified exactly.

    Settings: :class:`CasadiSettings`. The stability ``margin`` also bounds the
    slowest mode: in paper mode (2-step period, ``h = 0.01``) ``1e-3`` means a time
    constant of at most about 20 s, which is what keeps a free ``ki`` away from 0+.
    """

    name = "casadi"
    Settings = CasadiSettings

    def model(self, objective):
        """Build the symbolic surrogate and stability constraints of ``objective``.

        Parameters
        ----------
        objective : tuner.objective.Objective

        Returns
        -------
        SurrogateModel

        Raises
        ------
        ValueError
            If a scenario uses settings or the objective weights metrics that
            have no smooth form here (the message lists them).
        """
        return _build_model(objective, self.softmax_sharpness, self.surrogate,
                            self.band_softness, self.margin)

    # the filter changes the loop's states (held); weights and feedforward act on inputs
    @tunes_only("kp", "ki", "kd", "b", "c", "kff", "kdff", "tf", schedules=("operating_point",))
    def tune(self, objective, progress=None):
        """Minimise the surrogate of ``objective`` with IPOPT from several starts.

        Parameters
        ----------
        objective : tuner.objective.Objective
        progress : callable, optional
            ``progress(evaluations, best_cost)`` after each verified point.

        Returns
        -------
        TuneResult
            Gains, exact cost and metrics of the best verified IPOPT answer;
            ``message`` holds the IPOPT statuses, ``extra`` the surrogate values
            and every start's outcome. ``status=FAILED`` when no start gave a
            usable point.

        Notes
        -----
        When ``ki`` is free with lower bound 0, the stable set is not connected:
        as ``ki -> 0+`` the integral mode's eigenvalue tends to 1 and the margin
        cuts it off, while at ``ki = 0`` exactly that mode is excluded and the
        loop (P or PD) may be stable. The ``ki = 0`` face is therefore solved
        as well, from the same starts, with the integral state dropped.
        """
        tracker = Tracker(objective, progress)
        starts = None
        runs, best = [], {"cost": np.inf, "surrogate": None}
        for face, lift in _faces(objective):
            model = self.model(face)
            if starts is None:
                starts = self._starts(objective, model)
            keep = [objective.free.index(g) for g in face.free]
            self._solve_face(face, model, [z0[keep] for z0 in starts], lift, tracker, runs, best)

        statuses = [r["status"] for r in runs]
        message = "; ".join(f"{s} x{statuses.count(s)}" for s in sorted(set(statuses)))
        extra = {"surrogate": best["surrogate"], "surrogate_kind": self.surrogate, "runs": runs,
                 "ipopt_iterations": int(sum(max(r["iterations"], 0) for r in runs))}
        if tracker.best_z is None:
            return finish(tracker, self.name, self.settings(), self.seed, status=FAILED,
                          message=f"IPOPT gave no usable point: {message}", extra=extra)
        z = tracker.best_z
        if self.refine:
            from tuner.engines._polish import polish

            before = tracker.best_cost
            out = polish(objective, tracker.best_z, budget=self.refine_budget,
                         evaluate=tracker.evaluate)
            extra["refine"] = {"cost_before": before, "cost": out.cost, "gains":
                               objective.gains_dict(out.z), "evaluations": out.evaluations}
            if out.feasible or not np.isfinite(before):
                z = out.z
            message += f"; refined on the exact objective: cost {before:.6g} -> {out.cost:.6g}"
        return finish(tracker, self.name, self.settings(), self.seed, z=z, message=message,
                      extra=extra)

    def _solve_face(self, face, model, starts, lift, tracker, runs, best):
        """IPOPT from each start on one face; verify usable answers through ``tracker``."""
        lo, hi = face.lower, face.upper
        span = hi - lo
        d = face.dimension
        # gains scaled to [0, 1]: the bounds differ by an order of magnitude
        u = ca.MX.sym("u", d)
        t = ca.MX.sym("t", model.n_aux)
        z = lo + span * u
        tighten = ca.MX.sym("tighten")
        g = ca.vertcat(model.tightened(z, tighten), model.epigraph(z, t))
        nlp = {"x": ca.vertcat(u, t), "p": tighten, "f": model.nlp_cost(z, t), "g": g}
        opts = {"print_time": False, "error_on_fail": False, "show_eval_warnings": False,
                "ipopt": {"print_level": 0, "sb": "yes", "max_iter": self.max_iter,
                          "tol": self.tol, "constr_viol_tol": 1e-9,
                          "hessian_approximation": "limited-memory"}}
        solver = ca.nlpsol("tuner_pid", "ipopt", nlp, opts)
        n_g = g.size1()
        lbx = np.concatenate([np.zeros(d), np.full(model.n_aux, -np.inf)])
        ubx = np.concatenate([np.ones(d), np.full(model.n_aux, np.inf)])
        face_name = "ki=0" if "ki" in face.fixed and face.fixed["ki"] == 0.0 else "all"
        for z0 in starts:
            x0 = np.concatenate([(z0 - lo) / span, np.asarray(model.aux_start(z0)).ravel()])
            tau = 0.0
            for _ in range(_TIGHTEN_ROUNDS + 1):
                with reraised_sigint():  # CasADi turns a Ctrl-C in IPOPT into a status
                    sol = solver(x0=x0, p=tau, lbx=lbx, ubx=ubx, lbg=np.zeros(n_g),
                                 ubg=np.full(n_g, np.inf))
                stats = solver.stats()
                status = str(stats.get("return_status", "unknown"))
                z_opt = np.clip(lo + span * np.asarray(sol["x"]).ravel()[:d], lo, hi)
                stab = np.asarray(model.stability(z_opt)).ravel()
                surrogate = float(model.cost(z_opt))
                run = {"face": face_name, "start": face.gains_dict(z0), "status": status,
                       "iterations": int(stats.get("iter_count", -1)), "tighten": tau,
                       "surrogate": surrogate if np.isfinite(surrogate) else None,
                       "gains": face.gains_dict(z_opt), "cost": None}
                runs.append(run)
                usable = (status in _USABLE_STATUS and np.all(np.isfinite(z_opt))
                          and np.isfinite(surrogate) and (stab.size == 0 or stab.min() >= -1e-8))
                if not usable:
                    break
                ev = tracker.evaluate(lift(z_opt))
                run["cost"] = float(ev.cost[0])
                if run["cost"] < best["cost"]:
                    best["cost"], best["surrogate"] = run["cost"], surrogate
                miss = 0.0 if ev.violation is None else float(ev.violation[0])
                if not 0.0 < miss < np.inf:
                    break
                # the constraints hold on the frequency grid, the exact test found a
                # peak between its points: tighten the bounds by twice that miss and
                # go on from this point
                tau += 2.0 * miss
                x0 = np.asarray(sol["x"]).ravel()

    def _starts(self, objective, model):
        """Free-gain start vectors: ``start`` first, the classical designs, then seeded
        stable draws."""
        from tuner.engines.classical import ClassicalEngine

        rng = np.random.default_rng(self.seed)
        lo, hi = objective.lower, objective.upper
        out = []
        if self.start is not None:
            gains = {g: objective.fixed.get(g, 0.0) for g in GAINS}
            gains.update(self.start)
            out.append(np.clip(objective.free_vector(gains), lo, hi))
        rules = ClassicalEngine()
        for rule in ("amigo", "simc"):
            if len(out) >= self.starts:
                break
            try:
                gains, _ = rules.rule_gains(objective, rule)
            except ValueError:
                continue  # no model for the rule (it says why in its own engine)
            z0 = np.clip(objective.free_vector(gains), lo, hi)
            if np.all(np.isfinite(z0)) and not any(np.allclose(z0, o) for o in out):
                out.append(z0)
        while len(out) < self.starts:
            for _ in range(_START_DRAWS):
                z0 = rng.uniform(lo, hi)
                stab = np.asarray(model.stability(z0)).ravel()
                if stab.size == 0 or stab.min() > 0:
                    break
            out.append(z0)
        return out


def _faces(objective):
    """``(objective, lift)`` pairs to solve: the objective, and its ``ki = 0`` face.

    ``lift`` maps the face's free gains back to the objective's free gains.
    """
    faces = [(objective, lambda z: z)]
    if "ki" in objective.free and objective.bounds["ki"][0] == 0.0 and objective.dimension > 1:
        face = objective.with_fixed(ki=0.0)
        at = objective.free.index("ki")
        faces.append((face, lambda z: np.insert(np.asarray(z, dtype=float), at, 0.0)))
    return faces


# -- model building ----------------------------------------------------------


def _unsupported(s):
    """Names of the settings of ``s`` that have no smooth form here."""
    bad = []
    if s.w_max is not None:
        bad.append("w_max (saturation)")
    if s.accel_max is not None:
        bad.append("accel_max (rate limit)")
    if s.convention != "reference":
        bad.append(f"convention={s.convention!r}")
    return bad


def _check_objective(objective):
    problems = []
    for key, weight in objective.weights.items():
        if weight != 0 and key not in _SUPPORTED_METRICS:
            problems.append(f"weights.{key}")
    plants = _plants(objective)
    for sc, settings_list in plants:
        for s in settings_list:
            for item in _unsupported(s):
                entry = f"scenario {sc.name!r}: {item}"
                if entry not in problems:
                    problems.append(entry)
    if problems:
        raise ValueError("casadi engine: no smooth surrogate for " + ", ".join(problems)
                         + "; use another engine or drop these settings")
    return plants


def _plants(objective):
    """``(scenario, [settings per plant])`` for every scenario."""
    out = []
    for sc in objective.scenarios:
        plants = ([sc.settings] if objective.uncertainty is None
                  else objective.uncertainty.plants(sc.settings))
        out.append((sc, plants))
    return out


def _layout(s, tuned_filter=False):
    """State names of the symbolic loop for settings ``s``: the plant state, the
    error history, the running sum, the filter (the settings' or a tuned one), the lag
    and the delay line."""
    dyn = describe(s).dynamics
    names = [f"z{i}" for i in range(dyn.order)] + ["e1", "e2", "S"]
    if dyn.has_filter or tuned_filter:
        names.append("Df")
    if dyn.has_lag:
        names.append("wa")
    return names + [f"u{i + 1}" for i in range(dyn.delay)]


def _step_function(s, tuned_filter=False):
    """SX one-step map ``(state, gains, inputs) -> (state', w)`` of the loop
    :func:`tuner.loop.describe` gives for ``s`` (the simulator's); with ``tuned_filter``
    the filter coefficient is ``gains[7]``, else the settings'.

    ``inputs`` is the stencil row (9), the reference seen by the controller,
    the derivative-on-measurement correction and the disturbance of the step, then
    the reference, its derivative stencil and the measured disturbance (the fixed
    set-point weights and feedforward of ``s`` act on them).
    """
    dyn = describe(s).dynamics
    a, b, c_out = dyn.matrices()
    names = _layout(s, tuned_filter)
    state = ca.SX.sym("state", len(names))
    # kp, ki, kd, then 1 - b, 1 - c, kff, kdff, alpha (:func:`_structure_gains`)
    gains = ca.SX.sym("gains", 8)
    inp = ca.SX.sym("inputs", 15)
    v = {name: state[i] for i, name in enumerate(names)}
    kp, ki, kd = gains[0], gains[1], gains[2]
    c = [inp[i] for i in range(9)]
    seen, dref, dist = inp[9], inp[10], inp[11]
    ref, dr, dm = inp[12], inp[13], inp[14]
    z = [v[f"z{i}"] for i in range(dyn.order)]
    e1, e2 = v["e1"], v["e2"]
    e = seen - sum(c_out[i] * z[i] for i in range(dyn.order))
    s_new = v["S"] + c[0] * e + c[1] * e1 + c[2] * e2
    integ = s_new + c[3] * e + c[4] * e1 + c[5] * e2
    deriv = c[6] * e + c[7] * e1 + c[8] * e2 - dref
    # the 2-DOF weights and feedforward (the simulator's arithmetic)
    ep = e - gains[3] * ref
    deriv = deriv - gains[4] * dr
    new = {"e1": e, "e2": e1, "S": s_new}
    if "Df" in v:
        alpha = gains[7] if tuned_filter else dyn.alpha
        deriv = v["Df"] + alpha * (deriv - v["Df"])
        new["Df"] = deriv
    w = kp * ep + ki * integ + kd * deriv + gains[5] * ref + gains[6] * dm
    applied = w
    if "wa" in v:
        applied = v["wa"] + dyn.beta * (w - v["wa"])
        new["wa"] = applied
    u = applied + dist
    if dyn.delay:  # the input of step m - delay drives the plant
        new["u1"] = u
        for i in range(2, dyn.delay + 1):
            new[f"u{i}"] = v[f"u{i - 1}"]
        u = v[f"u{dyn.delay}"]
    for i in range(dyn.order):
        new[f"z{i}"] = sum(a[i, k] * z[k] for k in range(dyn.order)) + b[i] * u
    out = ca.vertcat(*[new[name] for name in names])
    return ca.Function("step", [state, gains, inp], [out, w])


def _inputs(s):
    """Numeric per-step inputs ``(15, N)`` and the metric reference ``(N + 1,)``.

    Taken from the loop's own :func:`~tuner.loop.loop_inputs`, so the
    surrogate sees the same reference, noise draw and disturbance.
    """
    n = s.steps
    li = loop_inputs(s)
    inputs = np.vstack([li.table[1:n + 1].T, li.seen[:n], li.dref[1:n + 1], li.dist[:n],
                        li.ref[:n], li.dr[1:n + 1], li.dm[:n]])
    return inputs, li.ref


def _entry(objective, z, name):
    """Parameter ``name``: its fixed value, or its entry of ``z``."""
    return objective.fixed[name] if name in objective.fixed else z[objective.free.index(name)]


def _full_gains(objective, z, sc=None):
    """Free gains ``z`` (casadi or numpy vector) -> 3-vector with the fixed ones; under a
    schedule on the operating point, scenario ``sc``'s interpolated gains (a fixed
    combination of the table's entries: linear in ``z``)."""
    if objective.schedule is None:
        return ca.vertcat(*(_entry(objective, z, g) for g in GAINS))
    sch = objective.schedule
    weights = [float(w) for w in interpolate(sch.breakpoints, np.eye(sch.size),
                                             sc.operating_point)]
    return ca.vertcat(*(sum(w * _entry(objective, z, parameter_name(g, i))
                            for i, w in enumerate(weights) if w != 0.0) for g in GAINS))


def _roughness(objective, z):
    """The schedule's smoothness term (:meth:`tuner.schedule.GainSchedule.roughness`)."""
    sch = objective.schedule
    if sch is None or sch.smoothness == 0:
        return 0.0
    values = [[_entry(objective, z, parameter_name(g, i)) for i in range(sch.size)]
              for g in GAINS]
    return sch.smoothness * sch.roughness(values, objective.bounds)


def _structure_gains(objective, z, s):
    """``(1 - b, 1 - c, kff, kdff, alpha)`` of scenario settings ``s``: tuned ones from
    ``z`` (the filter coefficient ``h/(tf + h)`` of a tuned ``tf``), the others the
    settings' (where fixed values live)."""
    def value(p, setting):
        return z[objective.free.index(p)] if p in objective.free else getattr(s, setting)

    # on the measurement the derivative input already has all of D(r); an unmeasured
    # disturbance is a zero input, whatever kdff
    cw = 0.0 if s.derivative_on == "measurement" else 1.0 - value("c", "derivative_weight")
    alpha = (s.h / (z[objective.free.index("tf")] + s.h) if "tf" in objective.free
             else describe(s).dynamics.alpha)
    return ca.vertcat(1.0 - value("b", "setpoint_weight"), cw, value("kff", "feedforward"),
                      value("kdff", "disturbance_feedforward"), alpha)


def _smooth_abs(a, eps):
    return ca.sqrt(a * a + eps * eps) - eps


def _soft_max(v, sharpness):
    """``log(sum exp(b*v))/b`` computed stably (the shift cancels in the derivative)."""
    bv = sharpness * v
    top = ca.mmax(bv)
    return (top + ca.log(ca.sum2(ca.exp(bv - top)))) / sharpness


def _plant_surrogate(s, objective, gains, sharpness, surrogate, band_softness):
    """Smooth surrogate cost (MX) of one plant of one scenario."""
    n = s.steps
    tuned = "tf" in objective.free
    step = _step_function(s, tuned)
    inputs, ref = _inputs(s)
    names = _layout(s, tuned)
    loop = describe(s)
    state0 = np.zeros(len(names))
    state0[:loop.z0.shape[0]] = loop.z0
    states, w = step.mapaccum("loop", n)(state0, gains, inputs)
    c_out = loop.dynamics.matrices()[2]
    y = c_out[0] * states[0, :]
    for i in range(1, c_out.shape[0]):
        y = y + c_out[i] * states[i, :]
    x = ca.horzcat(loop.x0, y)  # the output y_0 .. y_N (the robot's distance x)
    delta = ref[-1] - loop.x0
    size, sgn = step_scale(ref[-1], loop.x0), (1.0 if delta >= 0 else -1.0)
    eps = 1e-4 * size
    e = ca.DM(ref).T - x
    ae = _smooth_abs(e[:, :n], eps)
    tk = ca.DM(np.arange(n) * s.h).T
    h = s.h
    terms = {}
    weights = dict(objective.weights)
    if weights.get("overshoot", 0):
        lead = 100.0 * sgn * (x - ca.DM(ref).T) / size
        terms["overshoot"] = _soft_max(ca.horzcat(0.0, lead), sharpness)
    if weights.get("settling_time", 0):
        band_abs = s.band * size
        if surrogate == "itae":
            itae = h * ca.sum2(tk * ae)
            terms["settling_time"] = np.log(1.0 / s.band) * ca.sqrt(itae / size + 1e-12)
        else:
            ae_all = _smooth_abs(e, eps)
            outside = 1.0 / (1.0 + ca.exp(-(ae_all - band_abs) / (band_softness * band_abs)))
            tnext = ca.DM(np.arange(1, n + 2) * s.h).T
            terms["settling_time"] = _soft_max(ca.horzcat(0.0, tnext * outside), sharpness)
    if weights.get("steady_state_error", 0):
        terms["steady_state_error"] = _smooth_abs(e[0, n], eps)
    if weights.get("iae", 0):
        terms["iae"] = h * ca.sum2(ae)
    if weights.get("ise", 0):
        terms["ise"] = h * ca.sum2(e[:, :n] * e[:, :n])
    if weights.get("itae", 0):
        terms["itae"] = h * ca.sum2(tk * ae)
    aw = _smooth_abs(w, 1e-4)
    if weights.get("effort", 0) or objective.effort_weight:
        terms["effort"] = h * ca.sum2(aw)
    if weights.get("peak_w", 0):
        terms["peak_w"] = _soft_max(aw, sharpness)
    if weights.get("w_std", 0):
        mean = ca.sum2(w) / n
        terms["w_std"] = ca.sqrt(ca.sum2(w * w) / n - mean * mean + 1e-12)
    if weights.get("tracking", 0):
        gap = x[:, :n] - ca.DM(objective.target_response(s)[:n]).T
        terms["tracking"] = h * ca.sum2(gap * gap)
    cost = 0.0
    for key, value in terms.items():
        weight = weights.get(key, 0.0) + (objective.effort_weight if key == "effort" else 0.0)
        cost = cost + weight * value
    return cost


def _dynamics_key(s):
    return describe(s).dynamics


def _monodromy(s, drop_integral, tuned_filter=False):
    """SX ``gains -> M`` (``(gains, alpha) -> M`` with a tuned filter): product of the
    step Jacobians over one stencil period."""
    step = _step_function(s, tuned_filter)
    names = _layout(s, tuned_filter)
    state = ca.SX.sym("state", len(names))
    gains = ca.SX.sym("gains", 3)
    alpha = ca.SX.sym("alpha")
    # the weights and feedforward act on the inputs, zero here: no part of the loop
    full = ca.vertcat(gains, ca.DM.zeros(4), alpha if tuned_filter else 1.0)
    period = PERIOD.get(s.integral, 1)
    n = max(s.steps, 2 * period + 3)
    table = stencil_table(s.integral, s.derivative, n, s.h)
    mono = ca.SX.eye(len(names))
    for row in table[n - period + 1:]:
        # the map is affine in the state: its Jacobian is the one-step matrix
        inp = ca.DM(np.concatenate([row, np.zeros(6)]))
        new, _ = step(state, full, inp)
        mono = ca.mtimes(ca.jacobian(new, state), mono)
    mono = ca.substitute(mono, state, ca.DM.zeros(len(names)))
    if drop_integral:
        # ki = 0: the running sum never feeds back and only adds the eigenvalue 1
        keep = [i for i, name in enumerate(names) if name != "S"]
        mono = mono[keep, keep]
    if tuned_filter:
        return ca.Function("monodromy", [gains, alpha], [mono])
    return ca.Function("monodromy", [gains], [mono])


def _at(mono, gains, alpha):
    """The monodromy matrix at ``gains`` (and a tuned filter's ``alpha``)."""
    return mono(gains, alpha) if mono.n_in() == 2 else mono(gains)


def _char_poly(mat):
    """Coefficients ``a_0 .. a_n`` (ascending, monic) of ``det(zI - mat)``, Faddeev-LeVerrier."""
    n = mat.shape[0]
    coeff = [None] * (n + 1)
    coeff[n] = 1.0
    mk = ca.SX.zeros(n, n)
    eye = ca.SX.eye(n)
    for k in range(1, n + 1):
        mk = ca.mtimes(mat, mk) + coeff[n - k + 1] * eye
        coeff[n - k] = -ca.trace(ca.mtimes(mat, mk)) / k
    return coeff


def _schur_cohn(coeff, radius):
    """Schur-Cohn-Jury values: all ``>= 0`` iff every root has modulus ``<= radius``."""
    n = len(coeff) - 1
    a = [coeff[i] * radius ** i for i in range(n + 1)]
    out = []
    while n >= 1:
        # rescaling keeps every level O(1); the test is invariant to it
        norm = ca.sqrt(sum(ai * ai for ai in a) + 1e-300)
        a = [ai / norm for ai in a]
        # (a_n^2 - a_0^2)/(a_n^2 + a_0^2) in [-1, 1]: same sign as Jury's |a_0| < |a_n|,
        # but O(1) near the boundary where the raw difference is tiny
        lead, last = a[n] * a[n], a[0] * a[0]
        out.append((lead - last) / (lead + last + 1e-300))
        a = [a[n] * a[k + 1] - a[0] * a[n - 1 - k] for k in range(n)]
        n -= 1
    return out


def _constraint_values(objective, s, gains, mono, tighten, alpha=None):
    """Smooth forms ``>= 0`` of the objective's constraints for one plant's loop, each
    bound tightened by the relative amount ``tighten`` (a number or a symbol).

    On the loop's frequency grid (:mod:`tuner.frequency`), with ``1 + L`` affine in
    the gains: ``ms <= M`` is ``M^2 |1 + L|^2 - 1 >= 0`` and ``mt <= M`` is
    ``M^2 |1 + L|^2 - |L|^2 >= 0`` and ``mks <= M`` is ``M^2 |1 + L|^2 - |C|^2 >= 0`` at
    every grid frequency (exact on the grid);
    ``phase_margin >= phi`` is ``|1 + L|^2 + c (|L|^2 - 1)^2 >= 4 sin^2(phi/2)`` with
    ``c = _PM_AWAY``: exact at a gain crossover (``|L| = 1``), where it is the phase
    margin's own circle, and loose away from one (the plain circle condition would
    bound ``Ms`` near ``1/(2 sin(phi/2))`` everywhere); ``gain_margin >= g`` the exact lifted condition
    at the end point: the loop with gains ``g*(kp, ki, kd)`` is stable (Schur-Cohn
    on its monodromy matrix). Lower bounds on ``ms``/``mt`` and upper bounds on the
    margins have no smooth form here: they are priced in the verified cost only.
    With a tuned filter (``alpha`` given) ``C`` carries it on the derivative,
    ``alpha/(1 - (1 - alpha) q)``, ``q = exp(-j omega h)``, and is no longer affine.
    """
    out = []
    lti = [c for c in objective.constraints if c.frequency_domain and c.metric != "gain_margin"]
    if lti:
        from tuner.frequency import frequency_model
        from tuner.settings import make_settings

        model = frequency_model(s if alpha is None else make_settings(s, derivative_filter=0.0))
        p, b = model.grid_response
        keep = _design_grid(model.grid)
        p, b = p[keep], b[:, keep]
        if alpha is None:
            a_re, a_im = 1.0 + 0.0 * p.real, 0.0 * p.imag
            coef = (b * p[None, :]).T  # L = coef @ gains
            re = a_re + ca.mtimes(ca.DM(coef.real), gains)
            im = a_im + ca.mtimes(ca.DM(coef.imag), gains)
            c_re, c_im = ca.mtimes(ca.DM(b.T.real), gains), ca.mtimes(ca.DM(b.T.imag), gains)
        else:
            c_re, c_im = _filtered_controller(b, model.grid[keep] * model.h, gains, alpha)
            p_re, p_im = ca.DM(p.real), ca.DM(p.imag)
            re = 1.0 + p_re * c_re - p_im * c_im
            im = p_re * c_im + p_im * c_re
        one_l = re * re + im * im  # |1 + L|^2
        loop = (re - 1.0) * (re - 1.0) + im * im  # |L|^2
        control = c_re * c_re + c_im * c_im  # |C|^2
        for c in lti:
            if c.metric == "ms" and c.max is not None:
                top = c.max / (1.0 + tighten)
                out.append(top * top * one_l - 1.0)
            elif c.metric == "mt" and c.max is not None:
                top = c.max / (1.0 + tighten)
                out.append((top * top * one_l - loop) / (1.0 + loop))
            elif c.metric == "mks" and c.max is not None:
                top = c.max / (1.0 + tighten)
                out.append((top * top * one_l - control) / (top * top + control))
            elif c.metric == "phase_margin" and c.min is not None:
                # at a gain crossover (|L| = 1) |1 + L| = 2 sin(PM/2) exactly; away from one
                # the (|L|^2 - 1)^2 term lets the curve pass inside that circle
                radius = 2.0 * np.sin(np.radians(c.min) / 2.0) * (1.0 + tighten)
                away = _PM_AWAY * (loop - 1.0) * (loop - 1.0)
                out.append((one_l + away) / (radius * radius) - 1.0)
    for c in objective.constraints:
        if c.metric == "gain_margin" and c.min is not None:
            out.extend(_schur_cohn(_char_poly(_at(mono, c.min * (1.0 + tighten) * gains,
                                                  alpha)), 1.0))
    return [ca.vec(v) for v in out]


def _filtered_controller(b, wh, gains, alpha):
    """Real and imaginary parts of ``C = kp b0 + ki b1 + kd b2 alpha/(1 - (1 - alpha) q)``
    at ``q = exp(-j wh)`` (``wh``: the grid times h), ``b`` the unfiltered basis (3, m)."""
    cos, sin = ca.DM(np.cos(wh)), ca.DM(np.sin(wh))
    d_re, d_im = 1.0 - (1.0 - alpha) * cos, (1.0 - alpha) * sin  # 1 - (1 - alpha) q
    norm = d_re * d_re + d_im * d_im
    f_re, f_im = alpha * d_re / norm, -alpha * d_im / norm
    b_re, b_im = [ca.DM(row.real) for row in b], [ca.DM(row.imag) for row in b]
    kp, ki, kd = gains[0], gains[1], gains[2]
    c_re = kp * b_re[0] + ki * b_re[1] + kd * (b_re[2] * f_re - b_im[2] * f_im)
    c_im = kp * b_im[0] + ki * b_im[1] + kd * (b_re[2] * f_im + b_im[2] * f_re)
    return c_re, c_im


def _design_grid(grid, every=_GRID_STRIDE):
    """Indices of the frequency grid the constraints are imposed on: every ``every``-th
    point of the log-spaced part, and every point where the grid is denser (the plant's
    resonances). A peak between these points is found by the exact check of the answer,
    and the bounds are then tightened by the miss (``_TIGHTEN_ROUNDS``)."""
    ratio = grid[1:] / grid[:-1]
    dense = np.flatnonzero(ratio < 0.5 * np.median(ratio))
    keep = set(range(0, grid.shape[0], every)) | {grid.shape[0] - 1}
    keep |= set(dense) | set(dense + 1)
    return np.array(sorted(keep))


def _build_model(objective, sharpness, surrogate, band_softness, margin):
    plants = _check_objective(objective)
    d = objective.dimension
    z = ca.MX.sym("z", d)
    robust = "mean" if objective.uncertainty is None else objective.uncertainty.robust
    # aux_tight: where each epigraph variable is tight (the worst case it bounds)
    aux, aux_tight, epi, scen_exact, scen_smooth = [], [], [], [], []
    for sc, settings_list in plants:
        name, weight = sc.name, sc.weight
        gains = _full_gains(objective, z, sc)
        costs = [_plant_surrogate(s, objective,
                                  ca.vertcat(gains, _structure_gains(objective, z, s)),
                                  sharpness, surrogate, band_softness)
                 for s in settings_list]
        if robust == "worst" and len(costs) > 1:
            t_s = ca.MX.sym(f"t_{name}")
            aux.append(t_s)
            aux_tight.append(ca.mmax(ca.vertcat(*costs)))
            epi.extend(t_s - c for c in costs)
            scen_smooth.append(weight * t_s)
            scen_exact.append(weight * ca.mmax(ca.vertcat(*costs)))
        else:
            mean = sum(costs) / len(costs)
            scen_smooth.append(weight * mean)
            scen_exact.append(weight * mean)
    if objective.aggregate == "worst" and len(scen_smooth) > 1:
        t_all = ca.MX.sym("t_all")
        epi.extend(t_all - c for c in scen_smooth)
        total_smooth = t_all
        aux.append(t_all)
        aux_tight.append(ca.mmax(ca.vertcat(*scen_exact)))
        total_exact = ca.mmax(ca.vertcat(*scen_exact))
    else:
        total_smooth = sum(scen_smooth)
        total_exact = sum(scen_exact)
    total_smooth = total_smooth + _roughness(objective, z)
    total_exact = total_exact + _roughness(objective, z)
    t = ca.vertcat(*aux) if aux else ca.MX.zeros(0, 1)
    cost = ca.Function("surrogate", [z], [total_exact])
    nlp_cost = ca.Function("nlp_cost", [z, t], [total_smooth])
    epigraph = ca.Function("epigraph", [z, t], [ca.vertcat(*epi) if epi else ca.MX.zeros(0, 1)])
    aux_start = ca.Function("aux_start", [z], [ca.vertcat(*aux_tight) if aux_tight
                                                else ca.MX.zeros(0, 1)])

    kis = ("ki",) if objective.schedule is None else tuple(
        parameter_name("ki", i) for i in range(objective.schedule.size))
    drop = all(objective.fixed.get(k, None) == 0.0 for k in kis)
    seen, monos, stab = set(), [], []
    zs = ca.SX.sym("z", d)
    tau = ca.SX.sym("tighten")
    tuned = "tf" in objective.free
    for sc, settings_list in plants:
        gs = _full_gains(objective, zs, sc)
        for s in settings_list:
            key = (_dynamics_key(s), sc.operating_point)
            if key in seen:
                continue
            seen.add(key)
            mono = _monodromy(s, drop, tuned)
            monos.append(mono)
            alpha = _structure_gains(objective, zs, s)[4] if tuned else None
            stab.extend(_schur_cohn(_char_poly(_at(mono, gs, alpha)), 1.0 - margin))
            stab.extend(_constraint_values(objective, s, gs, mono, tau, alpha))
    tightened = ca.Function("tightened", [zs, tau], [ca.vertcat(*stab)])
    stability = ca.Function("stability", [zs], [tightened(zs, 0.0)])
    return SurrogateModel(cost=cost, nlp_cost=nlp_cost, epigraph=epigraph, n_aux=len(aux),
                          stability=stability, tightened=tightened, monodromy=tuple(monos),
                          aux_start=aux_start)
