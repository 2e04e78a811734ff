"""Exact stability of the linear closed loop, built from the simulator's own stencils.

For a constant reference (and without saturation or acceleration limits) the loop
of :mod:`tuner.simulator` is linear in its state. Before controller step ``m`` the
state is

    z = (e_m, e_{m-1}, e_{m-2}, S_{m-1}, Df_{m-1}, wa_{m-1})

where ``S`` is the running sum of the integral rule, ``Df`` the filtered derivative
(only with ``derivative_filter > 0``), ``wa`` the applied wheel speed behind the
motor lag (only with ``motor_tau > 0``); ``e_{m-2}`` is kept only when some steady
stencil reads it. One controller step is ``z -> A_m z`` with ``A_m`` built from row
``m`` of :func:`tuner.numerics.stencil_table`. From step ``STEADY_FROM`` on the
stencils repeat with the rule's period ``p`` (2 for Simpson, 1 otherwise), so the
monodromy matrix ``M = A_{m0+p-1} ... A_{m0}`` maps the state over one period and the
loop is asymptotically stable iff the spectral radius of ``M`` is below 1.

The gains enter each step only through the scalar command ``w_m``, so ``A_m`` is
affine in ``(kp, ki, kd)`` and ``det(zI - M)`` is a polynomial of total degree at
most ``p`` in the gains (the lifted feedback is strictly causal within a period).
Its coefficients are fitted once per setting by least squares on a tensor grid of
gain nodes (exact up to rounding, and checked) and evaluated in closed form in the
batch kernel, where the Schur-Cohn step-down recursion decides stability.

With ``ki == 0`` the running sum never feeds back: ``S`` adds an eigenvalue exactly 1
that is not a property of the loop. It is factored out exactly by dropping ``S``
from the state, so the polynomial tested at ``ki == 0`` has degree one less.
"""

import functools
import math
from dataclasses import dataclass, field, replace
from itertools import product
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import ArrayLike

from tuner._checks import check_number, plain, real_array
from tuner.modes import StepMode, mode_fields
from tuner._threads import run_blocks
from tuner.defaults import DEFAULT_BOUNDS, GAINS
from tuner.limits import MAX_LIFTED_STATES
from tuner.loop import Dynamics, describe
from tuner.numerics import STEADY_FROM, stencil_table
from tuner.settings import SimulationSettings, make_settings

__all__ = [
    "Boundary",
    "FrozenStability",
    "NoLossOfStability",
    "StabilityReport",
    "analyze",
    "boundary",
    "characteristic_polynomial",
    "first_loss",
    "frozen_stability",
    "gain_margin",
    "is_linear",
    "is_stable",
    "small_signal",
    "loop_gain_margin",
    "loop_spectral_radius",
    "monodromy",
    "require_linear",
    "spectral_radius",
]


_POINTS_PER_TASK = 512  # points per parallel task of the batch kernel
# the fitted polynomial must reproduce the node values to this relative accuracy,
# otherwise the degree bound (total degree <= period) does not hold for the rule
_FIT_TOL = 1e-9
# Above this many states the characteristic polynomial's coefficients lose too much
# accuracy for Schur-Cohn to decide near the circle: eigenvalues decide instead.
_POLY_MAX_STATES = 12
# Monodromy matrices are built and decomposed in chunks of at most this many numbers
# (32 MB): a batch of many gain points on a loop with a long delay fits in memory.
_CHUNK_VALUES = 1 << 22


class _FitError(ArithmeticError):
    """The characteristic polynomial could not be fitted to its degree bound."""


# ----------------------------------------------------------------------------
# result types


@dataclass(frozen=True)
class StabilityReport:
    """Detailed stability analysis of one gain triple.

    Attributes
    ----------
    kp, ki, kd : float
        The gains.
    spectral_radius : float
        Largest eigenvalue modulus of the monodromy matrix (one period).
    stable : bool
        ``spectral_radius < 1`` (asymptotic stability).
    critical_eigenvalue : complex
        The eigenvalue of largest modulus (imaginary part >= 0 of a pair).
    eigenvalues : tuple of complex
        All eigenvalues of the (reduced, at ``ki == 0``) monodromy matrix.
    polynomial : tuple of float
        Characteristic polynomial of the tested matrix, highest power first.
    unit_root_factored : bool
        True when ``ki == 0`` and the integral state's eigenvalue 1 was removed.
    period : int
        Steps per period of the monodromy matrix.
    per_step_growth : float
        ``spectral_radius ** (1/period)``: asymptotic growth factor of ``|e|``
        per controller step.
    step_ratios : tuple of complex
        ``e_{m+1}/e_m`` along the critical mode for the ``period`` steps of one
        period (their product is the critical eigenvalue); ratios near -1 mean a
        sample-rate (every-step sign flip) oscillation.

    The critical eigenvalue is the mode's factor over a whole period (the
    monodromy eigenvalue); :attr:`per_step_mode` is its factor per controller
    step, which tells the sample-rate mode (factor -1, monodromy eigenvalue +1
    for period 2) from a slow one. The report does not know ``h``, so its
    frequency is in rad per step only (:meth:`Boundary.to_dict` has rad/s, Hz).
    """

    kp: float
    ki: float
    kd: float
    spectral_radius: float
    stable: bool
    critical_eigenvalue: complex
    eigenvalues: tuple
    polynomial: tuple
    unit_root_factored: bool
    period: int
    per_step_growth: float
    step_ratios: tuple

    @property
    def monodromy_eigenvalue(self):
        """The critical eigenvalue by its full name: the mode's factor over one period."""
        return self.critical_eigenvalue

    @property
    def per_step_mode(self):
        """The critical mode per controller step (:class:`~tuner.modes.StepMode`, no ``h``),
        or ``None`` if it does not reach the error."""
        return StepMode.from_period(self.critical_eigenvalue, self.step_ratios)

    @property
    def per_step_factor(self):
        """The critical mode's factor per controller step (complex), or ``None``."""
        mode = self.per_step_mode
        return None if mode is None else mode.factor

    def to_dict(self):
        """Plain dict for JSON (complex numbers as ``[re, im]``).

        ``critical_eigenvalue`` and ``monodromy_eigenvalue`` are the same number
        (the older key is kept); ``per_step_factor`` and ``mode_frequency``
        (``rad_per_step``, ``nyquist``; ``rad_per_s`` and ``hz`` null, the
        report does not know ``h``) describe the mode per controller step.
        """
        return {
            "kp": self.kp, "ki": self.ki, "kd": self.kd,
            "spectral_radius": self.spectral_radius,
            "stable": self.stable,
            "critical_eigenvalue": _pair(self.critical_eigenvalue),
            "monodromy_eigenvalue": _pair(self.critical_eigenvalue),
            **mode_fields(self.per_step_mode),
            "eigenvalues": [_pair(v) for v in self.eigenvalues],
            "polynomial": list(self.polynomial),
            "unit_root_factored": self.unit_root_factored,
            "period": self.period,
            "per_step_growth": self.per_step_growth,
            "step_ratios": [_pair(v) for v in self.step_ratios],
        }


