"""Strict schemas for the YAML study configs (``configs/*.yaml``).

Every key is checked: unknown keys are rejected, types must match exactly (no
string-to-number coercion), numbers must be finite, ranges must be non-empty,
and simulation settings go through the same validation as
:class:`~tuner.settings.SimulationSettings`. Errors are one line naming the
file, the full key path and the problem, e.g.
``configs/x.yaml: engines[1].budget: must be > 0 (got -5)``.
"""

import re
from dataclasses import MISSING, fields
from pathlib import Path
from types import MappingProxyType
from typing import Annotated, Literal, Optional, Union

import yaml
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, model_validator

from tuner.errors import ConfigError
from tuner.metrics import CONVENTIONS, METRIC_NAMES, TARGET_METRICS, WEIGHTED_FREQUENCY_METRICS
from tuner.numerics import DERIVATIVE_RULES, INTEGRAL_RULES
from tuner.settings import ANTI_WINDUP, DERIVATIVE_INPUTS, SCENARIOS, SimulationSettings
from tuner.vrft import PREFILTERS

__all__ = [
    "BoundsModel",
    "EngineModel",
    "FixedModel",
    "GainsModel",
    "HardwareConfig",
    "LOG_METRICS",
    "MapConfig",
    "ObjectiveModel",
    "PAPER_GAINS",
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
    "reference_label",
    "simulation_settings",
    "validate_config",
]

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
PositiveInt = Annotated[int, Field(gt=0)]
Seed = Annotated[int, Field(ge=0)]
Range = Annotated[list[Finite], Field(min_length=2, max_length=2)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


#: The paper's hand-tuned gains, the default reference of every study and map.
PAPER_GAINS = MappingProxyType({"kp": 10.8, "ki": 17.7, "kd": 3.2})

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
    "scenario": SCENARIOS, "anti_windup": ANTI_WINDUP, "convention": CONVENTIONS,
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

    return create_model("SimulationModel", __base__=_Strict, **spec)


SimulationModel = _simulation_model()


def _set(model):
    """The keys of a settings model that were given (None means: use the default)."""
    return {k: v for k, v in model.model_dump().items() if v is not None}


class ScenarioModel(_Strict):
    """One named scenario: simulation settings on top of the study's ``simulation``."""

    name: str = Field(description="Scenario name, as it appears in results.json.")
    weight: NonNegative = Field(1.0, description="Weight of this scenario in the aggregate cost.")
    settings: SimulationModel = Field(default_factory=SimulationModel,
                                      description="Simulation settings for this scenario only.")


class UncertaintyModel(_Strict):
    """Sampled plant parameters for a robust cost."""

    samples: PositiveInt = Field(8, description="Plants per scenario (the nominal one included).")
    seed: Seed = Field(0, description="Seed of the plant draws.")
    robust: Literal["mean", "worst"] = Field("mean", description="Combine samples by mean or worst case.")
    r: Optional[Range] = Field(None, description="Range [low, high] of the wheel radius (m).")
    dt_kin: Optional[Range] = Field(None, description="Range [low, high] of the kinematic step (s).")
    motor_tau: Optional[Range] = Field(None, description="Range [low, high] of the motor lag (s).")

    @model_validator(mode="after")
    def _ranges(self):
        for key in ("r", "dt_kin", "motor_tau"):
            value = getattr(self, key)
            if value is not None and not value[0] <= value[1]:
                raise ValueError(f"{key}: empty range [{value[0]}, {value[1]}]")
            # every draw becomes a SimulationSettings value: r, dt_kin > 0, motor_tau >= 0
            if value is not None and not (value[0] >= 0 if key == "motor_tau" else value[0] > 0):
                bound = ">= 0" if key == "motor_tau" else "> 0"
                raise ValueError(f"{key}: low end must be {bound} (got {value[0]})")
        return self


_WeightMap = dict[Literal[METRIC_NAMES + WEIGHTED_FREQUENCY_METRICS + TARGET_METRICS], NonNegative]


class TargetModel(_Strict):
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


class BoundModel(_Strict):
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


class ConstraintsModel(_Strict):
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


class ObjectiveModel(_Strict):
    """How the cost is formed from the metrics."""

    weights: _WeightMap = Field(default_factory=lambda: {"overshoot": 1.0, "settling_time": 1.0,
                                                         "steady_state_error": 100.0},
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


class BoundsModel(_Strict):
    """Box bounds [low, high] of each gain."""

    kp: Range = Field([0.0, 30.0], description="Bounds of Kp.")
    ki: Range = Field([0.0, 40.0], description="Bounds of Ki.")
    kd: Range = Field([0.0, 6.0], description="Bounds of Kd.")

    @model_validator(mode="after")
    def _nonempty(self):
        for key in ("kp", "ki", "kd"):
            lo, hi = getattr(self, key)
            if not lo < hi:
                raise ValueError(f"{key}: empty range [{lo}, {hi}] (need low < high)")
        return self


class GainsModel(_Strict):
    """A gain triple."""

    kp: Finite = Field(description="Proportional gain.")
    ki: Finite = Field(description="Integral gain.")
    kd: Finite = Field(description="Derivative gain.")


class FixedModel(_Strict):
    """Gains held fixed (how P, PI and PD are expressed)."""

    kp: Optional[Finite] = Field(None, description="Fixed Kp.")
    ki: Optional[Finite] = Field(None, description="Fixed Ki.")
    kd: Optional[Finite] = Field(None, description="Fixed Kd.")


class NelderMeadModel(_Strict):
    """scipy Nelder–Mead with bounds and seeded restarts."""

    name: Literal["nelder-mead"]
    budget: PositiveInt = Field(600, description="Maximum evaluations over all restarts.")
    restarts: PositiveInt = Field(4, description="Starts: the reference gains, then random ones.")
    xatol: Positive = Field(1e-4, description="Simplex size tolerance.")
    fatol: Positive = Field(1e-6, description="Cost tolerance.")
    seed: Optional[Seed] = Field(None, description="Seed (default: the study's seed).")
    label: _Label


class OptunaModel(_Strict):
    """optuna search, evaluated in batches."""

    name: Literal["optuna"]
    sampler: Literal["tpe", "gp", "cmaes", "random", "nsga2"] = Field(
        "tpe", description="Sampler; 'gp' needs the gp extra (PyTorch); 'nsga2' is multi-objective.")
    trials: PositiveInt = Field(300, description="Finished trials wanted.")
    batch: PositiveInt = Field(16, description="Trials simulated together per round.")
    storage: str = Field("journal", description=(
        "'journal' (optuna.journal in the output folder, written once per batch by a single "
        "process), 'sqlite' (optuna.db in the output folder), 'memory' (not resumable), or a "
        "database URL such as postgresql+psycopg2://user:pw@host/db "
        "(pip install 'tuner[postgres]'). All but 'memory' resume with --resume and are shared "
        "by --workers N."))
    multi_objective: bool = Field(False, description="Pareto front of (overshoot, settling time).")
    seed: Optional[Seed] = Field(None, description="Seed (default: the study's seed).")
    label: _Label


class CasadiModel(_Strict):
    """The loop unrolled in CasADi, smooth surrogates, Jury constraints, IPOPT."""

    name: Literal["casadi"]
    starts: PositiveInt = Field(3, description="IPOPT starts: the reference gains, then seeded draws.")
    max_iter: PositiveInt = Field(200, description="IPOPT iterations per start.")
    margin: Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)] = Field(
        1e-3, description="Stability margin: eigenvalues kept inside radius 1 - margin.")
    softmax_sharpness: Positive = Field(10.0, description="Sharpness of the soft maximum (overshoot).")
    surrogate: Literal["itae", "band"] = Field("itae", description="Smooth settling-time surrogate.")
    band_softness: Positive = Field(0.25, description="Softness of the smoothed band indicator.")
    tol: Positive = Field(1e-6, description="IPOPT tolerance.")
    seed: Optional[Seed] = Field(None, description="Seed (default: the study's seed).")
    label: _Label


