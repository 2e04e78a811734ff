"""Study ``numerics``: integral rule x derivative rule x controller step, and python-control.

Run with ``tuner run configs/numerics.yaml`` or ``python studies/numerics.py
configs/numerics.yaml [--out DIR]``. For every combination of integral rule,
derivative rule and step ``h`` it records the response metrics at the paper's
gains, the exact Kd stability boundary and the time per simulation; it measures
the derivative rules' noise gain; and it writes the same PID as a standard
discrete transfer function, simulates it with python-control and explains each
difference from tuner's trajectory. Outputs: ``results.json``, ``grid.csv``,
``rules.png``, ``control.png``, ``report.md`` (conclusions computed by
:func:`conclusions`).
"""

import sys
import time
from itertools import product
from pathlib import Path
from typing import Annotated, Literal, Optional

import numpy as np
from pydantic import Field

from tuner import simulate, simulate_many
from tuner._schema import Positive, Strict
from tuner.config import GainsSchema, SimulationSchema, simulation_settings, validate_config
from tuner.io import default_out_dir, output_folder, write_json, write_text
from tuner.numerics import DERIVATIVE_RULES, INTEGRAL_RULES, derivative_stencil, differentiate
from tuner.stability import boundary
from tuner.study import StudyOutcome, provenance
from tuner.defaults import PAPER_GAINS

__all__ = ["NumericsConfig", "conclusions", "control_comparison", "load", "noise_gain", "run"]



class NoiseSchema(Strict):
    """White-noise test of the derivative rules."""

    samples: Annotated[int, Field(ge=100)] = Field(100000, description="Noise samples.")
    seed: Annotated[int, Field(ge=0)] = Field(0, description="Seed.")


class TimingSchema(Strict):
    """How simulation cost is measured."""

    repeats: Annotated[int, Field(ge=1)] = Field(5, description="Repeats (the median is kept).")
    batch: Annotated[int, Field(ge=1)] = Field(256, description="Gain triples per simulate_many call.")


class ControlSchema(Strict):
    """The python-control comparison."""

    h: Positive = Field(0.01, description="Controller step of the comparison (s).")
    tol: Positive = Field(1e-9, description="Max |x difference| (m) that counts as agreement.")


class NumericsConfig(Strict):
    """Config of the ``numerics`` study (``configs/numerics.yaml``)."""

    study: Literal["numerics"] = Field(description="Must be 'numerics'.")
    name: Optional[str] = Field(None, description="Study name (default: the file name).")
    simulation: SimulationSchema = Field(default_factory=SimulationSchema,
                                        description="Base settings (paper mode by default).")
    gains: GainsSchema = Field(default_factory=lambda: GainsSchema(**PAPER_GAINS),
                              description="Gains simulated (the paper's).")
    integral: Annotated[list[Literal[INTEGRAL_RULES]], Field(min_length=1)] = Field(
        list(INTEGRAL_RULES), description="Integral rules compared.")
    derivative: Annotated[list[Literal[DERIVATIVE_RULES]], Field(min_length=1)] = Field(
        list(DERIVATIVE_RULES), description="Derivative rules compared.")
    h: Annotated[list[Positive], Field(min_length=1)] = Field([0.005, 0.01, 0.02],
                                                              description="Controller steps (s).")
    kinematics: Literal["paper", "consistent"] = Field(
        "paper", description="'paper': dt_kin = 2h (as the paper's code); 'consistent': dt_kin = h.")
    kd_range: Annotated[list[Annotated[float, Field(ge=0, allow_inf_nan=False)]],
                        Field(min_length=2, max_length=2)] = Field(
        [0.0, 20.0], description="Kd range searched for the exact boundary.")
    noise: NoiseSchema = Field(default_factory=NoiseSchema, description="Derivative noise test.")
    timing: TimingSchema = Field(default_factory=TimingSchema, description="Cost measurement.")
    control: ControlSchema = Field(default_factory=ControlSchema, description="python-control comparison.")


