"""Experiment logs: one reader for the CSV files that identification and VRFT use.

A log is a CSV file with a header line naming its columns, in any order:

``t``
    Sample time (s), strictly increasing and uniformly spaced.
``u``
    Plant input (the controller output; the wheel speed ``w`` for the robot).
``y``
    Measured plant output (the distance ``x`` for the robot).
``r`` (optional)
    Reference, present in closed-loop logs.

Any other column is an error, as are NaN or infinite values, text where a number
belongs, fewer than :data:`MIN_ROWS` rows, and non-increasing or irregular time;
so are the sizes beyond :mod:`tuner.limits` (file bytes, rows, and values above
``MAX_LOG_VALUE`` in magnitude, whose squares would overflow). A UTF-8 byte
order mark before the header is dropped.
Errors are one line and name the file, the *file line* (the header is line 1,
the first data row line 2), the data row (1-based) and the column.

Timing convention
-----------------
``y_k`` is measured at ``t_k``; ``u_k`` is applied over ``[t_k, t_{k+1})``
(zero-order hold), so ``u_k`` first affects ``y_{k+1}``. This is how the arrays
of ``tuner.simulate(...)`` line up as well: ``res.x[k + 1]`` follows from
``res.w[k]``, and the controller output ``w[k]`` is computed from the error
``e[k] = ref[k] - x[k]``.

Examples
--------
>>> import numpy as np, tempfile, os
>>> from tuner.logs import read_log
>>> t = 0.1 * np.arange(20)
>>> path = os.path.join(tempfile.mkdtemp(), "step.csv")
>>> rows = "\\n".join(f"{a:.6g},1,{1 - np.exp(-a):.6g}" for a in t)
>>> _ = open(path, "w").write("t,u,y\\n" + rows + "\\n")
>>> log = read_log(path)
>>> len(log), log.dt, log.r is None
(20, 0.1, True)
"""

import csv
import io
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from tuner._checks import parse_float
from tuner.errors import InputError
from tuner.io import read_input
from tuner.limits import MAX_LOG_VALUE, MAX_TABLE_ROWS

__all__ = ["COLUMNS", "MIN_ROWS", "SAMPLING_TOLERANCE", "STEP_RTOL", "ExperimentLog", "as_log",
           "check_excited", "log_from_arrays", "parse_columns", "parse_log", "read_columns",
           "read_log"]

#: Required columns, then the optional reference.
COLUMNS = ("t", "u", "y", "r")
_REQUIRED = COLUMNS[:3]

#: Fewest data rows a log may have.
MIN_ROWS = 10

#: Largest allowed deviation of a time step from the log's step, relative to the step.
SAMPLING_TOLERANCE = 1e-6

#: Two sample times (of two logs, of a log and a discrete model) are the same to this
#: relative tolerance.
STEP_RTOL = 1e-9


@dataclass(frozen=True)
class ExperimentLog:
    """One logged experiment, uniformly sampled (see the module docstring).

    Attributes
    ----------
    t, u, y : ndarray, shape (n,)
        Sample times (s), plant input and measured output; read-only.
    r : ndarray, shape (n,), or None
        Reference of a closed-loop log.
    dt : float
        Sample time (s): ``(t[-1] - t[0])/(n - 1)`` rounded to 12 significant digits.
    path : Path or None
        The file it was read from.
    """

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    r: np.ndarray | None
    dt: float
    path: Path | None = None

    def __len__(self):
        return self.t.shape[0]

    @property
    def name(self):
        """How errors name this log: its path, or ``"log"``."""
        return str(self.path) if self.path is not None else "log"


def _where(row, line):
    """Location text; ``line`` is the file line, or None for arrays."""
    if line is None:
        return f"row {row}"
    return f"line {line} (data row {row})"


def _check_time(t, name, lines):
    """Raise unless ``t`` increases strictly with a uniform step; return the step."""
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        i = int(bad[0]) + 1  # 0-based index of the offending sample
        raise InputError(f"{name}: {_where(i + 1, lines[i] if lines else None)}, column t: time "
                         f"does not increase ({float(t[i])!r} after {float(t[i - 1])!r})")
    # the median step is the log's step even if one gap or jitter spoils the mean
    step = float(np.median(steps))
    off = np.flatnonzero(np.abs(steps - step) > SAMPLING_TOLERANCE * step)
    if off.size:
        i = int(off[0]) + 1
        where = f"{name}: {_where(i + 1, lines[i] if lines else None)}, column t"
        # a double holds ~16 digits: far from 0 the times themselves cannot be uniform
        resolution = float(np.spacing(np.max(np.abs(t))))
        if resolution > 0.5 * SAMPLING_TOLERANCE * step:
            raise InputError(f"{where}: times near {float(np.max(np.abs(t))):.6g} s are stored "
                             f"to {resolution:.3g} s (a double's resolution there), too coarse "
                             f"for steps of {step:.6g} s to be uniform to {SAMPLING_TOLERANCE:g} "
                             "of the step; log the time since the start (t - t[0])")
        raise InputError(f"{where}: irregular sampling: step {float(steps[i - 1])!r} s where the "
                         f"log's step is {step!r} s (uniform to {SAMPLING_TOLERANCE:g} of the "
                         "step required)")
    # the mean step, rounded to 12 significant digits: a log written at 0.01 s reads as
    # exactly 0.01 (the rounding is far below the sampling tolerance)
    return float(f"{(float(t[-1]) - float(t[0])) / (t.shape[0] - 1):.12g}")


