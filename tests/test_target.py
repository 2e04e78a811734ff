"""Model-reference objective (tuner.target, the tracking metric): target responses against
python-control and plain loops, the objective's tracking against a transcription, recovery
of the paper's gains from the response they produce (nelder-mead and CasADi), bad input."""

import control
import numpy as np
import pytest

from tuner import simulate
from tuner.cli import main
from tuner.engines import make_engine
from tuner.errors import InputError
from tuner.io import write_csv
from tuner.metrics import tracking_error
from tuner.objective import Objective, Scenario
from tuner.settings import make_settings
from tuner.target import Target

PAPER = (10.8, 17.7, 3.2)
SECOND_ORDER = {"tf": {"num": [4.0], "den": [1.0, 3.2, 4.0]}}   # zeta 0.8, wn 2 rad/s


def test_tracking_error_is_the_left_rectangle_sum():
    rng = np.random.default_rng(0)
    x, xt = rng.normal(size=(5, 40)), rng.normal(size=40)
    expected = [0.01 * sum((row[k] - xt[k]) ** 2 for k in range(39)) for row in x]
    assert tracking_error(x, xt, 0.01) == pytest.approx(expected, rel=1e-13)
    assert tracking_error(x[0], xt, 0.01) == pytest.approx(expected[0], rel=1e-13)
    assert tracking_error(np.array([0.0, np.inf, 1.0]), np.zeros(3), 0.1) == np.inf
    with pytest.raises(ValueError, match="tracking"):
        tracking_error(x, xt[:-1], 0.01)


@pytest.mark.parametrize("overrides", [{}, {"reference_shape": "ramp", "x0": 0.3, "horizon": 4.0},
                                       {"h": 0.05, "horizon": 6.0}])
def test_model_target_is_the_zoh_response_to_the_reference(overrides):
    s = make_settings(**overrides)
    x = Target.from_config({"model": SECOND_ORDER}).response(s)
    m = control.c2d(control.tf([4.0], [1.0, 3.2, 4.0]), s.h, "zoh")
    t = np.arange(s.steps + 1) * s.h
    ref = simulate(*PAPER, settings=s).ref
    expected = s.x0 + control.forced_response(m, T=t, U=ref - s.x0).outputs
    assert x == pytest.approx(expected, abs=1e-12)
    assert x[0] == s.x0


def test_model_target_delay_and_discrete_forms():
    s = make_settings(horizon=3.0)
    plain = Target.from_config({"model": SECOND_ORDER}).response(s)
    delayed = Target.from_config({"model": {**SECOND_ORDER, "delay": 0.03}}).response(s)
    assert delayed[3:] == pytest.approx(plain[:-3], abs=1e-15) and np.all(delayed[:3] == 0)
    md = control.c2d(control.tf([4.0], [1.0, 3.2, 4.0]), s.h, "zoh")
    disc = {"tf": {"num": [float(c) for c in md.num[0][0]],
                   "den": [float(c) for c in md.den[0][0]]}, "dt": s.h}
    assert Target.from_config({"model": disc}).response(s) == pytest.approx(plain, abs=1e-12)
    with pytest.raises(InputError, match="must equal the controller step h = 0.01"):
        Target.from_config({"model": {**disc, "dt": 0.02}}).response(s)
    with pytest.raises(InputError, match="not a whole number"):
        Target.from_config({"model": {**SECOND_ORDER, "delay": 0.015}}).response(s)


def test_csv_target_is_interpolated_and_must_cover_the_horizon(tmp_path):
    s = make_settings(horizon=2.0)
    path = tmp_path / "resp.csv"
    ts = np.array([0.0, 0.37, 1.1, 2.0])
    xs = np.array([0.0, 0.5, 1.2, 1.0])
    write_csv(path, {"t": ts, "x": xs})
    x = Target.from_config({"csv": str(path)}).response(s)
    t = np.arange(201) * 0.01
    assert x == pytest.approx([np.interp(tk, ts, xs) for tk in t], abs=1e-15)
    short = tmp_path / "short.csv"
    write_csv(short, {"t": ts[:3], "x": xs[:3]})
    with pytest.raises(InputError, match=r"cover\(s\) t in \[0, 1.1\] s; the scenario runs over"):
        Target.from_config({"csv": str(short)}).response(s)
    # the columns tuner simulate --csv writes are accepted
    res = simulate(*PAPER, horizon=2.0)
    full = tmp_path / "sim.csv"
    write_csv(full, {"t": res.t, "x": res.x, "e": res.e, "w": res.w})
    assert np.array_equal(Target.from_config({"csv": str(full)}).response(s), res.x)


