"""The paper's robot in the plane, following a hand: its plant and its two loops.

The plant is the full differential drive of :mod:`tuner.models.kinematics` (pose
``x, y, heading``; inputs the wheel speeds ``w_r, w_l`` and the hand's position
``hand_x, hand_y``). It measures where the hand is seen from the robot: ``ahead``
(along the heading) and its ``bearing``, and it also outputs its pose.

Two PID loops, tuned jointly (:func:`follower`): a distance loop sets the common wheel
speed from ``ahead`` (its set-point the following distance), a heading loop sets the
difference of the wheel speeds from the bearing (set-point 0), and the mixing goes to
the wheels, ``w_r = w + dw``, ``w_l = w - dw``, each within its speed limit.

With the hand on a straight line ahead of the robot, the heading loop sees exact zeros
and the network is the paper's 1-D loop bit for bit (paper settings: forward Euler at
the paper's kinematic step ``dt_kin = 2h``; see tests/test_network.py).
"""

import math
import os
from typing import Any

import numpy as np

from tuner.defaults import TRACK_HALF_WIDTH, WHEEL_RADIUS
from tuner.models.kinematics import follower_outputs, follower_rates
from tuner.network import Controller, Network
from tuner.nonlinear import NonlinearPlant, nonlinear_plant

__all__ = ["INPUTS", "OUTPUTS", "PATHS", "follower", "hand_path", "read_path", "robot_plant"]

#: The hand's paths :func:`hand_path` draws, and the file form (:func:`read_path`).
PATHS = ("line", "sidestep", "circle", "figure_eight", "csv")

#: The plant's inputs and outputs, by name.
INPUTS = ("w_r", "w_l", "hand_x", "hand_y")
OUTPUTS = ("ahead", "bearing", "x", "y", "heading")


