"""Stability and cost maps over two gains (``tuner map``).

For every cell of a grid over two gains (the third fixed) a map holds the exact
spectral radius and stability verdict (:mod:`tuner.stability`) and, optionally,
the simulated overshoot, settling time, steady-state error and the objective's
cost. Each map writes ``map.csv`` (one row per cell), ``map.png`` (spectral
radius as a heat map, the exact boundary as a contour, cost contours, marked
points) and ``map.json`` (axes, fixed gain, the boundary as polylines, the
stable fraction).
"""

import json
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from tuner.errors import InputError
from tuner.io import default_out_dir, output_folder, write_csv, write_json
from tuner.result import entry_label
from tuner.settings import SimulationSettings
from tuner.simulator import simulate_many
from tuner.stability import is_stable, spectral_radius

__all__ = ["GainMap", "compute_map", "run_maps", "write_map"]

_COST_METRICS = ("overshoot", "settling_time", "steady_state_error")


@dataclass(frozen=True)
class GainMap:
    """One computed map.

    Attributes
    ----------
    name : str
    x_axis, y_axis : str
        Gain names along the axes.
    x, y : ndarray
        Grid values (lengths nx, ny).
    fixed : dict
        The third gain.
    radius : ndarray, shape (ny, nx)
        Exact spectral radius.
    stable : ndarray of bool, shape (ny, nx)
    metrics : dict of str to ndarray (ny, nx), or empty
        Simulated overshoot, settling_time, steady_state_error and cost.
    boundary : list of ndarray
        Polylines (k, 2) in (x, y) of the exact boundary (radius = 1).
    seconds : float
        Time to compute.
    """

    name: str
    x_axis: str
    y_axis: str
    x: np.ndarray
    y: np.ndarray
    fixed: dict
    radius: np.ndarray
    stable: np.ndarray
    metrics: dict
    boundary: list
    seconds: float

    def gains(self):
        """(kp, ki, kd) arrays over the grid, shape (ny, nx) each."""
        gx, gy = np.meshgrid(self.x, self.y)
        g = {self.x_axis: gx, self.y_axis: gy}
        (third, value), = self.fixed.items()
        g[third] = np.full(gx.shape, value)
        return g["kp"], g["ki"], g["kd"]


def compute_map(name: str, x_axis: str, x_range: tuple[float, float], nx: int, y_axis: str,
                y_range: tuple[float, float], ny: int, fixed: Mapping[str, float],
                settings: SimulationSettings, weights: Mapping[str, float] | None = None,
                with_metrics: bool = True) -> GainMap:
    """Compute one map.

    Parameters
    ----------
    name : str
    x_axis, y_axis : {"kp", "ki", "kd"}
    x_range, y_range : (float, float)
    nx, ny : int
        Grid points.
    fixed : dict
        ``{third gain: value}``.
    settings : SimulationSettings
        Linear settings (the exact test needs a linear loop).
    weights : dict, optional
        Metric weights of the cost contours (default the paper's criteria).
    with_metrics : bool
        Simulate every cell.

    Returns
    -------
    GainMap
    """
    import contourpy

    t0 = time.perf_counter()
    x = np.linspace(*x_range, nx)
    y = np.linspace(*y_range, ny)
    # a shell that only lends its grid to gains(): no radius or stability yet
    shell = GainMap(name, x_axis, y_axis, x, y, dict(fixed), None, None,  # type: ignore[arg-type]
                    {}, [], 0.0)
    kp, ki, kd = (a.ravel() for a in shell.gains())
    try:
        # array gains: arrays back
        radius = cast(np.ndarray, spectral_radius(kp, ki, kd, settings=settings)).reshape(ny, nx)
        stable = cast(np.ndarray, is_stable(kp, ki, kd, settings=settings)).reshape(ny, nx)
    except ValueError as exc:
        raise InputError(f"map {name}: {exc}") from None
    metrics = {}
    if with_metrics:
        batch = simulate_many(kp, ki, kd, settings=settings)
        weights = weights or {"overshoot": 1.0, "settling_time": 1.0, "steady_state_error": 100.0}
        cost = np.zeros(kp.shape[0])
        for key, w in weights.items():
            value = batch.metrics[key]
            if key == "settling_time":
                value = np.where(np.isnan(value), settings.horizon, value)
            cost += w * value
        cost = np.where(stable.ravel() & ~batch.diverged, cost, np.nan)
        for key in _COST_METRICS:
            metrics[key] = batch.metrics[key].reshape(ny, nx)
        metrics["cost"] = cost.reshape(ny, nx)
    # the boundary: the grid's level set radius = 1, each vertex then moved onto
    # the exact crossing (contouring alone interpolates linearly between cells)
    lines = contourpy.contour_generator(x, y, radius).lines(1.0)
    radius_at = _radius_along(shell, settings)
    steps = (x[1] - x[0], y[1] - y[0])
    lines = [_refine(np.asarray(line, dtype=float), radius_at, steps) for line in lines]
    return GainMap(name, x_axis, y_axis, x, y, dict(fixed), radius, stable, metrics,
                   lines, time.perf_counter() - t0)


