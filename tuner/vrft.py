"""Virtual reference feedback tuning (VRFT) of the toolkit's discrete PID.

VRFT (Campi, Lecchini, Savaresi, Automatica 38, 2002) tunes a controller from one
experiment and a reference model ``M(z)`` of the wanted closed loop, with no
plant model: if the loop were ``M``, the measured ``y`` would have come from the
*virtual reference* ``rbar = M^{-1} y``, the controller would have seen the
*virtual error* ``ebar = rbar - y`` and should have answered with the measured
``u``. The controller is linear in its gains, so the gains that best reproduce
``u`` from ``ebar`` are a linear least-squares problem.

Timing (the toolkit's loop)
---------------------------
In tuner's loop the controller at step ``m`` sees ``e_m = ref_m - y_{m-1}`` and
its output drives the plant over the next interval. On a log's samples
(:mod:`tuner.logs`: ``y_k`` at ``t_k``, ``u_k`` held over ``[t_k, t_{k+1})``)
that is, with ``k = m - 1``::

    e_k = ref_k - y_k,    u_k = kp e_k + ki I_k + kd D_k,    u_k first moves y_{k+1}

with ``I`` and ``D`` the chosen rules of :mod:`tuner.numerics` applied to
``e_0 .. e_k`` from the start of the log (``integrate``, ``differentiate``).
The plant from ``u`` to ``y`` is therefore strictly proper, and so is every
achievable closed loop ``y = M ref``: ``M`` must have at least one sample of
delay (its relative degree must be >= 1, and should equal the plant's). With
``M = z^{-d} Bt(z^{-1})/A(z^{-1})`` (``Bt(0) != 0``) the virtual reference is
``rbar_j = (A/Bt) y_{j+d}``, defined for ``j = 0 .. n-1-d``, and
``ebar_j = rbar_j - y_j``. ``Bt`` must have its zeros inside the unit circle
(else ``rbar`` grows without bound and the problem is refused).

The regression
--------------
``phi_k = (ebar_k, I_k(ebar), D_k(ebar))`` with the toolkit's own rules, so the
fitted gains are those of the controller the toolkit simulates, Simpson rules
included (they are linear in the gains although not time-invariant). The rows
are filtered by ``L`` (``lfilter``) and the gains minimise
``J_VR = mean_k (L u - L phi theta)_k^2`` (``numpy.linalg.lstsq``); gains outside
the structure are fixed at 0 (``PI``: ``kd = 0``). ``L`` is causal with at least
``d`` samples of delay, so ``L phi`` needs ``phi`` only up to ``n-1-d``: all
``n`` rows are used.

Prefilter ``L``
    ``"model"`` (default): ``L = M (1 - M)``, the filter that makes ``J_VR``
    approximate the model-reference criterion ``||(M - T(theta)) ref||`` for a
    white input (Campi et al. 2002, section 3). ``"spectrum"``: ``M (1 - M)`` times
    ``A_u(z)``, the inverse of an AR model of ``u`` (order ``ar_order``, least
    squares), which divides out the input spectrum ``Phi_u = s^2/|A_u|^2`` as
    the paper's ``|L|^2 = |M|^2 |1 - M|^2 / Phi_u`` asks. ``"none"``: ``L = 1``
    (rows ``0 .. n-1-d``).

Data
    ``y`` is used as the deviation from its first sample (the experiment starts
    at rest) and ``u`` as logged (log it as the deviation from the resting input,
    0 for the robot). Closed-loop logs (with ``r``) are used the same way: VRFT
    needs only ``u`` and ``y``.

Noise and instrumental variables
    Measurement noise enters ``phi`` through ``y`` and biases least squares. With
    a second experiment (``instrument``: the same input, or in closed loop the same
    reference, independent noise) the instruments ``zeta`` are built from its
    ``y`` exactly as ``phi`` is, and ``theta = (zeta^T L phi)^{-1} zeta^T L u``
    (Campi et al. 2002, section 4): consistent because the second experiment's
    noise is independent of the first's.

When is the answer exact? If ``M`` is achieved by the PID with gains ``theta0``
on the plant that made the data, then ``u = C(theta0) ebar`` on the data and
VRFT returns ``theta0`` (noiseless data). Two caveats follow from the rules'
definitions: (1) they start at the first sample (``I_1 = 0``, ``D_1 = 0``), which
an LTI ``M`` computed from the transfer function of the PID does not see, so
the data must start at rest (``u`` zero for the first few samples) for the
equality to hold; (2) a Simpson rule is 2-periodic, so no LTI ``M`` is exactly
achievable by a Simpson PID on an LTI plant; VRFT then returns the best fit
in the least-squares sense above.

Examples
--------
The robot's plant ``0.05/s`` at ``h = 0.01`` s with the reference model it
reaches with a trapezoid PI controller; VRFT recovers the gains from a
noiseless open-loop log:

>>> import control, numpy as np
>>> from tuner.logs import log_from_arrays
>>> from tuner.vrft import vrft
>>> h = 0.01
>>> plant = control.c2d(control.tf([0.05], [1, 0]), h)
>>> z = control.tf([1, 0], [1], h)
>>> pi = 20.0 + 30.0 * h / 2 * (z + 1) / (z - 1)
>>> ref_model = control.feedback(pi * plant, 1)
>>> u = np.where(np.arange(500) % 100 < 50, 1.0, -1.0); u[:5] = 0
>>> y = control.forced_response(plant, U=u).outputs
>>> res = vrft(log_from_arrays(h * np.arange(500), u, y), ref_model, structure="PI",
...            integral="trapezoid", derivative="backward2")
>>> {k: round(v, 6) for k, v in res.gains.items()}
{'kp': 20.0, 'ki': 30.0, 'kd': 0.0}
"""

