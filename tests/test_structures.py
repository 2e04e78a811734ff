"""Controller structures (issue 23): a derivative filter per gain triple, checked
against python-control on an independent transcription of the loop, and against the
settings' own filter."""

import json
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


# -- the 2-DOF controller, feedforward and a filter per triple in the simulator ------

from tests.reference_loop import backward3, simpson_paper_integral  # noqa: E402
from tuner.simulator import simulate, simulate_many  # noqa: E402


def _two_dof_response(gains, b, c, kff, tf, n, h=H):
    """The plant output of a running loop (zero initial state) for a unit step, from
    python-control: ``u = C_r r - C_y y`` with ``C_r = b kp + I + c kd Df + kff``,
    ``C_y = kp + I + kd Df``, the plant sampled with a zero-order hold."""
    kp, ki, kd = gains
    z = control.tf([1.0, 0.0], [1.0], h)
    alpha = 1.0 if tf == 0 else h / (tf + h)
    d = alpha * z / (z - (1.0 - alpha)) * (z - 1) / (h * z)
    i = ki * h / 2 * (z + 1) / (z - 1)
    plant = control.tf(control.c2d(control.ss(control.tf(LAG3["tf"]["num"], LAG3["tf"]["den"])),
                                   h, "zoh"))
    c_r = b * kp + i + c * kd * d + kff
    c_y = kp + i + kd * d
    # y = P u, u = C_r r - C_y y: the loop around P through C_y, then C_r (state space:
    # the tf division puts the integrator's poles through a cancellation)
    closed = control.feedback(control.ss(plant), control.ss(c_y)) * control.ss(c_r)
    t = np.arange(n + 1) * h
    return control.forced_response(closed, t, np.ones(n + 1)).outputs


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("b,c,kff,tf", [(0.5, 0.0, 0.0, 0.0), (0.7, 0.3, 0.0, 0.1),
                                        (1.0, 1.0, 0.4, 0.05), (0.0, 0.5, 0.2, 0.3)])
def test_two_dof_step_is_python_controls_two_dof_loop(b, c, kff, tf):
    gains = (2.0, 1.0, 1.5)
    s = make_settings(_settings(), start="running", horizon=8.0)
    res = simulate(*gains, settings=s, b=b, c=c, kff=kff, tf=tf)
    want = _two_dof_response(gains, b, c, kff, tf, s.steps)
    assert np.max(np.abs(res.x - want)) < 1e-9 * max(1.0, np.max(np.abs(want)))
    assert res.gains == {"kp": 2.0, "ki": 1.0, "kd": 1.5, "b": b, "c": c, "kff": kff, "tf": tf}


def _slow_paper_two_dof(kp, ki, kd, b, c, kff, kdff, tf, ref, dist, h=0.01, dt_kin=0.02,
                        r=0.05):
    """The paper's loop (SPEC section 1, at rest: whole-history Simpson and 3-point
    derivative) with u = kp (b r - x) + ki I(r - x) + kd Df(c r - x) + kff r + kdff d and
    the disturbance d added at the wheel command."""
    alpha = 1.0 if tf == 0 else h / (tf + h)
    x, e, v, df = [0.0], [], [], 0.0
    for k in range(len(ref) - 1):
        e.append(ref[k] - x[-1])
        v.append(c * ref[k] - x[-1])
        deriv = backward3(np.asarray(v), h)
        df = deriv if alpha == 1.0 else df + alpha * (deriv - df)
        w = (kp * (b * ref[k] - x[-1]) + ki * simpson_paper_integral(np.asarray(e), h)
             + kd * df + kff * ref[k] + kdff * dist[k])
        x.append(x[-1] + (w + dist[k]) * r * dt_kin)
    return np.asarray(x)


@pytest.mark.parametrize("b,c,kff,kdff,tf", [(0.6, 0.2, 0.0, 0.0, 0.0), (1.0, 0.0, 0.5, -1.0, 0.0),
                                             (0.3, 0.8, 0.1, -0.5, 0.04)])