@pytest.mark.parametrize("spec,needle", [
    ({"model": SECOND_ORDER, "csv": "a.csv"}, "needs exactly one of model, csv"),
    ({"modle": SECOND_ORDER}, "target.modle: unknown key"),
    ({"model": {"tf": {"num": [1.0], "den": [1.0, float("nan")]}}}, "target.model.tf.den[1]"),
    ({"model": {"tf": {"num": [1.0, 0.0], "den": [1.0, 1.0]}}}, "not strictly proper"),
    ({"csv": 3}, "target.csv: must be a file path"),
    ({"csv": "/nonexistent/resp.csv"}, "no such file"),
    ("model", "target: must be a mapping"),
])
def test_bad_targets_are_one_line_errors(spec, needle):
    with pytest.raises(InputError) as err:
        Target.from_config(spec)
    assert needle in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("text,needle", [
    ("t,x\n0,1\n0,2\n", "t must increase strictly"),
    ("t,x\n0,1\n1,nan\n", "line 3 (data row 2), column x: not a finite number"),
    ("t,y\n0,1\n1,2\n", "unknown column(s) 'y'; a target response has columns t,x"),
    ("t,e\n0,1\n1,2\n", "missing column(s) x"),
    ("t,x,q\n0,1,1\n1,2,2\n", "unknown column(s) 'q'"),
])
def test_bad_target_files(tmp_path, text, needle):
    path = tmp_path / "resp.csv"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        Target.from_config({"csv": str(path)})
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_objective_tracking_against_a_transcription():
    s = make_settings(horizon=8.0)
    target = Target.from_config({"model": SECOND_ORDER})
    obj = Objective([Scenario("step", s)], weights={"tracking": 2.0, "iae": 0.5}, target=target)
    xt = target.response(s)
    rng = np.random.default_rng(1)
    z = np.column_stack([rng.uniform(2, 20, 300), rng.uniform(0, 20, 300), rng.uniform(0, 3, 300)])
    ev = obj.evaluate(z)   # 300 triples: more than one chunk of stored trajectories
    for i in (0, 137, 299):
        res = simulate(*z[i], settings=s)
        tracking = sum((res.x[k] - xt[k]) ** 2 for k in range(s.steps)) * s.h
        assert ev.metrics["step"]["tracking"][i] == pytest.approx(tracking, rel=1e-12)
        if ev.stable[i]:
            assert ev.cost[i] == pytest.approx(2.0 * tracking + 0.5 * res.metrics.iae, rel=1e-12)
    m = obj.metrics_of(obj.gains_dict(z[0]))["step"]
    assert m.tracking == pytest.approx(ev.metrics["step"]["tracking"][0], rel=1e-12)
    assert "tracking" in m.to_dict() and obj.describe()["target"] == {"model": SECOND_ORDER}
    # without a target the metric does not appear
    assert "tracking" not in Objective().metrics_of(dict(zip(("kp", "ki", "kd"), PAPER)))[
        "step"].to_dict()


def test_objective_needs_target_and_weight_together():
    with pytest.raises(ValueError, match="weights.tracking: needs a target"):
        Objective(weights={"tracking": 1.0})
    with pytest.raises(ValueError, match="target: given but weights.tracking is 0"):
        Objective(target={"model": SECOND_ORDER})
    with pytest.raises(InputError, match="target.model"):
        Objective(weights={"tracking": 1.0}, target={"model": {"robot": {"r": "x"}}})


@pytest.fixture(scope="module")
def paper_fit():
    """The paper loop's own response for (10.8, 17.7, 3.2), as tuner simulates it."""
    res = simulate(*PAPER)
    return Objective(weights={"tracking": 1.0}, target=Target.from_samples(res.t, res.x))


def test_fit_recovers_the_paper_gains_with_nelder_mead(paper_fit):
    assert paper_fit(list(PAPER)) == 0.0   # the same kernel: an exact zero
    best = make_engine("nelder-mead", seed=0, budget=3000, restarts=2, xatol=1e-8,
                       fatol=1e-16).tune(paper_fit)     # from random starts, not the answer
    assert all(abs(best.gains[g] - v) < 1e-4 for g, v in zip(("kp", "ki", "kd"), PAPER)), best.gains


def test_fit_recovers_the_paper_gains_with_casadi(paper_fit):
    engine = make_engine("casadi", seed=0, starts=1, tol=1e-12, max_iter=300)
    model = engine.model(paper_fit)
    # the surrogate is the exact metric (the same loop, unrolled)
    for z in ([10.0, 15.0, 3.0], [12.0, 20.0, 2.5]):
        assert float(model.cost(z)) == pytest.approx(paper_fit(z), rel=1e-9)
    best = engine.tune(paper_fit)
    assert all(abs(best.gains[g] - v) < 1e-4 for g, v in zip(("kp", "ki", "kd"), PAPER)), best.gains


def test_config_target_and_validate(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    body = ("simulation: {horizon: 5.0}\nobjective:\n  weights: {tracking: 1.0}\n"
            "  target: {model: {tf: {num: [4.0], den: [1.0, 3.2, 4.0]}}}\n"
            "engines: [{name: nelder-mead, budget: 20}]\n")
    (tmp_path / "ok.yaml").write_text(body)
    assert main(["validate", "ok.yaml"]) == 0
    for bad, needle in [
        (body.replace("tracking: 1.0", "iae: 1.0"), "objective.target: given but weights.tracking"),
        (body.replace("  target: {model: {tf: {num: [4.0], den: [1.0, 3.2, 4.0]}}}\n", ""),
         "objective.weights.tracking: needs a target"),
        (body.replace("target: {model:", "target: {csv: r.csv, model:"),
         "objective.target: needs exactly one of model, csv"),
        (body.replace("den: [1.0, 3.2, 4.0]", "den: [1.0, 3.2, x]"), "target.model.tf.den[2]"),
    ]:
        (tmp_path / "bad.yaml").write_text(bad)
        capsys.readouterr()
        assert main(["validate", "bad.yaml"]) == 2
        err = capsys.readouterr().err
        assert needle in err and err.count("\n") == 1, err
    (tmp_path / "map.yaml").write_text("objective: {weights: {tracking: 1.0}, target: {model: "
                                       "{tf: {num: [1.0], den: [1.0, 1.0]}}}}\nmaps: [{name: a, "
                                       "x: {axis: kp, range: [0, 1]}, y: {axis: ki, range: [0, 1]},"
                                       " fixed: {kd: 0}}]\n")
    assert main(["validate", "map.yaml"]) == 2
    assert "map cost contours" in capsys.readouterr().err
