"""Exact stability (tuner.stability) against independent references.

The references here are deliberately naive: the loop's step matrices written out
per state component from the stencil rows, multiplied in a loop, and decided by
``numpy.linalg.eigvals``; and the simulator itself, run long.
"""

import zlib

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings as hsettings, strategies as hst

from tuner.models.actuator import lag_coefficient
from tuner.numerics import PERIOD, STEADY_FROM, filter_coefficient, stencil_table
from tuner.settings import make_settings
from tuner.simulator import simulate, simulate_many
from tuner.stability import (
    Boundary,
    StabilityReport,
    analyze,
    boundary,
    characteristic_polynomial,
    is_stable,
    monodromy,
    spectral_radius,
)

PAPER_KD_BOUNDARY = 4.97307375  # measured; the straddle tests below prove it to 1e-9

MODES = {
    "paper": {},
    "simpson": {"integral": "simpson"},
    "consistent": {"dt_kin": 0.01},
    "consistent-simpson": {"dt_kin": 0.01, "integral": "simpson"},
    "trapezoid": {"integral": "trapezoid"},
    "rectangle": {"integral": "rectangle"},
    "backward2": {"derivative": "backward2"},
    "trapezoid-backward2": {"integral": "trapezoid", "derivative": "backward2"},
    "filter": {"derivative_filter": 0.02},
    "lag": {"motor_tau": 0.05},
    "filter-lag-measurement": {"derivative_filter": 0.01, "motor_tau": 0.03,
                               "derivative_on": "measurement"},
}

# Kd range factor per mode (over [0, 6]) so both outcomes are common: the
# consistent step, the 2-point derivative and the filters move the boundary up
KD_SCALE = {"consistent": 2, "consistent-simpson": 2, "backward2": 2, "trapezoid-backward2": 2,
            "filter": 5, "lag": 5, "filter-lag-measurement": 10}


# ----------------------------------------------------------------------------
# reference: full state (e_m, e_{m-1}, e_{m-2}, S, Df, wa), always all six


def _reference_monodromy(kp, ki, kd, **kw):
    """Stacked monodromy matrices, shape ``kp.shape + (6, 6)``, written out naively."""
    s = make_settings(**kw)
    p = PERIOD[s.integral]
    table = stencil_table(s.integral, s.derivative, STEADY_FROM + p, s.h)
    alpha = filter_coefficient(s.derivative_filter, s.h)
    beta = lag_coefficient(s.motor_tau, s.dt_kin) if s.motor_tau > 0 else 1.0
    g = s.r * s.dt_kin
    kp, ki, kd = (np.asarray(a, dtype=float)[..., None] for a in np.broadcast_arrays(kp, ki, kd))
    m = np.broadcast_to(np.eye(6), kp.shape[:-1] + (6, 6)).copy()
    for step in range(STEADY_FROM, STEADY_FROM + p):
        s0, s1, s2, i0, i1, i2, d0, d1, d2 = table[step]
        zeros = np.zeros(6)
        row_s = zeros.copy()
        row_s[:4] = (s0, s1, s2, 1.0)
        row_i = row_s.copy()
        row_i[:3] += (i0, i1, i2)
        row_d = zeros.copy()
        row_d[:3] = (d0, d1, d2)
        if s.derivative_filter > 0:
            row_df = alpha * row_d
            row_df[4] += 1.0 - alpha
        else:
            row_df = row_d
        e_now = zeros.copy()
        e_now[0] = 1.0
        row_w = kp * e_now + ki * row_i + kd * row_df  # (..., 6)
        wa_old = zeros.copy()
        wa_old[5] = 1.0
        row_wa = (1.0 - beta) * wa_old + beta * row_w if s.motor_tau > 0 else row_w
        a = np.zeros(kp.shape[:-1] + (6, 6))
        a[..., 0, :] = e_now - g * row_wa
        a[..., 1, 0] = 1.0
        a[..., 2, 1] = 1.0
        a[..., 3, :] = row_s
        a[..., 4, :] = row_df
        a[..., 5, :] = row_wa
        m = a @ m
    return m


