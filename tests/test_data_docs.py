"""The examples of docs/data.md and of the data modules' docstrings run."""

import doctest
import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("module", ["tuner.logs", "tuner.identify", "tuner.vrft", "tuner.target",
                                    "tuner.objective", "tuner.metrics"])
def test_docstring_examples_run(module):
    result = doctest.testmod(importlib.import_module(module), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


def test_docs_data_md_examples_run(tmp_path, monkeypatch):
    # every python block of docs/data.md runs, in order, in a scratch folder
    text = (ROOT / "docs" / "data.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks
    monkeypatch.chdir(tmp_path)
    namespace = {}
    for block in blocks:
        exec(compile(block, "docs/data.md", "exec"), namespace)  # noqa: S102
