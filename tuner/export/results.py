"""Reading the gains and settings to export from a study's ``results.json``.

A results file (written by :func:`tuner.study.run_study`) lists each engine's
result under ``engines`` and each scenario's settings under
``objective.scenarios[i].settings``. :func:`load_results` picks one engine (the
lowest cost among those with status ``ok`` by default) and one scenario (the
first by default) and records where they came from in a :class:`Provenance`,
which the exports print in their headers.
"""

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from tuner.errors import InputError
from tuner.io import read_input
from tuner.schedule import GainSchedule
from tuner.settings import SimulationSettings, make_settings
from tuner.defaults import GAINS, PARAMETERS

__all__ = ["BEST", "SOUND", "ExportSource", "Provenance", "load_results", "unsound"]

#: How the default engine is chosen, as the headers say it.
BEST = "lowest cost among engines with status ok"
#: ... when no engine is ok.
SOUND = "lowest cost among engines with stable, feasible gains (none has status ok)"


@dataclass(frozen=True)
class Provenance:
    """Where exported gains came from, when they came from a results file.

    Attributes
    ----------
    results_file : str
    engine : str
        The engine whose gains are exported.
    selection : str
        How it was chosen (``"lowest cost among engines with status ok"`` or ``"--engine"``).
    cost : float or None
        Its objective cost as recorded.
    scenario : str
        The scenario whose settings are exported.
    scenarios : tuple of str
        Every scenario of the objective, in order.
    config_file, config_sha256 : str or None
        The config the study ran and the SHA-256 of its bytes.
    tuned_with : str or None
        The tuner version that wrote the results file.
    """

    results_file: str
    engine: str
    selection: str
    cost: float | None
    scenario: str
    scenarios: tuple
    config_file: str | None
    config_sha256: str | None
    tuned_with: str | None

    def describe(self):
        """Provenance as lines for an export's comment header."""
        index = self.scenarios.index(self.scenario)
        others = [s for s in self.scenarios if s != self.scenario]
        where = f"objective.scenarios[{index}]" + (", the first" if index == 0 else "")
        cost = "" if self.cost is None else f", cost {self.cost:.6g}"
        lines = [f"results {self.results_file}",
                 f"engine {self.engine} ({self.selection}){cost}",
                 f"settings of scenario {self.scenario!r} ({where}"
                 + (f"; others: {', '.join(others)}; choose with --scenario-name)" if others else ")")]
        if self.config_file is not None:
            lines.append(f"config {self.config_file}, sha256 {self.config_sha256}")
        if self.tuned_with is not None:
            lines.append(f"tuned with tuner {self.tuned_with}")
        return lines


@dataclass(frozen=True)
class ExportSource:
    """Gains and settings read from a results file, with their provenance."""

    gains: dict
    settings: SimulationSettings
    provenance: Provenance
    schedule: GainSchedule | None = None


