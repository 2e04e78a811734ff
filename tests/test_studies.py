"""The studies of tuner.studies: tiny configs, invariants and computed conclusions."""

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from tuner.errors import ConfigError, InputError
from tuner.study import run_config
from tuner.studies import STUDIES, get_study

ROOT = Path(__file__).resolve().parent.parent
PNG = b"\x89PNG\r\n\x1a\n"


def _script(kind):
    return get_study(kind)


def _write(tmp_path, name, text):
    path = tmp_path / "configs" / name
    path.parent.mkdir(exist_ok=True)
    path.write_text(text)
    return path


def _png_ok(path):
    return path.is_file() and path.read_bytes()[:8] == PNG


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper") / "out"
    return run_config(ROOT / "configs" / "paper.yaml", out)


def test_paper_figures_exist_and_kd51_diverges(paper_run):
    out, doc = paper_run.out_dir, paper_run.results
    for name in ("kp5", "ki30", "kd51", "final", "sin_check", "modes"):
        assert _png_ok(out / f"{name}.png"), name
    assert not (out / "INCOMPLETE").exists()
    kd51 = doc["figures"]["kd51"]
    assert kd51["stable"] is False and kd51["spectral_radius"] > 1
    assert kd51["metrics"]["settled"] is False and kd51["late_error_growth"] > 1
    assert doc["kd_boundary"]["paper"]["boundary"] == pytest.approx(4.97307, abs=1e-5)
    final = doc["figures"]["final"]["metrics"]
    assert final["overshoot"] == pytest.approx(40.15, abs=0.01)
    saved = json.loads((out / "results.json").read_text())
    for key in ("figures", "claims", "kd_boundary", "simulation_view", "sin_check", "modes",
                "conclusions", "versions"):
        assert key in saved


def test_paper_claims_follow_the_numbers(paper_run):
    mod = _script("paper_figures")
    doc = copy.deepcopy(paper_run.results)
    row = next(r for r in mod.evaluate_claims(doc) if r["claim"].startswith("final response overshoot"))
    assert row["holds"] is True
    doc["figures"]["final"]["metrics"]["overshoot"] = 60.0
    row = next(r for r in mod.evaluate_claims(doc) if r["claim"].startswith("final response overshoot"))
    assert row["holds"] is False
    doc["claims"] = mod.evaluate_claims(doc)
    assert any("does not hold" in c for c in mod.conclusions(doc))


def test_paper_model_reference_fit_recovers_the_gains(paper_run):
    mr = paper_run.results["model_reference"]
    assert [r["engine"] for r in mr["engines"]] == ["nelder-mead", "casadi"]
    for r in mr["engines"]:
        assert r["recovered"] and r["max_error"] <= 1e-4, r
        assert all(abs(r["gains"][g] - v) <= 1e-4 for g, v in mr["gains"].items())
    assert "## Model-reference fit" in (paper_run.out_dir / "report.md").read_text()


def test_paper_inverse_problem_against_an_independent_solution(paper_run):
    import numpy as np
    from scipy.optimize import nnls

    from tuner import simulate
    from tuner.settings import make_settings
    from tuner.stability import gain_margin

    inv = paper_run.results["inverse"]
    names = inv["metrics"]
    gains = inv["gains"]
    # one gradient entry by a plain two-point difference of scalar simulations
    rel = inv["rel_step"]
    up, down = dict(gains), dict(gains)
    up["kd"] *= 1 + rel
    down["kd"] *= 1 - rel
    f = [simulate(g["kp"], g["ki"], g["kd"]).metrics.itae for g in (up, down)]
    itae = simulate(gains["kp"], gains["ki"], gains["kd"]).metrics.itae
    assert inv["gradients"]["itae"][2] == pytest.approx((f[0] - f[1]) / (2 * rel) / itae,
                                                        rel=1e-6)
    noise = make_settings(noise_std=inv["noise_std"], seed=inv["seed"])
    f = [simulate(g["kp"], g["ki"], g["kd"], settings=noise).metrics.w_std for g in (up, down)]
    w0 = simulate(gains["kp"], gains["ki"], gains["kd"], settings=noise).metrics.w_std
    assert inv["gradients"]["w_std"][2] == pytest.approx((f[0] - f[1]) / (2 * rel) / w0, rel=1e-6)
    gm = [float(gain_margin(g["kp"], g["ki"], g["kd"])) for g in (up, down)]
    assert inv["gradients"]["gain_margin"][2] == pytest.approx(
        (gm[0] - gm[1]) / (2 * rel) / inv["values"]["gain_margin"], rel=1e-5)
    # the same minimisation by NNLS: columns = metric gradients and minus the constraint's,
    # the sum-to-one condition as a heavily weighted extra row
    g = np.array([inv["gradients"][m] for m in names]).T
    a = np.hstack([g, -np.array(inv["gradients"]["gain_margin"])[:, None]])
    big = 1e4
    a = np.vstack([a, big * np.r_[np.ones(len(names)), 0.0]])
    b = np.r_[np.zeros(3), big]
    sol, _ = nnls(a, b)
    residual = np.linalg.norm(a[:3] @ sol)
    assert inv["with_gain_margin"]["residual"] == pytest.approx(residual, rel=1e-3, abs=1e-6)
    for m, w in zip(names, sol[:-1] / sol[:-1].sum()):
        assert inv["with_gain_margin"]["weights"][m] == pytest.approx(w, abs=2e-3)
    # the verdict follows the numbers, and the descent check shows it: the weighted cost falls
    assert inv["stationary"] == (inv["with_gain_margin"]["residual"] <= inv["residual_tol"])
    d = inv["descent"]
    if not inv["stationary"]:
        change = d["weighted_moved"] / d["weighted_at"] - 1
        assert change < 0 and change == pytest.approx(d["predicted_change"], rel=0.05)
    text = " ".join(paper_run.results["conclusions"])
    assert "Inverse problem" in text and "Ms is not defined for the paper's loop" in text


