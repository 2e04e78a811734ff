"""tuner.tune / ``tuner tune``: one-call tuning against independent references.

The plants are of this file's choosing and in no config of the project: a lag with delay,
a sixth-order lag, a right-half-plane zero, an integrator with delay and a delay-dominated
lag. For each, the answer of ``tune`` (engine ``auto``) must

* cost no more than 0.5 % above an independent reference: a dense grid over a box 1.5
  times the derived bounds and a zooming grid from its best feasible point
  (tests/reference_optimum.py; no engine, no solver);
* have the IAE and ``Ms`` that python-control computes for the same discrete loop.

``TUNER_TEST_ALL_DESIGNS=1`` runs every plant in both structures; by default CI runs PI
on all of them and PID on three (the references cost seconds each).
"""

import json
import math
import os

import control
import numpy as np
import pytest

from reference_optimum import reference_optimum
from tuner.cli import main
from tuner.design import STRUCTURES, Design, DesignError, design_problem, tune
from tuner.errors import InputError
from tuner.plant import Plant

ALL = os.environ.get("TUNER_TEST_ALL_DESIGNS") == "1"

# name: (continuous plant, input delay (s), controller step h (s))
PLANTS = {
    "lag-delay": (control.tf([1.0], [0.5, 1.5, 1.0]), 0.5, 0.05),
    "lag6": (control.tf([1.0], np.poly([-1.0] * 6)), 0.0, 0.2),
    "rhp-zero": (control.tf([-2.0, 1.0], [2.0, 3.0, 1.0]), 0.0, 0.1),
    "int-delay": (control.tf([2.0], [1.0, 0.0]), 0.3, 0.05),
    "dead": (control.tf([1.0], [0.5, 1.0]), 3.0, 0.1),
}
CI_PID = ("lag-delay", "rhp-zero", "int-delay")
CASES = [(name, "PI") for name in PLANTS] + [
    (name, "PID") for name in PLANTS if ALL or name in CI_PID]
#: Dense grid points per free gain of the reference.
GRID = {"PI": 121, "PID": 25}


def _plant(name):
    sys, delay, _ = PLANTS[name]
    return Plant.from_control(sys, delay=delay)


@pytest.fixture(scope="module")
def designs():
    return {}


def _design(designs, name, structure):
    if (name, structure) not in designs:
        designs[name, structure] = tune(_plant(name), structure, h=PLANTS[name][2])
    return designs[name, structure]


def _objective(d):
    from tuner.design import _objective as build

    return build(d.settings, d.structure, {g: tuple(b) for g, b in d.bounds.items()},
                 d.constraints)


@pytest.mark.parametrize("name,structure", CASES)
def test_within_half_a_percent_of_an_independent_optimum(designs, name, structure):
    d = _design(designs, name, structure)
    assert d.status == "ok" and d.stable and d.feasible, d.message
    assert d.ms <= 1.4 and d.settled
    obj = _objective(d)
    # the reference searches a box half as large again as the one tune derived
    ref, z = reference_optimum(obj, obj.lower, 1.5 * obj.upper, GRID[structure])
    assert np.isfinite(ref)
    assert d.iae <= ref * (1 + 0.005), (d.iae, ref, z)


def _pid_tf(gains, h):
    """The trapezoid/backward2 PID as a discrete transfer function (written out here)."""
    z = control.tf([1.0, 0.0], [1.0], h)
    return (gains["kp"] + gains["ki"] * h / 2 * (z + 1) / (z - 1)
            + gains["kd"] * (z - 1) / (h * z))


