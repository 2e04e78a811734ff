"""The public API's type hints: every public function of the typed modules is annotated,
and mypy finds no error in them."""

import importlib
import inspect
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: The modules whose public functions are typed and checked (docs/architecture.md points
#: here rather than repeating the list).
TYPED = ("tuner.simulator", "tuner.stability", "tuner.frequency", "tuner.design",
         "tuner.settings", "tuner.engines", "tuner.numerics", "tuner.metrics", "tuner.rules",
         "tuner.modes", "tuner.plant", "tuner.limit_cycle", "tuner.logs", "tuner.identify",
         "tuner.vrft", "tuner.relay", "tuner.relay_experiment", "tuner.relay_gains",
         "tuner.export", "tuner.export.c_header", "tuner.export.control_module",
         "tuner.export.controller", "tuner.export.formats", "tuner.export.header",
         "tuner.export.margin", "tuner.export.python_module", "tuner.export.relay_step",
         "tuner.export.results", "tuner.export.ros2_yaml", "tuner.export.systems",
         "tuner.study", "tuner.maps", "tuner.hardware", "tuner.yaml_io", "tuner.labels",
         "tuner.errors", "tuner.interrupts", "tuner.loop", "tuner.objective", "tuner.result",
         "tuner.target", "tuner.limits", "tuner.defaults", "tuner.io", "tuner.plots",
         "tuner.report", "tuner.config_docs", "tuner.cli", "tuner.schedule",
         "tuner.network", "tuner.network_sim", "tuner.network_analysis", "tuner.network_design",
         "tuner.network_objective", "tuner.nonlinear", "tuner.robot_plane", "tuner.signals", "tuner.network_config",
         "tuner.export.network_module")


def _file(module):
    """The source file of a module of TYPED: its ``.py``, or a package's ``__init__.py``."""
    path = ROOT / module.replace(".", "/")
    return path / "__init__.py" if path.is_dir() else path.with_suffix(".py")


@pytest.mark.parametrize("module", TYPED)
def test_every_public_function_is_annotated(module):
    mod = importlib.import_module(module)
    for name in mod.__all__:
        fn = getattr(mod, name)
        if not inspect.isfunction(fn) or fn.__module__ != module:
            continue  # a class, or a name re-exported from its home
        sig = inspect.signature(fn)
        missing = [p for p, v in sig.parameters.items() if v.annotation is inspect.Parameter.empty]
        assert not missing, f"{module}.{name}: parameters without a type: {missing}"
        assert sig.return_annotation is not inspect.Signature.empty, f"{module}.{name}: no return type"


def test_mypy_finds_no_error_in_the_typed_modules(tmp_path):
    if shutil.which("mypy") is None and importlib.util.find_spec("mypy") is None:
        pytest.fail("mypy is a test dependency (pip install -e '.[test]')")
    files = [str(_file(m)) for m in TYPED]
    # the options are pyproject.toml's [tool.mypy] (which libraries are analysed)
    proc = subprocess.run([sys.executable, "-m", "mypy", "--config-file",
                           str(ROOT / "pyproject.toml"), "--cache-dir", str(tmp_path / "cache"),
                           *files], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-1000:]
