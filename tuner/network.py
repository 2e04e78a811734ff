"""Several PID loops around one plant, described once.

A :class:`Network` is a plant with named inputs and outputs (a python-control
``StateSpace`` or ``TransferFunction``, MIMO or not, a python-control
``NonlinearIOSystem``, or a :class:`~tuner.nonlinear.NonlinearPlant`), named signals
(set-points, disturbances, a hand's path), and :class:`Controller` s. Each controller
names

- the plant output it ``measures``,
- where its ``setpoint`` comes from: a signal, a number, or another controller's
  output (a cascade: the inner loop's set-point is the outer controller's command),
- what it ``drives``: a plant input, or a mix ``{input: coefficient}`` (the robot's
  wheels: ``w_r = w + dw``, ``w_l = w - dw``), or nothing when it only sets another
  loop's set-point.

Plant inputs that no controller drives take a signal (``inputs={"d": "load"}``).
Names are python-control's: a plant's ``input_labels`` and ``output_labels``.

At sample ``k`` (time ``t_k = k*h``), in this order:

1. the outputs ``y_k = g(t_k, x_k, u)`` (``C x_k + D u`` for a linear plant);
2. the controllers, outer before inner: ``e = r - y`` (``y - r`` for
   ``action="direct"``), then the PID of :mod:`tuner.numerics` with its integral and
   derivative rules, the derivative filter and the output limit with its anti-windup,
   all as the single-loop simulator has them;
3. the mixing and each input's limit (``input_limits``);
4. the plant over one plant step ``dt_kin`` with the inputs held: exactly (zero-order
   hold) for a linear plant, by the integrator of :mod:`tuner.nonlinear` otherwise.

:meth:`Network.check` refuses, in one line, what cannot be simulated: an unknown or
unconnected name, an input driven twice, a controller cycle, an output that depends on
a driven input at the same instant (an algebraic loop), a dimension mismatch.
:mod:`tuner.network_sim` runs it.
"""

import math
import numbers
from dataclasses import dataclass, field, replace
from typing import Any, Mapping, Sequence

import numpy as np

from tuner._checks import plain
from tuner.nonlinear import NonlinearPlant, check_integrator, nonlinear_plant
from tuner.numerics import DERIVATIVE_RULES, INTEGRAL_RULES
from tuner.settings import PLANT_DEFAULTS, STARTS

__all__ = ["ACTIONS", "ANTI_WINDUP", "GAIN_NAMES", "Controller", "Network", "NetworkError",
           "feedthrough"]

#: How a controller forms its error: ``reverse`` ``e = r - y`` (a positive error drives
#: the output up), ``direct`` ``e = y - r``.
ACTIONS = ("reverse", "direct")
#: Anti-windup of a controller's output limit (the single-loop simulator's rules).
ANTI_WINDUP = ("clamping", "none")
#: A controller's gains, in the order of every gain array.
GAIN_NAMES = ("kp", "ki", "kd")


class NetworkError(ValueError):
    """A network that cannot be simulated, said in one line."""


def _finite(value, key, minimum=None, allow_inf=False):
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise NetworkError(f"{key}: expected a number (got {value!r})")
    v = float(value)
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise NetworkError(f"{key}: expected a finite number (got {plain(value)!r})")
    if minimum is not None and not v >= minimum:
        raise NetworkError(f"{key}: expected a value >= {minimum:g} (got {plain(value)!r})")
    return v


