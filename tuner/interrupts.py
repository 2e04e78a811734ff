"""Ctrl-C that stops a run wherever it lands.

Python turns SIGINT into a ``KeyboardInterrupt`` raised in the main thread at the
next bytecode. Two places that run a long time lose it:

- CasADi checks for interrupts inside IPOPT, catches the ``KeyboardInterrupt``,
  prints ``WARNING("KeyboardInterruptException")`` and returns the status
  ``NonIpopt_Exception_Thrown``: the run went on with a half-solved start.
- numba compiles through LLVM, which calls Python back through ctypes; a
  ``KeyboardInterrupt`` raised in such a callback is printed as "Exception
  ignored on calling ctypes callback function" and dropped, and the compile
  goes on.

:func:`reraised_sigint` is for the first kind: a Ctrl-C in the block acts at
once (so IPOPT stops at its next check) and is raised again when the block ends,
whatever the code inside made of it. :func:`deferred_sigint` is for code that
must not be interrupted half-way: a Ctrl-C in the block is held and acts when the
block ends. :func:`deferred_during_compiles` applies it to every stretch in which
the main thread holds numba's compiler lock (a compile, or a load from the disk
cache). Each is a context manager that puts the previous handler back on the way
out: no handler outlives its block.

Handlers can only be set from the main thread; elsewhere, and where SIGINT's
handler was set outside Python, the blocks run unguarded. A SIGINT that is
ignored (a shell starts background jobs so) stays ignored.
"""

import contextlib
import signal
import threading
from collections.abc import Iterator

from numba.core.event import Listener, install_listener

__all__ = ["deferred_during_compiles", "deferred_sigint", "reraised_sigint"]


def _guardable():
    return (threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGINT) is not None)


def _act(before, frame):
    """What the handler in place before would have done with a SIGINT."""
    if callable(before):
        before(signal.SIGINT, frame)
    elif before == signal.SIG_DFL:
        raise KeyboardInterrupt


@contextlib.contextmanager
def _watched(defer):
    if not _guardable():
        yield
        return
    caught = []
    before = signal.getsignal(signal.SIGINT)

    def handler(signum, frame):
        caught.append(frame)
        if not defer:
            _act(before, frame)

    signal.signal(signal.SIGINT, handler)
    try:
        yield
    except KeyboardInterrupt:
        raise
    except BaseException as exc:
        # the code inside turned the interrupt into an error of its own
        if caught and before != signal.SIG_IGN:
            raise KeyboardInterrupt from exc
        raise
    finally:
        signal.signal(signal.SIGINT, before)
    if caught:
        _act(before, caught[0])


def deferred_sigint() -> contextlib.AbstractContextManager[None]:
    """Hold a Ctrl-C that arrives during the block; act on it once the block is done.

    A handler, not a blocked signal mask: the kernel may hand the signal to any
    thread (numba's, a solver's), and Python acts on it in the main thread anyway.

    Examples
    --------
    >>> import os, signal
    >>> before = signal.signal(signal.SIGINT, signal.default_int_handler)  # Python's own
    >>> done = []
    >>> try:
    ...     with deferred_sigint():
    ...         os.kill(os.getpid(), signal.SIGINT)
    ...         done.append("the block ran to its end")
    ... except KeyboardInterrupt:
    ...     done.append("then the interrupt")
    >>> done
    ['the block ran to its end', 'then the interrupt']
    >>> _ = signal.signal(signal.SIGINT, before)
    """
    return _watched(defer=True)


def reraised_sigint() -> contextlib.AbstractContextManager[None]:
    """A Ctrl-C in the block interrupts it at once and is raised again when it ends.

    For code that catches the ``KeyboardInterrupt`` and carries on (CasADi inside
    IPOPT): the interrupt still stops what it can, and the caller sees it.

    Examples
    --------
    >>> import os, signal
    >>> before = signal.signal(signal.SIGINT, signal.default_int_handler)
    >>> def swallowing():
    ...     try:
    ...         os.kill(os.getpid(), signal.SIGINT)
    ...         while True:
    ...             pass
    ...     except KeyboardInterrupt:
    ...         return "swallowed"
    >>> try:
    ...     with reraised_sigint():
    ...         print(swallowing())
    ... except KeyboardInterrupt:
    ...     print("interrupted")
    swallowed
    interrupted
    >>> _ = signal.signal(signal.SIGINT, before)
    """
    return _watched(defer=False)


class _CompilerLockListener(Listener):
    """Holds a Ctrl-C while the main thread holds numba's compiler lock (nested: the
    outermost hold counts)."""

    def __init__(self):
        self._depth = 0
        self._held = None

    def on_start(self, event):
        if threading.current_thread() is not threading.main_thread():
            return  # a compile on another thread: Python acts on SIGINT in the main one
        self._depth += 1
        if self._depth == 1:
            self._held = deferred_sigint()
            self._held.__enter__()

    def on_end(self, event):
        if threading.current_thread() is not threading.main_thread():
            return
        self._depth -= 1
        if self._depth == 0 and self._held is not None:
            held, self._held = self._held, None
            held.__exit__(None, None, None)  # raises KeyboardInterrupt if one came


@contextlib.contextmanager
def deferred_during_compiles() -> Iterator[None]:
    """Within the block, a Ctrl-C during a numba compile (or cache load) acts when it ends.

    This module imports numba (about 0.3 s): the command line enters this block
    after parsing its arguments, so ``--help`` and parse errors do not pay for it.
    """
    with install_listener("numba:compiler_lock", _CompilerLockListener()):
        yield
