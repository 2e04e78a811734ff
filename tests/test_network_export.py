"""The Python export of a network: one class per controller and the mixing, run around
the sampled plant, equals the simulator (1e-12)."""

import math
import re
from dataclasses import replace

import control
import numpy as np
import pytest

from tests.c_harness import CC, run_harness
from tests.test_network import _cascade_plant
from tuner.export.network_module import network_c_source, network_python_source
from tuner.network import Controller, Network
from tuner.network_sim import simulate_network


def _closed_loop(net, source):
    """The exported module's Network around the plant sampled by python-control (zoh),
    sample for sample as the simulator orders them."""
    ns = {}
    exec(source, ns)
    ctl = ns["Network"]()
    sys = control.sample_system(net.plant.sys, net.plant_step, method="zoh")
    a, b, c, d = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    n = net.steps
    x = np.zeros(a.shape[0])
    inputs, outputs = net.input_names, net.output_names
    signals = {k: np.broadcast_to(np.asarray(v, float), (n + 1,)) for k, v in net.signals.items()}
    u = np.zeros(len(inputs))
    for name, src in net.inputs.items():
        u[inputs.index(name)] = float(src) if not isinstance(src, str) else 0.0
    ys, us = [], []
    for k in range(n):
        for name, src in net.inputs.items():
            if isinstance(src, str):
                u[inputs.index(name)] = signals[src][k]
        y = c @ x + d @ u
        got = ctl.step(dict(zip(outputs, y)), {s: float(v[k]) for s, v in signals.items()})
        for name, value in got.items():
            u[inputs.index(name)] = value
        ys.append(y)
        us.append(u.copy())
        x = a @ x + b @ u
    return np.array(ys), np.array(us)


def _mimo_plant():
    a = [[-1.0, 0.0, 0.0], [0.0, -2.0, 0.5], [0.0, 0.0, -0.5]]
    b = [[1.0, 0.0], [0.0, 1.0], [0.5, 1.0]]
    c = [[1.0, 0.0, 0.3], [0.0, 1.0, 0.4]]
    return control.ss(a, b, c, np.zeros((2, 2)), inputs=["ua", "ub"], outputs=["ya", "yb"])


_CASES = [
    lambda: Network(_cascade_plant(), [
        Controller("outer", measures="y2", setpoint="r", kp=0.13, ki=0.02, kd=0.05, tf=0.5),
        Controller("inner", measures="y1", setpoint="outer", drives="u", kp=3.2, ki=14.8,
                   limit=1.5)],
        signals={"r": 1.0, "load": np.where(np.arange(601) * 0.05 >= 10.0, 1.0, 0.0)},
        inputs={"d": "load"}, h=0.05, horizon=30.0),
    lambda: Network(_mimo_plant(), [
        Controller("sum", measures="ya", setpoint=1.0, drives={"ua": 0.5, "ub": 0.5}, kp=1.0,
                   ki=0.8, integral="simpson", derivative="backward2", kd=0.1),
        Controller("diff", measures="yb", setpoint=-0.5, drives={"ua": 1.0, "ub": -1.0},
                   kp=0.6, ki=0.5, action="reverse", anti_windup="none", limit=2.0)],
        input_limits={"ua": 1.2}, h=0.02, horizon=20.0, start="at-rest"),
    # rate limits that bind: the outer's on the inner set-point, the inner's on the input
    lambda: Network(_cascade_plant(), [
        Controller("outer", measures="y2", setpoint="r", kp=0.5, ki=0.1, rate_limit=0.2),
        Controller("inner", measures="y1", setpoint="outer", drives="u", kp=3.2, ki=14.8,
                   limit=1.5, rate_limit=0.8)],
        signals={"r": 1.0}, inputs={"d": 0.0}, h=0.05, horizon=20.0),
    # multi-rate: the outer loop every 4 samples, its filter and rate limit at its own step
    lambda: Network(_cascade_plant(), [
        Controller("outer", measures="y2", setpoint="r", kp=0.5, ki=0.1, kd=0.2, tf=0.3,
                   rate_limit=0.2, every=4),
        Controller("inner", measures="y1", setpoint="outer", drives="u", kp=3.2, ki=14.8,
                   limit=1.5)],
        signals={"r": 1.0}, inputs={"d": 0.0}, h=0.02, horizon=20.0),
]
_IDS = ["cascade-filter-clamping-load", "mimo-mixing-limits", "cascade-rate-limits",
        "multi-rate"]


