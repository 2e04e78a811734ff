"""python-control exports (tuner.export.systems, --format control): the closed loop under
control.forced_response reproduces tuner.simulate, start-up included; the controller's
transfer function is the steady stencil and differs from the start-up exactly as documented.

Independent forms used here: tuner.simulate (the loop), a plain-Python transcription of the
controller step over the stencil rows (the transfer function), control.interconnect of the
transfer function with the sampled plant (the state-space assembly), tuner.frequency's P(z)
(the sampled plant) and tuner.stability (the spectral radius).
"""

import doctest
import importlib
import re
from pathlib import Path

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tuner import simulate
from tuner.cli import main
from tuner.export import (control_source, export_text, loop, loop_start, sampled_plant,
                          to_control)
from tuner.export.systems import LIFTED_INPUTS, LIFTED_OUTPUTS
from tuner.frequency import frequency_model
from tuner.numerics import STEADY_FROM, stencil_table
from tuner.plant import Plant
from tuner.settings import make_settings
from tuner.simulator import loop_inputs
from tuner.stability import spectral_radius

ROOT = Path(__file__).resolve().parent.parent
PAPER = {"kp": 10.8, "ki": 17.7, "kd": 3.2}
TOL = 1e-9

# (id, gains, settings): the robot, and other plants with delay, lag, filter, derivative on
# measurement, a discrete plant; noise off (sensor noise is not an input of the system)
LTI_CASES = [
    ("robot-trapezoid-disturbance", PAPER,
     {"integral": "trapezoid", "disturbance": -0.3, "disturbance_start": 2.0}),
    ("robot-rectangle-backward2-consistent", {"kp": 9.0, "ki": 6.0, "kd": 1.2},
     {"integral": "rectangle", "derivative": "backward2", "dt_kin": 0.01, "x0": 0.3,
      "horizon": 20.0}),
    ("robot-delay-lag", {"kp": 8.0, "ki": 6.0, "kd": 1.0},
     {"integral": "rectangle", "plant": {"robot": {"r": 0.05}, "delay": 0.04}, "x0": 0.2,
      "motor_tau": 0.05}),
    ("robot-p-only", {"kp": 12.0, "ki": 0.0, "kd": 0.0},
     {"integral": "trapezoid", "horizon": 10.0}),
    ("first-order-delay-measurement-filter-ramp", {"kp": 1.5, "ki": 0.8, "kd": 0.2},
     {"integral": "rectangle", "plant": {"tf": {"num": [1.0], "den": [1.0, 1.0]}, "delay": 0.06},
      "derivative_on": "measurement", "derivative_filter": 0.02, "reference_shape": "ramp"}),
    ("second-order-lag-filter-disturbance", {"kp": 2.0, "ki": 1.5, "kd": 0.3},
     {"integral": "trapezoid", "plant": {"tf": {"num": [2.0], "den": [1.0, 1.2, 1.0]}},
      "motor_tau": 0.05, "derivative_filter": 0.03, "dt_kin": 0.01, "disturbance": 0.2,
      "disturbance_start": 1.0}),
    ("third-order-zpk-measurement-sine-lag", {"kp": 1.5, "ki": 0.8, "kd": 0.2},
     {"integral": "trapezoid", "derivative_on": "measurement", "reference_shape": "sine",
      "sine_amplitude": 0.5, "motor_tau": 0.03,
      "plant": {"zpk": {"zeros": [-3.0], "poles": [-1.0, [-0.5, 2.0], [-0.5, -2.0]],
                        "gain": 2.0}}}),
    ("discrete-plant-backward2-measurement", {"kp": 0.6, "ki": 0.4, "kd": 0.05},
     {"integral": "trapezoid", "derivative": "backward2", "derivative_on": "measurement",
      "derivative_filter": 0.05, "dt_kin": 0.01, "horizon": 15.0,
      "plant": {"ss": {"A": [[0.99, 0.01], [0.0, 0.97]], "B": [0.0, 0.02], "C": [1.0, 0.0]},
                "dt": 0.01}}),
]
SIMPSON_CASES = [
    ("paper", PAPER, {}),
    ("simpson-consistent-filter", PAPER, {"integral": "simpson", "dt_kin": 0.01,
                                          "derivative_filter": 0.02}),
    ("simpson-paper-first-order-delay-lag-measurement", {"kp": 1.5, "ki": 0.8, "kd": 0.2},
     {"plant": {"tf": {"num": [1.0], "den": [1.0, 1.0]}, "delay": 0.06},
      "integral": "simpson-paper", "dt_kin": 0.02, "start": "at-rest",
      "derivative_on": "measurement", "motor_tau": 0.05, "disturbance": 0.3,
      "disturbance_start": 2.0, "horizon": 20.0}),
]


