"""Strict schemas for the YAML study configs (``configs/*.yaml``).

Every key is checked: unknown keys are rejected, types must match exactly (no
string-to-number coercion), numbers must be finite, ranges must be non-empty,
and simulation settings go through the same validation as
:class:`~tuner.settings.SimulationSettings`. Errors are one line naming the
file, the full key path and the problem, e.g.
``configs/x.yaml: engines[1].budget: must be > 0 (got -5)``.
"""

import re
from types import MappingProxyType
from dataclasses import MISSING, dataclass, fields
from pathlib import Path
from typing import Annotated, Literal, Optional, Union

import numpy as np
from pydantic import (AfterValidator, BaseModel, BeforeValidator, Field, field_validator,
                      model_validator)

from tuner.yaml_io import load_yaml as _load_yaml, parse_yaml as _parse_yaml
from tuner.defaults import (DEFAULT_BOUNDS, DEFAULT_WEIGHTS, GAINS, PAPER_GAINS, PAPER_UNSTABLE_GAINS,
                            SAFE_GAIN_MARGIN, STRUCTURE_PARAMETERS)
from tuner._schema import (Finite, NonNegative, Positive, PositiveInt, Range, Seed, Strict,
                           validate_file)
from tuner.errors import ConfigError
from tuner.labels import DESIGN_LABELS, check_label, engine_labels, reference_label
from tuner.metrics import CONVENTIONS, METRIC_NAMES, TARGET_METRICS
from tuner.numerics import DERIVATIVE_RULES, INTEGRAL_RULES
from tuner.schedule import RUNTIME_SIGNALS, SCHEDULE_SIGNALS, GainSchedule, check_breakpoints
from tuner.objective import (ROBUST_MODES, UNCERTAIN_PARAMETERS, WEIGHTABLE, Objective,
                             Uncertainty, check_bound, check_uncertainty_range)
from tuner.settings import (ANTI_WINDUP, DERIVATIVE_INPUTS, PLANT_DEFAULTS, REFERENCE_SHAPES,
                            STARTS, SCHEDULE_CHOICES, SimulationSettings,
                            rename_deprecated)

__all__ = [
    "BoundsSchema",
    "EngineSchema",
    "FixedSchema",
    "StudyFixedSchema",
    "GainsSchema",
    "HardwareConfig",
    "LOG_METRICS",
    "MapConfig",
    "ObjectiveSchema",
    "ScenarioSchema",
    "SimulationSchema",
    "StudyBox",
    "StudyConfig",
    "TargetSchema",
    "load_config",
    "load_hardware_config",
    "load_map_config",
    "load_yaml",
    "parse_yaml",
    "study_box",
    "simulation_settings",
    "validate_config",
]



#: The paper's hand-tuned gains, the default reference of every study and map.

_Label = Annotated[Optional[Annotated[str, AfterValidator(check_label)]], Field(
    default=None, description=(
        "Name of this entry's results in report.md, results.json (label), the plots, "
        "trajectories.csv and (optuna, when a study has several) the study name in the storage; "
        "unique within the study. Default: the engine name, followed, when the study has several "
        "entries of that engine, by the settings that tell them apart, e.g. 'optuna (cmaes)' and "
        "'optuna (tpe, multi-objective)'."))]


# -- simulation settings: one field per SimulationSettings field ----------------

_CHOICES = {
    "integral": INTEGRAL_RULES, "derivative": DERIVATIVE_RULES, "derivative_on": DERIVATIVE_INPUTS,
    "reference_shape": REFERENCE_SHAPES, "anti_windup": ANTI_WINDUP, "convention": CONVENTIONS,
    "start": STARTS, "schedule_signal": SCHEDULE_CHOICES,
}


def _settings_docs():
    """Parameter descriptions from SimulationSettings' numpydoc docstring."""
    docs, name = {}, None
    text = SimulationSettings.__doc__.split("Parameters\n    ----------\n", 1)[1]
    for line in text.splitlines():
        head = re.match(r"    (\w+(?:, \w+)*) : ", line)
        if head:
            name = head.group(1).split(", ")
            for n in name:
                docs[n] = ""
        elif name and line.strip():
            for n in name:
                docs[n] = (docs[n] + " " + line.strip()).strip()
    return docs


class _SimulationBase(Strict):
    """Simulation settings keys; deprecated names are renamed with a ``FutureWarning``."""

    @model_validator(mode="before")
    @classmethod
    def _renamed(cls, data):
        return rename_deprecated(data, where="simulation setting ") if isinstance(data, dict) else data


