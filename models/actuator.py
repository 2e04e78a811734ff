"""Wheel actuator effects: speed saturation, acceleration limit, first-order lag.

All are off by default in the simulator; each is a pure function of floats so the
closed-loop kernels can call it once per step. Installed as ``tuner.models.actuator``
(numba keys its disk cache on this file's content: a cache written when the package
was the top-level ``models`` would not load).
"""

import math

from numba import njit

__all__ = ["lag_coefficient", "lag_step", "rate_limit", "saturate"]


@njit(cache=True, inline="always")
def saturate(w, w_max):
    """Clip a wheel speed command to ``[-w_max, w_max]`` (rad/s)."""
    return min(max(w, -w_max), w_max)


@njit(cache=True, inline="always")
def rate_limit(w, w_prev, dw_max):
    """Limit the change of wheel speed per step to ``dw_max`` (rad/s per step).

    ``dw_max`` is the acceleration limit times the kinematic step.
    """
    return min(max(w, w_prev - dw_max), w_prev + dw_max)


@njit(cache=True)
def lag_coefficient(tau, dt):
    """Exact zero-order-hold coefficient of a first-order lag.

    Returns ``1 - exp(-dt/tau)``; ``tau == 0`` (no lag) gives 1.
    """
    if tau <= 0.0:
        return 1.0
    return -math.expm1(-dt / tau)


@njit(cache=True, inline="always")
def lag_step(w_actual, w_command, beta):
    """Advance a first-order motor lag by one step with coefficient ``beta``.

    ``beta`` comes from :func:`lag_coefficient`. With ``beta == 1`` the result is the
    command up to one rounding, so callers skip this step when there is no lag.
    """
    return w_actual + beta * (w_command - w_actual)
