"""Any plant (issue 10): tuner against independent computations written here.

Nothing here shares code with ``tuner`` beyond its public API. The oracles:

- a plain Python state-space loop (ZOH matrices from ``scipy.linalg.expm`` of
  our own realisation, a deque for the input delay, the O(n^2) integral forms
  of ``reference_loop``) for the simulator;
- numpy eigenvalues of closed-loop matrices built here (controller and plant
  realised separately and fed back; for Simpson the product of the two
  one-step matrices) for the exact stability, its boundaries and gain margins;
- python-control's ``stability_margins`` on the discrete loop for the margins.
"""

import functools
import json
import math
from collections import deque

import control
import numpy as np
import pytest
import yaml
from hypothesis import assume, event, given
from hypothesis import settings as hypothesis_settings
from hypothesis import strategies as st
import scipy.linalg
import scipy.optimize
import scipy.signal

from reference_loop import backward3, paper_loop, simpson_paper_integral
from tuner import Plant, simulate, simulate_many
from tuner.cli import main
from tuner.frequency import margins
from tuner.stability import boundary, gain_margin, is_stable, spectral_radius

H = 0.01


def _rel_err(a, b):
    """Max error relative to the trajectory's running magnitude (as in test_simulate)."""
    scale = np.maximum.accumulate(np.maximum(np.abs(b), 1.0))
    return float(np.max(np.abs(a - b) / scale))


# ----------------------------------------------------------------------------
# the plants, each in the form tuner is given and in our own realisation


def _realise(num, den):
    """Our own state space of ``num/den`` (scipy's controller canonical form)."""
    a, b, c, d = scipy.signal.tf2ss(num, den)
    assert np.all(d == 0)
    return a, b.ravel(), c.ravel()


def _zoh(a, b, dt):
    """Zero-order hold: the exponential of the augmented matrix [[A, B], [0, 0]]."""
    n = a.shape[0]
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n] = a
    aug[:n, n] = b
    e = scipy.linalg.expm(aug * dt)
    return e[:n, :n], e[:n, n]


class _Case:
    """A plant: what tuner gets, and our matrices (continuous unless ``discrete``)."""

    def __init__(self, name, given, abc, delay=0.0, discrete=False):
        self.name, self.given, self.delay, self.discrete = name, given, delay, discrete
        self.a, self.b, self.c = (np.atleast_2d(np.asarray(abc[0], dtype=float)),
                                  np.asarray(abc[1], dtype=float).ravel(),
                                  np.asarray(abc[2], dtype=float).ravel())

    def sampled(self, dt_kin):
        """``(Ad, Bd, C, delay steps)`` at the plant step."""
        if self.discrete:
            ad, bd = self.a, self.b
        else:
            ad, bd = _zoh(self.a, self.b, dt_kin)
        steps = round(self.delay / dt_kin)
        assert abs(steps * dt_kin - self.delay) < 1e-12
        return ad, bd, self.c, steps

    def __repr__(self):
        return self.name


_DISCRETE_NUM, _DISCRETE_DEN = [0.02, 0.01], [1.0, -1.6, 0.7]
_MOTOR = ([[0.0, 1.0], [0.0, -5.0]], [0.0, 10.0], [1.0, 0.0])  # position of a DC motor

FIRST = _Case("first order", control.tf([2.0], [0.5, 1.0]), _realise([2.0], [0.5, 1.0]))
DAMPED = _Case("lightly damped", control.tf([4.0], [1.0, 0.4, 4.0]),
               _realise([4.0], [1.0, 0.4, 4.0]))
THIRD = _Case("1/(s+1)^3", {"zpk": {"poles": [-1.0, -1.0, -1.0], "gain": 1.0}},
              _realise([1.0], [1.0, 3.0, 3.0, 1.0]))
INTEGRATOR = _Case("integrator with delay",
                   Plant.from_control(control.tf([0.5], [1.0, 0.0]), delay=0.05),
                   _realise([0.5], [1.0, 0.0]), delay=0.05)
UNSTABLE = _Case("unstable with delay",
                 {"tf": {"num": [1.0], "den": [1.0, -1.0]}, "delay": 0.04},
                 _realise([1.0], [1.0, -1.0]), delay=0.04)
DISCRETE = _Case("discrete", control.tf(_DISCRETE_NUM, _DISCRETE_DEN, dt=0.02),
                 _realise(_DISCRETE_NUM, _DISCRETE_DEN), discrete=True)
MOTOR = _Case("state space", control.ss(_MOTOR[0], np.array(_MOTOR[1])[:, None],
                                        [_MOTOR[2]], 0.0), _MOTOR)
# the same motor as a YAML mapping, discrete at the consistent plant step h
_MOTOR_AD, _MOTOR_BD = _zoh(np.array(_MOTOR[0]), np.array(_MOTOR[1]), H)
MOTOR_MAPPING = _Case("discrete state-space mapping",
                      {"ss": {"A": _MOTOR_AD.tolist(), "B": [[v] for v in _MOTOR_BD],
                              "C": [list(_MOTOR[2])], "D": 0}, "dt": H, "delay": 0.02},
                      (_MOTOR_AD, _MOTOR_BD, _MOTOR[2]), discrete=True, delay=0.02)
ROBOT_DELAY = _Case("robot with delay", Plant.robot(0.05, delay=0.02),
                    ([[0.0]], [0.05], [1.0]), delay=0.02)


# ----------------------------------------------------------------------------
# 1. the simulator against a plain state-space loop


def _integral(rule, e, h):
    """The integral rules over the whole history ``e_1 .. e_m`` (O(m) each step)."""
    if rule == "simpson-paper":
        return simpson_paper_integral(e, h, quirk=True)
    if rule == "simpson":
        return simpson_paper_integral(e, h, quirk=False)
    if len(e) == 1:
        return 0.0
    if rule == "trapezoid":
        return h * (0.5 * e[0] + float(np.sum(e[1:-1])) + 0.5 * e[-1])
    assert rule == "rectangle"
    return h * float(np.sum(e[:-1]))


def _derivative(rule, e, h):
    if rule == "backward3":
        return backward3(e, h)
    return 0.0 if len(e) == 1 else (e[-1] - e[-2]) / h


def _reference_run(kp, ki, kd, case, *, h=H, horizon=20.0, dt_kin=None, integral=None,
                   derivative="backward3", derivative_filter=0.0, derivative_on="error",
                   reference_shape="step", ref=1.0, ramp_speed=0.2, disturbance=0.0,
                   disturbance_start=0.0, noise_std=0.0, seed=0, w_max=None,
                   anti_windup="clamping", tracking_time=None, accel_max=None, motor_tau=0.0,
                   x0=0.0, start=None):
    """The loop as issue 10 words it, one step at a time: outputs x_k and commands w_k.

    Defaults as issue 21 words them: the paper's robot keeps the paper's dt_kin = 0.02,
    Simpson with its quirk and the at-rest start; any other plant runs at dt_kin = h with
    the trapezoid and a running start: the loop has been at rest before the first
    sample, so the error history holds two zero errors (and -x0 measurements) already.
    """
    robot = isinstance(case.given, Plant) and case.given.is_robot
    own = h
    if case.discrete:  # a discrete plant's own sample time
        own = case.given["dt"] if isinstance(case.given, dict) else case.given.dt
    dt_kin = (0.02 if robot else own) if dt_kin is None else dt_kin
    integral = ("simpson-paper" if robot else "trapezoid") if integral is None else integral
    start = ("at-rest" if robot else "running") if start is None else start
    ad, bd, c, delay = case.sampled(dt_kin)
    n = int(round(horizon / h))
    t = np.arange(n + 1) * h
    refs = ref + ramp_speed * t if reference_shape == "ramp" else np.full(n + 1, ref)
    noise = (np.random.default_rng(seed).normal(0.0, noise_std, n + 1) if noise_std > 0
             else np.zeros(n + 1))
    z = np.zeros(bd.shape[0])
    z[0] = x0  # the robot starts at x0 (other plants at rest: x0 must be 0)
    line = deque([0.0] * delay)
    alpha = h / (derivative_filter + h)
    beta = 1.0 - math.exp(-dt_kin / motor_tau) if motor_tau > 0 else 1.0
    if tracking_time is None and ki != 0:
        ti, td = kp / ki, kd / kp
        tracking_time = math.sqrt(ti * td) if kd > 0 else ti
    kb = h / (tracking_time * ki) if ki != 0 else 0.0
    past = 2 if start == "running" else 0
    errors, minus_measured, xs, ws = [0.0] * past, [-x0] * past, [], []
    df = held = i_prev = w_prev = wa = 0.0
    for m in range(1, n + 2):  # the last step's command is computed, not applied
        k = m - 1
        y = float(c @ z)
        xs.append(y)
        measured = y + noise[k]
        e = refs[k] - measured
        errors.append(e)
        minus_measured.append(-measured)
        hist = np.array(errors)
        integ = _integral(integral, hist, h)
        d = _derivative(derivative, hist if derivative_on == "error"
                        else np.array(minus_measured), h)
        if derivative_filter > 0:
            df = df + alpha * (d - df)
            d = df
        u = kp * e + ki * (integ + held) + kd * d
        w = u
        if w_max is not None:
            w = min(max(u, -w_max), w_max)
            if anti_windup == "clamping" and w != u and u * e > 0:
                held -= integ - i_prev  # the effective integral stays where it was
                u = kp * e + ki * (integ + held) + kd * d
                w = min(max(u, -w_max), w_max)
            if anti_windup == "back-calculation":
                held += kb * (w - u)
            i_prev = integ
        ws.append(w)
        if m == n + 1:
            break
        if accel_max is not None:
            w = min(max(w, w_prev - accel_max * dt_kin), w_prev + accel_max * dt_kin)
            w_prev = w
        if motor_tau > 0:
            wa = wa + beta * (w - wa)
            w = wa
        v = w + (disturbance if t[k] >= disturbance_start else 0.0)
        if delay:
            line.append(v)
            v = line.popleft()
        z = ad @ z + bd * v
    return np.array(xs), np.array(ws)


