"""The examples of docs/plants.md and of the plant modules' docstrings run."""

import doctest
import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("module", ["tuner.plant", "tuner.frequency"])
def test_docstring_examples_run(module):
    result = doctest.testmod(importlib.import_module(module), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


def test_docs_plants_md_examples_run(tmp_path, monkeypatch):
    text = (ROOT / "docs" / "plants.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 4
    monkeypatch.chdir(tmp_path)
    namespace = {}
    for block in blocks:
        exec(compile(block, "docs/plants.md", "exec"), namespace)  # noqa: S102
    # the last example tunes a plant under an Ms bound and checks it exactly
    assert namespace["best"].feasible


def test_docs_plants_md_yaml_example_is_a_valid_config(tmp_path):
    import yaml

    from tuner.config import StudyConfig

    text = (ROOT / "docs" / "plants.md").read_text()
    (block,) = re.findall(r"```yaml\n(.*?)```", text, flags=re.S)
    data = yaml.safe_load(block)
    data["engines"] = [{"name": "nelder-mead"}]
    data["reference"] = {"kp": 1.0, "ki": 0.4, "kd": 0.0}
    cfg = StudyConfig.model_validate(data)
    assert set(cfg.scenario_settings()) == {"load"}