def _simulation_schema():
    docs = _settings_docs()
    spec = {}
    for f in fields(SimulationSettings):
        default = f.default if f.default is not MISSING else None
        if f.name in _CHOICES:
            kind = Literal[_CHOICES[f.name]]
        elif f.name == "seed":
            kind = Seed
        elif f.name == "schedule_breakpoints":
            kind = list[Finite]
        elif f.name == "reference_csv":
            kind = Optional[str]
        elif f.name == "plant":
            kind = Optional[Union[dict, str]]
        elif isinstance(default, bool):
            kind = bool
        elif default is None:
            kind = Optional[Finite]
        else:
            kind = Finite
        text = docs.get(f.name, "")
        if f.name == "plant":
            text = ("The plant: a mapping with one of `tf: {num: [...], den: [...]}`, `zpk: "
                    "{zeros: [...], poles: [...], gain: k}`, `ss: {A: ..., B: ..., C: ..., D: 0}` "
                    "or `robot: {r: 0.05}`, and optional `delay: seconds` (a whole number of "
                    "plant steps) and `dt: seconds` (a discrete plant, dt = dt_kin); or the path "
                    "of a YAML file holding such a mapping (the model.yaml of `tuner identify "
                    "--out`). Null is the paper's robot with wheel radius r. See docs/plants.md.")
        if f.name in PLANT_DEFAULTS:
            paper, other = PLANT_DEFAULTS[f.name]
            said = f"{paper!r} for the paper's robot, {other!r} for another plant"
        else:
            said = repr(default)
        spec[f.name] = (Optional[kind], Field(default=None, description=(
            f"{text} Default: {said}.")))
    from pydantic import create_model

    return create_model("SimulationSchema", __base__=_SimulationBase, **spec)


SimulationSchema = _simulation_schema()


def _set(model):
    """The keys of a settings model that were given (None means: use the default)."""
    return {k: v for k, v in model.model_dump().items() if v is not None}


class ScenarioSchema(Strict):
    """One named scenario: simulation settings on top of the study's ``simulation``."""

    name: str = Field(description="Scenario name, as it appears in results.json.")
    weight: NonNegative = Field(1.0, description="Weight of this scenario in the aggregate cost.")
    settings: SimulationSchema = Field(default_factory=SimulationSchema,
                                      description="Simulation settings for this scenario only.")
    operating_point: Optional[Finite] = Field(None, description=(
        "The scheduling signal's value in this scenario (a plant parameter such as a speed), "
        "for gains scheduled on the operating point (schedule: {signal: operating_point})."))


class ScheduleSchema(Strict):
    """Gains scheduled over breakpoints (tuner.schedule)."""

    signal: Literal[SCHEDULE_SIGNALS] = Field(description=(
        "The scheduling signal: reference (the set-point) or measurement (the measured output), "
        "read at every sample; operating_point, a constant each scenario states."))
    breakpoints: list[Finite] = Field(description=(
        "At least two, strictly increasing; the gains are interpolated linearly between them "
        "and held beyond the ends."))
    smoothness: NonNegative = Field(0.0, description=(
        "Weight of the summed squared steps of each gain between breakpoints (relative to its "
        "bounds) added to the cost; 0: none."))

    @model_validator(mode="before")
    @classmethod
    def _on(cls, data):
        # YAML 1.1 reads a bare `on` as the boolean true: the key `on:` arrives as True
        if isinstance(data, dict) and (True in data or "on" in data):
            raise ValueError("on: not a key of schedule (YAML reads a bare on as true); the "
                             "signal is `signal:`, e.g. {signal: reference, breakpoints: [0, 1]}")
        return data

    @field_validator("breakpoints")
    @classmethod
    def _increasing(cls, value):
        try:
            return list(check_breakpoints("breakpoints", value))
        except ValueError as exc:
            # the schema's error names the key and the value itself
            raise ValueError(re.sub(r" \(got [^)]*\)$", "", str(exc).split(": ", 1)[1])) from None

    def to_schedule(self):
        """The :class:`~tuner.schedule.GainSchedule`."""
        return GainSchedule(self.signal, tuple(self.breakpoints), self.smoothness)


class UncertaintySchema(Strict):
    """Sampled plant parameters for a robust cost."""

    samples: PositiveInt = Field(8, description="Plants per scenario (the nominal one included).")
    seed: Seed = Field(0, description="Seed of the plant draws.")
    robust: Literal[ROBUST_MODES] = Field("mean", description="Combine samples by mean or worst case.")
    r: Optional[Range] = Field(None, description="Range [low, high] of the wheel radius (m).")
    dt_kin: Optional[Range] = Field(None, description="Range [low, high] of the kinematic step (s).")
    motor_tau: Optional[Range] = Field(None, description="Range [low, high] of the motor lag (s).")

    @model_validator(mode="after")
    def _ranges(self):
        for key, (lo, hi) in self.ranges().items():
            check_uncertainty_range(key, lo, hi)
        return self

    def ranges(self):
        """``{parameter: (low, high)}`` of the parameters given."""
        return {k: tuple(getattr(self, k)) for k in UNCERTAIN_PARAMETERS
                if getattr(self, k) is not None}

    def to_uncertainty(self):
        """The :class:`~tuner.objective.Uncertainty` this section describes."""
        return Uncertainty(samples=self.samples, seed=self.seed, ranges=self.ranges(),
                           robust=self.robust)


_WeightMap = dict[Literal[WEIGHTABLE], NonNegative]