import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from tuner._checks import check_number, plain
from tuner.errors import InputError
from tuner.logs import STEP_RTOL, ExperimentLog, as_log, check_excited
from tuner.numerics import DERIVATIVE_RULES, INTEGRAL_RULES, differentiate, integrate
from tuner.defaults import GAINS
from tuner.plant import Plant
from tuner.result import OK

__all__ = ["DEGENERATE", "PREFILTERS", "STRUCTURES", "VRFTResult", "read_reference_model",
           "vrft"]

#: The gains each structure tunes; the others are fixed at 0.
STRUCTURES = {"P": ("kp",), "PI": ("kp", "ki"), "PD": ("kp", "kd"), "PID": GAINS}
PREFILTERS = ("model", "spectrum", "none")
#: :attr:`VRFTResult.status` of gains with a problem (its ``problems``); usable ones are ``OK``.
DEGENERATE = "degenerate"

_AR_ORDER = 10        # default order of the input's AR model (prefilter "spectrum")
_UNIT_CIRCLE = 1.0 - 1e-9  # zeros and poles of M must lie strictly inside


@dataclass(frozen=True)
class VRFTResult:
    """Gains tuned by VRFT (see the module docstring).

    Attributes
    ----------
    gains : dict
        ``{"kp", "ki", "kd"}``; gains outside the structure are 0.
    cost : float
        ``J_VR``: mean square of the filtered residual ``L u - L phi theta`` on the
        (first) experiment.
    structure : str
        ``"P"``, ``"PI"``, ``"PD"`` or ``"PID"``.
    integral, derivative : str
        The rules of the tuned controller.
    h : float
        Controller step the rules use (s).
    dt : float
        The log's sample time (s).
    prefilter : str
        One of :data:`PREFILTERS`.
    instrumental : bool
        Whether instrumental variables from a second experiment were used.
    samples : int
        Rows of the regression.
    matching_error : float or None
        With a known plant: ``||y_loop - y_M|| / ||y_M||`` over unit-step responses
        as long as the log, ``y_loop`` simulated by :func:`tuner.simulate` with the
        tuned gains on the plant (sampled at the log's step, ``dt_kin = dt``).
    stable : bool or None
        With a known plant: the tuned loop is asymptotically stable by the exact
        test of :mod:`tuner.stability` (the lifted map for the Simpson rules).
    gain_margin : float or None
        With a known plant: the exact gain margin
        (:func:`tuner.stability.gain_margin`); ``None`` in JSON when the loop is
        unstable (NaN) or stable for every factor searched (inf).
    status : {"ok", "degenerate"}
        ``"degenerate"`` when the gains are no controller to use as they are.
    problems : tuple of str
        Why (:data:`DEGENERATE`): every tuned gain zero, gains of both signs,
        negative gains without a known plant showing the loop stable, or an
        unstable loop on the known plant.
    """

    gains: dict
    cost: float
    structure: str
    integral: str
    derivative: str
    h: float
    dt: float
    prefilter: str
    instrumental: bool
    samples: int
    matching_error: float | None = None
    stable: bool | None = None
    gain_margin: float | None = None
    status: str = OK
    problems: tuple = ()

    def to_dict(self):
        """Plain dict for JSON (non-finite numbers as ``None``)."""
        def finite(v):
            return v if v is None or math.isfinite(v) else None

        return {"gains": dict(self.gains), "cost": self.cost, "structure": self.structure,
                "integral": self.integral, "derivative": self.derivative, "h": self.h,
                "dt": self.dt, "prefilter": self.prefilter, "instrumental": self.instrumental,
                "samples": self.samples, "matching_error": finite(self.matching_error),
                "stable": self.stable, "gain_margin": finite(self.gain_margin),
                "status": self.status, "problems": list(self.problems)}


