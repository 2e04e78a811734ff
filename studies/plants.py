"""Study ``plants``: benchmark plants of the PID literature, PI and PID for a load disturbance.

Run with ``tuner run configs/plants.yaml`` or ``python studies/plants.py
configs/plants.yaml [--out DIR]``. Every plant of the config (the Åström–Hägglund
test batch: lags, lag plus dead time, an integrator, a right-half-plane zero, a
lightly damped pair, an unstable pole with delay) is simulated in consistent mode
(``dt_kin = h``, the plant's own ``h``) with a unit step load disturbance at the
plant input (``ref = 0``, ``disturbance = 1`` from ``t = 0``). PI and PID are
tuned for the load-disturbance IAE under the objective's constraints (``Ms <=
1.4``) by every configured engine, from the plant's ``start`` gains, inside the
plant's ``bounds``. Beside them: the SIMC and Ziegler–Nichols gains of
:class:`tuner.engines.ClassicalEngine` (its rules, unclipped; they need not meet
the constraints), and a plant's documented ``reference`` gains (MATLAB
``pidtune``'s PI for ``1/(s+1)^3``). A plant with ``reference.match_ms`` gets a
second case whose ``Ms`` bound is the reference design's own ``Ms`` on the same
discrete loop (:func:`tuner.frequency.margins`): tuned gains that beat the
reference's IAE there do so at no worse peak sensitivity.

Every number in the outputs is a re-simulation (:func:`tuner.simulate`) or a
frequency-domain computation (:func:`tuner.frequency.margins`) of the gains it
stands beside; an engine that fails on a plant is a row with ``status`` failed
and its message, never a crash of the study.

Outputs: ``results.json`` (``cases[]``, each with its ``rows``), ``table.csv``
(one line per row), ``load_<case>.png`` (the load responses of every row, PI and
PID side by side), ``iae_vs_ms.png`` (IAE against Ms per case) and
``report.md`` whose conclusions come from :func:`conclusions` on those numbers;
``cases/<case>.json`` keeps each case as it finishes, so that ``--resume`` runs
only the cases an interrupted run did not finish (under the same config).
"""

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal, Optional

import numpy as np
from pydantic import Field, model_validator

from tuner import simulate
from tuner._schema import Strict
from tuner.config import (BoundsSchema, EngineSchema, GainsSchema, ObjectiveSchema, SimulationSchema,
                          simulation_settings, validate_config)
from tuner.engines import ClassicalEngine
from tuner.errors import ConfigError, InputError, interrupted
from tuner.frequency import frequency_model, margins
from tuner.interrupts import reraised_sigint
from tuner.labels import engine_labels
from tuner.io import (default_out_dir, digest, output_folder, plain_json, write_json,
                      write_text)
from tuner.defaults import GAINS
from tuner.objective import CONSTRAINT_PENALTY, CONSTRAINT_TOL, Scenario
from tuner.result import OK, SUBOPTIMAL
from tuner.study import StudyOutcome, provenance

__all__ = ["BASELINES", "CASES", "PlantsConfig", "STRUCTURES", "conclusions", "load", "run"]

#: Structure -> gains held at 0.
STRUCTURES = {"PI": ("kd",), "PID": ()}
#: Baseline label -> rule of :class:`tuner.engines.ClassicalEngine` (``zn-pid`` turns
#: into the PI rule when kd is held at 0; SIMC with its default tight tau_c = theta).
BASELINES = {"SIMC": "simc", "Ziegler-Nichols": "zn-pid"}
#: The one scenario of every case, as named in the engines' metrics.
SCENARIO = "load"
#: Settings every plant gives itself (consistent mode: dt_kin = h).
_PER_PLANT = ("h", "dt_kin", "horizon", "plant")
#: A tuned gain within this relative distance of a bound sits on it.
_AT_BOUND = 1e-6
#: Feasible engines within this relative IAE of the best one agree with it.
AGREE = 0.01
#: Infeasible by less than this relative excess over an Ms bound: a near miss, for which
#: the conclusions give max|S| on the frequency grid and the price in the cost.
_NEAR_MISS = 1e-3
_NAME = r"^[A-Za-z0-9_.-]+$"
#: Metrics a matched case can bound by the reference's value, and which side.
MATCH_SIDE = {"ms": "max", "phase_margin": "min"}
MATCHABLE = tuple(MATCH_SIDE)
#: Folder of the output that keeps each finished case (``<case>.json``: its rows, scans and
#: engine times, the hash of the validated config, and the file's own sha256), which
#: ``--resume`` reuses when the config is the same.
CASES = "cases"
#: Grid points per free gain of the scan that looks for the smallest Ms when no engine
#: found feasible gains (PI: 2 free gains, PID: 3).
_SCAN_POINTS = {1: 201, 2: 61, 3: 17}


class ReferenceSchema(Strict):
    """A documented design of one plant, compared with the tuned gains."""

    label: Annotated[str, Field(min_length=1)] = Field(
        description="Its name in the outputs, e.g. 'MATLAB pidtune'.")
    structure: Literal["PI", "PID"] = Field(description="The structure it is compared with.")
    kp: float = Field(description="Proportional gain.", allow_inf_nan=False)
    ki: float = Field(description="Integral gain.", allow_inf_nan=False)
    kd: float = Field(0.0, description="Derivative gain (0 for PI).", allow_inf_nan=False)
    phase_margin: Optional[Annotated[float, Field(gt=0, lt=180, allow_inf_nan=False)]] = Field(
        None, description="Its documented phase margin (degrees), reported beside tuner's.")
    source: Optional[str] = Field(None, description="Where the design is documented.")
    match: list[Annotated[list[Literal[MATCHABLE]], Field(min_length=1)]] = Field(
        [["ms"]], description=(
            "Extra cases of this plant, one per list: the listed metrics bounded by the "
            "reference's own values on the same discrete loop (ms at most, phase_margin at "
            "least), so that tuned gains beating its IAE there do so at no worse robustness."))

    @model_validator(mode="after")
    def _pi(self):
        if self.structure == "PI" and self.kd != 0:
            raise ValueError(f"kd: a PI reference has kd = 0 (got {self.kd})")
        return self


