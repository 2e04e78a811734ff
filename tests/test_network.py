"""Several loops and nonlinear plants (issue 22): the network against the single loop,
python-control's interconnection, scipy's integrator and exact Jacobians."""

import math
from dataclasses import replace

import control
import numpy as np
import pytest
from hypothesis import given, settings as hsettings, strategies as st
from scipy.integrate import solve_ivp

from tuner import simulate
from tuner.models.kinematics import bearing, follower_rates, hand_in_robot_frame
from tuner.network import Controller, Network, NetworkError
from tuner.network_sim import simulate_network, simulate_network_many
from tuner.nonlinear import integrate, linearize, nonlinear_plant
from tuner.robot_plane import follower, robot_plant

PAPER = dict(h=0.01, horizon=30.0, dt_kin=0.02, integrator="euler", substeps=1,
             integral="simpson-paper", start="at-rest")


def _pendulum(t, x, u, p):
    return np.array([x[1], -p[0] * np.sin(x[0]) - p[1] * x[1] + u[0]])


# -- the paper's loop is one configuration, bit for bit ---------------------------------

@pytest.mark.parametrize("case", [
    dict(gains=(10.8, 17.7, 3.2), kw={}),
    dict(gains=(5.0, 17.7, 3.2), kw={}),
    dict(gains=(10.8, 17.7, 5.1), kw={}),  # the paper's unstable figure
    dict(gains=(10.8, 17.7, 3.2), kw=dict(reference_shape="ramp", ramp_speed=0.05)),
    dict(gains=(10.8, 17.7, 3.2), kw=dict(w_max=8.0, anti_windup="none")),
], ids=["baseline", "kp5", "kd5.1", "ramp", "wheel-limit"])
def test_a_hand_on_a_line_ahead_is_the_papers_loop_bit_for_bit(case):
    ref = simulate(*case["gains"], **case["kw"])
    w_max = case["kw"].get("w_max", math.inf)
    net = follower(ref.ref, 0.0, distance=case["gains"], heading=(3.0, 1.0, 0.5),
                   w_max=w_max, **PAPER)
    res = simulate_network(net)
    assert np.array_equal(res.y["x"], ref.x)
    assert np.array_equal(res.command["distance"], ref.w[:net.steps]) or w_max < math.inf
    assert not np.any(res.y["y"]) and not np.any(res.y["heading"])
    if not case["kw"].get("reference_shape"):
        # a step of the hand: the distance loop's output ahead = R - x mirrors x
        assert res.metrics["distance"].overshoot == ref.metrics.overshoot


# -- a single loop around a linear plant is the single-loop simulator ------------------

_SISO = [
    ({"tf": {"num": [1.0], "den": [1.0, 1.0]}}, dict(integral="trapezoid", derivative_filter=0.05)),
    ({"tf": {"num": [2.0], "den": [1.0, 3.0, 3.0, 1.0]}},
     dict(integral="simpson", derivative="backward2", w_max=1.2, anti_windup="clamping",
          start="at-rest")),
    ({"tf": {"num": [1.0, 1.0], "den": [1.0, 0.4, 1.0]}},
     dict(integral="rectangle", w_max=2.0, anti_windup="none", derivative_filter=0.1, start="running")),
    # the actuator: a rate limit that binds, then a lag
    ({"tf": {"num": [2.0], "den": [1.0, 3.0, 3.0, 1.0]}},
     dict(integral="trapezoid", w_max=1.5, accel_max=3.0, motor_tau=0.2, derivative_filter=0.05)),
]


@pytest.mark.parametrize("plant,kw", _SISO, ids=["lag-filter", "lag3-clamping", "resonant",
                                                  "rate-lag"])
