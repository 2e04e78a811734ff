"""Controller exports (tuner.export): the C and Python exports run in the paper's plant
reproduce tuner.simulate; the ROS 2 parameters carry the numbers; bad input exits 2.

The plant loops here are transcribed from SPEC section 1 and models/ (x += w*r*dt_kin,
slew limit before the motor lag, disturbance added after it), not imported from
tuner.simulate; the C loop is a small C program that links the generated header.
"""

import ast
import json
import math
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from tuner.models.actuator import lag_coefficient
from reference_loop import paper_loop
from tuner import simulate
from tuner.cli import main
from tuner.export import (FORMATS, c_source, controller, export_text, load_results,
                          python_source, ros2_parameters, stability_margin)
from tuner.numerics import DERIVATIVE_RULES, INTEGRAL_RULES, stencil_table
from tuner.settings import make_settings
from tuner.simulator import loop_inputs
from tuner.stability import spectral_radius

PAPER = {"kp": 10.8, "ki": 17.7, "kd": 3.2}
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
CXX = shutil.which("c++") or shutil.which("g++") or shutil.which("clang++")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (cc, gcc or clang) on PATH")

# (id, gains, settings): every integral and derivative rule, every anti-windup, the
# filter, derivative on measurement, the slew limit and the plant-side options
CASES = [
    ("paper", PAPER, {}),
    ("saturated-back-calculation", PAPER, {"w_max": 5.0, "anti_windup": "back-calculation"}),
    ("filtered-measurement-trapezoid", PAPER,
     {"derivative_filter": 0.05, "derivative_on": "measurement", "integral": "trapezoid",
      "reference_shape": "ramp"}),
    ("saturated-clamping", PAPER, {"w_max": 5.0, "anti_windup": "clamping"}),
    ("saturated-no-anti-windup", PAPER, {"w_max": 5.0, "anti_windup": "none"}),
    ("back-calculation-tracking-time", {"kp": 8.0, "ki": 20.0, "kd": 0.0},
     {"w_max": 4.0, "anti_windup": "back-calculation", "tracking_time": 0.3, "integral": "simpson"}),
    ("back-calculation-p-only", {"kp": 12.0, "ki": 0.0, "kd": 1.0},
     {"w_max": 6.0, "anti_windup": "back-calculation"}),
    ("measurement-clamping-sine", {"kp": 9.0, "ki": 12.0, "kd": 2.0},
     {"derivative_on": "measurement", "w_max": 6.0, "anti_windup": "clamping", "reference_shape": "sine",
      "sine_amplitude": 0.8, "sine_frequency": 0.3, "derivative_filter": 0.02,
      "integral": "rectangle", "derivative": "backward2"}),
    ("slew-lag-disturbance-noise", {"kp": 6.0, "ki": 5.0, "kd": 1.5},
     {"accel_max": 150.0, "motor_tau": 0.05, "disturbance": -0.5, "disturbance_start": 3.0,
      "noise_std": 0.002, "seed": 3, "w_max": 5.0, "anti_windup": "back-calculation"}),
    ("consistent-mode", PAPER, {"dt_kin": 0.01, "integral": "simpson"}),
] + [
    (f"{i}-{d}", PAPER, {"integral": i, "derivative": d, "horizon": 10.0})
    for i in INTEGRAL_RULES for d in DERIVATIVE_RULES
]
IDS = [c[0] for c in CASES]


def _plant(settings):
    """Per-sample reference, seen reference (ref - noise) and disturbance, and the lag."""
    inp = loop_inputs(settings)
    tau = settings.motor_tau
    beta = lag_coefficient(tau, settings.dt_kin) if tau > 0 else None
    return inp.ref, inp.seen, inp.dist, beta


def _close(got, want, what, scale=None):
    """Agreement to 1e-12 relative to max |want| (or to a given scale)."""
    scale = np.max(np.abs(want)) if scale is None else scale
    err = np.max(np.abs(got - want))
    assert err <= 1e-12 * scale, f"{what}: max deviation {err:.3g}, max |{what}| {scale:.3g}"
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * scale)


