"""Study ``cascade``: one PI against a cascade of two PIs tuned jointly.

MATLAB's documented cascade example ("Design Cascade Control System", Control System
Toolbox): an inner plant ``G2 = 3/(s+2)`` feeds an outer plant ``G1 = 10/(s+1)^3``, and
a load disturbance enters at the inner plant's input. A single PI on the outer output
(MATLAB's design: ``Kp = 0.0119``, ``Ti = 0.849`` in standard form, crossover 0.2 rad/s)
sees the disturbance only after the slow outer plant; a cascade measures the inner
output too and rejects it there.

Three designs, every one in tuner's sampled loop (``h``, trapezoid integral, the plant
held between samples) and priced the same way:

* **MATLAB PI**: the documented gains, ``ki = Kp/Ti``;
* **tuner PI**: one PI on the outer output, tuned;
* **tuner cascade**: an outer PI whose command is the set-point of an inner PI on the
  inner output, both tuned jointly (:class:`tuner.network_objective.NetworkObjective`).

The tuned designs minimise the outer output's IAE over two scenarios (a load step at
the inner plant's input, weight ``weights.load``; a set-point step, weight
``weights.setpoint``) with the outer loop's Ms at most MATLAB's design's (``ms_max``,
null: computed) and, in the cascade, the inner loop's Ms at most ``inner_ms_max``. The
outer loop is opened at its controller's output with the inner loop closed
(:func:`tuner.network_analysis.loop_margins`); for one PI that is the plant input.

Run with ``tuner run configs/cascade.yaml``. Outputs: ``results.json``, ``table.csv``,
``responses.png`` (the load and set-point responses) and ``report.md``.
"""

import sys
import time
from pathlib import Path
from typing import Annotated, Any, Literal, Optional

from pydantic import Field, field_validator

from tuner._schema import Positive, Range, Seed, Strict
from tuner.config import NetworkEngineSchema, validate_config
from tuner.io import default_out_dir, output_folder, write_json, write_text
from tuner.study import StudyOutcome, provenance

__all__ = ["DESIGNS", "CascadeConfig", "load", "networks", "run"]

#: The designs compared, in the order of every table.
DESIGNS = ("MATLAB PI", "tuner PI", "tuner cascade")
#: The scenarios every design is priced on (the objective's weights name them).
SCENARIOS = ("load", "setpoint")


class StandardPI(Strict):
    """A PI in standard form, ``Kp (1 + 1/(Ti s))``."""

    kp: Positive = Field(description="Proportional gain Kp.")
    ti: Positive = Field(description="Integral time Ti (s); ki = Kp/Ti.")


class WeightsSchema(Strict):
    """Weights of the outer output's IAE in each scenario."""

    load: Annotated[float, Field(ge=0, allow_inf_nan=False)] = Field(
        1.0, description="The load-disturbance step's IAE.")
    setpoint: Annotated[float, Field(ge=0, allow_inf_nan=False)] = Field(
        1.0, description="The set-point step's IAE.")


class CascadeBounds(Strict):
    """Bounds ``[low, high]`` of the tuned gains (a network has no default bounds)."""

    outer_kp: Range = Field(description="Outer (or single) PI's kp.")
    outer_ki: Range = Field(description="Outer (or single) PI's ki (1/s).")
    inner_kp: Range = Field(description="Inner PI's kp.")
    inner_ki: Range = Field(description="Inner PI's ki (1/s).")


