"""The comment header every export starts with: what it is, where it came from,
what it computes, how stable the loop is, and what the file guarantees.

Each renderer wraps these lines in its own comment syntax, so the C header, the
Python module and the ROS 2 parameters state the same facts in the same words.
"""

import json
import re
import textwrap
from collections.abc import Callable, Sequence
from typing import Any, TypeVar, cast

from tuner import __version__
from tuner.export.controller import Controller
from tuner.settings import START_NOTES

__all__ = ["header_lines", "literal", "wrap"]

_Function = TypeVar("_Function", bound=Callable[..., Any])

_INTEGRAL = {
    "simpson-paper": "the paper's composite Simpson over the whole error history, as an O(1) "
                     "running sum: odd steps close a Simpson panel, even steps add a trapezoid on "
                     "the last interval, with the paper's m = 2 quirk I_2 = 2h/3*e_1 + h/2*(e_1 + e_2)",
    "simpson": "composite Simpson over the whole error history, as an O(1) running sum: odd "
               "steps close a Simpson panel, even steps add a trapezoid on the last interval "
               "(I_2 = h/2*(e_1 + e_2), without the paper's m = 2 quirk)",
    "trapezoid": "composite trapezoid h*(e_1/2 + e_2 + ... + e_{m-1} + e_m/2)",
    "rectangle": "left Riemann sum h*(e_1 + ... + e_{m-1}) (e_m enters one step later)",
}
_DERIVATIVE = {
    "backward3": "3-point backward difference (e_{m-2} - 4e_{m-1} + 3e_m)/(2h)",
    "backward2": "2-point backward difference (e_m - e_{m-1})/h",
}
#: The derivative rules' start-up steps (a controller that starts at rest).
_DERIVATIVE_START = {"backward3": "(e_2 - e_1)/h at m = 2; 0 at m = 1",
                     "backward2": "0 at m = 1"}
_START = {
    "at-rest": START_NOTES["at-rest"] + "; the first step begins the rules' start-up steps",
    "running": START_NOTES["running"] + "; the state starts at zero and every step uses the "
               "rules' steady stencils",
}


#: The parameters and return type every export function shares, in numpydoc
#: (see :func:`documented`).
_SHARED_DOC = """Parameters
    ----------
    gains : mapping
        ``{"kp", "ki", "kd"}``.
    settings : SimulationSettings or mapping, optional
        The simulated loop (paper mode by default).
    provenance : Provenance, optional
        Where the gains came from (printed in the comment header).
    schedule : GainSchedule, optional
        Gains scheduled on the operating point (``gains`` then holds ``kp[0]``, ...; the
        step takes the operating point as its last argument). A schedule on a signal
        is the settings' (``schedule_signal``); the C and Python exports carry both.

    Returns
    -------
    str"""


def documented(func: _Function) -> _Function:
    """Put the exports' shared parameters and return type where ``func``'s
    docstring says ``{shared}`` (the line after it describes the returned text)."""
    func.__doc__ = cast(str, func.__doc__).replace("{shared}", _SHARED_DOC)  # every export has one
    return func


def python_constants(c, h_comment):
    """The first constants of a Python export: gains, step and rules."""
    s = c.settings
    if c.schedule is not None:
        gains = [f"SCHEDULE_SIGNAL = {c.schedule.signal!r}  # the gains follow it (tuner.schedule)"]
        gains += [f"{name} = {literal(value)}  # {note}"
                  for name, value, note in c.schedule_constants()]
    else:
        gains = [f"KP = {literal(c.kp)}  # proportional gain",
                 f"KI = {literal(c.ki)}  # integral gain",
                 f"KD = {literal(c.kd)}  # derivative gain"]
    return gains + [
            f"H = {literal(s.h)}  # controller step (s){h_comment}",
            f"INTEGRAL = {s.integral!r}",
            f"DERIVATIVE = {s.derivative!r}"]


def literal(x: float) -> str:
    """The shortest decimal that reads back as exactly the double ``x`` (``repr``)."""
    return repr(float(x))