class TargetSchema(Strict):
    """The target response of the ``tracking`` metric (exactly one key; docs/data.md)."""

    model: Optional[dict] = Field(None, description=(
        "A reference model from reference to output: a plant mapping (tf, zpk or ss, optional "
        "delay and dt), discretised by zero-order hold at the controller step h and driven by "
        "each scenario's reference with the loop's timing."))
    csv: Optional[str] = Field(None, description=(
        "A sampled response: CSV with header t,x (e,w of `tuner simulate --csv` allowed and "
        "unused) covering [0, horizon], linearly interpolated onto the sample times."))

    @model_validator(mode="after")
    def _one(self):
        given = [k for k in ("model", "csv") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"needs exactly one of model, csv (got {', '.join(given) or 'none'})")
        return self

    def mapping(self):
        """``{model: ...}`` or ``{csv: ...}`` for :meth:`tuner.target.Target.from_config`."""
        return {k: v for k, v in self.model_dump().items() if v is not None}


class BoundSchema(Strict):
    """Bounds on one frequency-domain metric."""

    min: Optional[Positive] = Field(None, description="Smallest allowed value.")
    max: Optional[Positive] = Field(None, description="Largest allowed value.")


class ConstraintsSchema(Strict):
    """Constraints on frequency-domain metrics of every scenario's linear loop
    (docs/plants.md; phase_margin, ms, mt and mks need a time-invariant integral rule)
    and on metrics of every scenario's simulated response."""

    gain_margin: Optional[BoundSchema] = Field(None, description=(
        "Exact gain margin: the factor on all three gains at which the loop loses stability."))
    phase_margin: Optional[BoundSchema] = Field(None, description="Phase margin (degrees).")
    ms: Optional[BoundSchema] = Field(None, description="Peak sensitivity max|1/(1 + L)|.")
    mt: Optional[BoundSchema] = Field(None, description="Peak complementary sensitivity max|L/(1 + L)|.")
    mks: Optional[BoundSchema] = Field(None, description=(
        "Noise gain max|C/(1 + L)|: the peak gain from measurement noise to the command "
        "(pidtune's Mks)."))
    overshoot: Optional[BoundSchema] = Field(None, description=(
        "Overshoot (%) of every scenario's simulated response."))
    settling_time: Optional[BoundSchema] = Field(None, description=(
        "Settling time (s); a response that never settles counts as the horizon."))
    rise_time: Optional[BoundSchema] = Field(None, description=(
        "10-90 % rise time (s); never reaching 90 % counts as the horizon."))
    peak_w: Optional[BoundSchema] = Field(None, description=(
        "Peak |command| (the plant input; the robot's wheel speed, rad/s)."))

    @model_validator(mode="after")
    def _sides(self):
        for key, bound in self:
            if bound is not None:
                check_bound(key, bound.min, bound.max)
        return self

    def bounds(self):
        """The given constraints as :class:`~tuner.objective.Objective` takes them,
        ``{metric: {"min": .., "max": ..}}`` (only the sides given)."""
        return {k: {b: v for b, v in c.items() if v is not None}
                for k, c in self.model_dump().items() if c is not None}


class ObjectiveSchema(Strict):
    """How the cost is formed from the metrics."""

    weights: _WeightMap = Field(default_factory=lambda: dict(DEFAULT_WEIGHTS),
                                description="Metric -> weight (per %, s, m, ...).")
    aggregate: Literal["sum", "worst"] = Field("sum", description="Weighted sum or worst case over scenarios.")
    effort_weight: NonNegative = Field(0.0, description="Weight of the control effort h*sum|w|.")
    saturation_weight: NonNegative = Field(0.0, description="Weight of the saturated fraction of steps.")
    uncertainty: Optional[UncertaintySchema] = Field(None, description="Robust cost over sampled plants.")
    constraints: ConstraintsSchema = Field(default_factory=ConstraintsSchema, description=(
        "Bounds on frequency-domain metrics, e.g. {ms: {max: 1.4}, phase_margin: {min: 45}}; "
        "violations are priced (or handled natively by optuna and casadi)."))
    target: Optional[TargetSchema] = Field(None, description=(
        "Target response of the tracking metric h*sum (x - x_target)^2 (weights: {tracking: 1}): "
        "{model: {tf: ...}} or {csv: response.csv}."))

    def to_objective(self, scenarios, *, bounds=None, fixed=None, constraints=None, tune=(),
                     schedule=None):
        """The :class:`~tuner.objective.Objective` this section describes.

        The one translation of an objective section, used by ``tuner run`` and
        every study.

        Parameters
        ----------
        scenarios : list of Scenario
            The scenarios, with their resolved settings.
        bounds : BoundsSchema, optional
            Gain bounds (default: the default bounds).
        fixed : dict, optional
            Gains held fixed, by name.
        constraints : dict, optional
            Constraints in the Objective's form, instead of this section's.
        tune : sequence of str
            Structure parameters tuned with the gains.
        schedule : GainSchedule, optional
            The gains' schedule.
        """
        if constraints is None:
            constraints = self.constraints.bounds()
        return _to_objective(self, scenarios, bounds, fixed, aggregate=self.aggregate,
                             saturation_weight=self.saturation_weight,
                             uncertainty=(None if self.uncertainty is None
                                          else self.uncertainty.to_uncertainty()),
                             constraints=constraints, tune=tuple(tune), schedule=schedule)


