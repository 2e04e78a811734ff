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
from dataclasses import MISSING, fields
from pathlib import Path
from typing import Annotated, Literal, Optional, Union

import yaml
from pydantic import AfterValidator, BaseModel, Field, ValidationError, model_validator

from tuner.defaults import DEFAULT_BOUNDS, DEFAULT_WEIGHTS, PAPER_GAINS, PAPER_UNSTABLE_GAINS
from tuner._schema import (Finite, NonNegative, Positive, PositiveInt, Range, Seed, Strict,
                           format_error)
from tuner.errors import ConfigError
from tuner.metrics import CONVENTIONS, METRIC_NAMES, TARGET_METRICS, WEIGHTED_FREQUENCY_METRICS
from tuner.numerics import DERIVATIVE_RULES, INTEGRAL_RULES
from tuner.objective import (ROBUST_MODES, UNCERTAIN_PARAMETERS, Objective,
                             Uncertainty, check_uncertainty_range)
from tuner.settings import (ANTI_WINDUP, DERIVATIVE_INPUTS, REFERENCE_SHAPES, SimulationSettings,
                            rename_deprecated)

__all__ = [
    "BoundsModel",
    "EngineModel",
    "FixedModel",
    "GainsModel",
    "HardwareConfig",
    "LOG_METRICS",
    "MapConfig",
    "ObjectiveModel",
    "RESERVED_LABELS",
    "ScenarioModel",
    "SimulationModel",
    "StudyConfig",
    "TargetModel",
    "config_reference",
    "engine_labels",
    "load_config",
    "load_hardware_config",
    "load_map_config",
    "load_yaml",
    "parse_yaml",
    "reference_label",
    "simulation_settings",
    "validate_config",
]



#: The paper's hand-tuned gains, the default reference of every study and map.

#: Names the outputs already use for something else: the reference gains' row and
#: line, the set-point line, the study's seed in ``seeds`` and the time and
#: set-point columns of trajectories.csv. No engine may be labelled so.
RESERVED_LABELS = ("paper gains", "reference gains", "reference", "set-point", "study", "t", "ref")


def reference_label(gains):
    """What the outputs call a study's reference gains.

    ``"paper gains"`` when they are the paper's (10.8, 17.7, 3.2), else
    ``"reference gains"`` (the config's ``reference`` key).

    Examples
    --------
    >>> reference_label({"kp": 10.8, "ki": 17.7, "kd": 3.2})
    'paper gains'
    >>> reference_label({"kp": 5.0, "ki": 17.7, "kd": 3.2})
    'reference gains'
    """
    same = all(gains.get(g) == v for g, v in PAPER_GAINS.items())
    return "paper gains" if same else "reference gains"


def _check_label(text):
    if not text or text != text.strip() or any(not c.isprintable() for c in text):
        raise ValueError("must be a non-empty name without leading or trailing spaces, line "
                         "breaks or control characters")
    if text in RESERVED_LABELS:
        raise ValueError("names something else in the outputs (reserved: "
                         f"{', '.join(RESERVED_LABELS)})")
    return text


