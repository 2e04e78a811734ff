"""Step-response and tracking metrics (SPEC section 3), defined once.

Every metric is a function of one sampled trajectory: sample times ``t_k = k*h``
(``k = 0 .. N``), positions ``x_k``, reference ``ref_k`` and applied wheel-speed
commands ``w``. The batch kernel in :mod:`tuner.simulator` accumulates the same
quantities on the fly; :func:`from_accumulators` turns those into the same
numbers, and the tests check both forms against each other.

Definitions (``Delta = ref_N - x_0`` is the step, ``s = sign(Delta)``):

overshoot
    ``max(0, max_k s*(x_k - ref_k)) / |Delta| * 100`` (%). For a step this is
    SPEC's ``(max x - R)/(R - x_0)*100``; for a moving reference it is the
    largest lead of the robot over the reference, relative to the step.
peak_time
    First sample time of that maximum.
settling_time
    First sample time after which ``|ref_k - x_k| <= band*|Delta|`` holds to the
    end; 0 if always inside; ``None`` (with ``settled = False``) if outside at the
    last sample.
rise_time
    Time from first reaching 10 % to first reaching 90 % of the step
    (``s*(x_k - x_0) >= 0.1*|Delta|`` and ``0.9*|Delta|``); ``None`` if never.
steady_state_error
    ``|ref_N - x_N|``.
iae, ise, itae
    ``h*sum |e_k|``, ``h*sum e_k^2``, ``h*sum t_k*|e_k|`` over ``k = 0 .. N-1``
    (left rectangle: ``e_k`` holds over ``[t_k, t_{k+1})``), ``e_k = ref_k - x_k``.
effort, peak_w, w_std
    ``h*sum |w|``, ``max |w|`` and the standard deviation of ``w`` over the ``N``
    applied commands.
saturation
    Fraction of the ``N`` steps on which the wheel-speed limit was active.
tracking
    ``h*sum (x_k - x_target_k)^2`` over ``k = 0 .. N-1`` (as ISE): the distance
    to a target response (:mod:`tuner.target`); only where an objective has a
    target (:func:`tracking_error`).

Conventions for overshoot, settling and rise (``convention=``):

``"reference"`` (default)
    As above: against the reference (SPEC section 3).
``"final-value"``
    python-control's ``step_info``: against the final value ``y_f = x_N``, step
    ``y_f - x_0``, settled once ``|x - y_f| < band*|y_f - x_0|`` to the end.
``"peak-error"``
    MATLAB's ``stepinfo``: as ``"final-value"``, but settled once
    ``|x - y_f| <= band*max_k |x_k - y_f|`` (2 % of the peak error) to the end.

When the steady-state error vanishes (``x_N == ref_N``, constant reference) the
first two agree; when the largest error is the initial one (overshoot below
100 %) the last two agree on settling as well.
"""

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "CONSTRAINABLE",
    "CONVENTIONS",
    "FREQUENCY_METRICS",
    "TIME_CONSTRAINTS",
    "WEIGHTED_FREQUENCY_METRICS",
    "METRIC_NAMES",
    "TARGET_METRICS",
    "Metrics",
    "compute_metrics",
    "from_accumulators",
    "step_scale",
    "tracking_error",
]

CONVENTIONS = ("reference", "final-value", "peak-error")

#: Frequency-domain metrics of a loop's linear part (computed by tuner.frequency and
#: tuner.stability, not from trajectories); objectives can constrain all of them.
FREQUENCY_METRICS = ("gain_margin", "phase_margin", "ms", "mt", "mks")
#: The frequency-domain metrics an objective can weight (smaller is better).
WEIGHTED_FREQUENCY_METRICS = ("ms", "mt")
#: Metrics of the simulated response an objective can bound (a never-reached settling or
#: rise time counts as the horizon, the least it could be).
TIME_CONSTRAINTS = ("overshoot", "settling_time", "rise_time", "peak_w")
#: Every metric an objective can constrain.
CONSTRAINABLE = FREQUENCY_METRICS + TIME_CONSTRAINTS

#: Metrics of the distance to a target response (:mod:`tuner.target`); an objective
#: with a ``target`` weights them. Computed from trajectories (:func:`tracking_error`).
TARGET_METRICS = ("tracking",)

METRIC_NAMES = (
    "overshoot",
    "peak_time",
    "settling_time",
    "rise_time",
    "steady_state_error",
    "iae",
    "ise",
    "itae",
    "effort",
    "peak_w",
    "w_std",
    "saturation",
)

#: Absolute error (in units of the step) beyond which a run counts as diverged.
DIVERGENCE_LIMIT = 1e6


