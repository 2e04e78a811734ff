"""Figures: step responses with their metrics marked, identified models against data, relay
experiments."""

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")  # files only; no display on servers and in CI
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from tuner.io import atomic_path, figure_format  # noqa: E402
from tuner.logs import ExperimentLog  # noqa: E402
from tuner.result import TuneResult  # noqa: E402

if TYPE_CHECKING:  # for the annotations only: importing the simulator costs its numba set-up
    from tuner.simulator import SimulationResult

__all__ = ["SET_POINT", "plot_convergence", "plot_design", "plot_identification", "plot_pareto",
           "plot_relay", "plot_relay_run", "plot_response", "plot_responses", "save_figure"]

#: Legend text of the set-point line r(t) (what the hand asks for).
SET_POINT = "set-point"


def save_figure(fig: Figure, path: str | os.PathLike[str], force: bool = False,
                option: str | None = None) -> None:
    """Write ``fig`` atomically (never half-written) in the format ``path``'s extension names.

    ``.png``, ``.svg`` or ``.pdf`` (:data:`tuner.io.FIGURE_FORMATS`); any other
    extension is an :class:`~tuner.errors.InputError` naming ``option``. The
    figure is closed either way.
    """
    try:
        fmt = figure_format(path, option=option)
        with atomic_path(path, force=force, option=option) as tmp:
            fig.savefig(tmp, format=fmt)  # the temporary name's extension says nothing
    finally:
        plt.close(fig)


def _mark_metrics(ax, res, color):
    m = res.metrics
    x0 = res.x[0]
    final_ref = res.ref[-1]
    band = res.settings.band * abs(final_ref - x0)
    ax.axhspan(final_ref - band, final_ref + band, color=color, alpha=0.08, lw=0)
    k = int(round(m.peak_time / res.settings.h))
    if m.overshoot > 0:
        ax.plot(res.t[k], res.x[k], "v", color=color, ms=6)
        ax.annotate(f"{m.overshoot:.1f} % at {m.peak_time:.2f} s", (res.t[k], res.x[k]),
                    textcoords="offset points", xytext=(6, 6), fontsize=8, color=color)
    if m.settling_time is not None and m.settling_time > 0:
        ax.axvline(m.settling_time, color=color, ls=":", lw=1)


def plot_responses(results: "Sequence[SimulationResult]", labels: Sequence[str],
                   path: str | os.PathLike[str],
                   title: str | None = None, force: bool = False, mark: bool = True,
                   option: str | None = None) -> Figure:
    """Overlay the responses ``x(t)`` of several runs with the set-point; write the figure.

    The format follows ``path``'s extension (see :func:`save_figure`).

    Returns
    -------
    matplotlib.figure.Figure
        The figure written (closed; its axes and legend can still be read).
    """
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (res, label) in enumerate(zip(results, labels)):
        color = colors[i % len(colors)]
        x = np.where(np.abs(res.x) < 1e6, res.x, np.nan)  # keep diverged runs on the chart
        ax.plot(res.t, x, color=color, lw=1.4, label=label)
        if mark and not res.metrics.diverged:
            _mark_metrics(ax, res, color)
    ref = results[0]
    ax.plot(ref.t, ref.ref, "k--", lw=1, label=SET_POINT)
    ax.set_xlabel("t (s)")
    # the robot's distance, or a plant's output
    ax.set_ylabel("x (m)" if ref.settings.is_robot else "y")
    if title:
        ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    save_figure(fig, path, force=force, option=option)
    return fig


def plot_response(res: "SimulationResult", path: str | os.PathLike[str], force: bool = False,
                  option: str | None = None) -> Figure:
    """Write a figure of one run's ``x(t)`` with set-point, settling band and metrics;
    return the figure."""
    g = res.gains
    m = res.metrics
    settle = "not settled" if m.settling_time is None else f"settling {m.settling_time:.2f} s"
    title = (f"Kp={g['kp']:g}, Ki={g['ki']:g}, Kd={g['kd']:g}: overshoot {m.overshoot:.2f} %, "
             f"{settle}")
    return plot_responses([res], ["x(t)"], path, title=title, force=force, option=option)


def plot_convergence(results: Sequence[TuneResult], path: str | os.PathLike[str],
                     force: bool = False) -> Figure:
    """Best cost so far against evaluations, one line per engine entry (log scale).

    Each line is named by the result's label and its final cost; returns the figure.
    A marker stands at each batch the engine evaluated (a batch of n points is one
    marker at the count after it), so an engine of one evaluation (classical) is a
    point, and an engine that evaluates few large batches shows few markers.
    """
    fig, ax = plt.subplots(figsize=(7, 4.6), dpi=110)
    for res in results:
        if not res.trace:
            continue
        ev, cost = np.array(res.trace, dtype=float).T
        ax.step(ev, cost, where="post", marker="o", ms=3.5, label=f"{res.label} ({res.cost:.3g})")
    ax.set_xscale("symlog", linthresh=10)
    costs = [c for res in results for _, c in res.trace]
    if costs and min(costs) > 0:
        ax.set_yscale("log")
    ax.set_xlabel("objective evaluations")
    ax.set_ylabel("best cost so far")
    ax.grid(alpha=0.3, which="both")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    fig.text(0.01, 0.01, "one marker per batch of evaluations; casadi and cvxpy solve their own "
             "models between batches (not objective evaluations)", fontsize=7, color="0.35")
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    save_figure(fig, path, force=force)
    return fig


