"""The ``tuner`` command: argument parsing and exit codes only.

Exit status: 0 success; 2 bad input (one line on stderr, no traceback);
1 internal error (traceback only with ``--debug``); 130 interrupted.
"""

import argparse
import math
import sys
import traceback
import warnings
from collections.abc import Callable, Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

from tuner.defaults import GAINS, PAPER_GAINS
from tuner.errors import InputError, interrupted

__all__ = ["main", "script_main"]

_EXIT_OK, _EXIT_INTERNAL, _EXIT_INPUT, _EXIT_INTERRUPT = 0, 1, 2, 130


class _Parser(argparse.ArgumentParser):
    """argparse that reports bad arguments as one line, exit status 2."""

    def error(self, message):
        raise InputError(f"{self.prog}: {message}")


def _finite_float(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite (got {text!r})")
    return value


#: Settings with no option: a gain schedule's gains are tables, which --kp/--ki/--kd
#: cannot give (a study config or a results file carries a schedule).
_CONFIG_ONLY = ("schedule_signal", "schedule_breakpoints")


def _add_settings_options(parser):
    """One option per field of SimulationSettings (``--dt-kin`` for ``dt_kin``)."""
    from tuner.settings import DEPRECATED_SETTINGS, PLANT_DEFAULTS, SimulationSettings

    group = parser.add_argument_group("simulation settings (defaults: the paper's loop)")
    for f in fields(SimulationSettings):
        flag = "--" + f.name.replace("_", "-")
        default = f.default
        if isinstance(default, bool) or f.name in _CONFIG_ONLY:
            continue
        if f.name == "plant":
            group.add_argument(flag, dest=f.name, default=None, metavar="PLANT.yaml",
                               help="a YAML file holding one plant mapping (docs/plants.md); "
                                    "default: the paper's robot")
            continue
        annotation = str(f.type)
        if "int" in annotation and "float" not in annotation:
            kind = int
        elif "str" in annotation:
            kind = str
        else:
            kind = _finite_float
        text = f"default {default!r}"
        if f.name in PLANT_DEFAULTS:
            paper, other = PLANT_DEFAULTS[f.name]
            text = f"default {paper!r} for the paper's robot, {other!r} for another plant"
        group.add_argument(flag, dest=f.name, type=kind, default=None, metavar=f.name.upper(),
                           help=text)
    for old in DEPRECATED_SETTINGS:
        group.add_argument("--" + old.replace("_", "-"), dest="_deprecated_" + old, default=None,
                           help=argparse.SUPPRESS)


def _settings_from_args(args, implied=None):
    """The simulation settings given as options; ``implied`` holds settings the command
    sets itself (a relay run's ``h`` and ``dt_kin``), used to check the ``--plant`` file."""
    from tuner.settings import DEPRECATED_SETTINGS, SimulationSettings

    out = {f.name: getattr(args, f.name) for f in fields(SimulationSettings)
           if getattr(args, f.name, None) is not None}
    for old, new in DEPRECATED_SETTINGS.items():
        value = getattr(args, "_deprecated_" + old, None)
        if value is None:
            continue
        old_flag, new_flag = ("--" + n.replace("_", "-") for n in (old, new))
        if new in out:
            raise InputError(f"{old_flag}: deprecated name of {new_flag}, which is also given; "
                             f"keep only {new_flag}")
        warnings.warn(f"{old_flag} is deprecated; use {new_flag}", FutureWarning, stacklevel=2)
        out[new] = value
    if "plant" in out:
        out["plant"] = _read_plant(out["plant"], {**(implied or {}), **out})
    return out


def _read_plant(path, given=None):
    """The plant mapping of a ``--plant`` file, as a :class:`~tuner.plant.Plant`; with the
    simulation settings ``given``, checked against their plant step too (its delay and
    sample time)."""
    from tuner.yaml_io import load_yaml
    from tuner.loop import check_order
    from tuner.plant import Plant, PlantError
    from tuner.settings import make_settings

    data = load_yaml(path)
    try:
        plant = Plant.from_config(data)
        check_order(plant.order)
        if given is None:
            return plant
        try:
            dt_kin = make_settings(**{**given, "plant": None}).dt_kin
        except (TypeError, ValueError):
            return plant  # another setting is bad: its own error comes when it is used
        plant.discretize(dt_kin)
    except PlantError as exc:
        raise InputError(f"--plant {path}: {exc}") from None
    return plant


def _check_outputs(args):
    """Every output of ``tuner simulate`` checked before the run, so that a bad one
    leaves nothing written."""
    from tuner.io import check_output, figure_format

    if args.plot:
        figure_format(args.plot, option="--plot")
    outputs = {flag: check_output(value, force=args.force, option=flag)
               for flag, value in (("--csv", args.csv), ("--plot", args.plot)) if value is not None}
    if len(outputs) == 2 and outputs["--csv"].resolve() == outputs["--plot"].resolve():
        raise InputError(f"--plot {args.plot}: the same file as --csv")


def _cmd_simulate(args):
    from rich.console import Console
    from rich.table import Table

    from tuner.settings import START_NOTES

    from tuner.io import dumps, write_csv
    from tuner.plots import plot_response
    from tuner.simulator import simulate

    if args.relay is not None:
        return _simulate_relay(args)
    _check_outputs(args)
    for gain in GAINS:
        if getattr(args, gain) is None:
            setattr(args, gain, PAPER_GAINS[gain])
    try:
        res = simulate(args.kp, args.ki, args.kd, **_settings_from_args(args))
    except (TypeError, ValueError) as exc:
        raise InputError(str(exc)) from None
    # write files only after the run succeeded, each atomically
    if args.csv is not None:
        write_csv(args.csv, {"t": res.t, "x": res.x, "e": res.e, "w": res.w}, force=args.force,
                  option="--csv")
    if args.plot is not None:
        plot_response(res, args.plot, force=args.force, option="--plot")
    metrics = res.metrics.to_dict()
    if args.json:
        print(dumps({**metrics, "gains": res.gains, "start": res.settings.start}))
        return
    table = Table(title=f"kp={args.kp:g}  ki={args.ki:g}  kd={args.kd:g}",
                  caption=START_NOTES[res.settings.start])
    table.add_column("metric")
    table.add_column("value", justify="right")
    robot = res.settings.is_robot
    units = {"overshoot": "%", "peak_time": "s", "settling_time": "s", "rise_time": "s",
             "steady_state_error": "m" if robot else "", "peak_w": "rad/s" if robot else ""}
    for key, value in metrics.items():
        if value is None:
            text = "not reached"
        elif isinstance(value, bool):
            text = "yes" if value else "no"
        else:
            text = f"{value:.6g} {units.get(key, '')}".strip()
        table.add_row(key, text)
    Console().print(table)


def _simulate_relay(args):
    """``tuner simulate --relay RELAY.yaml``: the relay experiment on the plant, as a log."""
    from tuner.io import dumps, write_csv
    from tuner.plots import plot_relay_run
    from tuner.relay_experiment import load_relay, simulate_relay

    given = [f"--{g}" for g in GAINS if getattr(args, g) is not None]
    given += [flag for flag, name in (("--h", "h"), ("--horizon", "horizon"))
              if getattr(args, name) is not None]
    if given:
        raise InputError(f"{given[0]}: not an option of a relay run (the relay experiment "
                         f"{args.relay} gives the step h and max_duration)")
    plan = load_relay(args.relay)
    _check_outputs(args)
    settings = _settings_from_args(args, {"h": plan.h, "horizon": plan.max_duration,
                                          "dt_kin": plan.h})
    try:
        run = simulate_relay(plan, **settings)
    except (TypeError, ValueError) as exc:
        raise InputError(str(exc)) from None
    if args.csv is not None:
        write_csv(args.csv, run.columns(), force=args.force, option="--csv")
    if args.plot is not None:
        plot_relay_run(run, args.plot, force=args.force, option="--plot")
    doc = {"samples": len(run.t), "duration": float(run.t[-1]), "stop": run.stop,
           "y_min": float(run.y.min()), "y_max": float(run.y.max())}
    if args.json:
        print(dumps(doc))
        return
    print(f"relay run: {doc['samples']} samples over {doc['duration']:g} s, stopped: {run.stop}; "
          f"y in [{doc['y_min']:.6g}, {doc['y_max']:.6g}]")


def _progress_reporter(args):
    """A rich progress display for long commands, or None (quiet / not a terminal)."""
    if args.quiet or not (args.progress or sys.stdout.isatty()):
        return None, None
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(TextColumn("{task.description:<12}"), BarColumn(),
                   TextColumn("{task.fields[evals]:>6} evals"),
                   TextColumn("best {task.fields[best]}"), TimeElapsedColumn())
    tasks = {}

    def report(label, evaluations, best, done=False):
        if label not in tasks:
            tasks[label] = bar.add_task(label, total=None, evals=0, best="—")
        text = f"{best:.5g}" if best == best else "—"
        bar.update(tasks[label], evals=evaluations, best=text)
        if done:
            bar.update(tasks[label], total=1, completed=1)

    return bar, report


def _cmd_run(args):
    from rich.console import Console

    from tuner.study import run_config

    bar, report = _progress_reporter(args)
    if bar is None:
        outcome = run_config(args.config, args.out, resume=args.resume, workers=args.workers,
                             force=args.force)
    else:
        with bar:
            outcome = run_config(args.config, args.out, resume=args.resume, workers=args.workers,
                                 force=args.force, progress=report)
    if not args.quiet:
        console = Console()
        console.print(f"results in {outcome.out_dir}/")
        for line in outcome.results["conclusions"]:
            console.print(f"- {line}", highlight=False)


def _bound(text):
    """``kp=0:5`` -> ``("kp", (0.0, 5.0))`` (an argparse type)."""
    name, sep, rng = text.partition("=")
    lo, sep2, hi = rng.partition(":")
    if not sep or not sep2 or name not in GAINS + ("tf",):
        raise argparse.ArgumentTypeError(f"expected GAIN=LOW:HIGH with GAIN one of kp, ki, kd, tf "
                                         f"(got {text!r})")
    low, high = _finite_float(lo), _finite_float(hi)
    if not low < high:
        raise argparse.ArgumentTypeError(f"empty range {low:g}:{high:g} (need LOW < HIGH)")
    return name, (low, high)


def _cmd_tune(args):
    from rich.console import Console
    from rich.table import Table

    from tuner.design import tune
    from tuner.io import check_output, dumps, output_folder, write_json

    plant = _read_plant(args.plant)
    bounds = dict(args.bound or [])
    if len(bounds) != len(args.bound or []):
        raise InputError("--bound: each gain at most once")
    if args.out is not None:
        check_output(args.out, force=args.force, option="--out")
    ms = None if args.no_ms else args.ms
    bar, report = _progress_reporter(args)
    progress = None if report is None else (lambda e, c: report("tune", e, c))
    kwargs = dict(h=args.h, ms=ms, pm=args.pm, gm=args.gm, mks=args.mks, objective=args.objective,
                  overshoot=args.overshoot, engine=args.engine, integral=args.integral,
                  derivative=args.derivative, bounds=bounds or None, horizon=args.horizon,
                  seed=args.seed, progress=progress)
    try:
        if bar is None:
            design = tune(plant, args.structure, **kwargs)
        else:
            with bar:
                design = tune(plant, args.structure, **kwargs)
    except InputError:
        raise
    except (TypeError, ValueError) as exc:
        raise InputError(str(exc)) from None
    doc = design.to_dict()
    if args.out is not None:
        from tuner.plots import plot_design

        with output_folder(args.out, force=args.force) as folder:
            write_json(folder / "design.json", doc, force=True)
            plot_design(design, folder / "design.png", force=True)
    if args.json:
        print(dumps(doc))
        return
    g = design.gains
    table = Table(title=f"{design.structure} for {args.plant}: "
                        + "  ".join(f"{k}={v:.6g}" for k, v in g.items()))
    table.add_column("")
    table.add_column("value", justify="right")
    bound = {k: " (<= {max:g})".format(**v) if "max" in v else " (>= {min:g})".format(**v)
             for k, v in design.constraints.items()}
    rows = (("IAE (" + design.criterion + ")", f"{design.iae:.6g}"),
            ("Ms", f"{design.ms:.5g}{bound.get('ms', '')}"), ("Mt", f"{design.mt:.5g}"),
            ("gain margin", f"{design.gain_margin:.5g}{bound.get('gain_margin', '')}"),
            ("phase margin", f"{design.phase_margin:.4g} deg{bound.get('phase_margin', '')}"),
            ("crossover", f"{design.crossover_frequency:.5g} rad/s"),
            ("settling (2 %)", "never" if design.settling_time is None
             else f"{design.settling_time:.4g} s"),
            ("stable / feasible", f"{'yes' if design.stable else 'NO'} / "
                                  f"{'yes' if design.feasible else 'NO'}"),
            ("engine", f"{design.engine}: {design.status}"),
            ("Ku, Tu", f"{design.derived['ku']:.5g}, {design.derived['tu']:.5g} s"),
            ("bounds", ", ".join(f"{k} {a:g}..{b:.4g}" for k, (a, b) in design.bounds.items())),
            ("h, horizon", f"{design.h:g} s, {design.horizon:g} s"
                           + ("" if design.settled else " (not settled)")),
            ("time", f"{design.wall_time_s:.2f} s"))
    sp = design.derived.get("setpoint")
    if sp is not None:  # a 2-DOF design's second stage: the set-point weights
        rows += (("set-point step (weights)", f"IAE {sp['iae']:.5g}, overshoot "
                  f"{sp['overshoot']:.3g} % (b = c = 1: IAE {sp['one_dof_iae']:.5g}, "
                  f"{sp['one_dof_overshoot']:.3g} %); {sp['engine']}: {sp['status']}"),)
    for name, value in rows:
        table.add_row(name, value)
    for name in ("amigo", "simc"):
        d = design.derived.get(name)
        if isinstance(d, dict):
            table.add_row(name.upper(), ", ".join(f"{k} {v:.4g}" for k, v in d.items()))
    console = Console()
    console.print(table)
    if design.status != "ok":
        console.print(f"note: {design.message}", highlight=False)
    if args.out is not None:
        console.print(f"results in {args.out}/", highlight=False)


def _cmd_app(args):
    from tuner.app import serve

    def ready(url):
        print(f"tuner app: {url} (Ctrl-C stops it)", flush=True)

    try:
        serve(args.config, args.plant, args.h, host=args.host, port=args.port, ready=ready)
    except KeyboardInterrupt:  # before the loop runs (the loop stops itself on Ctrl-C)
        pass
    print("tuner app: stopped", flush=True)


def _cmd_validate(args):
    from tuner.study import validate_any

    print(f"{args.config}: {validate_any(args.config)}")


def _cmd_map(args):
    from tuner.maps import run_maps

    bar, report = _progress_reporter(args)
    if bar is None:
        out, summary = run_maps(args.config, args.out, overlay=args.overlay, force=args.force)
    else:
        with bar:
            out, summary = run_maps(args.config, args.out, overlay=args.overlay, force=args.force,
                                    progress=lambda name, i, n: report(name, i, float("nan"), True))
    if not args.quiet:
        for m in summary:
            print(f"{m['name']}: stable fraction {m['stable_fraction']:.4f} ({m['seconds']:.2f} s)")
        print(f"maps in {out}/")


#: The rows of `tuner margins`: (label, key of Margins.to_dict, unit).
_MARGIN_ROWS = (("gain margin", "gain_margin", ""),
                ("  phase crossover", "phase_crossover_frequency", " rad/s"),
                ("phase margin", "phase_margin", " deg"),
                ("  gain crossover", "crossover_frequency", " rad/s"), ("Ms", "ms", ""),
                ("  at", "ms_frequency", " rad/s"), ("Mt", "mt", ""))
_MARGIN_NAMES = {"exact_gain_margin": "exact gain margin", "ms_frequency": "frequency of Ms",
                 **{key: label.strip() for label, key, _ in _MARGIN_ROWS if key != "ms_frequency"}}


_KAPPA_MAX = 1e4  # tuner.stability.gain_margin's default
_BEYOND = f"stable for every factor up to {_KAPPA_MAX:g} on the gains"


def _margins_doc(args, s, rho, exact, freq):
    """The margins of one loop as `tuner margins` reports them: only what is defined, and
    under ``undefined`` why each other metric is not."""
    from tuner.frequency import LTI_RULES

    keys = [key for _, key, _ in _MARGIN_ROWS]
    undefined = {}
    if not rho < 1.0:
        why = (f"the closed loop is unstable, spectral radius {rho:.8g} >= 1: margins and peak "
               "sensitivities measure how far a stable loop is from instability")
        undefined = dict.fromkeys(["exact_gain_margin"] + keys, why)
        exact, freq = None, None
    elif freq is None:
        undefined = dict.fromkeys(keys, (
            f"the {s.integral!r} rule alternates with period 2: the loop has no transfer "
            f"function, so only the exact gain margin is defined; time-invariant rules: "
            f"{', '.join(LTI_RULES)}"))
    else:
        if freq["gain_margin"] is None or freq["phase_crossover_frequency"] is None:
            undefined["gain_margin"] = undefined["phase_crossover_frequency"] = (
                "no phase crossover of L (at -180 deg) with |L| < 1")
        if freq["phase_margin"] is None or freq["crossover_frequency"] is None:
            undefined["phase_margin"] = undefined["crossover_frequency"] = "|L| never crosses 1"
        freq = {k: v for k, v in freq.items() if k not in undefined}
    if exact == float("inf"):
        exact = None
        undefined["exact_gain_margin"] = _BEYOND
    by_reason = {}  # the table shows a margin beyond the search as "> 1e4"
    for key, why in undefined.items():
        if why != _BEYOND:
            by_reason.setdefault(why, []).append(key)
    note = "\n".join(f"undefined: {', '.join(_MARGIN_NAMES[k] for k in names)} ({why})"
                      for why, names in by_reason.items()) or None
    return {"gains": {"kp": args.kp, "ki": args.ki, "kd": args.kd},
            "spectral_radius": rho, "stable": bool(rho < 1.0), "exact_gain_margin": exact,
            "frequency": freq, "undefined": undefined, "note": note}


def _cmd_margins(args):
    from rich.console import Console
    from rich.table import Table

    from tuner.frequency import LTI_RULES, margins
    from tuner.io import dumps
    from tuner.settings import make_settings
    from tuner.stability import gain_margin, spectral_radius

    try:
        s = make_settings(**_settings_from_args(args))
        lin = make_settings(s, w_max=None, accel_max=None)
        rho = spectral_radius(args.kp, args.ki, args.kd, settings=lin)
        exact = freq = None
        if rho < 1.0:
            exact = gain_margin(args.kp, args.ki, args.kd, kappa_max=_KAPPA_MAX, settings=lin)
            freq = margins(args.kp, args.ki, args.kd, settings=lin).to_dict() \
                if s.integral in LTI_RULES else None
    except (TypeError, ValueError) as exc:
        raise InputError(str(exc)) from None
    doc = _margins_doc(args, s, rho, exact, freq)
    if args.json:
        print(dumps(doc))
        return
    table = Table(title=f"kp={args.kp:g}  ki={args.ki:g}  kd={args.kd:g}")
    table.add_column("metric")
    table.add_column("value", justify="right")
    table.add_row("spectral radius", f"{rho:.8g} ({'stable' if rho < 1 else 'unstable'})")
    if doc["exact_gain_margin"] is not None:
        table.add_row("exact gain margin (lifted)", f"{doc['exact_gain_margin']:.8g}")
    elif doc["undefined"].get("exact_gain_margin") == _BEYOND:
        table.add_row("exact gain margin (lifted)", f"> {_KAPPA_MAX:g} (largest factor searched)")
    for label, key, unit in _MARGIN_ROWS:
        if doc["frequency"] is not None and key in doc["frequency"]:
            table.add_row(label, f"{doc['frequency'][key]:.8g}{unit}")
    Console().print(table)
    if doc["note"]:
        print(doc["note"])


def _cmd_boundary(args):
    from tuner.io import dumps
    from tuner.stability import boundary

    fixed = {g: getattr(args, g) for g in ("kp", "ki", "kd") if g != args.axis}
    missing = [g for g, v in fixed.items() if v is None]
    if missing:
        raise InputError(f"boundary along {args.axis} needs --{' and --'.join(missing)}")
    if getattr(args, args.axis) is not None:
        raise InputError(f"--{args.axis}: is the axis being searched (--axis {args.axis})")
    try:
        b = boundary(args.axis, args.lo, args.hi, **fixed, **_settings_from_args(args))
    except (TypeError, ValueError) as exc:
        raise InputError(str(exc)) from None
    d = b.to_dict()
    if args.json:
        print(dumps(d))
        return
    if not b.crossings:
        print(f"no stability crossing along {args.axis} in [{b.lo:g}, {b.hi:g}]")
        return
    print(f"{args.axis} boundary at {b.crossings[0]:.10g}; all crossings: "
          f"{', '.join(f'{c:.10g}' for c in b.crossings)}")
    print(f"critical mode at {args.axis} = {b.crossings[0]:.10g}:")
    print(f"  per-step mode: {_describe_mode(b.per_step_mode)}")
    ratios = ", ".join(_complex(r) for r in b.step_ratios)
    print(f"  monodromy eigenvalue (over the {b.period}-step period): "
          f"{_complex(b.monodromy_eigenvalue)}; per-step ratios e[m+1]/e[m]: {ratios}")
    print("stable for " + ", ".join(f"[{lo:.6g}, {hi:.6g}]" for lo, hi in b.intervals))


def _complex(z):
    """``-1``, ``+0.9997+0.0232j``: real numbers without a zero imaginary part."""
    return f"{z.real:+.6g}" if z.imag == 0 else f"{z.real:+.6g}{z.imag:+.6g}j"


def _describe_mode(mode):
    if mode is None:
        return "not visible in the error (the mode lives in the integral or filter states)"
    text = f"factor {_complex(mode.factor)} per controller step"
    if mode.nyquist:
        return (f"{text} (the error changes sign at every step): {mode.frequency_hz:.6g} Hz = "
                f"{mode.frequency:.6g} rad/s, the Nyquist frequency pi/h")
    if mode.angle == 0:
        return f"{text} (no oscillation: 0 Hz)"
    return (f"{text} (modulus {mode.growth:.6g}, {mode.angle:.6g} rad per step): "
            f"{mode.frequency_hz:.6g} Hz = {mode.frequency:.6g} rad/s")


def _cmd_export(args):
    from tuner.export import FORMATS, export_text, load_results
    from tuner.io import write_text

    if not args.out.strip():
        raise InputError("--out: empty path")
    settings = _settings_from_args(args)
    if args.relay is not None:
        return _export_relay(args, settings)
    gains = {g: getattr(args, g) for g in ("kp", "ki", "kd")}
    given = [g for g, v in gains.items() if v is not None]
    if args.results is not None and _network_results(args.results):
        return _export_network(args, settings, given)
    provenance = schedule = None
    if args.results is not None:
        if given:
            raise InputError(f"--{given[0]}: give a results file or --kp/--ki/--kd, not both")
        if settings:
            flag = "--" + next(iter(settings)).replace("_", "-")
            raise InputError(f"{flag}: simulation options go with --kp/--ki/--kd; a results file "
                             "brings its scenarios' settings (choose one with --scenario-name)")
        src = load_results(args.results, engine=args.engine, scenario=args.scenario_name,
                           force=args.force)
        gains, settings, provenance = src.gains, src.settings, src.provenance
        schedule = src.schedule
    else:
        for dest, flag in (("engine", "--engine"), ("scenario_name", "--scenario-name")):
            if getattr(args, dest) is not None:
                raise InputError(f"{flag}: needs a results file (tuner export RESULTS.json ...)")
        missing = [g for g in gains if gains[g] is None]
        if missing:
            raise InputError("export needs a results file or all of --kp, --ki, --kd "
                             f"(missing --{', --'.join(missing)})")
    try:
        if provenance is None and not args.force:
            _refuse_unstable(gains, settings)
        text = export_text(args.format, gains, settings, provenance=provenance,
                           schedule=schedule)
    except InputError:
        raise
    except (TypeError, ValueError) as exc:
        raise InputError(str(exc)) from None
    write_text(args.out, text, force=args.force)
    origin = (f"{provenance.engine} in {provenance.results_file}, scenario {provenance.scenario}"
              if provenance is not None else "the given gains")
    print(f"{args.out}: {FORMATS[args.format].description} ({origin})")


def _network_results(path):
    """Whether ``path`` is a ``study: network`` results file (any doubt: no, and the
    single-loop reader says what is wrong with it)."""
    import json

    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(doc, dict) and doc.get("study") == "network"


def _export_network(args, settings, given):
    """``tuner export RESULTS.json`` of a network study: every controller and the mixing
    (tuner.export.network_c_source / network_python_source)."""
    from tuner.export import network_c_source, network_python_source
    from tuner.io import write_text
    from tuner.studies.network import EXPORT_FORMATS, load_results

    if given or settings:
        flag = f"--{given[0]}" if given else "--" + next(iter(settings)).replace("_", "-")
        raise InputError(f"{flag}: a network's results file brings its gains and settings")
    if args.engine is not None:
        raise InputError("--engine: a network study's results have one engine")
    if args.format not in EXPORT_FORMATS:
        raise InputError(f"--format {args.format}: a network exports as "
                         f"{' or '.join(EXPORT_FORMATS)} (the other formats carry one "
                         "controller)")
    net, gains, origin = load_results(args.results, scenario=args.scenario_name,
                                      force=args.force)
    render = network_c_source if args.format == "c" else network_python_source
    write_text(args.out, render(net, gains, origin=origin), force=args.force)
    print(f"{args.out}: {len(net.controllers)} controllers and their wiring, "
          f"{args.format} ({origin})")


def _export_relay(args, settings):
    """``tuner export --relay RELAY.yaml``: the relay experiment's step."""
    from tuner.export import RELAY_FORMATS, relay_text
    from tuner.io import write_text
    from tuner.relay_experiment import load_relay

    given = [f"--{g}" for g in GAINS if getattr(args, g) is not None]
    given += ["--" + name.replace("_", "-") for name in settings]
    given += [flag for flag, value in (("RESULTS.json", args.results), ("--engine", args.engine),
                                       ("--scenario-name", args.scenario_name)) if value is not None]
    if given:
        raise InputError(f"{given[0]}: not an option of a relay export (the relay experiment "
                         f"{args.relay} is the whole description)")
    if args.format not in RELAY_FORMATS:
        raise InputError(f"--format {args.format}: the relay experiment exports as "
                         f"{' or '.join(RELAY_FORMATS)}")
    text = relay_text(args.format, load_relay(args.relay))
    write_text(args.out, text, force=args.force)
    print(f"{args.out}: {RELAY_FORMATS[args.format].description} ({args.relay})")


def _refuse_unstable(gains, settings):
    """Gains given on the command line that the exact test finds unstable are not
    exported without ``--force``."""
    from tuner.settings import make_settings
    from tuner.stability import is_linear, spectral_radius

    s = make_settings(**settings)
    if not is_linear(s):
        return  # saturation or a rate limit: no exact test (the header says so)
    rho = float(spectral_radius(gains["kp"], gains["ki"], gains["kd"], settings=s))
    if rho >= 1.0:
        raise InputError(f"refusing to export unstable gains (spectral radius {rho:.6g} >= 1 on "
                         "the loop of these settings); --force exports them anyway")


class _ExportFormats:
    """The export format names, read from ``tuner.export.FORMATS`` only when argparse
    checks or lists them: the import costs ~0.3 s that other commands need not pay."""

    @staticmethod
    def _names():
        from tuner.export import FORMATS

        return tuple(FORMATS)

    def __contains__(self, name):
        return name in self._names()

    def __iter__(self):
        return iter(self._names())


def _cmd_identify(args):
    from tuner.identify import identify, write_identification
    from tuner.io import dumps
    from tuner.logs import read_log

    if args.out is not None and not args.out.strip():
        raise InputError("--out: empty path")
    log = read_log(args.log)
    validation = read_log(args.validate) if args.validate else None
    res = identify(log, args.model, validate=validation)
    if args.out:
        write_identification(res, args.out, log, validation=validation, force=args.force)
    if args.json:
        print(dumps(res.to_dict()))
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{res.model} fitted to {log.name}")
    table.add_column("parameter")
    table.add_column("value", justify="right")
    table.add_column("std. error", justify="right")
    for name, value in res.params.items():
        se = res.stderr.get(name)
        table.add_row(name, f"{value:.6g}", "fixed" if se is None else f"{se:.3g}")
    console = Console(soft_wrap=True)
    console.print(table)
    console.print(f"fit {res.fit_percent:.2f} %"
                  + ("" if res.validation_fit_percent is None
                     else f", validation fit {res.validation_fit_percent:.2f} %"), highlight=False)
    console.print(f"plant: {dumps(res.plant)}", highlight=False)
    if res.delay_samples is not None:
        console.print(f"(the plant's delay is rounded to {res.delay_samples} sample(s) of "
                      f"{res.dt:g} s; fit as rounded {res.rounded_fit_percent:.2f} %)", highlight=False)
    if args.out:
        console.print(f"results in {args.out}/", highlight=False)


def _cmd_relay(args):
    from tuner.io import dumps
    from tuner.logs import read_log
    from tuner.relay import analyze_relay, write_relay
    from tuner.relay_experiment import load_relay

    if args.out is not None and not args.out.strip():
        raise InputError("--out: empty path")
    plan = load_relay(args.relay) if args.relay else None
    log = read_log(args.log)
    controller = {name: getattr(args, name) for name in ("integral", "derivative",
                                                          "derivative_filter")
                  if getattr(args, name) is not None}
    res = analyze_relay(log, plan, steady_cycles=args.steady_cycles, controller=controller,
                        tune=args.tune)
    if args.out:
        write_relay(res, args.out, log, force=args.force)
    if args.json:
        print(dumps(res.to_dict()))
        return
    _print_relay(res, args.out)


def _print_relay(res, out):
    from rich.console import Console
    from rich.table import Table

    from tuner.io import dumps
    from tuner.relay import Estimate

    console = Console(soft_wrap=True, highlight=False)
    console.print(f"{res.log}: {len(res.steady)} steady cycle(s) of {len(res.cycles)}; relay "
                  f"d = {res.amplitude_d:.6g}, bias {res.bias:.6g}, hysteresis {res.hysteresis:.6g}")
    lines = [("Ku (hysteresis corrected)", res.ku), ("Tu (s)", res.tu),
             ("amplitude a", res.amplitude)]
    if res.limit_cycle_model is not None:
        lines += [(f"limit cycle {k}", v) for k, v in res.limit_cycle_model.items()]
    if res.model is not None:
        lines += [(f"model {k}", Estimate(res.model.params[k], res.model.stderr[k]))
                  for k in ("k", "tau", "delay")]
    for label, est in lines:
        console.print(f"  {label:<26} {est.value:12.6g} +- {est.stderr:.3g}")
    if res.model is not None:
        console.print(f"  (model fit {res.model.fit_percent:.1f} %; plant {dumps(res.plant)})")
    if res.model_ultimate is not None:
        ku, tu = res.model_ultimate.ku, res.model_ultimate.tu
        console.print(f"the model's exact ultimate point: Ku {ku:.6g}, Tu {tu:.6g} s (relay/model "
                      f"{res.ku.value / ku:.3f}, {res.tu.value / tu:.3f}: the describing "
                      "function's error on this plant)")
    if res.model_note:
        console.print(res.model_note)
    table = Table(title="gains" + ("" if res.model is None else " checked on the model"),
                  caption="* recommended: the start of hardware.yaml")
    table.add_column("rule", no_wrap=True)
    for column in ("kp", "ki", "kd", "stable", "GM", "PM", "Ms"):
        table.add_column(column, justify="right", no_wrap=True)
    for name, c in res.candidates.items():
        g, chk = c.gains.gains, c.check
        values = [None if chk is None else getattr(chk, k)
                  for k in ("gain_margin", "phase_margin", "ms")]
        table.add_row(name + (" *" if name == res.recommended else ""),
                      *(f"{g[k]:.4g}" for k in ("kp", "ki", "kd")),
                      "-" if chk is None else ("yes" if chk.stable else "NO"),
                      *("-" if v is None else f"{v:.3g}" for v in values))
    console.print(table)
    for note in res.notes:
        console.print(f"note: {note}")
    if out:
        console.print(f"results in {out}/")


def _cmd_vrft(args):
    from tuner.io import dumps
    from tuner.logs import read_log
    from tuner.result import OK
    from tuner.vrft import vrft

    log = read_log(args.log)
    instrument = read_log(args.instrument) if args.instrument else None
    plant = _read_plant(args.plant) if args.plant else None
    res = vrft(log, args.reference_model, structure=args.structure, integral=args.integral,
               derivative=args.derivative, h=args.h, prefilter=args.prefilter,
               instrument=instrument, plant=plant)
    if res.status != OK:
        problems = "; ".join(res.problems)
        if not args.force:
            raise InputError(f"{args.log}: VRFT gives no usable controller: {problems} "
                             "(--force shows it anyway)")
        print(f"tuner: warning: {res.status} answer: {problems}", file=sys.stderr)
    if args.json:
        print(dumps(res.to_dict()))
        return
    g = res.gains
    print(f"kp={g['kp']:.8g}  ki={g['ki']:.8g}  kd={g['kd']:.8g}  ({res.structure}, "
          f"{res.integral}/{res.derivative}, h={res.h:g} s; VRFT cost {res.cost:.6g}"
          f"{', instrumental variables' if res.instrumental else ''})")
    if plant is not None:
        print(f"on {args.plant}: {'stable' if res.stable else 'UNSTABLE'} (exact), gain margin "
              f"{res.gain_margin:.6g}, model-matching error {res.matching_error:.4g}")


def _cmd_ask(args):
    from tuner.hardware import ask, status
    from tuner.io import dumps

    if not args.status:
        if args.config is None:
            raise InputError("ask: needs CONFIG (a hardware config; --status alone needs only "
                             "--study)")
        print(dumps(ask(args.config, args.study).to_dict()))
        return
    st = status(args.config, args.study)
    if args.json:
        print(dumps(st.to_dict()))
        return
    print(f"{args.study}: {st.done} trial(s) done, {st.pending} handed out and not told, "
          f"{st.unsafe} rejected as unsafe")
    if st.best is not None:
        g = st.best["gains"]
        gains = " ".join(f"{k}={v:.6g}" for k, v in g.items())  # a table under a schedule
        print(f"best so far: trial {st.best['trial']}, {gains}, cost {st.best['cost']:.6g}")
    if st.safe_fraction is not None:
        print(f"safe region: {100 * st.safe_fraction:.1f} % of the search box "
              f"(+- {100 * st.safe_fraction_se:.1f} %, {st.samples} sampled points)")


def _cmd_tell(args):
    from tuner.hardware import tell
    from tuner.io import dumps

    res = tell(args.study, args.trial, args.log)
    if args.json:
        print(dumps(res.to_dict()))
        return
    print(f"trial {res.trial}: cost {res.cost:.6g} ({res.samples} of {res.log_samples} "
          f"samples scored)")


def _integer(minimum):
    """An argparse type: a whole number >= ``minimum``."""
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum} (got {value})")
        return value
    return parse


