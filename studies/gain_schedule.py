"""Study ``gain_schedule``: steering gains scheduled on speed against fixed gains.

python-control's gain-scheduled vehicle steering example (``steering-gainsched.py``,
after Åström and Murray's *Feedback Systems*, example 8.10) steers a kinematic bicycle
of wheelbase ``l`` onto a lane ``yref`` away. About the straight path at speed ``v`` the
lateral position follows the steering angle as ``y'' = (v^2/l) phi``, so a fixed
controller that suits one speed is too slow at a lower one and too aggressive at a
higher one. Its controller places the lateral poles at ``s^2 + a1 s + a2`` (``a1 =
2 zeta omega``, ``a2 = omega^2``) at every speed: ``phi = -(a2 l/v^2) e_y - (a1 l/v)
e_theta``, a PD on the lateral position (``theta ~ y'/v``) with gains ``kp = a2 l/v^2``
and ``kd = a1 l/v^2``, scheduled on speed by formula.

Here, in tuner's sampled loop (PD on the measured position, steering limited to
``max_steer``), three designs are compared over the tuning speeds and over speeds
between the breakpoints that no design was tuned on:

* **fixed**: one (kp, kd) tuned jointly over every tuning speed;
* **scheduled**: kp and kd at each breakpoint, tuned jointly over the same speeds
  (gains scheduled on the operating point, interpolated linearly in between);
* **python-control**: the example's formula at each speed.

Every loop here is a fixed-gain loop at its speed (the speed is constant in a run), so
stability is exact per speed, and is reported per speed (frozen operating points).
The vehicle's heading nonlinearity (``sin theta``) is left out: this is the
linearisation the schedule is designed on.

Run with ``tuner run configs/gain_schedule.yaml``. Outputs: ``results.json``,
``table.csv``, ``gains.png`` (the gains against speed), ``responses.png`` (the lane
change at every evaluated speed) and ``report.md``.
"""

import sys
import time
from pathlib import Path
from typing import Annotated, Literal, Optional

import numpy as np
from pydantic import Field, model_validator

from tuner._schema import Finite, Positive, Strict
from tuner.config import (EngineSchema, ObjectiveSchema, SimulationSchema, simulation_settings,
                          validate_config)
from tuner.io import default_out_dir, output_folder, write_json, write_text
from tuner.objective import Scenario
from tuner.schedule import GainSchedule, check_breakpoints, interpolate
from tuner.study import StudyOutcome, provenance

__all__ = ["DESIGNS", "GainScheduleConfig", "load", "run"]

#: The designs compared, in the order of every table.
DESIGNS = ("fixed", "scheduled", "python-control")


class PoleDesignSchema(Strict):
    """python-control's design: the lateral closed loop's poles."""

    omega: Positive = Field(2.0, description="Natural frequency (rad/s); the example's latomega_c.")
    zeta: Positive = Field(0.5, description="Damping ratio; the example's latzeta_c.")


class GainScheduleConfig(Strict):
    """Config of the ``gain_schedule`` study (``configs/gain_schedule.yaml``)."""

    study: Literal["gain_schedule"] = Field(description="Must be 'gain_schedule'.")
    name: Optional[str] = Field(None, description="Study name (default: the file name).")
    seed: Annotated[int, Field(ge=0)] = Field(0, description="Seed of the engine.")
    wheelbase: Positive = Field(3.0, description="Wheelbase l (m); the example's 3.")
    max_steer: Positive = Field(0.5, description="Steering limit (rad); the example's maxsteer.")
    lane: Finite = Field(1.0, description="The lane change yref (m).")
    simulation: SimulationSchema = Field(default_factory=SimulationSchema, description=(
        "Loop settings shared by every speed (h, horizon, rules); the plant, the set-point and "
        "the steering limit come from the keys above."))
    speeds: Annotated[list[Positive], Field(min_length=1)] = Field(description=(
        "Speeds (m/s) the designs are tuned on, one scenario each."))
    held_out: list[Positive] = Field(default_factory=list, description=(
        "Speeds (m/s) only evaluated: between the breakpoints, no design was tuned there."))
    breakpoints: list[Finite] = Field(description="The schedule's breakpoints (speeds, m/s).")
    smoothness: Annotated[float, Field(ge=0, allow_inf_nan=False)] = Field(
        0.0, description="The schedule's smoothness weight (tuner.schedule.GainSchedule).")
    bounds: dict[Literal["kp", "kd"], Annotated[list[Finite], Field(min_length=2, max_length=2)]] = \
        Field(description="Bounds [low, high] of kp and kd (the PD's gains; ki is 0).")
    objective: ObjectiveSchema = Field(default_factory=ObjectiveSchema, description=(
        "Weights and constraints of every speed's cost (each speed one scenario, weight 1)."))
    engine: EngineSchema = Field(description="The engine of both tuned designs.")
    python_control: PoleDesignSchema = Field(default_factory=PoleDesignSchema, description=(
        "The poles of python-control's scheduled design."))

    @model_validator(mode="after")
    def _consistent(self):
        check_breakpoints("breakpoints", self.breakpoints)
        for key in ("kp", "kd"):
            if key not in self.bounds:
                raise ValueError(f"bounds.{key}: required")
        if len(set(self.speeds)) != len(self.speeds):
            raise ValueError(f"speeds: must be distinct (got {self.speeds})")
        return self


