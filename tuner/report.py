"""report.md: the comparison table and conclusions computed from the numbers."""

import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from tuner.defaults import GAINS, STRUCTURE_PARAMETERS
from tuner.labels import reference_label
from tuner.io import write_text
from tuner.result import FAILED, FINISHED, INCOMPLETE, OK, entry_label
from tuner.schedule import parameter_parts
from tuner.settings import START_NOTES

__all__ = ["conclusions", "gain_text", "write_report"]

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


def gain_text(g: dict, name: str, digits: int = 4) -> str:
    """One gain of a gains dict as text: its value, or a schedule's values at the
    breakpoints (``kp[0]``, ...) as ``a / b / c``.

    Examples
    --------
    >>> gain_text({"kp": 1.5}, "kp"), gain_text({"kp[0]": 1.0, "kp[1]": 2.0}, "kp")
    ('1.5', '1 / 2')
    """
    if name in g:
        return _fmt(g[name], digits)
    at = {parameter_parts(k)[1]: v for k, v in g.items() if parameter_parts(k)[0] == name}
    values = [at[i] for i in sorted(i for i in at if i is not None)]
    return " / ".join(_fmt(v, digits) for v in values) if values else "—"


def _distance_unit(doc):
    """`` m`` when every scenario's plant is the paper's robot (its output is a distance)."""
    plants = [sc.get("settings", {}).get("plant")
              for sc in doc.get("objective", {}).get("scenarios", [])]
    return " m" if all(p is None or "robot" in p for p in plants) else ""


def _reference_name(doc):
    ref = doc["reference"]
    return ref.get("label") or reference_label(ref["gains"])