def test_one_controller_around_a_linear_plant_is_the_single_loop(plant, kw):
    gains = (1.3, 0.7, 0.2)
    ref = simulate(*gains, plant=plant, horizon=12.0, dt_kin=0.01, **kw)
    s = ref.settings
    sys = control.tf(plant["tf"]["num"], plant["tf"]["den"], inputs="u", outputs="y")
    c = Controller("pid", measures="y", setpoint=1.0, drives="u", kp=gains[0], ki=gains[1],
                   kd=gains[2], integral=s.integral, derivative=s.derivative, tf=s.derivative_filter,
                   limit=kw.get("w_max", math.inf), anti_windup=kw.get("anti_windup",
                                                                       "clamping"),
                   rate_limit=kw.get("accel_max", math.inf), lag=kw.get("motor_tau", 0.0))
    res = simulate_network(Network(sys, [c], horizon=12.0, start=s.start))
    if "accel_max" in kw:  # the rate limit binds: the command jumps, the input cannot
        assert res.command["pid"][0] == 1.5
        assert np.max(np.abs(np.diff(res.u["u"], prepend=0.0))) <= 3.0 * 0.01 * (1 + 1e-12)
    scale = np.max(np.abs(ref.x))
    assert np.max(np.abs(res.y["y"] - ref.x)) <= 1e-12 * scale
    assert np.max(np.abs(res.command["pid"] - ref.w[:len(res.command["pid"])])) <= 1e-12 * max(
        1.0, np.max(np.abs(ref.w)))


# -- a cascade is python-control's discrete interconnection ---------------------------

def _cascade_plant():
    inner = control.tf(3, [1, 2], inputs="v", outputs="y1")
    outer = control.tf(10, [1, 3, 3, 1], inputs="y1", outputs="y2")
    load = control.summing_junction(["u", "d"], "v")
    return control.interconnect([load, inner, outer], inputs=["u", "d"], outputs=["y1", "y2"])


def test_a_cascade_is_python_controls_interconnection():
    h, horizon = 0.05, 40.0
    outer_g, inner_g = (0.08, 0.05), (0.6, 1.5)
    n = int(round(horizon / h))
    t = np.arange(n + 1) * h
    load = np.where(t >= 20.0, -0.5, 0.0)
    net = Network(_cascade_plant(), [
        Controller("outer", measures="y2", setpoint="r", kp=outer_g[0], ki=outer_g[1]),
        Controller("inner", measures="y1", setpoint="outer", drives="u", kp=inner_g[0],
                   ki=inner_g[1]),
    ], signals={"r": 1.0, "load": load}, inputs={"d": "load"}, h=h, horizon=horizon)
    res = simulate_network(net)

    # independently: the sampled plant and the trapezoid PIs as discrete transfer functions
    plant_d = control.sample_system(_cascade_plant(), h, method="zoh")

    def pi(kp, ki, e, c):
        return control.tf([kp + ki * h / 2, -kp + ki * h / 2], [1, -1], h, inputs=e, outputs=c)

    e_out = control.summing_junction(["r", "-y2"], "e2", dt=h)
    e_in = control.summing_junction(["c2", "-y1"], "e1", dt=h)
    loop = control.interconnect([plant_d, e_out, e_in, pi(*outer_g, "e2", "c2"),
                                 pi(*inner_g, "e1", "u")], inputs=["r", "d"],
                                outputs=["y1", "y2", "u"])
    want = control.forced_response(loop, t, np.vstack([np.ones_like(t), load]))
    scale = np.max(np.abs(want.outputs[1]))
    assert np.max(np.abs(res.y["y2"] - want.outputs[1])) <= 1e-9 * scale
    assert np.max(np.abs(res.y["y1"] - want.outputs[0])) <= 1e-9 * scale
    assert np.max(np.abs(res.u["u"] - want.outputs[2][:n])) <= 1e-9 * np.max(np.abs(res.u["u"]))
    # the inner set-point is the outer command, sample for sample
    assert np.array_equal(res.setpoint["inner"], res.command["outer"])


def test_a_batch_is_each_run():
    net = Network(_cascade_plant(), [
        Controller("outer", measures="y2", setpoint=1.0),
        Controller("inner", measures="y1", setpoint="outer", drives="u", limit=2.0),
    ], inputs={"d": 0.0}, h=0.05, horizon=20.0)
    gains = np.array([[[0.08, 0.05, 0.0], [0.6, 1.5, 0.0]],
                      [[0.1, 0.04, 0.2], [1.0, 2.0, 0.05]],
                      [[0.3, 0.3, 0.0], [2.0, 0.0, 0.0]]])
    many = simulate_network_many(net, gains)
    for g, m in zip(gains, many):
        one = simulate_network(net, g).metrics
        for k, v in one.items():  # numpy's sum may split differently by alignment
            assert v.iae == pytest.approx(m[k].iae, rel=1e-14)
            assert v.overshoot == pytest.approx(m[k].overshoot, rel=1e-14, abs=1e-14)


