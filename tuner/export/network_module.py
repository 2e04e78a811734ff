"""A network's controllers as one dependency-free Python module: one class per controller
and the mixing.

Each controller's step is the single-loop export's (:mod:`tuner.export.python_module`,
rendered from the same neutral statements of :class:`~tuner.export.controller.Controller`),
its constants prefixed with the controller's name (``OUTER_KP``, ``OUTER_STENCIL``).
The module's ``Network`` runs them in the network's order once per sample::

    net = Network()
    u = net.step({"y1": y1, "y2": y2}, {"r": r})   # outputs, signals -> driven inputs

feeding each set-point from its signal, a constant or another controller's command,
mixing the commands into the plant inputs they drive and clipping each input to its
limit, as :func:`tuner.network_sim.simulate_network` does; tests/test_network_export.py
runs it around the sampled plant and compares (1e-12).
"""

import math
import re
from typing import Any

from tuner.export.c_header import c_number, render as _render_c
from tuner.export.controller import controller, render_statements
from tuner.export.python_module import PYTHON_STATEMENTS, _constants, python_expression
from tuner.export.header import literal

__all__ = ["network_c_source", "network_python_source"]


def _settings(net, c):
    """The single-loop settings whose controller step is network controller ``c``'s."""
    kw = dict(h=c.every * net.h, integral=c.integral or net.integral,
              derivative=c.derivative or net.derivative, derivative_filter=float(c.tf),
              start=net.start, plant={"tf": {"num": [1.0], "den": [1.0, 1.0]}})
    if not math.isinf(c.limit):
        kw.update(w_max=float(c.limit), anti_windup=c.anti_windup)
    if not math.isinf(c.rate_limit):
        # the single loop's slew limit: accel_max*dt_kin per step
        kw.update(accel_max=float(c.rate_limit), dt_kin=c.every * net.plant_step)
    return kw


def _lag_lines(net, lead):
    """Header lines naming the actuator lags the export leaves to the actuator (the
    physics of what a controller drives, as the single loop's motor lag); a lag on a
    controller that only sets other loops' set-points would have to be code: refused."""
    from tuner.network import NetworkError

    out = []
    for c in net.controllers:
        if c.lag <= 0:
            continue
        if not c.drives:
            raise NetworkError(f"controller {c.name!r}: lag: the exports leave an actuator's "
                               "lag to the actuator, and this controller drives no plant input "
                               "(its lag would be code); set lag: 0 to export it")
        out.append(f"{lead} Not inside: controller {c.name!r}'s actuator lag tau = "
                   f"{literal(c.lag)} s (the physics of what it drives).")
    return out


def _prefixed(lines, prefix):
    """Constant definitions ``NAME = ...`` as ``PREFIX_NAME = ...``."""
    return [re.sub(r"^([A-Z][A-Z0-9_]*) = ", rf"{prefix}\1 = ", line) for line in lines]


def _export(net, c, gains):
    """The single-loop export's description of network controller ``c`` at ``gains``."""
    return controller({"kp": gains[0], "ki": gains[1], "kd": gains[2]}, _settings(net, c))


def _controller_class(net, c, gains):
    prefix = c.name.upper() + "_"
    ec = _export(net, c, gains)
    statements = {**PYTHON_STATEMENTS,
                  "row": f"k = {prefix}STENCIL[self.m - 1]",
                  "advance": f"self.m = {prefix}FIRST_PERIODIC if self.m == {prefix}STENCIL_ROWS "
                             "else self.m + 1"}

    def expression(x):
        return python_expression(re.sub(r"\$(\w+)", rf"${prefix}\1", x))

    consts = _prefixed(_constants(ec), prefix)
    cls = "".join(part.capitalize() for part in c.name.split("_")) + "PID"
    body = [f"class {cls}:",
            f'    """Controller {c.name!r}: measures {c.measures}; step(error) once every '
            f'{literal(c.every * net.h)} s."""', "",
            "    def __init__(self):",
            "        self.reset()", "",
            "    def reset(self):",
            "        self.m = 1  # stencil row of the next step"]
    body += [f"        self.{f} = 0.0" for f in ec.state_fields()]
    body += ["", "    def step(self, error):",
             '        """One step: the error -> the command."""',
             "        e = float(error)"]
    body += render_statements(ec.step_statements(), statements, expression, " " * 8)
    return consts, body, cls


def _wiring(net, cmd, signal, output, number, clip):
    """The network's wiring spelled by a language: per controller in the network's order
    ``(index, setpoint, error)`` and per driven input ``(index, expression)``; ``cmd(i)``,
    ``signal(name)``, ``output(name)``, ``number(x)`` and ``clip(v, limit)`` spell the
    parts. The mixing sums in the kernel's order: ``0.0 + coef * cmd`` controller by
    controller in definition order, then the input's limit."""
    steps = []
    for i in net.order:
        c = net.controllers[i]
        if isinstance(c.setpoint, str) and c.setpoint in net.names:
            ref = cmd(net.names.index(c.setpoint))
        elif isinstance(c.setpoint, str):
            ref = signal(c.setpoint)
        else:
            ref = number(c.setpoint)
        y = output(c.measures)
        steps.append((i, ref, f"{y} - r" if c.action == "direct" else f"r - {y}"))
    mixing = []
    for j, name in enumerate(net.input_names):
        terms = [(i, coef) for i, c in enumerate(net.controllers) for d, coef in c.drives
                 if d == name]
        if not terms:
            continue
        expr = "0.0"
        for i, coef in terms:
            expr = f"{expr} + {number(coef)} * {cmd(i)}"
        limit = net.input_limits.get(name, math.inf)
        mixing.append((j, expr if math.isinf(limit) else clip(expr, literal(limit))))
    return steps, mixing