class CvxpyModel(_Strict):
    """Convex-concave PID design on the frequency response (Hast et al., ECC 2013)."""

    name: Literal["cvxpy"]
    ms: Annotated[float, Field(gt=1, allow_inf_nan=False)] = Field(1.4, description="Sensitivity bound Ms (> 1).")
    sweep: list[Annotated[float, Field(gt=1, allow_inf_nan=False)]] = Field(
        [1.2, 1.6, 2.0], description="Further Ms values designed and compared in the time domain.")
    select: Literal["cost", "ms"] = Field("cost", description="Report the lowest-cost design or the one at ms.")
    mks: Optional[Positive] = Field(None, description="Bound on |C*S| (none if null).")
    n_freq: Annotated[int, Field(ge=8)] = Field(200, description="Frequency grid points.")
    max_iter: PositiveInt = Field(30, description="Convex-concave iterations per Ms.")
    tol: Positive = Field(1e-6, description="Relative gain change that ends the iteration.")
    prox: NonNegative = Field(1e-3, description="Weight of the proximal term.")
    solver: Literal["CLARABEL", "SCS", "ECOS", "OSQP", "HIGHS"] = Field("CLARABEL", description="cvxpy solver.")
    seed: Optional[Seed] = Field(None, description="Accepted for the common interface (deterministic).")
    label: _Label


