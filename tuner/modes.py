"""The critical mode of a periodic loop, seen one controller step at a time.

The Simpson rules make the loop 2-periodic, so stability is decided on the
monodromy matrix, which maps the state over a whole period. Its eigenvalue is
the mode's growth over ``p`` steps, and it hides what the error does from one
step to the next: an error that changes sign at every step (per-step factor -1,
a sample-rate oscillation at the Nyquist frequency ``pi/h``) has monodromy
eigenvalue ``(-1)**2 = +1`` over a period of two, the same as a mode that does
not oscillate at all. :class:`StepMode` is the per-step view.
"""

import cmath
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["NYQUIST_TOL", "StepMode", "mode_fields"]

#: A mode whose phase per step is within this of pi (rad) is at the Nyquist frequency.
NYQUIST_TOL = 1e-9


@dataclass(frozen=True)
class StepMode:
    """A mode's factor per controller step and its frequency.

    Attributes
    ----------
    factor : complex
        Per-step factor: the geometric mean of the error ratios ``e_{m+1}/e_m``
        over one period, i.e. the ``p``-th root of the monodromy eigenvalue whose
        direction the ratios point to. Its modulus is the growth per step, its
        phase the angle the mode turns per step (imaginary part >= 0 when the
        eigenvalue's is).
    h : float or None
        Controller step (s); ``None`` when unknown (no frequency in rad/s, Hz).

    Examples
    --------
    >>> mode = StepMode.from_period(1.0 + 0j, (-0.5 + 0j, -2.0 + 0j), h=0.01)
    >>> mode.factor, mode.nyquist, round(mode.frequency_hz, 9)
    ((-1+0j), True, 50.0)
    """

    factor: complex
    h: float | None = None

    @classmethod
    def from_period(cls, eigenvalue, ratios, h=None):
        """The per-step mode of a monodromy ``eigenvalue`` and its per-step ``ratios``.

        Parameters
        ----------
        eigenvalue : complex
            Eigenvalue of the monodromy matrix (one period of ``len(ratios)`` steps).
        ratios : sequence of complex
            ``e_{m+1}/e_m`` along the mode for each step of the period; they
            multiply to ``eigenvalue``.
        h : float, optional
            Controller step (s).

        Returns
        -------
        StepMode or None
            ``None`` when the period has more than one step and the ratios are
            unknown (a mode that does not reach the error), since the
            eigenvalue alone does not say which ``p``-th root the steps take.
        """
        lam = complex(eigenvalue)
        period = len(ratios)
        if period == 1:
            factor = lam
        else:
            r = np.asarray(ratios, dtype=complex)
            if period == 0 or not np.all(np.isfinite(r)) or np.any(r == 0):
                return None
            heading = np.mean(r / np.abs(r))  # mean direction of the per-step turns
            size = abs(lam) ** (1.0 / period)
            roots = [size * cmath.exp(1j * (cmath.phase(lam) + 2 * math.pi * k) / period)
                     for k in range(period)]
            factor = max(roots, key=lambda c: (c.conjugate() * heading).real)
        # a real factor (the sample-rate mode) should read -1, not -1+1.2e-16j
        if abs(factor.imag) <= 1e-12 * abs(factor):
            factor = complex(factor.real, 0.0)
        return cls(factor, h)

    @property
    def growth(self):
        """``|factor|``: growth of the error per controller step (1 on the boundary)."""
        return abs(self.factor)

    @property
    def angle(self):
        """Phase turned per controller step (rad, in ``[0, pi]``)."""
        return abs(cmath.phase(self.factor))

    @property
    def nyquist(self):
        """True for the sample-rate mode: the error changes sign at every step."""
        return math.pi - self.angle <= NYQUIST_TOL

    @property
    def frequency(self):
        """``angle / h``: the mode's angular frequency (rad/s), ``None`` without ``h``."""
        return None if self.h is None else self.angle / self.h

    @property
    def frequency_hz(self):
        """The mode's frequency (Hz), ``None`` without ``h``."""
        return None if self.h is None else self.angle / (2 * math.pi * self.h)

    def to_dict(self):
        """Plain dict for JSON: ``factor`` as ``[re, im]`` and the frequency in every unit."""
        return {
            "factor": [self.factor.real, self.factor.imag],
            "rad_per_step": self.angle,
            "rad_per_s": self.frequency,
            "hz": self.frequency_hz,
            "nyquist": self.nyquist,
        }


def mode_fields(mode: StepMode | None) -> dict[str, Any]:
    """The JSON keys ``per_step_factor`` and ``mode_frequency`` of a mode (or of ``None``).

    Examples
    --------
    >>> mode_fields(StepMode(-1 + 0j, h=0.01))["mode_frequency"]["nyquist"]
    True
    >>> mode_fields(None)
    {'per_step_factor': None, 'mode_frequency': None}
    """
    if mode is None:
        return {"per_step_factor": None, "mode_frequency": None}
    d = mode.to_dict()
    return {"per_step_factor": d.pop("factor"), "mode_frequency": d}
