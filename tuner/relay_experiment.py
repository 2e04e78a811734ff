"""The relay experiment: its settings, its step, and its simulation on any plant.

Åström and Hägglund's relay experiment replaces the controller by a relay: the
plant input is high while the measurement is below the set-point and low while it
is above, so the loop oscillates in a limit cycle whose period and amplitude
locate the ultimate point (:mod:`tuner.relay` analyses the log). One
:class:`RelayExperiment` describes a run, and the same description is exported
for the hardware (:mod:`tuner.export.relay_step`: C and Python) and simulated
here (:func:`simulate_relay`), so every analysis is first tested on simulated logs.

The step, once every ``h`` seconds, with ``e = setpoint - y``::

    stopped                    -> rest
    steps == max_steps         -> stop "time limit", rest      (max_steps = max_duration/h)
    y < y_min or y > y_max     -> stop "output limit", rest    (when the limits are set)
    first step                 -> state = +1 if e >= 0 else -1
    state = -1 and e > eps     -> state = +1; one more cycle started
    state = +1 and e < -eps    -> state = -1
    cycles started > cycles    -> stop "done", rest
    otherwise                  -> rest + bias + d (state +1) or rest + bias - d (state -1)

so the relay has hysteresis ``eps`` (it switches up below ``setpoint - eps`` and
down above ``setpoint + eps``), its levels are ``rest + bias +- d`` (an
asymmetric relay for ``bias != 0``), a cycle runs from one up-switch to the
next, and after ``cycles`` whole cycles, ``max_duration`` seconds or the
measurement leaving ``[y_min, y_max]`` it stops for good at ``rest``: the safe
stop. It assumes a plant of positive gain (more input, more output).

Simulation conventions (:func:`simulate_relay`): tuner's plants are deviation
models, at rest with output 0; the plant input is ``u - rest``. The plant is
sampled at ``dt_kin`` (default ``h``) and stepped once per relay step, with the
motor lag, disturbance, input delay and seeded sensor noise of
:class:`~tuner.settings.SimulationSettings`; ``y`` is the measurement (with
noise), as a hardware log holds it. The run is a log in the sense of
:mod:`tuner.logs`: ``u_k`` is computed from ``y_k`` and held over
``[t_k, t_k+1)``.

Examples
--------
>>> from tuner.relay_experiment import make_relay, simulate_relay
>>> plan = make_relay(h=0.05, setpoint=1.0, amplitude=1.0, bias=0.3, hysteresis=0.02,
...                   max_duration=60.0, cycles=5)
>>> run = simulate_relay(plan, plant={"tf": {"num": [2.0], "den": [1.0, 1.0]}, "delay": 0.4})
>>> run.stop, [float(v) for v in sorted(set(run.u))]
('done', [-0.7, 0.0, 1.3])
"""

import os
from collections import deque
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
from pydantic import Field, model_validator

from tuner._schema import Finite, NonNegative, Positive, PositiveInt, Strict, parse
from tuner.settings import SimulationSettings

__all__ = ["MIN_STEADY_CYCLES", "RELAY_SETTINGS", "STOP_REASONS", "RelayExperiment", "RelayRun",
           "load_relay", "make_relay", "simulate_relay"]

from tuner.defaults import MIN_STEADY_CYCLES  # noqa: E402 - re-exported: its home is defaults

#: Why a relay stopped, by its code (the exports' stop codes are these indices).
STOP_REASONS = ("running", "done", "time limit", "output limit")

#: The simulation settings a relay run takes (the plant side); the controller's and the
#: reference's settings mean nothing to a relay, and ``h`` and ``horizon`` are the plan's.
RELAY_SETTINGS = ("plant", "dt_kin", "r", "x0", "motor_tau", "disturbance", "disturbance_start",
                  "noise_std", "seed")

# a time that is a whole number of steps, to this relative tolerance (as horizon is)
_WHOLE = 1e-9