def _to_objective(section, scenarios, bounds, fixed, **more):
    """The :class:`~tuner.objective.Objective` of an objective section (a study's or a
    hardware config's): the keys they share, and ``more`` of the study's."""
    return Objective(list(scenarios), weights=dict(section.weights),
                     bounds=(bounds or BoundsSchema()).as_dict(), fixed=dict(fixed or {}),
                     effort_weight=section.effort_weight,
                     target=None if section.target is None else section.target.mapping(), **more)


class BoundsSchema(Strict):
    """Box bounds [low, high] of each gain, and of the structure parameters a study tunes."""

    kp: Range = Field(list(DEFAULT_BOUNDS["kp"]), description="Bounds of Kp.")
    ki: Range = Field(list(DEFAULT_BOUNDS["ki"]), description="Bounds of Ki.")
    kd: Range = Field(list(DEFAULT_BOUNDS["kd"]), description="Bounds of Kd.")
    b: Optional[Range] = Field(None, description="Bounds of the set-point weight b (default [0, 1]).")
    c: Optional[Range] = Field(None, description="Bounds of the derivative's set-point weight c "
                                                 "(default [0, 1]).")
    kff: Optional[Range] = Field(None, description="Bounds of the reference feedforward kff "
                                                   "(needed to tune it).")
    kdff: Optional[Range] = Field(None, description="Bounds of the measured-disturbance "
                                                    "feedforward kdff (default [-2, 1]).")
    tf: Optional[Range] = Field(None, description="Bounds of the derivative filter Tf (s); "
                                                  "default 0..0.1 Tu for a plant, needed for the robot.")

    @model_validator(mode="after")
    def _nonempty(self):
        for key, value in self.as_dict().items():
            lo, hi = value
            if not lo < hi:
                raise ValueError(f"{key}: empty range [{lo}, {hi}] (need low < high)")
        return self

    def as_dict(self):
        """``{parameter: (low, high)}`` of the parameters given."""
        return {g: tuple(v) for g, v in self.model_dump().items() if v is not None}


class GainsSchema(Strict):
    """A gain triple."""

    kp: Finite = Field(description="Proportional gain.")
    ki: Finite = Field(description="Integral gain.")
    kd: Finite = Field(description="Derivative gain.")


class FixedSchema(Strict):
    """Gains held fixed (how P, PI and PD are expressed)."""

    kp: Optional[Finite] = Field(None, description="Fixed Kp.")
    ki: Optional[Finite] = Field(None, description="Fixed Ki.")
    kd: Optional[Finite] = Field(None, description="Fixed Kd.")

    def as_dict(self):
        """``{gain: value}`` of the gains held fixed."""
        return {g: v for g, v in self.model_dump().items() if v is not None}


class StudyFixedSchema(FixedSchema):
    """Gains and structure parameters held fixed."""

    b: Optional[Finite] = Field(None, description="Fixed set-point weight b of the proportional term.")
    c: Optional[Finite] = Field(None, description="Fixed set-point weight c of the derivative term.")
    kff: Optional[Finite] = Field(None, description="Fixed reference feedforward gain.")
    kdff: Optional[Finite] = Field(None, description="Fixed measured-disturbance feedforward gain.")
    tf: Optional[NonNegative] = Field(None, description="Fixed derivative filter time constant (s).")


class _EngineEntry(Strict):
    """Base of the engine entries: the one translation of an entry into an engine."""

    def to_engine(self, *, seed=0, start=None, scratch=False, **runtime):
        """The engine this entry describes.

        Parameters
        ----------
        seed : int
            The study's seed, used when the entry sets none.
        start : dict, optional
            Start gains (the study's reference gains).
        scratch : bool
            A short run nobody resumes (one of many in a study): the engine's
            ``scratch_settings`` apply (optuna keeps its trials in memory).
        **runtime
            Settings a run supplies (optuna's storage URL, study name, resume, workers).
        """
        from tuner.engines import ENGINES, make_engine

        kwargs = self.model_dump(exclude={"name", "label"})
        if kwargs["seed"] is None:
            kwargs["seed"] = seed
        if start is not None:
            kwargs["start"] = dict(start)
        if scratch:
            kwargs.update(ENGINES[self.name].scratch_settings)
        kwargs.update(runtime)
        return make_engine(self.name, **kwargs)


def _engine_entry(name, cls):
    """The config entry of one engine, generated from its ``Settings`` (the one place
    its options are declared): the settings a run supplies left out, the seed
    defaulting to the study's, plus ``name`` and ``label``."""
    from pydantic import create_model

    fields = {}
    for key, f in cls.Settings.model_fields.items():
        if key in cls.runtime:
            continue
        # the field's type with its constraints (pydantic keeps them as metadata)
        annotation = cls.config_types.get(key) or (
            Annotated[(f.annotation, *f.metadata)] if f.metadata else f.annotation)
        if f.is_required() and key not in cls.config_defaults:
            fields[key] = (annotation, Field(description=f.description))
        else:
            fields[key] = (annotation, Field(cls.config_defaults.get(key, f.default),
                                             description=f.description))
    fields["seed"] = (Optional[Seed], Field(None, description=(
        "Seed of the engine's random choices (default: the study's seed).")))
    return create_model(f"{cls.__name__.replace('Engine', '')}Entry", __base__=_EngineEntry,
                        __doc__=cls.Settings.__doc__, name=(Literal[name], ...),
                        label=(_Label, None), **fields)