def _read(path):
    text = read_input(path, "a results file")
    try:
        doc = json.loads(text)
    except ValueError as exc:
        raise InputError(f"{path}: not JSON ({exc})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("engines"), list):
        raise InputError(f"{path}: not a tuner results file (no engines list)")
    objective = doc.get("objective")
    scenarios = objective.get("scenarios") if isinstance(objective, dict) else None
    if (not isinstance(scenarios, list) or not scenarios
            or not all(isinstance(s, dict) and isinstance(s.get("name"), str)
                       and isinstance(s.get("settings"), dict) for s in scenarios)):
        raise InputError(f"{path}: not a tuner results file (no objective.scenarios with "
                         "names and settings)")
    if not all(isinstance(e, dict) and isinstance(e.get("engine"), str) for e in doc["engines"]):
        raise InputError(f"{path}: not a tuner results file (an engines entry has no engine name)")
    return doc


def _has_gains(e):
    cost = e.get("cost")
    return (isinstance(e.get("gains"), dict) and bool(e["gains"])
            and isinstance(cost, (int, float)) and math.isfinite(cost))


def _usable(e):
    return e.get("status") == "ok" and _has_gains(e)


def _sound(e):
    """Gains that are stable and meet every constraint (a suboptimal answer is one)."""
    return (_has_gains(e) and e.get("status") in ("ok", "suboptimal")
            and e.get("stable", True) is True and e.get("feasible", True) is True)


def unsound(e: Mapping[str, Any]) -> str | None:
    """Why an entry's gains must not go to hardware without ``--force`` (or ``None``)."""
    if e.get("status") == "incomplete":
        return "the engine is incomplete (" + (e.get("message") or "its best point so far") + ")"
    if e.get("stable") is False or e.get("status") == "unstable":
        return "its gains are unstable (" + (e.get("message") or "the exact test") + ")"
    if e.get("feasible") is False or e.get("status") == "infeasible":
        return "its gains violate the objective's constraints (" + (
            e.get("message") or "results.json: feasible false") + ")"
    return None


def _labels(engines):
    """Each engine's label: its name, or ``name#k`` where several share a name."""
    counts = {}
    for e in engines:
        counts[e["engine"]] = counts.get(e["engine"], 0) + 1
    seen = {}
    labels = []
    for e in engines:
        name = e["engine"]
        seen[name] = seen.get(name, 0) + 1
        labels.append(name if counts[name] == 1 else f"{name}#{seen[name]}")
    return labels


def _pick_engine(path, engines, label):
    labels = _labels(engines)
    listing = ", ".join(f"{lab} ({e.get('status', '?')})" for lab, e in zip(labels, engines)) or "none"
    if label is None:
        usable = [(lab, e) for lab, e in zip(labels, engines) if _usable(e)]
        if usable:
            return min(usable, key=lambda pair: pair[1]["cost"]) + (BEST,)
        sound = [(lab, e) for lab, e in zip(labels, engines) if _sound(e)]
        if not sound:
            raise InputError(f"{path}: no engine with stable, feasible gains to export (engines: "
                             f"{listing}); choose one with --engine and --force")
        return min(sound, key=lambda pair: pair[1]["cost"]) + (SOUND,)
    if label not in labels:
        shared = [lab for lab in labels if lab.split("#")[0] == label]
        hint = f"; several share this name: use {', '.join(shared)}" if shared else ""
        raise InputError(f"--engine {label}: no such engine in {path} (engines: {listing}){hint}")
    e = engines[labels.index(label)]
    if e.get("status") == "failed":
        raise InputError(f"--engine {label}: the engine failed ({e.get('message') or 'no message'}); "
                         "nothing to export")
    if not _has_gains(e):
        raise InputError(f"--engine {label}: no gains with a finite cost in {path}")
    return label, e, "--engine"


def _schedule(path, doc):
    """The objective's gain schedule, or None."""
    spec = doc["objective"].get("schedule")
    if spec is None:
        return None
    try:
        return GainSchedule(spec["signal"], tuple(spec["breakpoints"]), spec.get("smoothness", 0.0))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{path}: objective.schedule: not a gain schedule ({exc})") from None


def _engine_gains(path, label, e, schedule=None):
    """The entry's gains (a schedule's every gain at every breakpoint) and the structure
    parameters in play (b, c, kff, kdff, tf)."""
    g = e["gains"]
    names = GAINS if schedule is None else schedule.parameter_names
    if not set(names) <= set(g) <= set(names + PARAMETERS[3:]) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            for v in g.values()):
        raise InputError(f"{path}: not a tuner results file (engine {label}: gains must be "
                         f"finite numbers {', '.join(names)}, and of {', '.join(PARAMETERS[3:])})")
    return {k: float(g[k]) for k in names + PARAMETERS[3:] if k in g}


def load_results(path: str | os.PathLike[str], engine: str | None = None,
                 scenario: str | None = None, force: bool = False) -> ExportSource:
    """Gains of one engine and settings of one scenario from a results file.

    Parameters
    ----------
    path : str or Path
        A ``results.json`` written by ``tuner run``.
    engine : str, optional
        Engine label (its name; ``name#k`` for the k-th of several with one name).
        Default: the lowest cost among engines with status ``ok``.
    scenario : str, optional
        Scenario name; default the first of ``objective.scenarios``.
    force : bool
        Export an engine's gains although they are unstable or violate a constraint.

    Returns
    -------
    ExportSource

    Raises
    ------
    InputError
        Missing or unreadable file, not JSON, not a results file, no such engine or
        scenario, a failed engine, unstable or infeasible gains (without ``force``),
        settings this tuner cannot read.
    """
    doc = _read(path)
    label, e, selection = _pick_engine(path, doc["engines"], engine)
    why = unsound(e)
    if why and not force:
        raise InputError(f"--engine {label}: refusing to export: {why}; --force exports them "
                         "anyway")
    schedule = _schedule(path, doc)
    gains = _engine_gains(path, label, e, schedule)
    entries = doc["objective"]["scenarios"]
    names = tuple(s["name"] for s in entries)
    if scenario is None:
        index = 0
    elif scenario in names:
        index = names.index(scenario)
    else:
        raise InputError(f"--scenario-name {scenario}: no such scenario in {path} "
                         f"(scenarios: {', '.join(names)})")
    try:
        settings = make_settings(**entries[index]["settings"])
    except (TypeError, ValueError) as exc:
        raise InputError(f"{path}: objective.scenarios[{index}].settings: {exc}") from None
    versions = doc.get("versions") if isinstance(doc.get("versions"), dict) else {}
    prov = Provenance(results_file=str(path), engine=label, selection=selection,
                      cost=float(e["cost"]), scenario=names[index], scenarios=names,
                      config_file=doc.get("config_file"), config_sha256=doc.get("config_sha256"),
                      tuned_with=versions.get("tuner"))
    return ExportSource(gains=gains, settings=settings, provenance=prov, schedule=schedule)
