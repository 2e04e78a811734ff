"""The relay experiment's step for the hardware: a C99 header and a Python module.

One :class:`~tuner.relay_experiment.RelayExperiment` is rendered, through the
neutral statements of :func:`relay_statements` (the notation of
:func:`~tuner.export.controller.render_statements`), as

- ``--format c``: ``tuner_relay.h`` with ``tuner_relay_init(&r)`` and
  ``u = tuner_relay_step(&r, measurement)``, ``r.stop`` the stop code;
- ``--format python``: ``tuner_relay.py`` with ``Relay().step(measurement)`` and
  ``.stop`` (no imports: CPython or MicroPython).

Both return, for the same measurements, exactly the outputs of
:func:`tuner.relay_experiment.simulate_relay` (the levels are constants written as
exact literals and every decision is a comparison: tested bit for bit, the C
compiled with ``cc -std=c99 -Wall -Wextra -Werror -pedantic``).
"""

import json
from types import MappingProxyType
from typing import Any

from tuner import __version__
from tuner.export.c_header import C_STATEMENTS, c_define, c_expression, c_number
from tuner.export.controller import render_statements
from tuner.export.formats import ExportFormat
from tuner.export.header import literal, wrap
from tuner.export.python_module import PYTHON_STATEMENTS, python_expression
from tuner.relay_experiment import STOP_REASONS, RelayExperiment

__all__ = ["RELAY_FORMATS", "relay_c_source", "relay_python_source", "relay_statements",
           "relay_text"]

_PREFIX = "TUNER_RELAY_"


def _code(reason):
    """The constant name of a stop reason (``"time limit"`` -> ``TIME_LIMIT``)."""
    return reason.upper().replace(" ", "_")


def _stop(reason):
    return [("set", ".stop", f"${_code(reason)}"), ("return", "$REST")]


def relay_statements(plan: RelayExperiment) -> list[tuple[Any, ...]]:
    """One relay step in neutral statements: the measurement in the local
    ``measurement``, the state in ``.state .stop .steps .cycles``, the plan's
    numbers as ``$NAME`` constants (the rule of :mod:`tuner.relay_experiment`)."""
    out = [("if", f".stop != ${_code(STOP_REASONS[0])}", [("return", "$REST")]),
           ("const", "e", "$SETPOINT - measurement"),
           ("if", ".steps >= $MAX_STEPS", _stop("time limit"))]
    if plan.y_min is not None:
        out.append(("if", "measurement < $Y_MIN", _stop("output limit")))
    if plan.y_max is not None:
        out.append(("if", "measurement > $Y_MAX", _stop("output limit")))
    return out + [
        ("comment", "the first step starts high below the set-point, low above it"),
        ("if", ".state == 0 and e >= 0.0", [("set", ".state", "1")]),
        ("if", ".state == 0", [("set", ".state", "-1")]),
        ("if", ".state < 0 and e > $HYSTERESIS", [("set", ".state", "1"),
                                                  ("add", ".cycles", "1")]),
        ("if", ".state > 0 and e < -$HYSTERESIS", [("set", ".state", "-1")]),
        ("if", ".cycles > $CYCLES", _stop("done")),
        ("add", ".steps", "1"),
        ("if", ".state > 0", [("return", "$HIGH")]),
        ("return", "$LOW")]


def _constants(plan, number):
    """``(name, text, comment)`` of every constant the step reads, in order; ``number``
    writes a float (the exact literal of each language), integers are written as such."""
    out = [("H", number(plan.h), "step (s): call the step every H seconds"),
           ("SETPOINT", number(plan.setpoint), "the measurement the relay oscillates around"),
           ("HYSTERESIS", number(plan.hysteresis), "switch when |setpoint - y| exceeds it"),
           ("HIGH", number(plan.high), "rest + bias + amplitude"),
           ("LOW", number(plan.low), "rest + bias - amplitude"),
           ("REST", number(plan.rest), "output before and after the experiment"),
           ("CYCLES", str(plan.cycles), "whole cycles (up-switch to up-switch) to run"),
           ("MAX_STEPS", str(plan.max_steps), "steps before the time limit (max_duration/H)")]
    if plan.y_min is not None:
        out.append(("Y_MIN", number(plan.y_min), "safe stop below this measurement"))
    if plan.y_max is not None:
        out.append(("Y_MAX", number(plan.y_max), "safe stop above this measurement"))
    return out + [(_code(r), str(i), f"stop code: {r}") for i, r in enumerate(STOP_REASONS)]


def _header(plan, target, call, guarantee):
    settings = json.dumps(plan.model_dump(), separators=(", ", ": "))
    return [f"Relay experiment exported by tuner {__version__} as a {target} (generated: "
            "export again instead of editing).", "",
            f"Plan        {settings}",
            f"Levels      high = rest + bias + amplitude = {literal(plan.high)}, low = "
            f"{literal(plan.low)}; hysteresis {literal(plan.hysteresis)} around the set-point "
            f"{literal(plan.setpoint)}",
            f"Use         with the plant at rest at {literal(plan.rest)}, {call} once every "
            f"{literal(plan.h)} s and apply what it returns; log t, u (the value returned), "
            "y (the measurement) from the first call on; analyse with tuner relay LOG.csv "
            "--relay RELAY.yaml.",
            "Stop        After CYCLES whole cycles (done), MAX_STEPS steps (time limit) or with "
            "the measurement outside [Y_MIN, Y_MAX] (output limit), the step returns REST for "
            "good and stop says why (0 while running). The relay assumes a plant of positive "
            "gain: if y runs away, the limits stop it.",
            "", guarantee]


