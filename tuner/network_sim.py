"""Simulation of a :class:`~tuner.network.Network`: one run or a batch of gain sets.

The controllers' arithmetic is the single-loop simulator's (:mod:`tuner.simulator`),
operation for operation: the same stencil rows, the same zero half of each row
skipped, the same filter and clamping. A network of one controller around the paper's
robot therefore runs the paper's loop bit for bit.

Three plant paths share the per-sample controller step (:func:`_controllers`):

- linear plants: the sampled ``(A, B, C, D)``, in one compiled kernel cached on disk;
- nonlinear plants numba compiled: the same kernel with the plant's functions as
  arguments (compiled once per plant and process, about a second);
- nonlinear plants numba cannot compile: a Python loop over the samples, each
  integrator stage one numpy call over all runs (:func:`tuner.nonlinear.advance_numpy`).
"""

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from tuner._threads import run_blocks
from tuner.metrics import ACC, METRIC_NAMES, Metrics, from_accumulators
from tuner.models.actuator import lag_coefficient, saturate
from tuner.models.kinematics import (bearing, diff_drive_rates, follower_outputs, follower_rates,
                                     hand_in_robot_frame)
from tuner.network import GAIN_NAMES, Network, NetworkError, feedthrough
from tuner.nonlinear import _advance, advance_numpy
from tuner.numerics import filter_coefficient, stencil_table

__all__ = ["NetworkResult", "network_metrics", "simulate_network", "simulate_network_many"]

# per-controller state slots of a run; the last five:
# the actuator's rate limit and lag; a slower controller's held output, the samples since
# its last step and its steps so far (counters: an integer % or // in the step loop made
# the network kernels several times slower)
_S, _E1, _E2, _DF, _HELD, _IPREV, _WPREV, _LAG, _OUT, _PHASE, _STEPS = range(11)
_NSLOTS = 11
# set-point sources
_CONST, _SIGNAL, _CONTROLLER = 0, 1, 2
# plants the cached kernel knows: linear, and the built-in follower robot
_LTI, _FOLLOWER = 0, 1
# runs simulated together (memory of the stored trajectories)
_CHUNK = 64
# the settling band of every loop's metrics (tuner.metrics.compute_metrics' default)
_BAND = 0.02


@dataclass(frozen=True)
class NetworkResult:
    """One run of a network.

    Attributes
    ----------
    t : ndarray, shape (N + 1,)
    y : dict of str to ndarray, shape (N + 1,)
        Every plant output at the samples.
    u : dict of str to ndarray, shape (N,)
        Every plant input as applied over ``[t_k, t_{k+1})``.
    command, error, setpoint : dict of str to ndarray, shape (N,)
        Each controller's output (before the input limits), error and set-point.
    x : ndarray, shape (N + 1, n_states)
        The plant state.
    metrics : dict of str to Metrics
        Each loop's metrics (those of :func:`tuner.metrics.compute_metrics` of its
        measured output against its set-point, the command as ``w``).
    gains : dict of str to float
    """

    t: np.ndarray
    y: dict
    u: dict
    command: dict
    error: dict
    setpoint: dict
    x: np.ndarray
    metrics: dict
    gains: dict


@dataclass(frozen=True)
class _Plan:
    """A network as arrays: what the kernels read."""

    meas: np.ndarray      # (nc,) output index each controller measures
    sp_kind: np.ndarray   # (nc,) _CONST, _SIGNAL or _CONTROLLER
    sp_index: np.ndarray  # (nc,)
    sp_value: np.ndarray  # (nc,)
    direct: np.ndarray    # (nc,) 1 for e = y - r
    tables: np.ndarray    # (nc, N + 1, 9) stencil rows
    alpha: np.ndarray     # (nc,) filter coefficients (1: none)
    limit: np.ndarray     # (nc,) output limits
    clamp: np.ndarray     # (nc,) 1 for clamping anti-windup
    rate: np.ndarray      # (nc,) largest change of the command per its step (inf: none)
    beta: np.ndarray      # (nc,) actuator lag coefficients (1: none)
    every: np.ndarray     # (nc,) each controller's step in samples
    order: np.ndarray     # (nc,) evaluation order
    mix: np.ndarray       # (m, nc) input = mix @ commands
    driven: np.ndarray    # (m,) 1 where a controller drives the input
    exo_kind: np.ndarray  # (m,) _CONST or _SIGNAL for undriven inputs
    exo_index: np.ndarray
    exo_value: np.ndarray
    in_limit: np.ndarray  # (m,)
    signals: np.ndarray   # (n_signals, N + 1)
    refresh: bool         # an output reads a driven input: outputs again after the mix


