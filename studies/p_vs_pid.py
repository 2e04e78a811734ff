"""Study ``p_vs_pid``: is the full PID worth it? P, PI, PD and PID tuned alike, per scenario.

Run with ``tuner run configs/p_vs_pid.yaml`` or ``python studies/p_vs_pid.py
configs/p_vs_pid.yaml [--out DIR]``. Every structure is tuned by the same engine
with the same evaluation budget on the same objective; a structure is PID with
some gains fixed at 0. Each scenario has its own objective (weights documented in
the config); a combined objective adds every scenario's cost divided by the best
cost any structure reached on that scenario alone, so that scenarios with
different units weigh alike.

Outputs: ``results.json`` (``structures[]`` with per-scenario gains and metrics),
``table.csv``, ``heatmap.png``, one overlay PNG per scenario and ``report.md``
whose conclusions come from :func:`conclusions` on those numbers.
"""

import sys
import time
from pathlib import Path
from typing import Annotated, Literal, Optional

import numpy as np
from pydantic import Field, model_validator

from tuner import simulate
from tuner._schema import Strict
from tuner.config import (BoundsSchema, EngineSchema, GainsSchema, ObjectiveSchema,
                          SimulationSchema, simulation_settings, validate_config)
from tuner.defaults import PAPER_GAINS
from tuner.io import default_out_dir, output_folder, write_json, write_text
from tuner.metrics import METRIC_NAMES
from tuner.objective import Evaluation, Objective, Scenario
from tuner.study import StudyOutcome, provenance

__all__ = ["PvsPidConfig", "STRUCTURES", "conclusions", "load", "run", "simplest_within"]

#: Structure -> gains held at 0.
STRUCTURES = {"P": ("ki", "kd"), "PI": ("kd",), "PD": ("ki",), "PID": ()}
_NESTED = {"P": (), "PI": ("P",), "PD": ("P",), "PID": ("P", "PI", "PD")}