def _radius_along(gm, settings):
    """Spectral radius at points (px, py) of the map's plane."""
    (third, value), = gm.fixed.items()

    def radius(px, py):
        g = {gm.x_axis: px, gm.y_axis: py, third: np.full(px.shape, value)}
        return spectral_radius(g["kp"], g["ki"], g["kd"], settings=settings)

    return radius


def _refine(line, radius_at, steps, iterations=60):
    """Move polyline vertices onto radius = 1 by bisection along y, else along x."""
    out = line.copy()
    todo = np.ones(len(line), dtype=bool)
    for axis in (1, 0):
        lo = out.copy()
        hi = out.copy()
        lo[:, axis] -= steps[axis]
        hi[:, axis] += steps[axis]
        f_lo = radius_at(lo[:, 0], lo[:, 1]) - 1.0
        f_hi = radius_at(hi[:, 0], hi[:, 1]) - 1.0
        ok = todo & (np.sign(f_lo) * np.sign(f_hi) < 0)
        a, b, fa = lo[ok, axis], hi[ok, axis], f_lo[ok]
        other = out[ok, 1 - axis]
        for _ in range(iterations):
            mid = 0.5 * (a + b)
            pt = (other, mid) if axis == 1 else (mid, other)
            fm = radius_at(*pt) - 1.0
            left = np.sign(fm) == np.sign(fa)
            a = np.where(left, mid, a)
            fa = np.where(left, fm, fa)
            b = np.where(left, b, mid)
        out[ok, axis] = 0.5 * (a + b)
        todo &= ~ok
    return out


def _marks(marks, gm):
    """Marked points that lie on the map's plane: (label, x, y)."""
    (third, value), = gm.fixed.items()
    out = []
    for label, g in marks:
        if abs(g[third] - value) <= 1e-9 * max(1.0, abs(value)):
            out.append((label, g[gm.x_axis], g[gm.y_axis]))
    return out