def _c_state():
    return ["typedef struct {",
            "    int state;   /* +1 high, -1 low, 0 before the first step */",
            "    int stop;    /* 0 running, else the TUNER_RELAY_* stop code */",
            "    long steps;  /* relay outputs so far */",
            "    long cycles; /* up-switches so far */",
            "} tuner_relay;"]


def relay_c_source(plan: RelayExperiment) -> str:
    """The relay step as a self-contained C99 header (``tuner_relay.h``).

    Examples
    --------
    >>> from tuner.relay_experiment import make_relay
    >>> text = relay_c_source(make_relay(h=0.01, setpoint=1.0, amplitude=2.0, max_duration=60.0))
    >>> "double tuner_relay_step(tuner_relay *r, double measurement)" in text
    True
    """
    plan = _check(plan)
    guarantee = ("Guarantee   For the same measurements the step returns tuner simulate --relay's "
                 "u bit for bit (constant levels, comparisons only): tests/test_relay_export.py "
                 "compiles this header with cc -std=c99 -Wall -Wextra -Werror -pedantic (and as "
                 "C++11) and replays simulated runs. With a 32-bit double (AVR boards) the "
                 "constants round to float: a decision differs only for a measurement within "
                 "about 1e-7 relative of a threshold.")
    head = wrap(_header(plan, "C99 header", "call tuner_relay_step(&r, y)", guarantee), 100, " * ")
    expression = lambda x: c_expression(x, prefix=_PREFIX, state="r")  # noqa: E731
    lines = ["/* tuner_relay.h", " *", *head, " */",
             "#ifndef TUNER_RELAY_INCLUDED", "#define TUNER_RELAY_INCLUDED", "",
             *[c_define(name, value, comment, prefix=_PREFIX)
               for name, value, comment in _constants(plan, c_number)],
             "", *_c_state(), "",
             "/* The state before the first step. */",
             "static inline void tuner_relay_init(tuner_relay *r)", "{",
             "    r->state = 0;", "    r->stop = 0;", "    r->steps = 0;", "    r->cycles = 0;",
             "}", "",
             "/* One relay step: the measured output -> the plant input. */",
             "static inline double tuner_relay_step(tuner_relay *r, double measurement)", "{",
             *render_statements(relay_statements(plan), C_STATEMENTS, expression, "    "),
             "}", "", "#endif /* TUNER_RELAY_INCLUDED */", ""]
    return "\n".join(lines)


def relay_python_source(plan: RelayExperiment) -> str:
    """The relay step as a dependency-free Python module (``tuner_relay.py``).

    Examples
    --------
    >>> from tuner.relay_experiment import make_relay
    >>> ns = {}
    >>> exec(relay_python_source(make_relay(h=0.01, setpoint=1.0, amplitude=2.0,
    ...                                     max_duration=60.0)), ns)
    >>> ns["Relay"]().step(0.0)   # below the set-point: high
    2.0
    """
    plan = _check(plan)
    guarantee = ("Guarantee   For the same measurements the step returns tuner simulate --relay's "
                 "u exactly: tests/test_relay_export.py replays simulated runs through it.")
    lines = ["# tuner_relay.py", "#",
             *wrap(_header(plan, "Python module", "call Relay.step(y)", guarantee), 100, "# "),
             "", '"""The relay experiment: Relay().step(measurement) once every H seconds."""', "",
             '__all__ = ["Relay"]', "",
             *[f"{name} = {value}  # {comment}"
               for name, value, comment in _constants(plan, literal)],
             "", "",
             "class Relay:",
             '    """The relay with its state; call step(measurement) once every H seconds."""', "",
             "    def __init__(self):", "        self.reset()", "",
             "    def reset(self):", '        """The state before the first step."""',
             "        self.state = 0  # +1 high, -1 low, 0 before the first step",
             "        self.stop = 0  # 0 running, else the stop code",
             "        self.steps = 0  # relay outputs so far",
             "        self.cycles = 0  # up-switches so far", "",
             "    def step(self, measurement):",
             '        """One relay step: the measured output -> the plant input."""',
             *render_statements(relay_statements(plan), PYTHON_STATEMENTS, python_expression,
                                " " * 8), ""]
    return "\n".join(lines)


def _check(plan):
    if not isinstance(plan, RelayExperiment):
        raise TypeError(f"plan: expected a RelayExperiment (got {type(plan).__name__})")
    return plan


#: The relay's export formats (``tuner export --relay RELAY.yaml --format ...``).
RELAY_FORMATS = MappingProxyType({f.name: f for f in (
    ExportFormat("c", "self-contained C99 header: tuner_relay_init / tuner_relay_step",
                 "tuner_relay.h", relay_c_source),
    ExportFormat("python", "dependency-free Python module (MicroPython-friendly): Relay().step",
                 "tuner_relay.py", relay_python_source),
)})


def relay_text(fmt: str, plan: RelayExperiment) -> str:
    """The text of one relay export format (``"c"`` or ``"python"``)."""
    if fmt not in RELAY_FORMATS:
        raise ValueError(f"format: the relay experiment exports as {' or '.join(RELAY_FORMATS)} "
                         f"(got {fmt!r})")
    return RELAY_FORMATS[fmt].render(plan)
