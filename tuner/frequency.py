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
plant's resonances added) and refined by bisection to 1e-12 relative in
frequency; peaks are refined by golden-section search. Values agree with
python-control's ``stability_margins`` on the same discrete loop (tested).

The Simpson rules alternate with period 2: their loop has no transfer function
and no margins; :func:`margins` says so. The exact gain margin of every linear
loop, Simpson included, is :func:`tuner.stability.gain_margin` (through the
lifted map).
"""

import functools
from dataclasses import dataclass, replace

import numpy as np

from tuner.loop import describe
from tuner.numerics import PERIOD, STEADY_FROM, stencil_table
from tuner.settings import make_settings

__all__ = ["FREQUENCY_METRICS", "LTI_RULES", "FrequencyModel", "Margins", "frequency_grid",
           "frequency_model", "margins"]

#: Integral rules whose loop is time-invariant (a transfer function exists).
LTI_RULES = tuple(rule for rule, period in PERIOD.items() if period == 1)
#: The frequency-domain metrics, by name (what :class:`Margins` holds).
FREQUENCY_METRICS = ("gain_margin", "phase_margin", "ms", "mt")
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
    """

    gain_margin: object
    phase_crossover_frequency: object
    phase_margin: object
    crossover_frequency: object
    ms: object
    mt: object
    ms_frequency: object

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

    def crossover_gain(self):
        """``|P|`` where its phase has turned by 180 degrees from its low-frequency
        value, else at the Nyquist frequency: the size of the loop gain per unit of
        ``kp`` near where a P loop goes unstable (the robot: ``r*dt_kin/2``)."""
        return _crossover_gain(self.dynamics)


def frequency_grid(h, n):
    """``n`` log-spaced frequencies (rad/s) from ``1e-4*pi/h`` to the Nyquist ``pi/h``."""
    nyquist = np.pi / h
    return np.logspace(np.log10(_LOW * nyquist), np.log10(nyquist), n)


def frequency_model(settings=None, *, approximate=False, **overrides):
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
    return FrequencyModel(h=h, dynamics=dyn, basis=basis, approximated=approximated)


def _crossover_gain(dyn, points=2048):
    a, b, c = dyn.matrices()
    n = b.shape[0]
    z = np.exp(1j * np.linspace(0.0, np.pi, points + 1)[1:])
    sol = np.linalg.solve(z[:, None, None] * np.eye(n) - a,
                          np.broadcast_to(b.astype(complex), (points, n))[..., None])
    resp = sol[..., 0] @ c
    phase = np.unwrap(np.angle(resp))
    cross = np.flatnonzero(phase <= phase[0] - np.pi)
    gain = abs(resp[cross[0]] if cross.size else resp[-1])
    return float(gain) if np.isfinite(gain) and gain > 0 else 1.0


def margins(kp, ki, kd, *, settings=None, **overrides):
    """Gain and phase margins, crossover frequencies, ``Ms`` and ``Mt`` of the loop.

    Parameters
    ----------
    kp, ki, kd : float or array_like
        Gains (broadcast together).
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
    arrays = [np.asarray(v, dtype=float) for v in (kp, ki, kd)]
    for name, arr in zip(("kp", "ki", "kd"), arrays):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}: must be finite")
    kp, ki, kd = np.broadcast_arrays(*arrays)
    shape = kp.shape
    gains = np.stack([kp.ravel(), ki.ravel(), kd.ravel()], axis=1)
    out = _margins(model, gains)
    if shape == ():
        return Margins(**{k: float(v[0]) for k, v in out.items()})
    return Margins(**{k: v.reshape(shape) for k, v in out.items()})


def _grid(model):
    """The evaluation grid: log-spaced, plus the plant's pole and zero frequencies."""
    h = model.h
    base = frequency_grid(h, _GRID)
    a = model.dynamics.matrices()[0]
    extra = np.abs(np.angle(np.linalg.eigvals(a))) / h
    extra = extra[(extra > base[0]) & (extra < base[-1])]
    # a lightly damped pair peaks within a few percent of its natural frequency
    near = (extra[:, None] * np.linspace(0.95, 1.05, 41)[None, :]).ravel()
    return np.unique(np.concatenate([base, near]))


def _margins(model, gains, chunk=256):
    omega = _grid(model)
    p, b = model.response(omega)
    keys = ("gain_margin", "phase_crossover_frequency", "phase_margin", "crossover_frequency",
            "ms", "mt", "ms_frequency")
    out = {k: np.empty(gains.shape[0]) for k in keys}
    for lo in range(0, gains.shape[0], chunk):
        g = gains[lo:lo + chunk]
        loop = (g @ b) * p[None, :]
        part = _margins_chunk(model, g, omega, loop)
        for k in keys:
            out[k][lo:lo + chunk] = part[k]
    return out


def _loop_at(model, g, omega):
    """``L`` of gain rows ``g`` (n, 3) at one frequency each (n,)."""
    p, b = model.response(omega)
    return np.einsum("ni,in->n", g, b) * p


