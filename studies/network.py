"""Study ``network``: several PID loops around one plant, described in YAML and tuned (jointly,
or loop by loop by the engines that say so).

The config gives the plant (:mod:`tuner.network_config`: linear blocks joined by name
as python-control's ``interconnect`` joins them, a Python function named by import
path, or the paper's robot in the plane), the controllers (each measuring an output,
its set-point a signal or another controller, driving plant inputs), the network's
settings, and scenarios: the signals and undriven inputs of each run
(:func:`tuner.signals.signal_values`: numbers, steps, ramps, sines, CSV columns), its
weight and, for a nonlinear plant, the operating point its local stability and margins
are taken about. The objective (:class:`tuner.network_objective.NetworkObjective`)
weighs and bounds metrics per loop, ``"loop.metric"``; every ``"loop.kp|ki|kd"`` not
fixed is tuned, within its bounds, by the engine (auto, nelder-mead or optuna).

Run with ``tuner run CONFIG``. Outputs: ``results.json`` (the gains, the engine's
status and message, every loop's metrics per scenario, the stability and margins),
``table.csv``, ``responses.png`` (each scenario's measured outputs against their
set-points) and ``report.md``. ``configs/network_cascade.yaml`` is an example.
"""

import dataclasses
import sys
import time
from pathlib import Path
from typing import Annotated, Any, Literal, Optional, Union

import numpy as np
from pydantic import Discriminator, Field, PrivateAttr, Tag, model_validator

from tuner._schema import Finite, NonNegative, Positive, PositiveInt, Range, Seed, Strict
from tuner._schema import validate_file
from tuner.config import ENGINE_NAMES, NetworkEngineSchema
from tuner.errors import InputError
from tuner.io import default_out_dir, output_folder, write_json, write_text
from tuner.network import Network
from tuner.nonlinear import INTEGRATORS
from tuner.numerics import DERIVATIVE_RULES, INTEGRAL_RULES
from tuner.settings import STARTS
from tuner.network_config import (ControllerSchema, FunctionPlantSchema, LinearPlantSchema,
                                  RobotPlantSchema)
from tuner.study import StudyOutcome, provenance

__all__ = ["NetworkConfig", "build", "load", "run"]


#: The plant forms, by the key that marks each and the tag of its schema (a tag no config
#: key spells: error paths leave it out).
_PLANT_TAGS = {"blocks": "linear-plant", "function": "function-plant", "robot": "robot-plant"}


def _plant_kind(value):
    for cls, key in ((LinearPlantSchema, "blocks"), (FunctionPlantSchema, "function"),
                     (RobotPlantSchema, "robot")):
        if isinstance(value, cls):
            return _PLANT_TAGS[key]
    if isinstance(value, dict):
        for key, tag in _PLANT_TAGS.items():
            if key in value:
                return tag
    return None


_Plant = Annotated[Union[Annotated[LinearPlantSchema, Tag("linear-plant")],
                         Annotated[FunctionPlantSchema, Tag("function-plant")],
                         Annotated[RobotPlantSchema, Tag("robot-plant")]],
                   Discriminator(_plant_kind, custom_error_type="plant_kind",
                                 custom_error_message="give blocks (linear), function (nonlinear) "
                                                      "or robot")]


def _default(name):
    """A setting's default: the one of :class:`tuner.network.Network`."""
    return {f.name: f.default for f in dataclasses.fields(Network)}[name]


class SettingsSchema(Strict):
    """The network's settings shared by every scenario (:class:`tuner.network.Network`)."""

    h: Positive = Field(_default("h"), description="Controller step (s).")
    horizon: Positive = Field(_default("horizon"), description="Length of each scenario (s).")
    dt_kin: Optional[Positive] = Field(None, description="Plant step per sample (default h).")
    integral: Literal[tuple(INTEGRAL_RULES)] = Field(  # type: ignore[valid-type]
        _default("integral"), description="The controllers' integral rule unless they name theirs.")
    derivative: Literal[tuple(DERIVATIVE_RULES)] = Field(  # type: ignore[valid-type]
        _default("derivative"), description=(
            "The controllers' derivative rule unless they name theirs."))
    start: Literal[tuple(STARTS)] = Field(  # type: ignore[valid-type]
        _default("start"), description="Controller start-up.")
    integrator: Literal[tuple(INTEGRATORS)] = Field(  # type: ignore[valid-type]
        _default("integrator"), description="Nonlinear plants.")
    substeps: PositiveInt = Field(_default("substeps"), description=(
        "Integrator steps per plant step."))
    input_limits: dict[str, Positive] = Field(default_factory=dict, description=(
        "|u| <= limit of plant inputs after the mixing."))


