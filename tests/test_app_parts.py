"""The app's parts that need no browser: fields, starts, the saved config, the command line."""

import numpy as np
import pytest
import yaml

from tuner.app.compute import evaluate, prepare, stability_map, violations
from tuner.app.forms import Problem, decode_upload, number, parse_bounds, plant_mapping
from tuner.app.saving import config_file
from tuner.app.sources import load_start
from tuner.cli import main
from tuner.errors import InputError

LAG3 = {"tf": {"num": [1.0], "den": [1.0, 3.0, 3.0, 1.0]}}


@pytest.mark.parametrize("text, needle", [
    ("abc", "h: not a number ('abc')"), ("nan", "h: not a finite number"), ("-1", "h: must be > 0"),
    ("", "h: needed"), ("1e999", "h: not a finite number")])
def test_a_number_field_refuses_text_in_one_line(text, needle):
    with pytest.raises(InputError) as err:
        number("h", text, positive=True)
    assert needle in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("text, needle", [
    ("5", "expected LOW:HIGH"), ("a:1", "not a number"), ("3:1", "empty range"),
    ("-1:2", "gains are >= 0")])
def test_bounds_fields_refuse_bad_ranges(text, needle):
    with pytest.raises(InputError, match=needle):
        parse_bounds("kp bounds", text)


@pytest.mark.parametrize("text, needle", [
    ("", "empty"), ("[1, 2]", "top level must be a mapping"), ("tf: {num: [1]", "YAML syntax"),
    ("tf: {num: [1], den: [1, 1]}\ntf: {num: [2], den: [1, 1]}", "duplicate key 'tf'"),
    ("!!python/object/apply:os.system ['true']", "could not determine a constructor"),
    ("ss: {A: [[0, 1], [-2, -3]], B: [0, 1], C: [1, 0], D: 1}", "D"),
    ("zpk: {zeros: [], poles: [-1], gain: 1}\nfoo: 1", "foo: unknown key"),
    ("robot: {r: 0.05}", "robot form is not offered"),
    ("tf: {num: [1], den: " + str([1.0] * 20) + "}", "at most 8 states")])
