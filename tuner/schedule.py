"""Gain scheduling: gains as piecewise-linear functions of a scheduling signal.

A schedule states the signal ``sigma`` the gains follow and its breakpoints
``sigma_0 < ... < sigma_{n-1}``; a gain table holds ``kp``, ``ki`` and ``kd`` at each
breakpoint. Between breakpoints the gains are interpolated linearly, beyond the
ends they are held. The signal is

* ``"reference"``: the set-point ``r(t)``, or ``"measurement"``: the measured output
  ``y(t)`` (noise included), read by the simulator at every sample; the loop is then
  time-varying (a signal-dependent gain), so its stability is reported per frozen
  operating point, each breakpoint's gains in the loop (:func:`tuner.stability.frozen_stability`), which
  is the classical gain-scheduling check and not a proof for the varying loop;
* ``"operating_point"``: a constant of each scenario (a plant parameter, such as a
  vehicle's speed), stated as the scenario's ``operating_point``; each scenario's loop
  is then an ordinary PID at the interpolated gains, with its exact stability.

Switching is bumpless: the integral term integrates ``ki(sigma)*e`` (the integral
rule applied to the weighted errors), so a change of ``ki`` does not move the
command; the proportional and derivative terms follow the gains, continuous in
``sigma``.

Examples
--------
>>> sch = GainSchedule("operating_point", (4.0, 8.0, 12.0))
>>> sch.parameter_names[:3]
('kp[0]', 'kp[1]', 'kp[2]')
>>> float(interpolate(sch.breakpoints, [1.0, 2.0, 4.0], 10.0))
3.0
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from tuner._checks import check_number, plain
from tuner.defaults import GAINS

__all__ = ["RUNTIME_SIGNALS", "SCHEDULE_SIGNALS", "GainSchedule", "check_breakpoints",
           "interpolate", "parameter_name", "parameter_parts", "segments"]

#: What gains can be scheduled on.
SCHEDULE_SIGNALS = ("reference", "measurement", "operating_point")
#: The signals the simulator reads at every sample (the others are a scenario's constant).
RUNTIME_SIGNALS = ("reference", "measurement")


def parameter_name(gain: str, i: int) -> str:
    """The name of ``gain`` at breakpoint ``i`` in parameter vectors and results:
    ``"kp[0]"``."""
    return f"{gain}[{i}]"


def parameter_parts(name: str) -> tuple[str, int | None]:
    """The gain and breakpoint of a parameter name, the inverse of :func:`parameter_name`:
    ``"kp[1]"`` is ``("kp", 1)``; a name without a breakpoint (``"kp"``, ``"tf"``) is
    ``(name, None)``."""
    base, sep, rest = name.partition("[")
    return (base, int(rest[:-1])) if sep else (name, None)


def check_breakpoints(key: str, breakpoints: Any) -> tuple[float, ...]:
    """The breakpoints as a tuple of floats; ``ValueError`` naming ``key`` unless they
    are at least two finite, strictly increasing numbers."""
    if isinstance(breakpoints, (str, bytes)) or not hasattr(breakpoints, "__len__"):
        raise ValueError(f"{key}: must be a list of numbers (got {plain(breakpoints)!r})")
    for i, value in enumerate(breakpoints):
        check_number(f"{key}[{i}]", value, error=ValueError)
    out = tuple(float(v) for v in breakpoints)
    if len(out) < 2:
        raise ValueError(f"{key}: need at least two breakpoints (got {len(out)})")
    if any(b <= a for a, b in zip(out, out[1:])):
        raise ValueError(f"{key}: must be strictly increasing (got {list(out)})")
    return out


def segments(breakpoints: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """The breakpoints and the segments' widths ``sigma_{q+1} - sigma_q``: the
    simulator's form of :func:`interpolate`."""
    bp = np.ascontiguousarray(breakpoints, dtype=float)
    return bp, np.ascontiguousarray(np.diff(bp))


