"""The closed loop as an objective: gains -> one finite cost, evaluated in batch.

An :class:`Objective` holds one or more named scenarios (each a full
:class:`~tuner.settings.SimulationSettings`), metric weights, box bounds on the
gains and the gains held fixed (that is how P, PI and PD are expressed). Its
cost for a gain triple is

    cost = aggregate over scenarios of  sum_metric weight[metric] * metric
           (+ effort_weight * effort + saturation_weight * saturation)

with ``aggregate`` the weighted sum or the worst case over scenarios. Under
parameter uncertainty each scenario is simulated for several sampled plants
(wheel radius ``r``, kinematic step ``dt_kin``, motor lag ``motor_tau``) and its
cost is the mean or the worst over the samples.

Failure is priced, never NaN:

* a settling time that is never reached counts as the horizon (the least it
  could be);
* a gain triple that is unstable by the exact test (see :mod:`tuner.stability`; about
  the set-point where the loop saturates, :func:`tuner.stability.small_signal`) or whose
  simulation diverged costs
  ``UNSTABLE_PENALTY * (1 + excess)``, ``excess`` being how far the spectral
  radius exceeds 1 (0 where only the simulation is available), so that
  optimisers still see which way is back;
* any remaining non-finite metric costs ``UNSTABLE_PENALTY``.

Model-reference tuning: with a ``target`` (:class:`tuner.target.Target`, a
reference model or a sampled response) the ``tracking`` metric
``h*sum_k (x_k - x_target_k)^2`` (:func:`tuner.metrics.tracking_error`) can be
weighted, ``weights={"tracking": 1.0}``; each scenario's target is the model's
response to that scenario's reference (or the samples), computed once.

Frequency-domain metrics (:mod:`tuner.frequency`: ``gain_margin``,
``phase_margin``, ``ms``, ``mt``) can be constrained,
``constraints={"ms": {"max": 1.4}, "phase_margin": {"min": 45}}``, and ``ms`` and
``mt`` weighted. They are properties of each scenario's linear loop (saturation
and rate limits left out); ``phase_margin``, ``ms`` and ``mt`` need a
time-invariant loop (integral rule trapezoid or rectangle), the gain margin is
the exact one of :func:`tuner.stability.gain_margin` for every linear loop. A
violated constraint adds ``CONSTRAINT_PENALTY`` times its relative violation
(``(ms - max)/max``, ``(min - pm)/min``, summed over constraints and scenarios;
below ``CONSTRAINT_TOL`` it counts as satisfied) to the cost, so that every
engine sees infeasible points as worse, the more the further out; an unstable
point counts as violating (its margins mean nothing). Engines that handle
constraints natively (optuna's samplers with a constraints function, CasADi)
use the violations directly.
"""

from dataclasses import dataclass, field, replace

import numpy as np

from tuner._checks import check_number, did_you_mean, plain
from tuner.defaults import (DEFAULT_BOUNDS, DEFAULT_WEIGHTS, GAINS, NEUTRAL_STRUCTURE,
                            PARAMETER_BOUNDS, PARAMETERS,
                            STRUCTURE_PARAMETERS)
from tuner.frequency import LTI_RULES
from tuner.metrics import (CONSTRAINABLE, FREQUENCY_METRICS, METRIC_NAMES, TARGET_METRICS,
                           WEIGHTED_FREQUENCY_METRICS, tracking_error)
from tuner.numerics import PERIOD
from tuner.schedule import GainSchedule, interpolate, parameter_name, parameter_parts
from tuner.settings import SimulationSettings, make_settings
from tuner.simulator import simulate, simulate_many

__all__ = [
    "CONSTRAINT_PENALTY",
    "ROBUST_MODES",
    "UNCERTAIN_PARAMETERS",
    "UNSTABLE_PENALTY",
    "WEIGHTABLE",
    "Constraint",
    "Evaluation",
    "Objective",
    "Scenario",
    "Uncertainty",
    "check_bound",
    "check_uncertainty_range",
]

UNSTABLE_PENALTY = 1e4
#: Cost added per unit of relative constraint violation.
CONSTRAINT_PENALTY = 1e3
#: Relative violation that still counts as satisfied: a peak found between the
#: grid points of a solver's own frequency grid exceeds its bound by about this.
CONSTRAINT_TOL = 1e-6

#: Every name an objective can weight.
WEIGHTABLE = METRIC_NAMES + WEIGHTED_FREQUENCY_METRICS + TARGET_METRICS
# gain triples simulated together when trajectories are stored (tracking): bounds memory
_STORE_CHUNK = 256
#: Plant parameters an :class:`Uncertainty` may sample.
UNCERTAIN_PARAMETERS = ("r", "dt_kin", "motor_tau")
ROBUST_MODES = ("mean", "worst")


def check_uncertainty_range(key: str, lo: float, hi: float) -> None:
    """Raise ``ValueError`` (message starting ``key:``) unless ``[lo, hi]`` is a valid
    range of the sampled parameter ``key``: finite, not empty, and every draw a valid
    setting (``r``, ``dt_kin`` > 0; ``motor_tau`` >= 0)."""
    if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
        raise ValueError(f"{key}: need finite low <= high (got [{lo}, {hi}])")
    if not (lo >= 0 if key == "motor_tau" else lo > 0):
        bound = ">= 0" if key == "motor_tau" else "> 0"
        raise ValueError(f"{key}: low end must be {bound} (got {lo})")


