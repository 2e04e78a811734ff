"""Tune a plant in one call: :func:`tune` derives everything a study config states by hand.

``tune(plant, "PI", h=0.1)`` is tuner's ``pidtune``. From the plant alone it derives:

* **the scales** of the gains: the exact ultimate gain ``Ku`` and period ``Tu`` of the
  sampled P loop (:func:`tuner.engines.classical.ultimate_gain`; where the P loop is
  never stable, ``1/|P|`` and the period at the plant's phase crossover instead);
* **the classical designs**: AMIGO (Åström and Hägglund, for ``Ms`` about 1.4) and
  SIMC (Skogestad) on the plant's half-rule model, where it has one;
* **the bounds** of the free gains: ``kp <= Ku``, ``ki <= 2 Ku/Tu``, ``kd <= 0.3 Ku Tu``,
  raised to twice a classical design's gain where that is larger; an answer on an upper
  bound raises it fourfold and tunes again (at most :data:`EXPANSIONS` times);
* **the horizon**: ``40 Tu`` (at least 200 steps); where the answer's IAE still grows
  by more than :data:`TAIL_TOL` when the horizon doubles, it doubles and tunes again.

The criterion is the IAE ``h*sum |e_k|`` of one scenario: ``"load"`` (the loop at
rest, a unit step load at the plant input from ``t = 0``) or ``"setpoint"`` (a unit
set-point step), under the stated robustness bounds (``ms``, default 1.4, AMIGO's;
``pm``, ``gm``; ``overshoot`` for the set-point step). The loop is the plant in
consistent mode (``dt_kin = h``) with a time-invariant integral rule (trapezoid by
default), so that ``Ms``, ``Mt`` and the phase margin are defined.

The engine is ``auto`` by default (:mod:`tuner.engines.auto`); any engine of
:data:`tuner.engines.ENGINES` that needs no log can be named.
"""

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from tuner._checks import check_number
from tuner.defaults import BOUND_FACTORS, GAINS
from tuner.errors import InputError
from tuner.plant import PlantError, as_plant

__all__ = ["CRITERIA", "DEFAULT_MS", "Design", "DesignError", "EXPANSIONS", "NOT_FOR_PLANTS",
           "STRUCTURES", "STRUCTURE_TUNES", "TAIL_TOL", "derive", "derive_bounds",
           "design_problem", "design_start", "tune"]

#: Structure -> the gains it holds at 0. The 2-DOF (``2``) and filtered (``F``) forms
#: hold what their one-degree-of-freedom form holds (:data:`STRUCTURE_TUNES`).
STRUCTURES = {"P": ("ki", "kd"), "PI": ("kd",), "PD": ("ki",), "PID": (),
              "PI2": ("kd",), "PID2": (), "PIDF": (), "PIDF2": ()}
#: Structure -> the structure parameters it tunes besides its gains: the derivative
#: filter ``tf`` with the gains, the set-point weights ``b`` (and ``c``) after them, on
#: the set-point step (the feedback is tuned for the criterion, the weights for the
#: set-point response: they do not change the loop).
STRUCTURE_TUNES = {"PI2": ("b",), "PID2": ("b", "c"), "PIDF": ("tf",), "PIDF2": ("tf", "b", "c")}
#: The filter's derived upper bound, as a fraction of the ultimate period Tu.
_TF_BOUND = 0.1
#: What the IAE is measured on.
CRITERIA = ("load", "setpoint")
#: The default robustness bound (AMIGO's design point).
DEFAULT_MS = 1.4
#: Upper bounds raised at most this many times when an answer lies on one.
EXPANSIONS = 4
#: An answer's IAE may grow by at most this fraction when the horizon doubles.
TAIL_TOL = 1e-4
#: Horizon in ultimate periods, the fewest steps, and the most it is extended to.
_HORIZON_PERIODS = 40.0
_MIN_STEPS = 200
_MAX_STEPS = 1_000_000
#: A gain within this fraction of its range of an upper bound sits on it.
_ON_BOUND = 1e-3
#: Engines that need more than a plant (a log).
NOT_FOR_PLANTS = ("vrft",)


class DesignError(InputError):
    """A design problem without an answer (no stabilising controller of the structure,
    an error that never vanishes); the command line exits with status 2."""


