"""Plant models for the follower robot.

A leaf package: plain numba-compatible functions of floats, never importing
``tuner``. Every function here is ``numba.njit``-compiled so that the closed-loop
kernels in ``tuner.simulator`` can call (and inline) it, and it stays callable from
ordinary Python for tests and scripts.
"""

from .actuator import lag_coefficient, lag_step, rate_limit, saturate
from .kinematics import (bearing, diff_drive_rates, diff_drive_step, follower_outputs,
                         follower_rates, hand_in_robot_frame, straight_line_step)

__all__ = [
    "bearing",
    "diff_drive_rates",
    "diff_drive_step",
    "follower_outputs",
    "follower_rates",
    "hand_in_robot_frame",
    "lag_coefficient",
    "lag_step",
    "rate_limit",
    "saturate",
    "straight_line_step",
]