@dataclass(frozen=True)
class Boundary:
    """Stability crossings along one gain axis with the other two gains fixed.

    Attributes
    ----------
    axis : {"kp", "ki", "kd"}
    lo, hi : float
        The searched range.
    crossings : tuple of float
        Every gain value in ``(lo, hi)`` where the spectral radius crosses 1,
        ascending, each to about 1e-12.
    intervals : tuple of tuple of float
        The stable sub-intervals ``(a, b)`` of ``[lo, hi]``.
    eigenvalue : complex or None
        The monodromy eigenvalue on the unit circle at the first crossing
        (imaginary part >= 0), ``None`` without crossings: the mode's factor over
        one period, not per step (see :attr:`per_step_mode`).
    step_ratios : tuple of complex
        Per-step error ratios of that mode (see :class:`StabilityReport`).
    fixed : dict
        The other two gains.
    settings : dict
        Settings that differ from paper mode.
    """

    axis: str
    lo: float
    hi: float
    crossings: tuple
    intervals: tuple
    eigenvalue: complex | None
    fixed: dict
    step_ratios: tuple = ()
    settings: dict = field(default_factory=dict)

    @property
    def boundary(self):
        """The first crossing, or ``None`` if the stability does not change."""
        return self.crossings[0] if self.crossings else None

    @property
    def monodromy_eigenvalue(self):
        """``eigenvalue`` by its full name: the critical mode's factor over one period."""
        return self.eigenvalue

    @property
    def period(self):
        """Controller steps per period of the monodromy matrix (``None`` without crossings)."""
        return len(self.step_ratios) or None

    @property
    def h(self):
        """Controller step (s) of the analysed loop."""
        return float(self.settings.get("h", make_settings().h))

    @property
    def per_step_mode(self):
        """The critical mode at the first crossing per controller step
        (:class:`~tuner.modes.StepMode`), ``None`` without crossings."""
        if self.eigenvalue is None:
            return None
        return StepMode.from_period(self.eigenvalue, self.step_ratios, h=self.h)

    @property
    def per_step_factor(self):
        """The critical mode's factor per controller step (complex; -1 for the
        sample-rate mode), ``None`` without crossings."""
        mode = self.per_step_mode
        return None if mode is None else mode.factor

    @property
    def mode_frequency(self):
        """The critical mode's angular frequency (rad/s; ``pi/h`` at Nyquist), or ``None``."""
        mode = self.per_step_mode
        return None if mode is None else mode.frequency

    def to_dict(self):
        """Plain dict for JSON: ``axis, boundary, crossings, intervals, fixed,
        monodromy_eigenvalue, period, per_step_factor, mode_frequency, step_ratios,
        settings, lo, hi`` (complex numbers as ``[re, im]``, ``None`` without
        crossings). ``eigenvalue`` is ``monodromy_eigenvalue`` under its older
        name. ``mode_frequency`` holds ``rad_per_step``, ``rad_per_s``, ``hz`` and
        ``nyquist`` (true for the sample-rate mode, frequency ``pi/h``)."""
        eig = None if self.eigenvalue is None else _pair(self.eigenvalue)
        return {
            "axis": self.axis,
            "boundary": self.boundary,
            "crossings": list(self.crossings),
            "intervals": [list(iv) for iv in self.intervals],
            "fixed": dict(self.fixed),
            "eigenvalue": eig,
            "monodromy_eigenvalue": eig,
            "period": self.period,
            **mode_fields(self.per_step_mode),
            "step_ratios": [_pair(v) for v in self.step_ratios],
            "settings": dict(self.settings),
            "lo": self.lo,
            "hi": self.hi,
        }


def _pair(z):
    return [float(np.real(z)), float(np.imag(z))]


# ----------------------------------------------------------------------------
# the linear model of one setting


@dataclass(frozen=True)
class _Lifted:
    """Monodromy matrix and characteristic polynomial as polynomials in the gains."""

    period: int
    state: tuple  # names of the state components
    s_index: int  # position of the running sum S
    expo: np.ndarray  # (q, 3) exponents of the gain monomials
    mats: np.ndarray  # (q, n, n): M = sum_q mono_q * mats[q]
    steps: np.ndarray  # (p, 4, n, n): affine parts (A0, Akp, Aki, Akd) of each step
    full: np.ndarray | None  # (n + 1, q): coefficient of z^i is sum_q full[i, q]*mono_q
    reduced: np.ndarray | None  # (n, q): same for ki == 0 with S dropped
    e_row: np.ndarray  # e_m = e_row @ state (the error the controller sees)


def is_linear(settings: SimulationSettings) -> bool:
    """Whether the exact (linear) analysis applies to these settings.

    Saturation (``w_max``) and the acceleration limit (``accel_max``) make the
    loop nonlinear, and a gain schedule (``schedule_signal``) time-varying (its frozen
    operating points: :func:`frozen_stability`); everything else the simulator offers
    is linear.
    """
    return settings.w_max is None and settings.accel_max is None and not settings.scheduled


class NoLossOfStability(ValueError):
    """A scan of a gain (:func:`first_loss`) in which the loop is never stable
    (``stable_anywhere`` false) or never loses stability."""

    def __init__(self, message: str, stable_anywhere: bool) -> None:
        super().__init__(message)
        self.stable_anywhere = stable_anywhere


def first_loss(excess: Any, grid: ArrayLike, values: ArrayLike | None = None) -> float:
    """The gain at which a loop first loses stability along an increasing scan.

    ``excess(k)`` is the loop's spectral radius minus one at gain ``k``. The answer is
    its root in the first interval of ``grid`` where it turns from ``< 0`` to
    ``>= 0`` (the upper end of the first stable range), by Brent's method to
    ``1e-14`` of the gain: the ultimate gain of a P loop, a single loop's
    (:func:`tuner.engines.classical.ultimate_gain`) or a network's
    (:mod:`tuner.network_design`).

    Parameters
    ----------
    excess : callable
        ``excess(k) -> float``.
    grid : array_like
        Increasing gains to scan.
    values : array_like, optional
        ``excess`` on ``grid`` when the caller computed it in one batch.

    Raises
    ------
    NoLossOfStability
        No point of the scan is stable, or none after a stable one is unstable.

    Examples
    --------
    >>> round(first_loss(lambda k: abs(1.0 - 0.1 * k) - 1.0, [1.0, 10.0, 30.0]), 12)
    20.0
    """
    grid = np.asarray(grid, dtype=float)
    rho = (np.array([excess(k) for k in grid]) if values is None
           else np.asarray(values, dtype=float))
    if not np.any(rho < 0):
        raise NoLossOfStability("not stable at any gain of the scan", False)
    lost = np.flatnonzero((rho[:-1] < 0) & (rho[1:] >= 0))
    if lost.size == 0:
        raise NoLossOfStability("does not lose stability in the scan", True)
    i = int(lost[0])
    from scipy.optimize import brentq  # 0.6 s of import: not at every command's start

    return float(brentq(excess, grid[i], grid[i + 1], xtol=1e-14 * grid[i],
                        rtol=4 * np.finfo(float).eps))