def _plan(net: Network) -> _Plan:
    """The network as the kernels' arrays (once per network)."""
    return net.derived("plan", lambda: _make_plan(net))


def _make_plan(net: Network) -> _Plan:
    names = net.names
    sig_names = list(net.signals)
    inputs, outputs = net.input_names, net.output_names
    nc, m = len(net.controllers), len(inputs)
    sp_kind = np.zeros(nc, np.int64)
    sp_index = np.zeros(nc, np.int64)
    sp_value = np.zeros(nc)
    mix = np.zeros((m, nc))
    for i, c in enumerate(net.controllers):
        if isinstance(c.setpoint, str) and c.setpoint in names:
            sp_kind[i], sp_index[i] = _CONTROLLER, names.index(c.setpoint)
        elif isinstance(c.setpoint, str):
            sp_kind[i], sp_index[i] = _SIGNAL, sig_names.index(c.setpoint)
        else:
            sp_value[i] = float(c.setpoint)
        for name, coef in c.drives:
            mix[inputs.index(name), i] = coef
    exo_kind = np.zeros(m, np.int64)
    exo_index = np.zeros(m, np.int64)
    exo_value = np.zeros(m)
    for name, source in net.inputs.items():
        j = inputs.index(name)
        if isinstance(source, str):
            exo_kind[j], exo_index[j] = _SIGNAL, sig_names.index(source)
        else:
            exo_value[j] = float(source)
    n = net.steps
    tables = np.stack([stencil_table(c.integral or net.integral, c.derivative or net.derivative,
                                     n, c.every * net.h, start=net.start)
                       for c in net.controllers])
    driven = np.array([any(d == name for c in net.controllers for d, _ in c.drives)
                       for name in inputs], dtype=bool)
    refresh = bool(np.any(feedthrough(net.plant)[:, driven]))
    return _Plan(
        meas=np.array([outputs.index(c.measures) for c in net.controllers], np.int64),
        sp_kind=sp_kind, sp_index=sp_index, sp_value=sp_value,
        direct=np.array([c.action == "direct" for c in net.controllers], np.int64),
        tables=np.ascontiguousarray(tables),
        alpha=np.array([filter_coefficient(c.tf, c.every * net.h) for c in net.controllers]),
        limit=np.array([float(c.limit) for c in net.controllers]),
        clamp=np.array([c.anti_windup == "clamping" for c in net.controllers], np.int64),
        rate=np.array([float(c.rate_limit) * c.every * net.plant_step for c in net.controllers]),
        beta=np.array([lag_coefficient(float(c.lag), net.plant_step) for c in net.controllers]),
        every=np.array([c.every for c in net.controllers], np.int64),
        order=np.asarray(net.order, np.int64), mix=mix, driven=driven.astype(np.int64),
        exo_kind=exo_kind, exo_index=exo_index, exo_value=exo_value,
        in_limit=np.array([float(net.input_limits.get(name, math.inf)) for name in inputs]),
        signals=net.signal_table(), refresh=refresh)


@njit(cache=True, inline="always")
def _pid(st, c, m, e, kp, ki, kd, table, alpha, limit, clamp, tick):
    """Controller ``c``'s command at step ``m`` for error ``e``: the single-loop
    kernel's arithmetic (:func:`tuner.simulator._g_main` without its structure and
    schedule parts), which :func:`tuner.simulator._control` equals in paper mode."""
    c0 = table[c, m, 0]
    c1 = table[c, m, 1]
    c2 = table[c, m, 2]
    carry = c0 == 0.0 and c1 == 0.0 and c2 == 0.0
    if carry:
        ca, cb, cc = table[c, m, 3], table[c, m, 4], table[c, m, 5]
    else:
        ca, cb, cc = c0, c1, c2
    e1 = st[c, _E1]
    e2 = st[c, _E2]
    s_old = st[c, _S]
    integ = s_old + ca * e + cb * e1 + cc * e2
    s_new = s_old if carry else integ
    deriv = table[c, m, 6] * e + table[c, m, 7] * e1 + table[c, m, 8] * e2
    if alpha != 1.0:
        deriv = st[c, _DF] + alpha * (deriv - st[c, _DF])
        st[c, _DF] = deriv if tick else st[c, _DF]
    if limit < np.inf:
        held = st[c, _HELD]
        u = kp * e + ki * (integ + held) + kd * deriv
        w = saturate(u, limit)
        sat = w != u
        if clamp == 1 and sat and u * e > 0.0:
            step_i = integ - st[c, _IPREV]
            held = held - step_i
            u = u - ki * step_i
            w = saturate(u, limit)
        st[c, _IPREV] = integ if tick else st[c, _IPREV]
        st[c, _HELD] = held if tick else st[c, _HELD]
    else:
        w = kp * e + ki * integ + kd * deriv
    # a slower controller between its samples (not tick) keeps its state: selects, not a
    # branch around this step, which made the network kernels several times slower
    st[c, _S] = s_new if tick else s_old
    st[c, _E2] = e1 if tick else e2
    st[c, _E1] = e if tick else e1
    return w