def test_paper_config_rejects_unknown_keys(tmp_path):
    path = _write(tmp_path, "bad.yaml", "study: paper_figures\nfigures: []\nbogus: 1\n")
    with pytest.raises(ConfigError) as exc:
        run_config(path, tmp_path / "out")
    assert "\n" not in str(exc.value)


P_VS_PID = """
study: p_vs_pid
engine: {name: nelder-mead, budget: 40, restarts: 1}
structures: [P, PI, PID]
scenarios:
  - name: step
  - name: ramp
    settings: {reference_shape: ramp, ramp_speed: 0.2}
    objective: {weights: {iae: 10.0, steady_state_error: 100.0}}
    key_metric: steady_state_error
combined: {}
"""


def test_p_vs_pid_tiny(tmp_path):
    path = _write(tmp_path, "pvp.yaml", P_VS_PID)
    outcome = run_config(path, tmp_path / "out")
    doc = outcome.results
    by = {s["structure"]: s for s in doc["structures"]}
    assert set(by) == {"P", "PI", "PID"}
    for s in doc["structures"]:
        assert {"structure", "gains", "metrics", "per_scenario"} <= set(s)
        assert set(s["per_scenario"]) == {"step", "ramp"}
    # an integrating plant under P tracks a ramp with a constant, nonzero error; PI removes it
    assert by["P"]["per_scenario"]["ramp"]["metrics"]["steady_state_error"] > 1e-3
    assert by["PI"]["per_scenario"]["ramp"]["metrics"]["steady_state_error"] < 1e-4
    for name in ("heatmap", "step", "ramp"):
        assert _png_ok(outcome.out_dir / f"{name}.png")
    saved = json.loads((outcome.out_dir / "results.json").read_text())
    assert "structures" in saved and "conclusions" in saved


def test_p_vs_pid_conclusions_follow_the_numbers():
    mod = _script("p_vs_pid")
    assert mod.simplest_within({"P": 1.01, "PI": 1.0, "PID": 1.0}, 0.02) == "P"
    assert mod.simplest_within({"P": 1.05, "PI": 1.0, "PID": 1.0}, 0.02) == "PI"
    assert mod.simplest_within({"P": 1.5, "PI": 1.2, "PID": 1.0}, 0.02) == "PID"
    metrics = {"settling_time": 1.0}
    doc = {"tolerance": 0.02, "combined": None, "config": {"bounds": {"kp": [0, 30], "ki": [0, 40],
                                                                      "kd": [0, 6]}},
           "scenarios": [{"name": "step", "key_metric": "settling_time"}],
           "structures": [{"structure": s, "gains": None, "per_scenario": {"step": {
               "cost": c, "metrics": metrics, "gains": {"kp": 1, "ki": 0, "kd": 0}}}}
               for s, c in (("P", 1.01), ("PID", 1.0))]}
    assert "P suffices" in mod.conclusions(doc)[0]
    doc["structures"][0]["per_scenario"]["step"]["cost"] = 1.5
    assert "PID earns its place" in mod.conclusions(doc)[0]


NUMERICS = """
study: numerics
integral: [simpson-paper, trapezoid]
derivative: [backward3]
h: [0.01]
noise: {samples: 2000, seed: 0}
timing: {repeats: 1, batch: 8}
"""