class StudyScenarioSchema(Strict):
    """One scenario with its own objective."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.-]+$")] = Field(
        description="Scenario name, as it appears in results.json.")
    settings: SimulationSchema = Field(default_factory=SimulationSchema,
                                      description="Settings on top of the study's simulation.")
    objective: ObjectiveSchema = Field(default_factory=ObjectiveSchema,
                                      description="Weights (and uncertainty) of this scenario's cost.")
    key_metric: Literal[METRIC_NAMES] = Field("settling_time",
                                              description="Metric shown beside the cost in the table.")


class CombinedSchema(Strict):
    """The multi-scenario objective: sum of normalised scenario costs."""

    scenarios: Optional[list[str]] = Field(None, description="Scenarios included (default: all).")
    weights: dict[str, Annotated[float, Field(ge=0, allow_inf_nan=False)]] = Field(
        default_factory=dict, description="Scenario -> weight (default 1 each).")


class PvsPidConfig(Strict):
    """Config of the ``p_vs_pid`` study (``configs/p_vs_pid.yaml``)."""

    study: Literal["p_vs_pid"] = Field(description="Must be 'p_vs_pid'.")
    name: Optional[str] = Field(None, description="Study name (default: the file name).")
    seed: Annotated[int, Field(ge=0)] = Field(0, description="Seed of the engine's restarts.")
    simulation: SimulationSchema = Field(default_factory=SimulationSchema,
                                        description="Settings shared by every scenario.")
    structures: Annotated[list[Literal["P", "PI", "PD", "PID"]], Field(min_length=1)] = Field(
        ["P", "PI", "PD", "PID"], description="Structures compared (PID should be among them).")
    bounds: BoundsSchema = Field(default_factory=BoundsSchema, description="Gain bounds.")
    reference: GainsSchema = Field(default_factory=lambda: GainsSchema(**PAPER_GAINS),
                                  description="First start of the engine (fixed gains set to 0).")
    engine: EngineSchema = Field(description="The one engine used for every structure.")
    warm_start: bool = Field(True, description=(
        "Start a structure from the best of the reference and its nested structures' tuned "
        "gains (PID from P, PI, PD), so a richer structure never ends worse than a nested one."))
    tolerance: Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)] = Field(
        0.02, description="A simpler structure 'suffices' within this relative cost of PID's.")
    scenarios: Annotated[list[StudyScenarioSchema], Field(min_length=1)] = Field(
        description="Scenarios, each tuned separately.")
    combined: Optional[CombinedSchema] = Field(default_factory=CombinedSchema,
                                              description="Multi-scenario objective (null: skip).")

    @model_validator(mode="after")
    def _consistent(self):
        names = [s.name for s in self.scenarios]
        if len(set(names)) != len(names):
            raise ValueError(f"scenarios: names must be unique (got {names})")
        if len(set(self.structures)) != len(self.structures):
            raise ValueError(f"structures: must be unique (got {self.structures})")
        if self.combined is not None:
            for key in list(self.combined.scenarios or []) + list(self.combined.weights):
                if key not in names:
                    raise ValueError(f"combined: unknown scenario {key!r}")
        return self


def load(path):
    cfg = validate_config(PvsPidConfig, path)
    settings = {}
    for i, sc in enumerate(cfg.scenarios):
        settings[sc.name] = simulation_settings(cfg.simulation, sc.settings,
                                                where=f"scenarios[{i}].settings")
    if cfg.name is None:
        cfg = cfg.model_copy(update={"name": Path(path).stem})
    return cfg, settings


def _objective(sc, settings, cfg, structure):
    return sc.objective.to_objective([Scenario(sc.name, settings)], bounds=cfg.bounds,
                                     fixed={g: 0.0 for g in STRUCTURES[structure]})


class _Combined(Objective):
    """Sum of per-scenario objectives, each divided by its normaliser."""

    def __init__(self, parts, *, bounds, fixed):
        super().__init__([p.scenarios[0] for p, _, _ in parts], bounds=bounds, fixed=fixed)
        self.parts = parts  # (objective, weight, normaliser)

    def evaluate(self, z):
        costs, scen, metrics = 0.0, {}, {}
        stable = np.ones(np.atleast_2d(z).shape[0], dtype=bool)
        for obj, weight, norm in self.parts:
            ev = obj.evaluate(z)
            name = obj.scenarios[0].name
            scen[name] = ev.cost / norm
            metrics.update(ev.metrics)
            stable &= ev.stable
            costs = costs + weight * ev.cost / norm
        return Evaluation(cost=np.asarray(costs), scenario_costs=scen, stable=stable, metrics=metrics)

    def describe(self):
        """Plain dict: the parts' scenarios, weights and normalisers."""
        return {"parts": [{"scenario": o.scenarios[0].name, "weight": w, "normaliser": n}
                          for o, w, n in self.parts], "fixed": self.fixed, "free": list(self.free)}


def _engine(cfg, start):
    # one short tuning per (structure, scenario): nothing to resume
    return cfg.engine.to_engine(seed=cfg.seed, start=start, scratch=True)


def _tune(cfg, objective, structure, done, label, progress):
    """Tune one structure on one objective, warm-started from nested structures."""
    ref = cfg.reference.model_dump()
    candidates = [{g: (0.0 if g in STRUCTURES[structure] else v) for g, v in ref.items()}]
    if cfg.warm_start:
        candidates += [done[n]["gains"] for n in _NESTED[structure] if n in done]
    z = np.array([objective.clip(objective.free_vector(c)) for c in candidates])
    start = objective.gains_dict(z[int(np.argmin(objective.evaluate(z).cost))])
    callback = None if progress is None else (lambda e, c: progress(label, e, c))
    res = _engine(cfg, start).tune(objective, progress=callback)
    if progress is not None:
        progress(label, res.evaluations, res.cost, done=True)
    return res


# -- conclusions (computed) --------------------------------------------------------

_ORDER = {"P": 1, "PI": 2, "PD": 2, "PID": 3}


def simplest_within(costs, tolerance):
    """The simplest structure whose cost is within ``tolerance`` of PID's.

    Parameters
    ----------
    costs : dict
        Structure -> cost (must contain ``"PID"``).
    tolerance : float
        Relative margin, e.g. 0.02.

    Returns
    -------
    str
        Fewest free gains first, then lowest cost; ``"PID"`` if nothing simpler qualifies.
    """
    pid = costs["PID"]
    ok = [s for s, c in costs.items() if c <= pid + tolerance * abs(pid)]
    return min(ok, key=lambda s: (_ORDER[s], costs[s]))


def _rel(c, pid):
    return (c - pid) / abs(pid) if pid else float("inf")


