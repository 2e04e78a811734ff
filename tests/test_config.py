"""Bad input, key by key: exit status 2, one line naming the key, nothing on disk."""

import copy

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tuner.cli import main
from tuner.config_docs import config_reference

BASE = yaml.safe_load(open("configs/baseline.yaml"))
POSITIVE = {"budget", "restarts", "trials", "batch", "xatol", "fatol"}
NONNEG = {"overshoot", "settling_time", "steady_state_error", "seed"}


def _paths(node, prefix=()):
    """Every (path, value) of the config tree."""
    if isinstance(node, dict):
        yield prefix, node
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list) and node and isinstance(node[0], dict):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))
    else:
        yield prefix, node


def _set(doc, path, value):
    node = doc
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value


def _dotted(path):
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else ("." if out else "") + p
    return out


def _cases():
    cases = []
    for path, value in _paths(BASE):
        if isinstance(value, dict):
            cases.append(("unknown-sibling", path, path + ("bogus_key",), None))
            continue
        if not path or path[-1] == "name" and len(path) > 1:
            continue  # an engine's name is its discriminator: tested below
        cases.append(("wrong-type", path, path, {"a": [1]}))
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            cases.append(("nan", path, path, float("nan")))
            if path[-1] in POSITIVE | NONNEG:
                cases.append(("negative", path, path, -5))
        if isinstance(value, list) and len(value) == 2:
            cases.append(("empty-range", path, path, [value[0], value[0]]))
            cases.append(("nan", path, path, [float("nan"), value[1]]))
    return cases


CASES = _cases()


@pytest.mark.parametrize("kind,path,target,value", CASES,
                         ids=[f"{c[0]}:{_dotted(c[1]) or 'top'}" for c in CASES])
def test_bad_key(tmp_path, capsys, kind, path, target, value):
    doc = copy.deepcopy(BASE)
    _set(doc, target, 1 if kind == "unknown-sibling" else value)
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(yaml.safe_dump(doc))
    out = tmp_path / "out"
    code = main(["run", str(cfg), "--out", str(out), "--quiet"])
    _, err = capsys.readouterr()
    assert code == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err
    name = _dotted(target)
    assert name in err, (name, err)
    assert not out.exists()


def test_cases_cover_every_key():
    keys = {_dotted(c[1]) for c in CASES}
    assert {"engines[0].budget", "engines[1].trials", "bounds.kp", "reference.kp",
            "objective.weights.overshoot", "scenarios[0]", "seed"} <= keys
    assert len(CASES) > 40


@pytest.mark.parametrize("text,needle", [
    ("engines: [\n", ":2:1: YAML syntax error"),
    ("", "empty config"),
    ("- 1\n- 2\n", "top level must be a mapping"),
    ("seed: 1\nseed: 2\n", "duplicate key 'seed'"),
    ("engines:\n  - name: magic\n", "engines[0]: unknown engine 'magic'"),
    ("engines:\n  - budget: 5\n", "engines[0]: needs a 'name'"),
    ("engines: []\n", "engines: needs at least 1"),
])
def test_broken_files(tmp_path, capsys, text, needle):
    cfg = tmp_path / "x.yaml"
    cfg.write_text(text)
    code = main(["validate", str(cfg)])
    _, err = capsys.readouterr()
    assert code == 2 and needle in err, err
    assert err.count("\n") == 1


def test_missing_and_directory(tmp_path, capsys):
    assert main(["validate", str(tmp_path / "none.yaml")]) == 2
    assert main(["validate", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no such file" in err and "is a directory" in err


def test_existing_output_folder_is_not_overwritten(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    code = main(["run", "configs/baseline.yaml", "--out", str(out), "--quiet"])
    assert code == 2 and "already exists" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


_leaf = st.one_of(st.none(), st.booleans(), st.integers(-10, 10), st.floats(allow_nan=True),
                  st.text(max_size=8), st.lists(st.floats(-5, 5), max_size=3))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_generated_configs_never_traceback(tmp_path, capsys, data):
    doc = copy.deepcopy(BASE)
    paths = [p for p, _ in _paths(BASE) if p]
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(paths))
        try:
            _set(doc, path, data.draw(_leaf))
        except (TypeError, KeyError, IndexError):
            pass
    cfg = tmp_path / "gen.yaml"
    cfg.write_text(yaml.safe_dump(doc))
    code = main(["validate", str(cfg)])
    _, err = capsys.readouterr()
    assert code in (0, 2)
    assert "Traceback" not in err and "internal error" not in err


def test_config_docs_are_generated_from_the_schema():
    with open("docs/config.md") as fh:
        assert fh.read() == config_reference(), "regenerate: python -m tuner.config_docs > docs/config.md"


@pytest.mark.parametrize("engine,typo,meant", [("nelder-mead", "budgett", "budget"),
                                               ("optuna", "trails", "trials"),
                                               ("auto", "sampels", "samples")])
def test_a_misspelt_engine_setting_says_what_was_meant(tmp_path, capsys, engine, typo, meant):
    """An engine entry is one model of a union chosen by its name: an unknown key in it is
    matched against that engine's own settings (the did-you-mean every other key gets)."""
    doc = copy.deepcopy(BASE)
    doc["engines"] = [{"name": engine, typo: 5}]
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(doc))
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert f"engines[0].{typo}: unknown key (did you mean '{meant}'?); expected one of" in err
    assert len(err.splitlines()) == 1
