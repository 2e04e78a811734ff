"""The controller exactly as tuner simulates it: the one description every export renders.

:func:`controller` reads a gain triple and :class:`~tuner.settings.SimulationSettings`
and returns a :class:`Controller`: the gains, the stencil rows of the integral and
derivative rules (start-up rows and one period, as :func:`tuner.numerics.stencil_table`
builds them), the filter coefficient, the saturation, anti-windup and slew limits,
and the stability margin. The renderers (C, Python, ROS 2) only format it, so
every format states the same numbers.

One controller step, in the simulator's order of operations (``_control`` in
:mod:`tuner.simulator`), with ``k`` the stencil row of step ``m`` and ``e1, e2``
the two previous errors::

    S'    = S + k0*e + k1*e1 + k2*e2                    running sum
    I     = S' + k3*e + k4*e1 + k5*e2                   integral
    D     = k6*e + k7*e1 + k8*e2                        derivative of the error
    D     = D - (k6*ref + k7*ref1 + k8*ref2)            on measurement: of -y
    D     = Df + alpha*(D - Df); Df = D                 filter (Tf > 0)
    u     = kp*e + ki*(I + aw) + kd*D                   aw only with w_max
    w     = clip(u, w_max); anti-windup (clamping or back-calculation)
    w_out = clip(w, w_prev - dw_max, w_prev + dw_max)   slew limit (accel_max)

Rows repeat with the rule's period from ``tuner.numerics.STEADY_FROM`` on, so the
state holds a row index that wraps instead of a step counter that would overflow.
"""

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from tuner._checks import check_number
from tuner.export.margin import StabilityMargin, stability_margin
from tuner.export.results import Provenance
from tuner.numerics import PERIOD, STEADY_FROM, filter_coefficient, stencil_table
from tuner.settings import SimulationSettings, make_settings
from tuner.simulator import back_calculation_gains
from tuner.defaults import GAINS, STRUCTURE_PARAMETERS
from tuner.schedule import GainSchedule, parameter_name, segments

__all__ = ["Controller", "controller", "export_settings", "gain_values", "render_statements"]


