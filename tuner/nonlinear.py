"""Nonlinear plants: ``x' = f(t, x, u, params)``, ``y = g(t, x, u, params)``.

A :class:`NonlinearPlant` is given as two plain functions or as a python-control
``NonlinearIOSystem`` (:func:`nonlinear_plant`). Between samples its inputs are held
(zero-order hold) and a fixed-step integrator advances it: the classical Runge-Kutta
method (``"rk4"``) or forward Euler (``"euler"``, the paper's kinematics), in a stated
number of substeps per plant step.

Functions are compiled by numba where they can be (numba's ``nopython`` mode: numpy
arrays, ``math``, loops); the kernels of :mod:`tuner.network_sim` then call them
inside the compiled loop. Where numba cannot compile a function, the plant keeps the
reason (:attr:`NonlinearPlant.compile_error`) and every run takes the vectorised
numpy path: one call of the function per integrator stage over all runs at once,
with ``x`` of shape ``(n_states, n_runs)`` (a function written with ``x[0]``,
``np.sin`` and ``np.array([...])`` works on both).

:func:`linearize` gives the Jacobians about an operating point by central
differences, for the analyses that need a linear model (labelled local where they
use it).
"""

import math
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from numba import njit
from numba.core.dispatcher import Dispatcher

from tuner._checks import plain

__all__ = ["INTEGRATORS", "NonlinearPlant", "NonlinearPlantWarning", "integrate", "linearize",
           "nonlinear_plant"]

#: Fixed-step integrators of a plant step, with the right-hand-side calls each substep takes.
INTEGRATORS = {"rk4": 4, "euler": 1}


class NonlinearPlantWarning(UserWarning):
    """A plant function numba cannot compile: runs take the slower numpy path."""


@dataclass(frozen=True)
class NonlinearPlant:
    """A nonlinear plant with named states, inputs and outputs.

    Attributes
    ----------
    rhs, output : callable
        ``f(t, x, u, params) -> dx`` and ``g(t, x, u, params) -> y`` (1-D float arrays;
        ``params`` a 1-D float array). Numba dispatchers when :attr:`compiled`.
    states, inputs, outputs : tuple of str
    params : tuple of float
    x0 : tuple of float
        Initial state.
    compiled : bool
        Whether both functions run compiled inside the kernels.
    compile_error : str
        Why they do not ("" when compiled).
    vectorised : bool
        Whether the functions take ``(n, n_runs)`` arrays (the numpy path).
    """

    rhs: Callable
    output: Callable
    states: tuple
    inputs: tuple
    outputs: tuple
    params: tuple = ()
    x0: tuple = ()
    compiled: bool = False
    compile_error: str = ""
    vectorised: bool = True
    python_rhs: Callable | None = field(default=None, repr=False, compare=False)
    python_output: Callable | None = field(default=None, repr=False, compare=False)

    @property
    def nstates(self) -> int:
        return len(self.states)

    @property
    def ninputs(self) -> int:
        return len(self.inputs)

    @property
    def noutputs(self) -> int:
        return len(self.outputs)

    def derivative(self, t: float, x: Any, u: Any) -> np.ndarray:
        """``f(t, x, u)`` of one state, in Python (for checks and linearisation)."""
        f = self.python_rhs or self.rhs
        return np.asarray(f(float(t), np.asarray(x, float), np.asarray(u, float),
                            np.asarray(self.params, float)), dtype=float).reshape(-1)

    def measure(self, t: float, x: Any, u: Any) -> np.ndarray:
        """``g(t, x, u)`` of one state, in Python."""
        g = self.python_output or self.output
        return np.asarray(g(float(t), np.asarray(x, float), np.asarray(u, float),
                            np.asarray(self.params, float)), dtype=float).reshape(-1)


