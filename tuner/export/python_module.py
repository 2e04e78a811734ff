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

from tuner.export.controller import controller
from tuner.export.header import header_lines, literal, wrap

__all__ = ["python_source"]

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
    out = [f"KP = {literal(c.kp)}  # proportional gain",
           f"KI = {literal(c.ki)}  # integral gain",
           f"KD = {literal(c.kd)}  # derivative gain",
           f"H = {literal(s.h)}  # controller step (s): call the step every H seconds",
           f"INTEGRAL = {s.integral!r}",
           f"DERIVATIVE = {s.derivative!r}",
           f"DERIVATIVE_ON_MEASUREMENT = {c.on_measurement!r}  # True: use step_rm",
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


def _state_fields(c):
    fields = ["e1", "e2", "s"]
    fields += ["r1", "r2"] if c.on_measurement else []
    fields += ["df"] if c.has_filter else []
    fields += ["aw"] if c.anti_windup != "none" else []
    fields += ["i_prev"] if c.anti_windup == "clamping" else []
    fields += ["w_out"] if c.dw_max is not None else []
    return fields + ["w"]


def _step(c):
    if c.on_measurement:
        out = ["    def step_rm(self, reference, measurement):",
               '        """One step: reference and measured distance -> command. The derivative',
               "        acts on minus the measurement (the reference's stencil is subtracted from",
               '        the error\'s, as tuner\'s simulator does)."""',
               "        reference = float(reference)",
               "        e = reference - measurement"]
    else:
        out = ["    def step(self, error):",
               '        """One step: the error e_m = reference - measurement -> the command."""',
               "        e = float(error)"]
    out += ["        k = STENCIL[self.m - 1]",
            "        s = self.s + k[0] * e + k[1] * self.e1 + k[2] * self.e2",
            "        integ = s + k[3] * e + k[4] * self.e1 + k[5] * self.e2",
            "        deriv = k[6] * e + k[7] * self.e1 + k[8] * self.e2"]
    if c.on_measurement:
        out.append("        deriv = deriv - (k[6] * reference + k[7] * self.r1 + k[8] * self.r2)")
    if c.has_filter:
        out += ["        deriv = self.df + ALPHA * (deriv - self.df)",
                "        self.df = deriv"]
    if c.has_saturation:
        integral = "(integ + self.aw)" if c.anti_windup != "none" else "integ"
        out += [f"        u = KP * e + KI * {integral} + KD * deriv",
                "        w = min(max(u, -W_MAX), W_MAX)"]
        if c.anti_windup == "clamping":
            out += ["        if w != u and u * e > 0.0:",
                    "            # clamping: hold the effective integral where it was",
                    "            self.aw -= integ - self.i_prev",
                    "            u = KP * e + KI * (integ + self.aw) + KD * deriv",
                    "            w = min(max(u, -W_MAX), W_MAX)",
                    "        self.i_prev = integ"]
        elif c.anti_windup == "back-calculation":
            out.append("        self.aw += KB * (w - u)")
    else:
        out.append("        w = KP * e + KI * integ + KD * deriv")
    out += ["        self.s = s",
            "        self.e2 = self.e1",
            "        self.e1 = e"]
    if c.on_measurement:
        out += ["        self.r2 = self.r1",
                "        self.r1 = reference"]
    out += ["        self.m = FIRST_PERIODIC if self.m == STENCIL_ROWS else self.m + 1",
            "        self.w = w"]
    if c.dw_max is not None:
        out += ["        w = min(max(w, self.w_out - DW_MAX), self.w_out + DW_MAX)",
                "        self.w_out = w"]
    out.append("        return w")
    return out


def render(c):
    """The Python module text of a :class:`~tuner.export.controller.Controller`."""
    step = "step_rm(reference, measurement)" if c.on_measurement else "step(error)"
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
    lines += [f"        self.{f} = 0.0" for f in _state_fields(c)]
    lines += [""] + _step(c) + [""]
    return "\n".join(lines)


def python_source(gains, settings=None, *, provenance=None):
    """The controller as a dependency-free Python module.

    Parameters
    ----------
    gains : mapping
        ``{"kp", "ki", "kd"}``.
    settings : SimulationSettings or mapping, optional
        The simulated loop (paper mode by default).
    provenance : Provenance, optional
        Where the gains came from (printed in the comment header).

    Returns
    -------
    str
        The module's source.

    Examples
    --------
    >>> namespace = {}
    >>> exec(python_source({"kp": 10.8, "ki": 17.7, "kd": 3.2}), namespace)
    >>> namespace["PID"]().step(1.0)   # m = 1: kp*e only
    10.8
    """
    return render(controller(gains, settings, provenance))