@dataclass(frozen=True)
class _Discrete:
    """Discrete ``M = b/a`` in powers of ``z^{-1}`` (equal lengths, ``a[0] = 1``), delay ``d``."""

    b: np.ndarray
    a: np.ndarray
    d: int


def _lfilter(b, a, x, axis=-1):
    """``scipy.signal.lfilter``, imported on first use (it takes ~1 s; the CLI needs only names)."""
    from scipy.signal import lfilter

    return lfilter(b, a, x, axis=axis)


def _siso_tf(sys, what):
    """A SISO python-control system as a TransferFunction (continuous or discrete)."""
    import control

    if not isinstance(sys, control.LTI):
        raise TypeError(f"{what}: expected a python-control TransferFunction or StateSpace "
                        f"(got {type(sys).__name__})")
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise InputError(f"{what}: must be single-input single-output "
                         f"(got {sys.noutputs}x{sys.ninputs})")
    return control.tf(sys)


def _discretised(sys, dt, what):
    """A SISO python-control system at sample time ``dt`` (ZOH if continuous)."""
    import control

    tf = _siso_tf(sys, what)
    if tf.isctime():
        return control.c2d(tf, dt, "zoh")
    if tf.dt is not True and not math.isclose(tf.dt, dt, rel_tol=STEP_RTOL):
        raise InputError(f"{what}: sample time {plain(tf.dt)!r} s differs from the log's {dt!r} s")
    return tf


def _plant_tf(plant, dt, what):
    """A :class:`~tuner.plant.Plant` sampled at ``dt`` as a discrete transfer function,
    its input delay included (``z^-d``)."""
    import control

    from tuner.plant import PlantError

    if plant.dt is not None and not math.isclose(plant.dt, dt, rel_tol=STEP_RTOL):
        raise InputError(f"{what}: sample time {plant.dt!r} s differs from the log's {dt!r} s")
    try:
        sampled = plant.discretize(dt)
    except PlantError as exc:
        raise InputError(f"{what}: {exc}") from None
    tf = control.tf(control.ss(sampled.a, sampled.b[:, None], sampled.c[None, :], 0.0, dt))
    if sampled.delay_steps:
        tf = tf * control.tf([1.0], [1.0] + [0.0] * sampled.delay_steps, dt)
    return tf


def _reference(reference_model, dt, what):
    """The discrete reference model at the log's step; errors name ``what`` (its file)."""
    from tuner.plant import Plant

    if isinstance(reference_model, dict):
        reference_model = _as_plant(reference_model, what)
    if isinstance(reference_model, Plant):
        tf = _plant_tf(reference_model, dt, what)
    else:
        tf = _discretised(reference_model, dt, what)
    num = np.atleast_1d(np.asarray(tf.num[0][0], dtype=float))
    den = np.atleast_1d(np.asarray(tf.den[0][0], dtype=float))
    den = np.trim_zeros(den, "f")
    if den.size == 0:
        raise InputError(f"{what}: the denominator is zero")
    num = np.trim_zeros(num, "f")
    if num.size == 0:
        raise InputError(f"{what}: the numerator is zero")
    if num.size > den.size:
        raise InputError(f"{what}: improper (numerator degree above the denominator's)")
    d = den.size - num.size
    if d == 0:
        raise InputError(f"{what}: must be strictly proper (at least one sample of "
                         "delay): in tuner's loop u_k first moves y_{k+1}")
    for kind, poly in (("poles", den), ("zeros", num)):
        roots = np.roots(poly)
        if roots.size and np.max(np.abs(roots)) >= _UNIT_CIRCLE:
            problem = ("is unstable" if kind == "poles" else
                       "has zeros on or outside the unit circle: its inverse (the virtual "
                       "reference) would grow without bound")
            raise InputError(f"{what}: {problem} (largest |{kind[:-1]}| "
                             f"{np.max(np.abs(roots)):.6g})")
    a = den / den[0]
    b = np.concatenate((np.zeros(d), num / den[0]))
    return _Discrete(b, a, d)