def _names(value, prefix, n, key):
    if value is None:
        if n is None:
            raise ValueError(f"{key}: give the names (or their number)")
        return tuple(f"{prefix}[{i}]" for i in range(n))
    if isinstance(value, int) and not isinstance(value, bool):
        if value < 1:
            raise ValueError(f"{key}: need at least one (got {value})")
        return tuple(f"{prefix}[{i}]" for i in range(value))
    if isinstance(value, str):
        value = (value,)
    names = tuple(value)
    if not names or not all(isinstance(v, str) and v for v in names):
        raise ValueError(f"{key}: expected a list of non-empty names (got {value!r})")
    if len(set(names)) != len(names):
        raise ValueError(f"{key}: names repeat ({', '.join(names)})")
    return names


def _float_vector(value, key, n=None):
    try:
        v = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise TypeError(f"{key}: expected numbers (got {value!r})") from None
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{key}: values must be finite (got {plain(value)!r})")
    if n is not None and v.size != n:
        raise ValueError(f"{key}: expected {n} values (got {v.size})")
    return v


def _state_output(t, x, u, params):
    return x


def nonlinear_plant(rhs: Any, output: Callable | None = None, *, states: Any = None,
                    inputs: Any = None, outputs: Any = None, params: Any = (),
                    x0: Any = None, compile: bool = True) -> NonlinearPlant:
    """A :class:`NonlinearPlant` from two functions or a python-control ``NonlinearIOSystem``.

    Parameters
    ----------
    rhs : callable or control.NonlinearIOSystem
        ``f(t, x, u, params) -> dx``. A ``NonlinearIOSystem`` brings its own names,
        output function and parameters (its ``params`` dict, passed to its functions as
        python-control does; such functions run on the numpy path).
    output : callable, optional
        ``g(t, x, u, params) -> y``; default the whole state.
    states, inputs, outputs : list of str or int
        Names (or how many: ``x[0]``, ...). ``outputs`` defaults to the state names
        when ``output`` is not given.
    params : sequence of float
        Parameters passed to both functions as one float array.
    x0 : sequence of float, optional
        Initial state (default zeros).
    compile : bool
        Try numba (default). A failure warns once (:class:`NonlinearPlantWarning`) with
        numba's reason and keeps the numpy path.

    Returns
    -------
    NonlinearPlant

    Examples
    --------
    >>> import numpy as np
    >>> def pendulum(t, x, u, p):
    ...     return np.array([x[1], -p[0] * np.sin(x[0]) - p[1] * x[1] + u[0]])
    >>> plant = nonlinear_plant(pendulum, states=["angle", "rate"], inputs=["torque"],
    ...                         params=[9.81, 0.1])
    >>> plant.compiled, plant.outputs
    (True, ('angle', 'rate'))
    """
    try:
        import control
    except ImportError:  # pragma: no cover - python-control is a dependency
        control = None
    if control is not None and isinstance(rhs, control.NonlinearIOSystem):
        return _from_nlsys(rhs, params=params, x0=x0)
    if not callable(rhs):
        raise TypeError(f"plant: expected a function f(t, x, u, params) or a "
                        f"control.NonlinearIOSystem (got {type(rhs).__name__})")
    if output is not None and not callable(output):
        raise TypeError(f"plant output: expected a function g(t, x, u, params) "
                        f"(got {type(output).__name__})")
    states = _names(states, "x", None, "states")
    inputs = _names(inputs, "u", None, "inputs")
    if output is None:
        outputs = states if outputs is None else _names(outputs, "y", None, "outputs")
        if len(outputs) != len(states):
            raise ValueError(f"outputs: without an output function the outputs are the "
                             f"{len(states)} states (got {len(outputs)} names)")
        output = _state_output
    else:
        outputs = _names(outputs, "y", None, "outputs")
    p = _float_vector(params, "params")
    x0v = np.zeros(len(states)) if x0 is None else _float_vector(x0, "x0", len(states))
    plant = NonlinearPlant(rhs=rhs, output=output, states=states, inputs=inputs,
                           outputs=outputs, params=tuple(float(v) for v in p),
                           x0=tuple(float(v) for v in x0v), python_rhs=rhs,
                           python_output=output)
    _check_shapes(plant)
    if not compile:
        return _with_vector_check(plant, "compile=False")
    return _compiled(plant)


