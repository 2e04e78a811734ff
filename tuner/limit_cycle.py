"""The limit cycle of a relay on a first-order-plus-delay plant, in closed form and inverted.

A relay that switches to ``high`` when the output falls to ``y_up`` and to
``low`` when it rises to ``y_down``, on ``k e^{-delay s}/(tau s + 1)``, settles
after its first switch into a limit cycle whose half periods and extremes have
closed forms (:func:`fopdt_limit_cycle`). Conversely, the half periods and the
outputs at the switches determine ``tau`` and ``delay`` once ``k`` is known
(:func:`fopdt_from_limit_cycle`), and ``k`` follows from the cycle's averages:
over whole periods of a periodic steady state, ``mean(y) = k mean(u)`` for any
linear plant of static gain ``k`` (in deviations from rest). That is the exact
analysis of the relay experiment that :mod:`tuner.relay` uses to start its fit.
The relation holds for a sampled relay too: its switches happen at samples, and
the formulas only need the output at the switch instants, not the thresholds.

Berner, Hägglund and Åström ("Improved relay autotuning using normalized time
delay", ACC 2016) estimate the normalised time delay from an asymmetric relay's
half periods; this is the exact analysis of that limit cycle for a
first-order-plus-delay plant, hysteresis included.
"""

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["LagAndDelay", "LimitCycle", "fopdt_from_limit_cycle", "fopdt_limit_cycle"]


@dataclass(frozen=True)
class LagAndDelay:
    """The time constant and the delay of a first-order-plus-delay plant (s)."""

    tau: float
    delay: float


@dataclass(frozen=True)
class LimitCycle:
    """Half periods and output extremes of a relay limit cycle (see :func:`fopdt_limit_cycle`)."""

    high_time: float
    low_time: float
    y_max: float
    y_min: float


def _check_levels(k, high, low, y_up, y_down):
    if not (k * low < y_up <= y_down < k * high):
        raise ValueError(f"levels: the relay cannot oscillate: need k*low < y_up <= y_down < "
                         f"k*high (got k*low = {k * low!r}, y_up = {y_up!r}, y_down = "
                         f"{y_down!r}, k*high = {k * high!r})")


def fopdt_limit_cycle(k: float, tau: float, delay: float, high: float, low: float, y_up: float,
                      y_down: float) -> LimitCycle:
    """The relay's limit cycle on ``k e^{-delay s}/(tau s + 1)``, in closed form.

    The relay switches to ``high`` when the output falls to ``y_up`` and to
    ``low`` when it rises to ``y_down`` (``y_up = setpoint - eps``, ``y_down =
    setpoint + eps``; all in deviations from rest). After an up-switch the output
    keeps falling towards ``k*low`` for ``delay``, to ``y_min``, then rises
    towards ``k*high`` and reaches ``y_down`` after ``high_time``; the other half
    mirrors it::

        y_min     = k low + (y_up - k low) q,       q = e^{-delay/tau}
        high_time = delay + tau ln((k high - y_min)/(k high - y_down))
        y_max     = k high + (y_down - k high) q
        low_time  = delay + tau ln((y_max - k low)/(y_up - k low))

    Parameters
    ----------
    k, tau, delay : float
        The plant (``k > 0``, ``tau > 0``, ``delay >= 0``).
    high, low : float
        Relay levels.
    y_up, y_down : float
        Outputs at the up- and the down-switch.

    Returns
    -------
    LimitCycle

    Examples
    --------
    >>> lc = fopdt_limit_cycle(2.0, 1.5, 0.5, 1.3, -0.7, 0.9, 1.1)
    >>> round(lc.high_time, 6), round(lc.low_time, 6), round(lc.y_max, 6)
    (1.174687, 0.860682, 1.525203)
    """
    _check_levels(k, high, low, y_up, y_down)
    a, b = k * high, k * low
    q = math.exp(-delay / tau)
    y_min = b + (y_up - b) * q
    y_max = a + (y_down - a) * q
    return LimitCycle(high_time=delay + tau * math.log((a - y_min) / (a - y_down)),
                      low_time=delay + tau * math.log((y_max - b) / (y_up - b)),
                      y_max=y_max, y_min=y_min)


def fopdt_from_limit_cycle(high_time: float, low_time: float, high: float, low: float, y_up: float,
                           y_down: float, k: float) -> LagAndDelay | None:
    """The time constant and delay of the first-order-plus-delay plant with this relay
    limit cycle.

    The inverse of :func:`fopdt_limit_cycle` given the static gain ``k`` (from the
    cycle averages). Eliminating the delay from its two half periods leaves one
    equation for ``x = 1/tau``::

        (k high - y_down)(e^{high_time x} - 1) = (y_up - k low)(e^{low_time x} - 1)

    and then::

        e^{delay/tau} = ((k high - y_down) e^{high_time/tau} + y_up - k low)/(k (high - low))

    A cycle of such a plant with ``high_time != low_time`` has a positive root
    (the first one is taken); a symmetric cycle determines nothing (every ``tau``
    fits, or none).

    Returns
    -------
    LagAndDelay or None
        None when the equation has no positive root or the delay comes out
        negative (the cycle is not a first-order-plus-delay plant's).

    Examples
    --------
    >>> sol = fopdt_from_limit_cycle(1.174687, 0.860682, 1.3, -0.7, 0.9, 1.1, 2.0)
    >>> round(sol.tau, 4), round(sol.delay, 4)
    (1.5, 0.5)
    """
    from scipy.optimize import brentq

    _check_levels(k, high, low, y_up, y_down)
    c1, c2 = k * high - y_down, y_up - k * low
    longest = max(high_time, low_time)

    def g(x):  # the equation times e^{-longest x}, which keeps it finite
        base = math.exp(-longest * x)
        return (c1 * (math.exp((high_time - longest) * x) - base)
                - c2 * (math.exp((low_time - longest) * x) - base))

    xs = np.geomspace(1e-6 / longest, 700.0 / longest, 400)
    values = [g(x) for x in xs]
    roots = [i for i in range(len(xs) - 1) if (values[i] < 0) != (values[i + 1] < 0)]
    if not roots:
        return None
    x = brentq(g, xs[roots[0]], xs[roots[0] + 1], xtol=1e-15 / longest, rtol=1e-14)
    tau = 1.0 / x
    inv_q = (c1 * math.exp(high_time * x) + c2) / (k * (high - low))
    delay = tau * math.log(inv_q)
    if not delay > -1e-9 * tau:
        return None
    return LagAndDelay(tau, max(delay, 0.0))