def _check_choice(name, value, known):
    if value not in known:
        raise InputError(f"{name}: unknown {name} {value!r}; expected one of {', '.join(known)}")


def _regressors(y, model, integral, derivative, h):
    """``phi`` (kp, ki, kd columns) on the virtual error, padded with zeros to ``len(y)`` rows."""
    y = np.asarray(y, dtype=float)
    y = y - y[0]
    n, d = y.shape[0], model.d
    rbar = _lfilter(model.a, model.b[d:], y[d:])
    ebar = rbar - y[:n - d]
    phi = np.zeros((n, 3))
    phi[:n - d, 0] = ebar
    phi[:n - d, 1] = integrate(integral, ebar, h)
    phi[:n - d, 2] = differentiate(derivative, ebar, h)
    return phi


def _ar_inverse(u, order):
    """``A_u`` (``[1, a_1 .. a_p]``) of the least-squares AR model ``A_u(z) u = white``."""
    u = np.asarray(u, dtype=float)
    n = u.shape[0]
    if order >= n:
        raise InputError(f"ar_order: must be below the log's {n} samples (got {order})")
    lags = np.column_stack([u[order - i - 1:n - i - 1] for i in range(order)])
    coef = np.linalg.lstsq(lags, u[order:], rcond=None)[0]
    return np.concatenate(([1.0], -coef))


def _prefilter(kind, model, u, ar_order):
    """``(bL, aL)`` of the prefilter, powers of ``z^{-1}``."""
    if kind == "none":
        return np.array([1.0]), np.array([1.0])
    b = np.convolve(model.b, model.a - model.b)
    a = np.convolve(model.a, model.a)
    if kind == "spectrum":
        b = np.convolve(b, _ar_inverse(u, ar_order))
    return b, a


def _delay_of(b):
    nonzero = np.flatnonzero(b)
    return int(nonzero[0]) if nonzero.size else 0


def _as_plant(plant, what):
    """``plant`` (python-control system, :class:`~tuner.plant.Plant` or mapping) as a Plant;
    its errors as one-line :class:`InputError` naming ``what``."""
    import control

    from tuner.plant import Plant, PlantError, as_plant

    if not isinstance(plant, (Plant, dict, control.LTI)):
        raise TypeError(f"{what}: expected a tuner.Plant, a plant mapping or a python-control "
                        f"TransferFunction or StateSpace (got {type(plant).__name__})")
    if isinstance(plant, control.LTI):
        _siso_tf(plant, what)  # the SISO check, in this module's words
    try:
        return as_plant(plant, what)
    except PlantError as exc:
        msg = str(exc)
        raise InputError(msg if msg.startswith(what) else f"{what}: {msg}") from None


def _known_plant(plant, gains, model, integral, derivative, h, dt, n):
    """``(matching_error, stable, gain_margin)`` of the tuned loop on a known plant.

    The loop is tuner's own (:func:`tuner.simulate`, sampled at the log's step:
    ``dt_kin = dt``, ``n`` samples, started running as the model's transfer function
    is); stability and margin are the exact ones of
    :mod:`tuner.stability` for the same settings.
    """
    from tuner.settings import make_settings
    from tuner.simulator import simulate
    from tuner.stability import gain_margin, is_stable

    p = _as_plant(plant, "plant")
    if p.dt is not None and not math.isclose(p.dt, dt, rel_tol=STEP_RTOL):
        raise InputError(f"plant: sample time {p.dt!r} s differs from the log's {dt!r} s")
    try:
        # the reference model is a transfer function from rest: the loop it is held
        # against starts running too (no made-up past), whatever the plant
        settings = make_settings(plant=p, dt_kin=dt, h=h, horizon=(n - 1) * h,
                                 integral=integral, derivative=derivative, ref=1.0,
                                 start="running")
    except ValueError as exc:
        raise InputError(str(exc) if str(exc).startswith("plant") else f"plant: {exc}") from None
    kp, ki, kd = (gains[g] for g in GAINS)
    y_loop = simulate(kp, ki, kd, settings=settings).x
    y_model = _lfilter(model.b, model.a, np.ones(n))
    with np.errstate(over="ignore", invalid="ignore"):
        err = float(np.linalg.norm(y_loop - y_model) / np.linalg.norm(y_model))
    stable = bool(is_stable(kp, ki, kd, settings=settings))
    margin = float(gain_margin(kp, ki, kd, settings=settings))
    return (err if math.isfinite(err) else math.inf), stable, margin


