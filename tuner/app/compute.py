"""What the page draws, computed by tuner's own functions (no Bokeh here).

:func:`prepare` states a :class:`~tuner.app.forms.Problem` as :func:`tuner.tune` would
(:func:`tuner.design.design_problem`: the loop, the derived bounds and horizon, the
classical start); :func:`evaluate` draws one gain triple: both responses by
:func:`tuner.simulate`, the margins by :func:`tuner.frequency.margins`, stability by
:func:`tuner.stability.spectral_radius`, the loop's frequency response; and
:func:`stability_map` decides a grid of two gains by :func:`tuner.stability.is_stable`.
"""

from dataclasses import dataclass

import numpy as np

from tuner.defaults import GAINS
from tuner.errors import InputError
from tuner.objective import CONSTRAINT_TOL

__all__ = ["METRICS", "SCENARIOS", "Setup", "View", "evaluate", "prepare", "stability_map",
           "violations"]

#: The two responses drawn: name -> (reference, input disturbance).
SCENARIOS = {"setpoint": (1.0, 0.0), "load": (0.0, 1.0)}
#: The metrics table: (key, label, unit).
METRICS = (
    ("setpoint.overshoot", "overshoot (set-point step)", "%"),
    ("setpoint.settling_time", "settling time (set-point, 2 %)", "s"),
    ("setpoint.iae", "IAE (set-point step)", ""),
    ("load.iae", "IAE (load step)", ""),
    ("load.settling_time", "settling time (load, 2 %)", "s"),
    ("gain_margin", "gain margin", ""),
    ("phase_margin", "phase margin", "deg"),
    ("crossover_frequency", "crossover frequency", "rad/s"),
    ("ms", "Ms", ""),
    ("mt", "Mt", ""),
    ("spectral_radius", "spectral radius", ""),
    ("stable", "stable", ""),
)
#: Frequencies of the drawn loop response (log-spaced to the Nyquist frequency).
_CURVE_POINTS = 600


@dataclass(frozen=True)
class Setup:
    """A problem stated for drawing and tuning.

    Attributes
    ----------
    problem : Problem
    scenarios : dict
        ``{"setpoint", "load"}`` -> :class:`~tuner.settings.SimulationSettings` (limit
        included).
    linear : SimulationSettings
        The tuned scenario without limits: margins, stability and the map.
    bounds : dict
        ``{gain: (low, high)}`` of the sliders: the derived or given bounds of the free
        gains, ``(0, 0)`` for the gains the structure holds at 0.
    map_bounds : dict
        Ranges of the map's axes (a held gain gets the PID's derived bound).
    free : tuple of str
    start : dict
        The first gains drawn: the AMIGO design, else SIMC, else a quarter into the
        bounds.
    derived : dict
        :func:`tuner.design.derive`'s scales and classical designs.
    model : FrequencyModel
    omega : ndarray
        Frequencies (rad/s) of the drawn loop response.
    """

    problem: object
    scenarios: dict
    linear: object
    bounds: dict
    map_bounds: dict
    free: tuple
    start: dict
    derived: dict
    model: object
    omega: np.ndarray


@dataclass(frozen=True)
class View:
    """One gain triple drawn.

    Attributes
    ----------
    gains : dict
    runs : dict
        Scenario name -> :class:`~tuner.simulator.SimulationResult`.
    loop : ndarray, complex
        ``L`` at ``Setup.omega``.
    margins : Margins or None
        ``None`` for an unstable loop (margins measure a stable loop's distance).
    metrics : dict
        Key of :data:`METRICS` -> value (``None`` where undefined).
    """

    gains: dict
    runs: dict
    loop: np.ndarray
    margins: object
    metrics: dict


def prepare(problem):
    """The :class:`Setup` of ``problem`` (raises :class:`~tuner.errors.InputError`).

    Examples
    --------
    >>> from tuner.app.forms import Problem
    >>> s = prepare(Problem({"tf": {"num": [1.0], "den": [1.0, 3.0, 3.0, 1.0]}}, "lag3",
    ...                     structure="PI", horizon=50.0))
    >>> s.free, s.bounds["kd"], sorted(s.scenarios)
    (('kp', 'ki'), (0.0, 0.0), ['load', 'setpoint'])
    """
    from tuner.design import STRUCTURES, derive_bounds, design_problem, design_start
    from tuner.frequency import frequency_grid, frequency_model
    from tuner.settings import make_settings

    args = problem.tune_arguments()
    plant, structure = args.pop("plant"), args.pop("structure")
    args["criterion"] = args.pop("objective")
    stated = design_problem(plant, structure, **args)
    base = stated.settings
    try:
        scenarios = {name: make_settings(base, ref=ref, disturbance=load, w_max=problem.w_max)
                     for name, (ref, load) in SCENARIOS.items()}
    except (TypeError, ValueError) as exc:
        raise InputError(str(exc)) from None
    held = STRUCTURES[structure]
    free = tuple(g for g in GAINS if g not in held)
    bounds = {g: (0.0, 0.0) if g in held else tuple(stated.bounds[g]) for g in GAINS}
    wide = derive_bounds(stated.derived, "PID")
    map_bounds = {g: wide[g] if g in held else bounds[g] for g in GAINS}
    start = design_start(stated.derived, stated.bounds)
    if start is None:
        start = {g: 0.0 if g in held else lo + 0.25 * (hi - lo) for g, (lo, hi) in bounds.items()}
    model = frequency_model(base)
    return Setup(problem=problem, scenarios=scenarios, linear=base, bounds=bounds,
                 map_bounds=map_bounds, free=free, start={g: float(start[g]) for g in GAINS},
                 derived=stated.derived, model=model,
                 omega=frequency_grid(base.h, _CURVE_POINTS))