@njit(cache=True, inline="always")
def _controllers(k, y, st, gains, cmd, act, err, spv, meas, sp_kind, sp_index, sp_value,
                 direct, tables, alpha, limit, clamp, rate, beta, every, order, signals, brk,
                 opened):
    """Every controller of one run at sample ``k`` (step ``m = k + 1``), outer first:
    ``cmd`` its output (held between the samples of a controller with ``every > 1``),
    ``act`` that after its actuator (the rate limit at its steps, then the lag, as
    :func:`tuner.models.actuator.rate_limit` and :func:`~tuner.models.actuator.lag_step`
    compute them for the single loop), which the plant inputs and the loops it sets the
    set-point of read.

    ``brk``: the controller whose output is cut (-1 for none, the simulation): its
    actuated command goes to ``opened[1]`` and its consumers get ``opened[0]`` instead
    (a loop opened at the controller's output, :mod:`tuner.network_analysis`).
    """
    m = k + 1
    for i in range(order.shape[0]):
        c = order[i]
        if sp_kind[c] == _SIGNAL:
            r = signals[sp_index[c], k]
        elif sp_kind[c] == _CONTROLLER:
            r = act[sp_index[c]]
        else:
            r = sp_value[c]
        yc = y[meas[c]]
        e = yc - r if direct[c] == 1 else r - yc
        if every[c] == 1:
            tick, mc = True, m
        else:  # its step k // every + 1 at k % every == 0, from its counters
            phase = st[c, _PHASE]
            tick = phase == 0.0
            mc = int(st[c, _STEPS]) + 1
            st[c, _PHASE] = 0.0 if phase + 1.0 == every[c] else phase + 1.0
            st[c, _STEPS] = st[c, _STEPS] + (1.0 if tick else 0.0)
        out = _pid(st, c, mc, e, gains[c, 0],
                   gains[c, 1], gains[c, 2], tables, alpha[c], limit[c], clamp[c], tick)
        # a slower controller holds its output, and its rate limit's, between its samples
        out = out if tick else st[c, _OUT]
        st[c, _OUT] = out
        cmd[c] = out
        # the actuator, written out here: a call taking st, even one never made, made
        # every network kernel several times slower
        w = out
        if rate[c] < np.inf:
            w = min(max(w, st[c, _WPREV] - rate[c]), st[c, _WPREV] + rate[c])
        w = w if tick else st[c, _WPREV]
        st[c, _WPREV] = w
        if beta[c] != 1.0:
            w = st[c, _LAG] + beta[c] * (w - st[c, _LAG])
            st[c, _LAG] = w
        act[c] = w
        if c == brk:
            opened[1] = act[c]
            act[c] = opened[0]
        err[c] = e
        spv[c] = r


@njit(cache=True, inline="always")
def _inputs(k, u, cmd, mix, driven, exo_kind, exo_index, exo_value, in_limit, signals):
    """The plant inputs of sample ``k``: the mixed commands, each within its limit, and
    the signals of the undriven inputs."""
    for i in range(u.shape[0]):
        if driven[i] == 1:
            v = 0.0
            for c in range(cmd.shape[0]):
                if mix[i, c] != 0.0:
                    v = v + mix[i, c] * cmd[c]
            u[i] = saturate(v, in_limit[i]) if in_limit[i] < np.inf else v
        elif exo_kind[i] == _SIGNAL:
            u[i] = signals[exo_index[i], k]
        else:
            u[i] = exo_value[i]


