"""Study ``robot_from_data``: from a logged step of the robot to gains, two ways, checked on the truth.

Run with ``tuner run configs/robot_from_data.yaml`` or ``python studies/robot_from_data.py
configs/robot_from_data.yaml [--out DIR]``. The log ``configs/data/robot_step.csv`` is an
open-loop wheel-speed step of the robot with sensor noise, made by the simulator
(``configs/data/make_robot_step.py`` calls :func:`make_log` of this script with the
config's ``data`` section: the robot's true wheel radius is ``data.r``, slightly off the
designer's nominal ``nominal_r``). The study

1. identifies a plant from the log (:func:`tuner.identify.identify`);
2. tunes on the identified model (the configured engine, the configured objective: a
   model-reference ``tracking`` cost to ``objective.target``);
3. tunes by VRFT from the same log, to the same reference model (engine ``vrft``), with
   the controller the robot runs (its rules and ``h``);
4. checks both designs (and, for context, the design on the nominal robot, made without
   data) on the true loop (the robot with ``data.r``), against the optimum of the same
   objective on the true loop, and says which route came closer.

Units (why the identified plant runs in consistent mode): the robot's loop (paper mode)
moves ``x`` by ``r w dt_kin`` per controller step ``h``, and the log's time axis is the
controller's clock, ``t_k = k h``. Measured in seconds of log time the robot is
``k/s`` with ``k = r dt_kin/h`` (``2r`` in paper mode, where ``dt_kin = 2h``), and that is
what identification finds. The identified plant reproduces the log when it is stepped
once per sample of log time: ``dt_kin = h`` (consistent mode). The same plant in paper
mode would run twice as fast as the log; the study shows both fits. The identified plant
with ``dt_kin = h`` and the robot with ``r = k h/dt_kin`` in paper mode are the same
sampled loop, so the gains of either carry over unchanged (checked: the responses agree
to rounding).
"""

import sys
import time
from pathlib import Path
from typing import Annotated, Literal, Optional, Union

import numpy as np
from pydantic import Field

from tuner import simulate
from tuner._schema import NonNegative, Positive, Strict
from tuner.config import (ENGINE_ENTRIES, BoundsSchema, ObjectiveSchema,
                          SimulationSchema, simulation_settings, validate_config)
from tuner.io import default_out_dir, output_folder, write_csv, write_json, write_text
from tuner.study import StudyOutcome, provenance
from tuner.defaults import GAINS

__all__ = ["RobotFromDataConfig", "conclusions", "load", "make_log", "run"]



#: The engines the model routes may use (their config entries).
_NELDER_MEAD, _OPTUNA, _CASADI = (ENGINE_ENTRIES[n] for n in ("nelder-mead", "optuna", "casadi"))

class DataSchema(Strict):
    """How the shipped log was made (configs/data/make_robot_step.py)."""

    log: str = Field(description="The log (CSV t,u,y), relative to the working folder.")
    r: Positive = Field(description="The robot's true wheel radius (m).")
    step: float = Field(description="Wheel-speed step (rad/s), applied open loop.")
    step_time: NonNegative = Field(description="Time of the step (s).")
    duration: Positive = Field(description="Length of the log (s).")
    noise_std: NonNegative = Field(description="Distance-sensor noise (m).")
    seed: Annotated[int, Field(ge=0)] = Field(description="Seed of the noise.")


class IdentifySchema(Strict):
    """Identification of the log."""

    model: Literal["integrator", "integrator-delay", "fopdt", "sopdt", "auto"] = Field(
        "auto", description="Model structure (auto: least BIC).")


class VrftRouteSchema(Strict):
    """VRFT settings (the reference model is the objective's target model)."""

    prefilter: Literal["model", "spectrum", "none"] = Field("model", description="VRFT prefilter.")