def vrft(log: ExperimentLog | str | os.PathLike[str], reference_model: Any, *,
         structure: str = "PID", integral: str = INTEGRAL_RULES[0],
         derivative: str = DERIVATIVE_RULES[0], h: float | None = None, prefilter: str = "model",
         instrument: ExperimentLog | str | os.PathLike[str] | None = None,
         ar_order: int = _AR_ORDER, plant: Any = None) -> VRFTResult:
    """Tune the toolkit's PID from one experiment by VRFT.

    Parameters
    ----------
    log : ExperimentLog or path
        Open-loop log, or closed-loop log (``r`` column, not needed by VRFT).
    reference_model : control.TransferFunction, control.StateSpace, Plant, mapping or path
        Wanted closed loop ``M`` from reference to output; discrete at the log's
        sample time, or continuous (discretised by zero-order hold); a
        :class:`tuner.Plant` or plant mapping may carry an input delay; a path is
        a YAML file of :func:`read_reference_model` (its errors name the file).
    structure : {"PID", "PI", "PD", "P"}
        Gains to tune; the others are fixed at 0.
    integral, derivative : str
        Rules of :mod:`tuner.numerics` (defaults: the paper's, ``simpson-paper``
        and ``backward3``).
    h : float, optional
        Controller step the rules use (default: the log's sample time).
    prefilter : {"model", "spectrum", "none"}
        The filter ``L`` (module docstring).
    instrument : ExperimentLog or path, optional
        Second experiment (same input, independent noise) for instrumental variables.
    ar_order : int
        Order of the input's AR model for ``prefilter="spectrum"``.
    plant : control.TransferFunction, control.StateSpace, Plant or mapping, optional
        A known plant, only to report ``matching_error``, ``stable`` and
        ``gain_margin`` of the tuned loop (continuous: ZOH at the log's step).

    Returns
    -------
    VRFTResult
    """
    _check_choice("structure", structure, tuple(STRUCTURES))
    _check_choice("integral", integral, INTEGRAL_RULES)
    _check_choice("derivative", derivative, DERIVATIVE_RULES)
    _check_choice("prefilter", prefilter, PREFILTERS)
    if isinstance(ar_order, bool) or not isinstance(ar_order, int) or ar_order < 1:
        raise InputError(f"ar_order: must be an integer >= 1 (got {plain(ar_order)!r})")
    log = as_log(log, "log")
    dt = log.dt
    if h is None:
        h = dt
    check_number("h", h, positive=True, error=InputError)
    h = float(h)
    check_excited(log, "tune")
    what = "reference_model"
    if isinstance(reference_model, (str, os.PathLike)):
        what = str(reference_model)  # every error names the file
        reference_model = read_reference_model(reference_model)
    model = _reference(reference_model, dt, what)
    n = len(log)
    if model.d >= n - 1:
        raise InputError(f"{what}: its delay of {model.d} samples leaves nothing of "
                         f"the {n}-sample log")
    inst = None
    if instrument is not None:
        inst = as_log(instrument, "instrument")
        if len(inst) != n or not math.isclose(inst.dt, dt, rel_tol=STEP_RTOL):
            raise InputError(f"{inst.name}: the instrument experiment must match {log.name} in "
                             f"length and sample time ({len(inst)} samples of {inst.dt!r} s, "
                             f"not {n} of {dt!r} s)")
    free = [GAINS.index(g) for g in STRUCTURES[structure]]
    u = np.asarray(log.u, dtype=float)
    bl, al = _prefilter(prefilter, model, u, ar_order)
    rows = min(n, n - model.d + _delay_of(bl))
    phi = _lfilter(bl, al, _regressors(log.y, model, integral, derivative, h), axis=0)[:rows, free]
    target = _lfilter(bl, al, u)[:rows]
    if not (np.all(np.isfinite(phi)) and np.all(np.isfinite(target))):
        raise InputError(f"{log.name}: the virtual error overflows (values too large)")
    # columns scaled to unit norm: e, I and D differ by orders of magnitude
    scale = np.linalg.norm(phi, axis=0)
    rank = np.linalg.matrix_rank(phi / np.where(scale > 0, scale, 1.0))
    if rank < len(free):
        raise InputError(f"{log.name}: the data do not determine {', '.join(STRUCTURES[structure])} "
                         f"(regressor rank {rank} < {len(free)}): the input does not excite the loop")
    if inst is None:
        theta = np.linalg.lstsq(phi / scale, target, rcond=None)[0] / scale
    else:
        zeta = _lfilter(bl, al, _regressors(inst.y, model, integral, derivative, h),
                        axis=0)[:rows, free]
        zscale = np.linalg.norm(zeta, axis=0)
        cross = (zeta / np.where(zscale > 0, zscale, 1.0)).T @ (phi / scale)
        if not np.all(np.isfinite(cross)) or np.linalg.cond(cross) > 1e12:
            raise InputError(f"{inst.name}: the instruments are uncorrelated with the regressors "
                             f"(was the experiment repeated with the same input?)")
        theta = np.linalg.solve(cross, (zeta / zscale).T @ target) / scale
    residual = target - phi @ theta
    gains = dict.fromkeys(GAINS, 0.0)
    for i, value in zip(free, theta):
        gains[GAINS[i]] = float(value)
    known = (None, None, None)
    if plant is not None:
        known = _known_plant(plant, gains, model, integral, derivative, h, dt, n)
    problems = _problems(gains, STRUCTURES[structure], known[1])
    return VRFTResult(gains=gains, cost=float(np.mean(residual ** 2)), structure=structure,
                      integral=integral, derivative=derivative, h=h, dt=dt, prefilter=prefilter,
                      instrumental=inst is not None, samples=rows, matching_error=known[0],
                      stable=known[1], gain_margin=known[2],
                      status=DEGENERATE if problems else OK, problems=problems)