@dataclass(frozen=True)
class Metrics:
    """Metrics of one closed-loop run (see the module docstring for definitions).

    ``settling_time`` and ``rise_time`` are ``None`` when never reached;
    ``settled`` says whether the response is inside the band at the end;
    ``diverged`` flags runs whose error left ``1e6`` steps or became non-finite.
    The frequency-domain metrics (:data:`FREQUENCY_METRICS`) are ``None`` unless
    asked for (``simulate(..., margins=True)``, or an objective that uses them);
    ``tracking`` is ``None`` unless an objective with a target computed it.
    """

    overshoot: float
    peak_time: float
    settling_time: float | None
    rise_time: float | None
    steady_state_error: float
    iae: float
    ise: float
    itae: float
    effort: float
    peak_w: float
    w_std: float
    saturation: float
    settled: bool
    diverged: bool
    gain_margin: float | None = None
    phase_margin: float | None = None
    ms: float | None = None
    mt: float | None = None
    mks: float | None = None
    tracking: float | None = None

    def to_dict(self):
        """Plain dict for JSON: non-finite floats become ``None``; the frequency-domain
        and target metrics appear only when they were computed."""
        out = {}
        for key, value in asdict(self).items():
            if key in FREQUENCY_METRICS + TARGET_METRICS and value is None:
                continue
            if isinstance(value, float) and not np.isfinite(value):
                value = None
            out[key] = value
        return out


def step_scale(ref_final: float, x0: float) -> float:
    """``|ref_N - x_0|``, the size the step-relative metrics are measured against.

    A reference that does not move (a pure disturbance-rejection run) has no
    step: the metrics then use a unit step, so overshoot is the largest lead in
    percent of one output unit and the settling band is ``band`` output units.
    """
    size = abs(float(ref_final) - float(x0))
    return size if size > 0 else 1.0


def _check_convention(convention):
    if convention not in CONVENTIONS:
        raise ValueError(
            f"unknown metrics convention {convention!r}; expected one of {', '.join(CONVENTIONS)}"
        )


def compute_metrics(t: ArrayLike, x: ArrayLike, ref: ArrayLike, w: ArrayLike, band: float = 0.02,
                    convention: str = "reference", saturation: float = 0.0,
                    size: float | None = None) -> "Metrics":
    """Metrics of one sampled trajectory.

    Parameters
    ----------
    t, x, ref : array_like, shape (N + 1,)
        Sample times (uniform spacing ``h``), positions and reference.
    w : array_like, shape (N + 1,) or (N,)
        Wheel-speed commands; only the first ``N`` (the applied ones) are used.
    band : float
        Settling band as a fraction of the step (default 2 %).
    convention : {"reference", "final-value", "peak-error"}
        Which target overshoot, settling and rise are measured against.
    saturation : float
        Fraction of steps on which the actuator limit was active (known only to
        the simulator, which sees the unsaturated demand).
    size : float, optional
        The step the reference convention's relative metrics and the divergence test
        are measured against; default ``|ref_N - x_0|`` (:func:`step_scale`). A
        cascade's inner loop is measured against its set-point's excursion
        (:mod:`tuner.network_sim`). 0 is a unit step.

    Returns
    -------
    Metrics
    """
    _check_convention(convention)
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    ref = np.asarray(ref, dtype=float)
    n = x.shape[0] - 1
    if n < 1 or t.shape != x.shape or ref.shape != x.shape:
        raise ValueError("t, x and ref must be 1-D arrays of the same length >= 2")
    h = t[1] - t[0]
    w = np.asarray(w, dtype=float)[:n]
    x0 = x[0]
    e = ref - x
    err = np.abs(e)
    scale = step_scale(ref[-1], x0) if size is None else (float(size) if size > 0 else 1.0)
    with np.errstate(invalid="ignore", over="ignore"):
        diverged = bool(not np.isfinite(x[-1]) or np.nanmax(err) > DIVERGENCE_LIMIT * scale)

        if convention == "reference":
            step = ref[-1] - x0
            target = ref
            size = scale
        else:
            step = x[-1] - x0
            target = np.full_like(x, x[-1])
            size = abs(step)
        sgn = 1.0 if step >= 0 else -1.0
        lead = sgn * (x - target)
        k_peak = int(np.argmax(lead)) if np.all(np.isfinite(lead)) else int(np.nanargmax(lead))
        overshoot = max(0.0, float(lead[k_peak])) / size * 100.0

        dist = np.abs(x - target)
        if convention == "reference":
            outside = dist > band * size
        elif convention == "final-value":
            outside = dist >= band * size
        else:
            outside = dist > band * np.nanmax(dist)
        outside |= ~np.isfinite(x)
        idx = np.flatnonzero(outside)
        if idx.size == 0:
            settling, settled = 0.0, True
        elif idx[-1] == n:
            settling, settled = None, False
        else:
            settling, settled = float(t[idx[-1] + 1]), True

        progress = sgn * (x - x0)
        hit10 = np.flatnonzero(progress >= 0.1 * size)
        hit90 = np.flatnonzero(progress >= 0.9 * size)
        rise = float(t[hit90[0]] - t[hit10[0]]) if hit10.size and hit90.size else None

        ea = err[:n]
        return Metrics(
            overshoot=float(overshoot),
            peak_time=float(t[k_peak]),
            settling_time=settling,
            rise_time=rise,
            steady_state_error=float(err[-1]),
            iae=float(h * np.sum(ea)),
            ise=float(h * np.sum(ea * ea)),
            itae=float(h * np.sum(t[:n] * ea)),
            effort=float(h * np.sum(np.abs(w))),
            peak_w=float(np.max(np.abs(w))),
            w_std=float(np.std(w)),
            saturation=float(saturation),
            settled=settled,
            diverged=diverged,
        )