def _engine_entries():
    from tuner.engines import ENGINES

    return {name: _engine_entry(name, cls) for name, cls in ENGINES.items()}


#: Each engine's config entry, generated from the registry ``tuner.engines.ENGINES``.
ENGINE_ENTRIES = MappingProxyType(_engine_entries())
#: The engine names (the registry's keys).
ENGINE_NAMES = tuple(ENGINE_ENTRIES)

EngineSchema = Annotated[Union[tuple(ENGINE_ENTRIES.values())], Field(discriminator="name")]


def _network_engine(value):
    """Refuse, before the engine's own keys are read, an engine that does not tune
    several loops (its missing keys would be the wrong complaint)."""
    from tuner.engines import NETWORK_ENGINES

    name = value.get("name") if isinstance(value, dict) else getattr(value, "name", None)
    if isinstance(name, str) and name not in NETWORK_ENGINES:
        what = "does not tune several loops" if name in ENGINE_NAMES else "unknown engine"
        raise ValueError(f"name: {name!r}: {what}; a network is tuned by "
                         f"{', '.join(NETWORK_ENGINES)}")
    return value


#: An engine entry of the studies of several loops: one that tunes them (jointly, or loop
#: by loop).
NetworkEngineSchema = Annotated[EngineSchema, BeforeValidator(_network_engine)]


class OutputSchema(Strict):
    """Where results go."""

    dir: Optional[str] = Field(None, description="Output folder; default runs/<name>-<timestamp>/.")
    trajectories: bool = Field(True, description="Write trajectories.csv.")
    plots: bool = Field(True, description="Write PNG figures.")


class StudyConfig(Strict):
    """A study: scenarios, objective, bounds, reference gains and engines."""

    study: Literal["tuning"] = Field("tuning", description=(
        "Kind of study. 'tuning' (this schema) runs engines; 'hardware' is an ask/tell study; "
        "any other name is a study of tuner.studies (its registry tuner.studies.STUDIES: "
        "paper_figures, p_vs_pid, gain_schedule, ...), which validates its own keys."))
    name: Optional[str] = Field(None, description="Study name (default: the file name).")
    seed: Seed = Field(0, description="Seed shared by engines that do not set their own.")
    simulation: SimulationSchema = Field(default_factory=SimulationSchema,
                                        description="Simulation settings shared by all scenarios.")
    scenarios: Annotated[list[ScenarioSchema], Field(min_length=1)] = Field(
        default_factory=lambda: [ScenarioSchema(name="step")], description="Scenarios of the objective.")
    objective: ObjectiveSchema = Field(default_factory=ObjectiveSchema, description="Cost definition.")
    bounds: Optional[BoundsSchema] = Field(None, description=(
        "Gain bounds. Default: for the paper's robot Kp 0..30, Ki 0..40, Kd 0..6; for another "
        "plant derived from it as tuner tune derives them (the exact ultimate gain and period, "
        "the AMIGO and SIMC designs)."))
    fixed: StudyFixedSchema = Field(default_factory=StudyFixedSchema, description=(
        "Gains held fixed, and structure parameters (b, c, kff, kdff, tf) held at a value."))
    tune: list[Literal[tuple(STRUCTURE_PARAMETERS)]] = Field(default_factory=list, description=(
        "Structure parameters tuned with the gains: b and c (2-DOF PID, u = kp (b r - y) + "
        "ki I(r - y) + kd D(c r - y)), kff (reference feedforward kff r), kdff (feedforward of a "
        "measured disturbance), tf (the derivative filter). Engines that tune the gains only "
        "(classical, cvxpy, vrft) hold them at 1, 1, 0, 0, 0 and say so."))
    schedule: Optional[ScheduleSchema] = Field(None, description=(
        "Gain scheduling: every gain at every breakpoint is tuned jointly over the scenarios "
        "(results name them kp[0], kp[1], ...; bounds and fixed of a gain apply at every "
        "breakpoint). casadi tunes a schedule on the operating point; on a signal it, and "
        "classical, cvxpy and vrft always, tune one triple for every breakpoint and say so. See "
        "docs/tuning.md, Gain scheduling."))
    reference: Optional[GainsSchema] = Field(None, description=(
        "Reference gains, evaluated and used as a start; named 'paper gains' in the outputs when "
        "they are the paper's, else 'reference gains'. Default: the paper's gains for the "
        "paper's robot; for another plant its AMIGO design (else SIMC, else Ziegler-Nichols), "
        "named after the rule."))
    engines: Annotated[list[EngineSchema], Field(min_length=1)] = Field(description="Engines to run, in order.")
    output: OutputSchema = Field(default_factory=OutputSchema, description="Output options.")

    @model_validator(mode="after")
    def _consistent(self):
        names = [s.name for s in self.scenarios]
        if len(set(names)) != len(names):
            raise ValueError(f"scenarios: names must be unique (got {names})")
        for g in ("kp", "ki", "kd") if self.bounds is not None and self.reference is not None \
                else ():
            lo, hi = getattr(self.bounds, g)
            value = getattr(self.reference, g)
            fixed = getattr(self.fixed, g)
            if fixed is None and not lo <= value <= hi:
                raise ValueError(f"reference.{g}: {value} is outside bounds.{g} [{lo}, {hi}]")
        seen = {}
        for i, label in enumerate(engine_labels(self.engines)):
            if label in seen:
                j = seen[label]
                how = "" if self.engines[i].label is not None else " (its default label)"
                raise ValueError(f"engines[{i}].label: {label!r}{how} is already the label of "
                                 f"engines[{j}]; labels must be unique within a study")
            seen[label] = i
        return self

    def engine_labels(self):
        """The label of each entry of ``engines`` (see :func:`engine_labels`)."""
        return engine_labels(self.engines)

    def box(self, settings):
        """The bounds and reference gains of the study (:class:`StudyBox`), the defaults
        resolved for the plant of the first scenario (``settings``: the scenarios'
        settings by name, :meth:`scenario_settings`)."""
        return study_box(self, settings)

    def scenario_settings(self):
        """``{scenario name: SimulationSettings}`` (shared settings, then the scenario's)."""
        base = _set(self.simulation)
        out = {}
        for i, sc in enumerate(self.scenarios):
            merged = {**base, **_set(sc.settings)}
            try:
                out[sc.name] = _runnable(SimulationSettings(**merged))
            except (TypeError, ValueError) as exc:
                where = "simulation" if not _set(sc.settings) else f"scenarios[{i}].settings"
                raise ConfigError(f"{where}.{exc}") from None
        return out