@dataclass(frozen=True)
class Controller:
    """Everything an export needs to reproduce tuner's controller step.

    Attributes
    ----------
    kp, ki, kd : float
        Gains.
    settings : SimulationSettings
        The simulated loop (controller rules and the plant the margin assumes).
    rows : tuple of tuple of float
        Stencil rows ``(s0, s1, s2, i0, i1, i2, d0, d1, d2)`` of steps ``m = 1 ..
        len(rows)``; after the last row the steps continue at row ``first_periodic``.
    first_periodic : int
        Step ``m`` (1-based row) the rows wrap back to.
    alpha : float
        Derivative filter coefficient ``h/(Tf + h)`` (used only when ``has_filter``).
    kb : float
        Back-calculation gain ``h/(Tt*ki)`` of the simulator (0 unless back-calculation).
    dw_max : float or None
        Largest change of the applied command per controller step (``accel_max*dt_kin``).
    margin : StabilityMargin
        Of the loop; under a gain schedule the smallest over the frozen breakpoints.
    provenance : Provenance or None
    schedule : GainSchedule or None
        The gains' schedule (:mod:`tuner.schedule`); ``kp``, ``ki``, ``kd`` are then
        tuples, one value per breakpoint.
    """

    kp: float
    ki: float
    kd: float
    settings: SimulationSettings
    rows: tuple
    first_periodic: int
    alpha: float
    kb: float
    dw_max: float | None
    margin: StabilityMargin
    provenance: Provenance | None = None
    schedule: GainSchedule | None = None

    @property
    def h(self):
        """Controller step (s)."""
        return self.settings.h

    @property
    def has_filter(self):
        return self.settings.derivative_filter > 0

    @property
    def has_saturation(self):
        return self.settings.w_max is not None

    @property
    def on_measurement(self):
        """Derivative of minus the measurement instead of the error."""
        return self.settings.derivative_on == "measurement"

    @property
    def weights_derivative(self):
        """The derivative's set-point weight ``c`` other than 1 (with the error's derivative)."""
        return not self.on_measurement and self.settings.derivative_weight != 1

    @property
    def takes_reference(self):
        """The step takes the reference and the measurement (derivative on the
        measurement, set-point weights, reference feedforward, a schedule on a signal),
        not the error."""
        return (self.on_measurement or self.settings.two_degrees
                or (self.schedule is not None and self.schedule.runtime))

    @property
    def takes_disturbance(self):
        """The step also takes the measured disturbance (its feedforward)."""
        return self.settings.disturbance_feedforward != 0

    @property
    def anti_windup(self):
        """The anti-windup in effect: ``"none"`` without ``w_max``."""
        return self.settings.anti_windup if self.has_saturation else "none"

    @property
    def tracking_time(self):
        """Back-calculation time constant ``Tt`` in effect (s), or None."""
        if self.anti_windup != "back-calculation" or self.kb == 0.0:
            return None
        if self.schedule is not None:  # kb = h/Tt: the integral carries ki
            return self.settings.tracking_time
        return self.h / (self.kb * self.ki)

    def step_arguments(self):
        """The exported step's inputs besides the state: ``("error",)``, or
        ``("reference", "measurement")`` and ``"disturbance"`` where it is fed forward;
        and ``"operating_point"`` last for gains scheduled on it."""
        point = (("operating_point",) if self.schedule is not None
                 and self.schedule.signal == "operating_point" else ())
        if not self.takes_reference:
            return ("error",) + point
        return (("reference", "measurement") + (("disturbance",) if self.takes_disturbance
                                                else ()) + point)

    def schedule_constants(self):
        """``(NAME, value, comment)`` of the schedule: breakpoints ``BP_i``, segment widths
        ``BW_i`` and the gains ``KP_i``, ``KI_i``, ``KD_i`` at each breakpoint."""
        if self.schedule is None:
            return []
        bp, width = segments(self.schedule.breakpoints)
        out = [(f"BP_{i}", float(v), f"breakpoint {i} of the {self.schedule.signal}")
               for i, v in enumerate(bp)]
        out += [(f"BW_{i}", float(v), f"BP_{i + 1} - BP_{i}") for i, v in enumerate(width)]
        for name, table in (("KP", self.kp), ("KI", self.ki), ("KD", self.kd)):
            out += [(f"{name}_{i}", float(v), f"{name.lower()} at BP_{i}")
                    for i, v in enumerate(table)]
        return out

    def structure_constants(self):
        """``(NAME, value, comment)`` of the 2-DOF weights and feedforward gains the step
        uses (none for the one-degree-of-freedom PID)."""
        s = self.settings
        out = []
        if s.setpoint_weight != 1:
            out.append(("NB", 1.0 - s.setpoint_weight,
                        f"1 - b, b = {s.setpoint_weight!r}: kp*(b*r - y) = kp*(e - NB*r)"))
        if self.weights_derivative:
            out.append(("CW", 1.0 - s.derivative_weight,
                        f"1 - c, c = {s.derivative_weight!r}: D(c*r - y) = D(e) - CW*D(r)"))
        if s.feedforward != 0:
            out.append(("KFF", float(s.feedforward), "reference feedforward: + KFF*r"))
        if self.takes_disturbance:
            out.append(("KDFF", float(s.disturbance_feedforward),
                        "measured-disturbance feedforward: + KDFF*d"))
        return out

    def row_steps(self, m):
        """Which steps row ``m`` serves, as text: ``"m = 3, 5, 7, ..."``."""
        if m < self.first_periodic:
            return f"m = {m}"
        p = len(self.rows) - self.first_periodic + 1
        return f"m = {m}, {m + p}, {m + 2 * p}, ..."

    def next_row(self, m):
        """The stencil row (1-based) of the step after a step with row ``m``."""
        return self.first_periodic if m == len(self.rows) else m + 1

    def state_fields(self):
        """The controller's state besides the row counter ``m``, in declaration order
        (every field starts at 0)."""
        fields = ["e1", "e2", "s"] + (["q1", "q2"] if self.schedule is not None else [])
        fields += ["r1", "r2"] if self.on_measurement or self.weights_derivative else []
        fields += ["df"] if self.has_filter else []
        fields += ["aw"] if self.anti_windup != "none" else []
        fields += ["i_prev"] if self.anti_windup == "clamping" else []
        fields += ["w_out"] if self.dw_max is not None else []
        return fields + ["w"]

    def step_statements(self):
        """The body of one controller step, in the simulator's order of operations.

        One description for every export that renders code (C, Python): a list of
        ``(kind, *args)`` statements in a neutral notation that each renders in its
        own language. In expressions ``.x`` is the state field ``x``, ``$NAME`` the
        constant ``NAME``, ``clip(v, lo, hi)`` is ``min(max(v, lo), hi)`` and ``and``
        the logical and. The locals ``e`` (the error) and, where the step takes them
        (:attr:`takes_reference`, :attr:`takes_disturbance`), ``reference`` and
        ``disturbance`` exist before the first statement.

        Kinds: ``("row",)`` the stencil row ``k`` of step ``m``; ``("const", name,
        expr)`` and ``("var", name, expr)`` a new local (read-only or not);
        ``("declare", names)`` locals assigned later; ``("set", target, expr)``,
        ``("add", target, expr)``, ``("sub", target, expr)``; ``("if", cond, body)``;
        ``("comment", text)``; ``("advance",)`` the row counter to the next step's
        row; ``("return", expr)``.
        """
        out = [("row",)]
        gain = {"kp": "$KP", "ki": "$KI * ", "kd": "$KD"}
        q = ("e", ".e1", ".e2")
        if self.schedule is not None:
            # the gains at the signal, and the integral of ki*e (tuner.schedule)
            out += self._interpolation()
            out.append(("const", "q", "ki * e"))
            gain, q = {"kp": "kp", "ki": "", "kd": "kd"}, ("q", ".q1", ".q2")
        out += [("const", "s", f".s + k[0] * {q[0]} + k[1] * {q[1]} + k[2] * {q[2]}"),
                ("const", "integ", f"s + k[3] * {q[0]} + k[4] * {q[1]} + k[5] * {q[2]}"),
                ("var", "deriv", "k[6] * e + k[7] * .e1 + k[8] * .e2"),
                ("declare", ("u", "w") if self.has_saturation else ("w",))]
        kp, ki, kd = gain["kp"], gain["ki"], gain["kd"]
        # the 2-DOF terms the step has are the constants it defines
        constants = {name for name, _, _ in self.structure_constants()}
        if self.on_measurement:
            out.append(("set", "deriv", "deriv - (k[6] * reference + k[7] * .r1 + k[8] * .r2)"))
        elif "CW" in constants:
            # D(c r - y) = D(e) - (1 - c) D(r), as the simulator computes it
            out.append(("set", "deriv",
                        "deriv - $CW * (k[6] * reference + k[7] * .r1 + k[8] * .r2)"))
        error = "e"
        if "NB" in constants:
            out.append(("const", "ep", "e - $NB * reference"))  # b r - y = e - (1 - b) r
            error = "ep"
        forward = [term for name, term in (("KFF", "$KFF * reference"),
                                           ("KDFF", "$KDFF * disturbance")) if name in constants]
        ff = ""
        if forward:
            out.append(("const", "ff", " + ".join(forward)))
            ff = " + ff"
        if self.has_filter:
            out += [("set", "deriv", ".df + $ALPHA * (deriv - .df)"), ("set", ".df", "deriv")]
        if self.has_saturation:
            integral = "(integ + .aw)" if self.anti_windup != "none" else "integ"
            command = "clip(u, -$W_MAX, $W_MAX)"
            out += [("set", "u", f"{kp} * {error} + {ki}{integral} + {kd} * deriv{ff}"),
                    ("set", "w", command)]
            if self.anti_windup == "clamping":
                out += [("if", "w != u and u * e > 0.0", [
                            ("comment", "clamping: hold the effective integral where it was"),
                            ("sub", ".aw", "integ - .i_prev"),
                            ("set", "u",
                             f"{kp} * {error} + {ki}(integ + .aw) + {kd} * deriv{ff}"),
                            ("set", "w", command)]),
                        ("set", ".i_prev", "integ")]
            elif self.anti_windup == "back-calculation":
                out.append(("add", ".aw", "$KB * (w - u)"))
        else:
            out.append(("set", "w", f"{kp} * {error} + {ki}integ + {kd} * deriv{ff}"))
        out += [("set", ".s", "s"), ("set", ".e2", ".e1"), ("set", ".e1", "e")]
        if self.schedule is not None:
            out += [("set", ".q2", ".q1"), ("set", ".q1", "q")]
        if self.on_measurement or self.weights_derivative:
            out += [("set", ".r2", ".r1"), ("set", ".r1", "reference")]
        out += [("advance",), ("set", ".w", "w")]
        if self.dw_max is not None:
            out += [("set", "w", "clip(w, .w_out - $DW_MAX, .w_out + $DW_MAX)"),
                    ("set", ".w_out", "w")]
        return out + [("return", "w")]


    def _interpolation(self):
        """Statements of the gains at the signal ``sigma``: the hats of
        :func:`tuner.schedule.interpolate`, in the simulator's order of operations."""
        signal = {"reference": "reference", "measurement": "reference - e",
                  "operating_point": "operating_point"}[self.schedule.signal]
        n = self.schedule.size
        out = [("const", "sigma", signal), ("var", "kp", "0.0"), ("var", "ki", "0.0"),
               ("var", "kd", "0.0")]
        for i in range(n):
            rise = None if i == 0 else f"(sigma - $BP_{i - 1}) / $BW_{i - 1}"
            fall = None if i == n - 1 else f"($BP_{i + 1} - sigma) / $BW_{i}"
            hat = f"hat{i}"
            out.append(("var", hat, rise or fall))
            if rise and fall:
                out.append(("if", f"{fall} < {hat}", [("set", hat, fall)]))
            out += [("set", hat, f"clip({hat}, 0.0, 1.0)"),
                    ("add", "kp", f"$KP_{i} * {hat}"), ("add", "ki", f"$KI_{i} * {hat}"),
                    ("add", "kd", f"$KD_{i} * {hat}")]
        return out


