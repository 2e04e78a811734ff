"""The closed loop: scalar and batch simulation of the discrete PID on any plant (the robot by default).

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
(:func:`_make_plain_kernel`, :func:`_make_general_kernel`). Why the kernels are
shaped as they are, with the measurements behind each choice: docs/architecture.md,
"The simulation kernels".
"""

import functools
import time
from collections.abc import Iterable
from typing import Any
from dataclasses import dataclass, field, replace

import numpy as np
from numba import literally, njit
from numpy.typing import ArrayLike

from tuner.models.actuator import lag_step, rate_limit, saturate
from tuner.models.kinematics import straight_line_step
from tuner.metrics import (ACC, FREQUENCY_METRICS, METRIC_NAMES, Metrics, compute_metrics,
                           from_accumulators, step_scale)
from tuner._rows import (_BLOCK, _G_ACC_ROWS, _GAK, _GAW, _GDF, _GE1, _GE2, _GEFF, _GEMAX,
                         _GIAE, _GIPREV, _GISE, _GITAE, _GK10, _GK90, _GKB, _GKD, _GKI, _GKOUT,
                         _GKP, _GKPEAK, _GLEAD, _GNSAT, _GPEAKW, _GS, _GV, _GWA, _GWK,
                         _GWPREV, _GWSQ, _GWSUM, _GX, _GZ, _GNB, _GCW, _GKFF, _GKDFF,
                         _GALPHA, _GQ1, _GQ2)
# block rows layout stamp e8625eff79dbb099 (see tuner._rows.layout_stamp)
from tuner import _hints, _plant_steps
from tuner._codegen import ORDERS
from tuner._checks import real_array
from tuner.defaults import GAINS, NEUTRAL_STRUCTURE as _NEUTRAL, STRUCTURE_PARAMETERS
from tuner._threads import run_blocks
from tuner._llvm_hints import (_index_if, _inline_into_callers, _prefer_wide_vectors,
                            _running_max, _running_min)
from tuner.loop import Loop, LoopInputs, describe, loop_inputs, reference
from tuner.schedule import parameter_name, segments
from tuner.settings import SimulationSettings, make_settings

__all__ = ["BatchResult", "LoopInputs", "SimulationResult", "back_calculation_gains",
           "check_settings", "loop_inputs", "reference", "simulate", "simulate_many"]

_AW_CODES = {"none": 0, "clamping": 1, "back-calculation": 2}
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
        ``{"kp", "ki", "kd"}``, and the structure parameters (``b``, ``c``, ``kff``,
        ``kdff``, ``tf``) given to :func:`simulate` or set other than neutral.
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
    structure : dict of str to ndarray
        The structure parameters given to :func:`simulate_many`, one value per run.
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
    structure: dict = field(default_factory=dict)

    def __len__(self):
        return self.kp.shape[0]


@dataclass(frozen=True)
class _Prepared:
    """The loop of one setting plus the kernels' scalar parameters.

    ``plain`` says the paper-mode fast kernel applies: the robot without delay,
    no filter, saturation, rate limit or lag, the controller sees the true
    error (no noise), no disturbance or derivative-on-measurement term. It is
    read off the loop itself, so the fast kernel is used only where it is exact.
    (Every stencil row has a zero half, see ``_UPDATE``/``_CARRY``; both kernels
    rely on it and :func:`tuner.loop.describe` checks it.)
    """

    loop: Loop
    scalars: tuple
    plain: bool


def _prepare(s):
    loop = describe(s)
    inp, dyn = loop.inputs, loop.dynamics
    step = loop.step_size
    size = step_scale(inp.ref[-1], loop.x0)
    scalars = (
        loop.x0, float(s.r), float(s.dt_kin), dyn.alpha, loop.w_max, _AW_CODES[s.anti_windup],
        loop.dw_max, dyn.beta, float(s.band) * size, 1.0 if step >= 0 else -1.0, size,
    )
    plain = bool(loop.robot and loop.linear and not dyn.has_filter and not dyn.has_lag
                 and np.array_equal(inp.seen, inp.ref) and not np.any(inp.dist)
                 and not np.any(inp.dref))
    return _Prepared(loop, scalars, plain)


def check_settings(settings: SimulationSettings) -> None:
    """Raise ``ValueError`` naming the setting if ``settings`` cannot be simulated.

    :class:`~tuner.settings.SimulationSettings` checks each value; this also reads
    the reference (an unreadable or empty ``reference_csv``), samples the plant at
    ``dt_kin`` and rejects a zero step (final reference equal to ``x0``), so config
    loaders can refuse such settings before any output is written.
    """
    _prepare(settings)


def back_calculation_gains(kp: np.ndarray, ki: np.ndarray, kd: np.ndarray,
                           s: SimulationSettings) -> np.ndarray:
    """Per-triple back-calculation gain ``h/(Tt*ki)`` (0 where ki == 0) of settings ``s``:
    ``Tt`` is ``s.tracking_time``, or ``sqrt(Ti*Td)`` (``Ti`` without a derivative)."""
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


# Rows of the paper-mode kernels' per-block state, as offsets into one flat array of _BLOCK values per
# row. Module-level ints are compile-time constants to numba and a 1-D contiguous
# array is indexed without its runtime strides, so every row is a fixed offset from
# one pointer, even in a function that receives the array: the compiler proves the
# rows never overlap (which lets it vectorise the inner loop).
# (_NSAT stays zero: paper mode has no saturation, but the row is an accumulator.)
(_X, _EA, _EB, _S, _KP, _KI, _KD, _LEAD, _KPEAK, _KOUT, _K10, _K90, _IAE, _ISE, _ITAE, _EFF,
 _PEAKW, _WSUM, _WSQ, _NSAT, _EMAX, _NSTATE) = range(0, 22 * _BLOCK, _BLOCK)
# where each accumulator of tuner.metrics.ACC lives in the state array
_ACC_ROWS = (_LEAD, _KPEAK, _KOUT, _K10, _K90, _IAE, _ISE, _ITAE, _EFF, _PEAKW, _WSUM, _WSQ,
             _NSAT, _X, _EMAX)
# How a step applies its integral stencil (see _control): every rule of
# tuner.numerics either extends the running sum (c3..c5 zero) or adds a partial
# panel to it (c0..c2 zero) at each step (tuner.loop checks it), so the other half
# of the stencil is skipped instead of multiplied by zeros.
_UPDATE, _CARRY = 1, 2
# Which error and command sums a run tracks: none, IAE and peak |w|, or all
# (IAE, ISE, ITAE, effort, peak and moments of w)
_NO_SUMS, _BASIC_SUMS, _ALL_SUMS = 0, 1, 2