@dataclass(frozen=True)
class Design:
    """A tuned controller for one plant, with everything it was derived from.

    Attributes
    ----------
    gains : dict
        ``{"kp", "ki", "kd"}``.
    iae : float
        The criterion: ``h*sum |e_k|`` of the scenario over the horizon.
    ms, mt, mks, gain_margin, phase_margin, crossover_frequency : float
        Robustness of the tuned loop (:mod:`tuner.frequency`; ``mks`` the noise gain
        ``max|C/(1 + L)|``; the gain margin is the exact one of
        :func:`tuner.stability.gain_margin`); ``inf`` where no crossing.
    settling_time : float or None
        2 % settling time of the scenario's response (of a unit step; ``None`` if never).
    stable, feasible : bool
    engine : str
    status, message : str
        The engine's :class:`~tuner.result.TuneResult` status and message.
    bounds : dict
        The bounds the answer was found in, ``{gain: [low, high]}`` (free gains).
    derived : dict
        What the plant gave: ``ku``, ``tu`` (s), ``scale_source``, the classical designs
        ``amigo`` and ``simc`` (gains or ``None`` with the reason), ``expansions``.
    structure, criterion : str
    constraints : dict
        ``{metric: {"min"|"max": value}}``.
    h, horizon : float
        Controller step and simulated time (s).
    settled : bool
        Doubling the horizon changes the IAE by less than :data:`TAIL_TOL`.
    wall_time_s : float
    settings : SimulationSettings
        The criterion's scenario (plant, rules, ``h``, horizon).
    result : TuneResult
        The engine's full result (on the last objective).
    """

    gains: dict
    iae: float
    ms: float
    mt: float
    mks: float
    gain_margin: float
    phase_margin: float
    crossover_frequency: float
    settling_time: float | None
    stable: bool
    feasible: bool
    engine: str
    status: str
    message: str
    bounds: dict
    derived: dict
    structure: str
    criterion: str
    constraints: dict
    h: float
    horizon: float
    settled: bool
    wall_time_s: float
    settings: object = field(repr=False)
    result: object = field(repr=False)

    def to_dict(self):
        """Plain dict (what ``tuner tune --json`` prints)."""
        out = {k: getattr(self, k) for k in (
            "gains", "iae", "ms", "mt", "mks", "gain_margin", "phase_margin", "crossover_frequency",
            "settling_time", "stable", "feasible", "engine", "status", "message", "bounds",
            "wall_time_s", "structure", "criterion", "constraints", "h", "horizon", "settled",
            "derived")}
        out["evaluations"] = self.result.evaluations
        out["plant"] = self.settings.plant.to_config()
        out["rules"] = {"integral": self.settings.integral, "derivative": self.settings.derivative}
        return out


@dataclass(frozen=True)
class _Problem:
    settings: Any
    objective: Any
    derived: dict
    bounds: dict