# -- nonlinear plants between samples -------------------------------------------------

def _held_reference(rhs, x0, u, h):
    xs = [np.asarray(x0, float)]
    for k in range(u.shape[0]):
        sol = solve_ivp(lambda t, x: rhs(t, x, u[k]), (k * h, (k + 1) * h), xs[-1],
                        method="DOP853", rtol=1e-12, atol=1e-12)
        xs.append(sol.y[:, -1])
    return np.asarray(xs)


def test_rk4_is_solve_ivp_on_a_pendulum():
    plant = nonlinear_plant(_pendulum, states=["angle", "rate"], inputs=["torque"],
                            params=[9.81, 0.2], x0=[2.5, 0.0])
    assert plant.compiled
    h = 0.05
    u = (0.8 * np.sin(0.7 * np.arange(200) * h))[:, None]
    got = integrate(plant, u, h, substeps=4)
    want = _held_reference(lambda t, x, uk: _pendulum(t, x, uk, [9.81, 0.2]), [2.5, 0.0], u, h)
    assert np.max(np.abs(got - want)) <= 1e-6 * np.max(np.abs(want))


def test_rk4_is_solve_ivp_on_the_unicycle():
    plant = robot_plant(x0=(0.2, -0.1, 0.3))
    h = 0.02
    k = np.arange(400)
    u = np.column_stack([12 + 6 * np.sin(0.9 * k * h), 10 - 5 * np.cos(0.4 * k * h),
                         np.zeros_like(k), np.zeros_like(k)]).astype(float)
    got = integrate(plant, u, h, substeps=2)
    p = np.array(plant.params)
    want = _held_reference(lambda t, x, uk: follower_rates(t, x, uk, p), plant.x0, u, h)
    assert np.max(np.abs(got - want)) <= 1e-6 * np.max(np.abs(want))


def _pendulum_network(plant, **kw):
    return Network(plant, [Controller("angle", measures="angle", setpoint=0.5, drives="torque",
                                      kp=30.0, ki=40.0, kd=6.0, limit=8.0, tf=0.02)],
                   h=0.02, horizon=8.0, **kw)


def test_the_numpy_path_and_a_nonlinear_iosystem_are_the_compiled_plant():
    args = dict(states=["angle", "rate"], inputs=["torque"], params=[9.81, 0.2], x0=[2.5, 0.0])
    fast = simulate_network(_pendulum_network(nonlinear_plant(_pendulum, **args)))
    slow_plant = nonlinear_plant(_pendulum, compile=False, **args)
    assert not slow_plant.compiled and slow_plant.vectorised
    slow = simulate_network(_pendulum_network(slow_plant))
    sys = control.nlsys(lambda t, x, u, params: _pendulum(t, x, u, [params["g"], params["c"]]),
                        None, states=["angle", "rate"], inputs=["torque"],
                        outputs=["angle", "rate"], params={"g": 9.81, "c": 0.2})
    nl = simulate_network(_pendulum_network(sys, x0=[2.5, 0.0]))
    for other in (slow, nl):
        assert np.max(np.abs(other.y["angle"] - fast.y["angle"])) <= 1e-10
    assert abs(fast.y["angle"][-1] - 0.5) < 1e-3  # the loop works: it holds the set-point


def test_a_function_numba_cannot_compile_warns_and_runs_on_numpy():
    from scipy.special import erf

    def odd(t, x, u, p):  # scipy.special: numba cannot compile it
        return np.array([x[1], -erf(x[0]) + u[0]])

    from tuner.nonlinear import NonlinearPlantWarning
    with pytest.warns(NonlinearPlantWarning, match="numba cannot compile"):
        plant = nonlinear_plant(odd, states=["angle", "rate"], inputs=["torque"])
    assert not plant.compiled and plant.compile_error
    res = simulate_network(Network(plant, [Controller("c", measures="angle", setpoint=0.3,
                                                      drives="torque", kp=5.0, kd=2.0)],
                                   h=0.05, horizon=1.0))
    assert np.all(np.isfinite(res.y["angle"]))


# -- linearisation --------------------------------------------------------------------

