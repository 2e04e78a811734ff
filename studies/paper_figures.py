"""Study ``paper_figures``: the paper's figures, claims and corrected modes, recomputed.

Run with ``tuner run configs/paper.yaml`` or ``python studies/paper_figures.py
configs/paper.yaml [--out DIR]``. The output folder holds ``results.json``,
``claims.csv``, ``modes.csv``, one PNG per paper figure, ``sin_check.png``,
``modes.png`` and ``report.md``. Every verdict in the report is computed from the
numbers in ``results.json`` by the ``verdict_*`` / ``conclusions`` functions
below; none is written in advance.
"""

import sys
import time
from pathlib import Path
from typing import Annotated, Optional, Union

import numpy as np
from pydantic import Field

from tuner import simulate, simulate_many
from tuner._schema import Positive, Strict
from tuner.config import (ENGINE_ENTRIES, GainsSchema, SimulationSchema,
                          simulation_settings, validate_config)
from tuner.io import default_out_dir, output_folder, write_json, write_text
from tuner.numerics import differentiate, integrate
from tuner.stability import boundary, gain_margin, spectral_radius
from tuner.study import StudyOutcome, provenance
from tuner.defaults import GAINS

__all__ = ["INVERSE_METRICS", "PaperConfig", "conclusions", "count_oscillations", "evaluate_claims",
           "inverse_weights", "load", "metric_gradients", "run"]

#: The smooth metrics of the inverse problem, and the scenario each is measured in.
INVERSE_METRICS = (("iae", "step"), ("ise", "step"), ("itae", "step"), ("effort", "step"),
                   ("peak_w", "step"), ("w_std", "noise"))

Fraction = Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)]


#: The engines the model-reference fit may use (their config entries).
_NELDER_MEAD, _CASADI = ENGINE_ENTRIES["nelder-mead"], ENGINE_ENTRIES["casadi"]

class FigureSchema(GainsSchema):
    """One of the paper's response figures: its gains and caption."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.-]+$")] = Field(
        description="Figure name; the PNG is <name>.png.")
    caption: str = Field("", description="The paper's caption.")


class ModeSchema(Strict):
    """A corrected loop: simulation settings on top of paper mode."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.-]+$")] = Field(description="Mode name.")
    settings: SimulationSchema = Field(default_factory=SimulationSchema,
                                      description="Settings that differ from paper mode.")


class ClaimsSchema(Strict):
    """The paper's quantitative statements and the tolerances used to judge them."""

    overshoot: Positive = Field(40.0, description="Claimed overshoot of the final response (%).")
    settling_time: Positive = Field(9.0, description="Claimed 2 % settling time of the final response (s).")
    kd_unstable_above: Positive = Field(4.9, description="Claimed Kd above which the loop is unstable.")
    rel_tol: Fraction = Field(0.1, description="Relative tolerance for 'about' claims (overshoot, settling).")
    boundary_rel_tol: Fraction = Field(0.02, description="Relative tolerance of the Kd boundary claim.")
    kd_scan: Annotated[list[Annotated[float, Field(ge=0, allow_inf_nan=False)]],
                       Field(min_length=2, max_length=2)] = Field(
        [4.5, 5.2], description="Kd range scanned by 30 s simulations (the paper's view).")
    kd_scan_points: Annotated[int, Field(ge=3, le=2001)] = Field(
        141, description="Points of the Kd scan.")


class SinCheckSchema(Strict):
    """The paper's check of the rules on sin(t) over [0, end]."""

    h: Positive = Field(0.01, description="Sample spacing (s).")
    end: Positive = Field(6.283185307179586, description="End of the interval (2*pi by default).")
    integral: str = Field("simpson-paper", description="Integral rule checked.")
    derivative: str = Field("backward3", description="Derivative rule checked.")
    tol: Positive = Field(1e-3, description="Max error below which a rule 'proves accurate'.")


class ModelReferenceSchema(Strict):
    """Fit the paper loop's own response for the final gains: the gains from the behaviour."""

    tol: Positive = Field(1e-4, description="Largest |gain error| that counts as recovered.")
    engines: Annotated[list[Annotated[Union[_NELDER_MEAD, _CASADI],
                                      Field(discriminator="name")]], Field(min_length=1)] = Field(
        description="Engines fitting the response (from their own seeded starts, not the answer).")


class InverseSchema(Strict):
    """For which weights of the smooth metrics are the final gains a local optimum?"""

    noise_std: Positive = Field(0.01, description="Sensor noise (m) of the w_std scenario.")
    seed: Annotated[int, Field(ge=0)] = Field(0, description="Seed of that noise.")
    rel_step: Fraction = Field(1e-4, description="Relative step of the central differences.")
    check_step: Fraction = Field(1e-3, description="A second step, to show the gradients converged.")
    probe: Fraction = Field(0.01, description="Relative gain change of the descent check.")
    residual_tol: Positive = Field(1e-3, description=(
        "Weighted-gradient norm (relative metric change per relative gain change) below which "
        "the gains count as stationary."))


