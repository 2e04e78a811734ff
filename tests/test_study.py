"""A whole tuning study on a small budget: files, structure, determinism."""

import json

import numpy as np
import pytest
import yaml

from tuner.result import FINISHED
from tuner import simulate
from tuner.cli import main

PNG = b"\x89PNG\r\n\x1a\n"


def _config(tmp_path, name="small"):
    doc = yaml.safe_load(open("configs/baseline.yaml"))
    doc["name"] = name
    doc["simulation"] = {"horizon": 15.0}
    small = {"nelder-mead": {"budget": 80, "restarts": 2}, "optuna": {"trials": 32, "storage": "memory"},
             "casadi": {"starts": 1, "max_iter": 40}, "cvxpy": {"sweep": []}, "classical": {}}
    for e in doc["engines"]:
        e.update(small[e["name"]])
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("study")
    cfg = _config(tmp)
    outs = []
    for i in range(2):
        out = tmp / f"out{i}"
        assert main(["run", str(cfg), "--out", str(out), "--quiet"]) == 0
        outs.append(out)
    return outs


def test_output_files(two_runs):
    out = two_runs[0]
    names = {p.name for p in out.iterdir()}
    assert {"results.json", "trajectories.csv", "step.png", "convergence.png", "report.md"} <= names
    assert "INCOMPLETE" not in names
    for png in ("step.png", "convergence.png"):
        assert (out / png).read_bytes()[:8] == PNG
    header = (out / "trajectories.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["step.t", "step.setpoint", "step.x.reference"]
    assert {"step.x.nelder-mead", "step.x.optuna", "step.x.casadi", "step.x.cvxpy",
            "step.x.classical"} <= set(header)
    report = (out / "report.md").read_text()
    assert "| engine | status | Kp | Ki | Kd | cost |" in report and "## Conclusions" in report
    assert "| stable | feasible |" in report


def test_results_structure_and_resimulated_metrics(two_runs):
    doc = json.loads((two_runs[0] / "results.json").read_text())
    assert set(doc) >= {"config", "reference", "engines", "versions", "config_sha256", "seeds",
                        "conclusions"}
    assert set(doc["reference"]["gains"]) == {"kp", "ki", "kd"}
    assert "step" in doc["reference"]["metrics"]
    assert [e["engine"] for e in doc["engines"]] == ["nelder-mead", "optuna", "casadi", "cvxpy",
                                                     "classical"]
    for e in doc["engines"]:
        assert e["status"] in FINISHED, e["message"]
        assert set(e) >= {"engine", "gains", "cost", "metrics", "stable", "evaluations",
                          "wall_time_s", "settings"}
        g = e["gains"]
        again = simulate(g["kp"], g["ki"], g["kd"], horizon=15.0).metrics.to_dict()
        assert e["metrics"]["step"] == json.loads(json.dumps(again))
        assert e["stable"]
    ref_cost = doc["reference"]["cost"]
    for name in ("nelder-mead", "optuna", "casadi"):
        e = next(x for x in doc["engines"] if x["engine"] == name)
        assert e["cost"] <= ref_cost
    assert doc["versions"]["tuner"] and doc["versions"]["numpy"]


def test_same_seed_same_gains(two_runs):
    a, b = (json.loads((o / "results.json").read_text()) for o in two_runs)
    assert [e["gains"] for e in a["engines"]] == [e["gains"] for e in b["engines"]]


def test_conclusions_follow_the_numbers():
    from tuner.report import conclusions

    doc = {"reference": {"gains": {"kp": 12.0, "ki": 17.7, "kd": 3.2}, "cost": 50.0,
                         "metrics": {"step": {"overshoot": 40.0, "settling_time": 9.0}}},
           "objective": {"bounds": {"kp": [0, 30], "ki": [0, 40], "kd": [0, 6]}, "fixed": {}},
           "engines": [{"engine": "nelder-mead", "status": "ok", "cost": 1.3, "stable": True,
                        "gains": {"kp": 30.0, "ki": 0.0, "kd": 0.0}, "extra": {},
                        "metrics": {"step": {"overshoot": 0.0, "settling_time": 1.3,
                                             "steady_state_error": 0.0}}}]}
    text = " ".join(conclusions(doc))
    assert "upper bound of kp" in text and "nearly proportional" in text
    doc["engines"][0]["gains"] = {"kp": 12.0, "ki": 20.0, "kd": 2.0}
    text = " ".join(conclusions(doc))
    assert "upper bound" not in text and "nearly proportional" not in text
    doc["engines"][0]["cost"] = 60.0
    assert "Worse than the reference gains: nelder-mead" in " ".join(conclusions(doc))
    assert np.isfinite(doc["reference"]["cost"])


def test_an_interrupt_turned_into_another_error_still_stops_the_run(tmp_path, monkeypatch,
                                                                     capsys):
    # optuna's journal lock, interrupted while it waits, raises RuntimeError from its
    # cleanup: that is a Ctrl-C, not one failed engine among several (exit 130)
    from tuner.engines.nelder_mead import NelderMead

    def tune(self, objective, progress=None):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise RuntimeError("Error: did not possess lock") from None

    monkeypatch.setattr(NelderMead, "tune", tune)
    doc = yaml.safe_load(_config(tmp_path).read_text())
    doc["engines"] = [e for e in doc["engines"] if e["name"] in ("nelder-mead", "classical")]
    cfg = tmp_path / "two.yaml"
    cfg.write_text(yaml.safe_dump(doc))
    out = tmp_path / "out"
    assert main(["run", str(cfg), "--out", str(out), "--quiet"]) == 130
    assert capsys.readouterr().err.strip() == "tuner: interrupted"
    assert (out / "INCOMPLETE").exists() and not (out / "results.json").exists()