# (case, gains, settings): every actuator element and input through at least one plant,
# the consistent mode (dt_kin = h, a plant's default) and the paper's dt_kin = 2h, the
# running start (a plant's default) and the at-rest one
PAPER_LIKE = dict(dt_kin=0.02, integral="simpson-paper", start="at-rest")
SIM_CASES = [
    (FIRST, (1.0, 2.0, 0.05), dict(dt_kin=H, integral="trapezoid", derivative="backward2")),
    (FIRST, (1.0, 2.0, 0.05), dict(noise_std=0.01, seed=3, **PAPER_LIKE)),
    (DAMPED, (0.5, 1.0, 0.3), dict(dt_kin=H, integral="trapezoid", derivative_filter=0.05,
                                   derivative_on="measurement", noise_std=0.005, seed=1)),
    (DAMPED, (0.5, 1.0, 0.3), dict(integral="simpson", reference_shape="ramp", ramp_speed=0.1)),
    (DAMPED, (0.5, 1.0, 0.3), dict(integral="simpson", reference_shape="ramp", ramp_speed=0.1,
                                   dt_kin=0.02, start="at-rest")),
    (THIRD, (1.0, 0.5, 0.5), dict(integral="rectangle", motor_tau=0.1, disturbance=0.5,
                                  disturbance_start=2.0, dt_kin=0.02, start="at-rest")),
    (THIRD, (1.0, 0.5, 0.5), dict(derivative_on="measurement", derivative_filter=0.05)),
    (THIRD, (1.0, 0.5, 0.5), dict(dt_kin=H, integral="trapezoid", w_max=1.1,
                                  anti_windup="back-calculation")),
    (INTEGRATOR, (2.0, 0.5, 0.2), dict(dt_kin=H, integral="simpson", w_max=1.2,
                                       anti_windup="clamping")),
    (INTEGRATOR, (2.0, 0.5, 0.2), dict(dt_kin=H, integral="trapezoid", w_max=1.2,
                                       anti_windup="none", accel_max=20.0)),
    (UNSTABLE, (3.0, 1.0, 0.2), dict(dt_kin=H, integral="trapezoid", w_max=2.0,
                                     anti_windup="back-calculation", tracking_time=0.3)),
    (UNSTABLE, (3.0, 1.0, 0.2), dict(dt_kin=H, integral="rectangle", derivative_filter=0.02,
                                     disturbance=-0.3, disturbance_start=5.0)),
    (DISCRETE, (2.0, 3.0, 0.1), dict(integral="trapezoid", accel_max=30.0, motor_tau=0.05,
                                     dt_kin=0.02)),
    (DISCRETE, (2.0, 3.0, 0.1), dict(derivative_on="measurement", noise_std=0.01, **PAPER_LIKE)),
    (MOTOR, (1.0, 0.2, 0.1), dict(dt_kin=H, integral="trapezoid", w_max=0.8,
                                  anti_windup="clamping", accel_max=5.0, motor_tau=0.05)),
    (MOTOR, (1.0, 0.2, 0.1), dict(derivative_filter=0.05, disturbance=0.2, **PAPER_LIKE)),
    (MOTOR_MAPPING, (1.0, 0.2, 0.1), dict(dt_kin=H, integral="trapezoid",
                                          derivative="backward2", noise_std=0.002)),
    (ROBOT_DELAY, (10.8, 17.7, 3.2), dict(x0=0.3)),
    (ROBOT_DELAY, (10.8, 17.7, 3.2), dict(dt_kin=H, integral="trapezoid", w_max=12.0,
                                          anti_windup="back-calculation")),
]


@pytest.mark.parametrize("case,gains,settings", SIM_CASES,
                         ids=[f"{c.name}-{i}" for i, (c, _, _) in enumerate(SIM_CASES)])
def test_simulate_equals_state_space_loop(case, gains, settings):
    res = simulate(*gains, plant=case.given, horizon=20.0, **settings)
    x, w = _reference_run(*gains, case, **settings)
    assert np.all(np.isfinite(x))
    assert _rel_err(res.x, x) <= 1e-12
    assert _rel_err(res.w, w) <= 1e-12
    if settings.get("w_max") is not None:
        # the limit was reached: the saturated branch is what was compared
        assert np.max(np.abs(w)) == pytest.approx(settings["w_max"])
        assert res.metrics.saturation > 0


# (case, settings) for the batch: a delay, saturation, a lag, a filter and noise, and plant
# orders 1, 2 and 3 (three kernels)
BATCH_CASES = [
    (INTEGRATOR, (2.0, 0.5, 0.2), dict(dt_kin=H, integral="trapezoid", w_max=1.2,
                                       anti_windup="back-calculation")),
    (DAMPED, (0.5, 1.0, 0.3), dict(derivative_filter=0.05, noise_std=0.005)),
    (THIRD, (1.0, 0.5, 0.5), dict(integral="rectangle", motor_tau=0.1, accel_max=10.0)),
]
METRIC_SETS = [None, ("overshoot",), ("iae", "peak_w"), ("ise", "settling_time"), ("rise_time",),
               ("effort", "rise_time", "w_std")]


def _scaled_gains(gains, count, seed):
    """Gain triples around ``gains`` (factors 0.2 .. 2: some runs diverge, some do not)."""
    rng = np.random.default_rng(seed)
    return [tuple(g * rng.uniform(0.2, 2.0) for g in gains) for _ in range(count)]


@pytest.mark.parametrize("count", [100, 30])
@pytest.mark.parametrize("case,gains,settings", BATCH_CASES,
                         ids=[c.name for c, _, _ in BATCH_CASES])
def test_simulate_many_equals_simulate(case, gains, settings, count):
    triples = _scaled_gains(gains, count, seed=count)
    kp, ki, kd = (np.array(v) for v in zip(*triples))
    common = dict(plant=case.given, horizon=20.0, **settings)
    singles = [simulate(*g, **common).metrics for g in triples]
    assert sum(m.settled for m in singles) >= count // 4  # not only failed runs
    for wanted in METRIC_SETS:
        batch = simulate_many(kp, ki, kd, metrics=wanted, **common)
        expected = set(batch.metrics) if wanted is None else set(wanted)
        assert expected <= set(batch.metrics)
        for i, m in enumerate(singles):
            assert batch.diverged[i] == m.diverged
            assert batch.settled[i] == m.settled
            if m.diverged:
                continue
            for name, values in batch.metrics.items():
                value = getattr(m, name)
                if value is None:
                    assert np.isnan(values[i]), name
                else:
                    assert values[i] == pytest.approx(value, rel=1e-9, abs=1e-12), (name, i)


# ----------------------------------------------------------------------------
# 2. the robot as a plant is the paper's loop