def _bisect(model, g, lo, hi, f, iterations=60):
    """Roots of ``f(L, omega)`` in the brackets ``[lo, hi]`` (one per row of ``g``);
    bisection in log frequency."""
    flo = f(_loop_at(model, g, lo))
    for _ in range(iterations):
        mid = np.sqrt(lo * hi)
        fm = f(_loop_at(model, g, mid))
        left = np.sign(fm) == np.sign(flo)
        lo = np.where(left, mid, lo)
        flo = np.where(left, fm, flo)
        hi = np.where(left, hi, mid)
        if np.all(hi / lo - 1.0 < 1e-13):
            break
    return np.sqrt(lo * hi)


def _golden_max(model, g, lo, hi, f, iterations=80):
    """Maximise ``f(L)`` over ``[lo, hi]`` per row (golden section in log frequency)."""
    ratio = (np.sqrt(5.0) - 1.0) / 2.0
    a, c = np.log(lo), np.log(hi)
    x1 = c - ratio * (c - a)
    x2 = a + ratio * (c - a)
    f1 = f(_loop_at(model, g, np.exp(x1)))
    f2 = f(_loop_at(model, g, np.exp(x2)))
    for _ in range(iterations):
        right = f1 < f2  # the maximum lies in [x1, c]
        a = np.where(right, x1, a)
        c = np.where(right, c, x2)
        x1, x2 = (np.where(right, x2, c - ratio * (c - a)),
                  np.where(right, a + ratio * (c - a), x1))
        fresh = f(_loop_at(model, g, np.exp(np.where(right, x2, x1))))
        f1, f2 = np.where(right, f2, fresh), np.where(right, fresh, f1)
        if np.all(c - a < 1e-12):
            break
    return np.maximum(f1, f2), np.exp(np.where(f1 >= f2, x1, x2))


def _peak(model, g, omega, values, f):
    """Peak of ``f(L)`` over the grid, refined around the grid maximum per row."""
    i = np.argmax(values, axis=1)
    n = omega.shape[0]
    lo = omega[np.maximum(i - 1, 0)]
    hi = omega[np.minimum(i + 1, n - 1)]
    grid_best = values[np.arange(values.shape[0]), i]
    refined, where = _golden_max(model, g, lo, hi, f)
    better = refined > grid_best
    return np.where(better, refined, grid_best), np.where(better, where, omega[i])


def _margins_chunk(model, g, omega, loop):
    n = g.shape[0]
    rows = np.arange(n)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        sens = 1.0 / np.abs(1.0 + loop)
        comp = np.abs(loop) * sens
        ms, ms_w = _peak(model, g, omega, sens, lambda v: 1.0 / np.abs(1.0 + v))
        mt, _ = _peak(model, g, omega, comp, lambda v: np.abs(v) / np.abs(1.0 + v))
        # gain crossovers: log|L| changes sign between grid points
        mag = np.log(np.abs(loop))
        pm = np.full(n, np.inf)
        wc = np.full(n, np.nan)
        r, k = np.nonzero(np.signbit(mag[:, :-1]) != np.signbit(mag[:, 1:]))
        if r.size:
            w = _bisect(model, g[r], omega[k], omega[k + 1], lambda v: np.log(np.abs(v)))
            phase = np.degrees(np.angle(_loop_at(model, g[r], w)))
            margin = np.mod(phase, 360.0) - 180.0
            # per triple, the crossing of smallest |margin|
            order = np.lexsort((np.abs(margin), r))
            first = np.unique(r[order], return_index=True)[1]
            pick = order[first]
            pm[r[pick]] = margin[pick]
            wc[r[pick]] = w[pick]
        # phase crossovers: Im L changes sign where Re L < 0 (and the Nyquist point)
        gm = np.full(n, np.inf)
        w180 = np.full(n, np.nan)
        im = loop.imag
        r, k = np.nonzero((np.signbit(im[:, :-1]) != np.signbit(im[:, 1:]))
                          & (loop.real[:, :-1] + loop.real[:, 1:] < 0))
        cand_r, cand_w, cand_gm = [], [], []
        if r.size:
            w = _bisect(model, g[r], omega[k], omega[k + 1], lambda v: v.imag)
            at = _loop_at(model, g[r], w)
            ok = at.real < 0
            cand_r.append(r[ok])
            cand_w.append(w[ok])
            cand_gm.append(1.0 / np.abs(at[ok]))
        nyq = loop[:, -1]
        ok = nyq.real < 0
        cand_r.append(rows[ok])
        cand_w.append(np.full(int(ok.sum()), omega[-1]))
        cand_gm.append(1.0 / np.abs(nyq[ok]))
        cr, cw, cg = (np.concatenate(x) for x in (cand_r, cand_w, cand_gm))
        upper = cg > 1.0
        cr, cw, cg = cr[upper], cw[upper], cg[upper]
        if cr.size:
            order = np.lexsort((cg, cr))
            first = np.unique(cr[order], return_index=True)[1]
            pick = order[first]
            gm[cr[pick]] = cg[pick]
            w180[cr[pick]] = cw[pick]
    return {"gain_margin": gm, "phase_crossover_frequency": w180, "phase_margin": pm,
            "crossover_frequency": wc, "ms": ms, "mt": mt, "ms_frequency": ms_w}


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
