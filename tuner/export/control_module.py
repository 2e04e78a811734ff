"""``--format control``: tuner's controller and closed loop as python-control systems.

A small Python module (it imports numpy and python-control) that holds the
numbers of :mod:`tuner.export.systems` as exact literals (``repr``) and rebuilds
the systems from them::

    controller()      control.TransferFunction  e -> w (derivative on measurement: (r, y) -> w)
    plant()           control.StateSpace        w -> y (motor lag, delay, sampled plant)
    closed_loop()     control.StateSpace        (r, d) -> (y, u)
    initial_state(u)  the state for control.forced_response that reproduces the start-up

all with ``dt = h``, for time-invariant implementations (integral rule
trapezoid or rectangle). The Simpson rules alternate with period 2 and have no
transfer function: for them the module holds the exact period-2 lifted loop
instead (``closed_loop()`` with ``dt = 2h``, inputs and outputs stacked over two
steps, from the state before step 3; ``controller()`` raises and says why), and
the header says so. Saturation or a rate limit (``w_max``, ``accel_max``) raise
``ValueError`` naming the setting, so ``tuner export`` exits 2 and writes nothing.
"""

import textwrap
from collections.abc import Mapping
from typing import Any, cast

import numpy as np

from tuner.export.controller import Controller
from tuner.export.results import Provenance
from tuner.export.header import header_lines, literal, python_constants, wrap
from tuner.export.systems import (INPUTS, LIFTED_INPUTS, LIFTED_OUTPUTS, LOOP_NAMES, OUTPUTS, loop,
                                  loop_start, sampled_plant, to_control)
from tuner.numerics import PERIOD
from tuner.schedule import GainSchedule
from tuner.settings import SimulationSettings

__all__ = ["STARTUP_DIFFERENCE", "control_source", "render"]

#: How the steady transfer function, from zero initial conditions, differs from
#: tuner's start-up (``w_tf - w_tuner``), by rule (see :func:`~tuner.export.to_control`).
STARTUP_DIFFERENCE = {
    "trapezoid": "ki*h/2*e_1 at every step (the running sum's half weight on e_1)",
    "rectangle": "0 from the integral (the same left sum)",
    "backward2": "kd*e_1/h at m = 1 (the derivative kick)",
    "backward3": "kd*3*e_1/(2h) at m = 1 and kd*(e_2 - 2*e_1)/(2h) at m = 2",
}

_GUARANTEE = [
    "Guarantee   control.forced_response(closed_loop(), inputs=u, initial_state=initial_state(u)) "
    "with u = (reference; disturbance) by sample reproduces tuner simulate's x (output y) and w "
    "(output u) to 1e-9 relative from the first sample on, start-up steps m = 1, 2 included: "
    "tests/test_export_control.py compares, for the robot and other plants.",
    "Start-up    controller() is the controller once started. From zero initial conditions its "
    "command minus tuner's is {integral}, plus {derivative}{filtered}{measurement}; "
    "initial_state(u) holds the fictitious past that removes the difference.",
]

_NOTES = [
    "Inside      the controller (steady stencil rows, filter), the motor lag, the input "
    "disturbance d (added after the lag), the input delay and the plant sampled at dt_kin, "
    "stepped once per h: tuner's linear loop. Output u is the command w the controller computes.",
    "Not inside  sensor noise (with derivative on the error it acts as the reference r - n); "
    "saturation and the slew limit (this export needs the loop linear).",
]


def _vector(v, width):
    """A flat tuple literal of exact floats, wrapped to ``width`` columns."""
    items = [literal(x + 0.0) for x in np.ravel(v)]  # + 0.0: -0.0 reads as 0.0
    text = "(" + ", ".join(items) + ("," if len(items) == 1 else "") + ")"
    return textwrap.wrap(text, width, subsequent_indent=" ", break_long_words=False,
                         break_on_hyphens=False)