def test_integrator_plant_is_the_paper_loop():
    triples = [(10.8, 17.7, 3.2), (5.0, 17.7, 3.2), (10.8, 30.0, 3.2), (10.8, 17.7, 5.1)]
    for gains in triples:
        # r/s given as a transfer function is a plant like any other: the paper's
        # settings are then stated (the robot's own defaults go with the robot)
        via_plant = simulate(*gains, plant=control.tf([0.05], [1.0, 0.0]), **PAPER_LIKE)
        paper = simulate(*gains)
        slow = paper_loop(*gains)
        assert _rel_err(via_plant.x, paper.x) <= 1e-12
        assert _rel_err(via_plant.x, slow) <= 1e-12
        assert _rel_err(via_plant.w, paper.w) <= 1e-12
        for name in ("overshoot", "iae", "ise", "peak_w", "steady_state_error"):
            assert getattr(via_plant.metrics, name) == pytest.approx(
                getattr(paper.metrics, name), rel=1e-9, abs=1e-12)
        assert via_plant.metrics.settling_time == paper.metrics.settling_time
    rng = np.random.default_rng(2)
    kp, ki, kd = rng.uniform(0, 30, 100), rng.uniform(0, 40, 100), rng.uniform(0, 6, 100)
    many = simulate_many(kp, ki, kd, plant=control.tf([0.05], [1.0, 0.0]), **PAPER_LIKE)
    paper = simulate_many(kp, ki, kd)
    assert np.array_equal(many.diverged, paper.diverged) and not paper.diverged.all()
    for name, values in paper.metrics.items():
        ok = ~paper.diverged
        np.testing.assert_allclose(many.metrics[name][ok], values[ok], rtol=1e-9, atol=1e-12,
                                   equal_nan=True, err_msg=name)
    # the same as a state space given by matrices, wheel radius in C instead of B
    ss = control.ss([[0.0]], [[1.0]], [[0.05]], [[0.0]])
    assert _rel_err(simulate(10.8, 17.7, 3.2, plant=ss, **PAPER_LIKE).x,
                    paper_loop(10.8, 17.7, 3.2)) <= 1e-12


@pytest.mark.parametrize("r", [0.05, 0.08])
def test_robot_plant_is_the_default_path_bit_for_bit(r):
    default = dict() if r == 0.05 else dict(r=r)
    forms = [Plant.robot(r), {"robot": {"r": r}}]
    if r == 0.05:
        forms += [{"robot": {}}, {"robot": None}]
    rng = np.random.default_rng(4)
    kp, ki, kd = rng.uniform(0, 30, 150), rng.uniform(0, 40, 150), rng.uniform(0, 6, 150)
    base = simulate_many(kp, ki, kd, **default)
    base_one = simulate(10.8, 17.7, 3.2, **default)
    for form in forms:
        one = simulate(10.8, 17.7, 3.2, plant=form)
        assert one.settings.plant is None and one.settings == base_one.settings
        assert np.array_equal(one.x, base_one.x) and np.array_equal(one.w, base_one.w)
        many = simulate_many(kp, ki, kd, plant=form)
        for name, values in base.metrics.items():
            assert np.array_equal(many.metrics[name], values, equal_nan=True), name
        assert np.array_equal(many.diverged, base.diverged)


# ----------------------------------------------------------------------------
# 3. exact stability against eigenvalues of closed-loop matrices built here


def _plant_chain(case, dt_kin, h=H, motor_tau=0.0):
    """What the command passes through, as one discrete system at the controller rate:
    the motor lag ``beta z/(z - (1 - beta))``, the delay ``z^-d`` and the sampled plant.

    ``(A, B, C)`` of ``x_{k+1} = A x_k + B w_k`` with the controller seeing ``-C x_k``
    at step k (strictly proper: the plant moves after the command)."""
    ad, bd, c, delay = case.sampled(dt_kin)
    sys = control.ss(ad, bd[:, None], c[None, :], 0.0, h)
    if delay:
        sys = control.series(control.ss(control.tf([1.0], [1.0] + [0.0] * delay, h)), sys)
    if motor_tau > 0:
        beta = 1.0 - math.exp(-dt_kin / motor_tau)
        sys = control.series(control.ss(control.tf([beta, 0.0], [1.0, beta - 1.0], h)), sys)
    assert np.all(sys.D == 0)
    return np.asarray(sys.A), np.asarray(sys.B).ravel(), np.asarray(sys.C).ravel()


def _controller_terms(integral, derivative, h=H, derivative_filter=0.0):
    """The transfer functions of the time-invariant rules (``tuner.numerics``'s definitions):
    the integral ``I(z)`` and the (filtered) derivative ``F(z) D(z)``, both with dt = h."""
    if integral == "trapezoid":  # S_m = S_{m-1} + h/2 (e_m + e_{m-1})
        i_tf = control.tf([h / 2, h / 2], [1.0, -1.0], h)
    else:  # rectangle: S_m = S_{m-1} + h e_{m-1}
        assert integral == "rectangle"
        i_tf = control.tf([h], [1.0, -1.0], h)
    if derivative == "backward3":  # (3 e_m - 4 e_{m-1} + e_{m-2}) / 2h
        d_tf = control.tf([1.5 / h, -2.0 / h, 0.5 / h], [1.0, 0.0, 0.0], h)
    else:  # (e_m - e_{m-1}) / h
        d_tf = control.tf([1.0 / h, -1.0 / h], [1.0, 0.0], h)
    if derivative_filter > 0:  # Df_m = Df_{m-1} + alpha (D_m - Df_{m-1})
        alpha = h / (derivative_filter + h)
        d_tf = d_tf * control.tf([alpha, 0.0], [1.0, alpha - 1.0], h)
    return i_tf, d_tf


@functools.lru_cache(maxsize=None)
def _lti_closed_loop(case, dt_kin, integral, derivative, derivative_filter=0.0, motor_tau=0.0,
                     with_integral=True):
    """Affine parts ``(A0, Akp, Aki, Akd)`` of the closed-loop matrix for a constant reference.

    The controller ``kp + ki I(z) + kd F(z) D(z)`` is the parallel connection of the
    realisations of its terms (no cancellation: every term keeps its states); without
    ``with_integral`` the integral term and its state are left out (``ki == 0``)."""
    ap, bp, cp = _plant_chain(case, dt_kin, motor_tau=motor_tau)
    i_tf, d_tf = _controller_terms(integral, derivative, derivative_filter=derivative_filter)
    terms = [control.ss(i_tf)] if with_integral else []
    terms.append(control.ss(d_tf))
    blocks = [np.asarray(t.A) for t in terms]
    nc, npl = sum(b.shape[0] for b in blocks), ap.shape[0]
    ac = scipy.linalg.block_diag(*blocks)
    bc = np.concatenate([np.asarray(t.B).ravel() for t in terms])
    cc_rows, dc = [], []
    offset = 0
    for t in terms:  # each term's output row and feedthrough, placed at its states
        row = np.zeros(nc)
        row[offset:offset + t.nstates] = np.asarray(t.C).ravel()
        offset += t.nstates
        cc_rows.append(row)
        dc.append(float(np.asarray(t.D)[0, 0]))
    # per gain: (output row of the controller, its feedthrough)
    gains = [(np.zeros(nc), 1.0)]  # kp
    gains += [(cc_rows[0], dc[0])] if with_integral else [(np.zeros(nc), 0.0)]  # ki
    gains += [(cc_rows[-1], dc[-1])]  # kd
    parts = np.zeros((4, nc + npl, nc + npl))
    # x_c' = Ac x_c + Bc e,  x_p' = Ap x_p + Bp (Cc x_c + Dc e),  e = -Cp x_p
    parts[0, :nc, :nc] = ac
    parts[0, :nc, nc:] = -np.outer(bc, cp)
    parts[0, nc:, nc:] = ap
    for g, (cc, dcg) in enumerate(gains, start=1):
        parts[g, nc:, :nc] = np.outer(bp, cc)
        parts[g, nc:, nc:] = -dcg * np.outer(bp, cp)
    return parts


@functools.lru_cache(maxsize=None)
def _simpson_steps(case, dt_kin, derivative, derivative_filter=0.0, motor_tau=0.0,
                   with_integral=True, h=H):
    """Affine parts of the one-step matrices of an odd and an even step (m >= 3) of the
    Simpson loop, state ``(x_p, e_{m-1}, e_{m-2}[, S_{m-1}][, Df_{m-1}])``."""
    ap, bp, cp = _plant_chain(case, dt_kin, motor_tau=motor_tau)
    npl = ap.shape[0]
    names = ["e1", "e2"] + (["S"] if with_integral else []) + (["Df"] if derivative_filter else [])
    n = npl + len(names)
    pos = {name: npl + i for i, name in enumerate(names)}

    def unit(name):
        v = np.zeros(n)
        v[pos[name]] = 1.0
        return v

    e = np.zeros(n)
    e[:npl] = -cp  # e_m from the state before step m
    out = []
    for odd in (True, False):
        s_old = unit("S") if with_integral else np.zeros(n)
        if odd:  # close a Simpson panel over (e_{m-2}, e_{m-1}, e_m)
            s_new = s_old + h / 3 * (unit("e2") + 4 * unit("e1") + e)
            integ = s_new
        else:  # the Simpson prefix plus a trapezoid on the last interval
            s_new = s_old
            integ = s_old + h / 2 * (unit("e1") + e)
        if derivative == "backward3":
            deriv = (3 * e - 4 * unit("e1") + unit("e2")) / (2 * h)
        else:
            deriv = (e - unit("e1")) / h
        if derivative_filter:
            alpha = h / (derivative_filter + h)
            deriv = unit("Df") + alpha * (deriv - unit("Df"))
        parts = np.zeros((4, n, n))
        parts[0, :npl, :npl] = ap
        for g, term in enumerate((e, integ, deriv), start=1):  # u = kp e + ki I + kd Df
            parts[g, :npl] = np.outer(bp, term)
        parts[0, pos["e1"]] = e
        parts[0, pos["e2"]] = unit("e1")
        if with_integral:
            parts[0, pos["S"]] = s_new
        if derivative_filter:
            parts[0, pos["Df"]] = deriv
        out.append(parts)
    return out


