"""optuna storages: resume after interruption, shared workers, SIGINT, PostgreSQL.

The PostgreSQL test runs only when ``TUNER_TEST_POSTGRES_URL`` names a server
that answers (``.ci/postgres.sh`` starts one and prints the URL).
"""

import contextlib
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

optuna = pytest.importorskip("optuna")

from tuner.engines import make_engine  # noqa: E402
from tuner.objective import Objective, scenario  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PAPER = {"kp": 10.8, "ki": 17.7, "kd": 3.2}
COMPLETE = optuna.trial.TrialState.COMPLETE


def _objective():
    # a 15 s horizon keeps each batch cheap; storage behaviour is under test
    return Objective([scenario("step", horizon=15.0)])


def _engine(storage, trials, **kw):
    return make_engine("optuna", trials=trials, batch=8, storage=storage, start=PAPER, **kw)


def _complete(storage, name="tuner"):
    study = optuna.load_study(study_name=name, storage=storage)
    return [t for t in study.trials if t.state == COMPLETE]


def _sqlite_complete(db):
    """COMPLETE trials in an optuna sqlite file, read without optuna (0 if not there yet)."""
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1.0) as con:
            return con.execute("SELECT COUNT(*) FROM trials WHERE state = 'COMPLETE'").fetchone()[0]
    except sqlite3.Error:
        return 0  # schema not created yet, or a writer holds the lock


@pytest.fixture(scope="module")
def objective():
    obj = _objective()
    obj.evaluate(obj.clip(obj.lower[None, :]))  # compile once, outside the timed parts
    return obj


def test_resume_keeps_finished_trials(tmp_path, objective):
    url = f"sqlite:///{tmp_path / 'optuna.db'}"
    first = _engine(url, 24).tune(objective)
    assert first.extra["trials_complete"] == 24
    before = {t.number: (t.params, t.value) for t in _complete(url)}
    # an interrupted run leaves asked, never-told trials RUNNING
    study = optuna.load_study(study_name="tuner", storage=url)
    for _ in range(3):
        study.ask().suggest_float("kp", 0.0, 30.0)

    res = _engine(url, 40, resume=True).tune(objective)
    assert res.status == "ok" and res.extra["trials_complete"] == 40
    done = _complete(url)
    assert len(done) == 40
    after = {t.number: (t.params, t.value) for t in done}
    assert all(after[n] == before[n] for n in before)  # no finished trial lost or altered
    states = [t.state for t in optuna.load_study(study_name="tuner", storage=url).trials]
    assert optuna.trial.TrialState.RUNNING not in states
    assert states.count(optuna.trial.TrialState.FAIL) == 3
    # the reported gains are the study's best, old trials included
    assert res.cost <= min(v for _, v in before.values()) + 1e-9


def test_resume_with_enough_trials_adds_none(tmp_path, objective):
    url = f"sqlite:///{tmp_path / 'optuna.db'}"
    _engine(url, 16).tune(objective)
    res = _engine(url, 10, resume=True).tune(objective)
    assert len(_complete(url)) == 16 and res.evaluations == 0


def test_existing_study_without_resume_raises(tmp_path, objective):
    url = f"sqlite:///{tmp_path / 'optuna.db'}"
    _engine(url, 8).tune(objective)
    with pytest.raises(ValueError, match="already exists.*--resume"):
        _engine(url, 16).tune(objective)
    assert len(_complete(url)) == 8  # the refused run touched nothing


class SlowObjective(Objective):
    """The test objective, made slow enough per batch that both workers get a share.

    Without it the main process finishes a small study before a spawned helper
    has even imported numpy, and the shared trial cap would go untested.
    """

    def evaluate(self, z):
        time.sleep(0.15)  # sleeping, not spinning: the CI machine's cores are shared
        return super().evaluate(z)


@pytest.mark.parametrize("kind", ["sqlite", "journal"])
def test_two_workers_share_the_trials(tmp_path, kind):
    storage = (f"sqlite:///{tmp_path / 'optuna.db'}" if kind == "sqlite"
               else f"journal:{tmp_path / 'optuna.journal'}")
    objective = SlowObjective([scenario("step", horizon=15.0)])
    res = make_engine("optuna", trials=64, batch=4, storage=storage, start=PAPER,
                      workers=2).tune(objective)
    assert res.status == "ok" and res.extra["trials_complete"] == 64
    if kind == "journal":
        from optuna.storages.journal import JournalFileBackend, JournalStorage

        storage = JournalStorage(JournalFileBackend(str(tmp_path / "optuna.journal")))
    trials = optuna.load_study(study_name="tuner", storage=storage).trials
    done = [t for t in trials if t.state == COMPLETE]
    assert sorted(t.number for t in done) == list(range(64))  # exactly the cap, no gaps
    assert all(t.state == optuna.trial.TrialState.PRUNED for t in trials if t.number >= 64)
    # the helper took a share: this process evaluated only some of the trials
    assert 0 < res.evaluations < 64