@njit(cache=True, inline="always")
def _exogenous(k, u, driven, exo_kind, exo_index, exo_value, signals):
    for i in range(u.shape[0]):
        if driven[i] == 0:
            u[i] = signals[exo_index[i], k] if exo_kind[i] == _SIGNAL else exo_value[i]


@njit(cache=True)
def _matvec(a, x):
    out = np.zeros(a.shape[0])
    for i in range(a.shape[0]):
        v = 0.0
        for q in range(a.shape[1]):
            v = v + a[i, q] * x[q]
        out[i] = v
    return out


@njit(cache=True, inline="always")
def _store(j, k, x, u, cmd, err, spv, us, cs, es, rs, xs):
    for i in range(x.shape[0]):
        xs[j, i, k] = x[i]
    for i in range(u.shape[0]):
        us[j, i, k] = u[i]
    for i in range(cmd.shape[0]):
        cs[j, i, k] = cmd[i]
        es[j, i, k] = err[i]
        rs[j, i, k] = spv[i]


@njit(cache=True, inline="always")
def _follower_step(x, u, p, dt, substeps, method, out):
    """The follower's pose over one step ``dt`` with the wheels held, into ``out``:
    :func:`tuner.nonlinear._advance` of :func:`~tuner.models.kinematics.follower_rates`
    on scalars (its rates read the heading only), the same operations in the same
    order (RK4 stage by stage, or forward Euler), without an array per stage."""
    r, b = p[0], p[1]
    w_r, w_l = u[0], u[1]
    px, py, th = x[0], x[1], x[2]
    h = dt / substeps
    for _ in range(substeps):
        a0, a1, a2 = diff_drive_rates(th, w_r, w_l, r, b)
        if method == 1:
            px, py, th = px + a0 * h, py + a1 * h, th + a2 * h
            continue
        b0, b1, b2 = diff_drive_rates(th + (0.5 * h) * a2, w_r, w_l, r, b)
        c0, c1, c2 = diff_drive_rates(th + (0.5 * h) * b2, w_r, w_l, r, b)
        d0, d1, d2 = diff_drive_rates(th + h * c2, w_r, w_l, r, b)
        px = px + (h / 6.0) * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
        py = py + (h / 6.0) * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
        th = th + (h / 6.0) * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
    out[0], out[1], out[2] = px, py, th


@njit(cache=True, inline="always")
def _follower_output(x, u, ys, j, k):
    """:func:`~tuner.models.kinematics.follower_outputs` into ``ys[j, :, k]``."""
    ahead, left = hand_in_robot_frame(x[0], x[1], x[2], u[2], u[3])
    ys[j, 0, k] = ahead
    ys[j, 1, k] = bearing(ahead, left)
    ys[j, 2, k] = x[0]
    ys[j, 3, k] = x[1]
    ys[j, 4, k] = x[2]


@njit(cache=True)
def _builtin_advance(kind, t, x, u, p, lin, dt, substeps, method):
    """One plant step of a built-in model (the analysis' Jacobians)."""
    if kind == _LTI:
        return _matvec(lin[0], x) + _matvec(lin[1], u)
    out = np.empty(3)
    _follower_step(x, u, p, dt, substeps, method, out)
    return out


@njit(cache=True, inline="always")
def _lti_output(c, d, x, u, ys, j, k):
    for i in range(c.shape[0]):
        v = 0.0
        for q in range(c.shape[1]):
            v = v + c[i, q] * x[q]
        for q in range(d.shape[1]):
            v = v + d[i, q] * u[q]
        ys[j, i, k] = v


@njit(cache=True, inline="always")
def _lti_advance(a, b, x, u, out):
    for i in range(a.shape[0]):
        v = 0.0
        for q in range(a.shape[1]):
            v = v + a[i, q] * x[q]
        for q in range(b.shape[1]):
            v = v + b[i, q] * u[q]
        out[i] = v


