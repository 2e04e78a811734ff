"""Every file a study keeps between processes is checked before it is trusted (issue 26).

A hardware study folder holds ``study.json`` (the config, with the sha256 of that
config) and optuna's storage (``optuna.db`` or ``optuna.journal``); a run folder
resumed with ``--resume`` holds its optuna storage. An edited config, a missing
key, a garbage or truncated storage: exit 2, one line naming the file, and the
folder left as it was.
"""

import contextlib
import io
import json
import shutil

import pytest

from tuner.cli import main

CONFIG = """\
study: hardware
name: tamper
seed: 1
simulation: {{horizon: 4.0}}
objective:
  weights: {{iae: 1.0}}
bounds: {{kp: [0.0, 30.0], ki: [0.0, 40.0], kd: [0.0, 6.0]}}
storage: {storage}
"""


def _run(*argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module", params=["sqlite", "journal"])
def made(request, tmp_path_factory):
    """A study folder with three trials handed out, and its config."""
    root = tmp_path_factory.mktemp(f"stored-{request.param}")
    config = root / "tamper.yaml"
    config.write_text(CONFIG.format(storage=request.param))
    study = root / "study"
    for _ in range(3):
        code, _, err = _run("ask", config, "--study", study)
        assert code == 0, err
    return root, config, study, request.param


@pytest.fixture
def copy(made, tmp_path):
    root, config, study, storage = made
    target = tmp_path / "study"
    shutil.copytree(study, target)
    return config, target, storage


def _snapshot(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.name != "ask.lock"}


def _refused(config, study, name, needle):
    """ask, ask --status and tell all exit 2 with one line naming ``name``; nothing changes."""
    before = _snapshot(study)
    for argv in (["ask", config, "--study", study], ["ask", "--status", "--study", study],
                 ["tell", study / "none.csv", "--study", study, "--trial", 0]):
        code, out, err = _run(*argv)
        assert code == 2 and out == "" and err.count("\n") == 1, (argv, err)
        assert str(study / name) in err and needle in err, (argv, err)
    assert _snapshot(study) == before


def test_an_edited_config_is_refused_though_its_file_matches(copy):
    """The issue's case: bounds.kp widened to [0, 300] in study.json, sha256 left alone;
    ask handed out kp 119.3 and --status reported another safe fraction."""
    config, study, _ = copy
    doc = json.loads((study / "study.json").read_text())
    doc["config"]["bounds"]["kp"] = [0.0, 300.0]
    (study / "study.json").write_text(json.dumps(doc))
    _refused(config, study, "study.json", "does not match its sha256")


@pytest.mark.parametrize("key", ["sha256", "config", "config_file"])
def test_a_missing_key_is_refused(copy, key):
    config, study, _ = copy
    doc = json.loads((study / "study.json").read_text())
    del doc[key]
    (study / "study.json").write_text(json.dumps(doc))
    _refused(config, study, "study.json", f"no {key!r} key")


@pytest.mark.parametrize("text", ["{not json", "[1, 2]", ""])
def test_a_garbage_study_file_is_refused(copy, text):
    config, study, _ = copy
    (study / "study.json").write_text(text)
    _refused(config, study, "study.json", "not a tuner study file")


@pytest.mark.parametrize("damage", ["garbage", "truncated"])
def test_a_damaged_storage_is_refused(copy, damage):
    config, study, storage = copy
    name = {"sqlite": "optuna.db", "journal": "optuna.journal"}[storage]
    path = study / name
    data = path.read_bytes()
    if damage == "garbage":
        path.write_bytes(b"\x00garbage\n" * 500)
    else:  # cut in the middle: a page of the database, a line of the journal
        cut = len(data) // 2
        if storage == "journal":
            cut = data.index(b"\n", cut) - 5
        path.write_bytes(data[:cut])
    _refused(config, study, name, "not an optuna")


def test_resume_with_a_damaged_storage_is_refused_before_it_runs(tmp_path):
    config = tmp_path / "run.yaml"
    config.write_text("name: stored\nseed: 0\nsimulation: {horizon: 4.0}\n"
                      "scenarios:\n  - name: step\n"
                      "engines:\n  - {name: optuna, trials: 8, batch: 4, storage: journal}\n"
                      "output: {trajectories: false, plots: false}\n")
    out = tmp_path / "run"
    out.mkdir()
    (out / "INCOMPLETE").write_text("")
    (out / "optuna.journal").write_bytes(b'{"op_code": 0}\nnot json\n{"op_code": 1}\n')
    before = _snapshot(out)
    code, stdout, err = _run("run", config, "--out", out, "--resume", "--quiet")
    assert code == 2 and err.count("\n") == 1 and str(out / "optuna.journal") in err
    assert "line 2 is not JSON" in err and _snapshot(out) == before