def plot_pareto(results: Sequence[TuneResult], path: str | os.PathLike[str],
                force: bool = False) -> Figure:
    """The Pareto fronts of multi-objective engine results, one line each; return the figure.

    Parameters
    ----------
    results : sequence of TuneResult
        Results with ``extra["pareto"]``, named in the legend by their labels.
    """
    fig, ax = plt.subplots(figsize=(6, 4.2), dpi=110)
    for result in results:
        front = result.extra["pareto"]
        vals = np.array([p["values"] for p in front], dtype=float)
        order = np.argsort(vals[:, 0])
        ax.plot(vals[order, 0], vals[order, 1], "o-", ms=4,
                label=f"{result.label} ({len(front)} points)")
    names = results[0].extra["pareto_metrics"]
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    ax.set_title("Pareto front" + ("s" if len(results) > 1 else ""))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, force=force)
    return fig


def _input_panel(ax, t, u):
    """The plant input of a log, held over [t_k, t_k+1) as the logs' convention has it."""
    ax.step(t, u, where="post", lw=1, color="C1")
    ax.set_ylabel("u")
    ax.set_xlabel("t (s)")
    ax.grid(alpha=0.3)


def plot_identification(result: Any, log: ExperimentLog, path: str | os.PathLike[str],
                        validation: ExperimentLog | None = None, force: bool = False) -> Figure:
    """Measured output against the identified model (and the input below), as a PNG.

    Parameters
    ----------
    result : tuner.identify.Identification
    log : tuner.logs.ExperimentLog
        The identification log.
    validation : tuner.logs.ExperimentLog, optional
        The validation log, drawn in a second column with ``result.y_validation``.
    """
    panels = [(log, result.y_fit, f"identification: fit {result.fit_percent:.1f} %")]
    if validation is not None:
        panels.append((validation, result.y_validation,
                       f"validation: fit {result.validation_fit_percent:.1f} %"))
    fig, axes = plt.subplots(2, len(panels), figsize=(6.5 * len(panels), 5.2), dpi=110,
                             sharex="col", squeeze=False, height_ratios=(3, 1))
    for col, (data, yhat, title) in enumerate(panels):
        top, bottom = axes[0, col], axes[1, col]
        top.plot(data.t, data.y, lw=0.8, color="0.55", label="measured y")
        top.plot(data.t, yhat, lw=1.6, color="C3", label=f"{result.model} model")
        top.set_title(title, fontsize=10)
        top.set_ylabel("y")
        top.grid(alpha=0.3)
        top.legend(fontsize=8, loc="best")
        _input_panel(bottom, data.t, data.u)
    fig.suptitle(f"{result.model}: " + ", ".join(f"{k} = {v:.4g}" for k, v in result.params.items()),
                 fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, force=force)
    return fig