class RelayExperiment(Strict):
    """A relay experiment: `tuner export --relay`, `tuner simulate --relay`, `tuner relay`."""

    h: Positive = Field(description="Step (s): the relay runs once every h seconds; the log's "
                                    "sample time.")
    setpoint: Finite = Field(description="The measurement the relay oscillates around (the "
                                         "log's y units).")
    amplitude: Positive = Field(description="Relay amplitude d: the output is rest + bias +- d.")
    hysteresis: NonNegative = Field(0.0, description=(
        "Hysteresis eps: switch up when the error setpoint - y exceeds eps, down when it is "
        "below -eps. Choose it above the measurement noise (2-3 standard deviations)."))
    bias: Finite = Field(0.0, description=(
        "Added to both levels: |bias| < amplitude. A bias (asymmetric relay) lets the "
        "analysis fit a first-order-plus-delay model."))
    rest: Finite = Field(0.0, description=(
        "The relay's output at rest (the input that holds the process at its operating point): "
        "the experiment starts from it with the process settled, and the safe stop returns to it."))
    cycles: PositiveInt = Field(10, description=(
        f"Whole cycles (up-switch to up-switch) to run before stopping; at least "
        f"{MIN_STEADY_CYCLES}, the steady cycles the analysis needs, plus the transient."))
    max_duration: Positive = Field(description="Safe stop after this many seconds (a whole "
                                               "number of steps h) whatever the cycles.")
    y_min: Optional[Finite] = Field(None, description="Safe stop when the measurement falls "
                                                      "below this; null: no lower limit.")
    y_max: Optional[Finite] = Field(None, description="Safe stop when the measurement rises "
                                                      "above this; null: no upper limit.")

    @model_validator(mode="after")
    def _consistent(self):
        if not abs(self.bias) < self.amplitude:
            raise ValueError(f"bias: |bias| must be < amplitude {self.amplitude!r} (got "
                             f"{self.bias!r}): the levels rest + bias +- d straddle rest")
        if self.cycles < MIN_STEADY_CYCLES:
            raise ValueError(f"cycles: must be >= {MIN_STEADY_CYCLES}, the steady cycles the "
                             f"analysis needs (got {self.cycles})")
        steps = self.max_duration / self.h
        if abs(steps - round(steps)) > _WHOLE * max(1.0, steps) or round(steps) < 2:
            raise ValueError(f"max_duration: must be a whole number (>= 2) of steps h = "
                             f"{self.h!r} (got {self.max_duration!r})")
        if self.y_min is not None and not self.y_min < self.setpoint - self.hysteresis:
            raise ValueError(f"y_min: must be below setpoint - hysteresis = "
                             f"{self.setpoint - self.hysteresis!r} (got {self.y_min!r})")
        if self.y_max is not None and not self.y_max > self.setpoint + self.hysteresis:
            raise ValueError(f"y_max: must be above setpoint + hysteresis = "
                             f"{self.setpoint + self.hysteresis!r} (got {self.y_max!r})")
        return self

    @property
    def max_steps(self):
        """Relay steps before the time limit: ``max_duration/h``."""
        return int(round(self.max_duration / self.h))

    @property
    def high(self):
        """The high level ``rest + bias + d``."""
        return self.rest + self.bias + self.amplitude

    @property
    def low(self):
        """The low level ``rest + bias - d``."""
        return self.rest + self.bias - self.amplitude


def make_relay(**values: Any) -> RelayExperiment:
    """A :class:`RelayExperiment` from keyword arguments, with one-line errors.

    Unknown names and wrong types raise ``TypeError``, bad values ``ValueError``,
    each naming the key (``amplitude: must be > 0 (got -1.0)``).

    Examples
    --------
    >>> make_relay(h=0.01, setpoint=1.0, amplitude=2.0, max_duration=30.0).max_steps
    3000
    >>> make_relay(h=0.01, setpoint=1.0, amplitude=2.0, bias=3.0, max_duration=30.0)
    Traceback (most recent call last):
    ...
    ValueError: bias: |bias| must be < amplitude 2.0 (got 3.0): the levels rest + bias +- d straddle rest
    """
    return parse(RelayExperiment, values)


def load_relay(path: str | os.PathLike[str]) -> RelayExperiment:
    """Read a relay experiment from a YAML file; every problem is a one-line
    :class:`~tuner.errors.ConfigError` naming the file and the key."""
    from tuner._schema import validate_file

    return validate_file(RelayExperiment, path)


class _Relay:
    """The relay step as the simulator runs it (the exports render the same rule,
    :mod:`tuner.export.relay_step`, and the tests hold them to each other)."""

    def __init__(self, plan):
        self.plan = plan
        self.state = 0    # +1 high, -1 low, 0 before the first step
        self.stop = 0     # index into STOP_REASONS
        self.steps = 0    # relay outputs so far
        self.cycles = 0   # up-switches so far

    def step(self, y):
        p = self.plan
        if self.stop:
            return p.rest
        e = p.setpoint - y
        if self.steps >= p.max_steps:
            self.stop = STOP_REASONS.index("time limit")
            return p.rest
        if (p.y_min is not None and y < p.y_min) or (p.y_max is not None and y > p.y_max):
            self.stop = STOP_REASONS.index("output limit")
            return p.rest
        if self.state == 0:
            self.state = 1 if e >= 0.0 else -1
        if self.state < 0 and e > p.hysteresis:
            self.state = 1
            self.cycles += 1
        if self.state > 0 and e < -p.hysteresis:
            self.state = -1
        if self.cycles > p.cycles:
            self.stop = STOP_REASONS.index("done")
            return p.rest
        self.steps += 1
        return p.high if self.state > 0 else p.low


