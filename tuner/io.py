"""Atomic output: files appear complete or not at all, folders are never clobbered.

Every output path, named by a user or by the program, is checked here before
anything is written: a path that exists (without ``force``), names a folder,
lies in a missing folder or in one where nothing can be written (``/proc``, a
read-only disk) is an :class:`~tuner.errors.InputError`, one line naming the
option and the path. Figures are written in the format their extension names.
"""

import errno
import hashlib
import json
import os
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from tuner.errors import InputError
from tuner.limits import MAX_TABLE_BYTES

__all__ = ["FIGURE_FORMATS", "INCOMPLETE", "atomic_path", "check_output", "check_size",
           "default_out_dir", "digest", "dumps", "figure_format", "json_default",
           "new_output_dir", "output_folder", "plain_json", "read_input", "write_csv",
           "write_json", "write_text"]

#: Marker file present in an output folder from its creation until the run finished.
INCOMPLETE = "INCOMPLETE"

#: Figure formats, by file extension (matplotlib writes each).
FIGURE_FORMATS = ("png", "svg", "pdf")

# errors on the output file that mean "this place cannot be written", not a bug of ours
_UNWRITABLE = frozenset({errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT,
                         errno.EFBIG, errno.ENOENT, errno.ENOTDIR, errno.EISDIR})


def _label(path, option):
    return f"{option} {path}" if option else str(path)


def _reason(exc):
    return exc.strerror or type(exc).__name__


def figure_format(path: str | os.PathLike[str], option: str | None = None) -> str:
    """The figure format ``path``'s extension names, one of :data:`FIGURE_FORMATS`.

    Parameters
    ----------
    path : str or Path
    option : str, optional
        The command-line option that named the path, for the error message.

    Raises
    ------
    InputError
        For any other extension (a PNG in a ``.txt`` file helps nobody).

    Examples
    --------
    >>> figure_format("step.SVG")
    'svg'
    >>> figure_format("out.txt", option="--plot")
    Traceback (most recent call last):
    ...
    tuner.errors.InputError: --plot out.txt: unknown figure format '.txt' (expected .png, .svg or .pdf)
    """
    suffix = Path(path).suffix
    fmt = suffix[1:].lower()
    if fmt not in FIGURE_FORMATS:
        known = ", ".join(f".{f}" for f in FIGURE_FORMATS[:-1]) + f" or .{FIGURE_FORMATS[-1]}"
        shown = repr(suffix) if suffix else "(no extension)"
        raise InputError(f"{_label(path, option)}: unknown figure format {shown} "
                         f"(expected {known})")
    return fmt


def read_input(path: str | os.PathLike[str], what: str, error: type[Exception] = InputError,
               limit: int | None = None) -> str:
    """The text of an input file, every failure one line naming the file.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file should be, for the message on a folder ("a config file").
    error : type
        The :class:`~tuner.errors.InputError` subclass to raise.
    limit : int, optional
        Largest size in bytes, checked before reading; default
        :data:`~tuner.limits.MAX_TABLE_BYTES`.

    Returns
    -------
    str
        The text, its line ends as they are in the file (for csv), without a
        UTF-8 byte order mark (spreadsheet programs write one).

    Examples
    --------
    >>> read_input("no/such.yaml", "a config file")
    Traceback (most recent call last):
    ...
    tuner.errors.InputError: no/such.yaml: no such file
    """
    path = Path(path)
    if not path.exists():
        raise error(f"{path}: no such file")
    if path.is_dir():
        raise error(f"{path}: is a directory, not {what}")
    check_size(path, MAX_TABLE_BYTES if limit is None else limit, what, error)
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            return fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{path}: cannot read ({type(exc).__name__}: {exc})") from None