def _held_step(every, step, cmd, held, guard, indent, end):
    """One controller's step in a language's spelling: ``cmd = step`` at every sample,
    or, stepping ``every > 1`` samples, ``held = step`` under ``guard(every)`` (the
    sample counter's test) and ``cmd = held``; statements end with ``end``."""
    if every == 1:
        return [f"{indent}{cmd} = {step}{end}"]
    return [f"{indent}{guard(every)}", f"{indent}    {held} = {step}{end}",
            f"{indent}{cmd} = {held}{end}"]


def _origin(origin, lead):
    """The header line naming where the gains come from (none without ``origin``); a
    comment's end marker or a line break in it would end the comment."""
    if origin is None:
        return []
    text = " ".join(str(origin).split()).replace("*/", "* /")
    return [f"{lead} From: {text}"]


def network_python_source(net: Any, gains: Any = None, *, origin: str | None = None) -> str:
    """The controllers of ``net`` (at ``gains``, default their own: ``{"loop.kp": ...}``
    or an ``(n_loops, 3)`` array) and its mixing as one Python module's text; ``origin``
    (where the gains come from: ``tuner export`` names the results file, engine, scenario
    and config) is a comment line of its header.

    Examples
    --------
    >>> import control
    >>> from tuner.network import Controller, Network
    >>> plant = control.tf(1, [1, 1], inputs="u", outputs="y")
    >>> net = Network(plant, [Controller("pi", measures="y", setpoint="r", drives="u",
    ...                                  kp=2.0, ki=1.0)], signals={"r": 1.0}, h=0.1)
    >>> ns = {}
    >>> exec(network_python_source(net), ns)
    >>> ns["Network"]().step({"y": 0.0}, {"r": 1.0})
    {'u': 2.05}
    """
    from tuner.network_sim import _gain_batch

    g = _gain_batch(net, gains)[0]
    lines = ["# tuner_network.py",
             f"# The {len(net.controllers)} controllers of a tuner network and their mixing, "
             "exactly as tuner simulates them;",
             "# generated by tuner (tuner.export.network_module). No imports: CPython or a "
             "double-precision MicroPython."] + _origin(origin, "#") + _lag_lines(net, "#") + ["",
             '"""tuner network controllers: Network().step(outputs, signals) once every '
             f'{literal(net.h)} s."""', ""]
    classes, names = [], {}
    for i, c in enumerate(net.controllers):
        consts, body, cls = _controller_class(net, c, g[i])
        lines += [f"# -- controller {c.name!r} --"] + consts + [""]
        classes += [""] + body + [""]
        names[c.name] = cls
    lines += classes
    lines += ["", "class Network:",
              '    """Every controller, in the network\'s order, and the mixing to the plant '
              'inputs."""', "",
              "    def __init__(self):"]
    lines += [f"        self.{c.name} = {names[c.name]}()" for c in net.controllers]
    slow = [c for c in net.controllers if c.every > 1]
    if slow:  # a slower controller steps every `every` samples and holds its command
        lines += ["        self.k = 0  # samples so far"]
        lines += [f"        self.{c.name}_held = 0.0" for c in slow]
    lines += ["", "    def step(self, outputs, signals):",
              '        """One sample: the plant outputs and the signals (dicts by name) -> the',
              '        driven plant inputs (a dict), each within its limit."""',
              "        cmd = {}"]
    names_ = net.names
    steps, mixing = _wiring(net, lambda i: f"cmd[{names_[i]!r}]", lambda n: f"signals[{n!r}]",
                            lambda n: f"outputs[{n!r}]", literal,
                            lambda v, lim: f"min(max({v}, -{lim}), {lim})")
    for i, ref, err in steps:
        name = net.controllers[i].name
        lines.append(f"        r = {ref}")
        lines += _held_step(net.controllers[i].every, f"self.{name}.step({err})",
                            f"cmd[{name!r}]", f"self.{name}_held",
                            lambda every: f"if self.k % {every} == 0:", " " * 8, "")
    lines.append("        u = {}")
    for j, expr in mixing:
        lines.append(f"        u[{net.input_names[j]!r}] = {expr}")
    if slow:
        lines.append("        self.k += 1")
    lines += ["        return u", ""]
    return "\n".join(lines)


def _c_name(name):
    return re.sub(r"\W", "_", name)