def _affine(parts, kp, ki, kd):
    kp, ki, kd = (np.asarray(v, dtype=float)[..., None, None] for v in (kp, ki, kd))
    return parts[0] + kp * parts[1] + ki * parts[2] + kd * parts[3]


def _closed_loop(case, kp, ki, kd, *, dt_kin=0.02, integral="simpson-paper",
                 derivative="backward3", derivative_filter=0.0, motor_tau=0.0):
    """Our closed-loop matrices per point: the one-step matrix of a time-invariant loop,
    the product of the two one-step matrices for Simpson.

    Returns the points' shape and ``(selection, matrices)`` pairs: at ``ki == 0`` the
    integral state is left out (its eigenvalue 1 is not the loop's), so those points
    have matrices of their own size."""
    kp, ki, kd = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, dtype=float))
                                       for v in (kp, ki, kd)))
    out = []
    for with_integral in (True, False):
        sel = (ki != 0) if with_integral else (ki == 0)
        if not np.any(sel):
            continue
        opts = dict(derivative_filter=derivative_filter, motor_tau=motor_tau,
                    with_integral=with_integral)
        if integral.startswith("simpson"):
            odd, even = _simpson_steps(case, dt_kin, derivative, **opts)
            m = (_affine(even, kp[sel], ki[sel], kd[sel])
                 @ _affine(odd, kp[sel], ki[sel], kd[sel]))
        else:
            m = _affine(_lti_closed_loop(case, dt_kin, integral, derivative, **opts),
                        kp[sel], ki[sel], kd[sel])
        out.append((sel, m))
    return kp.shape, out


def _our_radius(case, kp, ki, kd, **settings):
    """Spectral radius per point (arrays) from numpy eigenvalues of our matrices."""
    shape, parts = _closed_loop(case, kp, ki, kd, **settings)
    rho = np.empty(shape)
    for sel, m in parts:
        rho[sel] = np.abs(np.linalg.eigvals(m)).max(axis=-1)
    return rho


# (case, settings, upper ends of the kp, ki, kd ranges): about a fifth to four fifths of
# each range is stable
STABILITY_CASES = [
    (FIRST, dict(dt_kin=H, integral="trapezoid", derivative="backward2"), (60.0, 60.0, 0.2)),
    (FIRST, dict(dt_kin=0.02, integral="simpson-paper"), (40.0, 60.0, 0.1)),
    (DAMPED, dict(dt_kin=H, integral="trapezoid", derivative_filter=0.05), (40.0, 40.0, 4.0)),
    (DAMPED, dict(dt_kin=0.02, integral="simpson"), (100.0, 100.0, 20.0)),
    (THIRD, dict(dt_kin=0.02, integral="rectangle", motor_tau=0.1), (20.0, 10.0, 20.0)),
    (INTEGRATOR, dict(dt_kin=H, integral="simpson", derivative_filter=0.02), (150.0, 100.0, 5.0)),
    (UNSTABLE, dict(dt_kin=H, integral="trapezoid"), (20.0, 20.0, 1.0)),
    (UNSTABLE, dict(dt_kin=0.02, integral="simpson-paper", derivative="backward2"),
     (20.0, 20.0, 1.0)),
    (DISCRETE, dict(integral="rectangle", derivative="backward2", motor_tau=0.05),
     (40.0, 40.0, 2.0)),
    (MOTOR, dict(dt_kin=H, integral="trapezoid", motor_tau=0.05), (80.0, 50.0, 3.0)),
    (MOTOR_MAPPING, dict(dt_kin=H, integral="simpson-paper", derivative_filter=0.05),
     (80.0, 50.0, 3.0)),
    (ROBOT_DELAY, dict(), (200.0, 200.0, 20.0)),
]
_STAB_IDS = [f"{c.name}-{s.get('integral', 'simpson-paper')}-{i}"
             for i, (c, s, _) in enumerate(STABILITY_CASES)]


@pytest.mark.parametrize("case,settings,ranges", STABILITY_CASES, ids=_STAB_IDS)
def test_exact_stability_against_our_eigenvalues(case, settings, ranges):
    rng = np.random.default_rng(11)
    n = 4000
    kp, ki, kd = (rng.uniform(0.0, top, n) for top in ranges)
    ki[:100] = 0.0  # the integral state's eigenvalue 1 is left out at ki == 0
    ours = _our_radius(case, kp, ki, kd, **settings)
    theirs = spectral_radius(kp, ki, kd, plant=case.given, **settings)
    np.testing.assert_allclose(theirs, ours, rtol=1e-10, atol=0)
    stable = ours < 1.0
    assert 0.1 < stable.mean() < 0.9
    clear = np.abs(ours - 1.0) > 1e-6
    assert clear.mean() > 0.99
    verdict = is_stable(kp, ki, kd, plant=case.given, **settings)
    assert np.array_equal(verdict[clear], stable[clear])
    # scalar gains take the same path
    assert spectral_radius(float(kp[0]), float(ki[0]), float(kd[0]), plant=case.given,
                           **settings) == pytest.approx(ours[0], rel=1e-10)


def test_without_gains_the_radius_is_the_plants():
    """No feedback: the radius is the sampled plant's own (an unstable plant stays so)."""
    for case, dt_kin in ((FIRST, 0.02), (UNSTABLE, H), (DAMPED, H)):
        expected = np.abs(np.linalg.eigvals(case.sampled(dt_kin)[0])).max()
        rho = spectral_radius(0.0, 0.0, 0.0, plant=case.given, dt_kin=dt_kin, integral="trapezoid")
        assert rho == pytest.approx(expected, rel=1e-12)


# ----------------------------------------------------------------------------
# 4. margins against python-control on the discrete loop built here


def _loop(case, kp, ki, kd, dt_kin=0.02, integral="trapezoid", derivative="backward3",
          derivative_filter=0.0, motor_tau=0.0):
    """``L(z) = C(z) P(z)`` with dt = h, as a state space (controller terms in parallel)."""
    ap, bp, cp = _plant_chain(case, dt_kin, motor_tau=motor_tau)
    plant = control.ss(ap, bp[:, None], cp[None, :], 0.0, H)
    i_tf, d_tf = _controller_terms(integral, derivative, derivative_filter=derivative_filter)
    ctrl = control.parallel(control.ss(control.tf([kp], [1.0], H)), control.ss(ki * i_tf),
                            control.ss(kd * d_tf))
    return control.series(ctrl, plant)


def _python_control_margins(loop):
    """python-control's margins of the loop by its interpolating 'frd' method.

    Not its 'poly' method: for discrete systems that finds the crossings as roots of
    polynomials in z of twice the loop's order, numerically unreliable (python-control
    itself falls back to 'frd' when it suspects so; on the cases below it misses the
    gain crossover of three loops and reports -14.6 degrees at 1.77 rad/s for
    pidtune's design, whose crossover is at 0.52 rad/s). And not from the loop as a
    transfer function either: its polynomial coefficients lose the response near
    z = 1 (a plant with an integrator gives spurious crossings below 1e-4 rad/s).
    So python-control gets the loop's frequency response, evaluated from the state
    space, on a grid up to (not including) the Nyquist frequency: the same 'frd'
    method that ``stability_margins(L, method="frd")`` applies to a system.
    """
    omega = np.logspace(-3.0, np.log10(np.pi / H), 4001)[:-1]
    return control.stability_margins(control.frd(loop, omega), returnall=True)


def _response(loop, omega):
    """``L(e^{j omega h})`` of a state-space loop, by solving ``(zI - A) x = B``."""
    a, b, c, d = (np.asarray(m) for m in (loop.A, loop.B, loop.C, loop.D))
    z = np.exp(1j * np.asarray(omega, dtype=float) * H)
    x = np.linalg.solve(z[:, None, None] * np.eye(a.shape[0]) - a,
                        np.broadcast_to(b.astype(complex), (z.shape[0],) + b.shape))
    return (c @ x)[:, 0, 0] + d[0, 0]


