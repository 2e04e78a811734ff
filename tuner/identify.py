"""Identification: continuous plant models fitted to an open-loop log by simulation error.

Models (time in s, ``theta`` the input delay):

=====================  ================================================  =======================
name                   transfer function                                 parameters
=====================  ================================================  =======================
``integrator``         ``k/s``                                           ``k``
``integrator-delay``   ``k e^{-theta s}/s``                              ``k, delay``
``fopdt``              ``k e^{-theta s}/(tau s + 1)``                    ``k, tau, delay``
``sopdt``              ``k e^{-theta s}/((tau1 s + 1)(tau2 s + 1))``     ``k, tau1, tau2, delay``
=====================  ================================================  =======================

plus the output offset ``y0`` (below). ``auto`` fits all four and keeps the one of
least BIC, ``n ln(RSS/n) + p ln n`` with ``p`` the number of estimated parameters
(``y0`` included): BIC rather than AIC because its penalty grows with the log's
length, so a long log does not buy a lag or a delay the data do not need.

What is exact
-------------
Each candidate is simulated exactly as the log was sampled: the input is held
over ``[t_k, t_{k+1})`` (zero-order hold, :mod:`tuner.logs`) and the continuous
model is integrated exactly over each interval, delay included. A delay
``theta = n*dt + f`` with ``0 <= f < dt`` splits each interval into a part
driven by ``u_{k-n-1}`` and one driven by ``u_{k-n}`` (the augmented-state, or
modified z-transform, discretisation)::

    x_{k+1} = Ad x_k + G0 u_{k-n} + G1 u_{k-n-1},   y_k = y0 + C x_k
    Ad = e^{A dt},  G0 = Phi(dt - f),  G1 = Phi(dt) - Phi(dt - f),  Phi(s) = int_0^s e^{A v} dv B

(``e^{A s}`` and ``Phi`` in closed form for these realisations), so the simulated
output is exact at every sample and continuous in ``theta``
(smooth between multiples of ``dt``; at multiples the derivative of an
``integrator``/``fopdt`` response may jump, because their impulse response jumps
at 0). The fit minimises ``sum_k (y_k - yhat_k)^2`` over all parameters with
``scipy.optimize.least_squares`` from several starts: the best points of a grid
over the lags and the delay, with ``k`` and ``y0`` solved linearly at each.

Initial conditions and offset
-----------------------------
The plant is taken to be at rest before the log: zero input before ``t_0`` and
zero state, so ``yhat_0 = y0``. Log ``u`` as the deviation from its resting
value (0 for the robot's wheel speed, heater power off, ...). ``y0``, the output
at rest, is estimated with the other parameters (``offset=True``, default), or
taken as the first sample ``y[0]`` (``offset=False``). On a validation log only
``y0`` is re-fitted (the mean offset; MATLAB ``compare`` estimates initial
conditions likewise).

Standard errors come from the Jacobian ``J`` of the residuals at the optimum
(central differences): ``cov = s^2 (J^T J)^{-1}`` with ``s^2 = RSS/(n - p)``.
A parameter at a bound (typically ``delay = 0``) is listed in ``at_bound``; its
standard error is then only a local figure.

The fit percentage is MATLAB ``compare``'s: ``100 (1 - ||y - yhat|| / ||y - mean y||)``.

The plant mapping
-----------------
``Identification.plant`` is the model in the plant form of ``Plant.from_config``,
e.g. ``{"tf": {"num": [k], "den": [tau, 1.0]}, "delay": 0.3}``. Its ``delay``
is ``theta`` **rounded to a whole number of log samples** (plant delays are whole
plant steps); the exact ``theta`` is ``params["delay"]``, and
``rounded_fit_percent`` is the fit of the mapping as written. The offset ``y0``
is not part of the plant (loops run in deviations from rest).

Examples
--------
>>> import numpy as np
>>> from tuner.identify import identify, model_response
>>> from tuner.logs import log_from_arrays
>>> t = 0.1 * np.arange(200)
>>> u = (t >= 1.0).astype(float)
>>> truth = {"k": 2.0, "tau": 1.5, "delay": 0.33, "y0": 0.5}
>>> log = log_from_arrays(t, u, model_response("fopdt", truth, u, 0.1))
>>> res = identify(log, "fopdt")
>>> {k: round(v, 6) for k, v in res.params.items()}
{'k': 2.0, 'tau': 1.5, 'delay': 0.33, 'y0': 0.5}
>>> res.plant["delay"], res.delay_samples       # the mapping's delay: whole samples
(0.3, 3)
"""

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