def load(path):
    """Validate a config; returns ``(config, {speed: SimulationSettings})`` over the tuning
    and held-out speeds."""
    cfg = validate_config(GainScheduleConfig, path)
    settings = {v: _lateral(cfg, v) for v in sorted(set(cfg.speeds) | set(cfg.held_out))}
    return cfg, settings


def _lateral(cfg, v):
    """The loop at speed ``v``: y'' = (v^2/l) phi, steering limited, PD on the position."""
    plant = {"tf": {"num": [v * v / cfg.wheelbase], "den": [1.0, 0.0, 0.0]}}
    return simulation_settings(cfg.simulation, {"plant": plant, "ref": cfg.lane,
                                                "w_max": cfg.max_steer,
                                                "derivative_on": "measurement"},
                               where=f"speed {v:g}")


def _name(v):
    return f"v{v:g}"


def _objective(cfg, settings, schedule):
    scenarios = [Scenario(_name(v), settings[v], 1.0, v if schedule is not None else None)
                 for v in cfg.speeds]
    return cfg.objective.to_objective(
        scenarios, bounds=_Bounds(cfg.bounds), fixed={"ki": 0.0}, schedule=schedule)


class _Bounds:
    """The bounds as ObjectiveSchema.to_objective takes them."""

    def __init__(self, bounds):
        self._bounds = {k: tuple(v) for k, v in bounds.items()}

    def as_dict(self):
        return {"ki": (0.0, 1.0), **self._bounds}


def _pole_gains(cfg, v):
    """python-control's scheduled gains at speed ``v``."""
    w, z, l = cfg.python_control.omega, cfg.python_control.zeta, cfg.wheelbase
    return {"kp": w * w * l / (v * v), "ki": 0.0, "kd": 2.0 * z * w * l / (v * v)}


def _gains_at(design, v, cfg):
    """The fixed gains design ``design`` runs at speed ``v``."""
    if design["name"] == "python-control":
        return _pole_gains(cfg, v)
    g = design["gains"]
    if "kp" in g:
        return {k: g[k] for k in ("kp", "ki", "kd")}
    bp = design["breakpoints"]
    return {k: float(interpolate(bp, [g[f"{k}[{i}]"] for i in range(len(bp))], v))
            for k in ("kp", "ki", "kd")}


def _evaluate(design, cfg, settings):
    """Metrics and exact stability of a design at every speed."""
    from tuner import simulate
    from tuner.settings import make_settings
    from tuner.stability import spectral_radius

    out = {}
    for v, s in settings.items():
        g = _gains_at(design, v, cfg)
        res = simulate(g["kp"], g["ki"], g["kd"], settings=s)
        rho = float(spectral_radius(g["kp"], g["ki"], g["kd"],
                                    settings=make_settings(s, w_max=None)))
        out[_name(v)] = {"speed": v, "held_out": v not in cfg.speeds, "gains": g,
                         "metrics": res.metrics.to_dict(), "spectral_radius": rho,
                         "stable": rho < 1.0}
    return out


def _tune(cfg, objective, label, progress):
    engine = cfg.engine.to_engine(seed=cfg.seed)
    report = None if progress is None else (lambda n, c: progress(label, n, c))
    return engine.tune(objective, progress=report)