@njit(cache=True)
def _row(table, m):
    """Stencil row m as a tuple: scalars the compiler keeps in registers."""
    return (table[m, 0], table[m, 1], table[m, 2], table[m, 3], table[m, 4], table[m, 5],
            table[m, 6], table[m, 7], table[m, 8])


@njit(cache=True)
def _observe(st, j, xj, et, kf, sgn, x0, band_abs, lo10, lo90, rise, hints):
    """Update the per-sample metrics of sample k (time index ``kf``); return |e_k|.

    ``et`` is the true error ``ref_k - x_k``. ``rise=False`` skips the first-reach
    tracking of 10 %/90 % of the step, for triples that have reached both already
    (the indices cannot change any more). ``hints``: see :mod:`tuner._llvm_hints`
    (the running extremes and indices are computed in the form they choose).
    """
    literally(hints)
    aet = abs(et)
    # how far x is past the reference: sgn*(x - ref) exactly, one multiply
    lead = -sgn * et
    st[_KPEAK + j] = _index_if(lead > st[_LEAD + j], kf, st[_KPEAK + j], hints)
    st[_LEAD + j] = _running_max(st[_LEAD + j], lead, hints)
    # k only grows: last wins; a non-finite error (overflowed run) counts as outside
    st[_KOUT + j] = _index_if(not aet <= band_abs, kf, st[_KOUT + j], hints)
    if rise:
        prog = sgn * (xj - x0)
        st[_K10 + j] = _running_min(st[_K10 + j], kf if prog >= lo10 else np.inf, hints)
        st[_K90 + j] = _running_min(st[_K90 + j], kf if prog >= lo90 else np.inf, hints)
    st[_EMAX + j] = _running_max(st[_EMAX + j], aet, hints)
    return aet


@njit(cache=True)
def _control(st, j, e, c, rows, kind):
    """Paper-mode controller step for triple j with stencil row c; return the command.

    ``rows = (r1, r2)``: the rows holding e_{m-1} and e_{m-2}; e_m replaces
    e_{m-2} (a ring of two rows: one store per step, not a shift). ``kind`` says
    which half of the integral stencil is non-zero.
    """
    r1, r2 = rows
    e1 = st[r1 + j]
    e2 = st[r2 + j]
    if kind == _CARRY:
        s_new = st[_S + j]
        integ = s_new + c[3] * e + c[4] * e1 + c[5] * e2
    else:
        s_new = st[_S + j] + c[0] * e + c[1] * e1 + c[2] * e2
        integ = s_new
    deriv = c[6] * e + c[7] * e1 + c[8] * e2
    w = st[_KP + j] * e + st[_KI + j] * integ + st[_KD + j] * deriv
    if kind != _CARRY:
        st[_S + j] = s_new
    st[r2 + j] = e
    return w


@njit(cache=True)
def _steps(st, m0, m1, nb, table, ref, par, rise, sums, hints):
    """Steps ``m0 .. m1-1`` of one block of triples (see :func:`_step`), each in the
    ``_UPDATE`` or ``_CARRY`` form its stencil row takes.

    ``par`` packs the scalar parameters: CPython passes calls of more than 30
    arguments as ``*args``, which numba cannot inline.
    """
    literally(hints)
    # The ring's rows must be constants inside the loop over triples, so the
    # compiler still proves no rows overlap: one call per phase.
    for m in range(m0, m1):
        carry = table[m, 0] == 0.0 and table[m, 1] == 0.0 and table[m, 2] == 0.0
        if m % 2 == 0:
            if carry:
                _step(st, m, nb, table, ref, par, (rise, sums, _CARRY), (_EA, _EB), hints)
            else:
                _step(st, m, nb, table, ref, par, (rise, sums, _UPDATE), (_EA, _EB), hints)
        elif carry:
            _step(st, m, nb, table, ref, par, (rise, sums, _CARRY), (_EB, _EA), hints)
        else:
            _step(st, m, nb, table, ref, par, (rise, sums, _UPDATE), (_EB, _EA), hints)


@njit(cache=True)
def _step(st, m, nb, table, ref, par, mode, rows, hints):
    """Paper-mode step m of one block of triples: the robot, the controller seeing
    the true error, no actuator element, disturbance or derivative-on-measurement
    term. ``mode = (rise, sums, kind)``; ``rows`` and ``kind`` as in :func:`_control`;
    ``hints``: see :mod:`tuner._llvm_hints`.
    """
    # The hints here, in the function that holds the loop: numba optimises (and
    # vectorises) each function on its own before LLVM inlines it into its caller,
    # so a width hint on the kernel came too late; and without the inlining every
    # step is a call with its mode and rows as runtime arguments.
    literally(hints)
    _prefer_wide_vectors(hints)
    _inline_into_callers(hints)
    x0, r, dt_kin, band_abs, sgn, lo10, lo90 = par
    rise, sums, kind = mode
    k = m - 1
    kf = float(k)
    c = _row(table, m)
    ref_k = ref[k]
    for j in range(nb):
        xj = st[_X + j]
        e = ref_k - xj
        aet = _observe(st, j, xj, e, kf, sgn, x0, band_abs, lo10, lo90, rise, hints)
        w = _control(st, j, e, c, rows, kind)
        aw_abs = abs(w)
        if sums != _NO_SUMS:
            st[_IAE + j] += aet
            st[_PEAKW + j] = _running_max(st[_PEAKW + j], aw_abs, hints)
        if sums == _ALL_SUMS:
            st[_ISE + j] += aet * aet
            st[_ITAE + j] += kf * aet
            st[_EFF + j] += aw_abs
            st[_WSUM + j] += w
            st[_WSQ + j] += w * w
        st[_X + j] = straight_line_step(xj, w, r, dt_kin)


@njit(cache=True)
def _aligned_zeros(n):
    """``np.zeros(n)`` starting on a 64-byte boundary: numba's arrays start 32 bytes
    past one, so every 64-byte vector load of a block row straddled two cache lines."""
    buf = np.zeros(n + 8)
    off = ((64 - buf.ctypes.data % 64) % 64) // 8
    return buf[off:off + n]


@njit(cache=True)
def _start_block(gains, lo, nb, x0):
    """The state array of the triples ``lo .. lo + nb`` at the start of a run."""
    st = _aligned_zeros(_NSTATE)
    for j in range(nb):
        st[_X + j] = x0
        st[_KP + j] = gains[0, lo + j]
        st[_KI + j] = gains[1, lo + j]
        st[_KD + j] = gains[2, lo + j]
        st[_LEAD + j] = -np.inf
        st[_KOUT + j] = -1.0
        st[_K10 + j] = np.inf
        st[_K90 + j] = np.inf
    return st


@njit(cache=True, nogil=True)
def _still_rising(st, nb, k90):
    """Whether some triple of the block has not reached 90 % of the step yet
    (``k90``: the row of the first-reach index, in either kernel's layout)."""
    for j in range(nb):
        if st[k90 + j] == np.inf:
            return True
    return False