def robot_plant(r: float = WHEEL_RADIUS, b: float = TRACK_HALF_WIDTH,
                x0: Any = (0.0, 0.0, 0.0)) -> NonlinearPlant:
    """The differential drive as a :class:`~tuner.nonlinear.NonlinearPlant`.

    Parameters
    ----------
    r : float
        Wheel radius (m), default the paper's 0.05.
    b : float
        Half the distance between the wheels (m); the paper gives none (default 0.1).
    x0 : sequence of 3 floats
        Initial pose ``(x, y, heading)``.

    Examples
    --------
    >>> plant = robot_plant()
    >>> plant.inputs, plant.outputs[:2]
    (('w_r', 'w_l', 'hand_x', 'hand_y'), ('ahead', 'bearing'))
    """
    for key, v in (("r", r), ("b", b)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{key}: expected a finite length > 0 (got {v!r})")
    return nonlinear_plant(follower_rates, follower_outputs, states=("x", "y", "heading"), inputs=INPUTS,
                           outputs=OUTPUTS, params=(float(r), float(b)), x0=x0)


def follower(hand_x: Any, hand_y: Any, *, distance: tuple = (0.0, 0.0, 0.0),
             heading: tuple = (0.0, 0.0, 0.0), follow: float = 0.0, w_max: float = math.inf,
             plant: NonlinearPlant | None = None, **network: Any) -> Network:
    """The two-loop follower as a :class:`~tuner.network.Network`.

    Parameters
    ----------
    hand_x, hand_y : float or array_like
        The hand's path at the samples (:func:`hand_path`, :func:`read_path`).
    distance, heading : (kp, ki, kd)
        The loops' gains.
    follow : float
        Following distance (m): the distance loop's set-point for ``ahead``.
    w_max : float
        Each wheel's speed limit (rad/s).
    plant : NonlinearPlant, optional
        Default :func:`robot_plant`.
    **network
        Settings of :class:`~tuner.network.Network` (``h``, ``horizon``, ``dt_kin``,
        ``integrator``, ``integral``, ...).
    """
    plant = robot_plant() if plant is None else plant
    loops = [
        Controller("distance", measures="ahead", setpoint=float(follow), action="direct",
                   drives={"w_r": 1.0, "w_l": 1.0}, kp=distance[0], ki=distance[1],
                   kd=distance[2]),
        Controller("heading", measures="bearing", setpoint=0.0, action="direct",
                   drives={"w_r": 1.0, "w_l": -1.0}, kp=heading[0], ki=heading[1],
                   kd=heading[2]),
    ]
    limits = {} if math.isinf(w_max) else {"w_r": w_max, "w_l": w_max}
    return Network(plant, loops, signals={"hand_x": hand_x, "hand_y": hand_y},
                   inputs={"hand_x": "hand_x", "hand_y": "hand_y"}, input_limits=limits,
                   **network)


def _positive(key, value, zero=False):
    ok = isinstance(value, (int, float)) and math.isfinite(value) and (
        value >= 0 if zero else value > 0)
    if not ok:
        raise ValueError(f"{key}: expected a finite number {'>= 0' if zero else '> 0'} "
                         f"(got {value!r})")
    return float(value)


def hand_path(kind: str, t: Any, *, start: float = 1.0, speed: float = 0.2,
              offset: float = 0.3, at: float = 3.0, radius: float = 0.8,
              period: float = 12.0) -> tuple:
    """The hand's position ``(hand_x, hand_y)`` at the times ``t``; it starts ``start``
    metres ahead of a robot at the origin facing +x.

    Parameters
    ----------
    kind : {"line", "sidestep", "circle", "figure_eight"}
        ``line``: straight ahead at ``speed``; ``sidestep``: the same, stepping
        ``offset`` to the left at time ``at``; ``circle``: a circle of ``radius`` once
        per ``period``, leaving along +x and turning left; ``figure_eight``: a
        figure-eight (a Gerono lemniscate) of half-width ``radius`` once per ``period``.
    t : array_like
        Sample times (s).

    Returns
    -------
    (ndarray, ndarray)

    Examples
    --------
    >>> x, y = hand_path("circle", [0.0, 3.0], start=1.0, radius=0.5, period=12.0)
    >>> [round(float(v), 6) for v in (x[1], y[1])]
    [1.5, 0.5]
    """
    t = np.asarray(t, dtype=float)
    start = float(start)
    if not math.isfinite(start):
        raise ValueError(f"start: expected a finite distance (got {start!r})")
    zero = np.zeros_like(t)
    if kind == "line":
        return start + _positive("speed", speed, zero=True) * t, zero
    if kind == "sidestep":
        x = start + _positive("speed", speed, zero=True) * t
        if not (isinstance(offset, (int, float)) and math.isfinite(offset)):
            raise ValueError(f"offset: expected a finite distance (got {offset!r})")
        return x, np.where(t >= _positive("at", at, zero=True), float(offset), 0.0)
    phase = 2.0 * np.pi * t / _positive("period", period)
    r = _positive("radius", radius)
    if kind == "circle":
        return start + r * np.sin(phase), r * (1.0 - np.cos(phase))
    if kind == "figure_eight":
        return start + r * np.sin(phase), 0.5 * r * np.sin(2.0 * phase)
    raise ValueError(f"kind: unknown path {kind!r}; expected one of {', '.join(PATHS)}")


def read_path(path: str | os.PathLike[str], t: Any) -> tuple:
    """A recorded hand path (a CSV of columns ``t,x,y``, checked as logs are) at the
    times ``t``, interpolated linearly; it must cover them.

    Raises
    ------
    tuner.errors.InputError
        One line naming the file and the problem.
    """
    from tuner.errors import InputError
    from tuner.logs import read_columns

    cols, _ = read_columns(path, ("t", "x", "y"), what="a hand path")
    tt = cols["t"]
    if tt.size < 2 or np.any(np.diff(tt) <= 0):
        raise InputError(f"{path}: column t: times must increase (at least two rows)")
    t = np.asarray(t, dtype=float)
    if t[0] < tt[0] or t[-1] > tt[-1]:
        raise InputError(f"{path}: the path covers t = {tt[0]:g} .. {tt[-1]:g} s; the run "
                         f"needs {t[0]:g} .. {t[-1]:g} s")
    return np.interp(t, tt, cols["x"]), np.interp(t, tt, cols["y"])