def _from_nlsys(sys, params=(), x0=None):
    names = {key: tuple(getattr(sys, f"{key[:-1]}_labels")) for key in ("states", "inputs",
                                                                          "outputs")}
    given = dict(getattr(sys, "params", {}) or {})
    if params not in ((), None):
        if not isinstance(params, dict):
            raise TypeError("params: a NonlinearIOSystem takes its parameters as a dict")
        given.update(params)
    upd, out = sys.updfcn, sys.outfcn

    def rhs(t, x, u, _p):
        return upd(t, x, u, given)

    def output(t, x, u, _p):
        return x if out is None else out(t, x, u, given)

    x0v = np.zeros(sys.nstates) if x0 is None else _float_vector(x0, "x0", sys.nstates)
    plant = NonlinearPlant(rhs=rhs, output=output, x0=tuple(float(v) for v in x0v),
                           python_rhs=rhs, python_output=output, **names)
    _check_shapes(plant)
    return _with_vector_check(plant, "a NonlinearIOSystem's functions take a params dict, "
                                     "which numba cannot pass")


def _check_shapes(plant):
    x, u = np.asarray(plant.x0, float), np.zeros(plant.ninputs)
    for what, fn, n in (("rhs", plant.derivative, plant.nstates),
                        ("output", plant.measure, plant.noutputs)):
        try:
            value = fn(0.0, x, u)
        except Exception as exc:  # the user's code: say which function failed and how
            raise ValueError(f"plant {what}: calling it at x0 with zero inputs failed: "
                             f"{type(exc).__name__}: {exc}") from None
        if value.size != n:
            raise ValueError(f"plant {what}: returned {value.size} values; expected {n} "
                             f"({'states' if what == 'rhs' else 'outputs'})")


def _probe(plant):
    """A state and input away from zero (so that no term vanishes by accident)."""
    rng = np.random.default_rng(0)
    x = np.asarray(plant.x0, float) + rng.uniform(0.1, 0.3, plant.nstates)
    u = rng.uniform(0.1, 0.3, plant.ninputs)
    return x, u


def _with_vector_check(plant, why):
    """The plant on the numpy path: its functions called on ``(n, n_runs)`` arrays, or
    one run at a time when they do not take them."""
    x, u = _probe(plant)
    xs, us = np.stack([x, 2 * x], axis=1), np.stack([u, 2 * u], axis=1)
    p = np.asarray(plant.params, float)
    vectorised = True
    try:
        for fn, single in ((plant.rhs, plant.derivative), (plant.output, plant.measure)):
            both = np.asarray(fn(0.0, xs, us, p), dtype=float)
            want = np.stack([single(0.0, x, u), single(0.0, 2 * x, 2 * u)], axis=1)
            if both.shape != want.shape or not np.allclose(both, want, rtol=1e-12, atol=0):
                vectorised = False
    except Exception:  # noqa: BLE001 - any failure on arrays means one run at a time
        vectorised = False
    return NonlinearPlant(**{**plant.__dict__, "compiled": False, "compile_error": why,
                             "vectorised": vectorised})


def _compiled(plant):
    x, u = _probe(plant)
    p = np.asarray(plant.params, float)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            f = _jit(plant.rhs)
            g = _jit(plant.output) if plant.output is not _state_output else _state_output_nb
            fx = np.asarray(f(0.0, x, u, p), dtype=float)
            gx = np.asarray(g(0.0, x, u, p), dtype=float)
    except Exception as exc:  # numba's errors are many classes; keep its first line
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        warnings.warn(f"plant: numba cannot compile the plant's functions ({reason}); "
                      f"runs take the slower numpy path", NonlinearPlantWarning, stacklevel=3)
        return _with_vector_check(plant, reason)
    if not (np.allclose(fx, plant.derivative(0.0, x, u), rtol=1e-12, atol=1e-300)
            and np.allclose(gx, plant.measure(0.0, x, u), rtol=1e-12, atol=1e-300)):
        warnings.warn("plant: the numba-compiled functions disagree with Python; runs take the "
                      "numpy path", NonlinearPlantWarning, stacklevel=3)
        return _with_vector_check(plant, "compiled functions disagree with Python")
    return NonlinearPlant(**{**plant.__dict__, "rhs": f, "output": g, "compiled": True})


