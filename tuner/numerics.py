"""Integral and derivative rules of the discrete PID, as one-step stencils.

At controller step ``m = 1, 2, ...`` the controller has seen the errors
``e_1 .. e_m`` (``e_j`` sampled at ``t_{j-1}``). Every rule here is linear in the
error history and needs only the last three errors and one running sum ``S``:

    S_m = S_{m-1} + s0*e_m + s1*e_{m-1} + s2*e_{m-2}          (running sum)
    I_m = S_m     + i0*e_m + i1*e_{m-1} + i2*e_{m-2}          (integral output)
    D_m =           d0*e_m + d1*e_{m-1} + d2*e_{m-2}          (derivative output)

The nine coefficients depend only on the rule, ``m`` and ``h``, so a rule is fully
described by its *stencil*. The simulator applies stencils as an O(1)-per-step
recurrence; the stability analysis builds the loop's one-step matrices from the
very same stencils, so a new rule gets its exact stability test for free.

Integral rules
--------------
``simpson-paper``
    The paper's composite Simpson: odd ``m`` Simpson over all ``m`` points; even
    ``m`` Simpson over the first ``m - 1`` points plus a trapezoid on the last
    interval. At ``m = 2`` the paper's code counts ``e_1`` twice in its "Simpson
    part": ``I_2 = 2h/3*e_1 + h/2*(e_1 + e_2)`` (SPEC section 1); reproduced here.
``simpson``
    The same rule without the ``m = 2`` quirk (``I_2 = h/2*(e_1 + e_2)``).
``trapezoid``
    Composite trapezoid over ``e_1 .. e_m``.
``rectangle``
    Left Riemann sum ``h*(e_1 + ... + e_{m-1})`` (explicit: the current error
    enters the integral one step later).

Derivative rules
----------------
``backward3``
    The paper's 3-point backward difference ``(e_{m-2} - 4e_{m-1} + 3e_m)/(2h)``;
    ``(e_2 - e_1)/h`` at ``m = 2``; 0 at ``m = 1``.
``backward2``
    ``(e_m - e_{m-1})/h``; 0 at ``m = 1``.

The optional first-order derivative filter (time constant ``Tf``) is the
backward-Euler discretisation ``Df_m = Df_{m-1} + alpha*(D_m - Df_{m-1})`` with
``alpha = h/(Tf + h)``; see :func:`filter_coefficient`.
"""

import numpy as np
from numpy.typing import ArrayLike

from tuner._checks import plain

__all__ = [
    "DERIVATIVE_RULES",
    "INTEGRAL_RULES",
    "PERIOD",
    "RUNNING_SHIFT",
    "derivative_stencil",
    "differentiate",
    "filter_coefficient",
    "integral_stencil",
    "integrate",
    "run_stencils",
    "stencil_table",
]

INTEGRAL_RULES = ("simpson-paper", "simpson", "trapezoid", "rectangle")
DERIVATIVE_RULES = ("backward3", "backward2")

#: Period of each integral rule's stencil in ``m`` once it has left its start-up
#: steps (``m >= 3``): Simpson alternates odd/even steps, the others do not.
PERIOD = {"simpson-paper": 2, "simpson": 2, "trapezoid": 1, "rectangle": 1}

#: First step from which every stencil is periodic (start-up is over).
STEADY_FROM = 3


def _check_rule(rule, known, kind):
    if rule not in known:
        raise ValueError(f"unknown {kind} rule {rule!r}; expected one of {', '.join(known)}")


def _check_step(m, h):
    if int(m) != m or m < 1:
        raise ValueError(f"step index m must be an integer >= 1 (got {plain(m)!r})")
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"h must be a finite number > 0 (got {plain(h)!r})")