def _build(columns, name, path, lines=None):
    n = columns["t"].shape[0]
    if n < MIN_ROWS:
        raise InputError(f"{name}: {n} data row(s); a log needs at least {MIN_ROWS}")
    _check_rows(name, n)
    dt = _check_time(columns["t"], name, lines)
    for array in columns.values():
        array.setflags(write=False)
    return ExperimentLog(columns["t"], columns["u"], columns["y"], columns.get("r"), dt, path)


def _header(names, name, required=_REQUIRED, optional=COLUMNS[3:], what="a log"):
    clean = [c.strip() for c in names]
    has = f"{what} has columns {','.join(required)}" + (
        f" and optionally {','.join(optional)}" if optional else "")
    unknown = [c for c in clean if c not in required + optional]
    if unknown:
        raise InputError(f"{name}: line 1: unknown column(s) {', '.join(map(repr, unknown))}; {has}")
    dupes = sorted({c for c in clean if clean.count(c) > 1})
    if dupes:
        raise InputError(f"{name}: line 1: column {dupes[0]!r} appears twice")
    missing = [c for c in required if c not in clean]
    if missing:
        raise InputError(f"{name}: line 1: missing column(s) {', '.join(missing)}; {has}")
    return clean


def _check_rows(name, n):
    if n > MAX_TABLE_ROWS:
        raise InputError(f"{name}: {n:,} data rows; a table may hold at most {MAX_TABLE_ROWS:,} "
                         "(tuner.limits)")


def _too_large(where, value):
    return InputError(f"{where}: {value:g} is beyond the largest magnitude a log may hold "
                      f"({MAX_LOG_VALUE:g}, tuner.limits); rescale the column")


def _number(text, name, row, line, column):
    where = f"{name}: {_where(row, line)}, column {column}"
    if not text.strip():
        raise InputError(f"{where}: empty field")
    value = parse_float(text, where, InputError)
    if abs(value) > MAX_LOG_VALUE:
        raise _too_large(where, value)
    return value


def read_columns(path: str | os.PathLike[str], required: Sequence[str],
                 optional: Sequence[str] = (),
                 what: str = "a table") -> tuple[dict[str, np.ndarray], list[int]]:
    """Read a CSV file of numbers with a header, checked as :func:`read_log` checks a log.

    Parameters
    ----------
    path : str or Path
    required, optional : tuple of str
        Column names; any other column is an error.
    what : str
        How errors name such a file (``"a log"``: "a log has columns t,u,y ...").

    Returns
    -------
    columns : dict of str to ndarray
        One array per column present.
    lines : list of int
        The file line of each data row (for error messages).

    Raises
    ------
    InputError
        One line naming the file, line, data row and column of the first problem
        (no file, empty, unknown or missing column, text or NaN, ragged rows).
    """
    path = Path(path)
    return parse_columns(read_input(path, what), str(path), required, optional, what)


def parse_columns(text: str, name: str, required: Sequence[str], optional: Sequence[str] = (),
                  what: str = "a table") -> tuple[dict[str, np.ndarray], list[int]]:
    """:func:`read_columns` of the text of a CSV file; ``name`` names it in errors.

    Examples
    --------
    >>> columns, lines = parse_columns("t,y\\n0,1\\n0.5,2\\n", "pasted", ("t", "y"))
    >>> columns["y"].tolist(), lines
    ([1.0, 2.0], [2, 3])
    """
    try:
        records = [(i, rec) for i, rec in enumerate(csv.reader(io.StringIO(text, newline="")),
                                                    start=1)
                   if any(field.strip() for field in rec)]  # blank lines carry no sample
    except csv.Error as exc:
        raise InputError(f"{name}: cannot read ({exc.__class__.__name__}: {exc})") from None
    head = ",".join(required)
    if not records:
        raise InputError(f"{name}: empty file; {what} starts with a header line {head}")
    head_line, header = records[0]
    if head_line != 1:
        raise InputError(f"{name}: line 1: empty; {what} starts with a header line {head}")
    _check_rows(name, len(records) - 1)
    names = _header(header, name, tuple(required), tuple(optional), what)
    values: dict[str, list[float]] = {c: [] for c in names}
    lines = []
    for row, (line, rec) in enumerate(records[1:], start=1):
        if len(rec) != len(names):
            raise InputError(f"{name}: {_where(row, line)}: {len(rec)} field(s) where the header "
                             f"names {len(names)}")
        for column, text in zip(names, rec):
            values[column].append(_number(text, name, row, line, column))
        lines.append(line)
    return {c: np.asarray(v, dtype=float) for c, v in values.items()}, lines