def require_linear(settings: SimulationSettings, need: str) -> SimulationSettings:
    """``settings`` when :func:`is_linear`; else ``ValueError`` naming the setting and
    ``need``, what requires a linear loop ("exact linear stability")."""
    if settings.w_max is not None:
        raise ValueError(f"w_max: wheel-speed saturation makes the loop nonlinear; {need} "
                         f"needs w_max unset (None)")
    if settings.accel_max is not None:
        raise ValueError(f"accel_max: the acceleration limit makes the loop nonlinear; {need} "
                         f"needs accel_max unset (None)")
    if settings.scheduled:
        raise ValueError(f"schedule_signal: a gain schedule makes the loop time-varying; {need} "
                         f"holds per frozen operating point (tuner.stability.frozen_stability)")
    return settings


def small_signal(settings: SimulationSettings) -> SimulationSettings:
    """The loop about its set-point's equilibrium: ``settings`` without saturation and
    acceleration limit, which are inactive for small deviations from it (where the
    steady-state command lies within the limits).

    Its exact stability is the local stability of the saturated loop: unstable there,
    the loop never settles, whatever its simulation shows; stable there, large
    deviations may still wind up or cycle (the simulation tells).

    Examples
    --------
    >>> from tuner.settings import make_settings
    >>> small_signal(make_settings(w_max=10.0)).w_max is None
    True
    """
    if settings.w_max is None and settings.accel_max is None:
        return settings
    return make_settings(settings, w_max=None, accel_max=None)


def _linear_settings(settings, overrides):
    return require_linear(make_settings(settings, **overrides), "exact linear stability")


def _layout(dyn, depth):
    """State names before step m: the plant state ``z_{m-1}`` (so ``e_m = -C z`` for
    a constant reference), the error history, ``S``, the filter, the lag and the
    delay line (the inputs of the last ``delay`` steps, newest first)."""
    return (tuple(f"z{i}" for i in range(dyn.order)) + ("e_m-1", "e_m-2")[:depth] + ("S",)
            + (("Df",) if dyn.has_filter else ()) + (("wa",) if dyn.has_lag else ())
            + tuple(f"u_m-{i + 1}" for i in range(dyn.delay)))


def _step_parts(row, dyn, state):
    """Affine parts ``(A0, Akp, Aki, Akd)`` of one step matrix for stencil ``row``.

    The homogeneous loop (reference 0): ``e_m = -C z``; ``w_m = kp*e_m + ki*I_m
    + kd*Df_m`` is affine in the gains, and so is every state that depends on it
    (the lag, the delay line's newest entry, the plant).
    """
    n = len(state)
    idx = {name: i for i, name in enumerate(state)}
    ad, bd, c = dyn.matrices()
    nz = dyn.order

    def unit(name):
        v = np.zeros(n)
        v[idx[name]] = 1.0
        return v

    zero = np.zeros(n)
    e_now = np.zeros(n)
    e_now[:nz] = -c
    errors = [e_now] + [unit(name) if name in idx else zero for name in ("e_m-1", "e_m-2")]
    s_part, i_part, d_part = row[0:3], row[3:6], row[6:9]
    sigma = unit("S") + sum(s_part[j] * errors[j] for j in range(3))  # S_m
    iota = sigma + sum(i_part[j] * errors[j] for j in range(3))  # I_m
    delta = sum(d_part[j] * errors[j] for j in range(3))  # D_m
    phi = (1.0 - dyn.alpha) * unit("Df") + dyn.alpha * delta if dyn.has_filter else delta
    by_gain = (e_now, iota, phi)
    none = (zero, zero, zero)
    # each new state as (gain-free row, (kp row, ki row, kd row))
    new = {"e_m-1": (e_now, none), "e_m-2": (unit("e_m-1") if "e_m-1" in idx else zero, none),
           "S": (sigma, none)}
    if dyn.has_filter:
        new["Df"] = (phi, none)
    if dyn.has_lag:  # the lag filters w before the plant
        applied = ((1.0 - dyn.beta) * unit("wa"), tuple(dyn.beta * v for v in by_gain))
        new["wa"] = applied
    else:
        applied = (zero, by_gain)
    if dyn.delay:
        new["u_m-1"] = applied
        for i in range(2, dyn.delay + 1):
            new[f"u_m-{i}"] = (unit(f"u_m-{i - 1}"), none)
        plant_in = (unit(f"u_m-{dyn.delay}"), none)
    else:
        plant_in = applied
    for i in range(nz):
        row0 = np.zeros(n)
        row0[:nz] = ad[i]
        new[f"z{i}"] = (row0 + bd[i] * plant_in[0], tuple(bd[i] * v for v in plant_in[1]))
    parts = np.zeros((4, n, n))
    for name, (r0, rg) in new.items():
        if name not in idx:
            continue
        parts[0, idx[name]] = r0
        for g in range(3):
            parts[1 + g, idx[name]] = rg[g]
    return parts, e_now


def _monomials(period):
    return np.array([e for e in product(range(period + 1), repeat=3) if sum(e) <= period],
                    dtype=np.int64)


def _mono_values(expo, kp, ki, kd):
    """Gain monomials, shape ``(q,) + broadcast shape``."""
    return np.stack([kp ** a * ki ** b * kd ** c for a, b, c in expo])


def _build_model(s):
    return _model_for(describe(s).dynamics)


def _steady(dyn):
    """The steady stencil rows of one period and the state layout they need."""
    p = dyn.period
    table = stencil_table(dyn.integral, dyn.derivative, STEADY_FROM + p - 1, dyn.h)
    rows = table[STEADY_FROM:STEADY_FROM + p]
    # keep only the error history the steady stencils actually read
    used = np.abs(rows[:, 0:3]) + np.abs(rows[:, 3:6]) + np.abs(rows[:, 6:9])
    lags = np.flatnonzero(used.max(axis=0) > 0)
    depth = int(lags.max()) if lags.size else 0
    return rows, _layout(dyn, depth)


def _check_size(dyn, n):
    if n > MAX_LIFTED_STATES:
        raise ValueError(f"plant: the lifted loop has {n} states ({dyn.order} of the plant, "
                         f"{dyn.delay} of the delay); the exact stability analysis takes at most "
                         f"{MAX_LIFTED_STATES} (tuner.limits)")