def _python_loop(source, settings):
    """Run an exported Python module in the plant; x, and the command before the slew limit."""
    ns = {}
    exec(compile(source, "tuner_pid.py", "exec"), ns)
    pid = ns["PID"]()
    ref, seen, dist, beta = _plant(settings)
    s = settings
    x, wa = s.x0, 0.0
    xs, ws = [], []
    for k in range(s.steps + 1):
        if ns["DERIVATIVE_ON_MEASUREMENT"]:
            w = pid.step_rm(ref[k], x)
        else:
            w = pid.step(seen[k] - x)
        xs.append(x)
        ws.append(pid.w)
        if beta is not None:
            wa = wa + beta * (w - wa)
            w = wa
        if s.disturbance != 0:
            w = w + dist[k]
        x = x + w * s.r * s.dt_kin
    return np.array(xs), np.array(ws)


HARNESS = r"""
#include <stdio.h>
#include "tuner_pid.h"

int main(void)
{
    long n, k;
    int lag, dist_on;
    double x, r, dt, beta, wa = 0.0, ref, seen, dist, w;
    tuner_pid c;
    if (scanf("%ld %lf %lf %lf %d %lf %d", &n, &x, &r, &dt, &lag, &beta, &dist_on) != 7) return 1;
    tuner_pid_init(&c);
    for (k = 0; k <= n; k++) {
        if (scanf("%lf %lf %lf", &ref, &seen, &dist) != 3) return 1;
#if TUNER_PID_DERIVATIVE_ON_MEASUREMENT
        w = tuner_pid_step_rm(&c, ref, x);
        (void)seen;
#else
        w = tuner_pid_step(&c, seen - x);
        (void)ref;
#endif
        printf("%.17g %.17g\n", x, c.w);
        if (lag) { wa = wa + beta * (w - wa); w = wa; }
        if (dist_on) w = w + dist;
        x = x + w * r * dt;
    }
    return 0;
}
"""


def _compile(header, tmp_path, flags=STRICT):
    (tmp_path / "tuner_pid.h").write_text(header)
    (tmp_path / "harness.c").write_text(HARNESS)
    exe = tmp_path / "harness"
    proc = subprocess.run([CC, *flags, "-O2", "-o", str(exe), str(tmp_path / "harness.c")],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    return exe


def _c_loop(header, settings, tmp_path):
    exe = _compile(header, tmp_path)
    ref, seen, dist, beta = _plant(settings)
    s = settings
    lines = [f"{s.steps} {s.x0!r} {s.r!r} {s.dt_kin!r} {int(beta is not None)} "
             f"{beta if beta is not None else 0.0!r} {int(s.disturbance != 0)}"]
    lines += [f"{float(a)!r} {float(b)!r} {float(c)!r}" for a, b, c in zip(ref, seen, dist)]
    proc = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True, text=True,
                          check=True)
    out = np.loadtxt(proc.stdout.splitlines(), ndmin=2)
    return out[:, 0], out[:, 1]


@pytest.mark.parametrize("name,gains,overrides", CASES, ids=IDS)
def test_python_export_reproduces_simulate(name, gains, overrides):
    s = make_settings(**overrides)
    if "measurement" in name:
        assert s.noise_std == 0  # step_rm(ref, x + noise) would round differently
    res = simulate(**gains, settings=s)
    if s.w_max is not None:
        assert res.metrics.saturation > 0, "the case must actually saturate"
    x, w = _python_loop(python_source(gains, s), s)
    _close(x, res.x, "x")
    _close(w, res.w, "w")


@settings(max_examples=60)
@given(kp=st.floats(0.0, 30.0), ki=st.floats(0.0, 40.0), kd=st.floats(0.0, 4.0),
       integral=st.sampled_from(INTEGRAL_RULES), derivative=st.sampled_from(DERIVATIVE_RULES),
       on=st.sampled_from(("error", "measurement")), tf=st.sampled_from((0.0, 0.003, 0.05)),
       w_max=st.sampled_from((None, 3.0, 8.0)),
       aw=st.sampled_from(("none", "clamping", "back-calculation")),
       tt=st.sampled_from((None, 0.05, 1.0)), accel=st.sampled_from((None, 40.0, 400.0)),
       scenario=st.sampled_from(("step", "ramp", "sine")))