@njit(cache=True)
def _accumulate(y, r, w, band, acc, moving):
    """:data:`tuner.metrics.ACC` of one loop's run: output ``y (N + 1,)`` against the
    set-point ``r (N,)`` (held at its last value at sample N), command ``w (N,)``; the
    quantities :func:`tuner.metrics.compute_metrics` reads off the whole trajectory.
    ``moving``: the set-point is another controller's command, and the step the
    metrics are measured against is its excursion (:func:`_step_sizes`)."""
    n = w.shape[0]
    rf = r[n - 1]
    x0 = y[0]
    size = abs(rf - x0)
    if moving:
        for k in range(n):
            size = max(size, abs(r[k] - x0))
    if not size > 0.0:
        size = 1.0
    sgn = 1.0 if rf - x0 >= 0.0 else -1.0
    lead_max, k_peak, k_out, k10, k90 = -np.inf, 0.0, -1.0, np.inf, np.inf
    iae, ise, itae, err_max = 0.0, 0.0, 0.0, 0.0
    for k in range(n + 1):
        rk = r[k] if k < n else rf
        xk = y[k]
        lead = sgn * (xk - rk)
        if lead > lead_max:
            lead_max, k_peak = lead, float(k)
        err = abs(rk - xk)
        if err > band * size or not np.isfinite(xk):
            k_out = float(k)
        progress = sgn * (xk - x0)
        if k10 == np.inf and progress >= 0.1 * size:
            k10 = float(k)
        if k90 == np.inf and progress >= 0.9 * size:
            k90 = float(k)
        if err > err_max:
            err_max = err
        if k < n:
            iae += err
            ise += err * err
            itae += k * err
    effort, peak_w, w_sum, w_sq = 0.0, 0.0, 0.0, 0.0
    for k in range(n):
        v = w[k]
        effort += abs(v)
        if abs(v) > peak_w:
            peak_w = abs(v)
        w_sum += v
        w_sq += v * v
    vals = (lead_max, k_peak, k_out, k10, k90, iae, ise, itae, effort, peak_w, w_sum, w_sq,
            0.0, y[n], err_max)
    for q in range(len(vals)):
        acc[q] = vals[q]


@njit(cache=True, nogil=True)
def _kernel(j0, j1, kind, p, lin, x0, gains, n, h, dt, substeps, method, refresh, ctl, mixing,
            band, ys, us, cs, es, rs, xs, acc):
    """Runs ``j0 .. j1-1`` (``gains`` of shape ``(R, nc, 3)``) of a linear plant
    (``lin = (A, B, C, D)``) or a built-in model (``kind``) over ``n`` steps; stores
    outputs ``ys (R, p, n+1)``, inputs ``us (R, m, n)``, commands, errors and set-points
    ``(R, nc, n)``, the states ``xs (R, n_states, n+1)`` and each loop's metric
    accumulators ``acc (R, nc, len(ACC))``. The plant's functions are called by their
    global names: a function passed as an argument would make numba compile this kernel
    again in every process (see :func:`_user_kernel`)."""
    nc, nu = gains.shape[1], us.shape[1]
    mix, driven, exo_kind, exo_index, exo_value, in_limit, signals = mixing
    (meas, sp_kind, sp_index, sp_value, direct, tables, alpha, limit, clamp, rate, beta, every,
     order) = ctl
    a, b, c, d = lin
    for j in range(j0, j1):
        x = x0.copy()
        xn = np.empty_like(x)
        st = np.zeros((nc, _NSLOTS))
        u, cmd, err, spv = np.zeros(nu), np.zeros(nc), np.zeros(nc), np.zeros(nc)
        act = np.zeros(nc)
        shut = np.zeros(2)  # no loop opened
        for k in range(n + 1):
            _exogenous(k, u, driven, exo_kind, exo_index, exo_value, signals)
            if kind == _LTI:
                _lti_output(c, d, x, u, ys, j, k)
            else:
                _follower_output(x, u, ys, j, k)
            if k == n:
                xs[j, :, k] = x
                break
            _controllers(k, ys[j, :, k], st, gains[j], cmd, act, err, spv, meas, sp_kind,
                         sp_index, sp_value, direct, tables, alpha, limit, clamp, rate, beta,
                         every, order, signals, -1, shut)
            _inputs(k, u, act, mix, driven, exo_kind, exo_index, exo_value, in_limit, signals)
            if refresh:
                if kind == _LTI:
                    _lti_output(c, d, x, u, ys, j, k)
                else:
                    _follower_output(x, u, ys, j, k)
            _store(j, k, x, u, cmd, err, spv, us, cs, es, rs, xs)
            if kind == _LTI:
                _lti_advance(a, b, x, u, xn)
            else:
                _follower_step(x, u, p, dt, substeps, method, xn)
            x, xn = xn, x
        for i in range(nc):
            _accumulate(ys[j, meas[i]], rs[j, i], cs[j, i], band, acc[j, i],
                        sp_kind[i] == _CONTROLLER)


