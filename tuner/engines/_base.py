"""What every engine shares: its settings contract, evaluation bookkeeping and the
final, verified result.

An engine is a class with a ``name``, a ``Settings`` model (a subclass of
:class:`EngineSettings`, the one place its options, defaults, bounds and
descriptions are declared) and one ``tune(objective)`` method. The config
schema's engine entries, ``docs/config.md`` and the contract tests are generated
from the registry ``tuner.engines.ENGINES`` and these models.
"""

import abc
import dataclasses
import functools
import time
from typing import Literal, Optional

import numpy as np
from pydantic import Field

from tuner._schema import Finite, Seed, Strict, parse
from tuner.defaults import GAINS, NEUTRAL_STRUCTURE
from tuner.result import FAILED, INFEASIBLE, OK, SUBOPTIMAL, UNSTABLE, TuneResult

__all__ = ["CHECK_BUDGET", "CHECK_TOL", "Engine", "EngineSettings", "Tracker", "finish",
           "gains_only", "tunes_only"]

#: An engine's answer is ``ok`` only if a local search from it finds no feasible point
#: cheaper by more than this fraction of its cost (:func:`finish`).
CHECK_TOL = 0.01
#: Evaluations of that local search per free gain.
CHECK_BUDGET = 40
#: Its SLSQP stops when an iteration changes the cost by less than this fraction.
_CHECK_FTOL = 1e-6


class EngineSettings(Strict):
    """The settings every engine takes."""

    seed: Seed = Field(0, description="Seed of the engine's random choices (engines without "
                                      "any accept it for the common interface).")
    start: Optional[dict[Literal["kp", "ki", "kd"], Finite]] = Field(
        None, description="Gains to start from (a run passes the config's reference gains).")


class Engine(abc.ABC):
    """Base of every engine: keyword-only settings validated by the class's ``Settings``.

    Unknown settings raise ``TypeError``; bad values ``ValueError``; both name the
    setting in one line. The validated settings are ``self.config`` and, for
    reading, attributes of the engine.

    Class attributes
    ----------------
    name : str
        The engine's name in configs and results.
    Settings : type
        Its :class:`EngineSettings` subclass.
    runtime : tuple of str
        Settings a run supplies (the start gains, storage details); the config's
        engine entries leave them out.
    config_defaults : dict
        Defaults that differ inside a run's config (optuna keeps its trials in
        the run folder there, in memory from Python).
    config_types : dict
        Types of settings as a config spells them where Python takes more (a log
        is a file path in a config, a path or a log object from Python).
    scratch_settings : dict
        Settings of a short run nobody resumes, one of many in a study (optuna:
        trials in memory); see ``to_engine(scratch=True)`` of the config entries.
    """

    name = ""
    Settings = EngineSettings
    runtime = ("start",)
    config_defaults = {}
    config_types = {}
    scratch_settings = {}
    #: Whether the engine tunes several loops (a
    #: :class:`~tuner.network_objective.NetworkObjective`); the others refuse one.
    tunes_networks = False
    #: ... and whether it does so loop by loop (sequential loop closing) rather than jointly.
    loop_by_loop = False

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        tune = cls.__dict__.get("tune")
        if tune is None or cls.tunes_networks or getattr(tune, "_checks_networks", False):
            return

        @functools.wraps(tune)
        def checked(self, objective, progress=None):
            if getattr(objective, "loops", None) is not None:
                from tuner.engines import NETWORK_ENGINES

                raise TypeError(f"{self.name}: tunes one loop; the loops of a network are "
                                f"tuned by {', '.join(NETWORK_ENGINES)}")
            return tune(self, objective, progress)

        checked._checks_networks = True
        cls.tune = checked

    def __init__(self, **settings):
        self.config = parse(self.Settings, settings)
        for key in type(self.config).model_fields:
            setattr(self, key, getattr(self.config, key))
        self._prepare()

    def _prepare(self):
        """Checks across settings or against the machine (installed solvers), and
        what the engine derives from its settings (read logs); raises ``ValueError``."""

    def settings(self):
        """The engine's settings as a dict (what results files record)."""
        return self.config.model_dump()

    @abc.abstractmethod
    def tune(self, objective, progress=None):
        """Minimise ``objective`` (a :class:`~tuner.objective.Objective`) over its
        free gains.

        Parameters
        ----------
        objective : Objective
            What to minimise, with its bounds and constraints.
        progress : callable or None
            Called as ``progress(evaluations, best_cost)`` after each batch.

        Returns
        -------
        TuneResult
            From :func:`finish`: the gains re-simulated and verified, and the
            status saying whether they are the optimum.
        """