@pytest.mark.parametrize("build", _CASES, ids=_IDS)
def test_the_exported_network_is_the_simulator(build):
    net = build()
    res = simulate_network(net)
    ys, us = _closed_loop(net, network_python_source(net))
    for i, name in enumerate(net.input_names):
        want = res.u[name]
        assert np.max(np.abs(us[:, i] - want)) <= 1e-12 * max(1.0, np.max(np.abs(want))), name
    for i, name in enumerate(net.output_names):
        want = res.y[name][:-1]
        assert np.max(np.abs(ys[:, i] - want)) <= 1e-12 * max(1.0, np.max(np.abs(want))), name


def test_an_actuator_lag_is_left_to_the_actuator_and_said_so():
    """The export carries no lag: the header says so for a controller driving an input
    (the lag is the actuator's physics), and one that only sets a set-point is refused."""
    from tuner.network import NetworkError
    from tuner.network_sim import simulate_network

    base = dict(signals={"r": 1.0}, inputs={"d": 0.0}, h=0.05, horizon=5.0)
    net = Network(_cascade_plant(), [
        Controller("outer", measures="y2", setpoint="r", kp=0.5, ki=0.1),
        Controller("inner", measures="y1", setpoint="outer", drives="u", kp=3.2, lag=0.1)],
        **base)
    lagged = simulate_network(net).u["u"]
    free = simulate_network(replace(net, controllers=(
        net.controllers[0], replace(net.controllers[1], lag=0.0)))).u["u"]
    assert np.max(np.abs(lagged - free)) > 1e-3  # the lag is in the simulated loop
    assert "Not inside: controller 'inner''s actuator lag tau = 0.1 s" in network_python_source(net)
    assert "Not inside: controller 'inner''s actuator lag" in network_c_source(net)
    net = replace(net, controllers=(replace(net.controllers[0], lag=0.2), net.controllers[1]))
    with pytest.raises(NetworkError, match="controller 'outer': lag: .* drives no plant input"):
        network_python_source(net)


def test_the_export_takes_the_tuned_gains_and_names_each_controller():
    net = Network(_cascade_plant(), [
        Controller("outer", measures="y2", setpoint="r"),
        Controller("inner", measures="y1", setpoint="outer", drives="u")],
        signals={"r": 1.0}, inputs={"d": 0.0}, h=0.05, horizon=5.0)
    gains = {"outer.kp": 0.1, "outer.ki": 0.02, "outer.kd": 0.0, "inner.kp": 2.0,
             "inner.ki": 5.0, "inner.kd": 0.0}
    src = network_python_source(net, gains)
    assert "OUTER_KP = 0.1" in src and "INNER_KI = 5.0" in src
    assert "class OuterPID" in src and "class InnerPID" in src
    assert not re.search(r"^\s*(import|from) ", src, re.M)  # dependency-free
    res = simulate_network(net, gains)
    _, us = _closed_loop(net, src)
    assert np.max(np.abs(us[:, 0] - res.u["u"])) <= 1e-12 * np.max(np.abs(res.u["u"]))
    assert math.isfinite(us[-1, 0])


@pytest.mark.skipif(CC is None, reason="no C compiler")
@pytest.mark.parametrize("build", _CASES, ids=_IDS)
def test_the_c_header_replays_the_simulators_commands(build, tmp_path):
    """tuner_network_step fed the simulator's outputs and signals sample by sample returns
    the simulator's inputs (1e-12): every controller and the mixing, compiled as C99 with
    warnings as errors."""
    net = build()
    res = simulate_network(net)
    ny, nu, ns = len(net.output_names), len(net.input_names), len(net.signals)
    harness = f"""#include <stdio.h>
#include "tuner_pid.h"
int main(void)
{{
    tuner_network n;
    double y[{ny}], s[{max(ns, 1)}], u[{nu}] = {{0}};
    int i;
    tuner_network_init(&n);
    for (;;) {{
        for (i = 0; i < {ny}; i++) if (scanf("%lf", &y[i]) != 1) return 0;
        for (i = 0; i < {ns}; i++) if (scanf("%lf", &s[i]) != 1) return 0;
        tuner_network_step(&n, y, s, u);
        for (i = 0; i < {nu}; i++) printf("%.17g ", u[i]);
        printf("\\n");
    }}
}}
"""
    sig = {k: np.broadcast_to(np.asarray(v, float), (net.steps + 1,)) for k, v in net.signals.items()}
    lines = [" ".join(repr(float(res.y[o][k])) for o in net.output_names) + " "
             + " ".join(repr(float(sig[name][k])) for name in net.signals)
             for k in range(net.steps)]
    out = run_harness(network_c_source(net), harness, lines, tmp_path)
    for j, name in enumerate(net.input_names):
        if not any(d == name for c in net.controllers for d, _ in c.drives):
            continue
        want = res.u[name]
        assert np.max(np.abs(out[:, j] - want)) <= 1e-12 * max(1.0, np.max(np.abs(want))), name
