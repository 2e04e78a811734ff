"""Study ``robot_plane``: the paper's robot following a hand in the plane, two loops tuned
jointly as P, PI and PID.

The paper reduces its differential-drive robot to its x coordinate. Here it keeps its
full kinematics (:mod:`tuner.models.kinematics`: pose ``x, y, heading``, wheel radius
``r``, track-width parameter ``b``, each wheel's speed within ``w_max``) and follows a
hand that moves in the plane (:func:`tuner.robot_plane.hand_path`: a sidestep, a
circle, a figure-eight, or a recorded CSV path). A **distance** loop sets the common
wheel speed from how far ahead the hand is (set-point: the following distance), a
**heading** loop sets the difference of the wheel speeds from the hand's bearing
(set-point 0); ``w_r = w + dw``, ``w_l = w - dw`` (:func:`tuner.robot_plane.follower`).

For each structure (P, PI, PID in both loops) every gain of both loops is tuned jointly
(:class:`tuner.network_objective.NetworkObjective`) over all the paths: the cost is
``weights.distance`` times the distance error's IAE (m·s) plus ``weights.heading``
times the bearing's IAE (rad·s), summed over the paths with their weights.

**Local stability at the following distance**: the loop linearised about steady
following, the hand straight ahead at the following distance and both moving at
``operating_speed`` (the sidestep's speed by default); the spectral radius of the
sampled closed loop's one-step map is local (:func:`tuner.network_analysis.stability`).
At speed 0 the robot cannot move sideways: its lateral position is a neutral mode
(eigenvalue 1) and no gains make that point asymptotically stable.

**The paper's loop**: a hand on a straight line ahead, with the paper's settings
(forward Euler at ``dt_kin = 2h``, Simpson's paper rule, at rest), gives the paper's
1-D loop bit for bit; the study checks it at the paper's gains.

Run with ``tuner run configs/robot_plane.yaml``. Outputs: ``results.json``,
``table.csv``, ``paths.png`` (robot and hand in the plane), ``errors.png`` (distance
and heading errors over time) and ``report.md``.
"""

import sys
import time
from pathlib import Path
from typing import Annotated, Literal, Optional

import numpy as np
from pydantic import Field, model_validator

from tuner._schema import NonNegative, Positive, PositiveInt, Range, Seed, Strict
from tuner.config import NetworkEngineSchema, validate_config
from tuner.defaults import TRACK_HALF_WIDTH, WHEEL_RADIUS
from tuner.io import default_out_dir, output_folder, write_json, write_text
from tuner.study import StudyOutcome, provenance

__all__ = ["STRUCTURES", "RobotPlaneConfig", "load", "networks", "run"]

#: The controller structures compared (the same in both loops), in the order of the tables.
STRUCTURES = ("P", "PI", "PID")
#: The two loops of :func:`tuner.robot_plane.follower`.
LOOPS = ("distance", "heading")
#: Line styles of the designs in the figures (a later one may lie on an earlier one).
_STYLES = ("-", "-", "--")
#: The gains a structure leaves at zero.
_ZERO = {"P": ("ki", "kd"), "PI": ("kd",), "PID": ()}


class RobotSchema(Strict):
    """The paper's robot in the plane."""

    r: Positive = Field(WHEEL_RADIUS, description="Wheel radius (m); the paper's 0.05.")
    b: Positive = Field(TRACK_HALF_WIDTH, description=(
        "Half the distance between the wheels (m); the paper gives none (0.1)."))
    w_max: Positive = Field(20.0, description="Each wheel's speed limit (rad/s).")


class PathSchema(Strict):
    """One hand path (:func:`tuner.robot_plane.hand_path`, or a CSV ``t,x,y``)."""

    kind: Literal["line", "sidestep", "circle", "figure_eight", "csv"] = Field(
        description="The path's shape, or csv for a recorded path.")
    weight: NonNegative = Field(1.0, description="Weight of the path's cost.")
    start: Optional[float] = Field(None, description=(
        "Where the hand starts ahead of the robot (m); default the study's start."))
    speed: NonNegative = Field(0.2, description="line, sidestep: forward speed (m/s).")
    offset: float = Field(0.3, allow_inf_nan=False, description=(
        "sidestep: the step to the left (m)."))
    at: NonNegative = Field(3.0, description="sidestep: when the hand steps (s).")
    radius: Positive = Field(0.8, description=(
        "circle: radius; figure_eight: half-width (m)."))
    period: Positive = Field(12.0, description="circle, figure_eight: one lap (s).")
    file: Optional[str] = Field(None, description=(
        "csv: the path's file (columns t,x,y, relative to the working folder)."))

    @model_validator(mode="after")
    def _file(self):
        if (self.kind == "csv") != (self.file is not None):
            raise ValueError("file: give it for kind csv, and only then")
        return self


