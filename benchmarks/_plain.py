"""Plain reference kernels: what a straightforward numba transcription achieves.

The benchmarks time tuner's batch paths against these in the same process and report the
ratio, so that a figure says what tuner's kernel-building buys on the CPU at hand (a
hint that helps on one CPU model can hurt on another; the machine's speed itself
varies between processes, a ratio measured back to back much less).

Each kernel here is written the way one would write it first: blocked over the gains,
``prange`` over the blocks, one array per quantity, time outside and the triples of a
block inside, no LLVM hints, no hand-made layout. They are deliberately independent of
tuner's kernels (they share no code with ``tuner.simulator`` or the kernel of
``tuner.stability``, and repeat what those compute on purpose); only the inputs come
from tuner: the loop's stencils and reference (``tuner.loop.describe``) and the fitted
characteristic polynomial of the stability test. ``tests/test_plain_kernels.py``
checks that they give tuner's numbers.

Paper mode contracts multiply-adds into FMAs (``fastmath={"contract"}``), so the
reference does too: the same arithmetic, the same numbers, a fair comparison.
"""

import time

import numpy as np
from numba import njit, prange

from tuner.loop import describe
from tuner.metrics import DIVERGENCE_LIMIT, step_scale
from tuner.settings import make_settings
from tuner.stability import spectral_radius

__all__ = ["BASIC", "interleaved", "is_stable", "paper_metrics", "stable_codes"]

#: The sums of the required metric set beyond what every run tracks.
BASIC = ("iae", "peak_w")
_BLOCK = 64  # gain triples per block
_NOUT = 7  # overshoot, settling time, steady-state error, IAE, peak |w|, settled, diverged


