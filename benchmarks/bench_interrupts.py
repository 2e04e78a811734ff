"""Ctrl-C at random points of ``tuner run``: every engine and a numba compile, then ``--resume``.

Prints one JSON object. For each engine a small paper-mode config runs once
uninterrupted (the reference), then ``--draws`` times interrupted by SIGINT at a
random point of a random one of the engine's own phases, each interrupted run
then resumed with ``--resume`` into its folder:

=============  =============================================================
engine         phase the signal lands in
=============  =============================================================
nelder-mead    its ``tune`` (scipy's simplex and the objective)
optuna         its ``tune`` (the sampler, the objective, the journal writes)
casadi         one IPOPT solve (CasADi catches a ``KeyboardInterrupt`` there)
cvxpy          one ``Problem.solve`` (canonicalisation and the solver)
classical      its ``tune`` (the rules and the exact ultimate gain)
=============  =============================================================

The phase is the ``k``-th occurrence (``k`` drawn from the reference run's
occurrences) and the signal comes at a drawn fraction (0.2 to 0.8) of that
occurrence's length in the timed run; ``inside`` records whether the
occurrence was still running when the signal was sent. A run that finished
before its signal came proves nothing: it is made again with half the delay
(``attempts``). Each draw records the
exit status (130 expected), whether the folder kept ``INCOMPLETE`` and has no
``results.json``, whether stderr holds a traceback, then the resumed run's exit
status and whether its result equals the reference's: the same gains and cost
for the deterministic engines; for optuna, whose sampler restarts its random
stream on resume, the trials told before the interrupt kept as they were in the
reference and the requested number of trials complete.

The references run in this process and the draws are forked from it (warm
imports, kernels loaded), so a draw costs its run, not an interpreter's start;
the phases are timed on one more forked run, as the draws run them. The
``--compile-draws`` runs instead start a fresh interpreter with an empty
``NUMBA_CACHE_DIR`` and are interrupted while the main thread compiles a kernel
(the first compile once the output folder exists); they are resumed forked,
with warm kernels.

Run: ``python benchmarks/bench_interrupts.py [--draws 20] [--compile-draws 20] [--seed 0]
[--engines nelder-mead,optuna,casadi,cvxpy,classical]``
"""

import argparse
import json
import os
import select
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

from _machine import machine

ROOT = Path(__file__).resolve().parent.parent

_COMMON = """\
name: {name}
seed: 0
simulation: {{horizon: 10.0}}
scenarios:
  - name: step
objective:
  weights: {{overshoot: 1.0, settling_time: 1.0, steady_state_error: 100.0}}
bounds: {{kp: [0.0, 30.0], ki: [0.0, 40.0], kd: [0.0, 6.0]}}
reference: {{kp: 10.8, ki: 17.7, kd: 3.2}}
output: {{trajectories: false, plots: false}}
engines:
  - {engine}
"""
#: Engine entry and the phase the signal lands in, per engine.
ENGINES = {
    "nelder-mead": ("{name: nelder-mead, budget: 2000, restarts: 4}", "tune"),
    "optuna": ("{name: optuna, sampler: tpe, trials: 160, batch: 16, storage: journal}", "tune"),
    "casadi": ("{name: casadi, starts: 2, max_iter: 100}", "ipopt"),
    "cvxpy": ("{name: cvxpy, ms: 1.4, sweep: [1.2, 1.6], n_freq: 400}", "solve"),
    "classical": ("{name: classical, rule: best}", "tune"),
}
_TIMEOUT = 300.0
_ATTEMPTS = 4  # runs of one draw at most, each with half the delay of the one before

# events of the instrumented phases, written by the process that runs them
_SINK = {"fd": None, "events": []}


def _event(phase, kind):
    stamp = time.monotonic()
    if _SINK["fd"] is None:
        _SINK["events"].append((phase, kind, stamp))
    else:
        os.write(_SINK["fd"], f"{phase} {kind} {stamp!r}\n".encode())


def _timed(phase, func):
    def wrapper(*args, **kwargs):
        _event(phase, "start")
        try:
            return func(*args, **kwargs)
        finally:
            _event(phase, "end")
    return wrapper