def check_bound(key: str, low: float | None, high: float | None) -> None:
    """Check one constraint's sides: at least one given, each a positive number (an
    overshoot's max may be 0: no overshoot), and ``low < high``; raises ``ValueError``
    naming ``key`` (the config's and the objective's one check)."""
    if low is None and high is None:
        raise ValueError(f"{key}: needs min or max")
    for side, value in (("min", low), ("max", high)):
        if value is not None:
            zero = side == "max" and key.endswith(".overshoot")
            check_number(f"{key}.{side}", value, positive=not zero, nonnegative=zero,
                         error=ValueError)
    if low is not None and high is not None and not low < high:
        raise ValueError(f"{key}.min: must be < max (got {plain(low)}, {plain(high)})")


@dataclass(frozen=True)
class Constraint:
    """A bound on a metric (``min`` and/or ``max``).

    Parameters
    ----------
    metric : str
        One of :data:`tuner.metrics.CONSTRAINABLE`: a frequency-domain metric of the
        linear loop (``gain_margin``, ``phase_margin``, ``ms``, ``mt``) or a metric of
        the simulated response (``overshoot``, ``settling_time``, ``rise_time``,
        ``peak_w``).
    min, max : float or None
    """

    metric: str
    min: float | None = None
    max: float | None = None

    def __post_init__(self):
        if self.metric not in CONSTRAINABLE:
            raise ValueError(f"constraints.{self.metric}: unknown metric"
                             f"{did_you_mean(self.metric, CONSTRAINABLE)}; constraints take "
                             f"{', '.join(CONSTRAINABLE)}")
        check_bound(f"constraints.{self.metric}", self.min, self.max)

    @property
    def frequency_domain(self):
        """Whether the metric is a property of the linear loop (not of a simulation)."""
        return self.metric in FREQUENCY_METRICS

    def slack(self, values):
        """Signed relative slack: the smaller of ``(max - v)/max`` and ``(v - min)/min``
        (negative where violated, ``-inf`` where undefined)."""
        values = np.asarray(values, dtype=float)
        out = np.full(values.shape, np.inf)
        with np.errstate(invalid="ignore"):
            if self.max is not None:
                out = np.minimum(out, (self.max - values) / _scale(self.max))
            if self.min is not None:
                out = np.minimum(out, (values - self.min) / self.min)
        return np.where(np.isnan(values), -np.inf, out)

    def violation(self, values):
        """Relative violation ``>= 0`` (0 where satisfied to ``CONSTRAINT_TOL``;
        ``inf`` where undefined)."""
        values = np.asarray(values, dtype=float)
        out = np.zeros(values.shape)
        with np.errstate(invalid="ignore"):
            if self.max is not None:
                out = out + np.maximum(values - self.max, 0.0) / _scale(self.max)
            if self.min is not None:
                out = out + np.maximum(self.min - values, 0.0) / self.min
        out = np.where(out <= CONSTRAINT_TOL, 0.0, out)
        return np.where(np.isnan(values), np.inf, out)


def _scale(bound):
    """What a constraint's slack is relative to: its bound, or one unit of the metric
    for a bound of 0 (no overshoot)."""
    return bound if bound > 0 else 1.0


def _constraints(spec):
    """``Constraint`` objects from a mapping ``{metric: {"min": .., "max": ..}}`` or a list."""
    if spec is None:
        return ()
    if isinstance(spec, dict):
        out = []
        for metric, bounds in spec.items():
            if isinstance(bounds, Constraint):
                out.append(bounds)
                continue
            if not isinstance(bounds, dict) or set(bounds) - {"min", "max"}:
                raise ValueError(f"constraints.{metric}: must be a mapping with min and/or max")
            out.append(Constraint(metric, bounds.get("min"), bounds.get("max")))
        return tuple(out)
    return tuple(spec)


@dataclass(frozen=True)
class Scenario:
    """A named closed-loop setting with its weight in the aggregate.

    ``operating_point``: the scheduling signal's value in this scenario, for gains
    scheduled on the operating point (:class:`tuner.schedule.GainSchedule`).
    """

    name: str
    settings: SimulationSettings = field(default_factory=SimulationSettings)
    weight: float = 1.0
    operating_point: float | None = None


@dataclass(frozen=True)
class Uncertainty:
    """Sampled plant parameters for a robust cost.

    Parameters
    ----------
    samples : int
        Plants drawn per scenario (Latin-hypercube-free uniform draws; the
        nominal plant is always sample 0).
    seed : int
        Seed of the draws.
    ranges : dict
        ``{"r": (lo, hi), "dt_kin": (lo, hi), "motor_tau": (lo, hi)}``, any subset.
    robust : {"mean", "worst"}
        How a scenario's samples are combined.
    """

    samples: int = 8
    seed: int = 0
    ranges: dict = field(default_factory=dict)
    robust: str = "mean"

    def __post_init__(self):
        if not isinstance(self.samples, int) or self.samples < 1:
            raise ValueError(f"uncertainty.samples: must be an integer >= 1 (got {plain(self.samples)!r})")
        unknown = sorted(set(self.ranges) - set(UNCERTAIN_PARAMETERS))
        if unknown:
            raise ValueError(f"uncertainty.ranges: unknown parameter {unknown[0]!r}; "
                             f"expected any of {', '.join(UNCERTAIN_PARAMETERS)}")
        for key, (lo, hi) in self.ranges.items():
            try:
                check_uncertainty_range(key, lo, hi)
            except ValueError as exc:
                raise ValueError(f"uncertainty.ranges.{exc}") from None
        if self.robust not in ROBUST_MODES:
            raise ValueError(f"uncertainty.robust: must be 'mean' or 'worst' (got {self.robust!r})")

    def check(self, settings, where):
        """Raise ``ValueError`` if a range does not apply to ``settings``."""
        if "r" in self.ranges and settings.plant is not None:
            raise ValueError(f"uncertainty.ranges.r: the wheel radius is a parameter of the robot "
                             f"plant; scenario {where!r} has its own plant")

    def plants(self, settings):
        """The sampled settings for one scenario; the nominal plant first."""
        rng = np.random.default_rng(self.seed)
        out = [settings]
        for _ in range(self.samples - 1):
            draw = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in sorted(self.ranges.items())}
            out.append(replace(settings, **draw))
        return out


