"""Run one study config: reference gains, every engine, and the output folder.

The output folder holds ``results.json``, ``trajectories.csv``, PNG figures and
``report.md``. It is marked ``INCOMPLETE`` from the moment it is created until
the last file is written, so an interrupted or failed run never leaves a
folder that looks finished. Every file is written atomically.
"""

import hashlib
import os
import platform
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from importlib import metadata
from pathlib import Path
from types import ModuleType
from typing import cast

import numpy as np

from tuner import __version__
from tuner._optuna_files import OPTUNA_FILES
from tuner.config import StudyConfig, load_config
from tuner.defaults import GAINS
from tuner.errors import InputError, interrupted
from tuner.interrupts import reraised_sigint
from tuner.io import default_out_dir, output_folder, write_csv, write_json
from tuner.objective import Objective, Scenario
from tuner.result import FAILED, TuneResult
from tuner.settings import SimulationSettings

__all__ = ["OPTUNA_FILES", "EngineEntry", "StudyOutcome", "build_objective", "load_study_script",
           "prepare_study", "run_config", "run_study", "validate_any", "versions"]

_PACKAGES = ("numpy", "scipy", "numba", "optuna", "casadi", "cvxpy", "matplotlib", "pydantic",
             "PyYAML", "rich")


@dataclass(frozen=True)
class EngineEntry:
    """One entry of a study's ``engines``: the engine, its label and its config model."""

    name: str
    label: str
    model: object


@dataclass(frozen=True)
class StudyOutcome:
    """What a study produced: its folder and the parsed results."""

    out_dir: Path
    results: dict


def build_objective(cfg: StudyConfig, settings: Mapping[str, SimulationSettings]) -> Objective:
    """The :class:`~tuner.objective.Objective` a validated config describes."""
    scenarios = [Scenario(sc.name, settings[sc.name], sc.weight, sc.operating_point)
                 for sc in cfg.scenarios]
    return cfg.objective.to_objective(scenarios, bounds=cfg.box(settings).bounds,
                                      fixed=cfg.fixed.as_dict(), tune=cfg.tune,
                                      schedule=None if cfg.schedule is None
                                      else cfg.schedule.to_schedule())


def _reference(cfg):
    """The study's reference gains and their label (the config's, or its plant's design)."""
    box = cfg.box(cfg.scenario_settings())
    return box.reference, box.label


def _engine(entry, cfg, out_dir, resume, workers):
    """The engine of one entry, with what a run supplies (optuna: storage in the folder)."""
    runtime = {}
    if entry.name == "optuna":
        storage = entry.model.storage
        files = {kind: out_dir / file for kind, file in OPTUNA_FILES.items()}
        old_default = files["sqlite"].exists() and not files["journal"].exists()
        if resume and storage == "journal" and old_default:
            # a run from when sqlite was the default: resuming must not start a new study
            raise InputError(f"{out_dir}: its optuna trials are in {OPTUNA_FILES['sqlite']}; set "
                             f"storage: sqlite for the optuna engine to resume them")
        if storage == "sqlite":
            storage = f"sqlite:///{files['sqlite'].resolve()}"
        elif storage == "journal":
            storage = f"journal:{files['journal'].resolve()}"
        runtime = dict(storage=storage, study_name=_study_name(entry, cfg), resume=resume,
                       workers=workers)
    return entry.model.to_engine(seed=cfg.seed, start=_reference(cfg)[0], **runtime)


def _study_name(entry, cfg):
    """The optuna study's name in its storage: the study's name, and the entry's label
    when the study has several optuna entries (they share optuna.db otherwise)."""
    several = sum(e.name == "optuna" for e in cfg.engines) > 1
    return f"{cfg.name}: {entry.label}" if several else cfg.name


def provenance(cfg, path):
    """What a results file records about where it came from.

    Returns ``{"config", "config_file", "config_sha256", "versions"}``: the
    validated config, its file, the hash of the file's bytes and the versions
    of tuner, Python and the packages.
    """
    return {
        "config": cfg.model_dump(),
        "config_file": str(path),
        "config_sha256": hashlib.sha256(Path(path).read_bytes()).hexdigest(),
        "versions": versions(),
    }


