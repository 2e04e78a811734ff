"""Bayesian and evolutionary search with optuna, evaluated in batches.

optuna's per-trial overhead dominates when each trial is a single simulation,
so the engine asks a batch of trials, evaluates the whole batch with one call of
the batch simulator, and tells the results back (ask-and-tell). The reference
gains are enqueued as the first trial. Trials are kept in a storage: in memory,
a journal file (resumable), a sqlite file, or a database URL (PostgreSQL for
many machines); several worker processes can share one storage.

A single process writes its journal once per batch: the storage operations of
a batch (creating each trial, its parameters, the sampler's notes, the result)
are kept in memory and appended to the file with one lock and one fsync when
the batch has been told, and on the way out of an interrupted run. Written one
by one, each with its own fsync, they cost three times the sampler's own work.
The file is the one per-operation writing would have produced, so a batched
study can be resumed by several workers and the other way round. Workers write
every operation at once, since each must see the others' trials.
"""

import contextlib
import multiprocessing
import os
import signal
import threading

from typing import Literal, Optional

import numpy as np
from pydantic import Field

from tuner._schema import PositiveInt
from tuner.engines._base import Engine, EngineSettings, Tracker, finish
from tuner.result import INCOMPLETE, OK

__all__ = ["OptunaEngine", "OptunaSettings", "SAMPLERS", "make_sampler", "open_storage",
           "quiet_optuna"]

SAMPLERS = ("tpe", "gp", "cmaes", "random", "nsga2")
#: Default trials per free gain.
_TRIALS_PER_GAIN = 150
_MULTI = ("overshoot", "settling_time")


def _interrupted(record):
    """Whether a log record's error happened while a Ctrl-C was unwinding."""
    exc = record.exc_info[1] if record.exc_info else None
    while exc is not None:
        if isinstance(exc, KeyboardInterrupt):
            return True
        exc = exc.__context__
    return False


class _DropInterrupted:
    """A logging filter: SQLAlchemy logs "Error closing cursor" with a traceback when a
    Ctrl-C lands in a sqlite query (closing the interrupted cursor fails too); the run
    reports the interrupt in one line, so that record goes."""

    def filter(self, record):
        return not _interrupted(record)


def _pool_loggers():
    """The loggers of SQLAlchemy's connection pools (each pool class logs under its own
    name, where a filter on a parent logger would not see its records)."""
    import logging

    try:
        from sqlalchemy import pool
    except ImportError:  # optuna without SQLAlchemy: journal and memory storages only
        return []
    classes = [getattr(pool, name) for name in ("QueuePool", "SingletonThreadPool", "NullPool",
                                                "StaticPool", "AssertionPool")
               if hasattr(pool, name)]
    return [logging.getLogger(f"{cls.__module__}.{cls.__name__}") for cls in classes]


@contextlib.contextmanager
def quiet_optuna():
    """Silence optuna's per-trial INFO logging while we run, and SQLAlchemy's traceback
    of a cursor closed by a Ctrl-C, then restore both."""
    import optuna

    before = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    drop, loggers = _DropInterrupted(), _pool_loggers()
    for logger in loggers:
        logger.addFilter(drop)
    try:
        yield
    finally:
        optuna.logging.set_verbosity(before)
        for logger in loggers:
            logger.removeFilter(drop)


def open_storage(spec, batched=False):
    """optuna storage object for ``"memory"``, ``"journal:PATH"`` or a database URL.

    ``batched`` (one writing process only) keeps a journal's writes in memory
    until :func:`_flush` (:mod:`tuner.engines._journal`).
    """
    import optuna

    if spec == "memory":
        return optuna.storages.InMemoryStorage()
    if spec.startswith("journal:"):
        from optuna.storages.journal import JournalFileBackend, JournalStorage

        path = spec[len("journal:"):]
        if batched:
            from tuner.engines._journal import BatchedJournalStorage

            return BatchedJournalStorage(path)
        return JournalStorage(JournalFileBackend(path))
    return optuna.storages.RDBStorage(spec)


