"""``--format python``: the controller as a dependency-free Python module.

The module has the gains, step, rules and limits as constants, the stencil rows
as a tuple, and one class::

    pid = PID()
    w = pid.step(error)                      # derivative of the error
    w = pid.step_rm(reference, measurement)  # derivative on measurement

(only the step that matches ``derivative_on`` exists), with the same arithmetic in
the same order as the C header and tuner's simulator. No imports, no f-strings,
no dataclasses, no annotations: it runs on CPython and on MicroPython.
"""

import re
from collections.abc import Mapping
from typing import Any

from tuner.export.controller import controller, render_statements
from tuner.export.results import Provenance
from tuner.schedule import GainSchedule
from tuner.settings import SimulationSettings
from tuner.export.header import documented, header_lines, literal, python_constants, wrap

__all__ = ["PYTHON_STATEMENTS", "python_expression", "python_source"]

_GUARANTEE = [
    "Guarantee   Called once per sample inside the plant above (x += w*r*dt_kin), the step "
    "returns tuner simulate's command w to 1e-12 relative from the first sample on (start-up "
    "steps m = 1, 2 included; relative to max |w|, or to the size of the derivative terms where "
    "w is a small difference of them, since the simulator may fuse multiply-adds): tests/test_export.py runs this format in that loop and compares.",
    "Needs       64-bit floats: CPython, or a MicroPython built with double-precision floats "
    "(MICROPY_FLOAT_IMPL_DOUBLE); most MicroPython ports use 32-bit floats, where the "
    "controller runs but differs from the simulation by ~1e-7 relative.",
]


def _constants(c):
    s = c.settings
    out = python_constants(c, ": call the step every H seconds") + [
        f"DERIVATIVE_ON_MEASUREMENT = {c.on_measurement!r}",
        f"TAKES_REFERENCE = {c.takes_reference!r}  # True: use step_rm({', '.join(c.step_arguments())})"
        if c.takes_reference else
        f"TAKES_REFERENCE = False  # use step({', '.join(c.step_arguments())})",
        f"TAKES_DISTURBANCE = {c.takes_disturbance!r}  # step_rm also takes the measured disturbance",
        *[f"{name} = {literal(value)}  # {note}" for name, value, note in c.structure_constants()],
        f"DERIVATIVE_FILTER = {literal(s.derivative_filter)}  # filter time constant Tf (s)"]
    if c.has_filter:
        out.append(f"ALPHA = {literal(c.alpha)}  # filter coefficient h/(Tf + h)")
    out.append(f"ANTI_WINDUP = {c.anti_windup!r}")
    out.append(f"W_MAX = {literal(s.w_max) if c.has_saturation else None}"
               "  # wheel-speed limit (rad/s)")
    if c.anti_windup == "back-calculation":
        out.append(f"KB = {literal(c.kb)}  # back-calculation gain h/(Tt*ki)")
    out.append(f"DW_MAX = {literal(c.dw_max) if c.dw_max is not None else None}"
               "  # largest command change per step (rad/s)")
    out += ["",
            "# Stencil row of step m: s0 s1 s2 (running sum S), i0 i1 i2 (integral), d0 d1 d2",
            "# (derivative), applied to (e_m, e_(m-1), e_(m-2)); after the last row the steps",
            "# continue at row FIRST_PERIODIC (tuner.numerics.stencil_table).",
            "STENCIL = ("]
    for m, row in enumerate(c.rows, start=1):
        out.append("    (" + ", ".join(literal(v) for v in row) + "),  # " + c.row_steps(m))
    out += [")",
            f"STENCIL_ROWS = {len(c.rows)}",
            f"FIRST_PERIODIC = {c.first_periodic}"]
    return out


#: How Python spells the neutral statements of
#: :func:`~tuner.export.controller.render_statements` that every exported step uses.
PYTHON_STATEMENTS = {"const": "{0} = {1}", "var": "{0} = {1}", "declare": None,
                     "set": "{0} = {1}", "add": "{0} += {1}", "sub": "{0} -= {1}",
                     "if": "if {0}:", "end": None, "comment": "# {0}", "return": "return {0}"}
#: How Python spells the statements of :meth:`Controller.step_statements`.
_PYTHON = {**PYTHON_STATEMENTS, "row": "k = STENCIL[self.m - 1]",
           "advance": "self.m = FIRST_PERIODIC if self.m == STENCIL_ROWS else self.m + 1"}


def python_expression(x: str) -> str:
    """A neutral expression in Python: ``.x`` is ``self.x``, ``$NAME`` the module
    constant ``NAME``, ``clip(v, lo, hi)`` ``min(max(v, lo), hi)``."""
    x = re.sub(r"(?<![\w.])\.([A-Za-z_]\w*)", r"self.\1", x)
    x = re.sub(r"\$(\w+)", r"\1", x)
    return re.sub(r"clip\(([^,()]+), ([^,()]+), ([^,()]+)\)", r"min(max(\1, \2), \3)", x)


def _step(c):
    if c.takes_reference:
        args = ", ".join(c.step_arguments())
        out = [f"    def step_rm(self, {args}):",
               '        """One step: reference and measured distance (and the measured',
               "        disturbance, where it is fed forward) -> command, with the set-point",
               '        weights, feedforward and derivative input of the header."""',
               "        reference = float(reference)",
               "        e = reference - measurement"]
    else:
        out = [f"    def step(self, {', '.join(c.step_arguments())}):",
               '        """One step: the error e_m = reference - measurement -> the command."""',
               "        e = float(error)"]
    return out + render_statements(c.step_statements(), _PYTHON, python_expression, " " * 8)


def render(c):
    """The Python module text of a :class:`~tuner.export.controller.Controller`."""
    step = (f"step_rm({', '.join(c.step_arguments())})" if c.takes_reference
            else f"step({', '.join(c.step_arguments())})")
    lines = ["# tuner_pid.py", "#"] + wrap(header_lines(c, "Python module", _GUARANTEE), 100, "# ")
    lines += ["", f'"""tuner\'s PID controller: PID().{step} once every H seconds."""', "",
              '__all__ = ["PID"]', ""]
    lines += _constants(c)
    lines += ["", "",
              "class PID:",
              f'    """tuner\'s controller with its state; call {step} once every H seconds."""',
              "",
              "    def __init__(self):",
              "        self.reset()",
              "",
              "    def reset(self):",
              '        """The state before the first sample."""',
              "        self.m = 1  # stencil row of the next step"]
    lines += [f"        self.{f} = 0.0" for f in c.state_fields()]
    lines += [""] + _step(c) + [""]
    return "\n".join(lines)


@documented
def python_source(gains: Mapping[str, float],
                  settings: SimulationSettings | Mapping[str, Any] | None = None, *,
                  provenance: Provenance | None = None,
                  schedule: GainSchedule | None = None) -> str:
    """The controller as a dependency-free Python module.

    {shared}
        The module's source.

    Examples
    --------
    >>> namespace = {}
    >>> exec(python_source({"kp": 10.8, "ki": 17.7, "kd": 3.2}), namespace)
    >>> namespace["PID"]().step(1.0)   # m = 1: kp*e only
    10.8
    """
    return render(controller(gains, settings, provenance, schedule))
