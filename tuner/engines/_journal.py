"""An optuna journal file written once per batch of trials instead of once per operation.

optuna's :class:`~optuna.storages.journal.JournalFileBackend` takes a file lock,
appends one line and calls fsync for every storage operation: creating a trial,
each of its parameters, the sampler's notes on it and its result, six or so per
trial. On the baseline study that is about three times the sampler's own work.
Here the operations of one process wait in memory and :meth:`BatchedJournalStorage.flush`
appends them all with one lock and one fsync. The file holds exactly the lines
per-operation writing would have produced, so any journal storage can open it.

A batch is appended whole, once: Ctrl-C during the write takes effect when it
is done (a batch appended twice, or half, would not replay).

Imported only by the optuna engine, which imports optuna lazily.
"""

from optuna.storages.journal import BaseJournalBackend, JournalFileBackend, JournalStorage

from tuner.interrupts import deferred_sigint

__all__ = ["BatchedJournalStorage"]


class _PendingJournal(BaseJournalBackend):
    """A journal file plus the operations appended since the last :meth:`flush`.

    The pending operations are numbered after the file's, which holds only
    while no other process appends to the file: one writer at a time.
    """

    def __init__(self, path):
        self._file = JournalFileBackend(path)
        self._pending = []
        self._in_file = None  # operations in the file, counted on the first read

    def read_logs(self, log_number_from):
        if self._in_file is None:
            logs = list(self._file.read_logs(0))
            self._in_file = len(logs)
            yield from logs[log_number_from:]
        elif log_number_from < self._in_file:
            yield from self._file.read_logs(log_number_from)
        yield from self._pending[max(log_number_from - self._in_file, 0):]

    def append_logs(self, logs):
        self._pending.extend(logs)

    def flush(self):
        # taken off first: whatever happens next, no operation is ever appended twice
        logs, self._pending = self._pending, []
        if logs:
            with deferred_sigint():
                self._file.append_logs(logs)  # one lock, one write, one fsync
                self._in_file += len(logs)


class BatchedJournalStorage(JournalStorage):
    """optuna's journal storage on a file that is written by :meth:`flush`.

    For a single process: other processes see its trials only once flushed.

    Parameters
    ----------
    path : str
        The journal file (created if absent).

    Examples
    --------
    >>> import optuna, tempfile, os
    >>> path = os.path.join(tempfile.mkdtemp(), "optuna.journal")
    >>> storage = BatchedJournalStorage(path)
    >>> optuna.logging.set_verbosity(optuna.logging.WARNING)
    >>> study = optuna.create_study(storage=storage, study_name="s")
    >>> study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=3)
    >>> os.path.getsize(path)  # nothing written yet
    0
    >>> storage.flush()
    >>> len(optuna.load_study(study_name="s", storage=optuna.storages.JournalStorage(
    ...     optuna.storages.journal.JournalFileBackend(path))).trials)
    3
    """

    def __init__(self, path):
        self._pending_journal = _PendingJournal(path)
        super().__init__(self._pending_journal)

    def flush(self):
        """Append the pending operations to the file."""
        self._pending_journal.flush()