class PlantEntrySchema(Strict):
    """One benchmark plant with its sampling and horizon; bounds and start are derived
    from the plant (:mod:`tuner.design`) unless given."""

    name: Annotated[str, Field(pattern=_NAME)] = Field(description="Plant name (file names).")
    title: Optional[str] = Field(None, description="How the report writes it, e.g. '1/(s+1)^3'.")
    plant: dict = Field(description="The plant mapping (docs/plants.md), delay included.")
    h: float = Field(description="Controller and plant step (s): dt_kin = h.", gt=0,
                     allow_inf_nan=False)
    horizon: float = Field(description="Simulated time (s), long enough for the load response "
                           "to settle.", gt=0, allow_inf_nan=False)
    bounds: Optional[BoundsSchema] = Field(None, description=(
        "Gain bounds; null = derived per structure from the plant, as tuner tune derives them "
        "(the exact ultimate gain and period, the AMIGO and SIMC designs)."))
    start: Optional[GainsSchema] = Field(None, description=(
        "Start gains of every engine; null = the AMIGO design of the structure (else SIMC, "
        "else none). kd is dropped for PI."))
    reference: Optional[ReferenceSchema] = Field(None, description="A documented design to compare.")


class PlantsConfig(Strict):
    """Config of the ``plants`` study (``configs/plants.yaml``)."""

    study: Literal["plants"] = Field(description="Must be 'plants'.")
    name: Optional[str] = Field(None, description="Study name (default: the file name).")
    seed: Annotated[int, Field(ge=0)] = Field(0, description="Seed of engines without their own.")
    simulation: SimulationSchema = Field(default_factory=SimulationSchema, description=(
        "Settings shared by every plant: a load-disturbance run (ref 0, disturbance non-zero), "
        "a time-invariant integral rule; h, dt_kin, horizon and plant are each plant's."))
    objective: ObjectiveSchema = Field(description="Weights and constraints (e.g. iae, ms <= 1.4).")
    structures: Annotated[list[Literal["PI", "PID"]], Field(min_length=1)] = Field(
        ["PI", "PID"], description="Structures tuned.")
    engines: Annotated[list[EngineSchema], Field(min_length=1)] = Field(
        description="Engines, each run on every plant and structure (optuna in memory).")
    plants: Annotated[list[PlantEntrySchema], Field(min_length=1)] = Field(
        description="The benchmark plants.")

    @model_validator(mode="after")
    def _consistent(self):
        names = [p.name for p in self.plants]
        if len(set(names)) != len(names):
            raise ValueError(f"plants: names must be unique (got {names})")
        if len(set(self.structures)) != len(self.structures):
            raise ValueError(f"structures: must be unique (got {self.structures})")
        given = {k for k, v in self.simulation.model_dump().items() if v is not None}
        for key in _PER_PLANT:
            if key in given:
                raise ValueError(f"simulation.{key}: set per plant (plants[].h, horizon, plant; "
                                 "dt_kin = h)")
        sim = self.simulation
        if sim.ref != 0.0 or not sim.disturbance or (sim.reference_shape or "step") != "step":
            raise ValueError("simulation: the plants study tunes for a load disturbance: it "
                             "needs ref: 0.0 (the plant at rest), the step reference shape and "
                             "a non-zero disturbance")
        if self.objective.uncertainty is not None:
            raise ValueError("objective.uncertainty: not used by the plants study (each plant "
                             "is nominal)")
        labels = engine_labels(self.engines)
        if len(set(labels)) != len(labels):
            raise ValueError(f"engines: labels must be unique (got {labels}); set label:")
        for i, e in enumerate(self.engines):
            if e.name == "optuna" and "storage" in e.model_fields_set and e.storage != "memory":
                raise ValueError(f"engines[{i}].storage: the plants study keeps optuna's trials "
                                 "in memory (one short study per plant and structure)")
        for i, p in enumerate(self.plants):
            for g in GAINS if p.bounds is not None and p.start is not None else ():
                lo, hi = getattr(p.bounds, g)
                if not lo <= getattr(p.start, g) <= hi:
                    raise ValueError(f"plants[{i}].start.{g}: {getattr(p.start, g)} is outside "
                                     f"bounds.{g} [{lo}, {hi}]")
            if p.reference is not None and p.reference.structure not in self.structures:
                raise ValueError(f"plants[{i}].reference.structure: {p.reference.structure} is "
                                 f"not among structures {self.structures}")
        return self


@dataclass(frozen=True)
class Case:
    """One plant under one set of constraints: an objective per structure."""

    name: str
    plant: PlantEntrySchema
    settings: object  # SimulationSettings
    constraints: dict
    objectives: dict  # structure -> Objective
    matched: tuple  # metrics bounded by the reference's own values (empty: the config's)
    bounds: dict  # structure -> {gain: (low, high)}
    starts: dict  # structure -> start gains (or None)
    derived: dict  # structure -> what the bounds and start were derived from (empty if given)


