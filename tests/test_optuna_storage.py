"""optuna storages: resume after interruption, shared workers, SIGINT, PostgreSQL.

Every test that resumes or interrupts runs on the two file storages a config can
name, ``journal`` (the default; one process writes it once per batch) and
``sqlite``. No test depends on timing: an interrupted run waits at a chosen
batch for its signal, so faster trials cannot finish it first.

The PostgreSQL test runs only when ``TUNER_TEST_POSTGRES_URL`` names a server
that answers (``.ci/postgres.sh`` starts one and prints the URL).
"""

import contextlib
import doctest
import json
import os
import signal
import sqlite3
import subprocess
import sys
import tempfile
import textwrap
import time
import uuid
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

optuna = pytest.importorskip("optuna")

from optuna.storages.journal import JournalFileBackend, JournalStorage  # noqa: E402

from tuner.result import FINISHED  # noqa: E402
from tuner.engines import _journal, make_engine  # noqa: E402
from tuner.engines import optuna_engine as engine_module  # noqa: E402
from tuner.objective import Objective, scenario  # noqa: E402
from tuner.study import OPTUNA_FILES  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PAPER = {"kp": 10.8, "ki": 17.7, "kd": 3.2}
COMPLETE = optuna.trial.TrialState.COMPLETE
RUNNING = optuna.trial.TrialState.RUNNING
FAIL = optuna.trial.TrialState.FAIL
PRUNED = optuna.trial.TrialState.PRUNED
KINDS = ("journal", "sqlite")
BATCH = 8


def _objective(cls=Objective):
    # a 15 s horizon keeps each batch cheap; storage behaviour is under test
    return cls([scenario("step", horizon=15.0)])


def _engine(storage, trials, **kw):
    kw.setdefault("batch", BATCH)
    return make_engine("optuna", trials=trials, storage=storage, start=PAPER, **kw)


def _spec(folder, kind):
    """The engine's storage spec for a file storage of ``kind`` in ``folder``."""
    if kind == "sqlite":
        return f"sqlite:///{folder / OPTUNA_FILES[kind]}"
    return f"journal:{folder / OPTUNA_FILES[kind]}"


def _reader(spec):
    """A storage showing what is in the file now, as another process would see it."""
    if spec.startswith("journal:"):
        return JournalStorage(JournalFileBackend(spec[len("journal:"):]))
    return spec


def _trials(spec, name="tuner"):
    return optuna.load_study(study_name=name, storage=_reader(spec)).trials


def _complete(spec, name="tuner"):
    return [t for t in _trials(spec, name) if t.state == COMPLETE]


def _file_complete(path):
    """COMPLETE trials in an optuna sqlite or journal file (0 while there is no study yet).

    Read without taking any lock, while another process may be writing.
    """
    if not path.exists():
        return 0
    if path.suffix == ".db":
        try:
            with sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=1.0) as con:
                return con.execute(
                    "SELECT COUNT(*) FROM trials WHERE state = 'COMPLETE'").fetchone()[0]
        except sqlite3.Error:
            return 0  # schema not created yet, or a writer holds the lock
    try:
        storage = _reader(f"journal:{path}")
        studies = storage.get_all_studies()
    except ValueError:  # a line being written
        return 0
    if not studies:
        return 0
    trials = storage.get_all_trials(studies[0]._study_id, deepcopy=False)
    return sum(t.state == COMPLETE for t in trials)


def _journal_ops(path):
    """The operations of a journal file without what differs between runs (ids, clocks)."""
    ops = []
    for line in Path(path).read_text().splitlines():
        op = json.loads(line)
        for key in ("worker_id", "datetime_start", "datetime_complete"):
            op.pop(key, None)
        ops.append(op)
    return ops


class CountingObjective(Objective):
    """Calls ``on_batch(k)`` before evaluating the ``k``-th engine batch (k = 1, 2, ...)."""

    on_batch = staticmethod(lambda k: None)
    batches = 0

    def evaluate(self, z):
        if len(z) == BATCH:
            self.batches += 1
            self.on_batch(self.batches)
        return super().evaluate(z)


@pytest.fixture(scope="module")
def objective():
    obj = _objective()
    obj.evaluate(obj.clip(obj.lower[None, :]))  # compile once, outside the timed parts
    return obj


