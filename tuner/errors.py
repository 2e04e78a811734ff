"""Exception types that the command line maps to exit status 2 (bad input)."""

__all__ = ["ConfigError", "InputError", "interrupted"]


class InputError(ValueError):
    """Bad input from the user: a setting, an argument or a file.

    The message is one line and names what is wrong; the command line prints it
    and exits with status 2.
    """


class ConfigError(InputError):
    """A configuration file that cannot be read or does not match its schema."""


def interrupted(exc: BaseException | None) -> bool:
    """Whether ``exc`` arose while a Ctrl-C was being handled.

    Cleanup code can replace the ``KeyboardInterrupt`` with its own error: optuna's
    journal file lock, interrupted while it waits for another process's lock,
    "releases" the lock it never held and raises ``RuntimeError``. Code that turns
    errors into results (one failed engine among several) must still stop.

    Examples
    --------
    >>> try:
    ...     try:
    ...         raise KeyboardInterrupt
    ...     except KeyboardInterrupt:
    ...         raise RuntimeError("did not possess lock")
    ... except RuntimeError as exc:
    ...     interrupted(exc)
    True
    """
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False