def _flush(storage):
    """Write a batched journal's pending operations (other storages wrote them already)."""
    from tuner.engines._journal import BatchedJournalStorage

    if isinstance(storage, BatchedJournalStorage):
        storage.flush()


_DIALECTS = ("sqlite", "postgresql", "mysql")


def _check_storage(spec):
    """Reject a storage spec optuna could not open, before anything runs."""
    if not isinstance(spec, str) or not spec:
        raise ValueError(f"storage: must be 'memory', 'journal:PATH' or a database URL (got {spec!r})")
    if spec == "memory":
        return
    if spec.startswith("journal:"):
        if not spec[len("journal:"):]:
            raise ValueError("storage: 'journal:' needs a file path")
        return
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        url = make_url(spec)
    except ArgumentError:
        raise ValueError(f"storage: not a database URL: {spec!r}") from None
    if url.get_backend_name() not in _DIALECTS:
        raise ValueError(f"storage: unsupported database {url.get_backend_name()!r} in {spec!r}; "
                         f"expected one of {', '.join(_DIALECTS)}")


#: The name of a trial's constraint value (``Trial.set_constraint``): the objective's
#: relative violation, <= 0 when feasible.
_CONSTRAINT = "violation"


def make_sampler(name, seed, batch=1, multi=False):
    """The optuna sampler ``name`` (one of :data:`SAMPLERS`) with ``seed``; ``batch``:
    the trials asked at once (population sizes), ``multi``: several objectives."""
    import optuna

    if name == "tpe":
        # constant liar keeps a batch of asked trials from piling onto one point
        return optuna.samplers.TPESampler(seed=seed, constant_liar=True, multivariate=True)
    if name == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, popsize=max(batch, 4))
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    if name == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=max(batch, 8))
    try:
        import torch  # noqa: F401
    except ImportError:
        raise ValueError("sampler 'gp' needs PyTorch: pip install 'tuner[gp]'") from None
    return optuna.samplers.GPSampler(seed=seed)


class OptunaSettings(EngineSettings):
    """optuna search, evaluated in batches (ask and tell)."""

    sampler: Literal[SAMPLERS] = Field("tpe", description=(
        "Sampler; 'gp' needs the gp extra (PyTorch); 'nsga2' is multi-objective."))
    trials: Optional[PositiveInt] = Field(None, description=(
        "Finished trials wanted in the study; null = 150 per free gain (PI 300, PID 450)."))
    batch: PositiveInt = Field(16, description="Trials asked, simulated together and told per round.")
    storage: str = Field("memory", description=(
        "'memory' (not resumable), 'journal:PATH', a database URL ('sqlite:///path.db', "
        "'postgresql+psycopg2://user:pw@host/db' with pip install 'tuner[postgres]'). In a "
        "config also 'journal' (optuna.journal in the output folder, written once per batch by "
        "a single process, the default there) or 'sqlite' (optuna.db there). All but 'memory' "
        "resume with --resume and are shared by --workers N."))
    study_name: str = Field("tuner", description="Name of the study inside the storage.")
    resume: bool = Field(False, description=(
        "Continue an existing study of that name; without it an existing study is an error "
        "(finished trials are never silently mixed)."))
    workers: PositiveInt = Field(1, description="Processes sharing the storage (not 'memory').")
    multi_objective: bool = Field(False, description=(
        "Minimise (overshoot, settling time) of the first scenario as a Pareto problem; the "
        "reported gains are the front's point of lowest scalar cost."))


