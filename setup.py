"""Build hook: choose the kernels' code-generation hints on this CPU and compile the
first run's numba kernels into the package being built.

Everything else about the package is in pyproject.toml. See tuner/_warmup.py for
why and when the shipped choice and caches are used; set TUNER_NO_WARMUP=1 to skip.
"""

import os
import subprocess
import sys

from setuptools import setup
from setuptools.command.build_py import build_py


class BuildWithKernels(build_py):
    """``build_py``, then :func:`tuner._warmup.main` on the built copy (not for
    editable installs, whose source folder keeps its own cache)."""

    def run(self):
        super().run()
        if getattr(self, "editable_mode", False) or os.environ.get("TUNER_NO_WARMUP"):
            return
        env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
        # prepend: pip's isolated build environment reaches its numpy and numba
        # through PYTHONPATH too (replacing it, a first install into a new venv
        # failed with "No module named 'numpy'" and shipped no caches)
        env["PYTHONPATH"] = os.pathsep.join(
            [os.path.abspath(self.build_lib)] + [p for p in env.get("PYTHONPATH", "").split(
                os.pathsep) if p])
        self.announce("choosing the kernels' hints and compiling the first run's numba "
                      "kernels into the package", level=2)
        proc = subprocess.run([sys.executable, "-m", "tuner._warmup"], env=env,
                              cwd=self.build_lib, capture_output=True, text=True)
        if proc.returncode != 0:
            # best effort: the package works without the caches (kernels compile on first use)
            tail = (proc.stderr.strip().splitlines() or ["no message"])[-1]
            self.warn(f"tuner: numba kernels not precompiled ({tail})")


setup(cmdclass={"build_py": BuildWithKernels})