def _peak(loop, f):
    """``max f(L)`` over (0, pi/h]: a dense grid from 1e-6 rad/s to the Nyquist frequency
    (included), refined by a bounded scalar search around the best grid point."""
    omega = np.logspace(-6.0, np.log10(np.pi / H), 20001)
    values = f(_response(loop, omega))
    i = int(np.argmax(values))
    lo, hi = omega[max(i - 1, 0)], omega[min(i + 1, omega.shape[0] - 1)]
    best = scipy.optimize.minimize_scalar(lambda w: -f(_response(loop, [w]))[0], bounds=(lo, hi),
                                          method="bounded", options={"xatol": 1e-12 * hi})
    return max(values[i], -best.fun)


def _gain_margin_by_eigenvalues(case, gains, settings, top=2000.0):
    """The smallest factor kappa > 1 on all three gains at which the closed loop has a pole
    on the unit circle (scan our spectral radius, then bisect), and that pole's
    frequency (rad/s)."""
    def radius(k):
        return _our_radius(case, *(np.asarray(k) * g for g in gains), **settings)

    kappa = np.geomspace(1.0, top, 3001)
    rho = radius(kappa)
    assert rho[0] < 1.0  # the loop is stable at the given gains
    first = np.flatnonzero(rho >= 1.0)
    if not first.size:
        return math.inf, math.nan
    lo, hi = kappa[first[0] - 1], kappa[first[0]]
    while hi - lo > 1e-14 * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if radius(mid)[0] < 1.0 else (lo, mid)
    kappa = 0.5 * (lo + hi)
    _, [(_, m)] = _closed_loop(case, *(kappa * g for g in gains), **settings)
    lam = np.linalg.eigvals(m[0])
    return kappa, abs(np.angle(lam[np.argmax(np.abs(lam))])) / H


# |T| peaks in the limit w -> 0 for these two (see test_mt_is_the_peak_over_the_whole_circle)
_THIRD_LAG = (THIRD, (1.0, 0.5, 0.5), dict(dt_kin=0.02, integral="rectangle", motor_tau=0.1))
_DISCRETE_PID = (DISCRETE, (2.0, 3.0, 0.1), dict(integral="trapezoid", derivative="backward2"))
MARGIN_CASES = [
    (FIRST, (20.0, 20.0, 0.05), dict(dt_kin=H, integral="trapezoid", derivative="backward2")),
    (FIRST, (5.0, 10.0, 0.02), dict(dt_kin=0.02, integral="trapezoid")),
    (DAMPED, (0.5, 1.0, 0.3), dict(dt_kin=H, integral="trapezoid", derivative_filter=0.05)),
    _THIRD_LAG,
    # MATLAB pidtune's PI design for 1/(s+1)^3 (60 degrees phase margin in continuous time)
    (THIRD, (1.14, 0.454, 0.0), dict(dt_kin=H, integral="trapezoid")),
    (UNSTABLE, (3.0, 1.0, 0.2), dict(dt_kin=H, integral="trapezoid")),
    (MOTOR, (1.0, 0.2, 0.1), dict(dt_kin=H, integral="trapezoid", motor_tau=0.05)),
    (INTEGRATOR, (2.0, 0.5, 0.2), dict(dt_kin=H, integral="rectangle", derivative_filter=0.02)),
    _DISCRETE_PID,
    (ROBOT_DELAY, (10.8, 17.7, 3.2), dict(integral="trapezoid")),
]


@pytest.mark.parametrize("case,gains,settings", MARGIN_CASES,
                         ids=[f"{c.name}-{i}" for i, (c, _, _) in enumerate(MARGIN_CASES)])
def test_margins_against_python_control(case, gains, settings):
    m = margins(*gains, plant=case.given, **settings)
    loop = _loop(case, *gains, **settings)
    gm, pm, sm, wpc, wgc, wms = _python_control_margins(loop)
    # phase margin: python-control's choice among the gain crossovers, smallest |pm|
    i = int(np.argmin(np.abs(pm)))
    assert m.phase_margin == pytest.approx(pm[i], rel=1e-6, abs=1e-6)
    assert m.crossover_frequency == pytest.approx(wgc[i], rel=1e-6)
    # Ms: the peak over (0, pi/h]; python-control's sm are the local minima of |1 + L|
    # inside its grid, so 1/min(sm) is Ms unless the peak is at the Nyquist frequency
    assert m.ms == pytest.approx(_peak(loop, lambda v: 1.0 / np.abs(1.0 + v)), rel=1e-9)
    if m.ms_frequency < 0.999 * np.pi / H:
        assert m.ms == pytest.approx(1.0 / np.min(sm), rel=1e-6)
        assert m.ms_frequency == pytest.approx(wms[np.argmin(sm)], rel=1e-4)
    else:
        assert len(sm) == 0 or m.ms > 1.0 / np.min(sm)
    # gain margin: tuner's includes the phase crossover at the Nyquist frequency, which
    # python-control's grid leaves out: checked against the closed loop's poles instead
    kappa, w180 = _gain_margin_by_eigenvalues(case, gains, settings)
    assert m.gain_margin == pytest.approx(kappa, rel=1e-8)
    assert m.phase_crossover_frequency == pytest.approx(w180, rel=1e-6)
    inside = gm[(gm > 1.0) & (wpc < 0.999 * np.pi / H)]
    if m.phase_crossover_frequency < 0.999 * np.pi / H:
        assert m.gain_margin == pytest.approx(inside.min(), rel=1e-6)
    else:
        assert inside.size == 0 or m.gain_margin < inside.min()


def test_margins_refuse_period_two_rules():
    for rule in ("simpson-paper", "simpson"):
        with pytest.raises(ValueError, match="integral") as info:
            margins(1.0, 1.0, 0.1, plant=FIRST.given, integral=rule)
        assert "trapezoid" in str(info.value) and "\n" not in str(info.value)


# Where the loop has integral action (here: an integrator in the controller or the
# plant), |T| -> 1 as the frequency -> 0, so Mt >= 1 always: the grid reaches down
# to 1e-9*pi/h for that limit (it once started at 1e-4*pi/h and reported 0.99716 for
# 1/(s+1)^3 with rectangle rule and motor lag, gains (1, 0.5, 0.5)).
_MT_CASES = [pytest.param(*c) for c in MARGIN_CASES]


@pytest.mark.parametrize("case,gains,settings", _MT_CASES,
                         ids=[f"{c.name}-{i}" for i, (c, _, _) in enumerate(MARGIN_CASES)])
def test_mt_is_the_peak_over_the_whole_circle(case, gains, settings):
    m = margins(*gains, plant=case.given, **settings)
    loop = _loop(case, *gains, **settings)
    mt = _peak(loop, lambda v: np.abs(v) / np.abs(1.0 + v))
    assert m.mt == pytest.approx(mt, rel=1e-9)
    assert m.mt >= 1.0 - 1e-9  # |T(1)| = 1: every loop here has integral action


# ----------------------------------------------------------------------------
# 5. stability boundaries against bisection on our eigenvalues


def _our_crossings(case, axis, lo, hi, fixed, settings, samples=4001):
    """Every gain in (lo, hi) along ``axis`` where our spectral radius crosses 1."""
    def radius(x):
        g = {axis: np.asarray(x, dtype=float), **fixed}
        return _our_radius(case, g["kp"], g["ki"], g["kd"], **settings)

    xs = np.linspace(lo, hi, samples)
    above = radius(xs) >= 1.0
    out = []
    for i in np.flatnonzero(above[:-1] != above[1:]):
        a, b = xs[i], xs[i + 1]
        side = above[i]
        while b - a > 1e-13 * max(1.0, abs(b)):
            mid = 0.5 * (a + b)
            if (radius([mid])[0] >= 1.0) == side:
                a = mid
            else:
                b = mid
        out.append(0.5 * (a + b))
    return out


BOUNDARY_CASES = [
    (FIRST, "kp", (0.0, 100.0), dict(ki=5.0, kd=0.02),
     dict(dt_kin=H, integral="trapezoid", derivative="backward2")),
    (DAMPED, "kd", (0.0, 20.0), dict(kp=2.0, ki=1.0), dict(dt_kin=0.02, integral="simpson")),
    (UNSTABLE, "kp", (0.0, 40.0), dict(ki=1.0, kd=0.2), dict(dt_kin=H, integral="trapezoid")),
    (INTEGRATOR, "kp", (0.0, 100.0), dict(ki=0.0, kd=0.1),
     dict(dt_kin=H, integral="rectangle", derivative_filter=0.02)),
    (THIRD, "kp", (0.0, 30.0), dict(ki=0.5, kd=0.5),
     dict(dt_kin=0.02, integral="rectangle", motor_tau=0.1)),
    (MOTOR_MAPPING, "kd", (0.0, 5.0), dict(kp=20.0, ki=5.0),
     dict(dt_kin=H, integral="simpson-paper", derivative_filter=0.05)),
    (ROBOT_DELAY, "kd", (0.0, 10.0), dict(kp=10.8, ki=17.7), dict()),
]