class ClassicalModel(_Strict):
    """Rule-based baselines: SIMC for integrating processes, Ziegler–Nichols from the exact Ku."""

    name: Literal["classical"]
    rule: Literal["simc", "zn-pid", "zn-pi", "best"] = Field("best", description="Rule; 'best' tries all.")
    tau_c: Optional[Union[Literal["auto"], NonNegative]] = Field(
        None, description="SIMC closed-loop time constant (s); null = theta; 'auto' = smallest inside the bounds.")
    theta: Optional[Positive] = Field(None, description="SIMC effective delay (s); null = h.")
    seed: Optional[Seed] = Field(None, description="Accepted for the common interface (deterministic).")
    label: _Label


class VrftModel(_Strict):
    """Virtual reference feedback tuning from a logged experiment (docs/data.md)."""

    name: Literal["vrft"]
    log: str = Field(description=(
        "The experiment: CSV with columns t,u,y (and r), sampled at the controller step h."))
    reference_model: dict = Field(description=(
        "The wanted closed loop: a plant mapping, e.g. {tf: {num: [...], den: [...]}} "
        "(continuous, or discrete with dt = h)."))
    prefilter: Literal[PREFILTERS] = Field("model", description="VRFT prefilter L.")
    instrument: Optional[str] = Field(None, description=(
        "A second experiment (same input, independent noise) for instrumental variables."))
    ar_order: PositiveInt = Field(10, description="AR order of the 'spectrum' prefilter.")
    seed: Optional[Seed] = Field(None, description="Accepted for the common interface (deterministic).")
    label: _Label


#: The engine names of the config schema (the discriminator of EngineModel; the keys of
#: tuner.engines.ENGINES, which imports every solver: tests keep the two equal).
ENGINE_NAMES = ("nelder-mead", "optuna", "casadi", "cvxpy", "classical", "vrft")

EngineModel = Annotated[Union[NelderMeadModel, OptunaModel, CasadiModel, CvxpyModel, ClassicalModel,
                              VrftModel], Field(discriminator="name")]


class OutputModel(_Strict):
    """Where results go."""

    dir: Optional[str] = Field(None, description="Output folder; default runs/<name>-<timestamp>/.")
    trajectories: bool = Field(True, description="Write trajectories.csv.")
    plots: bool = Field(True, description="Write PNG figures.")


class StudyConfig(_Strict):
    """A study: scenarios, objective, bounds, reference gains and engines."""

    study: Literal["tuning"] = Field("tuning", description=(
        "Kind of study. 'tuning' (this schema) runs engines; any other name runs the script "
        "studies/<name>.py beside the configs folder, which validates its own keys."))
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


class HardwareObjectiveModel(_Strict):
    """The cost of one logged run, from the same metric code as simulation."""

    weights: dict[Literal[LOG_METRICS + TARGET_METRICS], NonNegative] = Field(
        default_factory=lambda: {"overshoot": 1.0, "settling_time": 1.0,
                                 "steady_state_error": 100.0},
        description="Metric -> weight; the metrics of the logged run (saturation excluded).")
    effort_weight: NonNegative = Field(0.0, description="Weight of the control effort h*sum|w|.")
    target: Optional[TargetModel] = Field(None, description="Target response of the tracking metric.")


class SafetyModel(_Strict):
    """Checks every suggestion on a known model before it is handed out."""

    gain_margin_min: Annotated[float, Field(gt=1, allow_inf_nan=False)] = Field(2.0, description=(
        "Smallest exact (lifted) gain margin a suggestion must have on the model: the loop "
        "stays stable with all three gains multiplied by any factor up to this."))
    model: Optional[str] = Field(None, description=(
        "A YAML file with the model's plant mapping (e.g. model.yaml of `tuner identify --out`); "
        "default: the plant of `simulation` (the paper's robot when none is given)."))
    samples: PositiveInt = Field(4096, description="Points sampled for the safe-region size (--status).")
    max_draws: PositiveInt = Field(1000, description="Suggestions drawn per ask before giving up.")


class HardwareConfig(_Strict):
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
    path = Path(path)
    cfg = validate_config(HardwareConfig, path)
    try:
        settings = _runnable(SimulationSettings(**_set(cfg.simulation)))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{path}: simulation.{exc}") from None
    if cfg.name is None:
        cfg = cfg.model_copy(update={"name": path.stem})
    return cfg, settings


