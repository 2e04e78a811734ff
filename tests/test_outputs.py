"""What the outputs say (issue 15): each name and number a user reads, read back from
the real outputs (report.md, results.json, the CLI's text and JSON, the figures)."""

import json
import math

import numpy as np
import pytest

from tuner import simulate
from tuner.cli import main
from tuner.modes import StepMode
from tuner.stability import analyze, boundary

PAPER = {"kp": 10.8, "ki": 17.7}


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


# ----------------------------------------------------------------------------
# 2. the boundary's critical mode: per step and over the period, both named


def _tail_step_factor(e, period):
    """Per-step factor of the slowest mode from a simulated error: the ratio of the
    error one period apart, its period-th root, signed like e[m+1]/e[m]."""
    m = len(e) - 1 - 2 * period
    over_period = e[m + period] / e[m]
    step_sign = np.sign(e[m + 1] / e[m])
    return step_sign * abs(over_period) ** (1.0 / period)


@pytest.mark.parametrize("kw, period, h", [
    ({}, 2, 0.01),                              # paper: Simpson's period 2
    ({"integral": "trapezoid"}, 1, 0.01),
    ({"h": 0.005, "hi": 40.0}, 2, 0.005),       # Nyquist moves with h
])
def test_sample_rate_mode_is_named_per_step_and_per_period(kw, period, h):
    b = boundary("kd", **PAPER, **kw)
    kd = b.boundary
    settings = {k: v for k, v in kw.items() if k != "hi"}
    # independent: the simulated error on the boundary, after the other modes died out
    e = simulate(10.8, 17.7, kd, horizon=120.0, **settings).e
    assert np.all(e[-50:-1] * e[-49:] < 0)  # sign flip at every step
    assert b.per_step_factor == pytest.approx(_tail_step_factor(e, period), abs=1e-4)
    assert b.per_step_factor == pytest.approx(-1.0, abs=1e-9)
    assert b.per_step_factor ** period == pytest.approx(b.monodromy_eigenvalue, abs=1e-9)
    assert b.period == period and b.h == h
    mode = b.per_step_mode
    assert mode.nyquist and mode.frequency == pytest.approx(math.pi / h, rel=1e-12)
    assert mode.frequency_hz == pytest.approx(1 / (2 * h), rel=1e-12)
    d = b.to_dict()
    # the old key stays, with the same number under its full name beside it
    assert d["eigenvalue"] == d["monodromy_eigenvalue"] == pytest.approx([(-1) ** period, 0.0])
    assert d["per_step_factor"] == pytest.approx([-1.0, 0.0], abs=1e-9)
    assert d["mode_frequency"]["nyquist"] is True
    assert d["mode_frequency"]["hz"] == pytest.approx(1 / (2 * h))
    assert d["mode_frequency"]["rad_per_s"] == pytest.approx(math.pi / h)
    assert d["period"] == period


def test_oscillatory_crossing_frequency_matches_a_long_simulation():
    # the low-kp crossing at (ki, kd) = (17.7, 3.2) is a slow oscillatory pair
    b = boundary("kp", lo=0.0, hi=2000.0, ki=17.7, kd=3.2)
    mode = b.per_step_mode
    assert not mode.nyquist and mode.growth == pytest.approx(1.0, abs=1e-9)
    assert mode.factor ** 2 == pytest.approx(b.monodromy_eigenvalue, abs=1e-12)
    res = simulate(b.boundary, 17.7, 3.2, horizon=600.0)
    half = len(res.e) // 2
    e, t = res.e[half:], res.t[half:]
    flips = np.nonzero(np.signbit(e[1:]) != np.signbit(e[:-1]))[0]
    measured_hz = (len(flips) - 1) / 2 / (t[flips[-1]] - t[flips[0]])
    assert mode.frequency_hz == pytest.approx(measured_hz, rel=1e-3)
    assert b.to_dict()["mode_frequency"]["nyquist"] is False


def test_step_mode_picks_the_root_the_ratios_point_to():
    # one period of two steps, both turning by -1: the factor is -1, not +1
    assert StepMode.from_period(1.0, (-0.5 - 0j, -2.0 + 0j)).factor == -1
    # both steps nearly +1: the slow mode, factor +1
    assert StepMode.from_period(1.0, (0.5, 2.0)).factor == 1
    # a complex eigenvalue: the root near the ratios' direction
    theta = 0.3
    ratios = (np.exp(1j * (np.pi - theta / 2)), np.exp(1j * (np.pi - theta / 2)))
    mode = StepMode.from_period(np.prod(ratios), ratios, h=0.1)
    assert mode.factor == pytest.approx(ratios[0])
    assert mode.angle == pytest.approx(np.pi - theta / 2) and not mode.nyquist
    assert mode.frequency == pytest.approx((np.pi - theta / 2) / 0.1)
    # a mode that never reaches the error: unknown, not guessed
    assert StepMode.from_period(1.0, (complex("nan"), 1.0)) is None
    assert StepMode(-1 + 0j).frequency is None and StepMode(-1 + 0j).nyquist


def test_stability_report_names_both_eigenvalues():
    rep = analyze(10.8, 17.7, 5.1)
    assert rep.monodromy_eigenvalue == rep.critical_eigenvalue
    assert rep.per_step_factor.real < 0 and rep.per_step_factor.imag == 0
    assert abs(rep.per_step_factor) == pytest.approx(rep.per_step_growth, rel=1e-12)
    d = rep.to_dict()
    assert d["monodromy_eigenvalue"] == d["critical_eigenvalue"]
    assert d["per_step_factor"] == pytest.approx([-rep.per_step_growth, 0.0])
    assert d["mode_frequency"]["nyquist"] is True and d["mode_frequency"]["hz"] is None


def test_boundary_command_prints_both_modes(capsys):
    code, out, err = run(capsys, "boundary", "--axis", "kd", "--kp", "10.8", "--ki", "17.7")
    assert code == 0 and err == ""
    assert "critical eigenvalue" not in out
    mode_line = next(line for line in out.splitlines() if "per-step mode" in line)
    assert "factor -1 per controller step" in mode_line
    assert "50 Hz" in mode_line and "314.159 rad/s" in mode_line and "Nyquist" in mode_line
    eig_line = next(line for line in out.splitlines() if "monodromy eigenvalue" in line)
    assert "2-step period): +1;" in eig_line and "-0.5, -2" in eig_line
    code, out, _ = run(capsys, "boundary", "--axis", "kd", "--kp", "10.8", "--ki", "17.7", "--json")
    d = json.loads(out)
    assert d["monodromy_eigenvalue"] == pytest.approx([1.0, 0.0])
    assert d["per_step_factor"] == pytest.approx([-1.0, 0.0])
    assert d["mode_frequency"]["nyquist"] is True and d["mode_frequency"]["hz"] == pytest.approx(50.0)
    # no crossing: the keys are there, empty
    code, out, _ = run(capsys, "boundary", "--axis", "kd", "--kp", "10.8", "--ki", "17.7",
                       "--hi", "4", "--json")
    d = json.loads(out)
    assert d["per_step_factor"] is None and d["mode_frequency"] is None and d["period"] is None