def design_problem(plant: Any, structure: str = "PID", *, h: float | None = None,
                   ms: float | None = DEFAULT_MS, pm: float | None = None,
                   gm: float | None = None, mks: float | None = None, criterion: str = "load",
                   overshoot: float | None = None, integral: str = "trapezoid",
                   derivative: str = "backward2",
                   bounds: Mapping[str, tuple[float, float]] | None = None,
                   horizon: float | None = None) -> "_Problem":
    """The settings, objective and derived quantities :func:`tune` starts from.

    Parameters are those of :func:`tune`. Returns an object with ``settings``,
    ``objective``, ``derived`` (scales and classical designs) and ``bounds``.
    """
    from tuner.settings import make_settings

    if structure not in STRUCTURES:
        raise InputError(f"structure: unknown {structure!r}; expected one of "
                         f"{', '.join(STRUCTURES)}")
    if criterion not in CRITERIA:
        raise InputError(f"objective: unknown {criterion!r}; expected one of {', '.join(CRITERIA)}")
    p = as_plant(plant)
    if p is None:
        raise InputError("plant: needed (a python-control system, a tuner.Plant or a mapping)")
    h = _step(p, h)
    # a 2-DOF design bounds the overshoot in its second stage, the set-point weights'
    two_dof = any(p in ("b", "c") for p in STRUCTURE_TUNES.get(structure, ()))
    constraints = _constraints(ms, pm, gm, mks, None if two_dof and criterion == "load"
                               else overshoot, criterion)
    scenario = ({"ref": 0.0, "disturbance": 1.0} if criterion == "load" else {"ref": 1.0})
    base: dict[str, Any] = dict(plant=p, h=h, dt_kin=h, integral=integral, derivative=derivative,
                                **scenario)
    try:
        probe = make_settings(horizon=_MIN_STEPS * h, **base)
        from tuner.loop import describe

        describe(probe)
    except PlantError as exc:
        msg = str(exc)
        if "whole number of plant steps" in msg:
            raise InputError(f"--h: {h:g} s does not divide the plant's delay {p.delay:g} s "
                             f"({msg})") from None
        raise InputError(msg) from None
    except (TypeError, ValueError) as exc:
        raise InputError(str(exc)) from None
    derived = derive(probe, structure)
    if horizon is None:
        steps = max(_MIN_STEPS, math.ceil(_HORIZON_PERIODS * derived["tu"] / h))
        horizon = steps * h
    else:
        check_number("horizon", horizon, positive=True, error=InputError)
    try:
        settings = make_settings(horizon=horizon, **base)
    except (TypeError, ValueError) as exc:
        raise InputError(f"horizon: {exc}") from None
    _check_error_vanishes(settings, structure, criterion)
    given = dict(bounds or {})
    for g in given:
        if g not in GAINS + ("tf",):
            raise InputError(f"bounds.{g}: unknown gain; expected kp, ki, kd or tf")
        if g == "tf" and "tf" not in STRUCTURE_TUNES.get(structure, ()):
            raise InputError(f"bounds.tf: structure {structure} does not tune the filter "
                             "(PIDF and PIDF2 do)")
    box = derive_bounds(derived, structure)
    box.update({g: (float(b[0]), float(b[1])) for g, b in given.items()})
    derived["given_bounds"] = sorted(given)
    return _Problem(settings=settings, objective=_objective(settings, structure, box, constraints),
                    derived=derived, bounds=box)


def derive_bounds(derived: Mapping[str, Any], structure: str,
                  tune: Sequence[str] | None = None) -> dict[str, tuple[float, float]]:
    """Box bounds of the free gains from the plant's scales and classical designs.

    ``kp <= Ku``, ``ki <= 2 Ku/Tu``, ``kd <= 0.3 Ku Tu`` (module docstring), each raised
    to twice the largest classical design's gain, and a tuned filter ``tf <= 0.1 Tu``;
    lower bounds 0.

    Parameters
    ----------
    derived : dict
        ``ku``, ``tu`` and the designs ``amigo``, ``simc`` (gain dicts or ``None``).
    structure : str
    tune : sequence of str, optional
        The structure parameters tuned besides the gains (default: the structure's,
        :data:`STRUCTURE_TUNES`); ``tf`` among them gets its bound.

    Returns
    -------
    dict
        ``{gain: (0, high)}`` for the free gains.
    """
    ku, tu = derived["ku"], derived["tu"]
    scale = {"kp": ku, "ki": ku / tu, "kd": ku * tu}
    out = {}
    for g in GAINS:
        if g in STRUCTURES[structure]:
            continue
        hi = BOUND_FACTORS[g] * scale[g]
        for name in ("amigo", "simc"):
            gains = derived.get(name)
            if isinstance(gains, dict):
                hi = max(hi, 2.0 * gains[g])
        out[g] = (0.0, float(hi))
    if "tf" in (STRUCTURE_TUNES.get(structure, ()) if tune is None else tune):
        out["tf"] = (0.0, float(_TF_BOUND * tu))
    return out