def _words(s):
    """What the command and the output are called: the robot's wheel speed and distance,
    or a plant's input and output."""
    if s.is_robot:
        return {"command": "wheel-speed", "per": " rad/s", "output": " m"}
    return {"command": "command", "per": "", "output": ""}


def _limits(c):
    s = c.settings
    w = _words(s)
    if not c.has_saturation:
        out = [f"none: no {w['command']} limit (w_max not set), so no anti-windup"]
    else:
        out = [f"|w| <= w_max = {literal(s.w_max)}{w['per']}, saturation inside the step"]
        if c.anti_windup == "clamping":
            out.append("anti-windup clamping: while saturated with u*e > 0 the integral is held "
                       "at its previous value and the command recomputed")
        elif c.anti_windup == "back-calculation":
            if c.kb == 0.0:
                out.append("anti-windup back-calculation: inactive (ki = 0)")
            else:
                rule = ("tracking_time" if s.tracking_time is not None
                        else "Astrom's rule sqrt(Ti*Td), Ti for PI")
                out.append(f"anti-windup back-calculation: aw += kb*(w - u), kb = h/(Tt*ki) = "
                           f"{literal(c.kb)}, Tt = {c.tracking_time:.12g} s ({rule})")
        else:
            out.append("no anti-windup (anti_windup 'none'): the integral winds up while saturated")
    if c.dw_max is None:
        out.append("no slew limit (accel_max not set)")
    else:
        out.append(f"slew limit: the returned command changes by at most dw_max = accel_max*dt_kin "
                   f"= {literal(c.dw_max)}{_words(s)['per']} per step")
    return out


def _plant(c):
    s = c.settings
    paper = "paper mode: dt_kin = 2h" if s.dt_kin == 2 * s.h else ""
    if s.plant is None:
        out = [f"x_m = x_(m-1) + w_m*r*dt_kin with r = {literal(s.r)} m, "
               f"dt_kin = {literal(s.dt_kin)} s" + (f" ({paper})" if paper else "")]
    else:
        p = s.plant
        sampled = ("discrete, sample time" if not p.continuous
                   else "sampled by zero-order hold at")
        out = [f"plant {json.dumps(p.to_config())} ({sampled} dt_kin = {literal(s.dt_kin)} s; "
               f"one plant step per controller step{'; ' + paper if paper else ''})"]
    w = _words(s)
    if s.motor_tau > 0:
        where = "command and wheels" if s.is_robot else "command and plant input"
        out.append(f"first-order motor lag tau = {literal(s.motor_tau)} s between {where}")
    if s.disturbance != 0:
        what = "wheel-speed disturbance" if s.is_robot else "input (load) disturbance"
        out.append(f"{what} {literal(s.disturbance)}{w['per']} from "
                   f"t = {literal(s.disturbance_start)} s")
    if s.noise_std > 0:
        out.append(f"sensor noise std {literal(s.noise_std)}{w['output']} (seed {s.seed})")
    return out


def _decisions(c):
    rules = ("with their start-up steps" if c.settings.start == "at-rest"
             else "(a running start: steady stencils from the first step)")
    out = [f"Inside      the integral and derivative rules {rules}, the derivative "
           "filter, saturation and anti-windup: the simulator's controller."]
    if c.dw_max is not None:
        out.append("            The slew limit too: the simulator limits the command before the "
                   "motor sees it, so on the robot the firmware must (a motor driver with its own "
                   "ramp makes it redundant, not wrong). The value before the limit stays in the "
                   "state as w, which is what tuner simulate records as w.")
    out.append("Not inside  the motor lag (physics of the motor), disturbance and sensor noise "
               "(the world), and the plant itself.")
    return out