def _ids(cases):
    return [c[0] for c in cases]


def _inputs(s):
    inp = loop_inputs(s)
    return np.vstack([inp.ref, inp.dist])


def _close(got, want, what, floor=0.0):
    """Deviation relative to max |want|, or to ``floor`` (the size of the terms the
    value is made of) where ``want`` is much smaller than its own terms."""
    scale = max(np.max(np.abs(want)), floor)
    err = np.max(np.abs(got - want))
    assert err <= TOL * scale, f"{what}: max deviation {err:.3g}, max |{what}| {scale:.3g}"


def _response(gains, s):
    """control.forced_response of the exported loop from its exact initial state,
    as per-sample (y, u) from the start's sample on."""
    sys = loop(gains, s)
    start = loop_start(gains, s)
    u = _inputs(s)
    resp = control.forced_response(sys, inputs=start.inputs(u), initial_state=start.state(u))
    return start, start.outputs(resp.outputs)


@pytest.mark.parametrize("name,gains,overrides", LTI_CASES, ids=_ids(LTI_CASES))
def test_loop_reproduces_simulate_from_the_first_sample(name, gains, overrides):
    s = make_settings(**overrides)
    start, out = _response(gains, s)
    res = simulate(**gains, settings=s)
    assert start.sample == 0 and out.shape == (2, s.steps + 1)
    _close(out[0], res.x, "x")
    _close(out[1], res.w, "w")
    # the same spectrum as the exact stability analysis (radius of the one-step matrix)
    rho = np.abs(np.linalg.eigvals(loop(gains, s).A)).max()
    assert rho == pytest.approx(spectral_radius(**gains, settings=s), rel=1e-9)


@pytest.mark.parametrize("name,gains,overrides", SIMPSON_CASES, ids=_ids(SIMPSON_CASES))
def test_simpson_lifted_loop_reproduces_simulate_every_second_step(name, gains, overrides):
    s = make_settings(**overrides)
    sys = loop(gains, s)
    assert sys.dt == 2 * s.h and sys.name == "tuner_loop_lifted_2h"
    assert sys.input_labels == list(LIFTED_INPUTS) and sys.output_labels == list(LIFTED_OUTPUTS)
    start = loop_start(gains, s)
    assert (start.sample, start.period) == (2, 2)
    u = _inputs(s)
    lifted = start.inputs(u)
    pairs = (s.steps + 1 - 2) // 2
    # stacked by step: column j holds samples 2 + 2j and 3 + 2j
    np.testing.assert_array_equal(lifted[:, 1], [u[0, 4], u[1, 4], u[0, 5], u[1, 5]])
    resp = control.forced_response(sys, inputs=lifted, initial_state=start.state(u))
    res = simulate(**gains, settings=s)
    y = resp.outputs
    # every second sample: y[0], u[0] at the odd steps (samples 2, 4, ...), [1] after them
    _close(y[0], res.x[2:2 + 2 * pairs:2], "x (odd steps)")
    _close(y[1], res.w[2:2 + 2 * pairs:2], "w (odd steps)")
    _close(y[2], res.x[3:3 + 2 * pairs:2], "x (even steps)")
    _close(y[3], res.w[3:3 + 2 * pairs:2], "w (even steps)")
    out = start.outputs(y)
    _close(out[0], res.x[2:2 + 2 * pairs], "x")
    rho = np.abs(np.linalg.eigvals(sys.A)).max()
    assert rho == pytest.approx(spectral_radius(**gains, settings=s), rel=1e-9)


@settings(max_examples=25, deadline=None)
# gains are 0 or at least 1e-6: subnormal gains (5e-324) give subnormal commands
# whose last bit is all there is
@given(kp=st.one_of(st.just(0.0), st.floats(1e-6, 15.0)),
       ki=st.one_of(st.just(0.0), st.floats(1e-6, 20.0)),
       kd=st.one_of(st.just(0.0), st.floats(1e-6, 3.0)),
       integral=st.sampled_from(["trapezoid", "rectangle"]),
       derivative=st.sampled_from(["backward3", "backward2"]),
       on=st.sampled_from(["error", "measurement"]), tf=st.sampled_from([0.0, 0.02]),
       tau=st.sampled_from([0.0, 0.04]), delay=st.sampled_from([0.0, 0.02, 0.06]),
       dist=st.sampled_from([0.0, -0.4]), scenario=st.sampled_from(["step", "ramp", "sine"]))
