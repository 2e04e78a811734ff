"""``--format ros2``: the gains as ros2_control parameters for control_toolbox's generic PID.

The YAML configures ``pid_controller/PidController`` (ros2_controllers), whose
per-DOF ``gains.<dof>`` block holds control_toolbox's PID parameters (PidROS, the
names of ROS 2 Jazzy and Kilted): ``p``, ``i``, ``d``, ``i_clamp_max``/``i_clamp_min``,
``u_clamp_max``/``u_clamp_min``, ``saturation``, ``antiwindup_strategy``
(``none``, ``back_calculation``, ``conditional_integration``),
``tracking_time_constant``, ``error_deadband`` and the legacy ``antiwindup`` flag.

The generic PID is not tuner's controller: the comment header lists what differs,
so nobody expects tuner's metrics or stability margin to carry over unchanged.
"""

import math
import sys
from collections.abc import Mapping
from typing import Any

from tuner.export.controller import controller
from tuner.export.results import Provenance
from tuner.schedule import GainSchedule
from tuner.settings import SimulationSettings
from tuner.export.header import documented, header_lines, literal, wrap

__all__ = ["ANTIWINDUP_STRATEGIES", "ros2_parameters"]

#: tuner's anti-windup -> control_toolbox's ``antiwindup_strategy``.
ANTIWINDUP_STRATEGIES = {"none": "none", "clamping": "conditional_integration",
                         "back-calculation": "back_calculation"}

#: control_toolbox's default ``error_deadband`` (machine epsilon): no deadband to speak of.
_EPS = sys.float_info.epsilon

_GUARANTEE = [
    "Guarantee   Only the numbers: p, i, d are tuner's kp, ki, kd, the output clamp is w_max "
    "and the strategy the closest of control_toolbox's. The controller is NOT tuner's, so "
    "tuner's simulation, metrics and the stability margin above (which is tuner's controller's) "
    "do not carry over exactly; see below.",
]


def _differences(c):
    s = c.settings
    out = ["What control_toolbox's PID does not share with tuner's controller:"]
    out.append(f"  - integral: control_toolbox adds i*dt*e after computing the command (a left "
               f"Riemann sum, tuner's 'rectangle'); tuner uses {s.integral!r}"
               + (", the paper's composite Simpson with its odd/even alternation and the m = 2 "
                  "quirk" if s.integral == "simpson-paper" else
                  ", composite Simpson with its odd/even alternation" if s.integral == "simpson"
                  else ""))
    out.append(f"  - derivative: control_toolbox differentiates the error by (e - e_last)/dt with "
               f"e_last = 0 at the start (a kick of e_1/dt at the first step); tuner uses "
               f"{s.derivative!r}" + (", the 3-point backward difference with its own m = 1, 2 "
                                      "start-up" if s.derivative == "backward3" else
                                      ", which is 0 at the first step"))
    if c.on_measurement:
        out.append("  - derivative on measurement: tuner differentiates minus the measurement; "
                   "control_toolbox's compute_command(error, dt) differentiates the error (pass "
                   "error_dot yourself to match)")
    if c.has_filter:
        out.append(f"  - derivative filter: tuner filters D by Df += alpha*(D - Df), Tf = "
                   f"{literal(s.derivative_filter)} s; control_toolbox's PID has no filter")
    if c.anti_windup == "clamping":
        out.append("  - anti-windup: tuner's clamping holds the integral and recomputes the "
                   "command within the saturated step; conditional_integration skips adding the "
                   "current error for the next step")
    elif c.anti_windup == "back-calculation":
        out.append("  - anti-windup: the same back-calculation (i_term += dt/Tt*(w - u)), applied "
                   "to control_toolbox's integral, not tuner's rule")
    if c.structure_constants():
        st = c.settings
        out.append(f"  - 2-DOF and feedforward: tuner's u = kp*(b*r - y) + kd*D(c*r - y) + kff*r "
                   f"+ kdff*d with b = {literal(st.setpoint_weight)}, c = {literal(st.c_weight)}, "
                   f"kff = {literal(st.feedforward)}, kdff = {literal(st.disturbance_feedforward)}; "
                   "control_toolbox's compute_command(error, dt) acts on the error only: add "
                   "kp*(b - 1)*r, the derivative weight and the feedforward terms yourself, or "
                   "export C or Python, which carry them")
    if c.dw_max is not None:
        out.append(f"  - slew limit: tuner limits the command change to {literal(c.dw_max)} "
                   "rad/s per step; control_toolbox's PID has none (use a rate limiter)")
    out.append(f"  - timing: run the controller manager at update_rate = 1/h = {1.0 / s.h:.6g} Hz; "
               "control_toolbox uses the measured dt, tuner a fixed h")
    return out


