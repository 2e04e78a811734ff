"""Atomic output: files appear complete or not at all, folders are never clobbered."""

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from tuner.errors import InputError

__all__ = ["INCOMPLETE", "atomic_path", "default_out_dir", "dumps", "json_default",
           "new_output_dir", "output_folder", "write_csv", "write_json", "write_text"]

#: Marker file present in an output folder from its creation until the run finished.
INCOMPLETE = "INCOMPLETE"


@contextmanager
def atomic_path(path, force=False):
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    Parameters
    ----------
    path : str or Path
        Final location.
    force : bool
        Allow replacing an existing file. Without it an existing ``path`` is an
        :class:`~tuner.errors.InputError`.
    """
    path = Path(path)
    if path.exists() and not force:
        raise InputError(f"{path}: already exists (use --force to overwrite)")
    if path.is_dir():
        raise InputError(f"{path}: is a directory")
    parent = path.parent
    if not parent.is_dir():
        raise InputError(f"{path}: folder {str(parent)!r} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=parent)
    except OSError as exc:  # no permission, read-only disk, a folder that takes no files (/proc)
        raise InputError(f"{path}: cannot write ({exc.strerror or exc})") from None
    os.close(fd)
    try:
        yield Path(tmp)
        # mkstemp creates the file 0600; give it the permissions of an ordinary new file
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text(path, text, force=False):
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path, force=force) as tmp:
        tmp.write_text(text)


def json_default(obj):
    """JSON encoder for numpy scalars and arrays (non-finite floats become null)."""
    if isinstance(obj, np.ndarray):
        return [json_default(v) if isinstance(v, np.generic) else v for v in obj.tolist()]
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return _finite_or_none(float(obj))
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot encode {type(obj).__name__} as JSON")


def _finite_or_none(value):
    return value if np.isfinite(value) else None


def _clean(obj):
    """Replace non-finite floats by None so the output is strict JSON."""
    if isinstance(obj, float):
        return _finite_or_none(obj)
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def dumps(obj, indent=None):
    """Strict JSON text (no NaN/Infinity) of ``obj``."""
    return json.dumps(_clean(obj), indent=indent, default=json_default, allow_nan=False)


def write_json(path, obj, force=False):
    """Write ``obj`` as indented strict JSON, atomically."""
    write_text(path, dumps(obj, indent=2) + "\n", force=force)


def write_csv(path, columns, force=False):
    """Write named columns of equal length as CSV at full double precision (``%.17g``).

    A name with a comma or a double quote is quoted as RFC 4180 says (``"a, b"``),
    so a label such as ``optuna (tpe, multi-objective)`` stays one column.
    """
    names = list(columns)
    data = np.column_stack([np.asarray(columns[k], dtype=float) for k in names])
    header = ",".join(_csv_field(k) for k in names)
    with atomic_path(path, force=force) as tmp:
        np.savetxt(tmp, data, delimiter=",", header=header, comments="", fmt="%.17g")


def _csv_field(name):
    if "," in name or '"' in name:
        return '"' + name.replace('"', '""') + '"'
    return name


def new_output_dir(path, force=False):
    """Create an output folder; refuse an existing one unless ``force``.

    Returns the folder as a :class:`~pathlib.Path`.
    """
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise InputError(f"{path}: exists and is not a folder")
        if not force and any(path.iterdir()):
            raise InputError(f"{path}: output folder already exists (use --force to overwrite)")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a parent that is a file, no permission, read-only disk
        raise InputError(f"{path}: cannot create output folder ({exc.strerror or exc})") from None
    return path


def default_out_dir(name, root="runs"):
    """``runs/<name>-<timestamp>/``, with a numeric suffix if that already exists."""
    from datetime import datetime

    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path(root) / f"{name}-{stamp}"
    path, i = base, 1
    while path.exists():
        i += 1
        path = Path(f"{base}-{i}")
    return path


@contextmanager
def output_folder(path, force=False, resume=False):
    """An output folder marked :data:`INCOMPLETE` until the ``with`` block succeeds.

    Parameters
    ----------
    path : str or Path
    force : bool
        Allow an existing, non-empty folder.
    resume : bool
        Reopen the folder of an interrupted run (it must carry the marker).

    Yields
    ------
    Path
        The folder. On success the marker is removed; on any failure or
        interruption it stays, so a partial folder never looks finished.
    """
    path = Path(path)
    if resume:
        if not (path / INCOMPLETE).exists():
            raise InputError(f"{path}: nothing to resume (no {INCOMPLETE} marker)")
    else:
        new_output_dir(path, force=force)
    (path / INCOMPLETE).write_text("this run has not finished; results here are partial\n")
    yield path
    (path / INCOMPLETE).unlink()
