"""The sampled closed loop, described once: every back-end is derived from this.

At controller step ``m = 1 .. N`` (sample ``k = m - 1``, time ``t_k = k*h``):

1. the controller sees ``e_m = seen_k - y_k`` (``seen`` is the reference minus
   sensor noise; ``y_k = C z_k`` is the plant output, the robot's distance ``x``);
2. it computes the command ``w_m = kp*e_m + ki*I_m + kd*D_m`` with the chosen
   integral and derivative rules (:mod:`tuner.numerics`), the derivative filter,
   saturation ``w_max`` and the anti-windup;
3. the actuator elements act between PID and plant, in this order, once per
   step: acceleration (rate) limit, first-order motor lag, then the input
   disturbance is added and the input delay applied;
4. the plant moves ``z_{k+1} = Ad z_k + Bd v_m`` with ``(Ad, Bd)`` the plant
   sampled at the plant step ``dt_kin`` (:meth:`tuner.plant.Plant.discretize`).

:func:`describe` builds the :class:`Loop` of a
:class:`~tuner.settings.SimulationSettings` once (memoised): the batch and
scalar simulator, the exact stability map, the CasADi engine and the
frequency-domain metrics all read it. Its :class:`Dynamics` is everything the
linear dynamics depend on; it is hashable and is the one cache key of the
stability map and the frequency response.
"""

import functools
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np

from tuner.limits import MAX_PLANT_ORDER, MAX_TABLE_BYTES, MAX_TABLE_ROWS
from tuner.models.actuator import lag_coefficient
from tuner.numerics import PERIOD, filter_coefficient, stencil_table
from tuner.plant import PlantError
from tuner.settings import SimulationSettings

__all__ = ["MAX_PLANT_ORDER", "Dynamics", "Loop", "LoopInputs", "check_order", "describe",
           "loop_inputs", "reference"]



@dataclass(frozen=True)
class Dynamics:
    """What the loop's linear dynamics depend on (the controller rules, the sampled
    plant and the linear actuator elements); hashable.

    Attributes
    ----------
    integral, derivative : str
        The rules (:mod:`tuner.numerics`).
    h : float
        Controller step (s).
    a, b, c : tuple
        The plant sampled at the plant step: ``Ad`` (rows), ``Bd``, ``C``.
    delay : int
        Input delay in steps.
    alpha : float
        Derivative filter coefficient (1 without filter).
    beta : float
        Motor lag coefficient (1 without lag).
    has_filter, has_lag : bool
    """

    integral: str
    derivative: str
    h: float
    a: tuple
    b: tuple
    c: tuple
    delay: int
    alpha: float
    beta: float
    has_filter: bool
    has_lag: bool

    @property
    def period(self):
        """Steps per period of the controller's stencils (2 for Simpson, else 1)."""
        return PERIOD[self.integral]

    @property
    def order(self):
        """Number of plant states."""
        return len(self.b)

    @property
    def lti(self):
        """Whether the loop is time-invariant once started (integral rule of period 1)."""
        return self.period == 1

    def matrices(self):
        """``(Ad, Bd, C)`` as float arrays."""
        return np.array(self.a, dtype=float), np.array(self.b, dtype=float), \
            np.array(self.c, dtype=float)

    def crossover_gain(self, points=2048):
        """``|P|`` of the sampled plant (without lag and delay) where its phase has
        turned by 180 degrees from its low-frequency value on ``(0, pi/h]``, else at
        the Nyquist frequency: the loop gain per unit of ``kp`` near where a P loop
        goes unstable. The robot's ``r*dt_kin/(z - 1)`` gives ``r*dt_kin/2``."""
        a, b, c = self.matrices()
        n = b.shape[0]
        z = np.exp(1j * np.linspace(0.0, np.pi, points + 1)[1:])
        sol = np.linalg.solve(z[:, None, None] * np.eye(n) - a,
                              np.broadcast_to(b.astype(complex), (points, n))[..., None])
        resp = sol[..., 0] @ c
        phase = np.unwrap(np.angle(resp))
        cross = np.flatnonzero(phase <= phase[0] - np.pi)
        gain = abs(resp[cross[0]] if cross.size else resp[-1])
        return float(gain) if np.isfinite(gain) and gain > 0 else 1.0