def _plant_box(cfg, p, settings):
    """``(bounds, starts, derived)`` per structure: the config's, or derived from the plant."""
    from tuner.design import derive, derive_bounds, design_start

    bounds, starts, derived = {}, {}, {}
    for s in cfg.structures:
        if p.bounds is not None:
            bounds[s] = {g: tuple(v) for g, v in p.bounds.as_dict().items()}
        info = derive(settings, s) if p.bounds is None or p.start is None else {}
        if p.bounds is None:
            bounds[s] = {**{g: (0.0, 1.0) for g in GAINS}, **derive_bounds(info, s)}
        if p.start is not None:
            starts[s] = p.start.model_dump()
        else:
            starts[s] = design_start(info, {g: b for g, b in bounds[s].items()
                                            if g not in STRUCTURES[s]})
        if starts[s] is not None and "kd" in STRUCTURES[s]:
            starts[s] = {**starts[s], "kd": 0.0}
        derived[s] = {k: v for k, v in info.items() if k in ("ku", "tu", "amigo", "simc")}
    return bounds, starts, derived


def _objectives(cfg, bounds, settings, constraints):
    return {s: cfg.objective.to_objective([Scenario(SCENARIO, settings)],
                                          bounds=BoundsSchema(**{g: list(v) for g, v in
                                                                bounds[s].items()}),
                                          fixed={g: 0.0 for g in STRUCTURES[s]},
                                          constraints=constraints)
            for s in cfg.structures}


def _matched(base, metrics, values):
    """``base`` with each metric bounded by the reference's value on its side."""
    out = {k: dict(v) for k, v in base.items()}
    for metric in metrics:
        side = MATCH_SIDE[metric]
        bound = {side: float(values[metric])}
        other = "min" if side == "max" else "max"
        kept = out.get(metric, {}).get(other)
        # the config's bound on the other side stays where it leaves room
        if kept is not None and (kept < bound[side] if side == "max" else kept > bound[side]):
            bound[other] = kept
        out[metric] = bound
    return out


def load(path):
    """Validate the config completely; ``(config, [Case, ...])``."""
    cfg = validate_config(PlantsConfig, path)
    if cfg.name is None:
        cfg = cfg.model_copy(update={"name": Path(path).stem})
    base = cfg.objective.constraints.bounds()
    cases = []
    for i, p in enumerate(cfg.plants):
        where = f"plants[{i}]"
        try:
            settings = simulation_settings(cfg.simulation, {"plant": p.plant, "h": p.h,
                                                            "dt_kin": p.h, "horizon": p.horizon},
                                           where=where)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None
        try:
            box, starts, derived = _plant_box(cfg, p, settings)
            cases.append(Case(p.name, p, settings, base, _objectives(cfg, box, settings, base), (),
                              box, starts, derived))
            ref = p.reference
            if ref is None:
                continue
            if not _stable(ref.kp, ref.ki, ref.kd, settings):
                raise ValueError("reference: its gains give an unstable loop here; nothing "
                                 "to match")
            m = margins(ref.kp, ref.ki, ref.kd, settings=settings)
            values = {k: getattr(m, k) for k in MATCHABLE}
            names = set()
            for j, metrics in enumerate(ref.match):
                metrics = tuple(dict.fromkeys(metrics))
                name = f"{p.name}-match-" + "-".join(metrics)
                if name in names:
                    raise ValueError(f"reference.match[{j}]: {list(metrics)} is already a case")
                names.add(name)
                matched = _matched(base, metrics, values)
                cases.append(Case(name, p, settings, matched,
                                  _objectives(cfg, box, settings, matched), metrics, box, starts,
                                  derived))
        except (TypeError, ValueError) as exc:
            msg = str(exc)
            # the Objective names its own arguments: in this config they sit under objective.
            if msg.startswith(("weights", "constraints", "effort_weight", "saturation_weight")):
                raise ConfigError(f"{path}: objective.{msg} ({where}, {p.name})") from None
            raise ConfigError(f"{path}: {where}.{msg}") from None
    return cfg, cases


def _stable(kp, ki, kd, settings):
    from tuner.stability import is_stable

    return bool(np.asarray(is_stable(kp, ki, kd, settings=settings)).ravel()[0])


# -- rows ----------------------------------------------------------------------------

def _row(case, structure, kind, label, engine, gains, objective, *, status="ok", message="",
         reported=None, evaluations=0, wall_time_s=0.0, extra=None):
    """One row: gains re-simulated, margins computed, feasibility from the objective."""
    row = {"case": case.name, "plant": case.plant.name, "structure": structure, "kind": kind,
           "label": label, "engine": engine, "status": status, "message": message,
           "gains": dict(gains) if gains else None, "evaluations": evaluations,
           "wall_time_s": wall_time_s, "extra": extra or {}}
    keys = ("iae", "ms", "ms_grid", "mt", "phase_margin", "gain_margin", "crossover_frequency",
            "stable", "feasible", "violation", "price", "cost", "settled", "settling_time",
            "final_error", "peak_error", "at_bounds", "outside_bounds")
    row.update({k: None for k in keys})
    if not gains:
        return row, None
    kp, ki, kd = (float(gains[g]) for g in GAINS)
    res = simulate(kp, ki, kd, settings=case.settings)
    m = margins(kp, ki, kd, settings=case.settings)
    ev = objective.evaluate(np.atleast_2d(objective.free_vector(gains)))
    metrics = res.metrics.to_dict() if reported is None else reported
    y = res.x
    row.update({
        # an engine's own report of IAE and Ms; the study's re-simulation for the others
        "iae": metrics["iae"], "ms": m.ms if metrics.get("ms") is None else metrics["ms"],
        "ms_grid": _grid_ms(kp, ki, kd, case.settings), "mt": m.mt,
        "phase_margin": m.phase_margin, "gain_margin": m.gain_margin,
        "crossover_frequency": m.crossover_frequency,
        "stable": bool(ev.stable[0]), "feasible": bool(ev.feasible[0]),
        "violation": float(ev.violation[0]),
        # what the objective adds to the cost of a stable, infeasible point
        "price": float(CONSTRAINT_PENALTY * ev.violation[0]) if ev.stable[0] else None,
        "cost": float(ev.cost[0]),
        "settled": metrics["settled"], "settling_time": metrics["settling_time"],
        "final_error": float(abs(y[-1])), "peak_error": float(np.max(np.abs(y))),
        "at_bounds": _at_bounds(gains, objective, inside=True),
        "outside_bounds": _at_bounds(gains, objective, inside=False),
    })
    return row, res


