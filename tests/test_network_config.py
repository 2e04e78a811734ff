"""Networks from YAML: plants as blocks joined by name or as functions named by import
path, signals, and the network study end to end."""

import copy

import control
import numpy as np
import pytest
import yaml

from tuner.cli import main
from tuner.network import Controller, Network
from tuner.network_config import FunctionPlantSchema, LinearPlantSchema
from tuner.network_sim import simulate_network
from tuner.signals import SignalError, signal_values

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "network_cascade.yaml"


def test_blocks_joined_by_name_are_python_controls_interconnection():
    cfg = yaml.safe_load(CONFIG.read_text())
    plant = LinearPlantSchema(**cfg["plant"]).system()
    inner = control.tf(3, [1, 2], inputs="v", outputs="y1")
    outer = control.tf(10, [1, 3, 3, 1], inputs="y1", outputs="y2")
    load = control.summing_junction(["u", "d"], "v")
    want = control.interconnect([load, inner, outer], inputs=["u", "d"], outputs=["y1", "y2"])
    loops = [Controller("outer", measures="y2", setpoint=1.0, kp=0.1, ki=0.02),
             Controller("inner", measures="y1", setpoint="outer", drives="u", kp=2.0, ki=5.0)]
    a = simulate_network(Network(plant, loops, inputs={"d": 0.2}, h=0.05, horizon=20.0))
    b = simulate_network(Network(want, loops, inputs={"d": 0.2}, h=0.05, horizon=20.0))
    assert np.array_equal(a.y["y2"], b.y["y2"]) and np.array_equal(a.u["u"], b.u["u"])


def test_a_controllers_actuator_comes_from_its_keys():
    from tuner.network_config import ControllerSchema

    c = ControllerSchema(name="inner", measures="y1", drives="u", rate_limit=0.5,
                         lag=0.1, every=3).controller()
    assert (c.rate_limit, c.lag, c.every) == (0.5, 0.1, 3)
    c = ControllerSchema(name="inner", measures="y1", drives="u").controller()
    assert (c.rate_limit, c.lag, c.every) == (float("inf"), 0.0, 1)


def test_a_function_named_by_import_path_is_that_function():
    spec = FunctionPlantSchema(function="tuner.models.kinematics:follower_rates",
                               output="tuner.models.kinematics:follower_outputs",
                               states=["x", "y", "heading"], inputs=["w_r", "w_l", "hand_x", "hand_y"],
                               outputs=["ahead", "bearing", "x", "y", "heading"], params=[0.05, 0.1])
    from tuner.models.kinematics import follower_rates

    plant = spec.system()
    assert plant.rhs is follower_rates or plant.python_rhs is follower_rates
    for ref, match in (("tuner.models.kinematics:nothing", "has no function 'nothing'"),
                       ("__import__('os')", "expected 'package.module:function'"),
                       ("no_such_module:f", "cannot import 'no_such_module'")):
        with pytest.raises(ValueError, match=match):
            FunctionPlantSchema(function=ref, states=["a"], inputs=["u"]).system()


def test_signals_are_their_formulas():
    t = np.linspace(0.0, 4.0, 401)
    assert np.array_equal(signal_values({"step": {"at": 1.0, "size": 2.0, "initial": -1.0}}, t),
                          np.where(t >= 1.0, 1.0, -1.0))
    assert np.allclose(signal_values({"ramp": {"at": 1.0, "slope": 0.5}}, t),
                       0.5 * np.clip(t - 1.0, 0, None), rtol=0, atol=1e-15)
    assert np.allclose(signal_values({"sine": {"amplitude": 2.0, "period": 2.0, "offset": 1.0}}, t),
                       1.0 + 2.0 * np.sin(np.pi * t), rtol=0, atol=1e-12)
    assert signal_values(3.5, t) == 3.5


def test_a_csv_signal_is_interpolated_and_must_cover_the_run(tmp_path):
    f = tmp_path / "r.csv"
    f.write_text("t,r,other\n0,0,9\n1,2,9\n2,2,9\n")
    got = signal_values({"csv": {"file": str(f), "column": "r"}}, [0.0, 0.25, 1.5, 2.0])
    assert got.tolist() == [0.0, 0.5, 2.0, 2.0]
    with pytest.raises(SignalError, match="covers t = 0 .. 2 s; the run needs 0 .. 3 s"):
        signal_values({"csv": {"file": str(f), "column": "r"}}, [0.0, 3.0])


@pytest.mark.parametrize("spec,match", [
    ({"square": {}}, "s: unknown signal 'square'"),
    ({"step": {"when": 1.0}}, r"s\.step\.when: unknown key"),
    ({"sine": {"period": 0.0}}, r"s\.sine\.period: expected a number > 0"),
    ({"step": {}, "ramp": {}}, "s: expected a number or one of"),
    (float("nan"), "s: expected a finite number"),
])
def test_a_bad_signal_is_one_line_naming_its_key(spec, match):
    with pytest.raises(SignalError, match=match):
        signal_values(spec, [0.0, 1.0], "s")