@dataclass(frozen=True)
class LoopInputs:
    """Per-step inputs of the loop that do not depend on the gains.

    Attributes
    ----------
    table : ndarray, shape (N + 2, 9)
        Stencils by step ``m`` (one extra step evaluates the command at the
        last sample).
    ref : ndarray, shape (N + 1,)
        Reference by sample ``k``.
    seen : ndarray, shape (N + 1,)
        Reference minus sensor noise by sample ``k`` (the controller's error is
        ``seen_k - y_k``).
    dref : ndarray, shape (N + 2,)
        Derivative-on-measurement correction by step ``m``: the derivative
        stencil applied to the reference (zero when differentiating the error).
    dist : ndarray, shape (N + 1,)
        Input disturbance by sample ``k``.
    dr : ndarray, shape (N + 2,)
        The derivative stencil applied to the reference by step ``m`` (``dref``
        whatever ``derivative_on``): a derivative weight ``c`` subtracts
        ``(1 - c)*dr`` from the error's derivative.
    dm : ndarray, shape (N + 1,)
        The disturbance as the controller measures it (``dist`` where
        ``disturbance_measured``, else zero): the disturbance feedforward's input.
    """

    table: np.ndarray
    ref: np.ndarray
    seen: np.ndarray
    dref: np.ndarray
    dist: np.ndarray
    dr: np.ndarray
    dm: np.ndarray


@dataclass(frozen=True)
class Loop:
    """The sampled loop of one setting (see the module docstring).

    Attributes
    ----------
    settings : SimulationSettings
    dynamics : Dynamics
    inputs : LoopInputs
    robot : bool
        The plant is the paper's robot without delay, simulated by its exact
        integrator update ``x + w*r*dt_kin`` (the paper's order of operations).
    z0 : ndarray
        Initial plant state; ``x0`` the initial output.
    w_max, dw_max : float
        Saturation and rate limit per plant step (``inf`` when off).
    linear : bool
        No saturation and no rate limit: the loop is linear in its state.
    """

    settings: object
    dynamics: Dynamics
    inputs: LoopInputs
    robot: bool
    z0: np.ndarray
    x0: float
    w_max: float
    dw_max: float

    @property
    def linear(self):
        """No saturation or rate limit (the exact stability analysis applies)."""
        return math.isinf(self.w_max) and math.isinf(self.dw_max)

    @property
    def step_size(self):
        """``ref_N - x0``, the step the metrics are relative to."""
        return float(self.inputs.ref[-1] - self.x0)


def reference(settings: SimulationSettings) -> np.ndarray:
    """Reference ``ref_k`` at the samples ``k = 0 .. N`` for the settings' reference shape.

    Parameters
    ----------
    settings : SimulationSettings

    Returns
    -------
    ndarray, shape (N + 1,)
    """
    s = settings
    t = np.arange(s.steps + 1) * s.h
    if s.reference_shape == "step":
        return np.full(t.shape, float(s.ref))
    if s.reference_shape == "ramp":
        return s.ref + s.ramp_speed * t
    if s.reference_shape == "sine":
        return s.ref + s.sine_amplitude * np.sin(2.0 * np.pi * s.sine_frequency * t)
    return _csv_reference(s.reference_csv, t)


def _csv_reference(path, t):
    from tuner.errors import InputError
    from tuner.io import check_size

    try:
        check_size(path, MAX_TABLE_BYTES, "a reference CSV")
    except InputError as exc:
        raise ValueError(f"reference_csv: {exc}") from None
    try:
        with warnings.catch_warnings():
            # an empty or header-only file: numpy warns, then we raise one clear error
            warnings.simplefilter("ignore", UserWarning)
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as exc:
        raise ValueError(f"reference_csv: cannot read {path!r} as CSV with header t,ref ({exc})") from None
    if data.shape[1] != 2 or data.shape[0] < 1:
        raise ValueError(f"reference_csv: {path!r} needs exactly two columns t,ref and at least one row")
    if data.shape[0] > MAX_TABLE_ROWS:
        raise ValueError(f"reference_csv: {path!r} has {data.shape[0]:,} rows; a table may hold "
                         f"at most {MAX_TABLE_ROWS:,} (tuner.limits)")
    ts, rs = data[:, 0], data[:, 1]
    if not (np.all(np.isfinite(ts)) and np.all(np.isfinite(rs))):
        raise ValueError(f"reference_csv: {path!r} holds non-finite values")
    if np.any(np.diff(ts) <= 0):
        raise ValueError(f"reference_csv: {path!r} times must increase strictly")
    return np.interp(t, ts, rs)


def check_order(order: int) -> None:
    """Refuse a plant of more than :data:`~tuner.limits.MAX_PLANT_ORDER` states
    (:class:`~tuner.plant.PlantError`, a ``ValueError``).

    Examples
    --------
    >>> check_order(40)
    Traceback (most recent call last):
    ...
    tuner.plant.PlantError: plant: 40 states; the simulator takes plants of at most 8 states (reduce the model, e.g. control.balred)
    """
    if order > MAX_PLANT_ORDER:
        raise PlantError(f"plant: {order} states; the simulator takes plants of at most "
                         f"{MAX_PLANT_ORDER} states (reduce the model, e.g. control.balred)")


