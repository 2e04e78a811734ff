"""What the outputs call things: the reference gains, derived designs, engine entries.

The names every output (report.md, results.json, the plots, trajectories.csv) gives
a study's rows, and the names no engine entry may take because they mean something
else there.
"""

from collections.abc import Mapping, Sequence
from typing import Any

from tuner.defaults import PAPER_GAINS

__all__ = ["DESIGN_LABELS", "RESERVED_LABELS", "check_label", "engine_labels", "reference_label"]

#: Names the outputs already use for something else: the reference gains' row and
#: line, the set-point line, the study's seed in ``seeds`` and the time and
#: set-point columns of trajectories.csv. No engine may be labelled so.
RESERVED_LABELS = ("paper gains", "reference gains", "AMIGO design", "SIMC design",
                   "Ziegler-Nichols design", "reference", "set-point", "setpoint", "study", "t",
                   "ref")


def reference_label(gains: Mapping[str, float]) -> str:
    """What the outputs call a study's reference gains.

    ``"paper gains"`` when they are the paper's (10.8, 17.7, 3.2), else
    ``"reference gains"`` (the config's ``reference`` key).

    Examples
    --------
    >>> reference_label({"kp": 10.8, "ki": 17.7, "kd": 3.2})
    'paper gains'
    >>> reference_label({"kp": 5.0, "ki": 17.7, "kd": 3.2})
    'reference gains'
    """
    same = all(gains.get(g) == v for g, v in PAPER_GAINS.items())
    return "paper gains" if same else "reference gains"


def check_label(text: str) -> str:
    """``text`` if it may label an engine entry, else ``ValueError`` (see
    :data:`RESERVED_LABELS`)."""
    if not text or text != text.strip() or any(not c.isprintable() for c in text):
        raise ValueError("must be a non-empty name without leading or trailing spaces, line "
                         "breaks or control characters")
    if text in RESERVED_LABELS:
        raise ValueError("names something else in the outputs (reserved: "
                         f"{', '.join(RESERVED_LABELS)})")
    return text


#: What the outputs call a derived reference design.
DESIGN_LABELS = {"amigo": "AMIGO design", "simc": "SIMC design",
                  "ziegler-nichols": "Ziegler-Nichols design"}


# the settings whose value alone names the method ("cmaes", not "sampler=cmaes")
_BARE_SETTINGS = ("sampler", "rule")


def _qualifier(key, value):
    if value is None or value is False:
        return None
    if value is True:
        return key.replace("_", "-")
    if key in _BARE_SETTINGS:
        return str(value)
    if isinstance(value, float):
        value = f"{value:g}"
    elif isinstance(value, list):
        value = "[" + ", ".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value) + "]"
    return f"{key}={value}"


def engine_labels(engines: Sequence[Any]) -> list[str]:  # the config's engine entries
    """The label of each engine entry: its own ``label``, or a default.

    The default is the engine name when the study has one entry of that
    engine. Entries of the same engine are told apart by the settings in which
    they differ, in schema order: a choice of method by its value (``sampler``,
    ``rule``), a switch that is on by its name (``multi-objective``), any other
    setting as ``key=value``; entries that do not differ at all are numbered
    (``optuna #2``). Uniqueness is checked by :class:`StudyConfig`.

    Parameters
    ----------
    engines : sequence of engine config models

    Returns
    -------
    list of str

    Examples
    --------
    >>> from tuner.config import StudyConfig
    >>> labels = StudyConfig.model_validate({"engines": [
    ...     {"name": "optuna", "sampler": "cmaes"}, {"name": "nelder-mead"},
    ...     {"name": "optuna", "multi_objective": True}]}).engine_labels()
    >>> labels
    ['optuna (cmaes)', 'nelder-mead', 'optuna (tpe, multi-objective)']
    """
    dumps = [e.model_dump(exclude={"label"}) for e in engines]
    out = []
    for i, (engine, d) in enumerate(zip(engines, dumps)):
        if engine.label is not None:
            out.append(engine.label)
            continue
        same = [x for x in dumps if x["name"] == d["name"]]
        if len(same) == 1:
            out.append(d["name"])
            continue
        keys = [k for k in d if k != "name" and any(x[k] != d[k] for x in same)]
        words = [w for w in (_qualifier(k, d[k]) for k in keys) if w]
        label = f"{d['name']} ({', '.join(words)})" if words else d["name"]
        twins = [j for j, x in enumerate(dumps) if x == d and engines[j].label is None]
        if len(twins) > 1:
            label += f" #{twins.index(i) + 1}"
        out.append(label)
    return out