def tunes_only(*names, schedules=()):
    """Decorate the ``tune`` of an engine that tunes the parameters ``names`` only.

    The other structure parameters an objective tunes (of ``b``, ``c``, ``kff``,
    ``kdff``, ``tf``) are held at their neutral value (the one-degree-of-freedom
    PID), moved into their bounds, while the engine tunes the rest; the result says
    which it held, and is at best ``suboptimal``: it is not the optimum of the
    problem asked. A gain schedule is held flat: the engine tunes one triple for every
    breakpoint (:meth:`~tuner.objective.Objective.flat`), and the result is that flat
    table in the scheduled problem, saying so, unless its signal is in ``schedules`` (the
    schedules the engine tunes). The wrapper's ``tunes`` attribute names what the engine
    tunes.
    """
    def decorate(tune):
        @functools.wraps(tune)
        def wrapper(self, objective, progress=None):
            if getattr(objective, "loops", None) is not None:
                return tune(self, objective, progress)  # a network's parameters are gains
            if objective.schedule is not None and objective.schedule.signal not in schedules:
                return _flat_schedule(self, objective, wrapper(self, objective.flat(), progress))
            held = {p: min(max(NEUTRAL_STRUCTURE[p], objective.bounds[p][0]),
                           objective.bounds[p][1])
                    for p in objective.tuned if p not in names}
            if not held:
                return tune(self, objective, progress)
            result = tune(self, objective.with_fixed(**held), progress)
            note = (f"held {', '.join(f'{p} = {v:g}' for p, v in held.items())}: {self.name} "
                    f"tunes {', '.join(names)} only")
            status = SUBOPTIMAL if result.status == OK else result.status
            return dataclasses.replace(result, status=status,
                                       message=f"{note}; {result.message}" if result.message
                                       else note)

        wrapper.tunes = names
        return wrapper

    return decorate


def _flat_schedule(engine, objective, result):
    """``result`` of the flat problem as the scheduled ``objective``'s answer: its triple at
    every breakpoint, re-evaluated there; at best ``suboptimal``."""
    note = (f"held the schedule flat: {engine.name} tunes one gain triple, used at every "
            "breakpoint")
    message = f"{note}; {result.message}" if result.message else note
    if not result.gains:
        return dataclasses.replace(result, message=message)
    tracker = Tracker(objective)
    z = objective.free_vector(result.gains)
    tracker.evaluate(z[None, :])
    tracker.evaluations = result.evaluations
    tracker.trace = list(result.trace)
    tracker.started -= result.wall_time_s
    status = SUBOPTIMAL if result.status == OK else result.status
    return finish(tracker, engine.name, result.settings, result.seed, z=z, status=status,
                  message=message, extra=result.extra)


#: The decorator of the engines that tune the three gains only.
gains_only = tunes_only(*GAINS)


class Tracker:
    """Counts evaluations and keeps the best point and the cost trace of one run.

    Engines evaluate through :meth:`evaluate` (batches) so that the count, the
    best-so-far and the trace are the same bookkeeping for every engine.
    """

    def __init__(self, objective, progress=None):
        self.objective = objective
        self.evaluations = 0
        self.best_cost = np.inf
        self.best_z = None
        self.trace = []
        self.path = []
        self.started = time.perf_counter()
        self._progress = progress

    def evaluate(self, z, screen=False):
        """Evaluate free-gain vectors ``z`` (shape ``(n, d)``), clipped to the bounds.

        Returns the objective's :class:`~tuner.objective.Evaluation` and records
        the evaluations, the best point and the trace. ``screen`` is the objective's
        (a first look at many points).
        """
        z = self.objective.clip(np.atleast_2d(np.asarray(z, dtype=float)))
        # only a screening engine passes the flag (objectives that wrap another need not
        # know it)
        ev = self.objective.evaluate(z, screen=True) if screen else self.objective.evaluate(z)
        self.evaluations += z.shape[0]
        i = int(np.argmin(ev.cost))
        if ev.cost[i] < self.best_cost:
            self.best_cost = float(ev.cost[i])
            self.best_z = z[i].copy()
            # a schedule's path is that of its first breakpoint's gains
            kp, ki, kd = self.objective.path_point(self.best_z)
            self.path.append((self.evaluations, float(kp), float(ki), float(kd)))
        self.trace.append((self.evaluations, self.best_cost))
        if self._progress is not None:
            self._progress(self.evaluations, self.best_cost)
        return ev

    def costs(self, z):
        """Costs of the free-gain vectors ``z``; see :meth:`evaluate`."""
        return self.evaluate(z).cost

    def scalar(self, z):
        """Cost of one vector, for scalar optimisers."""
        return float(self.costs(z)[0])