class RobotFromDataConfig(Strict):
    """Config of the ``robot_from_data`` study (``configs/robot_from_data.yaml``)."""

    study: Annotated[str, Field(pattern="^robot_from_data$")] = Field(description="Must be 'robot_from_data'.")
    name: Optional[str] = Field(None, description="Study name (default: the file name).")
    data: DataSchema = Field(description="The log and how it was made.")
    nominal_r: Positive = Field(0.05, description="The designer's nominal wheel radius (m).")
    simulation: SimulationSchema = Field(default_factory=SimulationSchema, description=(
        "The loop the robot runs (paper mode by default); its wheel radius is data.r."))
    objective: ObjectiveSchema = Field(description="Weights and target (a model target).")
    bounds: BoundsSchema = Field(default_factory=BoundsSchema, description="Gain bounds.")
    identify: IdentifySchema = Field(default_factory=IdentifySchema, description="Identification.")
    engine: Annotated[Union[_NELDER_MEAD, _OPTUNA, _CASADI],
                      Field(discriminator="name")] = Field(description="Engine of the model routes.")
    vrft: VrftRouteSchema = Field(default_factory=VrftRouteSchema, description="VRFT route.")


def load(path):
    from tuner.errors import ConfigError

    cfg = validate_config(RobotFromDataConfig, path)
    target = cfg.objective.target
    if target is None or target.model is None:
        raise ConfigError(f"{path}: objective.target: needs a model target (the VRFT reference "
                          "model is the same model)")
    base = simulation_settings(cfg.simulation)
    if base.plant is not None:
        raise ConfigError(f"{path}: simulation.plant: the study's plant is the robot (r = data.r)")
    if cfg.name is None:
        cfg = cfg.model_copy(update={"name": Path(path).stem})
    return cfg, base


def make_log(data, base):
    """The open-loop step log the data section describes: ``{"t", "u", "y"}`` arrays.

    The robot (wheel radius ``data.r``) in the loop of ``base`` with every gain 0 and the
    step applied as the loop's input disturbance from ``data.step_time``; ``y`` is the
    distance the sensor reports (true distance plus the seeded noise, which is what the
    controller sees: ``ref - e``).
    """
    from tuner.loop import loop_inputs
    from tuner.settings import make_settings

    s = make_settings(base, r=data.r, horizon=data.duration, ref=0.0, x0=0.0,
                      disturbance=data.step, disturbance_start=data.step_time,
                      noise_std=data.noise_std, seed=data.seed)
    res = simulate(0.0, 0.0, 0.0, settings=s)
    return {"t": res.t, "u": np.array(loop_inputs(s).dist), "y": res.ref - res.e}


def _fit_percent(y, yhat):
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / np.linalg.norm(y - np.mean(y))))


def _design(engine_cfg, objective, seed=0):
    return engine_cfg.to_engine(seed=seed).tune(objective)


def _check(gains, objective, settings):
    """One design on the true loop: its cost, exact stability and gain margin."""
    from tuner.stability import gain_margin, is_stable

    z = objective.free_vector(gains)
    cost = float(objective.evaluate(np.atleast_2d(z)).cost[0])
    gm = float(gain_margin(*(gains[g] for g in GAINS), settings=settings))
    return {"gains": {g: float(gains[g]) for g in GAINS}, "cost": cost,
            "stable": bool(is_stable(*(gains[g] for g in GAINS), settings=settings)),
            "gain_margin": gm if np.isfinite(gm) else None}