def _num(x):
    if math.isinf(x):
        return ".inf" if x > 0 else "-.inf"
    return literal(x)


def render(c):
    """The ROS 2 parameter YAML of a :class:`~tuner.export.controller.Controller`."""
    if c.schedule is not None:
        raise ValueError("gains: control_toolbox's PID has fixed gains, so a gain schedule has no "
                         "ROS 2 parameter form; export it as C or Python (which carry the table)")
    s = c.settings
    rate = 1.0 / s.h
    head = header_lines(c, "ros2_control parameter file", _GUARANTEE, notes=_differences(c))
    w_max = s.w_max if c.has_saturation else math.inf
    strategy = ANTIWINDUP_STRATEGIES[c.anti_windup]
    tt = c.tracking_time
    lines = ["# tuner_pid.yaml", "#"] + wrap(head, 100, "# ") + [
        "",
        "controller_manager:",
        "  ros__parameters:",
        f"    update_rate: {round(rate)}  # Hz, 1/h"
        + ("" if abs(rate - round(rate)) < 1e-9 * rate else f" (1/h = {rate:.12g} is not whole)"),
        "    follower_pid:",
        "      type: pid_controller/PidController",
        "",
        "follower_pid:",
        "  ros__parameters:",
        "    dof_names: [follower]  # rename to your joint or axis",
        "    command_interface: velocity  # the wheel speed w",
        "    reference_and_state_interfaces: [position]  # the distance x and its reference",
        "    gains:",
        "      follower:",
        f"        p: {_num(c.kp)}",
        f"        i: {_num(c.ki)}",
        f"        d: {_num(c.kd)}",
        "        i_clamp_max: .inf  # tuner has no integral clamp",
        "        i_clamp_min: -.inf",
        f"        u_clamp_max: {_num(w_max)}  # w_max" + ("" if c.has_saturation else " (not set)"),
        f"        u_clamp_min: {_num(-w_max)}",
        f"        saturation: {'true' if c.has_saturation else 'false'}",
        f"        antiwindup_strategy: {strategy}  # tuner: {c.anti_windup}",
        f"        tracking_time_constant: {_num(tt) if tt is not None else '0.0'}"
        + ("  # Tt (s)" if tt is not None else "  # used by back_calculation only"),
        f"        error_deadband: {literal(_EPS)}  # control_toolbox's default; tuner has none",
        "        antiwindup: false  # legacy flag (Jazzy); the strategy above decides",
        "",
    ]
    return "\n".join(lines)


@documented
def ros2_parameters(gains: Mapping[str, float],
                    settings: SimulationSettings | Mapping[str, Any] | None = None, *,
                    provenance: Provenance | None = None,
                    schedule: GainSchedule | None = None) -> str:
    """The gains as a ros2_control parameter YAML for control_toolbox's PID.

    {shared}
        The YAML text (comments name what the generic PID does differently).

    Examples
    --------
    >>> import yaml
    >>> doc = yaml.safe_load(ros2_parameters({"kp": 10.8, "ki": 17.7, "kd": 3.2}, {"w_max": 15.0}))
    >>> doc["follower_pid"]["ros__parameters"]["gains"]["follower"]["u_clamp_max"]
    15.0
    """
    return render(controller(gains, settings, provenance, schedule))
