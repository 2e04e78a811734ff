"""The closed loop: scalar and batch simulation of the discrete PID on the robot.

Paper mode (the defaults of :class:`~tuner.settings.SimulationSettings`) is SPEC
section 1 exactly: at step ``m = 1 .. N`` the controller sees ``e_m = ref - x_{m-1}``,
outputs ``w_m = kp*e_m + ki*I_m + kd*D_m`` with the paper's Simpson integral and
3-point derivative, and the plant moves ``x_m = x_{m-1} + w_m*r*dt_kin``.

One step loop serves both entry points. It runs over blocks of gain triples
with time as the outer loop and the triples of a block as the inner loop, so the
inner loop has no dependence between iterations and compiles to SIMD code; the
blocks run in parallel. Everything that does not depend on the gains (the rule
stencils, reference, noise, disturbance) is precomputed per step outside it.
Each combination of constant options (serial or parallel, the plain linear loop
or the general one, which sums and whether the rise time is tracked) is its own
numba kernel, compiled the first time it is used and cached on disk
(see :func:`_make_kernel`).
"""

import warnings
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange
from numba.core import types
from numba.extending import intrinsic

from models.actuator import lag_coefficient, lag_step, rate_limit, saturate
from models.kinematics import straight_line_step
from tuner.metrics import ACC, METRIC_NAMES, Metrics, compute_metrics, from_accumulators
from tuner.numerics import filter_coefficient, stencil_table
from tuner.settings import SimulationSettings, make_settings

__all__ = ["BatchResult", "LoopInputs", "SimulationResult", "check_settings", "loop_inputs",
           "reference", "simulate", "simulate_many"]

_AW_CODES = {"none": 0, "clamping": 1, "back-calculation": 2}
_BLOCK = 64  # gain triples per block: measured fastest (state stays in L1)
_NACC = len(ACC)
_RISE_CHUNK = 64  # steps between checks whether a block still needs rise tracking


@dataclass(frozen=True)
class SimulationResult:
    """One simulated closed-loop run.

    Attributes
    ----------
    t : ndarray, shape (N + 1,)
        Sample times ``k*h``.
    x : ndarray, shape (N + 1,)
        Distance at each sample.
    e : ndarray, shape (N + 1,)
        Error the controller saw at each sample (``ref - measured x``).
    w : ndarray, shape (N + 1,)
        Wheel-speed command computed at each sample (after saturation); the
        last one is computed but not applied within the horizon.
    ref : ndarray, shape (N + 1,)
        Reference at each sample.
    gains : dict
        ``{"kp", "ki", "kd"}``.
    settings : SimulationSettings
    metrics : Metrics
    """

    t: np.ndarray
    x: np.ndarray
    e: np.ndarray
    w: np.ndarray
    ref: np.ndarray
    gains: dict
    settings: SimulationSettings
    metrics: Metrics = field(repr=False)


@dataclass(frozen=True)
class BatchResult:
    """Metrics of many runs that share settings and differ in gains.

    Attributes
    ----------
    kp, ki, kd : ndarray, shape (n,)
    metrics : dict of str to ndarray
        One array of length ``n`` per metric name (``tuner.metrics.METRIC_NAMES``);
        never-reached times are NaN.
    settled, diverged : ndarray of bool, shape (n,)
    settings : SimulationSettings
    x, w : ndarray, shape (n, N + 1), or None
        Trajectories, only when asked for (``store=True``).
    """

    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    metrics: dict
    settled: np.ndarray
    diverged: np.ndarray
    settings: SimulationSettings
    x: np.ndarray | None = None
    w: np.ndarray | None = None

    def __len__(self):
        return self.kp.shape[0]


def reference(settings):
    """Reference ``ref_k`` at the samples ``k = 0 .. N`` of a scenario.

    Parameters
    ----------
    settings : SimulationSettings

    Returns
    -------
    ndarray, shape (N + 1,)
    """
    s = settings
    t = np.arange(s.steps + 1) * s.h
    if s.scenario == "step":
        return np.full(t.shape, float(s.ref))
    if s.scenario == "ramp":
        return s.ref + s.ramp_speed * t
    if s.scenario == "sine":
        return s.ref + s.sine_amplitude * np.sin(2.0 * np.pi * s.sine_frequency * t)
    return _csv_reference(s.reference_csv, t)


