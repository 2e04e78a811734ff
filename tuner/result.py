"""The one result type every engine returns."""

from dataclasses import dataclass, field

__all__ = ["TuneResult", "entry_label"]


def entry_label(entry):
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
        ``"ok"`` or ``"failed"``; a failed engine still reports what it has.
    message : str
        Solver status text (IPOPT return status, cvxpy problem status, ...).
    extra : dict
        Engine-specific outputs (Pareto front, surrogate cost, design criterion).
    label : str
        The name of this result in reports, files and plots: the config entry's
        label (see :func:`tuner.config.engine_labels`); ``engine`` if not given.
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
    status: str = "ok"
    message: str = ""
    extra: dict = field(default_factory=dict)
    label: str = ""
    feasible: bool = True

    def __post_init__(self):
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