class LoopBounds(Strict):
    """Bounds ``[low, high]`` of one loop's gains (a structure uses those it tunes)."""

    kp: Range = Field(description="kp.")
    ki: Range = Field(description="ki.")
    kd: Range = Field(description="kd.")


class RobotPlaneConfig(Strict):
    """Config of the ``robot_plane`` study (``configs/robot_plane.yaml``)."""

    study: Literal["robot_plane"] = Field(description="Must be 'robot_plane'.")
    name: Optional[str] = Field(None, description="Study name (default: the file name).")
    seed: Seed = Field(0, description="Seed of the engine.")
    robot: RobotSchema = Field(default_factory=RobotSchema, description="The robot.")
    follow: Positive = Field(0.3, description="Following distance (m): the distance loop's set-point.")
    start: float = Field(1.0, allow_inf_nan=False, description=(
        "Where every hand path starts ahead of the robot (m)."))
    h: Positive = Field(0.02, description="Sample time of both loops (s).")
    horizon: Positive = Field(15.0, description="Length of each path's run (s).")
    substeps: PositiveInt = Field(4, description="RK4 substeps per sample of the kinematics.")
    paths: Annotated[dict[str, PathSchema], Field(min_length=1)] = Field(description=(
        "The hand's paths, by name; each one scenario of the objective."))
    structures: Annotated[list[Literal["P", "PI", "PID"]], Field(min_length=1)] = Field(
        list(STRUCTURES), description="The structures compared (both loops alike).")
    weights: dict[Literal["distance", "heading"], NonNegative] = Field(
        {"distance": 1.0, "heading": 0.2}, description=(
            "Weights of the loops' IAE (distance in m·s, bearing in rad·s)."))
    bounds: dict[Literal["distance", "heading"], LoopBounds] = Field(description=(
        "Bounds of each loop's gains."))
    constraints: dict[str, dict[Literal["min", "max"], float]] = Field(
        default_factory=dict, description=(
            "Bounds per loop, as loop.metric: {max: ...}; ms, mt, gain_margin and "
            "phase_margin are those of the loop linearised about the steady following "
            "(local), the others the paths' (tuner.network_objective)."))
    operating_speed: NonNegative = Field(0.2, description=(
        "Speed (m/s) of the steady following the local stability is computed about."))
    engine: NetworkEngineSchema = Field(description=(
        "The engine of every structure: auto, nelder-mead or optuna (those that tune a "
        "network's gains jointly)."))


    @model_validator(mode="after")
    def _complete(self):
        for loop in LOOPS:
            if loop not in self.bounds:
                raise ValueError(f"bounds.{loop}: required")
        if not any(self.weights.values()):
            raise ValueError("weights: give at least one positive weight")
        from tuner.metrics import CONSTRAINABLE

        for key, spec in self.constraints.items():
            loop, _, metric = key.rpartition(".")
            if loop not in LOOPS or metric not in CONSTRAINABLE:
                raise ValueError(f"constraints.{key}: expected loop.metric with a loop of "
                                 f"{', '.join(LOOPS)} and a metric of {', '.join(CONSTRAINABLE)}")
            if not spec:
                raise ValueError(f"constraints.{key}: give min and/or max")
        if len(set(self.structures)) != len(self.structures):
            raise ValueError(f"structures: must be distinct (got {self.structures})")
        return self


def load(path):
    """Validate a config and read its hand paths; returns ``(config, {path: (x, y)})``."""
    from tuner.robot_plane import hand_path, read_path

    cfg = validate_config(RobotPlaneConfig, path)
    t = _times(cfg)
    hands = {}
    for name, p in cfg.paths.items():
        if p.kind == "csv":
            hands[name] = read_path(p.file, t)
        else:
            start = cfg.start if p.start is None else p.start
            hands[name] = hand_path(p.kind, t, start=start, speed=p.speed, offset=p.offset,
                                    at=p.at, radius=p.radius, period=p.period)
    return cfg, hands