def network_c_source(net: Any, gains: Any = None, *, origin: str | None = None) -> str:
    """The controllers of ``net`` and its mixing as one C99 header: each controller's
    part of the single-loop header (:func:`tuner.export.c_source`) with its names
    prefixed (``tuner_outer_step``, ``TUNER_OUTER_KP``), and ``tuner_network_step(n,
    outputs, signals, inputs)`` over arrays indexed by the ``TUNER_NETWORK_*`` macros
    (the driven inputs are written, the others left as they are); ``origin`` as in
    :func:`network_python_source`.

    Examples
    --------
    >>> import control
    >>> from tuner.network import Controller, Network
    >>> plant = control.tf(1, [1, 1], inputs="u", outputs="y")
    >>> net = Network(plant, [Controller("pi", measures="y", setpoint=1.0, drives="u",
    ...                                  kp=2.0, ki=1.0)], h=0.1)
    >>> "static inline double tuner_pi_step(tuner_pi *c, double error)" in network_c_source(net)
    True
    """
    from tuner.network_sim import _gain_batch

    g = _gain_batch(net, gains)[0]
    lines = ["/* tuner_network.h",
             f" * The {len(net.controllers)} controllers of a tuner network and their mixing, "
             "exactly as tuner simulates them",
             " * (generated by tuner.export.network_module; C99, no libm). Call",
             " * tuner_network_step once every H seconds with the plant's outputs and the "
             "signals."] + _origin(origin, " *") + _lag_lines(net, " *") + [" */",
             "#ifndef TUNER_NETWORK_INCLUDED", "#define TUNER_NETWORK_INCLUDED", ""]
    for kind, names in (("OUTPUT", net.output_names), ("INPUT", net.input_names),
                        ("SIGNAL", tuple(net.signals))):
        for i, name in enumerate(names):
            lines.append(f"#define TUNER_NETWORK_{kind}_{_c_name(name).upper():<18} {i}  "
                         f"/* {name} */")
    lines.append("")
    for i, c in enumerate(net.controllers):
        text = _render_c(_export(net, c, g[i]))
        body = text[text.index("#ifndef TUNER_PID_INCLUDED"):]
        body = body.replace("#ifndef TUNER_PID_INCLUDED\n#define TUNER_PID_INCLUDED\n", "")
        body = body.replace("#endif /* TUNER_PID_INCLUDED */\n", "")
        low, up = f"tuner_{_c_name(c.name)}", f"TUNER_{_c_name(c.name).upper()}_"
        body = re.sub(r"\btuner_pid", low, body).replace("TUNER_PID_", up)
        lines += [f"/* -- controller {c.name!r}: measures {c.measures} -- */", body.strip(), ""]
    lines += ["typedef struct {"]
    lines += [f"    tuner_{_c_name(c.name)} {_c_name(c.name)};" for c in net.controllers]
    slow = [i for i, c in enumerate(net.controllers) if c.every > 1]
    if slow:  # a slower controller steps every `every` samples and holds its command
        lines += ["    long k;  /* samples so far */",
                  f"    double held[{len(net.controllers)}];"]
    lines += ["} tuner_network;", "",
              "static inline void tuner_network_init(tuner_network *n)", "{"]
    lines += [f"    tuner_{_c_name(c.name)}_init(&n->{_c_name(c.name)});" for c in net.controllers]
    if slow:
        lines += ["    n->k = 0;"] + [f"    n->held[{i}] = 0.0;" for i in slow]
    lines += ["}", ""]
    if any(not math.isinf(v) for v in net.input_limits.values()):
        lines += ["static inline double tuner_network_clip_(double v, double lo, double hi)",
                  "{", "    return v < lo ? lo : (v > hi ? hi : v);", "}", ""]
    lines += ["/* One sample: outputs[] and signals[] by the TUNER_NETWORK_* indices -> the "
              "driven inputs[]. */",
              "static inline void tuner_network_step(tuner_network *n, const double *outputs,",
              "                                      const double *signals, double *inputs)",
              "{",
              f"    double cmd[{len(net.controllers)}];",
              "    double r;",
              "    (void)signals;"]
    steps, mixing = _wiring(
        net, lambda i: f"cmd[{i}]",
        lambda n: f"signals[TUNER_NETWORK_SIGNAL_{_c_name(n).upper()}]",
        lambda n: f"outputs[TUNER_NETWORK_OUTPUT_{_c_name(n).upper()}]", c_number,
        lambda v, lim: f"tuner_network_clip_({v}, -{lim}, {lim})")
    for i, ref, err in steps:
        name = _c_name(net.controllers[i].name)
        lines.append(f"    r = {ref};")
        lines += _held_step(net.controllers[i].every, f"tuner_{name}_step(&n->{name}, {err})",
                            f"cmd[{i}]", f"n->held[{i}]",
                            lambda every: f"if (n->k % {every} == 0)", " " * 4, ";")
    for j, expr in mixing:
        lines.append(f"    inputs[{j}] = {expr};")
    if slow:
        lines.append("    n->k += 1;")
    lines += ["}", "", "#endif /* TUNER_NETWORK_INCLUDED */", ""]
    return "\n".join(lines)