@dataclass(frozen=True)
class Evaluation:
    """Cost of a batch of gain triples, with its parts.

    Attributes
    ----------
    cost : ndarray, shape (n,)
        Aggregate cost (finite).
    scenario_costs : dict of str to ndarray
        Cost of each scenario (after the robust combination).
    stable : ndarray of bool
        Exactly stable (linear scenarios) and not diverged, in every scenario.
    metrics : dict of str to dict of str to ndarray
        Metric arrays of the nominal plant per scenario (frequency-domain ones
        included when the objective uses them).
    violation : ndarray, shape (n,)
        Summed relative violation of the constraints (0 where feasible).
    base_cost : ndarray, shape (n,)
        The cost before the price of the constraint violations (unstable points
        still priced as unstable): what a solver that imposes the constraints itself
        minimises.
    slack : ndarray, shape (n, len(objective.constraints))
        Signed relative slack of each constraint (:meth:`Constraint.slack`), the
        smallest over scenarios and sampled plants; negative where violated, ``-1``
        at unstable points.
    """

    cost: np.ndarray
    scenario_costs: dict
    stable: np.ndarray
    metrics: dict
    violation: np.ndarray | None = None
    base_cost: np.ndarray | None = None
    slack: np.ndarray | None = None

    @property
    def feasible(self):
        """Every constraint holds (all True without constraints)."""
        return np.ones(self.cost.shape, dtype=bool) if self.violation is None else self.violation == 0