@njit(cache=True)
def _finish_block(st, lo, nb, ref, par, acc, hints):
    """The last sample's metrics, and the accumulators out to ``acc``."""
    literally(hints)
    x0, r, dt_kin, band_abs, sgn, lo10, lo90 = par
    n = ref.shape[0] - 1
    kf = float(n)
    for j in range(nb):
        xj = st[_X + j]
        _observe(st, j, xj, ref[n] - xj, kf, sgn, x0, band_abs, lo10, lo90, True, hints)
        for q in range(_NACC):
            acc[q, lo + j] = st[_ACC_ROWS[q] + j]


def _make_plain_kernel(sums, rise, hints):
    """Compile-on-first-use paper-mode kernel for one sums level, rise option and
    set of code-generation hints.

    The paper-mode fast path: the robot plant, no filter, saturation, rate limit
    or lag, no noise, disturbance or derivative-on-measurement term, split
    stencils (see :class:`_Prepared`); each step runs the ``_UPDATE`` or
    ``_CARRY`` form of its integral.

    Parameters
    ----------
    sums : int
        ``_NO_SUMS``, ``_BASIC_SUMS`` (IAE and peak |w|) or ``_ALL_SUMS``.
    rise : bool
        Track the first reach of 10 %/90 % of the step (the rise time).
    hints : int
        Bits of :mod:`tuner._llvm_hints`; the same numbers with any.

    Notes
    -----
    The options are constants of a closure, not arguments: numba drops the
    branches they rule out, so each kernel compiles only its own forms. The
    step functions are ordinary numba functions that LLVM inlines once each is
    vectorised (:func:`~tuner._llvm_hints._inline_into_callers`, not numba-level
    inlining, which multiplies the compile time); blocks of triples run on several
    threads through
    :func:`tuner._threads.run_blocks` (the kernel releases the GIL). Closures are cached per
    value of their constants.
    """
    @njit(cache=True, nogil=True, fastmath={"contract"}, error_model="numpy")
    def kernel(b0, b1, gains, table, ref, x0, r, dt_kin, band_abs, sgn, size, acc):
        # numba keys a closure's cache entry on its code and cell values: the
        # options must appear in the body to tell the kernels apart
        _ = (sums, rise, hints)
        n_runs = gains.shape[1]
        n = ref.shape[0] - 1
        par = (x0, r, dt_kin, band_abs, sgn, 0.1 * size, 0.9 * size)
        for blk in range(b0, b1):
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
                # nested, so that numba drops the rise branch from kernels without it
                if rise:
                    if _still_rising(st, nb, _K90):
                        _steps(st, m0, m1, nb, table, ref, par, True, sums, hints)
                    else:
                        _steps(st, m0, m1, nb, table, ref, par, False, sums, hints)
                else:
                    _steps(st, m0, m1, nb, table, ref, par, False, sums, hints)
            _finish_block(st, lo, nb, ref, par, acc, hints)

    return kernel


# The paper-mode kernels by (sums, rise, hints), made on first use.
_plain_kernel = functools.lru_cache(maxsize=None)(_make_plain_kernel)


# ----------------------------------------------------------------------------
# the general kernel: every plant, actuator element and input
#
# One main step loop holds the controller and the actuator: saturation (with
# clamping, none or back-calculation anti-windup), the derivative filter, the rate
# limit and motor lag are parts compiled in only by the kernels that have them
# (_LIMITS, _DYNAMICS); within a part, noise, disturbance, derivative on
# measurement, an infinite rate limit or no lag are values or selects, not
# branches, so the loop stays one straight line that vectorises. The actuator and
# the robot's step are tuner.models' functions, inlined. The robot moves in the
# same loop; a state-space plant of a constant order (1, 2, 3, 4 or 8 states,
# smaller plants padded with zeros, coefficients in registers) follows in its own
# pass over the block. The sums beyond IAE and peak |w|, the rise tracking and
# the stored trajectories are passes of their own, run only when asked for. No
# floating-point contraction: every operation rounds as written, so the scalar
# path is reproducible operation by operation (the exported controllers of
# tuner.export compute the same).

#: The saturation part of a general kernel: none, saturation with clamping (or no
#: anti-windup, a runtime flag of the same kernel), saturation with back-calculation.
#: Each kernel has only its own part (runtime selects between them cost throughput).
_NO_LIMIT, _CLAMPING, _BACK_CALCULATION = _LIMITS = (0, 1, 2)

#: The dynamic elements of a general kernel, as bits: the derivative filter, the
#: actuator (rate limit and motor lag; each off is an infinite limit or a select).
#: Kernels without one do not compute it.
_FILTER, _ACTUATOR = 1, 2
#: ... and the structure beyond three gains (2-DOF PID, feedforward, a filter per
#: triple): per-triple rows of set-point weights, feedforward gains and filter
#: coefficient. Kept out of the other kernels, which would carry five more rows.
_STRUCTURE = 4
#: ... and a gain schedule read at run time (tuner.schedule): the gains interpolated
#: at every sample from per-triple tables, the integral taken of ki*e (bumpless).
_SCHEDULE = 8
_DYNAMICS = tuple(range(16))

#: Plant orders with a step function of their own; a plant takes the smallest that fits.
_ORDERS = ORDERS
#: The general kernels' plant families: the robot's exact integrator, or a linear plant
#: of any order (the order is a runtime value, :func:`_plant_step`).
_FAMILIES = ("robot", "linear")
#: Length of the packed plant coefficients of the largest order (A, B, C).
_PM_SIZE = _ORDERS[-1] * (_ORDERS[-1] + 2)
if _ORDERS != (1, 2, 3, 4, 8):
    raise ImportError("tuner._codegen.ORDERS changed: give _plant_step a branch per order")


@njit(cache=True, nogil=True)
def _plant_step(st, nb, pm, nz, odd, hints):
    """The plant's step for ``nz`` states, a runtime value: one kernel serves every
    order (the branch, the same at every step, costs nothing measurable; a kernel per
    order compiled the same step five times). The step functions are called by their
    global names, not captured by the kernel's closure: numba keys a closure's disk
    cache on its captured values, and a captured dispatcher pickles with a per-process
    id, which made every process compile the general kernels again."""
    literally(hints)
    _inline_into_callers(hints)
    if nz == 1:
        if odd:
            _plant_steps.step_1_odd(st, nb, pm, hints)
        else:
            _plant_steps.step_1_even(st, nb, pm, hints)
    elif nz == 2:
        if odd:
            _plant_steps.step_2_odd(st, nb, pm, hints)
        else:
            _plant_steps.step_2_even(st, nb, pm, hints)
    elif nz == 3:
        if odd:
            _plant_steps.step_3_odd(st, nb, pm, hints)
        else:
            _plant_steps.step_3_even(st, nb, pm, hints)
    elif nz == 4:
        if odd:
            _plant_steps.step_4_odd(st, nb, pm, hints)
        else:
            _plant_steps.step_4_even(st, nb, pm, hints)
    else:
        if odd:
            _plant_steps.step_8_odd(st, nb, pm, hints)
        else:
            _plant_steps.step_8_even(st, nb, pm, hints)