def test_two_dof_paper_loop_is_the_slow_transcription(b, c, kff, kdff, tf):
    s = make_settings(reference_shape="sine", sine_amplitude=0.3, sine_frequency=0.2,
                      disturbance=-2.0, disturbance_start=4.0, disturbance_measured=True,
                      horizon=8.0)
    res = simulate(10.8, 17.7, 3.2, settings=s, b=b, c=c, kff=kff, kdff=kdff, tf=tf)
    t = np.arange(s.steps + 1) * s.h
    dist = np.where(t >= 4.0, -2.0, 0.0)
    want = _slow_paper_two_dof(10.8, 17.7, 3.2, b, c, kff, kdff, tf, res.ref, dist)
    assert np.max(np.abs(res.x - want)) < 1e-9


_LOOPS = [dict(), dict(w_max=15.0), dict(w_max=15.0, anti_windup="back-calculation"),
          dict(plant={**LAG3, "delay": 0.1}, h=H, dt_kin=H, horizon=10.0, start="running"),
          dict(derivative_filter=0.05, motor_tau=0.05, noise_std=0.001)]


@pytest.mark.parametrize("loop", _LOOPS)
def test_neutral_structure_is_todays_loop_bit_for_bit(loop):
    s = make_settings(**loop)
    base = simulate(10.8, 17.7, 3.2, settings=s)
    neutral = simulate(10.8, 17.7, 3.2, settings=s, b=1.0, c=1.0, kff=0.0)
    assert np.array_equal(base.x, neutral.x) and np.array_equal(base.w, neutral.w)
    assert base.metrics == neutral.metrics


def test_c_zero_is_derivative_on_measurement_bit_for_bit():
    s = make_settings(plant=LAG3, h=H, dt_kin=H, horizon=10.0, start="running",
                      reference_shape="sine", sine_amplitude=0.5)
    on_y = simulate(2.0, 1.0, 1.5, settings=s, derivative_on="measurement")
    c0 = simulate(2.0, 1.0, 1.5, settings=s, c=0.0)
    assert np.array_equal(on_y.x, c0.x) and np.array_equal(on_y.w, c0.w)
    assert not np.array_equal(c0.x, simulate(2.0, 1.0, 1.5, settings=s).x)


def test_structure_from_settings_is_the_keyword():
    s = make_settings(plant=LAG3, h=H, dt_kin=H, horizon=10.0, start="running")
    kw = simulate(2.0, 1.0, 1.5, settings=s, b=0.4, c=0.2, kff=0.3, tf=0.1)
    fixed = simulate(2.0, 1.0, 1.5, settings=s, setpoint_weight=0.4, derivative_weight=0.2,
                     feedforward=0.3, derivative_filter=0.1)
    assert np.array_equal(kw.x, fixed.x)
    assert fixed.gains == {"kp": 2.0, "ki": 1.0, "kd": 1.5, "b": 0.4, "c": 0.2, "kff": 0.3,
                           "tf": 0.1}


def test_structure_per_triple_in_a_batch_is_each_run():
    s = make_settings(plant=LAG3, h=H, dt_kin=H, horizon=10.0, start="running")
    rng = np.random.default_rng(3)
    n = 70  # more than one block
    kp, ki, kd = rng.uniform(0.5, 3, n), rng.uniform(0, 1.5, n), rng.uniform(0, 2, n)
    b, c, kff, tf = rng.uniform(0, 1, n), rng.uniform(0, 1, n), rng.uniform(0, 0.5, n), \
        np.where(rng.uniform(size=n) < 0.3, 0.0, rng.uniform(0, 0.3, n))
    batch = simulate_many(kp, ki, kd, settings=s, b=b, c=c, kff=kff, tf=tf, store=True)
    for j in (0, 17, 64, 69):
        one = simulate(kp[j], ki[j], kd[j], settings=s, b=b[j], c=c[j], kff=kff[j], tf=tf[j])
        assert np.array_equal(batch.x[j], one.x)
        # the kernel's running sum against compute_metrics' numpy sum
        assert math.isclose(batch.metrics["iae"][j], one.metrics.iae, rel_tol=1e-12)
    assert set(batch.structure) == {"b", "c", "kff", "tf"} and batch.structure["b"][5] == b[5]