def _csv_reference(path, t):
    try:
        with warnings.catch_warnings():
            # an empty or header-only file: numpy warns, then we raise one clear error
            warnings.simplefilter("ignore", UserWarning)
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as exc:
        raise ValueError(f"reference_csv: cannot read {path!r} as CSV with header t,ref ({exc})") from None
    if data.shape[1] != 2 or data.shape[0] < 1:
        raise ValueError(f"reference_csv: {path!r} needs exactly two columns t,ref and at least one row")
    ts, rs = data[:, 0], data[:, 1]
    if not (np.all(np.isfinite(ts)) and np.all(np.isfinite(rs))):
        raise ValueError(f"reference_csv: {path!r} holds non-finite values")
    if np.any(np.diff(ts) <= 0):
        raise ValueError(f"reference_csv: {path!r} times must increase strictly")
    return np.interp(t, ts, rs)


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
        ``seen_k - x_k``).
    dref : ndarray, shape (N + 2,)
        Derivative-on-measurement correction by step ``m``: the derivative
        stencil applied to the reference (zero when differentiating the error).
    dist : ndarray, shape (N + 1,)
        Wheel-speed disturbance by sample ``k``.
    """

    table: np.ndarray
    ref: np.ndarray
    seen: np.ndarray
    dref: np.ndarray
    dist: np.ndarray


def loop_inputs(settings):
    """The gain-independent per-step inputs of one setting (see :class:`LoopInputs`).

    Other formulations of the same loop (the CasADi engine) use these so that
    they see exactly the simulator's reference, noise draw and disturbance.
    """
    s = settings
    n = s.steps
    ref = reference(s)
    table = stencil_table(s.integral, s.derivative, n + 1, s.h)
    noise = np.zeros(n + 1)
    if s.noise_std > 0:
        noise = np.random.default_rng(s.seed).normal(0.0, s.noise_std, n + 1)
    seen = ref - noise
    dref = np.zeros(n + 2)
    if s.derivative_on == "measurement":
        # D of (-y) = D of e minus D of ref: the ref part is the same for all gains
        ref_by_m = np.concatenate(([0.0, 0.0], ref))  # index m+1 -> ref_{m-1}
        m = np.arange(1, n + 2)
        dref[1:] = (table[1:, 6] * ref_by_m[m + 1] + table[1:, 7] * ref_by_m[m]
                    + table[1:, 8] * ref_by_m[m - 1])
    t = np.arange(n + 1) * s.h
    dist = np.where(t >= s.disturbance_start, float(s.disturbance), 0.0)
    return LoopInputs(table, ref, seen, dref, dist)


@dataclass(frozen=True)
class _Prepared:
    """Loop inputs plus the kernel's scalar parameters and feature flags.

    ``plain`` says the controller sees the true error (no noise) and there is no
    disturbance or derivative-on-measurement term; ``split`` says every stencil
    row has a zero half (see ``_UPDATE``/``_CARRY``). Both are read off the
    inputs themselves, so the fast kernel is used only where it is exact.
    """

    inputs: LoopInputs
    scalars: tuple
    flags: tuple
    plain: bool
    split: bool


def _prepare(s):
    inp = loop_inputs(s)
    step = inp.ref[-1] - s.x0
    if step == 0:
        raise ValueError("ref: the final reference must differ from x0 (metrics are relative to the step)")
    w_max = np.inf if s.w_max is None else float(s.w_max)
    dw_max = np.inf if s.accel_max is None else float(s.accel_max) * s.dt_kin
    scalars = (
        float(s.x0), float(s.r), float(s.dt_kin), filter_coefficient(s.derivative_filter, s.h),
        w_max, _AW_CODES[s.anti_windup], dw_max, lag_coefficient(s.motor_tau, s.dt_kin),
        float(s.band) * abs(step), 1.0 if step > 0 else -1.0, abs(step),
    )
    flags = (s.derivative_filter > 0, s.w_max is not None, s.accel_max is not None,
             s.motor_tau > 0)
    plain = bool(np.array_equal(inp.seen, inp.ref) and not np.any(inp.dist)
                 and not np.any(inp.dref))
    t = inp.table
    split = bool(np.all(np.all(t[:, 0:3] == 0, axis=1) | np.all(t[:, 3:6] == 0, axis=1)))
    return _Prepared(inp, scalars, flags, plain, split)


def check_settings(settings):
    """Raise ``ValueError`` naming the setting if ``settings`` cannot be simulated.

    :class:`~tuner.settings.SimulationSettings` checks each value; this also reads
    the reference (an unreadable or empty ``reference_csv``) and rejects a zero step
    (final reference equal to ``x0``), so config loaders can refuse such settings
    before any output is written.
    """
    _prepare(settings)


def _back_calculation_gains(kp, ki, kd, s):
    """Per-triple back-calculation gain ``h/(Tt*ki)`` (0 where ki == 0)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        if s.tracking_time is not None:
            tt = np.full(kp.shape, float(s.tracking_time))
        else:
            ti = kp / ki
            td = kd / kp
            tt = np.where(kd > 0, np.sqrt(np.abs(ti * td)), np.abs(ti))
        tt = np.where(np.isfinite(tt) & (tt > 0), tt, s.h)
        kb = np.where(ki != 0, s.h / (tt * ki), 0.0)
    return kb