class OperatingPointSchema(Strict):
    x: list[Finite] = Field(description="Plant state.")
    u: list[Finite] = Field(description="Plant inputs.")


class ScenarioSchema(Strict):
    """One run: its signals, the undriven inputs, its weight."""

    weight: NonNegative = Field(1.0, description="Weight of the scenario's cost.")
    signals: dict[str, Any] = Field(default_factory=dict, description=(
        "Named signals: a number, or {step|ramp|sine|csv: {...}} (tuner.signals)."))
    inputs: dict[str, Union[str, Finite]] = Field(default_factory=dict, description=(
        "Plant inputs no controller drives: a signal's name or a number."))
    operating_point: Optional[OperatingPointSchema] = Field(None, description=(
        "Nonlinear plants: the point of the local stability and margins."))


class NetworkConfig(Strict):
    """Config of the ``network`` study."""

    study: Literal["network"] = Field(description="Must be 'network'.")
    name: Optional[str] = Field(None, description="Study name (default: the file name).")
    seed: Seed = Field(0, description="Seed of the engine.")
    plant: _Plant = Field(description="The plant (tuner.network_config).")
    controllers: Annotated[list[ControllerSchema], Field(min_length=1)] = Field(
        description="The PID loops, each with its name.")
    settings: SettingsSchema = Field(default_factory=SettingsSchema, description=(
        "The network's settings."))
    scenarios: Annotated[dict[str, ScenarioSchema], Field(min_length=1)] = Field(
        description="The runs the gains must handle, by name.")
    weights: dict[str, NonNegative] = Field(description="Weights, as loop.metric: w.")
    constraints: dict[str, dict[Literal["min", "max"], Finite]] = Field(
        default_factory=dict, description="Bounds, as loop.metric: {min: ..., max: ...}.")
    bounds: dict[str, Range] = Field(default_factory=dict, description=(
        "[low, high] of tuned parameters (loop.kp, loop.ki, loop.kd); the ones not given are "
        "derived by sequential loop closing (tuner.network_design)."))
    fixed: dict[str, Finite] = Field(default_factory=dict, description=(
        "Parameters held (loop.kd: 0 for a PI)."))
    engine: NetworkEngineSchema = Field(description="auto, nelder-mead or optuna.")
    _built: Any = PrivateAttr(None)


    @model_validator(mode="after")
    def _buildable(self):
        # the network and the objective check names and connections: one line each
        self._built = build(self)
        return self


def build(cfg):
    """``(objective, {scenario: Network})`` of a validated config."""
    from tuner.network_analysis import OperatingPoint
    from tuner.network_objective import NetworkObjective, NetworkScenario
    from tuner.signals import signal_values

    try:
        plant = cfg.plant.system()
    except ValueError as exc:
        msg = str(exc)
        raise ValueError(msg if msg.startswith("plant") else f"plant.{msg}") from None
    controllers = [c.controller() for c in cfg.controllers]
    s = cfg.settings
    n = int(round(s.horizon / s.h))
    t = np.arange(n + 1) * s.h
    nets, scenarios = {}, []
    for name, sc in cfg.scenarios.items():
        signals = {key: signal_values(spec, t, f"scenarios.{name}.signals.{key}")
                   for key, spec in sc.signals.items()}
        net = Network(plant, controllers, signals=signals, inputs=dict(sc.inputs),
                      input_limits=dict(s.input_limits), h=s.h, horizon=s.horizon,
                      dt_kin=s.dt_kin, integral=s.integral, derivative=s.derivative,
                      start=s.start, integrator=s.integrator, substeps=s.substeps)
        op = None if sc.operating_point is None else OperatingPoint(
            tuple(sc.operating_point.x), tuple(sc.operating_point.u))
        nets[name] = net
        scenarios.append(NetworkScenario(name, net, sc.weight, op))
    bounds = {k: tuple(v) for k, v in cfg.bounds.items()}
    derived = _derived_bounds(scenarios, bounds, cfg.fixed)
    bounds.update({k: v for d in derived for k, v in d.bounds.items()})
    objective = NetworkObjective(scenarios, weights=cfg.weights, constraints=cfg.constraints,
                                 bounds=bounds, fixed=cfg.fixed, derived_bounds=derived)
    return objective, nets


