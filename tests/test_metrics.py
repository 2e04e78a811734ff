import numpy as np
import pytest

from tuner import simulate
from tuner.metrics import compute_metrics


def _traj(x, h=0.01, ref=1.0):
    x = np.asarray(x, dtype=float)
    t = np.arange(x.shape[0]) * h
    return t, x, np.full_like(x, ref), np.zeros_like(x)


def test_final_value_convention_matches_python_control():
    control = pytest.importorskip("control")
    for gains in [(10.8, 17.7, 3.2), (5, 17.7, 3.2), (10.8, 30, 3.2), (3, 1, 0.5)]:
        res = simulate(*gains)
        ours = compute_metrics(res.t, res.x, res.ref, res.w, convention="final-value")
        theirs = control.step_info(res.x, res.t)
        assert ours.overshoot == pytest.approx(theirs["Overshoot"], rel=1e-12)
        assert ours.settling_time == pytest.approx(theirs["SettlingTime"], abs=1e-12)
        assert ours.rise_time == pytest.approx(theirs["RiseTime"], abs=1e-12)
        assert ours.peak_time == pytest.approx(theirs["PeakTime"], abs=1e-12)


def test_reference_and_final_value_agree_when_error_vanishes():
    res = simulate(10.8, 17.7, 3.2, horizon=90.0)
    assert res.metrics.steady_state_error < 1e-12
    a = compute_metrics(res.t, res.x, res.ref, res.w, convention="reference")
    b = compute_metrics(res.t, res.x, res.ref, res.w, convention="final-value")
    assert a.overshoot == pytest.approx(b.overshoot, abs=1e-9)
    assert a.settling_time == b.settling_time
    assert a.rise_time == b.rise_time
    assert a.peak_time == b.peak_time


def test_conventions_differ_when_steady_state_error_remains():
    # a P-only loop with a constant wheel bias settles away from the reference
    res = simulate(4.0, 0.0, 0.0, disturbance=-1.0, horizon=60.0)
    a = compute_metrics(res.t, res.x, res.ref, res.w, convention="reference")
    b = compute_metrics(res.t, res.x, res.ref, res.w, convention="final-value")
    assert a.steady_state_error == pytest.approx(0.25, rel=1e-6)
    assert a.settling_time is None and not a.settled  # outside the 2 % band of R forever
    assert b.settled and b.settling_time is not None


def test_peak_error_convention_is_matlab_stepinfo():
    # overshoot above 100 %: the peak error exceeds the initial error
    x = np.concatenate([np.linspace(0, 2.5, 50), np.full(50, 1.0)])
    t, x, ref, w = _traj(x)
    fv = compute_metrics(t, x, ref, w, convention="final-value")
    pe = compute_metrics(t, x, ref, w, convention="peak-error")
    assert fv.overshoot == pytest.approx(150.0) and pe.overshoot == pytest.approx(150.0)
    # MATLAB: band = 2 % of max|x - x_final| = 0.03; python-control: 2 % of 1 = 0.02
    inside_pe = np.flatnonzero(np.abs(x - 1.0) > 0.02 * 1.5)
    assert pe.settling_time == pytest.approx(t[inside_pe[-1] + 1])
    assert fv.settling_time >= pe.settling_time
    # and with overshoot below 100 % both bands are the same
    res = simulate(10.8, 17.7, 3.2)
    a = compute_metrics(res.t, res.x, res.ref, res.w, convention="final-value")
    b = compute_metrics(res.t, res.x, res.ref, res.w, convention="peak-error")
    assert a.settling_time == b.settling_time


def test_never_settled_and_always_inside():
    t, x, ref, w = _traj(np.linspace(0, 0.5, 100))
    m = compute_metrics(t, x, ref, w)
    assert m.settling_time is None and not m.settled and m.rise_time is None
    t, x, ref, w = _traj(np.full(10, 1.0))
    x[0] = 0.0
    m = compute_metrics(t, x, ref, w)
    assert m.settling_time == pytest.approx(0.01) and m.rise_time == 0.0
    d = m.to_dict()
    assert set(d) >= {"overshoot", "peak_time", "settling_time", "rise_time", "steady_state_error",
                      "iae", "ise", "itae", "settled", "diverged"}


def test_integral_metrics_definitions():
    t, x, ref, w = _traj([0.0, 0.5, 1.0, 1.0])
    m = compute_metrics(t, x, ref, np.array([1.0, -2.0, 3.0]))
    h = 0.01
    assert m.iae == pytest.approx(h * (1 + 0.5 + 0))
    assert m.ise == pytest.approx(h * (1 + 0.25))
    assert m.itae == pytest.approx(h * (0 * 1 + h * 0.5))
    assert m.effort == pytest.approx(h * 6) and m.peak_w == 3.0


def test_unknown_convention():
    t, x, ref, w = _traj([0.0, 1.0])
    with pytest.raises(ValueError, match="convention"):
        compute_metrics(t, x, ref, w, convention="matlab")
