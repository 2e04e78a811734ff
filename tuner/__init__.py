"""tuner: automatic PID tuning by optimisation, for the paper's hand-following robot or any plant."""

__version__ = "0.1.0"

from tuner import _source

_source.install()  # a source checkout: tuner.models and tuner.studies as installed


from tuner.design import Design, tune
from tuner.metrics import Metrics, compute_metrics
from tuner.plant import Plant
from tuner.settings import SimulationSettings
from tuner.simulator import BatchResult, SimulationResult, simulate, simulate_many

__all__ = [
    "BatchResult",
    "Design",
    "Metrics",
    "Plant",
    "SimulationResult",
    "SimulationSettings",
    "__version__",
    "compute_metrics",
    "simulate",
    "simulate_many",
    "tune",
]