@njit(nogil=True)  # not cached: see tuner.nonlinear._advance
def _user_kernel(j0, j1, f, g, p, x0, gains, n, h, dt, substeps, method, refresh, ctl, mixing,
                 band, ys, us, cs, es, rs, xs, acc):
    """:func:`_kernel` for a plant of the user's compiled functions ``f`` and ``g``
    (compiled with them once per plant and process)."""
    nc, nu = gains.shape[1], us.shape[1]
    mix, driven, exo_kind, exo_index, exo_value, in_limit, signals = mixing
    (meas, sp_kind, sp_index, sp_value, direct, tables, alpha, limit, clamp, rate, beta, every,
     order) = ctl
    for j in range(j0, j1):
        x = x0.copy()
        st = np.zeros((nc, _NSLOTS))
        u, cmd, err, spv = np.zeros(nu), np.zeros(nc), np.zeros(nc), np.zeros(nc)
        act = np.zeros(nc)
        shut = np.zeros(2)  # no loop opened
        for k in range(n + 1):
            t = k * h
            _exogenous(k, u, driven, exo_kind, exo_index, exo_value, signals)
            ys[j, :, k] = np.asarray(g(t, x, u, p), dtype=np.float64)
            if k == n:
                xs[j, :, k] = x
                break
            _controllers(k, ys[j, :, k], st, gains[j], cmd, act, err, spv, meas, sp_kind,
                         sp_index, sp_value, direct, tables, alpha, limit, clamp, rate, beta,
                         every, order, signals, -1, shut)
            _inputs(k, u, act, mix, driven, exo_kind, exo_index, exo_value, in_limit, signals)
            if refresh:
                ys[j, :, k] = np.asarray(g(t, x, u, p), dtype=np.float64)
            _store(j, k, x, u, cmd, err, spv, us, cs, es, rs, xs)
            x = _advance(f, t, x, u, p, dt, substeps, method)
        for i in range(nc):
            _accumulate(ys[j, meas[i]], rs[j, i], cs[j, i], band, acc[j, i],
                        sp_kind[i] == _CONTROLLER)


@njit(cache=True)
def _accumulate_all(ys, rs, cs, meas, sp_kind, band, acc):
    """:func:`_accumulate` of every run and loop (the numpy path's)."""
    for j in range(ys.shape[0]):
        for i in range(rs.shape[1]):
            _accumulate(ys[j, meas[i]], rs[j, i], cs[j, i], band, acc[j, i],
                        sp_kind[i] == _CONTROLLER)


def _gain_batch(net, gains):
    """Gains as ``(R, nc, 3)``: an array of that shape, one ``(nc, 3)`` set, or a list of
    ``{"loop.kp": ...}`` dicts over the network's own gains."""
    if gains is None:
        return net.gain_array()[None]
    if isinstance(gains, dict):
        gains = [gains]
    if isinstance(gains, (list, tuple)) and gains and isinstance(gains[0], dict):
        return np.stack([net.with_gains(g).gain_array() for g in gains])
    arr = np.asarray(gains, dtype=float)
    nc = len(net.controllers)
    if arr.shape == (nc, 3):
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (nc, 3):
        raise NetworkError(f"gains: expected shape (runs, {nc}, 3) (got {arr.shape})")
    if not np.all(np.isfinite(arr)):
        raise NetworkError("gains: values must be finite")
    return np.ascontiguousarray(arr)


def _builtin(plant):
    """The cached kernel's code for a plant, or None (a user's functions)."""
    if getattr(plant, "rhs", None) is follower_rates and plant.output is follower_outputs:
        return _FOLLOWER
    return None