@dataclass(frozen=True)
class RelayRun:
    """A simulated relay experiment: a log and why it ended.

    Attributes
    ----------
    t, u, y, r : ndarray, shape (n,)
        Sample times ``k*h``, relay output, measured plant output (with the
        settings' sensor noise) and the set-point; the last sample is the one
        where the relay stopped (``u = rest``).
    stop : str
        One of :data:`STOP_REASONS` (``"running"`` never: the run ends with the stop).
    experiment : RelayExperiment
    settings : SimulationSettings
        The plant side of the run (``h`` and ``horizon`` the plan's).
    """

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    r: np.ndarray
    stop: str
    experiment: RelayExperiment
    settings: object

    def log(self):
        """The run as an :class:`~tuner.logs.ExperimentLog` (``t, u, y, r``)."""
        from tuner.logs import log_from_arrays

        return log_from_arrays(self.t, self.u, self.y, self.r)

    def columns(self):
        """``{"t", "u", "y", "r"}``: what a log CSV holds (:func:`tuner.io.write_csv`)."""
        return {"t": self.t, "u": self.u, "y": self.y, "r": self.r}


def _relay_settings(plan, settings, overrides):
    """SimulationSettings of a relay run: ``h`` and ``horizon`` the plan's, ``dt_kin``
    by default ``h``; settings other than :data:`RELAY_SETTINGS` are refused."""
    from dataclasses import fields

    from tuner.settings import SimulationSettings, make_settings

    if settings is not None and not isinstance(settings, SimulationSettings):
        raise TypeError(f"settings: expected SimulationSettings or None (got "
                        f"{type(settings).__name__})")
    base = SimulationSettings() if settings is None else settings
    given = {f.name for f in fields(SimulationSettings)
             if getattr(base, f.name) != getattr(SimulationSettings(), f.name)} | set(overrides)
    known = {f.name for f in fields(SimulationSettings)}
    for name in sorted(given):
        if name in known and name not in RELAY_SETTINGS:
            raise TypeError(f"{name}: not a setting of a relay run (the relay experiment gives h "
                            f"and max_duration; a run takes {', '.join(RELAY_SETTINGS)})")
    dt_kin = overrides.pop("dt_kin", None)
    if dt_kin is None:
        dt_kin = base.dt_kin if "dt_kin" in given else plan.h
    return make_settings(base, **overrides, h=plan.h, horizon=plan.max_duration, dt_kin=dt_kin)


def simulate_relay(experiment: RelayExperiment, *, settings: SimulationSettings | None = None,
                   **overrides: Any) -> RelayRun:
    """Run a relay experiment on a plant, as the hardware would (see the module docstring).

    Parameters
    ----------
    experiment : RelayExperiment
    settings : SimulationSettings, optional
        The plant side: ``plant`` (default the paper's robot), ``dt_kin``,
        ``motor_tau``, ``disturbance``, ``noise_std``, ``seed``, ... (:data:`RELAY_SETTINGS`).
    **overrides
        Those settings by name (``plant=`` a mapping, a python-control system or a Plant).

    Returns
    -------
    RelayRun

    Raises
    ------
    TypeError
        A setting that is not one of :data:`RELAY_SETTINGS`, or an unknown one.
    ValueError
        A bad setting or a plant that cannot be sampled at ``dt_kin``.
    """
    from tuner.loop import describe

    if not isinstance(experiment, RelayExperiment):
        raise TypeError(f"experiment: expected a RelayExperiment (got {type(experiment).__name__})")
    s = _relay_settings(experiment, settings, dict(overrides))
    loop = describe(s)
    dyn = loop.dynamics
    a, b, c = dyn.matrices()
    noise = loop.inputs.ref - loop.inputs.seen  # the settings' seeded sensor noise
    dist = loop.inputs.dist
    z = np.array(loop.z0, dtype=float)
    line = deque([0.0] * dyn.delay)  # inputs of the last `delay` steps, oldest first
    lagged = 0.0
    relay = _Relay(experiment)
    n = s.steps
    ys, us = np.empty(n + 1), np.empty(n + 1)
    for k in range(n + 1):
        ys[k] = float(c @ z) + noise[k]
        us[k] = relay.step(ys[k])
        if relay.stop:
            break
        v = us[k] - experiment.rest
        if dyn.has_lag:
            lagged = lagged + dyn.beta * (v - lagged)
            v = lagged
        v = v + dist[k]
        if dyn.delay:
            line.append(v)
            v = line.popleft()
        z = a @ z + b * v
    m = k + 1  # the relay stops at the latest at k = max_steps (the time limit)
    t = s.h * np.arange(m)
    arrays = (t, us[:m], ys[:m], np.full(m, float(experiment.setpoint)))
    for arr in arrays:
        arr.setflags(write=False)
    return RelayRun(*arrays, stop=STOP_REASONS[relay.stop], experiment=experiment, settings=s)