def test_a_pasted_plant_is_read_safely_or_refused_in_one_line(text, needle, tmp_path,
                                                             monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(InputError) as err:
        plant_mapping(text)
    assert needle in str(err.value) and "\n" not in str(err.value)
    assert list(tmp_path.iterdir()) == []


def test_uploads_are_checked_for_size_and_text():
    with pytest.raises(InputError, match="at most 3 bytes"):
        decode_upload("dDogMQ==", "a.yaml", 3)
    with pytest.raises(InputError, match="bad base64"):
        decode_upload("not base64!", "a.yaml", 100)
    with pytest.raises(InputError, match="not UTF-8"):
        decode_upload("//4=", "a.yaml", 100)


def test_violations_follow_the_engines_tolerance():
    p = Problem(LAG3, "lag3", ms=1.4, pm=45.0, gm=2.0, overshoot=5.0, criterion="setpoint")
    ok = {"ms": 1.4 * (1 + 1e-7), "phase_margin": 45.0, "gain_margin": None, "stable": True,
          "setpoint.overshoot": 5.0}
    assert violations(p, ok) == set()
    bad = dict(ok, ms=1.41, phase_margin=44.0, **{"setpoint.overshoot": 6.0})
    assert violations(p, bad) == {"ms", "phase_margin", "setpoint.overshoot"}
    assert "stable" in violations(p, dict(ok, stable=False))


def test_the_map_agrees_with_the_exact_test_at_its_points():
    from tuner.stability import is_stable

    s = prepare(Problem(LAG3, "lag3", structure="PI", h=0.1, horizon=50.0))
    x, y, ok = stability_map(s, "kp", "ki", s.start, n=15)
    for j, i in ((0, 0), (7, 3), (14, 14), (3, 12)):
        assert ok[j, i] == bool(is_stable(x[i], y[j], 0.0, settings=s.linear))
    assert ok.any() and not ok.all()


def test_the_saved_config_opens_the_same_page_again(tmp_path):
    p = Problem(LAG3, "lag3", structure="PI", h=0.1, horizon=50.0, pm=40.0, w_max=3.0,
                criterion="setpoint", overshoot=10.0)
    setup = prepare(p)
    gains = {"kp": 0.5, "ki": 0.3, "kd": 0.0}
    name, text = config_file(setup, gains, "nelder-mead")
    assert "overshoot bound (10 %) has no config key" in text
    path = tmp_path / name
    path.write_text(text)
    start = load_start(path)
    assert start.gains == gains and start.engine == "nelder-mead"
    q = start.problem
    assert (q.plant, q.name, q.structure, q.h, q.horizon, q.criterion, q.ms, q.pm, q.w_max) == (
        p.plant, p.name, p.structure, p.h, setup.linear.horizon, p.criterion, p.ms, p.pm,
        p.w_max)
    again = evaluate(prepare(q), gains).metrics
    assert again == evaluate(setup, gains).metrics


def test_the_start_of_a_plant_file(tmp_path):
    path = tmp_path / "motor.yaml"
    path.write_text(yaml.safe_dump({"tf": {"num": [2.0], "den": [0.5, 1.0, 0.0]}}))
    start = load_start(plant=path)
    assert start.problem is None and "type the controller step h" in start.note
    start = load_start(plant=path, h=0.01)
    assert start.problem.h == 0.01 and start.problem.name == "motor"
    (tmp_path / "d.yaml").write_text("tf: {num: [1], den: [1, -0.5]}\ndt: 0.05\n")
    assert load_start(plant=tmp_path / "d.yaml").problem.h == 0.05


@pytest.mark.parametrize("argv, needle", [
    (["app", "no/such.yaml"], "no such file"),
    (["app", "--plant", "p.yaml", "c.yaml"], "not both"),
    (["app", "--h", "0.1"], "--h: goes with --plant"),
    (["app", "--port", "-1"], "must be >= 0"),
    (["app", "--port", "70000"], "--port"),
    (["app", "configs/p_vs_pid.yaml"], "not a config the app opens"),
    (["app", "configs/stability.yaml"], "engines: required key is missing"),
    (["app", "configs/baseline.yaml"], "simulation.plant"),
])
def test_tuner_app_refuses_bad_arguments_in_one_line_before_serving(capsys, argv, needle,
                                                                   monkeypatch):
    from pathlib import Path

    monkeypatch.chdir(Path(__file__).resolve().parent.parent)
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert needle in err and err.count("\n") == 1, err


def test_evaluate_draws_the_unstable_loop_without_margins():
    s = prepare(Problem(LAG3, "lag3", structure="PI", h=0.1, horizon=50.0))
    v = evaluate(s, {"kp": 50.0, "ki": 1.0, "kd": 0.0})
    assert v.metrics["stable"] is False and v.margins is None
    assert v.metrics["ms"] is None and v.metrics["spectral_radius"] > 1
    assert np.isfinite(v.loop).all()


@pytest.mark.parametrize("extra,needle", [("tune: [b, c]\n", "b, c"),
                                          ("fixed: {tf: 0.05}\n", "tf"),
                                          ("simulation_filter", "filter")])
def test_a_config_with_structure_the_page_cannot_show_is_refused(tmp_path, extra, needle):
    sim = ("simulation: {plant: {tf: {num: [1.0], den: [1.0, 1.0]}}, h: 0.1, dt_kin: 0.1, "
           "integral: trapezoid, derivative: backward2"
           + (", derivative_filter: 0.05" if extra == "simulation_filter" else "") + "}\n")
    path = tmp_path / "c.yaml"
    path.write_text(sim + "scenarios: [{name: step}]\nobjective: {weights: {iae: 1.0}}\n"
                    + ("" if extra == "simulation_filter" else extra)
                    + "engines: [{name: auto}]\n")
    with pytest.raises(InputError, match=needle):
        load_start(path)