def test_numerics_tiny(tmp_path):
    pytest.importorskip("control")
    path = _write(tmp_path, "num.yaml", NUMERICS)
    outcome = run_config(path, tmp_path / "out")
    doc = outcome.results
    assert len(doc["grid"]) == 2
    paper = next(r for r in doc["grid"] if r["integral"] == "simpson-paper")
    assert paper["kd_boundary"] == pytest.approx(4.97307, abs=1e-5)
    c = doc["control"]
    assert c["startup_modelled"]["max"] < 1e-9 < c["naive"]["max"]
    assert c["simpson_vs_trapezoid_tf"]["simpson-paper"]["max"] > 1e-9
    for ng in doc["noise_gain"]:
        assert ng["ratio"] == pytest.approx(1.0, abs=0.1)
    assert _png_ok(outcome.out_dir / "control.png") and _png_ok(outcome.out_dir / "rules.png")
    mod = _script("numerics")
    doc2 = copy.deepcopy(doc)
    doc2["control"]["agrees"] = False
    assert any("NOT within" in line for line in mod.conclusions(doc2))


@pytest.fixture(scope="module")
def robot_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("robot") / "out"
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(ROOT)  # the config names its log relative to the repository's folder
        return run_config(ROOT / "configs" / "robot_from_data.yaml", out)


def test_robot_from_data_log_is_what_its_script_makes(robot_run):
    import numpy as np

    doc = robot_run.results
    # the shipped CSV is exactly what the data section makes (full precision round trip)
    assert doc["data"]["reproduced_max_difference"] == 0.0
    idn = doc["identification"]
    assert idn["model"] == "integrator"
    # k per second of log time is r*dt_kin/h (2r in paper mode), within 3 standard errors
    assert idn["k_true"] == pytest.approx(2 * doc["data"]["r"])
    assert abs(idn["params"]["k"] - idn["k_true"]) <= 3 * idn["stderr"]["k"]
    # only the consistent mode reproduces the log
    assert idn["fits"]["consistent"]["fit_percent"] > 95 > idn["fits"]["loop"]["fit_percent"]
    assert idn["consistent_equals_loop_max_difference"] < 1e-12
    for name in ("designs", "fit"):
        assert _png_ok(robot_run.out_dir / f"{name}.png")
    assert np.isfinite(doc["optimum"]["cost"])


def test_robot_from_data_routes_are_checked_on_the_true_loop(robot_run):
    from tuner import simulate
    from tuner.metrics import tracking_error
    from tuner.target import Target
    from tuner.settings import make_settings
    from tuner.stability import is_stable

    doc = robot_run.results
    true_s = make_settings(r=doc["data"]["r"])
    spec = {k: v for k, v in doc["config"]["objective"]["target"].items() if v is not None}
    target = Target.from_config(spec).response(true_s)
    for label, row in doc["routes"].items():
        g = row["gains"]
        x = simulate(g["kp"], g["ki"], g["kd"], settings=true_s).x
        assert row["cost"] == pytest.approx(tracking_error(x, target, true_s.h), rel=1e-12), label
        assert row["stable"] == is_stable(g["kp"], g["ki"], g["kd"], settings=true_s)
        assert row["excess"] == pytest.approx(row["cost"] / doc["optimum"]["cost"] - 1)
        assert row["excess"] >= -1e-9   # nothing beats the true-loop optimum
    mod = _script("robot_from_data")
    text = " ".join(mod.conclusions(doc))
    a, b = doc["routes"]["identified model"], doc["routes"]["VRFT"]
    winner = "identification and tuning on the model" if a["excess"] < b["excess"] else "VRFT"
    assert f"Closer to the true-model optimum: {winner}" in text
    flipped = copy.deepcopy(doc)
    flipped["routes"]["identified model"]["excess"], flipped["routes"]["VRFT"]["excess"] = (
        b["excess"], a["excess"])
    other = "VRFT" if winner != "VRFT" else "identification and tuning on the model"
    assert f"Closer to the true-model optimum: {other}" in " ".join(mod.conclusions(flipped))
    assert "## Units" in (robot_run.out_dir / "report.md").read_text()


def test_robot_from_data_config_is_strict(tmp_path):
    text = (ROOT / "configs" / "robot_from_data.yaml").read_text()
    for bad, needle in [(text + "bogus: 1\n", "bogus: unknown key"),
                        (text.replace("  target: {model:", "  target: {csv: x.csv, modelx:"),
                         "objective.target"),
                        (text.replace("noise_std: 0.005", "noise_std: -1"), "data.noise_std")]:
        path = _write(tmp_path, "rfd.yaml", bad)
        with pytest.raises(ConfigError) as err:
            _script("robot_from_data").load(path)
        assert needle in str(err.value) and "\n" not in str(err.value)

