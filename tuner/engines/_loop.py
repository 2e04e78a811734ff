"""The linear loop as transfer functions in ``q = z^{-1}``, for frequency-domain engines.

At controller step ``m`` the simulator computes ``e_m = ref - x_{m-1}``, the
command ``w_m`` and then ``x_m = x_{m-1} + g*w_a,m`` with ``g = r*dt_kin`` and
``w_a`` the command after the optional first-order motor lag
``w_a,m = w_a,m-1 + beta*(w_m - w_a,m-1)``. From ``w`` to the fed-back sample
``x_{m-1}`` the plant is therefore

    P(z) = g*beta*q / ((1 - q)*(1 - (1 - beta)*q)),    q = z^{-1},

which is ``g/(z - 1)`` without lag: the integrator and the one-step delay of
the loop. The controller is ``C = kp + ki*I(z) + kd*D(z)`` with ``I`` and ``D``
read off the steady-state rows (``m >= STEADY_FROM``) of
:func:`tuner.numerics.stencil_table`, so the frequency response uses the same
coefficients as the simulator. A period-2 (Simpson) integral rule has no
transfer function; it is replaced by the trapezoid rule, which it matches to
second order in ``h`` (the engines verify their answers with the real rule in
the time domain). Saturation, rate limits, noise and the start-up rows are not
part of this linear, time-invariant model.
"""

from dataclasses import dataclass

import numpy as np

from tuner.numerics import PERIOD, STEADY_FROM, filter_coefficient, stencil_table
from models.actuator import lag_coefficient

__all__ = []  # private to the engines


@dataclass(frozen=True)
class _LoopModel:
    """Plant and controller basis of one setting as polynomials in ``q``.

    Polynomials are coefficient arrays in ascending powers of ``q = z^{-1}``.
    ``basis[i]`` is the ``(num, den)`` of the controller term multiplying gain
    ``_GAINS[i]`` (1, ``I(z)``, ``D(z)``).
    """

    h: float
    g: float
    plant: tuple
    basis: tuple
    integral_rule: str
    approximated: bool

    def response(self, omega):
        """Frequency responses at ``omega`` (rad/s).

        Returns
        -------
        p : ndarray, complex, shape (n,)
            Plant ``P(e^{j omega h})``.
        b : ndarray, complex, shape (3, n)
            Controller basis: ``C = b.T @ (kp, ki, kd)``.
        """
        q = np.exp(-1j * np.asarray(omega, dtype=float) * self.h)
        p = _ratio(self.plant, q)
        b = np.array([_ratio(nd, q) for nd in self.basis])
        return p, b

    def characteristic(self, gains):
        """Closed-loop characteristic polynomial in ``z`` (highest power first).

        Terms with a zero gain are left out, so that their poles (the integral's
        ``z = 1``, the derivative filter's) do not appear as spurious roots.
        """
        terms = [(float(gain), nd) for gain, nd in zip(gains, self.basis) if gain != 0]
        den_c = np.array([1.0])
        for _, (_, den) in terms:
            den_c = _pmul(den_c, den)
        num_c = np.array([0.0])
        for j, (gain, (num, _)) in enumerate(terms):
            part = gain * np.asarray(num, dtype=float)
            for k, (_, (_, den)) in enumerate(terms):
                if k != j:
                    part = _pmul(part, den)
            num_c = _padd(num_c, part)
        # 1 + P*C = 0  <=>  den_p*den_c + num_p*num_c = 0 (polynomials in q)
        poly = _padd(_pmul(self.plant[1], den_c), _pmul(self.plant[0], num_c))
        poly = np.trim_zeros(poly, "b")
        # sum_k c_k q^k times z^n = sum_k c_k z^(n-k): np.roots order already
        return poly

    def poles(self, gains):
        """Closed-loop poles of the linear, time-invariant design model."""
        poly = self.characteristic(gains)
        return np.roots(poly) if len(poly) > 1 else np.array([])

    def spectral_radius(self, gains):
        """Largest closed-loop pole modulus (< 1 means stable)."""
        poles = self.poles(gains)
        return float(np.max(np.abs(poles))) if poles.size else 0.0


def _pmul(a, b):
    return np.convolve(np.asarray(a, dtype=float), np.asarray(b, dtype=float))


def _padd(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    out = np.zeros(max(len(a), len(b)))
    out[:len(a)] += a
    out[:len(b)] += b
    return out


def _ratio(num_den, q):
    num, den = num_den
    # ascending powers of q: np.polyval wants the highest power first
    return np.polyval(np.asarray(num, dtype=float)[::-1], q) / np.polyval(
        np.asarray(den, dtype=float)[::-1], q)


def _loop_model(settings):
    """The :class:`_LoopModel` of one :class:`~tuner.settings.SimulationSettings`."""
    h = float(settings.h)
    g = float(settings.r) * float(settings.dt_kin)
    beta = lag_coefficient(settings.motor_tau, settings.dt_kin)
    plant = (np.array([0.0, g * beta]), _pmul([1.0, -1.0], [1.0, -(1.0 - beta)]))
    approximated = PERIOD.get(settings.integral, 1) != 1
    rule = "trapezoid" if approximated else settings.integral
    row = stencil_table(rule, settings.derivative, STEADY_FROM, h)[STEADY_FROM]
    s, i, d = row[0:3], row[3:6], row[6:9]
    # I = S + i.e with S*(1 - q) = s.e, over the common denominator (1 - q)
    integral = (_padd(s, _pmul(i, [1.0, -1.0])), np.array([1.0, -1.0]))
    alpha = filter_coefficient(settings.derivative_filter, h)
    derivative = (alpha * d, np.array([1.0, -(1.0 - alpha)]) if alpha != 1.0 else np.array([1.0]))
    basis = ((np.array([1.0]), np.array([1.0])), integral, derivative)
    return _LoopModel(h=h, g=g, plant=plant, basis=basis, integral_rule=rule,
                      approximated=approximated)


def _frequency_grid(h, n):
    """``n`` log-spaced frequencies (rad/s) from ``1e-4*pi/h`` to the Nyquist ``pi/h``."""
    nyquist = np.pi / h
    return np.logspace(np.log10(1e-4 * nyquist), np.log10(nyquist), n)
