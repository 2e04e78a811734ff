"""Outputs that say what they are (issue 21): refused unsafe exports, the defaults a
config took from the robot, a plant from a file, constraints as written, unknown keys
with the allowed ones, the start convention in every output."""

import json

import control
import numpy as np
import pytest

from tuner import simulate
from tuner.cli import main
from tuner.frequency import frequency_model, margins
from tuner.objective import Objective, Scenario
from tuner.settings import make_settings

LAG = "tf: {num: [1.0], den: [1.0, 3.0, 3.0, 1.0]}\n"


def _run(argv, capsys):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_export_refuses_unstable_gains_unless_forced(tmp_path, capsys):
    out = tmp_path / "pid.h"
    code, _, err = _run(["export", "--kp", "-1", "--ki", "0", "--kd", "0", "--format", "c",
                         "--out", out], capsys)
    assert code == 2 and "refusing to export unstable gains" in err and not out.exists()
    assert "spectral radius" in err and err.count("\n") == 1
    code, _, _ = _run(["export", "--kp", "-1", "--ki", "0", "--kd", "0", "--format", "c",
                       "--out", out, "--force"], capsys)
    assert code == 0 and "UNSTABLE" in out.read_text()


def test_export_refuses_infeasible_engine_gains(tmp_path, capsys):
    doc = {"objective": {"scenarios": [{"name": "step", "settings": make_settings().to_dict()}]},
           "engines": [{"engine": "nelder-mead", "status": "infeasible", "feasible": False,
                        "stable": True, "message": "its answer violates ms 1.6 against max 1.4",
                        "cost": 3.0, "gains": {"kp": 5.0, "ki": 2.0, "kd": 0.5}}]}
    results = tmp_path / "results.json"
    results.write_text(json.dumps(doc))
    out = tmp_path / "pid.py"
    code, _, err = _run(["export", results, "--engine", "nelder-mead", "--format", "python",
                         "--out", out], capsys)
    assert code == 2 and "violate the objective's constraints" in err and not out.exists()
    code, _, err = _run(["export", results, "--format", "python", "--out", out], capsys)
    assert code == 2 and "no engine with stable, feasible gains" in err
    code, _, _ = _run(["export", results, "--engine", "nelder-mead", "--format", "python",
                       "--out", out, "--force"], capsys)
    assert code == 0 and out.exists()


def test_validate_names_the_robot_defaults_a_plant_config_takes(tmp_path, capsys):
    plant = tmp_path / "lag.yaml"
    plant.write_text(LAG)
    config = tmp_path / "study.yaml"
    config.write_text(f"simulation: {{plant: {plant}}}\nengines: [{{name: nelder-mead}}]\n")
    code, out, _ = _run(["validate", config], capsys)
    assert code == 0
    # the paper's h and horizon and criteria, and the derived bounds and reference design
    for needle in ("h = 0.01 s", "horizon = 30 s", "objective.weights: the paper's criteria",
                   "bounds derived from the plant", "reference the plant's AMIGO design"):
        assert needle in out, out
    # the robot's own config says nothing of the kind
    code, out, _ = _run(["validate", "configs/baseline.yaml"], capsys)
    assert code == 0 and "robot applied" not in out and "derived" not in out


def test_a_config_plant_may_be_a_file(tmp_path):
    from tuner.config import load_config

    plant = tmp_path / "model.yaml"
    plant.write_text(LAG + "delay: 0.2\n")
    config = tmp_path / "study.yaml"
    config.write_text(f"simulation: {{plant: {plant}, h: 0.1, horizon: 20}}\n"
                      "engines: [{name: nelder-mead}]\n")
    cfg, settings = load_config(config)
    s = settings["step"]
    assert s.plant.order == 3 and s.plant.delay == 0.2 and s.dt_kin == 0.1
    box = cfg.box(settings)
    assert box.label == "AMIGO design" and box.bounds.kp[1] > 0
    bad = tmp_path / "bad.yaml"
    bad.write_text("tf: {num: [1.0], den: [0.0, 1.0]}\n")
    config.write_text(f"simulation: {{plant: {bad}, h: 0.1}}\nengines: [{{name: nelder-mead}}]\n")
    with pytest.raises(ValueError, match=f"plant {bad}: tf.den: the leading coefficient"):
        load_config(config)


def test_unknown_keys_list_the_allowed_ones(tmp_path, capsys):
    config = tmp_path / "study.yaml"
    config.write_text("objective:\n  constraints: {overshot: {max: 5}}\n"
                      "engines: [{name: nelder-mead}]\n")
    code, _, err = _run(["validate", config], capsys)
    assert code == 2 and "overshot: unknown key (did you mean 'overshoot'?)" in err
    assert "expected one of gain_margin, phase_margin, ms, mt, mks, overshoot" in err
    with pytest.raises(TypeError, match="did you mean 'budget'"):
        from tuner.engines import make_engine

        make_engine("nelder-mead", budgett=3)


def test_time_domain_and_noise_gain_constraints(tmp_path):
    s = make_settings(plant={"tf": {"num": [1.0], "den": [1.0, 3.0, 3.0, 1.0]}}, h=0.1,
                      horizon=40.0)
    obj = Objective([Scenario("step", s)], weights={"iae": 1.0},
                    constraints={"overshoot": {"max": 5.0}, "mks": {"max": 10.0},
                                 "settling_time": {"max": 12.0}})
    z = np.array([[1.0, 0.5, 0.5], [3.0, 1.5, 2.0]])
    ev = obj.evaluate(z)
    for i, (kp, ki, kd) in enumerate(z):
        res = simulate(kp, ki, kd, settings=s)
        # max|C S| against a dense frequency grid, written out here
        model = frequency_model(s)
        omega = np.logspace(-5, 0, 200001) * np.pi / 0.1
        p, b = model.response(omega)
        c = np.array([kp, ki, kd]) @ b
        noise = float(np.max(np.abs(c) / np.abs(1.0 + c * p)))
        assert ev.metrics["step"]["mks"][i] == pytest.approx(noise, rel=1e-9)
        assert margins(kp, ki, kd, settings=s).mks == pytest.approx(noise, rel=1e-9)
        settle = res.metrics.settling_time or s.horizon
        want = [(5.0 - res.metrics.overshoot) / 5.0, (10.0 - noise) / 10.0,
                (12.0 - settle) / 12.0]
        assert ev.slack[i] == pytest.approx(want, rel=1e-9, abs=1e-12)
        assert ev.feasible[i] == all(w >= 0 for w in want)


def test_simulate_names_its_start(tmp_path, capsys):
    plant = tmp_path / "lag.yaml"
    plant.write_text(LAG)
    code, out, _ = _run(["simulate", "--plant", plant, "--h", "0.1", "--kp", "1", "--ki",
                         "0.5", "--kd", "0.5", "--json"], capsys)
    assert code == 0 and json.loads(out)["start"] == "running"
    code, out, _ = _run(["simulate", "--json"], capsys)
    assert json.loads(out)["start"] == "at-rest"
    # a python-control plant gets the neutral defaults too
    assert simulate(1.0, 0.5, 0.5, plant=control.tf([1.0], [1.0, 1.0]), h=0.1).settings.start == \
        "running"