def _nested(value, width):
    """Lines of a tuple literal: vectors (wrapped), and deeper levels one item per line."""
    if not any(isinstance(x, (list, tuple, np.ndarray)) for x in value):
        return _vector(value, width)
    lines = ["("]
    for item in value:
        part = _nested(item, width - 4)
        part[-1] += ","
        lines += ["    " + x for x in part]
    return lines + [")"]


def _names(name, labels, width=100):
    """``NAME = ('a', 'b', ...)`` wrapped within ``width`` columns."""
    import textwrap

    body = ", ".join(repr(x) for x in labels) + ("," if len(labels) == 1 else "")
    indent = " " * (len(name) + 4)
    lines = textwrap.wrap(body, width - len(indent) - 1, break_on_hyphens=False,
                          break_long_words=False)
    out = [f"{name} = (" + lines[0]] + [indent + x for x in lines[1:]]
    out[-1] += ")"
    return out


def _constant(name, value, comment):
    """``# comment`` and ``NAME = <tuple literal>`` of exact floats, within 100 columns."""
    lines = _nested(value, 100 - len(name) - 3)
    indent = " " * (len(name) + 3) if len(lines) > 1 and not lines[0] == "(" else ""
    body = [f"{name} = {lines[0]}"] + [(indent + x if indent else x) for x in lines[1:]]
    return [f"# {comment}"] + body


def _guarantee(c):
    s = c.settings
    filtered = (" (filtered: that part decays by 1 - alpha per step)" if c.has_filter
                else "")
    measurement = "; with -y in place of e in the derivative" if c.on_measurement else ""
    return [line.format(integral=STARTUP_DIFFERENCE[s.integral],
                        derivative=STARTUP_DIFFERENCE[s.derivative],
                        filtered=filtered, measurement=measurement) for line in _GUARANTEE]


def render(c: Controller) -> str:
    """The module text of a :class:`~tuner.export.controller.Controller`.

    Raises
    ------
    ValueError
        The loop is not linear (saturation or a rate limit; names the setting).
    """
    if c.schedule is not None:
        raise ValueError("gains: a python-control system is linear time-invariant, so a gain "
                         "schedule has no form in it; export it as C or Python (which carry the "
                         "table), or one frozen breakpoint's gains")
    gains = {"kp": c.kp, "ki": c.ki, "kd": c.kd}
    s = c.settings
    if PERIOD[cast(str, s.integral)] != 1:  # resolved by SimulationSettings
        return _render_lifted(c, gains, s)
    tf = to_control(gains, s)  # raises first for a nonlinear setting
    sys = loop(gains, s)
    start = loop_start(gains, s)
    plant = sampled_plant(s)
    if tf.ninputs == 2:
        # a 1x2 system: the numerators (and denominators) of the inputs r and y, in one row
        num, den = [list(tf.num_list[0])], [list(tf.den_list[0])]
        tf_io = 'inputs=["r", "y"]'
        tf_what = "from (r, y), reference and measurement, to the command w"
    else:
        num, den = tf.num_list[0][0], tf.den_list[0][0]
        tf_io = 'inputs=["e"]'
        tf_what = "from the error e = r - y to the command w"
    lines = _module_head(
        c, header_lines(c, "python-control module", _guarantee(c), _NOTES, plant_in_file=True),
        ['"""tuner\'s controller and closed loop as python-control systems (dt = H seconds)."""'],
        ("closed_loop", "controller", "initial_state", "plant"),
        ": the sample time of every system here") + [
        "",
        *_constant("NUM", num, f"controller(): {tf_what}; descending powers of z"),
        *_constant("DEN", den, "the denominator(s)"),
        "",
        *_constant("PLANT_A", plant.A, "plant(): from the command w to y, x_(k+1) = A x_k + B w_k"),
        *_constant("PLANT_B", plant.B, "input w"),
        *_constant("PLANT_C", plant.C, "output y = C x_k"),
        *_names("PLANT_STATES", plant.state_labels),
        "",
        *_constant("A", sys.A, "closed_loop(): x_(k+1) = A x_k + B (r_k, d_k)"),
        *_constant("B", sys.B, f"inputs {', '.join(INPUTS)}"),
        *_constant("C", sys.C, f"outputs {', '.join(OUTPUTS)}: (y_k, u_k) = C x_k + D (r_k, d_k)"),
        *_constant("D", sys.D, "u_k has the controller's feedthrough from r_k"),
        *_names("STATES", sys.state_labels),
        "",
        *_constant("X0_OFFSET", start.offset,
                   "initial_state(u) = X0_OFFSET + X0_GAIN @ (r_0, d_0, r_1, d_1)"),
        *_constant("X0_GAIN", start.gain, "columns r_0, d_0, r_1, d_1"),
        "",
        "",
        "def controller():",
        '    """The controller\'s transfer function once started (steady stencil rows).',
        "",
        "    From zero initial conditions its first commands differ from tuner's start-up",
        '    (see the header); closed_loop() with initial_state(u) does not."""',
        f'    return control.tf(NUM, DEN, H, {tf_io}, outputs=["w"], name="tuner_pid")',
        "",
        "",
        "def plant():",
        '    """Motor lag, input delay and the plant sampled at dt_kin, from w to y, dt = H."""',
        '    return control.ss(PLANT_A, PLANT_B, PLANT_C, [[0.0]], H, inputs=["w"], outputs=["y"],',
        '                      states=list(PLANT_STATES), name="tuner_plant")',
        "",
        "",
        "def closed_loop():",
        '    """The closed loop: inputs (r, d) reference and input disturbance, outputs (y, u)',
        '    plant output and the command w the controller computes; dt = H."""',
        f"    return control.ss(A, B, C, D, H, inputs={list(INPUTS)!r}, outputs={list(OUTPUTS)!r},",
        f'                      states=list(STATES), name="{LOOP_NAMES[1]}")',
        "",
        "",
        "def initial_state(u):",
        '    """The initial state of closed_loop() for the inputs u (shape (2, n), rows r, d):',
        "    the plant's initial state and the controller's fictitious past with which the",
        '    steady loop reproduces tuner\'s start-up steps exactly."""',
        "    u = np.asarray(u, dtype=float)",
        "    first = np.array([u[0, 0], u[1, 0], u[0, 1], u[1, 1]])",
        "    return np.array(X0_OFFSET) + np.array(X0_GAIN) @ first",
        "",
    ]
    return "\n".join(lines)