@pytest.mark.parametrize("case,axis,span,fixed,settings", BOUNDARY_CASES,
                         ids=[f"{c.name}-{a}" for c, a, _, _, _ in BOUNDARY_CASES])
def test_boundary_against_bisection_on_our_eigenvalues(case, axis, span, fixed, settings):
    b = boundary(axis, *span, plant=case.given, **fixed, **settings)
    ours = _our_crossings(case, axis, *span, fixed, settings)
    assert ours, "the case must cross the boundary"
    assert len(b.crossings) == len(ours)
    np.testing.assert_allclose(b.crossings, ours, rtol=1e-9, atol=1e-12)
    for lo, hi in b.intervals:  # the stable pieces are stable by our eigenvalues
        g = {axis: 0.5 * (lo + hi), **fixed}
        assert _our_radius(case, g["kp"], g["ki"], g["kd"], **settings)[0] < 1.0


# ----------------------------------------------------------------------------
# 6. plant forms, round trips and bad input


def _response_at(plant, s):
    """The plant's transfer function at the complex points ``s`` (z for a discrete one)."""
    return np.array([complex(plant.to_control()(v)) for v in s])


_POINTS = np.array([0.3j, 1.0 + 2.0j, -0.2 + 5.0j, 40.0j])
_Z_POINTS = np.exp(np.array([0.01j, 0.3j, 2.0j, 3.0j]))


def test_tf_form():
    p = Plant.from_config({"tf": {"num": [2.0, 1.0], "den": [1.0, 3.0, 2.0]}})
    assert p.order == 2 and p.continuous and p.delay == 0 and not p.is_robot
    expected = np.polyval([2.0, 1.0], _POINTS) / np.polyval([1.0, 3.0, 2.0], _POINTS)
    np.testing.assert_allclose(_response_at(p, _POINTS), expected, rtol=1e-12)
    # leading zeros of the numerator do not count towards its degree
    q = Plant.from_config({"tf": {"num": [0, 0, 1], "den": [1, 1]}})
    np.testing.assert_allclose(_response_at(q, _POINTS), 1.0 / (_POINTS + 1.0), rtol=1e-12)


def test_zpk_form_with_complex_pairs():
    p = Plant.from_config({"zpk": {"zeros": [-3.0], "poles": [-1.0, [-0.5, 2.0], [-0.5, -2.0]],
                                   "gain": 4.0}})
    assert p.order == 3
    s = _POINTS
    expected = 4.0 * (s + 3.0) / ((s + 1.0) * (s - (-0.5 + 2j)) * (s - (-0.5 - 2j)))
    np.testing.assert_allclose(_response_at(p, s), expected, rtol=1e-12)
    # no zeros: the key may be left out
    q = Plant.from_config({"zpk": {"poles": [-2], "gain": 3}})
    np.testing.assert_allclose(_response_at(q, s), 3.0 / (s + 2.0), rtol=1e-12)


@pytest.mark.parametrize("b", [[0.0, 10.0], [[0.0], [10.0]], [[0.0, 10.0]]],
                         ids=["flat", "column", "row"])
@pytest.mark.parametrize("c", [[1.0, 0.0], [[1.0, 0.0]], [[1.0], [0.0]]],
                         ids=["flat", "row", "column"])
@pytest.mark.parametrize("d", [None, 0, [[0.0]]], ids=["no D", "D 0", "D [[0]]"])
def test_ss_form_rows_and_columns(b, c, d):
    body = {"A": [[0.0, 1.0], [0.0, -5.0]], "B": b, "C": c}
    if d is not None:
        body["D"] = d
    p = Plant.from_config({"ss": body})
    assert p.a == ((0.0, 1.0), (0.0, -5.0)) and p.b == (0.0, 10.0) and p.c == (1.0, 0.0)
    assert p.d == 0.0 and p.continuous
    s = _POINTS
    np.testing.assert_allclose(_response_at(p, s), 10.0 / (s * (s + 5.0)), rtol=1e-12)
    assert p == Plant.from_control(MOTOR.given)


def test_robot_delay_and_dt_forms():
    for mapping in ({"robot": {"r": 0.05}}, {"robot": {}}, {"robot": None}):
        p = Plant.from_config(mapping)
        assert p.is_robot and p.robot_r == 0.05 and p.delay == 0 and p == Plant.robot()
        np.testing.assert_allclose(_response_at(p, _POINTS), 0.05 / _POINTS, rtol=1e-12)
    p = Plant.from_config({"robot": {"r": 0.1}, "delay": 0.04})
    assert p.robot_r == 0.1 and p.delay == 0.04 and p == Plant.robot(0.1, delay=0.04)
    p = Plant.from_config({"tf": {"num": [1], "den": [1, 1]}, "delay": 0.1})
    assert p.delay == 0.1 and p == Plant.from_control(control.tf([1], [1, 1]), delay=0.1)
    p = Plant.from_config({"tf": {"num": _DISCRETE_NUM, "den": _DISCRETE_DEN}, "dt": 0.02})
    assert p.dt == 0.02 and not p.continuous
    z = _Z_POINTS
    np.testing.assert_allclose(_response_at(p, z), np.polyval(_DISCRETE_NUM, z)
                               / np.polyval(_DISCRETE_DEN, z), rtol=1e-12)
    assert p == Plant.from_control(DISCRETE.given)


_FORMS = [
    {"tf": {"num": [2.0, 1.0], "den": [1.0, 3.0, 2.0]}},
    {"tf": {"num": [1], "den": [1, 1]}, "delay": 0.1},
    {"tf": {"num": _DISCRETE_NUM, "den": _DISCRETE_DEN}, "dt": 0.02, "delay": 0.04},
    {"zpk": {"zeros": [-3.0], "poles": [-1.0, [-0.5, 2.0], [-0.5, -2.0]], "gain": 4.0}},
    {"ss": {"A": [[0.0, 1.0], [0.0, -5.0]], "B": [[0.0], [10.0]], "C": [[1.0, 0.0]], "D": 0}},
    {"robot": {"r": 0.08}, "delay": 0.02},
    {"robot": {}},
]


@pytest.mark.parametrize("mapping", _FORMS)
def test_to_config_round_trip(mapping):
    p = Plant.from_config(mapping)
    config = p.to_config()
    again = Plant.from_config(yaml.safe_load(yaml.safe_dump(config)))
    assert again == p
    assert again.to_config() == config


@pytest.mark.parametrize("sys", [MOTOR.given, DISCRETE.given,
                                 control.tf([1.0], [1.0, 3.0, 3.0, 1.0])])
def test_from_control_round_trip(sys):
    for delay in (0.0, 0.04):
        p = Plant.from_control(sys, delay=delay)
        assert Plant.from_config(yaml.safe_load(yaml.safe_dump(p.to_config()))) == p
        # a plant made from its matrices (no source mapping) round-trips as well
        bare = Plant(a=p.a, b=p.b, c=p.c, dt=p.dt, delay=p.delay)
        assert bare == p and Plant.from_config(bare.to_config()) == p


NAN = float("nan")
_TF = {"num": [1.0], "den": [1.0, 1.0]}
# (mapping, the key its message must name)
BAD_PLANTS = [
    ({"tf": {"num": ["a"], "den": [1.0, 1.0]}}, "tf.num"),
    ({"tf": {"num": [1.0], "den": [1.0, "x"]}}, "tf.den"),
    ({"tf": {"num": [1.0], "den": []}}, "tf.den"),
    ({"tf": {"num": [1.0]}}, "tf.den"),
    ({"tf": {"num": [1.0, 0.0, 0.0], "den": [1.0, 1.0]}}, "tf"),  # improper
    ({"tf": {"num": [1.0, 0.0], "den": [1.0, 1.0]}}, "tf"),  # proper, not strictly
    ({"tf": {"num": [NAN], "den": [1.0, 1.0]}}, "tf.num"),
    ({"tf": {"num": [1.0], "den": [1.0, float("inf")]}}, "tf.den"),
    ({"tf": _TF, "delay": NAN}, "delay"),
    ({"tf": _TF, "delay": -0.1}, "delay"),
    ({"tf": _TF, "dt": NAN}, "dt"),
    ({"tf": _TF, "dt": "0.02"}, "dt"),
    ({"tf": _TF, "foo": 1}, "foo"),
    ({"tf": {**_TF, "extra": 1}}, "tf.extra"),
    ({"tf": _TF, "zpk": {"poles": [-1], "gain": 1}}, "plant"),
    ({}, "plant"),
    ({"zpk": {"poles": [[-1.0, 2.0]], "gain": 1.0}}, "zpk.poles"),  # no conjugate
    ({"zpk": {"poles": [[-1.0, NAN], [-1.0, 2.0]], "gain": 1.0}}, "zpk.poles"),
    ({"zpk": {"poles": [-1.0], "gain": 0.0}}, "zpk.gain"),
    ({"zpk": {"zeros": [-1.0], "poles": [-2.0], "gain": 1.0}}, "zpk"),
    ({"zpk": {"poles": [-1.0], "gain": 1.0, "k": 2}}, "zpk.k"),
    ({"ss": {"A": [[-1.0]], "B": [1.0], "C": [1.0], "D": 0.5}}, "ss.D"),
    ({"ss": {"A": [[NAN]], "B": [1.0], "C": [1.0]}}, "ss.A"),
    ({"ss": {"A": [[-1.0, 0.0]], "B": [1.0], "C": [1.0]}}, "ss.A"),
    ({"ss": {"A": [[-1.0]], "B": [1.0, 2.0], "C": [1.0]}}, "ss.B"),
    ({"ss": {"A": [[-1.0]], "B": [1.0], "C": ["c"]}}, "ss.C"),
    ({"robot": {"r": -0.05}}, "robot.r"),
    ({"robot": {"radius": 0.05}}, "robot.radius"),
    ({"robot": {}, "dt": 0.02}, "dt"),
]