def test_batched_journal_docstring_example_runs():
    assert doctest.testmod(_journal, raise_on_error=True).attempted > 0


@pytest.mark.parametrize("kind", KINDS)
def test_resume_keeps_finished_trials(tmp_path, objective, kind):
    spec = _spec(tmp_path, kind)
    first = _engine(spec, 24).tune(objective)
    assert first.extra["trials_complete"] == 24
    before = {t.number: (t.params, t.value) for t in _complete(spec)}
    # an interrupted run leaves asked, never-told trials RUNNING
    study = optuna.load_study(study_name="tuner", storage=_reader(spec))
    for _ in range(3):
        study.ask().suggest_float("kp", 0.0, 30.0)

    res = _engine(spec, 40, resume=True).tune(objective)
    assert res.status in FINISHED and res.extra["trials_complete"] == 40
    done = _complete(spec)
    assert len(done) == 40
    after = {t.number: (t.params, t.value) for t in done}
    assert all(after[n] == before[n] for n in before)  # no finished trial lost or altered
    states = [t.state for t in _trials(spec)]
    assert RUNNING not in states
    assert states.count(FAIL) == 3
    # the reported gains are the study's best, old trials included
    assert res.cost <= min(v for _, v in before.values()) + 1e-9


@pytest.mark.parametrize("kind", KINDS)
def test_resume_with_enough_trials_adds_none(tmp_path, objective, kind):
    spec = _spec(tmp_path, kind)
    _engine(spec, 16).tune(objective)
    res = _engine(spec, 10, resume=True).tune(objective)
    assert len(_complete(spec)) == 16 and res.evaluations == 0


@pytest.mark.parametrize("kind", KINDS)
def test_existing_study_without_resume_raises(tmp_path, objective, kind):
    spec = _spec(tmp_path, kind)
    _engine(spec, 8).tune(objective)
    (path,) = tmp_path.iterdir()
    data = path.read_bytes()
    with pytest.raises(ValueError, match="already exists.*--resume"):
        _engine(spec, 16).tune(objective)
    assert len(_complete(spec)) == 8
    assert path.read_bytes() == data  # the refused run touched nothing


def test_storage_does_not_change_the_search(tmp_path, objective):
    """The same seed gives the same trials in memory, in a batched journal and in sqlite."""
    runs = {}
    for kind in ("memory", *KINDS):
        spec = "memory" if kind == "memory" else _spec(tmp_path / kind, kind)
        if kind != "memory":
            (tmp_path / kind).mkdir()
        res = _engine(spec, 40).tune(objective)
        trials = res.extra["trials_complete"], res.gains, res.cost
        if kind == "memory":
            runs[kind] = trials
        else:
            seq = [(t.number, t.state, t.params, t.value) for t in _trials(spec)]
            runs[kind] = trials + (seq,)
    assert runs["memory"] == runs["journal"][:3] == runs["sqlite"][:3]
    assert runs["journal"][3] == runs["sqlite"][3]
    assert [s for _, s, _, _ in runs["journal"][3]].count(COMPLETE) == 40


def test_batched_journal_is_the_per_operation_file(tmp_path, objective, monkeypatch):
    """Written once per batch, the journal holds exactly the operations written one by one."""
    batched = _spec(tmp_path / "batched", "journal")
    single = _spec(tmp_path / "single", "journal")
    for folder in ("batched", "single"):
        (tmp_path / folder).mkdir()
    _engine(batched, 40).tune(objective)
    with monkeypatch.context() as m:
        plain = engine_module.open_storage
        m.setattr(engine_module, "open_storage", lambda spec, batched=False: plain(spec))
        _engine(single, 40).tune(objective)
    ops = _journal_ops(batched[len("journal:"):])
    assert ops == _journal_ops(single[len("journal:"):])
    assert len(ops) > 200  # create study, trials, parameters, sampler notes, results