def header_lines(c: Controller, target: str, guarantee: Sequence[str],
                 notes: Sequence[str] | None = None, plant_in_file: bool = False) -> list[str]:
    """Header lines (no comment markers) for one export.

    Parameters
    ----------
    c : Controller
    target : str
        What the file is (``"C99 header"``, ...).
    guarantee : list of str
        The format's own guarantee sentences.
    notes : list of str, optional
        Closing notes; default: what is inside the exported step and what is not.
    plant_in_file : bool
        The export holds the plant too (the python-control closed loop).
    """
    s = c.settings
    on = ("minus the measurement (no derivative kick; the reference part is subtracted "
          "exactly as the simulator does)" if c.on_measurement else "the error")
    filt = (f"first-order filter Tf = {literal(s.derivative_filter)} s, "
            f"Df += alpha*(D - Df), alpha = h/(Tf + h) = {literal(c.alpha)}"
            if c.has_filter else "no filter")
    lines = [f"PID controller exported by tuner {__version__} as a {target} "
             "(generated: export again instead of editing).", ""]
    if c.provenance is not None:
        lines += ["Source"] + ["  " + x for x in c.provenance.describe()]
    else:
        lines += ["Source", "  gains and settings given directly (no results file, no config hash)"]
    lines += [
        "",
        *(_gain_lines(c)),
        *([f"Structure   u = kp*(b*r - y) + ki*I(r - y) + kd*D(c*r - y) + kff*r + kdff*d: "
           f"b = {literal(s.setpoint_weight)}, c = {literal(s.c_weight)}, "
           f"kff = {literal(s.feedforward)}, kdff = {literal(s.disturbance_feedforward)}"
           + (" (d the measured disturbance, an input of the step)" if c.takes_disturbance
              else "")] if c.structure_constants() else []),
        f"Step        h = {literal(s.h)} s: one step every h seconds, starting from the initial state",
        f"Start       {_START[cast(str, s.start)]}",  # start and integral: resolved by the settings
        f"Integral    {s.integral}: {_INTEGRAL[cast(str, s.integral)]}",
        f"Derivative  {s.derivative}: {_DERIVATIVE[s.derivative]}"
        + (f"; {_DERIVATIVE_START[s.derivative]}" if s.start == "at-rest" else "")
        + f"; of {on}; {filt}",
        "Limits      " + _limits(c)[0],
        *["            " + x for x in _limits(c)[1:]],
        "Stability   exact (tuner.stability), for the plant below:",
        *["            " + x for x in c.margin.describe()],
        "Plant       " + ("(in this file, and assumed by the margin)" if plant_in_file
                          else "(assumed by the margin and the tests; not in this file)"),
        *["            " + x for x in _plant(c)],
        "",
        *guarantee,
        "",
        *(_decisions(c) if notes is None else notes),
    ]
    return lines


def _gain_lines(c):
    """The header's Gains line: the triple, or the schedule's table and its law."""
    if c.schedule is None:
        return [f"Gains       kp = {literal(c.kp)}, ki = {literal(c.ki)}, kd = {literal(c.kd)}"]
    sch = c.schedule
    where = ("the step's last argument" if sch.signal == "operating_point" else
             "the set-point" if sch.signal == "reference" else "the measured output")
    out = [f"Gains       scheduled on the {sch.signal} sigma ({where}): at breakpoints "
           + ", ".join(literal(b) for b in sch.breakpoints) + " the gains are"]
    out += [f"            {name} = " + ", ".join(literal(v) for v in table)
            for name, table in (("kp", c.kp), ("ki", c.ki), ("kd", c.kd))]
    out.append("            interpolated linearly between breakpoints, held beyond the ends "
               "(tuner.schedule.interpolate); the integral term integrates ki(sigma)*e, so a "
               "change of ki does not move the command (bumpless); the stability below is the "
               "least stable frozen breakpoint's")
    return out


def wrap(lines: Sequence[str], width: int, prefix: str) -> list[str]:
    """Wrap header lines to ``width`` columns behind a comment ``prefix``.

    Continuation lines align under the text after a label (``"Gains       "``) or
    an indent, so the header reads as a table.
    """
    out = []
    for line in lines:
        if not line:
            out.append(prefix.rstrip())
            continue
        # a bullet, a 12-column label ("Not inside  "), or an indent
        label = re.match(r"^(\s*- |[^ ].{9}  |\s+)", line)
        hang = " " * (len(label.group(1)) if label else 2)
        out.extend(prefix + x for x in textwrap.wrap(line, width - len(prefix), subsequent_indent=hang,
                                                     break_on_hyphens=False, break_long_words=False))
    return out