def _make_paper_kernel(sums):
    """The paper-mode loop with (``sums``) or without the IAE and peak |w| sums."""

    @njit(parallel=True, fastmath={"contract"}, error_model="numpy", cache=True)
    def kernel(kp, ki, kd, table, ref, x0, r, dt_kin, band_abs, sgn, size, h, out):
        _ = sums  # in the body: the two kernels' cache entries differ
        n_runs = kp.shape[0]
        n = ref.shape[0] - 1
        for blk in prange((n_runs + _BLOCK - 1) // _BLOCK):
            lo = blk * _BLOCK
            nb = min(n_runs, lo + _BLOCK) - lo
            x = np.full(nb, x0)
            e1 = np.zeros(nb)
            e2 = np.zeros(nb)
            s = np.zeros(nb)
            lead = np.full(nb, -np.inf)
            k_out = np.full(nb, -1.0)
            e_max = np.zeros(nb)
            iae = np.zeros(nb)
            peak_w = np.zeros(nb)
            for m in range(1, n + 1):
                kf = float(m - 1)
                ref_k = ref[m - 1]
                c0, c1, c2, c3, c4, c5 = table[m, 0], table[m, 1], table[m, 2], \
                    table[m, 3], table[m, 4], table[m, 5]
                c6, c7, c8 = table[m, 6], table[m, 7], table[m, 8]
                # every integral rule either extends the running sum (c3..c5 zero) or
                # adds a partial panel to it (c0..c2 zero)
                carry = c0 == 0.0 and c1 == 0.0 and c2 == 0.0
                for j in range(nb):
                    g = lo + j
                    e = ref_k - x[j]
                    ae = abs(e)
                    lead[j] = max(lead[j], -sgn * e)
                    if not ae <= band_abs:
                        k_out[j] = kf
                    e_max[j] = max(e_max[j], ae)
                    if carry:
                        integ = s[j] + c3 * e + c4 * e1[j] + c5 * e2[j]
                    else:
                        s[j] = s[j] + c0 * e + c1 * e1[j] + c2 * e2[j]
                        integ = s[j]
                    deriv = c6 * e + c7 * e1[j] + c8 * e2[j]
                    w = kp[g] * e + ki[g] * integ + kd[g] * deriv
                    if sums:
                        iae[j] += ae
                        peak_w[j] = max(peak_w[j], abs(w))
                    e2[j] = e1[j]
                    e1[j] = e
                    x[j] = x[j] + w * r * dt_kin
            for j in range(nb):
                g = lo + j
                e = ref[n] - x[j]
                ae = abs(e)
                lead[j] = max(lead[j], -sgn * e)
                if not ae <= band_abs:
                    k_out[j] = float(n)
                e_max[j] = max(e_max[j], ae)
                out[0, g] = max(lead[j], 0.0) / size * 100.0
                out[1, g] = (k_out[j] + 1.0) * h if k_out[j] < n else np.nan
                out[2, g] = abs(ref[n] - x[j])
                out[3, g] = iae[j] * h
                out[4, g] = peak_w[j]
                out[5, g] = 1.0 if k_out[j] < n else 0.0
                out[6, g] = 0.0 if np.isfinite(x[j]) and e_max[j] <= DIVERGENCE_LIMIT * size \
                    else 1.0

    return kernel


_PAPER_KERNELS = {sums: _make_paper_kernel(sums) for sums in (False, True)}


def paper_metrics(kp, ki, kd, metrics=BASIC, settings=None):
    """The paper-mode loop's metrics for gain arrays ``kp``, ``ki``, ``kd``.

    Parameters
    ----------
    kp, ki, kd : ndarray, shape (n,)
    metrics : iterable of str
        With ``iae`` or ``peak_w`` among them the kernel tracks both sums (the required
        metric set); without, only what every run tracks (the objective's set).
    settings : SimulationSettings, optional
        A paper-mode setting (the robot, no actuator element, noise or disturbance).

    Returns
    -------
    dict of str to ndarray
        ``overshoot``, ``settling_time``, ``steady_state_error``, ``settled``,
        ``diverged`` and, with the sums, ``iae`` and ``peak_w``.
    """
    s = make_settings(settings)
    loop = describe(s)
    size = step_scale(loop.inputs.ref[-1], loop.x0)
    sums = any(name in BASIC for name in metrics)
    out = np.empty((_NOUT, kp.shape[0]))
    _PAPER_KERNELS[sums](kp, ki, kd, loop.inputs.table, loop.inputs.ref, float(loop.x0),
                         float(s.r), float(s.dt_kin), float(s.band) * size,
                         1.0 if loop.step_size >= 0 else -1.0, size, float(s.h), out)
    names = ("overshoot", "settling_time", "steady_state_error") + (BASIC if sums else ())
    result = {name: out[i] for i, name in enumerate(names)}
    result["settled"] = out[5] == 1.0
    result["diverged"] = out[6] == 1.0
    return result


# Within this distance of modulus 1 a reflection coefficient does not decide (the
# point goes to the eigenvalues), as in tuner.stability.
_UNSURE = 1e-7


@njit(parallel=True, cache=True)
def _schur_cohn(kp, ki, kd, expo, full, reduced, out):
    """Per point: 1 stable, 0 unstable, 2 too close to the unit circle to decide."""
    n_pts = kp.shape[0]
    n_coef = full.shape[0]
    for blk in prange((n_pts + _BLOCK - 1) // _BLOCK):
        a = np.empty(n_coef)
        b = np.empty(n_coef)
        for j in range(blk * _BLOCK, min(n_pts, (blk + 1) * _BLOCK)):
            table = full if ki[j] != 0.0 else reduced
            deg = table.shape[0] - 1
            for i in range(deg + 1):
                acc = 0.0
                for q in range(expo.shape[0]):
                    acc += table[i, q] * (kp[j] ** expo[q, 0] * ki[j] ** expo[q, 1]
                                          * kd[j] ** expo[q, 2])
                a[i] = acc
            code = 1
            d = deg
            while d > 0:
                k = a[0] / a[d]
                if abs(abs(k) - 1.0) < _UNSURE:
                    code = 2
                    break
                if not abs(k) < 1.0:
                    code = 0
                    break
                for i in range(d):
                    b[i] = a[i + 1] - k * a[d - 1 - i]
                a, b = b, a
                d -= 1
            out[j] = code


def stable_codes(kp, ki, kd, model):
    """Schur-Cohn's verdict per point (1 stable, 0 unstable, 2 undecided) for the fitted
    polynomial ``model`` (``tuner.stability._build_model``: ``expo``, ``full``, ``reduced``)."""
    out = np.empty(kp.shape[0], dtype=np.int8)
    _schur_cohn(kp, ki, kd, model.expo, model.full, model.reduced, out)
    return out


def is_stable(kp, ki, kd, model, settings=None):
    """Stability per point: Schur-Cohn, and the eigenvalues where it does not decide."""
    code = stable_codes(kp, ki, kd, model)
    out = code == 1
    unsure = np.flatnonzero(code == 2)
    if unsure.size:
        out[unsure] = spectral_radius(kp[unsure], ki[unsure], kd[unsure],
                                      settings=make_settings(settings)) < 1.0
    return out


def interleaved(calls, repeat):
    """Time calls against each other: one untimed round, then ``repeat`` rounds that run
    every call once, in turn (so a change of the machine's load hits all alike).

    Parameters
    ----------
    calls : dict of str to callable
    repeat : int

    Returns
    -------
    best : dict of str to float
        The fastest seconds of each call.
    results : dict
        Each call's last result.
    """
    results = {name: call() for name, call in calls.items()}
    best = dict.fromkeys(calls, np.inf)
    for _ in range(repeat):
        for name, call in calls.items():
            start = time.perf_counter()
            results[name] = call()
            best[name] = min(best[name], time.perf_counter() - start)
    return best, results