def integral_stencil(rule: str, m: int, h: float) -> tuple[float, ...]:
    """Coefficients of the integral rule at step ``m``.

    Parameters
    ----------
    rule : str
        One of :data:`INTEGRAL_RULES`.
    m : int
        Controller step, ``m >= 1`` (the controller has seen ``m`` errors).
    h : float
        Sample spacing (s), ``h > 0``.

    Returns
    -------
    tuple of float
        ``(s0, s1, s2, i0, i1, i2)``: the running-sum update and the output
        correction, both applied to ``(e_m, e_{m-1}, e_{m-2})``.
    """
    _check_rule(rule, INTEGRAL_RULES, "integral")
    _check_step(m, h)
    zero = (0.0, 0.0, 0.0)
    if m == 1:
        return zero + zero
    if rule in ("simpson-paper", "simpson"):
        if m == 2:
            quirk = 2.0 * h / 3.0 if rule == "simpson-paper" else 0.0
            return zero + (h / 2.0, quirk + h / 2.0, 0.0)
        if m % 2 == 1:
            # close one more Simpson panel over (e_{m-2}, e_{m-1}, e_m)
            return (h / 3.0, 4.0 * h / 3.0, h / 3.0) + zero
        # even m: Simpson prefix plus a trapezoid on the last interval
        return zero + (h / 2.0, h / 2.0, 0.0)
    if rule == "trapezoid":
        return (h / 2.0, h / 2.0, 0.0) + zero
    return (0.0, h, 0.0) + zero  # rectangle (left Riemann sum)


def derivative_stencil(rule: str, m: int, h: float) -> tuple[float, float, float]:
    """Coefficients ``(d0, d1, d2)`` of the derivative rule at step ``m``.

    Parameters
    ----------
    rule : str
        One of :data:`DERIVATIVE_RULES`.
    m : int
        Controller step, ``m >= 1``.
    h : float
        Sample spacing (s), ``h > 0``.
    """
    _check_rule(rule, DERIVATIVE_RULES, "derivative")
    _check_step(m, h)
    if m == 1:
        return (0.0, 0.0, 0.0)
    if rule == "backward2" or m == 2:
        return (1.0 / h, -1.0 / h, 0.0)
    return (1.5 / h, -2.0 / h, 0.5 / h)


#: Steps a running controller has taken before the first sample of a run: its stencil
#: rows are the at-rest rows this many steps on (past the start-up, in Simpson's phase).
RUNNING_SHIFT = 2


def stencil_table(integral: str, derivative: str, n: int, h: float,
                  start: str = "at-rest") -> np.ndarray:
    """Stencils of steps ``m = 0 .. n`` as one ``(n + 1, 9)`` array.

    Row ``m`` holds ``(s0, s1, s2, i0, i1, i2, d0, d1, d2)``; row 0 is unused
    (zeros) so that rows are indexed by ``m``. Only the start-up rows and one
    period are computed; the rest repeat them.

    ``start="running"``: the controller has run at rest before the first sample
    (its past errors and running sum are zero), so every row is a steady row: row
    ``m`` is the at-rest row ``m + RUNNING_SHIFT`` (a Simpson rule's first step
    closes a panel). With zero past errors, the first steps then see the jump of a
    set-point step, as a transfer function of the rules does.
    """
    if int(n) != n or n < 0:
        raise ValueError(f"number of steps must be an integer >= 0 (got {plain(n)!r})")
    if start not in ("at-rest", "running"):
        raise ValueError(f"start: unknown value {start!r}; expected at-rest or running")
    shift = RUNNING_SHIFT if start == "running" else 0
    table = np.zeros((n + 1 + shift, 9))
    period = PERIOD[integral] if integral in PERIOD else 1
    last_distinct = min(n + shift, STEADY_FROM + period - 1)
    for m in range(1, last_distinct + 1):
        table[m, :6] = integral_stencil(integral, m, h)
        table[m, 6:] = derivative_stencil(derivative, m, h)
    if n + shift > last_distinct:
        # rows repeat with the rule's period from STEADY_FROM on
        first = last_distinct + 1 - period
        reps = np.arange(last_distinct + 1, n + shift + 1)
        table[last_distinct + 1:] = table[first + (reps - first) % period]
    if shift:
        table = np.concatenate([np.zeros((1, 9)), table[1 + shift:]])
    return table


