"""report.md: the comparison table and conclusions computed from the numbers."""

import numpy as np

from tuner.io import write_text

__all__ = ["conclusions", "write_report"]

_NEAR_BOUND = 0.01  # fraction of the bound range that counts as "at the bound"


def _fmt(value, digits=4):
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(value)
    if not np.isfinite(value):
        return "—"
    return f"{value:.{digits}g}"


def conclusions(doc):
    """Sentences drawn from a study's numbers (never written in advance).

    Parameters
    ----------
    doc : dict
        The results document (``results.json`` content).

    Returns
    -------
    list of str
    """
    out = []
    ref = doc["reference"]
    ok = [e for e in doc["engines"] if e["status"] == "ok" and e["gains"]]
    failed = [e for e in doc["engines"] if e["status"] != "ok"]
    for e in failed:
        out.append(f"Engine {e['engine']} failed: {e['message']}. The other results stand.")
    if not ok:
        out.append("No engine produced a result.")
        return out
    best = min(ok, key=lambda e: e["cost"])
    gain = (ref["cost"] - best["cost"]) / ref["cost"] * 100 if ref["cost"] > 0 else float("nan")
    g = best["gains"]
    out.append(f"Best: {best['engine']} with Kp={g['kp']:.4g}, Ki={g['ki']:.4g}, Kd={g['kd']:.4g}, "
               f"cost {best['cost']:.4g} against {ref['cost']:.4g} for the reference gains "
               f"({gain:.1f} % lower).")
    worse = [e["engine"] for e in ok if e["cost"] > ref["cost"] * (1 + 1e-9)]
    if worse:
        out.append(f"Worse than the reference gains: {', '.join(worse)}.")
    else:
        out.append("Every engine reached a cost no worse than the reference gains.")
    unstable = [e["engine"] for e in ok if not e["stable"]]
    out.append("Every reported optimum is stable by the exact test." if not unstable else
               f"Unstable optima (penalised): {', '.join(unstable)}.")
    bounds = doc["objective"]["bounds"]
    fixed = doc["objective"]["fixed"]
    at_upper = [k for k in ("kp", "ki", "kd") if k not in fixed
                and g[k] >= bounds[k][1] - _NEAR_BOUND * (bounds[k][1] - bounds[k][0])]
    small = [k for k in ("ki", "kd") if k not in fixed
             and g[k] <= bounds[k][0] + 0.05 * (bounds[k][1] - bounds[k][0])]
    if at_upper:
        out.append(f"The optimum sits at the upper bound of {', '.join(at_upper)}: within these "
                   "bounds the criteria keep rewarding higher gain, so the bound, not the criteria, "
                   "chose the answer.")
    if set(small) == {"ki", "kd"}:
        out.append(f"The optimum is nearly proportional (Ki={g['ki']:.3g}, Kd={g['kd']:.3g}, both "
                   "within 5 % of their lower bounds): on this integrating plant a P controller "
                   "already removes the step error without overshoot, so integral and derivative "
                   "action do not pay under these criteria.")
    for name, m in best["metrics"].items():
        r = ref["metrics"].get(name, {})
        out.append(f"Scenario {name}: overshoot {_fmt(m['overshoot'])} % (reference "
                   f"{_fmt(r.get('overshoot'))} %), settling {_fmt(m['settling_time'])} s (reference "
                   f"{_fmt(r.get('settling_time'))} s), steady-state error "
                   f"{_fmt(m['steady_state_error'])} m.")
    for e in ok:
        note = e.get("extra", {}).get("criterion_note")
        if note:
            out.append(f"{e['engine']} (its own check): {note}")
    for e in ok:
        if e["engine"] in _DESIGN_RULES and e is not best and e["cost"] > 1.5 * best["cost"]:
            out.append(f"{e['engine']} designs by its own criterion ({_DESIGN_RULES[e['engine']]}), "
                       f"not by this cost: its gains cost {e['cost']:.4g}, {e['cost'] / best['cost']:.1f}x "
                       f"the best, so here the criterion disagrees with the time-domain cost.")
    return out


_DESIGN_RULES = {"cvxpy": "largest integral gain under a sensitivity bound",
                 "classical": "tuning rules for integrating processes"}


def write_report(path, doc, force=False):
    """Write report.md for a results document."""
    lines = [f"# Study `{doc['config']['name']}`", "",
             f"Config `{doc['config_file']}` (sha256 {doc['config_sha256'][:12]}), tuner "
             f"{doc['versions']['tuner']}.", ""]
    scen = list(doc["reference"]["metrics"])
    first = scen[0]
    lines += ["## Results", "",
              f"Metrics of scenario `{first}`" + (f" (of {len(scen)})" if len(scen) > 1 else "") + ".",
              "",
              "| engine | Kp | Ki | Kd | cost | overshoot (%) | settling (s) | steady-state error (m) "
              "| stable | evaluations | wall time (s) |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    rows = [dict(doc["reference"], engine="reference (paper)", evaluations=None, wall_time_s=None,
                 status="ok")] + doc["engines"]
    for e in rows:
        if not e.get("gains"):
            lines.append(f"| {e['engine']} | — | — | — | — | — | — | — | — | {_fmt(e['evaluations'])} "
                         f"| {_fmt(e['wall_time_s'], 3)} |")
            continue
        m = e["metrics"][first]
        g = e["gains"]
        lines.append(
            f"| {e['engine']} | {_fmt(g['kp'])} | {_fmt(g['ki'])} | {_fmt(g['kd'])} | {_fmt(e['cost'])} "
            f"| {_fmt(m['overshoot'])} | {_fmt(m['settling_time'])} | {_fmt(m['steady_state_error'], 3)} "
            f"| {_fmt(e['stable'])} | {_fmt(e['evaluations'])} | {_fmt(e['wall_time_s'], 3)} |")
    lines += ["", "## Conclusions", ""] + [f"- {c}" for c in doc["conclusions"]] + [""]
    lines += ["## Files", "", "`results.json` (everything above, machine-readable), "
              "`trajectories.csv` (x(t) of every run), `step.png`, `convergence.png`.", ""]
    write_text(path, "\n".join(lines), force=force)