def _jit(fn):
    return fn if isinstance(fn, Dispatcher) else njit(fn)


@njit(cache=True)
def _state_output_nb(t, x, u, params):
    return x.copy()


@njit(cache=True, inline="always")
def rk4_update(x, h, k1, k2, k3, k4):
    """The classical Runge-Kutta step from the four stages (one home of its weights)."""
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


# not cached: numba keys the cache on the type of ``f``, which names the user's module
# (unpickling that index in another process fails where the module is not importable)
@njit
def _advance(f, t, x, u, p, dt, substeps, method):
    """The plant over one step ``dt`` from ``(t, x)`` with ``u`` held; ``method`` 0 is
    RK4, 1 forward Euler (``x + f*dt``, the paper's order)."""
    h = dt / substeps
    for i in range(substeps):
        ti = t + i * h
        k1 = np.asarray(f(ti, x, u, p), dtype=np.float64)
        if method == 1:
            x = x + k1 * h
            continue
        k2 = np.asarray(f(ti + 0.5 * h, x + (0.5 * h) * k1, u, p), dtype=np.float64)
        k3 = np.asarray(f(ti + 0.5 * h, x + (0.5 * h) * k2, u, p), dtype=np.float64)
        k4 = np.asarray(f(ti + h, x + h * k3, u, p), dtype=np.float64)
        x = rk4_update(x, h, k1, k2, k3, k4)
    return x


def advance_numpy(plant: NonlinearPlant, t: float, x: np.ndarray, u: np.ndarray, dt: float,
                  substeps: int, method: str) -> np.ndarray:
    """:func:`_advance` on the numpy path: ``x`` and ``u`` of shape ``(n, n_runs)``,
    in the same order of operations."""
    p = np.asarray(plant.params, float)
    if plant.vectorised:
        def f(tt, xx):
            return np.asarray(plant.python_rhs(tt, xx, u, p), dtype=float).reshape(xx.shape)
    else:
        def f(tt, xx):
            return np.stack([plant.derivative(tt, xx[:, j], u[:, j])
                             for j in range(xx.shape[1])], axis=1)
    h = dt / substeps
    for i in range(substeps):
        ti = t + i * h
        k1 = f(ti, x)
        if method == "euler":
            x = x + k1 * h
            continue
        k2 = f(ti + 0.5 * h, x + (0.5 * h) * k1)
        k3 = f(ti + 0.5 * h, x + (0.5 * h) * k2)
        k4 = f(ti + h, x + h * k3)
        x = rk4_update(x, h, k1, k2, k3, k4)
    return x


def check_integrator(method: Any, substeps: Any) -> None:
    """Refuse an unknown method or a substep count that is not a positive integer."""
    if method not in INTEGRATORS:
        raise ValueError(f"integrator: unknown method {method!r}; expected one of "
                         f"{', '.join(INTEGRATORS)}")
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ValueError(f"substeps: expected an integer >= 1 (got {plain(substeps)!r})")