def _grid_ms(kp, ki, kd, settings):
    """max|S| on tuner.frequency's grid alone, before its refinement between grid
    points (the grid CasADi's Ms constraint is imposed on)."""
    model = frequency_model(settings)
    loop = model.loop(np.array([[kp, ki, kd]]), model.grid)[0]
    return float(np.max(1.0 / np.abs(1.0 + loop)))


def _scan(case, structure):
    """The smallest Ms of a stable loop on a grid over the free gains' bounds."""
    from tuner.stability import is_stable

    objective = case.objectives[structure]
    n = _SCAN_POINTS[objective.dimension]
    axes = [np.linspace(lo, hi, n) for lo, hi in zip(objective.lower, objective.upper)]
    z = np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")], axis=1)
    kp, ki, kd = objective.full(z)
    stable = np.asarray(is_stable(kp, ki, kd, settings=case.settings), dtype=bool).ravel()
    ms = np.where(stable, margins(kp, ki, kd, settings=case.settings).ms, np.inf)
    i = int(np.argmin(ms))
    return {"points": int(z.shape[0]), "per_gain": n, "stable_points": int(stable.sum()),
            "min_ms": float(ms[i]) if np.isfinite(ms[i]) else None,
            "gains": objective.gains_dict(z[i]) if np.isfinite(ms[i]) else None}


def _at_bounds(gains, objective, inside):
    out = []
    for g in objective.free:
        lo, hi = objective.bounds[g]
        v = gains[g]
        tol = _AT_BOUND * max(1.0, abs(hi - lo))
        if inside and (abs(v - lo) <= tol or abs(v - hi) <= tol):
            out.append(f"{g}={'low' if abs(v - lo) <= tol else 'high'}")
        if not inside and (v < lo - tol or v > hi + tol):
            out.append(g)
    return out


def _tune(cfg, case, structure, model, label, progress):
    objective = case.objectives[structure]
    start = case.starts[structure]
    name = f"{case.name}/{structure}/{label}"
    callback = None if progress is None else (lambda e, c: progress(name, e, c))
    t0 = time.perf_counter()
    try:
        engine = model.to_engine(seed=cfg.seed, start=start, scratch=True)
        res = engine.tune(objective, progress=callback)
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # noqa: BLE001 - an engine failing on one plant is a result
        if interrupted(exc):
            raise KeyboardInterrupt from exc
        wall = time.perf_counter() - t0
        if progress is not None:
            progress(name, 0, float("nan"), done=True)
        return _row(case, structure, "engine", label, model.name, None, objective,
                    status="failed", message=f"{type(exc).__name__}: {exc}", wall_time_s=wall)
    if progress is not None:
        progress(name, res.evaluations, res.cost, done=True)
    extra = {k: res.extra[k] for k in ("rule", "feasible_trials", "chosen_ms", "max_abs_s",
                                       "max_abs_s_fine") if k in res.extra}
    reported = res.metrics.get(SCENARIO) if res.gains else None
    return _row(case, structure, "engine", label, model.name, res.gains, objective,
                status=res.status, message=res.message, reported=reported,
                evaluations=res.evaluations, wall_time_s=res.wall_time_s, extra=extra)


def _judge(tuned):
    """An engine's ``ok`` holds only within :data:`AGREE` of the best feasible IAE any
    engine found on the case: a local optimum the engine's own check cannot see past is
    ``suboptimal`` here, and its message says against whom."""
    best = _best(tuned)
    if best is None:
        return
    for r in tuned:
        if r["status"] == OK and r["feasible"] and r["stable"] and \
                r["iae"] > best["iae"] * (1 + AGREE):
            r["status"] = SUBOPTIMAL
            r["message"] = "; ".join(filter(None, [r["message"], (
                f"IAE {100 * (r['iae'] / best['iae'] - 1):.3g} % above {best['label']}'s "
                f"{best['iae']:.6g} on this case (a local optimum: a local search from it "
                "finds nothing better)")]))


def _baselines(case, structure):
    """SIMC and Ziegler–Nichols by the classical engine's rules, unclipped."""
    objective = case.objectives[structure]
    rules = ClassicalEngine()
    out = []
    for label, rule in BASELINES.items():
        try:
            gains, info = rules.rule_gains(objective, rule)
        except ValueError as exc:  # no half-rule model, no ultimate gain
            out.append(_row(case, structure, "baseline", label, rule, None, objective,
                            status="unavailable", message=str(exc)))
            continue
        out.append(_row(case, structure, "baseline", label, rule, gains, objective,
                        extra={"info": info}))
    return out


def _reference(case, structure):
    ref = case.plant.reference
    if ref is None or ref.structure != structure:
        return []
    gains = {"kp": ref.kp, "ki": ref.ki, "kd": ref.kd}
    return [_row(case, structure, "reference", ref.label, "reference", gains,
                 case.objectives[structure],
                 extra={"documented_phase_margin": ref.phase_margin, "source": ref.source})]