@njit(cache=True, nogil=True)
def _g_start(gains, lo, nb, x0, z0, nz):
    """Block state of the triples ``lo .. lo + nb``; the plant rows hold two
    copies of the state (read one, write the other, by step parity)."""
    st = _aligned_zeros(_GZ + 2 * nz * _BLOCK)
    for j in range(nb):
        st[_GX + j] = x0
        st[_GKP + j] = gains[0, lo + j]
        st[_GKI + j] = gains[1, lo + j]
        st[_GKD + j] = gains[2, lo + j]
        st[_GKB + j] = gains[3, lo + j]
        st[_GNB + j] = gains[4, lo + j]
        st[_GCW + j] = gains[5, lo + j]
        st[_GKFF + j] = gains[6, lo + j]
        st[_GKDFF + j] = gains[7, lo + j]
        st[_GALPHA + j] = gains[8, lo + j]
        st[_GLEAD + j] = -np.inf
        st[_GKOUT + j] = -1.0
        st[_GK10 + j] = np.inf
        st[_GK90 + j] = np.inf
        for i in range(z0.shape[0]):
            st[_GZ + i * _BLOCK + j] = z0[i]
    return st


@njit(cache=True, nogil=True, error_model="numpy")
def _g_main(st, m, nb, table, ref, seen, dref, dist, dr, dm, par, has_lag, sums, lean, robot,
            limits, dynamics, hints, sched, bp, width, on_ref):
    """Step m of a block: observe sample ``k = m - 1``, the controller and the
    actuator; the plant input goes to row ``_GV`` (the robot moves at once).

    ``robot``, ``limits`` (``_NO_LIMIT``, ``_CLAMPING``: saturation with clamping or
    no anti-windup, ``_BACK_CALCULATION``: saturation with back-calculation) and
    ``dynamics`` (bits ``_FILTER``: the derivative filter, ``_ACTUATOR``: rate limit
    and motor lag, ``_STRUCTURE``: the set-point weights, feedforward and filter
    coefficient of each triple, ``_SCHEDULE``: gains interpolated from the block's
    tables ``sched``, rows ``3*i + gain`` the gains at breakpoint ``bp[i]``, ``width``
    the segments' widths, on the set-point if ``on_ref`` else on the measured output)
    are constants of each kernel: the compiler drops the parts a
    kernel does not have. Within a part, the feature flags are
    selects, not branches: the loop stays one straight line and vectorises.
    Unless ``lean``, the step keeps the command and |e| for the passes that read them
    (every sum, stored runs); runs that need neither take a kernel of their own,
    whose step has no sums and keeps nothing (LLVM predicates a runtime condition
    inside the loop instead of hoisting it: 25-50 % of the throughput).
    ``hints``: see :mod:`tuner._llvm_hints`.

    The constants are literals (``numba.literally``): one specialisation per kernel
    form, which LLVM inlines into the kernel after vectorising its loop. numba's own
    ``inline="always"`` copied this function's IR into each kernel before typing it
    (the copy was ~a fifth of a further kernel form's compile time).
    """
    literally(lean)
    literally(robot)
    literally(limits)
    literally(dynamics)
    literally(hints)
    _prefer_wide_vectors(hints)
    _inline_into_callers(hints)
    keep = not lean
    if lean:
        sums = _NO_SUMS
    x0, r, dt_kin, alpha, w_max, aw, dw_max, beta, band_abs, sgn, lo10, lo90 = par
    k = m - 1
    kf = float(k)
    c0, c1, c2, c3, c4, c5, c6, c7, c8 = _row(table, m)
    # every row of a rule's stencil has a zero half (see _CARRY; tuner.loop checks):
    # the three products of the other half, which round as the full row does
    carry = c0 == 0.0 and c1 == 0.0 and c2 == 0.0
    ca, cb, cc = (c3, c4, c5) if carry else (c0, c1, c2)
    ref_k = ref[k]
    seen_k = seen[k]
    dref_m = dref[m]
    dist_k = dist[k]
    dr_m = dr[m]
    dm_k = dm[k]
    for j in range(nb):
        xj = st[_GX + j]
        et = ref_k - xj
        aet = abs(et)
        lead = -sgn * et
        st[_GKPEAK + j] = _index_if(lead > st[_GLEAD + j], kf, st[_GKPEAK + j], hints)
        st[_GLEAD + j] = _running_max(st[_GLEAD + j], lead, hints)
        # k only grows: last wins; a non-finite error (overflowed run) counts as outside
        st[_GKOUT + j] = _index_if(not aet <= band_abs, kf, st[_GKOUT + j], hints)
        st[_GEMAX + j] = _running_max(st[_GEMAX + j], aet, hints)
        e = seen_k - xj
        e1 = st[_GE1 + j]
        e2 = st[_GE2 + j]
        kp = st[_GKP + j]
        ki = st[_GKI + j]
        kd = st[_GKD + j]
        # what the integral rule integrates: e, or ki*e under a schedule
        q0, q1, q2 = e, e1, e2
        if dynamics & _SCHEDULE:
            # the hats of tuner.schedule.interpolate, in its order of operations
            sig = ref_k if on_ref else ref_k - e
            kp = 0.0
            ki = 0.0
            kd = 0.0
            last = bp.shape[0] - 1
            for i in range(last + 1):
                rise = 1.0 if i == 0 else (sig - bp[i - 1]) / width[i - 1]
                fall = 1.0 if i == last else (bp[i + 1] - sig) / width[i]
                hat = min(max(min(rise, fall), 0.0), 1.0)
                kp = kp + sched[3 * i, j] * hat
                ki = ki + sched[3 * i + 1, j] * hat
                kd = kd + sched[3 * i + 2, j] * hat
            q0 = ki * e
            q1 = st[_GQ1 + j]
            q2 = st[_GQ2 + j]
            st[_GQ2 + j] = q1
            st[_GQ1 + j] = q0
            ki = 1.0  # the integral carries ki: a change of ki does not move the command
        s_old = st[_GS + j]
        integ = s_old + ca * q0 + cb * q1 + cc * q2
        s_new = s_old if carry else integ
        deriv = c6 * e + c7 * e1 + c8 * e2 - dref_m
        # the proportional term's error, and what the command gets besides the terms
        ep = e
        ff = 0.0
        if dynamics & _STRUCTURE:
            # b*r - y = e - (1 - b)*r and D(c*r - y) = D(e) - (1 - c)*D(r); neutral
            # rows (1 - b = 1 - c = 0, no feedforward) subtract and add exact zeros
            ep = e - st[_GNB + j] * ref_k
            deriv = deriv - st[_GCW + j] * dr_m
            ff = st[_GKFF + j] * ref_k + st[_GKDFF + j] * dm_k
        if dynamics & _FILTER:
            a = alpha
            if dynamics & _STRUCTURE:
                a = st[_GALPHA + j]
            filtered = st[_GDF + j] + a * (deriv - st[_GDF + j])
            # alpha = 1 (Tf = 0) is no filter, exactly
            deriv = deriv if a == 1.0 else filtered
            st[_GDF + j] = deriv
        if limits != _NO_LIMIT:
            held = st[_GAW + j]  # anti-windup correction of the integral
            u = kp * ep + ki * (integ + held) + kd * deriv + ff
            w = saturate(u, w_max)
            sat = w != u
            st[_GNSAT + j] += 1.0 if sat else 0.0
            if limits == _BACK_CALCULATION:
                held = held + st[_GKB + j] * (w - u)
            else:
                # clamping: where the command saturates and the error pushes further,
                # hold the effective integral where it was (and the command with it);
                # aw = 0 (no anti-windup) never clamps
                clamp = (aw == 1) & sat & (u * e > 0.0)
                step_i = integ - st[_GIPREV + j]
                # held - 0.0 is held exactly: a subtraction, not a select stored back
                # (which LLVM makes a masked store)
                held = held - (step_i if clamp else 0.0)
                u = u - ki * step_i if clamp else u
                w = saturate(u, w_max)
                st[_GIPREV + j] = integ
            st[_GAW + j] = held
        else:
            w = kp * ep + ki * integ + kd * deriv + ff
        st[_GS + j] = s_new
        st[_GE2 + j] = e1
        st[_GE1 + j] = e
        if keep:
            st[_GWK + j] = w
            st[_GAK + j] = aet
        # the basic sums in the same pass (one pass less over the block); LLVM
        # predicates this condition rather than taking it out of the loop, hence
        # the lean kernels with sums constant
        if sums != _NO_SUMS:
            st[_GIAE + j] += aet
            st[_GPEAKW + j] = _running_max(st[_GPEAKW + j], abs(w), hints)
        if dynamics & _ACTUATOR:
            # actuator: rate limit (dw_max = inf when off), then the motor lag
            w_prev = st[_GWPREV + j]
            w = rate_limit(w, w_prev, dw_max)
            st[_GWPREV + j] = w
            lagged = lag_step(st[_GWA + j], w, beta)
            w = lagged if has_lag else w
            st[_GWA + j] = w
        if robot:  # the robot's integrator in the paper's order
            st[_GX + j] = straight_line_step(xj, w + dist_k, r, dt_kin)
        else:
            st[_GV + j] = w + dist_k