class OptunaEngine(Engine):
    """optuna search (TPE, GP, CMA-ES, random; NSGA-II for multi-objective).

    Settings: :class:`OptunaSettings`. ``trials`` counts a resumed study's finished
    trials; worker ``i`` samples with ``seed + i``; ``start`` is enqueued as the
    first trial.

    Notes
    -----
    Every trial is told the objective's cost, which prices constraint violations
    (:mod:`tuner.objective`). With constraints every trial also carries the
    violation as its constraint (``Trial.set_constraint``): the TPE, NSGA-II and
    GP samplers model feasibility from it natively, CMA-ES and random search see
    the priced cost only, and the best trial is the best feasible one.
    """

    tunes_networks = True
    name = "optuna"
    Settings = OptunaSettings
    # the run supplies these (its folder, its name, the command line)
    runtime = ("start", "study_name", "resume", "workers")
    # inside a run the trials go to the run folder, resumable
    config_defaults = {"storage": "journal"}
    scratch_settings = {"storage": "memory"}

    def _prepare(self):
        if self.workers > 1 and self.storage == "memory":
            raise ValueError("workers: several workers need a shared storage, not 'memory'")
        if self.sampler == "nsga2" and not self.multi_objective:
            raise ValueError("sampler: 'nsga2' is for multi_objective: true")
        _check_storage(self.storage)

    def _trials(self, objective):
        """The trials wanted: the setting, or 150 per free gain."""
        return self.trials if self.trials is not None else _TRIALS_PER_GAIN * objective.dimension

    def _open_study(self, storage, seed):
        import optuna

        kwargs = {"directions": ["minimize"] * len(_MULTI)} if self.multi_objective else {
            "direction": "minimize"}
        return optuna.create_study(storage=storage, study_name=self.study_name,
                                   sampler=make_sampler(self.sampler, seed, self.batch,
                                                    self.multi_objective),
                                   load_if_exists=True, **kwargs)

    def tune(self, objective, progress=None):
        """Search; return a :class:`~tuner.result.TuneResult`."""
        with quiet_optuna():
            # one process writes its journal per batch; workers must see each other's trials
            storage = open_storage(self.storage, batched=self.workers == 1)
            try:
                return self._tune(storage, objective, progress)
            finally:
                # also after Ctrl-C: what was told is kept, what was asked is RUNNING
                # and the next resumed run marks it failed
                _flush(storage)

    def _tune(self, storage, objective, progress):
        import optuna

        names = [s.study_name for s in optuna.study.get_all_study_summaries(storage)]
        exists = self.study_name in names
        if exists and not self.resume:
            raise ValueError(f"storage: study {self.study_name!r} already exists in "
                             f"{self.storage!r}; use --resume to continue it")
        study = self._open_study(storage, self.seed)
        if not exists and self.start is not None:
            study.enqueue_trial({g: float(self.start[g]) for g in objective.free})
        _fail_stale(study)
        done = _complete(study)
        waiting = len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.WAITING,)))
        trials = self._trials(objective)
        target = len(study.get_trials(deepcopy=False)) - waiting + max(trials - done, 0)
        tracker = Tracker(objective, progress)
        helpers = []
        stop = None
        if self.workers > 1:
            ctx = multiprocessing.get_context("spawn")
            stop = ctx.Event()
            with _sigint_ignored():
                for i in range(1, self.workers):
                    proc = ctx.Process(target=_worker,
                                       args=(self, objective, self.seed + i, target, stop))
                    proc.start()
                    helpers.append(proc)
        try:
            _search(self, study, storage, objective, tracker, target)
        except BaseException:
            # an interrupted or failed main process must not wait for the
            # helpers to run the whole study to its end
            _stop(helpers, stop)
            raise
        finally:
            for proc in helpers:
                proc.join()
        return self._result(study, objective, tracker)

    def _result(self, study, objective, tracker):
        import optuna

        finished = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
        extra = {"trials_complete": len(finished), "study_name": self.study_name}
        if self.multi_objective:
            front = study.best_trials
            z = np.array([[t.params[g] for g in objective.free] for t in front])
            costs = objective.evaluate(z).cost
            extra["pareto"] = [{"gains": objective.gains_dict(zi), "values": list(t.values),
                                "cost": float(c)} for zi, t, c in zip(z, front, costs)]
            extra["pareto_metrics"] = list(_MULTI)
            best = z[int(np.argmin(costs))]
        else:
            try:
                best_trial = study.best_trial
            except ValueError:
                # with constraints optuna names only feasible trials best;
                # with none, the lowest priced cost (the cost prices the violation)
                best_trial = min((t for t in finished if t.value is not None),
                                 key=lambda t: t.value)
                extra["feasible_trials"] = 0
            best = np.array([best_trial.params[g] for g in objective.free])
        # a helper that died leaves its trials unfinished: say so rather than "ok"
        trials = self._trials(objective)
        status = OK if len(finished) >= trials else INCOMPLETE
        message = f"{len(finished)} trials complete"
        if status != OK:
            message += f" of {trials} requested; --resume adds the missing ones"
        # with several workers the study, not this process, saw every trial
        return finish(tracker, self.name, self.settings(), self.seed, z=best, status=status,
                      extra=extra, message=message)