def _times(cfg):
    return np.arange(int(round(cfg.horizon / cfg.h)) + 1) * cfg.h


def networks(cfg, hands):
    """``{path: Network}``, the follower on each hand path (gains set by the objective)."""
    from tuner.robot_plane import follower, robot_plant

    plant = robot_plant(cfg.robot.r, cfg.robot.b)
    return {name: follower(x, y, follow=cfg.follow, w_max=cfg.robot.w_max, plant=plant,
                           h=cfg.h, horizon=cfg.horizon, dt_kin=cfg.h, substeps=cfg.substeps)
            for name, (x, y) in hands.items()}


def _operating_point(cfg, speed):
    """Steady following: the robot at the origin facing the hand ``follow`` ahead, both
    moving at ``speed`` (the wheels at ``speed / r``)."""
    from tuner.network_analysis import OperatingPoint

    w = speed / cfg.robot.r
    return OperatingPoint(x=(0.0, 0.0, 0.0), u=(w, w, cfg.follow, 0.0))


def _objective(cfg, nets, structure):
    from tuner.network_objective import NetworkObjective, NetworkScenario

    op = _operating_point(cfg, cfg.operating_speed)
    # the local stability once (every path linearises about the same steady following)
    scenarios = [NetworkScenario(name, net, cfg.paths[name].weight,
                                 op if i == 0 else None)
                 for i, (name, net) in enumerate(nets.items())]
    fixed = {f"{loop}.{g}": 0.0 for loop in LOOPS for g in _ZERO[structure]}
    bounds = {f"{loop}.{g}": tuple(getattr(cfg.bounds[loop], g)) for loop in LOOPS
              for g in ("kp", "ki", "kd") if g not in _ZERO[structure]}
    return NetworkObjective(scenarios, weights={f"{loop}.iae": w for loop, w in
                                                cfg.weights.items()},
                            constraints=cfg.constraints, bounds=bounds, fixed=fixed)


def _evaluate(cfg, nets, gains):
    """Per path each loop's metrics and the final errors; the local stability at the
    following distance, moving and at rest."""
    from tuner.network_analysis import loop_margins, stability
    from tuner.network_sim import simulate_network

    per_path = {}
    for name, net in nets.items():
        res = simulate_network(net, gains)
        per_path[name] = {loop: res.metrics[loop].to_dict() for loop in LOOPS}
    net = next(iter(nets.values()))
    local = {}
    for label, speed in (("moving", cfg.operating_speed), ("at_rest", 0.0)):
        st = stability(net, gains, operating_point=_operating_point(cfg, speed))
        local[label] = {"speed": speed, "spectral_radius": st.spectral_radius,
                        "stable": st.stable, "label": st.label}
    op = _operating_point(cfg, cfg.operating_speed)
    margins = ({loop: m.to_dict() for loop, m in loop_margins(net, gains,
                                                              operating_point=op).items()}
               if local["moving"]["stable"] else {})
    return {"paths": per_path, "local_stability": local, "margins": margins}


def paper_check():
    """The largest difference between the follower on a hand moving straight ahead and
    the paper's 1-D loop at the paper's gains (paper settings): 0.0 when bit for bit."""
    from tuner import simulate
    from tuner.network_sim import simulate_network
    from tuner.robot_plane import follower

    gains = (10.8, 17.7, 3.2)
    ref = simulate(*gains)
    net = follower(ref.ref, 0.0, distance=gains, heading=(1.0, 0.0, 0.0), h=0.01,
                   horizon=30.0, dt_kin=0.02, integrator="euler", substeps=1,
                   integral="simpson-paper", start="at-rest")
    res = simulate_network(net)
    return {"gains": list(gains), "max_abs_difference_x": float(np.max(np.abs(res.y["x"] - ref.x))),
            "bit_for_bit": bool(np.array_equal(res.y["x"], ref.x)),
            "lateral_max": float(np.max(np.abs(res.y["y"])))}


def _tune(cfg, objective, label, progress):
    engine = cfg.engine.to_engine(seed=cfg.seed)
    report = None if progress is None else (lambda n, c: progress(label, n, c))
    return engine.tune(objective, progress=report)