def versions() -> dict[str, str | None]:
    """tuner, Python and package versions, for results files."""
    out: dict[str, str | None] = {"tuner": __version__, "python": sys.version.split()[0],
                                  "platform": platform.platform()}
    for pkg in _PACKAGES:
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def _failed(entry, exc, seed, settings, wall_time_s):
    return TuneResult(engine=entry.name, label=entry.label, gains={}, cost=float("nan"),
                      metrics={}, stable=False, evaluations=0, wall_time_s=wall_time_s,
                      settings=settings, seed=seed, status=FAILED,
                      message=f"{type(exc).__name__}: {exc}")


def prepare_study(path: str | os.PathLike[str], out_dir: str | os.PathLike[str] | None = None,
                  workers: int = 1) -> tuple[StudyConfig, Objective, list[EngineEntry]]:
    """Validate a config completely, engines included, without writing anything.

    Returns
    -------
    tuple
        ``(config, objective, [EngineEntry, ...])``.
    """
    cfg, settings = load_config(path)
    try:
        objective = build_objective(cfg, settings)
    except (TypeError, ValueError) as exc:
        msg = str(exc)
        # the Objective names its own arguments; in a config they sit under objective.
        if msg.startswith(("weights", "aggregate", "effort_weight", "saturation_weight",
                           "constraints", "uncertainty", "target")):
            msg = f"objective.{msg}"
        raise InputError(f"{path}: {msg}") from None
    engines = []
    for i, (model, label) in enumerate(zip(cfg.engines, cfg.engine_labels())):
        entry = EngineEntry(name=model.name, label=label, model=model)
        try:
            _engine(entry, cfg, Path(out_dir or "."), False, workers)
        except (TypeError, ValueError) as exc:
            raise InputError(f"{path}: engines[{i}]: {exc}") from None
        engines.append(entry)
    return cfg, objective, engines


def validate_any(path: str | os.PathLike[str]) -> str:
    """Validate a tuning, map or script-study config without writing anything.

    Returns a one-line summary; raises :class:`~tuner.errors.InputError` on bad input.
    """
    from tuner.config import load_map_config, load_yaml

    data = load_yaml(path)
    kind = data.get("study", "tuning")
    if kind == "hardware":
        from tuner.config import load_hardware_config

        cfg, _ = load_hardware_config(path)
        return f"ok (hardware study {cfg.name!r}: tuner ask / tuner tell)"
    if kind != "tuning":
        load_study_script(path, kind).load(path)  # each study's own schema
        return f"ok (study {kind!r}, run by tuner.studies.{kind})"
    if "maps" in data and "engines" not in data:
        cfg, _ = load_map_config(path)
        return f"ok (map config; maps: {', '.join(m.name for m in cfg.maps)})"
    cfg, objective, engines = prepare_study(path)
    names = ", ".join(sc.name for sc in objective.scenarios)
    text = (f"ok ({len(objective.scenarios)} scenario(s): {names}; "
            f"engines: {', '.join(e.label for e in engines)})")
    robot = _robot_defaults(cfg, objective)
    if robot:
        text += "; defaults of the paper's robot applied to this plant: " + "; ".join(robot)
    derived = cfg.box(cfg.scenario_settings()).defaults
    if derived:
        text += "; derived: " + "; ".join(f"{k} {v}" for k, v in derived.items())
    return text


def _robot_defaults(cfg, objective):
    """The defaults a config takes from the paper's robot although its plant is another:
    the paper's h and horizon, and the paper's criteria as weights."""
    out = []
    given = {k for k, v in cfg.simulation.model_dump().items() if v is not None}
    for sc, model in zip(objective.scenarios, cfg.scenarios):
        mine = given | {k for k, v in model.settings.model_dump().items() if v is not None}
        for name, value in sc.settings.paper_defaults(mine).items():
            text = f"{name} = {value:g} s (scenario {sc.name})"
            if text not in out:
                out.append(text)
    if "weights" not in cfg.objective.model_fields_set and not all(
            sc.settings.is_robot for sc in objective.scenarios):
        out.append("objective.weights: the paper's criteria (overshoot 1/%, settling time 1/s, "
                   "steady-state error 100 per unit of output)")
    return out