class CascadeConfig(Strict):
    """Config of the ``cascade`` study (``configs/cascade.yaml``)."""

    study: Literal["cascade"] = Field(description="Must be 'cascade'.")
    name: Optional[str] = Field(None, description="Study name (default: the file name).")
    seed: Seed = Field(0, description="Seed of the engine.")
    inner_plant: dict[str, Any] = Field(description=(
        "The inner plant G2 (a plant mapping, as a config's plant:), from the inner loop's "
        "input to its output."))
    outer_plant: dict[str, Any] = Field(description=(
        "The outer plant G1, from the inner output to the outer output."))
    h: Positive = Field(0.05, description="Sample time of both loops (s).")
    horizon: Positive = Field(100.0, description="Length of each scenario (s).")
    load: Positive = Field(1.0, description=(
        "Size of the load step at the inner plant's input (at t = 0, set-point 0)."))
    matlab: StandardPI = Field(description="MATLAB's single-loop PI.")
    weights: WeightsSchema = Field(default_factory=WeightsSchema, description=(
        "Weights of the outer IAE in the two scenarios."))
    ms_max: Optional[Positive] = Field(None, description=(
        "Largest outer-loop Ms of the tuned designs; null: MATLAB's design's."))
    inner_ms_max: Positive = Field(1.5, description="Largest inner-loop Ms of the cascade.")
    bounds: CascadeBounds = Field(description="Bounds of the tuned gains.")
    engine: NetworkEngineSchema = Field(description=(
        "The engine of both tuned designs: auto, nelder-mead or optuna (those that tune a "
        "network's gains jointly)."))

    @field_validator("inner_plant", "outer_plant")
    @classmethod
    def _plant(cls, value, info):
        from tuner.plant import as_plant

        plant = as_plant(value, info.field_name)
        if plant.delay:
            raise ValueError(f"{info.field_name}.delay: not supported in a cascade")
        return value



def load(path):
    """Validate a config; returns it."""
    return validate_config(CascadeConfig, path)


def _plant(cfg):
    """The two plants in series, the load added at the inner plant's input."""
    import control

    from tuner.plant import as_plant

    inner = as_plant(cfg.inner_plant).to_control()
    outer = as_plant(cfg.outer_plant).to_control()
    inner.set_inputs(["v"])
    inner.set_outputs(["y1"])
    outer.set_inputs(["y1"])
    outer.set_outputs(["y2"])
    junction = control.summing_junction(["u", "d"], "v")
    return control.interconnect([junction, inner, outer], inputs=["u", "d"],
                                outputs=["y1", "y2"])


def networks(cfg, design):
    """``{scenario: Network}`` of one design (gains left at 0: the objective sets them)."""
    from tuner.network import Controller, Network

    plant = _plant(cfg)
    if design == "tuner cascade":
        loops = [Controller("outer", measures="y2", setpoint="r"),
                 Controller("inner", measures="y1", setpoint="outer", drives="u")]
    else:
        loops = [Controller("outer", measures="y2", setpoint="r", drives="u")]
    cases = {"load": {"r": 0.0, "d": cfg.load}, "setpoint": {"r": 1.0, "d": 0.0}}
    return {name: Network(plant, loops, signals={"r": case["r"]}, inputs={"d": case["d"]},
                          h=cfg.h, horizon=cfg.horizon) for name, case in cases.items()}


def _objective(cfg, design, ms_max, fixed=None):
    from tuner.network_objective import NetworkObjective, NetworkScenario

    nets = networks(cfg, design)
    weights = cfg.weights.model_dump()
    scenarios = [NetworkScenario(name, nets[name], weights[name]) for name in SCENARIOS]
    loops = ("outer", "inner") if design == "tuner cascade" else ("outer",)
    constraints = {"outer.ms": {"max": ms_max}}
    if "inner" in loops:
        constraints["inner.ms"] = {"max": cfg.inner_ms_max}
    b = cfg.bounds
    bounds = {"outer.kp": b.outer_kp, "outer.ki": b.outer_ki, "inner.kp": b.inner_kp,
              "inner.ki": b.inner_ki}
    fixed = dict(fixed or {}, **{f"{loop}.kd": 0.0 for loop in loops})
    return NetworkObjective(scenarios, weights={"outer.iae": 1.0}, constraints=constraints,
                            bounds={k: v for k, v in bounds.items()
                                    if k.partition(".")[0] in loops and k not in fixed},
                            fixed=fixed)


def _evaluate(cfg, design, gains):
    """Per scenario: every loop's metrics; the margins of every loop (the set-point
    scenario's network: margins do not depend on the signals) and the exact stability."""
    from tuner.network_analysis import loop_margins, stability
    from tuner.network_sim import simulate_network

    nets = networks(cfg, design)
    out = {}
    for name, net in nets.items():
        res = simulate_network(net, gains)
        out[name] = {loop: m.to_dict() for loop, m in res.metrics.items()}
    net = nets["setpoint"]
    st = stability(net, gains)
    margins = ({loop: m.to_dict() for loop, m in loop_margins(net, gains).items()}
               if st.stable else {})
    return {"scenarios": out, "margins": margins, "spectral_radius": st.spectral_radius,
            "stable": st.stable}


