"""The session's worker process: engines and identification off the server's thread.

Each page session owns one :class:`Worker`, a process started with ``spawn`` (a
fresh interpreter: the server's threads and numba's state are not forked) at a lower
priority, so that the page stays responsive while an engine runs. Jobs are
:func:`tuner.tune` with any engine (``"tune"``) and :func:`tuner.identify.identify` of
a log read on the page (``"identify"``); each reports progress, its result or its
one-line error through a queue that the page polls.

Cancel is cooperative first: a cancelled job's next progress report raises inside
the engine. A job that does not stop within :data:`GRACE` seconds (a long solver
call without reports) has its process terminated; a new one starts for the next job.
The worker also ends when the server's process does.
"""

import multiprocessing
import os
import queue
import time

__all__ = ["GRACE", "Worker"]

#: Seconds a cancelled job may take to stop before its process is terminated.
GRACE = 3.0
#: Least seconds between two progress reports of a job.
_REPORT_EVERY = 0.1
#: How much lower the worker's priority is than the server's (``os.nice``).
_NICE = 10


class _Cancelled(BaseException):
    """Raised inside a job that was cancelled (a BaseException: engines that catch
    ``Exception`` around a callback do not swallow it)."""


class Worker:
    """A session's worker process and the one job the page has running.

    Messages from :meth:`poll` are tuples ``(kind, job, data)``: ``("progress", id,
    (evaluations, best_cost))``, ``("done", id, result)``, ``("error", id, message)``,
    ``("cancelled", id, None)``.
    """

    def __init__(self):
        self._ctx = multiprocessing.get_context("spawn")
        self._proc = None
        self._jobs = self._results = self._cancelled = None
        self._next = 0
        self.active = None  # (id, kind, payload) of the job the page waits for
        self._stopping = {}  # id -> time it was cancelled

    def _ensure(self):
        if self._proc is not None and self._proc.is_alive():
            return
        self._jobs, self._results = self._ctx.Queue(), self._ctx.Queue()
        self._cancelled = self._ctx.Value("q", 0)
        self._proc = self._ctx.Process(target=_main, name="tuner-app-worker", daemon=True,
                                       args=(self._jobs, self._results, self._cancelled,
                                             os.getpid()))
        self._proc.start()

    @property
    def busy(self):
        """Whether a job runs (or is being stopped)."""
        return self.active is not None or bool(self._stopping)

    def submit(self, kind, payload):
        """Start a job (cancelling the one running); returns its id."""
        self.cancel()
        self._ensure()
        self._next += 1
        self.active = (self._next, kind, payload)
        self._jobs.put(self.active)
        return self._next

    def cancel(self):
        """Cancel the running job, if any; returns its id or ``None``."""
        if self.active is None:
            return None
        jid = self.active[0]
        self.active = None
        with self._cancelled.get_lock():
            self._cancelled.value = max(self._cancelled.value, jid)
        self._stopping[jid] = time.monotonic()
        return jid

    def poll(self):
        """The messages that arrived since the last call (never blocks)."""
        out = []
        while self._results is not None:
            try:
                kind, jid, data = self._results.get_nowait()
            except queue.Empty:
                break
            if kind == "started":
                continue
            if jid in self._stopping:
                if kind != "progress":
                    del self._stopping[jid]
                    out.append(("cancelled", jid, None))
                continue
            if self.active is not None and jid == self.active[0]:
                if kind != "progress":
                    self.active = None
                out.append((kind, jid, data))
        late = [jid for jid, t in self._stopping.items() if time.monotonic() - t > GRACE]
        if late or (self.busy and self._proc is not None and not self._proc.is_alive()):
            out += self._restart()
        return out

    def _restart(self):
        """Terminate the process (a cancelled job that would not stop, or a crash) and
        give the page's next job, if any, to a new one."""
        out = [("cancelled", jid, None) for jid in self._stopping]
        crashed = not out
        self._stopping.clear()
        if self._proc is not None:
            self._proc.terminate()
            self._proc.join(2.0)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(2.0)
        self._proc = None
        if self.active is not None:
            if crashed:
                out.append(("error", self.active[0], "internal error: the worker process "
                            "stopped; run it again"))
                self.active = None
            else:
                self._ensure()
                self._jobs.put(self.active)
        return out

    def close(self):
        """End the process (the session is gone)."""
        self.active = None
        self._stopping.clear()
        if self._proc is not None and self._proc.is_alive():
            self._jobs.put(None)
            self._proc.join(1.0)
            if self._proc.is_alive():
                self._proc.terminate()
        self._proc = None


def _tune(payload, progress):
    from tuner.design import tune

    args = dict(payload)
    engine = args.pop("engine")
    d = tune(args.pop("plant"), args.pop("structure"), engine=engine, progress=progress, **args)
    return {"gains": dict(d.gains), "bounds": {g: tuple(b) for g, b in d.bounds.items()},
            "engine": d.engine, "status": d.status, "message": d.message, "iae": d.iae,
            "ms": d.ms, "feasible": d.feasible, "evaluations": d.result.evaluations,
            "wall_time_s": d.wall_time_s, "horizon": d.horizon}


def _identify(payload, progress):
    from tuner.identify import identify
    from tuner.logs import log_from_arrays

    log = log_from_arrays(payload["t"], payload["u"], payload["y"], path=payload["name"])
    res = identify(log, payload["model"])
    return {"plant": res.plant, "model": res.model, "fit_percent": res.fit_percent,
            "dt": res.dt}


_JOBS = {"tune": _tune, "identify": _identify}


def _main(jobs, results, cancelled, parent):
    """The worker's loop (in its own process)."""
    from tuner.errors import InputError

    try:
        os.nice(_NICE)
    except OSError:
        pass
    while True:
        try:
            job = jobs.get(timeout=1.0)
        except queue.Empty:
            if os.getppid() != parent:
                return  # the server is gone
            continue
        if job is None:
            return
        jid, kind, payload = job
        if cancelled.value >= jid:
            results.put(("cancelled", jid, None))
            continue
        results.put(("started", jid, None))
        last = [0.0]

        def progress(evaluations, best, jid=jid, last=last):
            if cancelled.value >= jid:
                raise _Cancelled
            now = time.monotonic()
            if now - last[0] >= _REPORT_EVERY:
                last[0] = now
                results.put(("progress", jid, (int(evaluations), float(best))))

        try:
            results.put(("done", jid, _JOBS[kind](payload, progress)))
        except _Cancelled:
            results.put(("cancelled", jid, None))
        except (InputError, TypeError, ValueError) as exc:
            results.put(("error", jid, str(exc).splitlines()[0] if str(exc) else
                         type(exc).__name__))
        except Exception as exc:  # noqa: BLE001 - a job's failure is a message, not a crash
            results.put(("error", jid, f"internal error: {type(exc).__name__}: {exc}"))