# Rows of the per-block state, as offsets into one flat array of _BLOCK values per
# row. Module-level ints are compile-time constants to numba and a 1-D contiguous
# array is indexed without its runtime strides, so every row is a fixed offset from
# one pointer, even in a function that receives the array: the compiler proves the
# rows never overlap (which lets it vectorise the inner loop).
(_X, _EA, _EB, _S, _KP, _KI, _KD, _KB, _DF, _AW, _IPREV, _WPREV, _WACT,
 _LEAD, _KPEAK, _KOUT, _K10, _K90, _IAE, _ISE, _ITAE, _EFF, _PEAKW, _WSUM, _WSQ, _NSAT,
 _EMAX, _NSTATE) = range(0, 28 * _BLOCK, _BLOCK)
# where each accumulator of tuner.metrics.ACC lives in the state array
_ACC_ROWS = (_LEAD, _KPEAK, _KOUT, _K10, _K90, _IAE, _ISE, _ITAE, _EFF, _PEAKW, _WSUM, _WSQ,
             _NSAT, _X, _EMAX)
# How a step applies its integral stencil (see _control): every rule of
# tuner.numerics either extends the running sum (c3..c5 zero) or adds a partial
# panel to it (c0..c2 zero) at each step, so the other half of the stencil is
# skipped instead of multiplied by zeros.
_BOTH, _UPDATE, _CARRY = 0, 1, 2
# Which error and command sums a run tracks: none, IAE and peak |w|, or all
# (IAE, ISE, ITAE, effort, peak and moments of w)
_NO_SUMS, _BASIC_SUMS, _ALL_SUMS = 0, 1, 2


@njit(cache=True, inline="always")
def _row(table, m):
    """Stencil row m as a tuple: scalars the compiler keeps in registers."""
    return (table[m, 0], table[m, 1], table[m, 2], table[m, 3], table[m, 4], table[m, 5],
            table[m, 6], table[m, 7], table[m, 8])


@njit(cache=True, inline="always")
def _ring(m):
    """``(row of e_{m-1}, row of e_{m-2})`` at step m; e_m overwrites e_{m-2}."""
    if m % 2 == 0:
        return (_EA, _EB)
    return (_EB, _EA)


@njit(cache=True, inline="always")
def _observe(st, j, xj, et, kf, sgn, x0, band_abs, lo10, lo90, rise):
    """Update the per-sample metrics of sample k (time index ``kf``); return |e_k|.

    ``et`` is the true error ``ref_k - x_k``. ``rise=False`` skips the first-reach
    tracking of 10 %/90 % of the step, for triples that have reached both already
    (the indices cannot change any more).
    """
    aet = abs(et)
    # how far x is past the reference: sgn*(x - ref) exactly, one multiply
    lead = -sgn * et
    # conditional stores (masked stores once vectorised), cheaper than select + store
    if lead > st[_LEAD + j]:
        st[_KPEAK + j] = kf
    st[_LEAD + j] = max(st[_LEAD + j], lead)
    # k only grows: last wins; a non-finite error (overflowed run) counts as outside
    if not aet <= band_abs:
        st[_KOUT + j] = kf
    if rise:
        prog = sgn * (xj - x0)
        st[_K10 + j] = min(st[_K10 + j], kf if prog >= lo10 else np.inf)
        st[_K90 + j] = min(st[_K90 + j], kf if prog >= lo90 else np.inf)
    st[_EMAX + j] = max(st[_EMAX + j], aet)
    return aet