# -- conclusions (computed) -----------------------------------------------------------

def _fmt(v, spec=".4g"):
    return "—" if v is None else format(v, spec)


def _best(rows):
    ok = [r for r in rows if r["kind"] == "engine" and r["feasible"] and r["stable"]]
    return min(ok, key=lambda r: r["iae"]) if ok else None


def _groups(doc):
    for case in doc["cases"]:
        for s in doc["structures"]:
            yield case, s, [r for r in case["rows"] if r["structure"] == s]


def conclusions(doc):
    """What the numbers say, per case and overall (no claim is written in advance).

    Parameters
    ----------
    doc : dict
        results.json content (``cases[].rows``, ``cases[].scans``, ``structures``).

    Returns
    -------
    list of str
    """
    out = []
    for case, s, rows in _groups(doc):
        where = f"{case['name']} {s}"
        tuned = [r for r in rows if r["kind"] == "engine"]
        best = _best(rows)
        if best is None:
            out.append(where + ": " + _none_feasible(case, s, tuned))
        else:
            agree = [r["label"] for r in tuned if r is not best and r["feasible"] and r["stable"]
                     and r["iae"] <= best["iae"] * (1 + AGREE)]
            out.append(f"{where}: best IAE {best['iae']:.4g} by {best['label']} (Ms "
                       f"{best['ms']:.4g}, PM {_fmt(best['phase_margin'], '.1f')}°)"
                       + (f"; within {100 * AGREE:g} % of it: {', '.join(agree)}" if agree else "")
                       + ".")
        bad = []
        for r in tuned:
            if r["gains"] is None or r["status"] != "ok":
                bad.append(f"{r['label']} {r['status']} ({r['message']})")
            elif not r["stable"]:
                bad.append(f"{r['label']} unstable (cost {r['cost']:.4g})")
            elif not r["feasible"]:
                bad.append(f"{r['label']} infeasible at IAE {r['iae']:.4g} "
                           f"({_violations(case, r)})")
        if bad:
            out.append(f"{where}: " + "; ".join(bad) + ".")
        if not case["matched"]:
            out.append(f"{where} baselines: " + "; ".join(_baseline(r, best) for r in rows
                                                          if r["kind"] == "baseline") + ".")
    out.extend(_pid_gain(doc))
    out.extend(_reference_lines(doc))
    out.extend(_bound_lines(doc))
    out.extend(_settle_lines(doc))
    return out


def _none_feasible(case, s, tuned):
    reached = [r for r in tuned if r["gains"] and r["stable"]]
    text = "no engine found feasible gains"
    if reached:
        low = min(reached, key=lambda r: r["ms"])
        text += f"; the smallest Ms of a stable answer is {low['ms']:.4g} ({low['label']})"
    scan = case.get("scans", {}).get(s)
    if scan is not None and scan["min_ms"] is not None:
        bound = case["constraints"].get("ms", {}).get("max")
        g = ", ".join(f"{k} {v:.4g}" for k, v in scan["gains"].items())
        text += (f"; a scan of {scan['points']} gain points over the bounds finds the smallest "
                 f"Ms of a stable loop {scan['min_ms']:.4g} (at {g})")
        if bound is not None:
            text += (f", above the bound {bound:g}: out of reach on that grid"
                     if scan["min_ms"] > bound else
                     f", within the bound {bound:g}: the engines missed a feasible region")
    return text + "."


def _violations(case, r):
    """Each violated constraint with its value, bound and relative excess, and what the
    frequency grid and the cost say about a near miss."""
    parts = []
    for metric, bounds in case["constraints"].items():
        value = r.get(metric)
        for side, bound in bounds.items():
            excess = (value - bound) / bound if side == "max" else (bound - value) / bound
            if value is None or excess <= 0:
                continue
            text = f"{metric} {value:.7g} against {side} {bound:.7g}, {100 * excess:.2g} % out"
            if metric == "ms" and excess < _NEAR_MISS:
                text += (f"; max|S| on tuner.frequency's grid before refinement "
                         f"{r['ms_grid']:.7g}")
                if r["extra"].get("max_abs_s") is not None:
                    text += f", on the engine's own design grid {r['extra']['max_abs_s']:.7g}"
            if r["price"]:
                text += f"; priced at {r['price']:.3g} in its cost"
            parts.append(text)
    return "; ".join(parts) or f"violation {r['violation']:.3g}"


def _baseline(r, best):
    if r["gains"] is None:
        return f"{r['label']} unavailable ({r['message']})"
    if not r["stable"]:
        return f"{r['label']} unstable"
    text = f"{r['label']} IAE {r['iae']:.4g} at Ms {r['ms']:.4g}"
    if r["outside_bounds"]:
        text += f" ({', '.join(r['outside_bounds'])} outside the bounds)"
    if best is not None:
        text += f" ({100 * (r['iae'] / best['iae'] - 1):+.0f} % IAE against the best tuned"
        text += ", feasible)" if r["feasible"] else ", infeasible)"
    return text


def _pid_gain(doc):
    if not {"PI", "PID"} <= set(doc["structures"]):
        return []
    parts = []
    for case in doc["cases"]:
        pi = _best([r for r in case["rows"] if r["structure"] == "PI"])
        pid = _best([r for r in case["rows"] if r["structure"] == "PID"])
        if pi and pid:
            parts.append(f"{case['name']} {100 * (pid['iae'] / pi['iae'] - 1):+.0f} %")
        else:
            parts.append(f"{case['name']} (no feasible {'PI' if not pi else 'PID'})")
    return ["Best PID IAE against best PI IAE, per case: " + ", ".join(parts) + "."]


