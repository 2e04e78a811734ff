"""The one number check of the plain Python APIs (the schemas use :mod:`tuner._schema`).

Every message names the value and says what is wrong, in the words the config
schemas use: ``"h: must be > 0 (got -1)"``.
"""

import difflib
import math
import numbers

import numpy as np

__all__ = ["check_number", "did_you_mean", "parse_float", "plain", "real_array"]


def did_you_mean(name, options):
    """``" (did you mean 'ms'?)"`` for the closest of ``options`` to a misspelt
    ``name``, or ``""`` when none is close.

    Examples
    --------
    >>> did_you_mean("overshot", ["overshoot", "ms"])
    " (did you mean 'overshoot'?)"
    >>> did_you_mean("xyz", ["overshoot", "ms"])
    ''
    """
    close = difflib.get_close_matches(str(name), [str(o) for o in options], n=1, cutoff=0.75)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_number(name, value, *, positive=False, nonnegative=False, integer=False, error=None):
    """Check that ``value`` is a finite real number (not a bool), optionally > 0, >= 0
    or whole; return it unchanged.

    Parameters
    ----------
    name : str
        How messages name the value (``"h"``, ``"weights.iae"``, ``"tf.num[1]"``).
    value : object
    positive, nonnegative : bool
        Require ``value > 0`` or ``value >= 0``.
    integer : bool
        Require an integer type (numpy integers included).
    error : type, optional
        The exception for every failure (a ``ValueError`` subclass such as
        :class:`~tuner.plant.PlantError`); by default ``TypeError`` for a value
        that is not a number and ``ValueError`` for a bad number.

    Examples
    --------
    >>> check_number("h", 0.01, positive=True)
    0.01
    >>> check_number("h", -1, positive=True)
    Traceback (most recent call last):
    ...
    ValueError: h: must be > 0 (got -1)
    >>> check_number("seed", True, integer=True)
    Traceback (most recent call last):
    ...
    TypeError: seed: must be an integer (got bool True)
    """
    kind = numbers.Integral if integer else numbers.Real
    if isinstance(value, bool) or not isinstance(value, kind):
        what = "an integer" if integer else "a number"
        raise (error or TypeError)(f"{name}: must be {what} (got {type(value).__name__} "
                                   f"{plain(value)!r})")
    bad = error or ValueError
    if not math.isfinite(value):
        raise bad(f"{name}: must be finite (got {plain(value)!r})")
    if positive and not value > 0:
        raise bad(f"{name}: must be > 0 (got {plain(value)!r})")
    if nonnegative and not value >= 0:
        raise bad(f"{name}: must be >= 0 (got {plain(value)!r})")
    return value


def parse_float(text, where, error=ValueError):
    """A finite float from text, or ``error`` naming ``where``: "not a number" or "not
    a finite number", with the text (the log reader's and the app's fields' one wording).

    Examples
    --------
    >>> parse_float(" 2.5 ", "h")
    2.5
    >>> parse_float("nan", "h")
    Traceback (most recent call last):
    ...
    ValueError: h: not a finite number ('nan')
    """
    shown = text.strip()[:40]
    try:
        value = float(text)
    except ValueError:
        raise error(f"{where}: not a number ({shown!r})") from None
    if not math.isfinite(value):
        raise error(f"{where}: not a finite number ({shown!r})")
    return value


def plain(value):
    """``value`` with a numpy scalar as the Python number it holds, for messages: numpy 2
    writes ``np.float64(0.5)`` where a user expects ``0.5``.

    Examples
    --------
    >>> import numpy as np
    >>> f"{plain(np.float64(0.5))!r} after {plain(np.int64(3))!r}, {plain('text')!r}"
    "0.5 after 3, 'text'"
    """
    return value.item() if isinstance(value, np.generic) else value


def real_array(name, value):
    """``value`` as a float array after checking it holds finite real numbers.

    Raises ``TypeError`` for booleans, strings or objects and ``ValueError`` for
    NaN or infinities, naming ``name``; no copy when ``value`` is already float64.

    Examples
    --------
    >>> real_array("kp", [1, 2.5])
    array([1. , 2.5])
    >>> real_array("kp", [1.0, float("nan")])
    Traceback (most recent call last):
    ...
    ValueError: kp: must be finite
    """
    raw = np.asarray(value)
    if raw.dtype == bool or raw.dtype.kind not in "iuf":
        raise TypeError(f"{name}: must be a real number or an array of real numbers "
                        f"(got {type(value).__name__} {plain(value)!r})")
    arr = raw.astype(np.float64, copy=False)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: must be finite")
    return arr