def _reference_radius(kp, ki, kd, **kw):
    """Spectral radius with unused states (Df, wa, S at ki = 0) removed by name."""
    s = make_settings(**kw)
    m = _reference_monodromy(kp, ki, kd, **kw)
    keep_base = [0, 1, 2] + ([4] if s.derivative_filter > 0 else []) + ([5] if s.motor_tau > 0 else [])
    ki_b = np.broadcast_to(np.asarray(ki, dtype=float), m.shape[:-2])
    out = np.empty(m.shape[:-2])
    for zero in (False, True):
        sel = (ki_b == 0) == zero
        if not np.any(sel):
            continue
        keep = sorted(keep_base + ([] if zero else [3]))
        sub = m[sel][:, keep][:, :, keep]
        out[sel] = np.abs(np.linalg.eigvals(sub)).max(axis=-1)
    return out


def _random_gains(n, seed):
    rng = np.random.default_rng(seed)
    kp = rng.uniform(0, 30, n)
    ki = rng.uniform(0, 40, n)
    kd = rng.uniform(0, 6, n)
    ki[: n // 10] = 0.0  # the Ki = 0 slice
    kd[n // 10: n // 5] = 0.0  # the Kd = 0 slice
    return kp, ki, kd


# ----------------------------------------------------------------------------
# oracle agreement


def test_is_stable_matches_eigenvalue_oracle_on_100k_points():
    kp, ki, kd = _random_gains(120_000, seed=1)
    rho = _reference_radius(kp, ki, kd)
    clear = np.abs(rho - 1.0) > 1e-9
    stable = is_stable(kp, ki, kd)
    assert clear.sum() >= 100_000
    assert 0.1 < stable.mean() < 0.99  # both outcomes are exercised
    assert np.array_equal(stable[clear], rho[clear] < 1.0)
    # the Ki = 0 slice is decided without the integral's eigenvalue 1
    assert stable[: 12_000].mean() > 0.5
    np.testing.assert_allclose(spectral_radius(kp[:5000], ki[:5000], kd[:5000]), rho[:5000],
                               rtol=0, atol=1e-10)


@pytest.mark.parametrize("mode", sorted(MODES))
def test_is_stable_matches_oracle_in_every_mode(mode):
    kw = MODES[mode]
    kp, ki, kd = _random_gains(20_000, seed=zlib.crc32(mode.encode()))
    kd = kd * KD_SCALE.get(mode, 1)
    rho = _reference_radius(kp, ki, kd, **kw)
    clear = np.abs(rho - 1.0) > 1e-9
    stable = is_stable(kp, ki, kd, **kw)
    assert 0.05 < stable.mean() < 0.95
    assert np.array_equal(stable[clear], rho[clear] < 1.0)


@hsettings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    kp=hst.floats(0, 30), ki=hst.one_of(hst.just(0.0), hst.floats(0, 40)),
    kd=hst.one_of(hst.just(0.0), hst.floats(0, 12)), mode=hst.sampled_from(sorted(MODES)),
)
# a nearly defective pair of eigenvalues at 1 (tiny ki) that once failed the ratio check
@example(kp=10.0, ki=5.960464477539063e-08, kd=0.0, mode="backward2")
def test_scalar_paths_agree_with_reference(kp, ki, kd, mode):
    kw = MODES[mode]
    rho_ref = float(_reference_radius(kp, ki, kd, **kw))
    rep = analyze(kp, ki, kd, **kw)
    # at kp ~ ki ~ 0 the plant's and the integral's eigenvalues 1 form a nearly
    # defective pair, which any eigenvalue solver resolves only to ~sqrt(eps)
    tol = 1e-10 if abs(rho_ref - 1.0) > 1e-6 else 1e-7
    assert abs(rep.spectral_radius - rho_ref) < tol
    assert abs(spectral_radius(kp, ki, kd, **kw) - rho_ref) < tol
    if abs(rho_ref - 1.0) > 1e-7:
        assert is_stable(kp, ki, kd, **kw) == (rho_ref < 1.0) == rep.stable
    # the per-step ratios of the critical mode multiply to its eigenvalue
    # (near a double eigenvalue at 1 the mode's eigenvector, hence its ratios, is
    # only good to about sqrt(eps): the same conditioning as the radius above)
    if all(np.isfinite(rep.step_ratios)):
        ratio_tol = 1e-8 if abs(rho_ref - 1.0) > 1e-6 else 1e-7
        assert abs(np.prod(rep.step_ratios) - rep.critical_eigenvalue) < ratio_tol * max(1, rho_ref)


def test_characteristic_polynomial_closed_form_matches_matrix():
    kp, ki, kd = _random_gains(200, seed=3)
    for kw in MODES.values():
        poly = characteristic_polynomial(kp, ki, kd, **kw)
        for j in range(0, 200, 7):
            ref = np.poly(monodromy(kp[j], ki[j], kd[j], **kw))
            np.testing.assert_allclose(poly[j], ref, rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------
# Ki = 0: the integral state's eigenvalue 1 is factored out, not ignored


def test_ki_zero_factor_is_exact():
    rep = analyze(10.8, 0.0, 3.2)
    assert rep.unit_root_factored and rep.stable
    full = np.poly(monodromy(10.8, 0.0, 3.2))
    assert np.min(np.abs(np.linalg.eigvals(monodromy(10.8, 0.0, 3.2)) - 1.0)) < 1e-12
    np.testing.assert_allclose(np.polymul(rep.polynomial, [1.0, -1.0]), full, atol=1e-13)
    assert len(rep.polynomial) == len(full) - 1
    # a loop with an eigenvalue just inside 1 is still judged by that eigenvalue
    tiny = analyze(10.8, 1e-6, 3.2)
    assert not tiny.unit_root_factored and tiny.stable and tiny.spectral_radius > 1 - 1e-6
    assert is_stable(10.8, -1e-6, 3.2) is False
    # kp = ki = kd = 0: the error just stays (eigenvalue 1 of the plant), not stable
    assert is_stable(0.0, 0.0, 0.0) is False


# ----------------------------------------------------------------------------
# the monodromy matrix reproduces the simulator


def _state_before(res, m, model_state, **kw):
    """Linear state before step m from a simulated run (S, Df recomputed from e)."""
    s = make_settings(**kw)
    table = stencil_table(s.integral, s.derivative, m, s.h)
    e = np.concatenate(([0.0, 0.0], res.e))  # e[j + 1] = e_j, zeros before e_1
    ssum, df = 0.0, 0.0
    alpha = filter_coefficient(s.derivative_filter, s.h)
    for j in range(1, m):
        c = table[j]
        hist = np.array([e[j + 1], e[j], e[j - 1]])
        ssum += c[0:3] @ hist
        d = c[6:9] @ hist
        df = df + alpha * (d - df) if s.derivative_filter > 0 else d
    g = s.r * s.dt_kin
    # the robot's state x in deviation from the constant reference: e_m = -z0
    values = {"z0": -e[m + 1], "e_m-1": e[m], "e_m-2": e[m - 1], "S": ssum, "Df": df,
              "wa": (res.x[m - 1] - res.x[m - 2]) / g}
    return np.array([values[name] for name in model_state])


@pytest.mark.parametrize("mode", sorted(MODES))
@pytest.mark.parametrize("gains", [(10.8, 17.7, 3.2), (10.8, 0.0, 3.2), (20.0, 35.0, 1.0),
                                   (10.8, 17.7, 4.99)])
def test_monodromy_reproduces_simulation(mode, gains):
    from tuner.stability import _build_model  # the state names of the minimal state

    kw = MODES[mode]
    s = make_settings(**kw)
    model = _build_model(s)
    names = model.state
    res = simulate(*gains, **kw)
    m = monodromy(*gains, **kw)
    assert m.shape == (len(names), len(names))
    p = PERIOD[s.integral]
    m0 = STEADY_FROM
    z = _state_before(res, m0, names, **kw)
    worst = 0.0
    scale = max(1.0, np.abs(res.e).max())
    for k in range(1, (s.steps - m0) // p + 1):
        z = m @ z
        worst = max(worst, abs(model.e_row @ z - res.e[m0 + k * p - 1]))
    assert worst < 1e-9 * scale


def test_minimal_state_drops_unused_history():
    from tuner.stability import _build_model

    assert _build_model(make_settings()).state == ("z0", "e_m-1", "e_m-2", "S")
    small = _build_model(make_settings(integral="trapezoid", derivative="backward2"))
    assert small.state == ("z0", "e_m-1", "S")
    full = _build_model(make_settings(derivative_filter=0.1, motor_tau=0.1))
    assert full.state == ("z0", "e_m-1", "e_m-2", "S", "Df", "wa")


# ----------------------------------------------------------------------------
# long simulations agree with the exact answer


def _long_run_verdict(kp, ki, kd, horizon, **kw):
    batch = simulate_many(kp, ki, kd, horizon=horizon, **kw)
    sse = batch.metrics["steady_state_error"]
    return np.where(sse < 1e-3, True, np.where(~(sse < 1.0) | batch.diverged, False, np.nan))


def _clear_points(kp, ki, kd, horizon, **kw):
    """Points whose growth over the horizon is far from 1 (decisive for a simulation)."""
    s = make_settings(**kw)
    rho = spectral_radius(kp, ki, kd, **kw)
    log_growth = np.log(rho) * (horizon / s.h) / PERIOD[s.integral]
    return (log_growth < np.log(1e-5)) | (log_growth > np.log(1e9))


def test_long_simulations_agree_in_paper_mode():
    kp, ki, kd = _random_gains(600, seed=7)
    horizon = 600.0
    keep = _clear_points(kp, ki, kd, horizon)
    kp, ki, kd = kp[keep][:300], ki[keep][:300], kd[keep][:300]
    assert kp.size == 300
    verdict = _long_run_verdict(kp, ki, kd, horizon)
    exact = is_stable(kp, ki, kd)
    assert 20 < (~exact).sum() < 280
    np.testing.assert_array_equal(verdict, exact.astype(float))


@pytest.mark.parametrize("mode", sorted(set(MODES) - {"paper"}))
def test_long_simulations_agree_in_other_modes(mode):
    kw = MODES[mode]
    kp, ki, kd = _random_gains(200, seed=11)
    kd = kd * KD_SCALE.get(mode, 1)
    horizon = 300.0
    keep = _clear_points(kp, ki, kd, horizon, **kw)
    kp, ki, kd = kp[keep][:40], ki[keep][:40], kd[keep][:40]
    verdict = _long_run_verdict(kp, ki, kd, horizon, **kw)
    exact = is_stable(kp, ki, kd, **kw)
    assert exact.any() and (~exact).any()
    np.testing.assert_array_equal(verdict, exact.astype(float))


# ----------------------------------------------------------------------------
# the exact boundary at (kp, ki) = (10.8, 17.7) and the paper's "about 4.9"


def test_exact_kd_boundary_in_paper_mode():
    b = boundary("kd", kp=10.8, ki=17.7)
    assert isinstance(b, Boundary)
    assert len(b.crossings) == 1
    kd_star = b.boundary
    assert abs(kd_star - PAPER_KD_BOUNDARY) < 1e-9
    # straddle: the exact test flips within 1e-9 of the crossing
    assert is_stable(10.8, 17.7, kd_star - 1e-9)
    assert not is_stable(10.8, 17.7, kd_star + 1e-9)
    assert spectral_radius(10.8, 17.7, kd_star - 1e-9) < 1 < spectral_radius(10.8, 17.7, kd_star + 1e-9)
    # lifted over the Simpson period the critical eigenvalue is +1, but the error
    # flips sign at every step: a sample-rate (Nyquist, 1/(2h) = 50 Hz) oscillation
    assert abs(b.eigenvalue - 1.0) < 1e-9
    assert all(r.real < 0 and abs(r.imag) < 1e-9 for r in b.step_ratios)
    d = b.to_dict()
    assert d["axis"] == "kd" and d["boundary"] == kd_star and d["crossings"] == [kd_star]
    assert d["fixed"] == {"kp": 10.8, "ki": 17.7}
    assert d["eigenvalue"] == pytest.approx([1.0, 0.0], abs=1e-9)
    assert d["intervals"] == [[0.0, kd_star]]


def test_thirty_second_simulation_misjudges_just_past_the_boundary():
    kd = 4.975  # 0.002 past the exact boundary
    assert not is_stable(10.8, 17.7, kd)
    rep = analyze(10.8, 17.7, kd)
    assert 1.0 < rep.spectral_radius < 1.001
    short = simulate(10.8, 17.7, kd)  # the paper's 30 s
    # looks fine at 30 s: settled in the 2 % band, nowhere near diverging
    assert short.metrics.settled and short.metrics.settling_time < 10.0
    assert not short.metrics.diverged
    assert np.abs(short.e[-100:]).max() < 0.005
    # a long run proves the exact answer: the sample-rate oscillation keeps growing
    long = simulate(10.8, 17.7, kd, horizon=300.0)
    tail = np.abs(long.e[-100:]).max()
    assert tail > 10.0 and tail > 1000 * np.abs(short.e[-100:]).max()
    assert np.all(long.e[-100:-1] * long.e[-99:] < 0)  # sign flip at every step
    # and just inside the boundary the long run decays
    inside = simulate(10.8, 17.7, 4.97, horizon=300.0)
    assert is_stable(10.8, 17.7, 4.97) and np.abs(inside.e[-100:]).max() < 1e-6


@pytest.mark.parametrize("kw, expected", [
    ({"integral": "simpson"}, PAPER_KD_BOUNDARY),  # the m = 2 quirk is start-up only
    ({"dt_kin": 0.01}, 9.97307375),
    ({"dt_kin": 0.01, "integral": "simpson"}, 9.97307375),
    ({"integral": "trapezoid"}, 4.973),
    ({"integral": "rectangle"}, 4.97322125),
])
def test_exact_kd_boundary_in_corrected_and_other_modes(kw, expected):
    b = boundary("kd", kp=10.8, ki=17.7, hi=20.0, **kw)
    assert len(b.crossings) == 1
    kd_star = b.boundary
    assert abs(kd_star - expected) < 1e-9
    assert is_stable(10.8, 17.7, kd_star - 1e-9, **kw)
    assert not is_stable(10.8, 17.7, kd_star + 1e-9, **kw)
    # the crossing is the sample-rate mode in every mode: ratios e_{m+1}/e_m < 0
    assert all(r.real < 0 for r in b.step_ratios)
    # long simulations 2 % either side of the boundary agree
    runs = simulate_many([10.8, 10.8], [17.7, 17.7], [0.98 * kd_star, 1.02 * kd_star],
                         horizon=300.0, **kw)
    sse = runs.metrics["steady_state_error"]
    assert sse[0] < 1e-6
    assert runs.diverged[1] or not sse[1] < 1.0


def test_boundary_finds_every_crossing():
    # along kp at (ki, kd) = (17.7, 3.2) the stable set is bounded on both sides
    b = boundary("kp", lo=0.0, hi=2000.0, ki=17.7, kd=3.2)
    assert len(b.crossings) == 2
    lo_c, hi_c = b.crossings
    assert b.intervals == ((lo_c, hi_c),)
    for c in b.crossings:
        assert is_stable(c - 1e-9, 17.7, 3.2) != is_stable(c + 1e-9, 17.7, 3.2)
    # the low-kp crossing is an oscillatory pair, not the sample-rate mode
    assert abs(b.eigenvalue.imag) > 1e-3
    # a range with no change of stability
    quiet = boundary("kd", lo=0.0, hi=4.0, kp=10.8, ki=17.7)
    assert quiet.crossings == () and quiet.boundary is None
    assert quiet.intervals == ((0.0, 4.0),) and quiet.to_dict()["eigenvalue"] is None


def test_boundary_along_ki_crosses_exactly_at_zero():
    b = boundary("ki", lo=-5.0, hi=50.0, kp=10.8, kd=3.2)
    assert b.crossings[0] == 0.0
    assert b.intervals[0][0] == 0.0


# ----------------------------------------------------------------------------
# API and validation


def test_vectorisation_and_types():
    out = is_stable(np.array([[10.8], [5.0]]), 17.7, np.array([3.2, 5.1, 4.0]))
    assert out.shape == (2, 3) and out.dtype == bool
    for i, kp in enumerate((10.8, 5.0)):
        for j, kd in enumerate((3.2, 5.1, 4.0)):
            assert out[i, j] == is_stable(kp, 17.7, kd)
    assert out[0].tolist() == [True, False, True]
    assert is_stable(10.8, 17.7, 3.2) is True
    assert isinstance(spectral_radius(10.8, 17.7, 3.2), float)
    assert spectral_radius([10.8, 10.8], 17.7, [3.2, 5.1]).shape == (2,)
    rep = analyze(10.8, 17.7, 5.1)
    assert isinstance(rep, StabilityReport) and not rep.stable
    assert rep.to_dict()["critical_eigenvalue"][0] == pytest.approx(rep.critical_eigenvalue.real)
    with pytest.raises(AttributeError):
        rep.stable = True  # frozen


def test_validation():
    with pytest.raises(TypeError):
        is_stable(1.0, 1.0, 1.0, bogus=1)
    with pytest.raises(ValueError, match="w_max"):
        is_stable(1.0, 1.0, 1.0, w_max=10.0)
    with pytest.raises(ValueError, match="accel_max"):
        monodromy(1.0, 1.0, 1.0, accel_max=10.0)
    with pytest.raises(ValueError):
        spectral_radius(np.nan, 1.0, 1.0)
    with pytest.raises(TypeError):
        is_stable("a", 1.0, 1.0)
    with pytest.raises(ValueError):
        is_stable([1.0, 2.0], [1.0, 2.0, 3.0], 1.0)
    with pytest.raises(TypeError):
        monodromy([1.0], 1.0, 1.0)
    with pytest.raises(ValueError):
        boundary("kx", kp=1.0, ki=1.0)
    with pytest.raises(TypeError, match="ki"):
        boundary("kd", kp=1.0)
    with pytest.raises(TypeError):
        boundary("kd", kp=1.0, ki=1.0, kd=2.0)
    with pytest.raises(ValueError):
        boundary("kd", lo=3.0, hi=1.0, kp=1.0, ki=1.0)
    with pytest.raises(TypeError):
        boundary("kd", kp=1.0, ki=1.0, nonsense=True)


def test_kernel_decides_ki_zero_itself():
    # the eigenvalue fallback near |z| = 1 must not be what handles Ki = 0: with the
    # (z - 1) factor left in, every Ki = 0 point would land in the fallback
    from tuner.stability import _POINTS_PER_TASK as _BLOCK, _build_model, _stable_kernel

    kp, _, kd = _random_gains(20_000, seed=5)
    ki = np.zeros_like(kp)
    model = _build_model(make_settings())
    code = np.empty(kp.shape[0], dtype=np.int8)
    blocks = (kp.shape[0] + _BLOCK - 1) // _BLOCK
    _stable_kernel(0, blocks, kp, ki, kd, model.expo, model.full, model.reduced, code)
    assert np.mean(code == 2) < 1e-3
    rho = _reference_radius(kp, ki, kd)
    clear = (np.abs(rho - 1.0) > 1e-9) & (code != 2)
    assert np.array_equal(code[clear] == 1, rho[clear] < 1.0)


def test_a_saturated_loop_unstable_about_its_set_point_is_priced_unstable():
    """Saturation keeps the simulation bounded (a limit cycle about the set-point), but the
    equilibrium is that of the linear loop, where the limit is inactive: the objective
    prices the point as unstable, as it does without the limit."""
    from tuner import simulate
    from tuner.objective import UNSTABLE_PENALTY, Objective, Scenario
    from tuner.stability import small_signal

    lag3 = {"tf": {"num": [1.0], "den": [1.0, 3.0, 3.0, 1.0]}}
    s = make_settings(plant=lag3, h=0.05, horizon=60.0, w_max=1.5)
    gains = (12.0, 1.0, 0.0)  # beyond the ultimate gain 8 of 1/(s + 1)^3
    assert small_signal(s).w_max is None and small_signal(small_signal(s)) == small_signal(s)
    assert spectral_radius(*gains, settings=small_signal(s)) > 1.0
    res = simulate(*gains, settings=s)
    assert not res.metrics.diverged and np.max(np.abs(res.x)) < 10  # bounded: it cycles
    tail = res.x[-400:]
    assert np.ptp(tail) > 0.1  # and never settles
    obj = Objective([Scenario("step", s)], weights={"iae": 1.0})
    ev = obj.evaluate(np.array([gains, (1.0, 0.3, 0.0)]))
    assert ev.stable.tolist() == [False, True]
    assert ev.cost[0] >= UNSTABLE_PENALTY > ev.cost[1]