def test_python_export_reproduces_simulate_for_any_setting(kp, ki, kd, integral, derivative, on,
                                                           tf, w_max, aw, tt, accel, scenario):
    s = make_settings(horizon=2.0, integral=integral, derivative=derivative, derivative_on=on,
                      derivative_filter=tf, w_max=w_max, anti_windup=aw, tracking_time=tt,
                      accel_max=accel, reference_shape=scenario)
    gains = {"kp": kp, "ki": ki, "kd": kd}
    res = simulate(**gains, settings=s)
    assume(np.all(np.isfinite(res.w)) and np.max(np.abs(res.w)) < 1e8)  # not overflowing
    x, w = _python_loop(python_source(gains, s), s)
    # The simulator may fuse multiply-adds, the export does not: the last-bit difference of
    # the derivative stencil (|d| up to 2/h on errors and references of size ~1) is
    # absolute, so where w is a small difference of large derivative terms (kp = 0, tiny
    # commands) it is measured against the size of those terms, not against max |w|.
    terms = kd * 4.0 / s.h * max(np.max(np.abs(res.e)), np.max(np.abs(res.ref)))
    scale_w = max(np.max(np.abs(res.w)), terms)
    scale_x = max(np.max(np.abs(res.x)), scale_w * s.r * s.dt_kin * s.steps)
    _close(x, res.x, "x", scale_x)
    _close(w, res.w, "w", scale_w)


@needs_cc
@pytest.mark.parametrize("name,gains,overrides", CASES, ids=IDS)
def test_c_export_reproduces_simulate(name, gains, overrides, tmp_path):
    s = make_settings(**overrides)
    res = simulate(**gains, settings=s)
    x, w = _c_loop(c_source(gains, s), s, tmp_path)
    _close(x, res.x, "x")
    _close(w, res.w, "w")


@needs_cc
def test_c_export_reproduces_the_paper_transcription(tmp_path):
    """Against the O(n^2) transcription of SPEC section 1, which shares no code with tuner."""
    s = make_settings()
    x, _ = _c_loop(c_source(PAPER, s), s, tmp_path)
    _close(x, paper_loop(**PAPER), "x")