@njit(cache=True, inline="always")
def _control(st, j, e, c, dref_m, alpha, w_max, aw, features, rows, kind):
    """Controller step for triple j with stencil row c; return the command w.

    ``rows = (r1, r2)``: the rows holding e_{m-1} and e_{m-2}; e_m replaces
    e_{m-2} (a ring of two rows: one store per step, not a shift). ``kind`` says
    which half of the integral stencil is non-zero (``_BOTH`` for any).
    """
    has_filter, has_sat, _, _, plain = features
    r1, r2 = rows
    e1 = st[r1 + j]
    e2 = st[r2 + j]
    if kind == _CARRY:
        s_new = st[_S + j]
        integ = s_new + c[3] * e + c[4] * e1 + c[5] * e2
    else:
        s_new = st[_S + j] + c[0] * e + c[1] * e1 + c[2] * e2
        integ = s_new
        if kind == _BOTH:
            integ = s_new + c[3] * e + c[4] * e1 + c[5] * e2
    deriv = c[6] * e + c[7] * e1 + c[8] * e2
    if not plain:
        deriv = deriv - dref_m
    if has_filter:
        deriv = st[_DF + j] + alpha * (deriv - st[_DF + j])
        st[_DF + j] = deriv
    if has_sat:
        integ_eff = integ + st[_AW + j]
    else:
        integ_eff = integ
    u = st[_KP + j] * e + st[_KI + j] * integ_eff + st[_KD + j] * deriv
    w = u
    if has_sat:
        w = saturate(u, w_max)
        if w != u:
            st[_NSAT + j] += 1.0
            if aw == 1 and u * e > 0.0:
                # clamping: hold the effective integral where it was
                st[_AW + j] -= integ - st[_IPREV + j]
                u = st[_KP + j] * e + st[_KI + j] * (integ + st[_AW + j]) + st[_KD + j] * deriv
                w = saturate(u, w_max)
        if aw == 2:
            st[_AW + j] += st[_KB + j] * (w - u)
        st[_IPREV + j] = integ
    if kind != _CARRY:
        st[_S + j] = s_new
    st[r2 + j] = e
    return w


@njit(cache=True, inline="always")
def _steps(st, m0, m1, lo, nb, table, ref, seen, dref, dist, par, xs, es, ws,
           features, store, rise, sums):
    """Steps ``m0 .. m1-1`` of the triples ``lo .. lo + nb`` (see :func:`_run_block`).

    ``par`` packs the scalar parameters: CPython passes calls of more than 30
    arguments as ``*args``, which numba cannot inline.
    """
    # The ring's rows must be constants inside the loop over triples, so the
    # compiler still proves no rows overlap: one call per phase.
    for m in range(m0, m1):
        if m % 2 == 0:
            _step(st, m, lo, nb, table, ref, seen, dref, dist, par, xs, es, ws,
                  features, store, (rise, sums, _BOTH), (_EA, _EB))
        else:
            _step(st, m, lo, nb, table, ref, seen, dref, dist, par, xs, es, ws,
                  features, store, (rise, sums, _BOTH), (_EB, _EA))


@njit(cache=True, inline="always")
def _split_steps(st, m0, m1, lo, nb, table, ref, seen, dref, dist, par, xs, es, ws,
                 features, store, rise, sums):
    """:func:`_steps` for stencils whose every row has a zero half (``_UPDATE`` or
    ``_CARRY``, checked by the caller): the cheaper form of each step."""
    for m in range(m0, m1):
        carry = table[m, 0] == 0.0 and table[m, 1] == 0.0 and table[m, 2] == 0.0
        if m % 2 == 0:
            if carry:
                _step(st, m, lo, nb, table, ref, seen, dref, dist, par, xs, es, ws,
                      features, store, (rise, sums, _CARRY), (_EA, _EB))
            else:
                _step(st, m, lo, nb, table, ref, seen, dref, dist, par, xs, es, ws,
                      features, store, (rise, sums, _UPDATE), (_EA, _EB))
        elif carry:
            _step(st, m, lo, nb, table, ref, seen, dref, dist, par, xs, es, ws,
                  features, store, (rise, sums, _CARRY), (_EB, _EA))
        else:
            _step(st, m, lo, nb, table, ref, seen, dref, dist, par, xs, es, ws,
                  features, store, (rise, sums, _UPDATE), (_EB, _EA))