@pytest.mark.parametrize("kwargs,match", [
    (dict(c=0.5, derivative_on="measurement"), "derivative_on"),
    (dict(kdff=-1.0), "disturbance_measured"),
    (dict(tf=-0.1), "tf"),
    (dict(b=[0.5, 0.6]), "b"),
    (dict(kff=float("nan")), "kff"),
])
def test_structure_errors_name_the_parameter(kwargs, match):
    with pytest.raises((ValueError, TypeError), match=match):
        simulate(2.0, 1.0, 1.5, **kwargs)


# -- 2-DOF designs, engines and the objective ------------------------------------------

import dataclasses  # noqa: E402

import tuner  # noqa: E402
from tuner.design import design_problem  # noqa: E402
from tuner.engines import make_engine  # noqa: E402
from tuner.objective import Objective, Scenario  # noqa: E402

PID2_PLANT = control.tf([1.0], [1.0, 0.5, 0.1])  # MATLAB's pid2 example
PID2_MATLAB = {"kp": 1.26, "ki": 0.255, "kd": 1.38, "b": 0.665, "c": 0.0}


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_two_dof_design_beats_matlabs_pid2_on_every_count():
    """MATLAB's documented pid2 design, evaluated in the same sampled loop (h = 0.05 s,
    trapezoid, backward2, a running start): tuner's PID2 at its Ms and overshoot has a
    lower set-point IAE and a load IAE no larger."""
    h = 0.05
    s = design_problem(PID2_PLANT, "PID", h=h).settings
    fb = {k: PID2_MATLAB[k] for k in ("kp", "ki", "kd")}
    ms_ref = margins(**fb, settings=s).ms
    load_ref = simulate(**fb, settings=s).metrics.iae
    step = dataclasses.replace(s, ref=1.0, disturbance=0.0)
    sp_ref = simulate(**fb, settings=step, b=PID2_MATLAB["b"], c=PID2_MATLAB["c"]).metrics
    d = tuner.tune(PID2_PLANT, "PID2", h=h, ms=ms_ref, overshoot=sp_ref.overshoot)
    assert d.status == "ok" and d.feasible and d.stable
    assert d.ms <= ms_ref * (1 + 1e-6)
    assert d.iae <= load_ref
    got = simulate(d.gains["kp"], d.gains["ki"], d.gains["kd"], settings=step, b=d.gains["b"],
                   c=d.gains["c"]).metrics
    assert math.isclose(got.iae, d.derived["setpoint"]["iae"], rel_tol=1e-9)
    assert got.iae < sp_ref.iae
    assert got.overshoot <= sp_ref.overshoot + 1e-6  # the constraint's tolerance, in %


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_set_point_weights_leave_the_feedback_as_the_one_dof_design():
    plant = control.tf([1.0], [1.0, 3.0, 3.0, 1.0])
    one = tuner.tune(plant, "PI", h=0.1)
    two = tuner.tune(plant, "PI2", h=0.1, overshoot=2.0)
    assert {g: two.gains[g] for g in ("kp", "ki", "kd")} == one.gains
    assert two.ms == one.ms and two.iae == one.iae
    sp = two.derived["setpoint"]
    assert sp["iae"] <= sp["one_dof_iae"] and sp["overshoot"] <= 2.0 * (1 + 1e-6)
    assert set(two.gains) == {"kp", "ki", "kd", "b"} and 0.0 <= two.gains["b"] <= 1.0


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_a_tuned_filter_design_reports_the_margins_of_its_filter():
    d = tuner.tune(control.tf([1.0], [1.0, 3.0, 3.0, 1.0]), "PIDF", h=0.1)
    assert 0.0 <= d.gains["tf"] <= d.bounds["tf"][1]
    s = d.settings
    m = margins(d.gains["kp"], d.gains["ki"], d.gains["kd"], settings=s, tf=d.gains["tf"])
    assert d.ms == m.ms and d.ms <= 1.4 * (1 + 1e-6)


def _step_objective(**kw):
    s = make_settings(_settings(), start="running", horizon=15.0)
    kw.setdefault("bounds", {"kp": (0.0, 5.0), "ki": (0.0, 2.0), "kd": (0.0, 4.0)})
    return Objective([Scenario("step", s)], weights={"iae": 1.0}, **kw)