def conclusions(doc):
    """The report's conclusions, from the numbers in ``doc``."""
    out = []
    rows = {d["name"]: d for d in doc["designs"]}
    for part, held in (("tuning speeds", False), ("held-out speeds", True)):
        iae = {name: [p["metrics"]["iae"] for p in d["per_speed"].values()
                      if p["held_out"] == held] for name, d in rows.items()}
        if not iae["fixed"]:
            continue
        total = {name: float(np.sum(v)) for name, v in iae.items()}
        worst = {name: float(np.max(v)) for name, v in iae.items()}
        out.append(f"Over the {part} ({len(iae['fixed'])}): total lateral IAE "
                   + ", ".join(f"{n} {total[n]:.4g} m·s (worst {worst[n]:.4g})" for n in DESIGNS)
                   + f"; the schedule is {100 * (1 - total['scheduled'] / total['fixed']):.1f} % "
                   "below the fixed gains.")
    for name, d in rows.items():
        bad = [p["speed"] for p in d["per_speed"].values() if not p["stable"]]
        if bad:
            out.append(f"{name} is unstable at speed(s) {', '.join(f'{v:g}' for v in bad)} m/s "
                       "(exact, frozen speed).")
    if all(p["stable"] for d in rows.values() for p in d["per_speed"].values()):
        out.append("Every design is stable at every speed (exact test of each frozen speed's "
                   "linear loop, steering limit left out).")
    out.append("Status: " + "; ".join(f"{d['name']} {d['status']}" for d in doc["designs"]
                                      if d.get("status")) + ".")
    return out


def _report(doc):
    L = [f"# Gain scheduling on speed ({doc['config']['name']})", "",
         "python-control's gain-scheduled steering example in tuner's sampled loop: the "
         "lateral position of a bicycle of wheelbase "
         f"{doc['wheelbase']:g} m at speed v, y'' = (v^2/l) phi, steering limited to "
         f"{doc['max_steer']:g} rad, a {doc['lane']:g} m lane change. PD on the measured "
         f"position; breakpoints {doc['breakpoints']} m/s. Wall time {doc['wall_time_s']:.1f} s.",
         "", "## Conclusions", ""] + [f"- {c}" for c in doc["conclusions"]]
    L += ["", "## Per speed", "",
          "| speed (m/s) | held out | design | kp | kd | IAE (m·s) | overshoot (%) | "
          "settling (s) | peak steer (rad) | spectral radius |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    speeds = sorted(next(iter(doc["designs"]))["per_speed"].values(), key=lambda p: p["speed"])
    for p0 in speeds:
        key = _name(p0["speed"])
        for d in doc["designs"]:
            p = d["per_speed"][key]
            m, g = p["metrics"], p["gains"]
            L.append(f"| {p['speed']:g} | {'yes' if p['held_out'] else ''} | {d['name']} | "
                     f"{g['kp']:.4g} | {g['kd']:.4g} | {m['iae']:.4g} | {m['overshoot']:.3g} | "
                     f"{'—' if m['settling_time'] is None else format(m['settling_time'], '.3g')} | "
                     f"{m['peak_w']:.3g} | {p['spectral_radius']:.6g} |")
    L += ["", "![gains against speed](gains.png)", "", "![lane change](responses.png)", "",
          "## Designs", ""]
    for d in doc["designs"]:
        L.append(f"- **{d['name']}**: {d['how']}")
    L += ["", "Stability is exact per speed: each run holds its speed, so each is a fixed-gain "
          "loop (frozen operating point). A speed that changes during a run is not covered.", ""]
    return "\n".join(L)


def _table(designs):
    """table.csv: one row per design and speed, numbers at full precision."""
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["speed", "held_out", "design", "kp", "kd", "iae", "overshoot",
                "spectral_radius", "stable"])
    for d in designs:
        for p in d["per_speed"].values():
            w.writerow([repr(p["speed"]), p["held_out"], d["name"], repr(p["gains"]["kp"]),
                        repr(p["gains"]["kd"]), repr(p["metrics"]["iae"]),
                        repr(p["metrics"]["overshoot"]), repr(p["spectral_radius"]), p["stable"]])
    return buf.getvalue()


