"""The ``tuner`` command: argument parsing and exit codes only.

Exit status: 0 success; 2 bad input (one line on stderr, no traceback);
1 internal error (traceback only with ``--debug``); 130 interrupted.
"""

import argparse
import math
import sys
import traceback
import warnings
from dataclasses import fields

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


def _add_settings_options(parser):
    """One option per field of SimulationSettings (``--dt-kin`` for ``dt_kin``)."""
    from tuner.settings import DEPRECATED_SETTINGS, SimulationSettings

    group = parser.add_argument_group("simulation settings (defaults: the paper's loop)")
    for f in fields(SimulationSettings):
        flag = "--" + f.name.replace("_", "-")
        default = f.default
        if isinstance(default, bool):
            continue
        if f.name == "plant":
            group.add_argument(flag, dest=f.name, default=None, metavar="PLANT.yaml",
                               help="a YAML file holding one plant mapping (docs/plants.md); "
                                    "default: the paper's robot")
            continue
        if isinstance(default, int) and not isinstance(default, bool):
            kind = int
        elif isinstance(default, str) or f.name == "reference_csv":
            kind = str
        else:
            kind = _finite_float
        group.add_argument(flag, dest=f.name, type=kind, default=None, metavar=f.name.upper(),
                           help=f"default {default!r}")
    for old in DEPRECATED_SETTINGS:
        group.add_argument("--" + old.replace("_", "-"), dest="_deprecated_" + old, default=None,
                           help=argparse.SUPPRESS)


def _settings_from_args(args):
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
        out["plant"] = _read_plant(out["plant"], out)
    return out


def _read_plant(path, given=None):
    """The plant mapping of a ``--plant`` file, as a :class:`~tuner.plant.Plant`; with the
    simulation settings ``given``, checked against their plant step too (its delay and
    sample time)."""
    from tuner.config import load_yaml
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


def _cmd_simulate(args):
    from rich.console import Console
    from rich.table import Table

    from tuner.io import check_output, dumps, figure_format, write_csv
    from tuner.plots import plot_response
    from tuner.simulator import simulate

    # every output checked before the run, so that a bad one leaves nothing written
    if args.plot:
        figure_format(args.plot, option="--plot")
    outputs = {flag: check_output(value, force=args.force, option=flag)
               for flag, value in (("--csv", args.csv), ("--plot", args.plot)) if value is not None}
    if len(outputs) == 2 and outputs["--csv"].resolve() == outputs["--plot"].resolve():
        raise InputError(f"--plot {args.plot}: the same file as --csv")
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
        print(dumps({**metrics, "gains": res.gains}))
        return
    table = Table(title=f"kp={args.kp:g}  ki={args.ki:g}  kd={args.kd:g}")
    table.add_column("metric")
    table.add_column("value", justify="right")
    units = {"overshoot": "%", "peak_time": "s", "settling_time": "s", "rise_time": "s",
             "steady_state_error": "m", "peak_w": "rad/s"}
    for key, value in metrics.items():
        if value is None:
            text = "not reached"
        elif isinstance(value, bool):
            text = "yes" if value else "no"
        else:
            text = f"{value:.6g} {units.get(key, '')}".strip()
        table.add_row(key, text)
    Console().print(table)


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
    gains = {g: getattr(args, g) for g in ("kp", "ki", "kd")}
    given = [g for g, v in gains.items() if v is not None]
    provenance = None
    if args.results is not None:
        if given:
            raise InputError(f"--{given[0]}: give a results file or --kp/--ki/--kd, not both")
        if settings:
            flag = "--" + next(iter(settings)).replace("_", "-")
            raise InputError(f"{flag}: simulation options go with --kp/--ki/--kd; a results file "
                             "brings its scenarios' settings (choose one with --scenario-name)")
        src = load_results(args.results, engine=args.engine, scenario=args.scenario_name)
        gains, settings, provenance = src.gains, src.settings, src.provenance
    else:
        for dest, flag in (("engine", "--engine"), ("scenario_name", "--scenario-name")):
            if getattr(args, dest) is not None:
                raise InputError(f"{flag}: needs a results file (tuner export RESULTS.json ...)")
        missing = [g for g in gains if gains[g] is None]
        if missing:
            raise InputError("export needs a results file or all of --kp, --ki, --kd "
                             f"(missing --{', --'.join(missing)})")
    try:
        text = export_text(args.format, gains, settings, provenance=provenance)
    except (TypeError, ValueError) as exc:
        raise InputError(str(exc)) from None
    write_text(args.out, text, force=args.force)
    origin = (f"{provenance.engine} in {provenance.results_file}, scenario {provenance.scenario}"
              if provenance is not None else "the given gains")
    print(f"{args.out}: {FORMATS[args.format].description} ({origin})")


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
        print(f"best so far: trial {st.best['trial']}, kp={g['kp']:.6g} ki={g['ki']:.6g} "
              f"kd={g['kd']:.6g}, cost {st.best['cost']:.6g}")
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


def _build_parser():
    parser = _Parser(prog="tuner", description="Automatic PID tuning by optimisation, for the paper's robot or any plant.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("simulate", help="simulate one gain triple")
    for gain in GAINS:
        p.add_argument(f"--{gain}", type=_finite_float, default=PAPER_GAINS[gain],
                       help=f"default {PAPER_GAINS[gain]} (the paper's)")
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
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/<name>-<timestamp>/)")
    p.add_argument("--overlay", metavar="RESULTS", help="results.json whose engines to draw")
    p.add_argument("--force", action="store_true", help="write into an existing output folder")
    p.add_argument("--quiet", action="store_true", help="no progress and no summary")
    p.add_argument("--progress", action="store_true", help="show progress even without a terminal")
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
    p.add_argument("--format", required=True, choices=_ExportFormats(), help="what to write")
    p.add_argument("--out", required=True, metavar="PATH", help="the file to write")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")
    p.add_argument("--kp", type=_finite_float, help="gains instead of a results file")
    p.add_argument("--ki", type=_finite_float)
    p.add_argument("--kd", type=_finite_float)
    _add_settings_options(p)
    p.set_defaults(func=_cmd_export)


    from tuner.identify import AUTO, MODELS
    from tuner.numerics import DERIVATIVE_RULES, INTEGRAL_RULES
    from tuner.vrft import PREFILTERS, STRUCTURES

    p = sub.add_parser("identify", help="fit a continuous plant model to an open-loop log")
    p.add_argument("log", help="CSV log with columns t,u,y")
    p.add_argument("--model", required=True, choices=MODELS + (AUTO,))
    p.add_argument("--out", metavar="DIR", help="write model.yaml, identify.json and fit.png")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--validate", metavar="LOG2", help="second log for the validation fit")
    p.add_argument("--force", action="store_true", help="write into an existing output folder")
    p.set_defaults(func=_cmd_identify)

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

    p = sub.add_parser("validate", help="check a config without running it")
    p.add_argument("config")
    p.set_defaults(func=_cmd_validate)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """Warnings as one line on stderr (a deprecated config key, say), no source line."""
    print(f"tuner: warning: {message}", file=sys.stderr if file is None else file)


def main(argv=None):
    """Run the ``tuner`` command; return its exit status."""
    argv = sys.argv[1:] if argv is None else argv
    debug = "--debug" in argv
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


def script_main(run, description, argv=None):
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