def gain_values(gains: Mapping[str, float]) -> list[float]:
    """``[kp, ki, kd]`` of a gains mapping, checked: exactly the keys of
    :data:`tuner.defaults.GAINS`, finite numbers."""
    if not isinstance(gains, Mapping):
        raise TypeError(f"gains: must be a mapping with keys {', '.join(GAINS)} "
                        f"(got {type(gains).__name__})")
    unknown = sorted(set(gains) - set(GAINS))
    if unknown:
        if unknown[0] in STRUCTURE_PARAMETERS:
            raise ValueError(f"gains: {unknown[0]} is a structure parameter; this export takes "
                             f"{', '.join(GAINS)} (the C and Python exports carry "
                             f"{', '.join(STRUCTURE_PARAMETERS)})")
        raise ValueError(f"gains: unknown key {unknown[0]!r}; expected {', '.join(GAINS)}")
    missing = [g for g in GAINS if g not in gains]
    if missing:
        raise ValueError(f"gains: missing {', '.join(missing)}")
    out = []
    for g in GAINS:
        out.append(float(check_number(g, gains[g])))
    return out


def export_settings(settings: SimulationSettings | Mapping[str, Any] | None) -> SimulationSettings:
    """The :class:`~tuner.settings.SimulationSettings` an export is made for: settings,
    a mapping of them, or ``None`` (paper mode)."""
    if settings is None or isinstance(settings, SimulationSettings):
        return make_settings(settings)
    if isinstance(settings, Mapping):
        return make_settings(**settings)
    raise TypeError(f"settings: must be SimulationSettings, a mapping of settings or None "
                    f"(got {type(settings).__name__})")