def _plots(doc, cfg, settings, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tuner import simulate
    from tuner.plots import save_figure

    vs = np.linspace(min(settings), max(settings), 200)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), dpi=110)
    for d, style in zip(doc["designs"], ("-", "-", "--")):
        gains = [_gains_at(d, v, cfg) for v in vs]
        for ax, k in zip(axes, ("kp", "kd")):
            ax.plot(vs, [g[k] for g in gains], style, label=d["name"])
    for ax, k in zip(axes, ("kp", "kd")):
        for v in cfg.breakpoints:
            ax.axvline(v, color="0.85", lw=0.8, zorder=0)
        ax.set_xlabel("speed v (m/s)")
        ax.set_ylabel(k)
        ax.set_yscale("log")
    axes[0].legend(fontsize=8)
    fig.suptitle("steering gains against speed (grey: breakpoints)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, out / "gains.png", force=True)

    n = len(settings)
    cols = min(n, 4)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.1 * cols, 2.5 * rows), dpi=110,
                             squeeze=False, sharey=True)
    for ax, (v, s) in zip(axes.ravel(), settings.items()):
        for d in doc["designs"]:
            g = _gains_at(d, v, cfg)
            res = simulate(g["kp"], g["ki"], g["kd"], settings=s)
            ax.plot(res.t, res.x, label=d["name"])
        ax.axhline(cfg.lane, color="k", lw=0.6, ls=":")
        held = " (held out)" if v not in cfg.speeds else ""
        ax.set_title(f"v = {v:g} m/s{held}", fontsize=8)
        ax.set_xlabel("t (s)", fontsize=8)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    axes[0, 0].set_ylabel("lateral position y (m)", fontsize=8)
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, out / "responses.png", force=True)


def run(path, out_dir=None, *, resume=False, workers=1, force=False, progress=None):
    """Run the study in config ``path``; see the module docstring. ``resume`` and
    ``workers`` are accepted for the common interface (the engines run again)."""
    cfg, settings = load(path)
    out = Path(out_dir) if out_dir is not None else default_out_dir(cfg.name)
    t0 = time.perf_counter()
    schedule = GainSchedule("operating_point", tuple(cfg.breakpoints), cfg.smoothness)
    scheduled_obj = _objective(cfg, settings, schedule)
    with output_folder(out, force=force, resume=resume):
        fixed = _tune(cfg, scheduled_obj.flat(), "fixed", progress)
        scheduled = _tune(cfg, scheduled_obj, "scheduled", progress)
        w, z = cfg.python_control.omega, cfg.python_control.zeta
        designs = [
            {"name": "fixed", "gains": fixed.gains, "cost": fixed.cost, "status": fixed.status,
             "message": fixed.message, "how": f"one (kp, kd) tuned by {fixed.engine} over "
             f"every tuning speed ({fixed.evaluations} evaluations)"},
            {"name": "scheduled", "gains": scheduled.gains, "cost": scheduled.cost,
             "status": scheduled.status, "message": scheduled.message,
             "breakpoints": list(cfg.breakpoints),
             "how": f"kp and kd at each breakpoint tuned jointly by {scheduled.engine} over "
             f"every tuning speed ({scheduled.evaluations} evaluations), interpolated "
             "linearly in speed"},
            {"name": "python-control", "gains": None, "cost": None, "status": None,
             "how": f"the example's formula kp = omega^2 l/v^2, kd = 2 zeta omega l/v^2 "
             f"(omega {w:g}, zeta {z:g}), exact at every speed"},
        ]
        for d in designs:
            d["per_speed"] = _evaluate(d, cfg, settings)
        doc = {"study": "gain_schedule", **provenance(cfg, path), "wheelbase": cfg.wheelbase,
               "max_steer": cfg.max_steer, "lane": cfg.lane, "breakpoints": list(cfg.breakpoints),
               "objective": scheduled_obj.describe(), "designs": designs}
        doc["conclusions"] = conclusions(doc)
        doc["wall_time_s"] = time.perf_counter() - t0
        write_text(out / "table.csv", _table(designs), force=True)
        _plots(doc, cfg, settings, out)
        write_text(out / "report.md", _report(doc), force=True)
        write_json(out / "results.json", doc, force=True)
    return StudyOutcome(out_dir=out, results=doc)


if __name__ == "__main__":
    from tuner.cli import script_main

    sys.exit(script_main(run, __doc__))