def tune(plant: Any, structure: str = "PID", *, h: float | None = None,
         ms: float | None = DEFAULT_MS, pm: float | None = None, gm: float | None = None,
         mks: float | None = None, objective: str = "load", overshoot: float | None = None,
         engine: str = "auto", integral: str = "trapezoid", derivative: str = "backward2",
         bounds: Mapping[str, tuple[float, float]] | None = None,
         start: Mapping[str, float] | None = None, horizon: float | None = None, seed: int = 0,
         engine_settings: Mapping[str, Any] | None = None,
         progress: Callable[[int, float], None] | None = None) -> Design:
    """Tune a PID for ``plant``: no bounds, start or horizon needed (module docstring).

    Parameters
    ----------
    plant : control.TransferFunction, control.StateSpace, Plant or mapping
        Any plant tuner accepts (:mod:`tuner.plant`), delay included.
    structure : {"P", "PI", "PD", "PID"}
    h : float, optional
        Controller step (s), also the plant step (``dt_kin = h``); required for a
        continuous plant, a discrete plant's own ``dt`` by default. It must divide the
        plant's delay.
    ms : float or None
        Bound on the peak sensitivity ``max|1/(1 + L)|`` (> 1); ``None`` for none.
    pm : float, optional
        Least phase margin (degrees).
    gm : float, optional
        Least (exact) gain margin (> 1).
    mks : float, optional
        Largest noise gain ``max|C/(1 + L)|`` (the command's response to measurement
        noise; pidtune's ``Mks``).
    objective : {"load", "setpoint"}
        The criterion's scenario: a unit step load at the plant input, or a unit
        set-point step.
    overshoot : float, optional
        Largest overshoot (%) of the set-point step (``objective="setpoint"``).
    engine : str
        ``"auto"`` (default) or another engine of :data:`tuner.engines.ENGINES`.
    integral, derivative : str
        The controller's rules (:mod:`tuner.numerics`); the integral rule must be
        time-invariant (``trapezoid``, ``rectangle``) for ``ms`` and ``pm``.
    bounds : dict, optional
        ``{gain: (low, high)}`` overriding derived bounds (those are never raised).
    start : dict, optional
        Start gains of the engine (default: the AMIGO design, else SIMC, when inside
        the bounds).
    horizon : float, optional
        Simulated time (s); default derived (then never extended).
    seed : int
    engine_settings : dict, optional
        More settings of the engine (its ``Settings``), e.g. ``{"samples": 2048}``.
    progress : callable, optional
        ``progress(evaluations, best_cost)`` as the engine runs.

    Returns
    -------
    Design

    Raises
    ------
    InputError
        Bad input (the message names the argument); :class:`DesignError` when no
        controller of the structure stabilises the plant in the bounds, or the
        error of the criterion never vanishes (P or PD for a load, say).

    Examples
    --------
    >>> import control
    >>> d = tune(control.tf([1.0], [1.0, 3.0, 3.0, 1.0]), "PI", h=0.1)
    >>> d.status, d.feasible, d.ms <= 1.4 + 1e-9
    ('ok', True, True)
    """
    from tuner.engines import ENGINES, make_engine

    t0 = time.perf_counter()
    if engine not in ENGINES or engine in NOT_FOR_PLANTS:
        usable = [e for e in ENGINES if e not in NOT_FOR_PLANTS]
        raise InputError(f"engine: {engine!r} cannot tune a plant; expected one of "
                         f"{', '.join(usable)}")
    problem = design_problem(plant, structure, h=h, ms=ms, pm=pm, gm=gm, mks=mks,
                             criterion=objective,
                             overshoot=overshoot, integral=integral, derivative=derivative,
                             bounds=bounds, horizon=horizon)
    settings, box, derived = problem.settings, dict(problem.bounds), problem.derived
    given = set(derived["given_bounds"])
    first = start if start is not None else design_start(derived, box)
    extra = dict(engine_settings or {})
    expansions, res, obj = 0, None, problem.objective
    grow = horizon is None
    while True:
        obj = _objective(settings, structure, box, problem.objective.constraints)
        begin = first if res is None else res.gains
        try:
            eng = make_engine(engine, seed=seed, **({"start": _inside(begin, box)} | extra))
        except (TypeError, ValueError) as exc:
            raise InputError(f"engine_settings: {exc}") from None
        res = eng.tune(obj, progress=progress)
        if not res.gains:
            break
        hit = [g for g in obj.free if g not in given and
               res.gains[g] >= box[g][1] - _ON_BOUND * (box[g][1] - box[g][0])]
        if hit and expansions < EXPANSIONS:
            for g in hit:
                box[g] = (box[g][0], 4.0 * box[g][1])
            expansions += 1
            continue
        if (grow and res.stable and res.feasible and settings.steps < _MAX_STEPS
                and _tail(res.gains, settings) > TAIL_TOL):
            settings = replace(settings, horizon=2.0 * settings.horizon)
            continue
        break
    derived["expansions"] = expansions
    if not res.gains or not res.stable:
        raise DesignError(_unstabilisable(obj, settings, structure, box))
    if not res.feasible:
        raise DesignError(_unreachable(obj, settings, structure, seed))
    weights = [p for p in STRUCTURE_TUNES.get(structure, ()) if p in ("b", "c")]
    if weights:
        res = _tune_weights(res, settings, weights, overshoot, engine, seed, derived)
    return _design(res, obj, settings, box, derived, structure, objective,
                   _tail(res.gains, settings) <= TAIL_TOL, time.perf_counter() - t0)