def test_linearize_is_the_exact_jacobian():
    plant = nonlinear_plant(_pendulum, states=2, inputs=1, params=[9.81, 0.2])
    sys = linearize(plant, [0.7, -0.3], [0.4])
    np.testing.assert_allclose(sys.A, [[0, 1], [-9.81 * math.cos(0.7), -0.2]], atol=1e-8)
    np.testing.assert_allclose(sys.B, [[0], [1]], atol=1e-9)
    ref = control.linearize(control.nlsys(lambda t, x, u, p: _pendulum(t, x, u, [9.81, 0.2]),
                                          None, states=2, inputs=1, outputs=2),
                            [0.7, -0.3], [0.4])
    np.testing.assert_allclose(sys.A, ref.A, atol=1e-5)

    robot = robot_plant()
    x, u = np.array([0.4, 0.2, 0.6]), np.array([9.0, 7.0, 1.5, 0.8])
    lin = linearize(robot, x, u)
    r, b = robot.params
    v = 0.5 * r * (u[0] + u[1])
    np.testing.assert_allclose(lin.A, [[0, 0, -v * math.sin(0.6)], [0, 0, v * math.cos(0.6)],
                                       [0, 0, 0]], atol=1e-8)
    np.testing.assert_allclose(lin.B[:, :2], [[r / 2 * math.cos(0.6)] * 2,
                                              [r / 2 * math.sin(0.6)] * 2,
                                              [r / (2 * b), -r / (2 * b)]], atol=1e-8)
    # the output map: d(ahead)/d(hand_x) = cos(heading)
    assert abs(lin.D[0, 2] - math.cos(0.6)) < 1e-8


@hsettings(max_examples=80, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3.1, 3.1), st.floats(-3, 3),
       st.floats(-3, 3))
def test_the_hand_seen_from_the_robot_puts_it_back_in_the_plane(x, y, th, hx, hy):
    ahead, left = hand_in_robot_frame(x, y, th, hx, hy)
    back = (x + ahead * math.cos(th) - left * math.sin(th),
            y + ahead * math.sin(th) + left * math.cos(th))
    assert abs(back[0] - hx) < 1e-12 and abs(back[1] - hy) < 1e-12
    b = bearing(ahead, left)
    assert abs(b) <= math.pi / 2 + 1e-15
    if abs(ahead) > 1e-9:
        assert abs(b - math.atan(left / ahead)) < 1e-12


# -- what cannot be simulated is refused in one line ------------------------------------

def _siso():
    return control.tf(1, [1, 1], inputs="u", outputs="y")


@pytest.mark.parametrize("build,match", [
    (lambda: Network(_siso(), [Controller("a", measures="y", setpoint="b"),
                               Controller("b", measures="y", setpoint="a", drives="u")]),
     "set-points form a cycle"),
    (lambda: Network(_cascade_plant(), [Controller("c", measures="y2", drives="u")]),
     "plant input 'd' is unconnected"),
    (lambda: Network(_siso(), [Controller("c", measures="z", drives="u")]),
     "measures: unknown output 'z'"),
    (lambda: Network(control.ss(-1, 1, 1, 0.5, inputs="u", outputs="y"),
                     [Controller("c", measures="y", drives="u")]), "algebraic loop"),
    (lambda: Network(_siso(), [Controller("c", measures="y", setpoint="r", drives="u")],
                     signals={"r": np.ones(5)}, horizon=1.0), "signals: r: expected 101 values"),
    (lambda: Network(_siso(), [Controller("c", measures="y", drives="u")], inputs={"u": 1.0}),
     "'u' is driven by controller 'c' and also given a signal"),
    (lambda: Network(_cascade_plant(), [Controller("o", measures="y2"),
                                        Controller("c", measures="y1", drives="u")],
                     inputs={"d": 0.0}), "controller 'o': drives no input and sets no"),
    (lambda: Network(_siso(), [Controller("c", measures="y", drives="u", limit=-1)]),
     "limit: expected a value > 0"),
    (lambda: Network(_siso(), [Controller("c", measures="y", drives="u")], integrator="rk5"),
     "integrator: unknown method"),
    (lambda: Network(_siso(), [Controller("c", measures="y", drives="u", kp=float("nan"))]),
     "kp: expected a finite number"),
    (lambda: simulate_network(Network(_siso(), [Controller("c", measures="y", drives="u")]),
                              np.ones((2, 2, 3))), "gains: expected shape"),
])
def test_a_network_that_cannot_be_simulated_is_one_line(build, match):
    with pytest.raises(NetworkError, match=match) as info:
        build()
    assert "\n" not in str(info.value)