def test_loop_reproduces_simulate_for_any_linear_setting(kp, ki, kd, integral, derivative, on,
                                                         tf, tau, delay, dist, scenario):
    plant = {"robot": {"r": 0.05}, "delay": delay} if delay else None
    s = make_settings(integral=integral, derivative=derivative, derivative_on=on,
                      derivative_filter=tf, motor_tau=tau, plant=plant, disturbance=dist,
                      disturbance_start=0.3, reference_shape=scenario, horizon=1.5, x0=0.1)
    gains = {"kp": kp, "ki": ki, "kd": kd}
    _, out = _response(gains, s)
    res = simulate(**gains, settings=s)
    _close(out[0], res.x, "x")
    if np.any(res.w != 0):
        # w is a sum of terms as large as (kp + ki*t + kd/h)*|e|: a small ki with
        # kp = 0 leaves w far smaller than the terms it is computed from
        terms = (kp + ki * s.horizon + kd / s.h) * np.max(np.abs(res.e))
        _close(out[1], res.w, "w", floor=terms)


# ---------------------------------------------------------------------------
# the controller's transfer function


def _pid(rows, e, ref, gains, alpha, on_measurement):
    """tuner's controller step (tuner.simulator._control) transcribed: ``rows(m)`` is the
    stencil row of step m; with derivative on measurement the reference's stencil is
    subtracted from the error's, as the simulator does."""
    kp, ki, kd = gains
    s = e1 = e2 = r1 = r2 = df = 0.0
    out = []
    for m, (em, rm) in enumerate(zip(e, ref), start=1):
        c = rows(m)
        s = s + c[0] * em + c[1] * e1 + c[2] * e2
        integ = s + c[3] * em + c[4] * e1 + c[5] * e2
        deriv = c[6] * em + c[7] * e1 + c[8] * e2
        if on_measurement:
            deriv = deriv - (c[6] * rm + c[7] * r1 + c[8] * r2)
        df = df + alpha * (deriv - df)
        out.append(kp * em + ki * integ + kd * df)
        e2, e1, r2, r1 = e1, em, r1, rm
    return np.array(out)


def _documented_difference(integral, derivative, g, e, h, gains, alpha):
    """``w_tf - w_tuner`` as to_control's docstring states it (g: the derivative's input)."""
    _, ki, kd = gains
    n = len(e)
    di = np.full(n, h / 2 * e[0]) if integral == "trapezoid" else np.zeros(n)
    dd = np.zeros(n)
    if derivative == "backward2":
        dd[0] = g[0] / h
    else:
        dd[0] = 3 * g[0] / (2 * h)
        dd[1] = (g[1] - 2 * g[0]) / (2 * h)
    ddf = np.zeros(n)
    prev = 0.0
    for m in range(n):
        prev = (1 - alpha) * prev + alpha * dd[m]
        ddf[m] = prev
    return ki * di + kd * ddf