def conclusions(doc):
    """The report's conclusions, from the numbers in ``doc``."""
    out = []
    rows = doc["designs"]
    paths = list(doc["paths"])
    for d in rows:
        iae = {p: d["evaluation"]["paths"][p]["distance"]["iae"] for p in paths}
        head = {p: d["evaluation"]["paths"][p]["heading"]["iae"] for p in paths}
        out.append(f"{d['structure']} (cost {d['cost']:.4g}, {d['status']}): distance IAE "
                   + ", ".join(f"{p} {iae[p]:.3g}" for p in paths) + " m·s; bearing IAE "
                   + ", ".join(f"{p} {head[p]:.3g}" for p in paths) + " rad·s.")
    best = min(rows, key=lambda d: d["cost"])
    out.append(f"Lowest cost: {best['structure']}.")
    for d in rows:
        loc = d["evaluation"]["local_stability"]
        out.append(f"{d['structure']}: local spectral radius at the following distance "
                   f"{loc['moving']['spectral_radius']:.6g} moving at "
                   f"{loc['moving']['speed']:g} m/s ({'stable' if loc['moving']['stable'] else 'unstable'}), "
                   f"{loc['at_rest']['spectral_radius']:.6g} at rest (the neutral lateral mode).")
    pc = doc["paper_check"]
    out.append("A hand on a straight line ahead, paper settings, the paper's gains: the "
               f"robot's x is the paper's 1-D loop {'bit for bit' if pc['bit_for_bit'] else 'to ' + format(pc['max_abs_difference_x'], '.3g')}"
               f" (lateral motion {pc['lateral_max']:g}).")
    return out


def _report(doc):
    cfg = doc["config"]
    L = [f"# The robot following a hand in the plane ({cfg['name']})", "",
         f"The paper's robot (r = {doc['robot']['r']:g} m, b = {doc['robot']['b']:g} m, "
         f"wheels within ±{doc['robot']['w_max']:g} rad/s) follows a hand at "
         f"{doc['follow']:g} m; h = {doc['h']:g} s, {doc['horizon']:g} s per path, RK4 with "
         f"{doc['substeps']} substeps. Wall time {doc['wall_time_s']:.1f} s.", "",
         "## Conclusions", ""] + [f"- {c}" for c in doc["conclusions"]]
    L += ["", "## Designs", "", "| structure | status | cost | distance gains (kp, ki, kd) | "
          "heading gains (kp, ki, kd) | local radius (moving) | Ms distance | Ms heading |",
          "|---|---|---|---|---|---|---|---|"]
    for d in doc["designs"]:
        g = d["gains"]
        dist = ", ".join(f"{g[f'distance.{k}']:.4g}" for k in ("kp", "ki", "kd"))
        head = ", ".join(f"{g[f'heading.{k}']:.4g}" for k in ("kp", "ki", "kd"))
        ms = {loop: d["evaluation"]["margins"].get(loop, {}).get("ms") for loop in LOOPS}
        L.append(f"| {d['structure']} | {d['status']} | {d['cost']:.4g} | {dist} | {head} | "
                 f"{d['evaluation']['local_stability']['moving']['spectral_radius']:.6g} | "
                 + " | ".join("—" if ms[loop] is None else f"{ms[loop]:.4g}" for loop in LOOPS)
                 + " |")
    L += ["", "| structure | path | distance IAE (m·s) | bearing IAE (rad·s) | distance overshoot "
          "(%) | peak wheel speed command (rad/s) |", "|---|---|---|---|---|---|"]
    for d in doc["designs"]:
        for p, m in d["evaluation"]["paths"].items():
            L.append(f"| {d['structure']} | {p} | {m['distance']['iae']:.4g} | "
                     f"{m['heading']['iae']:.4g} | {m['distance']['overshoot']:.3g} | "
                     f"{m['distance']['peak_w']:.3g} |")
    L += ["", "![robot and hand in the plane](paths.png)", "",
          "![distance and heading errors](errors.png)", "", "## How", "",
          "Each structure's gains of both loops are tuned jointly over every path: "
          f"{doc['designs'][0]['how']}. The local stability is that of the loop linearised "
          "about steady following (local: a large turn or a wheel at its limit is outside it).",
          ""]
    return "\n".join(L)


