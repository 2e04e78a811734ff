"""``--format c``: the controller as one self-contained C99 header.

The header holds the gains, step, rules and limits as ``TUNER_PID_*`` macros, the
stencil rows as a constant table, the state as ``tuner_pid``, and two functions
(``static inline``, so any number of translation units may include it):

    void   tuner_pid_init(tuner_pid *c);
    double tuner_pid_step(tuner_pid *c, double error);            derivative of the error
    double tuner_pid_step_rm(tuner_pid *c, double reference,
                             double measurement);                 derivative on measurement

Only one of the two step functions exists, per ``derivative_on``. No allocation,
no library calls at all (the clips are comparisons), C99 and C++ compatible, so
an Arduino sketch (compiled as C++) can include it. Numbers are written as the
shortest decimal that reads back as the same double (``repr``).
"""

import re
from collections.abc import Mapping
from typing import Any

from tuner.export.controller import controller, render_statements
from tuner.export.results import Provenance
from tuner.schedule import GainSchedule
from tuner.settings import SimulationSettings
from tuner.export.header import documented, header_lines, literal, wrap

__all__ = ["C_STATEMENTS", "c_define", "c_expression", "c_number", "c_source"]

_GUARANTEE = [
    "Guarantee   Called once per sample inside the plant above (x += w*r*dt_kin), the step "
    "returns tuner simulate's command w to 1e-12 relative from the first sample on (start-up "
    "steps m = 1, 2 included; relative to max |w|, or to the size of the derivative terms where "
    "w is a small difference of them, since the simulator may fuse multiply-adds): tests/test_export.py compiles this format with "
    "cc -std=c99 -Wall -Wextra -Werror -pedantic, runs it in that loop and compares.",
    "Needs       IEEE-754 64-bit double (on AVR boards such as the Uno, double is 32-bit: the "
    "controller runs but its numbers differ from the simulation by ~1e-7 relative), a compiler "
    "that rounds decimal literals correctly (GCC, Clang and MSVC do) and no -ffast-math; fused "
    "multiply-adds change only the last bits.",
]


#: How C spells the neutral statements of :func:`~tuner.export.controller.render_statements`
#: that every exported step uses (the PID adds its stencil row and row counter).
C_STATEMENTS = {"const": "const double {0} = {1};", "var": "double {0} = {1};",
                "declare": "double {0};", "set": "{0} = {1};", "add": "{0} += {1};",
                "sub": "{0} -= {1};", "if": "if ({0}) {{", "end": "}", "comment": "/* {0} */",
                "return": "return {0};"}
#: How C spells the statements of :meth:`Controller.step_statements`.
_C = {**C_STATEMENTS, "row": "const double *k = tuner_pid_stencil[c->m - 1];",
      "advance": "c->m = c->m == TUNER_PID_STENCIL_ROWS ? TUNER_PID_FIRST_PERIODIC : c->m + 1;"}


def c_expression(x: str, prefix: str = "TUNER_PID_", state: str = "c") -> str:
    """A neutral expression in C: ``.x`` is the field ``state->x``, ``$NAME`` the macro
    ``prefix + NAME``, ``clip`` the header's clip and ``and`` ``&&``."""
    x = re.sub(r"(?<![\w.])\.([A-Za-z_]\w*)", rf"{state}->\1", x)
    x = re.sub(r"\$(\w+)", rf"{prefix}\1", x)
    return x.replace("clip(", "tuner_pid_clip_(").replace(" and ", " && ")


def c_number(x: float) -> str:
    """The exact literal of ``x`` for a macro (a negative one in parentheses)."""
    text = literal(x)
    return f"({text})" if text.startswith("-") else text


def c_define(name: str, value: str, comment: str, prefix: str = "TUNER_PID_") -> str:
    """``#define prefix+NAME value  /* comment */``, names aligned."""
    return f"#define {prefix}{name:<25} {value}  /* {comment} */"


def _defines(c):
    s = c.settings
    if c.schedule is not None:
        gains = [c_define("SCHEDULE_SIGNAL", f'"{c.schedule.signal}"', "the gains follow it")]
        gains += [c_define(name, c_number(value), note)
                  for name, value, note in c.schedule_constants()]
    else:
        gains = [c_define("KP", c_number(c.kp), "proportional gain"),
                 c_define("KI", c_number(c.ki), "integral gain"),
                 c_define("KD", c_number(c.kd), "derivative gain")]
    out = [
        *gains,
        c_define("H", c_number(s.h), "controller step (s): call the step every H seconds"),
        c_define("INTEGRAL", f'"{s.integral}"', "integral rule"),
        c_define("DERIVATIVE", f'"{s.derivative}"', "derivative rule"),
        c_define("DERIVATIVE_ON_MEASUREMENT", int(c.on_measurement), "derivative of -y"),
        c_define("TAKES_REFERENCE", int(c.takes_reference),
                f"1: use tuner_pid_step_rm(c, {', '.join(c.step_arguments())})"
                if c.takes_reference else
                f"0: use tuner_pid_step(c, {', '.join(c.step_arguments())})"),
        c_define("TAKES_DISTURBANCE", int(c.takes_disturbance),
                "1: tuner_pid_step_rm also takes the measured disturbance"),
        *[c_define(name, c_number(value), note) for name, value, note in c.structure_constants()],
        c_define("HAS_FILTER", int(c.has_filter), "first-order derivative filter"),
        c_define("DERIVATIVE_FILTER", c_number(s.derivative_filter), "filter time constant Tf (s)"),
    ]
    if c.has_filter:
        out.append(c_define("ALPHA", c_number(c.alpha), "filter coefficient h/(Tf + h)"))
    out += [
        c_define("HAS_SATURATION", int(c.has_saturation), "wheel-speed limit inside the step"),
        c_define("ANTI_WINDUP", f'"{c.anti_windup}"', "anti-windup in effect"),
    ]
    if c.has_saturation:
        out.append(c_define("W_MAX", c_number(s.w_max), "wheel-speed limit (rad/s)"))
    if c.anti_windup == "back-calculation":
        out.append(c_define("KB", c_number(c.kb), "back-calculation gain h/(Tt*ki)"))
    out.append(c_define("HAS_SLEW_LIMIT", int(c.dw_max is not None), "command slew limit"))
    if c.dw_max is not None:
        out.append(c_define("DW_MAX", c_number(c.dw_max), "largest command change per step (rad/s)"))
    out += [
        c_define("STENCIL_ROWS", len(c.rows), "rows of tuner_pid_stencil (steps m = 1 ..)"),
        c_define("FIRST_PERIODIC", c.first_periodic, "row the steps wrap back to"),
    ]
    return out