PLANTS = """
study: plants
simulation: {integral: trapezoid, derivative: backward2, ref: 0.0, disturbance: 1.0}
objective: {weights: {iae: 1.0}, constraints: {ms: {max: 1.4}}}
structures: [PI, PID]
engines:
  - {name: nelder-mead, budget: 40, restarts: 1}
  - {name: optuna, trials: 24, batch: 12}
  - {name: casadi, starts: 1, max_iter: 15}
  - {name: cvxpy, sweep: [], n_freq: 100, max_iter: 5}
  - {name: classical}
plants:
  - name: lag3
    title: 1/(s+1)^3
    plant: {tf: {num: [1.0], den: [1.0, 3.0, 3.0, 1.0]}}
    h: 0.1
    horizon: 30.0
    bounds: {kp: [0.0, 6.0], ki: [0.0, 5.0], kd: [0.0, 8.0]}
    start: {kp: 0.2, ki: 0.05, kd: 0.1}
    reference: {label: MATLAB pidtune, structure: PI, kp: 1.14, ki: 0.454, phase_margin: 60.0}
  - name: dead
    plant: {tf: {num: [1.0], den: [1.0, 1.0]}, delay: 0.5}
    h: 0.1
    horizon: 20.0
    bounds: {kp: [0.0, 3.0], ki: [0.0, 3.0], kd: [0.0, 2.0]}
    start: {kp: 0.1, ki: 0.1, kd: 0.02}
"""


def _plant_settings(doc, case):
    from tuner.settings import make_settings

    shared = doc["config"]["simulation"]
    return make_settings(plant=case["plant_config"], h=case["h"], dt_kin=case["h"],
                         horizon=case["horizon"], integral=shared["integral"],
                         derivative=shared["derivative"], ref=shared["ref"],
                         disturbance=shared["disturbance"])


def _zoh_loop(num, den, delay, h, horizon, kp, ki, kd, load=1.0):
    """Plant output y_0..y_N under a unit load at the plant input, written out plainly:
    scipy's ZOH of the transfer function, the delay as a list, the trapezoid integral
    and the backward difference (both 0 at the first step), e_m = 0 - y_{m-1}."""
    from scipy.signal import cont2discrete, tf2ss

    ad, bd, cd, _, _ = cont2discrete(tf2ss(num, den), h, method="zoh")
    line = [0.0] * int(round(delay / h))
    z = np.zeros(ad.shape[0])
    y, integral, e_prev = [float(cd[0] @ z)], 0.0, None
    for m in range(1, int(round(horizon / h)) + 1):
        e = -y[-1]
        if m > 1:
            integral += h / 2 * (e + e_prev)
        u = kp * e + ki * integral + kd * (0.0 if m == 1 else (e - e_prev) / h) + load
        line.append(u)
        z = ad @ z + bd[:, 0] * line.pop(0)
        y.append(float(cd[0] @ z))
        e_prev = e
    return np.array(y)


def _control_margins(num, den, delay, h, kp, ki, kd):
    """Ms (1/stability margin) and phase margin from python-control's own discrete loop."""
    import control

    g = control.sample_system(control.tf(num, den), h, method="zoh")
    g = g * control.tf([1.0], [1.0] + [0.0] * int(round(delay / h)), h)
    c = kp + ki * control.tf([h / 2, h / 2], [1.0, -1.0], h) + kd * control.tf([1.0, -1.0],
                                                                             [h, 0.0], h)
    gm, pm, sm, *_ = control.stability_margins(c * g, method="frd")
    return 1.0 / sm, pm


@pytest.fixture(scope="module")
def plants_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("plants")
    path = _write(root, "plants.yaml", PLANTS)
    return run_config(path, root / "out")


def test_plants_rows_are_recomputed_exactly(plants_run):
    from tuner import simulate
    from tuner.frequency import margins
    from tuner.objective import CONSTRAINT_TOL

    doc = plants_run.results
    assert [c["name"] for c in doc["cases"]] == ["lag3", "lag3-match-ms", "dead"]
    engines = {"nelder-mead", "optuna", "casadi", "cvxpy", "classical"}
    for case in doc["cases"]:
        s = _plant_settings(doc, case)
        for st in ("PI", "PID"):
            rows = [r for r in case["rows"] if r["structure"] == st]
            assert {r["label"] for r in rows if r["kind"] == "engine"} == engines
            assert {r["label"] for r in rows if r["kind"] == "baseline"} == {"SIMC",
                                                                              "Ziegler-Nichols"}
        bound = case["constraints"]["ms"]["max"]
        for r in case["rows"]:
            if r["gains"] is None:
                assert r["status"] != "ok" and r["message"]
                continue
            g = r["gains"]
            if r["structure"] == "PI":
                assert g["kd"] == 0.0
            sim = simulate(g["kp"], g["ki"], g["kd"], settings=s).metrics
            m = margins(g["kp"], g["ki"], g["kd"], settings=s)
            assert r["iae"] == pytest.approx(sim.iae, rel=1e-12), (case["name"], r["label"])
            assert r["ms"] == pytest.approx(m.ms, rel=1e-12), (case["name"], r["label"])
            assert r["phase_margin"] == pytest.approx(m.phase_margin, rel=1e-12)
            if r["stable"]:
                assert r["feasible"] == (r["ms"] <= bound * (1 + CONSTRAINT_TOL)), r
            else:
                assert not r["feasible"]
        for st, scan in case["scans"].items():  # only where nothing was feasible
            assert not any(r["feasible"] for r in case["rows"]
                           if r["structure"] == st and r["kind"] == "engine")