class Objective:
    """Gains -> cost over scenarios, with bounds and fixed gains.

    Parameters
    ----------
    scenarios : sequence of Scenario, optional
        Default: the paper's step in paper mode, named ``"step"``.
    weights : dict, optional
        Metric name -> weight; default the paper's three criteria
        ``{"overshoot": 1 (per %), "settling_time": 1 (per s),
        "steady_state_error": 100 (per m)}``.
    aggregate : {"sum", "worst"}
        Weighted sum or worst case over scenarios.
    bounds : dict, optional
        Parameter name -> ``(low, high)``; default Kp in [0, 30], Ki in [0, 40],
        Kd in [0, 6], and :data:`tuner.defaults.PARAMETER_BOUNDS` for the
        structure parameters that have one (``kff`` and ``tf`` need bounds to be
        tuned).
    fixed : dict, optional
        Parameter name -> value held fixed (e.g. ``{"ki": 0, "kd": 0}`` for P, or
        ``{"b": 0.7}``: a structure parameter's value for every scenario).
    tune : sequence of str, optional
        Structure parameters (:data:`tuner.defaults.STRUCTURE_PARAMETERS`: ``b``,
        ``c``, ``kff``, ``kdff``, ``tf``) tuned with the gains; the others keep the
        value of ``fixed`` or of each scenario's settings.
    effort_weight, saturation_weight : float
        Weights of the control effort and the saturated fraction of steps.
    uncertainty : Uncertainty, optional
        Robust cost over sampled plants.
    constraints : dict or sequence of Constraint, optional
        Bounds on frequency-domain metrics, e.g.
        ``{"ms": {"max": 1.4}, "phase_margin": {"min": 45}}`` (see the module
        docstring); each holds in every scenario (and every sampled plant).
    target : Target or mapping, optional
        The target response of the ``tracking`` metric: ``{"model": PLANT}`` or
        ``{"csv": PATH}`` (:mod:`tuner.target`). Needs ``weights["tracking"] > 0``
        and the other way round.
    schedule : GainSchedule, optional
        Gains scheduled over breakpoints (:mod:`tuner.schedule`): the free parameters
        are every gain at every breakpoint (``kp[0]``, ...; ``bounds`` and ``fixed`` of
        ``kp`` apply to each, ``fixed`` also takes one, ``"kp[1]"``), tuned jointly
        over the scenarios; the schedule's ``smoothness`` weight is added to the cost.
        On the operating point, each scenario states its ``operating_point`` and runs
        the interpolated gains (exact stability and margins per scenario); on a signal,
        the scenarios run the schedule, and stability and frequency metrics are those
        of every frozen breakpoint (the worst of them; an unstable frozen point is
        priced as unstable).

    Examples
    --------
    Model-reference tuning: the paper loop's own response for (10.8, 17.7, 3.2) as
    the target is matched exactly there:

    >>> from tuner import simulate
    >>> from tuner.target import Target
    >>> res = simulate(10.8, 17.7, 3.2)
    >>> obj = Objective(weights={"tracking": 1.0}, target=Target.from_samples(res.t, res.x))
    >>> obj([10.8, 17.7, 3.2]), obj([10.0, 17.7, 3.2]) > 0
    (0.0, True)
    """

    def __init__(self, scenarios=None, *, weights=None, aggregate="sum", bounds=None, fixed=None,
                 tune=(), effort_weight=0.0, saturation_weight=0.0, uncertainty=None,
                 constraints=None, target=None, schedule=None):
        self.scenarios = tuple(scenarios) if scenarios is not None else (Scenario("step"),)
        if not self.scenarios:
            raise ValueError("scenarios: need at least one scenario")
        self._schedule(schedule)
        names = [s.name for s in self.scenarios]
        if len(set(names)) != len(names):
            raise ValueError(f"scenarios: names must be unique (got {names})")
        self.weights = dict(DEFAULT_WEIGHTS if weights is None else weights)
        for key, value in self.weights.items():
            if key not in WEIGHTABLE:
                raise ValueError(f"weights.{key}: unknown metric; expected one of "
                                 f"{', '.join(WEIGHTABLE)}")
            check_number(f"weights.{key}", value, nonnegative=True, error=ValueError)
        if aggregate not in ("sum", "worst"):
            raise ValueError(f"aggregate: must be 'sum' or 'worst' (got {aggregate!r})")
        self.aggregate = aggregate
        self._parameters(bounds, fixed, tune)
        for name, value in (("effort_weight", effort_weight), ("saturation_weight", saturation_weight)):
            check_number(name, value, nonnegative=True, error=ValueError)
        self.effort_weight = float(effort_weight)
        self.saturation_weight = float(saturation_weight)
        if not (any(w > 0 for w in self.weights.values()) or self.effort_weight > 0
                or self.saturation_weight > 0):
            raise ValueError("weights: at least one metric weight (or effort_weight, "
                             "saturation_weight) must be > 0, or every gain costs the same")
        if not any(sc.weight > 0 for sc in self.scenarios):
            raise ValueError("scenarios: at least one scenario weight must be > 0")
        self.uncertainty = uncertainty
        if uncertainty is not None:
            for sc in self.scenarios:
                uncertainty.check(sc.settings, sc.name)
        self.target = None if target is None else _target(target)
        tracked = self.weights.get("tracking", 0) > 0
        if tracked and self.target is None:
            raise ValueError("weights.tracking: needs a target (target: {model: ...} or "
                             "{csv: ...}) to track")
        if self.target is not None and not tracked:
            raise ValueError("target: given but weights.tracking is 0; weight the tracking "
                             "metric (weights: {tracking: 1.0}) or drop the target")
        self._targets = {}
        if self.target is not None:
            for sc in self.scenarios:  # checked (and computed) before any engine runs
                self.target_response(sc.settings)
        self.constraints = _constraints(constraints)
        names = [c.metric for c in self.constraints]
        if len(set(names)) != len(names):
            raise ValueError(f"constraints: one entry per metric (got {names})")
        needs_lti = [m for m in self._frequency_names() if m != "gain_margin"]
        for sc in self.scenarios:
            if needs_lti and PERIOD[sc.settings.integral] != 1:
                where = "constraints" if needs_lti[0] in names else "weights"
                raise ValueError(
                    f"{where}.{needs_lti[0]}: scenario {sc.name!r} uses the {sc.settings.integral!r} "
                    f"rule, which alternates with period 2 and has no frequency response; "
                    f"{needs_lti[0]} is defined for the time-invariant rules "
                    f"({', '.join(LTI_RULES)}); gain_margin is defined for every rule")

    def _schedule(self, schedule):
        """Check the schedule against the scenarios; a signal's schedule becomes every
        scenario's setting."""
        if schedule is not None and not isinstance(schedule, GainSchedule):
            raise TypeError(f"schedule: must be a GainSchedule (got {type(schedule).__name__})")
        self.schedule = schedule
        on_point = schedule is not None and schedule.signal == "operating_point"
        for sc in self.scenarios:
            if sc.settings.scheduled:
                raise ValueError(f"schedule_signal: scenario {sc.name!r} sets a schedule of its own; "
                                 "give the objective's schedule instead")
            if on_point:
                if sc.operating_point is None:
                    raise ValueError(f"operating_point: scenario {sc.name!r} needs one (the gains "
                                     "are scheduled on the operating point)")
                check_number("operating_point", sc.operating_point, error=ValueError)
            elif sc.operating_point is not None:
                raise ValueError(f"operating_point: scenario {sc.name!r} states one, but the gains "
                                 "are not scheduled on the operating point (schedule.signal)")
        if schedule is not None and schedule.runtime:
            self.scenarios = tuple(replace(sc, settings=make_settings(
                sc.settings, schedule_signal=schedule.signal,
                schedule_breakpoints=schedule.breakpoints)) for sc in self.scenarios)

    @property
    def gain_names(self):
        """The gain parameters: ``kp``, ``ki``, ``kd``, or every gain at every breakpoint
        of the schedule."""
        return GAINS if self.schedule is None else self.schedule.parameter_names

    def _parameters(self, bounds, fixed, tune):
        """The bounds, the fixed values and the free parameters, checked."""
        tune = tuple(tune)
        for key in tune:
            if key not in STRUCTURE_PARAMETERS:
                raise ValueError(f"tune: {key!r} is not a structure parameter"
                                 f"{did_you_mean(key, STRUCTURE_PARAMETERS)}; tuned with the "
                                 f"gains: {', '.join(STRUCTURE_PARAMETERS)}")
        self.bounds = dict(DEFAULT_BOUNDS)
        self.bounds.update({k: v for k, v in PARAMETER_BOUNDS.items() if k in tune})
        for key, (lo, hi) in (bounds or {}).items():
            if key not in PARAMETERS:
                raise ValueError(f"bounds.{key}: unknown parameter{did_you_mean(key, PARAMETERS)}; "
                                 f"expected one of {', '.join(PARAMETERS)}")
            if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
                raise ValueError(f"bounds.{key}: need finite low < high (got {lo}, {hi})")
            if key == "tf" and lo < 0:
                raise ValueError(f"bounds.tf: the filter time constant is >= 0 (got low {lo})")
            self.bounds[key] = (float(lo), float(hi))
        self.fixed = {}
        known = PARAMETERS + self.gain_names
        for key, value in (fixed or {}).items():
            if key not in known:
                raise ValueError(f"fixed.{key}: unknown parameter{did_you_mean(key, known)}; "
                                 f"expected one of {', '.join(known)}")
            if key in tune:
                raise ValueError(f"fixed.{key}: also in tune; a parameter is fixed or tuned")
            check_number(f"fixed.{key}", value, error=ValueError,
                         nonnegative=key == "tf")
            if self.schedule is not None and key in GAINS:
                # a gain fixed by name is fixed at every breakpoint
                self.fixed.update({parameter_name(key, i): float(value)
                                   for i in range(self.schedule.size)})
                continue
            self.fixed[key] = float(value)
        for key in tune:
            if key not in self.bounds:
                raise ValueError(f"bounds.{key}: needed to tune {key} (it scales with the plant; "
                                 "tuner.tune derives it)")
        self.tuned = tune
        self.free = tuple(g for g in self.gain_names if g not in self.fixed) + tuple(
            p for p in STRUCTURE_PARAMETERS if p in tune)
        if not self.free:
            raise ValueError("fixed: every gain is fixed; nothing to tune")
        #: the structure parameters in play (fixed here or tuned): they override the
        #: scenarios' settings
        self.structure = tuple(p for p in STRUCTURE_PARAMETERS if p in tune or p in self.fixed)
        for sc in self.scenarios:
            s = sc.settings
            if "c" in self.structure and s.derivative_on == "measurement":
                raise ValueError(f"c: scenario {sc.name!r} has derivative_on 'measurement' "
                                 "(c = 0); set derivative_on: error to weight the derivative by c")
        if "kdff" in self.structure and not any(sc.settings.disturbance_measured
                                                 for sc in self.scenarios):
            raise ValueError("kdff: no scenario measures its disturbance (disturbance_measured: "
                             "true); the disturbance feedforward would see nothing")
        # a fixed structure parameter is a setting of every scenario: one home for it, read
        # by every back-end (the simulator, the exact stability test, the engines' models)
        held = {STRUCTURE_PARAMETERS[p]: self.fixed[p] for p in STRUCTURE_PARAMETERS
                if p in self.fixed}
        if held:
            def _held(sc):
                # kdff acts on a measured disturbance only (zero elsewhere)
                own = {k: v for k, v in held.items() if k != "disturbance_feedforward"
                       or sc.settings.disturbance_measured}
                return replace(sc, settings=make_settings(sc.settings, **own))

            self.scenarios = tuple(_held(sc) for sc in self.scenarios)

    def with_fixed(self, **gains):
        """The same objective with more parameters held fixed (e.g. ``ki=0`` for PD)."""
        return Objective(self._own_scenarios(), weights=self.weights, aggregate=self.aggregate,
                         bounds=self.bounds, fixed={**self.fixed, **gains},
                         tune=tuple(p for p in self.tuned if p not in gains),
                         effort_weight=self.effort_weight, saturation_weight=self.saturation_weight,
                         uncertainty=self.uncertainty, constraints=self.constraints,
                         target=self.target, schedule=self.schedule)

    def _own_scenarios(self):
        """The scenarios as given: without the schedule settings this objective added."""
        if self.schedule is None or not self.schedule.runtime:
            return self.scenarios
        return tuple(replace(sc, settings=sc.settings.without_schedule()) for sc in self.scenarios)

    def flat(self):
        """The same problem with fixed gains, one triple for every breakpoint: what an
        engine that tunes fixed gains only solves (``self`` without a schedule). A flat
        table is that triple's loop (to rounding, see :mod:`tuner.schedule`)."""
        if self.schedule is None:
            return self
        fixed = {}
        for key, value in self.fixed.items():
            base = parameter_parts(key)[0]
            if base in GAINS:
                if any(self.fixed.get(parameter_name(base, i)) != value
                       for i in range(self.schedule.size)):
                    raise ValueError(f"fixed.{key}: a gain fixed at some breakpoints only has no "
                                     "flat form; fix the gain by name or not at all")
                fixed[base] = value
            else:
                fixed[key] = value
        scenarios = tuple(replace(sc, operating_point=None) for sc in self._own_scenarios())
        return Objective(scenarios, weights=self.weights, aggregate=self.aggregate,
                         bounds=self.bounds, fixed=fixed, tune=self.tuned,
                         effort_weight=self.effort_weight, saturation_weight=self.saturation_weight,
                         uncertainty=self.uncertainty, constraints=self.constraints,
                         target=self.target)

    def target_response(self, settings):
        """The target at the samples of one scenario's ``settings`` (memoised), or
        ``None`` without a target."""
        if self.target is None:
            return None
        if settings not in self._targets:
            x = self.target.response(settings)
            x.setflags(write=False)
            self._targets[settings] = x
        return self._targets[settings]

    # -- gains ---------------------------------------------------------------
    @property
    def dimension(self):
        """Number of free gains."""
        return len(self.free)

    def bound(self, name):
        """``(low, high)`` of a parameter (a scheduled gain has its gain's bounds)."""
        return self.bounds[parameter_parts(name)[0]]

    @property
    def lower(self):
        """Lower bounds of the free gains, in the order of :attr:`free`."""
        return np.array([self.bound(g)[0] for g in self.free])

    @property
    def upper(self):
        """Upper bounds of the free gains, in the order of :attr:`free`."""
        return np.array([self.bound(g)[1] for g in self.free])

    def full(self, z):
        """Free-parameter vectors ``z`` (shape ``(n, d)`` or ``(d,)``) -> (kp, ki, kd)
        arrays, shape ``(n,)``, or tables ``(n, breakpoints)`` under a schedule."""
        cols = self.columns(z)
        if self.schedule is not None:
            return self.schedule.tables(cols)
        return cols["kp"], cols["ki"], cols["kd"]

    def path_point(self, z):
        """``(kp, ki, kd)`` of a free vector (a schedule's at its first breakpoint): the
        engines' path of the best point."""
        kp, ki, kd = (float(np.ravel(g)[0]) for g in self.full(np.atleast_2d(z)))
        return kp, ki, kd

    def scenario_gains(self, kp, ki, kd, sc):
        """The gains scenario ``sc`` runs, from :meth:`full`'s: a schedule on the
        operating point interpolated at the scenario's (fixed gains of shape ``(n,)``);
        else as given."""
        if self.schedule is None or self.schedule.runtime:
            return kp, ki, kd
        bp, at = self.schedule.breakpoints, sc.operating_point
        return tuple(np.ascontiguousarray(interpolate(bp, g, at)) for g in (kp, ki, kd))

    def columns(self, z):
        """Free-parameter vectors ``z`` -> ``{name: array}`` of the gains and of the
        structure parameters in play (:attr:`structure`)."""
        z = np.atleast_2d(np.asarray(z, dtype=float))
        if z.shape[1] != self.dimension:
            raise ValueError(f"expected {self.dimension} free parameters {self.free}, got shape "
                             f"{z.shape}")
        return {g: (np.full(z.shape[0], self.fixed[g]) if g in self.fixed
                    else z[:, self.free.index(g)]) for g in self.gain_names + self.structure}

    def extras(self, z):
        """The tuned structure parameters at ``z``, as the simulator takes them
        (``{"b": array, ...}``; empty for a plain PID). Fixed ones are already the
        scenarios' settings."""
        cols = self.columns(z)
        return {p: cols[p] for p in self.tuned}

    def free_vector(self, gains):
        """Dict of parameters -> vector of the free ones; a tuned structure parameter
        the dict lacks (a start of three gains) is its neutral value, in its bounds, and
        a scheduled gain the dict gives by its name only (``kp``) is that value at every
        breakpoint (the flat table)."""
        def value(g):
            base = parameter_parts(g)[0]
            if g in gains or g in GAINS:
                return float(gains[g])
            if base in GAINS:
                return float(gains[base])
            return float(np.clip(NEUTRAL_STRUCTURE[g], *self.bounds[g]))

        return np.array([value(g) for g in self.free])

    def gains_dict(self, z):
        """Free-parameter vector -> dict of floats: ``kp``, ``ki``, ``kd`` and the
        structure parameters in play."""
        return {k: float(v[0]) for k, v in self.columns(z).items()}

    def clip(self, z):
        """Project free-gain vectors onto the bounds."""
        return np.clip(z, self.lower, self.upper)

    # -- cost ----------------------------------------------------------------
    def __call__(self, z):
        """Cost of one free-gain vector (a float)."""
        return float(self.evaluate(np.atleast_2d(z)).cost[0])

    def evaluate(self, z, screen=False):
        """Cost of a batch of free-gain vectors ``z`` with shape ``(n, d)``.

        Parameters
        ----------
        z : array_like, shape (n, d)
        screen : bool
            A first look at many points: ``ms`` and ``mt`` from the frequency grid
            without refinement (:func:`tuner.frequency.frequency_metrics`, good to about
            1e-7 where they are below 2), several times faster. An engine that screens
            evaluates its answer again without it.

        Returns
        -------
        Evaluation
        """
        tables = self.full(z)
        extras = self.extras(z)
        n = tables[0].shape[0]
        stable = np.ones(n, dtype=bool)
        violation = np.zeros(n)
        slack = np.full((n, len(self.constraints)), np.inf)
        scenario_costs, metrics = {}, {}
        for sc in self.scenarios:
            plants = [sc.settings] if self.uncertainty is None else self.uncertainty.plants(sc.settings)
            per_plant = []
            scenario_violation = np.zeros(n)
            kp, ki, kd = self.scenario_gains(*tables, sc)
            for s in plants:
                cost, ok, m, viol, room = self._plant_cost(kp, ki, kd, s, screen, extras)
                per_plant.append(cost)
                stable &= ok
                # the worst sampled plant of a scenario; scenarios add up
                scenario_violation = np.maximum(scenario_violation, viol)
                slack = np.minimum(slack, room)
                if sc.name not in metrics:
                    metrics[sc.name] = m
            violation = violation + scenario_violation
            per_plant = np.array(per_plant)
            robust = "mean" if self.uncertainty is None else self.uncertainty.robust
            scenario_costs[sc.name] = per_plant.max(axis=0) if robust == "worst" else per_plant.mean(axis=0)
        stacked = np.array([scenario_costs[sc.name] for sc in self.scenarios])
        w = np.array([sc.weight for sc in self.scenarios])[:, None]
        base = (w * stacked).max(axis=0) if self.aggregate == "worst" else (w * stacked).sum(axis=0)
        if self.schedule is not None and self.schedule.smoothness > 0:
            # per gain, its values at the breakpoints (first axis)
            base = base + self.schedule.smoothness * self.schedule.roughness(
                [t.T for t in tables], self.bounds)
        total = base
        if self.constraints:
            # infeasible points cost more, the further out (finite: never NaN)
            priced = total + CONSTRAINT_PENALTY * np.minimum(violation, UNSTABLE_PENALTY)
            total = np.where(violation > 0, priced, total)
        return Evaluation(cost=total, scenario_costs=scenario_costs, stable=stable, metrics=metrics,
                          violation=violation, base_cost=base, slack=slack)

    def _frequency_names(self):
        """The frequency-domain metrics the cost or the constraints use."""
        names = [c.metric for c in self.constraints if c.frequency_domain]
        names += [k for k in WEIGHTED_FREQUENCY_METRICS if self.weights.get(k, 0) != 0
                  and k not in names]
        return names

    def frequency_metrics(self, kp, ki, kd, settings, screen=False, tf=None):
        """The frequency-domain metrics the objective uses, at gain arrays, for one
        setting's linear loop (:func:`tuner.frequency.frequency_metrics`; ``tf``: a
        derivative filter per triple)."""
        from tuner.frequency import frequency_metrics

        names = tuple(self._frequency_names())
        if not settings.scheduled:
            return frequency_metrics(kp, ki, kd, settings, names=names, screen=screen, tf=tf)
        # per frozen breakpoint, the worst of them
        flat, n, m = _frozen_points(kp, ki, kd, tf, settings)
        values = frequency_metrics(*flat["gains"], flat["settings"], names=names, screen=screen,
                                   tf=flat["tf"])
        return {k: _WORST[k](np.asarray(v, dtype=float).reshape(n, m), axis=1)
                for k, v in values.items()}

    def weighted_sum(self, m, settings):
        """The weighted metrics of one scenario: ``sum weight*metric`` (+ effort and
        saturation weights), a never-reached settling time counting as the horizon.

        Parameters
        ----------
        m : dict of str to ndarray
            Metric arrays (every weighted name present).
        settings : SimulationSettings
            The scenario's settings (for the horizon).

        Returns
        -------
        ndarray
            Not yet priced for instability (see :meth:`evaluate`).
        """
        cost = np.zeros(np.shape(next(iter(m.values()))))
        for key, weight in self.weights.items():
            if weight == 0:
                continue
            value = np.asarray(m[key], dtype=float)
            if key == "settling_time":
                value = np.where(np.isnan(value), settings.horizon, value)
            cost = cost + weight * value
        if self.effort_weight != 0:
            cost = cost + self.effort_weight * np.asarray(m["effort"], dtype=float)
        if self.saturation_weight != 0:
            cost = cost + self.saturation_weight * np.asarray(m["saturation"], dtype=float)
        return cost

    def _simulate(self, kp, ki, kd, s, extras):
        """Batch metrics; with a target, trajectories in chunks for ``tracking``."""
        names = self._metric_names()
        if self.weights.get("tracking", 0) == 0:
            batch = simulate_many(kp, ki, kd, settings=s, metrics=names, **extras)
            return dict(batch.metrics), batch.diverged
        target = self.target_response(s)
        parts, diverged, tracked = [], [], []
        for lo in range(0, kp.shape[0], _STORE_CHUNK):
            sl = slice(lo, lo + _STORE_CHUNK)
            batch = simulate_many(kp[sl], ki[sl], kd[sl], settings=s, metrics=names, store=True,
                                  **{k: v[sl] for k, v in extras.items()})
            parts.append(batch.metrics)
            diverged.append(batch.diverged)
            tracked.append(np.atleast_1d(tracking_error(batch.x, target, s.h)))
        m = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        m["tracking"] = np.concatenate(tracked)
        return m, np.concatenate(diverged)

    def _plant_cost(self, kp, ki, kd, s, screen=False, extras=None):
        extras = extras or {}
        tf = extras.get("tf")
        m, diverged = self._simulate(kp, ki, kd, s, extras)
        freq = (self.frequency_metrics(kp, ki, kd, s, screen, tf) if self._frequency_names()
                else {})
        m.update(freq)
        cost = self.weighted_sum(m, s)
        stable, excess = _exact_stability(kp, ki, kd, s, tf)
        bad = diverged | ~stable
        cost = np.where(bad, UNSTABLE_PENALTY * (1.0 + excess), cost)
        cost = np.where(np.isfinite(cost), cost, UNSTABLE_PENALTY)
        violation = np.zeros(kp.shape[0])
        slack = np.empty((kp.shape[0], len(self.constraints)))
        for j, c in enumerate(self.constraints):
            values = np.asarray(m[c.metric], dtype=float)
            if c.metric in ("settling_time", "rise_time"):
                # never reached: the least it could be is the horizon
                values = np.where(np.isnan(values), s.horizon, values)
            violation = violation + c.violation(values)
            slack[:, j] = c.slack(values)
        # an unstable loop's margins mean nothing: it is priced as unstable and
        # counts as infeasible (violation 1: as far out as a 100 % violation)
        if self.constraints:
            violation = np.where(bad, 1.0, violation)
            slack = np.where(bad[:, None], -1.0, slack)
        return cost, ~bad, m, violation, slack

    def _metric_names(self):
        """The metrics the cost uses: the kernel skips tracking the others."""
        names = {key for key, weight in self.weights.items()
                 if weight != 0 and key not in WEIGHTED_FREQUENCY_METRICS + TARGET_METRICS}
        names |= {c.metric for c in self.constraints if not c.frequency_domain}
        if self.effort_weight != 0:
            names.add("effort")
        if self.saturation_weight != 0:
            names.add("saturation")
        return names

    def _one_point(self, gains, sc):
        """The gains scenario ``sc`` runs for one gains dict: a triple of floats, or the
        three tables of a schedule on a signal."""
        if self.schedule is None:
            return tuple(float(gains[g]) for g in GAINS)
        tables = self.full(self.free_vector(gains))
        return tuple(g[0] for g in self.scenario_gains(*tables, sc))

    def simulate_scenario(self, gains, sc):
        """Simulate one gains dict (of :meth:`gains_dict`, or a reference's ``kp``, ``ki``,
        ``kd``) in scenario ``sc``, nominal plant: its tuned structure parameters, its
        schedule. Returns the :class:`~tuner.simulator.SimulationResult`."""
        # fixed ones are the scenarios' settings; a tuned one not given (reference gains)
        # keeps the settings' value
        extras = {p: float(gains[p]) for p in self.tuned if p in gains}
        return simulate(*self._one_point(gains, sc), settings=sc.settings, **extras)

    def metrics_of(self, gains):
        """Re-simulate one gain dict in every scenario (nominal plant).

        Returns ``{scenario name: Metrics}`` from the scalar simulator, with the
        frequency-domain metrics the objective uses filled in.
        """
        out = {}
        extras = {p: float(gains[p]) for p in self.tuned if p in gains}
        for sc in self.scenarios:
            res = self.simulate_scenario(gains, sc)
            kp, ki, kd = self._one_point(gains, sc)
            m = res.metrics
            if self.target is not None:
                m = replace(m, tracking=tracking_error(res.x, self.target_response(sc.settings),
                                                       sc.settings.h))
            if self._frequency_names():
                freq = self.frequency_metrics(*(np.array([g], dtype=float) for g in (kp, ki, kd)),
                                              sc.settings, tf=(np.array([extras["tf"]])
                                                               if "tf" in extras else None))
                m = replace(m, **{k: float(v[0]) for k, v in freq.items()})
            out[sc.name] = m
        return out

    def describe(self):
        """Plain-dict description (for results files)."""
        return {
            "scenarios": [{"name": sc.name, "weight": sc.weight, "settings": sc.settings.to_dict(),
                           **({} if sc.operating_point is None
                              else {"operating_point": sc.operating_point})}
                          for sc in self.scenarios],
            "weights": self.weights,
            "aggregate": self.aggregate,
            "bounds": {g: list(self.bounds[g]) for g in GAINS + self.tuned},
            "fixed": self.fixed,
            "free": list(self.free),
            "tune": list(self.tuned),
            "effort_weight": self.effort_weight,
            "saturation_weight": self.saturation_weight,
            "constraints": {c.metric: {k: v for k, v in (("min", c.min), ("max", c.max))
                                       if v is not None} for c in self.constraints},
            "target": None if self.target is None else self.target.to_config(),
            "schedule": None if self.schedule is None else self.schedule.to_config(),
        }