class PaperConfig(Strict):
    """Config of the ``paper_figures`` study (``configs/paper.yaml``)."""

    study: Annotated[str, Field(pattern="^paper_figures$")] = Field(description="Must be 'paper_figures'.")
    name: Optional[str] = Field(None, description="Study name (default: the file name).")
    simulation: SimulationSchema = Field(default_factory=SimulationSchema,
                                        description="Paper-mode settings (defaults are the paper's).")
    figures: Annotated[list[FigureSchema], Field(min_length=1)] = Field(
        description="The paper's response figures. Names 'kp5', 'ki30', 'kd51' and 'final' are "
                    "the ones the claims refer to.")
    claims: ClaimsSchema = Field(default_factory=ClaimsSchema, description="The paper's claims.")
    modes: list[ModeSchema] = Field(default_factory=list, description="Corrected loops to compare.")
    kd_range: Annotated[list[Annotated[float, Field(ge=0, allow_inf_nan=False)]],
                        Field(min_length=2, max_length=2)] = Field(
        [0.0, 20.0], description="Kd range searched for the exact stability boundary.")
    sin_check: SinCheckSchema = Field(default_factory=SinCheckSchema, description="sin(t) check.")
    model_reference: Optional[ModelReferenceSchema] = Field(
        None, description="Model-reference fit of the final response (skipped if null).")
    inverse: Optional[InverseSchema] = Field(
        None, description="Inverse problem: weights for which the final gains are optimal.")


_NEEDED = ("kp5", "ki30", "kd51", "final")


def load(path):
    cfg = validate_config(PaperConfig, path)
    from tuner.errors import ConfigError

    names = [f.name for f in cfg.figures]
    missing = [n for n in _NEEDED if n not in names]
    if missing:
        raise ConfigError(f"{path}: figures: needs figures named {', '.join(_NEEDED)} "
                          f"(missing {', '.join(missing)})")
    base = simulation_settings(cfg.simulation)
    modes = {m.name: simulation_settings(cfg.simulation, m.settings, where=f"modes.{m.name}.settings")
             for m in cfg.modes}
    if cfg.name is None:
        cfg = cfg.model_copy(update={"name": Path(path).stem})
    return cfg, base, modes


# -- measurements -------------------------------------------------------------

def count_oscillations(res):
    """Reference crossings of ``x`` while outside the settling band.

    A well-damped response crosses the reference once (its overshoot) or not at
    all; each further crossing is half an oscillation.
    """
    e = res.ref - res.x
    band = res.settings.band * abs(res.ref[-1] - res.x[0])
    outside = np.abs(e) > band
    sign = np.sign(e[outside])
    sign = sign[sign != 0]
    return int(np.count_nonzero(sign[1:] != sign[:-1]))