def check_size(path: str | os.PathLike[str], limit: int, what: str,
               error: type[Exception] = InputError) -> None:
    """Refuse an input file larger than ``limit`` bytes, before it is read.

    Examples
    --------
    >>> import tempfile, os
    >>> path = os.path.join(tempfile.mkdtemp(), "plant.yaml")
    >>> _ = open(path, "w").write("#" * 2000)
    >>> check_size(path, 1000, "a plant file")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    tuner.errors.InputError: ...plant.yaml: 2,000 bytes; a plant file may hold at most 1,000 (tuner.limits)
    """
    try:
        size = Path(path).stat().st_size
    except OSError as exc:
        raise error(f"{path}: cannot read ({type(exc).__name__}: {exc})") from None
    if size > limit:
        raise error(f"{path}: {size:,} bytes; {what} may hold at most {limit:,} (tuner.limits)")


def _check_target(path: str | os.PathLike[str], force: bool, option: str | None) -> Path:
    """The checks on ``path`` itself and its folder that need no writing."""
    if not str(path).strip():
        raise InputError(f"{option or 'output'}: empty path")
    path = Path(path)
    label = _label(path, option)
    if path.is_dir():
        raise InputError(f"{label}: is a directory")
    if path.exists() and not force:
        raise InputError(f"{label}: already exists (use --force to overwrite)")
    parent = path.parent
    if not parent.exists():
        raise InputError(f"{label}: folder {str(parent)!r} does not exist")
    if not parent.is_dir():
        raise InputError(f"{label}: {str(parent)!r} is not a folder")
    return path


def _temporary(path, option):
    """A new empty file beside ``path`` (its name), or the reason none can be made."""
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise InputError(f"{_label(path, option)}: cannot write in folder {str(path.parent)!r} "
                         f"({_reason(exc)})") from None
    os.close(fd)
    return Path(tmp)


def check_output(path: str | os.PathLike[str], force: bool = False,
                 option: str | None = None) -> Path:
    """Refuse an output file that could not be written, before anything is computed.

    Checks what :func:`atomic_path` will need, including a trial file in the
    folder (removed at once), so that a command fails before its work and
    before writing any of its other outputs.

    Parameters
    ----------
    path : str or Path
    force : bool
        An existing file may be replaced.
    option : str, optional
        The command-line option that named the path, for the error message.

    Returns
    -------
    Path

    Examples
    --------
    >>> check_output("no/such/folder/x.csv", option="--csv")
    Traceback (most recent call last):
    ...
    tuner.errors.InputError: --csv no/such/folder/x.csv: folder 'no/such/folder' does not exist
    """
    path = _check_target(path, force, option)
    _temporary(path, option).unlink()
    return path


