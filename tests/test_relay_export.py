"""The relay experiment's exports (tuner.export.relay_step) against the simulator.

The C header is compiled with the system cc and, like the Python module, fed the
measurements of simulated runs: every output and the stop code must be the
simulator's, bit for bit. One closed-loop run of the Python module in a plant
transcribed here (python-control realisation, scipy's zero-order hold, a delay
line) must reproduce the simulated log.
"""

import shutil
import subprocess

import control
import numpy as np
import pytest
from scipy.signal import cont2discrete

from tuner.cli import main
from tuner.export import RELAY_FORMATS, relay_c_source, relay_python_source, relay_text
from tuner.relay_experiment import STOP_REASONS, make_relay, simulate_relay

CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
CXX = shutil.which("c++") or shutil.which("g++") or shutil.which("clang++")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (cc, gcc or clang) on PATH")
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]

LAG = {"tf": {"num": [1.5], "den": [2.0, 1.0]}, "delay": 0.3}
# (id, plan, plant side): every stop, hysteresis with noise, limits, rest and bias
CASES = [
    ("done-noisy", dict(h=0.05, setpoint=1.0, amplitude=1.0, bias=0.2, hysteresis=0.03,
                        max_duration=60.0, cycles=4), dict(plant=LAG, noise_std=0.01, seed=4)),
    ("time-limit", dict(h=0.02, setpoint=-0.5, amplitude=0.8, rest=-0.4, hysteresis=0.01,
                        max_duration=5.0, y_min=-3.0), dict(plant=LAG)),
    ("output-limit", dict(h=0.05, setpoint=1.0, amplitude=2.0, bias=1.5, max_duration=60.0,
                          y_max=1.3), dict(plant=LAG, motor_tau=0.2)),
    ("below-limit", dict(h=0.05, setpoint=0.0, amplitude=1.0, max_duration=60.0, y_min=-0.2),
     dict(plant={"zpk": {"poles": [-1.0, -1.0, -1.0], "gain": 1.0}}, disturbance=-0.5)),
]
IDS = [c[0] for c in CASES]

REPLAY = r"""
#include <stdio.h>
#include "tuner_relay.h"

int main(void)
{
    double y;
    tuner_relay r;
    tuner_relay_init(&r);
    while (scanf("%lf", &y) == 1) {
        double u = tuner_relay_step(&r, y);
        printf("%.17g %d\n", u, r.stop);
    }
    return 0;
}
"""


def _run(case):
    _, plan, side = case
    return simulate_relay(make_relay(**plan), **side)


def test_cases_end_as_intended():
    assert [_run(c).stop for c in CASES] == ["done", "time limit", "output limit", "output limit"]


def _python_replay(source, y):
    ns = {}
    exec(compile(source, "tuner_relay.py", "exec"), ns)  # noqa: S102
    relay = ns["Relay"]()
    out = [(relay.step(float(v)), relay.stop) for v in y]
    return np.array([u for u, _ in out]), np.array([s for _, s in out])


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_python_export_replays_the_simulator_bit_for_bit(case):
    run = _run(case)
    u, stop = _python_replay(relay_python_source(run.experiment), run.y)
    assert np.array_equal(u, run.u)
    assert STOP_REASONS[stop[-1]] == run.stop and not np.any(stop[:-1])


