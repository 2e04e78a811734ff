"""Tuning on hardware (tuner ask / tuner tell): 30 trials against the simulator as a stand-in
robot from two processes on one sqlite study, every handed-out gain safe on the known model
(checked by eigenvalues along the gain ray), metrics equal to simulation's, bad logs refused."""

import contextlib
import io
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from tuner import simulate
from tuner.cli import main
from tuner.io import write_csv
from tuner.metrics import compute_metrics
from tuner.objective import Objective, Scenario
from tuner.settings import make_settings
from tuner.stability import spectral_radius

ROOT = Path(__file__).resolve().parent.parent
TRUE_R = 0.052          # the robot's real wheel radius; the known model has 0.05
HORIZON = 8.0
CONFIG = f"""\
study: hardware
name: robot
seed: 3
simulation: {{horizon: {HORIZON}}}        # paper mode; the known model: the robot, r = 0.05
objective:
  weights: {{iae: 1.0, overshoot: 0.01}}
bounds: {{kp: [0.0, 30.0], ki: [0.0, 40.0], kd: [0.0, 6.0]}}
start: {{kp: 6.0, ki: 4.0, kd: 0.5}}
safety: {{gain_margin_min: 2.0, samples: 2048}}
storage: sqlite
"""

WORKER = textwrap.dedent("""
    import contextlib, io, json, sys
    from tuner import simulate
    from tuner.cli import main
    from tuner.io import write_csv

    config, study, tag, n, r, horizon = sys.argv[1:7]
    for i in range(int(n)):
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            assert main(["ask", config, "--study", study]) == 0
        s = json.loads(out.getvalue())
        g = s["gains"]
        # the stand-in robot: the true plant, logged as a robot would log it
        res = simulate(g["kp"], g["ki"], g["kd"], r=float(r), horizon=float(horizon))
        log = f"{study}/../log-{tag}-{i}.csv"
        write_csv(log, {"t": res.t, "u": res.w, "y": res.x, "r": res.ref})
        with contextlib.redirect_stdout(io.StringIO()):
            assert main(["tell", log, "--study", study, "--trial", str(s["trial"])]) == 0
""")


def _json(argv):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main([str(a) for a in argv])
    return code, out.getvalue()


def _safe_by_eigenvalues(gains, need=2.0, points=801):
    """Stable for every factor in [1, need] on the known model: the spectral radius of the
    monodromy matrix (eigenvalues, not the Schur-Cohn test that ask uses) stays below 1."""
    kappa = np.linspace(1.0, need, points)
    g = np.array([gains[k] for k in ("kp", "ki", "kd")])
    rho = spectral_radius(kappa * g[0], kappa * g[1], kappa * g[2], horizon=HORIZON)
    return bool(np.all(rho < 1.0))


