"""Signals of a :class:`~tuner.network.Network` at its samples: steps, ramps, sines and
recorded CSV columns (a hand's 2-D path is :func:`tuner.robot_plane.hand_path`).

Each function returns the values at the times ``t`` (an array); :func:`signal_values`
reads the mapping form a config gives (``{"step": {"at": 1.0, "size": 2.0}}``).
"""

import math
import os
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

__all__ = ["KINDS", "SignalError", "csv_column", "ramp", "signal_values", "sine", "step"]

#: The forms :func:`signal_values` reads, with their parameters and defaults.
KINDS: dict[str, dict[str, Any]] = {
    "step": {"at": 0.0, "size": 1.0, "initial": 0.0},
    "ramp": {"at": 0.0, "slope": 1.0, "initial": 0.0},
    "sine": {"amplitude": 1.0, "period": 1.0, "phase": 0.0, "offset": 0.0},
    "csv": {"file": None, "column": None},
}


class SignalError(ValueError):
    """A signal that cannot be built; the message names the key."""


def _number(key, value, positive=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SignalError(f"{key}: expected a finite number (got {value!r})")
    if positive and not value > 0:
        raise SignalError(f"{key}: expected a number > 0 (got {value!r})")
    return float(value)


def step(t: Any, *, at: float = 0.0, size: float = 1.0, initial: float = 0.0) -> np.ndarray:
    """``initial`` before ``at``, ``initial + size`` from ``at`` on.

    Examples
    --------
    >>> step([0.0, 0.5, 1.0], at=0.5, size=2.0).tolist()
    [0.0, 2.0, 2.0]
    """
    t = np.asarray(t, dtype=float)
    return np.where(t >= at, initial + size, initial).astype(float)


def ramp(t: Any, *, at: float = 0.0, slope: float = 1.0, initial: float = 0.0) -> np.ndarray:
    """``initial`` until ``at``, then rising at ``slope`` per second."""
    t = np.asarray(t, dtype=float)
    return initial + slope * np.maximum(t - at, 0.0)


def sine(t: Any, *, amplitude: float = 1.0, period: float = 1.0, phase: float = 0.0,
         offset: float = 0.0) -> np.ndarray:
    """``offset + amplitude sin(2 pi t / period + phase)``."""
    t = np.asarray(t, dtype=float)
    return offset + amplitude * np.sin(2.0 * np.pi * t / period + phase)


def csv_column(path: str | os.PathLike[str], column: str, t: Any) -> np.ndarray:
    """Column ``column`` of a CSV with a ``t`` column, interpolated linearly at ``t``,
    which it must cover (checked as logs are, :func:`tuner.logs.read_columns`)."""
    from tuner.logs import read_columns

    text = open(path, encoding="utf-8").readline() if os.path.isfile(path) else ""
    names = [n.strip() for n in text.strip().split(",")]
    others = tuple(n for n in names if n not in ("t", column))
    cols, _ = read_columns(path, ("t", column), others, what="a signal file")
    tt = cols["t"]
    t = np.asarray(t, dtype=float)
    if tt.size < 2 or np.any(np.diff(tt) <= 0):
        raise SignalError(f"{path}: column t: times must increase (at least two rows)")
    if t[0] < tt[0] or t[-1] > tt[-1]:
        raise SignalError(f"{path}: covers t = {tt[0]:g} .. {tt[-1]:g} s; the run needs "
                          f"{t[0]:g} .. {t[-1]:g} s")
    return np.interp(t, tt, cols[column])


def signal_values(spec: Any, t: Any, where: str = "signal") -> np.ndarray | float:
    """A signal from its config form: a number (a constant), or ``{kind: {params}}`` with
    ``kind`` one of :data:`KINDS`; errors are one line prefixed with ``where``.

    Examples
    --------
    >>> signal_values({"sine": {"amplitude": 2.0, "period": 4.0}}, [0.0, 1.0]).round(12).tolist()
    [0.0, 2.0]
    >>> signal_values(0.5, [0.0, 1.0])
    0.5
    """
    if not isinstance(spec, Mapping):
        return _number(where, spec)
    if len(spec) != 1:
        raise SignalError(f"{where}: expected a number or one of {', '.join(KINDS)} "
                          f"(got {sorted(spec)})")
    (kind, params), = spec.items()
    if kind not in KINDS:
        raise SignalError(f"{where}: unknown signal {kind!r}; expected one of {', '.join(KINDS)}")
    params = {} if params is None else params
    if not isinstance(params, Mapping):
        raise SignalError(f"{where}.{kind}: expected a mapping of "
                          f"{', '.join(KINDS[kind])} (got {params!r})")
    unknown = sorted(set(params) - set(KINDS[kind]))
    if unknown:
        raise SignalError(f"{where}.{kind}.{unknown[0]}: unknown key; expected one of "
                          f"{', '.join(KINDS[kind])}")
    values = {**KINDS[kind], **params}
    if kind == "csv":
        for key in ("file", "column"):
            if not isinstance(values[key], str):
                raise SignalError(f"{where}.csv.{key}: expected a string (got {values[key]!r})")
        try:
            return csv_column(values["file"], values["column"], t)
        except (ValueError, OSError) as exc:  # tuner.errors.InputError is a ValueError
            raise SignalError(f"{where}.csv: {exc}") from None
    for key, value in values.items():
        values[key] = _number(f"{where}.{kind}.{key}", value, positive=key == "period")
    formulas: dict[str, Callable[..., np.ndarray]] = {"step": step, "ramp": ramp,
                                                      "sine": sine}
    return formulas[kind](t, **values)