def run(path, out_dir=None, *, resume=False, workers=1, force=False, progress=None):
    """Run the study in config ``path``; see the module docstring."""
    from tuner.identify import identify
    from tuner.logs import read_log
    from tuner.objective import Scenario
    from tuner.settings import make_settings

    cfg, base = load(path)
    out = Path(out_dir) if out_dir is not None else default_out_dir(cfg.name)
    t0 = time.perf_counter()
    log = read_log(cfg.data.log)
    remade = make_log(cfg.data, base)
    if len(log) != remade["t"].shape[0]:
        from tuner.errors import InputError

        raise InputError(f"{cfg.data.log}: {len(log)} samples, but the data section makes "
                         f"{remade['t'].shape[0]}; remake it with configs/data/make_robot_step.py")
    reproduced = max(float(np.max(np.abs(getattr(log, c) - remade[c]))) for c in ("t", "u", "y"))
    with output_folder(out, force=force, resume=resume):
        ident = identify(log, cfg.identify.model)
        plant = ident.plant
        h = base.h
        true_s = make_settings(base, r=cfg.data.r)
        nominal_s = make_settings(base, r=cfg.nominal_r)
        # the robot loop's own controller (its rules and start, not a plant's defaults)
        same = dict(integral=base.integral, start=base.start)
        model_s = make_settings(base, plant=plant, dt_kin=h, **same)   # consistent: log time
        paper_s = make_settings(base, plant=plant, dt_kin=base.dt_kin, **same)  # the loop's dt_kin
        o = cfg.objective

        def objective(s):
            return o.to_objective([Scenario("step", s)], bounds=cfg.bounds)

        true_obj = objective(true_s)
        # the log in both modes of the identified plant (its input applied as the loop's
        # input disturbance, every gain 0), against the data
        fits = {}
        for label, s in (("consistent", model_s), ("loop", paper_s)):
            sim = make_settings(s, horizon=cfg.data.duration, ref=0.0, x0=0.0,
                                disturbance=cfg.data.step, disturbance_start=cfg.data.step_time)
            yhat = simulate(0.0, 0.0, 0.0, settings=sim).x + ident.params.get("y0", 0.0)
            fits[label] = {"dt_kin": s.dt_kin, "fit_percent": _fit_percent(log.y, yhat),
                           "y": yhat}
        k_true = cfg.data.r * base.dt_kin / h
        routes = {}
        designs = {}
        res = _design(cfg.engine, objective(model_s))
        designs["identified model"] = res
        res = _design(cfg.engine, objective(nominal_s))
        designs["nominal model (no data)"] = res
        from tuner.engines import make_engine

        designs["VRFT"] = make_engine("vrft", log=log, reference_model=o.target.model,
                                      prefilter=cfg.vrft.prefilter).tune(true_obj)
        # the same step without the sensor noise: what the experiment itself allows VRFT
        from tuner.logs import log_from_arrays
        from tuner.vrft import vrft

        quiet = make_log(cfg.data.model_copy(update={"noise_std": 0.0}), base)
        noiseless = vrft(log_from_arrays(quiet["t"], quiet["u"], quiet["y"]), o.target.model,
                         integral=base.integral, derivative=base.derivative, h=h,
                         prefilter=cfg.vrft.prefilter).gains
        optimum = _design(cfg.engine, true_obj)
        best = _check(optimum.gains, true_obj, true_s)
        for label, r in designs.items():
            row = _check(r.gains, true_obj, true_s)
            g = np.array([row["gains"][k] for k in GAINS])
            go = np.array([best["gains"][k] for k in GAINS])
            row.update(excess=row["cost"] / best["cost"] - 1.0,
                       gain_distance=float(np.linalg.norm(g - go) / np.linalg.norm(go)),
                       engine=r.engine, designed_cost=r.cost)
            if r.engine == "vrft":
                raw = r.extra["vrft_gains"]
                row.update(vrft_cost=r.extra["vrft_cost"], message=r.message,
                           matching_error=r.extra["scenarios"]["step"]["matching_error"],
                           vrft_gains=raw, vrft_gains_check=_check(raw, true_obj, true_s)
                           if raw != row["gains"] else None)
            routes[label] = row
        # the identified plant in consistent mode is the robot with r = k h/dt_kin in the loop
        g = designs["identified model"].gains
        k_hat = float(ident.params["k"]) if "k" in ident.params else None
        same = None
        if ident.model == "integrator":
            a = simulate(g["kp"], g["ki"], g["kd"], settings=model_s).x
            b = simulate(g["kp"], g["ki"], g["kd"],
                         settings=make_settings(base, r=k_hat * h / base.dt_kin)).x
            same = float(np.max(np.abs(a - b)))
        doc = {
            "study": "robot_from_data",
            **provenance(cfg, path),
            "settings": base.to_dict(),
            "data": {**cfg.data.model_dump(), "samples": len(log), "dt": log.dt,
                     "reproduced_max_difference": reproduced},
            "identification": {"model": ident.model, "plant": plant, "params": ident.params,
                               "stderr": ident.stderr, "fit_percent": ident.fit_percent,
                               "k_true": k_true, "k_over_true": None if k_hat is None else k_hat / k_true,
                               "fits": {k: {kk: vv for kk, vv in v.items() if kk != "y"}
                                        for k, v in fits.items()},
                               "consistent_equals_loop_max_difference": same},
            "optimum": {**best, "evaluations": optimum.evaluations},
            "vrft_noiseless_gains": noiseless,
            "routes": routes,
        }
        doc["conclusions"] = conclusions(doc)
        doc["wall_time_s"] = time.perf_counter() - t0
        _plot(out, log, fits, true_obj, true_s, doc)
        write_csv(out / "fit.csv", {"t": log.t, "y": log.y, **{f"model_{k}": v["y"]
                                                             for k, v in fits.items()}}, force=True)
        write_text(out / "report.md", _report(doc), force=True)
        write_json(out / "results.json", doc, force=True)
    if progress is not None:
        progress("robot_from_data", 1, float("nan"), done=True)
    return StudyOutcome(out_dir=out, results=doc)