def loop_inputs(settings: SimulationSettings) -> LoopInputs:
    """The gain-independent per-step inputs of one setting (see :class:`LoopInputs`)."""
    return describe(settings).inputs


def _inputs(s):
    n = s.steps
    ref = reference(s)
    table = stencil_table(s.integral, s.derivative, n + 1, s.h, start=s.start)
    if not np.all(np.all(table[:, 0:3] == 0, axis=1) | np.all(table[:, 3:6] == 0, axis=1)):
        # the simulation kernels compute one half of each row (tuner.simulator._CARRY)
        raise RuntimeError(f"integral rule {s.integral!r}: a stencil row with both halves "
                           "non-zero, which the simulation kernels do not compute")
    noise = np.zeros(n + 1)
    if s.noise_std > 0:
        noise = np.random.default_rng(s.seed).normal(0.0, s.noise_std, n + 1)
    seen = ref - noise
    # D of (-y) = D of e minus D of ref: the ref part is the same for all gains; a
    # running controller's past saw the loop at rest: ref = y = x0 there
    past = float(s.x0) if s.start == "running" else 0.0
    ref_by_m = np.concatenate(([past, past], ref))  # index m+1 -> ref_{m-1}
    m = np.arange(1, n + 2)
    dr = np.zeros(n + 2)
    dr[1:] = (table[1:, 6] * ref_by_m[m + 1] + table[1:, 7] * ref_by_m[m]
              + table[1:, 8] * ref_by_m[m - 1])
    dref = dr.copy() if s.derivative_on == "measurement" else np.zeros(n + 2)
    t = np.arange(n + 1) * s.h
    dist = np.where(t >= s.disturbance_start, float(s.disturbance), 0.0)
    dm = dist.copy() if s.disturbance_measured else np.zeros(n + 1)
    arrays = (table, ref, seen, dref, dist, dr, dm)
    for arr in arrays:
        arr.setflags(write=False)  # shared by every caller of the memoised Loop
    return LoopInputs(*arrays)


def describe(settings: SimulationSettings) -> Loop:
    """The :class:`Loop` of ``settings`` (memoised per setting).

    Raises
    ------
    ValueError
        The setting cannot be simulated: an unreadable reference CSV, a zero
        step (final reference equal to ``x0``), a plant that cannot be sampled
        at ``dt_kin`` or has more than :data:`MAX_PLANT_ORDER` states.
    """
    stamp = None
    if settings.reference_shape == "csv":
        # the file is part of the setting: a changed file is a new loop
        st = Path(cast(str, settings.reference_csv)).stat()  # a csv shape has one (settings check)
        stamp = (st.st_mtime_ns, st.st_size)
    return _describe(settings, stamp)


@functools.lru_cache(maxsize=128)
def _describe(s, _stamp):
    inputs = _inputs(s)
    if s.plant is None:
        # the robot's exact integrator: Bd = r*dt_kin as the paper's loop forms it
        robot, delay = True, 0
        a, b, c = ((1.0,),), (float(s.r) * float(s.dt_kin),), (1.0,)
        z0 = np.array([float(s.x0)])
    else:
        try:
            sampled = s.plant.discretize(s.dt_kin)
        except PlantError as exc:  # the plant's delay or dt against this loop's dt_kin
            raise PlantError(f"plant.{exc}") from None
        check_order(sampled.order)
        robot, delay = False, sampled.delay_steps
        a = tuple(tuple(float(v) for v in row) for row in sampled.a)
        b, c = tuple(float(v) for v in sampled.b), tuple(float(v) for v in sampled.c)
        z0 = np.zeros(sampled.order)
        if s.plant.is_robot:
            z0[0] = float(s.x0)  # the robot with a delay starts at its distance x0
    x0 = float(np.dot(c, z0))
    if inputs.ref[-1] - x0 == 0 and not np.any(inputs.dist):
        raise ValueError("ref: the final reference must differ from x0 (metrics are relative to "
                         "the step), or a disturbance must act (a disturbance-rejection run)")
    dyn = Dynamics(
        integral=s.integral, derivative=s.derivative, h=float(s.h), a=a, b=b, c=c,
        delay=delay, alpha=filter_coefficient(s.derivative_filter, s.h),
        beta=lag_coefficient(s.motor_tau, s.dt_kin) if s.motor_tau > 0 else 1.0,
        has_filter=s.derivative_filter > 0, has_lag=s.motor_tau > 0,
    )
    z0.setflags(write=False)
    return Loop(settings=s, dynamics=dyn, inputs=inputs, robot=robot, z0=z0, x0=x0,
                w_max=math.inf if s.w_max is None else float(s.w_max),
                dw_max=math.inf if s.accel_max is None else float(s.accel_max) * s.dt_kin)