@pytest.mark.parametrize("integral", ["trapezoid", "rectangle"])
@pytest.mark.parametrize("derivative", ["backward3", "backward2"])
@pytest.mark.parametrize("on", ["error", "measurement"])
@pytest.mark.parametrize("tf", [0.0, 0.03])
def test_controller_tf_is_the_steady_stencil_and_differs_as_documented(integral, derivative, on,
                                                                       tf):
    rng = np.random.default_rng(7)
    gains = (3.0, 2.0, 0.7)
    s = make_settings(integral=integral, derivative=derivative, derivative_on=on,
                      derivative_filter=tf)
    h, n = s.h, 40
    c = to_control(dict(zip(("kp", "ki", "kd"), gains)), s)
    assert c.dt == h
    ref = rng.normal(size=n)
    y = rng.normal(size=n)
    e = ref - y
    table = stencil_table(integral, derivative, n, h)
    alpha = h / (tf + h) if tf > 0 else 1.0
    tuner_w = _pid(lambda m: table[m], e, ref, gains, alpha, on == "measurement")
    steady_w = _pid(lambda m: table[STEADY_FROM], e, ref, gains, alpha, on == "measurement")
    if on == "error":
        assert c.input_labels == ["e"]
        tf_w = control.forced_response(c, inputs=e).outputs
    else:
        # channel by channel: python-control simulates a MIMO transfer function only
        # through slycot
        assert c.input_labels == ["r", "y"]
        tf_w = sum(control.forced_response(c[0, j], inputs=v).outputs
                   for j, v in enumerate((ref, y)))
    scale = np.abs(steady_w).max()
    np.testing.assert_allclose(tf_w, steady_w, rtol=0, atol=1e-12 * scale)
    g = e if on == "error" else -y
    want = _documented_difference(integral, derivative, g, e, h, gains, alpha)
    np.testing.assert_allclose(tf_w - tuner_w, want, rtol=0, atol=1e-12 * scale)
    # the difference is confined to the start-up where nothing carries it on
    if integral == "rectangle" and tf == 0.0:
        np.testing.assert_allclose(tf_w[2:], tuner_w[2:], rtol=0, atol=1e-12 * scale)


def test_controller_tf_leaves_out_zero_gain_terms():
    s = {"integral": "trapezoid", "derivative_filter": 0.05}
    pd = to_control({"kp": 2.0, "ki": 0.0, "kd": 0.5}, s)
    assert not np.any(np.isclose(control.poles(pd), 1.0))  # no integrator at ki = 0
    p = to_control({"kp": 2.0, "ki": 0.0, "kd": 0.0}, s)
    assert p.num_list[0][0].tolist() == [2.0] and p.den_list[0][0].tolist() == [1.0]
    pi = to_control({"kp": 2.0, "ki": 1.0, "kd": 0.0}, s)
    assert np.isclose(control.poles(pi), 1.0).sum() == 1


# ---------------------------------------------------------------------------
# the state-space assembly against python-control's own interconnection


@pytest.mark.parametrize("name,gains,overrides", LTI_CASES, ids=_ids(LTI_CASES))
def test_loop_is_the_interconnection_of_controller_and_sampled_plant(name, gains, overrides):
    s = make_settings(**overrides)
    c, p = to_control(gains, s), sampled_plant(s)
    if s.derivative_on == "error":
        blocks = [c, p, control.summing_junction(inputs=["r", "-y"], output="e", dt=s.h)]
    else:  # the 1x2 controller as its two channels (a MIMO tf needs slycot to convert)
        blocks = [p, control.summing_junction(inputs=["wr", "wy"], output="w", dt=s.h)]
        for j, (inp, out) in enumerate((("r", "wr"), ("y", "wy"))):
            blocks.append(control.tf(c.num_list[0][j], c.den_list[0][j], s.h, inputs=inp,
                                     outputs=out, name=out))
    ref = np.sin(np.arange(400) * 0.05) + 1.0
    cl = control.interconnect(blocks, inplist=["r"], outlist=["y", "w"], dt=s.h)
    want = control.forced_response(cl, inputs=ref).outputs
    # both from rest: the steady loop without the fictitious past
    got = control.forced_response(loop(gains, s), inputs=np.vstack([ref, 0 * ref])).outputs
    for i, what in enumerate(("y", "u")):
        _close(got[i], want[i], what)


@pytest.mark.parametrize("name,gains,overrides", LTI_CASES, ids=_ids(LTI_CASES))
def test_sampled_plant_is_the_frequency_models_plant(name, gains, overrides):
    s = make_settings(**overrides)
    p = sampled_plant(s)
    omega = np.geomspace(0.01, 0.99 * np.pi / s.h, 50)
    got = p(np.exp(1j * omega * s.h))
    np.testing.assert_allclose(got, frequency_model(s).plant(omega), rtol=1e-9)


def test_loop_start_is_the_documented_fictitious_past():
    # trapezoid, backward3 on the error: e_0 = 2e_1 - e_2, e_-1 = 5e_1 - 4e_2, S_0 = -h/2(e_1 + e_0)
    s = make_settings(integral="trapezoid", x0=0.25)
    u = _inputs(s)
    start = loop_start(PAPER, s)
    x = dict(zip(start.states, start.state(u)))
    res = simulate(**PAPER, settings=s)
    e1, e2 = res.e[0], res.e[1]
    assert x["z0"] == 0.25
    assert x["e_m-1"] == pytest.approx(2 * e1 - e2, rel=1e-12)
    assert x["e_m-2"] == pytest.approx(5 * e1 - 4 * e2, rel=1e-12)
    assert x["S"] == pytest.approx(-s.h / 2 * (3 * e1 - e2), rel=1e-12)