_LIFTED_NOTES = [
    "Lifted      the {rule!r} rule alternates its stencil with period 2, so the controller has no "
    "transfer function and the loop none: closed_loop() is the exact loop over two steps, "
    "dt = 2h, the state before every odd step m >= 3; inputs r[0], d[0], r[1], d[1] and outputs "
    "y[0], u[0], y[1], u[1] are the samples k and k + 1 of each pair; its eigenvalues are "
    "tuner.stability.monodromy's.",
    "Start       initial_state(u) is the state before step 3 (sample 2): samples 0 and 1 are the "
    "start-up, inside it; forced_response on the stacked inputs from sample 2 on reproduces "
    "tuner simulate's y (x) and u (w) at every sample k >= 2 to 1e-9 relative "
    "(tests/test_export_control.py).",
]


def _module_head(c, head, docstring, names, h_comment):
    """The module's comment header, docstring, imports, ``__all__`` and first constants."""
    return (["# tuner_pid_control.py", "#"] + wrap(head, 100, "# ") + [""] + docstring
            + ["", "import control", "import numpy as np", "",
               "__all__ = [" + ", ".join(f'"{n}"' for n in names) + "]", ""]
            + python_constants(c, h_comment)
            + [f"DERIVATIVE_ON_MEASUREMENT = {c.on_measurement!r}"])