@njit(cache=True, inline="always")
def _step(st, m, lo, nb, table, ref, seen, dref, dist, par, xs, es, ws,
          features, store, mode, rows):
    """Step m of the triples ``lo .. lo + nb``.

    ``features = (has_filter, has_sat, has_rate, has_lag, plain)``; ``plain``
    says the controller sees the true error and there is no disturbance or
    derivative-on-measurement term. ``mode = (rise, sums, kind)``; ``rows`` and
    ``kind`` as in :func:`_control`.
    """
    x0, r, dt_kin, alpha, w_max, aw, dw_max, beta, band_abs, sgn, lo10, lo90 = par
    _, _, has_rate, has_lag, plain = features
    rise, sums, kind = mode
    k = m - 1
    kf = float(k)
    c = _row(table, m)
    ref_k = ref[k]
    seen_k = seen[k]
    dref_m = dref[m]
    dist_k = dist[k]
    for j in range(nb):
        xj = st[_X + j]
        et = ref_k - xj
        aet = _observe(st, j, xj, et, kf, sgn, x0, band_abs, lo10, lo90, rise)
        e = et if plain else seen_k - xj
        w = _control(st, j, e, c, dref_m, alpha, w_max, aw, features, rows, kind)
        aw_abs = abs(w)
        if sums != _NO_SUMS:
            st[_IAE + j] += aet
            st[_PEAKW + j] = max(st[_PEAKW + j], aw_abs)
        if sums == _ALL_SUMS:
            st[_ISE + j] += aet * aet
            st[_ITAE + j] += kf * aet
            st[_EFF + j] += aw_abs
            st[_WSUM + j] += w
            st[_WSQ + j] += w * w
        if store:
            xs[lo + j, k] = xj
            es[lo + j, k] = e
            ws[lo + j, k] = w
        if has_rate:
            w = rate_limit(w, st[_WPREV + j], dw_max)
            st[_WPREV + j] = w
        if has_lag:
            w = lag_step(st[_WACT + j], w, beta)
            st[_WACT + j] = w
        if not plain:
            w = w + dist_k
        st[_X + j] = straight_line_step(xj, w, r, dt_kin)


@njit(cache=True, inline="always")
def _start_block(gains, lo, nb, x0):
    """The state array of the triples ``lo .. lo + nb`` at the start of a run."""
    st = np.zeros(_NSTATE)
    for j in range(nb):
        st[_X + j] = x0
        st[_KP + j] = gains[0, lo + j]
        st[_KI + j] = gains[1, lo + j]
        st[_KD + j] = gains[2, lo + j]
        st[_KB + j] = gains[3, lo + j]
        st[_LEAD + j] = -np.inf
        st[_KOUT + j] = -1.0
        st[_K10 + j] = np.inf
        st[_K90 + j] = np.inf
    return st


@njit(cache=True, inline="always")
def _still_rising(st, nb):
    """Whether some triple of the block has not reached 90 % of the step yet."""
    rising = False
    for j in range(nb):
        if st[_K90 + j] == np.inf:
            rising = True
    return rising


@njit(cache=True, inline="always")
def _finish_block(st, lo, nb, table, ref, seen, dref, par, acc, xs, es, ws, features, store):
    """The last sample: its metrics, the command it would get (stored runs only),
    and the accumulators out to ``acc``."""
    x0, r, dt_kin, alpha, w_max, aw, dw_max, beta, band_abs, sgn, lo10, lo90 = par
    n = ref.shape[0] - 1
    kf = float(n)
    for j in range(nb):
        xj = st[_X + j]
        _observe(st, j, xj, ref[n] - xj, kf, sgn, x0, band_abs, lo10, lo90, True)
        if store:
            e = seen[n] - xj
            xs[lo + j, n] = xj
            es[lo + j, n] = e
            n_sat = st[_NSAT + j]  # this command is not applied: not a saturated step
            ws[lo + j, n] = _control(st, j, e, _row(table, n + 1), dref[n + 1], alpha, w_max, aw,
                                     features, _ring(n + 1), _BOTH)
            st[_NSAT + j] = n_sat
        for q in range(_NACC):
            acc[q, lo + j] = st[_ACC_ROWS[q] + j]