def _derived_bounds(scenarios, bounds, fixed):
    """The bounds the config leaves out, derived on the first scenario that can be
    analysed (a linear plant, or an operating point): ``LoopScales`` of the loops."""
    from tuner.network_design import derive_bounds

    net = scenarios[0].network
    missing = [p for p in net.parameters if p not in bounds and p not in fixed]
    if not missing:
        return ()
    at = next((sc for sc in scenarios if sc.network.linear or sc.operating_point is not None),
              None)
    if at is None:
        raise ValueError(f"bounds.{missing[0]}: required for a nonlinear plant unless a scenario "
                         "gives an operating_point to derive it about")
    return derive_bounds(at.network, fixed=fixed, free=missing,
                         operating_point=at.operating_point)


def load(path):
    """Validate a config; returns ``(config, objective, {scenario: Network})``."""
    cfg = validate_file(NetworkConfig, path, drop=ENGINE_NAMES + tuple(_PLANT_TAGS.values()))
    objective, nets = cfg._built
    return cfg, objective, nets


def _evaluate(objective, gains):
    """Per scenario every loop's metrics, the stability and (where defined) the margins."""
    from tuner.network_analysis import loop_margins, stability
    from tuner.network_sim import simulate_network

    out = {}
    for sc in objective.scenarios:
        res = simulate_network(sc.network, gains)
        row = {"metrics": {loop: m.to_dict() for loop, m in res.metrics.items()}}
        if sc.network.linear or sc.operating_point is not None:
            st = stability(sc.network, gains, operating_point=sc.operating_point)
            row["stability"] = {"spectral_radius": st.spectral_radius, "stable": st.stable,
                                "label": st.label}
            try:
                row["margins"] = ({loop: m.to_dict() for loop, m in loop_margins(
                    sc.network, gains, operating_point=sc.operating_point).items()}
                    if st.stable else {})
            except ValueError as exc:  # a period-2 rule has no margins
                row["margins"] = {"error": str(exc)}
        out[sc.name] = row
    return out


def conclusions(doc):
    """The report's conclusions, from the numbers in ``doc``."""
    from tuner.engines import ENGINES

    by_loop = getattr(ENGINES.get(doc["engine"]), "loop_by_loop", False)
    how = "loop by loop" if by_loop else "jointly"
    if not doc["gains"]:
        return [f"{doc['engine']} gave no gains: status {doc['status']} ({doc['message']})."]
    out = [f"{doc['engine']} tuned {', '.join(doc['tuned'])} {how}: status {doc['status']} "
           f"({doc['message']}); cost {doc['cost']:.6g}."]
    for name, row in doc["scenarios"].items():
        parts = [f"{loop} IAE {m['iae']:.4g}" for loop, m in row["metrics"].items()]
        st = row.get("stability")
        if st:
            parts.append(f"spectral radius {st['spectral_radius']:.6g}, {st['label']}")
        for loop, m in row.get("margins", {}).items():
            if loop != "error":
                parts.append(f"{loop} Ms {m['ms']:.4g}")
        out.append(f"{name}: " + ", ".join(parts) + ".")
    return out