# scipy is imported inside the functions that use it: importing scipy.signal,
# .optimize and .linalg takes ~1 s, and the command line needs only MODELS

import numpy as np
from numpy.typing import ArrayLike

from tuner._checks import check_number, plain
from tuner.errors import InputError
from tuner.logs import STEP_RTOL, ExperimentLog, as_log, check_excited

__all__ = ["AUTO", "MODELS", "OFFSET", "Identification", "fit_percent", "identify",
           "model_response", "model_yaml", "write_identification"]

#: Parameters of each model, in the order of the fitted vector (``y0`` last).
_PARAMS = {
    "integrator": ("k",),
    "integrator-delay": ("k", "delay"),
    "fopdt": ("k", "tau", "delay"),
    "sopdt": ("k", "tau1", "tau2", "delay"),
}
MODELS = tuple(_PARAMS)
AUTO = "auto"
#: Name of the output offset (the output at rest).
OFFSET = "y0"

_GRID = 7           # grid points per nonlinear parameter for the starts
_STARTS = 3         # best grid points polished by least_squares
_DELAY_MAX = 0.5    # largest delay, as a fraction of the log's duration
_TAU_RANGE = (1e-3, 1e3)  # lags from this fraction of dt to this multiple of the duration


@dataclass(frozen=True)
class Identification:
    """A model fitted to a log (see the module docstring).

    Attributes
    ----------
    model : str
        One of :data:`MODELS` (the chosen one when ``auto`` was asked).
    plant : dict
        The plant mapping (``Plant.from_config`` form; delay rounded to whole samples).
    params : dict
        Fitted values: the model's parameters (``delay`` exact), then ``y0``.
    stderr : dict
        Standard error of each parameter (NaN where ``J^T J`` is singular; ``y0``
        absent when it was not estimated).
    fit_percent : float
        MATLAB ``compare`` fit on the identification log.
    validation_fit_percent : float or None
        The same on the validation log, if one was given.
    rounded_fit_percent : float
        Fit on the identification log of the mapping as written (delay rounded).
    delay_samples : int or None
        The mapping's delay in samples (models with a delay only).
    dt : float
        The log's sample time (s).
    n : int
        Samples fitted.
    rss : float
        Residual sum of squares.
    bic : float
        ``n ln(RSS/n) + p ln n``.
    candidates : dict
        Model name -> ``{"bic", "fit_percent", "params"}`` of every model fitted.
    at_bound : tuple of str
        Parameters that ended at a bound of the search.
    y_fit : ndarray
        Model output on the identification log.
    y_validation : ndarray or None
        Model output on the validation log.
    """

    model: str
    plant: dict
    params: dict
    stderr: dict
    fit_percent: float
    validation_fit_percent: float | None
    rounded_fit_percent: float
    delay_samples: int | None
    dt: float
    n: int
    rss: float
    bic: float
    candidates: dict
    at_bound: tuple
    y_fit: np.ndarray = field(repr=False)
    y_validation: np.ndarray | None = field(default=None, repr=False)

    def to_dict(self):
        """Plain dict for JSON: ``model`` is the plant mapping, ``model_name`` its kind."""
        return {
            "model": self.plant,
            "model_name": self.model,
            "params": dict(self.params),
            "stderr": dict(self.stderr),
            "fit_percent": self.fit_percent,
            "validation_fit_percent": self.validation_fit_percent,
            "rounded_fit_percent": self.rounded_fit_percent,
            "delay_exact": self.params.get("delay"),
            "delay_samples": self.delay_samples,
            "dt": self.dt,
            "n": self.n,
            "rss": self.rss,
            "bic": self.bic,
            "criterion": "bic",
            "at_bound": list(self.at_bound),
            "candidates": self.candidates,
        }


# -- exact sampled response ----------------------------------------------------

def _lag_difference(a1, a2, s):
    """``(e^{-a1 s} - e^{-a2 s})/(a2 - a1)``, stable as ``a2 -> a1`` (then ``s e^{-a1 s}``)."""
    delta = a2 - a1
    x = delta * s
    if abs(x) < 1e-8:
        return s * math.exp(-a1 * s) * (1.0 - 0.5 * x)
    return math.exp(-a1 * s) * -math.expm1(-x) / delta


