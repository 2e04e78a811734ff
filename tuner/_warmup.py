"""Compile the kernels of a first paper-mode run into numba's disk cache.

``pip install .`` runs :func:`warm` on the package it is about to install
(``setup.py``), so the caches ship inside the installed package and the first
``tuner run configs/baseline.yaml`` or ``tuner simulate`` loads its kernels
instead of compiling them (about 12 s on the 2-core machine). numba keys a cache
on the source file's content, the numba version and the CPU, so the caches are
used where they match (the machine and numba that built the package) and are
ignored, with a compile as usual, everywhere else. Kernels of other loops
(other plants, saturation, filters, other metric sets) compile on first use.

Run by hand: ``python -m tuner._warmup`` (compiles into the usual cache).
"""

import numpy as np

__all__ = ["warm"]


def warm():
    """Call, once each, the kernels that a paper-mode tuning run and ``tuner simulate``
    use: the objective's batch kernel, the scalar simulation, the full-metric batch
    kernel and the exact stability test."""
    from tuner.defaults import GAINS, PAPER_GAINS
    from tuner.objective import Objective, Scenario
    from tuner.settings import make_settings
    from tuner.simulator import simulate, simulate_many
    from tuner.stability import is_stable, spectral_radius

    settings = make_settings()
    gains = [PAPER_GAINS[g] for g in GAINS]
    objective = Objective([Scenario("step", settings)])  # the default (baseline) weights
    objective.evaluate(np.array([gains, gains]))
    objective.metrics_of(dict(PAPER_GAINS))
    simulate(*gains, settings=settings)
    simulate_many(*([v, v] for v in gains), settings=settings)
    is_stable(*gains, settings=settings)
    spectral_radius(*gains, settings=settings)


if __name__ == "__main__":
    warm()