def _matlab_gains(cfg):
    kp = cfg.matlab.kp
    return {"outer.kp": kp, "outer.ki": kp / cfg.matlab.ti, "outer.kd": 0.0}


def _tune(cfg, objective, label, progress):
    engine = cfg.engine.to_engine(seed=cfg.seed)
    report = None if progress is None else (lambda n, c: progress(label, n, c))
    return engine.tune(objective, progress=report)


def conclusions(doc):
    """The report's conclusions, from the numbers in ``doc``."""
    rows = {d["name"]: d for d in doc["designs"]}
    iae = {n: rows[n]["evaluation"]["scenarios"]["load"]["outer"]["iae"] for n in DESIGNS}
    sp = {n: rows[n]["evaluation"]["scenarios"]["setpoint"]["outer"]["iae"] for n in DESIGNS}
    ms = {n: rows[n]["evaluation"]["margins"].get("outer", {}).get("ms") for n in DESIGNS}
    ref = iae["MATLAB PI"]
    out = ["Load-disturbance IAE of the outer output: "
           + ", ".join(f"{n} {iae[n]:.4g}" for n in DESIGNS)
           + f"; the cascade's is {100 * (1 - iae['tuner cascade'] / ref):.1f} % below MATLAB's "
           f"PI and {100 * (1 - iae['tuner cascade'] / iae['tuner PI']):.1f} % below the "
           "tuned single PI.",
           "Outer-loop Ms: " + ", ".join(f"{n} {'—' if ms[n] is None else format(ms[n], '.4g')}"
                                         for n in DESIGNS)
           + f" (the tuned designs at most {doc['ms_max']:.4g}).",
           "Set-point IAE: " + ", ".join(f"{n} {sp[n]:.4g}" for n in DESIGNS) + "."]
    unstable = [n for n in DESIGNS if not rows[n]["evaluation"]["stable"]]
    out.append("Unstable: " + ", ".join(unstable) + "." if unstable else
               "Every design is stable (exact test of the sampled loops).")
    out.append("Status: " + "; ".join(f"{d['name']} {d['status']}" for d in doc["designs"]
                                      if d.get("status")) + ".")
    return out


def _report(doc):
    L = [f"# Cascade against one PI ({doc['config']['name']})", "",
         f"MATLAB's cascade example in tuner's sampled loop (h = {doc['h']:g} s): inner plant "
         f"{doc['plants']['inner']}, outer plant {doc['plants']['outer']}, a load step of "
         f"{doc['load']:g} at the inner plant's input. Wall time {doc['wall_time_s']:.1f} s.",
         "", "## Conclusions", ""] + [f"- {c}" for c in doc["conclusions"]]
    L += ["", "## Designs", "",
          "| design | gains | load IAE | set-point IAE | overshoot (%) | outer Ms | outer PM (°) "
          "| outer GM | inner Ms | spectral radius |", "|---|---|---|---|---|---|---|---|---|---|"]
    for d in doc["designs"]:
        e = d["evaluation"]
        mo = e["margins"].get("outer", {})
        mi = e["margins"].get("inner", {})
        gains = ", ".join(f"{k} {v:.4g}" for k, v in d["gains"].items() if not k.endswith(".kd"))

        def fmt(v, f=".4g"):
            return "—" if v is None else format(v, f)

        L.append(f"| {d['name']} | {gains} | {e['scenarios']['load']['outer']['iae']:.4g} | "
                 f"{e['scenarios']['setpoint']['outer']['iae']:.4g} | "
                 f"{e['scenarios']['setpoint']['outer']['overshoot']:.3g} | "
                 f"{fmt(mo.get('ms'))} | {fmt(mo.get('phase_margin'), '.3g')} | "
                 f"{fmt(mo.get('gain_margin'))} | {fmt(mi.get('ms'))} | "
                 f"{e['spectral_radius']:.6g} |")
    L += ["", "![load and set-point responses](responses.png)", "", "## How", ""]
    for d in doc["designs"]:
        L.append(f"- **{d['name']}**: {d['how']}")
    L += ["", "Margins: each loop opened at its controller's output with the other closed "
          "(for one PI, the plant input). IAE of the outer output over "
          f"{doc['horizon']:g} s.", ""]
    return "\n".join(L)