# -- stability and margins: the single loop's, and python-control's open loop -----------

@pytest.mark.parametrize("integral", ["trapezoid", "simpson-paper", "rectangle"])
@pytest.mark.parametrize("gains", [(1.3, 0.7, 0.2), (0.5, 0.0, 0.0), (3.0, 2.0, 1.0)])
def test_one_loops_stability_and_margins_are_the_single_loops(integral, gains):
    from tuner.frequency import margins
    from tuner.network_analysis import loop_margins, stability
    from tuner.stability import spectral_radius

    plant = {"tf": {"num": [2.0], "den": [1.0, 3.0, 3.0, 1.0]}}
    sys = control.tf([2.0], [1.0, 3.0, 3.0, 1.0], inputs="u", outputs="y")
    net = Network(sys, [Controller("pid", measures="y", drives="u", kp=gains[0], ki=gains[1],
                                   kd=gains[2], tf=0.05)], horizon=1.0, integral=integral)
    settings = dict(plant=plant, dt_kin=0.01, derivative_filter=0.05, integral=integral)
    st = stability(net)
    assert st.spectral_radius == pytest.approx(spectral_radius(*gains, **settings), rel=1e-12)
    assert st.label == "exact"
    if integral == "simpson-paper":
        with pytest.raises(NetworkError, match="period 2"):
            loop_margins(net)
        return
    got, want = loop_margins(net)["pid"], margins(*gains, **settings)
    for key in ("gain_margin", "phase_margin", "ms", "mt"):
        assert getattr(got, key) == pytest.approx(getattr(want, key), rel=1e-9)


def test_an_actuator_lag_is_in_the_loops_stability_as_the_single_loops():
    """A lag (a state of the loop) moves the spectral radius exactly as the single loop's
    motor lag does; a rate limit is left out (small signal), as the single loop's."""
    from tuner.network_analysis import stability
    from tuner.stability import spectral_radius

    plant = {"tf": {"num": [2.0], "den": [1.0, 3.0, 3.0, 1.0]}}
    sys = control.tf([2.0], [1.0, 3.0, 3.0, 1.0], inputs="u", outputs="y")
    for gains in ((1.3, 0.7, 0.2), (3.0, 2.0, 1.0)):
        net = Network(sys, [Controller("pid", measures="y", drives="u", kp=gains[0],
                                       ki=gains[1], kd=gains[2], lag=0.3, rate_limit=5.0)],
                      horizon=1.0)
        want = spectral_radius(*gains, plant=plant, dt_kin=0.01, motor_tau=0.3)
        assert want != pytest.approx(spectral_radius(*gains, plant=plant, dt_kin=0.01), rel=1e-6)
        assert stability(net).spectral_radius == pytest.approx(want, rel=1e-12)