@njit(cache=True, nogil=True)
def _g_sums(st, nb, kf, level, hints):
    """The sums of sample ``kf`` beyond the basic ones (which :func:`_g_main`
    keeps), at level ``_ALL_SUMS``."""
    literally(hints)
    _prefer_wide_vectors(hints)
    _inline_into_callers(hints)
    if level == _ALL_SUMS:
        for j in range(nb):
            aet = st[_GAK + j]
            w = st[_GWK + j]
            st[_GISE + j] += aet * aet
            st[_GITAE + j] += kf * aet
            st[_GEFF + j] += abs(w)
            st[_GWSUM + j] += w
            st[_GWSQ + j] += w * w


@njit(cache=True, nogil=True)
def _g_rise(st, nb, kf, x0, sgn, lo10, lo90, hints):
    """First reach of 10 % and 90 % of the step at sample ``kf``."""
    literally(hints)
    _prefer_wide_vectors(hints)
    _inline_into_callers(hints)
    for j in range(nb):
        prog = sgn * (st[_GX + j] - x0)
        st[_GK10 + j] = _running_min(st[_GK10 + j], kf if prog >= lo10 else np.inf, hints)
        st[_GK90 + j] = _running_min(st[_GK90 + j], kf if prog >= lo90 else np.inf, hints)


@njit(cache=True, nogil=True)
def _g_delay(st, delay_line, m, nb, nd, hints):
    """The input delay: a ring of ``nd`` steps swaps the input of step m for that
    of step m - nd."""
    literally(hints)
    _prefer_wide_vectors(hints)
    _inline_into_callers(hints)
    slot = (m % nd) * _BLOCK  # holds the input of step m - nd
    for j in range(nb):
        v = st[_GV + j]
        st[_GV + j] = delay_line[slot + j]
        delay_line[slot + j] = v


@njit(cache=True, nogil=True)
def _g_store_x(st, lo, nb, k, xs):
    """Store the output of sample k (before the step moves the plant)."""
    for j in range(nb):
        xs[lo + j, k] = st[_GX + j]


@njit(cache=True, nogil=True)
def _g_store_command(st, lo, nb, k, es, ws):
    """Store the error and the command of sample k (after the controller step)."""
    for j in range(nb):
        es[lo + j, k] = st[_GE1 + j]  # e of sample k, after the step
        ws[lo + j, k] = st[_GWK + j]