def _complete(study):
    import optuna

    return len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))


def _fail_stale(study):
    """Trials left RUNNING by an interrupted run will never finish: mark them failed."""
    import optuna

    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        # another process may have finished it meanwhile: then there is nothing to do
        with contextlib.suppress(RuntimeError, ValueError):
            study.tell(t.number, state=optuna.trial.TrialState.FAIL)


def _search(engine, study, storage, objective, tracker, target):
    """Ask/evaluate/tell in batches until trial numbers reach ``target``; flush each batch."""
    import optuna

    while True:
        asked = []
        for _ in range(engine.batch):
            trial = study.ask()
            if trial.number >= target:
                # another worker already took the last slots
                study.tell(trial, state=optuna.trial.TrialState.PRUNED)
                break
            asked.append(trial)
        if not asked:
            return
        z = np.array([[t.suggest_float(g, float(objective.lower[i]), float(objective.upper[i]))
                       for i, g in enumerate(objective.free)] for t in asked])
        ev = tracker.evaluate(z)
        first = objective.scenarios[0].name
        for i, trial in enumerate(asked):
            if objective.constraints:
                trial.set_constraint(_CONSTRAINT, float(ev.violation[i]))
            if engine.multi_objective:
                values = [_finite(ev.metrics[first][k][i], ev.cost[i]) for k in _MULTI]
                if not ev.stable[i]:
                    values = [float(ev.cost[i])] * len(_MULTI)
                study.tell(trial, values)
            else:
                study.tell(trial, float(ev.cost[i]))
        _flush(storage)
        if len(asked) < engine.batch:
            return


@contextlib.contextmanager
def _sigint_ignored():
    """Start helpers with SIGINT ignored; they turn it back on once they run.

    A spawned helper spends its first seconds importing; Ctrl-C then would
    print a traceback from the middle of an import. The ignored disposition is
    inherited through exec, and :func:`_worker` restores the handler.
    """
    if threading.current_thread() is not threading.main_thread():
        yield  # signal handlers can only be changed from the main thread
        return
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


def _stop(helpers, stop, grace=10.0):
    """Stop helper processes like Ctrl-C would, then kill any that linger.

    ``stop`` catches a helper still starting up (SIGINT ignored); SIGINT
    interrupts a running one, so that it unwinds cleanly (database transaction
    rolled back, journal lock released). Its asked trials stay RUNNING and the
    next resumed run marks them failed.
    """
    if stop is not None:
        stop.set()
    for proc in helpers:
        if proc.is_alive():
            with contextlib.suppress(OSError):  # it may have exited meanwhile
                os.kill(proc.pid, signal.SIGINT)
    for proc in helpers:
        proc.join(grace)
        if proc.is_alive():
            proc.terminate()


def _finite(value, fallback):
    return float(value) if np.isfinite(value) else float(fallback)


def _worker(engine, objective, seed, target, stop):
    """A helper process: same study, its own sampler seed."""
    # handler first, then the flag: a stop sent after the check arrives as SIGINT
    signal.signal(signal.SIGINT, signal.default_int_handler)
    if stop.is_set():
        return
    try:
        with quiet_optuna():
            storage = open_storage(engine.storage)
            study = engine._open_study(storage, seed)
            _search(engine, study, storage, objective, Tracker(objective), target)
    except KeyboardInterrupt:
        # Ctrl-C reaches the whole process group; the main process reports it,
        # a traceback from each helper would only bury that one line
        return