@dataclass(frozen=True)
class Controller:
    """One PID loop of a :class:`Network`.

    Parameters
    ----------
    name : str
    measures : str
        The plant output it measures.
    setpoint : str or float
        A signal's name, another controller's name (a cascade) or a constant.
    drives : str or mapping or None
        A plant input, ``{input: coefficient}`` (mixing), or None (the controller only
        sets other loops' set-points).
    kp, ki, kd : float
        Gains (defaults of a simulation; engines tune them).
    action : {"reverse", "direct"}
    integral, derivative : str or None
        Rules of :mod:`tuner.numerics`; None takes the network's.
    tf : float
        Derivative filter time constant (s); 0 is no filter.
    limit : float
        Output limit ``|c| <= limit`` (inf: none).
    anti_windup : {"clamping", "none"}
    every : int
        The controller's own step is ``every*h`` (a multi-rate network): its PID, rules,
        filter and rate limit run at the samples ``k`` with ``k % every == 0`` (its step
        ``k // every + 1``) and its output is held between them; 1: every sample.
    rate_limit : float
        Largest rate of change of the command (units per second; inf: none), applied
        after the limit as the single loop's ``accel_max``: at most
        ``rate_limit*every*dt_kin`` per controller step.
    lag : float
        Time constant (s) of a first-order actuator lag after the rate limit (0: none),
        exact for the held command over ``dt_kin`` as the single loop's ``motor_tau``.
        What the plant inputs and a cascade's inner set-point read is the command after
        the rate limit and the lag; the stored command (and the loop's metrics' ``w``) is
        the controller's output before them, as in the single loop.
    """

    name: str
    measures: str
    setpoint: Any = 0.0
    drives: Any = None
    kp: float = 0.0
    ki: float = 0.0
    kd: float = 0.0
    action: str = "reverse"
    integral: str | None = None
    derivative: str | None = None
    tf: float = 0.0
    limit: float = math.inf
    anti_windup: str = "clamping"
    every: int = 1
    rate_limit: float = math.inf
    lag: float = 0.0

    def __post_init__(self):
        where = f"controller {self.name!r}"
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise NetworkError(f"controller name: expected an identifier (got {self.name!r})")
        if not isinstance(self.measures, str):
            raise NetworkError(f"{where}: measures: expected an output name (got "
                               f"{self.measures!r})")
        for g in GAIN_NAMES:
            _finite(getattr(self, g), f"{where}: {g}")
        if self.action not in ACTIONS:
            raise NetworkError(f"{where}: action: unknown value {self.action!r}; expected one of "
                               f"{', '.join(ACTIONS)}")
        if self.integral is not None and self.integral not in INTEGRAL_RULES:
            raise NetworkError(f"{where}: integral: unknown rule {self.integral!r}; expected one "
                               f"of {', '.join(INTEGRAL_RULES)}")
        if self.derivative is not None and self.derivative not in DERIVATIVE_RULES:
            raise NetworkError(f"{where}: derivative: unknown rule {self.derivative!r}; expected "
                               f"one of {', '.join(DERIVATIVE_RULES)}")
        _finite(self.tf, f"{where}: tf", minimum=0.0)
        limit = _finite(self.limit, f"{where}: limit", allow_inf=True)
        if not limit > 0:
            raise NetworkError(f"{where}: limit: expected a value > 0 (got {plain(self.limit)!r})")
        if (isinstance(self.every, bool) or not isinstance(self.every, numbers.Integral)
                or self.every < 1):
            raise NetworkError(f"{where}: every: expected an integer >= 1 (got "
                               f"{plain(self.every)!r})")
        rate = _finite(self.rate_limit, f"{where}: rate_limit", allow_inf=True)
        if not rate > 0:
            raise NetworkError(f"{where}: rate_limit: expected a value > 0 (got "
                               f"{plain(self.rate_limit)!r})")
        _finite(self.lag, f"{where}: lag", minimum=0.0)
        if self.anti_windup not in ANTI_WINDUP:
            raise NetworkError(f"{where}: anti_windup: unknown value {self.anti_windup!r}; "
                               f"expected one of {', '.join(ANTI_WINDUP)}")
        if not (isinstance(self.setpoint, str) or (isinstance(self.setpoint, numbers.Real)
                                                   and not isinstance(self.setpoint, bool))):
            raise NetworkError(f"{where}: setpoint: expected a signal or controller name or a "
                               f"number (got {self.setpoint!r})")
        if isinstance(self.setpoint, numbers.Real):
            _finite(self.setpoint, f"{where}: setpoint")
        object.__setattr__(self, "drives", self._mix(self.drives, where))

    @staticmethod
    def _mix(drives, where):
        if drives is None:
            return ()
        if isinstance(drives, str):
            return ((drives, 1.0),)
        if isinstance(drives, Mapping):
            out = []
            for name, coef in drives.items():
                if not isinstance(name, str):
                    raise NetworkError(f"{where}: drives: input names must be strings "
                                       f"(got {name!r})")
                out.append((name, _finite(coef, f"{where}: drives: {name}")))
            if not out:
                raise NetworkError(f"{where}: drives: an empty mix; give None for a controller "
                                   f"that drives no input")
            return tuple(out)
        if isinstance(drives, tuple) and all(isinstance(p, tuple) and len(p) == 2
                                             for p in drives):
            return tuple((str(n), float(c)) for n, c in drives)
        raise NetworkError(f"{where}: drives: expected an input name, a mapping "
                           f"{{input: coefficient}} or None (got {drives!r})")

    @property
    def gains(self) -> tuple:
        return (float(self.kp), float(self.ki), float(self.kd))