def plot_design(design: Any, path: str | os.PathLike[str], force: bool = False,
                option: str | None = None) -> Figure:
    """The tuned loop of a :class:`~tuner.design.Design`: its criterion's response and
    command, and the Nyquist curve of ``L`` with the ``Ms`` circle; write the figure."""
    from tuner.frequency import frequency_model
    from tuner.simulator import simulate

    res = simulate(*(design.gains[g] for g in ("kp", "ki", "kd")), settings=design.settings)
    model = frequency_model(design.settings)
    gains = np.array([[design.gains[g] for g in ("kp", "ki", "kd")]])
    loop = model.loop(gains, model.grid)[0]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2), dpi=110)
    ax = axes[0]
    ax.plot(res.t, res.x, lw=1.4, label="y(t)")
    ax.plot(res.t, res.ref, "k--", lw=1, label=SET_POINT)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("y")
    ax.set_title(f"{design.criterion}: IAE {design.iae:.4g}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax = axes[1]
    ax.step(res.t, res.w, where="post", lw=1.2, color="C2")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("u (controller output)")
    ax.set_title("command")
    ax.grid(alpha=0.3)
    ax = axes[2]
    ax.plot(loop.real, loop.imag, lw=1.2, label="L(e^{jwh}), 0 < w < pi/h")
    ax.plot(loop.real, -loop.imag, lw=0.8, ls=":", color="C0")
    ax.plot([-1], [0], "r+", ms=10)
    theta = np.linspace(0, 2 * np.pi, 400)
    bound = design.constraints.get("ms", {}).get("max")
    circles = [(design.ms, f"Ms = {design.ms:.4g} (achieved)", "--")]
    if bound and not np.isclose(bound, design.ms, rtol=1e-3):
        circles.append((bound, f"Ms bound {bound:g}", "-"))
    elif bound:
        circles = [(bound, f"Ms = {design.ms:.4g} (bound {bound:g})", "-")]
    for value, label, style in circles:
        ax.plot(-1 + np.cos(theta) / value, np.sin(theta) / value, lw=1, ls=style, label=label)
    ax.set_xlim(-2.5, 1.0)
    ax.set_ylim(-2.0, 1.5)
    ax.set_aspect("equal")
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")
    ax.set_title(f"Nyquist: Ms {design.ms:.4g}, PM {design.phase_margin:.1f} deg")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    # the responses up to a few settling times, not the whole (generous) horizon
    settle = design.settling_time
    if settle:
        for a in axes[:2]:
            a.set_xlim(0.0, min(res.t[-1], max(4.0 * settle, 20.0 * design.h)))
    g = design.gains
    fig.suptitle(f"{design.structure}: kp={g['kp']:.5g}, ki={g['ki']:.5g}, kd={g['kd']:.5g}",
                 fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, force=force, option=option)
    return fig


def plot_relay(result: Any, log: ExperimentLog, path: str | os.PathLike[str],
               force: bool = False) -> Figure:
    """The relay experiment: the logged cycle, the detected periods and amplitudes, and
    the fitted model's prediction over the log; returns the figure.

    Parameters
    ----------
    result : tuner.relay.RelayAnalysis
    log : tuner.logs.ExperimentLog
        The relay log.
    """
    fig = plt.figure(figsize=(9, 7.2), dpi=110)
    grid = fig.add_gridspec(3, 1, height_ratios=(3, 1, 1.6))
    top = fig.add_subplot(grid[0])
    mid = fig.add_subplot(grid[1], sharex=top)
    low = fig.add_subplot(grid[2])
    steady = result.steady
    top.axvspan(log.t[steady[0].start], log.t[steady[-1].end], color="C2", alpha=0.08, lw=0,
                label=f"{len(steady)} steady cycles")
    top.plot(log.t, log.y, lw=0.8, color="0.45", label="measured y")
    if result.y_model is not None:
        top.plot(log.t, result.y_model, lw=1.3, color="C3", label="fitted model")
    top.axhline(result.y_max, color="C0", ls="--", lw=1, label="cycle-averaged extremes")
    top.axhline(result.y_min, color="C0", ls="--", lw=1)
    for c in result.cycles:
        top.plot(log.t[c.start], log.y[c.start], "^", color="C1", ms=4)
        top.plot(log.t[c.switch], log.y[c.switch], "v", color="C1", ms=4)
    top.set_ylabel("y")
    top.set_title(f"Ku = {result.ku.value:.4g} +- {result.ku.stderr:.2g}, "
                  f"Tu = {result.tu.value:.4g} +- {result.tu.stderr:.2g} s, "
                  f"a = {result.amplitude.value:.4g}", fontsize=10)
    top.grid(alpha=0.3)
    top.legend(fontsize=8, loc="best")
    _input_panel(mid, log.t, log.u)
    number = np.arange(1, len(result.cycles) + 1)
    ok = np.array([c.steady for c in result.cycles])
    periods = np.array([c.period for c in result.cycles])
    amps = np.array([c.amplitude for c in result.cycles])
    low.plot(number, periods, "-", color="C0", lw=0.8)
    low.plot(number[ok], periods[ok], "o", color="C0", ms=5, label="period (steady)")
    low.plot(number[~ok], periods[~ok], "o", mfc="none", color="C0", ms=5, label="period")
    low.set_xlabel("cycle")
    low.set_ylabel("period (s)", color="C0")
    right = low.twinx()
    right.plot(number, amps, "-", color="C3", lw=0.8)
    right.plot(number[ok], amps[ok], "s", color="C3", ms=5, label="amplitude (steady)")
    right.plot(number[~ok], amps[~ok], "s", mfc="none", color="C3", ms=5, label="amplitude")
    right.set_ylabel("amplitude", color="C3")
    low.grid(alpha=0.3)
    handles = [h for ax in (low, right) for h in ax.get_legend_handles_labels()[0]]
    low.legend(handles=handles, fontsize=8, loc="best")
    fig.tight_layout()
    save_figure(fig, path, force=force)
    return fig


def plot_relay_run(run: Any, path: str | os.PathLike[str], force: bool = False,
                   option: str | None = None) -> Figure:
    """A simulated relay experiment (:class:`tuner.relay_experiment.RelayRun`): the
    output with the set-point and its hysteresis band, the relay output below."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 5), dpi=110, sharex=True,
                                      height_ratios=(3, 1))
    plan = run.experiment
    top.axhspan(plan.setpoint - plan.hysteresis, plan.setpoint + plan.hysteresis, color="C2",
                alpha=0.15, lw=0, label="set-point +- hysteresis")
    top.plot(run.t, run.y, lw=1, color="0.3", label="y")
    top.set_ylabel("y")
    top.set_title(f"relay experiment: stopped ({run.stop}) at {run.t[-1]:g} s", fontsize=10)
    top.grid(alpha=0.3)
    top.legend(fontsize=8, loc="best")
    _input_panel(bottom, run.t, run.u)
    fig.tight_layout()
    save_figure(fig, path, force=force, option=option)
    return fig