def _run(capsys, *argv):
    code = main(list(argv))
    return code, capsys.readouterr()


def test_the_network_study_tunes_the_yaml_cascade(tmp_path, capsys):
    """configs/network_cascade.yaml, shortened: the gains it reports give the metrics it
    reports, and its cost is the objective's at them."""
    from tuner.studies.network import load

    cfg = yaml.safe_load(CONFIG.read_text())
    cfg["settings"]["horizon"] = 30.0
    cfg["engine"] = {"name": "auto", "samples": 64, "polish": 1, "polish_budget": 30,
                     "final_budget": 30}
    path = tmp_path / "net.yaml"
    path.write_text(yaml.safe_dump(cfg))
    code, _ = _run(capsys, "run", str(path), "--out", str(tmp_path / "out"))
    assert code == 0
    import json

    doc = json.loads((tmp_path / "out" / "results.json").read_text())
    _, objective, nets = load(path)
    assert doc["cost"] == pytest.approx(objective(objective.free_vector(doc["gains"])), rel=1e-12)
    for name, net in nets.items():
        res = simulate_network(net, doc["gains"])
        for loop, m in res.metrics.items():
            assert doc["scenarios"][name]["metrics"][loop]["iae"] == pytest.approx(m.iae, rel=1e-12)
    assert doc["status"] in ("ok", "suboptimal", "infeasible", "budget")
    assert (tmp_path / "out" / "responses.png").stat().st_size > 1000
    _check_export_of_the_results(tmp_path, capsys, path, nets, doc)


def _check_export_of_the_results(tmp_path, capsys, config, nets, doc):
    """``tuner export`` of a network study's results: the exports of the network the config
    builds, at the gains the results report (tests/test_network_export.py checks those
    against the simulator); a changed config, an unstable or infeasible result, a single-loop
    format are refused in one line, and nothing is written."""
    import json

    from tuner.export import network_c_source, network_python_source

    results = tmp_path / "out" / "results.json"
    first, last = list(nets)[0], list(nets)[-1]
    for fmt, render, scenario in (("python", network_python_source, None),
                                  ("c", network_c_source, last)):
        out = tmp_path / f"net.{fmt}"
        extra = [] if scenario is None else ["--scenario-name", scenario]
        code, io = _run(capsys, "export", str(results), "--format", fmt, "--out", str(out), *extra)
        assert code == 0, io.err
        text = out.read_text()
        origin = next(line for line in text.splitlines() if "From: " in line).split("From: ")[1]
        assert text == render(nets[scenario or first], doc["gains"], origin=origin)
        assert str(results) in origin and f"scenario {scenario or first}" in origin
        assert "2 controllers" in io.out
    unstable = copy.deepcopy(doc)
    unstable["scenarios"][first]["stability"] = {"stable": False, "spectral_radius": 1.2}
    bad = tmp_path / "unstable.json"
    bad.write_text(json.dumps(unstable))
    # a result that violates its constraints is refused as a single loop's is
    infeasible = dict(doc, status="infeasible", feasible=False, message="ms 2.1 against max 1.4")
    over = tmp_path / "infeasible.json"
    over.write_text(json.dumps(infeasible))
    cases = [([str(results), "--format", "ros2"], "--format ros2: a network exports as c or python"),
             ([str(results), "--format", "c", "--kp", "1"], "--kp: a network's results file"),
             ([str(results), "--format", "c", "--scenario-name", "nope"],
              "--scenario-name nope: no such scenario"),
             ([str(bad), "--format", "c"], f"gains are unstable in scenario {first}"),
             ([str(over), "--format", "python"], "violate the objective's constraints (ms 2.1")]
    for argv, match in cases:
        out = tmp_path / "refused.h"
        code, io = _run(capsys, "export", *argv, "--out", str(out))
        assert code == 2 and match in io.err and len(io.err.strip().splitlines()) == 1, io.err
        assert not out.exists()
    config.write_text(config.read_text() + "\n# edited after the run\n")
    out = tmp_path / "changed.py"
    code, io = _run(capsys, "export", str(results), "--format", "python", "--out", str(out))
    assert code == 2 and "changed since the run" in io.err and not out.exists()
    code, io = _run(capsys, "export", str(results), "--format", "python", "--out", str(out),
                    "--force")
    text = out.read_text()
    origin = next(line for line in text.splitlines() if "From: " in line).split("From: ")[1]
    assert code == 0 and text == network_python_source(nets[first], doc["gains"], origin=origin)


