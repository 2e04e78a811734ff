"""Differential-drive kinematics and its straight-line (1-D) reduction.

The paper's kinematic matrix (its eq. for [x', y', theta']) is

    x'     = r/2 * cos(theta) * (w_r + w_l)
    y'     = r/2 * sin(theta) * (w_r + w_l)
    theta' = r/(2b) * (w_r - w_l)

with wheel radius ``r`` and the paper's track-width parameter ``b`` as it enters
the matrix (so ``2b`` is the distance between the wheels). Both wheels at the
same speed ``w`` keep the heading, and the forward motion reduces to the paper's
1-D update ``x_m = x_{m-1} + r*w*dt``. Installed as ``tuner.models.kinematics``.
"""

import math

from numba import njit

__all__ = ["diff_drive_step", "straight_line_step"]


@njit(cache=True, inline="always")
def straight_line_step(x, w, r, dt):
    """One forward-Euler step of the 1-D reduction.

    Parameters
    ----------
    x : float
        Distance travelled so far (m).
    w : float
        Wheel angular speed, both wheels (rad/s).
    r : float
        Wheel radius (m).
    dt : float
        Kinematic time step (s).

    Returns
    -------
    float
        ``x + w*r*dt``, evaluated in the paper's order ``x + (w*r)*dt``.
    """
    return x + w * r * dt


@njit(cache=True)
def diff_drive_step(x, y, theta, w_r, w_l, r, b, dt):
    """One forward-Euler step of the full differential-drive model.

    Parameters
    ----------
    x, y, theta : float
        Pose: position (m) and heading from the x axis (rad).
    w_r, w_l : float
        Right and left wheel angular speeds (rad/s).
    r : float
        Wheel radius (m).
    b : float
        Track-width parameter of the paper's matrix (half the wheel separation, m).
    dt : float
        Kinematic time step (s).

    Returns
    -------
    tuple of float
        The new pose ``(x, y, theta)``.

    Notes
    -----
    The forward speed is formed as ``(0.5*r)*(w_r + w_l)``: with ``w_r == w_l == w``
    both factors are exact scalings by two, so the product rounds exactly like
    ``w*r`` and, at heading 0, the step equals :func:`straight_line_step` bit for bit.
    """
    v = (0.5 * r) * (w_r + w_l)
    omega = r / (2.0 * b) * (w_r - w_l)
    return (
        x + v * math.cos(theta) * dt,
        y + v * math.sin(theta) * dt,
        theta + omega * dt,
    )