class _Solver:
    """A CasADi solver whose calls (IPOPT solves) are timed."""

    def __init__(self, solver):
        self._solver = solver

    def __call__(self, *args, **kwargs):
        return _timed("ipopt", self._solver)(*args, **kwargs)

    def __getattr__(self, name):
        return getattr(self._solver, name)


def _instrument():
    """Time every phase of :data:`ENGINES` in this process (and in its forks)."""
    import casadi
    import cvxpy

    from tuner.engines import ENGINES as classes

    for cls in classes.values():
        cls.tune = _timed("tune", cls.tune)
    nlpsol = casadi.nlpsol
    casadi.nlpsol = lambda *args, **kwargs: _Solver(nlpsol(*args, **kwargs))
    cvxpy.Problem.solve = _timed("solve", cvxpy.Problem.solve)


def _fork_run(argv, folder, events=False):
    """Fork ``tuner run ARGV``; return ``(pid, read end of its event pipe or None)``."""
    r, w = os.pipe() if events else (None, None)
    pid = os.fork()
    if pid == 0:  # the child: never returns
        code = 1
        try:
            if r is not None:
                os.close(r)
            _SINK["fd"] = w
            for fd, name in ((1, "stdout"), (2, "stderr")):
                out = os.open(folder / f"{name}.txt", os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
                os.dup2(out, fd)
                os.close(out)
            signal.signal(signal.SIGINT, signal.default_int_handler)
            from tuner.cli import main

            code = main(["run", *map(str, argv), "--quiet"])
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
    if w is not None:
        os.close(w)
    return pid, r


def _wait(pid, timeout=_TIMEOUT):
    deadline = time.monotonic() + timeout
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status)
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return None
        time.sleep(0.01)


def _events(fd, until=None, timeout=_TIMEOUT):
    """Read ``(phase, kind, time)`` events from ``fd`` until ``until(events)`` holds or EOF."""
    buf, out = b"", []
    deadline = time.monotonic() + timeout
    while until is None or not until(out):
        if not select.select([fd], [], [], max(deadline - time.monotonic(), 0))[0]:
            break
        chunk = os.read(fd, 65536)
        if not chunk:
            break
        buf += chunk
        *lines, buf = buf.split(b"\n")
        for line in lines:
            phase, kind, stamp = line.decode().split()
            out.append((phase, kind, float(stamp)))
    return out


def _intervals(events, phase):
    starts = [t for p, k, t in events if p == phase and k == "start"]
    ends = [t for p, k, t in events if p == phase and k == "end"]
    return list(zip(starts, ends + [None] * (len(starts) - len(ends))))


def _engine_doc(folder):
    path = folder / "results.json"
    if not path.is_file():
        return None
    (engine,) = json.loads(path.read_text())["engines"]
    return engine


def _trials(folder):
    """Complete trials of a run folder's optuna journal: ``{number: params}``."""
    import optuna

    path = folder / "optuna.journal"
    if not path.is_file():
        return {}
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(path)))
    (summary,) = optuna.study.get_all_study_summaries(storage)
    study = optuna.load_study(study_name=summary.study_name, storage=storage)
    return {t.number: t.params for t in study.get_trials(
        deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))}


def _same(engine, ref, got, kept, ref_trials):
    """Whether the resumed run's result is the uninterrupted one (see the module docstring)."""
    from tuner.result import FINISHED

    if got is None:
        return False
    if engine == "optuna":
        # another sampler stream: another answer, whose verdict (ok or suboptimal) may differ
        return (got["status"] in FINISHED and ref["status"] in FINISHED
                and got["extra"]["trials_complete"] == ref["extra"]["trials_complete"]
                and all(ref_trials.get(n) == p for n, p in kept.items()))
    return (got["status"] == ref["status"] and got["gains"] == ref["gains"]
            and got["cost"] == ref["cost"])