# -- stability maps ------------------------------------------------------------

class AxisModel(_Strict):
    """One axis of a map."""

    axis: Literal["kp", "ki", "kd"] = Field(description="The gain along this axis.")
    range: Range = Field(description="[low, high] of the gain.")
    points: Annotated[int, Field(ge=2, le=4000)] = Field(400, description="Grid points along the axis.")

    @model_validator(mode="after")
    def _nonempty(self):
        if not self.range[0] < self.range[1]:
            raise ValueError(f"range: empty range [{self.range[0]}, {self.range[1]}] (need low < high)")
        return self


class MapModel(_Strict):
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


class MapConfig(_Strict):
    """A stability-map study: ``tuner map CONFIG``."""

    name: Optional[str] = Field(None, description="Study name (default: the file name).")
    simulation: SimulationModel = Field(default_factory=SimulationModel,
                                        description="Simulation settings (paper mode by default).")
    objective: ObjectiveModel = Field(default_factory=ObjectiveModel,
                                      description="Weights of the simulated cost contours.")
    reference: GainsModel = Field(default_factory=lambda: GainsModel(**PAPER_GAINS),
                                  description="Gains marked on every map (the paper's).")
    unstable: Optional[GainsModel] = Field(
        default_factory=lambda: GainsModel(**{**PAPER_GAINS, "kd": 5.1}),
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
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"{path}: no such file")
    if path.is_dir():
        raise ConfigError(f"{path}: is a directory, not a config file")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read ({exc.__class__.__name__}: {exc})") from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f":{mark.line + 1}:{mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{path}{where}: YAML syntax error: {problem}") from None
    if data is None:
        raise ConfigError(f"{path}: empty config file")
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the top level must be a mapping of keys (got {type(data).__name__})")
    return data


def _loc(parts):
    out = ""
    for part in parts:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


_MESSAGES = {
    "greater_than": "must be > {gt}",
    "greater_than_equal": "must be >= {ge}",
    "less_than": "must be < {lt}",
    "less_than_equal": "must be <= {le}",
    "finite_number": "must be finite",
    "extra_forbidden": "unknown key",
    "missing": "required key is missing",
    "float_type": "must be a number",
    "int_type": "must be an integer",
    "string_type": "must be a string",
    "bool_type": "must be true or false",
    "list_type": "must be a list",
    "dict_type": "must be a mapping",
    "model_type": "must be a mapping",
    "too_short": "needs at least {min_length} item(s)",
    "too_long": "takes at most {max_length} item(s)",
}


def _format_error(err, model):
    kind = err["type"]
    loc = list(err["loc"])
    # discriminated unions put the engine name into the path: drop it
    if len(loc) >= 3 and loc[0] == "engines" and isinstance(loc[1], int) and isinstance(loc[2], str) \
            and loc[2] in ENGINE_NAMES:
        del loc[2]
    # Literal-keyed dicts report the key as a path element with '[key]'
    loc = [p for p in loc if p != "[key]"]
    ctx = err.get("ctx", {})
    if kind in _MESSAGES:
        msg = _MESSAGES[kind].format(**ctx)
    elif kind == "literal_error":
        msg = f"must be one of {ctx.get('expected', '')}"
    elif kind == "union_tag_invalid":
        msg = f"unknown engine {ctx.get('tag')!r}; expected one of {ctx.get('expected_tags')}"
    elif kind == "union_tag_not_found":
        msg = "needs a 'name' naming the engine"
    elif kind == "value_error":
        msg = str(ctx.get("error", err["msg"]))
        # our validators name the sub-key first: "kp: empty range" -> path.kp: empty range
        head = re.match(r"(\w+(?:\[\d+\]|\.\w+)*): (.*)", msg)
        if head:
            loc.append(head.group(1))
            msg = head.group(2)
    else:
        msg = err["msg"]
    got = ""
    if kind not in ("missing", "union_tag_not_found") and "input" in err and not isinstance(
            err["input"], (dict, BaseModel)):
        got = f" (got {err['input']!r})"
    return f"{_loc(loc) or '<top>'}: {msg}{got}"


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
    from tuner.simulate import check_settings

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
    path = Path(path)
    cfg = validate_config(MapConfig, path)
    try:
        settings = _runnable(SimulationSettings(**_set(cfg.simulation)))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{path}: simulation.{exc}") from None
    if cfg.name is None:
        cfg = cfg.model_copy(update={"name": path.stem})
    return cfg, settings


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