def interpolate(breakpoints: ArrayLike, values: ArrayLike, sigma: ArrayLike) -> np.ndarray:
    """Piecewise-linear interpolation held at the ends, in the simulator's arithmetic.

    ``g(sigma) = sum_i g_i * hat_i(sigma)``, the hat of breakpoint ``i`` rising over the
    segment before it and falling over the one after, ``clip(min((sigma -
    sigma_{i-1})/(sigma_i - sigma_{i-1}), (sigma_{i+1} - sigma)/(sigma_{i+1} - sigma_i)),
    0, 1)`` (the end hats held at 1 beyond the ends): no search for the segment (the
    simulator's kernels evaluate it for many runs at once), and a breakpoint's value
    exactly at the breakpoint.

    Parameters
    ----------
    breakpoints : array_like, shape (n,)
    values : array_like, shape (..., n)
        The gain at each breakpoint (the last axis).
    sigma : array_like
        The scheduling signal, broadcast against ``values[..., 0]``.

    Returns
    -------
    ndarray

    Examples
    --------
    >>> interpolate([0.0, 1.0], [2.0, 4.0], [-1.0, 0.25, 3.0]).tolist()
    [2.0, 2.5, 4.0]
    """
    values = np.asarray(values, dtype=float)
    bp, width = segments(breakpoints)
    sigma = np.asarray(sigma, dtype=float)
    out = 0.0 * values[..., 0] * sigma
    for i in range(bp.shape[0]):
        out = out + values[..., i] * _hat(sigma, bp, width, i)
    return out


def _hat(sigma, bp, width, i):
    """Breakpoint ``i``'s weight at ``sigma`` (see :func:`interpolate`)."""
    rise = 1.0 if i == 0 else (sigma - bp[i - 1]) / width[i - 1]
    fall = 1.0 if i == bp.shape[0] - 1 else (bp[i + 1] - sigma) / width[i]
    return np.minimum(np.maximum(np.minimum(rise, fall), 0.0), 1.0)


@dataclass(frozen=True)
class GainSchedule:
    """What the gains of an objective are scheduled on, and how smooth they are kept.

    Parameters
    ----------
    signal : {"reference", "measurement", "operating_point"}
        The scheduling signal (see the module docstring).
    breakpoints : sequence of float
        At least two, strictly increasing.
    smoothness : float
        Weight of ``sum_gain sum_q ((g_{q+1} - g_q)/(high_g - low_g))^2`` added to the
        cost (the gains' steps between breakpoints, relative to their bounds); 0: none.
        A large weight drives the table towards one fixed triple.
    """

    signal: str
    breakpoints: tuple
    smoothness: float = 0.0

    def __post_init__(self):
        if self.signal not in SCHEDULE_SIGNALS:
            raise ValueError(f"schedule.signal: unknown signal {plain(self.signal)!r}; expected one of "
                             f"{', '.join(SCHEDULE_SIGNALS)}")
        object.__setattr__(self, "breakpoints",
                           check_breakpoints("schedule.breakpoints", self.breakpoints))
        check_number("schedule.smoothness", self.smoothness, nonnegative=True, error=ValueError)
        object.__setattr__(self, "smoothness", float(self.smoothness))

    @property
    def runtime(self) -> bool:
        """Whether the simulator reads the signal at every sample."""
        return self.signal in RUNTIME_SIGNALS

    @property
    def size(self) -> int:
        """Number of breakpoints."""
        return len(self.breakpoints)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Every gain at every breakpoint: ``kp[0] .. kp[n-1], ki[0] .., kd[0] ..``."""
        return tuple(parameter_name(g, i) for g in GAINS for i in range(self.size))

    def tables(self, columns: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(kp, ki, kd)`` tables of shape ``(runs, breakpoints)`` from parameter columns
        ``{"kp[0]": array, ...}``."""
        kp, ki, kd = (np.stack([np.asarray(columns[parameter_name(g, i)], dtype=float)
                                for i in range(self.size)], axis=-1) for g in GAINS)
        return kp, ki, kd

    def roughness(self, values: Any, bounds: dict) -> Any:
        """The smoothness term (before its weight): ``values`` holds per gain its value at
        each breakpoint (``values[g][i]``: arrays over runs, or symbols), the steps taken
        relative to each gain's ``bounds``. Plain arithmetic, so casadi's model computes
        it with the same code."""
        out: Any = 0.0
        for gain, table in zip(GAINS, values):
            lo, hi = bounds[gain]
            for a, b in zip(table, table[1:]):
                step = (b - a) / (hi - lo)
                out = out + step * step
        return out

    def to_config(self) -> dict:
        """The ``schedule:`` mapping of a config."""
        return {"signal": self.signal, "breakpoints": list(self.breakpoints),
                "smoothness": self.smoothness}