@needs_cc
@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_c_export_replays_the_simulator_bit_for_bit(case, tmp_path):
    run = _run(case)
    (tmp_path / "tuner_relay.h").write_text(relay_c_source(run.experiment))
    (tmp_path / "replay.c").write_text(REPLAY)
    exe = tmp_path / "replay"
    built = subprocess.run([CC, *STRICT, "-O2", "-o", str(exe), str(tmp_path / "replay.c")],
                           capture_output=True, text=True)
    assert built.returncode == 0, built.stderr
    # two extra samples: a stopped relay stays stopped at rest
    y = list(run.y) + [0.0, 1e9]
    proc = subprocess.run([str(exe)], input="\n".join(repr(float(v)) for v in y) + "\n",
                          capture_output=True, text=True, check=True)
    out = np.loadtxt(proc.stdout.splitlines(), ndmin=2)
    assert np.array_equal(out[:len(run.u), 0], run.u)
    if CXX is not None:  # an Arduino sketch compiles it as C++
        (tmp_path / "replay.cpp").write_text(REPLAY)
        built = subprocess.run([CXX, "-std=c++11", "-Wall", "-Wextra", "-Werror", "-pedantic",
                                "-o", str(tmp_path / "replay_cpp"), str(tmp_path / "replay.cpp")],
                               capture_output=True, text=True)
        assert built.returncode == 0, built.stderr
    assert np.all(out[len(run.u) - 1:, 0] == run.experiment.rest)
    assert STOP_REASONS[int(out[-1, 1])] == run.stop and not np.any(out[:len(run.u) - 1, 1])


def test_python_export_in_a_transcribed_plant_reproduces_the_log():
    # the Python module closes the loop on K e^{-Ls}/(Ts + 1) sampled here, with the
    # plant input u - rest and the delay as whole steps
    plan = make_relay(h=0.05, setpoint=0.6, amplitude=0.7, bias=-0.2, rest=0.3, hysteresis=0.02,
                      max_duration=40.0, cycles=5)
    run = simulate_relay(plan, plant=LAG)
    ss = control.tf2ss(control.tf([1.5], [2.0, 1.0]))
    ad, bd, cd, _, _ = cont2discrete((ss.A, ss.B, ss.C, ss.D), plan.h, "zoh")
    ns = {}
    exec(relay_python_source(plan), ns)  # noqa: S102
    relay, x, line = ns["Relay"](), np.zeros((1, 1)), [0.0] * round(0.3 / plan.h)
    ys, us = [], []
    while relay.stop == 0:
        ys.append((cd @ x).item())
        us.append(relay.step(ys[-1]))
        line.append(us[-1] - plan.rest)
        x = ad @ x + bd * line.pop(0)
    assert np.array_equal(np.array(us), run.u)
    np.testing.assert_allclose(ys, run.y, rtol=0, atol=1e-12 * np.max(np.abs(run.y)))


def test_formats_and_cli(tmp_path, capsys):
    plan = tmp_path / "relay.yaml"
    plan.write_text("h: 0.01\nsetpoint: 1.0\namplitude: 2.0\nmax_duration: 30.0\n")
    assert set(RELAY_FORMATS) == {"c", "python"}
    out = tmp_path / "tuner_relay.h"
    assert main(["export", "--relay", str(plan), "--format", "c", "--out", str(out)]) == 0
    assert out.read_text() == relay_text("c", make_relay(h=0.01, setpoint=1.0, amplitude=2.0,
                                                         max_duration=30.0))
    for extra, needle in (
            (["--format", "ros2"], "--format ros2: the relay experiment exports as c or python"),
            (["--format", "c", "--kp", "1"], "--kp: not an option of a relay export"),
            (["--format", "c", "--h", "0.02"], "--h: not an option of a relay export")):
        capsys.readouterr()
        target = tmp_path / "other.h"
        assert main(["export", "--relay", str(plan), "--out", str(target), *extra]) == 2
        err = capsys.readouterr().err
        assert needle in err and len(err.strip().splitlines()) == 1 and not target.exists()
    plan.write_text("h: 0.01\nsetpoint: 1.0\namplitude: 2.0\nmax_duration: 30.005\n")
    assert main(["export", "--relay", str(plan), "--format", "c",
                 "--out", str(tmp_path / "x.h")]) == 2
    assert "max_duration: must be a whole number" in capsys.readouterr().err
    with pytest.raises(TypeError, match="expected a RelayExperiment"):
        relay_c_source({"h": 0.01})