def _tune_weights(res, settings, weights, overshoot, engine, seed, derived):
    """Second stage of a 2-DOF design: the set-point weights for the set-point step
    (IAE, with the overshoot bound if given), the feedback of ``res`` held; returns
    ``res`` with the weights in its gains and the stage recorded in ``derived``."""
    from tuner.engines import ENGINES, make_engine
    from tuner.objective import Constraint, Objective, Scenario
    from tuner.simulator import simulate

    step = replace(settings, ref=1.0, disturbance=0.0)
    fixed = {k: v for k, v in res.gains.items() if k not in weights}
    constraints = [] if overshoot is None else [Constraint("overshoot", max=float(overshoot))]
    obj = Objective([Scenario("setpoint", step)], weights={"iae": 1.0}, fixed=fixed,
                    tune=tuple(weights), constraints=constraints)
    # an engine that tunes the gains only would hold the weights: the auto engine then
    tunes = getattr(ENGINES[engine].tune, "tunes", weights)
    name = engine if all(p in tunes for p in weights) else "auto"
    out = make_engine(name, seed=seed).tune(obj)
    one_dof = simulate(fixed["kp"], fixed["ki"], fixed["kd"], settings=step,
                       tf=fixed.get("tf")).metrics
    derived["setpoint"] = {
        "engine": name, "status": out.status, "message": out.message,
        "iae": float(out.metrics["setpoint"]["iae"]),
        "overshoot": float(out.metrics["setpoint"]["overshoot"]),
        "one_dof_iae": float(one_dof.iae), "one_dof_overshoot": float(one_dof.overshoot)}
    status = res.status if out.status == "ok" else out.status
    return replace(res, gains={**res.gains, **{p: out.gains[p] for p in weights}}, status=status,
                   message=f"{res.message}; weights: {out.status}" if res.message else
                   f"weights: {out.status}")


# -- helpers --------------------------------------------------------------------------

def _step(plant, h):
    if h is None:
        if plant.continuous:
            raise InputError("--h: required for a continuous plant (the controller step, s)")
        return float(plant.dt)
    check_number("--h", h, positive=True, error=InputError)
    if not plant.continuous and abs(plant.dt - h) > 1e-9 * h:
        raise InputError(f"--h: {h:g} s differs from the discrete plant's dt {plant.dt:g} s")
    return float(h)


#: ``flag: (metric, side, lowest allowed value or None, why)`` of tune's robustness bounds.
_BOUNDS = {
    "--ms": ("ms", "max", 1.0, "every loop has max|S| >= 1"),
    "--pm": ("phase_margin", "min", None, ""),
    "--gm": ("gain_margin", "min", 1.0, "a gain margin is a factor"),
    "--mks": ("mks", "max", None, ""),
    "--overshoot": ("overshoot", "max", None, ""),
}


def _constraints(ms, pm, gm, mks, overshoot, criterion):
    if overshoot is not None and criterion != "setpoint":
        raise InputError("--overshoot: bounds the set-point step; use --objective setpoint")
    if pm is not None and isinstance(pm, (int, float)) and pm >= 90.0:
        raise InputError(f"--pm: must be < 90 degrees (got {pm:g})")
    out = {}
    for flag, value in zip(_BOUNDS, (ms, pm, gm, mks, overshoot)):
        if value is None:
            continue
        metric, side, floor, why = _BOUNDS[flag]
        check_number(flag, value, positive=True, error=InputError)
        if floor is not None and not value > floor:
            raise InputError(f"{flag}: must be > {floor:g} (got {value:g}); {why}")
        out[metric] = {side: float(value)}
    return out


