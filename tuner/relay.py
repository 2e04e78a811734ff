"""Relay autotuning: the ultimate point and a first-order-plus-delay model from a relay log.

:func:`analyze_relay` reads the log of a relay experiment
(:mod:`tuner.relay_experiment`; columns ``t, u, y`` and optionally ``r``, checked
by :mod:`tuner.logs`) and returns a :class:`RelayAnalysis`:

1. **The cycles.** The relay's two levels are read from ``u`` (with the plan,
   checked against ``rest + bias +- d``); other values may only precede or
   follow the relay (with the plan: ``rest``). A cycle runs from one up-switch
   to the next; a relay stopped because its cycles were done ends its last
   cycle at the stop, where it would have switched up. A cycle is *steady* when
   its period and amplitude agree with the median of the last half of the
   cycles to ``STEADY_RTOL``, or to two samples for the period, or to four
   robust standard deviations of the jitter in that last half or of what the
   measurement noise does to one cycle, whichever is larger (so that noise does
   not count as a transient). The steady cycles are the longest run of them
   that ends with the last cycle; fewer than ``steady_cycles`` is an error that
   says why. A measurement flat at its extreme is clipped (``CLIP_RUN``,
   ``CLIP_FRACTION``): an error too.
2. **The ultimate point.** ``Tu`` is the mean steady period; the amplitude
   ``a = (y_max - y_min)/2`` comes from the *cycle-averaged* waveform: the
   output after each down-switch, averaged over the steady cycles sample by
   sample, has its maximum ``y_max``, the output after each up-switch its
   minimum ``y_min`` (aligned on the switch that precedes each extreme, the
   average keeps the waveform's corners where a smoothing filter would round
   them off, and divides the noise by the square root of the cycles). With the
   relay amplitude ``d = (high - low)/2`` and the hysteresis ``eps``, the
   describing function gives ``Ku = 4 d/(pi sqrt(a^2 - eps^2))``. Standard
   errors: the cycles' spread for ``Tu``, the jackknife over cycles for ``a``
   and ``Ku``.
3. **The model.** When the relay is asymmetric (a bias, or a set-point away from
   the rest output: the mean input over the steady cycles differs from ``rest``
   by at least ``MIN_ASYMMETRY*d``), a model ``K e^{-Ls}/(Ts + 1)`` follows from
   the limit cycle in closed form (:mod:`tuner.limit_cycle`: ``K`` from
   the cycle averages, ``T`` and ``L`` from the half periods and the outputs at
   the switches; jackknife standard errors), and is then refined by
   simulation-error least squares over the whole log with the exact
   zero-order-hold response of :func:`tuner.identify.identify` (fractional
   delay, standard errors from the Jacobian), started from the closed form. The
   log must start with the plant at rest at ``rest``. A symmetric relay around
   the rest output does not determine ``K`` (Berner, Hägglund and Åström 2016):
   no model, and the result says so. The model's own ultimate point (exact, in
   the sampled loop) is reported beside the relay's: it shows the describing
   function's error on this plant.
4. **Gains.** Ziegler–Nichols and Tyreus–Luyben from ``(Ku, Tu)``, AMIGO from
   the model (:mod:`tuner.rules`), each checked on the fitted model in tuner's
   sampled loop at the log's step (:func:`tuner.relay_gains.assess`: the exact
   spectral radius of :mod:`tuner.stability`, the margins and ``Ms`` of
   :mod:`tuner.frequency`). :func:`tuner.relay_gains.hardware_config` hands the
   recommended gains to ``tuner ask``.

The model's plant mapping (:attr:`RelayAnalysis.plant`, delay rounded to whole
samples as :mod:`tuner.identify` writes it) is what an optimiser takes, and
:func:`tuner.relay_gains.assess` checks any gains on it, so gains tuned on the
model are compared with the rules' on the same terms.

Examples
--------
>>> from tuner.relay import analyze_relay
>>> from tuner.relay_experiment import make_relay, simulate_relay
>>> plan = make_relay(h=0.05, setpoint=1.0, amplitude=1.0, bias=0.3, max_duration=60.0,
...                   cycles=6)
>>> truth = {"tf": {"num": [2.0], "den": [1.5, 1.0]}, "delay": 0.4}
>>> res = analyze_relay(simulate_relay(plan, plant=truth).log(), plan)
>>> {k: round(res.model.params[k], 6) for k in ("k", "tau", "delay")}
{'k': 2.0, 'tau': 1.5, 'delay': 0.4}
>>> res.recommended, res.candidates[res.recommended].check.stable
('amigo-pid', True)
"""

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tuner.errors import InputError
from tuner.identify import Identification
from tuner.limit_cycle import fopdt_from_limit_cycle
from tuner.logs import STEP_RTOL, ExperimentLog, as_log, log_from_arrays
from tuner.relay_experiment import MIN_STEADY_CYCLES, RelayExperiment
from tuner.relay_gains import (UltimatePoint, candidates, check_controller, model_ultimate_point,
                               recommend)