def _run(net, gains, plan=None):
    """Arrays of every run of the ``(R, nc, 3)`` gain batch, and each loop's metric
    accumulators ``(R, nc, len(ACC))``; the runs on numba's threads."""
    plan = _plan(net) if plan is None else plan
    plant = net.plant
    n = net.steps
    nruns = gains.shape[0]
    p_out, nu, nc = len(net.output_names), len(net.input_names), len(net.controllers)
    ys = np.zeros((nruns, p_out, n + 1))
    us = np.zeros((nruns, nu, n))
    cs = np.zeros((nruns, nc, n))
    es = np.zeros((nruns, nc, n))
    rs = np.zeros((nruns, nc, n))
    acc = np.zeros((nruns, nc, len(ACC)))
    x0 = net.initial_state()
    xs = np.zeros((nruns, x0.size, n + 1))
    ctl = (plan.meas, plan.sp_kind, plan.sp_index, plan.sp_value, plan.direct, plan.tables,
           plan.alpha, plan.limit, plan.clamp, plan.rate, plan.beta, plan.every,
           plan.order)
    mixing = (plan.mix, plan.driven, plan.exo_kind, plan.exo_index, plan.exo_value,
              plan.in_limit, plan.signals)
    method = 0 if net.integrator == "rk4" else 1
    steps = (x0, gains, n, net.h, net.plant_step, net.substeps, method, plan.refresh, ctl,
             mixing, _BAND, ys, us, cs, es, rs, xs, acc)
    empty = np.zeros((0, 0))
    if net.linear:
        lin = plant.sampled(net.plant_step)
        run_blocks(_kernel, nruns, 1, (_LTI, np.zeros(0), (lin.a, lin.b, lin.c, lin.d))
                   + steps)
    elif _builtin(plant) is not None:
        run_blocks(_kernel, nruns, 1, (_builtin(plant), np.asarray(plant.params, float),
                                       (empty,) * 4) + steps)
    elif plant.compiled:
        run_blocks(_user_kernel, nruns, 1, (plant.rhs, plant.output,
                                            np.asarray(plant.params, float)) + steps)
    else:
        _run_numpy(net, plan, gains, x0, ys, us, cs, es, rs, xs)
        _accumulate_all(ys, rs, cs, plan.meas, plan.sp_kind, _BAND, acc)
    return ys, us, cs, es, rs, xs, acc


def _run_numpy(net, plan, gains, x0, ys, us, cs, es, rs, xs):
    """The numpy path of a plant numba cannot compile: the same sample order."""
    plant = net.plant
    nruns, nc = gains.shape[0], gains.shape[1]
    n = net.steps
    p = np.asarray(plant.params, float)
    x = np.repeat(x0[:, None], nruns, axis=1)
    st = np.zeros((nruns, nc, _NSLOTS))
    u = np.zeros((nruns, len(net.input_names)))
    cmd = np.zeros((nruns, nc))
    act = np.zeros((nruns, nc))
    err = np.zeros((nruns, nc))
    spv = np.zeros((nruns, nc))
    shut = np.zeros(2)  # no loop opened

    def outputs(t):
        if plant.vectorised:
            return np.asarray(plant.python_output(t, x, u.T, p), dtype=float).reshape(-1, nruns)
        return np.stack([plant.measure(t, x[:, j], u[j]) for j in range(nruns)], axis=1)

    for k in range(n + 1):
        t = k * net.h
        xs[:, :, k] = x.T
        for j in range(nruns):
            _exogenous(k, u[j], plan.driven, plan.exo_kind, plan.exo_index,
                       plan.exo_value, plan.signals)
        y = outputs(t)
        ys[:, :, k] = y.T
        if k == n:
            break
        for j in range(nruns):
            _controllers(k, np.ascontiguousarray(y[:, j]), st[j], gains[j], cmd[j], act[j],
                         err[j], spv[j], plan.meas, plan.sp_kind, plan.sp_index,
                         plan.sp_value, plan.direct, plan.tables, plan.alpha, plan.limit,
                         plan.clamp, plan.rate, plan.beta, plan.every, plan.order, plan.signals,
                         -1, shut)
            _inputs(k, u[j], act[j], plan.mix, plan.driven, plan.exo_kind, plan.exo_index,
                    plan.exo_value, plan.in_limit, plan.signals)
        if plan.refresh:
            ys[:, :, k] = outputs(t).T
        us[:, :, k] = u
        cs[:, :, k] = cmd
        es[:, :, k] = err
        rs[:, :, k] = spv
        x = advance_numpy(plant, t, x, np.ascontiguousarray(u.T), net.plant_step, net.substeps,
                          net.integrator)


def _step_sizes(net, rs, y0, i):
    """The step loop ``i``'s metrics are measured against, per run: ``|r_N - y_0|`` as for
    one loop, or, where the set-point is another controller's command (a cascade's inner
    loop), its largest excursion ``max_k |r_k - y_0|``: that set-point moves and may end
    where it started (an inner loop rejecting a load), and a step of ``1e-12`` would make
    every excursion a divergence and every overshoot enormous. (0: a unit step.)"""
    size = np.abs(rs[:, i, -1] - y0)
    if _plan(net).sp_kind[i] == _CONTROLLER:
        size = np.maximum(size, np.max(np.abs(rs[:, i, :] - y0[:, None]), axis=1))
    return size