_trial_number = _integer(0)
_positive_int = _integer(1)


def _add_output_options(p, out_help, quiet="no progress and no summary"):
    """``--out DIR``, ``--force``, ``--quiet`` and ``--progress`` of a command that writes a
    folder and shows progress."""
    p.add_argument("--out", metavar="DIR", help=out_help)
    p.add_argument("--force", action="store_true", help="write into an existing output folder")
    p.add_argument("--quiet", action="store_true", help=quiet)
    p.add_argument("--progress", action="store_true", help="show progress even without a terminal")


def _build_parser():
    parser = _Parser(prog="tuner", description="Automatic PID tuning by optimisation, for the paper's robot or any plant.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("simulate", help="simulate one gain triple, or a relay experiment")
    for gain in GAINS:
        p.add_argument(f"--{gain}", type=_finite_float, default=None,
                       help=f"default {PAPER_GAINS[gain]} (the paper's)")
    p.add_argument("--relay", metavar="RELAY.yaml", help="run this relay experiment instead of "
                   "the PID (docs/relay.md); --csv writes its log t,u,y,r")
    p.add_argument("--csv", metavar="PATH", help="write t,x,e,w at full precision")
    p.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    p.add_argument("--plot", metavar="PATH",
                   help="write a figure of x(t); .png, .svg or .pdf, as the extension says")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    _add_settings_options(p)
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("run", help="run a study config: reference gains and every engine")
    p.add_argument("config", help="YAML study config, e.g. configs/baseline.yaml")
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/<name>-<timestamp>/)")
    p.add_argument("--resume", action="store_true", help="continue the interrupted run in --out")
    p.add_argument("--workers", type=_positive_int, default=1, help="processes for optuna")
    p.add_argument("--force", action="store_true", help="write into an existing output folder")
    p.add_argument("--quiet", action="store_true", help="no progress and no summary")
    p.add_argument("--progress", action="store_true", help="show progress even without a terminal")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("map", help="draw stability and cost maps of a map config")
    p.add_argument("config", help="YAML map config, e.g. configs/stability.yaml")
    p.add_argument("--overlay", metavar="RESULTS", help="results.json whose engines to draw")
    _add_output_options(p, "output folder (default runs/<name>-<timestamp>/)")
    p.set_defaults(func=_cmd_map)

    p = sub.add_parser("boundary", help="exact stability boundary along one gain axis")
    p.add_argument("--axis", choices=("kp", "ki", "kd"), required=True)
    p.add_argument("--kp", type=_finite_float)
    p.add_argument("--ki", type=_finite_float)
    p.add_argument("--kd", type=_finite_float)
    p.add_argument("--lo", type=_finite_float, help="start of the searched range")
    p.add_argument("--hi", type=_finite_float, help="end of the searched range")
    p.add_argument("--json", action="store_true", help="print the boundary as one JSON object")
    _add_settings_options(p)
    p.set_defaults(func=_cmd_boundary)

    p = sub.add_parser("margins", help="frequency-domain margins, Ms and Mt of one gain triple")
    p.add_argument("--kp", type=_finite_float, required=True)
    p.add_argument("--ki", type=_finite_float, required=True)
    p.add_argument("--kd", type=_finite_float, required=True)
    p.add_argument("--json", action="store_true", help="print the margins as one JSON object")
    _add_settings_options(p)
    p.set_defaults(func=_cmd_margins)

    p = sub.add_parser("export", help="export tuned gains as C, Python or ROS 2 parameters")
    p.add_argument("results", nargs="?", metavar="RESULTS.json",
                   help="a study's results.json (default engine: the lowest cost among engines "
                        "with status ok)")
    p.add_argument("--engine", metavar="LABEL", help="export this engine's gains (name, or "
                                                     "name#k where several share a name)")
    p.add_argument("--scenario-name", dest="scenario_name", metavar="NAME",
                   help="the results file's scenario whose settings to use (default: the first; "
                        "--reference-shape is the simulation option step/ramp/...)")
    p.add_argument("--format", required=True, choices=_ExportFormats(), metavar="FORMAT",
                   help="what to write: one of %(choices)s")
    p.add_argument("--relay", metavar="RELAY.yaml", help="export this relay experiment's step "
                   "(--format c or python; docs/relay.md) instead of a PID")
    p.add_argument("--out", required=True, metavar="PATH", help="the file to write")
    p.add_argument("--force", action="store_true", help="overwrite an existing file, and export "
                   "gains that are unstable or violate the study's constraints")
    p.add_argument("--kp", type=_finite_float, help="gains instead of a results file")
    p.add_argument("--ki", type=_finite_float)
    p.add_argument("--kd", type=_finite_float)
    _add_settings_options(p)
    p.set_defaults(func=_cmd_export)


    from tuner.identify import AUTO, MODELS
    from tuner.numerics import DERIVATIVE_RULES, INTEGRAL_RULES
    from tuner.defaults import MIN_STEADY_CYCLES
    from tuner.vrft import PREFILTERS, STRUCTURES

    p = sub.add_parser("identify", help="fit a continuous plant model to an open-loop log")
    p.add_argument("log", help="CSV log with columns t,u,y")
    p.add_argument("--model", required=True, choices=MODELS + (AUTO,))
    p.add_argument("--out", metavar="DIR", help="write model.yaml, identify.json and fit.png")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--validate", metavar="LOG2", help="second log for the validation fit")
    p.add_argument("--force", action="store_true", help="write into an existing output folder")
    p.set_defaults(func=_cmd_identify)

    p = sub.add_parser("relay", help="ultimate point, model and gains from a relay experiment's "
                                     "log")
    p.add_argument("log", help="CSV log with columns t,u,y of the relay experiment, from rest")
    p.add_argument("--relay", metavar="RELAY.yaml", help="the experiment's plan (levels, "
                   "hysteresis, rest); without it: hysteresis 0, u the deviation from rest")
    p.add_argument("--steady-cycles", type=_integer(2), default=MIN_STEADY_CYCLES,
                   help=f"fewest steady cycles to estimate from (default {MIN_STEADY_CYCLES})")
    p.add_argument("--integral", choices=INTEGRAL_RULES, help="integral rule of the gains' "
                   "checks on the model (default trapezoid)")
    p.add_argument("--derivative", choices=DERIVATIVE_RULES, help="derivative rule of the checks")
    p.add_argument("--derivative-filter", type=_finite_float, metavar="TF",
                   help="derivative filter time constant of the checks (s)")
    p.add_argument("--tune", action="store_true", help="also tune PI and PID on the fitted "
                   "model (tuner tune: Ms <= 1.4, load IAE) and prefer them for the hand-off")
    p.add_argument("--out", metavar="DIR", help="write relay.json, model.yaml, hardware.yaml "
                   "(for tuner ask) and relay.png")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--force", action="store_true", help="write into an existing output folder")
    p.set_defaults(func=_cmd_relay)

    p = sub.add_parser("vrft", help="tune the PID from one experiment by VRFT")
    p.add_argument("log", help="CSV log with columns t,u,y (and r for closed loop)")
    p.add_argument("--reference-model", required=True, metavar="MODEL.yaml",
                   help="{tf: {num: [...], den: [...]}, dt: ...} (continuous without dt)")
    p.add_argument("--structure", choices=tuple(STRUCTURES), default="PID")
    p.add_argument("--integral", choices=INTEGRAL_RULES, default=INTEGRAL_RULES[0])
    p.add_argument("--derivative", choices=DERIVATIVE_RULES, default=DERIVATIVE_RULES[0])
    p.add_argument("--h", type=_finite_float, help="controller step of the rules (default: "
                   "the log's sample time)")
    p.add_argument("--prefilter", choices=PREFILTERS, default="model")
    p.add_argument("--instrument", metavar="LOG2", help="second experiment (same input) for "
                   "instrumental variables")
    p.add_argument("--plant", metavar="PLANT.yaml", help="a known plant (docs/plants.md): "
                   "report the tuned loop's exact stability, gain margin and model-matching error")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--force", action="store_true", help="show a degenerate answer (zero gains, "
                   "gains of both signs, negative gains, an unstable loop) instead of refusing it")
    p.set_defaults(func=_cmd_vrft)

    p = sub.add_parser("ask", help="the next gains to try on the robot (hardware study)")
    p.add_argument("config", nargs="?", help="hardware config (study: hardware)")
    p.add_argument("--study", required=True, metavar="DIR", help="the study folder (created by "
                   "the first ask; shared by every robot and person on the study)")
    p.add_argument("--status", action="store_true", help="trials done, best so far and the "
                   "size of the safe region, instead of asking")
    p.add_argument("--json", action="store_true", help="--status as one JSON object")
    p.set_defaults(func=_cmd_ask)

    p = sub.add_parser("tell", help="score a trial's logged run and record it")
    p.add_argument("log", help="the run's CSV log t,u,y,r")
    p.add_argument("--study", required=True, metavar="DIR", help="the study folder")
    p.add_argument("--trial", required=True, type=_trial_number, help="the trial number ask gave")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=_cmd_tell)

    from tuner.design import CRITERIA, DEFAULT_MS, STRUCTURES as TUNE_STRUCTURES

    p = sub.add_parser("tune", help="tune a PID for a plant in one call (no bounds needed)")
    p.add_argument("plant", metavar="PLANT.yaml", help="a plant mapping file (docs/plants.md)")
    p.add_argument("--structure", choices=tuple(TUNE_STRUCTURES), default="PID")
    p.add_argument("--h", type=_finite_float, help="controller step (s); required for a "
                   "continuous plant (the plant is sampled at it: dt_kin = h)")
    p.add_argument("--ms", type=_finite_float, default=DEFAULT_MS,
                   help=f"peak sensitivity bound (default {DEFAULT_MS}, AMIGO's)")
    p.add_argument("--no-ms", action="store_true", help="no bound on Ms")
    p.add_argument("--pm", type=_finite_float, metavar="DEG", help="least phase margin (degrees)")
    p.add_argument("--gm", type=_finite_float, metavar="FACTOR", help="least gain margin")
    p.add_argument("--mks", type=_finite_float, metavar="GAIN",
                   help="largest noise gain max|C/(1 + L)| (measurement noise to command)")
    p.add_argument("--objective", choices=CRITERIA, default="load",
                   help="IAE of a unit step load at the plant input (default) or of a unit "
                        "set-point step")
    p.add_argument("--overshoot", type=_finite_float, metavar="PCT",
                   help="largest overshoot of the set-point step (%%)")
    p.add_argument("--engine", default="auto", help="auto (default) or another engine's name")
    p.add_argument("--integral", choices=INTEGRAL_RULES, default="trapezoid")
    p.add_argument("--derivative", choices=DERIVATIVE_RULES, default="backward2")
    p.add_argument("--bound", type=_bound, action="append", metavar="GAIN=LOW:HIGH",
                   help="override a derived bound, e.g. --bound kp=0:5 (repeatable)")
    p.add_argument("--horizon", type=_finite_float, help="simulated time (s); default derived")
    p.add_argument("--seed", type=_integer(0), default=0)
    p.add_argument("--json", action="store_true", help="print the design as one JSON object")
    _add_output_options(p, "write design.json and design.png there", quiet="no progress display")
    p.set_defaults(func=_cmd_tune)

    p = sub.add_parser("app", help="a tuning app in the browser (a local web server)")
    p.add_argument("config", nargs="?", metavar="CONFIG", help="a plants study config (default: "
                   "the checkout's configs/plants.yaml) or a config saved by the app")
    p.add_argument("--plant", metavar="PLANT.yaml", help="start with this plant (a tf/zpk/ss "
                   "mapping or an identified model.yaml)")
    p.add_argument("--h", type=_finite_float, help="controller step (s) for --plant (a "
                   "discrete plant's own dt by default)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default "
                   "127.0.0.1: this machine only)")
    p.add_argument("--port", type=_integer(0), default=0, help="port (default: a free one)")
    p.set_defaults(func=_cmd_app)

    p = sub.add_parser("validate", help="check a config without running it")
    p.add_argument("config")
    p.set_defaults(func=_cmd_validate)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """Warnings as one line on stderr (a deprecated config key, say), no source line."""
    print(f"tuner: warning: {message}", file=sys.stderr if file is None else file)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``tuner`` command; return its exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    # --debug anywhere on the line (the error message says "rerun with --debug")
    argv = (["--debug"] if debug else []) + [a for a in argv if a != "--debug"]
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning
            args = _build_parser().parse_args(argv)
            from tuner.interrupts import deferred_during_compiles

            with deferred_during_compiles():  # numba drops a Ctrl-C that lands in a compile
                args.func(args)
        return _EXIT_OK
    except InputError as exc:
        print(f"tuner: error: {exc}", file=sys.stderr)
        return _EXIT_INPUT
    except KeyboardInterrupt:
        print("tuner: interrupted", file=sys.stderr)
        return _EXIT_INTERRUPT
    except BrokenPipeError:
        return _EXIT_OK
    except Exception as exc:  # noqa: BLE001 - the last line of defence
        if interrupted(exc):
            print("tuner: interrupted", file=sys.stderr)
            return _EXIT_INTERRUPT
        if debug:
            traceback.print_exc()
        print(f"tuner: internal error: {type(exc).__name__}: {exc} (rerun with --debug for details)",
              file=sys.stderr)
        return _EXIT_INTERNAL


def script_main(run: Callable[..., Any], description: str,
                argv: Sequence[str] | None = None) -> int:
    """Command line of a study module: ``python -m tuner.studies.NAME CONFIG [--out DIR] [--force]``.

    Parameters
    ----------
    run : callable
        The script's ``run(path, out_dir, *, force)``.
    description : str
        Help text (the script's docstring).

    Returns
    -------
    int
        Exit status: 0, 2 with one line on stderr for bad input, 130 interrupted.
    """
    parser = argparse.ArgumentParser(description=description.splitlines()[0])
    parser.add_argument("config")
    parser.add_argument("--out")
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args(argv)
    from tuner.interrupts import deferred_during_compiles

    try:
        with deferred_during_compiles():
            outcome = run(args.config, args.out, force=args.force)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return _EXIT_INTERRUPT
    print(f"results in {outcome.out_dir}/")
    for line in outcome.results["conclusions"]:
        print(f"- {line}")
    return 0


def _entry():
    """Console-script entry point."""
    sys.exit(main())


if __name__ == "__main__":
    _entry()
