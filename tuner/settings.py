"""Simulation settings: one frozen, validated record of everything a run depends on.

Defaults are the paper's loop ("paper mode", SPEC section 1). Unknown names raise
``TypeError``; bad values raise ``ValueError`` naming the setting.
"""

import os
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any
from pathlib import Path

from tuner._checks import check_number, did_you_mean, plain
from tuner.defaults import NEUTRAL_STRUCTURE, STRUCTURE_PARAMETERS, WHEEL_RADIUS
from tuner.limits import MAX_STEPS
from tuner.metrics import CONVENTIONS
from tuner.numerics import DERIVATIVE_RULES, INTEGRAL_RULES
from tuner.schedule import RUNTIME_SIGNALS, check_breakpoints

__all__ = ["ANTI_WINDUP", "DEPRECATED_SETTINGS", "DERIVATIVE_INPUTS", "PAPER_DEFAULTS",
           "PLANT_DEFAULTS", "REFERENCE_SHAPES", "SCHEDULE_CHOICES", "START_NOTES", "STARTS", "SimulationSettings",
           "make_settings",
           "rename_deprecated"]

REFERENCE_SHAPES = ("step", "ramp", "sine", "csv")
#: Old setting names still accepted (with a ``FutureWarning``) -> their new names.
#: "scenario" now means only a named, weighted setting of an objective.
DEPRECATED_SETTINGS = {"scenario": "reference_shape"}
ANTI_WINDUP = ("none", "clamping", "back-calculation")
DERIVATIVE_INPUTS = ("error", "measurement")
#: ``schedule_signal``: fixed gains, or a signal read at every sample.
SCHEDULE_CHOICES = ("none",) + RUNTIME_SIGNALS
#: How the controller starts: with a made-up past at the first sample (the paper's
#: convention: no derivative kick) or already running with the loop at rest.
STARTS = ("at-rest", "running")
#: What each start means, in the words every output uses.
START_NOTES = {
    "at-rest": "start at-rest: the controller starts at the first sample with a made-up past "
               "(its first derivative is 0: no derivative kick at a set-point step; the "
               "paper's convention)",
    "running": "start running: the loop was at rest with the controller running before t = 0 "
               "(the first step sees the set-point jump: the derivative kick is included)",
}
#: The settings whose default depends on the plant: the paper's robot's value, and the
#: value for any other plant (``"h"``: the controller step itself, or a discrete plant's
#: own sample time).
PLANT_DEFAULTS = {"dt_kin": (0.02, "h"), "integral": ("simpson-paper", "trapezoid"),
                  "start": ("at-rest", "running")}
#: Defaults that are the paper's robot's and apply to any plant (named by ``tuner
#: validate`` when the plant is another).
PAPER_DEFAULTS = ("h", "horizon")