def _objective(settings, structure, box, constraints):
    from tuner.objective import Objective, Scenario

    name = "load" if settings.disturbance else "setpoint"
    try:
        return Objective([Scenario(name, settings)], weights={"iae": 1.0},
                         fixed={g: 0.0 for g in STRUCTURES[structure]}, bounds=box,
                         tune=("tf",) if "tf" in STRUCTURE_TUNES.get(structure, ()) else (),
                         constraints=constraints)
    except (TypeError, ValueError) as exc:
        raise InputError(str(exc)) from None


def derive(settings: Any, structure: str) -> dict[str, Any]:
    """What the plant gives (module docstring): ``ku``, ``tu``, ``scale_source`` and the
    classical designs ``amigo`` and ``simc`` of the structure (gain dicts, or ``None``
    with ``<name>_unavailable`` saying why), for the loop of ``settings``."""
    from tuner.engines.classical import ClassicalEngine, ultimate_gain

    out: dict[str, Any] = {}
    try:
        ku, tu = ultimate_gain(settings)
        out.update(ku=ku, tu=tu, scale_source="ultimate gain and period of the sampled P loop")
    except ValueError as exc:
        ku, tu = _crossover_scales(settings)
        out.update(ku=ku, tu=tu, scale_source=f"the plant's phase crossover ({exc})")
    fixed = {g: 0.0 for g in STRUCTURES[structure]}
    from tuner.objective import Objective, Scenario

    probe = Objective([Scenario("probe", settings)], weights={"iae": 1.0}, fixed=fixed,
                      bounds={g: (0.0, 1.0) for g in GAINS})
    rules = ClassicalEngine()
    for name in ("amigo", "simc"):
        try:
            gains, _ = rules.rule_gains(probe, name)
            out[name] = gains if all(math.isfinite(v) and v >= 0 for v in gains.values()) else None
        except ValueError as exc:
            out[name] = None
            out[f"{name}_unavailable"] = str(exc)
    return out


def _crossover_scales(settings):
    """``1/|P|`` and the period where the sampled plant's phase has turned by 180
    degrees (at the Nyquist frequency if it never does)."""
    from tuner.frequency import frequency_grid, frequency_model

    model = frequency_model(settings)
    omega = frequency_grid(settings.h, 4000)
    p = model.plant(omega)
    phase = np.unwrap(np.angle(p))
    cross = np.flatnonzero(phase <= phase[0] - np.pi)
    i = cross[0] if cross.size else omega.size - 1
    return float(1.0 / abs(p[i])), float(2.0 * np.pi / omega[i])


def _check_error_vanishes(settings, structure, criterion):
    """Refuse a structure whose error the criterion's step leaves for ever (the IAE
    would grow with the horizon)."""
    if "ki" not in STRUCTURES[structure]:
        return
    from tuner.loop import describe

    a, b, c = describe(settings).dynamics.matrices()
    n = b.shape[0]
    integrating = abs(np.linalg.det(np.eye(n) - a)) < 1e-12 * max(1.0, np.abs(a).max()) ** n
    if criterion == "load":
        raise DesignError(f"structure: a {structure} controller (no integral action) leaves a "
                          "steady error after a load step, so its IAE grows with the horizon; "
                          "use PI or PID")
    if not integrating:
        raise DesignError(f"structure: a {structure} controller leaves a steady error after a "
                          "set-point step on a plant without an integrator, so its IAE grows "
                          "with the horizon; use PI or PID")


def design_start(derived: Mapping[str, Any],
                 box: Mapping[str, tuple[float, float]]) -> dict[str, float] | None:
    """The first classical design (AMIGO, then SIMC) inside ``box``, or ``None``."""
    for name in ("amigo", "simc"):
        gains = derived.get(name)
        if isinstance(gains, dict) and all(lo <= gains[g] <= hi for g, (lo, hi) in box.items()
                                           if g in GAINS):
            return gains
    return None


def _inside(gains, box):
    if gains is None:
        return None
    # an engine starts from gains; a tuned filter starts where the engine puts it
    return {g: float(np.clip(v, *box[g])) if g in box else 0.0 for g, v in gains.items()
            if g in GAINS}