def _outcome(folder, code):
    err = (folder / "stderr.txt").read_text() if (folder / "stderr.txt").is_file() else ""
    out = folder / "out"
    doc = {"exit": code, "incomplete": (out / "INCOMPLETE").is_file(),
           "results_written": (out / "results.json").is_file(),
           "traceback": "Traceback" in err, "exception_ignored": "Exception ignored" in err}
    if code != 130 or doc["traceback"]:
        doc["stderr"] = err[-1500:]
        engine = _engine_doc(out)
        doc["message"] = None if engine is None else engine["message"]
    return doc


def _resume(engine, cfg, folder, ref, ref_trials):
    kept = _trials(folder / "out") if engine == "optuna" else {}
    t0 = time.perf_counter()
    pid, _ = _fork_run([cfg, "--out", folder / "out", "--resume"], folder)
    code = _wait(pid)
    got = _engine_doc(folder / "out")
    return {"resume_exit": code, "same_result": _same(engine, ref, got, kept, ref_trials),
            "kept_trials": len(kept), "resume_s": round(time.perf_counter() - t0, 3)}


def _reference(engine, cfg, root):
    """The uninterrupted run, in this process (which loads its kernels here, for the
    forks): its result and optuna trials; then the phases of a forked run, timed as the
    draws will run them (without this process's first-call work)."""
    from tuner.cli import main

    folder = root / f"{engine}-reference"
    folder.mkdir()
    code = main(["run", str(cfg), "--out", str(folder / "out"), "--quiet"])
    if code != 0:
        raise RuntimeError(f"{engine}: the uninterrupted run exited {code}")
    timing = root / f"{engine}-timing"
    timing.mkdir()
    pid, fd = _fork_run([cfg, "--out", timing / "out"], timing, events=True)
    events = _events(fd)
    os.close(fd)
    if _wait(pid) != 0:
        raise RuntimeError(f"{engine}: the timed run failed: "
                           f"{(timing / 'stderr.txt').read_text()[-2000:]}")
    return _engine_doc(folder / "out"), _trials(folder / "out"), events


def _draw(engine, cfg, root, i, rng, phases, ref, ref_trials):
    """One interrupted run and its resume. A run can be faster than the timed one: one
    that finished before the signal came proves nothing, and the draw is made again
    (``attempts``) with half the delay."""
    k = int(rng.integers(len(phases)))
    start, end = phases[k]
    fraction = float(rng.uniform(0.2, 0.8))
    phase = ENGINES[engine][1]
    for attempt in range(1, _ATTEMPTS + 1):
        folder = root / f"{engine}-{i}-{attempt}"
        folder.mkdir()
        t0 = time.perf_counter()
        pid, fd = _fork_run([cfg, "--out", folder / "out"], folder, events=True)
        seen = _events(fd, until=lambda ev: sum(p == phase and kk == "start"
                                                for p, kk, _ in ev) > k)
        time.sleep(fraction * (end - start))
        sent = time.monotonic()
        os.kill(pid, signal.SIGINT)
        seen += _events(fd)
        os.close(fd)
        code = _wait(pid)
        mine = _intervals(seen, phase)
        inside = len(mine) > k and (mine[k][1] is None or mine[k][1] > sent)
        if code != 0 or inside:
            break
        fraction /= 2
    doc = {"draw": i, "occurrence": k, "of": len(phases), "fraction": round(fraction, 3),
           "attempts": attempt, "inside": bool(inside),
           "run_s": round(time.perf_counter() - t0, 3), **_outcome(folder, code)}
    doc.update(_resume(engine, cfg, folder, ref, ref_trials))
    return doc


_COMPILE_CHILD = textwrap.dedent("""
    import os, signal, sys, time
    from pathlib import Path
    from numba.core import event

    fd, out = int(sys.argv[1]), Path(sys.argv[2])

    class Starts(event.Listener):
        def on_start(self, ev):
            if out.is_dir():
                os.write(fd, f"compile start {time.monotonic()!r}\\n".encode())

        def on_end(self, ev):
            pass

    signal.signal(signal.SIGINT, signal.default_int_handler)
    from tuner.cli import main

    with event.install_listener("numba:compiler_lock", Starts()):
        code = main(["run", *sys.argv[3:], "--quiet"])
    sys.exit(code)
    """)