@pytest.mark.filterwarnings("ignore::UserWarning", "ignore::scipy.signal.BadCoefficients")
@pytest.mark.parametrize("name,structure", CASES[:3])
def test_iae_and_ms_as_python_control_computes_them(designs, name, structure):
    d = _design(designs, name, structure)
    sys, delay, h = PLANTS[name]
    steps = int(round(delay / h))
    zoh = control.c2d(control.ss(sys), h, "zoh")
    late = control.tf([1.0], [1.0, 0.0], h)  # one step behind
    p = zoh * late ** steps if steps else zoh
    c = _pid_tf(d.gains, h)
    loop = c * p
    # the loop's timing (tuner.loop): the plant moves with the step's command,
    # x_m = A x_(m-1) + B v_m, y_m = C x_m, so v -> y is z P = ss(A, B, CA, CB); the
    # controller sees the output one step later. y_m for a unit load from m = 1 on:
    a, b, cc = zoh.A, zoh.B, zoh.C
    ahead = control.ss(a, b, cc @ a, cc @ b, h) * (late ** steps if steps else 1)
    load = control.feedback(ahead, c * late)
    n = int(round(d.horizon / h))
    y = control.forced_response(load, T=np.arange(n) * h, U=np.ones(n)).outputs
    iae = h * np.sum(np.abs(np.concatenate([[0.0], y[:n - 1]])))
    assert math.isclose(iae, d.iae, rel_tol=1e-8), (iae, d.iae)
    _, _, sm, *_ = control.stability_margins(loop, returnall=False)
    omega = np.logspace(-4, 0, 200001) * np.pi / h
    s_peak = np.max(1.0 / np.abs(1.0 + loop(np.exp(1j * omega * h))))
    assert s_peak <= d.ms * (1 + 1e-9) and math.isclose(s_peak, d.ms, rel_tol=1e-6)
    assert math.isclose(1.0 / sm, d.ms, rel_tol=1e-4)


def test_reports_what_it_derived(designs):
    d = _design(designs, "lag-delay", "PI")
    doc = d.to_dict()
    for key in ("gains", "iae", "ms", "mt", "gain_margin", "phase_margin", "crossover_frequency",
                "settling_time", "stable", "feasible", "engine", "bounds", "wall_time_s"):
        assert key in doc
    assert set(doc["gains"]) == {"kp", "ki", "kd"} and doc["gains"]["kd"] == 0.0
    assert set(doc["bounds"]) == {"kp", "ki"}
    derived = doc["derived"]
    assert derived["ku"] > 0 and derived["tu"] > 0
    assert isinstance(derived["amigo"], dict) and isinstance(derived["simc"], dict)
    # the horizon is derived from the plant and the response has settled in it
    assert doc["horizon"] >= 40 * derived["tu"] - d.h and doc["settled"]
    json.dumps(doc)


def test_bounds_can_be_given_and_are_kept():
    d = tune(_plant("dead"), "PI", h=0.1, bounds={"kp": (0.0, 0.1)})
    assert d.bounds["kp"] == [0.0, 0.1] and d.gains["kp"] <= 0.1
    assert d.derived["expansions"] == 0 or d.gains["kp"] <= 0.1


def test_an_answer_on_a_derived_bound_raises_it():
    # derived bounds that bind (kp <= Ku/20): tune raises them and tunes again
    problem = design_problem(_plant("dead"), "PI", h=0.1)
    tight = {"kp": (0.0, problem.bounds["kp"][1] / 20)}
    from tuner import design

    original = design.derive_bounds
    try:
        design.derive_bounds = lambda derived, structure: {**original(derived, structure),
                                                           **tight}
        d = tune(_plant("dead"), "PI", h=0.1)
    finally:
        design.derive_bounds = original
    assert d.derived["expansions"] >= 1 and d.bounds["kp"][1] > tight["kp"][1]
    assert d.gains["kp"] < d.bounds["kp"][1]


def test_setpoint_with_an_overshoot_bound():
    d = tune(_plant("lag-delay"), "PID", h=0.05, objective="setpoint", overshoot=5.0)
    assert d.feasible and d.criterion == "setpoint"
    from tuner import simulate

    res = simulate(*(d.gains[g] for g in ("kp", "ki", "kd")), settings=d.settings)
    assert res.metrics.overshoot <= 5.0 + 1e-9
    assert math.isclose(res.metrics.iae, d.iae, rel_tol=1e-12)


def test_a_plant_no_pi_stabilises():
    # an unstable pole with a delay twice its time constant: no PI (or PID) stabilises it
    plant = Plant.from_control(control.tf([1.0], [1.0, -1.0]), delay=2.0)
    with pytest.raises(DesignError, match="smallest spectral radius found is"):
        tune(plant, "PI", h=0.1)


