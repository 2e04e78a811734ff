"""The vrft engine: the gains of tuner.vrft for the objective's controller, verified on the
objective's loop (model matching by simulation, exact stability), and its config entry."""

import control
import numpy as np
import pytest

from tuner import simulate
from tuner.cli import main
from tuner.config import ENGINE_NAMES
from tuner.engines import ENGINES, make_engine
from tuner.io import write_csv
from tuner.logs import log_from_arrays
from tuner.objective import Objective, Scenario
from tuner.settings import make_settings
from tuner.stability import gain_margin, is_stable
from tuner.vrft import vrft

H = 0.01
GAINS = (10.8, 17.7, 3.2)
RULES = dict(integral="trapezoid", derivative="backward2")


def _mapping(tf):
    return {"tf": {"num": [float(c) for c in tf.num[0][0]],
                   "den": [float(c) for c in tf.den[0][0]]}, "dt": float(tf.dt)}


@pytest.fixture(scope="module")
def data():
    """An open-loop log of the robot (consistent mode) and the model its PID achieves."""
    plant = control.c2d(control.tf([0.05], [1, 0]), H)
    z = control.tf([1, 0], [1], H)
    pid = GAINS[0] + GAINS[1] * H / 2 * (z + 1) / (z - 1) + GAINS[2] * (z - 1) / (H * z)
    m = control.tf(control.feedback(pid * plant, 1))
    u = np.repeat(np.random.default_rng(5).choice([-1.0, 1.0], 80), 20)
    u[:5] = 0.0
    y = control.forced_response(plant, U=u).outputs
    return log_from_arrays(H * np.arange(u.size), u, y), m


def _objective(**fixed):
    s = make_settings(dt_kin=H, horizon=6.0, **RULES)
    return Objective([Scenario("step", s)], weights={"iae": 1.0}, fixed=fixed or None)


def test_engine_names_match_the_registry():
    assert ENGINE_NAMES == tuple(ENGINES)


def test_engine_gives_the_vrft_gains_and_checks_them_on_the_loop(data):
    log, m = data
    obj = _objective()
    res = make_engine("vrft", log=log, reference_model=_mapping(m)).tune(obj)
    lib = vrft(log, _mapping(m), **RULES)
    assert res.gains == pytest.approx(lib.gains, rel=1e-12)
    # the mapping's realisation rounds M's coefficients a little
    assert res.gains == pytest.approx(vrft(log, m, **RULES).gains, rel=1e-7)
    assert all(abs(res.gains[g] - v) < 1e-6 for g, v in zip(("kp", "ki", "kd"), GAINS))
    assert res.extra["vrft_cost"] == pytest.approx(lib.cost, rel=1e-9, abs=1e-20)
    assert res.cost == pytest.approx(obj([res.gains[g] for g in ("kp", "ki", "kd")]), rel=1e-12)
    # matching error by simulation, against python-control's response of M to the step
    s = obj.scenarios[0].settings
    x = simulate(*(res.gains[g] for g in ("kp", "ki", "kd")), settings=s).x
    x_m = control.forced_response(m, U=np.ones(s.steps + 1)).outputs
    check = res.extra["scenarios"]["step"]
    assert check["matching_error"] == pytest.approx(np.linalg.norm(x - x_m) / np.linalg.norm(x_m),
                                                    rel=1e-9)
    assert 0 < check["matching_error"] < 0.1   # the rules' start-up only (no derivative kick)
    kp, ki, kd = (res.gains[g] for g in ("kp", "ki", "kd"))
    assert check["stable"] is bool(is_stable(kp, ki, kd, settings=s)) is True
    assert check["gain_margin"] == pytest.approx(float(gain_margin(kp, ki, kd, settings=s)))
    # VRFT matches the model, not the cost: the verdict compares it with the cost's optimum
    assert res.status in ("ok", "suboptimal") and res.stable
    assert res.message == "" or res.message.startswith("not a local optimum")


def test_structure_from_the_objective_and_bounds(data):
    log, m = data
    res = make_engine("vrft", log=log, reference_model=m).tune(_objective(kd=0.0))
    pi = vrft(log, m, structure="PI", **RULES)
    assert res.gains["kd"] == 0.0 and res.gains == pytest.approx(pi.gains, rel=1e-7)
    with pytest.raises(ValueError, match="fixed.kd = 1; VRFT tunes the free gains"):
        make_engine("vrft", log=log, reference_model=m).tune(_objective(kd=1.0))
    narrow = Objective(_objective().scenarios, weights={"iae": 1.0}, bounds={"ki": (0.0, 10.0)})
    res = make_engine("vrft", log=log, reference_model=m).tune(narrow)
    assert res.gains["ki"] == 10.0 and "outside the objective's bounds (ki=17.7" in res.message
    assert res.extra["vrft_gains"]["ki"] == pytest.approx(17.7, rel=1e-6)


def test_bad_engine_settings(data, tmp_path):
    log, m = data
    with pytest.raises(ValueError, match="log: .*no such file"):
        make_engine("vrft", log=str(tmp_path / "none.csv"), reference_model=m)
    with pytest.raises(ValueError, match="reference_model.tf.den"):
        make_engine("vrft", log=log, reference_model={"tf": {"num": [1.0], "den": [1.0, "a"]}})
    with pytest.raises(ValueError, match="prefilter: must be one of"):
        make_engine("vrft", log=log, reference_model=m, prefilter="x")
    with pytest.raises(TypeError):
        make_engine("vrft", log=log, reference_model=m, budget=3)
    slow = Objective([Scenario("step", make_settings(h=0.02, dt_kin=0.02, **RULES))],
                     weights={"iae": 1.0})
    with pytest.raises(ValueError, match="sampled at 0.01 s; the objective's controller runs at"):
        make_engine("vrft", log=log, reference_model=m).tune(slow)


def test_config_entry(data, tmp_path, capsys, monkeypatch):
    log, m = data
    monkeypatch.chdir(tmp_path)
    write_csv("log.csv", {"t": log.t, "u": log.u, "y": log.y})
    mp = _mapping(m)
    body = (f"simulation: {{dt_kin: 0.01, horizon: 6.0, integral: trapezoid, "
            f"derivative: backward2}}\nobjective: {{weights: {{iae: 1.0}}}}\n"
            f"engines:\n  - name: vrft\n    log: log.csv\n    reference_model: "
            f"{{tf: {{num: {mp['tf']['num']}, den: {mp['tf']['den']}}}, dt: 0.01}}\n")
    (tmp_path / "s.yaml").write_text(body)
    assert main(["validate", "s.yaml"]) == 0
    assert "engines: vrft" in capsys.readouterr().out
    for bad, needle in [(body.replace("log: log.csv", "log: nope.csv"), "engines[0]: log:"),
                        (body.replace("log: log.csv", "log: log.csv\n    budget: 3"),
                         "engines[0].budget: unknown key"),
                        (body.replace("    log: log.csv\n", ""), "engines[0].log: required")]:
        (tmp_path / "bad.yaml").write_text(bad)
        assert main(["validate", "bad.yaml"]) == 2
        err = capsys.readouterr().err
        assert needle in err and err.count("\n") == 1, err