def _reference_lines(doc):
    out = []
    for case in doc["cases"]:
        refs = [r for r in case["rows"] if r["kind"] == "reference"]
        for ref in refs:
            rows = [r for r in case["rows"] if r["structure"] == ref["structure"]]
            best = _best(rows)
            documented = ref["extra"].get("documented_phase_margin")
            head = (f"{case['name']}: {ref['label']} {ref['structure']} (kp "
                    f"{ref['gains']['kp']:g}, ki {ref['gains']['ki']:g}) on this discrete loop: "
                    f"IAE {ref['iae']:.4g}, Ms "
                    f"{ref['ms']:.4g}, PM {ref['phase_margin']:.1f}°"
                    + (f" (documented {documented:g}°)" if documented else ""))
            if best is None:
                out.append(head + "; no tuned gains are feasible to compare.")
                continue
            d = ref["iae"] - best["iae"]
            verdict = "lower" if d > 0 else "NOT lower"
            out.append(head + f"; {best['label']} reaches IAE {best['iae']:.4g}, {verdict} by "
                       f"{abs(d):.4g} ({100 * abs(d) / ref['iae']:.1f} %), at Ms {best['ms']:.4g} "
                       f"{'<=' if best['ms'] <= ref['ms'] * (1 + CONSTRAINT_TOL) else '>'} "
                       f"{ref['ms']:.4g} "
                       f"and PM {best['phase_margin']:.1f}° against {ref['phase_margin']:.1f}°.")
    return out


def _bound_lines(doc):
    """Tuned gains on an upper bound (the bound may decide the optimum: widen it) and
    gains switched off at a lower bound of 0 (and whether another engine did better
    with that gain on, i.e. whether the engine, not the loop, stopped there)."""
    high, off = [], []
    for c in doc["cases"]:
        ok = [r for r in c["rows"] if r["kind"] == "engine" and r["feasible"] and r["stable"]]
        for r in ok:
            where = f"{c['name']} {r['structure']} {r['label']}"
            for hit in r["at_bounds"]:
                g, side = hit.split("=")
                lo, hi = c["bounds"][r["structure"]][g]
                if side == "high" or lo != 0:
                    high.append(f"{where} ({g} = {hi if side == 'high' else lo:g})")
                    continue
                better = [o for o in ok if o["structure"] == r["structure"] and o is not r
                          and o["iae"] < r["iae"] and o["gains"][g] > _AT_BOUND * max(1.0, hi)]
                text = f"{where} ({g} = 0"
                if better:
                    o = min(better, key=lambda o: o["iae"])
                    text += (f"; {o['label']} reaches IAE {o['iae']:.4g} < {r['iae']:.4g} with "
                             f"{g} = {o['gains'][g]:.4g}")
                off.append(text + ")")
    out = [("No feasible tuned gain sits on an upper bound: the bounds decide no optimum."
            if not high else "Feasible tuned gains on a bound (widen it to see whether it "
            "decides the optimum): " + "; ".join(high) + ".")]
    if off:
        out.append("Gains switched off (on their lower bound 0): " + "; ".join(off) + ".")
    return out


def _settle_lines(doc):
    bad = [f"{r['case']} {r['structure']} {r['label']}" for c in doc["cases"] for r in c["rows"]
           if r["kind"] == "engine" and r["feasible"] and r["stable"] and not r["settled"]]
    if not bad:
        return ["Every feasible tuned load response settles (2 % of the unit disturbance) "
                "before its horizon."]
    return ["Not settled within the horizon (its IAE is cut short): " + "; ".join(bad) + "."]


# -- outputs ---------------------------------------------------------------------------

_COLUMNS = ("case", "plant", "structure", "kind", "label", "engine", "status", "kp", "ki", "kd",
            "iae", "ms", "phase_margin", "gain_margin", "stable", "feasible", "settled",
            "settling_time", "final_error", "wall_time_s", "evaluations", "at_bounds", "message")


def _csv(doc):
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(_COLUMNS)
    for case in doc["cases"]:
        for r in case["rows"]:
            g = r["gains"] or {}
            cells = {**r, "kp": g.get("kp"), "ki": g.get("ki"), "kd": g.get("kd"),
                     "at_bounds": " ".join(r["at_bounds"] or [])}
            w.writerow(["" if cells[c] is None else (repr(cells[c]) if isinstance(cells[c], float)
                                                     else cells[c]) for c in _COLUMNS])
    return buf.getvalue()


def _cell(r, key, spec):
    v = r[key]
    if r["gains"] is None:
        return "—"
    if key in ("iae", "ms", "phase_margin") and not r["stable"]:
        return "unstable" if key == "iae" else "—"
    return _fmt(v, spec)