def conclusions(doc):
    """Sentences computed from the results."""
    out = []
    idn, d = doc["identification"], doc["data"]
    if idn["k_over_true"] is not None:
        out.append(f"Identification ({idn['model']}): k = {idn['params']['k']:.6g} per s of log "
                   f"time (std. error {idn['stderr']['k']:.2g}), {idn['k_over_true']:.5f} times "
                   f"the true r*dt_kin/h = {idn['k_true']:.6g}; fit {idn['fit_percent']:.2f} %.")
    else:
        out.append(f"Identification chose {idn['model']} (fit {idn['fit_percent']:.2f} %).")
    f = idn["fits"]
    out.append(f"The identified plant reproduces the log stepped once per sample (dt_kin = h = "
               f"{f['consistent']['dt_kin']:g} s): fit {f['consistent']['fit_percent']:.2f} %; "
               f"with the loop's dt_kin = {f['loop']['dt_kin']:g} s it would run "
               f"{f['loop']['dt_kin'] / f['consistent']['dt_kin']:g} times as fast as the robot "
               f"(fit {f['loop']['fit_percent']:.2f} %), so it is tuned in consistent mode.")
    if idn["consistent_equals_loop_max_difference"] is not None:
        out.append(f"That loop is the robot's own: its response and the robot's with "
                   f"r = k h/dt_kin agree to {idn['consistent_equals_loop_max_difference']:.1e} m.")
    r = doc["routes"]
    opt = doc["optimum"]
    out.append(f"On the true loop (r = {d['r']:g} m) the objective's optimum is kp = "
               f"{opt['gains']['kp']:.4g}, ki = {opt['gains']['ki']:.4g}, kd = "
               f"{opt['gains']['kd']:.4g} (cost {opt['cost']:.4g}).")
    for label, row in r.items():
        g = row["gains"]
        out.append(f"{label}: kp = {g['kp']:.4g}, ki = {g['ki']:.4g}, kd = {g['kd']:.4g}; on "
                   f"the true loop cost {row['cost']:.4g} ({100 * row['excess']:+.2f} % over the "
                   f"optimum), gains {100 * row['gain_distance']:.2f} % from it, "
                   f"{'stable' if row['stable'] else 'UNSTABLE'}"
                   + (f", gain margin {row['gain_margin']:.3g}" if row["gain_margin"] else "")
                   + ".")
    v = r["VRFT"]
    if v.get("vrft_gains_check") is not None:
        raw, chk = v["vrft_gains"], v["vrft_gains_check"]
        out.append(f"VRFT's own least-squares gains, kp = {raw['kp']:.4g}, ki = {raw['ki']:.3g}, "
                   f"kd = {raw['kd']:.3g}, lie outside the bounds and are "
                   f"{'stable' if chk['stable'] else 'unstable'} on the true loop; the route reports "
                   f"them clipped to the bounds.")
    q = doc["vrft_noiseless_gains"]
    out.append(f"VRFT on the same step without sensor noise (remade with noise_std = 0): kp = "
               f"{q['kp']:.4g}, ki = {q['ki']:.3g}, kd = {q['kd']:.3g}, against the optimum's "
               f"kp = {opt['gains']['kp']:.4g}, ki = {opt['gains']['ki']:.3g}, kd = "
               f"{opt['gains']['kd']:.3g}: what VRFT can do with this one step, noise aside.")
    a, b = r["identified model"], r["VRFT"]
    closer = "identification and tuning on the model" if a["excess"] < b["excess"] else "VRFT"
    out.append(f"Closer to the true-model optimum: {closer} (cost excess "
               f"{100 * a['excess']:.3g} % against {100 * b['excess']:.3g} % for "
               f"{'VRFT' if closer != 'VRFT' else 'the model route'}; gain distance "
               f"{100 * a['gain_distance']:.3g} % against {100 * b['gain_distance']:.3g} %).")
    return out