_Label = Annotated[Optional[Annotated[str, AfterValidator(_check_label)]], Field(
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


def _simulation_model():
    docs = _settings_docs()
    spec = {}
    for f in fields(SimulationSettings):
        default = f.default if f.default is not MISSING else None
        if f.name in _CHOICES:
            kind = Literal[_CHOICES[f.name]]
        elif f.name == "seed":
            kind = Seed
        elif f.name == "reference_csv":
            kind = Optional[str]
        elif f.name == "plant":
            kind = Optional[dict]
        elif default is None:
            kind = Optional[Finite]
        else:
            kind = Finite
        text = docs.get(f.name, "")
        if f.name == "plant":
            text = ("The plant: a mapping with one of `tf: {num: [...], den: [...]}`, `zpk: "
                    "{zeros: [...], poles: [...], gain: k}`, `ss: {A: ..., B: ..., C: ..., D: 0}` "
                    "or `robot: {r: 0.05}`, and optional `delay: seconds` (a whole number of "
                    "plant steps) and `dt: seconds` (a discrete plant, dt = dt_kin). Null is the "
                    "paper's robot with wheel radius r. See docs/plants.md.")
        spec[f.name] = (Optional[kind], Field(default=None, description=(
            f"{text} Default: {default!r}.")))
    from pydantic import create_model

    return create_model("SimulationModel", __base__=_SimulationBase, **spec)


SimulationModel = _simulation_model()


def _set(model):
    """The keys of a settings model that were given (None means: use the default)."""
    return {k: v for k, v in model.model_dump().items() if v is not None}


class ScenarioModel(Strict):
    """One named scenario: simulation settings on top of the study's ``simulation``."""

    name: str = Field(description="Scenario name, as it appears in results.json.")
    weight: NonNegative = Field(1.0, description="Weight of this scenario in the aggregate cost.")
    settings: SimulationModel = Field(default_factory=SimulationModel,
                                      description="Simulation settings for this scenario only.")


class UncertaintyModel(Strict):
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


_WeightMap = dict[Literal[METRIC_NAMES + WEIGHTED_FREQUENCY_METRICS + TARGET_METRICS], NonNegative]


class TargetModel(Strict):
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


class BoundModel(Strict):
    """Bounds on one frequency-domain metric."""

    min: Optional[Positive] = Field(None, description="Smallest allowed value.")
    max: Optional[Positive] = Field(None, description="Largest allowed value.")

    @model_validator(mode="after")
    def _given(self):
        if self.min is None and self.max is None:
            raise ValueError("needs min or max")
        if self.min is not None and self.max is not None and not self.min < self.max:
            raise ValueError(f"min: must be < max (got {self.min}, {self.max})")
        return self


class ConstraintsModel(Strict):
    """Constraints on frequency-domain metrics of every scenario's linear loop
    (docs/plants.md); phase_margin, ms and mt need a time-invariant integral rule."""

    gain_margin: Optional[BoundModel] = Field(None, description=(
        "Exact gain margin: the factor on all three gains at which the loop loses stability."))
    phase_margin: Optional[BoundModel] = Field(None, description="Phase margin (degrees).")
    ms: Optional[BoundModel] = Field(None, description="Peak sensitivity max|1/(1 + L)|.")
    mt: Optional[BoundModel] = Field(None, description="Peak complementary sensitivity max|L/(1 + L)|.")

    def bounds(self):
        """The given constraints as :class:`~tuner.objective.Objective` takes them,
        ``{metric: {"min": .., "max": ..}}`` (only the sides given)."""
        return {k: {b: v for b, v in c.items() if v is not None}
                for k, c in self.model_dump().items() if c is not None}


class ObjectiveModel(Strict):
    """How the cost is formed from the metrics."""

    weights: _WeightMap = Field(default_factory=lambda: dict(DEFAULT_WEIGHTS),
                                description="Metric -> weight (per %, s, m, ...).")
    aggregate: Literal["sum", "worst"] = Field("sum", description="Weighted sum or worst case over scenarios.")
    effort_weight: NonNegative = Field(0.0, description="Weight of the control effort h*sum|w|.")
    saturation_weight: NonNegative = Field(0.0, description="Weight of the saturated fraction of steps.")
    uncertainty: Optional[UncertaintyModel] = Field(None, description="Robust cost over sampled plants.")
    constraints: ConstraintsModel = Field(default_factory=ConstraintsModel, description=(
        "Bounds on frequency-domain metrics, e.g. {ms: {max: 1.4}, phase_margin: {min: 45}}; "
        "violations are priced (or handled natively by optuna and casadi)."))
    target: Optional[TargetModel] = Field(None, description=(
        "Target response of the tracking metric h*sum (x - x_target)^2 (weights: {tracking: 1}): "
        "{model: {tf: ...}} or {csv: response.csv}."))

    def to_objective(self, scenarios, *, bounds=None, fixed=None, constraints=None):
        """The :class:`~tuner.objective.Objective` this section describes.

        The one translation of an objective section, used by ``tuner run`` and
        every study.

        Parameters
        ----------
        scenarios : list of Scenario
            The scenarios, with their resolved settings.
        bounds : BoundsModel, optional
            Gain bounds (default: the default bounds).
        fixed : dict, optional
            Gains held fixed, by name.
        constraints : dict, optional
            Constraints in the Objective's form, instead of this section's.
        """
        bounds = (bounds or BoundsModel()).as_dict()
        if constraints is None:
            constraints = self.constraints.bounds()
        return Objective(list(scenarios), weights=dict(self.weights), aggregate=self.aggregate,
                         bounds=bounds, fixed=dict(fixed or {}), effort_weight=self.effort_weight,
                         saturation_weight=self.saturation_weight,
                         uncertainty=(None if self.uncertainty is None
                                      else self.uncertainty.to_uncertainty()),
                         constraints=constraints,
                         target=None if self.target is None else self.target.mapping())


class BoundsModel(Strict):
    """Box bounds [low, high] of each gain."""

    kp: Range = Field(list(DEFAULT_BOUNDS["kp"]), description="Bounds of Kp.")
    ki: Range = Field(list(DEFAULT_BOUNDS["ki"]), description="Bounds of Ki.")
    kd: Range = Field(list(DEFAULT_BOUNDS["kd"]), description="Bounds of Kd.")

    @model_validator(mode="after")
    def _nonempty(self):
        for key in ("kp", "ki", "kd"):
            lo, hi = getattr(self, key)
            if not lo < hi:
                raise ValueError(f"{key}: empty range [{lo}, {hi}] (need low < high)")
        return self

    def as_dict(self):
        """``{gain: (low, high)}``."""
        return {g: tuple(v) for g, v in self.model_dump().items()}


class GainsModel(Strict):
    """A gain triple."""

    kp: Finite = Field(description="Proportional gain.")
    ki: Finite = Field(description="Integral gain.")
    kd: Finite = Field(description="Derivative gain.")


class FixedModel(Strict):
    """Gains held fixed (how P, PI and PD are expressed)."""

    kp: Optional[Finite] = Field(None, description="Fixed Kp.")
    ki: Optional[Finite] = Field(None, description="Fixed Ki.")
    kd: Optional[Finite] = Field(None, description="Fixed Kd.")

    def as_dict(self):
        """``{gain: value}`` of the gains held fixed."""
        return {g: v for g, v in self.model_dump().items() if v is not None}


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

EngineModel = Annotated[Union[tuple(ENGINE_ENTRIES.values())], Field(discriminator="name")]


class OutputModel(Strict):
    """Where results go."""

    dir: Optional[str] = Field(None, description="Output folder; default runs/<name>-<timestamp>/.")
    trajectories: bool = Field(True, description="Write trajectories.csv.")
    plots: bool = Field(True, description="Write PNG figures.")


class StudyConfig(Strict):
    """A study: scenarios, objective, bounds, reference gains and engines."""

    study: Literal["tuning"] = Field("tuning", description=(
        "Kind of study. 'tuning' (this schema) runs engines; 'hardware' is an ask/tell study; "
        "any other name is a study of tuner.studies (paper_figures, p_vs_pid, numerics, "
        "robot_from_data, plants), which validates its own keys."))
    name: Optional[str] = Field(None, description="Study name (default: the file name).")
    seed: Seed = Field(0, description="Seed shared by engines that do not set their own.")
    simulation: SimulationModel = Field(default_factory=SimulationModel,
                                        description="Simulation settings shared by all scenarios.")
    scenarios: Annotated[list[ScenarioModel], Field(min_length=1)] = Field(
        default_factory=lambda: [ScenarioModel(name="step")], description="Scenarios of the objective.")
    objective: ObjectiveModel = Field(default_factory=ObjectiveModel, description="Cost definition.")
    bounds: BoundsModel = Field(default_factory=BoundsModel, description="Gain bounds.")
    fixed: FixedModel = Field(default_factory=FixedModel, description="Gains held fixed.")
    reference: GainsModel = Field(default_factory=lambda: GainsModel(**PAPER_GAINS), description=(
        "Reference gains, evaluated and used as a start; named 'paper gains' in the outputs when "
        "they are the paper's (the default), else 'reference gains'."))
    engines: Annotated[list[EngineModel], Field(min_length=1)] = Field(description="Engines to run, in order.")
    output: OutputModel = Field(default_factory=OutputModel, description="Output options.")

    @model_validator(mode="after")
    def _consistent(self):
        names = [s.name for s in self.scenarios]
        if len(set(names)) != len(names):
            raise ValueError(f"scenarios: names must be unique (got {names})")
        for g in ("kp", "ki", "kd"):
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


# the settings whose value alone names the method ("cmaes", not "sampler=cmaes")
_BARE_SETTINGS = ("sampler", "rule")


def _qualifier(key, value):
    if value is None or value is False:
        return None
    if value is True:
        return key.replace("_", "-")
    if key in _BARE_SETTINGS:
        return str(value)
    if isinstance(value, float):
        value = f"{value:g}"
    elif isinstance(value, list):
        value = "[" + ", ".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value) + "]"
    return f"{key}={value}"


def engine_labels(engines):
    """The label of each engine entry: its own ``label``, or a default.

    The default is the engine name when the study has one entry of that
    engine. Entries of the same engine are told apart by the settings in which
    they differ, in schema order: a choice of method by its value (``sampler``,
    ``rule``), a switch that is on by its name (``multi-objective``), any other
    setting as ``key=value``; entries that do not differ at all are numbered
    (``optuna #2``). Uniqueness is checked by :class:`StudyConfig`.

    Parameters
    ----------
    engines : sequence of engine config models

    Returns
    -------
    list of str

    Examples
    --------
    >>> labels = StudyConfig.model_validate({"engines": [
    ...     {"name": "optuna", "sampler": "cmaes"}, {"name": "nelder-mead"},
    ...     {"name": "optuna", "multi_objective": True}]}).engine_labels()
    >>> labels
    ['optuna (cmaes)', 'nelder-mead', 'optuna (tpe, multi-objective)']
    """
    dumps = [e.model_dump(exclude={"label"}) for e in engines]
    out = []
    for i, (engine, d) in enumerate(zip(engines, dumps)):
        if engine.label is not None:
            out.append(engine.label)
            continue
        same = [x for x in dumps if x["name"] == d["name"]]
        if len(same) == 1:
            out.append(d["name"])
            continue
        keys = [k for k in d if k != "name" and any(x[k] != d[k] for x in same)]
        words = [w for w in (_qualifier(k, d[k]) for k in keys) if w]
        label = f"{d['name']} ({', '.join(words)})" if words else d["name"]
        twins = [j for j, x in enumerate(dumps) if x == d and engines[j].label is None]
        if len(twins) > 1:
            label += f" #{twins.index(i) + 1}"
        out.append(label)
    return out


# -- tuning on hardware (tuner ask / tuner tell) -----------------------------------

#: The metrics a logged closed-loop run determines (the saturated fraction needs the
#: controller's unsaturated demand, which a log of the applied command does not hold).
LOG_METRICS = tuple(m for m in METRIC_NAMES if m != "saturation")


class HardwareObjectiveModel(Strict):
    """The cost of one logged run, from the same metric code as simulation."""

    weights: dict[Literal[LOG_METRICS + TARGET_METRICS], NonNegative] = Field(
        default_factory=lambda: dict(DEFAULT_WEIGHTS),
        description="Metric -> weight; the metrics of the logged run (saturation excluded).")
    effort_weight: NonNegative = Field(0.0, description="Weight of the control effort h*sum|w|.")
    target: Optional[TargetModel] = Field(None, description="Target response of the tracking metric.")


class SafetyModel(Strict):
    """Checks every suggestion on a known model before it is handed out."""

    gain_margin_min: Annotated[float, Field(gt=1, allow_inf_nan=False)] = Field(2.0, description=(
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
    simulation: SimulationModel = Field(default_factory=SimulationModel, description=(
        "The experiment each trial runs (h, horizon, reference, band, rules of the controller "
        "on the robot) and the loop of the known model."))
    objective: HardwareObjectiveModel = Field(default_factory=HardwareObjectiveModel,
                                              description="Cost of a logged run.")
    bounds: BoundsModel = Field(default_factory=BoundsModel, description="Search box of the gains.")
    fixed: FixedModel = Field(default_factory=FixedModel, description="Gains held fixed.")
    start: Optional[GainsModel] = Field(None, description=(
        "The gains the robot runs now: the first suggestion (if safe)."))
    safety: Optional[SafetyModel] = Field(None, description=(
        "Check suggestions on a known model; null hands out unchecked suggestions."))
    sampler: Literal["tpe", "random"] = Field("tpe", description="optuna sampler.")
    storage: Literal["journal", "sqlite"] = Field("sqlite", description=(
        "optuna storage in the study folder: optuna.db (sqlite) or optuna.journal."))

    @model_validator(mode="after")
    def _start_inside(self):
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

class AxisModel(Strict):
    """One axis of a map."""

    axis: Literal["kp", "ki", "kd"] = Field(description="The gain along this axis.")
    range: Range = Field(description="[low, high] of the gain.")
    points: Annotated[int, Field(ge=2, le=4000)] = Field(400, description="Grid points along the axis.")

    @model_validator(mode="after")
    def _nonempty(self):
        if not self.range[0] < self.range[1]:
            raise ValueError(f"range: empty range [{self.range[0]}, {self.range[1]}] (need low < high)")
        return self


class MapModel(Strict):
    """A 2-D map over two gains with the third fixed."""

    # at least one character that is not a dot: "." and ".." would put the files outside <out>
    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.-]*[A-Za-z0-9_-][A-Za-z0-9_.-]*$")] = Field(
        description="Map name; its files go to <out>/<name>/.")
    x: AxisModel = Field(description="Horizontal axis.")
    y: AxisModel = Field(description="Vertical axis.")
    fixed: FixedModel = Field(description="The third gain's value (exactly one).")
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
    simulation: SimulationModel = Field(default_factory=SimulationModel,
                                        description="Simulation settings (paper mode by default).")
    objective: ObjectiveModel = Field(default_factory=ObjectiveModel,
                                      description="Weights of the simulated cost contours.")
    reference: GainsModel = Field(default_factory=lambda: GainsModel(**PAPER_GAINS),
                                  description="Gains marked on every map (the paper's).")
    unstable: Optional[GainsModel] = Field(
        default_factory=lambda: GainsModel(**PAPER_UNSTABLE_GAINS),
        description="A second marked point (the paper's unstable Kd = 5.1).")
    maps: Annotated[list[MapModel], Field(min_length=1)] = Field(description="The maps to draw.")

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

class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate keys instead of keeping the last one."""


def _mapping(loader, node, deep=False):
    seen = set()
    for key_node, _ in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":
            continue  # '<<: *anchor' merge keys: construct_mapping merges them (own keys win)
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            mark = key_node.start_mark
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", mark)
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping)
# YAML 1.1 (PyYAML) reads 1e-6 and 1E+3 as strings: accept exponents without a dot as floats
_UniqueKeyLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def load_yaml(path):
    """Read a YAML mapping; every failure is a one-line :class:`ConfigError`."""
    from tuner.io import read_input
    from tuner.limits import MAX_YAML_BYTES

    path = Path(path)
    return parse_yaml(read_input(path, "a YAML file", ConfigError, limit=MAX_YAML_BYTES), path)


def parse_yaml(text, name):
    """:func:`load_yaml` of a text (safe YAML, duplicate keys refused); ``name`` names it
    in errors.

    Examples
    --------
    >>> parse_yaml("tf: {num: [1], den: [1, 1]}", "pasted")
    {'tf': {'num': [1], 'den': [1, 1]}}
    >>> parse_yaml("a: 1\\na: 2", "pasted")
    Traceback (most recent call last):
    ...
    tuner.errors.ConfigError: pasted:2:1: YAML syntax error: duplicate key 'a'
    """
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f":{mark.line + 1}:{mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{name}{where}: YAML syntax error: {problem}") from None
    if data is None:
        raise ConfigError(f"{name}: empty config file")
    if not isinstance(data, dict):
        raise ConfigError(f"{name}: the top level must be a mapping of keys (got {type(data).__name__})")
    return data


def _format_error(err, model):
    # discriminated unions put the engine name into the path: drop it
    return format_error(err, drop=tuple(ENGINE_NAMES))


def validate_config(model, path):
    """Read ``path`` and validate it against a pydantic ``model`` (one-line errors).

    For study scripts with their own schema built from this module's parts.
    """
    path = Path(path)
    data = load_yaml(path)
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{path}: {_format_error(exc.errors()[0], model)}") from None


def _runnable(settings):
    """``settings``, after checking it can be simulated (reference CSV readable, step != 0)."""
    from tuner.simulator import check_settings

    check_settings(settings)
    return settings


def simulation_settings(*layers, where="simulation"):
    """SimulationSettings from SimulationModel layers (later layers win).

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


def config_reference():
    """Markdown reference of every config key, generated from the schema."""
    from tuner.relay_experiment import RelayExperiment

    lines = ["# Configuration reference", "",
             "Generated from `tuner/config.py` by `python -m tuner.config` — do not edit by hand.",
             "Unknown keys are errors; numbers must be finite; types are not coerced.", ""]
    seen = set()

    def walk(model, prefix):
        if model.__name__ in seen and prefix:
            return
        lines.append(f"## `{prefix or '<top level>'}` ({model.__name__})")
        lines.append("")
        if model.__doc__:
            lines.append(model.__doc__.strip().splitlines()[0])
            lines.append("")
        lines.append("| key | type | default | description |")
        lines.append("|---|---|---|---|")
        nested = []
        for name, f in model.model_fields.items():
            kind = _type_name(f.annotation)
            default = "required" if f.is_required() else (
                "{}" if f.default_factory is not None else repr(f.default))
            if f.default_factory is not None:
                try:
                    value = f.default_factory()
                    if isinstance(value, list):
                        value = [v.model_dump(exclude_none=True) if isinstance(v, BaseModel) else v
                                 for v in value]
                    elif isinstance(value, BaseModel):
                        value = value.model_dump(exclude_none=True)
                    default = repr(value)
                except TypeError:
                    default = "{}"
            desc = (f.description or "").replace("|", "\\|")
            lines.append(f"| `{name}` | {kind} | `{default}` | {desc} |")
            for sub in _models_in(f.annotation):
                nested.append((sub, f"{prefix + '.' if prefix else ''}{name}"))
        lines.append("")
        seen.add(model.__name__)
        for sub, where in nested:
            walk(sub, where)

    walk(StudyConfig, "")
    lines += ["# Map configs (`tuner map`)", ""]
    walk(MapConfig, "")
    lines += ["# Hardware configs (`tuner ask`, `tuner tell`)", ""]
    walk(HardwareConfig, "")
    lines += ["# Relay experiments (`--relay RELAY.yaml`; docs/relay.md)", ""]
    walk(RelayExperiment, "")
    return "\n".join(lines) + "\n"


def _type_name(annotation):
    return f"`{_spell(annotation)}`".replace("|", "\\|")


def _spell(a):
    """Readable spelling of a type annotation."""
    import typing

    origin = typing.get_origin(a)
    args = typing.get_args(a)
    if origin is typing.Annotated:
        return _spell(args[0])
    if origin is Literal:
        return " | ".join(repr(v) for v in args)
    if origin is Union:
        parts = [_spell(x) for x in args if x is not type(None)]
        text = " | ".join(parts)
        return f"{text} | null" if type(None) in args else text
    if origin in (list, dict):
        return f"{origin.__name__}[{', '.join(_spell(x) for x in args)}]"
    return getattr(a, "__name__", repr(a))


def _models_in(annotation):
    found = []

    def visit(a):
        if isinstance(a, type) and issubclass(a, BaseModel):
            found.append(a)
            return
        for arg in getattr(a, "__args__", ()) or ():
            visit(arg)
        meta = getattr(a, "__metadata__", None)
        if meta:
            visit(a.__origin__)

    visit(annotation)
    return found


if __name__ == "__main__":  # python -m tuner.config > docs/config.md
    import sys

    # import the module proper, so class names are not spelt __main__.X
    from tuner.config import config_reference as _reference

    sys.stdout.write(_reference())