def _schedule_of(s, schedule):
    """The controller's schedule: a signal's from the settings, or the one given."""
    if s.scheduled:
        own = GainSchedule(s.schedule_signal, s.schedule_breakpoints)
        if schedule is not None and (schedule.signal, schedule.breakpoints) != (
                own.signal, own.breakpoints):
            raise ValueError("schedule: differs from the settings' schedule_signal and "
                             "schedule_breakpoints; give it once")
        return own
    if schedule is not None and schedule.runtime:
        raise ValueError(f"schedule: on the {schedule.signal} the settings carry it "
                         "(schedule_signal, schedule_breakpoints)")
    return schedule


def _table_values(gains, schedule):
    """``(kp, ki, kd)`` tables of a gains mapping with every ``kp[i]``, ``ki[i]``, ``kd[i]``."""
    names = schedule.parameter_names
    unknown = sorted(set(gains) - set(names))
    if unknown:
        raise ValueError(f"gains: unknown key {unknown[0]!r} under a gain schedule; expected "
                         f"{', '.join(names)}")
    missing = [g for g in names if g not in gains]
    if missing:
        raise ValueError(f"gains: missing {', '.join(missing)}")
    return tuple(tuple(float(check_number(parameter_name(g, i), gains[parameter_name(g, i)]))
                       for i in range(schedule.size)) for g in GAINS)


