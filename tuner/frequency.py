"""The loop in the frequency domain: loop transfer function, margins, peak sensitivities.

For a time-invariant loop (an integral rule of period 1, see
:data:`LTI_RULES`), the sampled loop of :mod:`tuner.loop` is

    L(z) = C(z) * P(z),    P(z) = Cp (zI - Ad)^{-1} Bd * lag(z) * z^{-d}

with ``C(z) = kp + ki*I(z) + kd*D(z)`` read off the steady stencils of
:func:`tuner.numerics.stencil_table` (the derivative filter included),
``lag(z) = beta*z/(z - (1 - beta))`` the motor lag and ``d`` the input delay in
steps. ``P`` maps the command ``w_m`` to the output sample ``y_m`` that the
controller sees at the next step; for the robot it is ``r*dt_kin/(z - 1)``.

:func:`margins` evaluates ``L`` on the unit circle ``z = e^{j w h}`` for any
number of gain triples at once: the gain margin (the factor on all three gains
at which the loop reaches instability through a phase crossover, from the
frequency response), the phase margin and crossover frequency, and the peak
sensitivities ``Ms = max |1/(1 + L)|`` and ``Mt = max |L/(1 + L)|``. Crossings
are located on a dense grid (log-spaced to the Nyquist frequency, with the
plant's resonances added) and refined by bracketing to about 1e-12 relative in
frequency; the three highest local maxima of ``|S|`` and ``|T|`` on the grid are
refined the same way and the highest wins (at a constrained optimum two peaks
often touch the bound). Values agree with
python-control's ``stability_margins`` on the same discrete loop (tested).

The Simpson rules alternate with period 2: their loop has no transfer function
and no margins; :func:`margins` says so. The exact gain margin of every linear
loop, Simpson included, is :func:`tuner.stability.gain_margin` (through the
lifted map).
"""

import functools
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike

from tuner._checks import plain, real_array
from tuner.defaults import GAINS
from tuner.loop import describe
from tuner.metrics import FREQUENCY_METRICS  # noqa: F401 - re-exported
from tuner.numerics import PERIOD, STEADY_FROM, stencil_table
from tuner.settings import SimulationSettings, make_settings

__all__ = ["FREQUENCY_METRICS", "LTI_RULES", "FrequencyModel", "Margins", "frequency_grid",
           "frequency_metrics", "frequency_model", "margins"]

#: Integral rules whose loop is time-invariant (a transfer function exists).
LTI_RULES = tuple(rule for rule, period in PERIOD.items() if period == 1)
_GRID = 2000  # grid points per decade-spanning sweep, before refinement
_LOW = 1e-4  # the grid starts at _LOW * pi/h