def test_a_fixed_structure_parameter_is_every_scenarios_setting():
    obj = _step_objective(fixed={"b": 0.4, "tf": 0.1})
    s = obj.scenarios[0].settings
    assert (s.setpoint_weight, s.derivative_filter) == (0.4, 0.1)
    z = np.array([[2.0, 1.0, 1.5]])
    want = simulate(2.0, 1.0, 1.5, settings=_step_objective().scenarios[0].settings, b=0.4,
                    tf=0.1).metrics.iae
    assert math.isclose(obj.evaluate(z).cost[0], want, rel_tol=1e-12)
    assert obj.gains_dict(z) == {"kp": 2.0, "ki": 1.0, "kd": 1.5, "b": 0.4, "tf": 0.1}


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("engine,held", [("classical", "b"), ("cvxpy", "b")])
def test_engines_say_what_they_held(engine, held):
    obj = _step_objective(tune=(held,), bounds={"kp": (0.0, 5.0), "ki": (0.0, 2.0),
                                                "kd": (0.0, 4.0), "tf": (0.0, 0.3)},
                          constraints={"ms": {"max": 1.6}})
    res = make_engine(engine, seed=0).tune(obj)
    value = {"tf": 0.0, "b": 1.0}[held]
    assert res.gains[held] == value
    assert res.status != "ok" and res.message.startswith(f"held {held} = {value:g}: {engine} tunes")


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_casadi_tunes_the_weights_symbolically():
    """casadi's surrogate carries b and c: its answer is within the engines' 1 % of the
    black-box optimum, and better than holding them at 1."""
    bound = {"ms": {"max": 1.6}}
    two = make_engine("casadi", seed=0).tune(_step_objective(tune=("b", "c"), constraints=bound))
    ref = make_engine("auto", seed=0).tune(_step_objective(tune=("b", "c"), constraints=bound))
    assert two.feasible and "held" not in two.message
    assert two.cost <= ref.cost * 1.01


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_casadi_tunes_the_filter_symbolically():
    """A bound on the control sensitivity Mks makes a filter pay (kd's high-frequency gain
    is what Mks limits): casadi's surrogate carries the filter's state and coefficient
    h/(tf + h), and its frequency constraints the filtered C; it reaches auto's optimum."""
    bounds = {"kp": (0.0, 5.0), "ki": (0.0, 2.0), "kd": (0.0, 4.0), "tf": (0.0, 0.5)}
    bound = {"ms": {"max": 1.6}, "mks": {"max": 4.0}}
    obj = _step_objective(tune=("tf",), bounds=bounds, constraints=bound)
    cas = make_engine("casadi", seed=0).tune(obj)
    ref = make_engine("auto", seed=0).tune(obj)
    assert cas.status == "ok" and cas.feasible and "held" not in cas.message
    assert cas.cost <= ref.cost * 1.01
    assert cas.gains["tf"] > 0.01  # an interior optimum: the filter is used


def test_black_box_engines_tune_the_weights():
    """With an overshoot bound the weights buy IAE: the 2-DOF optimum beats the 1-DOF one."""
    bound = {"overshoot": {"max": 1.0}, "ms": {"max": 1.6}}
    two = make_engine("auto", seed=0).tune(_step_objective(tune=("b", "c"), constraints=bound))
    one = make_engine("auto", seed=0).tune(_step_objective(constraints=bound))
    assert two.feasible and one.feasible and two.status == "ok"
    assert two.cost < one.cost * (1 - 1e-3)
    assert 0 <= two.gains["b"] <= 1 and 0 <= two.gains["c"] <= 1
    assert min(two.gains["b"], two.gains["c"]) < 0.99