def _held(model, p, s):
    """``(E, phi)``: ``e^{A s}`` and ``int_0^s e^{A v} dv B`` of the model's realisation.

    Closed forms (no matrix exponential: these run in the fit's inner loop).
    Realisations: ``x' = k u`` (integrators); ``tau x' = -x + k u`` (fopdt); two
    lags in series for sopdt, ``tau1 x1' = -x1 + k u``, ``tau2 x2' = -x2 + x1``,
    ``y = x2`` (valid for ``tau1 == tau2`` too).
    """
    k = p["k"]
    if model in ("integrator", "integrator-delay"):
        return np.array([[1.0]]), np.array([k * s])
    if model == "fopdt":
        a = 1.0 / p["tau"]
        return np.array([[math.exp(-a * s)]]), np.array([-k * math.expm1(-a * s)])
    a1, a2 = 1.0 / p["tau1"], 1.0 / p["tau2"]
    e1, e2 = math.exp(-a1 * s), math.exp(-a2 * s)
    d = _lag_difference(a1, a2, s)
    rise = -math.expm1(-a1 * s)  # 1 - e1
    return np.array([[e1, 0.0], [a2 * d, e2]]), np.array([k * rise, k * (rise - a1 * d)])


def _split_delay(delay, dt):
    """``(n, f)`` with ``delay = n*dt + f`` and ``0 <= f < dt``."""
    n = math.floor(delay / dt)
    f = delay - n * dt
    if f >= dt:  # rounding at an exact multiple
        n, f = n + 1, 0.0
    return n, max(f, 0.0)


def _sampled_filter(model, p, dt):
    """``(b, a, n)``: ``yhat - y0 = lfilter(b, a, u delayed by n samples)``, exactly."""
    n, f = _split_delay(p.get("delay", 0.0), dt)
    ad, phi_dt = _held(model, p, dt)
    phi_rest = _held(model, p, dt - f)[1] if f > 0 else phi_dt
    g0, g1 = phi_rest, phi_dt - phi_rest
    if ad.shape[0] == 1:
        den = np.array([1.0, -ad[0, 0]])
        num0, num1 = np.array([0.0, g0[0]]), np.array([0.0, g1[0]])
    else:
        # y = x2: C adj(zI - Ad) g = g_2 z + (Ad21 g_1 - Ad11 g_2)  (Ad12 = 0)
        den = np.array([1.0, -(ad[0, 0] + ad[1, 1]), ad[0, 0] * ad[1, 1]])
        num0, num1 = (np.array([0.0, g[1], ad[1, 0] * g[0] - ad[0, 0] * g[1]]) for g in (g0, g1))
    b = np.concatenate((num0, [0.0])) + np.concatenate(([0.0], num1))
    return b, np.concatenate((den, [0.0])), n


def _response(model, p, u, dt):
    from scipy.signal import lfilter

    b, a, n = _sampled_filter(model, p, dt)
    v = np.zeros_like(u)
    if n < u.shape[0]:
        v[n:] = u[:u.shape[0] - n]
    return lfilter(b, a, v)


def model_response(model: str, params: Mapping[str, float], u: ArrayLike, dt: float) -> np.ndarray:
    """Output of a model to the held input ``u`` sampled every ``dt``, exactly.

    Parameters
    ----------
    model : str
        One of :data:`MODELS`.
    params : dict
        The model's parameters; ``y0`` (default 0) is added to the output.
    u : array_like, shape (n,)
        Input ``u_k`` held over ``[k dt, (k + 1) dt)``; zero before.
    dt : float
        Sample time (s).

    Returns
    -------
    ndarray, shape (n,)
        ``yhat_k`` at ``t_k = k dt``, from rest (``yhat_0 = y0``).

    Examples
    --------
    >>> from tuner.identify import model_response
    >>> model_response("integrator-delay", {"k": 2.0, "delay": 0.5}, [1.0, 1.0, 1.0, 1.0], 1.0)
    array([0., 1., 3., 5.])
    """
    if model not in _PARAMS:
        raise InputError(f"model: unknown model {model!r}; expected one of {', '.join(MODELS)}")
    names = _PARAMS[model]
    unknown = sorted(set(params) - set(names) - {OFFSET})
    if unknown:
        raise InputError(f"params: unknown parameter(s) {', '.join(unknown)} for {model} "
                         f"(expected {', '.join(names)} and optionally {OFFSET})")
    missing = [k for k in names if k not in params]
    if missing:
        raise InputError(f"params: {model} needs {', '.join(missing)}")
    for name in names + (OFFSET,):
        if name in params:
            check_number(f"params.{name}", params[name], error=InputError)
    if params.get("delay", 0.0) < 0:
        raise InputError(f"params.delay: must be >= 0 (got {plain(params['delay'])!r})")
    for name in ("tau", "tau1", "tau2"):
        if name in names and params[name] <= 0:
            raise InputError(f"params.{name}: must be > 0 (got {plain(params[name])!r})")
    check_number("dt", dt, positive=True, error=InputError)
    u = np.asarray(u, dtype=float)
    return params.get(OFFSET, 0.0) + _response(model, params, u, dt)