def integrate(plant: NonlinearPlant, u: Any, h: float, *, x0: Any = None, method: str = "rk4",
              substeps: int = 4) -> np.ndarray:
    """The plant's states at the samples ``t_k = k*h`` under inputs held over each sample.

    Parameters
    ----------
    plant : NonlinearPlant
    u : array_like, shape (N, n_inputs)
        Input held over ``[t_k, t_{k+1})``.
    h : float
        Sample time (s).
    x0 : array_like, optional
        Initial state (default the plant's).
    method : {"rk4", "euler"}
    substeps : int
        Integrator steps per sample.

    Returns
    -------
    ndarray, shape (N + 1, n_states)

    Examples
    --------
    >>> import numpy as np
    >>> def decay(t, x, u, p):
    ...     return -x + u
    >>> plant = nonlinear_plant(decay, states=["x"], inputs=["u"], x0=[1.0])
    >>> x = integrate(plant, np.zeros((100, 1)), 0.01)
    >>> bool(abs(x[-1, 0] - np.exp(-1.0)) < 1e-12)
    True
    """
    check_integrator(method, substeps)
    if not (isinstance(h, (int, float)) and math.isfinite(h) and h > 0):
        raise ValueError(f"h: expected a finite step > 0 (got {plain(h)!r})")
    u = np.asarray(u, dtype=float)
    if u.ndim != 2 or u.shape[1] != plant.ninputs:
        raise ValueError(f"u: expected shape (N, {plant.ninputs}) (got {u.shape})")
    x = np.asarray(plant.x0 if x0 is None else x0, dtype=float).copy()
    out = np.empty((u.shape[0] + 1, plant.nstates))
    out[0] = x
    p = np.asarray(plant.params, float)
    code = 0 if method == "rk4" else 1
    for k in range(u.shape[0]):
        if plant.compiled:
            x = _advance(plant.rhs, k * h, x, u[k].copy(), p, float(h), int(substeps), code)
        else:
            x = advance_numpy(plant, k * h, x[:, None], u[k][:, None], float(h), int(substeps),
                              method)[:, 0]
        out[k + 1] = x
    return out


def linearize(plant: NonlinearPlant, x0: Any = None, u0: Any = None, *, t: float = 0.0,
              eps: float | None = None) -> Any:
    """The plant's Jacobians about ``(x0, u0)`` by central differences, as a
    python-control ``StateSpace`` with the plant's names.

    Parameters
    ----------
    plant : NonlinearPlant
    x0, u0 : array_like, optional
        Operating point (default the plant's ``x0`` and zero inputs). It need not be an
        equilibrium: the model is then the local dynamics of the deviations only.
    t : float
    eps : float, optional
        Relative step (default ``eps**(1/3)``, the central difference's optimum).

    Returns
    -------
    control.StateSpace
        Continuous-time ``(A, B, C, D)``.

    Examples
    --------
    >>> import numpy as np
    >>> def pendulum(t, x, u, p):
    ...     return np.array([x[1], -9.81 * np.sin(x[0]) + u[0]])
    >>> sys = linearize(nonlinear_plant(pendulum, states=2, inputs=1))
    >>> np.round(sys.A, 6).tolist()
    [[0.0, 1.0], [-9.81, 0.0]]
    """
    import control

    x = np.asarray(plant.x0 if x0 is None else x0, dtype=float)
    u = np.zeros(plant.ninputs) if u0 is None else np.asarray(u0, dtype=float)
    x = _float_vector(x, "x0", plant.nstates)
    u = _float_vector(u, "u0", plant.ninputs)
    rel = np.finfo(float).eps ** (1 / 3) if eps is None else float(eps)

    def jac(fn, at, which):
        base = (x, u)
        cols = []
        for i in range(at.size):
            d = rel * max(1.0, abs(at[i]))
            hi, lo = at.copy(), at.copy()
            hi[i] += d
            lo[i] -= d
            args_hi = (hi, base[1]) if which == 0 else (base[0], hi)
            args_lo = (lo, base[1]) if which == 0 else (base[0], lo)
            cols.append((fn(t, *args_hi) - fn(t, *args_lo)) / (hi[i] - lo[i]))
        return np.stack(cols, axis=1) if cols else np.zeros((fn(t, x, u).size, 0))

    a, b = jac(plant.derivative, x, 0), jac(plant.derivative, u, 1)
    c, d = jac(plant.measure, x, 0), jac(plant.measure, u, 1)
    return control.ss(a, b, c, d, states=list(plant.states), inputs=list(plant.inputs),
                      outputs=list(plant.outputs))