@functools.lru_cache(maxsize=64)
def _model_for(dyn):
    """The lifted loop model of one :class:`~tuner.loop.Dynamics`, memoised because
    objectives ask for the same setting at every evaluation."""
    p = dyn.period
    rows, state = _steady(dyn)
    n = len(state)
    _check_size(dyn, n)
    i_s = state.index("S")

    # expand the product of affine step matrices: dict monomial -> matrix
    poly = {(0, 0, 0): np.eye(n)}
    steps = []
    for row in rows:
        parts, e_row = _step_parts(row, dyn, state)
        steps.append(parts)
        new = {}
        for key, mat in poly.items():
            for j, a in enumerate(parts):
                k2 = key if j == 0 else tuple(key[i] + (i == j - 1) for i in range(3))
                new[k2] = new.get(k2, 0.0) + a @ mat
        poly = new
    expo = _monomials(p)
    mats = np.stack([poly.get(tuple(e), np.zeros((n, n))) for e in expo])

    # scale the interpolation nodes so that each gain moves the loop by O(1): the
    # plant's gain where its phase first reaches -180 degrees (the robot's r*dt_kin/2
    # at the Nyquist frequency, so kp ~ 1/(r*dt_kin)) times each term's stencil size
    g = 2.0 * dyn.crossover_gain()
    w_rows = np.abs(rows)
    scale = np.array([
        1.0 / g,
        1.0 / (g * max(w_rows[:, 0:6].sum(axis=1).max(), dyn.h)),
        1.0 / (g * max(w_rows[:, 6:9].sum(axis=1).max(), 1.0 / dyn.h)),
    ]) * 0.5
    keep = [i for i in range(n) if i != i_s]
    full = reduced = None
    if n <= _POLY_MAX_STATES:
        try:
            full = _fit_polynomial(expo, mats, scale, keep=None)
            reduced = _fit_polynomial(expo, mats, scale, keep=keep)
        except _FitError:
            full = reduced = None  # eigenvalues decide for this loop
    return _Lifted(p, state, i_s, expo, mats, np.array(steps), full, reduced, e_row)


@dataclass(frozen=True)
class _Filtered:
    """The lifted loop with a derivative filter coefficient ``alpha`` per point (the
    filter time constant as a tuned parameter): step ``s`` of the period is
    ``A_s = sum_j c_j (base[s, j] + alpha slope[s, j])`` with ``c = (1, kp, ki, kd)``
    (each step is affine in ``alpha``: the filter's own row and the derivative
    term)."""

    state: tuple
    s_index: int
    base: np.ndarray  # (p, 4, n, n)
    slope: np.ndarray  # (p, 4, n, n)


@functools.lru_cache(maxsize=64)
def _filtered_for(dyn):
    """The :class:`_Filtered` model of ``dyn``, with a filter whatever ``dyn``'s own."""
    dyn = replace(dyn, has_filter=True)
    rows, state = _steady(dyn)
    _check_size(dyn, len(state))
    at = {a: np.array([_step_parts(row, replace(dyn, alpha=a), state)[0] for row in rows])
          for a in (0.0, 1.0)}
    return _Filtered(state, state.index("S"), at[0.0], at[1.0] - at[0.0])


def _filtered_matrices(model, kp, ki, kd, alpha, reduced):
    """Monodromy matrices of :class:`_Filtered` ``model`` at 1-D point arrays."""
    coef = np.stack([np.ones_like(kp), kp, ki, kd])
    m = None
    for base, slope in zip(model.base, model.slope):
        a = (np.einsum("jt,jik->tik", coef, base)
             + alpha[:, None, None] * np.einsum("jt,jik->tik", coef, slope))
        m = a if m is None else a @ m
    if reduced:
        keep = [i for i in range(m.shape[-1]) if i != model.s_index]
        m = m[..., keep, :][..., keep]
    return m


def _alphas(tf, h, shape):
    """Per-point filter coefficients ``h/(tf + h)`` (1 at ``tf = 0``), checked."""
    tf = np.broadcast_to(real_array("tf", tf), shape)
    if not np.all(tf >= 0):
        bad = tf[~(tf >= 0)].ravel()[0]
        raise ValueError(f"tf: the derivative filter time constant must be >= 0 (got {plain(bad)})")
    return np.where(tf == 0, 1.0, h / (tf + h))


def _models(dyn, kp, tf):
    """``(model, alpha)``: the lifted model of ``dyn`` and ``alpha = None``, or, with
    filter time constants ``tf`` per point, the :class:`_Filtered` one and its
    coefficients (the shape of ``kp``)."""
    if tf is None:
        return _model_for(dyn), None
    return _filtered_for(dyn), _alphas(tf, dyn.h, np.shape(kp))


def _points(kp, ki, kd, tf):
    """The gains, checked and broadcast together with ``tf`` (when given)."""
    kp, ki, kd = _gain_arrays(kp, ki, kd)
    if tf is None:
        return kp, ki, kd
    try:
        return np.broadcast_arrays(kp, ki, kd, real_array("tf", tf))[:3]
    except ValueError:
        raise ValueError(f"tf: shape {np.shape(tf)} does not broadcast with the gains' "
                         f"{kp.shape}") from None


def _fit_polynomial(expo, mats, scale, keep):
    """Coefficients of ``det(zI - M)`` in the gain monomials (ascending powers of z).

    ``keep`` selects a principal submatrix (``ki`` is then fixed at 0).
    """
    p = int(expo.sum(axis=1).max())
    nodes = np.linspace(-1.0, 1.0, p + 1)
    if keep is None:
        grid = np.array(list(product(nodes, repeat=3)))
        cols = np.arange(expo.shape[0])
    else:
        grid = np.array([(a, 0.0, c) for a, c in product(nodes, repeat=2)])
        cols = np.flatnonzero(expo[:, 1] == 0)
    u = grid  # normalised gains
    k = u * scale
    mono_k = _mono_values(expo, k[:, 0], k[:, 1], k[:, 2])  # (q, nodes)
    m_nodes = np.einsum("qt,qij->tij", mono_k, mats)
    if keep is not None:
        m_nodes = m_nodes[:, keep][:, :, keep]
    n = m_nodes.shape[1]
    values = np.array([_charpoly(m) for m in m_nodes])  # ascending powers
    # the gain-free part comes straight from M(0), so structural roots such as the
    # plant's 1 without control are not blurred by the fit; the fit takes the rest
    m_zero = mats[0] if keep is None else mats[0][np.ix_(keep, keep)]
    base = _charpoly(m_zero)
    design = _mono_values(expo[cols], u[:, 0], u[:, 1], u[:, 2]).T  # (nodes, q')
    coef_u = np.zeros((cols.size, n + 1))
    coef_u[0] = base  # expo[0] is the constant monomial
    coef_u[1:], *_ = np.linalg.lstsq(design[:, 1:], values - base, rcond=None)
    resid = np.abs(design @ coef_u - values).max()
    if not resid <= _FIT_TOL * max(1.0, np.abs(values).max()):
        raise _FitError(f"det(zI - M) not reproduced by a polynomial of degree <= {p} in "
                        f"the gains (residual {resid:g})")
    out = np.zeros((n + 1, expo.shape[0]))
    # back from normalised to actual gains: u^e = k^e / scale^e
    out[:, cols] = (coef_u / np.prod(scale ** expo[cols], axis=1)[:, None]).T
    out[n] = 0.0
    out[n, 0] = 1.0  # monic by construction; remove the fit's rounding
    return out


def _charpoly(m):
    """Characteristic polynomial of a small matrix, ascending powers (Faddeev-LeVerrier).

    Division-free apart from the integers ``k``, so integer-valued matrices give
    exact coefficients (``numpy.poly`` goes through eigenvalues and does not).
    """
    n = m.shape[0]
    c = np.zeros(n + 1)
    c[n] = 1.0
    mk = np.zeros_like(m)
    eye = np.eye(n)
    for k in range(1, n + 1):
        mk = m @ mk + c[n - k + 1] * eye
        c[n - k] = -np.trace(m @ mk) / k
    return c