def controller(gains: Mapping[str, float],
               settings: SimulationSettings | Mapping[str, Any] | None = None,
               provenance: Provenance | None = None,
               schedule: GainSchedule | None = None) -> Controller:
    """The exportable description of tuner's controller for one gain triple.

    Parameters
    ----------
    gains : mapping
        ``{"kp": ..., "ki": ..., "kd": ...}``; under a gain schedule every gain at every
        breakpoint, ``{"kp[0]": ..., ...}``.
    settings : SimulationSettings or mapping, optional
        The simulated loop; paper mode by default. A mapping is read by
        :func:`~tuner.settings.make_settings` (unknown names raise).
    provenance : Provenance, optional
        Where the gains came from (a results file).
    schedule : GainSchedule, optional
        Gains scheduled on the operating point (the step then takes it as its last
        argument); a schedule on a signal is the settings' (``schedule_signal``).

    Returns
    -------
    Controller

    Examples
    --------
    >>> c = controller({"kp": 10.8, "ki": 17.7, "kd": 3.2})
    >>> len(c.rows), c.first_periodic, c.next_row(4)   # m = 1, 2, then Simpson's odd/even pair
    (4, 3, 3)
    """
    s = export_settings(settings)
    if isinstance(gains, Mapping) and set(gains) & set(STRUCTURE_PARAMETERS):
        # tuned structure parameters are the settings the exports carry
        gains = dict(gains)
        held = {STRUCTURE_PARAMETERS[p]: check_number(p, gains.pop(p), nonnegative=p == "tf")
                for p in STRUCTURE_PARAMETERS if p in gains}
        try:
            s = make_settings(s, **held)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"gains: {exc}") from None
    schedule = _schedule_of(s, schedule)
    kp: Any
    ki: Any
    kd: Any
    if schedule is None:
        kp, ki, kd = gain_values(gains)
    else:
        kp, ki, kd = _table_values(gains, schedule)
    # integral, start and dt_kin are resolved by SimulationSettings (never None there)
    integral, start = cast(str, s.integral), cast(str, s.start)
    period = PERIOD[integral]
    last = STEADY_FROM + period - 1
    # stencil_table rows 1..last are the start-up rows and one period (steady rows only for
    # a running start); later rows repeat them
    table = stencil_table(integral, s.derivative, last, s.h, start=start)
    rows = tuple(tuple(float(v) for v in table[m]) for m in range(1, last + 1))
    kb = 0.0
    if s.w_max is not None and s.anti_windup == "back-calculation":
        # the simulator's own rule for Tt (tracking_time, or Astrom's sqrt(Ti*Td)); under a
        # schedule the integral carries ki, so h/(Tt*ki) with ki = 1
        # (a schedule's back-calculation needs a fixed tracking_time: SimulationSettings)
        kb = (s.h / cast(float, s.tracking_time) if schedule is not None else
              float(back_calculation_gains(np.array([kp]), np.array([ki]), np.array([kd]), s)[0]))
    # as the simulator applies it: the change per controller step is accel_max*dt_kin
    dw_max = None if s.accel_max is None else float(s.accel_max) * cast(float, s.dt_kin)
    if schedule is None:
        margin = stability_margin(kp, ki, kd, s)
    else:  # the smallest over the frozen breakpoints
        frozen = s.without_schedule()
        margin = min((stability_margin(*g, frozen) for g in zip(kp, ki, kd)),
                     key=lambda m: (m.stable is True, np.inf if m.gain_margin is None
                                    else m.gain_margin))
    return Controller(kp=kp, ki=ki, kd=kd, settings=s, rows=rows, first_periodic=last + 1 - period,
                      alpha=filter_coefficient(s.derivative_filter, s.h), kb=kb, dw_max=dw_max,
                      margin=margin, provenance=provenance, schedule=schedule)


def render_statements(statements: Sequence[tuple[Any, ...]], templates: Mapping[str, str | None],
                      expression: Callable[[str], str], indent: str,
                      step: str = "    ") -> list[str]:
    """Lines of code for :meth:`Controller.step_statements` in one language.

    Parameters
    ----------
    statements : list of tuple
        The neutral statements.
    templates : dict
        Kind -> ``str.format`` template of one line (``{0}``, ``{1}`` the rendered
        arguments; ``declare`` gets the names joined by ``", "``), or ``None`` for
        a kind the language leaves out; ``"end"`` closes an ``if`` block (``None``:
        the indentation closes it).
    expression : callable
        Renders a neutral expression (fields, constants, clip, ``and``).
    indent : str
        Indentation of the body; ``step`` is added per nested block.

    Examples
    --------
    >>> render_statements([("set", ".w", "clip(w, -$W_MAX, $W_MAX)")], {"set": "{0} = {1}"},
    ...                   lambda x: x.replace(".", "self.").replace("$", ""), "    ")
    ['    self.w = clip(w, -W_MAX, W_MAX)']
    """
    out = []
    for kind, *args in statements:
        template = templates[kind]
        if kind == "if":
            out.append(indent + cast(str, template).format(expression(args[0])))  # an if has one
            out += render_statements(args[1], templates, expression, indent + step, step)
            if templates["end"] is not None:
                out.append(indent + templates["end"])
        elif template is not None:
            shown = [", ".join(args[0])] if kind == "declare" else [
                a if kind == "comment" else expression(a) for a in args]
            out.append(indent + template.format(*shown))
    return out