@intrinsic
def _prefer_wide_vectors(typingctx):
    """Ask LLVM to vectorise the calling function with 512-bit registers.

    LLVM's tuning for AVX-512 CPUs prefers 256-bit vectors (the safe choice for
    code that mixes a little vector work with much scalar work). The step loop is
    nothing but independent lanes of arithmetic, where twice the lanes per
    instruction pays. This sets the function attribute clang sets for
    ``-mprefer-vector-width=512``; without AVX-512 LLVM uses the widest
    registers the CPU has, as before. llvmlite accepts only enum attributes, so
    the string attribute is added to its attribute set directly.
    """
    def codegen(context, builder, signature, args):
        set.add(builder.function.attributes, '"prefer-vector-width"="512"')
        return context.get_dummy_value()

    return types.none(), codegen


def _make_kernel(parallel, linear, plain, sums, rise, wide=True):
    """Compile-on-first-use kernel for one combination of constant options.

    Parameters
    ----------
    parallel : bool
        Blocks of triples in parallel (``prange``), or one block serially
        (scalar runs skip the thread pool's start-up latency).
    linear : bool
        The linear loop: no filter, saturation, rate limit or lag; split
        stencils; no stored trajectories. The features are then constants, so
        the compiler drops them from the hot loop, and each step runs the
        ``_UPDATE`` or ``_CARRY`` form of its integral.
    plain : bool
        With ``linear``: the controller sees the true error (no noise) and there
        is no disturbance or derivative-on-measurement term, so the loop drops
        those three operations too.
    sums : int
        ``_NO_SUMS``, ``_BASIC_SUMS`` (IAE and peak |w|) or ``_ALL_SUMS``.
    rise : bool
        Track the first reach of 10 %/90 % of the step (the rise time).
    wide : bool
        Vectorise with 512-bit registers where the CPU has them (see
        :func:`_prefer_wide_vectors`).

    Notes
    -----
    The options are constants of a closure, not arguments: numba drops the
    branches they rule out before it inlines the step loops, so each kernel
    compiles only its own forms (a few seconds each, and only when first used),
    where one kernel holding every form took minutes. Closures are cached per
    value of their constants.
    """

    @njit(cache=True, parallel=parallel, fastmath={"contract"}, error_model="numpy")
    def kernel(gains, table, ref, seen, dref, dist, x0, r, dt_kin, alpha, w_max, aw, dw_max,
               beta, band_abs, sgn, size, acc, xs, es, ws, has_filter, has_sat, has_rate,
               has_lag, store):
        # numba keys a closure's cache entry on its code and cell values, and
        # `parallel` would otherwise appear only in the decorator: reading it here
        # keeps the serial and parallel kernels from loading each other's code
        _ = parallel
        n_runs = gains.shape[1]
        n = ref.shape[0] - 1
        par = (x0, r, dt_kin, alpha, w_max, aw, dw_max, beta, band_abs, sgn, 0.1 * size,
               0.9 * size)
        if linear:
            features = (False, False, False, False, plain)
            keep = False
        else:
            features = (has_filter, has_sat, has_rate, has_lag, False)
            keep = store
        for blk in prange((n_runs + _BLOCK - 1) // _BLOCK):
            if wide:
                _prefer_wide_vectors()  # in the loop body: the function parfor compiles it into
            lo = blk * _BLOCK
            nb = min(n_runs, lo + _BLOCK) - lo
            st = _start_block(gains, lo, nb, x0)
            # Rise tracking (first reach of 10 %/90 %) is a sixth of the per-step
            # work but is needed only until every triple of the block has reached
            # 90 % (which implies 10 %): on average ~12 % of the horizon for random
            # paper-mode gains. So time runs in chunks; each chunk checks the block
            # once and runs the step loop compiled with or without rise tracking.
            # The numbers are those of tracking every step, since a found
            # first-reach index never changes.
            for m0 in range(1, n + 1, _RISE_CHUNK):
                m1 = min(n + 1, m0 + _RISE_CHUNK)
                if rise:
                    if _still_rising(st, nb):
                        _steps(st, m0, m1, lo, nb, table, ref, seen, dref, dist, par, xs, es,
                               ws, features, keep, True, sums)
                    elif linear:
                        _split_steps(st, m0, m1, lo, nb, table, ref, seen, dref, dist, par, xs,
                                     es, ws, features, keep, False, sums)
                    else:
                        _steps(st, m0, m1, lo, nb, table, ref, seen, dref, dist, par, xs, es,
                               ws, features, keep, False, sums)
                elif linear:
                    _split_steps(st, m0, m1, lo, nb, table, ref, seen, dref, dist, par, xs, es,
                                 ws, features, keep, False, sums)
                else:
                    _steps(st, m0, m1, lo, nb, table, ref, seen, dref, dist, par, xs, es, ws,
                           features, keep, False, sums)
            _finish_block(st, lo, nb, table, ref, seen, dref, par, acc, xs, es, ws, features,
                          keep)

    return kernel


# Every kernel by (form, sums, rise), form "serial", "general", "linear" or
# "plain" (linear and plain). Wide vectors only where measured faster (the plain
# kernel alone on 1M paper-mode triples, best of 3, 2-core AVX-512 machine):
# without sums 0.85M -> 1.12M sims/s, with IAE and peak |w| 0.71M -> 0.98M; with
# every sum and the rise the wider loop was slower (0.50M -> 0.44M), and the
# general loop gained nothing (saturation 111k -> 120k, noise 139k -> 130k).
_KERNELS = {
    (form, sums, rise): _make_kernel(form != "serial", form in ("linear", "plain"),
                                     form == "plain", sums, rise,
                                     wide=form in ("linear", "plain") and sums != _ALL_SUMS)
    for form in ("serial", "general", "linear", "plain")
    for sums in (_NO_SUMS, _BASIC_SUMS, _ALL_SUMS)
    for rise in (False, True)
}


def _as_gain_arrays(kp, ki, kd):
    arrays = []
    for name, value in (("kp", kp), ("ki", ki), ("kd", kd)):
        raw = np.asarray(value)
        if raw.dtype == bool or raw.dtype.kind not in "iuf":
            raise TypeError(f"{name}: gains must be real numbers (got {raw.dtype} {value!r})")
        arr = np.atleast_1d(np.asarray(raw, dtype=np.float64))  # no copy if already float64
        if arr.ndim != 1:
            raise ValueError(f"{name}: must be a scalar or a 1-D array (got shape {arr.shape})")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}: must be finite")
        arrays.append(arr)
    sizes = {a.shape[0] for a in arrays}
    if len(sizes) > 1:
        raise ValueError(f"kp, ki, kd: must have the same length (got {[a.shape[0] for a in arrays]})")
    return [np.ascontiguousarray(a) for a in arrays]