def _plot(out, log, fits, true_obj, true_s, doc):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tuner.plots import SET_POINT, save_figure

    fig, ax = plt.subplots(figsize=(8, 4), dpi=110)
    ax.plot(log.t, log.y, ".", ms=2, color="0.5", label="log (with sensor noise)")
    for label, f in fits.items():
        ax.plot(log.t, f["y"], lw=1.4, label=f"identified, dt_kin = {f['dt_kin']:g} s "
                                              f"(fit {f['fit_percent']:.1f} %)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("x (m)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, out / "fit.png", force=True)

    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
    target = true_obj.target_response(true_s)
    t = np.arange(true_s.steps + 1) * true_s.h
    ax.plot(t, target, "k--", lw=1.2, label="target (reference model)")
    rows = {"true-loop optimum": doc["optimum"], **doc["routes"]}
    for label, row in rows.items():
        g = row["gains"]
        ax.plot(t, simulate(g["kp"], g["ki"], g["kd"], settings=true_s).x, lw=1.2,
                label=f"{label}: cost {row['cost']:.3g}")
    ax.axhline(true_s.ref, color="0.6", lw=0.8, label=SET_POINT)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("x (m)")
    ax.set_title(f"designs on the true loop (r = {doc['data']['r']:g} m)", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, out / "designs.png", force=True)


def _report(doc):
    d, idn = doc["data"], doc["identification"]
    L = [f"# From a logged step to gains ({doc['config']['name']})", "",
         f"Log `{d['log']}`: {d['samples']} samples at {d['dt']:g} s, an open-loop wheel-speed "
         f"step of {d['step']:g} rad/s at {d['step_time']:g} s, sensor noise σ = "
         f"{d['noise_std']:g} m (seed {d['seed']}), true wheel radius {d['r']:g} m (nominal "
         f"{doc['config']['nominal_r']:g} m); remade from the config to "
         f"{d['reproduced_max_difference']:.1e}. Wall time {doc['wall_time_s']:.1f} s.", "",
         "## Conclusions", ""]
    L += [f"- {c}" for c in doc["conclusions"]]
    L += ["", "## Routes on the true loop", "",
          "| route | kp | ki | kd | cost | over optimum | gain distance | stable | gain margin |",
          "|---|---|---|---|---|---|---|---|---|"]
    opt = doc["optimum"]
    rows = {"true-loop optimum": {**opt, "excess": 0.0, "gain_distance": 0.0}, **doc["routes"]}
    for label, r in rows.items():
        g = r["gains"]
        gm = "—" if r["gain_margin"] is None else f"{r['gain_margin']:.3g}"
        L.append(f"| {label} | {g['kp']:.5g} | {g['ki']:.5g} | {g['kd']:.5g} | {r['cost']:.5g} | "
                 f"{100 * r['excess']:+.2f} % | {100 * r['gain_distance']:.2f} % | {r['stable']} | "
                 f"{gm} |")
    L += ["", "Responses: [designs.png](designs.png); the log against the identified plant: "
          "[fit.png](fit.png) ([fit.csv](fit.csv)).", "",
          "## Units", "",
          "The log's time axis is the controller's clock (t_k = k h). The robot's loop moves x by "
          "r·w·dt_kin per step, so in seconds of log time the robot is k/s with k = r·dt_kin/h "
          f"(here {idn['k_true']:.6g}: twice r in paper mode). Identification finds that k, and the "
          "identified plant reproduces the log only when stepped once per sample (dt_kin = h). The "
          "model route therefore tunes the identified plant with dt_kin = h, which is the same "
          "sampled loop as the robot in paper mode with r = k·h/dt_kin: the gains carry over "
          "unchanged, and every route is judged on the same true loop.", ""]
    return "\n".join(L)


if __name__ == "__main__":
    from tuner.cli import script_main

    sys.exit(script_main(run, __doc__))
