"""The one result type every engine returns, and what its status can be."""

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["FAILED", "FINISHED", "INCOMPLETE", "INFEASIBLE", "OK", "STATUSES", "SUBOPTIMAL",
           "UNSTABLE", "TuneResult", "entry_label"]

#: The engine ran to its end; ``gains`` is its answer, stable, feasible, and a local
#: search from it finds nothing better by more than the check's tolerance.
OK = "ok"
#: The engine ran to its end, but a local search from its answer finds a feasible
#: point better by more than the tolerance; the message says by how much and where
#: (``extra["check"]`` holds that point).
SUBOPTIMAL = "suboptimal"
#: The engine's best answer violates a constraint of the objective (the message names it).
INFEASIBLE = "infeasible"
#: The engine's best answer is unstable (exactly, or its simulation diverged).
UNSTABLE = "unstable"
#: The engine stopped short of its budget (an optuna study with fewer finished
#: trials than asked, e.g. a worker that died); ``gains`` is the best so far and
#: ``--resume`` completes it.
INCOMPLETE = "incomplete"
#: The engine produced no answer of its own (an error, no usable solver point);
#: ``gains`` may be empty, or a verified fallback the message names.
FAILED = "failed"
#: Every status, from the best answer to none.
STATUSES = (OK, SUBOPTIMAL, INFEASIBLE, UNSTABLE, INCOMPLETE, FAILED)
#: The statuses of an engine that ran to its end (whatever its answer is worth).
FINISHED = (OK, SUBOPTIMAL, INFEASIBLE, UNSTABLE)


def entry_label(entry: Mapping[str, Any]) -> str:
    """The label of an engine entry of a results document (its engine name in files
    written before entries had labels)."""
    return entry.get("label") or entry["engine"]


@dataclass(frozen=True)
class TuneResult:
    """Outcome of one engine on one objective.

    Attributes
    ----------
    engine : str
        Engine name (``"nelder-mead"``, ``"optuna"``, ...).
    gains : dict
        ``{"kp", "ki", "kd"}`` of the best point (fixed gains included).
    cost : float
        Objective cost of ``gains``, re-evaluated (not the engine's estimate).
    metrics : dict
        Scenario name -> metric dict, from re-simulating ``gains``.
    stable : bool
        Stable by the exact test (and not diverged) in every scenario.
    evaluations : int
        Objective evaluations (gain triples simulated) the engine used.
    wall_time_s : float
        Wall time of ``tune`` (s).
    settings : dict
        The engine's settings.
    seed : int or None
    trace : tuple of (int, float)
        ``(evaluations so far, best cost so far)`` after each batch.
    path : tuple of (int, float, float, float)
        ``(evaluations so far, kp, ki, kd)`` each time the best point improved:
        the engine's search path, drawn on stability maps.
    status : str
        One of :data:`STATUSES` (see :data:`OK`, :data:`SUBOPTIMAL`, :data:`INFEASIBLE`,
        :data:`UNSTABLE`, :data:`INCOMPLETE`, :data:`FAILED`); an engine that is not
        ``ok`` still reports what it has, and its message says why.
    message : str
        Solver status text (IPOPT return status, cvxpy problem status, ...).
    extra : dict
        Engine-specific outputs (Pareto front, surrogate cost, design criterion).
    label : str
        The name of this result in reports, files and plots: the config entry's
        label (see :func:`tuner.labels.engine_labels`); ``engine`` if not given.
    feasible : bool
        Every constraint of the objective holds at ``gains`` (True without
        constraints); ``cost`` includes the price of any violation.
    """

    engine: str
    gains: dict
    cost: float
    metrics: dict
    stable: bool
    evaluations: int
    wall_time_s: float
    settings: dict
    seed: int | None
    trace: tuple = ()
    path: tuple = ()
    status: str = OK
    message: str = ""
    extra: dict = field(default_factory=dict)
    label: str = ""
    feasible: bool = True

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"status: must be one of {', '.join(STATUSES)} (got {self.status!r})")
        if not self.label:
            object.__setattr__(self, "label", self.engine)

    def to_dict(self):
        """Plain dict for results.json."""
        return {
            "engine": self.engine,
            "label": self.label,
            "gains": dict(self.gains),
            "cost": self.cost,
            "metrics": self.metrics,
            "stable": self.stable,
            "feasible": self.feasible,
            "evaluations": self.evaluations,
            "wall_time_s": self.wall_time_s,
            "settings": self.settings,
            "seed": self.seed,
            "status": self.status,
            "message": self.message,
            "trace": [list(p) for p in self.trace],
            "path": [list(p) for p in self.path],
            "extra": self.extra,
        }