@needs_cc
@pytest.mark.skipif(CXX is None, reason="no C++ compiler: Arduino sketches compile as C++")
@pytest.mark.parametrize("name,gains,overrides", CASES[:9], ids=IDS[:9])
def test_c_header_compiles_as_strict_cpp(name, gains, overrides, tmp_path):
    (tmp_path / "tuner_pid.h").write_text(c_source(gains, overrides))
    (tmp_path / "use.cpp").write_text('#include "tuner_pid.h"\nint main() { tuner_pid c; '
                                      "tuner_pid_init(&c); return (int)c.w; }\n")
    proc = subprocess.run([CXX, "-std=c++11", "-Wall", "-Wextra", "-Werror", "-pedantic", "-o",
                           str(tmp_path / "use"), str(tmp_path / "use.cpp")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


ARDUINO = Path(__file__).parent / "arduino"
SKETCH = Path(__file__).parent.parent / "docs" / "arduino" / "follower.ino"


@pytest.mark.skipif(CXX is None, reason="no C++ compiler: the sketch compiles as C++")
@pytest.mark.parametrize("overrides", [{}, {"derivative_on": "measurement",
                                            "derivative_filter": 0.02}], ids=["error", "measurement"])
def test_arduino_sketch_follows_the_hand_on_a_stub_board(overrides, tmp_path):
    """docs/arduino/follower.ino, compiled against tests/arduino/Arduino.h (a simulated robot:
    hand 1 m away, set distance 0.3 m, 8-bit PWM, echo times in whole microseconds)."""
    settings = make_settings(dt_kin=0.01, w_max=20.0, anti_windup="back-calculation", **overrides)
    # gains with 8 % overshoot: the paper's 40 % of the 0.7 m step would run into the hand
    gains = {"kp": 25.0, "ki": 4.0, "kd": 1.5}
    (tmp_path / "tuner_pid.h").write_text(c_source(gains, settings))
    shutil.copy(SKETCH, tmp_path / "follower.ino")
    exe = tmp_path / "board"
    proc = subprocess.run([CXX, "-std=c++11", "-Wall", "-Wextra", "-Werror", "-pedantic",
                           f"-I{tmp_path}", f"-I{ARDUINO}", "-o", str(exe),
                           str(ARDUINO / "harness.cpp")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    run = subprocess.run([str(exe), "3000"], capture_output=True, text=True)
    assert run.returncode == 0, run.returncode
    due, done, distance, pwm = np.loadtxt(run.stdout.splitlines(), unpack=True)
    assert np.all(np.diff(due) == 10_000)  # one step every h = 10 ms, on schedule ...
    assert np.all(done < due + 10_000)  # ... and each finished before the next was due
    assert distance[0] == 1.0 and pwm[0] > 0  # drives towards the hand
    assert np.max(np.abs(distance[-500:] - 0.3)) < 0.01  # and holds 0.3 m (last 5 s)
    assert np.max(distance) <= 1.0 and np.min(distance) > 0.2


def test_interface_and_macros():
    text = c_source(PAPER)
    assert "typedef struct {" in text and "} tuner_pid;" in text
    assert "static inline void tuner_pid_init(tuner_pid *c)" in text
    assert "static inline double tuner_pid_step(tuner_pid *c, double error)" in text
    assert "double tuner_pid_step_rm(" not in text
    rm = c_source(PAPER, {"derivative_on": "measurement"})
    assert "double tuner_pid_step_rm(tuner_pid *c, double reference, double measurement)" in rm
    assert "double tuner_pid_step(tuner_pid *c" not in rm
    # no allocation and no library calls at all: no includes, no malloc, no math functions
    code = text.split("*/", 1)[1]
    assert "#include" not in code and "malloc" not in code
    assert not re.search(r"\b(fabs|fmin|fmax|sqrt|exp|pow)\s*\(", code)
    # every number is the exact double: macros and stencil rows read back bitwise
    c = controller(PAPER, {"w_max": 5.0, "anti_windup": "back-calculation", "accel_max": 90.0,
                           "derivative_filter": 0.03})
    text = c_source(PAPER, c.settings)
    macros = dict(re.findall(r"#define TUNER_PID_(\w+)\s+\(?(-?[0-9][0-9.e+-]*)\)?", text))
    want = {"KP": c.kp, "KI": c.ki, "KD": c.kd, "H": c.h, "W_MAX": 5.0, "KB": c.kb,
            "DW_MAX": c.dw_max, "ALPHA": c.alpha}
    for key, value in want.items():
        assert float(macros[key]) == value, key
    table = text.split("tuner_pid_stencil[TUNER_PID_STENCIL_ROWS][9] = {")[1].split("};")[0]
    rows = [[float(v) for v in row.split(",")] for row in re.findall(r"\{([^}]*)\}", table)]
    assert rows == [list(r) for r in c.rows]


@pytest.mark.parametrize("integral", INTEGRAL_RULES)
@pytest.mark.parametrize("derivative", DERIVATIVE_RULES)
def test_wrapping_rows_equal_the_full_stencil_table(integral, derivative):
    c = controller(PAPER, {"integral": integral, "derivative": derivative})
    n = 41
    full = stencil_table(integral, derivative, n, c.h)
    m = 1
    for step in range(1, n + 1):
        assert list(c.rows[m - 1]) == list(full[step]), (step, m)
        m = c.next_row(m)


def test_python_module_is_dependency_free_and_micropython_friendly():
    for overrides in ({}, {"w_max": 5.0, "anti_windup": "clamping", "accel_max": 50.0,
                           "derivative_on": "measurement", "derivative_filter": 0.05}):
        tree = ast.parse(python_source(PAPER, overrides))
        for node in ast.walk(tree):
            assert not isinstance(node, (ast.Import, ast.ImportFrom, ast.JoinedStr, ast.AnnAssign,
                                         ast.Lambda, ast.With)), ast.dump(node)[:80]
            if isinstance(node, ast.arg):
                assert node.annotation is None
            if isinstance(node, ast.ClassDef):
                assert not node.decorator_list and not node.bases
            if isinstance(node, ast.FunctionDef):
                assert not node.decorator_list and node.returns is None


def test_python_reset_restarts_the_run():
    s = make_settings(w_max=5.0, anti_windup="back-calculation", horizon=2.0)
    ns = {}
    exec(python_source(PAPER, s), ns)
    pid = ns["PID"]()
    first = [pid.step(1.0 - 0.01 * k) for k in range(50)]
    pid.reset()
    assert [pid.step(1.0 - 0.01 * k) for k in range(50)] == first


def test_margin_is_the_first_crossing_along_the_gain_ray():
    s = make_settings()
    m = stability_margin(**PAPER, settings=s)
    assert m.stable and m.spectral_radius == spectral_radius(**PAPER, settings=s)
    k = m.gain_margin
    g = np.array([PAPER["kp"], PAPER["ki"], PAPER["kd"]])
    assert spectral_radius(*(g * k * (1 - 1e-9)), settings=s) < 1.0
    assert spectral_radius(*(g * k * (1 + 1e-9)), settings=s) > 1.0
    below = np.linspace(1.0, k * (1 - 1e-9), 3000)
    assert np.all(spectral_radius(*(np.outer(g, below)), settings=s) < 1.0)
    # the simulation view: a long run decays just inside the margin and grows just outside
    long = make_settings(horizon=400.0)
    tail = slice(-2000, None)
    inside = simulate(*(g * 0.99 * k), settings=long)
    outside = simulate(*(g * 1.01 * k), settings=long)
    assert np.max(np.abs(inside.e[tail])) < 1e-3
    assert np.max(np.abs(outside.e[tail])) > 1e3


def test_margin_text_in_every_header():
    for text in (c_source(PAPER), python_source(PAPER), ros2_parameters(PAPER)):
        flat = " ".join(text.split())
        rho = spectral_radius(**PAPER)
        assert f"spectral radius {rho:.12g}" in flat
        assert "gain margin 1.5" in flat
    for text in (c_source(PAPER, {"w_max": 5.0}), python_source(PAPER, {"accel_max": 50.0})):
        assert "nonlinear loop: no exact margin" in " ".join(text.split())
    assert "UNSTABLE" in c_source({"kp": 10.8, "ki": 17.7, "kd": 9.0})



def test_margin_of_a_p_controller_in_closed_form():
    """P only: e_(m+1) = (1 - kp*r*dt_kin)*e_m, which loses stability at kp*r*dt_kin = 2."""
    s = make_settings()
    m = stability_margin(10.0, 0.0, 0.0, s)
    assert m.gain_margin == pytest.approx(2.0 / (10.0 * s.r * s.dt_kin), rel=1e-12)
    far = stability_margin(1.0, 0.0, 0.0, s)  # margin 2000, beyond the scanned factors
    assert far.stable and far.gain_margin is None
    assert "gain margin > 1000" in " ".join(far.describe())


def test_ros2_parameters():
    s = make_settings(w_max=15.0, anti_windup="back-calculation")
    text = ros2_parameters(PAPER, s)
    doc = yaml.safe_load(text)
    gains = doc["follower_pid"]["ros__parameters"]["gains"]["follower"]
    c = controller(PAPER, s)
    assert (gains["p"], gains["i"], gains["d"]) == (10.8, 17.7, 3.2)
    assert (gains["u_clamp_max"], gains["u_clamp_min"]) == (15.0, -15.0)
    assert gains["saturation"] is True and gains["antiwindup_strategy"] == "back_calculation"
    assert gains["tracking_time_constant"] == pytest.approx(math.sqrt(3.2 / 17.7), rel=1e-12)
    assert gains["tracking_time_constant"] == c.tracking_time
    assert gains["i_clamp_max"] == math.inf and gains["i_clamp_min"] == -math.inf
    assert doc["controller_manager"]["ros__parameters"]["update_rate"] == 100
    flat = " ".join(text.split())
    for phrase in ("does not share", "Simpson", "m = 2 quirk", "3-point backward"):
        assert phrase in flat, phrase
    plain = yaml.safe_load(ros2_parameters(PAPER))["follower_pid"]["ros__parameters"]
    g = plain["gains"]["follower"]
    assert g["u_clamp_max"] == math.inf and g["saturation"] is False
    assert g["antiwindup_strategy"] == "none"
    rm = " ".join(ros2_parameters(PAPER, {"derivative_on": "measurement", "derivative_filter": 0.1,
                                          "w_max": 4.0, "anti_windup": "clamping"}).split())
    assert "derivative on measurement" in rm and "no filter" in rm
    assert "conditional_integration" in rm


def test_docs_header_excerpt_is_the_real_header():
    doc = (Path(__file__).parent.parent / "docs" / "export.md").read_text()
    excerpt = doc.split("(the C one, for the paper's gains):")[1].split("```")[1]
    lines = [line for line in excerpt.splitlines() if line.strip()]
    assert len(lines) > 10
    header = c_source(PAPER).splitlines()
    for line in lines:
        assert line in header, line


def test_api_bad_input():
    with pytest.raises(ValueError, match="gains: unknown key 'kx'"):
        c_source({"kp": 1.0, "ki": 0.0, "kx": 0.0})
    with pytest.raises(ValueError, match="gains: missing kd"):
        python_source({"kp": 1.0, "ki": 0.0})
    with pytest.raises(ValueError, match="kp: must be finite"):
        c_source({"kp": math.nan, "ki": 0.0, "kd": 0.0})
    with pytest.raises(TypeError, match="ki: must be a number"):
        c_source({"kp": 1.0, "ki": "2", "kd": 0.0})
    with pytest.raises(TypeError, match="unknown setting 'wmax'"):
        c_source(PAPER, {"wmax": 3.0})
    with pytest.raises(ValueError, match="format: unknown format 'rust'"):
        export_text("rust", PAPER)
    assert set(FORMATS) == {"c", "python", "ros2", "control"}


# ---------------------------------------------------------------------------
# the command line, on a real results.json


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("export_study")
    doc = yaml.safe_load(open("configs/baseline.yaml"))
    doc.update(name="export", simulation={"horizon": 10.0})
    doc["scenarios"] = [{"name": "step"},
                        {"name": "saturated", "settings": {"w_max": 6.0,
                                                             "anti_windup": "back-calculation"}}]
    doc["engines"] = [{"name": "nelder-mead", "budget": 40, "restarts": 1},
                      {"name": "classical", "rule": "best"}]
    cfg = tmp / "export.yaml"
    cfg.write_text(yaml.safe_dump(doc))
    out = tmp / "run"
    assert main(["run", str(cfg), "--out", str(out), "--quiet"]) == 0
    return out / "results.json"


def _best(doc):
    ok = [e for e in doc["engines"] if e["status"] == "ok"]
    return min(ok, key=lambda e: e["cost"])


def test_cli_export_best_engine_first_scenario(results, tmp_path, capsys):
    doc = json.loads(results.read_text())
    best = _best(doc)
    out = tmp_path / "tuner_pid.h"
    assert main(["export", str(results), "--format", "c", "--out", str(out)]) == 0
    text = out.read_text()
    flat = " ".join(text.split())
    assert f"engine {best['engine']} (lowest cost among engines with status ok)" in flat
    assert doc["config_sha256"] in flat and "scenario 'step' (objective.scenarios[0], the first" in flat
    assert "others: saturated" in flat
    src = load_results(results)
    assert src.gains == best["gains"] and src.settings.horizon == 10.0
    assert text == c_source(best["gains"], src.settings, provenance=src.provenance)
    assert f"{out}:" in capsys.readouterr().out
    # the second scenario's settings, another engine, and the python and ros2 formats
    other = [e for e in doc["engines"] if e["engine"] != best["engine"]][0]["engine"]
    py = tmp_path / "pid.py"
    assert main(["export", str(results), "--engine", other, "--scenario-name", "saturated",
                 "--format", "python", "--out", str(py)]) == 0
    src = load_results(results, engine=other, scenario="saturated")
    assert src.settings.w_max == 6.0 and src.provenance.selection == "--engine"
    x, w = _python_loop(py.read_text(), src.settings)
    res = simulate(**src.gains, settings=src.settings)
    _close(x, res.x, "x")
    assert main(["export", str(results), "--format", "ros2", "--out", str(tmp_path / "p.yaml")]) == 0
    assert yaml.safe_load((tmp_path / "p.yaml").read_text())["follower_pid"]


def test_cli_export_from_gains(tmp_path):
    out = tmp_path / "pid.py"
    assert main(["export", "--kp", "10.8", "--ki", "17.7", "--kd", "3.2", "--w-max", "5",
                 "--anti-windup", "clamping", "--format", "python", "--out", str(out)]) == 0
    assert out.read_text() == python_source(PAPER, {"w_max": 5.0, "anti_windup": "clamping"})
    assert "no results file" in out.read_text()


def _variant(results, path, edit):
    doc = json.loads(results.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))
    return path


def _fail_all(doc):
    for e in doc["engines"]:
        e.update(status="failed", message="RuntimeError: boom")


def _fail_first(doc):
    doc["engines"][0].update(status="failed", message="RuntimeError: boom")


def test_cli_export_bad_input(results, tmp_path, capsys):
    out = tmp_path / "x.h"
    notjson = tmp_path / "bad.json"
    notjson.write_text("{not json")
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"hello": 1}))
    failed_all = _variant(results, tmp_path / "failed_all.json", _fail_all)
    first = json.loads(results.read_text())["engines"][0]["engine"]
    failed_first = str(_variant(results, tmp_path / "failed_first.json", _fail_first))
    cases = [
        ([str(tmp_path / "none.json")], "no such file"),
        ([str(notjson)], "not JSON"),
        ([str(other)], "not a tuner results file"),
        ([str(results), "--engine", "optuna"], "--engine optuna: no such engine"),
        ([str(results), "--scenario-name", "ramp"], "--scenario-name ramp: no such scenario"),
        ([str(failed_all)], "no engine with stable, feasible gains to export"),
        ([str(results), "--kp", "1"], "not both"),
        ([str(results), "--w-max", "3"], "--w-max: simulation options go with"),
        (["--kp", "1", "--ki", "2"], "missing --kd"),
        (["--kp", "1", "--ki", "2", "--kd", "0", "--engine", "x"], "--engine: needs a results file"),
        (["--kp", "1", "--ki", "2", "--kd", "0", "--h", "-1"], "h: must be > 0"),
    ]
    for argv, needle in cases:
        code = main(["export", *argv, "--format", "c", "--out", str(out)])
        err = capsys.readouterr().err
        assert code == 2 and needle in err and err.count("\n") == 1, (argv, err)
        assert not out.exists()
    code = main(["export", failed_first, "--engine", first, "--format", "c", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "the engine failed (RuntimeError: boom)" in err and not out.exists()
    assert main(["export", str(results), "--format", "fortran", "--out", str(out)]) == 2
    assert "invalid choice: 'fortran'" in capsys.readouterr().err and not out.exists()
    # an existing file is kept without --force, replaced with it
    out.write_text("keep")
    assert main(["export", str(results), "--format", "c", "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err and out.read_text() == "keep"
    assert main(["export", str(results), "--format", "c", "--out", str(out), "--force"]) == 0
    assert out.read_text().startswith("/* tuner_pid.h")
    # a path that cannot be written: one line, exit 2, nothing left behind
    for bad in ("/proc/x.h", str(tmp_path / "no" / "dir" / "x.h")):
        assert main(["export", str(results), "--format", "c", "--out", bad]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err and bad in err
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["x.h", "bad.json", "other.json", "failed_all.json", "failed_first.json"])