def tracking_error(x: ArrayLike, target: ArrayLike, h: float) -> float | np.ndarray:
    """``h*sum_k (x_k - target_k)^2`` over ``k = 0 .. N-1``: the ``tracking`` metric.

    Parameters
    ----------
    x : array_like, shape (N + 1,) or (runs, N + 1)
        Trajectories (one per row).
    target : array_like, shape (N + 1,)
        The target response at the same samples.
    h : float
        Sample spacing (s).

    Returns
    -------
    float or ndarray
        One value per trajectory; ``inf`` where a run overflowed.

    Examples
    --------
    >>> tracking_error([0.0, 1.0, 2.0], [0.0, 0.5, 0.0], 0.1)   # the last sample is not summed
    0.025
    """
    x = np.asarray(x, dtype=float)
    target = np.asarray(target, dtype=float)
    if x.shape[-1] != target.shape[0] or target.ndim != 1:
        raise ValueError(f"tracking: target of {target.shape} samples for trajectories of "
                         f"{x.shape[-1]}")
    with np.errstate(over="ignore", invalid="ignore"):
        d = x[..., :-1] - target[:-1]
        out = h * np.sum(d * d, axis=-1)
    out = np.where(np.isnan(out), np.inf, out)
    return float(out) if out.ndim == 0 else out


def _std(mean, mean_sq):
    return np.sqrt(np.maximum(mean_sq - mean * mean, 0.0))


def from_accumulators(acc: np.ndarray, n: int, h: float, ref_final: float, x0: float,
                      names: Sequence[str] | None = None,
                      size: ArrayLike | None = None) -> dict[str, np.ndarray]:
    """Metric arrays from the batch kernel's per-run accumulators.

    Parameters
    ----------
    acc : ndarray, shape (runs, len(ACC))
        Accumulators written by the batch kernel (columns named in ``ACC``).
    n : int
        Number of steps ``N``.
    h : float
        Controller step (s).
    ref_final, x0 : float or ndarray of shape (runs,)
        Final reference ``ref_N`` and initial position ``x_0`` (of every run, or each
        run's).
    names : iterable of str, optional
        The metrics to compute (default: all of :data:`METRIC_NAMES`); fewer
        names mean fewer passes over arrays as long as the batch.
    size : ndarray of shape (runs,), optional
        The step each run's relative metrics are measured against, where it is not
        ``|ref_final - x0|`` (a cascade's inner loop, :mod:`tuner.network_sim`); 0 is a
        unit step.

    Returns
    -------
    dict of str to ndarray
        One array per name asked for, plus boolean ``settled`` and
        ``diverged``. Never-reached times are NaN (and ``settled`` False).
    """
    a = {name: acc[:, i] for i, name in enumerate(ACC)}
    if size is not None or np.ndim(ref_final) or np.ndim(x0):  # per run (a cascade's)
        if size is None:
            size = np.abs(np.asarray(ref_final, dtype=float) - np.asarray(x0, dtype=float))
        size = np.where(np.asarray(size) > 0, size, 1.0)
    else:
        size = step_scale(ref_final, x0)
    formulas = {
        "overshoot": lambda: np.maximum(a["lead_max"], 0.0) / size * 100.0,
        "peak_time": lambda: a["k_peak"] * h,
        # k_out is the last sample outside the band, -1 if none: settled at 0 s
        "settling_time": lambda: np.where(a["k_out"] < n, (a["k_out"] + 1.0) * h, np.nan),
        "rise_time": lambda: np.where(np.isfinite(a["k10"]) & np.isfinite(a["k90"]),
                                      (a["k90"] - a["k10"]) * h, np.nan),
        "steady_state_error": lambda: np.abs(ref_final - a["x_final"]),
        "iae": lambda: a["iae"] * h,
        "ise": lambda: a["ise"] * h,
        "itae": lambda: a["itae"] * (h * h),
        "effort": lambda: a["effort"] * h,
        "peak_w": lambda: a["peak_w"].copy(),
        "w_std": lambda: _std(a["w_sum"] / n, a["w_sq"] / n),
        "saturation": lambda: a["n_sat"] / n,
    }
    with np.errstate(invalid="ignore", over="ignore"):
        out = {name: formulas[name]() for name in (METRIC_NAMES if names is None else names)}
        out["settled"] = a["k_out"] < n
        out["diverged"] = ~np.isfinite(a["x_final"]) | ~(a["err_max"] <= DIVERGENCE_LIMIT * size)
    return out


#: Column names of the batch kernel's accumulator array, in order.
ACC = (
    "lead_max",
    "k_peak",
    "k_out",
    "k10",
    "k90",
    "iae",
    "ise",
    "itae",
    "effort",
    "peak_w",
    "w_sum",
    "w_sq",
    "n_sat",
    "x_final",
    "err_max",
)