def _report(doc):
    every = {c["name"]: c.get("every", 1) for c in doc["config"].get("controllers", [])}
    loops = ", ".join(f"{n} (steps every {every[n]} samples)" if every.get(n, 1) > 1 else n
                      for n in doc["loops"])
    L = [f"# Network study ({doc['config']['name']})", "",
         f"Loops: {loops}. Wall time {doc['wall_time_s']:.1f} s.", "",
         "## Conclusions", ""] + [f"- {c}" for c in doc["conclusions"]]
    L += ["", "## Gains", "", "| parameter | value | tuned |", "|---|---|---|"]
    for k, v in doc["gains"].items():
        L.append(f"| {k} | {v:.6g} | {'yes' if k in doc['tuned'] else 'fixed'} |")
    derived = doc["objective"].get("derived_bounds") or []
    if derived:
        L += ["", "## Derived bounds", "", "Sequential loop closing, inner loops first "
              "(tuner.network_design): each loop's ultimate point with the loops inside it "
              "closed at their Tyreus–Luyben PI.", "",
              "| loop | Ku | Tu (s) | bounds |", "|---|---|---|---|"]
        for d in derived:
            box = ", ".join(f"{k} [{lo:.4g}, {hi:.4g}]" for k, (lo, hi) in d["bounds"].items())
            L.append(f"| {d['loop']} | {d['ku']:.6g} | {d['tu']:.6g} | {box or 'given'} |")
    L += ["", "## Metrics", "", "| scenario | loop | IAE | overshoot (%) | settling (s) | "
          "peak command |", "|---|---|---|---|---|---|"]
    for name, row in doc["scenarios"].items():
        for loop, m in row["metrics"].items():
            settle = "—" if m["settling_time"] is None else f"{m['settling_time']:.3g}"
            L.append(f"| {name} | {loop} | {m['iae']:.4g} | {m['overshoot']:.3g} | {settle} | "
                     f"{m['peak_w']:.3g} |")
    L += ["", "![responses](responses.png)" if doc["gains"] else "No gains, no responses.", ""]
    return "\n".join(L)


def _table(doc):
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["scenario", "loop", "iae", "overshoot", "settling_time", "peak_w"])
    for name, row in doc["scenarios"].items():
        for loop, m in row["metrics"].items():
            w.writerow([name, loop, repr(m["iae"]), repr(m["overshoot"]),
                        repr(m["settling_time"]), repr(m["peak_w"])])
    return buf.getvalue()