@pytest.mark.parametrize("case_name, num, den, delay", [
    ("lag3", [1.0], [1.0, 3.0, 3.0, 1.0], 0.0), ("dead", [1.0], [1.0, 1.0], 0.5)])
def test_plants_rows_against_an_independent_loop(plants_run, case_name, num, den, delay):
    pytest.importorskip("control")
    doc = plants_run.results
    case = next(c for c in doc["cases"] if c["name"] == case_name)
    rows = [r for r in case["rows"] if r["gains"] is not None and r["stable"]]
    assert rows
    for r in rows:
        g = r["gains"]
        y = _zoh_loop(num, den, delay, case["h"], case["horizon"], g["kp"], g["ki"], g["kd"])
        assert r["iae"] == pytest.approx(case["h"] * np.sum(np.abs(y[:-1])), rel=1e-9)
        assert r["final_error"] == pytest.approx(abs(y[-1]), rel=1e-6, abs=1e-12)
        ms, pm = _control_margins(num, den, delay, case["h"], g["kp"], g["ki"], g["kd"])
        assert r["ms"] == pytest.approx(ms, rel=1e-7)
        assert r["phase_margin"] == pytest.approx(pm, abs=1e-6)


def test_plants_reference_comparison_is_consistent(plants_run):
    from tuner.frequency import margins
    from tuner.objective import CONSTRAINT_TOL

    doc = plants_run.results
    base, matched = doc["cases"][0], doc["cases"][1]
    ref_rows = [r for r in matched["rows"] if r["kind"] == "reference"]
    assert len(ref_rows) == 1 and ref_rows[0]["structure"] == "PI"
    ref = ref_rows[0]
    m = margins(1.14, 0.454, 0.0, settings=_plant_settings(doc, matched))
    assert matched["constraints"] == {"ms": {"max": m.ms}}
    assert ref["ms"] == pytest.approx(m.ms, rel=1e-12) and ref["feasible"]
    assert [r for r in base["rows"] if r["kind"] == "reference"][0]["iae"] == ref["iae"]
    ok = [r for r in matched["rows"] if r["kind"] == "engine" and r["structure"] == "PI"
          and r["feasible"] and r["stable"]]
    line = next(c for c in doc["conclusions"] if c.startswith("lag3-match-ms: MATLAB pidtune"))
    assert f"IAE {ref['iae']:.4g}, Ms {ref['ms']:.4g}, PM {ref['phase_margin']:.1f}°" in line
    if ok:
        best = min(ok, key=lambda r: r["iae"])
        assert best["ms"] <= ref["ms"] * (1 + CONSTRAINT_TOL)
        d = ref["iae"] - best["iae"]
        assert f"{best['label']} reaches IAE {best['iae']:.4g}" in line
        assert f"{abs(d):.4g} ({100 * abs(d) / ref['iae']:.1f} %)" in line
        assert (", lower by " in line) == (d > 0) and (", NOT lower by " in line) == (d <= 0)
    # the conclusions follow the numbers: a reference that were better would be said to be
    mod = _script("plants")
    doc2 = copy.deepcopy(doc)
    for r in doc2["cases"][1]["rows"]:
        if r["kind"] == "reference":
            r["iae"] = 1e-3
    flipped = next(c for c in mod.conclusions(doc2) if c.startswith("lag3-match-ms: MATLAB"))
    assert (" NOT lower by " in flipped) == bool(ok)


def test_plants_outputs(plants_run):
    out, doc = plants_run.out_dir, plants_run.results
    report = (out / "report.md").read_text()
    for case in doc["cases"]:
        assert f"## {case['name']}:" in report
        assert _png_ok(out / case["figure"])
    for label in ("nelder-mead", "optuna", "casadi", "cvxpy", "classical", "SIMC",
                  "Ziegler-Nichols", "MATLAB pidtune"):
        assert label in report
    assert _png_ok(out / "iae_vs_ms.png")
    saved = json.loads((out / "results.json").read_text())
    assert saved["study"] == "plants" and saved["config_sha256"] and saved["versions"]["tuner"]
    assert saved["conclusions"] == doc["conclusions"]
    lines = (out / "table.csv").read_text().splitlines()
    assert len(lines) == 1 + sum(len(c["rows"]) for c in doc["cases"])
    assert not (out / "INCOMPLETE").exists()


def _without_times(obj):
    """A results document without its wall times (the one thing two runs differ in)."""
    if isinstance(obj, dict):
        return {k: _without_times(v) for k, v in obj.items()
                if k not in ("wall_time_s", "engine_time")}
    if isinstance(obj, list):
        return [_without_times(v) for v in obj]
    return obj