def _make_general_kernel(family, limits, dynamics, hints, lean=False):
    """Compile-on-first-use general kernel for one plant family, ``"robot"`` (the
    exact integrator) or ``"linear"`` (a state space of any order of
    :data:`_ORDERS`, the order read from ``z0``), with or without the
    saturation part (``limits``: none, clamping or back-calculation) and the
    filter and actuator parts (``dynamics``), compiled with the code-generation
    ``hints`` of :mod:`tuner._llvm_hints` (the same numbers with any); see :func:`_g_main`.

    ``lean``: the kernel of runs with neither sums nor stored trajectories, its step
    compiled with both constant (one inlined copy of the step per kernel: a kernel
    holding both copies compiled 60-80 % longer, and most uses need one)."""
    if family not in _FAMILIES:
        raise ValueError(f"family: expected one of {_FAMILIES}, got {family!r}")
    robot = family == "robot"

    @njit(cache=True, nogil=True, error_model="numpy")
    def kernel(b0, b1, gains, table, ref, seen, dref, dist, dr, dm, par, pm, z0, nd, has_lag,
               sums, rise, store, acc, xs, es, ws, sched, bp, width, on_ref):
        _ = (robot, limits, dynamics, hints, lean)  # the closures' cache entries differ
        nz = 1 if robot else z0.shape[0]
        x0, r, dt_kin, alpha, w_max, aw, dw_max, beta, band_abs, sgn, lo10, lo90 = par
        n_runs = gains.shape[1]
        n = ref.shape[0] - 1
        for blk in range(b0, b1):
            lo = blk * _BLOCK
            nb = min(n_runs, lo + _BLOCK) - lo
            st = _g_start(gains, lo, nb, x0, z0, nz)
            tables = sched[:, lo:lo + nb]
            delay_line = _aligned_zeros(max(nd, 1) * _BLOCK)
            rising = rise
            # samples 0 .. n; the last is observed, and its command computed (stored
            # runs) but not applied, so it is not a saturated step. One call site of
            # the step for it and the others: each inlined copy costs compile time
            for m in range(1, n + 2):
                k = m - 1
                kf = float(k)
                last = m == n + 1
                # rise tracking only while some triple has not reached 90 %
                if rising and k % _RISE_CHUNK == 0 and not last:
                    rising = _still_rising(st, nb, _GK90)
                if rising or (last and rise):
                    _g_rise(st, nb, kf, x0, sgn, lo10, lo90, hints)
                if store:
                    _g_store_x(st, lo, nb, k, xs)
                if last:
                    n_sat = st[_GNSAT:_GNSAT + nb].copy()
                    x_last = st[_GX:_GX + nb].copy()
                    iae = st[_GIAE:_GIAE + nb].copy()
                    peak_w = st[_GPEAKW:_GPEAKW + nb].copy()
                _g_main(st, m, nb, table, ref, seen, dref, dist, dr, dm, par, has_lag,
                        sums, lean, robot, limits, dynamics, hints, tables, bp, width, on_ref)
                if store:
                    _g_store_command(st, lo, nb, k, es, ws)
                if last:
                    # element by element: an array assigned to a slice compiles numba's
                    # shape-mismatch error, 3-4 s of the first kernel's compile
                    for j in range(nb):
                        st[_GX + j] = x_last[j]
                        st[_GNSAT + j] = n_sat[j]
                        st[_GIAE + j] = iae[j]
                        st[_GPEAKW + j] = peak_w[j]
                    break
                if sums == _ALL_SUMS:
                    _g_sums(st, nb, kf, sums, hints)
                if not robot:
                    if nd > 0:
                        _g_delay(st, delay_line, m, nb, nd, hints)
                    _plant_step(st, nb, pm, nz, m % 2 == 1, hints)
            for q in range(_NACC):
                for j in range(nb):
                    acc[q, lo + j] = st[_G_ACC_ROWS[q] + j]

    return kernel


#: Every form of the general kernel, as (family, limits, dynamics).
_GENERAL_FORMS = tuple((family, limits, dynamics) for family in _FAMILIES
                       for limits in _LIMITS for dynamics in _DYNAMICS)
# The general kernels by (order, limits, dynamics, hints), made on first use.
_general_kernel = functools.lru_cache(maxsize=None)(_make_general_kernel)


def _as_gain_arrays(kp, ki, kd):
    arrays = []
    for name, value in (("kp", kp), ("ki", ki), ("kd", kd)):
        arr = np.atleast_1d(real_array(name, value))
        if arr.ndim != 1:
            raise ValueError(f"{name}: must be a scalar or a 1-D array (got shape {arr.shape})")
        arrays.append(arr)
    sizes = {a.shape[0] for a in arrays}
    if len(sizes) > 1:
        raise ValueError(f"kp, ki, kd: must have the same length (got {[a.shape[0] for a in arrays]})")
    return [np.ascontiguousarray(a) for a in arrays]


def _structure_rows(s, n_runs, given):
    """Rows ``1 - b``, ``1 - c``, ``kff``, ``kdff``, ``alpha`` of every triple, and
    whether they matter: the settings' values where ``given`` has no array.

    ``given`` maps structure parameter names (:data:`tuner.defaults.STRUCTURE_PARAMETERS`)
    to scalars or arrays of length ``n_runs``; ``None`` values are left to the settings.
    """
    unknown = sorted(set(given) - set(STRUCTURE_PARAMETERS))
    if unknown:
        raise TypeError(f"{unknown[0]}: not a structure parameter; expected one of "
                        f"{', '.join(STRUCTURE_PARAMETERS)}")
    values = {name: getattr(s, setting) for name, setting in STRUCTURE_PARAMETERS.items()}
    for name, value in given.items():
        if value is None:
            continue
        arr = np.atleast_1d(real_array(name, value))
        if arr.ndim != 1 or arr.shape[0] not in (1, n_runs):
            raise ValueError(f"{name}: must be a scalar or one value per gain triple "
                             f"({n_runs}; got shape {arr.shape})")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}: must be finite")
        values[name] = arr
    if given.get("c") is not None and s.derivative_on == "measurement":
        raise ValueError("c: derivative_on 'measurement' is c = 0; set derivative_on: error "
                         "to weight the derivative by c")
    if np.any(np.asarray(values["kdff"]) != 0) and not s.disturbance_measured:
        raise ValueError("kdff: needs disturbance_measured: true (the feedforward acts on "
                         "the measured disturbance)")
    tf = np.asarray(values["tf"], dtype=float)
    if np.any(tf < 0):
        raise ValueError("tf: the derivative filter time constant must be >= 0")
    rows = np.empty((5, n_runs))
    rows[0] = 1.0 - np.asarray(values["b"], dtype=float)
    # derivative on the measurement carries all of D(r) in dref already
    rows[1] = 0.0 if s.derivative_on == "measurement" else 1.0 - np.asarray(values["c"],
                                                                          dtype=float)
    rows[2] = values["kff"]
    rows[3] = values["kdff"]
    rows[4] = np.where(tf == 0, 1.0, s.h / (tf + s.h))
    used = bool(np.any(rows[:4] != 0) or given.get("tf") is not None)
    return rows, used, bool(np.any(tf > 0))


def _structure_in_play(s, structure):
    """The structure parameters given, or set other than neutral, of one run."""
    out = {}
    for name, setting in STRUCTURE_PARAMETERS.items():
        value = structure.get(name)
        if value is None:
            value = getattr(s, setting)  # derivative_on's c = 0 is not a 2-DOF term
            if value == _NEUTRAL[name]:
                continue
        out[name] = float(value)
    return out


def _plant_args(loop):
    """Kernel family (:data:`_FAMILIES`), packed coefficients (A by rows, B, C, padded to
    the step function's order; then zeros to :data:`_PM_SIZE`, so that the tuple's type,
    and the kernel, are one for every order) and initial state (its length the order)."""
    if loop.robot:
        return "robot", (0.0,) * _PM_SIZE, np.ascontiguousarray(loop.z0, dtype=float)
    dyn = loop.dynamics
    a, b, c = dyn.matrices()
    n = b.shape[0]
    order = next(o for o in _ORDERS if o >= n)
    pa = np.zeros((order, order))
    pa[:n, :n] = a
    pb, pc, z0 = np.zeros(order), np.zeros(order), np.zeros(order)
    pb[:n], pc[:n], z0[:n] = b, c, loop.z0
    pm = np.zeros(_PM_SIZE)
    pm[:order * (order + 2)] = np.concatenate([pa.ravel(), pb, pc])
    return "linear", tuple(float(v) for v in pm), z0


