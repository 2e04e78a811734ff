"""Choose the kernels' hints on this CPU, then compile a first paper-mode run's kernels.

``pip install .`` runs this module on the package it is about to install
(``setup.py``), so the choice and the caches ship inside the installed package and
the first ``tuner run configs/baseline.yaml`` or ``tuner simulate`` loads its
kernels instead of compiling them (about 12 s on the 2-core machine). numba keys
a cache on the source file's content, the numba version and the CPU, and the
choice is keyed on the CPU likewise (:mod:`tuner._hints`), so both are used where
they match (the machine and numba that built the package) and are ignored, with a
compile as usual and no hints, everywhere else. Kernels of other loops (other
plants, saturation, filters, other metric sets) compile on first use.

The choice (:func:`record`): for each kernel family, starting from the default
(:data:`tuner._hints.DEFAULT`), each hint of :mod:`tuner._llvm_hints` in turn is
switched (added, or removed if the default has it) and the switch kept if the
kernel runs at least :data:`MARGIN` faster for it, timed interleaved with the
kernel without it on the same batch, best of a few runs, on one thread (its CPU
time, which the load of the machine changes little). The 512-bit width hint is tried only on CPUs with
AVX-512 (elsewhere it compiles to the same machine code). ``TUNER_KERNEL_HINTS``
set: no timing, the variable decides.

Run by hand: ``python -m tuner._warmup`` (records the choice beside the usual
cache and compiles into it; in a checkout, re-run it after changing a kernel).
"""

import os
import subprocess
import sys

import numpy as np

__all__ = ["MARGIN", "choose", "record", "warm"]

#: How much faster a kernel must run with a hint for the hint to be kept.
MARGIN = 0.05
_TRIPLES = 16384  # gain triples per timed batch (256 blocks)
_REPEAT = 5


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


def _timed(seconds, candidates, repeat):
    """Best of ``repeat`` interleaved runs of each candidate (after one untimed run
    each: the compile, or the load from the cache)."""
    for hints in candidates:
        seconds(hints)
    best = {hints: np.inf for hints in candidates}
    for _ in range(repeat):
        for hints in candidates:
            best[hints] = min(best[hints], seconds(hints))
    return best


def choose(seconds, bits, start, repeat=_REPEAT, margin=MARGIN):
    """The hints that earn their place, one switch at a time.

    Parameters
    ----------
    seconds : callable
        ``seconds(hints)``: the duration of one timed run of a kernel compiled with
        ``hints``.
    bits : sequence of int
        The hints to switch, in order.
    start : int
        The hints to start from.
    repeat, margin : int, float
        Runs per candidate; how much faster a switch must make the kernel.

    Returns
    -------
    hints : int
        The bits kept.
    timings : list of dict
        Per bit tried, the best seconds of the two candidates by their hint names
        (``"none"`` for none).
    """
    from tuner._llvm_hints import hint_names

    kept, timings = start, []
    for bit in bits:
        other = kept ^ bit
        best = _timed(seconds, (kept, other), repeat)
        timings.append({",".join(hint_names(h)) or "none": value for h, value in best.items()})
        if best[other] < (1.0 - margin) * best[kept]:
            kept = other
    return kept, timings


def record():
    """Choose each family's hints on this CPU and write them to
    :func:`tuner._hints.record_path` (replacing this CPU's earlier entry).

    Returns
    -------
    dict
        The entry written.
    """
    from numba import get_num_threads, set_num_threads

    from tuner import _hints, simulator
    from tuner._llvm_hints import INLINE_STEPS, MASKED_STORES, WIDE_VECTORS, hint_names
    from tuner.io import write_json

    rng = np.random.default_rng(0)
    gains = (rng.uniform(0, 30, _TRIPLES), rng.uniform(0, 40, _TRIPLES),
             rng.uniform(0, 6, _TRIPLES))
    bits = [INLINE_STEPS] + ([WIDE_VECTORS] if _hints.wide_registers() else []) + [MASKED_STORES]
    hints, seconds = {}, {}
    threads = get_num_threads()
    set_num_threads(1)
    try:
        for family in _hints.FAMILIES:
            kept, seconds[family] = choose(
                lambda h, family=family: simulator.hint_seconds(family, h, *gains), bits,
                _hints.DEFAULT)
            hints[family] = hint_names(kept)
    finally:
        set_num_threads(threads)
    path = _hints.record_path()
    path.parent.mkdir(parents=True, exist_ok=True)
    entry = _hints.record_entry(_hints.read_record(path), _hints.cpu_identity(), hints, seconds)
    write_json(path, entry, force=True)
    return entry["entries"][-1]


def main():
    """Record the choice (unless ``TUNER_KERNEL_HINTS`` decides), then compile with it
    in a new process (this one has compiled the candidates, not read the choice)."""
    from tuner._hints import ENV

    if ENV not in os.environ:
        record()
    subprocess.run([sys.executable, "-c", "from tuner._warmup import warm; warm()"], check=True)


if __name__ == "__main__":
    main()
