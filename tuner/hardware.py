"""Tuning on hardware: ask for gains, run them on the robot, tell the logged run.

A *study folder* holds one optuna study (``optuna.db`` or ``optuna.journal``,
:data:`tuner._optuna_files.OPTUNA_FILES`) and ``study.json``, the validated config it
was created with (and its hash). Opening a folder checks both before either is
used: the stored config against its own hash (an edited config would hand out
gains from other bounds), every key present, and the optuna file readable as
its kind (:mod:`tuner._optuna_files`); a failure is bad input naming the file. Several robots or people can work on one
folder at once: each ``tuner ask`` takes the folder's lock (``ask.lock``) while
it draws, so two processes never get the same history or the same draw;
``tuner tell`` writes through optuna's storage, which serialises writers.

:func:`ask`
    The next gains to try. With ``safety`` in the config, every suggestion is
    first checked on the known model (the config's plant, or ``safety.model``):
    its exact, lifted gain margin (:func:`tuner.stability.gain_margin`) must be
    at least ``safety.gain_margin_min``. An unsafe suggestion is never handed
    out: it is told to optuna as a failed trial (user attribute ``unsafe``, its
    margin), so the study records it, and the sampler is asked again. The first
    suggestion is the config's ``start`` (the gains the robot runs now).
:func:`tell`
    Reads the log of the run (:func:`tuner.logs.read_log`, a closed-loop log
    with ``r``), computes its metrics with :func:`tuner.metrics.compute_metrics`
    (the code that computes every simulated run's metrics) and the cost with
    the objective's weights (:meth:`tuner.objective.Objective.weighted_sum`),
    and completes the trial. Every check comes before anything is written: a bad
    log changes nothing.
:func:`status`
    Trials done, handed out, rejected as unsafe, the best so far, and the size
    of the safe region: the fraction of the search box whose gains pass the
    safety check (by seeded uniform sampling, with its standard error).

The log of a trial must be sampled at the controller step ``h``, start at the
run's first sample (``t`` is taken relative to its first value), follow the
configured reference (``r`` equal to the scenario's reference to
``REFERENCE_TOL`` of the step) and hold at least the configured horizon: the
first ``horizon/h + 1`` samples are scored (the result says how many the log had).
"""

import contextlib
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from tuner._checks import plain
from tuner.errors import InputError
from tuner.defaults import GAINS, WHEEL_RADIUS
from tuner.io import digest

__all__ = ["REFERENCE_TOL", "StudyStatus", "Suggestion", "TellResult", "ask", "status", "tell"]

#: Largest difference between a log's ``r`` and the configured reference, relative to the step.
REFERENCE_TOL = 1e-6
_FROZEN = "study.json"
_LOCK = "ask.lock"
#: Unsafe suggestions of the sampler in one ask before the rest are drawn uniformly
#: from the box (seen: TPE proposing 1000 unsafe gains in a row with 41 % of the box safe).
_SAMPLER_DRAWS = 20


@dataclass(frozen=True)
class Suggestion:
    """Gains handed out for one trial.

    Attributes
    ----------
    trial : int
        optuna's trial number (give it to :func:`tell`).
    gains : dict
    gain_margin : float or None
        Exact gain margin on the known model (``None`` without ``safety``; inf
        when stable for every factor searched); under a gain schedule the smallest
        of the breakpoints' frozen loops (a frozen-point check, not a proof for the
        varying loop).
    rejected : int
        Unsafe suggestions rejected (told as failed) before this one.
    schedule : dict or None
        The study's gain schedule (``signal``, ``breakpoints``): the gains are then a
        table, ``kp[i]`` the value at breakpoint ``i``, interpolated linearly between
        them and held beyond the ends (:mod:`tuner.schedule`).
    """

    trial: int
    gains: dict
    gain_margin: float | None
    rejected: int
    schedule: dict | None = None

    def to_dict(self):
        """Plain dict for JSON."""
        gm = self.gain_margin
        out = {"trial": self.trial, "gains": dict(self.gains),
               "gain_margin": gm if gm is None or math.isfinite(gm) else None,
               "rejected_unsafe": self.rejected}
        if self.schedule is not None:
            out["schedule"] = dict(self.schedule, gain_margin="frozen breakpoints")
        return out