@pytest.mark.parametrize("change,match", [
    (lambda c: c["controllers"][0].update(kq=1.0), r"controllers\[0\]\.kq: unknown key"),
    (lambda c: c["plant"]["blocks"].pop(0), "plant.blocks: could not find signal u"),
    (lambda c: c.update(plant={"tf": {"num": [1], "den": [1, 1]}}), "plant: give blocks"),
    (lambda c: c["controllers"][0].update(measures="y9"),
     "controller 'outer': measures: unknown output 'y9'"),
    (lambda c: c.update(engine={"name": "casadi"}),
     "engine.name: 'casadi': does not tune several loops"),
    # refused by name before its own keys (vrft's required log) are read
    (lambda c: c.update(engine={"name": "vrft"}),
     "engine.name: 'vrft': does not tune several loops"),
    (lambda c: c.update(engine={"name": "bogus"}),
     "engine.name: 'bogus': unknown engine; a network is tuned by auto"),
    (lambda c: c["bounds"].update({"inner.ki": [5.0, 1.0]}),
     r"bounds.inner.ki: expected finite low < high"),
    (lambda c: c["controllers"][0].update(meassures=c["controllers"][0].pop("measures")),
     r"controllers\[0\]\.meassures: unknown key \(did you mean 'measures'\?\)"),
    (lambda c: c["fixed"].update({"outer.kp": 0.1}), "bounds.outer.kp: the parameter is fixed"),
    (lambda c: c["controllers"][1].update(rate_limit=0.0),
     r"controllers\[1\]\.rate_limit: must be > 0"),
    (lambda c: c["controllers"][1].update(lag=-0.1), r"controllers\[1\]\.lag: .*0"),
    (lambda c: c["controllers"][0].update(every=0), r"controllers\[0\]\.every: .*0"),
    (lambda c: c["controllers"][0].update(every=1.5), r"controllers\[0\]\.every: "),
    (lambda c: c["controllers"][0].update(every=4),
     r"constraints\.(inner|outer)\.ms: margins are defined for loops of one rate; "
     r"controller 'outer'"),
    (lambda c: c["settings"].update(integral="simpson"),
     r"constraints\.(inner|outer)\.ms: margins are defined for time-invariant loops; the "
     r"'simpson' rule alternates"),
    (lambda c: c["scenarios"]["setpoint"]["signals"].update(
        r={"csv": {"file": "no_such.csv", "column": "r"}}),
     "scenarios.setpoint.signals.r.csv: no_such.csv: no such file"),
])
def test_a_bad_network_config_is_one_line_and_writes_nothing(tmp_path, capsys, change, match):
    import re

    cfg = copy.deepcopy(yaml.safe_load(CONFIG.read_text()))
    change(cfg)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(cfg))
    code, out = _run(capsys, "run", str(path), "--out", str(tmp_path / "out"))
    assert code == 2
    line = out.err.strip()
    assert "\n" not in line and "Traceback" not in line and re.search(match, line), line
    assert not (tmp_path / "out").exists()


def test_an_operating_point_of_the_wrong_size_is_one_line_naming_its_scenario():
    from tuner.network import NetworkError
    from tuner.network_analysis import OperatingPoint
    from tuner.network_objective import NetworkObjective, NetworkScenario
    from tuner.robot_plane import follower

    net = follower(1.0, 0.0, follow=0.3, h=0.02, horizon=2.0)
    bad = NetworkScenario("still", net, 1.0, OperatingPoint((0.0, 0.0), (0.0, 0.0, 0.3, 0.0)))
    with pytest.raises(NetworkError, match=r"scenarios\.still\.operating_point: expected 3 "
                                           r"finite states and 4 inputs \(got 2 and 4\)"):
        NetworkObjective([bad], weights={"distance.iae": 1.0},
                         bounds={p: (0, 1) for p in net.parameters})


def test_a_failed_engine_reports_no_numbers_and_its_export_says_why(tmp_path, capsys):
    """An engine that gives no gains (classical's SIMC has no network form): status failed,
    no scenario evaluated at zero gains, no figure, and the export refused as failed."""
    import json

    cfg = yaml.safe_load(CONFIG.read_text())
    cfg["engine"] = {"name": "classical", "rule": "simc"}
    path = tmp_path / "net.yaml"
    path.write_text(yaml.safe_dump(cfg))
    code, _ = _run(capsys, "run", str(path), "--out", str(tmp_path / "out"))
    assert code == 0
    doc = json.loads((tmp_path / "out" / "results.json").read_text())
    assert doc["status"] == "failed" and doc["gains"] == {} and doc["scenarios"] == {}
    assert doc["feasible"] is False and "gave no gains" in doc["conclusions"][0]
    assert not (tmp_path / "out" / "responses.png").exists()
    out = tmp_path / "x.h"
    code, io = _run(capsys, "export", str(tmp_path / "out" / "results.json"), "--format", "c",
                    "--out", str(out))
    assert code == 2 and "the engine's status is failed" in io.err and not out.exists()
