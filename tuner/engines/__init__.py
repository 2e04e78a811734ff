"""Tuning engines: objects with keyword-only settings and one ``tune(objective)``.

Every engine returns a :class:`~tuner.result.TuneResult` whose cost and
metrics come from re-simulating its answer.
"""

from tuner.engines.casadi_engine import CasadiEngine
from tuner.engines.classical import ClassicalEngine
from tuner.engines.cvxpy_engine import CvxpyEngine
from tuner.engines.nelder_mead import NelderMead
from tuner.engines.optuna_engine import OptunaEngine
from tuner.engines.vrft_engine import VRFTEngine

__all__ = ["ENGINES", "CasadiEngine", "ClassicalEngine", "CvxpyEngine", "NelderMead",
           "OptunaEngine", "VRFTEngine", "make_engine"]

ENGINES = {"nelder-mead": NelderMead, "optuna": OptunaEngine, "casadi": CasadiEngine,
           "cvxpy": CvxpyEngine, "classical": ClassicalEngine, "vrft": VRFTEngine}


def make_engine(name, **settings):
    """Engine by name with its settings; unknown names or settings raise."""
    try:
        cls = ENGINES[name]
    except KeyError:
        raise ValueError(f"unknown engine {name!r}; expected one of {', '.join(ENGINES)}") from None
    return cls(**settings)