def test_loop_plant_argument_replaces_the_settings_plant():
    plant = Plant.from_control(control.tf([1.0], [1.0, 2.0]), delay=0.02)
    s = make_settings(integral="trapezoid")
    a = loop(PAPER, s, plant=plant)
    b = loop(PAPER, make_settings(s, plant=plant))
    for k in "ABCD":
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    # a plant's default plant step is h: the 20 ms delay is two steps
    assert a.state_labels == ["z0", "e_m-1", "e_m-2", "S", "v_m-1", "v_m-2"]


def test_bad_input():
    with pytest.raises(ValueError, match="^integral: the 'simpson-paper' rule alternates"):
        to_control(PAPER)
    with pytest.raises(ValueError, match="^w_max: wheel-speed saturation makes the loop nonlinear"):
        to_control(PAPER, {"integral": "trapezoid", "w_max": 5.0})
    with pytest.raises(ValueError, match="^accel_max: the acceleration limit"):
        loop(PAPER, {"integral": "trapezoid", "accel_max": 100.0})
    with pytest.raises(ValueError, match="^w_max:"):
        loop_start(PAPER, {"w_max": 5.0})
    with pytest.raises(ValueError, match="gains: missing kd"):
        loop({"kp": 1.0, "ki": 1.0}, {"integral": "trapezoid"})
    with pytest.raises(TypeError, match="unknown setting 'wmax'"):
        loop(PAPER, {"wmax": 1.0})
    with pytest.raises(ValueError, match="^x0: a plant other than the robot"):
        loop(PAPER, {"x0": 0.5}, plant={"tf": {"num": [1.0], "den": [1.0, 1.0]}})
    start = loop_start(PAPER, {"integral": "trapezoid"})
    with pytest.raises(ValueError, match=r"^u: must have shape \(2, n\)"):
        start.state(np.ones(5))
    with pytest.raises(ValueError, match="^u: must be finite"):
        start.state(np.array([[1.0, np.nan], [0.0, 0.0]]))


# ---------------------------------------------------------------------------
# --format control


def _module(text):
    ns = {}
    exec(compile(text, "tuner_pid_control.py", "exec"), ns)  # noqa: S102
    return ns


@pytest.mark.parametrize("name,gains,overrides", [LTI_CASES[0], LTI_CASES[4], LTI_CASES[5]],
                         ids=_ids([LTI_CASES[0], LTI_CASES[4], LTI_CASES[5]]))
def test_control_module_rebuilds_the_systems_exactly(name, gains, overrides):
    s = make_settings(**overrides)
    ns = _module(control_source(gains, s))
    pairs = [(ns["closed_loop"](), loop(gains, s)), (ns["plant"](), sampled_plant(s))]
    for got, want in pairs:
        for k in "ABCD":
            np.testing.assert_array_equal(getattr(got, k), getattr(want, k))
        assert got.state_labels == want.state_labels and got.dt == want.dt
        assert got.input_labels == want.input_labels
    c, want = ns["controller"](), to_control(gains, s)
    assert c.input_labels == want.input_labels and c.dt == want.dt
    for got_p, want_p in ((c.num_list, want.num_list), (c.den_list, want.den_list)):
        for a, b in zip(got_p[0], want_p[0]):
            np.testing.assert_array_equal(a, b)
    u = _inputs(s)
    np.testing.assert_array_equal(ns["initial_state"](u), loop_start(gains, s).state(u))
    # the header's guarantee, with the module alone
    resp = control.forced_response(ns["closed_loop"](), inputs=u,
                                   initial_state=ns["initial_state"](u))
    res = simulate(**gains, settings=s)
    _close(resp.outputs[0], res.x, "x")
    _close(resp.outputs[1], res.w, "w")
    text = control_source(gains, s)
    assert "Plant       (in this file" in text and max(map(len, text.splitlines())) <= 100
    assert not re.search(r"-0\.0[,)]", text)


