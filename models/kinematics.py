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

import numpy as np
from numba import njit

__all__ = ["bearing", "diff_drive_rates", "diff_drive_step", "follower_outputs", "follower_rates",
           "hand_in_robot_frame", "straight_line_step"]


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
    The rates are :func:`diff_drive_rates`; at heading 0 with equal wheel speeds the
    step equals :func:`straight_line_step` bit for bit.
    """
    vx, vy, omega = diff_drive_rates(theta, w_r, w_l, r, b)
    return (x + vx * dt, y + vy * dt, theta + omega * dt)


@njit(cache=True)
def diff_drive_rates(theta, w_r, w_l, r, b):
    """The paper's kinematic matrix: the pose's rates of change.

    Parameters
    ----------
    theta : float
        Heading from the x axis (rad).
    w_r, w_l : float
        Right and left wheel angular speeds (rad/s).
    r, b : float
        Wheel radius and the track-width parameter (half the wheel separation), m.

    Returns
    -------
    tuple of float
        ``(x', y', theta')``.

    Notes
    -----
    The forward speed is ``(0.5*r)*(w_r + w_l)``: with ``w_r == w_l == w`` both factors
    are exact scalings by two, so it rounds exactly like ``w*r``, and at heading 0 an
    Euler step ``x + x'*dt`` equals :func:`straight_line_step` bit for bit.

    Examples
    --------
    >>> diff_drive_rates(0.0, 10.0, 10.0, 0.05, 0.1)
    (0.5, 0.0, 0.0)
    """
    v = (0.5 * r) * (w_r + w_l)
    omega = r / (2.0 * b) * (w_r - w_l)
    return v * math.cos(theta), v * math.sin(theta), omega


@njit(cache=True)
def hand_in_robot_frame(x, y, theta, hx, hy):
    """Where the hand is seen from the robot: ``(ahead, left)`` along and across its
    heading (m).

    At heading 0 with the hand on the x axis, ``ahead`` is ``hx - x`` exactly (the
    paper's error ``R - x``): ``cos(0) = 1`` and ``sin(0) = 0`` scale and add exactly.

    Examples
    --------
    >>> hand_in_robot_frame(0.0, 0.0, 0.0, 1.0, 0.0)
    (1.0, 0.0)
    """
    dx = hx - x
    dy = hy - y
    c = math.cos(theta)
    s = math.sin(theta)
    return c * dx + s * dy, -s * dx + c * dy


@njit(cache=True)
def bearing(ahead, left):
    """The hand's angle off the robot's axis (rad), ahead of it or behind it: ``atan(left/ahead)``.

    A hand behind the robot is seen off its rear axis, so that the robot reversing onto
    the hand turns toward it, and a hand straight behind (the 1-D loop's overshoot) has
    bearing 0 rather than pi. 0 at the hand itself.

    Examples
    --------
    >>> round(bearing(1.0, 1.0), 6), round(bearing(-1.0, 1.0), 6)
    (0.785398, -0.785398)
    """
    s = -1.0 if ahead < 0.0 else 1.0
    return math.atan2(s * left, abs(ahead))


@njit(cache=True)
def follower_rates(t, x, u, p):
    """The follower's state equation ``f(t, x, u, p)`` on arrays: pose
    ``x = (x, y, heading)``, inputs ``u = (w_r, w_l, hand_x, hand_y)``, ``p = (r, b)``."""
    vx, vy, omega = diff_drive_rates(x[2], u[0], u[1], p[0], p[1])
    return np.array([vx, vy, omega])


@njit(cache=True)
def follower_outputs(t, x, u, p):
    """The follower's outputs ``(ahead, bearing, x, y, heading)``: where it sees the hand
    at ``(u[2], u[3])``, and its pose."""
    ahead, left = hand_in_robot_frame(x[0], x[1], x[2], u[2], u[3])
    return np.array([ahead, bearing(ahead, left), x[0], x[1], x[2]])