def finish(tracker, engine, settings, seed, z=None, status=OK, message="", extra=None):
    """Build the engine's :class:`TuneResult`, re-simulating and checking the chosen gains.

    An engine that ran to its end (``status`` ``ok``) keeps that status only if its
    answer is stable, meets every constraint and is a local optimum: a local
    constrained search from it (:func:`tuner.engines._polish.polish`,
    ``CHECK_BUDGET`` evaluations per free gain, not counted as the engine's) finds
    no feasible point cheaper by more than ``CHECK_TOL``. Otherwise the status is
    ``unstable``, ``infeasible`` or ``suboptimal``, the message says why, and
    ``extra["check"]`` holds what the search found.

    Parameters
    ----------
    tracker : Tracker
    engine : str
    settings : dict
        The engine's settings.
    seed : int or None
    z : array_like, optional
        Point to report; default the tracker's best.
    status, message : str
        The engine's own status and message (its solver's words).
    extra : dict, optional
    """
    objective = tracker.objective
    z = tracker.best_z if z is None else objective.clip(np.asarray(z, dtype=float))
    wall = time.perf_counter() - tracker.started
    if z is None:
        return TuneResult(engine=engine, gains={}, cost=float("nan"), metrics={}, stable=False,
                          feasible=False, evaluations=tracker.evaluations, wall_time_s=wall,
                          settings=settings,
                          seed=seed, trace=tuple(tracker.trace), path=tuple(tracker.path),
                          status=FAILED,
                          message=message or "no point evaluated", extra=extra or {})
    ev = objective.evaluate(np.atleast_2d(z))
    gains = objective.gains_dict(z)
    metrics = {name: m.to_dict() for name, m in objective.metrics_of(gains).items()}
    extra = dict(extra or {})
    if status == OK:
        status, why = _verdict(objective, z, ev, extra)
        if why:
            message = f"{message}; {why}" if message else why
    return TuneResult(engine=engine, gains=gains, cost=float(ev.cost[0]), metrics=metrics,
                      stable=bool(ev.stable[0]), feasible=bool(ev.feasible[0]),
                      evaluations=tracker.evaluations,
                      wall_time_s=wall, settings=settings, seed=seed, trace=tuple(tracker.trace),
                      path=tuple(tracker.path), status=status, message=message, extra=extra)


def _verdict(objective, z, ev, extra):
    """``(status, reason)`` of an answer the engine considers done (see :func:`finish`)."""
    from tuner.engines._polish import polish

    if not ev.stable[0]:
        # an objective of several loops says it itself (tuner.network_objective)
        words = getattr(objective, "instability", None)
        return UNSTABLE, "its answer is " + (words(z) if words else _instability(objective, z))
    if not ev.feasible[0]:
        return INFEASIBLE, "its answer violates " + _violations(objective, ev)
    cost = float(ev.cost[0])
    # only "is there something better by more than the tolerance?": a loose stop, and
    # none at all once twice the tolerance is found
    out = polish(objective, z, budget=CHECK_BUDGET * objective.dimension, ftol=_CHECK_FTOL,
                 enough=cost - 2 * CHECK_TOL * abs(cost))
    gain = (cost - out.cost) / abs(cost) if cost else 0.0
    extra["check"] = {"evaluations": out.evaluations, "gains": objective.gains_dict(out.z),
                      "cost": out.cost, "improvement": gain}
    if not (out.feasible and gain > CHECK_TOL):
        return OK, ""
    faces = _faces(objective, z, out.z)
    where = f" on the {' and '.join(faces)} face" if faces else ""
    return SUBOPTIMAL, (f"not a local optimum{where}: a local search from its answer reaches "
                        f"cost {out.cost:.6g} ({-100 * gain:.3g} %) at "
                        + ", ".join(f"{g} {v:.6g}" for g, v in extra["check"]["gains"].items()))


def _faces(objective, z, better):
    """The bound faces ``z`` lies on and ``better`` leaves (``"ki = 0"``)."""
    out = []
    for i, g in enumerate(objective.free):
        lo, hi = objective.bound(g)  # a scheduled gain has its gain's bounds
        tol = 1e-9 * (hi - lo)
        for side in (lo, hi):
            if abs(z[i] - side) <= tol and abs(better[i] - side) > tol:
                out.append(f"{g} = {side:g}")
    return out


def _violations(objective, ev):
    """The violated constraints of a one-point evaluation, with values, in words."""
    parts = []
    for name, m in ev.metrics.items():
        for c in objective.constraints:
            value = float(np.asarray(m.get(c.metric, np.nan)).ravel()[0])
            if c.violation([value])[0] > 0:
                side = (f"max {c.max:g}" if c.max is not None and not value <= c.max
                        else f"min {c.min:g}")
                parts.append(f"{c.metric} {value:.6g} against {side} (scenario {name!r})")
    return "; ".join(parts) or "a constraint under a sampled plant"


def _instability(objective, z):
    """Why a point is unstable, in words: the spectral radius where the loop is linear."""
    from tuner.stability import is_linear, spectral_radius

    tables = objective.full(np.atleast_2d(z))
    for sc in objective.scenarios:
        kp, ki, kd = objective.scenario_gains(*tables, sc)
        if sc.settings.scheduled:
            from tuner.stability import frozen_stability

            frozen = frozen_stability(kp[0], ki[0], kd[0], settings=sc.settings)
            if not frozen.all_stable:
                at = int(np.argmax(frozen.spectral_radius))
                return (f"unstable at a frozen operating point (spectral radius "
                        f"{frozen.spectral_radius[at]:.6g} at breakpoint {frozen.breakpoints[at]:g} "
                        f"in scenario {sc.name!r})")
        elif is_linear(sc.settings):
            rho = float(np.asarray(spectral_radius(kp, ki, kd, settings=sc.settings)).ravel()[0])
            if rho >= 1.0:
                return f"unstable (spectral radius {rho:.6g} in scenario {sc.name!r})"
    return "unstable (its simulation diverged)"