def _table(designs):
    """table.csv: one row per design and scenario, numbers at full precision."""
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["design", "scenario", "outer_iae", "outer_overshoot", "outer_ms", "inner_ms",
                "spectral_radius"] + [f"{k}" for k in ("outer.kp", "outer.ki", "inner.kp",
                                                       "inner.ki")])
    for d in designs:
        e = d["evaluation"]
        for sc in SCENARIOS:
            m = e["scenarios"][sc]["outer"]
            w.writerow([d["name"], sc, repr(m["iae"]), repr(m["overshoot"]),
                        repr(e["margins"].get("outer", {}).get("ms")),
                        repr(e["margins"].get("inner", {}).get("ms")), repr(e["spectral_radius"])]
                       + [repr(d["gains"].get(k)) for k in ("outer.kp", "outer.ki", "inner.kp",
                                                            "inner.ki")])
    return buf.getvalue()


def _plots(doc, cfg, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tuner.network_sim import simulate_network
    from tuner.plots import save_figure

    fig, axes = plt.subplots(2, 2, figsize=(9, 5.6), dpi=110, sharex=True)
    for d in doc["designs"]:
        for col, sc in enumerate(SCENARIOS):
            res = simulate_network(networks(cfg, d["name"])[sc], d["gains"])
            axes[0, col].plot(res.t, res.y["y2"], label=d["name"])
            axes[1, col].plot(res.t[:-1], res.u["u"], label=d["name"])
    axes[0, 0].set_title(f"load step {cfg.load:g} at the inner plant's input", fontsize=9)
    axes[0, 1].set_title("set-point step", fontsize=9)
    axes[0, 0].set_ylabel("outer output y2")
    axes[1, 0].set_ylabel("plant input u")
    for ax in axes[1]:
        ax.set_xlabel("t (s)")
    axes[0, 1].axhline(1.0, color="k", lw=0.6, ls=":")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, out / "responses.png", force=True)


def run(path, out_dir=None, *, resume=False, workers=1, force=False, progress=None):
    """Run the study in config ``path``; see the module docstring. ``resume`` and
    ``workers`` are accepted for the common interface (the engines run again)."""
    cfg = load(path)
    out = Path(out_dir) if out_dir is not None else default_out_dir(cfg.name)
    t0 = time.perf_counter()
    matlab = _matlab_gains(cfg)
    reference = _evaluate(cfg, "MATLAB PI", matlab)
    if not reference["stable"]:
        raise ValueError("matlab: the design is unstable in this loop; its Ms is undefined")
    ms_max = cfg.ms_max if cfg.ms_max is not None else reference["margins"]["outer"]["ms"]
    with output_folder(out, force=force, resume=resume):
        designs = [{"name": "MATLAB PI", "gains": matlab, "status": None, "cost": None,
                    "how": f"the documented Kp {cfg.matlab.kp:g}, Ti {cfg.matlab.ti:g} s "
                    "(ki = Kp/Ti), not tuned", "evaluation": reference}]
        for name in DESIGNS[1:]:
            obj = _objective(cfg, name, ms_max)
            res = _tune(cfg, obj, name, progress)
            designs.append({"name": name, "gains": res.gains, "status": res.status,
                            "message": res.message, "cost": res.cost,
                            "how": f"{', '.join(obj.free)} tuned jointly by {res.engine} "
                            f"({res.evaluations} evaluations): {res.message}",
                            "objective": obj.describe(),
                            "evaluation": _evaluate(cfg, name, res.gains)})
        doc = {"study": "cascade", **provenance(cfg, path), "h": cfg.h, "horizon": cfg.horizon,
               "load": cfg.load, "ms_max": ms_max,
               "plants": {k: _describe(getattr(cfg, f"{k}_plant")) for k in ("inner", "outer")},
               "designs": designs}
        doc["conclusions"] = conclusions(doc)
        doc["wall_time_s"] = time.perf_counter() - t0
        write_text(out / "table.csv", _table(designs), force=True)
        _plots(doc, cfg, out)
        write_text(out / "report.md", _report(doc), force=True)
        write_json(out / "results.json", doc, force=True)
    return StudyOutcome(out_dir=out, results=doc)


def _describe(plant):
    """A plant mapping in one line (its transfer function's coefficients)."""
    tf = plant.get("tf")
    if isinstance(tf, dict):
        return f"num {list(tf.get('num', []))}, den {list(tf.get('den', []))}"
    return str(plant)


if __name__ == "__main__":
    from tuner.cli import script_main

    sys.exit(script_main(run, __doc__))