def read_log(path: str | os.PathLike[str]) -> ExperimentLog:
    """Read and check an experiment log.

    Parameters
    ----------
    path : str or Path
        CSV file with header ``t,u,y`` (any order) and optionally ``r``.

    Returns
    -------
    ExperimentLog

    Raises
    ------
    InputError
        One line naming the file, line, data row and column of the first problem.
    """
    columns, lines = read_columns(path, _REQUIRED, COLUMNS[3:], what="a log")
    return _build(columns, str(path), Path(path), lines)


def parse_log(text: str, name: str = "log") -> ExperimentLog:
    """An :class:`ExperimentLog` from the text of a CSV log, checked as :func:`read_log`
    checks a file; ``name`` names it in errors (an uploaded file's name, say).

    Examples
    --------
    >>> rows = "\\n".join(f"{0.1 * k:g},1,{k}" for k in range(12))
    >>> log = parse_log("t,u,y\\n" + rows, "upload.csv")
    >>> len(log), log.dt, log.path is None
    (12, 0.1, True)
    """
    columns, lines = parse_columns(text, name, _REQUIRED, COLUMNS[3:], what="a log")
    return _build(columns, name, None, lines)


def log_from_arrays(t: ArrayLike, u: ArrayLike, y: ArrayLike, r: ArrayLike | None = None, *,
                    path: str | os.PathLike[str] | None = None) -> ExperimentLog:
    """An :class:`ExperimentLog` from arrays, with the checks of :func:`read_log`.

    Rows in error messages are 1-based sample numbers.

    Examples
    --------
    >>> import numpy as np
    >>> from tuner.logs import log_from_arrays
    >>> log = log_from_arrays(0.5 * np.arange(12), np.ones(12), np.zeros(12))
    >>> log.dt
    0.5
    """
    name = str(path) if path is not None else "log"
    columns = {"t": t, "u": u, "y": y} | ({} if r is None else {"r": r})
    arrays = {}
    for column, values in columns.items():
        try:
            a = np.array(values, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"{name}: column {column}: not an array of numbers") from None
        if a.ndim != 1:
            raise InputError(f"{name}: column {column}: must be one-dimensional (got shape "
                             f"{a.shape})")
        arrays[column] = a
    lengths = {a.shape[0] for a in arrays.values()}
    if len(lengths) != 1:
        raise InputError(f"{name}: columns differ in length "
                         f"({', '.join(f'{c}: {a.shape[0]}' for c, a in arrays.items())})")
    for column, a in arrays.items():
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise InputError(f"{name}: row {int(bad[0]) + 1}, column {column}: not a finite "
                             f"number ({float(a[bad[0]])!r})")
        big = np.flatnonzero(np.abs(a) > MAX_LOG_VALUE)
        if big.size:
            raise _too_large(f"{name}: row {int(big[0]) + 1}, column {column}", float(a[big[0]]))
    return _build(arrays, name, None if path is None else Path(path))


def check_excited(log: ExperimentLog, purpose: str) -> None:
    """Refuse a log that cannot tell anything about the plant: its input is zero
    throughout, or its output never changes. ``purpose`` names the work
    (``"identify"``, ``"tune"``) in the message.

    Examples
    --------
    >>> import numpy as np
    >>> log = log_from_arrays(0.1 * np.arange(12), np.zeros(12), np.ones(12))
    >>> check_excited(log, "tune")
    Traceback (most recent call last):
    ...
    tuner.errors.InputError: log: column u: the input is zero throughout; nothing to tune
    """
    if not np.any(log.u):
        raise InputError(f"{log.name}: column u: the input is zero throughout; nothing to "
                         f"{purpose}")
    if np.ptp(log.y) == 0:
        raise InputError(f"{log.name}: column y: the output never changes; nothing to {purpose}")
    if not np.isfinite(np.ptp(log.y)) or not np.isfinite(np.ptp(log.u)):
        raise InputError(f"{log.name}: values too large to {purpose} (overflow)")


def as_log(log: ExperimentLog | str | os.PathLike[str], what: str = "log") -> ExperimentLog:
    """``log`` itself if it is an :class:`ExperimentLog`, else :func:`read_log` of the path.

    ``what`` names the argument in the ``TypeError`` for anything else.
    """
    if isinstance(log, ExperimentLog):
        return log
    if isinstance(log, (str, bytes)) or hasattr(log, "__fspath__"):
        return read_log(log)
    raise TypeError(f"{what}: expected an ExperimentLog or a path (got {type(log).__name__})")