def _as_gain_tables(kp, ki, kd, s):
    """Gain tables of a scheduled setting, shape ``(runs, breakpoints)`` each."""
    n_bp = len(s.schedule_breakpoints)
    tables = []
    for name, value in (("kp", kp), ("ki", ki), ("kd", kd)):
        arr = np.atleast_2d(real_array(name, value))
        if arr.ndim != 2 or arr.shape[1] != n_bp:
            raise ValueError(f"{name}: a gain schedule takes one value per breakpoint ({n_bp}) "
                             f"per run (got shape {np.shape(value)})")
        tables.append(np.ascontiguousarray(arr))
    if len({t.shape[0] for t in tables}) > 1:
        raise ValueError(f"kp, ki, kd: must have the same number of runs (got "
                         f"{[t.shape[0] for t in tables]})")
    return tables


def _schedule_args(tables, s, n_runs):
    """The kernels' schedule arguments: the tables (rows ``3*i + gain``: the gains at
    breakpoint ``i``), the breakpoints and the segments' widths, and the signal."""
    if not s.scheduled:
        return np.zeros((0, n_runs)), np.zeros(0), np.zeros(0), False
    bp, width = segments(s.schedule_breakpoints)
    rows = np.empty((3 * bp.shape[0], n_runs))
    for g, table in enumerate(tables):
        rows[g::3] = table.T
    return rows, bp, width, s.schedule_signal == "reference"


def _run(kp, ki, kd, s, store, sums=_ALL_SUMS, rise=True, hints=None, structure=None):
    if s.scheduled:
        tables = _as_gain_tables(kp, ki, kd, s)
        kp, ki, kd = (np.ascontiguousarray(t[:, 0]) for t in tables)
    else:
        kp, ki, kd = tables = _as_gain_arrays(kp, ki, kd)
    rows, two_dof, filtered = _structure_rows(s, kp.shape[0], structure or {})
    p = _prepare(s)
    loop = p.loop
    n_runs = kp.shape[0]
    n = s.steps
    # one row per accumulator, so each metric's column is contiguous for numpy
    acc = np.empty((_NACC, n_runs))
    shape = (n_runs, n + 1) if store else (0, 0)
    xs, es, ws = np.empty(shape), np.empty(shape), np.empty(shape)
    gains = np.empty((9, n_runs))
    gains[0], gains[1], gains[2] = kp, ki, kd
    gains[4:] = rows
    # the back-calculation gain is read only by that anti-windup
    gains[3] = back_calculation_gains(kp, ki, kd, s) if s.anti_windup == "back-calculation" else 0.0
    if s.scheduled and s.anti_windup == "back-calculation":
        gains[3] = s.h / s.tracking_time  # the integral carries ki: h/(Tt*ki) with ki = 1
    i = loop.inputs
    if p.plain and not store and not two_dof and not s.scheduled:
        kernel = _plain_kernel(int(sums), bool(rise),
                               _hints.chosen("paper") if hints is None else hints)
        x0, r, dt_kin, _, _, _, _, _, band_abs, sgn, size = p.scalars
        args = (gains, i.table, i.ref, x0, r, dt_kin, band_abs, sgn, size, acc)
    else:
        family, pm, z0 = _plant_args(loop)
        x0, r, dt_kin, alpha, w_max, aw, dw_max, beta, band_abs, sgn, size = p.scalars
        par = (x0, r, dt_kin, alpha, w_max, aw, dw_max, beta, band_abs, sgn, 0.1 * size,
               0.9 * size)
        d = loop.dynamics
        limits = (_NO_LIMIT if np.isinf(loop.w_max)
                  else _BACK_CALCULATION if s.anti_windup == "back-calculation" else _CLAMPING)
        dynamics = ((_FILTER if d.has_filter or filtered else 0)
                    | (_ACTUATOR if d.has_lag or not np.isinf(loop.dw_max) else 0)
                    | (_STRUCTURE if two_dof else 0) | (_SCHEDULE if s.scheduled else 0))
        # the forms of the structure and the schedule have no lean kernel: they run with
        # sums (their objectives weight IAE)
        lean = sums == _NO_SUMS and not store and not dynamics & (_STRUCTURE | _SCHEDULE)
        kernel = _general_kernel(family, limits, dynamics,
                                 _hints.chosen("general") if hints is None else hints, lean)
        args = (gains, i.table, i.ref, i.seen, i.dref, i.dist, i.dr, i.dm, par, pm, z0, d.delay,
                d.has_lag, int(sums), bool(rise), bool(store), acc, xs, es, ws,
                *_schedule_args(tables, s, n_runs))
    run_blocks(kernel, n_runs, _BLOCK, args)
    if s.scheduled:
        kp, ki, kd = tables
    return kp, ki, kd, p, acc.T, xs, es, ws


#: What :func:`hint_seconds` times per kernel family: the setting's overrides and
#: the sums level (a tuning run's objective metrics in paper mode; the required
#: metrics with saturation, the commonest general form).
_HINT_WORKLOADS = {"paper": ({}, _NO_SUMS), "general": ({"w_max": 15.0}, _BASIC_SUMS)}


def hint_seconds(family: str, hints: int, kp: np.ndarray, ki: np.ndarray,
                 kd: np.ndarray) -> float:
    """CPU seconds of the calling thread in one batch run of a kernel family compiled
    with given hints.

    What :mod:`tuner._warmup` times, on one thread, to choose each family's hints on
    this CPU: the thread's CPU time measures the machine code, and little of what
    other processes on the machine do.

    Parameters
    ----------
    family : {"paper", "general"}
        The paper-mode kernel (the objective's metrics) or the general kernel
        (the robot with saturation, the required metrics).
    hints : int
        Bits of :mod:`tuner._llvm_hints`.
    kp, ki, kd : ndarray
        The gain triples.

    Returns
    -------
    float
    """
    overrides, sums = _HINT_WORKLOADS[family]
    s = make_settings(None, **overrides)
    start = time.thread_time()
    _run(kp, ki, kd, s, False, sums=sums, rise=False, hints=hints)
    return time.thread_time() - start