def _run(kp, ki, kd, s, store, sums=_ALL_SUMS, rise=True):
    kp, ki, kd = _as_gain_arrays(kp, ki, kd)
    p = _prepare(s)
    n_runs = kp.shape[0]
    n = s.steps
    # one row per accumulator, so each metric's column is contiguous for numpy
    acc = np.empty((_NACC, n_runs))
    shape = (n_runs, n + 1) if store else (0, 0)
    xs, es, ws = np.empty(shape), np.empty(shape), np.empty(shape)
    gains = np.empty((4, n_runs))
    gains[0], gains[1], gains[2] = kp, ki, kd
    # the back-calculation gain is read only by that anti-windup
    gains[3] = _back_calculation_gains(kp, ki, kd, s) if s.anti_windup == "back-calculation" else 0.0
    i = p.inputs
    args = (gains, i.table, i.ref, i.seen, i.dref, i.dist, *p.scalars, acc, xs, es, ws)
    if n_runs <= _BLOCK:
        form = "serial"
    elif store or any(p.flags) or not p.split:
        form = "general"
    else:
        form = "plain" if p.plain else "linear"
    _KERNELS[form, int(sums), bool(rise)](*args, *p.flags, bool(store))
    return kp, ki, kd, p, acc.T, xs, es, ws


def simulate(kp, ki, kd, *, settings=None, **overrides):
    """Simulate the closed loop for one gain triple.

    Parameters
    ----------
    kp, ki, kd : float
        Proportional, integral and derivative gains.
    settings : SimulationSettings, optional
        Base settings; paper mode by default.
    **overrides
        Any field of :class:`~tuner.settings.SimulationSettings` by name.
        Unknown names raise ``TypeError``.

    Returns
    -------
    SimulationResult

    Examples
    --------
    >>> res = simulate(10.8, 17.7, 3.2)
    >>> round(res.metrics.overshoot, 2)
    40.15
    """
    s = make_settings(settings, **overrides)
    for name, value in (("kp", kp), ("ki", ki), ("kd", kd)):
        if np.ndim(value) != 0:
            raise TypeError(f"{name}: simulate takes scalar gains; use simulate_many for arrays")
    kp_a, ki_a, kd_a, p, acc, xs, es, ws = _run(kp, ki, kd, s, True)
    t = np.arange(s.steps + 1) * s.h
    saturation = acc[0, ACC.index("n_sat")] / s.steps
    metrics = compute_metrics(t, xs[0], p.inputs.ref, ws[0], band=s.band, convention=s.convention,
                              saturation=saturation)
    gains = {"kp": float(kp_a[0]), "ki": float(ki_a[0]), "kd": float(kd_a[0])}
    return SimulationResult(t=t, x=xs[0], e=es[0], w=ws[0], ref=p.inputs.ref, gains=gains,
                            settings=s, metrics=metrics)


