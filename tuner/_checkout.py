"""``tuner.models`` and ``tuner.studies`` when tuner runs from a source checkout.

The checkout keeps ``models/`` and ``studies/`` beside ``tuner/``; setuptools
installs them as ``tuner.models`` and ``tuner.studies`` (``package-dir`` in
pyproject.toml). Run from the checkout itself (``python -m pytest`` or
``python -m tuner.cli`` in its root put it first on ``sys.path``), those two
names would not exist; this finder maps them to the folders, as setuptools'
editable installs do, so that the checkout and an installed copy import alike.
"""

import importlib.abc
import importlib.util
import sys
from pathlib import Path

#: Subpackage -> folder of the checkout (relative to the folder holding tuner/).
FOLDERS = {"tuner.models": "models", "tuner.studies": "studies"}


class _CheckoutFinder(importlib.abc.MetaPathFinder):
    """Finds exactly the names of ``FOLDERS``; their submodules follow ``__path__``."""

    def __init__(self, root):
        self.root = root

    def find_spec(self, fullname, path=None, target=None):
        folder = FOLDERS.get(fullname)
        if folder is None:
            return None
        init = self.root / folder / "__init__.py"
        return importlib.util.spec_from_file_location(
            fullname, init, submodule_search_locations=[str(init.parent)])


def install():
    """Add the finder once, and only where ``tuner`` is a checkout (not installed)."""
    here = Path(__file__).resolve().parent
    if all((here / name.split(".")[1]).is_dir() for name in FOLDERS):
        return  # installed: the subpackages are real folders of tuner/
    root = here.parent
    if not all((root / folder / "__init__.py").is_file() for folder in FOLDERS.values()):
        return
    if not any(isinstance(f, _CheckoutFinder) for f in sys.meta_path):
        # first: a second checkout installed editable (another worktree) maps the same
        # names to its own folders; this checkout's tuner imports this checkout's
        sys.meta_path.insert(0, _CheckoutFinder(root))
