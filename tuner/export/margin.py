"""The exact stability margin an export states in its header.

Two numbers describe how far the exported loop is from instability, both from
:mod:`tuner.stability` (the loop's monodromy matrix, built from the simulator's
own stencils):

- the spectral radius ``rho`` of the monodromy matrix over one stencil period
  (stable iff ``rho < 1``);
- the gain margin ``kappa``: the smallest factor ``kappa > 1`` that, applied to
  all three gains at once, makes the loop lose stability, i.e. the first root of
  ``spectral_radius(kappa*kp, kappa*ki, kappa*kd) - 1`` above 1. It is bracketed by
  a scan of ``kappa`` and refined by Brent's method.

Saturation and the acceleration limit make the loop nonlinear; it then has no
exact margin and the export says so.
"""

from dataclasses import dataclass
from typing import cast

import numpy as np
from scipy.optimize import brentq

from tuner.numerics import PERIOD
from tuner.settings import SimulationSettings
from tuner.stability import is_linear, spectral_radius

__all__ = ["KAPPA_MAX", "SCAN_SAMPLES", "StabilityMargin", "stability_margin"]

#: Largest common gain factor the gain-margin scan looks at.
KAPPA_MAX = 1000.0
#: Log-spaced scan points of ``kappa`` in ``[1, KAPPA_MAX]``; a stability change
#: between neighbours is refined by Brent's method. Unstable windows narrower
#: than one scan step (0.17 % of kappa) can be missed.
SCAN_SAMPLES = 4001


@dataclass(frozen=True)
class StabilityMargin:
    """How far one gain triple is from instability, exactly.

    Attributes
    ----------
    linear : bool
        Whether the exact (linear) analysis applies (no ``w_max``, no ``accel_max``).
    spectral_radius : float or None
        Spectral radius of the monodromy matrix over one period (None if nonlinear).
    period : int
        Controller steps per period of the monodromy matrix.
    gain_margin : float or None
        Smallest common factor ``kappa > 1`` on (kp, ki, kd) at which the loop loses
        stability; None if nonlinear, already unstable, or stable up to ``kappa_max``.
    kappa_max : float
        Upper end of the scanned factors.
    """

    linear: bool
    spectral_radius: float | None
    period: int
    gain_margin: float | None
    kappa_max: float

    @property
    def stable(self):
        """True/False by the exact test; None for a nonlinear loop."""
        return None if not self.linear else self.spectral_radius < 1.0

    def describe(self):
        """The margin as sentences, for the comment header of an export."""
        if not self.linear:
            return ["nonlinear loop: no exact margin (w_max or accel_max is set, so "
                    "tuner.stability does not apply)"]
        rho = self.spectral_radius
        growth = rho ** (1.0 / self.period)
        # 12 digits: the eigenvalue solver's last digits differ between CPUs (BLAS kernels)
        lines = [f"spectral radius {rho:.12g} of the {self.period}-step monodromy matrix "
                 f"(tuner.stability.spectral_radius; per step {growth:.12g})"]
        if rho >= 1.0:
            lines.append("UNSTABLE: the spectral radius is >= 1, so there is no gain margin")
        elif self.gain_margin is None:
            lines.append(f"gain margin > {self.kappa_max:g}: stable for every common gain "
                         f"factor kappa in [1, {self.kappa_max:g}] (scanned)")
        else:
            lines.append(f"gain margin {self.gain_margin:.12g}: the loop loses stability when "
                         "kp, ki and kd are all multiplied by this factor")
        return lines


def stability_margin(kp: float, ki: float, kd: float, settings: SimulationSettings, *,
                     kappa_max: float = KAPPA_MAX, samples: int = SCAN_SAMPLES) -> StabilityMargin:
    """Spectral radius and exact common gain margin of one gain triple.

    Parameters
    ----------
    kp, ki, kd : float
        Gains.
    settings : SimulationSettings
        The loop (controller rules and plant).
    kappa_max : float
        Largest common factor to look at.
    samples : int
        Scan points in ``[1, kappa_max]`` (log-spaced).

    Returns
    -------
    StabilityMargin

    Examples
    --------
    >>> from tuner.settings import SimulationSettings
    >>> m = stability_margin(10.8, 17.7, 3.2, SimulationSettings())
    >>> m.stable, 1.0 < m.gain_margin < 2.0
    (True, True)
    """
    period = PERIOD[cast(str, settings.integral)]  # resolved by SimulationSettings
    if not is_linear(settings):
        return StabilityMargin(False, None, period, None, float(kappa_max))
    rho = cast(float, spectral_radius(kp, ki, kd, settings=settings))  # scalar gains: a float
    if rho >= 1.0:
        return StabilityMargin(True, rho, period, None, float(kappa_max))

    def excess(kappa):
        r = spectral_radius(kappa * kp, kappa * ki, kappa * kd, settings=settings)
        return r - 1.0 if r == r else np.inf  # NaN: overflowed, unstable

    kappas = np.geomspace(1.0, kappa_max, samples)
    with np.errstate(over="ignore", invalid="ignore"):
        f = np.asarray(spectral_radius(kappas * kp, kappas * ki, kappas * kd, settings=settings)) - 1.0
    # NaN (overflowed matrices at huge factors) counts as unstable
    lost = np.flatnonzero(~(f < 0.0))
    if lost.size == 0:
        return StabilityMargin(True, rho, period, None, float(kappa_max))
    i = int(lost[0])
    lo, hi = kappas[i - 1], kappas[i]
    kappa = hi if f[i] == 0.0 else brentq(excess, lo, hi, xtol=1e-14, rtol=4 * np.finfo(float).eps)
    return StabilityMargin(True, rho, period, float(kappa), float(kappa_max))