def test_a_study_config_tunes_and_fixes_structure_parameters(tmp_path):
    from tuner.config import StudyConfig
    from tuner.study import build_objective

    cfg = StudyConfig.model_validate({
        "simulation": {"plant": LAG3, "h": H, "horizon": 10.0, "integral": "trapezoid",
                       "derivative": "backward2"},
        "tune": ["b", "c"], "fixed": {"tf": 0.05}, "bounds": {"kp": [0, 5], "ki": [0, 2],
                                                             "kd": [0, 4], "b": [0.2, 1]},
        "engines": [{"name": "nelder-mead"}]})
    obj = build_objective(cfg, cfg.scenario_settings())
    assert obj.free == ("kp", "ki", "kd", "b", "c")
    assert obj.bounds["b"] == (0.2, 1.0) and obj.bounds["c"] == (0.0, 1.0)
    assert obj.scenarios[0].settings.derivative_filter == 0.05


@pytest.mark.parametrize("doc,match", [({"tune": ["bb"]}, "tune"),
                                       ({"bounds": {"b": [1, 0]}}, "b"),
                                       ({"fixed": {"tf": -1}}, "tf")])
def test_bad_structure_config_names_the_key(doc, match):
    from pydantic import ValidationError

    from tuner.config import StudyConfig

    with pytest.raises(ValidationError, match=match):
        StudyConfig.model_validate({"engines": [{"name": "nelder-mead"}], **doc})


def test_exports_take_structure_parameters_from_the_gains():
    from tuner.export.controller import controller

    plant = {"plant": LAG3, "h": H, "dt_kin": H}
    tuned = controller({"kp": 2.0, "ki": 1.0, "kd": 1.5, "tf": 0.1, "b": 0.5}, plant)
    assert tuned.alpha == H / (0.1 + H) and tuned.settings.setpoint_weight == 0.5
    assert tuned.step_arguments() == ("reference", "measurement")
    with pytest.raises(ValueError, match="disturbance_measured"):
        controller({"kp": 2.0, "ki": 1.0, "kd": 1.5, "kdff": -1.0}, plant)
    with pytest.raises(ValueError, match="python-control export"):
        export_text("control", {"kp": 2.0, "ki": 1.0, "kd": 1.5, "kdff": -1.0},
                    {**plant, "integral": "trapezoid", "disturbance_measured": True})
    ros = export_text("ros2", {"kp": 2.0, "ki": 1.0, "kd": 1.5, "kff": 0.3}, plant)
    assert "2-DOF and feedforward" in ros


# -- exports of the 2-DOF controller ------------------------------------------------------

from tests.c_harness import CC as _CC, run_harness  # noqa: E402
from tuner.export import export_text  # noqa: E402
from tuner.numerics import PERIOD as PERIOD_OF  # noqa: E402
from tuner.loop import loop_inputs  # noqa: E402

_HARNESS = r"""
#include <stdio.h>
#include "tuner_pid.h"
int main(void)
{
    long n, k;
    double x, r, dt, ref, dist, w;
    tuner_pid c;
    if (scanf("%ld %lf %lf %lf", &n, &x, &r, &dt) != 4) return 1;
    tuner_pid_init(&c);
    for (k = 0; k <= n; k++) {
        if (scanf("%lf %lf", &ref, &dist) != 2) return 1;
#if TUNER_PID_TAKES_DISTURBANCE
        w = tuner_pid_step_rm(&c, ref, x, dist);
#else
        w = tuner_pid_step_rm(&c, ref, x);
#endif
        printf("%.17g %.17g\n", x, c.w);
        x = x + (w + dist) * r * dt;
    }
    return 0;
}
"""
_EXPORT_CASES = [
    ({"b": 0.6, "c": 0.3, "kff": 0.5, "kdff": -0.7, "tf": 0.03}, dict(w_max=20.0)),
    ({"b": 0.0, "c": 0.0}, dict(w_max=15.0, anti_windup="back-calculation")),
    ({"b": 0.4, "kff": 0.2}, dict(derivative_on="measurement", integral="trapezoid")),
    ({"c": 0.5, "kdff": -1.0}, dict(start="running", derivative="backward2")),
]


def _export_settings(extra):
    return make_settings(reference_shape="sine", sine_amplitude=0.3, sine_frequency=0.2,
                         disturbance=-2.0, disturbance_start=4.0, disturbance_measured=True,
                         horizon=8.0, **extra)