__all__ = ["CLIP_FRACTION", "CLIP_RUN", "MIN_ASYMMETRY", "STEADY_RTOL", "Cycle", "Estimate",
           "RelayAnalysis", "analyze_relay", "write_relay"]

#: Cycles agree (are steady) when period and amplitude match to this fraction.
STEADY_RTOL = 0.02
#: This many consecutive samples at the extreme of ``y``, and at least ``CLIP_FRACTION``
#: of a period, mean a clipped measurement.
CLIP_RUN = 3
CLIP_FRACTION = 0.05
#: Least mean input deviation from rest over the steady cycles, as a fraction of ``d``,
#: for a model fit (below it the static gain is not determined).
MIN_ASYMMETRY = 0.05
#: ``u`` equals a relay level to this fraction of the amplitude.
_LEVEL_RTOL = 1e-6
_MAD = 1.4826  # median absolute deviation -> standard deviation (normal noise)
_ROBUST = 4.0  # robust standard deviations a steady cycle may differ by


# -- results -------------------------------------------------------------------

@dataclass(frozen=True)
class Estimate:
    """A value and its standard error."""

    value: float
    stderr: float

    def to_dict(self):
        return {"value": self.value, "stderr": self.stderr}


@dataclass(frozen=True)
class Cycle:
    """One relay cycle, from an up-switch to the next.

    Attributes
    ----------
    start, switch, end : int
        Samples of the up-switch that opens it, of its down-switch and of the next up-switch.
    period, high_time, low_time : float
        Its duration and the time spent high and low (s).
    y_max, y_min : float
        Extremes of the measured output over the cycle.
    steady : bool
        Whether it is one of the steady cycles the estimates use.
    """

    start: int
    switch: int
    end: int
    period: float
    high_time: float
    low_time: float
    y_max: float
    y_min: float
    steady: bool

    @property
    def amplitude(self):
        """``(y_max - y_min)/2`` of this cycle alone."""
        return 0.5 * (self.y_max - self.y_min)

    def to_dict(self):
        return {**self.__dict__, "amplitude": self.amplitude}


