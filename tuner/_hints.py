"""Which code-generation hints each family of batch kernels is compiled with on this CPU.

A hint of :mod:`tuner._llvm_hints` that paid on one CPU model cost a third of the
throughput on another, so the hints are chosen per CPU, by measurement, and none
changes a number. This is configuration, read once per process (when the first
kernel asks), in this order:

1. ``TUNER_KERNEL_HINTS``: hint names (``wide``, ``inline``, ``masked``),
   comma-separated, or ``none``; for every family. It overrides the rest.
2. The choice :mod:`tuner._warmup` recorded for this CPU: ``pip install .`` times
   each hint on the machine that builds the package and keeps those that make the
   kernels measurably faster; ``python -m tuner._warmup`` does the same for a
   checkout. The record, ``kernel_hints.json``, sits in the package's
   ``__pycache__`` beside the numba caches compiled with it, one entry per CPU
   (target, CPU name and features, as numba keys its caches, and the llvmlite
   version), so a package or checkout moved to another machine does not use it.
   An unreadable record counts as none.
3. :data:`DEFAULT`: on a CPU nobody measured, only the inlining of the step
   functions, which was faster or no slower on every CPU measured (and shortens
   the compile); no 512-bit width and no masked stores, each of which cost a third
   of the throughput on one of them.

The families are the paper-mode kernels (``paper``) and the general kernels
(``general``) of :mod:`tuner.simulator`; the stability kernel has no hints.
"""

import functools
import hashlib
import json
import os
from pathlib import Path

from tuner._llvm_hints import INLINE_STEPS, NO_HINTS, hint_bits

__all__ = ["DEFAULT", "ENV", "FAMILIES", "RECORD", "chosen", "cpu_identity", "read_record",
           "record_entry", "record_path", "wide_registers"]

#: The environment variable that overrides the recorded choice.
ENV = "TUNER_KERNEL_HINTS"
#: The kernel families that take hints.
FAMILIES = ("paper", "general")
#: The record's file name (in the package's ``__pycache__``).
RECORD = "kernel_hints.json"
#: The hints of every family on a CPU without a recorded choice.
DEFAULT = INLINE_STEPS


def record_path():
    """Where :mod:`tuner._warmup` records the choice and this module reads it."""
    return Path(__file__).resolve().parent / "__pycache__" / RECORD


def _magic():
    from numba.core.registry import cpu_target

    return cpu_target.target_context.codegen().magic_tuple()


def wide_registers():
    """Whether numba compiles for a CPU with 512-bit vector registers (AVX-512)."""
    return "+avx512f" in _magic()[2].split(",")


def cpu_identity():
    """What a recorded choice is valid for: numba's cache key of this CPU (target
    triple, CPU name, a digest of the CPU features) and the llvmlite version."""
    import llvmlite

    triple, name, features = _magic()
    return {"target": triple, "cpu": name,
            "features": hashlib.sha256(features.encode()).hexdigest()[:16],
            "llvmlite": llvmlite.__version__}


def read_record(path=None):
    """The recorded entries (a list of dicts; empty if the file is missing or unreadable)."""
    try:
        entries = json.loads(Path(path or record_path()).read_text())["entries"]
    except (OSError, ValueError, KeyError, TypeError):
        return []
    return entries if isinstance(entries, list) else []


def record_entry(entries, identity, hints, seconds):
    """``entries`` with the choice for ``identity`` replaced by ``hints``.

    Parameters
    ----------
    entries : list of dict
        As :func:`read_record` returns them.
    identity : dict
        :func:`cpu_identity`.
    hints : dict of str to list of str
        The hint names chosen per family.
    seconds : dict
        The timings that chose them (kept for the reader of the file).

    Returns
    -------
    dict
        The record to write (``{"entries": [...]}``).
    """
    kept = [e for e in entries if isinstance(e, dict) and e.get("identity") != identity]
    return {"entries": kept + [{"identity": identity, "hints": hints, "seconds": seconds}]}


def _parse(text):
    names = [n.strip() for n in text.split(",") if n.strip()]
    if names == ["none"]:
        return NO_HINTS
    try:
        return hint_bits(names)
    except ValueError as exc:
        raise ValueError(f"{ENV}: {exc}") from None


@functools.lru_cache(maxsize=None)
def _choice():
    override = os.environ.get(ENV)
    if override is not None:
        bits = _parse(override)
        return {family: bits for family in FAMILIES}
    identity = cpu_identity()
    for entry in read_record():
        if isinstance(entry, dict) and entry.get("identity") == identity:
            try:
                return {family: hint_bits(entry["hints"].get(family, []))
                        for family in FAMILIES}
            except (AttributeError, TypeError, ValueError):
                break  # a damaged entry: as if there were none
    return {family: DEFAULT for family in FAMILIES}


def chosen(family):
    """The hint bits ``family``'s kernels are compiled with in this process.

    Raises
    ------
    ValueError
        ``TUNER_KERNEL_HINTS`` names an unknown hint.
    """
    return _choice()[family]
