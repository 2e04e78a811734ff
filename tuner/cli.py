"""The ``tuner`` command: argument parsing and exit codes only.

Exit status: 0 success; 2 bad input (one line on stderr, no traceback);
1 internal error (traceback only with ``--debug``); 130 interrupted.
"""

import argparse
import math
import sys
import traceback
from dataclasses import fields

from tuner.errors import InputError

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
    from tuner.settings import SimulationSettings

    group = parser.add_argument_group("simulation settings (defaults: the paper's loop)")
    for f in fields(SimulationSettings):
        flag = "--" + f.name.replace("_", "-")
        default = f.default
        if isinstance(default, bool):
            continue
        if isinstance(default, int) and not isinstance(default, bool):
            kind = int
        elif isinstance(default, str) or f.name == "reference_csv":
            kind = str
        else:
            kind = _finite_float
        group.add_argument(flag, dest=f.name, type=kind, default=None, metavar=f.name.upper(),
                           help=f"default {default!r}")


def _settings_from_args(args):
    from tuner.settings import SimulationSettings

    return {f.name: getattr(args, f.name) for f in fields(SimulationSettings)
            if getattr(args, f.name, None) is not None}


def _cmd_simulate(args):
    from rich.console import Console
    from rich.table import Table

    from tuner.io import check_output, dumps, figure_format, write_csv
    from tuner.plots import plot_response
    from tuner.simulate import simulate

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

    def report(engine, evaluations, best, done=False):
        if engine not in tasks:
            tasks[engine] = bar.add_task(engine, total=None, evals=0, best="—")
        text = f"{best:.5g}" if best == best else "—"
        bar.update(tasks[engine], evals=evaluations, best=text)
        if done:
            bar.update(tasks[engine], total=1, completed=1)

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
    eig = d["eigenvalue"]
    print(f"{args.axis} boundary at {b.crossings[0]:.10g} (critical eigenvalue {eig[0]:.6g}"
          f"{eig[1]:+.6g}j); all crossings: {', '.join(f'{c:.10g}' for c in b.crossings)}")
    print("stable for " + ", ".join(f"[{lo:.6g}, {hi:.6g}]" for lo, hi in b.intervals))


def _positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1 (got {value})")
    return value


def _build_parser():
    parser = _Parser(prog="tuner", description="Automatic PID tuning for the follower robot.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("simulate", help="simulate one gain triple")
    p.add_argument("--kp", type=_finite_float, default=10.8)
    p.add_argument("--ki", type=_finite_float, default=17.7)
    p.add_argument("--kd", type=_finite_float, default=3.2)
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

    p = sub.add_parser("validate", help="check a config without running it")
    p.add_argument("config")
    p.set_defaults(func=_cmd_validate)
    return parser


def main(argv=None):
    """Run the ``tuner`` command; return its exit status."""
    argv = sys.argv[1:] if argv is None else argv
    debug = "--debug" in argv
    try:
        args = _build_parser().parse_args(argv)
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
        if debug:
            traceback.print_exc()
        print(f"tuner: internal error: {type(exc).__name__}: {exc} (rerun with --debug for details)",
              file=sys.stderr)
        return _EXIT_INTERNAL


def script_main(run, description, argv=None):
    """Command line of a study script: ``python studies/NAME.py CONFIG [--out DIR] [--force]``.

    Parameters
    ----------
    run : callable
        The script's ``run(path, out_dir, *, force)``.
    description : str
        Help text (the script's docstring).

    Returns
    -------
    int
        Exit status: 0, or 2 with one line on stderr for bad input.
    """
    parser = argparse.ArgumentParser(description=description.splitlines()[0])
    parser.add_argument("config")
    parser.add_argument("--out")
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args(argv)
    try:
        outcome = run(args.config, args.out, force=args.force)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"results in {outcome.out_dir}/")
    for line in outcome.results["conclusions"]:
        print(f"- {line}")
    return 0


def _entry():
    """Console-script entry point."""
    sys.exit(main())


if __name__ == "__main__":
    _entry()
