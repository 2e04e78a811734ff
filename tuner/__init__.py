"""tuner: automatic PID tuning by optimisation, for the paper's hand-following robot or any plant.

The public names below are imported on first use (PEP 562), so that ``import tuner``
and the command line's ``--help`` do not pay for numba and scipy.
"""

import importlib

__version__ = "0.1.0"

from tuner import _checkout

_checkout.install()  # a source checkout: tuner.models and tuner.studies as installed

#: Public name -> the module that holds it.
_HOMES = {
    "BatchResult": "tuner.simulator",
    "Design": "tuner.design",
    "Metrics": "tuner.metrics",
    "Plant": "tuner.plant",
    "SimulationResult": "tuner.simulator",
    "SimulationSettings": "tuner.settings",
    "compute_metrics": "tuner.metrics",
    "simulate": "tuner.simulator",
    "simulate_many": "tuner.simulator",
    "tune": "tuner.design",
}

__all__ = sorted(_HOMES) + ["__version__"]


def __getattr__(name):
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'tuner' has no attribute {name!r}")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value  # once: later lookups are plain attribute reads
    return value


def __dir__():
    return sorted(set(globals()) | set(_HOMES))