def test_a_cascades_margins_are_python_controls_open_loops():
    from tuner.network_analysis import loop_margins, stability

    h = 0.05
    outer_g, inner_g = (0.08, 0.05), (0.6, 1.5)
    net = Network(_cascade_plant(), [
        Controller("outer", measures="y2", setpoint="r", kp=outer_g[0], ki=outer_g[1]),
        Controller("inner", measures="y1", setpoint="outer", drives="u", kp=inner_g[0],
                   ki=inner_g[1]),
    ], signals={"r": 1.0}, inputs={"d": 0.0}, h=h, horizon=1.0)
    plant_d = control.sample_system(_cascade_plant(), h, method="zoh")

    def pi(kp, ki, e, c):
        return control.tf([kp + ki * h / 2, -kp + ki * h / 2], [1, -1], h, inputs=e, outputs=c)

    def system(cut):
        # the loop opened at `cut`: v drives its consumers, its controller's output is w
        e_out = control.summing_junction(["r", "-y2"], "e2", dt=h)
        c2 = "w" if cut == "outer" else "c2"
        e_in = control.summing_junction(["v" if cut == "outer" else "c2", "-y1"], "e1", dt=h)
        c1 = "w" if cut == "inner" else "u"
        parts = [plant_d, e_out, e_in, pi(*outer_g, "e2", c2), pi(*inner_g, "e1", c1)]
        if cut == "inner":
            parts.append(control.summing_junction(["v"], "u", dt=h))
        return control.interconnect(parts, inputs=["v", "r", "d"], outputs=["w", "y2"])

    closed = control.interconnect(
        [plant_d, control.summing_junction(["r", "-y2"], "e2", dt=h),
         control.summing_junction(["c2", "-y1"], "e1", dt=h), pi(*outer_g, "e2", "c2"),
         pi(*inner_g, "e1", "u")], inputs=["r", "d"], outputs=["y2"])
    assert stability(net).spectral_radius == pytest.approx(np.max(np.abs(closed.poles())),
                                                           rel=1e-9)
    got = loop_margins(net)
    w = np.logspace(-4, np.log10(np.pi / h * (1 - 1e-9)), 20000)
    for cut in ("outer", "inner"):
        loop = -control.frequency_response(system(cut)[0, 0], w).complex.ravel()
        ms = np.max(np.abs(1 / (1 + loop)))
        assert got[cut].ms == pytest.approx(ms, rel=1e-4)  # a grid of 20000 points
        assert got[cut].ms >= ms * (1 - 1e-12)  # refined: never below the grid's


def test_local_stability_of_a_nonlinear_plant_is_its_linearisations():
    from tuner.network_analysis import OperatingPoint, stability

    args = dict(states=["angle", "rate"], inputs=["torque"], params=[9.81, 0.2], x0=[0.5, 0.0])
    plant = nonlinear_plant(_pendulum, **args)
    hold = 9.81 * math.sin(0.5)  # the torque that holds 0.5 rad
    op = OperatingPoint(x=(0.5, 0.0), u=(hold,))
    got = stability(_pendulum_network(plant), operating_point=op)
    lin = linearize(plant, op.x, op.u)
    want = stability(_pendulum_network(control.ss(lin.A, lin.B, lin.C, lin.D,
                                                  inputs=["torque"],
                                                  outputs=["angle", "rate"])))
    assert got.local and not want.local and got.label.startswith("local")
    # RK4's Jacobian against the exact hold of the Jacobian: RK4's error only
    assert got.spectral_radius == pytest.approx(want.spectral_radius, abs=1e-8)
    with pytest.raises(NetworkError, match="operating_point: a nonlinear plant"):
        stability(_pendulum_network(plant))


def test_the_kernels_metrics_are_compute_metrics_of_the_stored_run():
    """Each loop's metrics, accumulated inside the kernel, against tuner.metrics'
    compute_metrics of the stored trajectories (the inner loop's set-point moves with
    the outer command; one run settles, one does not, one diverges)."""
    from tuner.metrics import compute_metrics

    net = Network(_cascade_plant(), [
        Controller("outer", measures="y2", setpoint=1.0),
        Controller("inner", measures="y1", setpoint="outer", drives="u"),
    ], inputs={"d": 0.3}, h=0.05, horizon=30.0)
    gains = np.array([[[0.08, 0.05, 0.0], [0.6, 1.5, 0.0]],    # settles
                      [[0.02, 0.002, 0.0], [0.3, 0.1, 0.0]],   # too slow to settle
                      [[3.0, 3.0, 0.0], [5.0, 0.0, 0.0]]])     # diverges
    many = simulate_network_many(net, gains)
    assert [m["outer"].settled for m in many] == [True, False, False]
    assert many[2]["outer"].diverged and not many[0]["outer"].diverged
    for g, m in zip(gains, many):
        res = simulate_network(net, g)
        for i, loop in enumerate(("outer", "inner")):
            y = res.y["y2" if loop == "outer" else "y1"]
            r = np.append(res.setpoint[loop], res.setpoint[loop][-1])
            # the inner loop's set-point is the outer command: its step is its excursion
            size = None if loop == "outer" else float(np.max(np.abs(r - y[0])))
            with np.errstate(all="ignore"):
                want = compute_metrics(res.t, y, r, res.command[loop], size=size)
            got = m[loop]
            assert got.settled == want.settled and got.diverged == want.diverged
            for name in ("overshoot", "peak_time", "settling_time", "rise_time",
                         "steady_state_error", "iae", "ise", "itae", "effort", "peak_w"):
                a, b = getattr(got, name), getattr(want, name)
                if b is None or not np.isfinite(b):
                    assert a is None or not np.isfinite(a) or a == b, name
                else:
                    assert a == pytest.approx(b, rel=1e-12, abs=1e-300), (loop, name)
            assert got.w_std == pytest.approx(want.w_std, rel=1e-6, abs=1e-12)