def conclusions(doc):
    """Per scenario (and combined): does a simpler controller win? From the numbers.

    Parameters
    ----------
    doc : dict
        results.json content (``structures``, ``scenarios``, ``tolerance``).
    """
    tol = doc["tolerance"]
    by = {s["structure"]: s for s in doc["structures"]}
    out = []
    if "PID" not in by:
        return ["PID is not among the structures; nothing to compare against."]
    names = [sc["name"] for sc in doc["scenarios"]] + (["combined"] if doc.get("combined") else [])
    for name in names:
        if name == "combined":
            costs = {s: by[s]["cost"] for s in by}
            key = None
        else:
            costs = {s: by[s]["per_scenario"][name]["cost"] for s in by}
            key = next(sc["key_metric"] for sc in doc["scenarios"] if sc["name"] == name)
        pid = costs["PID"]
        best = min(costs, key=lambda s: (costs[s], _ORDER[s]))
        pick = simplest_within(costs, tol)

        def km(s):
            if key is None:
                return "—"
            v = by[s]["per_scenario"][name]["metrics"].get(key)
            return "—" if v is None else format(v, ".4g")

        others = ", ".join(f"{s} {100 * _rel(c, pid):+.1f} %" for s, c in costs.items()
                           if s not in (pick, "PID"))
        if pick != "PID":
            line = (f"{name}: {pick} suffices — cost {costs[pick]:.4g} vs PID {pid:.4g} "
                    f"({100 * _rel(costs[pick], pid):+.2f} %, within {100 * tol:g} %)"
                    + (f"; {key} {km(pick)} vs {km('PID')}" if key else "")
                    + (f"; the others relative to PID: {others}" if others else "") + ".")
        else:
            simpler = {s: c for s, c in costs.items() if s != "PID"}
            if simpler:
                s2 = min(simpler, key=simpler.get)
                line = (f"{name}: PID earns its place — the best simpler structure, {s2}, costs "
                        f"{100 * _rel(simpler[s2], pid):.1f} % more ({simpler[s2]:.4g} vs {pid:.4g})"
                        + (f"; {key} {km(s2)} vs {km('PID')}" if key else "") + ".")
            else:
                line = f"{name}: only PID was tuned."
        if best != "PID" and costs[best] < pid - 1e-12 * abs(pid):
            line += (f" {best} is even cheaper than PID ({costs[best]:.4g}) although PID contains "
                     f"it: the optimiser's budget, not the structure, limits PID here.")
        out.append(line)
    wins = [ln.split(":")[0] for ln in out if " suffices " in ln]
    out.append(f"A simpler controller suffices in {len(wins)} of {len(names)} cases"
               + (f" ({', '.join(wins)})." if wins else "."))
    out.extend(_at_bounds(doc))
    return out


def _at_bounds(doc):
    """Say when tuned gains sit on a bound: then the bound, not the structure, decides."""
    bounds = doc["config"]["bounds"]
    hits = {}
    total = 0
    for s in doc["structures"]:
        runs = list(s["per_scenario"].values()) + ([{"gains": s["gains"]}] if s.get("gains") else [])
        for p in runs:
            total += 1
            for g in ("kp", "ki", "kd"):
                lo, hi = bounds[g]
                if abs(p["gains"][g] - hi) <= 1e-6 * max(1.0, abs(hi)):
                    hits[g] = hits.get(g, 0) + 1
    return [f"{g} ends on its upper bound {bounds[g][1]:g} in {n} of {total} tunings: there the "
            f"bound (a stand-in for actuator limits) limits the cost, not the structure."
            for g, n in sorted(hits.items())]


# -- outputs ----------------------------------------------------------------------