def _compile_draw(cfg, root, i, rng, ref):
    """A fresh interpreter with an empty numba cache, interrupted while it compiles."""
    folder = root / f"compile-{i}"
    folder.mkdir()
    cache = folder / "numba-cache"
    cache.mkdir()
    t0 = time.perf_counter()
    r, w = os.pipe()
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])}
    with open(folder / "stderr.txt", "w") as err:
        proc = subprocess.Popen(
            [sys.executable, "-c", _COMPILE_CHILD, str(w), str(folder / "out"), str(cfg),
             "--out", str(folder / "out")], env=env, cwd=folder, pass_fds=(w,),
            stdout=subprocess.DEVNULL, stderr=err,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        os.close(w)
        seen = _events(r, until=lambda ev: len(ev) > 0)
        compiling = time.perf_counter() - t0
        delay = float(rng.uniform(0.0, 0.5))
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        try:
            code = proc.wait(_TIMEOUT)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = proc.wait()
    os.close(r)
    doc = {"draw": i, "compiling": bool(seen), "delay_s": round(delay, 3),
           "compile_at_s": round(compiling, 3), "run_s": round(time.perf_counter() - t0, 3),
           **_outcome(folder, code)}
    doc.update(_resume("nelder-mead", cfg, folder, ref, {}))
    return doc


def _summary(draws):
    return {"draws": len(draws),
            "exit_130": sum(d["exit"] == 130 for d in draws),
            "incomplete": sum(d["incomplete"] and not d["results_written"] for d in draws),
            "inside": sum(d.get("inside", d.get("compiling", False)) for d in draws),
            "resumed_same": sum(d["resume_exit"] == 0 and d["same_result"] for d in draws),
            "tracebacks": sum(d["traceback"] or d["exception_ignored"] for d in draws)}


def run(draws, compile_draws, seed, engines):
    """Every draw of every engine, and the compile draws; the JSON document."""
    from tuner.engines.optuna_engine import quiet_optuna

    rng = np.random.default_rng(seed)
    _instrument()
    out = {"seed": seed, "engines": {}}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp, quiet_optuna():
        root = Path(tmp)
        refs = {}
        for engine in dict.fromkeys(engines + (["nelder-mead"] if compile_draws else [])):
            cfg = root / f"{engine}.yaml"
            cfg.write_text(_COMMON.format(name=engine.replace("-", "_"),
                                          engine=ENGINES[engine][0]))
            t1 = time.perf_counter()
            refs[engine] = (cfg, *_reference(engine, cfg, root))
            out.setdefault("reference_s", {})[engine] = round(time.perf_counter() - t1, 3)
        for engine in engines:
            phase = ENGINES[engine][1]
            cfg, ref, ref_trials, events = refs[engine]
            phases = _intervals(events, phase)
            rows = [_draw(engine, cfg, root, i, rng, phases, ref, ref_trials)
                    for i in range(draws)]
            out["engines"][engine] = {"phase": phase, "occurrences": len(phases),
                                      "phase_s": round(float(sum(e - s for s, e in phases)), 4),
                                      **_summary(rows), "runs": rows}
        if compile_draws:
            cfg, ref, _, _ = refs["nelder-mead"]
            rows = [_compile_draw(cfg, root, i, rng, ref) for i in range(compile_draws)]
            out["numba_compile"] = {**_summary(rows), "runs": rows}
    out["wall_s"] = round(time.perf_counter() - t0, 2)
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=20, help="interrupted runs per engine")
    parser.add_argument("--compile-draws", type=int, default=20,
                        help="interrupted cold-cache runs (numba compiling)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--engines", default=",".join(ENGINES),
                        help="comma-separated engines (default: all five)")
    args = parser.parse_args()
    engines = [e for e in args.engines.split(",") if e]
    unknown = [e for e in engines if e not in ENGINES]
    if unknown:
        parser.error(f"unknown engine {unknown[0]!r}; expected some of {', '.join(ENGINES)}")
    print(json.dumps({"machine": machine(),
                      **run(args.draws, args.compile_draws, args.seed, engines)}, indent=1))


if __name__ == "__main__":
    main()