def simulate(kp: float | ArrayLike, ki: float | ArrayLike, kd: float | ArrayLike, *, settings: SimulationSettings | None = None,
             margins: bool = False, b: float | None = None, c: float | None = None,
             kff: float | None = None, kdff: float | None = None, tf: float | None = None,
             **overrides: Any) -> SimulationResult:
    """Simulate the closed loop for one gain triple.

    The controller is ``u = kp*(b*r - y) + ki*I(r - y) + kd*D(c*r - y) + kff*r + kdff*d``
    with the settings' integral rule ``I`` and derivative rule ``D`` (filtered by ``tf``),
    ``d`` the measured load disturbance. ``b = c = 1``, ``kff = kdff = 0`` is the
    one-degree-of-freedom PID of the paper, computed by the same arithmetic.

    Parameters
    ----------
    kp, ki, kd : float, or array_like of one value per breakpoint
        Proportional, integral and derivative gains; under a gain schedule
        (``schedule_signal``, :mod:`tuner.schedule`) their tables over the breakpoints.
    b, c, kff, kdff, tf : float, optional
        Set-point weights, reference and measured-disturbance feedforward gains,
        derivative filter time constant (s); ``None``: the settings'
        ``setpoint_weight``, ``derivative_weight``, ``feedforward``,
        ``disturbance_feedforward`` and ``derivative_filter``.
    settings : SimulationSettings, optional
        Base settings; paper mode by default.
    margins : bool
        Also compute the frequency-domain metrics of the loop's linear part
        (``gain_margin`` for every linear loop; ``phase_margin``, ``ms``, ``mt``
        for time-invariant integral rules, see :mod:`tuner.frequency`) into
        ``metrics``.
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

    With the set-point weights b = c = 0 the reference enters through the integral
    only, and the step overshoots less:

    >>> round(simulate(10.8, 17.7, 3.2, b=0, c=0).metrics.overshoot, 2)
    30.72
    """
    s = make_settings(settings, **overrides)
    structure = {"b": b, "c": c, "kff": kff, "kdff": kdff, "tf": tf}
    for name, value in (("kp", kp), ("ki", ki), ("kd", kd), *structure.items()):
        if value is not None and np.ndim(value) != (1 if s.scheduled and name in GAINS else 0):
            if s.scheduled and name in GAINS:
                raise TypeError(f"{name}: a gain schedule takes one value per breakpoint "
                                f"({len(s.schedule_breakpoints)})")
            raise TypeError(f"{name}: simulate takes scalars; use simulate_many for arrays")
    # one run: a schedule's tables as one row each
    one: tuple[Any, Any, Any] = ([kp], [ki], [kd]) if s.scheduled else (kp, ki, kd)
    kp_a, ki_a, kd_a, p, acc, xs, es, ws = _run(one[0], one[1], one[2], s, True,
                                                structure=structure)
    t = np.arange(s.steps + 1) * s.h
    saturation = acc[0, ACC.index("n_sat")] / s.steps
    metrics = compute_metrics(t, xs[0], p.loop.inputs.ref, ws[0], band=s.band, convention=s.convention,
                              saturation=saturation)
    if s.scheduled:
        gains = {parameter_name(g, i): float(v) for g, table in zip(GAINS, (kp_a, ki_a, kd_a))
                 for i, v in enumerate(table[0])}
    else:
        gains = {"kp": float(kp_a[0]), "ki": float(ki_a[0]), "kd": float(kd_a[0])}
    gains.update(_structure_in_play(s, structure))
    if margins and s.scheduled:
        raise ValueError("margins: a gain-scheduled loop has margins per frozen operating point; "
                         "compute them at each breakpoint's gains with schedule_signal: none")
    if margins:
        from tuner.frequency import LTI_RULES, frequency_metrics

        names = FREQUENCY_METRICS if s.integral in LTI_RULES else ("gain_margin",)
        freq = frequency_metrics(kp_a, ki_a, kd_a, s, names=names,
                                 tf=None if tf is None else np.array([float(tf)]))
        values: dict[str, Any] = {k: float(v[0]) for k, v in freq.items()}
        metrics = replace(metrics, **values)
    return SimulationResult(t=t, x=xs[0], e=es[0], w=ws[0], ref=p.loop.inputs.ref, gains=gains,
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


def simulate_many(kp: ArrayLike, ki: ArrayLike, kd: ArrayLike, *,
                  settings: SimulationSettings | None = None, store: bool = False,
                  metrics: str | Iterable[str] | None = None, b: ArrayLike | None = None,
                  c: ArrayLike | None = None, kff: ArrayLike | None = None,
                  kdff: ArrayLike | None = None, tf: ArrayLike | None = None,
                  **overrides: Any) -> BatchResult:
    """Simulate many gain triples that share one setting.

    Parameters
    ----------
    kp, ki, kd : array_like, shape (n,), or (n, breakpoints) under a gain schedule
        Gains; scalars broadcast only if all three are scalars.
    b, c, kff, kdff, tf : float or array_like, shape (n,), optional
        The structure parameters of each run (see :func:`simulate`); a scalar is
        every run's. ``None``: the settings' values.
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

    Examples
    --------
    The paper's gains, and the same with the largest stable Kd nearly doubled:

    >>> from tuner import simulate_many
    >>> batch = simulate_many([10.8, 10.8], [17.7, 17.7], [3.2, 9.0], metrics=["iae"])
    >>> sorted(batch.metrics)
    ['iae', 'overshoot', 'peak_time', 'saturation', 'settling_time', 'steady_state_error']
    >>> round(float(batch.metrics["overshoot"][0]), 2)
    40.15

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
    structure = {"b": b, "c": c, "kff": kff, "kdff": kdff, "tf": tf}
    kp_a, ki_a, kd_a, p, acc, xs, es, ws = _run(
        kp, ki, kd, s, need_traj, sums=_sums_level(names),
        rise=any(m in names for m in _RISE), structure=structure)
    values = from_accumulators(acc, s.steps, s.h, p.loop.inputs.ref[-1], p.loop.x0, names)
    if s.convention != "reference":
        t = np.arange(s.steps + 1) * s.h
        for i in range(kp_a.shape[0]):
            mi = compute_metrics(t, xs[i], p.loop.inputs.ref, ws[i], band=s.band, convention=s.convention)
            for name in ("overshoot", "peak_time", "settling_time", "rise_time"):
                if name not in values:
                    continue
                value = getattr(mi, name)
                values[name][i] = np.nan if value is None else value
            values["settled"][i] = mi.settled
    settled = values.pop("settled")
    diverged = values.pop("diverged")
    given = {name: np.broadcast_to(np.asarray(value, dtype=float), kp_a.shape).copy()
             for name, value in structure.items() if value is not None}
    return BatchResult(kp=kp_a, ki=ki_a, kd=kd_a, metrics=values, settled=settled,
                       diverged=diverged, settings=s,
                       x=xs if store else None, w=ws if store else None, structure=given)