def _plot_heatmap(doc, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tuner.plots import save_figure

    structs = [s["structure"] for s in doc["structures"]]
    cols = [sc["name"] for sc in doc["scenarios"]] + (["combined"] if doc.get("combined") else [])
    cost = np.full((len(structs), len(cols)), np.nan)
    text = [["" for _ in cols] for _ in structs]
    for i, s in enumerate(doc["structures"]):
        for j, name in enumerate(cols):
            if name == "combined":
                c, extra = s["cost"], ""
            else:
                p = s["per_scenario"][name]
                c = p["cost"]
                key = p["key_metric"]
                v = p["metrics"].get(key)
                extra = f"\n{key}\n{'—' if v is None else format(v, '.3g')}"
            cost[i, j] = c
            text[i][j] = f"{c:.4g}{extra}"
    rel = cost / np.nanmin(cost, axis=0, keepdims=True)
    fig, ax = plt.subplots(figsize=(1.6 * len(cols) + 1.5, 0.9 * len(structs) + 1.8), dpi=110)
    im = ax.imshow(np.log10(rel), cmap="viridis_r", aspect="auto", vmin=0)
    for i in range(len(structs)):
        for j in range(len(cols)):
            ax.text(j, i, text[i][j], ha="center", va="center", fontsize=6.5,
                    color="white" if np.log10(rel[i, j]) > 0.5 * np.nanmax(np.log10(rel)) else "black")
    ax.set_xticks(range(len(cols)), cols, fontsize=8)
    ax.set_yticks(range(len(structs)), structs)
    fig.colorbar(im, ax=ax, label="log10(cost / best in column)")
    ax.set_title("tuned cost (and key metric) per structure and scenario", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, force=True)


def _report(doc):
    cols = [sc["name"] for sc in doc["scenarios"]] + (["combined"] if doc.get("combined") else [])
    L = [f"# P-only versus PID ({doc['config']['name']})", "",
         f"Engine: {doc['engine'].get('label') or doc['engine']['name']} with the same settings "
         "for every structure "
         f"({doc['engine']}); warm start from nested structures: {doc['config']['warm_start']}. "
         f"Tolerance for 'a simpler controller suffices': {100 * doc['tolerance']:g} % of PID's cost. "
         f"Wall time {doc['wall_time_s']:.1f} s.", "", "## Conclusions", ""]
    L += [f"- {c}" for c in doc["conclusions"]]
    L += ["", "## Cost (key metric) per structure and scenario", "",
          "| structure | " + " | ".join(cols) + " |", "|---|" + "---|" * len(cols)]
    for s in doc["structures"]:
        cells = []
        for name in cols:
            if name == "combined":
                cells.append(f"{s['cost']:.4g}")
            else:
                p = s["per_scenario"][name]
                v = p["metrics"].get(p["key_metric"])
                cells.append(f"{p['cost']:.4g} ({p['key_metric']} {'—' if v is None else format(v, '.3g')})")
        L.append(f"| {s['structure']} | " + " | ".join(cells) + " |")
    L += ["", "![heat map](heatmap.png)", "", "## Tuned gains", "",
          "| structure | scenario | kp | ki | kd | cost | stable |", "|---|---|---|---|---|---|---|"]
    for s in doc["structures"]:
        for name, p in s["per_scenario"].items():
            g = p["gains"]
            L.append(f"| {s['structure']} | {name} | {g['kp']:.4g} | {g['ki']:.4g} | {g['kd']:.4g} | "
                     f"{p['cost']:.4g} | {p['stable']} |")
        if doc.get("combined"):
            g = s["gains"]
            L.append(f"| {s['structure']} | combined | {g['kp']:.4g} | {g['ki']:.4g} | {g['kd']:.4g} | "
                     f"{s['cost']:.4g} | {s['stable']} |")
    L += ["", "## Scenarios and their objectives", ""]
    for sc in doc["scenarios"]:
        L.append(f"- **{sc['name']}** ([{sc['name']}.png]({sc['name']}.png)): settings {sc['settings']}; "
                 f"weights {sc['objective']['weights']}"
                 + (f"; uncertainty {sc['objective']['uncertainty']}" if sc["objective"].get("uncertainty")
                    else ""))
    if doc.get("combined"):
        L.append(f"- **combined**: sum over {doc['combined']['parts']} of weight × cost / normaliser "
                 "(the normaliser is the best cost any structure reached on that scenario alone).")
    L.append("")
    return "\n".join(L)


def run(path, out_dir=None, *, resume=False, workers=1, force=False, progress=None):
    """Run the study in config ``path``; see the module docstring.

    ``resume`` reruns into an interrupted folder; ``workers`` is accepted for the
    common interface. ``progress(label, evaluations, best_cost, done=False)`` is
    called while the engine runs, when given.
    """
    cfg, settings = load(path)
    out = Path(out_dir) if out_dir is not None else default_out_dir(cfg.name)
    t0 = time.perf_counter()
    bounds = cfg.bounds.as_dict()
    with output_folder(out, force=force, resume=resume):
        per = {s: {} for s in cfg.structures}
        objectives = {}
        for sc in cfg.scenarios:
            done = {}
            for s in cfg.structures:
                obj = _objective(sc, settings[sc.name], cfg, s)
                objectives[(s, sc.name)] = obj
                res = _tune(cfg, obj, s, done, f"{s}/{sc.name}", progress)
                done[s] = {"gains": res.gains}
                per[s][sc.name] = {"gains": res.gains, "cost": res.cost, "stable": res.stable,
                                   "metrics": res.metrics[sc.name], "key_metric": sc.key_metric,
                                   "evaluations": res.evaluations, "wall_time_s": res.wall_time_s}
        combined_doc, comb = None, {}
        if cfg.combined is not None:
            names = cfg.combined.scenarios or [sc.name for sc in cfg.scenarios]
            norm = {n: min(per[s][n]["cost"] for s in cfg.structures) for n in names}
            done = {}
            for s in cfg.structures:
                parts = [(objectives[(s, n)], cfg.combined.weights.get(n, 1.0), norm[n]) for n in names]
                obj = _Combined(parts, bounds=bounds, fixed={g: 0.0 for g in STRUCTURES[s]})
                res = _tune(cfg, obj, s, done, f"{s}/combined", progress)
                done[s] = {"gains": res.gains}
                comb[s] = res
            combined_doc = {"parts": [{"scenario": n, "weight": cfg.combined.weights.get(n, 1.0),
                                       "normaliser": norm[n]} for n in names]}
        structures = []
        for s in cfg.structures:
            entry = {"structure": s, "fixed_zero": list(STRUCTURES[s])}
            if s in comb:
                r = comb[s]
                entry.update(gains=r.gains, cost=r.cost, stable=r.stable, metrics=r.metrics,
                             scenario_costs={n: float(v[0]) for n, v in comb[s].extra.get(
                                 "scenario_costs", {}).items()} or None)
            else:
                entry.update(gains=None, cost=None, stable=None, metrics={})
            entry["per_scenario"] = per[s]
            structures.append(entry)
        doc = {
            "study": "p_vs_pid",
            **provenance(cfg, path),
            "engine": cfg.engine.model_dump(),
            "tolerance": cfg.tolerance,
            "scenarios": [{"name": sc.name, "key_metric": sc.key_metric,
                           "settings": {k: v for k, v in settings[sc.name].to_dict().items()
                                        if v != simulation_settings().to_dict()[k]},
                           "objective": sc.objective.model_dump()} for sc in cfg.scenarios],
            "combined": combined_doc,
            "structures": structures,
        }
        doc["conclusions"] = conclusions(doc)
        doc["wall_time_s"] = time.perf_counter() - t0
        _write_outputs(out, doc, cfg, settings)
    return StudyOutcome(out_dir=out, results=doc)


def _write_outputs(out, doc, cfg, settings):
    from tuner.plots import plot_responses

    for sc in cfg.scenarios:
        runs, labels = [], []
        for s in doc["structures"]:
            g = s["per_scenario"][sc.name]["gains"]
            runs.append(simulate(g["kp"], g["ki"], g["kd"], settings=settings[sc.name]))
            labels.append(f"{s['structure']}: kp={g['kp']:.3g} ki={g['ki']:.3g} kd={g['kd']:.3g}")
        plot_responses(runs, labels, out / f"{sc.name}.png", title=f"scenario {sc.name}: tuned per structure",
                       force=True, mark=False)
    _plot_heatmap(doc, out / "heatmap.png")
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["structure", "scenario", "kp", "ki", "kd", "cost", "key_metric", "key_value"])
    for s in doc["structures"]:
        for name, p in s["per_scenario"].items():
            g = p["gains"]
            w.writerow([s["structure"], name, repr(g["kp"]), repr(g["ki"]), repr(g["kd"]),
                        repr(p["cost"]), p["key_metric"], repr(p["metrics"].get(p["key_metric"]))])
        if s["gains"] is not None:
            g = s["gains"]
            w.writerow([s["structure"], "combined", repr(g["kp"]), repr(g["ki"]), repr(g["kd"]),
                        repr(s["cost"]), "", ""])
    write_text(out / "table.csv", buf.getvalue(), force=True)
    write_text(out / "report.md", _report(doc), force=True)
    write_json(out / "results.json", doc, force=True)


if __name__ == "__main__":
    from tuner.cli import script_main

    sys.exit(script_main(run, __doc__))