def test_batched_journal_appends_each_batch_once_after_it_is_told(tmp_path, monkeypatch):
    spec = _spec(tmp_path, "journal")
    path = tmp_path / OPTUNA_FILES["journal"]
    appends = []
    append = JournalFileBackend.append_logs

    def counting(self, logs):
        appends.append(len(logs))
        append(self, logs)

    monkeypatch.setattr(JournalFileBackend, "append_logs", counting)
    seen = []
    objective = _objective(CountingObjective)
    objective.on_batch = lambda k: seen.append((_file_complete(path), len(appends)))
    res = _engine(spec, 40).tune(objective)
    assert res.extra["trials_complete"] == 40
    # before the k-th batch is evaluated, the k - 1 told ones are in the file, one append each
    assert seen == [(BATCH * (k - 1), k - 1) for k in range(1, 6)]
    # then the one trial asked beyond the cap, pruned on the way out
    assert len(appends) == 6 and appends[-1] > 0
    states = [t.state for t in _trials(spec)]
    assert states == [COMPLETE] * 40 + [PRUNED]


@pytest.mark.parametrize("kind", KINDS)
def test_interrupt_in_a_batch_keeps_what_was_told(tmp_path, kind):
    spec = _spec(tmp_path, kind)
    objective = _objective(CountingObjective)

    def stop(k):
        if k == 3:
            raise KeyboardInterrupt

    objective.on_batch = stop
    with pytest.raises(KeyboardInterrupt):
        _engine(spec, 40).tune(objective)
    trials = _trials(spec)
    assert [t.state for t in trials] == [COMPLETE] * 16 + [RUNNING] * BATCH
    finished = {t.number: (t.params, t.value) for t in trials if t.state == COMPLETE}

    res = _engine(spec, 40, resume=True).tune(_objective())
    assert res.status in FINISHED
    trials = _trials(spec)
    assert [t.state for t in trials[:24]] == [COMPLETE] * 16 + [FAIL] * BATCH
    assert sum(t.state == COMPLETE for t in trials) == 40
    assert all((t.params, t.value) == finished[t.number] for t in trials if t.number in finished)


@pytest.fixture
def ctrl_c():
    """Ctrl-C raises KeyboardInterrupt here, however the suite was started: a shell
    starts background jobs (``nohup ... &``) with SIGINT ignored, and Python then
    leaves it ignored."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, before)


def _default_sigint():
    """In a child before it starts Python: SIGINT at its default, so that Python
    installs its KeyboardInterrupt handler (see :func:`ctrl_c`)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_while_a_batch_is_written_takes_effect_after_the_write(tmp_path, monkeypatch,
                                                                      ctrl_c):
    spec = _spec(tmp_path, "journal")
    append = JournalFileBackend.append_logs
    calls = []

    def interrupted(self, logs):
        calls.append(len(logs))
        if len(calls) == 3:
            os.kill(os.getpid(), signal.SIGINT)  # arrives before the lines are written
            time.sleep(0.05)
        append(self, logs)

    monkeypatch.setattr(JournalFileBackend, "append_logs", interrupted)
    with pytest.raises(KeyboardInterrupt):
        _engine(spec, 40).tune(_objective())
    monkeypatch.undo()
    trials = _trials(spec)  # the file replays: no half or doubled batch
    assert [t.state for t in trials] == [COMPLETE] * 24
    assert [t.number for t in trials] == list(range(24))
    res = _engine(spec, 40, resume=True).tune(_objective())
    assert res.extra["trials_complete"] == 40 and len(_trials(spec)) == 41


@given(st.lists(st.one_of(st.tuples(st.just("append"), st.integers(1, 4)),
                          st.just(("flush",)),
                          st.tuples(st.just("read"), st.integers(0, 30))), max_size=25))
def test_pending_journal_reads_like_one_log(ops):
    """Reads number the pending operations after the file's, as one list would."""
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "j")
        JournalFileBackend(path).append_logs([{"n": -2}, {"n": -1}])  # an earlier run's lines
        backend = _journal._PendingJournal(path)
        model = [{"n": -2}, {"n": -1}]
        flushed = 2
        assert list(backend.read_logs(0)) == model
        for op in ops:
            if op[0] == "append":
                logs = [{"n": len(model) + i} for i in range(op[1])]
                backend.append_logs(logs)
                model += logs
            elif op[0] == "flush":
                backend.flush()
                flushed = len(model)
            else:
                start = min(op[1], len(model))
                assert list(backend.read_logs(start)) == model[start:]
            # another process sees exactly the flushed operations
            assert list(JournalFileBackend(path).read_logs(0)) == model[:flushed]