# ----------------------------------------------------------------------------
# argument handling


def _gain_arrays(kp, ki, kd):
    arrays = []
    for name, value in (("kp", kp), ("ki", ki), ("kd", kd)):
        arrays.append(real_array(name, value))
    try:
        return np.broadcast_arrays(*arrays)
    except ValueError:
        raise ValueError("kp, ki, kd: shapes do not broadcast "
                         f"({', '.join(str(a.shape) for a in arrays)})") from None


def _matrices(model, kp, ki, kd, reduced):
    mono = _mono_values(model.expo, kp, ki, kd)
    m = np.einsum("q...,qij->...ij", mono, model.mats)
    if reduced:
        keep = [i for i in range(m.shape[-1]) if i != model.s_index]
        m = m[..., keep, :][..., keep]
    return m


def _eigenvalues(model, kp, ki, kd, alpha=None):
    """Eigenvalues per point, ``(size, n)`` complex; NaN-padded where ki == 0 (``alpha``:
    per-point filter coefficients of a :class:`_Filtered` model)."""
    kp, ki, kd = (np.ravel(a) for a in (kp, ki, kd))
    alpha = None if alpha is None else np.ravel(alpha)
    n = len(model.state)
    out = np.full((kp.shape[0], n), np.nan + 0j)
    zero = ki == 0
    # points per chunk: the matrices of one chunk take at most _CHUNK_VALUES numbers
    chunk = max(1, _CHUNK_VALUES // (n * n))
    for sel, reduced, cols in ((~zero, False, n), (zero, True, n - 1)):
        for part in np.array_split(np.flatnonzero(sel), -(-int(sel.sum()) // chunk) or 1):
            if part.size == 0:
                continue
            with np.errstate(over="ignore", invalid="ignore"):
                m = (_matrices(model, kp[part], ki[part], kd[part], reduced) if alpha is None
                     else _filtered_matrices(model, kp[part], ki[part], kd[part], alpha[part],
                                             reduced))
            # gains so large that the monodromy matrix overflows: unstable, radius inf
            ok = np.all(np.isfinite(m), axis=(-2, -1))
            lam = np.full((m.shape[0], cols), np.inf + 0j)
            if np.any(ok):
                lam[ok] = np.linalg.eigvals(m[ok])
            out[part, :cols] = lam
    return out


def _radius(model, kp, ki, kd, alpha=None):
    shape = np.shape(kp)
    lam = _eigenvalues(model, kp, ki, kd, alpha)
    return np.nanmax(np.abs(lam), axis=1).reshape(shape)


# ----------------------------------------------------------------------------
# the batch kernel


# Schur-Cohn loses accuracy as a root nears the unit circle (a reflection
# coefficient nears modulus 1 and its rounding decides). Within this distance the
# kernel does not decide and the point is settled by eigenvalues instead, so near
# the boundary is_stable agrees with spectral_radius and boundary().
_UNSURE = 1e-7


@njit(cache=True)
def _point_stable(kp, ki, kd, expo, full, reduced, mono, buf):
    """1 stable, 0 unstable, 2 too close to the unit circle to decide here."""
    table = full if ki != 0.0 else reduced
    deg = table.shape[0] - 1
    top = mono.shape[1] - 1  # highest power of a gain (the period)
    mono[0, 0] = 1.0
    mono[1, 0] = 1.0
    mono[2, 0] = 1.0
    for e in range(1, top + 1):  # powers by multiplication: pow() is slow
        mono[0, e] = mono[0, e - 1] * kp
        mono[1, e] = mono[1, e - 1] * ki
        mono[2, e] = mono[2, e - 1] * kd
    for i in range(deg + 1):
        acc = 0.0
        for q in range(expo.shape[0]):
            acc += table[i, q] * (mono[0, expo[q, 0]] * mono[1, expo[q, 1]] * mono[2, expo[q, 2]])
        buf[0, i] = acc
    # Schur-Cohn step-down: all roots strictly inside the unit circle iff every
    # reflection coefficient a_0/a_d has modulus < 1
    cur = 0
    d = deg
    while d > 0:
        k = buf[cur, 0] / buf[cur, d]
        if abs(abs(k) - 1.0) < _UNSURE:
            return 2
        if not abs(k) < 1.0:  # also rejects NaN
            return 0
        nxt = 1 - cur
        for i in range(d):
            buf[nxt, i] = buf[cur, i + 1] - k * buf[cur, d - 1 - i]
        cur = nxt
        d -= 1
    return 1


@njit(cache=True, nogil=True)
def _stable_kernel(b0, b1, kp, ki, kd, expo, full, reduced, out):
    n_pts = kp.shape[0]
    top = 0
    for q in range(expo.shape[0]):
        top = max(top, expo[q, 0], expo[q, 1], expo[q, 2])
    for blk in range(b0, b1):
        mono = np.empty((3, top + 1))
        buf = np.empty((2, full.shape[0]))
        lo = blk * _POINTS_PER_TASK
        hi = min(n_pts, lo + _POINTS_PER_TASK)
        for j in range(lo, hi):
            out[j] = _point_stable(kp[j], ki[j], kd[j], expo, full, reduced, mono, buf)


def _stable(model, kp, ki, kd, alpha=None):
    shape = np.shape(kp)
    if alpha is not None:  # a filter per point: by its eigenvalues
        return _radius(model, kp, ki, kd, np.broadcast_to(alpha, shape)) < 1.0
    kp, ki, kd = (np.ascontiguousarray(np.ravel(a)) for a in (kp, ki, kd))
    if model.full is None:
        return (_radius(model, kp, ki, kd) < 1.0).reshape(shape)
    code = np.empty(kp.shape[0], dtype=np.int8)
    run_blocks(_stable_kernel, kp.shape[0], _POINTS_PER_TASK,
               (kp, ki, kd, model.expo, model.full, model.reduced, code), min_blocks=8)
    out = code == 1
    unsure = np.flatnonzero(code == 2)
    if unsure.size:
        out[unsure] = _radius(model, kp[unsure], ki[unsure], kd[unsure]) < 1.0
    return out.reshape(shape)


# ----------------------------------------------------------------------------
# public functions


def monodromy(kp: float, ki: float, kd: float, *, settings: SimulationSettings | None = None,
              **overrides: Any) -> np.ndarray:
    """Monodromy matrix of the loop's error dynamics over one stencil period.

    Parameters
    ----------
    kp, ki, kd : float
        Gains.
    settings : SimulationSettings, optional
        Base settings; paper mode by default.
    **overrides
        Fields of :class:`~tuner.settings.SimulationSettings`; unknown names raise
        ``TypeError``. ``w_max`` and ``accel_max`` must be ``None`` (``ValueError``
        otherwise: the loop is then nonlinear).

    Returns
    -------
    ndarray, shape (n, n)
        ``M`` with ``z_{m0+p} = M z_{m0}`` for ``m0 >= STEADY_FROM``,
        ``m0 = STEADY_FROM (mod p)``; the state ``z`` before step ``m`` is
        ``(e_m, e_{m-1}[, e_{m-2}], S_{m-1}[, Df_{m-1}][, wa_{m-1}])`` (see the
        module docstring). The full state is kept, also at ``ki == 0``.
    """
    s = _linear_settings(settings, overrides)
    for name, value in (("kp", kp), ("ki", ki), ("kd", kd)):
        if np.ndim(value) != 0:
            raise TypeError(f"{name}: monodromy takes scalar gains")
    kp, ki, kd = _gain_arrays(kp, ki, kd)
    return _matrices(_build_model(s), kp, ki, kd, False)


def characteristic_polynomial(kp: ArrayLike, ki: ArrayLike, kd: ArrayLike, *,
                              settings: SimulationSettings | None = None,
                              **overrides: Any) -> np.ndarray:
    """Coefficients of ``det(zI - M)`` from the closed form in the gains.

    Parameters
    ----------
    kp, ki, kd, settings, **overrides
        As for :func:`monodromy` (gains broadcast together).

    Returns
    -------
    ndarray, shape broadcast + (n + 1,)
        Highest power first (the :func:`numpy.roots` convention), monic. At
        ``ki == 0`` this is the full polynomial, with the root 1 of the integral
        state; :func:`is_stable` tests it with that factor removed.
    """
    s = _linear_settings(settings, overrides)
    kp, ki, kd = _gain_arrays(kp, ki, kd)
    model = _build_model(s)
    if model.full is None:  # a large loop: from the matrices (see _POLY_MAX_STATES)
        kp, ki, kd = np.broadcast_arrays(kp, ki, kd)
        with np.errstate(over="ignore", invalid="ignore"):
            m = _matrices(model, kp, ki, kd, False)
        n = m.shape[-1]
        return np.array([np.poly(x) for x in m.reshape(-1, n, n)]).reshape(*m.shape[:-2], n + 1)
    mono = _mono_values(model.expo, kp, ki, kd)
    return np.moveaxis(np.tensordot(model.full[::-1], mono, axes=(1, 0)), 0, -1)


def spectral_radius(kp: ArrayLike, ki: ArrayLike, kd: ArrayLike, *, tf: ArrayLike | None = None,
                    settings: SimulationSettings | None = None, **overrides: Any) -> float | np.ndarray:
    """Spectral radius of the monodromy matrix, by eigenvalues.

    At ``ki == 0`` the running sum's eigenvalue 1 is excluded (the state ``S`` is
    removed, not an eigenvalue near 1 ignored).

    Parameters
    ----------
    kp, ki, kd, settings, **overrides
        As for :func:`monodromy` (gains broadcast together).
    tf : float or array_like, optional
        The derivative filter's time constant (s) per point, instead of the
        settings' ``derivative_filter`` (a tuned filter; 0: no filter), broadcast
        with the gains.

    Returns
    -------
    float or ndarray
        ``max |lambda|`` per gain triple; a float for scalar gains.

    Examples
    --------
    >>> round(spectral_radius(10.8, 17.7, 3.2), 6)    # the paper's loop, period 2
    0.991877
    """
    s = _linear_settings(settings, overrides)
    kp, ki, kd = _points(kp, ki, kd, tf)
    model, alpha = _models(describe(s).dynamics, kp, tf)
    rho = _radius(model, kp, ki, kd, alpha)
    return float(rho) if rho.ndim == 0 else rho


def is_stable(kp: ArrayLike, ki: ArrayLike, kd: ArrayLike, *, tf: ArrayLike | None = None,
              settings: SimulationSettings | None = None, **overrides: Any) -> bool | np.ndarray:
    """Asymptotic stability of the loop (spectral radius < 1), vectorised.

    Evaluates the characteristic polynomial in closed form and applies the
    Schur-Cohn test in a parallel numba kernel; scalars and arrays take the same
    path, so ``is_stable(x)`` equals ``is_stable([x])[0]``. With a filter time
    constant per point (``tf``), the eigenvalues of each point's monodromy matrix
    decide.

    Parameters
    ----------
    kp, ki, kd, settings, **overrides
        As for :func:`monodromy` (gains broadcast together).
    tf : float or array_like, optional
        As for :func:`spectral_radius`.

    Returns
    -------
    bool or ndarray of bool

    Examples
    --------
    The paper's gains, and Kd past its exact boundary 4.97307:

    >>> is_stable([10.8, 10.8], [17.7, 17.7], [3.2, 5.0])
    array([ True, False])
    >>> is_stable(1.0, 0.5, 0.0, plant={"tf": {"num": [1], "den": [1, 3, 3, 1]}}, dt_kin=0.01)
    True
    """
    s = _linear_settings(settings, overrides)
    kp, ki, kd = _points(kp, ki, kd, tf)
    model, alpha = _models(describe(s).dynamics, kp, tf)
    out = _stable(model, kp, ki, kd, alpha)
    return bool(out) if out.ndim == 0 else out


def analyze(kp: float, ki: float, kd: float, *, settings: SimulationSettings | None = None,
            **overrides: Any) -> StabilityReport:
    """Detailed stability analysis of one gain triple (eigenvalue path).

    Parameters
    ----------
    kp, ki, kd : float
        Gains.
    settings, **overrides
        As for :func:`monodromy`.

    Returns
    -------
    StabilityReport

    Examples
    --------
    >>> report = analyze(10.8, 17.7, 3.2)
    >>> report.stable, report.period, round(report.per_step_growth, 6)
    (True, 2, 0.99593)
    """
    s = _linear_settings(settings, overrides)
    for name, value in (("kp", kp), ("ki", ki), ("kd", kd)):
        if np.ndim(value) != 0:
            raise TypeError(f"{name}: analyze takes scalar gains")
    kp, ki, kd = _gain_arrays(kp, ki, kd)
    model = _build_model(s)
    lam, crit, ratios = _critical_mode(model, kp, ki, kd)
    rho = float(np.abs(lam).max())
    factored = bool(ki == 0)
    table = model.reduced if factored else model.full
    if table is None:  # a large loop: from the eigenvalues (see _POLY_MAX_STATES)
        poly = np.poly(lam).real[::-1]
    else:
        poly = table @ _mono_values(model.expo, kp, ki, kd)
    return StabilityReport(
        kp=float(kp), ki=float(ki), kd=float(kd), spectral_radius=rho, stable=rho < 1.0,
        critical_eigenvalue=crit, eigenvalues=tuple(complex(v) for v in lam),
        polynomial=tuple(float(c) for c in poly[::-1]), unit_root_factored=factored,
        period=model.period, per_step_growth=rho ** (1.0 / model.period),
        step_ratios=ratios,
    )


def gain_margin(kp: ArrayLike, ki: ArrayLike, kd: ArrayLike, *, kappa_max: float = 1e4,
                tf: ArrayLike | None = None, settings: SimulationSettings | None = None,
                **overrides: Any) -> float | np.ndarray:
    """Exact gain margin: the smallest factor ``kappa > 1`` on all three gains at which
    the loop is no longer asymptotically stable, vectorised.

    Defined for every linear loop, the period-2 Simpson rules included (through the
    lifted map). For a time-invariant loop it is the classical gain margin, the
    factor that moves the Nyquist curve through -1 at a phase crossover
    (:func:`tuner.frequency.margins` computes it from the frequency response; the
    two agree). Saturation and rate limits are left out (the margin of the loop's
    linear part).

    Parameters
    ----------
    kp, ki, kd : float or array_like
        Gains (broadcast together).
    kappa_max : float
        Largest factor searched; ``inf`` is returned when the loop is still stable
        there.
    tf : float or array_like, optional
        As for :func:`spectral_radius` (the filter is not scaled with the gains).
    settings, **overrides
        As for :func:`monodromy` (``w_max`` and ``accel_max`` are ignored here).

    Returns
    -------
    float or ndarray
        ``kappa``, found by a log-spaced scan of ``is_stable`` and bisection to
        1e-12 relative; NaN where the loop is unstable at ``kappa = 1``. An
        unstable window narrower than the scan's spacing (0.5 %) can be missed.

    Examples
    --------
    >>> round(float(gain_margin(30.0, 0.0, 0.0)), 6)  # the robot: P-only Ku = 2/(r*dt_kin)
    66.666667
    """
    s = make_settings(settings, **overrides)
    kp, ki, kd = _points(kp, ki, kd, tf)
    shape = np.shape(kp)
    tf = None if tf is None else np.ravel(np.broadcast_to(real_array("tf", tf), shape))
    out = loop_gain_margin(describe(s).dynamics, *(np.ravel(a) for a in (kp, ki, kd)),
                           kappa_max=kappa_max, tf=tf)
    return float(out[0]) if shape == () else out.reshape(shape)


def loop_spectral_radius(dynamics: Dynamics, kp: np.ndarray, ki: np.ndarray, kd: np.ndarray,
                         tf: np.ndarray | None = None) -> np.ndarray:
    """:func:`spectral_radius` of a loop description, for gain arrays.

    Parameters
    ----------
    dynamics : tuner.loop.Dynamics
        The loop's linear part (``tuner.loop.describe(settings).dynamics``).
    kp, ki, kd : ndarray
        Gains, of one shape.
    tf : ndarray, optional
        Filter time constants per point (see :func:`spectral_radius`).

    Returns
    -------
    ndarray
        The spectral radius per gain triple.
    """
    model, alpha = _models(dynamics, kp, tf)
    return _radius(model, kp, ki, kd, alpha)


def loop_gain_margin(dynamics: Dynamics, kp: np.ndarray, ki: np.ndarray, kd: np.ndarray, *,
                     kappa_max: float = 1e4, tf: np.ndarray | None = None) -> np.ndarray:
    """:func:`gain_margin` of a loop description, for 1-D gain arrays (the
    arguments as for :func:`loop_spectral_radius`)."""
    model, alpha = _models(dynamics, kp, tf)
    return _gain_margin(model, kp, ki, kd, float(kappa_max), alpha=alpha)


def _gain_margin(model, kp, ki, kd, kappa_max, step=1.005, alpha=None):
    n = kp.shape[0]
    out = np.full(n, np.inf)

    stable_now = _stable(model, kp, ki, kd, alpha)
    out[~stable_now] = np.nan
    kappas = np.exp(np.arange(1, int(np.ceil(np.log(kappa_max) / np.log(step))) + 1)
                    * np.log(step))
    live = np.flatnonzero(stable_now)
    lo = np.ones(n)
    hi = np.full(n, np.inf)
    # scan in chunks of factors, stopping for each point at its first unstable one
    for start in range(0, kappas.shape[0], 64):
        if live.size == 0:
            break
        ks = kappas[start:start + 64]
        grid = _stable(model, kp[live, None] * ks, ki[live, None] * ks, kd[live, None] * ks,
                       None if alpha is None else alpha[live, None])
        lost = ~grid
        first = np.where(lost.any(axis=1), lost.argmax(axis=1), -1)
        done = first >= 0
        idx = live[done]
        hi[idx] = ks[first[done]]
        lo[idx] = np.where(first[done] > 0, ks[np.maximum(first[done] - 1, 0)],
                           kappas[start - 1] if start > 0 else 1.0)
        live = live[~done]
    todo = np.flatnonzero(np.isfinite(hi))
    for _ in range(60):
        if todo.size == 0:
            break
        mid = np.sqrt(lo[todo] * hi[todo])
        ok = _stable(model, kp[todo] * mid, ki[todo] * mid, kd[todo] * mid,
                     None if alpha is None else alpha[todo])
        lo[todo] = np.where(ok, mid, lo[todo])
        hi[todo] = np.where(ok, hi[todo], mid)
        todo = todo[hi[todo] / lo[todo] - 1.0 > 1e-12]
    found = np.isfinite(hi)
    out[found] = hi[found]
    return out


def _critical(lam):
    z = complex(lam[np.argmax(np.abs(lam))])
    return z.conjugate() if z.imag < 0 else z


def _critical_mode(model, kp, ki, kd):
    """Eigenvalues, the critical one, and its per-step error ratios ``e_{m+1}/e_m``.

    Over a period the ratios multiply to the eigenvalue; they tell a sample-rate
    alternation (ratios near -1, monodromy eigenvalue +1 for period 2) from a
    slow mode (ratios near +1), which the lifted eigenvalue alone cannot.
    """
    reduced = ki == 0
    with np.errstate(over="ignore", invalid="ignore"):
        m = _matrices(model, np.asarray(kp), np.asarray(ki), np.asarray(kd), reduced)
    if not np.all(np.isfinite(m)):
        raise ValueError(f"kp, ki, kd: gains ({float(kp):g}, {float(ki):g}, {float(kd):g}) overflow "
                         "the monodromy matrix (spectral radius inf: unstable)")
    lam, vec = np.linalg.eig(m)
    i = int(np.argmax(np.abs(lam)))
    crit = complex(lam[i])
    v = vec[:, i]
    if crit.imag < 0:
        crit, v = crit.conjugate(), v.conjugate()
    keep = [j for j in range(model.mats.shape[1]) if not (reduced and j == model.s_index)]
    e_row = model.e_row[keep]  # e_m from the state before step m
    ratios = []
    for parts in model.steps:
        a = parts[0] + kp * parts[1] + ki * parts[2] + kd * parts[3]
        a = a[np.ix_(keep, keep)]
        v_next = a @ v
        e_now, e_next = e_row @ v, e_row @ v_next
        # a mode that lives (almost) only in S, the filter or the plant has no error ratio
        visible = abs(e_now) > 1e-9 * np.linalg.norm(v) * max(1.0, np.linalg.norm(e_row))
        ratios.append(complex(e_next / e_now) if visible else complex(np.nan))
        v = v_next
    return lam, crit, tuple(ratios)


def boundary(axis: str, lo: float | None = None, hi: float | None = None, *,
             samples: int = 2001, settings: SimulationSettings | None = None,
             **fixed_and_settings: Any) -> Boundary:
    """Every stability crossing along one gain axis, the other two gains fixed.

    Parameters
    ----------
    axis : {"kp", "ki", "kd"}
        The gain that varies.
    lo, hi : float, optional
        Searched range; defaults ``kp`` 0..30, ``ki`` 0..40, ``kd`` 0..6.
    samples : int
        Scan resolution: the spectral radius is evaluated at this many equally
        spaced points, and every change of stability between neighbours is refined
        by Brent's method on ``spectral_radius - 1``. Stable or unstable pieces
        narrower than ``(hi - lo)/(samples - 1)`` can be missed, and so can
        tangencies (radius touching 1 without crossing).
    settings : SimulationSettings, optional
        Base settings; paper mode by default.
    **fixed_and_settings
        The two other gains (required) and any settings overrides.

    Returns
    -------
    Boundary

    Examples
    --------
    >>> b = boundary("kd", kp=10.8, ki=17.7)
    >>> round(b.boundary, 6)  # doctest: +SKIP
    """
    if axis not in GAINS:
        raise ValueError(f"axis: unknown gain {axis!r}; expected one of {', '.join(GAINS)}")
    if axis in fixed_and_settings:
        raise TypeError(f"{axis}: is the axis being searched and cannot also be fixed")
    others = [g for g in GAINS if g != axis]
    missing = [g for g in others if g not in fixed_and_settings]
    if missing:
        raise TypeError(f"boundary along {axis} needs the fixed gains {' and '.join(missing)}")
    fixed = {g: fixed_and_settings.pop(g) for g in others}
    for g, v in fixed.items():
        check_number(g, v)
    fixed = {g: float(v) for g, v in fixed.items()}
    d_lo, d_hi = DEFAULT_BOUNDS[axis]
    lo = d_lo if lo is None else float(lo)
    hi = d_hi if hi is None else float(hi)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"lo, hi: need finite lo < hi (got {lo!r}, {hi!r})")
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 3:
        raise ValueError(f"samples: must be an integer >= 3 (got {plain(samples)!r})")
    s = _linear_settings(settings, fixed_and_settings)
    model = _build_model(s)

    def gains_at(x):
        x = np.asarray(x, dtype=float)
        g = {axis: x, **{k: np.full(x.shape, v) for k, v in fixed.items()}}
        return g["kp"], g["ki"], g["kd"]

    def excess(x):
        return float(_radius(model, *gains_at(np.array([x])))[0]) - 1.0

    from scipy.optimize import brentq

    xs = np.linspace(lo, hi, samples)
    f = _radius(model, *gains_at(xs)) - 1.0
    crossings = []
    for i in range(samples - 1):
        a, b = f[i], f[i + 1]
        if a == 0.0 and 0 < i:
            crossings.append(float(xs[i]))
        elif (a < 0) != (b < 0) and a != 0.0 and b != 0.0:
            if axis == "ki" and xs[i] < 0.0 < xs[i + 1] and _integral_root_at_zero(model, fixed):
                # the integral mode's eigenvalue passes 1 exactly at ki = 0
                # (det(I - M) is proportional to ki); Brent would stop 1e-13 short
                crossings.append(0.0)
                continue
            crossings.append(brentq(excess, xs[i], xs[i + 1], xtol=1e-13,
                                    rtol=4 * np.finfo(float).eps))
    found = tuple(crossings)
    intervals = _stable_intervals(lo, hi, found, lambda x: excess(x) < 0.0)
    eig, ratios = None, ()
    if found:
        kp, ki, kd = (float(v[0]) for v in gains_at(np.array([found[0]])))
        _, eig, ratios = _critical_mode(model, kp, ki, kd)
    paper = make_settings().to_dict()
    changed = {k: v for k, v in s.to_dict().items() if v != paper[k]}
    return Boundary(axis=axis, lo=lo, hi=hi, crossings=found, intervals=intervals,
                    eigenvalue=eig, fixed=fixed, step_ratios=ratios, settings=changed)


def _integral_root_at_zero(model, fixed):
    """True if, at ki = 0, the full (unreduced) loop has only the integral root on
    the unit circle, so the crossing through ki = 0 is the integral mode's."""
    kp, kd = fixed["kp"], fixed["kd"]
    rho_reduced = _radius(model, np.array([kp]), np.array([0.0]), np.array([kd]))[0]
    return rho_reduced < 1.0


def _stable_intervals(lo, hi, crossings, stable_at):
    edges = [lo, *crossings, hi]
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        if b > a and stable_at(0.5 * (a + b)):
            if out and out[-1][1] == a:
                out[-1] = (out[-1][0], b)
            else:
                out.append((a, b))
    return tuple(out)


@dataclass(frozen=True)
class FrozenStability:
    """Stability of a gain-scheduled loop per frozen operating point.

    Attributes
    ----------
    breakpoints : tuple of float
    spectral_radius : ndarray, shape (..., breakpoints)
        Of the exact sampled loop with each breakpoint's gains held.
    stable : ndarray of bool, same shape
    label : str
        ``"frozen"``: stability at every frozen point does not prove the varying loop
        stable (it holds for slow enough variation of the signal).
    """

    breakpoints: tuple
    spectral_radius: np.ndarray
    stable: np.ndarray
    label: str = "frozen"

    @property
    def all_stable(self) -> np.ndarray:
        """Stable at every breakpoint (per table)."""
        return np.all(self.stable, axis=-1)


def frozen_stability(kp: ArrayLike, ki: ArrayLike, kd: ArrayLike, *,
                     settings: SimulationSettings, tf: ArrayLike | None = None) -> FrozenStability:
    """Stability of a scheduled loop per frozen operating point: each breakpoint's gains
    held constant in the loop of ``settings`` (its schedule left out), by
    :func:`spectral_radius`.

    Parameters
    ----------
    kp, ki, kd : array_like, shape (breakpoints,) or (n, breakpoints)
        Gain tables.
    settings : SimulationSettings
        A linear loop with ``schedule_signal`` set (no saturation).
    tf : array_like, optional
        A tuned derivative filter per table, as :func:`spectral_radius` takes it.

    Returns
    -------
    FrozenStability

    Examples
    --------
    >>> from tuner.settings import make_settings
    >>> s = make_settings(schedule_signal="reference", schedule_breakpoints=(0.5, 1.5))
    >>> frozen_stability([10.8, 10.8], [17.7, 17.7], [3.2, 6.0], settings=s).stable.tolist()
    [True, False]
    """
    if not settings.scheduled:
        raise ValueError("schedule_signal: frozen stability is of a gain-scheduled loop; this loop "
                         "has fixed gains (is_stable)")
    fixed = settings.without_schedule()
    tables = np.broadcast_arrays(*(np.asarray(g, dtype=float) for g in (kp, ki, kd)))
    n = len(settings.schedule_breakpoints)
    if tables[0].shape[-1:] != (n,):
        raise ValueError(f"kp, ki, kd: need one value per breakpoint ({n}; got shape "
                         f"{tables[0].shape})")
    filt = None if tf is None else np.broadcast_to(np.asarray(tf, dtype=float)[..., None],
                                                   tables[0].shape).ravel()
    radius = np.asarray(spectral_radius(*(t.ravel() for t in tables), tf=filt, settings=fixed),
                        dtype=float).reshape(tables[0].shape)
    return FrozenStability(tuple(settings.schedule_breakpoints), radius, radius < 1.0)
