"""Ctrl-C stops a run wherever it lands: inside IPOPT, in a numba compile, in every engine.

The in-process tests send SIGINT at a known point (a timer started as IPOPT or a
compile starts); the command-line test runs ``benchmarks/bench_interrupts.py``
with a few seeded draws per engine and a cold-cache compile draw (the
benchmark runs 20 of each) and checks every draw: exit 130, the folder still
``INCOMPLETE`` without results, no traceback, and ``--resume`` completing with
the uninterrupted result.
"""

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from numba import njit
from numba.core import event

from tuner.engines import casadi_engine, make_engine
from tuner.interrupts import deferred_during_compiles, deferred_sigint, reraised_sigint
from tuner.objective import Objective, Scenario
from tuner.settings import make_settings

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def ctrl_c():
    """Ctrl-C raises KeyboardInterrupt here, however the suite was started (a shell starts
    background jobs with SIGINT ignored, and Python then leaves it ignored)."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, before)


def _sigint_after(seconds):
    timer = threading.Timer(seconds, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    return timer


def test_the_guards_put_the_previous_handler_back(ctrl_c):
    for guard in (deferred_sigint, reraised_sigint):
        with guard():
            assert signal.getsignal(signal.SIGINT) is not signal.default_int_handler
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_an_ignored_sigint_stays_ignored():
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        for guard in (deferred_sigint, reraised_sigint):
            with guard():
                os.kill(os.getpid(), signal.SIGINT)
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)


def test_an_error_made_of_the_interrupt_is_raised_as_the_interrupt(ctrl_c):
    with pytest.raises(KeyboardInterrupt) as info:
        with reraised_sigint():
            try:
                os.kill(os.getpid(), signal.SIGINT)
                while True:
                    pass
            except KeyboardInterrupt:
                raise RuntimeError("KeyboardInterruptException") from None
    assert isinstance(info.value.__cause__, RuntimeError)


def test_ctrl_c_inside_ipopt_stops_the_casadi_engine(ctrl_c, monkeypatch):
    """CasADi catches the KeyboardInterrupt inside IPOPT and returns the status
    NonIpopt_Exception_Thrown; before the fix the engine went on and returned 'ok'."""
    nlpsol, started = casadi_engine.ca.nlpsol, []

    class Solver:
        def __init__(self, solver):
            self.solver = solver

        def __call__(self, **kwargs):
            started.append(_sigint_after(0.03))  # IPOPT is inside its iterations by then
            return self.solver(**kwargs)

        def stats(self):
            return self.solver.stats()

    monkeypatch.setattr(casadi_engine.ca, "nlpsol", lambda *a, **k: Solver(nlpsol(*a, **k)))
    objective = Objective([Scenario("step", make_settings(horizon=30.0))])
    engine = make_engine("casadi", starts=1, max_iter=200, tol=1e-12)
    try:
        with pytest.raises(KeyboardInterrupt):
            engine.tune(objective)
    finally:
        for timer in started:
            timer.cancel()
    assert len(started) == 1  # stopped in the first solve, not after the others


def _swallowing(func):
    """``func`` behind code that catches a Ctrl-C and carries on, as Clarabel's update
    does under cvxpy (PyO3 turns the KeyboardInterrupt raised in a Python callback into an
    argument error, and cvxpy catches that and solves afresh)."""
    def wrapper(*args, **kwargs):
        try:
            os.kill(os.getpid(), signal.SIGINT)
            while True:
                pass
        except KeyboardInterrupt:
            pass
        return func(*args, **kwargs)
    return wrapper


def test_ctrl_c_swallowed_inside_a_cvxpy_solve_stops_the_cvxpy_engine(ctrl_c, monkeypatch):
    import cvxpy

    monkeypatch.setattr(cvxpy.Problem, "solve", _swallowing(cvxpy.Problem.solve))
    objective = Objective([Scenario("step", make_settings(horizon=10.0))])
    with pytest.raises(KeyboardInterrupt):
        make_engine("cvxpy", sweep=[], n_freq=100).tune(objective)


def test_ctrl_c_swallowed_inside_any_engine_stops_the_run(ctrl_c, monkeypatch, tmp_path):
    """The run's safety net: an engine whose library swallowed a Ctrl-C finishes, and the
    run stops before writing its results, the folder left INCOMPLETE."""
    from tuner.engines.nelder_mead import NelderMead
    from tuner.study import run_study

    monkeypatch.setattr(NelderMead, "tune", _swallowing(NelderMead.tune))
    config = tmp_path / "c.yaml"
    config.write_text("name: c\nseed: 0\nsimulation: {horizon: 4.0}\nscenarios:\n  - name: step\n"
                      "engines:\n  - {name: nelder-mead, budget: 20}\n"
                      "output: {trajectories: false, plots: false}\n")
    with pytest.raises(KeyboardInterrupt):
        run_study(config, tmp_path / "out")
    assert (tmp_path / "out" / "INCOMPLETE").exists()
    assert not (tmp_path / "out" / "results.json").exists()


def _slow_to_compile():
    """A new function each call (nothing cached): its compile takes about half a second."""
    body = "".join(f"    s += np.sin(x * {i}) * np.cos(x + {i}) / (1.0 + x * x * {i})\n"
                   for i in range(60))
    ns = {"np": np}
    exec(f"def f(x):\n    s = 0.0\n{body}    return s\n", ns)  # noqa: S102 - generated here
    return njit(ns["f"])


class _AtCompileStart(event.Listener):
    """Sends SIGINT a little after the first compile starts."""

    def __init__(self, delay):
        self.delay, self.timers = delay, []

    def on_start(self, ev):
        if not self.timers:
            self.timers.append(_sigint_after(self.delay))

    def on_end(self, ev):
        pass


def test_ctrl_c_during_a_numba_compile_acts_when_the_compile_ends(ctrl_c, capfd):
    f = _slow_to_compile()
    starts = _AtCompileStart(0.1)
    with pytest.raises(KeyboardInterrupt):
        with deferred_during_compiles():
            # installed after the guard's listener: the signal comes once it holds Ctrl-C
            with event.install_listener("numba:compiler_lock", starts):
                f(1.0)
    assert f.signatures  # the compile finished: nothing half-built is left behind
    assert "Exception ignored" not in capfd.readouterr().err
    assert f(1.0) == pytest.approx(f.py_func(1.0))


def test_every_engine_and_a_cold_compile_exit_130_and_resume_to_the_same_result(tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]),
        "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_interrupts.py"),
                           "--draws", "2", "--compile-draws", "1", "--seed", "26"],
                          env=env, cwd=tmp_path, capture_output=True, text=True, timeout=900,
                          preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert proc.returncode == 0, proc.stderr[-3000:]
    doc = json.loads(proc.stdout)
    groups = {**doc["engines"], "numba compile": doc["numba_compile"]}
    assert set(groups) == {"nelder-mead", "optuna", "casadi", "cvxpy", "classical",
                           "numba compile"}
    for name, group in groups.items():
        for run in group["runs"]:
            where = (name, run)
            assert run["exit"] == 130, where
            assert run["incomplete"] and not run["results_written"], where
            assert not run["traceback"] and not run["exception_ignored"], where
            assert run["resume_exit"] == 0 and run["same_result"], where
    # the compile draw's signal came during a compile (IPOPT: the in-process test above)
    assert all(run["compiling"] for run in groups["numba compile"]["runs"])
    assert any(run["kept_trials"] > 0 for run in groups["optuna"]["runs"])