def fit_percent(y: ArrayLike, yhat: ArrayLike) -> float:
    """MATLAB ``compare``'s fit: ``100 (1 - ||y - yhat|| / ||y - mean y||)``."""
    y = np.asarray(y, dtype=float)
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / np.linalg.norm(y - y.mean())))


# -- fitting -------------------------------------------------------------------

@dataclass(frozen=True)
class _Problem:
    model: str
    u: np.ndarray
    y: np.ndarray
    dt: float
    offset: bool      # estimate y0
    names: tuple      # fitted vector, y0 last when estimated
    lower: np.ndarray
    upper: np.ndarray

    def params(self, x):
        p = dict(zip(self.names, (float(v) for v in x)))
        if not self.offset:
            p[OFFSET] = float(self.y[0])
        return p

    def residual(self, x):
        p = self.params(x)
        return p[OFFSET] + _response(self.model, p, self.u, self.dt) - self.y


def _problem(model, log, offset):
    names = _PARAMS[model] + ((OFFSET,) if offset else ())
    duration = log.t[-1] - log.t[0]
    lo, hi = [], []
    for name in names:
        if name in ("k", OFFSET):
            lo.append(-np.inf)
            hi.append(np.inf)
        elif name == "delay":
            lo.append(0.0)
            hi.append(_DELAY_MAX * duration)
        else:
            lo.append(_TAU_RANGE[0] * log.dt)
            hi.append(_TAU_RANGE[1] * duration)
    return _Problem(model, np.asarray(log.u, dtype=float), np.asarray(log.y, dtype=float), log.dt,
                    offset, names, np.array(lo), np.array(hi))


def _nonlinear(model):
    """The parameters the fit searches (``k`` and ``y0`` are solved linearly for them)."""
    return tuple(n for n in _PARAMS[model] if n != "k")


def _check_start(model, start):
    """``start`` as floats of the model's lags and delay (see :func:`identify`)."""
    if model == AUTO:
        raise InputError("start: needs one model, not auto (a start holds one model's parameters)")
    if not isinstance(start, dict):
        raise TypeError(f"start: must be a mapping of {', '.join(_nonlinear(model))} "
                        f"(got {type(start).__name__})")
    names = _nonlinear(model)
    unknown = sorted(set(start) - set(names))
    if unknown or len(start) != len(names):
        raise InputError(f"start: {model} starts from exactly {', '.join(names) or 'nothing'} "
                         f"(got {', '.join(sorted(start)) or 'nothing'})")
    for name in names:
        check_number(f"start.{name}", start[name], nonnegative=True, error=InputError)
    return {n: float(start[n]) for n in names}


def _linear_part(prob, nonlinear):
    """``k`` (and ``y0``) by linear least squares for given lags and delay; the full vector."""
    p = dict(zip(_nonlinear(prob.model), nonlinear))
    p["k"] = 1.0
    g = _response(prob.model, p, prob.u, prob.dt)
    if prob.offset:
        coef = np.linalg.lstsq(np.column_stack((g, np.ones_like(g))), prob.y, rcond=None)[0]
        p["k"], p[OFFSET] = coef
    else:
        denom = float(g @ g)
        p["k"] = float(g @ (prob.y - prob.y[0])) / denom if denom > 0 else 0.0
    return np.array([p[n] for n in prob.names])


def _starts(prob, duration):
    """The best few points of a grid over the nonlinear parameters."""
    axes = []
    for i, name in enumerate(prob.names):
        if name == "delay":
            axes.append(np.linspace(0.0, prob.upper[i] * 0.6, _GRID))
        elif name not in ("k", OFFSET):
            axes.append(np.geomspace(prob.dt, duration, _GRID))
    if not axes:
        return [_linear_part(prob, ())]
    grid = np.array(np.meshgrid(*axes, indexing="ij")).reshape(len(axes), -1).T
    if prob.model == "sopdt":
        grid = grid[grid[:, 0] >= grid[:, 1]]  # the two lags are interchangeable
    scored = []
    for point in grid:
        x = _linear_part(prob, point)
        r = prob.residual(x)
        scored.append((float(r @ r), x))
    scored.sort(key=lambda s: s[0])
    return [x for _, x in scored[:_STARTS]]