@pytest.mark.parametrize("mapping,key", BAD_PLANTS, ids=[k for _, k in BAD_PLANTS])
def test_bad_plant_names_the_key(mapping, key):
    with pytest.raises(ValueError) as info:
        Plant.from_config(mapping)
    msg = str(info.value)
    assert msg.startswith((f"{key}:", f"{key}[")), msg
    assert "\n" not in msg
    # the same through a setting, prefixed with where it was given
    with pytest.raises(ValueError) as info:
        simulate(1.0, 1.0, 0.0, plant=mapping, dt_kin=H, integral="trapezoid")
    where = "plant" if key == "plant" else f"plant.{key}"
    assert str(info.value).startswith((f"{where}:", f"{where}[")), str(info.value)


# (plant, settings, key): plants that parse but do not fit the loop they are put in
BAD_IN_LOOP = [
    ({"tf": _TF, "delay": 0.015}, dict(dt_kin=H), "delay"),  # not a whole number of steps
    ({"tf": _TF, "delay": 0.03}, dict(dt_kin=0.02), "delay"),
    ({"tf": {"num": _DISCRETE_NUM, "den": _DISCRETE_DEN}, "dt": 0.05}, dict(dt_kin=0.02), "dt"),
    (control.tf(_DISCRETE_NUM, _DISCRETE_DEN, dt=0.02), dict(dt_kin=H), "dt"),
    (control.tf([1.0, 0.0], [1.0, 1.0]), dict(), "D"),  # D != 0
    (control.tf([1.0], [1.0]), dict(), "plant"),  # a static gain has no states
    (control.tf([1.0], np.poly(-np.arange(1.0, 10.0))), dict(), "plant"),  # 9 states
    (control.tf([[[1.0]], [[1.0]]], [[[1.0, 1.0]], [[1.0, 2.0]]]), dict(), "plant"),  # MIMO
    ("1/(s+1)", dict(), "plant"),
    ({"tf": _TF}, dict(x0=0.5), "x0"),  # other plants start at rest
    ({"tf": _TF}, dict(r=0.1), "r"),  # the wheel radius is the robot's
    ({"robot": {"r": 0.1}}, dict(r=0.2), "r"),
]


@pytest.mark.parametrize("plant,settings,key", BAD_IN_LOOP,
                         ids=[f"{k}-{i}" for i, (_, _, k) in enumerate(BAD_IN_LOOP)])
def test_plant_that_does_not_fit_the_loop(plant, settings, key):
    for call in (lambda: simulate(1.0, 1.0, 0.0, plant=plant, **settings),
                 lambda: is_stable(1.0, 1.0, 0.0, plant=plant, **settings)):
        with pytest.raises(ValueError) as info:
            call()
        msg = str(info.value)
        assert f"{key}:" in msg or f"{key}." in msg, msg
        assert "\n" not in msg


# the command line: a plant file, exit 0 on a good one, 2 with one line on a bad one

_CLI_GOOD = {"tf": {"num": [2.0], "den": [0.5, 1.0]}, "delay": 0.02}
_CLI_LOOP = ["--dt-kin", "0.01", "--integral", "trapezoid", "--horizon", "10"]
# (mapping, the key the message must name): the bad plants of issue 10
_CLI_BAD = [
    ({"tf": {"num": ["a"], "den": [1.0, 1.0]}}, "tf.num"),  # non-numeric
    ({"tf": {"num": [1.0], "den": []}}, "tf.den"),  # empty denominator
    ({"tf": {"num": [1.0, 0.0, 0.0], "den": [1.0, 1.0]}}, "tf"),  # improper
    ({"ss": {"A": [[-1.0]], "B": [1.0], "C": [1.0], "D": 0.5}}, "ss.D"),  # D != 0
    ({"tf": {"num": [NAN], "den": [1.0, 1.0]}}, "tf.num"),  # NaN
    ({"tf": _TF, "delay": NAN}, "delay"),
    ({"tf": _TF, "gain": 2}, "gain"),  # unknown key
    ({"tf": _TF, "delay": 0.015}, "delay"),  # not a multiple of dt_kin = 0.01
    ({"tf": {"num": _DISCRETE_NUM, "den": _DISCRETE_DEN}, "dt": 0.02}, "dt"),  # dt_kin = 0.01
    (["not", "a", "mapping"], None),  # the message names the file
]