def _run_dict(res, settings):
    m = res.metrics.to_dict()
    g = res.gains
    rho = float(spectral_radius(g["kp"], g["ki"], g["kd"], settings=settings))
    grow = np.abs(res.ref - res.x)
    return {"gains": g, "metrics": m, "spectral_radius": rho, "stable": rho < 1.0,
            "oscillations": count_oscillations(res),
            "late_error_growth": float(grow[-1] / max(grow[len(grow) // 2], 1e-300))}


def _sim_view(settings, kp, ki, lo, hi, points):
    """Kd scan by 30 s simulations: which gains look settled to the eye of the simulator."""
    kd = np.linspace(lo, hi, points)
    batch = simulate_many(np.full(points, kp), np.full(points, ki), kd, settings=settings)
    settled = batch.settled & ~batch.diverged
    rho = np.asarray(spectral_radius(np.full(points, kp), np.full(points, ki), kd, settings=settings))
    first_unsettled = next((float(k) for k, s in zip(kd, settled) if not s), None)
    return {"kd": kd.tolist(), "settled": settled.tolist(), "diverged": batch.diverged.tolist(),
            "spectral_radius": rho.tolist(), "first_unsettled_kd": first_unsettled,
            "stable_but_unsettled": int(np.count_nonzero(~settled & (rho < 1.0))),
            # the other way round: exactly unstable, yet inside the band at 30 s
            "unstable_but_settled": int(np.count_nonzero(settled & (rho >= 1.0)))}


def _sin_check(c):
    t = np.arange(0.0, c.end + 0.5 * c.h, c.h)
    f = np.sin(t)
    integral = integrate(c.integral, f, c.h)
    derivative = differentiate(c.derivative, f, c.h)
    err_i = integral - (1.0 - np.cos(t))
    err_d = derivative - np.cos(t)
    # the first derivative samples use the start-up stencils (0, then 2-point)
    start = 2
    return {"h": c.h, "end": c.end, "integral_rule": c.integral, "derivative_rule": c.derivative,
            "max_error_integral": float(np.max(np.abs(err_i))),
            "max_error_derivative": float(np.max(np.abs(err_d[start:]))),
            "max_error_derivative_startup": float(np.max(np.abs(err_d[:start]))),
            "tol": c.tol}, (t, integral, derivative)


# -- model-reference fit and the inverse problem ------------------------------------

def _model_reference(cfg, settings, gains):
    """Fit the loop's own response for ``gains`` with each configured engine."""
    from tuner.objective import Objective, Scenario
    from tuner.target import Target

    res = simulate(gains["kp"], gains["ki"], gains["kd"], settings=settings)
    objective = Objective([Scenario("step", settings)], weights={"tracking": 1.0},
                          target=Target.from_samples(res.t, res.x))
    rows = []
    for e in cfg.engines:
        out = e.to_engine(seed=0).tune(objective)
        error = {g: out.gains[g] - gains[g] for g in GAINS} if out.gains else None
        worst = max(abs(v) for v in error.values()) if error else None
        rows.append({"engine": e.name, "gains": out.gains, "error": error, "max_error": worst,
                     "tracking": out.cost, "evaluations": out.evaluations,
                     "wall_time_s": out.wall_time_s, "status": out.status,
                     "recovered": bool(worst is not None and worst <= cfg.tol)})
    return {"gains": gains, "tol": cfg.tol, "engines": rows}


def metric_gradients(gains, step, noise, rel):
    """Values and logarithmic gradients ``d ln f / d ln k`` of the inverse problem's metrics
    and of the exact gain margin, by central differences in the simulator.

    Parameters
    ----------
    gains : dict
    step, noise : SimulationSettings
        The step scenario and the noise scenario (for ``w_std``).
    rel : float
        Relative step: each gain is multiplied by ``1 +- rel``.

    Returns
    -------
    dict
        ``{"values": {name: f(gains)}, "gradients": {name: [3 floats]}}`` for every
        name of :data:`INVERSE_METRICS` and ``"gain_margin"``.
    """
    g0 = np.array([gains[g] for g in GAINS], dtype=float)
    pts = [g0]
    for j in range(3):
        for sign in (1.0, -1.0):
            g = g0.copy()
            g[j] *= 1.0 + sign * rel
            pts.append(g)
    p = np.array(pts)
    kp, ki, kd = p[:, 0], p[:, 1], p[:, 2]
    scen = {"step": step, "noise": noise}
    values = {}
    for where, s in scen.items():
        names = [m for m, w in INVERSE_METRICS if w == where]
        batch = simulate_many(kp, ki, kd, settings=s, metrics=names)
        values.update({m: batch.metrics[m] for m in names})
    values["gain_margin"] = np.asarray(gain_margin(kp, ki, kd, settings=step), dtype=float)
    grads = {m: [float((v[1 + 2 * j] - v[2 + 2 * j]) / (2.0 * rel) / v[0]) for j in range(3)]
             for m, v in values.items()}
    return {"values": {m: float(v[0]) for m, v in values.items()}, "gradients": grads}


def inverse_weights(gradients, names, constraint=None):
    """Non-negative weights summing to one that make the weighted gradient smallest.

    Solves ``min ||sum_i w_i g_i - mu g_c||_2`` over ``w >= 0``, ``sum w = 1`` and
    ``mu >= 0`` (cvxpy), ``g_i`` the metrics' logarithmic gradients and ``g_c`` that of
    the constraint ``c >= c(gains)`` when it is taken as active (its KKT multiplier
    ``mu``; none without a constraint). A zero residual means the gains are a
    stationary point (KKT point) of the weighted cost.

    Returns
    -------
    dict
        ``{"weights", "mu", "residual", "residual_vector", "status"}``.
    """
    import cvxpy as cp

    g = np.array([gradients[m] for m in names]).T  # 3 x metrics
    w = cp.Variable(len(names), nonneg=True)
    expr = g @ w
    mu = None
    if constraint is not None:
        mu = cp.Variable(nonneg=True)
        expr = expr - mu * np.asarray(gradients[constraint])
    prob = cp.Problem(cp.Minimize(cp.norm(expr, 2)), [cp.sum(w) == 1])
    prob.solve()
    weights = np.clip(np.asarray(w.value, dtype=float), 0.0, None)
    weights = weights / weights.sum()
    m = 0.0 if mu is None else max(float(mu.value), 0.0)
    vec = g @ weights - (m * np.asarray(gradients[constraint]) if constraint else 0.0)
    return {"weights": dict(zip(names, weights.tolist())), "mu": None if mu is None else m,
            "residual": float(np.linalg.norm(vec)), "residual_vector": vec.tolist(),
            "status": prob.status}


def _inverse(cfg, settings, gains):
    """The inverse problem of the report (see :func:`inverse_weights`)."""
    from tuner.frequency import frequency_metrics
    from tuner.settings import make_settings

    noise = make_settings(settings, noise_std=cfg.noise_std, seed=cfg.seed)
    names = [m for m, _ in INVERSE_METRICS]
    grad = metric_gradients(gains, settings, noise, cfg.rel_step)
    check = metric_gradients(gains, settings, noise, cfg.check_step)
    fd_error = max(abs(a - b) for m in grad["gradients"]
                   for a, b in zip(grad["gradients"][m], check["gradients"][m]))
    free = inverse_weights(grad["gradients"], names)
    kkt = inverse_weights(grad["gradients"], names, constraint="gain_margin")
    kkt_check = inverse_weights(check["gradients"], names, constraint="gain_margin")
    # the descent check: along minus the residual (log-gains), the weighted cost falls
    best = kkt if kkt["residual"] <= free["residual"] else free
    r = np.asarray(best["residual_vector"])
    d = -r / np.linalg.norm(r) if np.linalg.norm(r) > 0 else np.zeros(3)
    g0 = np.array([gains[g] for g in GAINS])
    g1 = g0 * np.exp(cfg.probe * d)
    probe = {}
    for label, g in (("at", g0), ("moved", g1)):
        one = {k: float(v) for k, v in zip(GAINS, g)}
        vals = metric_gradients(one, settings, noise, cfg.rel_step)["values"]
        probe[label] = {"gains": one, "values": vals}
    weighted = {label: sum(best["weights"][m] * probe[label]["values"][m] / grad["values"][m]
                           for m in names) for label in probe}
    # Ms and the other loop-shape numbers need a frequency response, which a Simpson loop lacks
    try:
        frequency_metrics(*(np.array([gains[g]]) for g in GAINS), settings, names=("ms",))
        ms_note = None
    except ValueError as exc:
        ms_note = str(exc)
    return {"gains": gains, "metrics": names, "scenarios": dict(INVERSE_METRICS),
            "noise_std": cfg.noise_std, "seed": cfg.seed, "rel_step": cfg.rel_step,
            "check_step": cfg.check_step, "values": grad["values"],
            "gradients": grad["gradients"], "fd_change": fd_error, "unconstrained": free,
            "with_gain_margin": kkt, "with_gain_margin_check_step": kkt_check,
            "residual_tol": cfg.residual_tol,
            "stationary": bool(best["residual"] <= cfg.residual_tol),
            "descent": {"direction": d.tolist(), "probe": cfg.probe, **probe,
                        "weighted_at": weighted["at"], "weighted_moved": weighted["moved"],
                        "predicted_change": -cfg.probe * float(np.linalg.norm(r))},
            "ms_note": ms_note}


def _same_sign_gains(inv):
    """Gains along which every metric's gradient has one sign (so no weighting cancels it)."""
    out = []
    for j, g in enumerate(GAINS):
        comps = np.array([inv["gradients"][m][j] for m in inv["metrics"]])
        if np.all(comps >= 0) and np.any(comps > 0):
            out.append((g, "raises"))
        elif np.all(comps <= 0) and np.any(comps < 0):
            out.append((g, "lowers"))
    return out


# -- verdicts (computed, never pre-written) -------------------------------------

def _about(value, claimed, rel_tol):
    return value is not None and abs(value - claimed) <= rel_tol * abs(claimed)


def evaluate_claims(doc):
    """One row per claim of the paper: what it says, tuner's number, whether it holds.

    Parameters
    ----------
    doc : dict
        The study's results (``figures``, ``kd_boundary``, ``simulation_view``,
        ``sin_check``, ``claims_config``).

    Returns
    -------
    list of dict
        ``{"claim", "paper", "tuner", "holds"}``; ``holds`` is True, False or
        ``"approximately"``.
    """
    fig = doc["figures"]
    c = doc["claims_config"]
    fin, kp5, ki30, kd51 = fig["final"], fig["kp5"], fig["ki30"], fig["kd51"]
    rows = []

    def row(claim, paper, tuner, holds):
        rows.append({"claim": claim, "paper": paper, "tuner": tuner, "holds": holds})

    g = fin["gains"]
    row("hand-tuned gains give a stable, settling response",
        f"Kp={g['kp']:g}, Ki={g['ki']:g}, Kd={g['kd']:g}",
        f"spectral radius {fin['spectral_radius']:.6f}, settled={fin['metrics']['settled']}",
        bool(fin["stable"] and fin["metrics"]["settled"]))
    os_ = fin["metrics"]["overshoot"]
    row("final response overshoot about 40 %", f"~{c['overshoot']:g} %", f"{os_:.2f} %",
        _about(os_, c["overshoot"], c["rel_tol"]))
    st = fin["metrics"]["settling_time"]
    row("final response settles (2 % band) in about 9 s", f"~{c['settling_time']:g} s",
        "not settled" if st is None else f"{st:.2f} s", _about(st, c["settling_time"], c["rel_tol"]))
    s5, s10 = kp5["metrics"]["settling_time"], fin["metrics"]["settling_time"]
    later = s5 is None or (s10 is not None and s5 > s10)
    more_osc = (kp5["oscillations"] > fin["oscillations"]
                or kp5["metrics"]["overshoot"] > fin["metrics"]["overshoot"])
    row(f"Kp = 5 oscillates more and settles later than Kp = {g['kp']:g}",
        "more oscillation, later settling",
        f"overshoot {kp5['metrics']['overshoot']:.1f} vs {fin['metrics']['overshoot']:.1f} %, "
        f"crossings {kp5['oscillations']} vs {fin['oscillations']}, settling "
        f"{_s(s5)} vs {_s(s10)}", bool(later and more_osc))
    row(f"Ki = 30 overshoots and oscillates more than Ki = {g['ki']:g}",
        "more overshoot and oscillation",
        f"overshoot {ki30['metrics']['overshoot']:.2f} vs {fin['metrics']['overshoot']:.2f} %, "
        f"crossings {ki30['oscillations']} vs {fin['oscillations']}",
        bool(ki30["metrics"]["overshoot"] > fin["metrics"]["overshoot"]
             and ki30["oscillations"] > fin["oscillations"]))
    row("Ki = 30 still removes the steady-state error", "no steady-state error",
        f"|e(30 s)| = {ki30['metrics']['steady_state_error']:.2e} m",
        bool(ki30["metrics"]["settled"]))
    row("Kd = 5.1 is unstable", "unstable, never reaches the set point",
        f"spectral radius {kd51['spectral_radius']:.6f}, diverged={kd51['metrics']['diverged']}, "
        f"settled={kd51['metrics']['settled']}",
        bool(not kd51["stable"] and not kd51["metrics"]["settled"]))
    b = doc["kd_boundary"]["paper"]["boundary"]
    claimed = c["kd_unstable_above"]
    if b is None:
        holds = False
    elif b <= claimed:
        holds = True
    else:
        holds = "approximately" if (b - claimed) <= c["boundary_rel_tol"] * b else False
    sim = doc["simulation_view"]
    row(f"Kd above 4.9 makes the loop unstable (Kp = {g['kp']:g}, Ki = {g['ki']:g})",
        f"Kd > {claimed:g}",
        (f"exact boundary Kd = {b:.5f}" if b is not None else "no boundary found")
        + f"; 30 s simulations first fail to settle at Kd = {_s(sim['first_unsettled_kd'], '.3f')}",
        holds)
    sc = doc["sin_check"]
    row("integral and derivative rules are accurate on sin(t)", "shown accurate in a figure",
        f"max error: integral {sc['max_error_integral']:.2e}, derivative {sc['max_error_derivative']:.2e}",
        bool(sc["max_error_integral"] < sc["tol"] and sc["max_error_derivative"] < sc["tol"]))
    return rows


def _s(value, fmt=".2f"):
    return "not settled" if value is None else format(value, fmt)


def conclusions(doc):
    """Sentences computed from the results: claims, simulation view, corrected modes."""
    out = []
    claims = doc["claims"]
    n_true = sum(1 for r in claims if r["holds"] is True)
    n_approx = sum(1 for r in claims if r["holds"] == "approximately")
    n_false = len(claims) - n_true - n_approx
    out.append(f"{n_true} of {len(claims)} claims hold as stated, {n_approx} approximately, "
               f"{n_false} do not.")
    for r in claims:
        if r["holds"] is not True:
            out.append(f"'{r['claim']}': {'approximately' if r['holds'] else 'does not hold'} "
                       f"(paper: {r['paper']}; tuner: {r['tuner']}).")
    b = doc["kd_boundary"]["paper"]["boundary"]
    sim = doc["simulation_view"]
    if b is not None and sim["first_unsettled_kd"] is not None:
        gap = b - sim["first_unsettled_kd"]
        if gap > 0:
            out.append(f"30 s simulations stop settling at Kd = {sim['first_unsettled_kd']:.3f}, "
                       f"{gap:.3f} below the exact boundary {b:.5f}: {sim['stable_but_unsettled']} "
                       f"scanned gains are stable but too slowly damped to settle within the "
                       f"horizon, which is how a simulation-based eye reads about 4.9.")
        else:
            out.append(f"30 s simulations first fail to settle at Kd = {sim['first_unsettled_kd']:.3f}, "
                       f"{-gap:.3f} above the exact boundary {b:.5f}: just past the boundary the "
                       f"unstable mode grows too slowly to leave the band in 30 s "
                       f"({sim['unstable_but_settled']} scanned gains are exactly unstable yet "
                       f"look settled), so the 30 s simulation view of the boundary lies "
                       f"above the exact one; the paper's 4.9 is {b - doc['claims_config']['kd_unstable_above']:.3f} "
                       f"on the safe side of it.")
    mr = doc.get("model_reference")
    if mr is not None:
        g = mr["gains"]
        parts = [f"{r['engine']} max |error| {r['max_error']:.1e}" if r["max_error"] is not None
                 else f"{r['engine']} failed ({r['status']})" for r in mr["engines"]]
        ok = all(r["recovered"] for r in mr["engines"])
        out.append(f"Model-reference fit: tuning to the loop's own response for "
                   f"({g['kp']:g}, {g['ki']:g}, {g['kd']:g}) {'recovers' if ok else 'does not recover'} "
                   f"those gains to {mr['tol']:g} ({'; '.join(parts)}).")
    inv = doc.get("inverse")
    if inv is not None:
        out.extend(_inverse_sentences(inv))
    fin = doc["figures"]["final"]["metrics"]
    for mode in doc["modes"]:
        d = mode["delta"]["final"]
        mb = mode["kd_boundary"]["boundary"]
        btxt = ("no Kd boundary in the searched range" if mb is None
                else f"Kd boundary {mb:.5f} ({mb - b:+.5f})" if b is not None else f"Kd boundary {mb:.5f}")
        size = max(abs(d["overshoot"]), abs(d.get("settling_time") or 0.0))
        verdict = "negligible" if size < 0.01 * max(fin["overshoot"], 1.0) else "material"
        out.append(f"mode {mode['name']}: overshoot {d['overshoot']:+.3f} points, settling "
                   f"{_delta(d.get('settling_time'))}, {btxt}; the change to the paper's response "
                   f"is {verdict}.")
    return out


_LABELS = {"iae": "IAE", "ise": "ISE", "itae": "ITAE", "effort": "effort", "peak_w": "peak |w|",
           "w_std": "w_std (noise)", "gain_margin": "gain margin"}


def _weights_text(weights):
    shown = [f"{_LABELS[m]} {w:.3f}" for m, w in weights.items() if w > 5e-4]
    return ", ".join(shown) or "none"


def _inverse_sentences(inv):
    """The inverse problem's answer, in words, from its numbers."""
    out = []
    kkt, free = inv["with_gain_margin"], inv["unconstrained"]
    gm = inv["values"]["gain_margin"]
    metrics = ", ".join(_LABELS[m] for m in inv["metrics"])
    if inv["stationary"]:
        best = kkt if kkt["residual"] <= free["residual"] else free
        out.append(f"Inverse problem: the paper's gains are a stationary (KKT) point of the "
                   f"weighted cost for weights {_weights_text(best['weights'])}"
                   + (f" with the gain-margin constraint gm >= {gm:.4g} active (multiplier "
                      f"{best['mu']:.3g})" if best is kkt and kkt["mu"] > 0 else "")
                   + f" (residual {best['residual']:.2e} <= {inv['residual_tol']:g}).")
    else:
        out.append(f"Inverse problem: no non-negative weighting of {metrics} makes the paper's "
                   f"gains a local optimum, with or without the exact gain-margin constraint "
                   f"gm >= {gm:.4g} (the paper loop's own margin): the smallest weighted "
                   f"gradient is {kkt['residual']:.3g} with the constraint (multiplier "
                   f"{kkt['mu']:.3g}) and {free['residual']:.3g} without, in relative metric "
                   f"change per relative gain change, at weights {_weights_text(kkt['weights'])} "
                   f"(tolerance {inv['residual_tol']:g}).")
        why = []
        for g, way in _same_sign_gains(inv):
            j = GAINS.index(g)
            c = inv["gradients"]["gain_margin"][j]
            lower = way == "raises"  # no metric falls as g grows: the cost wants g lower
            gm_way = ("raises" if (c < 0) == lower else "lowers") if c != 0 else "keeps"
            flat = [_LABELS[m] for m in inv["metrics"] if inv["gradients"][m][j] == 0]
            keeps = f" ({', '.join(flat)} unchanged)" if flat else ""
            why.append(f"{'lowering' if lower else 'raising'} {g} lowers every metric{keeps} "
                       f"and {gm_way} the gain margin")
        if why:
            out.append("Why: " + "; ".join(why) + ", so neither another metric nor the "
                       "constraint's multiplier can balance that direction.")
        d = inv["descent"]
        change = d["weighted_moved"] / d["weighted_at"] - 1.0
        mv = d["moved"]["gains"]
        out.append(f"Check: moving the gains by {100 * d['probe']:g} % along minus the residual, "
                   f"to ({mv['kp']:.4g}, {mv['ki']:.4g}, {mv['kd']:.4g}), changes that weighted "
                   f"cost by {100 * change:+.3f} % (first order predicts "
                   f"{100 * d['predicted_change']:+.3f} %), gain margin "
                   f"{d['moved']['values']['gain_margin']:.4g} (was {gm:.4g}).")
    if inv["ms_note"]:
        out.append("Ms is not defined for the paper's loop, so it cannot be the constraint: "
                   + inv["ms_note"].split(": ", 1)[-1] + ".")
    return out


def _delta(v):
    return "changes from settled to not settled" if v is None else f"{v:+.3f} s"


# -- figures --------------------------------------------------------------------

def _plot_figure(res, row, caption, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tuner.plots import SET_POINT, save_figure

    m = res.metrics
    g = res.gains
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(8, 6), dpi=110, sharex=True,
                                  gridspec_kw={"height_ratios": [3, 1.4]})
    x = res.x
    big = np.abs(x) > 3.0 * max(abs(res.ref).max(), 1.0)
    if big.any():
        # a diverging run: show the visible part and say where it leaves the chart
        k = int(np.argmax(big))
        ax.plot(res.t[:k + 1], x[:k + 1], lw=1.4, label="x(t)")
        ax.set_ylim(-2, 4)
        ax.annotate(f"leaves the chart at t = {res.t[k]:.2f} s", (res.t[k], np.clip(x[k], -2, 4)),
                    textcoords="offset points", xytext=(-160, -20), fontsize=8)
    else:
        ax.plot(res.t, x, lw=1.4, label="x(t)")
        band = res.settings.band * abs(res.ref[-1] - res.x[0])
        ax.axhspan(res.ref[-1] - band, res.ref[-1] + band, color="C0", alpha=0.08, lw=0)
        if m.settling_time:
            ax.axvline(m.settling_time, color="C0", ls=":", lw=1)
    ax.plot(res.t, res.ref, "k--", lw=1, label=SET_POINT)
    settle = "not settled" if m.settling_time is None else f"settling {m.settling_time:.2f} s"
    overshoot = "diverged" if m.diverged else f"overshoot {m.overshoot:.2f} %"
    ax.set_title(f"Kp={g['kp']:g}, Ki={g['ki']:g}, Kd={g['kd']:g}: {overshoot}, {settle}, "
                 f"rho={row['spectral_radius']:.4f}", fontsize=9)
    ax.set_ylabel("x (m)")
    ax.legend(fontsize=8, loc="lower right")
    ax.grid(alpha=0.3)
    err = np.abs(res.ref - res.x)
    ax2.semilogy(res.t, np.where(err > 0, err, np.nan), lw=1)
    ax2.set_ylabel("|e| (m)")
    ax2.set_xlabel("t (s)")
    ax2.grid(alpha=0.3, which="both")
    if caption:
        fig.suptitle(f"paper: {caption}", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, force=True)


def _plot_sin(t, integral, derivative, check, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tuner.plots import save_figure

    fig, axes = plt.subplots(2, 2, figsize=(9, 5.5), dpi=110, sharex=True)
    axes[0, 0].plot(t, integral, label=f"{check['integral_rule']}")
    axes[0, 0].plot(t, 1 - np.cos(t), "k--", lw=1, label="1 - cos t")
    axes[0, 0].set_title("integral of sin", fontsize=9)
    axes[1, 0].semilogy(t, np.abs(integral - (1 - np.cos(t))) + 1e-300)
    axes[1, 0].set_title(f"|error|, max {check['max_error_integral']:.2e}", fontsize=9)
    axes[0, 1].plot(t, derivative, label=f"{check['derivative_rule']}")
    axes[0, 1].plot(t, np.cos(t), "k--", lw=1, label="cos t")
    axes[0, 1].set_title("derivative of sin", fontsize=9)
    axes[1, 1].semilogy(t[2:], np.abs(derivative - np.cos(t))[2:] + 1e-300)
    axes[1, 1].set_title(f"|error| after start-up, max {check['max_error_derivative']:.2e}", fontsize=9)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    for ax in axes[0]:
        ax.legend(fontsize=8)
    for ax in axes[1]:
        ax.set_xlabel("t")
    fig.tight_layout()
    save_figure(fig, path, force=True)


# -- the study ------------------------------------------------------------------

def run(path, out_dir=None, *, resume=False, workers=1, force=False, progress=None):
    """Run the study in config ``path``; see the module docstring.

    ``resume`` reruns the whole study into the interrupted folder (it is cheap);
    ``workers`` is accepted for the common interface. ``progress(label, done,
    best)`` is called per stage when given.
    """
    cfg, base, modes = load(path)
    out = Path(out_dir) if out_dir is not None else default_out_dir(cfg.name)
    t0 = time.perf_counter()
    stages = 3 + len(modes)

    def tick(label, i):
        if progress is not None:
            progress("paper", i, float("nan"), done=(i == stages))

    with output_folder(out, force=force, resume=resume):
        from tuner.plots import plot_responses

        figures, results = {}, {}
        for f in cfg.figures:
            res = simulate(f.kp, f.ki, f.kd, settings=base)
            results[f.name] = res
            figures[f.name] = {**_run_dict(res, base), "caption": f.caption}
            _plot_figure(res, figures[f.name], f.caption, out / f"{f.name}.png")
        tick("figures", 1)
        fin = cfg.figures[[f.name for f in cfg.figures].index("final")]
        lo, hi = cfg.kd_range
        kd_b = {"paper": boundary("kd", lo, hi, kp=fin.kp, ki=fin.ki, settings=base).to_dict()}
        c = cfg.claims
        sim_view = _sim_view(base, fin.kp, fin.ki, c.kd_scan[0], c.kd_scan[1], c.kd_scan_points)
        sin, (ts, ti, td) = _sin_check(cfg.sin_check)
        _plot_sin(ts, ti, td, sin, out / "sin_check.png")
        tick("claims", 2)
        mode_rows, mode_runs = [], [results["final"]]
        for i, (name, s) in enumerate(modes.items()):
            per_fig, delta = {}, {}
            for f in cfg.figures:
                res = simulate(f.kp, f.ki, f.kd, settings=s)
                per_fig[f.name] = _run_dict(res, s)
                if f.name == "final":
                    mode_runs.append(res)
                delta[f.name] = _metric_delta(per_fig[f.name]["metrics"], figures[f.name]["metrics"])
            mb = boundary("kd", lo, hi, kp=fin.kp, ki=fin.ki, settings=s).to_dict()
            changed = {k: v for k, v in s.to_dict().items() if v != base.to_dict()[k]}
            mode_rows.append({"name": name, "settings": changed, "figures": per_fig,
                              "delta": delta, "kd_boundary": mb})
            kd_b[name] = mb
            tick(name, 3 + i)
        plot_responses(mode_runs, ["paper mode"] + [m["name"] for m in mode_rows], out / "modes.png",
                       title="final gains in paper and corrected modes", force=True, mark=False)
        gains = {g: getattr(fin, g) for g in GAINS}
        extra = {}
        if cfg.model_reference is not None:
            extra["model_reference"] = _model_reference(cfg.model_reference, base, gains)
        if cfg.inverse is not None:
            extra["inverse"] = _inverse(cfg.inverse, base, gains)
        doc = {
            "study": "paper_figures",
            **provenance(cfg, path),
            "settings": base.to_dict(),
            "figures": figures,
            "kd_boundary": kd_b,
            "simulation_view": sim_view,
            "sin_check": sin,
            "claims_config": c.model_dump(),
            "modes": mode_rows,
            **extra,
        }
        doc["claims"] = evaluate_claims(doc)
        doc["conclusions"] = conclusions(doc)
        doc["wall_time_s"] = time.perf_counter() - t0
        write_text(out / "claims.csv", _csv_text(["claim", "paper", "tuner", "holds"],
                                                 [[r[k] for k in ("claim", "paper", "tuner", "holds")]
                                                  for r in doc["claims"]]), force=True)
        write_text(out / "modes.csv", _modes_csv(doc), force=True)
        write_text(out / "report.md", _report(doc), force=True)
        write_json(out / "results.json", doc, force=True)
        tick("done", stages)
    return StudyOutcome(out_dir=out, results=doc)


def _metric_delta(new, old):
    out = {}
    for key in ("overshoot", "peak_time", "settling_time", "rise_time", "steady_state_error", "iae"):
        a, b = new.get(key), old.get(key)
        out[key] = None if a is None or b is None else a - b
    return out


def _csv_text(header, rows):
    import csv
    import io

    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return buf.getvalue()


def _modes_csv(doc):
    """One row per (mode, figure): overshoot, settling, spectral radius."""
    rows = []
    modes = [("paper", doc["figures"])] + [(m["name"], m["figures"]) for m in doc["modes"]]
    for mode, figs in modes:
        for name, f in figs.items():
            m = f["metrics"]
            rows.append([mode, name, repr(m["overshoot"]), repr(m["settling_time"]),
                         repr(f["spectral_radius"])])
    return _csv_text(["mode", "figure", "overshoot", "settling_time", "spectral_radius"], rows)


def _fmt(v, fmt=".3f"):
    if v is None:
        return "—"
    if isinstance(v, bool):
        return str(v)
    return format(v, fmt)


def _report(doc):
    L = [f"# The paper reproduced ({doc['config']['name']})", "",
         f"Paper-mode loop (h = {doc['settings']['h']}, dt_kin = {doc['settings']['dt_kin']}, "
         f"integral {doc['settings']['integral']}, derivative {doc['settings']['derivative']}). "
         f"Wall time {doc['wall_time_s']:.1f} s.", "", "## Conclusions", ""]
    L += [f"- {c}" for c in doc["conclusions"]]
    L += ["", "## Claims", "", "| claim | paper | tuner | holds |", "|---|---|---|---|"]
    for r in doc["claims"]:
        h = "yes" if r["holds"] is True else "approximately" if r["holds"] else "no"
        L.append(f"| {r['claim']} | {r['paper']} | {r['tuner']} | {h} |")
    L += ["", "## Figures", "", "| figure | Kp | Ki | Kd | overshoot % | peak s | settling s | rise s | "
          "crossings | spectral radius |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name, f in doc["figures"].items():
        m, g = f["metrics"], f["gains"]
        os_ = "diverged" if m["diverged"] else _fmt(m["overshoot"], ".2f")
        L.append(f"| [{name}]({name}.png) | {g['kp']:g} | {g['ki']:g} | {g['kd']:g} | {os_} | "
                 f"{_fmt(m['peak_time'], '.2f')} | {_s(m['settling_time'])} | "
                 f"{_fmt(m['rise_time'], '.2f')} | {f['oscillations']} | {f['spectral_radius']:.6f} |")
    sc = doc["sin_check"]
    L += ["", f"sin(t) check on [0, {sc['end']:.4f}] with h = {sc['h']} ([sin_check.png](sin_check.png)): "
          f"{sc['integral_rule']} max error {sc['max_error_integral']:.3e} (exact 1 - cos t); "
          f"{sc['derivative_rule']} max error {sc['max_error_derivative']:.3e} after the start-up "
          f"samples (exact cos t; the first two samples use the start-up stencils, error "
          f"{sc['max_error_derivative_startup']:.3e}).", ""]
    sim = doc["simulation_view"]
    b = doc["kd_boundary"]["paper"]
    L += ["## Kd boundary", "",
          f"Exact (monodromy spectral radius = 1): Kd = {_fmt(b['boundary'], '.5f')}. "
          f"30 s simulations over Kd in [{sim['kd'][0]:g}, {sim['kd'][-1]:g}] "
          f"({len(sim['kd'])} points): first not settled at Kd = {_fmt(sim['first_unsettled_kd'])}; "
          f"{sim['stable_but_unsettled']} points are exactly stable but not settled in 30 s.", ""]
    L += ["## Corrected modes", "", "| mode | settings | overshoot % (Δ) | settling s (Δ) | Kd boundary |",
          "|---|---|---|---|---|"]
    fin = doc["figures"]["final"]["metrics"]
    L.append(f"| paper | — | {fin['overshoot']:.3f} | {_s(fin['settling_time'])} | "
             f"{_fmt(b['boundary'], '.5f')} |")
    for m in doc["modes"]:
        f = m["figures"]["final"]["metrics"]
        d = m["delta"]["final"]
        L.append(f"| {m['name']} | {m['settings']} | {f['overshoot']:.3f} ({d['overshoot']:+.3f}) | "
                 f"{_s(f['settling_time'])} ({_fmt(d['settling_time'], '+.3f')}) | "
                 f"{_fmt(m['kd_boundary']['boundary'], '.5f')} |")
    L += ["", "Overlay: [modes.png](modes.png). Per-figure deltas for every mode are in results.json "
          "(`modes[].delta`).", ""]
    if doc.get("model_reference") is not None:
        L += _report_model_reference(doc["model_reference"])
    if doc.get("inverse") is not None:
        L += _report_inverse(doc["inverse"])
    return "\n".join(L)


def _cell(text):
    """Text for a Markdown table cell (a bare | would end the cell)."""
    return text.replace("|", "\\|")


def _report_model_reference(mr):
    g = mr["gains"]
    L = ["## Model-reference fit", "",
         f"Target: the paper loop's response for ({g['kp']:g}, {g['ki']:g}, {g['kd']:g}) as "
         "tuner simulates it; cost h·Σ(x − x_target)² (`weights: {tracking: 1}`), each engine "
         "from its own seeded starts.", "",
         "| engine | kp | ki | kd | max abs error | tracking | evaluations | recovered |",
         "|---|---|---|---|---|---|---|---|"]
    for r in mr["engines"]:
        if not r["gains"]:
            L.append(f"| {r['engine']} | — | — | — | — | — | {r['evaluations']} | no |")
            continue
        q = r["gains"]
        L.append(f"| {r['engine']} | {q['kp']:.9g} | {q['ki']:.9g} | {q['kd']:.9g} | "
                 f"{r['max_error']:.2e} | {r['tracking']:.2e} | {r['evaluations']} | "
                 f"{'yes' if r['recovered'] else 'no'} |")
    return L + [""]


def _report_inverse(inv):
    names = inv["metrics"]
    L = ["## For which weights are the paper's gains optimal?", "",
         f"Smooth metrics: {', '.join(_LABELS[m] for m in names)}; w_std under sensor noise "
         f"σ = {inv['noise_std']:g} m (seed {inv['seed']}, the step scenario otherwise). "
         "Gradients d ln f / d ln k by central differences in the simulator (relative step "
         f"{inv['rel_step']:g}; with {inv['check_step']:g} they change by at most "
         f"{inv['fd_change']:.1e}). Robustness constraint: the exact lifted gain margin "
         "(`tuner.stability.gain_margin`), taken as active at the paper's own value, enters "
         "through its KKT multiplier μ ≥ 0. Problem (cvxpy): minimise ‖Σ w_i ∇ln f_i − μ ∇ln gm‖ "
         "over w ≥ 0, Σ w = 1.", "",
         "| metric | value | ∂/∂ln kp | ∂/∂ln ki | ∂/∂ln kd |", "|---|---|---|---|---|"]
    for m in names + ["gain_margin"]:
        gr = inv["gradients"][m]
        L.append(f"| {_cell(_LABELS[m])} | {inv['values'][m]:.6g} | {gr[0]:+.4f} | {gr[1]:+.4f} | "
                 f"{gr[2]:+.4f} |")
    L += ["", "| problem | residual | μ | weights |", "|---|---|---|---|"]
    for label, key in (("without constraint", "unconstrained"),
                       ("with the gain margin", "with_gain_margin"),
                       (f"with the gain margin, step {inv['check_step']:g}",
                        "with_gain_margin_check_step")):
        r = inv[key]
        mu = "—" if r["mu"] is None else f"{r['mu']:.3g}"
        L.append(f"| {label} | {r['residual']:.4g} | {mu} | {_cell(_weights_text(r['weights']))} |")
    L += [""] + [f"- {c}" for c in _inverse_sentences(inv)] + [""]
    return L


if __name__ == "__main__":
    from tuner.cli import script_main

    sys.exit(script_main(run, __doc__))