# -- hand paths --------------------------------------------------------------------------

def test_hand_paths_are_the_curves_they_name():
    from tuner.robot_plane import hand_path

    t = np.linspace(0.0, 24.0, 2401)
    x, y = hand_path("circle", t, start=1.0, radius=0.5, period=12.0)
    assert np.allclose(np.hypot(x - 1.0, y - 0.5), 0.5, rtol=0, atol=1e-12)
    assert (x[0], y[0]) == (1.0, 0.0)
    assert (x[300], y[300]) == (pytest.approx(1.5), pytest.approx(0.5))  # a quarter lap
    x, y = hand_path("figure_eight", t, start=1.0, radius=0.8, period=12.0)
    u = x - 1.0  # Gerono's lemniscate of half-width a = 0.8: y^2 = u^2 (1 - u^2/a^2)
    assert np.allclose(y ** 2, u ** 2 * (1 - u ** 2 / 0.64), rtol=0, atol=1e-12)
    assert np.max(u) == pytest.approx(0.8) and np.max(y) == pytest.approx(0.4)
    x, y = hand_path("sidestep", t, start=2.0, speed=0.1, offset=-0.2, at=5.0)
    assert np.all(y[t < 5.0] == 0.0) and np.all(y[t >= 5.0] == -0.2)
    assert x[-1] == pytest.approx(2.0 + 0.1 * 24.0)
    for kw, match in ((dict(kind="spiral"), "kind: unknown path 'spiral'"),
                      (dict(kind="circle", radius=0.0), "radius: expected a finite number > 0"),
                      (dict(kind="line", speed=float("nan")), "speed: expected a finite")):
        with pytest.raises(ValueError, match=match):
            hand_path(t=t, **kw)


def test_a_recorded_path_is_interpolated_and_must_cover_the_run(tmp_path):
    from tuner.errors import InputError
    from tuner.robot_plane import read_path

    f = tmp_path / "hand.csv"
    f.write_text("t,x,y\n0,1.0,0.0\n1,2.0,0.5\n2,2.0,1.5\n")
    x, y = read_path(f, [0.0, 0.5, 1.5, 2.0])
    assert list(x) == [1.0, 1.5, 2.0, 2.0] and list(y) == [0.0, 0.25, 1.0, 1.5]
    with pytest.raises(InputError, match="covers t = 0 .. 2 s; the run needs 0 .. 3 s"):
        read_path(f, [0.0, 3.0])
    f.write_text("t,x,z\n0,1,0\n1,2,0\n")
    with pytest.raises(InputError, match="hand.csv"):
        read_path(f, [0.0, 1.0])


@hsettings(max_examples=60)
@given(st.integers(min_value=2, max_value=40), st.integers(min_value=0, max_value=2 ** 31),
       st.sampled_from(["step", "still", "reverse", "moving"]), st.booleans())