def _tail(gains, settings):
    """Relative growth of the IAE when the horizon doubles."""
    from tuner.simulator import simulate

    kp, ki, kd = (gains[g] for g in GAINS)
    tf = gains.get("tf")
    now = simulate(kp, ki, kd, settings=settings, tf=tf).metrics.iae
    longer = simulate(kp, ki, kd, settings=replace(settings, horizon=2.0 * settings.horizon),
                      tf=tf)
    later = longer.metrics.iae
    if not (math.isfinite(now) and math.isfinite(later)) or later == 0:
        return math.inf if later != 0 else 0.0
    return (later - now) / later


def _unstabilisable(objective, settings, structure, box):
    """The message of a structure that stabilises nothing in the bounds, with the
    smallest spectral radius a search finds."""
    from scipy.optimize import minimize
    from scipy.stats import qmc

    from tuner.stability import spectral_radius

    lo, hi = objective.lower, objective.upper
    z = lo + qmc.Sobol(objective.dimension, seed=0).random(4096) * (hi - lo)

    def rho(zz):
        kp, ki, kd = objective.full(zz)
        return np.asarray(spectral_radius(kp, ki, kd, settings=settings), dtype=float).ravel()

    values = rho(z)
    i = int(np.argmin(values))
    res = minimize(lambda v: float(rho(np.clip(v, lo, hi)[None, :])[0]), z[i],
                   method="Nelder-Mead", options={"maxfev": 400})
    best = min(float(values[i]), float(res.fun))
    where = ", ".join(f"{g} {a:g}..{b:g}" for g, (a, b) in box.items())
    return (f"plant: no {structure} controller with {where} stabilises it (exact test); the "
            f"smallest spectral radius found is {best:.6g} (>= 1 is unstable)")


def _unreachable(objective, settings, structure, seed):
    """The message of constraints no gains of the structure meet in the bounds, with
    the best that is reachable (each constrained margin optimised alone)."""
    from tuner.engines import make_engine
    from tuner.objective import Objective, Scenario

    best = []
    for c in objective.constraints:
        if c.metric not in ("ms", "mt") or c.max is None:
            continue  # the peaks can be minimised directly; others are reported as violated
        alone = Objective([Scenario("margin", settings)], weights={c.metric: 1.0},
                          fixed=objective.fixed, bounds=objective.bounds)
        res = make_engine("auto", seed=seed, polish=2).tune(alone)
        value = res.metrics["margin"].get(c.metric)
        if res.stable and value is not None:
            where = ", ".join(f"{g} {res.gains[g]:.4g}" for g in objective.free)
            best.append(f"the smallest {c.metric} of a stable {structure} loop is {value:.4g} "
                        f"(at {where})")
    bounds = ", ".join(f"{c.metric} {'<=' if c.max is not None else '>='} "
                       f"{c.max if c.max is not None else c.min:g}" for c in objective.constraints)
    return (f"constraints: no {structure} controller meets {bounds} for this plant"
            + (f"; {'; '.join(best)}" if best else "") + "; relax them or change the structure")


def _design(res, obj, settings, box, derived, structure, criterion, settled, wall):
    from tuner.frequency import margins
    from tuner.stability import gain_margin

    g = res.gains
    scenario = obj.scenarios[0].name
    m = res.metrics[scenario]
    tf = g.get("tf")
    freq = margins(g["kp"], g["ki"], g["kd"], settings=settings, tf=tf)
    gm = float(gain_margin(g["kp"], g["ki"], g["kd"], settings=settings, tf=tf))
    return Design(gains=dict(g), iae=float(m["iae"]), ms=float(freq.ms), mt=float(freq.mt),
                  mks=float(freq.mks),
                  gain_margin=gm, phase_margin=float(freq.phase_margin),
                  crossover_frequency=float(freq.crossover_frequency),
                  settling_time=m["settling_time"], stable=res.stable, feasible=res.feasible,
                  engine=res.engine, status=res.status, message=res.message,
                  bounds={k: [float(a), float(b)] for k, (a, b) in box.items()},
                  derived=derived, structure=structure, criterion=criterion,
                  constraints={c.metric: {k: v for k, v in (("min", c.min), ("max", c.max))
                                          if v is not None} for c in obj.constraints},
                  h=settings.h, horizon=settings.horizon, settled=bool(settled),
                  wall_time_s=wall, settings=settings, result=res)