def test_unreachable_ms_says_what_is_reachable():
    plant = Plant.from_control(control.tf([1.0], [1.0, -1.0]), delay=0.2)
    with pytest.raises(DesignError, match=r"the smallest ms of a stable PI loop is 1\.5"):
        tune(plant, "PI", h=0.02)


@pytest.mark.parametrize("structure", ["P", "PD"])
def test_no_integral_action_for_a_load_is_refused(structure):
    with pytest.raises(DesignError, match="no integral action"):
        tune(_plant("dead"), structure, h=0.1)


@pytest.mark.parametrize("kwargs,match", [
    ({"h": None}, "--h: required for a continuous plant"),
    ({"h": 0.07}, "--h: 0.07 s does not divide the plant's delay"),
    ({"ms": 1.0}, "--ms: must be > 1"),
    ({"gm": 0.5}, "--gm: must be > 1"),
    ({"overshoot": 5.0}, "--overshoot: bounds the set-point step"),
    ({"engine": "vrft"}, "engine: 'vrft' cannot tune a plant"),
])
def test_bad_arguments(kwargs, match):
    args = {"h": 0.1, **kwargs}
    with pytest.raises(InputError, match=match):
        tune(_plant("dead"), "PI", **args)


def test_structures_are_the_documented_ones():
    assert tuple(STRUCTURES) == ("P", "PI", "PD", "PID", "PI2", "PID2", "PIDF", "PIDF2")
    assert isinstance(_design({}, "dead", "PI"), Design)


# -- the command line ------------------------------------------------------------------

def _write(tmp_path, text, name="plant.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_cli_json_and_out(tmp_path, capsys):
    plant = _write(tmp_path, "tf: {num: [1.0], den: [0.5, 1.0]}\ndelay: 3.0\n")
    out = tmp_path / "design"
    assert main(["tune", str(plant), "--structure", "PI", "--h", "0.1", "--json",
                 "--out", str(out)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["feasible"] and doc["ms"] <= 1.4 and doc["engine"] == "auto"
    assert json.loads((out / "design.json").read_text())["gains"] == doc["gains"]
    assert (out / "design.png").stat().st_size > 10_000
    assert not (out / "INCOMPLETE").exists()


@pytest.mark.parametrize("text,flags,message", [
    ("tf: {num: [1.0, 0.0], den: [1.0, 1.0]}\n", ["--h", "0.1"], "not strictly proper"),
    ("tf: {num: [1.0], den: [1.0, 1.0]}\n", [], "--h: required"),
    ("tf: {num: [1.0], den: [1.0, 1.0]}\ndelay: 0.25\n", ["--h", "0.1"], "does not divide"),
    ("tf: {num: [1.0], den: [1.0, 1.0]}\n", ["--h", "0.1", "--ms", "0.9"], "--ms: must be > 1"),
    ("tf: {num: [1.0], den: [1.0, -1.0]}\ndelay: 2.0\n", ["--h", "0.1"],
     "smallest spectral radius"),
])
def test_cli_bad_input_exit_2_one_line_nothing_written(tmp_path, capsys, text, flags, message):
    plant = _write(tmp_path, text)
    out = tmp_path / "out"
    code = main(["tune", str(plant), "--structure", "PI", "--out", str(out), *flags])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_docs_tuning_md_one_call_example_runs(capsys):
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parent.parent / "docs" / "tuning.md").read_text()
    block = re.findall(r"```python\n(.*?)```", text, flags=re.S)[0]
    namespace = {}
    exec(compile(block, "docs/tuning.md", "exec"), namespace)  # noqa: S102
    d = namespace["d"]
    assert d.status == "ok" and d.feasible and d.ms <= 1.4
    assert capsys.readouterr().out.startswith("ok True 1.4")


def test_readme_one_call_example_runs():
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    block = next(b for b in re.findall(r"```python\n(.*?)```", text, flags=re.S)
                 if "tuner.tune(" in b)
    namespace = {}
    exec(compile(block, "README.md", "exec"), namespace)  # noqa: S102
    assert namespace["d"].feasible and namespace["d"].structure == "PID"