def test_the_kernels_accumulators_are_compute_metrics(n, seed, shape, inner):
    """tuner.network_sim._accumulate (what the kernel sums per loop) against
    compute_metrics on random trajectories: a step up, a reference that does not move,
    a step down, a reference that moves every sample; as an outer loop (its step
    ``|r_N - y_0|``) and as a cascade's inner loop (its set-point's excursion)."""
    from tuner.metrics import compute_metrics, from_accumulators
    from tuner.network_sim import _BAND, _accumulate

    rng = np.random.default_rng(seed)
    h = 0.1
    t = np.arange(n + 1) * h
    r = {"step": np.ones(n), "still": np.zeros(n), "reverse": -2.0 * np.ones(n),
         "moving": rng.normal(size=n)}[shape]
    y = np.cumsum(rng.normal(scale=0.3, size=n + 1)) + (r[-1] if rng.random() < 0.5 else 0.0)
    w = rng.normal(size=n)
    acc = np.zeros(15)
    _accumulate(y, r, w, _BAND, acc, inner)
    size = float(np.max(np.abs(r - y[0]))) if inner else None
    got = from_accumulators(acc[None], n, h, r[-1], y[0],
                            size=None if size is None else np.array([size]))
    want = compute_metrics(t, y, np.append(r, r[-1]), w, band=_BAND, size=size)
    for name in ("overshoot", "peak_time", "steady_state_error", "iae", "ise", "itae", "effort",
                 "peak_w"):
        assert got[name][0] == pytest.approx(getattr(want, name), rel=1e-12, abs=1e-12), name
    for name in ("settling_time", "rise_time"):
        value = getattr(want, name)
        assert (np.isnan(got[name][0]) if value is None else
                got[name][0] == pytest.approx(value, rel=1e-12)), name
    assert bool(got["settled"][0]) == want.settled
    assert got["w_std"][0] == pytest.approx(want.w_std, rel=1e-9, abs=1e-12)


# -- multi-rate: a controller stepping every few samples ---------------------------------

def _slow_cascade(every, h, horizon=12.0, **inner):
    outer = Controller("outer", measures="y2", setpoint="r", kp=0.5, ki=0.1, kd=0.3, tf=0.2,
                       every=every)
    inner = Controller("inner", measures="y1", setpoint="outer", drives="u", kp=3.2, ki=14.8,
                       limit=1.5, **{"every": every, "rate_limit": 4.0, **inner})
    return Network(_cascade_plant(), [outer, inner], signals={"r": 1.0}, inputs={"d": 0.0},
                   h=h, horizon=horizon, integral="trapezoid")


def test_controllers_all_every_three_samples_are_the_network_at_three_times_h():
    """Every controller stepping every 3 samples of h is the network sampled at 3h at the
    common samples: the plant's zero-order hold over 3h either way (to rounding), the
    rules, filter and rate limit at the controller's own step; the commands are held in
    between, and the lifted stability is the same."""
    from tuner.network_analysis import stability

    fine, coarse = _slow_cascade(3, 0.01), _slow_cascade(1, 0.03)
    a, b = simulate_network(fine), simulate_network(coarse)
    for name in ("y1", "y2"):
        scale = np.max(np.abs(b.y[name]))
        assert np.max(np.abs(a.y[name][::3] - b.y[name])) <= 1e-9 * scale
    held = a.command["inner"].reshape(-1, 3)
    assert np.array_equal(held, np.repeat(held[:, :1], 3, axis=1))
    assert np.max(np.abs(np.diff(b.u["u"], prepend=0.0))) == pytest.approx(4.0 * 0.03)  # binds
    for gains in (None, {"outer.kp": 3.0, "inner.kp": 9.0}):
        want = stability(coarse, gains).spectral_radius
        assert stability(fine, gains).spectral_radius == pytest.approx(want, rel=1e-9)


def test_a_mixed_rate_cascades_lifted_stability_is_what_its_simulation_does():
    """An outer loop 4 times slower than the inner one: the lifted map's spectral radius
    over the period decides whether the free response decays (checked by simulating far
    past the transient), on both sides of the boundary; margins are refused in one line."""
    from tuner.network_analysis import loop_margins, stability

    net = _slow_cascade(1, 0.02, horizon=60.0)
    net = replace(net, controllers=(replace(net.controllers[0], every=4, tf=0.0),
                                    replace(net.controllers[1], rate_limit=math.inf,
                                            limit=math.inf)))
    seen = set()
    for kp in (0.2, 0.5, 1.0, 2.0, 4.0):
        gains = {"outer.kp": kp, "outer.kd": 0.0}
        rho = stability(net, gains).spectral_radius
        if abs(rho - 1.0) < 1e-3:
            continue
        y = simulate_network(net, gains).y["y2"] - 1.0
        late = np.max(np.abs(y[-1000:])), np.max(np.abs(y[-2000:-1000]))
        assert (late[0] < late[1]) == (rho < 1.0), (kp, rho, late)
        seen.add(rho < 1.0)
    assert seen == {True, False}
    with pytest.raises(NetworkError, match="every: margins are defined for loops of one rate"):
        loop_margins(net)