def _problems(gains, tuned, stable):
    """Why the tuned gains are no controller to use as they are (empty if none).

    A PID acts against the error with every gain of one sign: that of the plant's gain,
    positive for most plants. Gains of mixed signs, all zero, or all negative without a
    known plant that shows the loop stable, and an unstable loop on the known plant,
    are reported, not taken for success.
    """
    values = {g: gains[g] for g in tuned}
    text = ", ".join(f"{g} {v:.4g}" for g, v in values.items())
    out = []
    signs = {math.copysign(1.0, v) for v in values.values() if v != 0}
    if not signs:
        out.append(f"every tuned gain is 0 ({text})")
    elif len(signs) > 1:
        out.append(f"gains of both signs ({text}): the controller pushes the error both ways")
    elif signs == {-1.0} and not stable:
        out.append(f"negative gains ({text}): right only for a plant whose gain is negative; "
                   "give the known plant to check the loop")
    if stable is False:
        out.append("the tuned loop is unstable on the known plant")
    return tuple(out)


# -- reference models from YAML --------------------------------------------------

def read_reference_model(path: str | os.PathLike[str]) -> Plant:
    """Read a reference model from YAML: a plant mapping of :meth:`tuner.Plant.from_config`.

    E.g. ``{tf: {num: [...], den: [...]}, dt: 0.05}`` (discrete; ``dt`` must equal
    the log's step) or ``{tf: {num: [20], den: [1, 20]}}`` (continuous, sampled by
    zero-order hold at the log's step); ``zpk``, ``ss`` and ``delay`` as for plants.

    Returns
    -------
    tuner.Plant
    """
    from tuner.yaml_io import load_yaml
    from tuner.plant import Plant, PlantError

    try:
        return Plant.from_config(load_yaml(path))
    except PlantError as exc:
        msg = str(exc)
        raise InputError(f"{path}: {msg.removeprefix('plant: ')}") from None