# metrics the batch kernel always tracks (cheap, and they decide what a run is worth),
# and the optional groups it tracks only when one of their metrics is asked for
_ALWAYS = ("overshoot", "peak_time", "settling_time", "steady_state_error", "saturation")
_BASIC = ("iae", "peak_w")
_FULL = ("ise", "itae", "effort", "w_std")
_RISE = ("rise_time",)


def _wanted_metrics(metrics):
    """The metric names :func:`simulate_many` returns for its ``metrics`` argument."""
    if metrics is None:
        return METRIC_NAMES
    if isinstance(metrics, str):
        metrics = (metrics,)
    asked = set(metrics)
    unknown = sorted(asked - set(METRIC_NAMES))
    if unknown:
        raise ValueError(f"metrics: unknown metric {unknown[0]!r}; expected names from "
                         f"{', '.join(METRIC_NAMES)}")
    return tuple(name for name in METRIC_NAMES if name in asked or name in _ALWAYS)


def _sums_level(names):
    """The kernel's sums level for the metric names asked for."""
    if any(name in names for name in _FULL):
        return _ALL_SUMS
    if any(name in names for name in _BASIC):
        return _BASIC_SUMS
    return _NO_SUMS


def simulate_many(kp, ki, kd, *, settings=None, store=False, metrics=None, **overrides):
    """Simulate many gain triples that share one setting.

    Parameters
    ----------
    kp, ki, kd : array_like, shape (n,)
        Gains; scalars broadcast only if all three are scalars.
    settings : SimulationSettings, optional
        Base settings; paper mode by default.
    store : bool
        Keep the trajectories ``x`` and ``w`` (memory ``2*n*(N + 1)`` doubles).
    metrics : iterable of str, optional
        Metric names to compute (default: all of ``tuner.metrics.METRIC_NAMES``).
        Overshoot, peak time, settling time, steady-state error and saturation
        come always; ``iae`` and ``peak_w`` (one cheap pair of sums), the other
        sums (``ise``, ``itae``, ``effort``, ``w_std``) and ``rise_time`` only
        when asked for, which makes the kernel up to ~2x faster. The numbers are
        the same either way. Each combination compiles its own kernel on first
        use (seconds; cached on disk after that).
    **overrides
        Any field of :class:`~tuner.settings.SimulationSettings`.

    Returns
    -------
    BatchResult
        ``metrics`` holds the computed names only.

    Notes
    -----
    The kernel measures overshoot, settling and rise against the reference
    (``convention="reference"``). Other conventions need the final value before
    the run is over, so they are computed from stored trajectories (slower).
    Noise is the same sequence for every triple of the batch (common random
    numbers), so differences between gains are not masked by noise draws.
    """
    s = make_settings(settings, **overrides)
    names = _wanted_metrics(metrics)
    need_traj = store or s.convention != "reference"
    kp_a, ki_a, kd_a, p, acc, xs, es, ws = _run(
        kp, ki, kd, s, need_traj, sums=_sums_level(names),
        rise=any(m in names for m in _RISE))
    metrics = from_accumulators(acc, s.steps, s.h, p.inputs.ref[-1], s.x0, names)
    if s.convention != "reference":
        t = np.arange(s.steps + 1) * s.h
        for i in range(kp_a.shape[0]):
            mi = compute_metrics(t, xs[i], p.inputs.ref, ws[i], band=s.band, convention=s.convention)
            for name in ("overshoot", "peak_time", "settling_time", "rise_time"):
                if name not in metrics:
                    continue
                value = getattr(mi, name)
                metrics[name][i] = np.nan if value is None else value
            metrics["settled"][i] = mi.settled
    settled = metrics.pop("settled")
    diverged = metrics.pop("diverged")
    return BatchResult(kp=kp_a, ki=ki_a, kd=kd_a, metrics=metrics, settled=settled,
                       diverged=diverged, settings=s,
                       x=xs if store else None, w=ws if store else None)