@pytest.fixture(scope="module")
def robot_study(tmp_path_factory):
    root = tmp_path_factory.mktemp("hardware")
    config = root / "robot.yaml"
    config.write_text(CONFIG)
    study = root / "study"
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    procs = [subprocess.Popen([sys.executable, "-c", WORKER, str(config), str(study), tag, "15",
                               str(TRUE_R), str(HORIZON)], env=env, cwd=root,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for tag in ("a", "b")]
    for p in procs:
        out, err = p.communicate(timeout=900)
        assert p.returncode == 0, err[-3000:]
    return root, config, study


def _trials(study):
    import optuna

    storage = optuna.storages.RDBStorage(f"sqlite:///{study / 'optuna.db'}")
    return optuna.load_study(study_name="robot", storage=storage).get_trials()


def test_thirty_trials_from_two_processes_all_safe(robot_study):
    import optuna

    root, config, study = robot_study
    trials = _trials(study)
    state = optuna.trial.TrialState
    done = [t for t in trials if t.state == state.COMPLETE]
    assert len(done) == 30 and not [t for t in trials if t.state == state.RUNNING]
    # both processes handed out trials (the log file names say which)
    tags = {Path(t.user_attrs["log"]).name.split("-")[1] for t in done}
    assert tags == {"a", "b"}
    # the first suggestion was the user's current gains
    first = min(done, key=lambda t: t.number)
    assert first.user_attrs["gains"] == {"kp": 6.0, "ki": 4.0, "kd": 0.5}
    # none of the handed-out gains is unsafe on the known model
    for t in done:
        assert t.user_attrs["gain_margin"] is None or t.user_attrs["gain_margin"] >= 2.0
        assert _safe_by_eigenvalues(t.user_attrs["gains"]), t.user_attrs
    # every rejected suggestion was told as failed and is unsafe indeed: just past its
    # recorded margin (< 2) the loop is unstable
    unsafe = [t for t in trials if t.state == state.FAIL]
    assert unsafe and all(t.user_attrs["unsafe"] for t in unsafe)
    for t in unsafe:
        g, gm = t.user_attrs["gains"], t.user_attrs["gain_margin"]
        if gm is None:  # unstable at the gains themselves
            assert spectral_radius(g["kp"], g["ki"], g["kd"], horizon=HORIZON) >= 1.0
            continue
        assert gm < 2.0
        k = gm * (1 + 1e-6)
        assert spectral_radius(k * g["kp"], k * g["ki"], k * g["kd"], horizon=HORIZON) >= 1.0


def _same(a, b):
    assert set(a) == set(b)
    for k in a:
        assert (a[k] is None and b[k] is None) or a[k] == pytest.approx(b[k], rel=1e-12,
                                                                        abs=1e-15), k


def test_told_metrics_are_the_simulation_metrics(robot_study):
    import optuna

    root, config, study = robot_study
    s = make_settings(horizon=HORIZON)
    obj = Objective([Scenario("run", s)], weights={"iae": 1.0, "overshoot": 0.01})
    for t in [t for t in _trials(study) if t.state == optuna.trial.TrialState.COMPLETE][:6]:
        g = t.user_attrs["gains"]
        res = simulate(g["kp"], g["ki"], g["kd"], r=TRUE_R, horizon=HORIZON)
        expected = compute_metrics(res.t, res.x, res.ref, res.w).to_dict()
        _same(t.user_attrs["metrics"], expected)
        # the simulator's own metrics (saturation aside) and the objective's weighting
        _same(expected, {**res.metrics.to_dict(), "saturation": 0.0})
        m = {k: np.array([np.nan if v is None else v]) for k, v in res.metrics.to_dict().items()}
        assert t.value == pytest.approx(float(obj.weighted_sum(m, s)[0]), rel=1e-12)


def test_status_and_the_safe_region(robot_study):
    root, config, study = robot_study
    code, out = _json(["ask", "--study", study, "--status", "--json"])
    st = json.loads(out)
    assert code == 0 and st["done"] == 30 and st["pending"] == 0 and st["unsafe"] >= 1
    best = min((t for t in _trials(study) if t.value is not None), key=lambda t: t.value)
    assert st["best"]["trial"] == best.number and st["best"]["cost"] == best.value
    # the safe fraction against an independent estimate (eigenvalues along each ray)
    rng = np.random.default_rng(11)
    pts = rng.uniform([0, 0, 0], [30, 40, 6], size=(300, 3))
    frac = np.mean([_safe_by_eigenvalues(dict(zip(("kp", "ki", "kd"), p)), points=201)
                    for p in pts])
    se = np.sqrt(frac * (1 - frac) / 300) + st["safe_fraction_se"]
    assert abs(st["safe_fraction"] - frac) <= 4 * se, (st["safe_fraction"], frac)
    code, out = _json(["ask", config, "--study", study, "--status"])
    assert code == 0 and "30 trial(s) done" in out and "safe region" in out


def _snapshot(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.name != "ask.lock"}


def _log(path, **edit):
    res = simulate(6.0, 4.0, 0.5, horizon=HORIZON)
    cols = {"t": res.t, "u": res.w, "y": res.x, "r": res.ref}
    for k, v in edit.items():
        if v is None:
            cols.pop(k)
        else:
            cols[k] = v(cols[k].copy())
    write_csv(path, cols)
    return path


def _nan_at(k):
    def f(a):
        a[k] = np.nan
        return a
    return f


BAD_LOGS = [
    ("no_r", dict(r=None), "missing column r"),
    ("nan", dict(y=_nan_at(40)), "line 42 (data row 41), column y: not a finite number"),
    ("short", dict(t=lambda a: a[:100], u=lambda a: a[:100], y=lambda a: a[:100],
                   r=lambda a: a[:100]), "the study's runs last 8 s"),
    ("slow", dict(t=lambda a: 2 * a), "sampled at 0.02 s; the study's controller step h is 0.01"),
    ("wrong_ref", dict(r=lambda a: a * 1.5), "column r: 1.5 where the study's reference is 1.0"),
    ("jitter", dict(t=lambda a: a + np.where(np.arange(a.size) == 7, 0.003, 0.0)),
     "irregular sampling"),
]


@pytest.mark.parametrize("name,edit,needle", BAD_LOGS, ids=[b[0] for b in BAD_LOGS])
def test_bad_logs_exit_2_one_line_nothing_written(robot_study, capsys, name, edit, needle):
    root, config, study = robot_study
    code, out = _json(["ask", config, "--study", study])
    assert code == 0, (out, capsys.readouterr().err)
    trial = json.loads(out)["trial"]
    path = _log(root / f"bad-{name}.csv", **edit)
    before = _snapshot(study)
    capsys.readouterr()
    code = main(["tell", str(path), "--study", str(study), "--trial", str(trial)])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and err.count("\n") == 1 and "Traceback" not in err, \
        (code, err)
    after = _snapshot(study)
    assert after == before, sorted(k for k in after.keys() | before.keys()
                                   if after.get(k) != before.get(k))


def test_bad_trials_and_folders(robot_study, capsys, tmp_path):
    import optuna

    root, config, study = robot_study
    good = _log(root / "good.csv")
    told = next(t.number for t in _trials(study) if t.state == optuna.trial.TrialState.COMPLETE)
    unsafe = next(t.number for t in _trials(study) if t.state == optuna.trial.TrialState.FAIL)
    cases = [
        (["tell", good, "--study", study, "--trial", told], "is already complete"),
        (["tell", good, "--study", study, "--trial", unsafe], "was rejected as unsafe"),
        (["tell", good, "--study", study, "--trial", 99999], "no such trial"),
        (["tell", good, "--study", study, "--trial", "-1"], "must be >= 0"),
        (["tell", good, "--study", tmp_path / "none", "--trial", 0], "no study here"),
        (["ask", "--study", study], "needs CONFIG"),
    ]
    other = tmp_path / "other.yaml"
    other.write_text(CONFIG.replace("seed: 3", "seed: 4"))
    cases.append((["ask", other, "--study", study], "differs from the config the study"))
    bad = tmp_path / "bad.yaml"
    bad.write_text(CONFIG.replace("gain_margin_min: 2.0", "gain_margin_min: 0.5"))
    cases.append((["ask", bad, "--study", tmp_path / "s2"], "safety.gain_margin_min: must be > 1"))
    bad2 = tmp_path / "bad2.yaml"
    bad2.write_text(CONFIG.replace("iae: 1.0", "saturation: 1.0"))
    cases.append((["ask", bad2, "--study", tmp_path / "s3"], "objective.weights"))
    bad3 = tmp_path / "bad3.yaml"
    bad3.write_text(CONFIG.replace("kp: 6.0,", "kp: 60.0,"))
    cases.append((["ask", bad3, "--study", tmp_path / "s4"], "start.kp: 60.0 is outside"))
    before = _snapshot(study)
    for argv, needle in cases:
        capsys.readouterr()
        assert main([str(a) for a in argv]) == 2, argv
        err = capsys.readouterr().err
        assert needle in err and err.count("\n") == 1, (argv, err)
    assert _snapshot(study) == before
    for name in ("s2", "s3", "s4"):
        assert not (tmp_path / name).exists()   # a bad config creates no folder
    assert main(["validate", str(config)]) == 0
    assert main(["run", str(config)]) == 2


def test_unsafe_start_is_rejected_not_handed_out(tmp_path):
    # the paper's gains have an exact gain margin of 1.55 in paper mode: below 2
    config = tmp_path / "c.yaml"
    config.write_text(CONFIG.replace("start: {kp: 6.0, ki: 4.0, kd: 0.5}",
                                     "start: {kp: 10.8, ki: 17.7, kd: 3.2}"))
    code, out = _json(["ask", config, "--study", tmp_path / "s"])
    s = json.loads(out)
    assert code == 0 and s["rejected_unsafe"] >= 1 and s["gains"] != {"kp": 10.8, "ki": 17.7,
                                                                      "kd": 3.2}
    assert s["gain_margin"] >= 2.0 and _safe_by_eigenvalues(s["gains"])


def test_a_sampler_stuck_in_an_unsafe_corner_still_gives_a_safe_suggestion(tmp_path,
                                                                          monkeypatch):
    """Failed (unsafe) trials teach the sampler nothing: one that keeps proposing the box's
    top corner (unsafe) is replaced by uniform draws after 20 rejections in one ask."""
    import optuna

    import tuner.hardware as hw

    class TopCorner(optuna.samplers.RandomSampler):
        def sample_independent(self, study, trial, name, distribution):
            return distribution.high

        def sample_relative(self, study, trial, search_space):
            return {}

    made = hw._optuna_study

    def stuck(study, storage, seed=None):
        out = made(study, storage, seed)
        out.sampler = TopCorner()
        return out

    monkeypatch.setattr(hw, "_optuna_study", stuck)
    config = tmp_path / "robot.yaml"
    config.write_text(CONFIG.replace("start: {kp: 6.0, ki: 4.0, kd: 0.5}\n", ""))
    s = hw.ask(config, tmp_path / "study")
    assert s.rejected >= hw._SAMPLER_DRAWS  # every proposal of the sampler, then uniform
    assert s.gain_margin >= 2.0 and _safe_by_eigenvalues(s.gains)


def test_a_log_of_other_gains_is_refused(robot_study, capsys):
    root, config, study = robot_study
    code, out = _json(["ask", config, "--study", study])
    assert code == 0, (out, capsys.readouterr().err)
    asked = json.loads(out)
    g = asked["gains"]
    # the trial's own run passes the check; one of other gains (6, 4, 0.5) does not
    res = simulate(g["kp"], g["ki"], g["kd"], horizon=HORIZON)
    own = root / "own.csv"
    write_csv(own, {"t": res.t, "u": res.w, "y": res.x, "r": res.ref})
    other = _log(root / "other-gains.csv")
    before = _snapshot(study)
    capsys.readouterr()
    code = main(["tell", str(other), "--study", str(study), "--trial", str(asked["trial"])])
    err = capsys.readouterr().err
    assert code == 2 and f"is not what trial {asked['trial']}'s gains" in err, err
    assert _snapshot(study) == before
    assert main(["tell", str(own), "--study", str(study), "--trial", str(asked["trial"])]) == 0
