"""Every ``Examples`` section of the library runs (the equivalent of ``--doctest-modules``).

Each docstring with examples is its own test, named by its object, so a broken
example names itself. The modules are those of the ``tuner`` package, including
``tuner.models`` and ``tuner.studies``.
"""

import doctest
import importlib
import pkgutil

import pytest

import tuner

# scripts run by hand (not imported as library code)
_SKIP = {"tuner._codegen"}


def _modules():
    names = []
    for info in pkgutil.walk_packages(tuner.__path__, "tuner."):
        names.append(info.name)
    for sub in ("tuner.models", "tuner.studies"):
        pkg = importlib.import_module(sub)
        names.append(sub)
        names += [info.name for info in pkgutil.walk_packages(pkg.__path__, sub + ".")]
    return sorted(set(names) - _SKIP)


def _examples():
    finder = doctest.DocTestFinder(exclude_empty=True)
    out = []
    for name in _modules():
        module = importlib.import_module(name)
        for test in finder.find(module, name):
            if test.examples and test.name.startswith(name):
                out.append(pytest.param(test, id=test.name))
    return out


EXAMPLES = _examples()


def test_the_library_has_examples_to_run():
    # the public entry points document themselves by example
    names = {p.values[0].name for p in EXAMPLES}
    for needed in ("tuner.simulator.simulate", "tuner.stability.boundary",
                   "tuner.plant.Plant", "tuner.objective.Objective", "tuner.engines.make_engine"):
        assert any(n == needed or n.startswith(needed + ".") for n in names), needed


@pytest.mark.parametrize("test", EXAMPLES)
def test_docstring_example_runs(test):
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    result = runner.run(test, out=_Report().write)
    assert result.failed == 0, _Report.text


class _Report:
    text = ""

    def write(self, s):
        _Report.text += s