@dataclass(frozen=True)
class _Linear:
    """A linear plant sampled at the plant step: ``x+ = A x + B u``, ``y = C x + D u``."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray


@dataclass(frozen=True)
class Network:
    """A plant, its signals and its controllers; see the module docstring.

    Parameters
    ----------
    plant : control.StateSpace, control.TransferFunction, control.NonlinearIOSystem or
        NonlinearPlant
    controllers : sequence of Controller
    signals : mapping of str to float or array_like, optional
        Named signals: a constant or the values at the samples ``k = 0 .. N`` (see
        :mod:`tuner.signals` for steps, ramps, sines and CSV columns, and
        :func:`tuner.robot_plane.hand_path` for a hand's paths).
    inputs : mapping of str to str or float, optional
        Plant inputs no controller drives: the signal (or constant) each takes.
    input_limits : mapping of str to float, optional
        ``|u_i| <= limit`` after the mixing (a wheel's speed limit); no anti-windup.
    h : float
        Controller step (s).
    horizon : float
        Simulated time (s); ``N = round(horizon/h)`` steps.
    dt_kin : float, optional
        The plant's step per sample (default ``h``; the paper's robot: ``2h``).
    x0 : array_like, optional
        Initial plant state (default the plant's ``x0`` or zeros).
    integral, derivative : str
        The controllers' rules unless a controller names its own (default
        ``trapezoid`` and ``backward3``, as the single loop has them for any plant but
        the paper's robot).
    start : {"at-rest", "running"}
        The controllers' start-up (:data:`tuner.settings.START_NOTES`; default
        ``running``, the single loop's for any plant but the paper's robot).
    integrator : {"rk4", "euler"}
    substeps : int
        Integrator steps per plant step (nonlinear plants).
    """

    plant: Any
    controllers: Sequence[Controller]
    signals: Mapping = field(default_factory=dict)
    inputs: Mapping = field(default_factory=dict)
    input_limits: Mapping = field(default_factory=dict)
    h: float = 0.01
    horizon: float = 30.0
    dt_kin: float | None = None
    x0: Any = None
    integral: str = PLANT_DEFAULTS["integral"][1]
    derivative: str = "backward3"
    start: str = PLANT_DEFAULTS["start"][1]
    integrator: str = "rk4"
    substeps: int = 4
    # what the back-ends derive from the network alone (its plan, a linearisation), kept
    # for the next gain set; not copied by dataclasses.replace
    _derived: dict = field(default_factory=dict, init=False, compare=False, repr=False)

    def derived(self, key: Any, make: Any) -> Any:
        """``make()`` once per network and ``key``: what a back-end derives from the
        network alone (its arrays, a linearisation), for every gain set after."""
        if key not in self._derived:
            self._derived[key] = make()
        return self._derived[key]

    def __post_init__(self):
        object.__setattr__(self, "controllers", tuple(self.controllers))
        object.__setattr__(self, "plant", _as_plant(self.plant))
        self.check()

    # -- names ----------------------------------------------------------------
    @property
    def linear(self) -> bool:
        """Whether the plant is linear (the exact analyses apply)."""
        return isinstance(self.plant, _LinearPlant)

    @property
    def input_names(self) -> tuple:
        return self.plant.inputs

    @property
    def output_names(self) -> tuple:
        return self.plant.outputs

    @property
    def names(self) -> tuple:
        """Controller names, in the order of every gain array."""
        return tuple(c.name for c in self.controllers)

    @property
    def parameters(self) -> tuple:
        """``"loop.kp"``, ... of every controller: the tuned parameters' names."""
        return tuple(f"{c.name}.{g}" for c in self.controllers for g in GAIN_NAMES)

    @property
    def steps(self) -> int:
        return int(round(self.horizon / self.h))

    @property
    def plant_step(self) -> float:
        return float(self.h if self.dt_kin is None else self.dt_kin)

    @property
    def order(self) -> tuple:
        """Controller indices in evaluation order (every set-point's source first)."""
        return self._order()

    def with_gains(self, gains: Mapping) -> "Network":
        """The network with some gains changed: ``{"outer.kp": 1.2, ...}``."""
        by = {c.name: c for c in self.controllers}
        changes: dict = {}
        for key, value in gains.items():
            name, _, g = str(key).rpartition(".")
            if name not in by or g not in GAIN_NAMES:
                raise NetworkError(f"gains: unknown parameter {key!r}; expected one of "
                                   f"{', '.join(self.parameters)}")
            changes.setdefault(name, {})[g] = _finite(value, f"gains: {key}")
        return replace(self, controllers=tuple(replace(c, **changes.get(c.name, {}))
                                               for c in self.controllers))

    def gain_array(self) -> np.ndarray:
        """The controllers' gains as one ``(n_controllers, 3)`` array."""
        return np.array([c.gains for c in self.controllers], dtype=float).reshape(-1, 3)

    # -- checks ---------------------------------------------------------------
    def check(self) -> None:
        """Refuse a network that cannot be simulated (:class:`NetworkError`)."""
        _finite(self.h, "h", minimum=0.0)
        if not self.h > 0:
            raise NetworkError(f"h: expected a step > 0 (got {plain(self.h)!r})")
        _finite(self.horizon, "horizon")
        if not self.horizon >= self.h:
            raise NetworkError(f"horizon: expected at least one step h = {self.h:g} "
                               f"(got {plain(self.horizon)!r})")
        if self.dt_kin is not None:
            _finite(self.dt_kin, "dt_kin")
            if not self.dt_kin > 0:
                raise NetworkError(f"dt_kin: expected a step > 0 (got {plain(self.dt_kin)!r})")
        if self.integral not in INTEGRAL_RULES:
            raise NetworkError(f"integral: unknown rule {self.integral!r}; expected one of "
                               f"{', '.join(INTEGRAL_RULES)}")
        if self.derivative not in DERIVATIVE_RULES:
            raise NetworkError(f"derivative: unknown rule {self.derivative!r}; expected one of "
                               f"{', '.join(DERIVATIVE_RULES)}")
        if self.start not in STARTS:
            raise NetworkError(f"start: unknown value {self.start!r}; expected one of "
                               f"{', '.join(STARTS)}")
        try:
            check_integrator(self.integrator, self.substeps)
        except ValueError as exc:
            raise NetworkError(str(exc)) from None
        if not self.controllers:
            raise NetworkError("controllers: a network needs at least one controller")
        for c in self.controllers:
            if not isinstance(c, Controller):
                raise NetworkError(f"controllers: expected Controller objects (got "
                                   f"{type(c).__name__})")
        names = self.names
        if len(set(names)) != len(names):
            raise NetworkError(f"controllers: names repeat ({', '.join(names)})")
        plant_names = set(self.input_names) | set(self.output_names)
        for s in self.signals:
            if not isinstance(s, str) or not s:
                raise NetworkError(f"signals: names must be non-empty strings (got {s!r})")
            if s in names:
                raise NetworkError(f"signals: {s!r} is also a controller's name")
        self._check_connections(names, plant_names)
        self._order()
        self._check_feedthrough()
        self.signal_table()  # the signals' lengths and values

    def _check_connections(self, names, plant_names):
        outputs, inputs = self.output_names, self.input_names
        driven: dict = {}
        for c in self.controllers:
            where = f"controller {c.name!r}"
            if c.measures not in outputs:
                raise NetworkError(f"{where}: measures: unknown output {c.measures!r}; the plant's "
                                   f"outputs are {', '.join(outputs)}")
            if isinstance(c.setpoint, str):
                if c.setpoint == c.name:
                    raise NetworkError(f"{where}: setpoint: a controller cannot set its own "
                                       f"set-point")
                if c.setpoint not in self.signals and c.setpoint not in names:
                    raise NetworkError(f"{where}: setpoint: unknown signal or controller "
                                       f"{c.setpoint!r}")
            for name, _ in c.drives:
                if name not in inputs:
                    raise NetworkError(f"{where}: drives: unknown input {name!r}; the plant's "
                                       f"inputs are {', '.join(inputs)}")
                driven.setdefault(name, []).append(c.name)
            if not c.drives and not any(o.setpoint == c.name for o in self.controllers):
                raise NetworkError(f"{where}: drives no input and sets no set-point: its "
                                   f"output is unconnected")
        for name, source in self.inputs.items():
            if name not in inputs:
                raise NetworkError(f"inputs: unknown plant input {name!r}; the plant's inputs "
                                   f"are {', '.join(inputs)}")
            if name in driven:
                raise NetworkError(f"inputs: {name!r} is driven by controller "
                                   f"{driven[name][0]!r} and also given a signal")
            if isinstance(source, str):
                if source not in self.signals:
                    raise NetworkError(f"inputs: {name}: unknown signal {source!r}")
            else:
                _finite(source, f"inputs: {name}")
        free = [i for i in inputs if i not in driven and i not in self.inputs]
        if free:
            raise NetworkError(f"inputs: plant input {free[0]!r} is unconnected; drive it by a "
                               f"controller or give it a signal (inputs: {{{free[0]}: ...}})")
        for name, limit in self.input_limits.items():
            if name not in inputs:
                raise NetworkError(f"input_limits: unknown plant input {name!r}")
            v = _finite(limit, f"input_limits: {name}", allow_inf=True)
            if not v > 0:
                raise NetworkError(f"input_limits: {name}: expected a value > 0 (got "
                                   f"{plain(limit)!r})")

    def _order(self):
        index = {c.name: i for i, c in enumerate(self.controllers)}
        order: list = []
        state = [0] * len(self.controllers)  # 0 new, 1 on the path, 2 done

        def visit(i, path):
            if state[i] == 2:
                return
            if state[i] == 1:
                cycle = " -> ".join(self.controllers[j].name for j in path + [i])
                raise NetworkError(f"controllers: set-points form a cycle ({cycle}): an "
                                   f"algebraic loop")
            state[i] = 1
            sp = self.controllers[i].setpoint
            if isinstance(sp, str) and sp in index:
                visit(index[sp], path + [i])
            state[i] = 2
            order.append(i)

        for i in range(len(self.controllers)):
            visit(i, [])
        return tuple(order)

    def _check_feedthrough(self):
        driven = {n for c in self.controllers for n, _ in c.drives}
        measured = {c.measures for c in self.controllers}
        d = feedthrough(self.plant)
        for i, out in enumerate(self.output_names):
            if out not in measured:
                continue
            for j, inp in enumerate(self.input_names):
                if inp in driven and d[i, j]:
                    raise NetworkError(f"output {out!r} depends on input {inp!r} at the same "
                                       f"instant, and a controller measures one and drives the "
                                       f"other: an algebraic loop")

    # -- run-time tables ------------------------------------------------------
    def signal_table(self) -> np.ndarray:
        """The signals at the samples, shape ``(n_signals, N + 1)`` (in ``signals`` order)."""
        n = self.steps + 1
        rows = []
        for name, value in self.signals.items():
            if isinstance(value, numbers.Real) and not isinstance(value, bool):
                rows.append(np.full(n, _finite(value, f"signals: {name}")))
                continue
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                raise NetworkError(f"signals: {name}: expected a number or an array of "
                                   f"numbers") from None
            if arr.shape != (n,):
                raise NetworkError(f"signals: {name}: expected {n} values, one per sample "
                                   f"k = 0 .. {n - 1} (got shape {arr.shape})")
            if not np.all(np.isfinite(arr)):
                raise NetworkError(f"signals: {name}: values must be finite")
            rows.append(arr)
        return np.array(rows, dtype=float).reshape(len(rows), n)

    def initial_state(self) -> np.ndarray:
        n = self.plant.nstates
        if self.x0 is None:
            return np.asarray(self.plant.x0, dtype=float).copy()
        try:
            x = np.asarray(self.x0, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise NetworkError(f"x0: expected {n} numbers (got {self.x0!r})") from None
        if x.size != n or not np.all(np.isfinite(x)):
            raise NetworkError(f"x0: expected {n} finite numbers (got {self.x0!r})")
        return x


@dataclass(frozen=True)
class _LinearPlant:
    """A linear plant with names (continuous, or discrete with its own step)."""

    sys: Any
    inputs: tuple
    outputs: tuple
    states: tuple
    x0: tuple
    # sampled models by step: the analysis asks for the same one at every gain set
    _sampled: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def nstates(self):
        return len(self.states)

    def feedthrough(self):
        return np.asarray(self.sys.D, dtype=float) != 0.0

    def sampled(self, dt):
        """``(A, B, C, D)`` at the plant step ``dt`` (python-control's zero-order hold)."""
        import control

        if dt in self._sampled:
            return self._sampled[dt]
        sys = self.sys
        if sys.isdtime(strict=True):
            if not math.isclose(float(sys.dt), dt, rel_tol=1e-12):
                raise NetworkError(f"plant: a discrete plant of step {float(sys.dt):g} s needs "
                                   f"dt_kin = {float(sys.dt):g} (got {dt:g})")
        else:
            sys = control.sample_system(sys, dt, method="zoh")
        model = _Linear(*(np.ascontiguousarray(np.asarray(m, dtype=float))
                          for m in (sys.A, sys.B, sys.C, sys.D)))
        self._sampled[dt] = model
        return model


def _nonlinear_feedthrough(plant):
    """Which outputs move with which inputs at the same instant (by perturbation at a few
    points): an output function that reads an input."""
    rng = np.random.default_rng(1)
    hit = np.zeros((plant.noutputs, plant.ninputs), dtype=bool)
    for _ in range(3):
        x = np.asarray(plant.x0, float) + rng.uniform(-0.5, 0.5, plant.nstates)
        u = rng.uniform(-0.5, 0.5, plant.ninputs)
        base = plant.measure(0.0, x, u)
        for j in range(plant.ninputs):
            du = u.copy()
            du[j] += 0.25
            hit[:, j] |= plant.measure(0.0, x, du) != base
    return hit


def _as_plant(value):
    import control

    if isinstance(value, (_LinearPlant, NonlinearPlant)):
        plant = value
    elif isinstance(value, (control.StateSpace, control.TransferFunction)):
        # before NonlinearIOSystem: an interconnection of linear systems is both
        sys = control.ss(value)
        plant = _LinearPlant(sys=sys, inputs=tuple(sys.input_labels),
                             outputs=tuple(sys.output_labels), states=tuple(sys.state_labels),
                             x0=tuple([0.0] * sys.nstates))
    elif isinstance(value, control.NonlinearIOSystem):
        plant = nonlinear_plant(value)
    else:
        raise NetworkError(f"plant: expected a python-control StateSpace, TransferFunction or "
                           f"NonlinearIOSystem, or a tuner NonlinearPlant (got "
                           f"{type(value).__name__})")
    return plant


def feedthrough(plant: Any) -> np.ndarray:
    """Boolean ``(n_outputs, n_inputs)``: which output reads which input directly."""
    if isinstance(plant, _LinearPlant):
        return plant.feedthrough()
    return _nonlinear_feedthrough(plant)