@dataclass(frozen=True)
class TellResult:
    """One trial told: its cost and the metrics of its logged run.

    Attributes
    ----------
    trial : int
    cost : float
    metrics : dict
        :meth:`tuner.metrics.Metrics.to_dict` of the run (``tracking`` with a target).
    samples : int
        Samples scored (``horizon/h + 1``).
    log_samples : int
        Samples in the log.
    """

    trial: int
    cost: float
    metrics: dict
    samples: int
    log_samples: int

    def to_dict(self):
        """Plain dict for JSON."""
        return {"trial": self.trial, "cost": self.cost, "metrics": self.metrics,
                "samples": self.samples, "log_samples": self.log_samples}


@dataclass(frozen=True)
class StudyStatus:
    """The state of a study folder.

    Attributes
    ----------
    done, pending, unsafe : int
        Trials told, handed out and not told yet, rejected as unsafe.
    best : dict or None
        ``{"trial", "gains", "cost"}`` of the best told trial.
    safe_fraction, safe_fraction_se : float or None
        Fraction of the search box that passes the safety check, and its standard
        error (``None`` without ``safety``).
    samples : int
        Points sampled for it.
    """

    done: int
    pending: int
    unsafe: int
    best: dict | None
    safe_fraction: float | None
    safe_fraction_se: float | None
    samples: int

    def to_dict(self):
        """Plain dict for JSON."""
        return {"done": self.done, "pending": self.pending, "unsafe": self.unsafe,
                "best": self.best, "safe_fraction": self.safe_fraction,
                "safe_fraction_se": self.safe_fraction_se, "samples": self.samples}


# -- the study folder -------------------------------------------------------------

@dataclass(frozen=True)
class _Study:
    """A study folder's config, as frozen when the folder was created."""

    folder: Path
    cfg: Any  # HardwareConfig
    settings: Any  # SimulationSettings of the run
    objective: Any  # Objective (one scenario, the run)
    model: Any  # SimulationSettings of the known model, or None

    @property
    def storage_file(self):
        """The folder's optuna file (:data:`tuner._optuna_files.OPTUNA_FILES`)."""
        from tuner._optuna_files import OPTUNA_FILES

        return self.folder / OPTUNA_FILES[self.cfg.storage]

    @property
    def storage_url(self):
        path = self.storage_file.resolve()
        return f"sqlite:///{path}" if self.cfg.storage == "sqlite" else f"journal:{path}"


def _build(cfg, settings, folder):
    """The objective and the known model's settings of a validated config."""
    from tuner.objective import Scenario
    from tuner.settings import make_settings

    try:
        objective = cfg.objective.to_objective(
            [Scenario("run", settings)], bounds=cfg.bounds, fixed=cfg.fixed.as_dict(),
            tune=cfg.tune, schedule=None if cfg.schedule is None else cfg.schedule.to_schedule())
    except ValueError as exc:
        raise InputError(f"objective.{exc}") from None
    model = None
    if cfg.safety is not None:
        model = settings
        if cfg.safety.model is not None:
            from tuner.yaml_io import load_yaml
            from tuner.plant import Plant, PlantError

            try:
                plant = Plant.from_config(load_yaml(cfg.safety.model))
                model = make_settings(settings, plant=plant, r=WHEEL_RADIUS)
            except (PlantError, ValueError) as exc:
                raise InputError(f"safety.model: {cfg.safety.model}: {exc}") from None
    return _Study(folder=folder, cfg=cfg, settings=settings, objective=objective, model=model)


#: The keys of study.json (:func:`_frozen_doc`).
_FROZEN_KEYS = ("config", "config_file", "sha256")