def run_config(path: str | os.PathLike[str], out_dir: str | os.PathLike[str] | None = None, *,
               resume: bool = False, workers: int = 1, force: bool = False,
               progress: Callable[..., None] | None = None) -> StudyOutcome:
    """Run any study config: tuning studies here, other kinds by their study module.

    A config whose ``study`` key names something other than ``"tuning"`` is run
    by the module :data:`tuner.studies.STUDIES` names for it, whose ``run(path,
    out_dir, *, resume, workers, force, progress)`` returns a :class:`StudyOutcome`.
    """
    from tuner.yaml_io import load_yaml

    kind = load_yaml(path).get("study", "tuning")
    if kind == "hardware":
        raise InputError(f"{path}: a hardware study runs on the robot: `tuner ask {path} --study "
                         "DIR` for gains, `tuner tell --study DIR --trial N LOG.csv` for results")
    if kind == "tuning":
        return run_study(path, out_dir, resume=resume, workers=workers, force=force,
                         progress=progress)
    module = load_study_script(path, kind)
    return module.run(path, out_dir, resume=resume, workers=workers, force=force, progress=progress)


def load_study_script(path: str | os.PathLike[str], kind: str) -> ModuleType:
    """The :mod:`tuner.studies` module that runs a config whose ``study:`` is ``kind``."""
    from tuner.studies import get_study

    try:
        return get_study(kind)
    except KeyError as exc:
        raise InputError(f"{path}: study: {exc.args[0]}") from None


def run_study(path: str | os.PathLike[str], out_dir: str | os.PathLike[str] | None = None, *,
              resume: bool = False, workers: int = 1, force: bool = False,
              progress: Callable[..., None] | None = None) -> StudyOutcome:
    """Run the study in config file ``path``.

    Parameters
    ----------
    path : str or Path
        YAML config.
    out_dir : str or Path, optional
        Output folder; default ``runs/<name>-<timestamp>/`` (never reused).
    resume : bool
        Continue an interrupted run in ``out_dir`` (optuna studies resume from
        their storage; other engines run again).
    workers : int
        Processes for engines that can share work (optuna).
    force : bool
        Allow writing into an existing, non-empty ``out_dir``.
    progress : callable, optional
        ``progress(label, evaluations, best_cost)``, called while engines run
        (``label`` names the engine entry).

    Returns
    -------
    StudyOutcome
    """
    cfg, objective, engines = prepare_study(path, out_dir, workers=workers)
    if resume and out_dir is None and cfg.output.dir is None:
        raise InputError("--resume needs --out DIR naming the interrupted run's folder")
    # --out, else the config's output.dir, else a new runs/<name>-<timestamp>/ (load_config
    # names every config: after its file unless the config names itself)
    given = out_dir if out_dir is not None else cfg.output.dir
    out = Path(given) if given is not None else default_out_dir(cast(str, cfg.name))
    if resume:
        _check_stored(engines, out)
    with output_folder(out, force=force, resume=resume):
        doc = _run_engines(path, cfg, objective, engines, out, resume, workers, progress)
    return StudyOutcome(out_dir=out, results=doc)


def _check_stored(engines, out):
    """Refuse a resumed folder whose optuna files are damaged, before anything runs."""
    from tuner._optuna_files import check_optuna_file

    for entry in engines:
        if entry.name == "optuna" and entry.model.storage in OPTUNA_FILES:
            check_optuna_file(out / OPTUNA_FILES[entry.model.storage])