@dataclass(frozen=True)
class RelayAnalysis:
    """What a relay log says (see the module docstring).

    Attributes
    ----------
    log : str
        The log's name.
    dt : float
        Its sample time (s).
    high, low, rest : float
        Relay levels and the output at rest.
    amplitude_d, bias : float
        ``d = (high - low)/2`` and ``(high + low)/2 - rest``.
    hysteresis : float
    cycles : tuple of Cycle
        Every complete cycle; the steady ones are marked.
    noise_std : float
        Measurement noise estimated from the output's second differences (robust).
    tu, amplitude, ku : Estimate
        Ultimate period (s), the output's amplitude and the ultimate gain.
    y_max, y_min : float
        Extremes of the cycle-averaged output.
    high_time, low_time : Estimate
        Mean time the relay spends high and low per steady cycle (s).
    limit_cycle_model : dict of str to Estimate, or None
        ``k, tau, delay`` of the closed-form limit-cycle analysis.
    model : tuner.identify.Identification or None
        The first-order-plus-delay model refined over the log (deviations from rest).
    model_note : str or None
        Why there is no model, or why it gets no AMIGO gains.
    model_ultimate : tuner.relay_gains.UltimatePoint or None
        ``Ku, Tu`` of the fitted model's P-only loop at ``dt``, exactly: how far the
        describing function's ``(Ku, Tu)`` is from the model's.
    candidates : dict of str to tuner.relay_gains.Candidate
        Rule name (``"amigo-pid"``, ...) -> gains and their check on the model.
    recommended : str
        The candidate handed to ``tuner ask`` (:func:`tuner.relay_gains.recommend`).
    controller : dict
        The controller settings of the checks (``integral``, ...).
    notes : tuple of str
        Remarks on the experiment (a hysteresis below the noise, ...).
    """

    log: str
    dt: float
    high: float
    low: float
    rest: float
    amplitude_d: float
    bias: float
    hysteresis: float
    cycles: tuple
    noise_std: float
    tu: Estimate
    amplitude: Estimate
    ku: Estimate
    y_max: float
    y_min: float
    high_time: Estimate
    low_time: Estimate
    limit_cycle_model: dict | None
    model: Identification | None
    model_note: str | None
    model_ultimate: UltimatePoint | None
    candidates: dict
    recommended: str
    controller: dict
    notes: tuple = ()
    y_model: np.ndarray | None = field(default=None, repr=False)

    @property
    def steady(self):
        """The steady cycles."""
        return tuple(c for c in self.cycles if c.steady)

    @property
    def plant(self):
        """The model as a plant mapping (``Plant.from_config``; delay in whole samples), or None."""
        return None if self.model is None else self.model.plant

    def to_dict(self):
        """Plain dict for JSON."""
        model = None
        if self.model is not None:
            m = self.model
            model = {"plant": m.plant, "params": dict(m.params), "stderr": dict(m.stderr),
                     "fit_percent": m.fit_percent, "rounded_fit_percent": m.rounded_fit_percent,
                     "delay_samples": m.delay_samples, "at_bound": list(m.at_bound),
                     "note": "parameters of y = y0 + model(u - rest); delay exact in params, "
                             "rounded to samples in plant"}
        lc = None if self.limit_cycle_model is None else {
            k: v.to_dict() for k, v in self.limit_cycle_model.items()}
        return {
            "log": self.log, "dt": self.dt,
            "relay": {"high": self.high, "low": self.low, "rest": self.rest,
                      "amplitude": self.amplitude_d, "bias": self.bias,
                      "hysteresis": self.hysteresis},
            "ku": self.ku.to_dict(), "tu": self.tu.to_dict(),
            "amplitude": self.amplitude.to_dict(), "y_max": self.y_max, "y_min": self.y_min,
            "high_time": self.high_time.to_dict(), "low_time": self.low_time.to_dict(),
            "noise_std": self.noise_std,
            "cycles": [c.to_dict() for c in self.cycles],
            "steady_cycles": len(self.steady),
            "limit_cycle_model": lc, "model": model, "model_note": self.model_note,
            "model_ultimate": None if self.model_ultimate is None else dict(
                self.model_ultimate.__dict__),
            "candidates": {k: c.to_dict() for k, c in self.candidates.items()},
            "recommended": self.recommended, "controller": dict(self.controller),
            "notes": list(self.notes),
        }


# -- reading the log -------------------------------------------------------------

def _plan(experiment):
    if experiment is None or isinstance(experiment, RelayExperiment):
        return experiment
    raise TypeError(f"experiment: expected a RelayExperiment or None "
                    f"(got {type(experiment).__name__})")