def _frozen_doc(cfg, path):
    """What ``study.json`` records: the config with its file paths made absolute."""
    doc = cfg.model_dump()
    base = Path.cwd()
    if doc["safety"] and doc["safety"]["model"]:
        doc["safety"]["model"] = str((base / doc["safety"]["model"]).resolve())
    target = doc["objective"]["target"]
    if target and target.get("csv"):
        target["csv"] = str((base / target["csv"]).resolve())
    sim = doc["simulation"]
    if sim.get("reference_csv"):
        sim["reference_csv"] = str((base / sim["reference_csv"]).resolve())
    return {"config": doc, "config_file": str(path), "sha256": digest(doc)}


def _load_folder(folder):
    """The frozen study of ``folder`` (:class:`InputError` if it holds none)."""
    from tuner._optuna_files import check_optuna_file
    from tuner.config import HardwareConfig, simulation_settings

    folder = Path(folder)
    path = folder / _FROZEN
    if not path.is_file():
        raise InputError(f"--study {folder}: no study here (no {_FROZEN}; `tuner ask CONFIG "
                         f"--study {folder}` creates one)")
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a tuner study file ({type(exc).__name__})") from None
    missing = [k for k in _FROZEN_KEYS if not isinstance(doc, dict) or k not in doc]
    if missing:
        raise InputError(f"{path}: not a tuner study file (no {missing[0]!r} key)")
    if digest(doc["config"]) != doc["sha256"]:
        # the handed-out gains and the safety check come from this config: never trust an
        # edited one (ask compares the config file with the hash, not with the config here)
        raise InputError(f"{path}: its config does not match its sha256 (edited since the "
                         "study was created); restore the file or start a new --study folder")
    try:
        cfg = HardwareConfig.model_validate(doc["config"])
    except (ValueError, TypeError) as exc:
        raise InputError(f"{path}: not a tuner study file ({type(exc).__name__})") from None
    settings = simulation_settings(cfg.simulation)
    study = _build(cfg, settings, folder)
    check_optuna_file(study.storage_file)  # before anything reads or writes it
    return study, doc


def _prepare(config_path):
    """A config read and checked completely, without touching any folder."""
    from tuner.config import load_hardware_config

    cfg, settings = load_hardware_config(config_path)
    return _build(cfg, settings, None), _frozen_doc(cfg, config_path)


def _attach(prepared, folder, create):
    """The study of ``folder`` for a prepared config: the folder's own (its config must be
    the same), or a new one written there if ``create``."""
    from dataclasses import replace

    from tuner.io import write_json

    folder = Path(folder)
    study, fresh = prepared
    if (folder / _FROZEN).is_file():
        existing, doc = _load_folder(folder)
        if doc["sha256"] != fresh["sha256"]:
            raise InputError(f"{fresh['config_file']}: differs from the config the study in "
                             f"{folder} was created with ({doc['config_file']}); use a new "
                             "--study folder")
        return existing
    if not create:
        raise InputError(f"--study {folder}: no study here")
    if folder.exists() and not folder.is_dir():
        raise InputError(f"--study {folder}: is a file, not a folder")
    if folder.is_dir() and any(p.name != _LOCK for p in folder.iterdir()):
        raise InputError(f"--study {folder}: not empty and holds no study; use a new folder")
    write_json(folder / _FROZEN, fresh)
    return replace(study, folder=folder)


def _open(config_path, folder, create):
    """The study of ``folder`` (its frozen config, or ``config_path``'s, which must match)."""
    if config_path is None:
        return _load_folder(folder)[0]
    return _attach(_prepare(config_path), folder, create)