@dataclass(frozen=True)
class SimulationSettings:
    """Settings of one closed-loop simulation.

    Parameters
    ----------
    h : float
        Controller step (s). Paper: 0.01.
    horizon : float
        Simulated time (s), a multiple of ``h``. Paper: 30.
    dt_kin : float or None
        Kinematic (plant) step (s). ``None`` (default): the paper's 0.02, twice
        ``h``, for the paper's robot; ``h`` (the consistent mode: the plant in real
        time) for any other continuous plant, a discrete plant's own ``dt``.
    r : float
        Wheel radius (m) of the default plant, the paper's robot. Paper: 0.05.
    plant : Plant, python-control system, mapping or None
        The plant (see :mod:`tuner.plant`): a :class:`~tuner.plant.Plant`, a
        python-control ``TransferFunction`` or ``StateSpace`` (continuous,
        sampled by zero-order hold at ``dt_kin``, or discrete with
        ``dt == dt_kin``), or a plant mapping such as
        ``{"tf": {"num": [1], "den": [1, 1]}, "delay": 0.1}``. ``None`` (default)
        is the paper's robot ``r/s`` with wheel radius ``r``; a robot plant
        without delay is stored as ``None`` with its ``r``.
    x0 : float
        Initial distance (m) of the robot; other plants start at rest (state 0).
    integral : str or None
        Integral rule, one of ``tuner.numerics.INTEGRAL_RULES``. ``None`` (default):
        the paper's ``simpson-paper`` for the robot, the time-invariant ``trapezoid``
        for any other plant (so that margins, Ms and Mt are defined).
    derivative : str
        Derivative rule, one of ``tuner.numerics.DERIVATIVE_RULES``.
    derivative_filter : float
        First-order derivative filter time constant ``Tf`` (s); 0 = off.
    derivative_on : {"error", "measurement"}
        Differentiate the error (paper) or minus the measured distance (no
        derivative kick on reference changes; the same as ``derivative_weight = 0``).
    setpoint_weight : float
        Set-point weight ``b`` of the proportional term, ``kp*(b*r - y)`` (2-DOF PID);
        1 (default): the error.
    derivative_weight : float
        Set-point weight ``c`` of the derivative term, ``kd*D(c*r - y)``; 1 (default):
        the error, 0: the derivative on the measurement.
    feedforward : float
        Static reference feedforward gain ``kff``: ``kff*r`` added to the command;
        0 (default) = off.
    disturbance_feedforward : float
        Gain ``kdff`` of the measured load disturbance fed forward, ``kdff*d`` added
        to the command (``-1`` cancels a disturbance at the plant input); needs
        ``disturbance_measured``. 0 (default) = off.
    disturbance_measured : bool
        Whether the load disturbance ``disturbance`` is measured (the disturbance
        feedforward sees it). Default: false.
    schedule_signal : {"none", "reference", "measurement"}
        Gain scheduling on a signal the controller reads at every sample (see
        :mod:`tuner.schedule`): the gains given to the simulator are then tables, one
        value per breakpoint, interpolated linearly at each sample on the set-point or
        on the measured output; the integral term integrates ``ki*e`` (bumpless).
        ``"none"`` (default): fixed gains.
    schedule_breakpoints : list of float
        The schedule's breakpoints (at least two, strictly increasing); empty without a
        schedule.
    reference_shape : {"step", "ramp", "sine", "csv"}
        What the hand does: hold at ``ref``; move away at ``ramp_speed``; move as
        ``ref + sine_amplitude*sin(2*pi*sine_frequency*t)``; follow the samples of
        ``reference_csv`` (columns ``t,ref``; linear interpolation, held at the end).
    ref : float
        Reference distance (m), the step target. Paper: 1.
    ramp_speed, sine_amplitude, sine_frequency : float
        Parameters of the moving references (m/s, m, Hz).
    reference_csv : str or None
        Path of the sampled reference for ``reference_shape="csv"``.
    disturbance : float
        Constant wheel-speed bias (rad/s) added to the applied command from
        ``disturbance_start`` on (wheel slip, miscalibration).
    disturbance_start : float
        Time the disturbance starts (s).
    noise_std : float
        Standard deviation of the distance-sensor noise (m); 0 = off.
    seed : int
        Seed of the noise generator (same seed, same noise).
    w_max : float or None
        Wheel-speed limit (rad/s); ``None`` = unlimited.
    anti_windup : {"none", "clamping", "back-calculation"}
        Anti-windup when ``w_max`` is set. Clamping holds the integral while the
        output is saturated and the error pushes further into saturation;
        back-calculation feeds ``(w_sat - u)/Tt`` back into the integral.
    tracking_time : float or None
        Back-calculation time constant ``Tt`` (s); ``None`` = Åström's rule
        ``sqrt(Ti*Td)`` (``Ti`` for PI), per gain triple.
    accel_max : float or None
        Wheel acceleration limit (rad/s^2), applied per kinematic step.
    motor_tau : float
        First-order motor lag time constant (s); 0 = off.
    start : {"at-rest", "running"} or None
        How the controller starts. ``"at-rest"``: at the first sample, with a made-up
        past (every rule's start-up steps: no derivative at ``m = 1``, so a set-point
        step gives no derivative kick); the paper's convention. ``"running"``: the
        loop has been running at rest (zero error, every controller state zero) and
        the set-point steps at ``t = 0``, so the derivative sees the jump, as in
        python-control's ``feedback(C*P)`` step response. ``None`` (default):
        ``"at-rest"`` for the paper's robot, ``"running"`` for any other plant.
    band : float
        Settling band as a fraction of the step. Default 0.02.
    convention : {"reference", "final-value", "peak-error"}
        Metric convention (see :mod:`tuner.metrics`).
    """

    h: float = 0.01
    horizon: float = 30.0
    dt_kin: float | None = None
    r: float = WHEEL_RADIUS
    plant: object = None
    x0: float = 0.0
    integral: str | None = None
    derivative: str = "backward3"
    derivative_filter: float = 0.0
    derivative_on: str = "error"
    setpoint_weight: float = 1.0
    derivative_weight: float = 1.0
    feedforward: float = 0.0
    disturbance_feedforward: float = 0.0
    disturbance_measured: bool = False
    schedule_signal: str = "none"
    schedule_breakpoints: tuple = ()
    reference_shape: str = "step"
    ref: float = 1.0
    ramp_speed: float = 0.2
    sine_amplitude: float = 0.2
    sine_frequency: float = 0.1
    reference_csv: str | None = None
    disturbance: float = 0.0
    disturbance_start: float = 0.0
    noise_std: float = 0.0
    seed: int = 0
    w_max: float | None = None
    anti_windup: str = "clamping"
    tracking_time: float | None = None
    accel_max: float | None = None
    motor_tau: float = 0.0
    start: str | None = None
    band: float = 0.02
    convention: str = "reference"

    def __post_init__(self):
        self._normalise_plant()
        self._plant_defaults()
        for name in ("h", "horizon", "dt_kin", "r"):
            check_number(name, getattr(self, name), positive=True)
        for name in ("x0", "ref", "ramp_speed", "sine_amplitude", "disturbance",
                     "setpoint_weight", "derivative_weight", "feedforward",
                     "disturbance_feedforward"):
            check_number(name, getattr(self, name))
        self._check_structure()
        self._check_schedule()
        for name in ("sine_frequency", "disturbance_start", "noise_std", "derivative_filter",
                     "motor_tau"):
            check_number(name, getattr(self, name), nonnegative=True)
        for name in ("w_max", "tracking_time", "accel_max"):
            if getattr(self, name) is not None:
                check_number(name, getattr(self, name), positive=True)
        check_number("band", self.band, positive=True)
        if self.band >= 1:
            raise ValueError(f"band: must be < 1 (a fraction of the step; got {plain(self.band)!r})")
        steps = self.horizon / self.h
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
            raise ValueError(f"horizon: must be a whole number of steps h={self.h} (got {plain(self.horizon)!r})")
        if round(steps) < 2:
            raise ValueError(f"horizon: must hold at least 2 steps of h (got {plain(self.horizon)!r})")
        if round(steps) > MAX_STEPS:
            raise ValueError(f"horizon: at most {MAX_STEPS:,} steps of h (got {round(steps):,}: "
                             f"horizon {plain(self.horizon)!r}, h {plain(self.h)!r})")
        _choice("integral", self.integral, INTEGRAL_RULES)
        _choice("derivative", self.derivative, DERIVATIVE_RULES)
        _choice("derivative_on", self.derivative_on, DERIVATIVE_INPUTS)
        _choice("reference_shape", self.reference_shape, REFERENCE_SHAPES)
        _choice("anti_windup", self.anti_windup, ANTI_WINDUP)
        _choice("convention", self.convention, CONVENTIONS)
        check_number("seed", self.seed, integer=True, nonnegative=True)
        if self.reference_shape == "csv":
            if self.reference_csv is None:
                raise ValueError("reference_csv: required when reference_shape is 'csv'")
            path = Path(self.reference_csv)
            if not path.is_file():
                raise ValueError(f"reference_csv: no such file {str(path)!r}")

    def _check_structure(self):
        if not isinstance(self.disturbance_measured, bool):
            raise TypeError(f"disturbance_measured: must be true or false "
                            f"(got {plain(self.disturbance_measured)!r})")
        if self.derivative_on == "measurement" and self.derivative_weight not in (0.0, 1.0):
            raise ValueError(f"derivative_weight: derivative_on 'measurement' is derivative_weight "
                             f"0; give one of them (got {plain(self.derivative_weight)!r})")
        if self.disturbance_feedforward != 0 and not self.disturbance_measured:
            raise ValueError("disturbance_feedforward: needs disturbance_measured: true (the "
                             "feedforward acts on the measured disturbance)")

    def _check_schedule(self):
        _choice("schedule_signal", self.schedule_signal, SCHEDULE_CHOICES)
        if self.schedule_signal == "none":
            if len(self.schedule_breakpoints):
                raise ValueError("schedule_breakpoints: given without a schedule; set "
                                 "schedule_signal (reference or measurement)")
            object.__setattr__(self, "schedule_breakpoints", ())
            return
        object.__setattr__(self, "schedule_breakpoints",
                           check_breakpoints("schedule_breakpoints", self.schedule_breakpoints))
        if self.anti_windup == "back-calculation" and self.w_max is not None \
                and self.tracking_time is None:
            raise ValueError("tracking_time: back-calculation with a gain schedule needs a fixed "
                             "tracking_time (the default sqrt(Ti*Td) changes with the gains)")

    @property
    def scheduled(self):
        """Whether the gains follow a signal at run time (:mod:`tuner.schedule`)."""
        return self.schedule_signal != "none"

    def without_schedule(self):
        """These settings with fixed gains: a scheduled loop's frozen operating points
        (each breakpoint's gains held) run in it."""
        return make_settings(self, schedule_signal="none", schedule_breakpoints=())

    @property
    def c_weight(self):
        """The derivative's set-point weight ``c`` in effect: 0 with ``derivative_on =
        "measurement"``, else ``derivative_weight``."""
        return 0.0 if self.derivative_on == "measurement" else float(self.derivative_weight)

    @property
    def two_degrees(self):
        """Whether the reference enters other than through the error: a set-point weight
        other than 1 or a feedforward (the derivative on the measurement excepted, the
        paper's other option)."""
        return any(getattr(self, STRUCTURE_PARAMETERS[p]) != NEUTRAL_STRUCTURE[p]
                   for p in ("b", "c", "kff", "kdff"))

    def _plant_defaults(self):
        """Resolve the plant-dependent defaults (:data:`PLANT_DEFAULTS`); remember which
        were defaulted, so that :func:`make_settings` resolves them again for a new plant."""
        robot = self.is_robot
        defaulted = []
        for name, (paper, other) in PLANT_DEFAULTS.items():
            if getattr(self, name) is None:
                value = paper if robot else other
                if value == "h":  # a discrete plant's own sample time, else the step h
                    value = self.plant.dt if not self.plant.continuous else self.h
                object.__setattr__(self, name, value)
                defaulted.append(name)
        _choice("start", self.start, STARTS)
        object.__setattr__(self, "_defaulted", tuple(defaulted))

    @property
    def is_robot(self):
        """Whether the plant is the paper's robot (the default plant, or ``Plant.robot``)."""
        return self.plant is None or self.plant.is_robot

    @property
    def defaulted(self):
        """The plant-dependent settings (:data:`PLANT_DEFAULTS`) that took their default."""
        return self._defaulted

    def paper_defaults(self, given=()):
        """``{name: value}`` of the settings at a default of the paper's robot although the
        plant is another: :data:`PAPER_DEFAULTS` not in ``given`` (empty for the robot)."""
        if self.is_robot:
            return {}
        return {name: getattr(self, name) for name in PAPER_DEFAULTS if name not in given}

    def _normalise_plant(self):
        from tuner.plant import as_plant

        plant = as_plant(self.plant)
        if plant is not None and plant.is_robot and plant.delay == 0:
            # the robot without delay is the default plant: one home for r
            if self.r not in (WHEEL_RADIUS, plant.robot_r):
                raise ValueError(f"r: {plain(self.r)!r} conflicts with the robot plant's r = "
                                 f"{plant.robot_r!r}; give the wheel radius once")
            object.__setattr__(self, "r", plant.robot_r)
            plant = None
        object.__setattr__(self, "plant", plant)
        if plant is not None:
            if self.r != WHEEL_RADIUS:
                raise ValueError(f"r: the wheel radius belongs to the default robot plant; with "
                                 f"plant set it is unused (got r = {plain(self.r)!r})")
            if self.x0 != 0 and not plant.is_robot:
                raise ValueError(f"x0: a plant other than the robot starts at rest with output 0 "
                                 f"(got x0 = {plain(self.x0)!r})")

    @property
    def steps(self):
        """Number of controller steps ``N`` (samples ``k = 0 .. N``)."""
        return int(round(self.horizon / self.h))

    def to_dict(self):
        """Plain dict of all settings (the plant as its mapping, ``None`` for the robot)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        if self.plant is not None:
            out["plant"] = self.plant.to_config()
        return out


def make_settings(settings: "SimulationSettings | None" = None,
                  **overrides: Any) -> "SimulationSettings":
    """Build :class:`SimulationSettings`, rejecting unknown names with ``TypeError``.

    Parameters
    ----------
    settings : SimulationSettings or None
        Base settings (default: paper mode).
    **overrides
        Settings to change, by name.

    Examples
    --------
    >>> s = make_settings(integral="trapezoid", dt_kin=0.01)
    >>> s.integral, s.dt_kin, s.h
    ('trapezoid', 0.01, 0.01)
    >>> make_settings(dt_kinn=0.01)
    Traceback (most recent call last):
    ...
    TypeError: unknown setting 'dt_kinn' (did you mean 'dt_kin'?); known settings: ...
    """
    overrides = dict(rename_deprecated(overrides))
    known = {f.name for f in fields(SimulationSettings)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise TypeError(
            f"unknown setting {unknown[0]!r}{did_you_mean(unknown[0], known)}; known settings: "
            f"{', '.join(sorted(known))}"
        )
    # shallow: the plant stays a Plant (asdict would take it apart); the plant-dependent
    # defaults are resolved again (another plant may have other ones)
    base = ({f.name: getattr(settings, f.name) for f in fields(settings)
             if f.name not in settings.defaulted} if settings is not None else {})
    base.update(overrides)
    return SimulationSettings(**base)


def rename_deprecated(mapping: Mapping[str, Any], where: str = "") -> Mapping[str, Any]:
    """``mapping`` with deprecated setting names replaced by their new names.

    Each old name found warns once with a ``FutureWarning``; giving both the old and
    the new name is an error.

    Parameters
    ----------
    mapping : dict
        Settings by name.
    where : str
        Prefix of the names in messages (a config path such as ``"simulation."``).

    Examples
    --------
    >>> import warnings
    >>> with warnings.catch_warnings():
    ...     warnings.simplefilter("ignore", FutureWarning)
    ...     rename_deprecated({"scenario": "ramp", "h": 0.01})
    {'reference_shape': 'ramp', 'h': 0.01}
    """
    old = [k for k in mapping if k in DEPRECATED_SETTINGS]
    if not old:
        return mapping
    for name in old:
        new = DEPRECATED_SETTINGS[name]
        if new in mapping:
            raise ValueError(f"{where}{name}: deprecated name of {new}, which is also given; "
                             f"keep only {new}")
        warnings.warn(f"{where}{name} is deprecated; use {new}", FutureWarning,
                      stacklevel=_outside_stacklevel())
    return {DEPRECATED_SETTINGS.get(k, k): v for k, v in mapping.items()}


def _outside_stacklevel():
    """``stacklevel`` of the first caller outside tuner and pydantic (where a warning belongs)."""
    import sys

    inside = (str(Path(__file__).resolve().parent), f"{os.sep}pydantic{os.sep}")
    frame, level = sys._getframe(1), 1
    while frame is not None and any(p in frame.f_code.co_filename for p in inside):
        frame, level = frame.f_back, level + 1
    return level


def _choice(name, value, options):
    if value not in options:
        raise ValueError(f"{name}: unknown value {plain(value)!r}; expected one of {', '.join(options)}")