@dataclass(frozen=True)
class StudyBox:
    """A study's bounds and reference gains, given or derived (see :func:`study_box`).

    Attributes
    ----------
    bounds : BoundsSchema
    reference : dict
        ``{"kp", "ki", "kd"}``.
    label : str
        What the outputs call the reference gains.
    defaults : dict
        What was not given and came from a default: ``{key: where it came from}``.
    """

    bounds: object
    reference: dict
    label: str
    defaults: dict


def study_box(cfg, settings):
    """Bounds and reference gains of a tuning study: the config's, or defaults.

    For the paper's robot (every scenario's plant): the paper's bounds and gains. For
    another plant: the bounds :func:`tuner.design.derive_bounds` gives (with the gains
    the config holds fixed) and its AMIGO design as the reference (else SIMC, else
    Ziegler-Nichols from the exact ultimate gain), named after the rule.
    """
    fixed = cfg.fixed.as_dict()
    first = settings[cfg.scenarios[0].name]
    robot = all(s.is_robot for s in settings.values())
    defaults = {}
    bounds = cfg.bounds
    reference = None if cfg.reference is None else cfg.reference.model_dump()
    label = None if reference is None else reference_label(reference)
    if robot:
        if bounds is None:
            bounds = BoundsSchema()
        if reference is None:
            reference, label = dict(PAPER_GAINS), "paper gains"
        return StudyBox(bounds=bounds, reference=reference, label=label, defaults=defaults)
    from tuner.design import STRUCTURES, derive, derive_bounds, design_start
    from tuner.rules import ziegler_nichols

    structure = next(k for k, held in STRUCTURES.items()
                     if set(held) == {g for g, v in fixed.items() if v == 0.0 and g in GAINS})
    info = derive(first, structure)
    if bounds is None:
        box = {**{g: (0.0, 1.0) for g in GAINS}, **derive_bounds(info, structure, cfg.tune)}
        bounds = BoundsSchema(**{g: list(v) for g, v in box.items()})
        defaults["bounds"] = (f"derived from the plant ({structure}: Ku {info['ku']:.4g}, "
                              f"Tu {info['tu']:.4g} s)")
    if reference is None:
        free = {g: tuple(getattr(bounds, g)) for g in GAINS if g not in fixed}
        start = design_start(info, free)
        name = "amigo" if start is not None and start == info.get("amigo") else "simc"
        if start is None:
            zn = ziegler_nichols(info["ku"], info["tu"], "PID" if structure == "PID" else "PI")
            start, name = zn.gains, "ziegler-nichols"
        reference = {g: float(fixed.get(g, np.clip(v, *getattr(bounds, g))))
                     for g, v in start.items()}
        label = DESIGN_LABELS[name]
        defaults["reference"] = f"the plant's {label}"
    return StudyBox(bounds=bounds, reference=reference, label=label, defaults=defaults)


# -- tuning on hardware (tuner ask / tuner tell) -----------------------------------

#: The metrics a logged closed-loop run determines (the saturated fraction needs the
#: controller's unsaturated demand, which a log of the applied command does not hold).
LOG_METRICS = tuple(m for m in METRIC_NAMES if m != "saturation")