@contextlib.contextmanager
def _locked(folder):
    """The folder's ask lock (an advisory ``flock``): one drawing process at a time."""
    import fcntl

    folder = Path(folder)
    if not folder.parent.is_dir():
        raise InputError(f"--study {folder}: folder {str(folder.parent)!r} does not exist")
    folder.mkdir(exist_ok=True)
    with open(folder / _LOCK, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _storage(study):
    from tuner.engines.optuna_engine import open_storage

    return open_storage(study.storage_url)


def _optuna_study(study, storage, seed=None):
    import optuna

    from tuner.engines.optuna_engine import make_sampler, quiet_optuna

    sampler = make_sampler(study.cfg.sampler, seed)
    with quiet_optuna():
        return optuna.create_study(storage=storage, study_name=study.cfg.name, sampler=sampler,
                                   direction="minimize", load_if_exists=True)


def _distributions(objective):
    import optuna

    return {g: optuna.distributions.FloatDistribution(*objective.bound(g)) for g in objective.free}


def _margins(study, z, kappa_max=1e4):
    """The exact gain margin on the model of each free vector (rows of ``z``): under a gain
    schedule the smallest of its breakpoints' frozen loops. A tuned derivative filter is
    in the loop; the weights and feedforward act outside it and change no margin."""
    from tuner.stability import gain_margin

    o = study.objective
    z = np.atleast_2d(z)
    kp, ki, kd = (np.asarray(g, dtype=float).reshape(z.shape[0], -1) for g in o.full(z))
    points = kp.shape[1]
    tf = np.repeat(o.columns(z)["tf"], points) if "tf" in o.tuned else None
    gm = gain_margin(kp.ravel(), ki.ravel(), kd.ravel(), kappa_max=kappa_max,
                     settings=study.model, tf=tf)
    return np.atleast_1d(np.asarray(gm, dtype=float)).reshape(z.shape[0], points).min(axis=1)


def _safe(study, z):
    """Whether each free vector (rows of ``z``) passes the safety check (gain margin, of
    :func:`_margins`, >= the minimum)."""
    need = study.cfg.safety.gain_margin_min
    # the scan only needs to reach the minimum: beyond it the answer is "safe"
    return _margins(study, z, kappa_max=need) >= need


def _handed(objective, params):
    """The free vector and the gains dict of a trial's parameters (the fixed ones the
    objective's): every gain (each breakpoint's under a schedule) and the structure
    parameters in play."""
    z = objective.free_vector({**objective.fixed, **params})
    return z, objective.gains_dict(z)


# -- ask, tell, status --------------------------------------------------------------

def ask(config_path: str | os.PathLike[str], folder: str | os.PathLike[str]) -> Suggestion:
    """The next gains to try, checked on the known model when the config has ``safety``.

    Parameters
    ----------
    config_path : str or Path
        A hardware config (``study: hardware``; :class:`tuner.config.HardwareConfig`).
    folder : str or Path
        The study folder (created on the first ask; later asks must give the same config).

    Returns
    -------
    Suggestion

    Raises
    ------
    InputError
        A bad config, another config than the folder's, or no safe suggestion in
        ``safety.max_draws`` draws (the message gives the safe fraction of the box).
    """
    import optuna

    from tuner.engines.optuna_engine import quiet_optuna

    folder = Path(folder)
    prepared = _prepare(config_path)  # a bad config writes nothing, not even the folder
    if folder.exists() and not folder.is_dir():
        raise InputError(f"--study {folder}: is a file, not a folder")
    with _locked(folder):
        study = _attach(prepared, folder, create=True)
        storage = _storage(study)
        with quiet_optuna():
            first = _optuna_study(study, storage)
            trials = first.get_trials(deepcopy=False)
            if not trials and study.cfg.start is not None:
                # the start's gains; tuned structure parameters start neutral
                o = study.objective
                start = o.free_vector({g: getattr(study.cfg.start, g) for g in GAINS})
                first.enqueue_trial({g: float(v) for g, v in zip(o.free, start)})
            # a fresh, reproducible stream per ask: the seed mixed with the history's length
            seed = int(np.random.SeedSequence([study.cfg.seed, len(trials)]).generate_state(1)[0])
            opt = _optuna_study(study, storage, seed=seed)
            dist = _distributions(study.objective)
            draws = study.cfg.safety.max_draws if study.cfg.safety is not None else 1
            rng = np.random.default_rng(seed)
            for rejected in range(draws):
                if rejected >= _SAMPLER_DRAWS:
                    # the sampler learns nothing from failed trials and may keep proposing
                    # the same unsafe corner: draw the rest uniformly from the box
                    opt.enqueue_trial({g: float(rng.uniform(d.low, d.high))
                                       for g, d in dist.items()})
                trial = opt.ask(dist)
                z, gains = _handed(study.objective, trial.params)
                margin = None
                if study.cfg.safety is not None:
                    margin = float(_margins(study, z)[0])
                    if not bool(_safe(study, z)[0]):
                        trial.set_user_attr("unsafe", True)
                        trial.set_user_attr("gain_margin", margin if math.isfinite(margin) else None)
                        trial.set_user_attr("gains", gains)
                        opt.tell(trial, state=optuna.trial.TrialState.FAIL)
                        continue
                trial.set_user_attr("gains", gains)
                trial.set_user_attr("handed_out", time.time())
                if margin is not None:
                    trial.set_user_attr("gain_margin", margin if math.isfinite(margin) else None)
                sch = study.objective.schedule
                return Suggestion(trial=trial.number, gains=gains, gain_margin=margin,
                                  rejected=rejected, schedule=None if sch is None else {
                                      "signal": sch.signal,
                                      "breakpoints": list(sch.breakpoints)})
    # only safety rejects suggestions, so the safe fraction exists here
    fraction = cast(float, status(None, folder).safe_fraction)
    raise InputError(f"--study {folder}: no safe suggestion in {draws} draws (about "
                     f"{100 * fraction:.2g} % of the search box has gain margin >= "
                     f"{study.cfg.safety.gain_margin_min:g} on the model); narrow the bounds "
                     "or lower safety.gain_margin_min")


def _scored_log(study, log_path):
    """The checked log of a trial, cut to the configured horizon: ``(t, y, r, u, n_log)``."""
    from tuner.logs import STEP_RTOL, read_log
    from tuner.metrics import step_scale

    log = read_log(log_path)
    s = study.settings
    if log.r is None:
        raise InputError(f"{log.name}: line 1: missing column r; a trial's log is a closed-loop "
                         "run with its reference")
    if not math.isclose(log.dt, s.h, rel_tol=STEP_RTOL):
        raise InputError(f"{log.name}: column t: sampled at {log.dt!r} s; the study's controller "
                         f"step h is {s.h!r} s")
    n = s.steps + 1
    if len(log) < n:
        raise InputError(f"{log.name}: {len(log)} samples cover {log.t[-1] - log.t[0]:g} s; the "
                         f"study's runs last {s.horizon:g} s ({n} samples)")
    from tuner.loop import describe

    loop = describe(s)
    size = step_scale(loop.inputs.ref[-1], loop.x0)
    off = np.flatnonzero(np.abs(log.r[:n] - loop.inputs.ref) > REFERENCE_TOL * size)
    if off.size:
        k = int(off[0])
        raise InputError(f"{log.name}: data row {k + 1}, column r: {float(log.r[k])!r} where "
                         f"the study's reference is {float(loop.inputs.ref[k])!r}")
    return log.t[:n] - log.t[0], log.y[:n], log.r[:n], log.u[:n], len(log)


def tell(folder: str | os.PathLike[str], trial: int,
         log_path: str | os.PathLike[str]) -> TellResult:
    """Score the logged run of ``trial`` and complete it in the study.

    Parameters
    ----------
    folder : str or Path
        The study folder.
    trial : int
        The trial number :func:`ask` handed out.
    log_path : str or Path
        The run's log: CSV ``t,u,y,r`` (:mod:`tuner.logs`), sampled at ``h``.

    Returns
    -------
    TellResult

    Raises
    ------
    InputError
        A bad log, or a trial that was not handed out or is already told; nothing
        is written then.
    """
    import optuna

    from tuner.engines.optuna_engine import quiet_optuna
    from tuner.metrics import compute_metrics, tracking_error
    from tuner.objective import UNSTABLE_PENALTY

    study, _ = _load_folder(folder)
    if isinstance(trial, bool) or not isinstance(trial, int) or trial < 0:
        raise InputError(f"--trial: must be a trial number >= 0 (got {plain(trial)!r})")
    t, y, r, u, n_log = _scored_log(study, log_path)
    s = study.settings
    m = compute_metrics(t, y, r, u, band=s.band, convention=s.convention)
    handed = None
    values = {k: np.array([v if v is not None else np.nan], dtype=float)
              for k, v in m.to_dict().items() if not isinstance(v, bool)}
    if study.objective.target is not None:
        from dataclasses import replace

        track = float(tracking_error(y, study.objective.target_response(s), s.h))
        m = replace(m, tracking=track)
        values["tracking"] = np.array([track])
    cost = float(study.objective.weighted_sum(values, s)[0])
    if m.diverged or not math.isfinite(cost):
        cost = UNSTABLE_PENALTY
    storage = _storage(study)
    with quiet_optuna():
        opt = _optuna_study(study, storage)
        found = [tr for tr in opt.get_trials(deepcopy=False) if tr.number == trial]
        if not found:
            raise InputError(f"--trial {trial}: no such trial in {folder}")
        tr = found[0]
        if tr.state != optuna.trial.TrialState.RUNNING or "handed_out" not in tr.user_attrs:
            what = ("was rejected as unsafe, never handed out" if tr.user_attrs.get("unsafe")
                    else f"is already {tr.state.name.lower()}")
            raise InputError(f"--trial {trial}: {what}")
        # the handed-out controller: the gains and the tuned structure parameters (fixed
        # ones are the study's settings)
        handed = _handed(study.objective, tr.params)[1]
        _check_command(log_path, trial, handed, t, y, r, u, s, study.objective.schedule)
        trial_id = storage.get_trial_id_from_study_id_trial_number(
            storage.get_study_id_from_name(study.cfg.name), trial)
        try:
            storage.set_trial_user_attr(trial_id, "metrics", json.loads(_dumps(m.to_dict())))
            storage.set_trial_user_attr(trial_id, "log", str(Path(log_path).resolve()))
            opt.tell(trial, cost)
        except optuna.exceptions.UpdateFinishedTrialError:
            # another process told it between our check and now
            raise InputError(f"--trial {trial}: is already complete") from None
    return TellResult(trial=trial, cost=cost, metrics=m.to_dict(), samples=t.shape[0],
                      log_samples=n_log)


#: How far (rms, relative to the command's rms) a log's u may be from what the trial's
#: gains command from the logged errors: rounding, quantisation and timing of a real
#: controller, but not another trial's gains.
COMMAND_TOL = 0.02


def _check_command(log_path, trial, gains, t, y, r, u, s, schedule=None):
    """Refuse a log whose command ``u`` is not what ``gains`` command from its errors.

    The trial's controller is replayed on the logged ``e = r - y`` with the study's rules,
    start, derivative input, set-point weights, feedforward and filter, and under a gain
    ``schedule`` with the gains interpolated at each sample's ``r`` or ``y`` (the integral
    rule integrating ``ki*e``, as the simulator does); samples from the first saturation
    on are left out (the anti-windup takes over there).
    """
    from tuner.numerics import run_stencils, filter_coefficient, stencil_table
    from tuner.schedule import interpolate, parameter_name

    # the trial's structure parameters, else the study's settings
    b = gains.get("b", s.setpoint_weight)
    c = gains.get("c", s.c_weight)  # the objective refuses a tuned c on the measurement
    kff, tf = gains.get("kff", s.feedforward), gains.get("tf", s.derivative_filter)
    if gains.get("kdff", s.disturbance_feedforward) != 0:
        raise InputError(f"{log_path}: the study feeds a measured disturbance forward, which "
                         "a log of t, y, r, u does not hold; set disturbance_feedforward: 0")
    e = r - y
    table = stencil_table(s.integral, s.derivative, e.shape[0], s.h, start=s.start)
    integ, deriv = run_stencils(table, np.ascontiguousarray(e, dtype=float))
    if schedule is None:
        kp, ki, kd = (gains[g] for g in GAINS)
    else:
        sigma = r if schedule.signal == "reference" else y
        kp, ki, kd = (interpolate(schedule.breakpoints, [gains[parameter_name(g, i)] for i in
                                                         range(schedule.size)], sigma)
                      for g in GAINS)
        # bumpless: the integral rule integrates ki*e, and carries ki
        integ = run_stencils(table, np.ascontiguousarray(ki * e, dtype=float))[0]
        ki = 1.0
    if c != 1.0:  # D(c r - y); c = 0 is the derivative on the measurement
        deriv = run_stencils(table, np.ascontiguousarray(c * r - y, dtype=float))[1]
    if tf > 0:
        alpha, df = filter_coefficient(tf, s.h), 0.0
        for k in range(deriv.shape[0]):
            df = df + alpha * (deriv[k] - df)
            deriv[k] = df
    ep = e if b == 1.0 else b * r - y
    want = kp * ep + ki * integ + kd * deriv + kff * r
    keep = np.ones(want.shape, dtype=bool)
    if s.w_max is not None:
        over = np.flatnonzero(np.abs(want) >= s.w_max)
        if over.size:
            keep[over[0]:] = False
    if keep.sum() < 2:
        return
    scale = max(float(np.sqrt(np.mean(want[keep] ** 2))), 1e-12)
    miss = float(np.sqrt(np.mean((u[keep] - want[keep]) ** 2))) / scale
    if miss > COMMAND_TOL:
        g = ", ".join(f"{k} {v:.6g}" for k, v in gains.items())
        raise InputError(f"{log_path}: column u is not what trial {trial}'s gains ({g}) command "
                         f"from the logged errors: {100 * miss:.3g} % rms off (within "
                         f"{100 * COMMAND_TOL:g} % expected); is this trial {trial}'s log?")


def _dumps(obj):
    from tuner.io import dumps

    return dumps(obj)


def status(config_path: str | os.PathLike[str] | None,
           folder: str | os.PathLike[str]) -> StudyStatus:
    """Trials done, handed out and rejected, the best so far and the safe region's size.

    Parameters
    ----------
    config_path : str, Path or None
        If given, it must be the folder's config.
    folder : str or Path

    Returns
    -------
    StudyStatus
    """
    import optuna

    from tuner.engines.optuna_engine import quiet_optuna

    study = _open(config_path, folder, create=False)
    with quiet_optuna():
        opt = _optuna_study(study, _storage(study))
        trials = opt.get_trials(deepcopy=False)
    state = optuna.trial.TrialState
    done = [tr for tr in trials if tr.state == state.COMPLETE]
    pending = [tr for tr in trials if tr.state == state.RUNNING and "handed_out" in tr.user_attrs]
    unsafe = [tr for tr in trials if tr.state == state.FAIL and tr.user_attrs.get("unsafe")]
    best = None
    if done:
        b = min(done, key=lambda tr: tr.value)
        best = {"trial": b.number, "gains": b.user_attrs.get("gains"), "cost": b.value}
    fraction = se = None
    n = 0
    if study.cfg.safety is not None:
        n = study.cfg.safety.samples
        rng = np.random.default_rng(study.cfg.seed)
        o = study.objective
        ok = _safe(study, rng.uniform(o.lower, o.upper, size=(n, o.dimension)))
        fraction = float(np.mean(ok))
        se = float(np.sqrt(fraction * (1.0 - fraction) / n))
    return StudyStatus(done=len(done), pending=len(pending), unsafe=len(unsafe), best=best,
                       safe_fraction=fraction, safe_fraction_se=se, samples=n)