def _jacobian(fun, x, lower, upper, rows):
    """Central differences (one-sided at a bound) with steps relative to each parameter."""
    jac = np.empty((rows, x.shape[0]))
    for i in range(x.shape[0]):
        step = 1e-6 * max(abs(x[i]), 1e-3)
        up, down = x.copy(), x.copy()
        up[i] = min(x[i] + step, upper[i])
        down[i] = max(x[i] - step, lower[i])
        jac[:, i] = (fun(up) - fun(down)) / (up[i] - down[i])
    return jac


def _stderr(prob, x, r):
    jac = _jacobian(prob.residual, x, prob.lower, prob.upper, r.shape[0])
    n, p = jac.shape
    dof = n - p
    s2 = float(r @ r) / dof if dof > 0 else np.nan
    jtj = jac.T @ jac
    if not np.all(np.isfinite(jtj)) or np.linalg.cond(jtj) > 1e14:
        return np.full(p, np.nan)
    return np.sqrt(np.abs(np.diag(np.linalg.inv(jtj))) * s2)


def _bic(rss, n, p, y):
    # noiseless fits can reach RSS ~ 0: floor it at rounding level so ties go to the
    # model with fewer parameters instead of to -inf
    floor = (1e-12 * max(float(np.ptp(y)), 1e-300)) ** 2
    return float(n * math.log(max(rss / n, floor)) + p * math.log(n))


def _fit(model, log, offset, start=None):
    from scipy.optimize import least_squares

    prob = _problem(model, log, offset)
    duration = float(log.t[-1] - log.t[0])
    starts = _starts(prob, duration)
    if start is not None:
        starts.insert(0, _linear_part(prob, [start[n] for n in _nonlinear(model)]))
    best = None
    for x0 in starts:
        x0 = np.clip(x0, prob.lower, prob.upper)
        sol = least_squares(prob.residual, x0, bounds=(prob.lower, prob.upper), method="trf",
                            x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2000)
        if best is None or sol.cost < best.cost:
            best = sol
    x = best.x.copy()
    r = prob.residual(x)
    se = _stderr(prob, x, r)
    names = list(prob.names)
    if model == "sopdt" and x[1] < x[2]:  # report tau1 >= tau2
        for arr in (x, se):
            arr[[1, 2]] = arr[[2, 1]]
    span = prob.upper - prob.lower
    tol = 1e-9 * np.where(np.isfinite(span), span, 1.0)
    at_bound = tuple(name for name, v, lo, hi, t in zip(names, x, prob.lower, prob.upper, tol)
                     if v - lo <= t or hi - v <= t)
    params = prob.params(x)
    params = {k: params[k] for k in _PARAMS[model] + (OFFSET,)}
    stderr = dict(zip(names, (float(s) for s in se)))
    rss = float(r @ r)
    return params, stderr, rss, at_bound, prob


def _round_to(value, dt):
    """``value`` rounded to whole samples: ``(samples, seconds)`` (12 significant digits)."""
    n = int(round(value / dt))
    return n, float(f"{n * dt:.12g}")


def _mapping(model, params, dt):
    k = params["k"]
    if model in ("integrator", "integrator-delay"):
        den = [1.0, 0.0]
    elif model == "fopdt":
        den = [params["tau"], 1.0]
    else:
        t1, t2 = params["tau1"], params["tau2"]
        den = [t1 * t2, t1 + t2, 1.0]
    plant = {"tf": {"num": [float(k)], "den": [float(c) for c in den]}}
    samples = None
    if "delay" in params:
        samples, seconds = _round_to(params["delay"], dt)
        plant["delay"] = seconds
    return plant, samples


def _validation_fit(model, params, val, offset):
    g = _response(model, params, np.asarray(val.u, dtype=float), val.dt)
    y = np.asarray(val.y, dtype=float)
    y0 = float(np.mean(y - g)) if offset else float(y[0])
    yhat = y0 + g
    return fit_percent(y, yhat), yhat