class HardwareObjectiveSchema(Strict):
    """The cost of one logged run, from the same metric code as simulation."""

    weights: dict[Literal[LOG_METRICS + TARGET_METRICS], NonNegative] = Field(
        default_factory=lambda: dict(DEFAULT_WEIGHTS),
        description="Metric -> weight; the metrics of the logged run (saturation excluded).")
    effort_weight: NonNegative = Field(0.0, description="Weight of the control effort h*sum|w|.")
    target: Optional[TargetSchema] = Field(None, description="Target response of the tracking metric.")

    def to_objective(self, scenarios, *, bounds=None, fixed=None, tune=(), schedule=None):
        """The :class:`~tuner.objective.Objective` of the logged runs (the arguments as
        for :meth:`ObjectiveSchema.to_objective`)."""
        return _to_objective(self, scenarios, bounds, fixed, tune=tuple(tune), schedule=schedule)


class SafetySchema(Strict):
    """Checks every suggestion on a known model before it is handed out."""

    gain_margin_min: Annotated[float, Field(gt=1, allow_inf_nan=False)] = Field(
        SAFE_GAIN_MARGIN, description=(
        "Smallest exact (lifted) gain margin a suggestion must have on the model: the loop "
        "stays stable with all three gains multiplied by any factor up to this."))
    model: Optional[str] = Field(None, description=(
        "A YAML file with the model's plant mapping (e.g. model.yaml of `tuner identify --out`); "
        "default: the plant of `simulation` (the paper's robot when none is given)."))
    samples: PositiveInt = Field(4096, description="Points sampled for the safe-region size (--status).")
    max_draws: PositiveInt = Field(1000, description="Suggestions drawn per ask before giving up.")


class HardwareConfig(Strict):
    """Tuning on hardware: `tuner ask CONFIG --study DIR` and `tuner tell --study DIR`."""

    study: Literal["hardware"] = Field(description="Must be 'hardware'.")
    name: Optional[str] = Field(None, description="Study name (default: the file name).")
    seed: Seed = Field(0, description="Seed of the sampler (mixed with the number of trials so far).")
    simulation: SimulationSchema = Field(default_factory=SimulationSchema, description=(
        "The experiment each trial runs (h, horizon, reference, band, rules of the controller "
        "on the robot) and the loop of the known model."))
    objective: HardwareObjectiveSchema = Field(default_factory=HardwareObjectiveSchema,
                                              description="Cost of a logged run.")
    bounds: BoundsSchema = Field(default_factory=BoundsSchema, description="Search box of the gains.")
    fixed: StudyFixedSchema = Field(default_factory=StudyFixedSchema, description=(
        "Gains held fixed, and structure parameters held at a value."))
    tune: list[Literal[("b", "c", "kff", "tf")]] = Field(default_factory=list, description=(
        "Structure parameters suggested with the gains (each trial's controller must apply "
        "them; the log's command is checked with them): b, c, kff, tf. kdff needs the "
        "disturbance, which a log does not hold."))
    start: Optional[GainsSchema] = Field(None, description=(
        "The gains the robot runs now: the first suggestion (if safe; a flat table under a "
        "schedule)."))
    schedule: Optional[ScheduleSchema] = Field(None, description=(
        "Gains scheduled on the reference or the measurement: each suggestion is a table, "
        "every breakpoint's gains checked by safety as a frozen loop, and the log's command "
        "checked with the interpolated gains (docs/tuning.md, Gain scheduling)."))
    safety: Optional[SafetySchema] = Field(None, description=(
        "Check suggestions on a known model; null hands out unchecked suggestions."))
    sampler: Literal["tpe", "random"] = Field("tpe", description="optuna sampler.")
    storage: Literal["journal", "sqlite"] = Field("sqlite", description=(
        "optuna storage in the study folder: optuna.db (sqlite) or optuna.journal."))

    @model_validator(mode="after")
    def _start_inside(self):
        if self.schedule is not None and self.schedule.signal not in RUNTIME_SIGNALS:
            raise ValueError(f"schedule.signal: {self.schedule.signal}: a trial is one run at "
                             f"one operating point; schedule on {' or '.join(RUNTIME_SIGNALS)}")
        for g in ("kp", "ki", "kd"):
            lo, hi = getattr(self.bounds, g)
            if self.start is not None and getattr(self.fixed, g) is None:
                value = getattr(self.start, g)
                if not lo <= value <= hi:
                    raise ValueError(f"start.{g}: {value} is outside bounds.{g} [{lo}, {hi}]")
            fixed = getattr(self.fixed, g)
            if self.start is not None and fixed is not None and getattr(self.start, g) != fixed:
                raise ValueError(f"start.{g}: {getattr(self.start, g)} differs from fixed.{g} "
                                 f"= {fixed}")
        return self


def load_hardware_config(path):
    """Read and validate a hardware config; returns ``(HardwareConfig, SimulationSettings)``."""
    return _load_with_settings(HardwareConfig, path)


def _load_with_settings(model, path):
    """A config of ``model`` with one ``simulation`` section: ``(config, settings)``, the
    config named after its file unless it names itself."""
    path = Path(path)
    cfg = validate_config(model, path)
    try:
        settings = _runnable(SimulationSettings(**_set(cfg.simulation)))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{path}: simulation.{exc}") from None
    if cfg.name is None:
        cfg = cfg.model_copy(update={"name": path.stem})
    return cfg, settings