def _loop_metrics(net, acc, rs, ys):
    """``{loop: {metric: (R,) array}}`` from the kernels' accumulators: each loop's
    output against its set-point (:func:`tuner.metrics.from_accumulators`)."""
    out = {}
    for i, c in enumerate(net.controllers):
        y0 = ys[:, net.output_names.index(c.measures), 0]
        out[c.name] = from_accumulators(acc[:, i], net.steps, net.h, rs[:, i, -1], y0,
                                        size=_step_sizes(net, rs, y0, i))
    return out


def _metrics_of(arrays, j):
    """One run's :class:`~tuner.metrics.Metrics` from the arrays of :func:`_loop_metrics`."""
    values = {}
    for name in METRIC_NAMES:
        v = float(arrays[name][j])
        values[name] = None if name in ("settling_time", "rise_time") and math.isnan(v) else v
    return Metrics(**values, settled=bool(arrays["settled"][j]),
                   diverged=bool(arrays["diverged"][j]))


def simulate_network(net: Network, gains: Any = None) -> NetworkResult:
    """One run of ``net`` with its controllers' gains, or ``gains`` given as
    ``{"loop.kp": value, ...}`` (the rest the network's own) or an ``(nc, 3)`` array.

    Examples
    --------
    >>> import control
    >>> from tuner.network import Controller, Network
    >>> plant = control.tf(1, [1, 1], inputs="u", outputs="y")
    >>> net = Network(plant, [Controller("pi", measures="y", setpoint=1.0, drives="u",
    ...                                  kp=2.0, ki=2.0)], horizon=10.0)
    >>> res = simulate_network(net)
    >>> round(float(res.y["y"][-1]), 3), round(res.metrics["pi"].overshoot, 2)
    (1.0, 0.0)
    """
    batch = _gain_batch(net, gains)
    if batch.shape[0] != 1:
        raise NetworkError("gains: one gain set for simulate_network; use simulate_network_many")
    ys, us, cs, es, rs, xs, acc = _run(net, batch)
    t = np.arange(net.steps + 1) * net.h
    arrays = _loop_metrics(net, acc, rs, ys)
    return NetworkResult(
        t=t, y={name: ys[0, i] for i, name in enumerate(net.output_names)},
        u={name: us[0, i] for i, name in enumerate(net.input_names)},
        command={c.name: cs[0, i] for i, c in enumerate(net.controllers)},
        error={c.name: es[0, i] for i, c in enumerate(net.controllers)},
        setpoint={c.name: rs[0, i] for i, c in enumerate(net.controllers)},
        x=xs[0].T, metrics={loop: _metrics_of(a, 0) for loop, a in arrays.items()},
        gains={f"{c.name}.{g}": float(batch[0, i, q]) for i, c in enumerate(net.controllers)
               for q, g in enumerate(GAIN_NAMES)})


def simulate_network_many(net: Network, gains: Any) -> list:
    """Each loop's metrics for a batch of gain sets ``(R, nc, 3)``: a list of ``R`` dicts
    ``{loop: Metrics}`` (:func:`network_metrics` holds them as arrays)."""
    arrays = network_metrics(net, gains)
    n = next(iter(next(iter(arrays.values())).values())).shape[0]
    return [{loop: _metrics_of(a, j) for loop, a in arrays.items()} for j in range(n)]


def network_metrics(net: Network, gains: Any) -> dict:
    """Each loop's metrics for a batch of gain sets ``(R, nc, 3)``, as arrays:
    ``{loop: {metric: (R,) array, "settled": ..., "diverged": ...}}`` (never-reached
    times NaN); in chunks of 64 runs, each chunk's runs on numba's threads."""
    batch = _gain_batch(net, gains)
    plan = _plan(net)
    parts = []
    for lo in range(0, batch.shape[0], _CHUNK):
        ys, _, _, _, rs, _, acc = _run(net, batch[lo:lo + _CHUNK], plan)
        parts.append(_loop_metrics(net, acc, rs, ys))
    return {loop: {k: np.concatenate([p[loop][k] for p in parts]) for k in parts[0][loop]}
            for loop in parts[0]}