def _flat(text):
    """The comment header as one line (comment markers and wrapping removed)."""
    return " ".join(line.lstrip("#").strip() for line in text.splitlines()
                    if line.startswith("#")).replace("  ", " ")


def test_control_header_states_the_start_up_difference():
    text = _flat(control_source(PAPER, {"integral": "trapezoid"}))
    assert ("its command minus tuner's is ki*h/2*e_1 at every step (the running sum's half weight "
            "on e_1), plus kd*3*e_1/(2h) at m = 1 and kd*(e_2 - 2*e_1)/(2h) at m = 2;") in text
    text = _flat(control_source(PAPER, {"integral": "rectangle", "derivative": "backward2",
                                        "derivative_filter": 0.02}))
    assert ("0 from the integral (the same left sum), plus kd*e_1/h at m = 1 (the derivative "
            "kick) (filtered: that part decays by 1 - alpha per step);") in text


def test_cli_export_control(tmp_path, capsys):
    base = ["export", "--kp", "10.8", "--ki", "17.7", "--kd", "3.2", "--format", "control"]
    out = tmp_path / "tuner_pid_control.py"
    assert main(base + ["--integral", "trapezoid", "--out", str(out)]) == 0
    assert out.read_text() == export_text("control", PAPER, {"integral": "trapezoid"})
    assert "python-control systems" in capsys.readouterr().out
    assert _module(out.read_text())["closed_loop"]().nstates == 4
    bad = tmp_path / "bad.py"
    for extra, needle in ((["--integral", "trapezoid", "--w-max", "5"],
                           "w_max: wheel-speed saturation makes the loop nonlinear"),
                          (["--integral", "rectangle", "--accel-max", "50"],
                           "accel_max: the acceleration limit makes the loop nonlinear")):
        code = main(base + extra + ["--out", str(bad)])
        err = capsys.readouterr().err
        assert code == 2 and needle in err and err.count("\n") == 1, err
        assert "Traceback" not in err and not bad.exists()


@pytest.mark.parametrize("overrides", [{}, {"integral": "simpson", "dt_kin": 0.01}])
def test_control_format_of_a_simpson_loop_is_the_lifted_loop(tmp_path, capsys, overrides):
    # the paper's own settings: no transfer function, so the module holds the exact
    # period-2 lifted loop (dt = 2h), which reproduces tuner simulate from sample 2 on
    flags = [f"--{k.replace('_', '-')}" for k in overrides]
    values = [str(v) for v in overrides.values()]
    out = tmp_path / "tuner_pid_control.py"
    argv = ["export", "--kp", "10.8", "--ki", "17.7", "--kd", "3.2", "--format", "control",
            "--out", str(out)] + [x for pair in zip(flags, values) for x in pair]
    assert main(argv) == 0
    capsys.readouterr()
    text = out.read_text()
    assert "dt = 2h" in text and "no transfer function" in text
    mod = _module(text)
    sys = mod["closed_loop"]()
    s = make_settings(**overrides)
    assert sys.dt == pytest.approx(2 * s.h)
    with pytest.raises(NotImplementedError, match="2-periodic"):
        mod["controller"]()
    u = _inputs(s)
    lifted = mod["stack_inputs"](u)
    resp = control.forced_response(sys, inputs=lifted, initial_state=mod["initial_state"](u))
    y = np.asarray(resp.outputs)
    res = simulate(**PAPER, settings=s)
    pairs = lifted.shape[1]
    x_sim = res.x[2:2 + 2 * pairs].reshape(pairs, 2).T
    w_sim = res.w[2:2 + 2 * pairs].reshape(pairs, 2).T
    _close(np.vstack([y[0], y[2]]), x_sim, "x")
    _close(np.vstack([y[1], y[3]]), w_sim, "w")


# ---------------------------------------------------------------------------
# documentation


@pytest.mark.parametrize("module", ["tuner.export.systems", "tuner.export.control_module"])
def test_docstring_examples_run(module):
    result = doctest.testmod(importlib.import_module(module), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


def test_docs_control_section_examples_run(tmp_path, monkeypatch):
    # every python block of docs/export.md's python-control section runs, in order
    text = (ROOT / "docs" / "export.md").read_text()
    section = text.split("\n## python-control")[1].split("\n## ")[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(blocks) >= 2
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))  # the written module imports from the folder
    namespace = {}
    for block in blocks:
        exec(compile(block, "docs/export.md", "exec"), namespace)  # noqa: S102