class SharedObjective(Objective):
    """The test objective, slowed per batch, that makes sure a helper takes a share.

    Without it the main process would finish a small study before a spawned
    helper has even imported numpy. The main process waits at its second batch
    until the file holds a trial it did not tell (the guard only catches a hung
    helper); the pickled copy in the helper does not wait.
    """

    def __init__(self, path, batch):
        super().__init__([scenario("step", horizon=15.0)])
        self.path, self.batch, self.owner, self.told = path, batch, os.getpid(), []
        self.before = _file_complete(path)  # a resumed study's earlier trials

    def evaluate(self, z):
        time.sleep(0.05)  # sleeping, not spinning: the CI machine's cores are shared
        if os.getpid() == self.owner and len(z) == self.batch:
            if len(self.told) == 1:
                deadline = time.monotonic() + 600
                while _file_complete(self.path) <= self.before + sum(self.told):
                    assert time.monotonic() < deadline, "the helper told no trial in 600 s"
                    time.sleep(0.05)
            self.told.append(len(z))
        return super().evaluate(z)


@pytest.mark.parametrize("kind", KINDS)
def test_two_workers_share_the_trials(tmp_path, kind):
    spec = _spec(tmp_path, kind)
    objective = SharedObjective(tmp_path / OPTUNA_FILES[kind], batch=4)
    res = _engine(spec, 64, batch=4, workers=2).tune(objective)
    assert res.status in FINISHED and res.extra["trials_complete"] == 64
    trials = _trials(spec)
    done = [t for t in trials if t.state == COMPLETE]
    assert sorted(t.number for t in done) == list(range(64))  # exactly the cap, no gaps
    assert all(t.state == PRUNED for t in trials if t.number >= 64)
    # the helper took a share: this process evaluated only some of the trials
    assert 0 < res.evaluations < 64


def test_one_process_and_two_workers_resume_each_other(tmp_path):
    """A journal written per batch by one process is resumed by workers, and back."""
    spec = _spec(tmp_path, "journal")
    _engine(spec, 16).tune(_objective())
    first = {t.number: t.params for t in _complete(spec)}
    shared = SharedObjective(tmp_path / OPTUNA_FILES["journal"], batch=4)
    res = _engine(spec, 40, batch=4, workers=2, resume=True).tune(shared)
    assert res.extra["trials_complete"] == 40 and 0 < res.evaluations < 24
    res = _engine(spec, 56, resume=True).tune(_objective())
    assert res.status in FINISHED and res.extra["trials_complete"] == 56
    done = _complete(spec)
    assert len({t.number for t in done}) == 56
    assert all({t.number: t.params for t in done}[n] == p for n, p in first.items())


def _config(tmp_path, trials, kind):
    cfg = tmp_path / "long.yaml"
    cfg.write_text(
        "name: long\n"
        "seed: 0\n"
        "simulation: {horizon: 15.0}\n"
        "scenarios:\n  - name: step\n"
        "reference: {kp: 10.8, ki: 17.7, kd: 3.2}\n"
        "engines:\n"
        f"  - {{name: optuna, sampler: tpe, trials: {trials}, batch: {BATCH}, storage: {kind}}}\n"
        "output: {trajectories: false, plots: false}\n")
    return cfg


# `tuner run` whose objective waits, before its third batch, for the test's Ctrl-C:
# the signal comes after two told batches and before the third is told, however
# fast trials are (it may find the run asking the third batch, or waiting)
_HELD = textwrap.dedent(f"""
    import sys, time
    from tuner import objective
    from tuner.cli import main

    evaluate, batches = objective.Objective.evaluate, []

    def held(self, z):
        if len(z) == {BATCH}:
            batches.append(len(z))
            if len(batches) == 3:
                time.sleep(600)
        return evaluate(self, z)

    objective.Objective.evaluate = held
    sys.exit(main(["run", *sys.argv[1:]]))
    """)


def _cli(*args, held=False):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]),
        "MPLBACKEND": "Agg"}
    head = ["-c", _HELD] if held else ["-m", "tuner.cli", "run"]
    return subprocess.Popen([sys.executable, *head, *map(str, args), "--quiet"],
                            env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=_default_sigint)


def _interrupt_after_progress(proc, path, timeout, trials=16):
    """SIGINT ``proc`` once ``trials`` trials are complete in ``path``; return its stderr.

    Waits for real progress rather than a fixed time (a few batches told). The
    limit only guards against a hung run: a cold numba cache compiles the kernels
    in the child first, which takes tens of seconds on a small machine.
    """
    try:
        deadline = time.monotonic() + 600
        while _file_complete(path) < trials:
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