def identify(log: ExperimentLog | str | os.PathLike[str], model: str = AUTO, *,
             validate: ExperimentLog | str | os.PathLike[str] | None = None, offset: bool = True,
             start: Mapping[str, float] | None = None) -> Identification:
    """Fit a continuous model to an open-loop log.

    Parameters
    ----------
    log : ExperimentLog or path
        Open-loop log (step or any input); an ``r`` column is ignored.
    model : str
        One of :data:`MODELS`, or ``"auto"`` (least BIC).
    validate : ExperimentLog or path, optional
        A second log for ``validation_fit_percent``; it must have the same sample time.
    offset : bool
        Estimate the output at rest ``y0`` (default) or take ``y[0]``.
    start : dict, optional
        A first guess of the model's lags and delay (``{"tau": 1.5, "delay": 0.3}``
        for ``fopdt``; not with ``auto``), polished with the grid's best points:
        a periodic input (a relay's) makes delays a period apart fit almost as
        well, so a guess from elsewhere keeps the search near the right one.

    Returns
    -------
    Identification
    """
    if model != AUTO and model not in _PARAMS:
        raise InputError(f"model: unknown model {model!r}; expected one of "
                         f"{', '.join(MODELS + (AUTO,))}")
    if not isinstance(offset, bool):
        raise TypeError(f"offset: must be True or False (got {offset!r})")
    if start is not None:
        start = _check_start(model, start)
    log = as_log(log, "log")
    val = None if validate is None else as_log(validate, "validate")
    if val is not None and not math.isclose(val.dt, log.dt, rel_tol=STEP_RTOL):
        raise InputError(f"{val.name}: sample time {val.dt!r} s differs from the identification "
                         f"log's {log.dt!r} s")
    check_excited(log, "identify")
    if val is not None:
        check_excited(val, "identify")
    names = MODELS if model == AUTO else (model,)
    fits = {}
    for name in names:
        params, stderr, rss, at_bound, prob = _fit(name, log, offset, start)
        p = len(prob.names)
        yhat = log.y + prob.residual(np.array([params[k] for k in prob.names]))  # r = yhat - y
        fits[name] = (params, stderr, rss, at_bound, _bic(rss, len(log), p, log.y), yhat)
    chosen = min(names, key=lambda k: fits[k][4])
    params, stderr, rss, at_bound, bic, yhat = fits[chosen]
    plant, samples = _mapping(chosen, params, log.dt)
    rounded = dict(params)
    if samples is not None:
        rounded["delay"] = samples * log.dt
    y = np.asarray(log.y, dtype=float)
    rounded_fit = fit_percent(y, rounded[OFFSET] + _response(chosen, rounded, log.u, log.dt))
    val_fit, y_val = (None, None) if val is None else _validation_fit(chosen, params, val, offset)
    candidates = {k: {"bic": v[4], "fit_percent": fit_percent(y, v[5]), "params": v[0]}
                  for k, v in fits.items()}
    return Identification(
        model=chosen, plant=plant, params=params, stderr=stderr,
        fit_percent=fit_percent(y, yhat), validation_fit_percent=val_fit,
        rounded_fit_percent=rounded_fit, delay_samples=samples, dt=log.dt, n=len(log), rss=rss,
        bic=bic, candidates=candidates, at_bound=at_bound, y_fit=yhat, y_validation=y_val)


def model_yaml(result: Identification, source: str) -> str:
    """The text of `model.yaml`: the plant mapping of ``result``, headed by comments
    naming the ``source`` log, the fit and the exact delay."""
    import yaml

    head = f"# {result.model} identified from {source} (fit {result.fit_percent:.2f} %)"
    if result.delay_samples is not None:
        head += (f"\n# delay {result.params['delay']:.6g} s, rounded here to "
                 f"{result.delay_samples} sample(s) of {result.dt:g} s")
    return head + "\n" + yaml.safe_dump(result.plant, default_flow_style=None, sort_keys=False)


def write_identification(result: Identification, out: str | os.PathLike[str], log: ExperimentLog, *,
                         validation: ExperimentLog | None = None, force: bool = False) -> Path:
    """Write ``model.yaml``, ``identify.json`` and ``fit.png`` into the folder ``out``.

    The folder is marked incomplete until all three are written; each file is
    written atomically (:mod:`tuner.io`).

    Returns
    -------
    Path
        The folder.
    """
    from tuner.io import output_folder, write_json, write_text
    from tuner.plots import plot_identification

    with output_folder(out, force=force) as folder:
        write_text(folder / "model.yaml", model_yaml(result, log.name), force=force)
        write_json(folder / "identify.json", {**result.to_dict(), "log": log.name,
                                              "validation_log": None if validation is None
                                              else validation.name}, force=force)
        plot_identification(result, log, folder / "fit.png", validation=validation, force=force)
    return folder
