"""The optuna storage files a run or a study folder keeps, checked before optuna opens them.

optuna reports a damaged file in its database driver's words (three lines of
SQLAlchemy text for a sqlite file that is not a database) or, for a journal,
not at all until the next write makes it unreadable. :func:`check_optuna_file`
refuses such a file in one line that names it:

- ``optuna.db``: it must open as a sqlite database and pass ``PRAGMA
  quick_check`` (a truncated or overwritten file does not), and hold optuna's
  ``studies`` table if it holds any table. An empty file is a new storage.
- ``optuna.journal``: every line must be a JSON object with an ``op_code``
  (optuna's operations). A last line without its line end is a write in
  progress while the file grows; one that stays cut off is a truncated file.
"""

import json
import sqlite3
import time
from pathlib import Path

from tuner.errors import InputError

__all__ = ["OPTUNA_FILES", "check_optuna_file"]

#: The optuna file of each file storage a study folder keeps (``storage: journal`` or
#: ``sqlite``).
OPTUNA_FILES = {"journal": "optuna.journal", "sqlite": "optuna.db"}

#: How long a journal's unfinished last line may take to be completed by its writer (s).
_WRITE_GRACE = 0.2
#: How long to wait for a sqlite file that another process is writing (s).
_BUSY_S = 30.0


def check_optuna_file(path):
    """Refuse a damaged optuna storage file (``.db`` sqlite, else a journal).

    Parameters
    ----------
    path : str or Path
        The file; a missing one is a new storage and passes.

    Raises
    ------
    InputError
        One line naming the file and what is wrong with it.

    Examples
    --------
    >>> import tempfile, os
    >>> path = os.path.join(tempfile.mkdtemp(), "optuna.db")
    >>> _ = open(path, "w").write("not a database" * 100)
    >>> check_optuna_file(path)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    tuner.errors.InputError: ...: not an optuna sqlite storage (file is not a database); ...
    """
    path = Path(path)
    if not path.is_file() or path.stat().st_size == 0:
        return
    if path.suffix == ".db":
        _check_sqlite(path)
    else:
        _check_journal(path)


def _damaged(path, what, why):
    return InputError(f"{path}: not an optuna {what} ({why}); restore it from a copy or start "
                      "a new folder")


def _check_sqlite(path):
    con = None
    try:
        # another process writing (tell) holds the lock for moments: wait as optuna would
        con = sqlite3.connect(f"file:{path.resolve()}?mode=ro", uri=True, timeout=_BUSY_S)
        problems = [row[0] for row in con.execute("PRAGMA quick_check")]
        tables = {row[0] for row in con.execute(
            "SELECT name FROM sqlite_master WHERE type = 'table'")}
    except sqlite3.OperationalError as exc:
        if "locked" in str(exc):
            return  # busy, not damaged: optuna waits for it in turn
        raise _damaged(path, "sqlite storage", str(exc)) from None
    except sqlite3.Error as exc:
        raise _damaged(path, "sqlite storage", str(exc)) from None
    finally:
        if con is not None:
            con.close()
    if problems != ["ok"]:
        lines = [ln for p in problems for ln in str(p).splitlines() if not ln.startswith("***")]
        raise _damaged(path, "sqlite storage", f"damaged: {(lines or ['quick_check'])[0]}")
    if tables and "studies" not in tables:
        raise _damaged(path, "sqlite storage", "a sqlite database without optuna's tables")


def _check_journal(path):
    size = path.stat().st_size
    with path.open("rb") as fh:
        for number, line in enumerate(fh, start=1):
            if not line.endswith(b"\n"):
                _check_unfinished(path, size, number)
                return
            try:
                op = json.loads(line)
            except ValueError:
                raise _damaged(path, "journal", f"line {number} is not JSON") from None
            if not isinstance(op, dict) or "op_code" not in op:
                raise _damaged(path, "journal", f"line {number} is not an optuna operation")


def _check_unfinished(path, size, number):
    """A last line without its line end: another process writing, or a truncated file."""
    time.sleep(_WRITE_GRACE)
    if path.stat().st_size == size:
        raise _damaged(path, "journal", f"line {number} is cut off (a truncated file)")