def _report(doc):
    cfg = doc["config"]
    L = [f"# Benchmark plants: PI and PID for a load disturbance ({cfg['name']})", "",
         f"Every plant in consistent mode (dt_kin = h), a unit step load disturbance at the plant "
         f"input from t = 0 (ref 0), shared settings {doc['shared_settings']}; objective weights "
         f"{cfg['objective']['weights']}, constraints {doc['constraints']}. Engines (budgets as "
         f"configured): " + "; ".join(f"{e['label']} {e['settings']}" for e in doc["engines"])
         + f". Baselines: {', '.join(BASELINES)} (the classical engine's rules, unclipped, "
         f"not held to the constraints). Wall time {doc['wall_time_s']:.1f} s.", "",
         "IAE and Ms of a tuned row are the engine's own report (re-simulated by the engine); "
         "PM (phase margin), GM (gain margin) and every baseline or reference number are "
         "computed here by tuner.simulate and tuner.frequency.margins on the same discrete loop.",
         "", "## Conclusions", ""]
    L += [f"- {c}" for c in doc["conclusions"]]
    for case in doc["cases"]:
        L += ["", f"## {case['name']}: {case['title']}", "",
              f"h = {case['h']:g} s, horizon {case['horizon']:g} s, plant {case['plant_config']}, "
              f"bounds {case['bounds']}, start {case['start']}, constraints {case['constraints']}.",
              "", f"![load responses]({case['figure']})", "",
              "| structure | row | kp | ki | kd | IAE | Ms | PM (°) | GM | feasible | settled | "
              "status | time (s) |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in case["rows"]:
            g = r["gains"] or {}
            kind = {"engine": "", "baseline": " (baseline)", "reference": " (reference)"}[r["kind"]]
            status = r["status"] if r["status"] == "ok" else f"{r['status']}: {r['message']}"
            L.append(f"| {r['structure']} | {r['label']}{kind} | {_fmt(g.get('kp'))} | "
                     f"{_fmt(g.get('ki'))} | {_fmt(g.get('kd'))} | {_cell(r, 'iae', '.4g')} | "
                     f"{_cell(r, 'ms', '.7g')} | {_cell(r, 'phase_margin', '.1f')} | "
                     f"{_cell(r, 'gain_margin', '.3g')} | {_fmt(r['feasible'], '')} | "
                     f"{_fmt(r['settled'], '')} | {status.replace('|', '/')} | "
                     f"{r['wall_time_s']:.2f} |")
        for s, scan in case["scans"].items():
            L += ["", f"No engine found feasible {s} gains: a scan of {scan['points']} points "
                  f"({scan['per_gain']} per free gain) over the bounds has {scan['stable_points']} "
                  f"stable loops, the smallest Ms {_fmt(scan['min_ms'])} at {scan['gains']}."]
    L += ["", "## IAE against Ms", "", "![IAE against Ms](iae_vs_ms.png)", "",
          "## Engine time", "", "| engine | tunings | total time (s) |", "|---|---|---|"]
    for label, t in doc["engine_time"].items():
        L.append(f"| {label} | {t['tunings']} | {t['wall_time_s']:.1f} |")
    L.append("")
    return "\n".join(L)


def _plot_case(case, runs, structures, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tuner.plots import save_figure

    fig, axes = plt.subplots(1, len(structures), figsize=(6.2 * len(structures), 4.2), dpi=110,
                             squeeze=False)
    for ax, s in zip(axes[0], structures):
        lo, hi = 0.0, 0.0
        for i, (r, res) in enumerate(runs[s]):
            style = {"engine": "-", "baseline": "--", "reference": ":"}[r["kind"]]
            name = r["label"] + ("" if r["stable"] else " (unstable)")
            y = np.where(np.abs(res.x) < 1e6, res.x, np.nan)
            ax.plot(res.t, y, style, lw=1.3, color=f"C{i % 10}",
                    label=f"{name}: IAE {r['iae']:.3g}, Ms {r['ms']:.3g}")
            if r["stable"]:
                lo, hi = min(lo, float(np.nanmin(y))), max(hi, float(np.nanmax(y)))
        if hi > lo and not all(r["stable"] for r, _ in runs[s]):
            pad = 0.1 * (hi - lo)
            ax.set_ylim(lo - pad, hi + pad)  # unstable runs leave the chart
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_title(f"{case['name']} {s}: {case['title']}", fontsize=9)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("y (load response)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6.5, loc="best")
    fig.tight_layout()
    save_figure(fig, path, force=True)


def _plot_scatter(doc, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    from tuner.plots import save_figure

    cases = doc["cases"]
    cols = min(4, len(cases))
    rows_n = -(-len(cases) // cols)
    fig, axes = plt.subplots(rows_n, cols, figsize=(3.8 * cols, 3.2 * rows_n), dpi=110,
                             squeeze=False)
    marker = {"PI": "o", "PID": "s"}
    labels = sorted({r["label"] for c in cases for r in c["rows"]})
    color = {lab: f"C{i % 10}" for i, lab in enumerate(labels)}
    for ax, case in zip(axes.ravel(), cases):
        for r in case["rows"]:
            if r["gains"] is None or not r["stable"]:
                continue
            ax.scatter(r["ms"], r["iae"], marker=marker[r["structure"]], color=color[r["label"]],
                       s=26, alpha=0.85, facecolors="none" if r["kind"] != "engine" else None)
        bound = case["constraints"].get("ms", {}).get("max")
        if bound:
            ax.axvline(bound, color="k", ls="--", lw=0.8)
        ax.set_yscale("log")
        # 1-2-5 labels: a case's IAE often spans less than a decade
        ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_title(case["name"], fontsize=8)
        ax.set_xlabel("Ms", fontsize=8)
        ax.set_ylabel("IAE", fontsize=8)
        ax.grid(alpha=0.3, which="both")
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(cases):]:
        ax.axis("off")
    handles = [plt.Line2D([], [], ls="", marker="o", color=color[lab], label=lab) for lab in labels]
    handles += [plt.Line2D([], [], ls="", marker=marker[s], color="0.4", label=s) for s in marker]
    fig.legend(handles=handles, fontsize=7, loc="lower center", ncol=min(len(handles), 6))
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    save_figure(fig, path, force=True)


def _run_case(cfg, case, labels, progress):
    """Tune, scan and compare one case: ``(case document, runs by structure, engine times)``."""
    rows, runs, scans = [], {s: [] for s in cfg.structures}, {}
    times = {lab: [0, 0.0] for lab in labels}
    for s in cfg.structures:
        tuned = []
        for model, label in zip(cfg.engines, labels):
            row, res = _tune(cfg, case, s, model, label, progress)
            times[label][0] += 1
            times[label][1] += row["wall_time_s"]
            tuned.append(row)
            if res is not None:
                runs[s].append((row, res))
        _judge(tuned)
        rows += tuned
        if _best(tuned) is None:
            scans[s] = _scan(case, s)  # is the bound within reach at all?
        for row, res in _baselines(case, s) + _reference(case, s):
            rows.append(row)
            if res is not None:
                runs[s].append((row, res))
    p = case.plant
    doc = {"name": case.name, "plant": p.name, "title": p.title or p.name,
           "matched": list(case.matched), "constraints": case.constraints,
           "h": p.h, "horizon": p.horizon, "plant_config": case.settings.plant.to_config(),
           "bounds": {st: {g: list(v) for g, v in b.items() if g not in STRUCTURES[st]}
                      for st, b in case.bounds.items()},
           "start": case.starts, "derived": case.derived,
           "figure": f"load_{case.name}.png", "rows": rows, "scans": scans}
    return doc, runs, times


def _case_file(out, case):
    return out / CASES / f"{case.name}.json"


def _store_case(out, case, config_digest, doc, times):
    """Keep a finished case for --resume (see :data:`CASES`); return its document as it
    reads back, so that a fresh and a resumed run go on from the same numbers."""
    # inf and NaN kept (a gain margin may be inf): the case reads back exactly
    body = json.loads(plain_json({"config_sha256": config_digest, "case": doc,
                                  "engine_time": times}))
    (out / CASES).mkdir(exist_ok=True)
    write_text(_case_file(out, case), plain_json({**body, "sha256": digest(body)}) + "\n",
               force=True)
    return body["case"]


def _stored_case(out, case, config_digest):
    """A finished case of the interrupted run, if it was run under the same config:
    ``(case document, engine times)``, else None. A file that does not match its own
    hash is refused."""
    path = _case_file(out, case)
    if not path.is_file():
        return None
    try:
        stored = json.loads(path.read_text())
        body = {k: stored[k] for k in ("config_sha256", "case", "engine_time")}
        intact = digest(body) == stored["sha256"]
    except (OSError, ValueError, KeyError, TypeError):
        intact = False
    if not intact:
        raise InputError(f"{path}: does not match its own sha256 (edited or cut short); delete "
                         "it to run that case again")
    if body["config_sha256"] != config_digest:
        return None  # the config changed since: the case runs again
    return body["case"], body["engine_time"]


def _case_runs(case, doc, structures):
    """The simulated runs of a stored case's rows, for its figure."""
    runs = {s: [] for s in structures}
    for row in doc["rows"]:
        if row["gains"]:
            g = row["gains"]
            runs[row["structure"]].append(
                (row, simulate(g["kp"], g["ki"], g["kd"], settings=case.settings)))
    return runs


def run(path, out_dir=None, *, resume=False, workers=1, force=False, progress=None):
    """Run the study in config ``path``; see the module docstring.

    Every finished case is kept in ``cases/<case>.json`` with the hash of the
    validated config; ``resume`` continues an interrupted folder, reusing the cases
    it finished under the same config and running the others. ``workers`` is
    accepted for the common interface (every tuning here is short).
    ``progress(label, evaluations, best_cost, done=False)`` is called while engines
    run, when given.
    """
    cfg, cases = load(path)
    out = Path(out_dir) if out_dir is not None else default_out_dir(cfg.name)
    t0 = time.perf_counter()
    labels = engine_labels(cfg.engines)
    config_digest = digest(cfg.model_dump())
    with output_folder(out, force=force, resume=resume):
        case_docs, all_runs = [], {}
        engine_time = {lab: {"tunings": 0, "wall_time_s": 0.0} for lab in labels}
        for case in cases:
            stored = _stored_case(out, case, config_digest) if resume else None
            if stored is None:
                with reraised_sigint():  # a Ctrl-C a library swallowed: the case is not kept
                    doc, runs, times = _run_case(cfg, case, labels, progress)
                doc = _store_case(out, case, config_digest, doc, times)
            else:
                doc, times = stored
                runs = _case_runs(case, doc, cfg.structures)
            for lab, (tunings, wall) in times.items():
                engine_time[lab]["tunings"] += tunings
                engine_time[lab]["wall_time_s"] += wall
            case_docs.append(doc)
            all_runs[case.name] = runs
        doc = {
            "study": "plants",
            **provenance(cfg, path),
            "structures": list(cfg.structures),
            "shared_settings": {k: v for k, v in cfg.simulation.model_dump().items()
                                if v is not None},
            "constraints": cfg.objective.constraints.bounds(),
            "engines": [{"label": lab, "name": m.name,
                         "settings": m.to_engine(seed=cfg.seed, scratch=True).settings()}
                        for m, lab in zip(cfg.engines, labels)],
            "engine_time": engine_time,
            "cases": case_docs,
        }
        for kw in doc["engines"]:
            kw["settings"].pop("start")
        doc["conclusions"] = conclusions(doc)
        doc["wall_time_s"] = time.perf_counter() - t0
        for case in case_docs:
            _plot_case(case, all_runs[case["name"]], cfg.structures, out / case["figure"])
        _plot_scatter(doc, out / "iae_vs_ms.png")
        write_text(out / "table.csv", _csv(doc), force=True)
        write_text(out / "report.md", _report(doc), force=True)
        write_json(out / "results.json", doc, force=True)
    return StudyOutcome(out_dir=out, results=doc)


if __name__ == "__main__":
    from tuner.cli import script_main

    sys.exit(script_main(run, __doc__))