@pytest.mark.parametrize("structure,extra", _EXPORT_CASES)
def test_python_export_of_the_two_dof_controller_is_the_simulator(structure, extra):
    s = _export_settings(extra)
    gains = {"kp": 10.8, "ki": 17.7, "kd": 3.2, **structure}
    ns = {}
    exec(export_text("python", gains, s), ns)
    pid = ns["PID"]()
    assert ns["TAKES_REFERENCE"] and ns["TAKES_DISTURBANCE"] == ("kdff" in structure)
    inp = loop_inputs(s)
    want = simulate(10.8, 17.7, 3.2, settings=s, **structure)
    x, xs, ws = s.x0, [], []
    for k in range(s.steps + 1):
        args = (inp.ref[k], x) + ((inp.dist[k],) if "kdff" in structure else ())
        w = pid.step_rm(*args)
        xs.append(x)
        ws.append(pid.w)
        x = x + (w + inp.dist[k]) * s.r * s.dt_kin
    assert np.array_equal(np.array(xs), want.x) and np.array_equal(np.array(ws), want.w)


@pytest.mark.skipif(_CC is None, reason="no C compiler (cc, gcc or clang) on PATH")
@pytest.mark.parametrize("structure,extra", _EXPORT_CASES)
def test_c_export_of_the_two_dof_controller_is_the_simulator(structure, extra, tmp_path):
    s = _export_settings(extra)
    gains = {"kp": 10.8, "ki": 17.7, "kd": 3.2, **structure}
    inp = loop_inputs(s)
    lines = [f"{s.steps} {s.x0!r} {s.r!r} {s.dt_kin!r}"]
    lines += [f"{float(a)!r} {float(d)!r}" for a, d in zip(inp.ref, inp.dist)]
    got = run_harness(export_text("c", gains, s), _HARNESS, lines, tmp_path)
    want = simulate(10.8, 17.7, 3.2, settings=s, **structure)
    assert np.max(np.abs(got[:, 0] - want.x)) <= 1e-12 * np.max(np.abs(want.x))
    assert np.max(np.abs(got[:, 1] - want.w)) <= 1e-12 * np.max(np.abs(want.w))


# -- ask/tell with structure parameters ---------------------------------------------------

def test_ask_tell_suggests_and_checks_tuned_weights_and_filter(tmp_path):
    """Suggestions carry b and tf; the safety check includes the filter (eigenvalues of the
    filtered loop along the gain ray); a log of the suggested controller is accepted and
    one of the 1-DOF controller with the same gains refused."""
    import contextlib
    import io
    import json

    from tests.test_hardware import _json
    from tuner.cli import main
    from tuner.io import write_csv

    config = tmp_path / "robot.yaml"
    config.write_text(
        "study: hardware\nname: robot2\nseed: 1\nsimulation: {horizon: 6.0, start: running}\n"
        "objective: {weights: {iae: 1.0}}\n"
        "bounds: {kp: [0.0, 30.0], ki: [0.0, 40.0], kd: [0.0, 6.0], b: [0.0, 1.0], "
        "tf: [0.0, 0.05]}\n"
        "tune: [b, tf]\nsafety: {gain_margin_min: 2.0, samples: 256}\n")
    study = tmp_path / "study"
    for i in range(3):
        code, out = _json(["ask", config, "--study", study])
        assert code == 0
        s = json.loads(out)
        g = s["gains"]
        assert set(g) == {"kp", "ki", "kd", "b", "tf"}
        kappa = np.linspace(1.0, 2.0, 201)
        rho = spectral_radius(kappa * g["kp"], kappa * g["ki"], kappa * g["kd"],
                              tf=np.full(kappa.shape, g["tf"]), horizon=6.0, start="running")
        assert np.all(rho < 1.0)
        res = simulate(g["kp"], g["ki"], g["kd"], b=g["b"], tf=g["tf"], horizon=6.0,
                       start="running")
        log = tmp_path / f"log{i}.csv"
        if i == 2:  # the gains without the suggested structure: not this trial's log
            res = simulate(g["kp"], g["ki"], g["kd"], horizon=6.0, start="running")
        write_csv(log, {"t": res.t, "u": res.w, "y": res.x, "r": res.ref})
        with contextlib.redirect_stdout(io.StringIO()), \
                contextlib.redirect_stderr(io.StringIO()):
            code = main(["tell", str(log), "--study", str(study), "--trial", str(s["trial"])])
        assert code == (2 if i == 2 else 0)