def _plots(objective, gains, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tuner.network_sim import simulate_network
    from tuner.plots import save_figure

    scs = objective.scenarios
    loops = objective.loops
    fig, axes = plt.subplots(len(loops), len(scs), figsize=(3.6 * len(scs), 2.6 * len(loops)),
                             dpi=110, squeeze=False, sharex=True)
    for col, sc in enumerate(scs):
        res = simulate_network(sc.network, gains)
        for row, c in enumerate(sc.network.controllers):
            ax = axes[row, col]
            ax.plot(res.t, res.y[c.measures], label=c.measures)
            ax.plot(res.t[:-1], res.setpoint[c.name], "k:", lw=0.8, label="set-point")
            ax.set_title(f"{sc.name}: {c.name}", fontsize=8)
            ax.legend(fontsize=7)
        axes[-1, col].set_xlabel("t (s)")
    fig.tight_layout()
    save_figure(fig, out / "responses.png", force=True)


def run(path, out_dir=None, *, resume=False, workers=1, force=False, progress=None):
    """Run the study in config ``path``; see the module docstring. ``resume`` and
    ``workers`` are accepted for the common interface (the engine runs again)."""
    cfg, objective, _ = load(path)
    out = Path(out_dir) if out_dir is not None else default_out_dir(cfg.name)
    t0 = time.perf_counter()
    with output_folder(out, force=force, resume=resume):
        engine = cfg.engine.to_engine(seed=cfg.seed)
        report = None if progress is None else (lambda n, c: progress("network", n, c))
        res = engine.tune(objective, progress=report)
        doc = {"study": "network", **provenance(cfg, path), "loops": list(objective.loops),
               "tuned": list(objective.free), "gains": res.gains, "cost": res.cost,
               "status": res.status, "message": res.message, "engine": res.engine,
               "stable": res.stable, "feasible": res.feasible, "evaluations": res.evaluations,
               "objective": objective.describe(),
               # no gains (a failed engine): nothing to evaluate, and no numbers at zero gains
               "scenarios": _evaluate(objective, res.gains) if res.gains else {}}
        doc["conclusions"] = conclusions(doc)
        doc["wall_time_s"] = time.perf_counter() - t0
        write_text(out / "table.csv", _table(doc), force=True)
        if res.gains:
            _plots(objective, res.gains, out)
        write_text(out / "report.md", _report(doc), force=True)
        write_json(out / "results.json", doc, force=True)
    return StudyOutcome(out_dir=out, results=doc)


#: What ``tuner export`` makes of a network study's results (the single loop's other
#: formats, ROS 2 and python-control, carry one controller).
EXPORT_FORMATS = ("c", "python")


def _finite_gains(path, gains):
    import math

    if not isinstance(gains, dict) or not gains or not all(
            isinstance(k, str) and isinstance(v, (int, float)) and not isinstance(v, bool)
            and math.isfinite(v) for k, v in gains.items()):
        raise InputError(f"{path}: not a network results file (gains must be finite numbers "
                         "by 'loop.gain')")
    return {k: float(v) for k, v in gains.items()}


def load_results(path, scenario=None, force=False):
    """The network of one scenario and the tuned gains of a ``study: network`` results file.

    The network is built again from the config the results name, which must be
    unchanged since the run (its SHA-256 is recorded); gains of a failed or
    interrupted run, gains that violate the constraints, or unstable in a scenario, are
    refused (:func:`tuner.export.results.unsound`, as for one loop). ``force`` exports them
    anyway (and with a changed config).

    Returns ``(network, gains, description)``; raises :class:`tuner.errors.InputError`.
    """
    import hashlib
    import json

    from tuner.export.results import unsound
    from tuner.io import read_input
    from tuner.result import FAILED

    try:
        doc = json.loads(read_input(path, "a results file"))
    except ValueError as exc:
        raise InputError(f"{path}: not JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("study") != "network":
        raise InputError(f"{path}: not a network study's results file (no study: network)")
    if doc.get("status") == FAILED and not doc.get("gains") and not force:
        raise InputError(f"{path}: refusing to export: the engine's status is failed "
                         f"({doc.get('message') or 'no gains'}); it gave no gains")
    gains = _finite_gains(path, doc.get("gains"))
    config = doc.get("config_file")
    if not isinstance(config, str) or not isinstance(doc.get("config_sha256"), str):
        raise InputError(f"{path}: not a network results file (no config_file and "
                         "config_sha256)")
    where = Path(config)
    try:
        data = where.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: config_file {config}: cannot read it ({exc.strerror}); the "
                         "network is built again from its config") from None
    if hashlib.sha256(data).hexdigest() != doc["config_sha256"] and not force:
        raise InputError(f"{path}: config_file {config} changed since the run (its SHA-256 "
                         "differs); --force exports with the config as it is now")
    status = doc.get("status")
    unstable = [name for name, row in (doc.get("scenarios") or {}).items()
                if isinstance(row, dict) and isinstance(row.get("stability"), dict)
                and row["stability"].get("stable") is False]
    # the single loop's refusals (incomplete, unstable, infeasible), then a network's own
    why = (unsound(doc) or (f"the engine's status is {status}" if status == FAILED else None)
           or (f"its gains are unstable in scenario {unstable[0]}" if unstable else None))
    if why and not force:
        raise InputError(f"{path}: refusing to export: {why}; --force exports them anyway")
    _, objective, nets = load(where)
    names = [sc.name for sc in objective.scenarios]
    if scenario is None:
        scenario = names[0]
    elif scenario not in nets:
        raise InputError(f"--scenario-name {scenario}: no such scenario in {path} "
                         f"(scenarios: {', '.join(names)})")
    want = set(objective.parameters)
    if set(gains) != want:
        odd = sorted(set(gains) ^ want)[0]
        raise InputError(f"{path}: gains do not match the config's parameters ({odd!r}; "
                         f"expected {', '.join(sorted(want))})")
    net = nets[scenario]
    description = (f"{doc.get('engine', 'the engine')} in {path}, scenario {scenario}, "
                   f"status {status}, config {config} (sha256 {doc['config_sha256'][:12]})")
    return net, gains, description


if __name__ == "__main__":
    from tuner.cli import script_main

    sys.exit(script_main(run, __doc__))