@contextmanager
def atomic_path(path: str | os.PathLike[str], force: bool = False,
                option: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    Parameters
    ----------
    path : str or Path
        Final location.
    force : bool
        Allow replacing an existing file. Without it an existing ``path`` is an
        :class:`~tuner.errors.InputError`.
    option : str, optional
        The command-line option that named the path, for error messages.

    Raises
    ------
    InputError
        For the cases :func:`check_output` refuses, and when the disk refuses
        the writing itself (full, read-only, no permission).
    """
    path = _check_target(path, force, option)
    tmp = _temporary(path, option)
    try:
        try:
            yield tmp
            # mkstemp creates the file 0600; give it the permissions of an ordinary new file
            mask = os.umask(0)
            os.umask(mask)
            os.chmod(tmp, 0o666 & ~mask)
            os.replace(tmp, path)
        except OSError as exc:
            # a write names no file; any other file named (a font, say) is not the output
            ours = exc.filename is None or Path(exc.filename) in (tmp, path)
            if exc.errno not in _UNWRITABLE or not ours:
                raise
            raise InputError(f"{_label(path, option)}: cannot write ({_reason(exc)})") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text(path: str | os.PathLike[str], text: str, force: bool = False,
               option: str | None = None) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path, force=force, option=option) as tmp:
        tmp.write_text(text)


def json_default(obj: Any) -> Any:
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


def plain_json(obj: Any, sort_keys: bool = False) -> str:
    """``obj`` as JSON text with numpy scalars as the numbers they hold, and inf and NaN
    as Python writes them (``Infinity``, ``NaN``; not strict JSON: for tuner's own
    stored files, which read back exactly).

    Examples
    --------
    >>> plain_json({"gm": float("inf"), "ms": np.float64(1.5)})
    '{"gm": Infinity, "ms": 1.5}'
    """
    return json.dumps(obj, sort_keys=sort_keys, default=_item)


def digest(obj: Any) -> str:
    """sha256 (hex) of ``obj``'s :func:`plain_json` with sorted keys: the hash a stored
    file records of its own content, to check it against on reading.

    Examples
    --------
    >>> digest({"b": [1, 2.5], "a": None}) == digest({"a": None, "b": [1, 2.5]})
    True
    """
    return hashlib.sha256(plain_json(obj, sort_keys=True).encode()).hexdigest()


def _item(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot encode {type(obj).__name__} as JSON")


def dumps(obj: Any, indent: int | None = None) -> str:
    """Strict JSON text (no NaN/Infinity) of ``obj``."""
    return json.dumps(_clean(obj), indent=indent, default=json_default, allow_nan=False)


def write_json(path: str | os.PathLike[str], obj: Any, force: bool = False,
               option: str | None = None) -> None:
    """Write ``obj`` as indented strict JSON, atomically."""
    write_text(path, dumps(obj, indent=2) + "\n", force=force, option=option)


def write_csv(path: str | os.PathLike[str], columns: Mapping[str, ArrayLike], force: bool = False,
              option: str | None = None) -> None:
    """Write named columns of equal length as CSV at full double precision (``%.17g``).

    A name with a comma or a double quote is quoted as RFC 4180 says (``"a, b"``),
    so a label such as ``optuna (tpe, multi-objective)`` stays one column.
    """
    names = list(columns)
    data = np.column_stack([np.asarray(columns[k], dtype=float) for k in names])
    header = ",".join(_csv_field(k) for k in names)
    with atomic_path(path, force=force, option=option) as tmp:
        np.savetxt(tmp, data, delimiter=",", header=header, comments="", fmt="%.17g")


def _csv_field(name):
    if "," in name or '"' in name:
        return '"' + name.replace('"', '""') + '"'
    return name


def new_output_dir(path: str | os.PathLike[str], force: bool = False) -> Path:
    """Create an output folder; refuse an existing one unless ``force``.

    The folder must take files: a folder where none can be written (``/proc``,
    a read-only disk) is refused, and any folders made for it are removed.
    Returns the folder as a :class:`~pathlib.Path`.
    """
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise InputError(f"{path}: exists and is not a folder")
        if not force and any(path.iterdir()):
            raise InputError(f"{path}: output folder already exists (use --force to overwrite)")
    made = [p for p in (path, *path.parents) if not p.exists()]
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a parent that is a file, no permission, read-only disk
        raise InputError(f"{path}: cannot create output folder ({_reason(exc)})") from None
    try:
        fd, probe = tempfile.mkstemp(prefix=".tuner-probe.", dir=path)
    except OSError as exc:
        for folder in made:  # innermost first; they are empty
            folder.rmdir()
        raise InputError(f"{path}: cannot write in output folder ({_reason(exc)})") from None
    os.close(fd)
    os.unlink(probe)
    return path


def default_out_dir(name: str, root: str | os.PathLike[str] = "runs") -> Path:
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
def output_folder(path: str | os.PathLike[str], force: bool = False,
                  resume: bool = False) -> Iterator[Path]:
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
    try:
        (path / INCOMPLETE).write_text("this run has not finished; results here are partial\n")
    except OSError as exc:  # a resumed folder made read-only meanwhile
        raise InputError(f"{path}: cannot write in output folder ({_reason(exc)})") from None
    yield path
    (path / INCOMPLETE).unlink()