# -- stability maps ------------------------------------------------------------

class AxisSchema(Strict):
    """One axis of a map."""

    axis: Literal["kp", "ki", "kd"] = Field(description="The gain along this axis.")
    range: Range = Field(description="[low, high] of the gain.")
    points: Annotated[int, Field(ge=2, le=4000)] = Field(400, description="Grid points along the axis.")

    @model_validator(mode="after")
    def _nonempty(self):
        if not self.range[0] < self.range[1]:
            raise ValueError(f"range: empty range [{self.range[0]}, {self.range[1]}] (need low < high)")
        return self


class MapSchema(Strict):
    """A 2-D map over two gains with the third fixed."""

    # at least one character that is not a dot: "." and ".." would put the files outside <out>
    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.-]*[A-Za-z0-9_-][A-Za-z0-9_.-]*$")] = Field(
        description="Map name; its files go to <out>/<name>/.")
    x: AxisSchema = Field(description="Horizontal axis.")
    y: AxisSchema = Field(description="Vertical axis.")
    fixed: FixedSchema = Field(description="The third gain's value (exactly one).")
    metrics: bool = Field(True, description="Simulate every cell for overshoot, settling and steady-state error.")

    @model_validator(mode="after")
    def _axes(self):
        if self.x.axis == self.y.axis:
            raise ValueError(f"y.axis: same gain as x.axis ({self.x.axis!r})")
        third = ({"kp", "ki", "kd"} - {self.x.axis, self.y.axis}).pop()
        given = {g for g, v in self.fixed.model_dump().items() if v is not None}
        if given != {third}:
            raise ValueError(f"fixed: must give exactly the third gain {third!r} (got {sorted(given)})")
        return self


class MapConfig(Strict):
    """A stability-map study: ``tuner map CONFIG``."""

    name: Optional[str] = Field(None, description="Study name (default: the file name).")
    simulation: SimulationSchema = Field(default_factory=SimulationSchema,
                                        description="Simulation settings (paper mode by default).")
    objective: ObjectiveSchema = Field(default_factory=ObjectiveSchema,
                                      description="Weights of the simulated cost contours.")
    reference: GainsSchema = Field(default_factory=lambda: GainsSchema(**PAPER_GAINS),
                                  description="Gains marked on every map (the paper's).")
    unstable: Optional[GainsSchema] = Field(
        default_factory=lambda: GainsSchema(**PAPER_UNSTABLE_GAINS),
        description="A second marked point (the paper's unstable Kd = 5.1).")
    maps: Annotated[list[MapSchema], Field(min_length=1)] = Field(description="The maps to draw.")

    @model_validator(mode="after")
    def _unique(self):
        names = [m.name for m in self.maps]
        if len(set(names)) != len(names):
            raise ValueError(f"maps: names must be unique (got {names})")
        # the cost contours are simulated metrics only
        other = [k for k, w in self.objective.weights.items() if w and k not in METRIC_NAMES]
        if other:
            raise ValueError(f"objective.weights.{other[0]}: map cost contours take the "
                             f"simulated metrics ({', '.join(METRIC_NAMES)})")
        if self.objective.target is not None:
            raise ValueError("objective.target: map cost contours have no tracking metric")
        return self


# -- loading -------------------------------------------------------------------

# the one YAML reader (tuner/yaml_io.py); configs read through it
load_yaml = _load_yaml
parse_yaml = _parse_yaml


def validate_config(model, path):
    """Read ``path`` and validate it against a pydantic ``model`` (one-line errors).

    For study scripts with their own schema built from this module's parts.
    """
    # discriminated unions put the engine name into the path: drop it
    return validate_file(model, path, drop=tuple(ENGINE_NAMES))


def _runnable(settings):
    """``settings``, after checking it can be simulated (reference CSV readable, step != 0)."""
    from tuner.simulator import check_settings

    check_settings(settings)
    return settings


def simulation_settings(*layers, where="simulation"):
    """SimulationSettings from SimulationSchema layers (later layers win).

    Errors are :class:`ConfigError` prefixed with ``where`` (the key path).
    """
    merged = {}
    for layer in layers:
        merged.update(_set(layer) if isinstance(layer, BaseModel) else dict(layer))
    try:
        return _runnable(SimulationSettings(**merged))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}.{exc}") from None


def load_map_config(path):
    """Read and validate a map config; returns ``(MapConfig, SimulationSettings)``."""
    return _load_with_settings(MapConfig, path)


def load_config(path):
    """Read and validate a study config.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    tuple of (StudyConfig, dict of str to SimulationSettings)
        The validated config and each scenario's settings.

    Raises
    ------
    ConfigError
        One line: ``file: key.path: problem``.
    """
    path = Path(path)
    cfg = validate_config(StudyConfig, path)
    try:
        settings = cfg.scenario_settings()
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    if cfg.name is None:
        cfg = cfg.model_copy(update={"name": path.stem})
    return cfg, settings