def _target(spec):
    """A :class:`~tuner.target.Target` from a Target or a mapping (``ValueError`` naming
    ``target.*``)."""
    from tuner.target import Target

    return Target.from_config(spec)


#: The worse of a frequency metric's values (a schedule's frozen points).
_WORST = {"gain_margin": np.min, "phase_margin": np.min, "ms": np.max, "mt": np.max}


def _frozen_points(kp, ki, kd, tf, s):
    """A scheduled setting's gain tables ``(n, m)`` as ``n*m`` fixed-gain points of its
    frozen loop (the schedule left out)."""
    n, m = kp.shape
    return ({"gains": [np.ascontiguousarray(g.ravel()) for g in (kp, ki, kd)],
             "tf": None if tf is None else np.repeat(np.asarray(tf, dtype=float), m),
             "settings": s.without_schedule()}, n, m)


def _exact_stability(kp, ki, kd, s, tf=None):
    """Exact stability where the loop is linear, and how far unstable points are out.

    Returns ``(stable, excess)``: ``excess`` is the spectral radius minus 1 at
    unstable points (0 elsewhere). With saturation or an acceleration limit the test
    is local, of the set-point's equilibrium (:func:`tuner.stability.small_signal`: the
    limits inactive about it): a loop unstable there never settles (it limit-cycles
    or diverges) even where its simulation stays bounded; it is no proof of stability
    for large signals, which the simulation's divergence flag prices. A gain schedule
    on a signal is stable here if every frozen breakpoint is (the worst excess).
    """
    from tuner.stability import is_linear, is_stable, small_signal, spectral_radius

    if s.scheduled:
        flat, n, m = _frozen_points(kp, ki, kd, tf, s)
        stable, excess = _exact_stability(*flat["gains"], flat["settings"], flat["tf"])
        return stable.reshape(n, m).all(axis=1), excess.reshape(n, m).max(axis=1)
    n = kp.shape[0]
    if not is_linear(s):
        s = small_signal(s)
    stable = np.asarray(is_stable(kp, ki, kd, settings=s, tf=tf), dtype=bool).reshape(n)
    excess = np.zeros(n)
    if not stable.all():
        # the fast test decides; eigenvalues only for the points that fail it
        bad = ~stable
        radius = np.asarray(spectral_radius(kp[bad], ki[bad], kd[bad], settings=s,
                                            tf=None if tf is None else tf[bad]), dtype=float)
        excess[bad] = np.maximum(radius - 1.0, 0.0)
    return stable, excess


def scenario(name, weight=1.0, **settings):
    """Shorthand: a :class:`Scenario` from keyword settings (unknown names raise)."""
    return Scenario(name=name, settings=make_settings(**settings), weight=weight)