def test_plants_resume_keeps_the_finished_cases(plants_run, tmp_path, monkeypatch):
    """--resume was a full rerun (154 s, as long as a fresh run): now only the cases the
    interrupted run did not finish run again, and the result is the uninterrupted one.
    The folder of an uninterrupted run, without its last case, is what a Ctrl-C during
    that case leaves (its other cases kept in cases/)."""
    import shutil

    mod = _script("plants")
    out = tmp_path / "run"
    shutil.copytree(plants_run.out_dir, out)
    assert sorted(p.name for p in (out / mod.CASES).iterdir()) == [
        "dead.json", "lag3-match-ms.json", "lag3.json"]
    for name in ("results.json", "report.md", "table.csv", f"{mod.CASES}/dead.json"):
        (out / name).unlink()
    (out / "INCOMPLETE").write_text("")
    path = _write(tmp_path, "plants.yaml", PLANTS)
    tune, tuned = mod._tune, []

    def interrupted(cfg, case, *args):
        tuned.append(case.name)
        raise KeyboardInterrupt  # Ctrl-C as soon as an engine starts

    monkeypatch.setattr(mod, "_tune", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_config(path, out, resume=True)
    assert tuned == ["dead"]  # the finished cases were not run again
    assert (out / "INCOMPLETE").exists() and not (out / "results.json").exists()
    assert not (out / mod.CASES / "dead.json").exists()

    def counted(cfg, case, *args):
        tuned.append(case.name)
        return tune(cfg, case, *args)

    tuned.clear()
    monkeypatch.setattr(mod, "_tune", counted)
    resumed = run_config(path, out, resume=True)
    assert set(tuned) == {"dead"} and not (out / "INCOMPLETE").exists()
    fresh = json.loads(json.dumps(plants_run.results, default=float))
    again = json.loads(json.dumps(resumed.results, default=float))
    assert _without_times(again["cases"]) == _without_times(fresh["cases"])
    assert again["conclusions"] == fresh["conclusions"]
    saved = [json.loads((d / "results.json").read_text()) for d in (out, plants_run.out_dir)]
    assert _without_times(saved[0]["cases"]) == _without_times(saved[1]["cases"])

    # a kept case is reused only under the config it was run with
    _, cases = mod.load(path)
    assert mod._stored_case(out, cases[0], "another config") is None
    # and one that does not match its own hash is refused, naming it
    (out / "INCOMPLETE").write_text("")
    stored = out / mod.CASES / "lag3.json"
    stored.write_text(stored.read_text().replace('"iae": ', '"iae": 1', 1))
    with pytest.raises(InputError) as err:
        run_config(path, out, resume=True)
    assert str(stored) in str(err.value) and "sha256" in str(err.value)


@pytest.mark.parametrize("change, key", [
    (("h: 0.1\n    horizon: 30.0", "h: 0.1\n    horizon: 30.0\n    bogus: 1"), "bogus"),
    (("ref: 0.0,", "ref: 0.0, h: 0.05,"), "simulation.h"),
    (("ref: 0.0,", "ref: 1.0,"), "simulation"),
    (("delay: 0.5", "delay: 0.55"), "plants[1].plant.delay: 0.55 s is not a whole number"),
    (("structure: PI, kp: 1.14,", "structure: PI, kd: 0.5, kp: 1.14,"), "reference.kd"),
    (("start: {kp: 0.1, ki: 0.1", "start: {kp: 9.0, ki: 0.1"), "start.kp"),
    (("integral: trapezoid", "integral: simpson-paper"), "objective.constraints.ms"),
    (("den: [1.0, 1.0]}", "den: [1.0, .nan]}"), "plants[1].plant.tf.den[1]"),
    (("{name: optuna, trials: 24", "{name: optuna, storage: sqlite, trials: 24"), "storage"),
])
def test_plants_bad_config_exits_2_with_one_line(tmp_path, capsys, change, key):
    from tuner.cli import main

    text = PLANTS.replace(*change)
    assert text != PLANTS
    path = _write(tmp_path, "bad.yaml", text)
    out = tmp_path / "out"
    code = main(["run", str(path), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and key in err and "Traceback" not in err
    assert str(path) in err
    assert not out.exists()


def test_the_registry_is_the_one_list_of_studies():
    import yaml

    modules = {p.stem for p in (ROOT / "studies").glob("*.py") if p.stem != "__init__"}
    assert set(STUDIES) == modules
    for name in STUDIES:
        mod = get_study(name)
        assert mod.__name__ == f"tuner.studies.{name}"
        assert callable(mod.run) and callable(mod.load) and "load" in mod.__all__
    kinds = {(yaml.safe_load(p.read_text()) or {}).get("study", "tuning")
             for p in (ROOT / "configs").glob("*.yaml")}
    assert kinds - {"tuning", "hardware"} == set(STUDIES)


def test_an_unknown_study_is_one_line_naming_the_known_ones(tmp_path):
    import subprocess
    import sys

    path = _write(tmp_path, "x.yaml", "study: bogus\n")
    for cmd in ("validate", "run"):
        proc = subprocess.run([sys.executable, "-m", "tuner.cli", cmd, str(path)],
                              capture_output=True, text=True, cwd=tmp_path)
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.count("\n") == 1 and "unknown study 'bogus'" in proc.stderr
        assert "p_vs_pid" in proc.stderr
    assert not any(p.name != "configs" for p in tmp_path.iterdir())


def test_a_study_runs_as_a_module(tmp_path):
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "tuner.studies.p_vs_pid", "--help"],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0 and "p_vs_pid" in proc.stdout


def test_gain_schedule_study_runs_the_shipped_config(tmp_path):
    """configs/gain_schedule.yaml as shipped (about 10 s): the schedule beats the fixed
    gains at the tuning speeds and at the held-out speeds between the breakpoints, and
    every number in the report is recomputed from the gains it states."""
    from tuner import simulate
    from tuner.schedule import interpolate

    outcome = run_config(ROOT / "configs" / "gain_schedule.yaml", tmp_path / "out")
    doc = outcome.results
    designs = {d["name"]: d for d in doc["designs"]}
    assert set(designs) == {"fixed", "scheduled", "python-control"}
    for part in (False, True):
        total = {n: sum(p["metrics"]["iae"] for p in d["per_speed"].values()
                        if p["held_out"] == part) for n, d in designs.items()}
        assert total["scheduled"] < 0.9 * total["fixed"]
    bp = doc["breakpoints"]
    sched = designs["scheduled"]
    mod = get_study("gain_schedule")
    cfg, settings = mod.load(ROOT / "configs" / "gain_schedule.yaml")
    for p in sched["per_speed"].values():
        # the interpolated table, independently of the study's own helper
        kd = np.interp(p["speed"], bp, [sched["gains"][f"kd[{i}]"] for i in range(len(bp))])
        assert p["gains"]["kd"] == pytest.approx(kd, rel=1e-12)
        assert float(interpolate(bp, [sched["gains"][f"kd[{i}]"] for i in range(len(bp))],
                                 p["speed"])) == p["gains"]["kd"]
        res = simulate(p["gains"]["kp"], 0.0, p["gains"]["kd"], settings=settings[p["speed"]])
        assert res.metrics.iae == pytest.approx(p["metrics"]["iae"], rel=1e-12)
    # python-control's formula, kp = omega^2 l / v^2 with omega 2, l 3
    pc = designs["python-control"]["per_speed"]["v8"]["gains"]
    assert pc["kp"] == pytest.approx(4 * 3 / 64) and pc["kd"] == pytest.approx(2 * 0.5 * 2 * 3 / 64)
    for name in ("gains", "responses"):
        assert _png_ok(outcome.out_dir / f"{name}.png")
    assert "held out" in (outcome.out_dir / "report.md").read_text()
    assert (outcome.out_dir / "table.csv").read_text().count("\n") == 1 + 3 * 7


def test_cascade_study_prices_matlabs_pi_as_python_control_does(tmp_path):
    """configs/cascade.yaml, shortened (h 0.1, 60 s, a small auto budget): MATLAB's PI's
    load IAE and Ms are python-control's (the sampled loop built by hand); the tuned
    designs keep the outer Ms at MATLAB's, and the cascade rejects the load far better."""
    import control
    import yaml

    cfg = yaml.safe_load((ROOT / "configs" / "cascade.yaml").read_text())
    cfg.update(h=0.1, horizon=60.0, engine={"name": "auto", "samples": 256, "polish": 1,
                                              "polish_budget": 40, "final_budget": 60})
    path = tmp_path / "cascade.yaml"
    path.write_text(yaml.safe_dump(cfg))
    outcome = run_config(path, tmp_path / "out")
    doc = outcome.results
    rows = {d["name"]: d for d in doc["designs"]}
    h = 0.1
    kp = 0.0119
    ki = kp / 0.849
    # independently: zoh plant from u + d to y2, the trapezoid PI as a discrete tf
    plant = control.sample_system(control.tf(3, [1, 2]) * control.tf(10, [1, 3, 3, 1]), h, "zoh")
    pi = control.tf([kp + ki * h / 2, -kp + ki * h / 2], [1, -1], h)
    t = np.arange(int(round(60.0 / h)) + 1) * h
    y = control.forced_response(control.feedback(plant, pi), t, np.ones_like(t)).outputs
    e = rows["MATLAB PI"]["evaluation"]
    # the metrics' samples are the horizon's N steps, 0 to N - 1
    iae = h * np.sum(np.abs(y[:-1]))
    assert e["scenarios"]["load"]["outer"]["iae"] == pytest.approx(iae, rel=1e-9)
    w = np.linspace(1e-4, np.pi / h, 200001)
    ms = np.max(np.abs(1.0 / (1.0 + (pi * plant)(np.exp(1j * w * h)))))
    assert e["margins"]["outer"]["ms"] == pytest.approx(ms, rel=1e-6)
    assert doc["ms_max"] == e["margins"]["outer"]["ms"]
    for name in ("tuner PI", "tuner cascade"):
        m = rows[name]["evaluation"]
        assert m["stable"] and m["margins"]["outer"]["ms"] <= doc["ms_max"] * (1 + 1e-6)
        assert rows[name]["status"] in ("ok", "suboptimal")
    assert rows["tuner cascade"]["evaluation"]["margins"]["inner"]["ms"] <= 1.5 * (1 + 1e-6)
    load = {n: rows[n]["evaluation"]["scenarios"]["load"]["outer"]["iae"] for n in rows}
    assert load["tuner cascade"] < 0.2 * load["tuner PI"] < 0.2 * load["MATLAB PI"]
    assert _png_ok(outcome.out_dir / "responses.png")
    assert (outcome.out_dir / "table.csv").read_text().count("\n") == 1 + 3 * 2
    assert "Load-disturbance IAE" in (outcome.out_dir / "report.md").read_text()


def test_robot_plane_study_tunes_both_loops_and_keeps_the_papers_loop(tmp_path):
    """configs/robot_plane.yaml, shortened (two paths of 8 s, P and PI, a small auto
    budget): its numbers are the simulator's at the gains it states, the tuned follower
    is locally stable while following and neutral at rest (the lateral mode), and the
    straight-line check is the paper's loop bit for bit."""
    import yaml

    from tuner.network_analysis import OperatingPoint, stability
    from tuner.network_sim import simulate_network
    from tuner.robot_plane import follower, hand_path, read_path

    cfg = yaml.safe_load((ROOT / "configs" / "robot_plane.yaml").read_text())
    cfg.update(horizon=8.0, structures=["P", "PI"],
               paths={"sidestep": cfg["paths"]["sidestep"], "recorded": cfg["paths"]["recorded"]},
               engine={"name": "auto", "samples": 64, "polish": 1, "polish_budget": 30,
                       "final_budget": 30})
    path = tmp_path / "robot_plane.yaml"
    path.write_text(yaml.safe_dump(cfg))
    outcome = run_config(path, tmp_path / "out")
    doc = outcome.results
    assert doc["paper_check"]["bit_for_bit"] and doc["paper_check"]["lateral_max"] == 0.0
    t = np.arange(401) * 0.02
    hands = {"sidestep": hand_path("sidestep", t, start=1.0, speed=0.2, offset=0.3, at=3.0),
             "recorded": read_path(ROOT / "configs" / "data" / "hand_path.csv", t)}
    for d in doc["designs"]:
        g = d["gains"]
        if d["structure"] == "P":
            assert g["distance.ki"] == g["heading.ki"] == g["distance.kd"] == 0.0
        total = 0.0
        for name, (hx, hy) in hands.items():
            net = follower(hx, hy, distance=tuple(g[f"distance.{k}"] for k in ("kp", "ki", "kd")),
                           heading=tuple(g[f"heading.{k}"] for k in ("kp", "ki", "kd")),
                           follow=0.3, w_max=20.0, h=0.02, horizon=8.0, dt_kin=0.02)
            res = simulate_network(net)
            m = d["evaluation"]["paths"][name]
            assert res.metrics["distance"].iae == pytest.approx(m["distance"]["iae"], rel=1e-12)
            assert res.metrics["heading"].iae == pytest.approx(m["heading"]["iae"], rel=1e-12)
            total += res.metrics["distance"].iae + 0.2 * res.metrics["heading"].iae
        if d["status"] in ("ok", "suboptimal"):  # feasible: the cost is the IAEs alone
            assert d["cost"] == pytest.approx(total, rel=1e-9)
        loc = d["evaluation"]["local_stability"]
        assert loc["moving"]["stable"] and loc["moving"]["label"].startswith("local")
        assert loc["at_rest"]["spectral_radius"] == pytest.approx(1.0, abs=1e-9)
        rest = stability(net, operating_point=OperatingPoint((0, 0, 0), (0, 0, 0.3, 0)))
        assert rest.spectral_radius == pytest.approx(loc["at_rest"]["spectral_radius"], abs=1e-12)
    for name in ("paths", "errors"):
        assert _png_ok(outcome.out_dir / f"{name}.png")
    assert (outcome.out_dir / "table.csv").read_text().count("\n") == 1 + 2 * 2