def load(path):
    cfg = validate_config(NumericsConfig, path)
    base = simulation_settings(cfg.simulation)
    if cfg.name is None:
        cfg = cfg.model_copy(update={"name": Path(path).stem})
    return cfg, base


def _settings(cfg, base, integral, derivative, h):
    dt_kin = 2 * h if cfg.kinematics == "paper" else h
    return simulation_settings(base.to_dict(), {"integral": integral, "derivative": derivative, "h": h,
                                      "dt_kin": dt_kin}, where=f"grid[{integral}, {derivative}, h={h}]")


def _timed(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


# -- noise gain -------------------------------------------------------------------

def noise_gain(rule, h, samples, seed):
    """Std of the derivative of unit white noise: stencil formula and simulation.

    Returns ``{"rule", "h", "theory", "simulated", "ratio"}`` with ``theory`` =
    ``sqrt(sum d_i^2)`` over the rule's steady stencil (start-up samples excluded
    from the simulated std).
    """
    d = np.array(derivative_stencil(rule, 3, h))
    theory = float(np.sqrt(np.sum(d ** 2)))
    e = np.random.default_rng(seed).standard_normal(samples)
    simulated = float(np.std(differentiate(rule, e, h)[2:]))
    return {"rule": rule, "h": h, "theory": theory, "simulated": simulated,
            "ratio": simulated / theory}


# -- python-control -----------------------------------------------------------------

def control_comparison(gains, settings, tol):
    """tuner's loop against the same PID as a discrete transfer function (python-control).

    The trapezoid rule with the 3-point derivative is LTI after start-up, so the
    loop is ``T = P C / (1 + P C)`` with ``P = g/(z - 1)``, ``g = r*dt_kin``, and
    ``C = kp + ki*h/2*(z + 1)/(z - 1) + kd*(3z^2 - 4z + 1)/(2h z^2)``. A transfer
    function assumes zero history, tuner's rules start with their own stencils
    (``I_1 = 0``, ``D_1 = 0``, ``D_2 = (e_2 - e_1)/h``). Those differences are
    known inputs: ``-ki*h/2*e_0`` on every step (the trapezoid's first half
    panel) and ``kd*(-3 e_0/(2h))`` at ``k = 0`` and ``kd*(2 e_0 - e_1)/(2h)`` at
    ``k = 1`` (the derivative kick the transfer function has and tuner avoids).
    Adding them through ``P/(1 + P C)`` must reproduce tuner exactly.

    Returns
    -------
    dict or None
        None when python-control is not installed.
    """
    try:
        import control
    except ImportError:
        return None
    kp, ki, kd = gains["kp"], gains["ki"], gains["kd"]
    h = settings.h
    g = settings.r * settings.dt_kin
    s_trap = simulation_settings(settings.to_dict(), {"integral": "trapezoid", "derivative": "backward3"})
    res = simulate(kp, ki, kd, settings=s_trap)
    t, n = res.t, res.t.shape[0]
    ref = settings.ref
    plant = control.tf([g], [1, -1], dt=h)
    ctrl = (control.tf([kp], [1], dt=h) + control.tf([ki * h / 2, ki * h / 2], [1, -1], dt=h)
            + control.tf([3 * kd, -4 * kd, kd], [2 * h, 0, 0], dt=h))
    closed = control.feedback(plant * ctrl, 1)
    naive = ref * np.asarray(control.step_response(closed, T=t).outputs).ravel() + settings.x0
    e0 = ref - settings.x0
    e1 = ref - (settings.x0 + g * kp * e0)  # tuner's first command is kp*e_0 (I_1 = D_1 = 0)
    u = np.full(n, -ki * h / 2 * e0)
    u[0] += kd * (-3 * e0 / (2 * h))
    u[1] += kd * (2 * e0 - e1) / (2 * h)
    load = control.feedback(plant, ctrl)
    modelled = naive + np.asarray(control.forced_response(load, T=t, U=u).outputs).ravel()
    out = {"python_control": control.__version__, "h": h, "g": g, "gains": dict(gains)}
    diff_naive = np.abs(res.x - naive)
    diff_model = np.abs(res.x - modelled)
    out["naive"] = _diff_summary(t, diff_naive)
    out["startup_modelled"] = _diff_summary(t, diff_model)
    late = diff_naive[t >= 0.5 * t[-1]]
    out["naive"]["max_late"] = float(late.max())
    out["startup_terms"] = {"integral_offset": float(-ki * h / 2 * e0),
                            "derivative_k0": float(kd * (-3 * e0 / (2 * h))),
                            "derivative_k1": float(kd * (2 * e0 - e1) / (2 * h))}
    out["tol"] = tol
    out["agrees"] = bool(out["startup_modelled"]["max"] <= tol)
    simpson = {}
    for rule in ("simpson-paper", "simpson"):
        r2 = simulate(kp, ki, kd, settings=simulation_settings(settings.to_dict(), {"integral": rule}))
        d = np.abs(r2.x - res.x)
        simpson[rule] = _diff_summary(t, d)
        # the period-2 part: what alternates sample to sample in (simpson - trapezoid)
        dd = r2.x - res.x
        simpson[rule]["alternating_part_max"] = float(np.max(np.abs(dd[2:] - 2 * dd[1:-1] + dd[:-2])) / 4)
    out["simpson_vs_trapezoid_tf"] = simpson
    out["_traces"] = {"t": t, "tuner": res.x, "naive": naive, "modelled": modelled}
    return out


def _diff_summary(t, d):
    k = int(np.argmax(d))
    return {"max": float(d.max()), "t_of_max": float(t[k]), "final": float(d[-1])}


# -- conclusions --------------------------------------------------------------------

def conclusions(doc):
    """Sentences computed from the grid, the noise gains and the python-control check."""
    out = []
    grid = doc["grid"]
    for h in doc["config"]["h"]:
        rows = [r for r in grid if r["h"] == h]
        os_ = [r["metrics"]["overshoot"] for r in rows if not r["metrics"]["diverged"]]
        bs = [r["kd_boundary"] for r in rows if r["kd_boundary"] is not None]
        if os_:
            out.append(f"h = {h:g}: overshoot spans {min(os_):.2f}–{max(os_):.2f} % over the "
                       f"{len(rows)} rule pairs; the Kd boundary spans "
                       + (f"{min(bs):.4f}–{max(bs):.4f}." if bs else "nothing (no boundary found)."))
    # which choice matters most at the paper's step: spread of overshoot per factor
    ref_h = min(doc["config"]["h"], key=lambda v: abs(v - 0.01))
    rows = [r for r in grid if r["h"] == ref_h and not r["metrics"]["diverged"]]
    spread = {}
    for factor in ("integral", "derivative"):
        groups = {}
        for r in rows:
            key = tuple(r[f] for f in ("integral", "derivative") if f != factor)
            groups.setdefault(key, []).append(r["metrics"]["overshoot"])
        spread[factor] = max((max(v) - min(v) for v in groups.values()), default=0.0)
    hrows = [r for r in grid if r["integral"] == doc["config"]["integral"][0]
             and r["derivative"] == doc["config"]["derivative"][0] and not r["metrics"]["diverged"]]
    spread["h"] = (max(r["metrics"]["overshoot"] for r in hrows)
                   - min(r["metrics"]["overshoot"] for r in hrows)) if hrows else 0.0
    top = max(spread, key=spread.get)
    out.append(f"At h = {ref_h:g} the largest overshoot change comes from the {top} choice "
               f"({spread[top]:.2f} points; integral {spread['integral']:.2f}, derivative "
               f"{spread['derivative']:.2f}, h {spread['h']:.2f}).")
    for ng in doc["noise_gain"]:
        ok = abs(ng["ratio"] - 1) < 0.02
        out.append(f"{ng['rule']} at h = {ng['h']:g}: noise gain {ng['theory']:.4g} (stencil) vs "
                   f"{ng['simulated']:.4g} (simulated) — {'agree' if ok else 'differ'} within 2 %.")
    b3 = {ng["h"]: ng["theory"] for ng in doc["noise_gain"] if ng["rule"] == "backward3"}
    b2 = {ng["h"]: ng["theory"] for ng in doc["noise_gain"] if ng["rule"] == "backward2"}
    common = sorted(set(b3) & set(b2))
    if common:
        out.append(f"backward3 amplifies white noise {b3[common[0]] / b2[common[0]]:.3f}x more than "
                   f"backward2 at every h (its price for O(h^2) accuracy); both scale as 1/h.")
    c = doc["control"]
    if c is None:
        out.append("python-control is not installed: the transfer-function comparison was skipped.")
    else:
        out.append(f"python-control's step_response of the textbook transfer function differs from "
                   f"tuner by up to {c['naive']['max']:.3g} m (at t = {c['naive']['t_of_max']:.2f} s; "
                   f"still {c['naive']['max_late']:.2g} m in the second half): the transfer function "
                   f"assumes zero history, so it has a derivative kick of "
                   f"{-c['startup_terms']['derivative_k0']:.4g} rad/s (kd·3e_0/(2h)) at k = 0 and the trapezoid's extra "
                   f"half panel, which tuner's start-up stencils do not.")
        out.append(f"With those start-up differences added as known inputs the transfer function "
                   f"reproduces tuner to {c['startup_modelled']['max']:.2g} m "
                   f"({'within' if c['agrees'] else 'NOT within'} {c['tol']:g} m) from the first sample.")
        for rule, d in c["simpson_vs_trapezoid_tf"].items():
            out.append(f"{rule} vs that trapezoid transfer function: up to {d['max']:.3g} m "
                       f"(at t = {d['t_of_max']:.2f} s), period-2 alternating part "
                       f"{d['alternating_part_max']:.2g} m — Simpson's odd/even switch is "
                       f"time-varying and no single LTI transfer function expresses it.")
    tm = doc["timing"]
    if tm:
        fast = min(tm, key=lambda r: r["per_run_batch_s"])
        out.append("Time per simulation: " + "; ".join(
            f"h = {r['h']:g}: {1e3 * r['scalar_s']:.2f} ms scalar, {1e6 * r['per_run_batch_s']:.1f} µs "
            f"per run in a batch of {r['batch']}" for r in tm)
            + f" (cost grows with the number of steps, 1/h; fastest: h = {fast['h']:g}).")
    return out


# -- figures ------------------------------------------------------------------------

def _plot_rules(runs, path):
    from tuner.plots import plot_responses

    plot_responses([r for _, r in runs], [label for label, _ in runs], path,
                   title="paper gains under each rule pair (h = paper step)", force=True, mark=False)


def _plot_control(c, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tuner.plots import save_figure

    tr = c["_traces"]
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(8, 6), dpi=110, sharex=True)
    ax.plot(tr["t"], tr["tuner"], label="tuner (trapezoid, backward3)")
    ax.plot(tr["t"], tr["naive"], "--", label="python-control step_response (zero history)")
    ax.set_ylabel("x (m)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    tiny = 1e-18
    ax2.semilogy(tr["t"], np.abs(tr["tuner"] - tr["naive"]) + tiny, label="|tuner - naive TF|")
    ax2.semilogy(tr["t"], np.abs(tr["tuner"] - tr["modelled"]) + tiny, label="|tuner - TF with start-up|")
    ax2.set_ylabel("|Δx| (m)")
    ax2.set_xlabel("t (s)")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3, which="both")
    fig.tight_layout()
    save_figure(fig, path, force=True)


# -- the study ----------------------------------------------------------------------

def run(path, out_dir=None, *, resume=False, workers=1, force=False, progress=None):
    """Run the study in config ``path``; see the module docstring.

    ``resume`` reruns into an interrupted folder; ``workers`` is accepted for the
    common interface; ``progress(label, done, nan, done=...)`` is called per grid point.
    """
    cfg, base = load(path)
    out = Path(out_dir) if out_dir is not None else default_out_dir(cfg.name)
    t0 = time.perf_counter()
    g = cfg.gains.model_dump()
    lo, hi = cfg.kd_range
    combos = list(product(cfg.integral, cfg.derivative, cfg.h))
    with output_folder(out, force=force, resume=resume):
        grid, runs = [], []
        for i, (integral, derivative, h) in enumerate(combos):
            s = _settings(cfg, base, integral, derivative, h)
            res = simulate(g["kp"], g["ki"], g["kd"], settings=s)
            b = boundary("kd", lo, hi, kp=g["kp"], ki=g["ki"], settings=s)
            grid.append({"integral": integral, "derivative": derivative, "h": h, "dt_kin": s.dt_kin,
                         "metrics": res.metrics.to_dict(), "kd_boundary": b.boundary,
                         "kd_crossings": list(b.crossings)})
            if h == min(cfg.h, key=lambda v: abs(v - base.h)):
                runs.append((f"{integral} / {derivative}", res))
            if progress is not None:
                progress("numerics", i + 1, float("nan"), done=False)
        noise = [noise_gain(rule, h, cfg.noise.samples, cfg.noise.seed)
                 for rule in cfg.derivative for h in cfg.h]
        timing = []
        n = cfg.timing.batch
        for h in cfg.h:
            s = _settings(cfg, base, cfg.integral[0], cfg.derivative[0], h)
            simulate(g["kp"], g["ki"], g["kd"], settings=s)  # compile outside the clock
            scalar = _timed(lambda: simulate(g["kp"], g["ki"], g["kd"], settings=s), cfg.timing.repeats)
            kp = np.full(n, g["kp"])
            batch = _timed(lambda: simulate_many(kp, np.full(n, g["ki"]), np.full(n, g["kd"]),
                                                 settings=s), cfg.timing.repeats)
            timing.append({"h": h, "steps": s.steps, "scalar_s": scalar, "batch": n,
                           "per_run_batch_s": batch / n})
        ch = cfg.control.h
        cs = simulation_settings(base.to_dict(), {"h": ch, "dt_kin": 2 * ch if cfg.kinematics == "paper" else ch})
        control = control_comparison(g, cs, cfg.control.tol)
        if control is not None:
            _plot_control(control, out / "control.png")
        _plot_rules(runs, out / "rules.png")
        doc = {
            "study": "numerics",
            **provenance(cfg, path),
            "grid": grid,
            "noise_gain": noise,
            "timing": timing,
            "control": None if control is None else {k: v for k, v in control.items() if k != "_traces"},
        }
        doc["conclusions"] = conclusions(doc)
        doc["wall_time_s"] = time.perf_counter() - t0
        _write_grid(out / "grid.csv", grid)
        write_text(out / "report.md", _report(doc), force=True)
        write_json(out / "results.json", doc, force=True)
        if progress is not None:
            progress("numerics", len(combos), float("nan"), done=True)
    return StudyOutcome(out_dir=out, results=doc)


def _write_grid(path, grid):
    lines = ["integral,derivative,h,dt_kin,overshoot,settling_time,rise_time,iae,kd_boundary"]
    for r in grid:
        m = r["metrics"]
        lines.append(",".join([r["integral"], r["derivative"], repr(r["h"]), repr(r["dt_kin"]),
                               repr(m["overshoot"]), repr(m["settling_time"]), repr(m["rise_time"]),
                               repr(m["iae"]), repr(r["kd_boundary"])]))
    write_text(path, "\n".join(lines) + "\n", force=True)


def _f(v, fmt):
    return "—" if v is None else format(v, fmt)


def _report(doc):
    g = doc["config"]["gains"]
    L = [f"# Numerics ({doc['config']['name']})", "",
         f"Gains Kp = {g['kp']:g}, Ki = {g['ki']:g}, Kd = {g['kd']:g}; kinematics "
         f"{doc['config']['kinematics']} (dt_kin = {'2h' if doc['config']['kinematics'] == 'paper' else 'h'}). "
         f"Wall time {doc['wall_time_s']:.1f} s.", "", "## Conclusions", ""]
    L += [f"- {c}" for c in doc["conclusions"]]
    L += ["", "## Rule x step grid", "",
          "| integral | derivative | h | overshoot % | settling s | rise s | IAE | Kd boundary |",
          "|---|---|---|---|---|---|---|---|"]
    for r in doc["grid"]:
        m = r["metrics"]
        L.append(f"| {r['integral']} | {r['derivative']} | {r['h']:g} | {m['overshoot']:.3f} | "
                 f"{_f(m['settling_time'], '.2f')} | {_f(m['rise_time'], '.2f')} | {m['iae']:.4f} | "
                 f"{_f(r['kd_boundary'], '.5f')} |")
    L += ["", "![rules](rules.png)", "", "## Derivative noise gain (std of D for unit white noise)", "",
          "| rule | h | sqrt(sum d_i^2) | simulated |", "|---|---|---|---|"]
    for ng in doc["noise_gain"]:
        L.append(f"| {ng['rule']} | {ng['h']:g} | {ng['theory']:.4f} | {ng['simulated']:.4f} |")
    L += ["", "## Compute cost", "", "| h | steps | scalar simulate (ms) | per run in batch (µs) |",
          "|---|---|---|---|"]
    for r in doc["timing"]:
        L.append(f"| {r['h']:g} | {r['steps']} | {1e3 * r['scalar_s']:.3f} | {1e6 * r['per_run_batch_s']:.2f} |")
    c = doc["control"]
    L += ["", "## python-control", ""]
    if c is None:
        L.append("python-control is not installed (it is in the `test` extra); comparison skipped.")
    else:
        L += [f"python-control {c['python_control']}, h = {c['h']}, g = r·dt_kin = {c['g']:g}. "
              "![control](control.png)", "",
              "| comparison | max abs x difference (m) | at t (s) | at the end (m) |", "|---|---|---|---|",
              f"| step_response of T = PC/(1+PC), zero history | {c['naive']['max']:.3e} | "
              f"{c['naive']['t_of_max']:.2f} | {c['naive']['final']:.3e} |",
              f"| same plus tuner's start-up terms as inputs (forced_response) | "
              f"{c['startup_modelled']['max']:.3e} | {c['startup_modelled']['t_of_max']:.2f} | "
              f"{c['startup_modelled']['final']:.3e} |"]
        for rule, d in c["simpson_vs_trapezoid_tf"].items():
            L.append(f"| tuner {rule} vs the trapezoid model | {d['max']:.3e} | {d['t_of_max']:.2f} | "
                     f"{d['final']:.3e} |")
        st = c["startup_terms"]
        L += ["", "Start-up terms (rad/s added to the command): integral offset "
              f"{st['integral_offset']:.4g} on every step (the transfer function's first trapezoid "
              f"half panel h/2·e_0 that tuner's I_1 = 0 does not have), derivative "
              f"{st['derivative_k0']:.4g} at k = 0 (the transfer function's kick 3e_0/(2h); tuner's "
              f"D_1 = 0) and {st['derivative_k1']:.4g} at k = 1 (tuner's 2-point D_2).", ""]
    return "\n".join(L)


if __name__ == "__main__":
    from tuner.cli import script_main

    sys.exit(script_main(run, __doc__))
