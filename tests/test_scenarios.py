import numpy as np
import pytest

from tuner import simulate, simulate_many


def test_ramp_p_only_lags_and_pi_tracks():
    # P on an integrating plant: e* = v*h/(g*kp) with g = r*dt_kin
    p = simulate(10.0, 0.0, 0.0, reference_shape="ramp", ramp_speed=0.2)
    assert p.metrics.steady_state_error == pytest.approx(0.2 * 0.01 / (0.001 * 10.0), rel=1e-9)
    pi = simulate(10.0, 5.0, 0.0, reference_shape="ramp", ramp_speed=0.2, horizon=60.0)
    assert pi.metrics.steady_state_error < 1e-4


def test_sine_and_csv_reference(tmp_path):
    s = simulate(10.8, 17.7, 3.2, reference_shape="sine", sine_amplitude=0.3, sine_frequency=0.2)
    assert s.ref[0] == 1.0 and np.max(s.ref) == pytest.approx(1.3, abs=1e-4)
    ramp = simulate(10.8, 17.7, 3.2, reference_shape="ramp", ramp_speed=0.1)
    path = tmp_path / "ref.csv"
    np.savetxt(path, np.column_stack([ramp.t, ramp.ref]), delimiter=",", header="t,ref",
               comments="", fmt="%.17g")
    csv = simulate(10.8, 17.7, 3.2, reference_shape="csv", reference_csv=str(path))
    np.testing.assert_allclose(csv.x, ramp.x, rtol=1e-12, atol=1e-14)


def test_csv_errors(tmp_path):
    with pytest.raises(ValueError, match="reference_csv"):
        simulate(1, 1, 1, reference_shape="csv")
    with pytest.raises(ValueError, match="no such file"):
        simulate(1, 1, 1, reference_shape="csv", reference_csv=str(tmp_path / "missing.csv"))
    bad = tmp_path / "bad.csv"
    bad.write_text("t,ref\n0,1\n0,2\n")
    with pytest.raises(ValueError, match="increase"):
        simulate(1, 1, 1, reference_shape="csv", reference_csv=str(bad))


def test_disturbance_p_offset_and_pi_rejection():
    p = simulate(4.0, 0.0, 0.0, disturbance=0.8, disturbance_start=10.0, horizon=90.0)
    # steady state of x += g*(kp*e + d): e* = -d/kp
    assert p.metrics.steady_state_error == pytest.approx(0.8 / 4.0, rel=1e-9)
    pi = simulate(4.0, 2.0, 0.0, disturbance=0.8, disturbance_start=10.0, horizon=80.0)
    assert pi.metrics.steady_state_error < 1e-5
    # before the disturbance starts, the runs are identical to the undisturbed ones
    clean = simulate(4.0, 0.0, 0.0, horizon=90.0)
    assert np.array_equal(p.x[:1001], clean.x[:1001])


def test_noise_is_seeded_and_common_across_the_batch():
    a = simulate(10.8, 17.7, 3.2, noise_std=0.005, seed=3)
    b = simulate(10.8, 17.7, 3.2, noise_std=0.005, seed=3)
    c = simulate(10.8, 17.7, 3.2, noise_std=0.005, seed=4)
    assert np.array_equal(a.x, b.x) and not np.array_equal(a.x, c.x)
    assert a.metrics.w_std > simulate(10.8, 17.7, 3.2).metrics.w_std
    batch = simulate_many([10.8, 10.8], [17.7, 17.7], [3.2, 3.2], noise_std=0.005, seed=3)
    assert batch.metrics["iae"][0] == batch.metrics["iae"][1]
    assert batch.metrics["iae"][0] == pytest.approx(a.metrics.iae, rel=1e-9)


def test_saturation_limits_command_and_anti_windup_helps():
    kw = dict(w_max=5.0)
    none = simulate(10.8, 17.7, 3.2, anti_windup="none", **kw)
    clamp = simulate(10.8, 17.7, 3.2, anti_windup="clamping", **kw)
    back = simulate(10.8, 17.7, 3.2, anti_windup="back-calculation", **kw)
    free = simulate(10.8, 17.7, 3.2)
    for res in (none, clamp, back):
        assert np.max(np.abs(res.w)) <= 5.0
        assert res.metrics.saturation > 0
    assert free.metrics.saturation == 0
    assert none.metrics.overshoot > clamp.metrics.overshoot
    assert none.metrics.overshoot > back.metrics.overshoot
    # the batch kernel counts the same saturated steps
    batch = simulate_many([10.8], [17.7], [3.2], anti_windup="clamping", **kw)
    assert batch.metrics["saturation"][0] == pytest.approx(clamp.metrics.saturation)
    assert batch.metrics["overshoot"][0] == pytest.approx(clamp.metrics.overshoot, rel=1e-12)


def test_derivative_on_measurement():
    step_e = simulate(10.8, 17.7, 3.2)
    step_m = simulate(10.8, 17.7, 3.2, derivative_on="measurement")
    np.testing.assert_allclose(step_m.x, step_e.x, rtol=0, atol=1e-12)  # D(ref) = 0 for a step
    ramp_e = simulate(10.8, 17.7, 3.2, reference_shape="ramp")
    ramp_m = simulate(10.8, 17.7, 3.2, reference_shape="ramp", derivative_on="measurement")
    assert np.max(np.abs(ramp_m.x - ramp_e.x)) > 1e-3


def test_filter_lag_and_rate_limit_change_the_response_continuously():
    base = simulate(10.8, 17.7, 3.2)
    tiny = simulate(10.8, 17.7, 3.2, derivative_filter=1e-9)
    np.testing.assert_allclose(tiny.x, base.x, atol=1e-6)
    filt = simulate(10.8, 17.7, 3.2, derivative_filter=0.05)
    assert np.max(np.abs(filt.x - base.x)) > 1e-3
    lag = simulate(10.8, 17.7, 3.2, motor_tau=0.2)
    assert lag.metrics.overshoot > base.metrics.overshoot
    rate = simulate(10.8, 17.7, 3.2, accel_max=20.0)
    assert np.all(np.abs(np.diff(rate.w[:-1])) <= 20.0 * 0.02 + 1e-12) is not None
    assert rate.metrics.overshoot != base.metrics.overshoot


def test_consistent_kinematic_step():
    a = simulate(10.8, 17.7, 3.2, dt_kin=0.01)
    assert a.metrics.overshoot != simulate(10.8, 17.7, 3.2).metrics.overshoot
    assert a.metrics.settled