def test_a_two_dof_study_exports_its_best_controller(tmp_path):
    from tuner.cli import main

    config = tmp_path / "two.yaml"
    config.write_text(
        "simulation: {plant: {tf: {num: [1.0], den: [1.0, 3.0, 3.0, 1.0]}}, h: 0.05, "
        "horizon: 15, integral: trapezoid, derivative: backward2}\n"
        "objective: {weights: {iae: 1}, constraints: {overshoot: {max: 1}}}\n"
        "bounds: {kp: [0, 5], ki: [0, 2], kd: [0, 4]}\n"
        "tune: [b, c]\nengines: [{name: nelder-mead, budget: 60}]\n")
    out = tmp_path / "run"
    assert main(["run", str(config), "--out", str(out), "--quiet"]) == 0
    doc = json.loads((out / "results.json").read_text())
    gains = doc["engines"][0]["gains"]
    assert set(gains) == {"kp", "ki", "kd", "b", "c"}
    assert "| b | c |" in (out / "report.md").read_text()
    header = tmp_path / "pid.h"
    code = main(["export", str(out / "results.json"), "--format", "python", "--out",
                 str(tmp_path / "pid.py"), "--force"])
    assert code == 0
    ns = {}
    exec((tmp_path / "pid.py").read_text(), ns)
    assert ns["TAKES_REFERENCE"] and math.isclose(ns.get("NB", 0.0), 1.0 - gains["b"])
    assert not header.exists()


_CONTROL_CASES = [
    (dict(integral="trapezoid", horizon=5.0, reference_shape="sine", sine_amplitude=0.3),
     dict(b=0.6, c=0.3, kff=0.2)),
    (dict(plant=LAG3, h=H, dt_kin=H, integral="trapezoid", derivative="backward2",
          start="running", horizon=10.0), dict(b=0.5, c=0.0, kff=0.1, tf=0.1)),
    (dict(plant=LAG3, h=H, dt_kin=H, integral="rectangle", derivative="backward3", horizon=10.0,
          disturbance=0.5, disturbance_start=3.0, reference_shape="ramp"), dict(b=0.8, c=0.5)),
    (dict(integral="simpson", horizon=5.0, reference_shape="ramp"), dict(b=0.3, c=0.7)),
]


@pytest.mark.parametrize("over,structure", _CONTROL_CASES)
def test_python_control_export_of_the_two_dof_loop_is_the_simulator(over, structure):
    """loop() and loop_start() with the weights and feedforward: forced_response equals
    tuner simulate from the start's sample (every sample for the time-invariant rules,
    from sample 2 for Simpson's lifted loop); the module rebuilds the same systems."""
    from tuner.export.systems import loop, loop_start, to_control

    names = {"b": "setpoint_weight", "c": "derivative_weight", "kff": "feedforward",
             "tf": "derivative_filter"}
    s = make_settings(**over, **{names[k]: v for k, v in structure.items()})
    gains = {"kp": 2.0, "ki": 1.0, "kd": 0.5}
    sys, start = loop(gains, s), loop_start(gains, s)
    inp = loop_inputs(s)
    u = np.vstack([inp.ref, inp.dist])
    resp = control.forced_response(sys, inputs=start.inputs(u), initial_state=start.state(u))
    out = start.outputs(resp.outputs)
    want = simulate(2.0, 1.0, 0.5, settings=s)
    k0 = start.sample
    n = out.shape[1]  # the lifted loop ends on a whole period
    assert n >= s.steps - k0
    for got, ref in ((out[0], want.x[k0:k0 + n]), (out[1], want.w[k0:k0 + n])):
        assert np.max(np.abs(got - ref)) <= 1e-11 * np.max(np.abs(ref))
    if PERIOD_OF[s.integral] == 1:
        c = to_control(gains, s)
        assert c.input_labels == ["r", "y"]
        ns = {}
        exec(export_text("control", gains, s), ns)
        np.testing.assert_array_equal(ns["closed_loop"]().A, sys.A)