def conclusions(doc: Mapping[str, Any]) -> list[str]:
    """Sentences drawn from a study's numbers (never written in advance).

    Results are named by their labels, the reference gains by
    :func:`~tuner.labels.reference_label` ("paper gains" or "reference gains").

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
    ref_name = _reference_name(doc)
    ok = [e for e in doc["engines"] if e["status"] in FINISHED + (INCOMPLETE,) and e["gains"]]
    for e in doc["engines"]:
        if e["status"] == FAILED:
            out.append(f"Engine {entry_label(e)} failed: {e['message']}. The other results stand.")
        elif e["status"] == INCOMPLETE:
            out.append(f"Engine {entry_label(e)} is incomplete: {e['message']}; its best point so "
                       "far is reported.")
        elif e["status"] != OK:
            out.append(f"Engine {entry_label(e)} is {e['status']}: {e['message']}.")
    if not ok:
        out.append("No engine produced a result.")
        return out
    best = min(ok, key=lambda e: e["cost"])
    gain = (ref["cost"] - best["cost"]) / ref["cost"] * 100 if ref["cost"] > 0 else float("nan")
    g = best["gains"]
    more = "".join(f", {k}={v:.4g}" for k, v in g.items() if k in STRUCTURE_PARAMETERS)
    table = " (at the breakpoints)" if "kp" not in g else ""
    out.append(f"Best: {entry_label(best)} with Kp={gain_text(g, 'kp')}, Ki={gain_text(g, 'ki')}, "
               f"Kd={gain_text(g, 'kd')}{table}{more}, cost {best['cost']:.4g} against "
               f"{ref['cost']:.4g} for the "
               f"{ref_name} ({gain:.1f} % lower).")
    worse = [entry_label(e) for e in ok if e["cost"] > ref["cost"] * (1 + 1e-9)]
    if worse:
        out.append(f"Worse than the {ref_name}: {', '.join(worse)}.")
    elif len(ok) < len(doc["engines"]):
        out.append(f"Every engine with a result reached a cost no worse than the {ref_name}.")
    else:
        out.append(f"Every engine reached a cost no worse than the {ref_name}.")
    unstable = [entry_label(e) for e in ok if not e["stable"]]
    schedule = doc.get("objective", {}).get("schedule") or {}
    frozen = schedule.get("signal") in ("reference", "measurement")
    test = ("the exact test of every frozen breakpoint's loop (a gain schedule on a signal "
            "is time-varying: stability at each frozen point is the check, not a proof)"
            if frozen else "the exact test")
    out.append(f"Every reported optimum is stable by {test}." if not unstable else
               f"Unstable optima (penalised): {', '.join(unstable)}.")
    bounds = doc["objective"]["bounds"]
    fixed = doc["objective"]["fixed"]
    # the gains, or every gain at every breakpoint of a schedule (kp[0], ...)
    names = {k: parameter_parts(k)[0] for k in g
             if parameter_parts(k)[0] in GAINS and k not in fixed}
    at_upper = [k for k, b in names.items()
                if g[k] >= bounds[b][1] - _NEAR_BOUND * (bounds[b][1] - bounds[b][0])]
    small = {b for b in ("ki", "kd") if any(v == b for v in names.values()) and all(
             g[k] <= bounds[b][0] + 0.05 * (bounds[b][1] - bounds[b][0])
             for k, v in names.items() if v == b)}
    if at_upper:
        out.append(f"The optimum sits at the upper bound of {', '.join(at_upper)}: within these "
                   "bounds the criteria keep rewarding higher gain, so the bound, not the criteria, "
                   "chose the answer.")
    if small == {"ki", "kd"}:
        out.append(f"The optimum is nearly proportional (Ki={gain_text(g, 'ki', 3)}, "
                   f"Kd={gain_text(g, 'kd', 3)}, both "
                   "within 5 % of their lower bounds): on this integrating plant a P controller "
                   "already removes the step error without overshoot, so integral and derivative "
                   "action do not pay under these criteria.")
    for name, m in best["metrics"].items():
        r = ref["metrics"].get(name, {})
        out.append(f"Scenario {name}: overshoot {_fmt(m['overshoot'])} % ({ref_name} "
                   f"{_fmt(r.get('overshoot'))} %), settling {_fmt(m['settling_time'])} s "
                   f"({ref_name} {_fmt(r.get('settling_time'))} s), steady-state error "
                   f"{_fmt(m['steady_state_error'])}{_distance_unit(doc)}.")
    for e in ok:
        sentence = _own_criterion(e, best)
        if sentence:
            out.append(sentence)
    return out


def _own_criterion(e, best):
    """One sentence on an engine that designs by its own criterion: how its designs
    compare among themselves (its note) and how its answer compares with the best."""
    label = entry_label(e)
    note = e.get("extra", {}).get("criterion_note")
    rule = _DESIGN_RULES.get(e["engine"])
    if rule is None:
        return f"{label}: {note}." if note else None
    parts = [note] if note else []
    if e is best:
        parts.append("it is also the best engine of this run")
    else:
        times = f", {e['cost'] / best['cost']:.1f}x as much" if best["cost"] > 0 else ""
        parts.append(f"against the best engine ({entry_label(best)}, cost {best['cost']:.4g}) its "
                     f"gains cost {e['cost']:.4g}{times}")
    return f"{label} designs by its own criterion ({rule}), not by this cost: {'; '.join(parts)}."


_FREQUENCY_COLUMNS = {"ms": "Ms", "mt": "Mt", "phase_margin": "PM (deg)",
                      "gain_margin": "GM"}

_DESIGN_RULES = {"cvxpy": "largest integral gain under a sensitivity bound",
                 "classical": "tuning rules for integrating processes"}


def write_report(path: str | os.PathLike[str], doc: Mapping[str, Any], force: bool = False) -> None:
    """Write report.md for a results document."""
    lines = [f"# Study `{doc['config']['name']}`", "",
             f"Config `{doc['config_file']}` (sha256 {doc['config_sha256'][:12]}), tuner "
             f"{doc['versions']['tuner']}.", ""]
    scen = list(doc["reference"]["metrics"])
    first = scen[0]
    starts = {sc["name"]: sc.get("settings", {}).get("start")
              for sc in doc.get("objective", {}).get("scenarios", [])}
    if set(starts.values()) <= set(START_NOTES):
        kinds = sorted(set(starts.values()))
        where = ("every scenario" if len(kinds) == 1 else
                 "; ".join(f"{k}: {', '.join(n for n, v in starts.items() if v == k)}"
                           for k in kinds))
        lines += ["Start-up (" + where + "): " + "; ".join(START_NOTES[k] for k in kinds) + ".",
                  ""]
    rows = [dict(doc["reference"], label=_reference_name(doc), evaluations=None, wall_time_s=None,
                 status="—")] + [dict(e, label=entry_label(e)) for e in doc["engines"]]
    # the frequency-domain metrics of the objective (its constraints and weights)
    freq = [k for k in _FREQUENCY_COLUMNS
            if any(k in e.get("metrics", {}).get(first, {}) for e in rows if e.get("gains"))]
    # the structure parameters in play (b, c, kff, kdff, tf), after the gains
    extra = [p for p in STRUCTURE_PARAMETERS if any(p in e.get("gains", {}) for e in rows)]
    header = ["engine", "status", "Kp", "Ki", "Kd"] + extra + [
              "cost", "overshoot (%)", "settling (s)",
              "steady-state error"] + [_FREQUENCY_COLUMNS[k] for k in freq] + [
              "stable", "feasible", "evaluations", "wall time (s)"]
    lines += ["## Results", "",
              f"Metrics of scenario `{first}`" + (f" (of {len(scen)})" if len(scen) > 1 else "")
              + ". A status other than ok says why in the conclusions; `feasible` is every "
              "constraint of the objective met.", "",
              "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for e in rows:
        if not e.get("gains"):
            cells = [e["label"], e["status"]] + ["—"] * (len(header) - 4) + [
                _fmt(e["evaluations"]), _fmt(e["wall_time_s"], 3)]
            lines.append("| " + " | ".join(cells) + " |")
            continue
        m = e["metrics"][first]
        g = e["gains"]
        cells = [e["label"], e["status"], gain_text(g, "kp"), gain_text(g, "ki"), gain_text(g, "kd")] + [
                 _fmt(g.get(p)) for p in extra] + [
                 _fmt(e["cost"]), _fmt(m["overshoot"]), _fmt(m["settling_time"]),
                 _fmt(m["steady_state_error"], 3)] + [_fmt(m.get(k)) for k in freq] + [
                 _fmt(e["stable"]), _fmt(e.get("feasible", True)), _fmt(e["evaluations"]),
                 _fmt(e["wall_time_s"], 3)]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "## Conclusions", ""] + [f"- {c}" for c in doc["conclusions"]] + [""]
    pareto = ", `pareto.png`" if any("pareto" in e.get("extra", {}) for e in doc["engines"]) else ""
    lines += ["## Files", "", "`results.json` (everything above, machine-readable), "
              f"`trajectories.csv` (the output of every run), `step.png`, `convergence.png`"
              f"{pareto}.", ""]
    write_text(path, "\n".join(lines), force=force)