def _table(c):
    out = ["/* Stencil row of step m: s0 s1 s2 (running sum S), i0 i1 i2 (integral), d0 d1 d2",
           " * (derivative), applied to (e_m, e_(m-1), e_(m-2)); after the last row the steps",
           f" * continue at row {c.first_periodic} (tuner.numerics.stencil_table). */",
           "static const double tuner_pid_stencil[TUNER_PID_STENCIL_ROWS][9] = {"]
    for m, row in enumerate(c.rows, start=1):
        out.append("    {" + ", ".join(literal(v) for v in row) + "},  /* " + c.row_steps(m) + " */")
    out.append("};")
    return out


def _struct(c):
    out = ["typedef struct {",
           "    int m;          /* stencil row of the next step, 1 .. TUNER_PID_STENCIL_ROWS */",
           "    double e1, e2;  /* the errors of the two previous steps, e_(m-1) and e_(m-2) */",
           "    double s;       /* running sum S of the integral rule (Simpson prefix sum) */"]
    if c.schedule is not None:
        out.append("    double q1, q2;  /* ki*e of the two previous steps (the scheduled integral) */")
    if "r1" in c.state_fields():
        out.append("    double r1, r2;  /* the references of the two previous steps */")
    if c.has_filter:
        out.append("    double df;      /* filtered derivative */")
    if c.anti_windup != "none":
        out.append("    double aw;      /* anti-windup correction added to the integral */")
    if c.anti_windup == "clamping":
        out.append("    double i_prev;  /* integral of the previous step */")
    if c.dw_max is not None:
        out.append("    double w_out;   /* last command returned (after the slew limit) */")
    out += ["    double w;       /* last command before the slew limit: tuner simulate's w */",
            "} tuner_pid;"]
    return out


def _init(c):
    return (["/* The state before the first sample. */",
             "static inline void tuner_pid_init(tuner_pid *c)",
             "{",
             "    c->m = 1;"]
            + [f"    c->{f} = 0.0;" for f in c.state_fields()]
            + ["}"])


def _step(c):
    if c.takes_reference:
        args = ", ".join(f"double {a}" for a in c.step_arguments())
        out = ["/* One controller step: the reference and the measured distance (and the measured",
               " * disturbance, where it is fed forward) -> the command, with the set-point weights,",
               " * feedforward and derivative input of the header. */",
               f"static inline double tuner_pid_step_rm(tuner_pid *c, {args})",
               "{",
               "    const double e = reference - measurement;"]
    else:
        args = ", ".join(f"double {a}" for a in c.step_arguments())
        out = ["/* One controller step: the error e_m = reference - measurement -> the command.",
               " * (With derivative on measurement tuner_pid_step_rm replaces it.) */",
               f"static inline double tuner_pid_step(tuner_pid *c, {args})",
               "{",
               "    const double e = error;"]
    return out + render_statements(c.step_statements(), _C, c_expression, "    ") + ["}"]


def render(c):
    """The C header text of a :class:`~tuner.export.controller.Controller`."""
    head = wrap(header_lines(c, "C99 header", _GUARANTEE), 100, " * ")
    lines = ["/* tuner_pid.h", " *"] + head + [" */",
             "#ifndef TUNER_PID_INCLUDED",
             "#define TUNER_PID_INCLUDED",
             "",
             *_defines(c),
             "",
             *_table(c),
             "",
             *_struct(c),
             ""]
    if c.has_saturation or c.dw_max is not None or c.schedule is not None:
        lines += ["/* lo <= v <= hi by comparisons: no libm, the simulator's min(max(v, lo), hi) */",
                  "static inline double tuner_pid_clip_(double v, double lo, double hi)",
                  "{",
                  "    return v < lo ? lo : (v > hi ? hi : v);",
                  "}",
                  ""]
    lines += _init(c) + [""] + _step(c) + ["", "#endif /* TUNER_PID_INCLUDED */", ""]
    return "\n".join(lines)


@documented
def c_source(gains: Mapping[str, float],
             settings: SimulationSettings | Mapping[str, Any] | None = None, *,
             provenance: Provenance | None = None,
             schedule: GainSchedule | None = None) -> str:
    """The controller as a self-contained C99 header.

    {shared}
        The header's text.

    Examples
    --------
    >>> text = c_source({"kp": 10.8, "ki": 17.7, "kd": 3.2})
    >>> "double tuner_pid_step(tuner_pid *c, double error)" in text
    True
    """
    return render(controller(gains, settings, provenance, schedule))
