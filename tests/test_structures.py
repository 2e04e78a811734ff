"""Controller structures (issue 23): a derivative filter per gain triple, checked
against python-control on an independent transcription of the loop, and against the
settings' own filter."""

import math

import control
import numpy as np
import pytest
from hypothesis import given, settings as hsettings, strategies as st

from tuner.frequency import margins
from tuner.settings import make_settings
from tuner.stability import gain_margin, is_stable, spectral_radius

H = 0.05
LAG3 = {"tf": {"num": [1.0], "den": [1.0, 3.0, 3.0, 1.0]}}


def _filtered_pid_tf(kp, ki, kd, tf, h):
    """Trapezoid integral, backward2 derivative, first-order filter, written out here:
    ``Df_m = Df_(m-1) + alpha (D_m - Df_(m-1))``, ``alpha = h/(tf + h)``."""
    z = control.tf([1.0, 0.0], [1.0], h)
    alpha = 1.0 if tf == 0 else h / (tf + h)
    filt = alpha * z / (z - (1.0 - alpha))
    return kp + ki * h / 2 * (z + 1) / (z - 1) + kd * filt * (z - 1) / (h * z)


def _loop(gains, tf, h=H):
    zoh = control.c2d(control.ss(control.tf(LAG3["tf"]["num"], LAG3["tf"]["den"])), h, "zoh")
    return _filtered_pid_tf(*gains, tf, h) * control.tf(zoh)


def _settings():
    return make_settings(plant=LAG3, integral="trapezoid", derivative="backward2", dt_kin=H,
                         h=H, horizon=20.0)


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("gains,tf", [((2.0, 1.0, 1.5), 0.05), ((2.0, 1.0, 1.5), 0.4),
                                      ((6.0, 3.0, 4.0), 0.02), ((6.0, 3.0, 4.0), 0.3),
                                      ((1.0, 0.5, 0.0), 0.1)])
def test_spectral_radius_with_a_tuned_filter_is_the_closed_loop_poles(gains, tf):
    poles = control.poles(control.feedback(_loop(gains, tf), 1))
    want = np.max(np.abs(poles))
    got = spectral_radius(*gains, tf=tf, settings=_settings())
    assert math.isclose(got, want, rel_tol=1e-9), (got, want)
    assert is_stable(*gains, tf=tf, settings=_settings()) == (want < 1)


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("gains,tf", [((2.0, 1.0, 1.5), 0.05), ((2.0, 1.0, 1.5), 0.4),
                                      ((3.0, 1.5, 2.0), 0.1)])
def test_margins_with_a_tuned_filter_as_python_control_computes_them(gains, tf):
    loop = _loop(gains, tf)
    gm, pm, sm, *_ = control.stability_margins(loop, returnall=False)
    m = margins(*gains, tf=tf, settings=_settings())
    omega = np.logspace(-4, 0, 200001) * np.pi / H
    s_peak = np.max(1.0 / np.abs(1.0 + loop(np.exp(1j * omega * H))))
    assert math.isclose(m.ms, s_peak, rel_tol=1e-6) and m.ms >= s_peak * (1 - 1e-12)
    assert math.isclose(m.phase_margin, pm, rel_tol=1e-6)
    assert math.isclose(m.gain_margin, gm, rel_tol=1e-6)
    # the exact (lifted) gain margin agrees with the frequency response's
    exact = gain_margin(*gains, tf=tf, settings=_settings())
    assert math.isclose(exact, gm, rel_tol=1e-6)


@hsettings(max_examples=25, deadline=None)
@given(kp=st.floats(0.1, 8.0), ki=st.floats(0.0, 4.0), kd=st.floats(0.0, 5.0),
       tf=st.floats(0.0, 1.0))
def test_a_filter_per_point_is_the_settings_filter(kp, ki, kd, tf):
    own = make_settings(_settings(), derivative_filter=tf)
    assert math.isclose(spectral_radius(kp, ki, kd, tf=tf, settings=_settings()),
                        spectral_radius(kp, ki, kd, settings=own), rel_tol=1e-9, abs_tol=1e-12)
    if 0.01 < tf and spectral_radius(kp, ki, kd, settings=own) < 0.999:
        a, b = margins(kp, ki, kd, tf=tf, settings=_settings()), margins(kp, ki, kd, settings=own)
        for key in ("ms", "mt", "mks"):
            assert math.isclose(getattr(a, key), getattr(b, key), rel_tol=1e-9)


def test_a_filter_per_point_in_a_batch():
    # each point its own filter: the batch equals the points one by one
    tf = np.array([0.0, 0.05, 0.3, 1.0])
    s = _settings()
    batch = spectral_radius(np.full(4, 6.0), 3.0, 4.0, tf=tf, settings=s)
    one = [spectral_radius(6.0, 3.0, 4.0, tf=t, settings=s) for t in tf]
    np.testing.assert_allclose(batch, one, rtol=1e-12)
    np.testing.assert_array_equal(is_stable(6.0, 3.0, 4.0, tf=tf, settings=s), batch < 1)
    with pytest.raises(ValueError, match="tf: .* >= 0"):
        spectral_radius(6.0, 3.0, 4.0, tf=-0.1, settings=s)