def evaluate(setup, gains):
    """Draw one gain triple: responses, margins, stability, the loop's frequency response.

    Examples
    --------
    >>> from tuner.app.forms import Problem
    >>> s = prepare(Problem({"tf": {"num": [1.0], "den": [1.0, 3.0, 3.0, 1.0]}}, "lag3",
    ...                     structure="PI", horizon=50.0))
    >>> v = evaluate(s, {"kp": 0.6, "ki": 0.3, "kd": 0.0})
    >>> v.metrics["stable"], round(v.metrics["ms"], 3)
    (True, 1.387)
    """
    from tuner.frequency import margins
    from tuner.simulator import simulate
    from tuner.stability import spectral_radius

    kp, ki, kd = (float(gains[g]) for g in GAINS)
    runs = {name: simulate(kp, ki, kd, settings=s) for name, s in setup.scenarios.items()}
    rho = float(spectral_radius(kp, ki, kd, settings=setup.linear))
    stable = rho < 1.0
    m = margins(kp, ki, kd, settings=setup.linear) if stable else None
    loop = setup.model.loop(np.array([kp, ki, kd]), setup.omega)[0]
    metrics = {}
    for name, res in runs.items():
        for key in ("overshoot", "settling_time", "iae"):
            value = getattr(res.metrics, key)
            metrics[f"{name}.{key}"] = None if value is None or not np.isfinite(value) \
                else float(value)
    for key in ("gain_margin", "phase_margin", "crossover_frequency", "ms", "mt"):
        value = None if m is None else float(getattr(m, key))
        metrics[key] = value if value is not None and np.isfinite(value) else None
    metrics["spectral_radius"] = rho
    metrics["stable"] = stable
    return View(gains={"kp": kp, "ki": ki, "kd": kd}, runs=runs, loop=loop, margins=m,
                metrics=metrics)


def violations(problem, metrics):
    """The keys of ``metrics`` that break the problem's constraints (relative violation
    beyond :data:`tuner.objective.CONSTRAINT_TOL`, as the engines count it); an unstable
    loop breaks ``stable``.

    Examples
    --------
    >>> from tuner.app.forms import Problem
    >>> p = Problem({"tf": {"num": [1.0], "den": [1.0, 1.0]}}, "lag", ms=1.4, pm=45.0)
    >>> sorted(violations(p, {"ms": 1.5, "phase_margin": 50.0, "stable": True}))
    ['ms']
    """
    bad = set()
    if not metrics.get("stable"):
        bad.add("stable")
    for key, bound, side in (("ms", problem.ms, "max"), ("phase_margin", problem.pm, "min"),
                             ("gain_margin", problem.gm, "min"),
                             ("setpoint.overshoot", problem.overshoot, "max")):
        value = metrics.get(key)
        if bound is None:
            continue
        if value is None:
            # no crossing: an infinite margin meets every least margin
            if key in ("ms", "setpoint.overshoot") or not metrics.get("stable"):
                bad.add(key)
            continue
        excess = (value - bound) if side == "max" else (bound - value)
        if excess > CONSTRAINT_TOL * abs(bound):
            bad.add(key)
    return bad


def stability_map(setup, x_axis, y_axis, gains, n=100):
    """The exact stability of an ``n x n`` grid over two gains, the third at ``gains``.

    Returns
    -------
    x, y : ndarray
        Grid values over ``setup.map_bounds`` of each axis.
    stable : ndarray of bool, shape (n, n)
        ``stable[j, i]`` at ``(x[i], y[j])``.

    Examples
    --------
    >>> from tuner.app.forms import Problem
    >>> s = prepare(Problem({"tf": {"num": [1.0], "den": [1.0, 3.0, 3.0, 1.0]}}, "lag3",
    ...                     structure="PI", horizon=50.0))
    >>> x, y, ok = stability_map(s, "kp", "ki", {"kp": 0.6, "ki": 0.3, "kd": 0.0}, n=20)
    >>> ok.shape, bool(ok[0, 1]), bool(ok[-1, -1])
    ((20, 20), True, False)
    """
    from tuner.stability import is_stable

    if x_axis == y_axis or {x_axis, y_axis} - set(GAINS):
        raise InputError(f"map: two different gains of kp, ki, kd (got {x_axis}, {y_axis})")
    x = np.linspace(*setup.map_bounds[x_axis], n)
    y = np.linspace(*setup.map_bounds[y_axis], n)
    gx, gy = np.meshgrid(x, y)
    grid = {x_axis: gx.ravel(), y_axis: gy.ravel()}
    for g in GAINS:
        grid.setdefault(g, np.full(gx.size, float(gains[g])))
    stable = np.asarray(is_stable(grid["kp"], grid["ki"], grid["kd"], settings=setup.linear),
                        dtype=bool).reshape(n, n)
    return x, y, stable