def _run_engines(path, cfg, objective, engines, out, resume, workers, progress):
    ref_gains, ref_label = _reference(cfg)
    ref_z = objective.free_vector(ref_gains)
    ref_eval = objective.evaluate(np.atleast_2d(ref_z))
    reference = {"label": ref_label, "gains": ref_gains,
                 "cost": float(ref_eval.cost[0]), "stable": bool(ref_eval.stable[0]),
                 "metrics": {k: m.to_dict() for k, m in objective.metrics_of(ref_gains).items()}}

    results = []
    for entry in engines:
        engine = _engine(entry, cfg, out, resume, workers)
        callback = None if progress is None else (lambda e, c, _n=entry.label: progress(_n, e, c))
        t0 = time.perf_counter()
        try:
            with reraised_sigint():  # a Ctrl-C an engine's library swallowed stops the run
                res = replace(engine.tune(objective, progress=callback), label=entry.label)
        except KeyboardInterrupt:
            raise
        except Exception as exc:  # noqa: BLE001 - one engine failing must not sink the others
            if interrupted(exc):
                raise KeyboardInterrupt from exc
            res = _failed(entry, exc, engine.seed, engine.settings(),
                          time.perf_counter() - t0)
        results.append(res)
        if progress is not None:
            progress(entry.label, res.evaluations, res.cost, done=True)

    doc = {
        **provenance(cfg, path),
        # keyed by label: entries of one engine kind would otherwise overwrite each other
        "seeds": {"study": cfg.seed, **{r.label: r.seed for r in results}},
        "objective": objective.describe(),
        "reference": reference,
        "engines": [r.to_dict() for r in results],
    }
    from tuner.report import conclusions, write_report

    doc["conclusions"] = conclusions(doc)
    if cfg.output.trajectories or cfg.output.plots:
        runs = _runs(objective, reference, results)  # simulated once, for the CSV and the plots
        if cfg.output.trajectories:
            _write_trajectories(out / "trajectories.csv", runs, force=True)
        if cfg.output.plots:
            _write_plots(out, objective, runs, results)
    write_report(out / "report.md", doc, force=True)
    write_json(out / "results.json", doc, force=True)
    return doc


@dataclass(frozen=True)
class _Run:
    """One simulated gain triple in one scenario, for trajectories.csv and the plots."""

    column: str  # its column in trajectories.csv
    label: str  # its name in the legends
    scenario: str
    result: object  # SimulationResult


def _runs(objective, reference, results):
    """The reference gains' and every engine's runs, in every scenario."""
    # the reference gains' column is named by the config key ("reference")
    sources = [("reference", reference["label"], reference["gains"])] + [
        (r.label, r.label, r.gains) for r in results if r.gains]
    return [_Run(column, label, sc.name, objective.simulate_scenario(g, sc))
            for sc in objective.scenarios for column, label, g in sources]


def _write_trajectories(path, runs, force):
    length = max(run.result.t.shape[0] for run in runs)

    def pad(a):
        out = np.full(length, np.nan)
        out[:a.shape[0]] = a
        return out

    columns = {}
    for run in runs:
        sc, res = run.scenario, run.result
        if f"{sc}.t" not in columns:
            columns[f"{sc}.t"] = pad(res.t)
            columns[f"{sc}.setpoint"] = pad(res.ref)
        # x under its own prefix: "step.x.reference" cannot be read as a set-point
        columns[f"{sc}.x.{run.column}"] = pad(res.x)
    write_csv(path, columns, force=force)


def _write_plots(out, objective, runs, results):
    from tuner.plots import plot_convergence, plot_pareto, plot_responses
    from tuner.report import gain_text

    for i, sc in enumerate(objective.scenarios):
        mine = [run for run in runs if run.scenario == sc.name]
        fname = "step.png" if i == 0 else f"{sc.name}.png"
        labels = [f"{run.label}: " + " ".join(f"{g}={gain_text(run.result.gains, g, 3)}"
                                              for g in GAINS) for run in mine]
        plot_responses([run.result for run in mine], labels, out / fname,
                       title=f"scenario {sc.name}", force=True, mark=False)
    plot_convergence(results, out / "convergence.png", force=True)
    multi = [r for r in results if "pareto" in r.extra]
    if multi:
        plot_pareto(multi, out / "pareto.png", force=True)
