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
from typing import Any

from tuner.defaults import TRACK_HALF_WIDTH, WHEEL_RADIUS
from tuner.models.kinematics import follower_outputs, follower_rates
from tuner.network import Controller, Network
from tuner.nonlinear import NonlinearPlant, nonlinear_plant

__all__ = ["INPUTS", "OUTPUTS", "follower", "robot_plant"]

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
        The hand's path at the samples (:mod:`tuner.signals`).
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