def _config(tmp_path, trials):
    cfg = tmp_path / "long.yaml"
    cfg.write_text(
        "name: long\n"
        "seed: 0\n"
        "simulation: {horizon: 15.0}\n"
        "scenarios:\n  - name: step\n"
        "reference: {kp: 10.8, ki: 17.7, kd: 3.2}\n"
        "engines:\n"
        f"  - {{name: optuna, sampler: tpe, trials: {trials}, batch: 8, storage: sqlite}}\n"
        "output: {trajectories: false, plots: false}\n")
    return cfg


def _cli(*args):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]),
        "MPLBACKEND": "Agg"}
    return subprocess.Popen([sys.executable, "-m", "tuner.cli", "run", *map(str, args), "--quiet"],
                            env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _interrupt_after_progress(proc, db, timeout, trials=16):
    """SIGINT ``proc`` once ``trials`` trials are complete in ``db``; return its stderr.

    Waits for real progress rather than a fixed time (a few batches told). The
    limit only guards against a hung run: a cold numba cache compiles the kernels
    in the child first, which takes tens of seconds on a small machine.
    """
    try:
        deadline = time.monotonic() + 600
        while _sqlite_complete(db) < trials:
            assert proc.poll() is None, f"run ended early: {proc.communicate()}"
            assert time.monotonic() < deadline, "no trials completed in 600 s"
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return err


def test_sigint_leaves_incomplete_folder_and_resume_completes(tmp_path):
    trials = 120
    cfg, out = _config(tmp_path, trials), tmp_path / "run"
    db = out / "optuna.db"
    proc = _cli(cfg, "--out", out)
    err = _interrupt_after_progress(proc, db, timeout=30)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert (out / "INCOMPLETE").exists() and not (out / "results.json").exists()
    with sqlite3.connect(db) as con:
        assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    finished = {t.number: t.params for t in _complete(f"sqlite:///{db}", "long")}
    assert 16 <= len(finished) < trials

    proc = _cli(cfg, "--out", out, "--resume")
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert not (out / "INCOMPLETE").exists()
    results = json.loads((out / "results.json").read_text())
    (engine,) = results["engines"]
    assert engine["status"] == "ok" and engine["extra"]["trials_complete"] == trials
    done = _complete(f"sqlite:///{db}", "long")
    assert len(done) == trials
    assert all({t.number: t.params for t in done}[n] == p for n, p in finished.items())


def test_sigint_to_main_process_stops_the_helpers_too(tmp_path):
    # a supervisor (CI timeout, kill -INT) may signal only the main process;
    # before the fix it waited for its helper to run the whole study
    cfg, out = _config(tmp_path, 5000), tmp_path / "run"
    db = out / "optuna.db"
    proc = _cli(cfg, "--out", out, "--workers", "2")
    err = _interrupt_after_progress(proc, db, timeout=20)
    assert proc.returncode == 130, err
    assert "Traceback" not in err  # helpers stop quietly
    count = _sqlite_complete(db)
    time.sleep(1.0)
    assert _sqlite_complete(db) == count  # nobody is still adding trials
    assert (out / "INCOMPLETE").exists() and not (out / "results.json").exists()


def _postgres_url():
    url = os.environ.get("TUNER_TEST_POSTGRES_URL")
    if not url:
        pytest.skip("TUNER_TEST_POSTGRES_URL is not set (.ci/postgres.sh starts a server and "
                    "prints one)")
    try:
        import sqlalchemy

        engine = sqlalchemy.create_engine(url, connect_args={"connect_timeout": 5})
        with engine.connect():
            pass
        engine.dispose()
    except Exception as exc:  # noqa: BLE001 - any failure to reach the server is a skip
        pytest.skip(f"PostgreSQL at TUNER_TEST_POSTGRES_URL not usable (server or driver): "
                    f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
    return url


def test_postgresql_resume_and_two_workers(objective):
    url = _postgres_url()
    name = f"tuner-test-{uuid.uuid4().hex[:12]}"  # never collide with another run's study
    try:
        _engine(url, 16, study_name=name).tune(objective)
        with pytest.raises(ValueError, match="already exists"):
            _engine(url, 24, study_name=name).tune(objective)
        res = _engine(url, 40, study_name=name, resume=True, workers=2).tune(objective)
        assert res.extra["trials_complete"] == 40
        assert len(_complete(url, name)) == 40
    finally:
        with contextlib.suppress(Exception):  # cleanup must not hide the real failure
            optuna.delete_study(study_name=name, storage=url)
