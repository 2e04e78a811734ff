"""Tuning engines: objects with keyword-only settings and one ``tune(objective)``.

Every engine returns a :class:`~tuner.result.TuneResult` whose cost and
metrics come from re-simulating its answer.
"""

from typing import Any

from tuner.engines._base import Engine
from tuner.engines.auto import AutoEngine
from tuner.engines.casadi_engine import CasadiEngine
from tuner.engines.classical import ClassicalEngine
from tuner.engines.cvxpy_engine import CvxpyEngine
from tuner.engines.nelder_mead import NelderMead
from tuner.engines.optuna_engine import OptunaEngine
from tuner.engines.vrft_engine import VRFTEngine

__all__ = ["ENGINES", "NETWORK_ENGINES", "AutoEngine", "CasadiEngine", "ClassicalEngine",
           "CvxpyEngine", "NelderMead", "OptunaEngine", "VRFTEngine", "make_engine"]

ENGINES: dict[str, type[Engine]] = {
    "auto": AutoEngine, "nelder-mead": NelderMead, "optuna": OptunaEngine, "casadi": CasadiEngine,
    "cvxpy": CvxpyEngine, "classical": ClassicalEngine, "vrft": VRFTEngine}
#: The engines that tune a network's loops (each class's own ``tunes_networks``): jointly,
#: or loop by loop where the class says ``loop_by_loop`` (classical).
NETWORK_ENGINES = tuple(name for name, cls in ENGINES.items() if cls.tunes_networks)


def make_engine(name: str, **settings: Any) -> Engine:
    """Engine by name with its settings; unknown names or settings raise.

    Parameters
    ----------
    name : str
        A key of :data:`ENGINES`.
    **settings
        The engine's settings (its ``Settings`` model; ``docs/config.md``).

    Examples
    --------
    >>> from tuner.objective import Objective, Scenario
    >>> from tuner.settings import make_settings
    >>> objective = Objective([Scenario("step", make_settings(horizon=10.0))])
    >>> result = make_engine("nelder-mead", budget=60, seed=0).tune(objective)
    >>> result.status, result.evaluations, result.stable
    ('ok', 60, True)
    >>> make_engine("nelder-mead", budgett=60)
    Traceback (most recent call last):
    ...
    TypeError: budgett: unknown key (did you mean 'budget'?); expected one of seed, start, ...
    """
    try:
        cls = ENGINES[name]
    except KeyError:
        raise ValueError(f"unknown engine {name!r}; expected one of {', '.join(ENGINES)}") from None
    return cls(**settings)