def filter_coefficient(tf: float, h: float) -> float:
    """Smoothing coefficient ``alpha = h/(Tf + h)`` of the derivative filter.

    ``tf == 0`` (no filter) gives exactly 1.
    """
    if not (np.isfinite(tf) and tf >= 0):
        raise ValueError(f"derivative filter time constant must be finite and >= 0 (got {plain(tf)!r})")
    return 1.0 if tf == 0 else h / (tf + h)


def run_stencils(table: np.ndarray, e: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """The integral and the derivative of a whole sequence by a stencil table.

    The recurrence of the module docstring, vectorised: the running sum is a
    cumulative sum of the per-step terms, added in the recurrence's own order
    (``numpy.cumsum`` accumulates left to right).

    Parameters
    ----------
    table : ndarray, shape (>= n + 1, 9)
        A table of :func:`stencil_table` (its row ``m`` applies at step ``m``).
    e : array_like, shape (n,)
        The sequence ``e_1 .. e_n``.

    Returns
    -------
    integral, derivative : ndarray, shape (n,)
        The controller's integral and derivative at every step.
    """
    e = np.asarray(e, dtype=float)
    n = e.shape[0]
    c = table[1:n + 1]
    e1 = np.concatenate(([0.0], e[:-1]))
    e2 = np.concatenate(([0.0, 0.0], e[:-2]))[:n]
    s = np.cumsum(c[:, 0] * e + c[:, 1] * e1 + c[:, 2] * e2)
    integral = s + c[:, 3] * e + c[:, 4] * e1 + c[:, 5] * e2
    derivative = c[:, 6] * e + c[:, 7] * e1 + c[:, 8] * e2
    return integral, derivative


def integrate(rule: str, e: ArrayLike, h: float) -> np.ndarray:
    """Apply an integral rule to a whole error sequence by the O(1) recurrence.

    Parameters
    ----------
    rule : str
        One of :data:`INTEGRAL_RULES`.
    e : array_like, shape (n,)
        Errors ``e_1 .. e_n`` sampled every ``h``.
    h : float
        Sample spacing (s).

    Returns
    -------
    ndarray, shape (n,)
        ``I_1 .. I_n``: entry ``m - 1`` approximates the integral of ``e`` over
        ``[0, (m - 1)*h]``.

    Examples
    --------
    Simpson's rule is exact on cubics: the integral of ``t**3`` over ``[0, 1]``.

    >>> import numpy as np
    >>> t = np.arange(11) * 0.1
    >>> float(integrate("simpson", t**3, 0.1)[-1])
    0.25
    """
    e = np.ascontiguousarray(e, dtype=float)
    return run_stencils(stencil_table(rule, "backward2", e.shape[0], h), e)[0]


def differentiate(rule: str, e: ArrayLike, h: float) -> np.ndarray:
    """Apply a derivative rule to a whole error sequence.

    Returns ``D_1 .. D_n``: entry ``m - 1`` approximates ``de/dt`` at ``(m - 1)*h``
    (the arguments as for :func:`integrate`, ``rule`` one of :data:`DERIVATIVE_RULES`).

    Examples
    --------
    The 3-point backward rule is exact on quadratics: ``d(t**2)/dt = 2`` at ``t = 1``.

    >>> import numpy as np
    >>> t = np.arange(11) * 0.1
    >>> round(float(differentiate("backward3", t**2, 0.1)[-1]), 12)
    2.0
    """
    e = np.ascontiguousarray(e, dtype=float)
    return run_stencils(stencil_table("trapezoid", rule, e.shape[0], h), e)[1]