def _plant_file(tmp_path, mapping, name="plant.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(mapping))
    return str(path)


def _cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_simulate_and_boundary_with_a_plant(capsys, tmp_path):

    path = _plant_file(tmp_path, _CLI_GOOD)
    code, out, err = _cli(capsys, "simulate", "--plant", path, "--kp", "1", "--ki", "2",
                          "--kd", "0.05", *_CLI_LOOP, "--json")
    assert code == 0 and err == ""
    res = simulate(1.0, 2.0, 0.05, plant=_CLI_GOOD, dt_kin=H, integral="trapezoid", horizon=10.0)
    assert json.loads(out)["iae"] == pytest.approx(res.metrics.iae, rel=1e-12)
    code, out, err = _cli(capsys, "boundary", "--axis", "kp", "--ki", "2", "--kd", "0.05",
                          "--lo", "0", "--hi", "100", "--plant", path, *_CLI_LOOP, "--json")
    assert code == 0 and err == ""
    b = boundary("kp", 0.0, 100.0, ki=2.0, kd=0.05, plant=_CLI_GOOD, dt_kin=H,
                 integral="trapezoid", horizon=10.0)
    assert b.crossings and json.loads(out)["crossings"] == pytest.approx(list(b.crossings))


def test_cli_margins_with_a_plant(capsys, tmp_path):
    path = _plant_file(tmp_path, _CLI_GOOD)
    gains = ["--kp", "1", "--ki", "2", "--kd", "0.05"]
    code, out, err = _cli(capsys, "margins", *gains, "--plant", path, *_CLI_LOOP, "--json")
    assert code == 0 and err == ""
    doc = json.loads(out)
    common = dict(plant=_CLI_GOOD, dt_kin=H, integral="trapezoid", horizon=10.0)
    m = margins(1.0, 2.0, 0.05, **common)
    for key in ("gain_margin", "phase_margin", "crossover_frequency", "ms", "mt"):
        assert doc["frequency"][key] == pytest.approx(getattr(m, key), rel=1e-12), key
    assert doc["exact_gain_margin"] == pytest.approx(gain_margin(1.0, 2.0, 0.05, **common),
                                                     rel=1e-12)
    assert doc["stable"] is True and doc["spectral_radius"] < 1.0
    # the text form names the same numbers
    code, out, err = _cli(capsys, "margins", *gains, "--plant", path, *_CLI_LOOP)
    assert code == 0 and "Ms" in out and f"{m.ms:.8g}"[:6] in out
    # a period-2 rule: only the exact gain margin, and the note says why
    code, out, err = _cli(capsys, "margins", *gains, "--plant", path, "--dt-kin", "0.01",
                          "--integral", "simpson", "--json")
    doc = json.loads(out)
    assert code == 0 and doc["frequency"] is None and "period 2" in doc["note"]
    assert doc["exact_gain_margin"] == pytest.approx(
        gain_margin(1.0, 2.0, 0.05, plant=_CLI_GOOD, dt_kin=H, integral="simpson"), rel=1e-12)


def _delayed_loop_radius(kp, ki, h, delay_steps):
    """Spectral radius per step of 1/(s + 1) with a delay under a trapezoid PI, built by
    python-control from state spaces (a shift register for the delay), independently of
    tuner.stability's lifted map."""
    d = delay_steps
    shift = control.ss(np.eye(d, k=-1), np.eye(d, 1), np.eye(1, d, d - 1), 0.0, h)
    plant = control.series(shift, control.ss(control.c2d(control.tf([1], [1, 1]), h)))
    z = control.tf([1, 0], [1], h)
    pi = control.ss(kp + ki * h / 2 * (z + 1) / (z - 1))
    loop = control.feedback(control.series(pi, plant), 1)
    return float(np.max(np.abs(np.linalg.eigvals(loop.A))))


def test_cli_margins_on_an_unstable_loop_prints_only_what_is_defined(capsys, tmp_path):
    """1/(s + 1) with a 20 s delay: margins said 'unstable' and beside it a gain margin and
    a phase margin that ignore the lowest phase crossover (|L| > 1 there); issue 21's
    `--kp 200` printed a gain margin of 15000.6 and an Ms beside 'n/a (unstable)'."""
    path = _plant_file(tmp_path, {"tf": {"num": [1.0], "den": [1.0, 1.0]}, "delay": 20.0})
    loop = ["--plant", path, "--h", "0.1", "--dt-kin", "0.1", "--integral", "trapezoid"]
    gains = ["--kp", "0.5", "--ki", "0.5", "--kd", "0"]
    rho = _delayed_loop_radius(0.5, 0.5, 0.1, 200)
    assert rho > 1.0
    # what the frequency response alone says: a "gain margin" above 1 at a higher crossover
    m = margins(0.5, 0.5, 0.0, plant=Plant.from_config(yaml.safe_load(open(path))), h=0.1,
                dt_kin=0.1, integral="trapezoid")
    assert m.gain_margin > 1.0 and math.isfinite(m.phase_margin)
    code, out, err = _cli(capsys, "margins", *gains, *loop, "--json")
    doc = json.loads(out)
    assert code == 0 and err == "" and doc["stable"] is False
    assert doc["spectral_radius"] == pytest.approx(rho, rel=1e-9)
    assert doc["frequency"] is None and doc["exact_gain_margin"] is None
    assert set(doc["undefined"]) == {"exact_gain_margin", "gain_margin", "phase_margin", "ms",
                                     "mt", "crossover_frequency", "phase_crossover_frequency",
                                     "ms_frequency"}
    assert all("unstable" in why for why in doc["undefined"].values())
    code, out, _ = _cli(capsys, "margins", *gains, *loop)
    assert code == 0 and "unstable" in out
    for label in ("gain margin ", "phase margin ", "Ms ", "Mt "):
        assert not any(line.strip("│ ").startswith(label) for line in out.splitlines()), out
    assert "undefined: exact gain margin, gain margin" in out and "Ms, frequency of Ms" in out
    # issue 21: its DC motor 2/(s(0.5s + 1)) with a 20 ms delay at kp 200
    motor = {"tf": {"num": [2.0], "den": [0.5, 1.0, 0.0]}, "delay": 0.02}
    path = _plant_file(tmp_path, motor, "motor.yaml")
    code, out, _ = _cli(capsys, "margins", "--kp", "200", "--ki", "0.029", "--kd", "3.69",
                        "--plant", path, "--dt-kin", "0.01", "--integral", "trapezoid")
    assert spectral_radius(200.0, 0.029, 3.69, plant=motor, dt_kin=0.01,
                           integral="trapezoid") > 1.0
    assert code == 0 and "unstable" in out
    rows = [line.strip("│ ") for line in out.splitlines()]
    assert not any(r.startswith(("exact gain margin", "gain margin", "Ms", "Mt")) for r in rows)


def test_cli_margins_says_why_a_metric_is_undefined(capsys, tmp_path):
    # a period-2 rule: only the exact gain margin
    code, out, _ = _cli(capsys, "margins", "--kp", "10.8", "--ki", "17.7", "--kd", "3.2")
    assert code == 0 and "exact gain margin" in out
    assert "undefined: gain margin, phase crossover, phase margin, gain crossover, Ms" in out
    assert "'simpson-paper' rule alternates with period 2" in out
    # |L| < 1 everywhere: no gain crossover, so no phase margin; the rest is defined
    path = _plant_file(tmp_path, {"tf": {"num": [1.0], "den": [1.0, 1.0]}})
    code, out, _ = _cli(capsys, "margins", "--kp", "0.5", "--ki", "0", "--kd", "0", "--plant",
                        path, "--dt-kin", "0.01", "--integral", "trapezoid", "--json")
    doc = json.loads(out)
    m = margins(0.5, 0.0, 0.0, plant={"tf": {"num": [1.0], "den": [1.0, 1.0]}}, dt_kin=0.01,
                integral="trapezoid")
    assert not math.isfinite(m.phase_margin) and math.isfinite(m.ms)
    assert code == 0 and doc["undefined"]["phase_margin"] == "|L| never crosses 1"
    assert "phase_margin" not in doc["frequency"]
    assert doc["frequency"]["ms"] == pytest.approx(m.ms, rel=1e-12)


@pytest.mark.parametrize("mapping,key", _CLI_BAD,
                         ids=[f"{k}-{i}" for i, (_, k) in enumerate(_CLI_BAD)])
def test_cli_bad_plant_exits_2_with_one_line(capsys, tmp_path, mapping, key):
    path = _plant_file(tmp_path, mapping)
    csv = tmp_path / "run.csv"
    for argv in (["simulate", "--plant", path, *_CLI_LOOP, "--csv", str(csv)],
                 ["boundary", "--axis", "kd", "--kp", "1", "--ki", "1", "--plant", path,
                  *_CLI_LOOP],
                 ["margins", "--kp", "1", "--ki", "1", "--kd", "0", "--plant", path,
                  *_CLI_LOOP]):
        code, out, err = _cli(capsys, *argv)
        assert code == 2, err
        assert err.count("\n") == 1 and "Traceback" not in err
        msg = err.replace(path, "FILE")
        if key is None:
            assert "FILE" in msg
        else:
            # the file and the key, also for what only the loop's plant step refutes
            assert f"--plant FILE: {key}:" in msg or f"--plant FILE: {key}[" in msg, msg
        assert not csv.exists()  # nothing written


def test_cli_plant_file_that_cannot_be_read(capsys, tmp_path):
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text("tf: {num: [1], den: [1, 1]\n")
    for path in (str(tmp_path / "missing.yaml"), str(tmp_path), str(bad_yaml)):
        code, _, err = _cli(capsys, "simulate", "--plant", path)
        assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
        assert path in err


# ----------------------------------------------------------------------------
# 7. the simulated loop does what the exact stability says


_first = st.builds(lambda k, tau: ([k], [tau, 1.0]), st.floats(0.2, 5.0), st.floats(0.02, 2.0))
_second = st.builds(lambda k, zeta, w: ([k * w * w], [1.0, 2.0 * zeta * w, w * w]),
                    st.floats(0.2, 5.0), st.floats(0.05, 1.5), st.floats(0.5, 20.0))


@hypothesis_settings(max_examples=30, deadline=None)
@given(tf=st.one_of(_first, _second), kp=st.floats(0.0, 20.0), ki=st.floats(0.05, 10.0),
       kd=st.floats(0.0, 0.5), dt_kin=st.sampled_from([H, 2 * H]),
       integral=st.sampled_from(["simpson-paper", "simpson", "trapezoid", "rectangle"]),
       derivative=st.sampled_from(["backward3", "backward2"]), as_mapping=st.booleans())
def test_simulation_converges_as_the_exact_stability_says(tf, kp, ki, kd, dt_kin, integral,
                                                          derivative, as_mapping):
    num, den = tf
    plant = {"tf": {"num": num, "den": den}} if as_mapping else control.tf(num, den)
    loop = dict(plant=plant, dt_kin=dt_kin, integral=integral, derivative=derivative)
    rho = spectral_radius(kp, ki, kd, **loop)
    assume(abs(rho - 1.0) > 1e-3)
    stable = is_stable(kp, ki, kd, **loop)
    assert stable == (rho < 1.0)
    event("stable" if stable else "unstable")
    # long enough for the slowest mode to change by a factor e^30
    period = 2 if integral.startswith("simpson") else 1
    steps = min(60_000, max(2_000, math.ceil(30.0 * period / abs(math.log(rho)))))
    e = np.abs(simulate(kp, ki, kd, horizon=steps * H, **loop).e)
    head, tail = e[: steps // 10], e[-(steps // 10):]
    if stable:
        assert np.all(np.isfinite(e))
        assert tail.max() <= 1e-6 * max(e.max(), 1.0)
    else:
        assert not np.all(np.isfinite(tail)) or tail.max() >= 1e3 * head.max()