@dataclass(frozen=True)
class Margins:
    """Frequency-domain metrics of gain triples (arrays, or floats for scalar gains).

    Attributes
    ----------
    gain_margin : float or ndarray
        Smallest factor ``> 1`` on ``L`` at a phase crossover (``Im L = 0``,
        ``Re L < 0``): ``1/|L|`` there. ``inf`` if no crossover has ``|L| < 1``.
    phase_crossover_frequency : float or ndarray
        Frequency of that crossover (rad/s), NaN if none.
    phase_margin : float or ndarray
        ``180 + arg L`` (degrees, in ``(-180, 180]``) at the gain crossover
        ``|L| = 1`` of smallest ``|phase margin|`` (python-control's choice);
        ``inf`` if ``|L|`` never crosses 1.
    crossover_frequency : float or ndarray
        That gain crossover frequency (rad/s), NaN if none.
    ms, mt : float or ndarray
        ``max |1/(1 + L)|`` and ``max |L/(1 + L)|`` over ``(0, pi/h]``.
    ms_frequency : float or ndarray
        Frequency of the ``Ms`` peak (rad/s).
    mks : float or ndarray
        ``max |C/(1 + L)|``, the peak gain from measurement noise to the command
        (the noise gain, pidtune's ``Mks`` bound).
    """

    gain_margin: float | np.ndarray
    phase_crossover_frequency: float | np.ndarray
    phase_margin: float | np.ndarray
    crossover_frequency: float | np.ndarray
    ms: float | np.ndarray
    mt: float | np.ndarray
    ms_frequency: float | np.ndarray
    mks: float | np.ndarray

    def to_dict(self):
        """Plain dict (lists for arrays; non-finite values as ``None``)."""
        def plain(v):
            arr = np.asarray(v, dtype=float)
            out = np.where(np.isfinite(arr), arr, np.nan).tolist()
            if isinstance(out, list):
                return [None if np.isnan(x) else x for x in out]
            return None if np.isnan(out) else out

        return {k: plain(v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class FrequencyModel:
    """Plant and controller basis of one time-invariant loop on the unit circle.

    ``basis[i]`` is the ``(num, den)`` (ascending powers of ``q = z^{-1}``) of the
    controller term multiplying gain ``i`` of ``(kp, ki, kd)``: 1, ``I(z)``, ``D(z)``.

    Attributes
    ----------
    h : float
    dynamics : tuner.loop.Dynamics
        The loop it describes (its integral rule is period 1).
    basis : tuple
    approximated : bool
        True when built for a Simpson loop with ``approximate=True``: the trapezoid
        rule stands in for the integral.
    """

    h: float
    dynamics: object
    basis: tuple
    approximated: bool
    grid: np.ndarray | None = None
    grid_response: tuple | None = None

    @property
    def integral_rule(self):
        """The integral rule of the model (trapezoid when approximated)."""
        return self.dynamics.integral

    def plant(self, omega):
        """``P(e^{j omega h})`` (see the module docstring), shape of ``omega``."""
        d = self.dynamics
        a, b, c = d.matrices()
        w = np.atleast_1d(np.asarray(omega, dtype=float))
        z = np.exp(1j * w * d.h)
        n = b.shape[0]
        with np.errstate(divide="ignore", invalid="ignore"):
            sol = np.linalg.solve(z[:, None, None] * np.eye(n) - a,
                                  np.broadcast_to(b.astype(complex), (z.shape[0], n))[..., None])
            p = sol[..., 0] @ c
            if d.has_lag:
                p = p * d.beta * z / (z - (1.0 - d.beta))
            if d.delay:
                p = p * z ** (-d.delay)
        return p.reshape(np.shape(omega))

    def response(self, omega):
        """Plant and controller basis at ``omega`` (rad/s).

        Returns
        -------
        p : ndarray, complex, shape (n,)
        b : ndarray, complex, shape (3, n)
            ``C = b.T @ (kp, ki, kd)``.
        """
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        q = np.exp(-1j * omega * self.h)
        b = np.array([_ratio(nd, q) for nd in self.basis])
        return self.plant(omega), b

    def loop(self, gains, omega):
        """``L(e^{j omega h})`` for gain rows ``gains`` (shape ``(n, 3)``): ``(n, len(omega))``."""
        p, b = self.response(omega)
        return (np.atleast_2d(gains) @ b) * p[None, :]

    def spectral_radius(self, gains):
        """Exact spectral radius of this model's loop (its own integral rule) at
        ``gains = (kp, ki, kd)``, by :mod:`tuner.stability`."""
        from tuner.stability import loop_spectral_radius

        kp, ki, kd = (np.array([float(g)]) for g in gains)
        return float(loop_spectral_radius(self.dynamics, kp, ki, kd)[0])


def frequency_grid(h: float, n: int) -> np.ndarray:
    """``n`` log-spaced frequencies (rad/s) from ``1e-4*pi/h`` to the Nyquist ``pi/h``."""
    nyquist = np.pi / h
    return np.logspace(np.log10(_LOW * nyquist), np.log10(nyquist), n)


def frequency_model(settings: SimulationSettings | None = None, *, approximate: bool = False,
                    **overrides: Any) -> FrequencyModel:
    """The :class:`FrequencyModel` of a linear, time-invariant loop.

    Parameters
    ----------
    settings : SimulationSettings, optional
    approximate : bool
        For a Simpson loop, use the trapezoid rule instead (a design model that
        matches Simpson to second order in ``h``) instead of raising.
    **overrides
        Settings by name, ``plant=`` included.

    Raises
    ------
    ValueError
        The integral rule is period 2 (and ``approximate`` is false); margins are
        defined for time-invariant loops only.
    """
    s = make_settings(settings, **overrides)
    dyn = describe(s).dynamics
    approximated = False
    if not dyn.lti:
        if not approximate:
            raise ValueError(
                f"integral: margins are defined for time-invariant loops; the {dyn.integral!r} "
                f"rule alternates with period 2 and has no transfer function (time-invariant "
                f"rules: {', '.join(LTI_RULES)}; the exact gain margin of any linear loop is "
                "tuner.stability.gain_margin)")
        dyn = replace(dyn, integral="trapezoid")
        approximated = True
    return _model(dyn, approximated)


@functools.lru_cache(maxsize=64)
def _model(dyn, approximated):
    h = dyn.h
    row = stencil_table(dyn.integral, dyn.derivative, STEADY_FROM, h)[STEADY_FROM]
    s, i, d = row[0:3], row[3:6], row[6:9]
    # I = S + i.e with S*(1 - q) = s.e, over the common denominator (1 - q)
    integral = (_padd(s, _pmul(i, [1.0, -1.0])), np.array([1.0, -1.0]))
    alpha = dyn.alpha
    derivative = (alpha * d, np.array([1.0, -(1.0 - alpha)]) if dyn.has_filter else np.array([1.0]))
    basis = ((np.array([1.0]), np.array([1.0])), integral, derivative)
    model = FrequencyModel(h=h, dynamics=dyn, basis=basis, approximated=approximated)
    grid = _grid(model)
    p, b = model.response(grid)
    for arr in (grid, p, b):
        arr.setflags(write=False)
    return replace(model, grid=grid, grid_response=(p, b))


def margins(kp: ArrayLike, ki: ArrayLike, kd: ArrayLike, *, tf: ArrayLike | None = None,
            settings: SimulationSettings | None = None, **overrides: Any) -> Margins:
    """Gain and phase margins, crossover frequencies, ``Ms`` and ``Mt`` of the loop.

    Parameters
    ----------
    kp, ki, kd : float or array_like
        Gains (broadcast together).
    tf : float or array_like, optional
        The derivative filter's time constant (s) per gain triple, instead of the
        settings' ``derivative_filter`` (broadcast with the gains; 0: no filter).
    settings : SimulationSettings, optional
    **overrides
        Settings by name (``plant=``, ``integral=``, ...). The integral rule must
        be time-invariant (:data:`LTI_RULES`); saturation and rate limits are
        ignored (margins are a property of the linear loop).

    Returns
    -------
    Margins
        Floats for scalar gains, else arrays of the broadcast shape.

    Examples
    --------
    >>> m = margins(10.0, 5.0, 0.5, integral="trapezoid", dt_kin=0.01)
    >>> round(float(m.ms), 3) > 1
    True
    """
    model = frequency_model(settings, **overrides)
    given = [real_array(name, v) for name, v in zip(GAINS, (kp, ki, kd))]
    if tf is not None:
        given.append(real_array("tf", tf))
    arrays = np.broadcast_arrays(*given)
    shape = arrays[0].shape
    model, gains = _rows(model, [a.ravel() for a in arrays])
    out = _margins(model, gains)
    if shape == ():
        return Margins(**{k: float(v[0]) for k, v in out.items()})
    return Margins(**{k: v.reshape(shape) for k, v in out.items()})


#: The fields of :class:`Margins` each frequency-domain metric needs computed.
_NEEDS = {"ms": ("ms", "ms_frequency"), "mt": ("mt",), "mks": ("mks",),
          "phase_margin": ("phase_margin", "crossover_frequency"),
          "gain_margin": ("gain_margin", "phase_crossover_frequency")}


def frequency_metrics(kp: np.ndarray, ki: np.ndarray, kd: np.ndarray, settings: SimulationSettings,
                      names: Sequence[str] = FREQUENCY_METRICS, screen: bool = False,
                      tf: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The frequency-domain metrics ``names`` of the linear part of ``settings``' loop
    (saturation and rate limit left out) at gain arrays: ``{name: ndarray}``.

    ``gain_margin`` is the exact one of :func:`tuner.stability.gain_margin` (every
    linear loop); the others need a time-invariant rule (``ValueError`` otherwise,
    naming the metric). For a time-invariant loop the two gain margins agree.

    With ``screen=True``, ``ms`` and ``mt`` are the peaks of a parabola through the
    grid's three points around the peak, not refined between grid points: good to
    about 1e-7 relative, several times faster for large batches (a global search's
    first look; every answer is then evaluated exactly). ``tf``: the derivative
    filter's time constant per gain triple, as for :func:`margins`.

    Examples
    --------
    >>> from tuner.settings import make_settings
    >>> s = make_settings(integral="trapezoid", dt_kin=0.01)
    >>> m = frequency_metrics(10.8, 17.7, 3.2, s)
    >>> {k: round(float(v[0]), 3) for k, v in m.items()}
    {'gain_margin': 3.099, 'phase_margin': 34.404, 'ms': 1.691, 'mt': 1.978, 'mks': 1905.802}
    """
    from tuner.stability import loop_gain_margin, small_signal

    kp, ki, kd = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (kp, ki, kd))
    lin = small_signal(settings)
    out = {}
    rest = [n for n in names if n != "gain_margin"]
    if rest:
        if PERIOD[cast(str, lin.integral)] != 1:  # resolved by SimulationSettings
            raise ValueError(f"{rest[0]}: defined for time-invariant loops; the "
                             f"{lin.integral!r} rule alternates with period 2 (time-invariant "
                             f"rules: {', '.join(LTI_RULES)}; gain_margin is defined for every rule)")
        cols = np.broadcast_arrays(kp, ki, kd, *(() if tf is None else (tf,)))
        kp, ki, kd = cols[:3]
        model, gains = _rows(_model(describe(lin).dynamics, False), cols)
        peaks = [n for n in rest if n in _PEAKS] if screen else []
        if peaks:
            out.update(_screen_peaks(model, gains, peaks))
        # only what is asked: the crossings and peaks not needed are not refined
        fields = {f for n in rest if n not in peaks for f in _NEEDS[n]}
        if fields:
            got = _margins(model, gains, fields)
            out.update({n: got[n] for n in rest if n not in peaks})
    if "gain_margin" in names:
        if tf is not None:
            kp, ki, kd, tf = np.broadcast_arrays(kp, ki, kd, tf)
        out["gain_margin"] = loop_gain_margin(describe(lin).dynamics, kp, ki, kd, tf=tf)
    return {n: out[n] for n in names}


def _rows(model, cols):
    """The model and the gain rows of ``cols`` (kp, ki, kd[, tf]), 1-D: rows ``(kp, ki,
    kd)``, or with filter time constants ``(kp, ki, kd, alpha)`` on the model without
    its own filter (see :func:`_controller`)."""
    if len(cols) == 3:
        return model, np.stack(cols, axis=1)
    tf = cols[3]
    if not np.all(tf >= 0):
        raise ValueError(f"tf: the derivative filter time constant must be >= 0 "
                         f"(got {plain(tf[~(tf >= 0)][0])})")
    alpha = np.where(tf == 0, 1.0, model.h / (tf + model.h))
    bare = _model(_unfiltered(model.dynamics), model.approximated)
    return bare, np.stack(list(cols[:3]) + [alpha], axis=1)


#: Local maxima of |S| (and of |T|) on the grid refined per gain row.
_PEAKS_REFINED = 3
#: The peaks :func:`frequency_metrics` can screen from the grid alone.
_PEAKS = ("ms", "mt", "mks")


def _controller(model, g, b, omega):
    """``C`` of gain rows ``g`` at basis values ``b`` (3, m) of frequencies ``omega``
    (m,): ``g @ b`` for rows ``(kp, ki, kd)``; rows ``(kp, ki, kd, alpha)`` carry their
    own derivative filter ``alpha/(1 - (1 - alpha) q)``, ``q = exp(-j omega h)``, on a
    model built without one (:func:`_unfiltered`)."""
    if g.shape[1] == 3:
        return g @ b
    alpha = g[:, 3:4]
    q = np.exp(-1j * omega * model.h)[None, :]
    return g[:, :2] @ b[:2] + g[:, 2:3] * b[2][None, :] * (alpha / (1.0 - (1.0 - alpha) * q))


def _unfiltered(dyn):
    """``dyn`` without its derivative filter: the model of rows with their own."""
    return replace(dyn, has_filter=False, alpha=1.0)


def _screen_peaks(model, gains, names, chunk=512):
    """``ms``, ``mt`` and ``mks`` from the grid: ``L`` in real arithmetic, the peak of a parabola
    (in log frequency) through the largest grid value and its neighbours."""
    p, b = model.grid_response
    pb = b * p[None, :]
    re, im = np.ascontiguousarray(pb.real), np.ascontiguousarray(pb.imag)
    x = np.log(model.grid)
    cre, cim = np.ascontiguousarray(b.real), np.ascontiguousarray(b.imag)
    out = {n: np.empty(gains.shape[0]) for n in names}
    for lo in range(0, gains.shape[0], chunk):
        g = gains[lo:lo + chunk]
        if g.shape[1] == 3:  # in real arithmetic: two products
            lr, li = g @ re, g @ im
        else:
            c = _controller(model, g, b, model.grid)
            loop = c * p[None, :]
            lr, li = loop.real, loop.imag
            cre_g, cim_g = c.real, c.imag
        den = (1.0 + lr) ** 2 + li * li
        with np.errstate(divide="ignore", invalid="ignore"):
            for n in names:
                if n == "ms":
                    v = 1.0 / den
                elif n == "mt":
                    v = (lr * lr + li * li) / den
                else:
                    cr, ci = (g @ cre, g @ cim) if g.shape[1] == 3 else (cre_g, cim_g)
                    v = (cr * cr + ci * ci) / den
                out[n][lo:lo + chunk] = np.sqrt(_parabola_peak(v, x))
    return out


def _parabola_peak(v, x):
    """Per row of ``v`` (values on the abscissae ``x``), the vertex of the parabola
    through its largest value and the two beside it (the largest value itself at an
    end of the grid, or where the parabola does not rise above it)."""
    rows = np.arange(v.shape[0])
    filled = np.where(np.isnan(v), -np.inf, v)
    i = np.argmax(filled, axis=1)
    best = filled[rows, i]
    j = np.clip(i, 1, v.shape[1] - 2)
    y0, y1, y2 = filled[rows, j - 1], filled[rows, j], filled[rows, j + 1]
    x0, x1, x2 = x[j - 1], x[j], x[j + 1]
    # Lagrange form of the parabola's vertex value on an uneven grid
    d0, d2 = x0 - x1, x2 - x1
    a = ((y0 - y1) / d0 - (y2 - y1) / d2) / (d0 - d2)
    bb = (y0 - y1) / d0 - a * d0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        vertex = y1 - bb * bb / (4.0 * a)
    inner = (i == j) & (a < 0) & np.isfinite(vertex)
    return np.where(inner, np.maximum(vertex, best), best)


def _grid(model):
    """The evaluation grid: log-spaced to the Nyquist frequency, a sparse tail down to
    ``1e-9*pi/h`` (``Mt`` of a loop with integral action tends to 1 as ``w -> 0``),
    and the neighbourhood of the plant's resonances."""
    h = model.h
    base = np.concatenate([np.logspace(np.log10(1e-9 * np.pi / h), np.log10(_LOW * np.pi / h),
                                       60, endpoint=False), frequency_grid(h, _GRID)])
    a = model.dynamics.matrices()[0]
    extra = np.abs(np.angle(np.linalg.eigvals(a))) / h
    extra = extra[(extra > base[0]) & (extra < base[-1])]
    # a lightly damped pair peaks within a few percent of its natural frequency
    near = (extra[:, None] * np.linspace(0.95, 1.05, 41)[None, :]).ravel()
    return np.unique(np.concatenate([base, near]))


_FIELDS = ("gain_margin", "phase_crossover_frequency", "phase_margin", "crossover_frequency",
           "ms", "mt", "ms_frequency", "mks")


def _margins(model, gains, fields=_FIELDS, chunk=256):
    """The :class:`Margins` fields ``fields`` of gain rows ``gains`` (n, 3), as arrays."""
    omega = model.grid
    p, b = model.grid_response
    keys = [k for k in _FIELDS if k in fields]
    out = {k: np.empty(gains.shape[0]) for k in keys}
    for lo in range(0, gains.shape[0], chunk):
        g = gains[lo:lo + chunk]
        control = _controller(model, g, b, omega)
        part = _margins_chunk(model, g, omega, control * p[None, :], set(keys), control)
        for k in keys:
            out[k][lo:lo + chunk] = part[k]
    return out


def _loop_at(model, g, omega, controller=False):
    """``L`` of gain rows ``g`` (n, 3) at frequencies ``omega`` (n,) or (n, k); with
    ``controller``, ``(C, L)``."""
    omega = np.asarray(omega, dtype=float)
    flat = omega.reshape(omega.shape[0], -1)
    p, b = model.response(flat.ravel())
    k = flat.shape[1]
    gains = np.repeat(g, k, axis=0)
    if g.shape[1] == 3:
        c = np.einsum("ni,in->n", gains, b)
    else:  # the rows' own derivative filters (see _controller)
        alpha = gains[:, 3]
        q = np.exp(-1j * flat.ravel() * model.h)
        c = (np.einsum("ni,in->n", gains[:, :2], b[:2])
             + gains[:, 2] * b[2] * (alpha / (1.0 - (1.0 - alpha) * q)))
    loop = (c * p).reshape(omega.shape)
    return (c.reshape(omega.shape), loop) if controller else loop


def _sensitivity(c, v):
    return 1.0 / np.abs(1.0 + v)


def _complementary(c, v):
    return np.abs(v) / np.abs(1.0 + v)


def _noise(c, v):
    return np.abs(c) / np.abs(1.0 + v)


def _log_gain(c, v):
    return np.log(np.abs(v))


def _imaginary(c, v):
    return v.imag


# (function of C and L, kind): the quantities located on the grid and refined
_TARGETS = {"ms": (_sensitivity, "max"), "mt": (_complementary, "max"), "mks": (_noise, "max"),
            "gain_crossover": (_log_gain, "root"), "phase_crossover": (_imaginary, "root")}


def _refine(model, g, jobs, rounds=3, points=32):
    """Refine every job at once: ``jobs[name] = (rows, lo, hi)`` brackets in frequency.

    Each round evaluates ``points`` log-spaced frequencies inside every bracket in
    one call and keeps the sub-bracket holding the peak (``max``: the best point and
    its two neighbours) or the first sign change (``root``); a last parabolic
    (``max``, through the last round's three points) or secant (``root``) step
    finishes. A peak's bracket shrinks by ``(points - 1)/2`` per round, a root's by
    ``points - 1`` (from the grid's 0.5 % to about 3e-6 and 3e-7 after 3 rounds), so
    peaks are good to ~1e-15 and crossing frequencies to ~1e-12.
    Returns ``{name: (rows, omega, value)}``.
    """
    names = [n for n in jobs if jobs[n][0].size]
    if not names:
        return {}
    rows = np.concatenate([jobs[n][0] for n in names])
    lo = np.log(np.concatenate([jobs[n][1] for n in names]))
    hi = np.log(np.concatenate([jobs[n][2] for n in names]))
    kinds = np.concatenate([np.full(jobs[n][0].size, i) for i, n in enumerate(names)])
    funcs = [_TARGETS[n][0] for n in names]
    is_max = np.array([_TARGETS[n][1] == "max" for n in names])[kinds]
    frac = np.linspace(0.0, 1.0, points)
    gg = g[rows]

    def values(x):
        c, v = _loop_at(model, gg, np.exp(x), controller=True)
        out = np.empty(x.shape)
        for i, f in enumerate(funcs):
            sel = kinds == i
            if np.any(sel):
                out[sel] = f(c[sel], v[sel])
        return out

    r = np.arange(rows.shape[0])
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for _ in range(rounds):
            x = lo[:, None] + (hi - lo)[:, None] * frac[None, :]
            v = values(x)
            # peaks: the best point and its neighbours
            j = np.argmax(np.where(np.isnan(v), -np.inf, v), axis=1)
            jm = np.clip(j, 1, points - 2)
            # roots: the first sign change (the bracket always holds one)
            change = np.signbit(v[:, :-1]) != np.signbit(v[:, 1:])
            jr = np.where(change.any(axis=1), change.argmax(axis=1), 0)
            new_lo = np.where(is_max, x[r, jm - 1], x[r, jr])
            new_hi = np.where(is_max, x[r, jm + 1], x[r, jr + 1])
            lo, hi = new_lo, new_hi
        # last step: parabola through the last round's three points around a peak, or
        # the secant through a root's bracket (both ends evaluated already)
        mid = np.where(is_max, x[r, jm], 0.5 * (lo + hi))
        x3 = np.stack([lo, mid, hi], axis=1)
        v3 = np.stack([np.where(is_max, v[r, jm - 1], v[r, jr]),
                       np.where(is_max, v[r, jm], np.nan),
                       np.where(is_max, v[r, jm + 1], v[r, jr + 1])], axis=1)
        d = 0.5 * (hi - lo)
        curv = v3[:, 0] - 2.0 * v3[:, 1] + v3[:, 2]
        vertex = mid + d * 0.5 * (v3[:, 0] - v3[:, 2]) / curv
        secant = (lo * v3[:, 2] - hi * v3[:, 0]) / (v3[:, 2] - v3[:, 0])
        final = np.where(is_max, vertex, secant)
        final = np.where(np.isfinite(final) & (final >= lo) & (final <= hi), final, mid)
        vf = values(final[:, None])[:, 0]
        # a peak is kept only where the step improved on the sampled points
        better = vf >= np.nanmax(v3, axis=1)
        final = np.where(is_max & ~better, x3[np.arange(x3.shape[0]),
                                              np.nanargmax(v3, axis=1)], final)
        vf = np.where(is_max & ~better, np.nanmax(v3, axis=1), vf)
    out, start = {}, 0
    for n in names:
        size = jobs[n][0].size
        out[n] = (rows[start:start + size], np.exp(final[start:start + size]),
                  vf[start:start + size])
        start += size
    return out


def _margins_chunk(model, g, omega, loop, keys=frozenset(_FIELDS), control=None):
    n = g.shape[0]
    rows = np.arange(n)
    jobs = {}
    result = {}
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        peaks = {}
        for name in ("ms", "mt", "mks"):
            if name not in keys:
                continue
            v = _TARGETS[name][0](control, loop)
            filled = np.where(np.isnan(v), -np.inf, v)
            i = np.argmax(filled, axis=1)
            peaks[name] = (v[rows, i], omega[i])
            # the grid's highest local maxima, not only its highest point: at a constrained
            # optimum two peaks of |S| often touch the bound, and the grid samples the one
            # that is truly higher a little lower
            r, k = _local_maxima(filled, _PEAKS_REFINED)
            jobs[name] = (r, omega[k - 1], omega[k + 1])
        if "phase_margin" in keys:
            # gain crossovers: log|L| changes sign between grid points
            mag = np.log(np.abs(loop))
            r, k = np.nonzero(np.signbit(mag[:, :-1]) != np.signbit(mag[:, 1:]))
            jobs["gain_crossover"] = (r, omega[k], omega[k + 1])
        if "gain_margin" in keys:
            # phase crossovers: Im L changes sign where Re L < 0
            im = loop.imag
            r, k = np.nonzero((np.signbit(im[:, :-1]) != np.signbit(im[:, 1:]))
                              & (loop.real[:, :-1] + loop.real[:, 1:] < 0))
            jobs["phase_crossover"] = (r, omega[k], omega[k + 1])
        done = _refine(model, g, jobs)
        for name in peaks:
            best, where = peaks[name][0].copy(), peaks[name][1].copy()
            if name in done:
                rr, w, val = done[name]
                # a row may have several brackets: the highest refined peak wins
                order = np.lexsort((-np.where(np.isnan(val), -np.inf, val), rr))
                first = order[np.unique(rr[order], return_index=True)[1]]
                rr, w, val = rr[first], w[first], val[first]
                up = val > best[rr]
                best[rr[up]], where[rr[up]] = val[up], w[up]
            result[name], result[name + "_frequency"] = best, where
        if "phase_margin" in keys:
            pm, wc = np.full(n, np.inf), np.full(n, np.nan)
            if "gain_crossover" in done:
                rr, w, _ = done["gain_crossover"]
                margin = np.mod(np.degrees(np.angle(_loop_at(model, g[rr], w))), 360.0) - 180.0
                # per triple, the crossing of smallest |margin| (python-control's choice)
                order = np.lexsort((np.abs(margin), rr))
                pick = order[np.unique(rr[order], return_index=True)[1]]
                pm[rr[pick]], wc[rr[pick]] = margin[pick], w[pick]
            result["phase_margin"], result["crossover_frequency"] = pm, wc
        if "gain_margin" in keys:
            result["gain_margin"], result["phase_crossover_frequency"] = _gain_margins(
                model, g, omega, loop, done.get("phase_crossover"))
    return {k: result[k] for k in keys}


def _local_maxima(v, most):
    """``(rows, columns)`` of the ``most`` highest interior local maxima of each row of
    ``v`` (fewer where a row has fewer)."""
    inner = (v[:, 1:-1] >= v[:, :-2]) & (v[:, 1:-1] >= v[:, 2:]) & np.isfinite(v[:, 1:-1])
    ranked = np.where(inner, v[:, 1:-1], -np.inf)
    top = np.argsort(-ranked, axis=1)[:, :most]
    rows = np.repeat(np.arange(v.shape[0]), top.shape[1])
    cols = top.ravel()
    keep = np.isfinite(ranked[rows, cols])
    return rows[keep], cols[keep] + 1


def _gain_margins(model, g, omega, loop, crossings):
    """Gain margin and its frequency per gain row, from the refined phase crossovers
    ``crossings`` (``(rows, omega, value)`` or ``None``) and the Nyquist frequency."""
    n = g.shape[0]
    rows = np.arange(n)
    cand_r, cand_w, cand_gm = [], [], []
    if crossings is not None:
        rr, w, _ = crossings
        at = _loop_at(model, g[rr], w)
        ok = at.real < 0
        cand_r.append(rr[ok])
        cand_w.append(w[ok])
        cand_gm.append(1.0 / np.abs(at[ok]))
    # L is real at the Nyquist frequency: a crossover there when negative
    nyq = loop[:, -1]
    ok = nyq.real < 0
    cand_r.append(rows[ok])
    cand_w.append(np.full(int(ok.sum()), omega[-1]))
    cand_gm.append(1.0 / np.abs(nyq[ok]))
    cr, cw, cg = (np.concatenate(x) for x in (cand_r, cand_w, cand_gm))
    upper = cg > 1.0
    cr, cw, cg = cr[upper], cw[upper], cg[upper]
    gm, w180 = np.full(n, np.inf), np.full(n, np.nan)
    if cr.size:
        order = np.lexsort((cg, cr))
        pick = order[np.unique(cr[order], return_index=True)[1]]
        gm[cr[pick]], w180[cr[pick]] = cg[pick], cw[pick]
    return gm, w180


def _pmul(a, b):
    return np.convolve(np.asarray(a, dtype=float), np.asarray(b, dtype=float))


def _padd(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    out = np.zeros(max(len(a), len(b)))
    out[:len(a)] += a
    out[:len(b)] += b
    return out


def _ratio(num_den, q):
    num, den = num_den
    # ascending powers of q: np.polyval wants the highest power first
    return np.polyval(np.asarray(num, dtype=float)[::-1], q) / np.polyval(
        np.asarray(den, dtype=float)[::-1], q)