def write_map(gm: GainMap, folder: Path, marks: Sequence[tuple[str, Mapping[str, float]]] = (),
              overlay: Mapping[str, Any] | None = None) -> None:
    """Write map.csv, map.png and map.json of one map into ``folder``.

    Parameters
    ----------
    gm : GainMap
    folder : Path
    marks : sequence of (label, gains dict)
        Points to mark when they lie on the map's plane.
    overlay : dict, optional
        A results.json document: each engine's optimum and search path are
        drawn (projected onto the plane; the third gain's value is noted).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tuner.plots import save_figure

    folder.mkdir(parents=True, exist_ok=True)
    kp, ki, kd = (a.ravel() for a in gm.gains())
    cols = {"kp": kp, "ki": ki, "kd": kd, "spectral_radius": gm.radius.ravel(),
            "stable": gm.stable.ravel().astype(float)}
    for key in _COST_METRICS:
        if key in gm.metrics:
            cols[key] = gm.metrics[key].ravel()
    write_csv(folder / "map.csv", cols, force=True)

    fig, ax = plt.subplots(figsize=(7.5, 5.6), dpi=120)
    extent = (gm.x[0], gm.x[-1], gm.y[0], gm.y[-1])
    shown = np.clip(gm.radius, 0.9, 1.1)
    im = ax.imshow(shown, origin="lower", extent=extent, aspect="auto", cmap="RdYlGn_r",
                   vmin=0.9, vmax=1.1, interpolation="nearest")
    fig.colorbar(im, ax=ax, label="spectral radius (clipped to [0.9, 1.1])")
    ax.contour(gm.x, gm.y, gm.radius, levels=[1.0], colors="k", linewidths=2.0)
    if "cost" in gm.metrics and np.any(np.isfinite(gm.metrics["cost"])):
        cost = gm.metrics["cost"]
        lo, hi = np.nanpercentile(cost, [1, 95])
        if hi > lo > 0:
            levels = np.geomspace(lo, hi, 8)
            cs = ax.contour(gm.x, gm.y, cost, levels=levels, colors="tab:blue", linewidths=0.7)
            ax.clabel(cs, fmt="%.3g", fontsize=6)
    for label, px, py in _marks(marks, gm):
        ax.plot(px, py, "*" if "unstable" not in label else "X", ms=12, mec="k",
                color="gold" if "unstable" not in label else "red", label=label)
    if overlay is not None:
        (third, value), = gm.fixed.items()
        for e in overlay.get("engines", []):
            if not e.get("gains"):
                continue
            path = np.array(e.get("path") or [], dtype=float)
            idx = {"kp": 1, "ki": 2, "kd": 3}
            if path.size:
                ax.plot(path[:, idx[gm.x_axis]], path[:, idx[gm.y_axis]], "-", lw=0.8, alpha=0.8)
            g = e["gains"]
            ax.plot(g[gm.x_axis], g[gm.y_axis], "o", ms=7, mec="k",
                    label=f"{entry_label(e)} ({third}={g[third]:.3g})")
    ax.set_xlim(gm.x[0], gm.x[-1])
    ax.set_ylim(gm.y[0], gm.y[-1])
    ax.set_xlabel(gm.x_axis)
    ax.set_ylabel(gm.y_axis)
    (third, value), = gm.fixed.items()
    frac = float(np.mean(gm.stable))
    ax.set_title(f"{gm.name}: {third} = {value:g}; stable {100 * frac:.1f} % (black: exact boundary)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    save_figure(fig, folder / "map.png", force=True)

    doc = {
        "name": gm.name,
        "axes": {"x": {"gain": gm.x_axis, "range": [gm.x[0], gm.x[-1]], "points": len(gm.x)},
                 "y": {"gain": gm.y_axis, "range": [gm.y[0], gm.y[-1]], "points": len(gm.y)}},
        "fixed": gm.fixed,
        "stable_fraction": frac,
        "boundary": [line.tolist() for line in gm.boundary],
        "seconds": gm.seconds,
        "marks": [{"label": lab, gm.x_axis: px, gm.y_axis: py} for lab, px, py in _marks(marks, gm)],
    }
    write_json(folder / "map.json", doc, force=True)


def run_maps(path: str | os.PathLike[str], out_dir: str | os.PathLike[str] | None = None, *,
             overlay: str | os.PathLike[str] | None = None, force: bool = False,
             progress: Callable[[str, int, int], None] | None = None,
             ) -> tuple[Path, list[dict[str, Any]]]:
    """Run a map config (``configs/stability.yaml``); returns the output folder.

    Parameters
    ----------
    path : str or Path
    out_dir : str or Path, optional
        Default ``runs/<name>-<timestamp>/``.
    overlay : str or Path, optional
        A ``results.json`` whose engines are drawn on every map.
    force : bool
    progress : callable, optional
        ``progress(map name, done, total)``.
    """
    from tuner.config import load_map_config
    from tuner.labels import reference_label

    cfg, settings = load_map_config(path)
    doc = None
    if overlay is not None:
        try:
            doc = json.loads(Path(overlay).read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"--overlay {overlay}: cannot read results JSON ({exc})") from None
        if not isinstance(doc, dict) or not isinstance(doc.get("engines"), list):
            raise InputError(f"--overlay {overlay}: not a tuner results.json (no engines list)")
    marks = [(reference_label(cfg.reference.model_dump()), cfg.reference.model_dump())]
    if cfg.unstable is not None:
        marks.append(("paper's unstable Kd", cfg.unstable.model_dump()))
    out = Path(out_dir) if out_dir is not None else default_out_dir(cfg.name)
    summary = []
    with output_folder(out, force=force):
        for i, m in enumerate(cfg.maps):
            fixed = {g: v for g, v in m.fixed.model_dump().items() if v is not None}
            gm = compute_map(m.name, m.x.axis, m.x.range, m.x.points, m.y.axis, m.y.range,
                             m.y.points, fixed, settings, weights=dict(cfg.objective.weights),
                             with_metrics=m.metrics)
            write_map(gm, out / m.name, marks=marks, overlay=doc)
            summary.append({"name": m.name, "stable_fraction": float(np.mean(gm.stable)),
                            "seconds": gm.seconds})
            if progress is not None:
                progress(m.name, i + 1, len(cfg.maps))
        write_json(out / "maps.json", {"config": cfg.model_dump(), "maps": summary}, force=True)
    return out, summary