def _render_lifted(c, gains, s):
    """The module of a Simpson-rule loop: the exact lifted closed loop (dt = 2h)."""
    sys = loop(gains, s)  # raises for a nonlinear setting
    start = loop_start(gains, s)
    notes = [line.format(rule=s.integral) for line in _LIFTED_NOTES] + _NOTES
    lines = _module_head(
        c, header_lines(c, "python-control module (lifted, dt = 2h)", [], notes,
                        plant_in_file=True),
        ['"""tuner\'s closed loop as a python-control system: the exact period-2 lifted loop',
         '(dt = 2*H) of a Simpson-rule controller, which has no transfer function."""'],
        ("closed_loop", "controller", "initial_state", "stack_inputs"),
        "; the lifted system's sample time is 2*H") + [
        "",
        *_constant("A", sys.A, "closed_loop(): x_(j+1) = A x_j + B (r[0], d[0], r[1], d[1])_j"),
        *_constant("B", sys.B, f"inputs {', '.join(LIFTED_INPUTS)}"),
        *_constant("C", sys.C, f"outputs {', '.join(LIFTED_OUTPUTS)}"),
        *_constant("D", sys.D, "feedthrough of the pair's inputs"),
        *_names("STATES", sys.state_labels),
        "",
        *_constant("X0_OFFSET", start.offset,
                   "initial_state(u) = X0_OFFSET + X0_GAIN @ (r_0, d_0, r_1, d_1): before step 3"),
        *_constant("X0_GAIN", start.gain, "columns r_0, d_0, r_1, d_1"),
        "",
        "",
        "def controller():",
        f'    """No transfer function: the {s.integral!r} rule alternates with period 2."""',
        f'    raise NotImplementedError("the {s.integral} rule is 2-periodic: it has no transfer "',
        '                              "function; closed_loop() is the exact lifted loop")',
        "",
        "",
        "def closed_loop():",
        '    """The exact lifted loop over two controller steps, dt = 2*H (see the header)."""',
        f"    return control.ss(A, B, C, D, 2 * H, inputs={list(LIFTED_INPUTS)!r},",
        f"                      outputs={list(LIFTED_OUTPUTS)!r}, states=list(STATES),",
        f'                      name="{LOOP_NAMES[2]}")',
        "",
        "",
        "def stack_inputs(u):",
        '    """Per-sample inputs u (rows r, d; columns k = 0, 1, ...) -> the lifted inputs from',
        '    sample 2 on (rows r[0], d[0], r[1], d[1]; one column per pair of samples)."""',
        "    u = np.asarray(u, dtype=float)[:, 2:]",
        "    pairs = u.shape[1] // 2",
        "    u = u[:, :2 * pairs].reshape(2, pairs, 2)",
        "    return np.vstack([u[0, :, 0], u[1, :, 0], u[0, :, 1], u[1, :, 1]])",
        "",
        "",
        "def initial_state(u):",
        '    """The state before step 3 for the per-sample inputs u (rows r, d)."""',
        "    u = np.asarray(u, dtype=float)",
        "    first = np.array([u[0, 0], u[1, 0], u[0, 1], u[1, 1]])",
        "    return np.array(X0_OFFSET) + np.array(X0_GAIN) @ first",
        "",
    ]
    return "\n".join(lines)


def control_source(gains: Mapping[str, float],
                   settings: SimulationSettings | Mapping[str, Any] | None = None, *,
                   provenance: Provenance | None = None,
                   schedule: GainSchedule | None = None) -> str:
    """The controller and closed loop as a python-control module (``--format control``).

    Parameters
    ----------
    gains : mapping
        ``{"kp", "ki", "kd"}``.
    settings : SimulationSettings or mapping, optional
        A time-invariant linear loop: integral ``trapezoid`` or ``rectangle``, no
        ``w_max``, no ``accel_max``.
    provenance : Provenance, optional

    Returns
    -------
    str
        The module's source.

    Raises
    ------
    ValueError
        A Simpson rule, saturation or a rate limit, naming the setting.

    Examples
    --------
    >>> namespace = {}
    >>> exec(control_source({"kp": 10.8, "ki": 17.7, "kd": 3.2}, {"integral": "trapezoid"}),
    ...      namespace)
    >>> namespace["closed_loop"]().nstates, namespace["controller"]().dt
    (4, 0.01)
    """
    from tuner.export.controller import controller

    return render(controller(gains, settings, provenance, schedule))