def _segment(log, plan):
    """``(high, low, first, stop, at_high)``: the levels, the relay's samples
    ``first:stop`` and which samples are at the high level.

    With the plan, the levels are its own and samples outside the relay must be at
    ``rest``; without, the levels are the extremes of ``u`` and samples between them
    may precede or follow the relay (a rest value).
    """
    u = np.asarray(log.u, dtype=float)
    high, low = (float(u.max()), float(u.min())) if plan is None else (plan.high, plan.low)
    if high == low:
        raise InputError(f"{log.name}: column u: the relay never switched (u stays at {high!r})")
    tol = _LEVEL_RTOL * (high - low)
    at_high, at_low = np.abs(u - high) <= tol, np.abs(u - low) <= tol
    relay = at_high | at_low
    if not np.any(relay):
        raise InputError(f"{log.name}: column u: never at a relay level ({low!r} or {high!r}); "
                         "is this the log of this relay experiment?")
    first, stop = int(np.argmax(relay)), int(len(u) - np.argmax(relay[::-1]))
    off = np.flatnonzero(~relay[first:stop]) + first
    if plan is not None:  # outside the relay: only the rest value
        off = np.concatenate((off, np.flatnonzero(~relay & (np.abs(u - plan.rest) > tol))))
    if off.size:
        i = int(off.min())
        where = "while the relay runs" if first <= i < stop else f"nor the rest value {plan.rest!r}"
        raise InputError(f"{log.name}: row {i + 1}, column u: {u[i]!r} is not a relay level "
                         f"({low!r} or {high!r}) {where}; not a log of this relay")
    if np.all(at_high[first:stop]) or np.all(at_low[first:stop]):
        level = high if at_high[first] else low
        raise InputError(f"{log.name}: column u: the relay never switched (u stays at {level!r}): "
                         "the output never crossed the set-point's hysteresis band; is the "
                         "set-point between what the two levels reach?")
    return high, low, first, stop, at_high


def _check_clipped(log, cycles):
    """Refuse a measurement that sits at its extreme over the cycles (not the dead time
    from rest) for CLIP_RUN samples in a row and CLIP_FRACTION of a period: a saturated
    sensor, not the few equal samples a coarse quantisation leaves at a peak."""
    first, stop = cycles[0].start, cycles[-1].end
    period = np.median([c.end - c.start for c in cycles])
    need = max(CLIP_RUN, math.ceil(CLIP_FRACTION * period))
    y = np.asarray(log.y[first:stop], dtype=float)
    for value, name in ((float(y.max()), "maximum"), (float(y.min()), "minimum")):
        at = np.concatenate(([False], y == value, [False])).astype(int)
        edges = np.flatnonzero(np.diff(at))
        runs = edges[1::2] - edges[::2]
        if runs.size and runs.max() >= need:
            i = int(edges[::2][np.argmax(runs)]) + first
            raise InputError(f"{log.name}: row {i + 1}, column y: clipped: {int(runs.max())} "
                             f"samples in a row at the {name} {value!r} (a saturated sensor or "
                             "process): the oscillation's amplitude is unknown; lower the relay "
                             "amplitude")


def _cycles(log, plan, at_high, first, stop):
    """Every complete cycle (up-switch to up-switch), not yet marked steady; ``at_high``
    says which samples are at the high level."""
    is_high = at_high[first:stop]
    change = np.flatnonzero(is_high[1:] != is_high[:-1]) + 1 + first
    ups = [int(k) for k in change if at_high[k]]
    downs = [int(k) for k in change if not at_high[k]]
    if (plan is not None and stop < len(log) and not is_high[-1]
            and plan.setpoint - log.y[stop] > plan.hysteresis):
        ups.append(stop)  # the relay stopped where it would have switched up: cycles done
    if len(ups) < 2:
        raise InputError(f"{log.name}: no complete relay cycle: u switched {change.size} time(s) "
                         f"and a cycle is up-switch to up-switch; run the relay longer")
    y, dt = np.asarray(log.y, dtype=float), log.dt
    out = []
    for a, b in zip(ups[:-1], ups[1:]):
        sw = next(k for k in downs if a < k < b)
        out.append(Cycle(start=a, switch=sw, end=b, period=(b - a) * dt, high_time=(sw - a) * dt,
                         low_time=(b - sw) * dt, y_max=float(y[a:b].max()),
                         y_min=float(y[a:b].min()), steady=False))
    return out


def _spread(values):
    """Robust standard deviation: the median absolute deviation, scaled for normal noise."""
    return _MAD * float(np.median(np.abs(values - np.median(values))))


def _jitter(values):
    """Robust standard deviation of cycle-to-cycle noise, from successive differences."""
    return _spread(np.diff(values)) / math.sqrt(2.0) if values.size > 2 else 0.0