@pytest.mark.parametrize("kind", KINDS)
def test_sigint_leaves_incomplete_folder_and_resume_completes(tmp_path, kind):
    trials = 120
    cfg, out = _config(tmp_path, trials, kind), tmp_path / "run"
    path = out / OPTUNA_FILES[kind]
    spec = _spec(out, kind)
    proc = _cli(cfg, "--out", out, held=True)
    err = _interrupt_after_progress(proc, path, timeout=30)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert (out / "INCOMPLETE").exists() and not (out / "results.json").exists()
    if kind == "sqlite":
        with sqlite3.connect(path) as con:
            assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    states = [t.state for t in _trials(spec, "long")]
    # two batches told; some or all of the third asked, still running when the signal came
    running = len(states) - 16
    assert states == [COMPLETE] * 16 + [RUNNING] * running and running <= BATCH
    finished = {t.number: t.params for t in _complete(spec, "long")}

    proc = _cli(cfg, "--out", out, "--resume")
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert not (out / "INCOMPLETE").exists()
    results = json.loads((out / "results.json").read_text())
    (engine,) = results["engines"]
    assert engine["status"] in FINISHED and engine["extra"]["trials_complete"] == trials
    done = _complete(spec, "long")
    assert len(done) == trials
    assert all({t.number: t.params for t in done}[n] == p for n, p in finished.items())
    assert [t.state for t in _trials(spec, "long")].count(FAIL) == running


@pytest.mark.parametrize("kind", KINDS)
def test_sigint_to_main_process_stops_the_helpers_too(tmp_path, kind):
    # a supervisor (CI timeout, kill -INT) may signal only the main process;
    # before the fix it waited for its helper to run the whole study. 5000
    # trials cannot finish before the signal, however fast they are.
    cfg, out = _config(tmp_path, 5000, kind), tmp_path / "run"
    path = out / OPTUNA_FILES[kind]
    proc = _cli(cfg, "--out", out, "--workers", "2")
    err = _interrupt_after_progress(proc, path, timeout=20)
    assert proc.returncode == 130, err
    assert "Traceback" not in err  # helpers stop quietly
    count = _file_complete(path)
    time.sleep(1.0)
    assert _file_complete(path) == count  # nobody is still adding trials
    assert (out / "INCOMPLETE").exists() and not (out / "results.json").exists()


def test_resume_of_a_sqlite_run_under_the_journal_default_is_refused(tmp_path, capsys):
    from tuner.cli import main

    cfg = tmp_path / "c.yaml"
    cfg.write_text(_config(tmp_path, 16, "sqlite").read_text().replace(", storage: sqlite", ""))
    out = tmp_path / "run"
    out.mkdir()
    (out / "INCOMPLETE").write_text("")
    db = OPTUNA_FILES["sqlite"]
    (out / db).write_bytes(b"")
    assert main(["run", str(cfg), "--out", str(out), "--resume", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and db in err and "storage: sqlite" in err
    assert sorted(p.name for p in out.iterdir()) == sorted(["INCOMPLETE", db])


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


def test_a_cursor_closed_by_ctrl_c_logs_no_traceback_but_other_pool_errors_do(caplog):
    # SQLAlchemy logs "Error closing cursor" with a traceback when a Ctrl-C lands in a
    # sqlite query; the run says "interrupted" in one line instead. Real errors still log.
    import sqlalchemy.pool

    from tuner.engines.optuna_engine import quiet_optuna

    logger = sqlalchemy.pool.QueuePool(lambda: None).logger

    def close_fails(during_ctrl_c):
        try:
            try:
                if during_ctrl_c:
                    raise KeyboardInterrupt
                raise OSError("disk")
            except BaseException:
                raise RuntimeError("cannot close the cursor")
        except RuntimeError:
            logger.error("Error closing cursor", exc_info=True)

    with caplog.at_level("ERROR"), quiet_optuna():
        close_fails(during_ctrl_c=True)
        assert not caplog.records
        close_fails(during_ctrl_c=False)
        assert [r.getMessage() for r in caplog.records] == ["Error closing cursor"]
    caplog.clear()
    with caplog.at_level("ERROR"):
        close_fails(during_ctrl_c=True)  # outside a run: untouched
    assert len(caplog.records) == 1
