"""tuner: automatic PID tuning by optimisation for the hand-following robot."""

__version__ = "0.1.0"

from tuner.metrics import Metrics, compute_metrics
from tuner.plant import Plant
from tuner.settings import SimulationSettings
from tuner.simulate import BatchResult, SimulationResult, simulate, simulate_many

__all__ = [
    "BatchResult",
    "Metrics",
    "Plant",
    "SimulationResult",
    "SimulationSettings",
    "__version__",
    "compute_metrics",
    "simulate",
    "simulate_many",
]