def _mark_steady(cycles, y, dt, noise):
    """The cycles with the steady ones marked (see the module docstring), and the
    reference period and amplitude with their tolerances. Besides the jitter seen in
    the last half, the tolerances allow for what the measurement noise does to one
    cycle: its extreme moves by about the noise, its switches by the noise over the
    output's slope there."""
    periods = np.array([c.period for c in cycles])
    amps = np.array([c.amplitude for c in cycles])
    ref = slice(len(cycles) // 2, None)
    p_ref, a_ref = float(np.median(periods[ref])), float(np.median(amps[ref]))
    slope = float(np.median([abs(y[k] - y[k - 1]) for c in cycles for k in (c.start, c.switch)]))
    late = math.sqrt(2.0) * noise / slope * dt if slope > 0 else 0.0  # two switches per period
    p_tol = max(STEADY_RTOL * p_ref, 2.0 * dt, _ROBUST * max(_jitter(periods[ref]), late))
    a_tol = max(STEADY_RTOL * a_ref, _ROBUST * max(_jitter(amps[ref]), noise))
    # (periods are whole samples: the slack keeps "two samples" from failing by a rounding)
    alike = (np.abs(periods - p_ref) <= p_tol * (1 + 1e-9)) & (np.abs(amps - a_ref) <= a_tol)
    n = 0
    while n < len(cycles) and alike[len(cycles) - 1 - n]:
        n += 1
    first = len(cycles) - n
    return [Cycle(**{**c.__dict__, "steady": i >= first}) for i, c in enumerate(cycles)], \
        (p_ref, p_tol, a_ref, a_tol)


def _noise_std(y):
    """Robust noise standard deviation from second differences (6 sigma^2 for white noise)."""
    if y.size < 3:
        return 0.0
    return _spread(np.diff(y, 2)) / math.sqrt(6.0)


def _chatter(cycles, dt, noise, eps):
    """A note when the relay chatters (half periods of one or two samples)."""
    shortest = min(min(c.high_time, c.low_time) for c in cycles)
    if shortest > 2.5 * dt:
        return None
    return (f"the relay chatters (a half period of {round(shortest / dt)} sample(s)): the "
            f"hysteresis {eps!r} is below the measurement noise (std about {noise:.3g}); "
            "raise it to 2-3 noise standard deviations")


def _extremes(y, cycles):
    """``(y_max, y_min)`` of the cycle-averaged output (see the module docstring)."""
    lo_len = min(c.end - c.switch for c in cycles)
    hi_len = min(c.switch - c.start for c in cycles)
    after_down = np.mean([y[c.switch:c.switch + lo_len] for c in cycles], axis=0)
    after_up = np.mean([y[c.start:c.start + hi_len] for c in cycles], axis=0)
    return float(after_down.max()), float(after_up.min())


def _mean(values):
    v = np.asarray(values, dtype=float)
    se = float(np.std(v, ddof=1) / math.sqrt(v.size)) if v.size > 1 else math.nan
    return Estimate(float(v.mean()), se)


def _jackknife(fun, n):
    """``fun(keep)`` over all cycles and leaving each out: ``(value, stderr)`` per output."""
    full = np.atleast_1d(np.asarray(fun(np.arange(n)), dtype=float))
    if n < 2:
        return [Estimate(float(v), math.nan) for v in full]
    parts = np.array([np.atleast_1d(fun(np.delete(np.arange(n), i))) for i in range(n)],
                     dtype=float)
    se = np.sqrt((n - 1) / n * np.sum((parts - parts.mean(axis=0)) ** 2, axis=0))
    return [Estimate(float(v), float(s)) for v, s in zip(full, se)]


def _ku(d, eps, a):
    if not a > eps:
        raise InputError(f"amplitude: the output's amplitude {a:.6g} is not above the "
                         f"hysteresis {eps!r}; Ku = 4d/(pi sqrt(a^2 - eps^2)) is undefined")
    return 4.0 * d / (math.pi * math.sqrt(a * a - eps * eps))


# -- the model -------------------------------------------------------------------

def _closed_form(log, steady, high, low, rest, y0):
    """Jackknifed ``k, tau, delay`` of the limit cycle, or None."""
    u = np.asarray(log.u, dtype=float) - rest
    y = np.asarray(log.y, dtype=float) - y0

    def estimate(keep):
        cs = [steady[i] for i in keep]
        span = np.concatenate([np.arange(c.start, c.end) for c in cs])
        k = float(np.mean(y[span]) / np.mean(u[span]))
        sol = fopdt_from_limit_cycle(np.mean([c.high_time for c in cs]),
                                     np.mean([c.low_time for c in cs]), high - rest, low - rest,
                                     float(np.mean([y[c.start] for c in cs])),
                                     float(np.mean([y[c.switch] for c in cs])), k)
        return (k, math.nan, math.nan) if sol is None else (k, sol.tau, sol.delay)

    try:
        values = _jackknife(estimate, len(steady))
    except ValueError:  # the levels cannot produce this cycle for the estimated k
        return None
    if not all(math.isfinite(v.value) for v in values):
        return None
    return dict(zip(("k", "tau", "delay"), values))


def _model(log, steady, high, low, rest, d):
    """``(closed_form, identification, note)`` of the first-order-plus-delay model;
    the note says why there is none, or why it gets no AMIGO gains."""
    from tuner.identify import identify

    u = np.asarray(log.u, dtype=float) - rest
    span = np.concatenate([np.arange(c.start, c.end) for c in steady])
    mean_u = float(np.mean(u[span]))
    if abs(mean_u) < MIN_ASYMMETRY * d:
        return None, None, (
            f"no model: the steady cycles' mean input differs from rest by {mean_u:.3g}, less "
            f"than {MIN_ASYMMETRY:g} d: a relay symmetric about the rest output does not "
            "determine the static gain; run it with a bias (an asymmetric relay)")
    closed = _closed_form(log, steady, high, low, rest, float(log.y[0]))
    start = None if closed is None else {"tau": closed["tau"].value, "delay": closed["delay"].value}
    ident = identify(log_from_arrays(log.t, u, log.y), "fopdt", start=start)
    p = ident.params
    if not (p["k"] > 0 and p["tau"] > 0 and p["delay"] > 0):
        return closed, ident, (
            f"the fitted model (k {p['k']:.4g}, tau {p['tau']:.4g}, delay {p['delay']:.4g}) is "
            "not a first-order-plus-delay process of positive gain and delay: no AMIGO gains")
    return closed, ident, None


def _model_ultimate(plant, h):
    """The model's exact ultimate point, or None when its P-only loop has none."""
    try:
        return model_ultimate_point(plant, h)
    except ValueError:  # never stable, or stable for every gain: no ultimate point
        return None


def analyze_relay(log: ExperimentLog | str | os.PathLike[str],
                  experiment: RelayExperiment | None = None, *,
                  steady_cycles: int = MIN_STEADY_CYCLES,
                  controller: Mapping[str, Any] | None = None, tune: bool = False) -> RelayAnalysis:
    """Ultimate point, model and gains from a relay log (see the module docstring).

    Parameters
    ----------
    log : ExperimentLog or path
        The relay experiment's log ``t, u, y`` (``r`` ignored), from rest.
    experiment : RelayExperiment, optional
        The plan the log was run with: its levels are checked against ``u``, its
        hysteresis corrects ``Ku`` and its ``rest`` is the input at rest. Without
        it the hysteresis is 0, ``u`` is the deviation from rest (0) as
        :mod:`tuner.logs` has it, and the levels are read from ``u``.
    steady_cycles : int
        Fewest steady cycles to estimate from (at least 2).
    controller : mapping, optional
        Controller settings of the gains' checks
        (:data:`tuner.relay_gains.CONTROLLER_SETTINGS`; default ``{"integral": "trapezoid"}``).
    tune : bool
        Also tune PI and PID on the fitted model with :func:`tuner.design.tune`
        (``Ms <= 1.4``, the load IAE): candidates ``tune-pi`` and ``tune-pid``, preferred
        to the rules when they pass the hand-off's check (a few seconds more).

    Returns
    -------
    RelayAnalysis

    Raises
    ------
    InputError
        One line naming the log and the problem: not a relay log, a relay that
        never switched, no complete cycle, too few steady cycles (and why), a
        clipped measurement, a sample time other than the plan's ``h``; the
        checks of :func:`tuner.logs.read_log` (irregular time, ...) for a path.
    """
    plan = _plan(experiment)
    if isinstance(steady_cycles, bool) or not isinstance(steady_cycles, int) or steady_cycles < 2:
        raise InputError(f"steady_cycles: must be an integer >= 2 (got {steady_cycles!r})")
    controller = check_controller(controller)
    log = as_log(log, "log")
    if plan is not None and not math.isclose(log.dt, plan.h, rel_tol=STEP_RTOL):
        raise InputError(f"{log.name}: sample time {log.dt!r} s differs from the relay's "
                         f"h = {plan.h!r} s")
    rest, eps = (0.0, 0.0) if plan is None else (plan.rest, plan.hysteresis)
    high, low, first, stop, at_high = _segment(log, plan)
    d = 0.5 * (high - low)
    y = np.asarray(log.y, dtype=float)
    cycles = _cycles(log, plan, at_high, first, stop)
    _check_clipped(log, cycles)
    noise = _noise_std(y[cycles[0].start:cycles[-1].end])
    cycles, (p_ref, p_tol, a_ref, a_tol) = _mark_steady(cycles, y, log.dt, noise)
    steady = [c for c in cycles if c.steady]
    chatter = _chatter(cycles, log.dt, noise, eps)
    if len(steady) < steady_cycles:
        why = chatter or (f"periods {', '.join(f'{c.period:.4g}' for c in cycles[-6:])} s and "
                          f"amplitudes {', '.join(f'{c.amplitude:.4g}' for c in cycles[-6:])} "
                          f"(steady: within {p_tol:.3g} s of {p_ref:.4g} s and {a_tol:.3g} of "
                          f"{a_ref:.4g})")
        raise InputError(f"{log.name}: {len(steady)} steady cycle(s) of {len(cycles)}; the "
                         f"analysis needs {steady_cycles}: {why}; run more cycles")
    n = len(steady)

    def point(keep):
        y_max, y_min = _extremes(y, [steady[i] for i in keep])
        a = 0.5 * (y_max - y_min)
        return a, _ku(d, eps, a), y_max, y_min

    amp, ku, y_max, y_min = _jackknife(point, n)
    tu = _mean([c.period for c in steady])
    closed, model, note = _model(log, steady, high, low, rest, d)
    plant = None if model is None else model.plant
    ultimate = None if plant is None else _model_ultimate(plant, log.dt)
    found = candidates(ku.value, tu.value, model=None if plant is None or note else model.params,
                       plant=plant, h=log.dt, controller=controller, tune=tune)
    notes = tuple(x for x in (chatter,) if x)
    return RelayAnalysis(
        log=log.name, dt=log.dt, high=high, low=low, rest=rest, amplitude_d=d,
        bias=0.5 * (high + low) - rest, hysteresis=eps, cycles=tuple(cycles), noise_std=noise,
        tu=tu, amplitude=amp, ku=ku, y_max=y_max.value, y_min=y_min.value,
        high_time=_mean([c.high_time for c in steady]),
        low_time=_mean([c.low_time for c in steady]),
        limit_cycle_model=closed, model=model, model_note=note,
        model_ultimate=ultimate,
        candidates=found, recommended=recommend(found), controller=controller, notes=notes,
        y_model=None if model is None else model.y_fit)


def write_relay(result: RelayAnalysis, out: str | os.PathLike[str], log: ExperimentLog, *,
                force: bool = False) -> Path:
    """Write ``relay.json``, ``hardware.yaml``, ``relay.png`` and, with a model,
    ``model.yaml`` into the folder ``out`` (marked incomplete until all are written,
    each written atomically; an existing folder is refused without ``force``).

    Returns
    -------
    Path
        The folder.
    """
    from tuner.identify import model_yaml
    from tuner.io import output_folder, write_json, write_text
    from tuner.plots import plot_relay
    from tuner.relay_gains import hardware_yaml

    with output_folder(out, force=force) as folder:
        write_json(folder / "relay.json", result.to_dict(), force=force)
        if result.model is not None:
            write_text(folder / "model.yaml", model_yaml(result.model, log.name), force=force)
        write_text(folder / "hardware.yaml", hardware_yaml(result, log.name), force=force)
        plot_relay(result, log, folder / "relay.png", force=force)
    return folder