def _table(doc):
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    names = [f"{loop}.{g}" for loop in LOOPS for g in ("kp", "ki", "kd")]
    w.writerow(["structure", "path", "distance_iae", "heading_iae", "distance_overshoot",
                "local_spectral_radius", *names])
    for d in doc["designs"]:
        for p, m in d["evaluation"]["paths"].items():
            w.writerow([d["structure"], p, repr(m["distance"]["iae"]), repr(m["heading"]["iae"]),
                        repr(m["distance"]["overshoot"]),
                        repr(d["evaluation"]["local_stability"]["moving"]["spectral_radius"]),
                        *(repr(d["gains"][k]) for k in names)])
    return buf.getvalue()


def _plots(doc, nets, hands, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tuner.network_sim import simulate_network
    from tuner.plots import save_figure

    names = list(nets)
    runs = {(d["structure"], p): simulate_network(nets[p], d["gains"])
            for d in doc["designs"] for p in names}
    cols = len(names)
    fig, axes = plt.subplots(1, cols, figsize=(3.4 * cols, 3.4), dpi=110, squeeze=False)
    for ax, p in zip(axes[0], names):
        ax.plot(hands[p][0], hands[p][1], "k--", lw=1.0, label="hand")
        for d, style in zip(doc["designs"], _STYLES):
            res = runs[(d["structure"], p)]
            ax.plot(res.y["x"], res.y["y"], style, label=f"robot, {d['structure']}")
        ax.set_title(p, fontsize=9)
        ax.set_xlabel("x (m)")
        ax.set_aspect("equal", adjustable="datalim")
    axes[0, 0].set_ylabel("y (m)")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, out / "paths.png", force=True)

    fig, axes = plt.subplots(2, cols, figsize=(3.4 * cols, 4.6), dpi=110, sharex=True,
                             squeeze=False)
    for col, p in enumerate(names):
        for d, style in zip(doc["designs"], _STYLES):
            res = runs[(d["structure"], p)]
            axes[0, col].plot(res.t[:-1], res.error["distance"], style, label=d["structure"])
            axes[1, col].plot(res.t[:-1], np.degrees(res.error["heading"]), style,
                              label=d["structure"])
        axes[0, col].set_title(p, fontsize=9)
        axes[1, col].set_xlabel("t (s)")
    axes[0, 0].set_ylabel("distance error (m)")
    axes[1, 0].set_ylabel("bearing (deg)")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, out / "errors.png", force=True)


def run(path, out_dir=None, *, resume=False, workers=1, force=False, progress=None):
    """Run the study in config ``path``; see the module docstring. ``resume`` and
    ``workers`` are accepted for the common interface (the engines run again)."""
    cfg, hands = load(path)
    out = Path(out_dir) if out_dir is not None else default_out_dir(cfg.name)
    t0 = time.perf_counter()
    nets = networks(cfg, hands)
    with output_folder(out, force=force, resume=resume):
        designs = []
        for structure in cfg.structures:
            obj = _objective(cfg, nets, structure)
            res = _tune(cfg, obj, structure, progress)
            designs.append({"structure": structure, "gains": res.gains, "cost": res.cost,
                            "status": res.status, "message": res.message,
                            "how": f"{res.engine}, {res.evaluations} evaluations for "
                            f"{structure}: {res.message}",
                            "objective": obj.describe(),
                            "evaluation": _evaluate(cfg, nets, res.gains)})
        doc = {"study": "robot_plane", **provenance(cfg, path),
               "robot": cfg.robot.model_dump(), "follow": cfg.follow, "h": cfg.h,
               "horizon": cfg.horizon, "substeps": cfg.substeps,
               "paths": {k: v.model_dump() for k, v in cfg.paths.items()},
               "designs": designs, "paper_check": paper_check()}
        doc["conclusions"] = conclusions(doc)
        doc["wall_time_s"] = time.perf_counter() - t0
        write_text(out / "table.csv", _table(doc), force=True)
        _plots(doc, nets, hands, out)
        write_text(out / "report.md", _report(doc), force=True)
        write_json(out / "results.json", doc, force=True)
    return StudyOutcome(out_dir=out, results=doc)


if __name__ == "__main__":
    from tuner.cli import script_main

    sys.exit(script_main(run, __doc__))
