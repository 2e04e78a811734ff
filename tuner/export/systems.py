"""tuner's controller and closed loop as python-control systems, exactly as simulated.

For a linear loop (no ``w_max``, no ``accel_max``) every step of
:mod:`tuner.simulator` is linear in the loop's state, so the loop is a discrete
state space with sample time ``h``:

- :func:`to_control`: the controller's ``control.TransferFunction`` (time-invariant
  integral rules, trapezoid and rectangle), in its steady state;
- :func:`loop`: the closed loop as a ``control.StateSpace`` with inputs
  ``(r, d)`` (reference, input disturbance) and outputs ``(y, u)`` (plant output,
  and the command ``w`` the controller computes: ``tuner simulate``'s ``w``);
  for the Simpson rules the exact period-2 lifted loop with ``dt = 2h``;
- :func:`loop_start`: the exact initial state of that system, so that
  ``control.forced_response`` reproduces the simulator *including* the start-up
  steps ``m = 1, 2`` (see below);
- :func:`sampled_plant`: the actuator and plant from the command ``w`` to ``y``
  at the controller step (``controller * plant`` is the loop transfer function).

The state is the loop's state before step ``m`` (sample ``k = m - 1``), in the
order of :func:`tuner.stability.monodromy`'s (with the measurements added)::

    z0 .. z(n-1)     plant state z_k (the plant sampled at dt_kin, one step per h)
    e_m-1, e_m-2     the errors of the previous steps (as deep as the rules read)
    y_m-1, y_m-2     the previous measurements (derivative on measurement, or c = 0)
    g_m-1, g_m-2     the previous derivative inputs c*r - y (a weight 0 < c < 1)
    S                the integral rule's running sum S_(m-1) (left out at ki = 0, where it
                     never feeds back: as in tuner.stability, no spurious pole at 1)
    Df               the filtered derivative (derivative_filter > 0)
    wa               the motor lag's output (motor_tau > 0)
    v_m-1 .. v_m-d   the input delay line (newest first)

and one step is the simulator's: ``e_m = r_k - y_k``, the stencil row's running
sum, integral and derivative, the filter, ``w_m = kp*e_m + ki*I_m + kd*Df_m``,
the lag, ``v_m = wa_m + d_k``, the delay, ``z_(k+1) = Ad z_k + Bd v_(m-d)``. The
blocks (controller, lag, disturbance junction, delay line, plant) are
python-control systems in these coordinates and ``control.interconnect`` closes
the loop.

Start-up
--------
The stencils of steps ``m = 1, 2`` differ from the steady ones (no derivative
kick at ``m = 1``, the 3-point rule's two-point ``m = 2``, the trapezoid's half
weight on ``e_1``). For the time-invariant rules the start-up rows are the
steady rows applied to a fictitious past: errors ``e_0, e_-1`` (on measurement:
measurements ``y_0, y_-1``) and a running sum ``S_0`` for which the steady
stencil computes at ``m = 1, 2`` exactly what the start-up rows compute, e.g.
``e_0 = 2e_1 - e_2``, ``e_-1 = 5e_1 - 4e_2``, ``S_0 = -h/2*(e_1 + e_0)`` for
trapezoid and backward3 on the error. The loop's state with that past (plant,
filter, lag and delay line at rest) is :func:`loop_start`'s state: it is affine
in the first inputs ``(r_0, d_0, r_1, d_1)`` (``e_2`` depends on the plant's first
step), and from it the time-invariant system reproduces every sample, the first
two included. For the Simpson rules the lifted system starts after the start-up:
:func:`loop_start` gives the exact state before step 3 (sample 2).
"""

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from tuner.export.controller import export_settings, gain_values
from tuner.frequency import LTI_RULES, frequency_model
from tuner.loop import describe
from tuner.numerics import PERIOD, STEADY_FROM, stencil_table
from tuner.settings import SimulationSettings, make_settings
from tuner.stability import require_linear

__all__ = ["INPUTS", "LIFTED_INPUTS", "LIFTED_OUTPUTS", "LOOP_NAMES", "OUTPUTS", "LoopStart",
           "loop", "loop_start", "sampled_plant", "to_control"]

#: Inputs of :func:`loop`'s time-invariant system: reference ``r_k``, input disturbance ``d_k``.
INPUTS = ("r", "d")
#: Outputs: the plant output ``y_k`` and the command ``u_k = w_(k+1)`` the controller computes.
OUTPUTS = ("y", "u")
#: Inputs and outputs of the period-2 lifted system, stacked over its two steps:
#: ``[0]`` the odd step ``m`` (sample ``k = m - 1``), ``[1]`` the even step after it.
LIFTED_INPUTS = ("r[0]", "d[0]", "r[1]", "d[1]")
LIFTED_OUTPUTS = ("y[0]", "u[0]", "y[1]", "u[1]")
#: Names of the systems :func:`loop` returns, by period.
LOOP_NAMES = {1: "tuner_loop", 2: "tuner_loop_lifted_2h"}
# relative size of the residual up to which the fictitious past reproduces the start-up
_START_TOL = 1e-12


@dataclass(frozen=True)
class LoopStart:
    """The exact initial state of :func:`loop`'s system, affine in the first inputs.

    ``state(u) = offset + gain @ (r_0, d_0, r_1, d_1)`` for the input array ``u``
    (rows ``r``, ``d``; columns the samples ``k = 0, 1, ...``).

    Attributes
    ----------
    offset : ndarray, shape (n,)
        The state for zero inputs (the plant's initial state ``z0`` and its
        consequences).
    gain : ndarray, shape (n, 4)
        How the state depends on ``(r_0, d_0, r_1, d_1)``.
    sample : int
        The sample the state belongs to: 0 for the time-invariant rules (the
        start-up is inside the state), 2 for the Simpson rules (the state before
        step 3, after the start-up).
    period : int
        1, or 2 for the lifted Simpson loop.
    states : tuple of str
        The state names (those of the system).
    """

    offset: np.ndarray
    gain: np.ndarray
    sample: int
    period: int
    states: tuple

    def _signals(self, u):
        arr = np.asarray(u, dtype=float)
        if arr.ndim != 2 or arr.shape[0] != len(INPUTS) or arr.shape[1] < 2:
            raise ValueError(f"u: must have shape (2, n) with n >= 2 (rows {', '.join(INPUTS)}; "
                             f"got {arr.shape})")
        if not np.all(np.isfinite(arr)):
            raise ValueError("u: must be finite")
        return arr

    def state(self, u):
        """The initial state for the inputs ``u`` (shape ``(2, n)``, rows ``r``, ``d``)."""
        arr = self._signals(u)
        return self.offset + self.gain @ np.array([arr[0, 0], arr[1, 0], arr[0, 1], arr[1, 1]])

    def inputs(self, u):
        """The input array of :func:`loop`'s system for the per-sample inputs ``u``.

        ``u`` itself for period 1; for period 2 the samples from :attr:`sample` on,
        stacked by pairs (``LIFTED_INPUTS``; a trailing odd sample is dropped).
        """
        arr = self._signals(u)
        if self.period == 1:
            return arr
        pairs = (arr.shape[1] - self.sample) // 2
        seg = arr[:, self.sample:self.sample + 2 * pairs]
        return seg.reshape(2, pairs, 2).transpose(2, 0, 1).reshape(4, pairs)

    def outputs(self, stacked):
        """Per-sample outputs ``(y, u)``, shape ``(2, n)``, from the system's outputs.

        The identity for period 1; for period 2 the lifted outputs unstacked, the
        first column being sample :attr:`sample`.
        """
        arr = np.asarray(stacked, dtype=float)
        if self.period == 1:
            return arr
        return arr.reshape(2, 2, -1).transpose(1, 2, 0).reshape(2, -1)


# ----------------------------------------------------------------------------
# checks


def _linear(s):
    if s.disturbance_feedforward != 0:
        raise ValueError("disturbance_feedforward: the python-control export carries the set-point "
                         "weights, the reference feedforward and the filter, not the feedforward "
                         "of a measured disturbance; the C and Python exports carry it")
    return require_linear(s, "a python-control system")


def _time_invariant(s):
    if PERIOD[s.integral] != 1:
        raise ValueError(f"integral: the {s.integral!r} rule alternates with period 2, so the "
                         "controller has no transfer function (time-invariant rules: "
                         f"{', '.join(LTI_RULES)}); tuner.export.loop gives the exact period-2 "
                         "lifted closed loop")
    return s


def _loop_settings(settings, plant):
    s = export_settings(settings)
    if plant is not None:
        s = make_settings(s, plant=plant)
    return _linear(s)


# ----------------------------------------------------------------------------
# the controller's transfer function


def _pad(p, n):
    out = np.zeros(n)
    out[:len(p)] = p
    return out


def _rational_sum(terms):
    """``sum g*N/D`` over ``(g, (N, D))``, polynomials in ``q = z^-1`` (ascending), as
    ``(num, den)`` in descending powers of ``z`` (python-control's convention)."""
    if not terms:
        return np.array([0.0]), np.array([1.0])
    num, den = np.zeros(1), np.ones(1)
    for g, (n, d) in terms:
        # num/den + g*n/d over the common denominator den*d; each rule's term has its own
        # denominator (1, 1 - q, 1 - (1 - alpha)*q), so no factor is shared
        a, b = np.convolve(num, d), g * np.convolve(n, den)
        num = _pad(a, max(len(a), len(b))) + _pad(b, max(len(a), len(b)))
        den = np.convolve(den, d)
    width = max(len(num), len(den))
    # sum_i p_i q^i = z^-(width-1) * sum_i p_i z^(width-1-i): padded ascending q = descending z
    num, den = _pad(num, width), _pad(den, width)
    while width > 1 and num[-1] == 0.0 and den[-1] == 0.0:
        num, den, width = num[:-1], den[:-1], width - 1  # a common factor z
    return num, den


def to_control(gains: Mapping[str, float],
               settings: SimulationSettings | Mapping[str, Any] | None = None) -> Any:
    """The controller's exact discrete transfer function (steady state), ``dt = h``.

    ``C(z) = kp + ki*I(z) + kd*D(z)`` with ``I`` and ``D`` read off the steady
    stencil rows (``m >= 3``) of the integral and derivative rules, the
    derivative filter included (:func:`tuner.frequency.frequency_model`'s
    basis); terms with a zero gain are left out, so ``ki = 0`` has no integrator
    pole. With derivative on the error it maps ``e`` to ``w`` (input ``"e"``,
    output ``"w"``); with derivative on measurement, set-point weights ``b``, ``c``
    or a reference feedforward ``kff`` it is the 1x2 system from ``(r, y)``
    (reference, measurement) to ``w``:
    ``[b*kp + kff + ki*I + c*kd*D, -(kp + ki*I + kd*D)]`` (``c = 0`` on measurement). (python-control converts a MIMO transfer
    function to a state space, as ``forced_response`` and ``interconnect`` do, only
    with slycot installed; its channels ``c[0, 0]`` and ``c[0, 1]`` are SISO.)

    The transfer function is the controller once started. From zero initial
    conditions its response differs from tuner's controller in the start-up
    steps ``m = 1, 2`` (samples ``k = 0, 1``), by
    ``w_tf - w_tuner = ki*dI_m + kd*dDf_m`` with

    - trapezoid: ``dI_m = h/2*e_1`` at every step ``m >= 1`` (the running sum
      starts with a half weight ``h/2`` on ``e_1``, which stays in it; tuner's
      ``I_1 = 0``); rectangle: ``dI_m = 0`` (the same left sum);
    - backward2: ``dD_1 = e_1/h`` (the derivative kick tuner's ``D_1 = 0``
      avoids), ``dD_m = 0`` for ``m >= 2``; backward3: ``dD_1 = 3*e_1/(2h)``,
      ``dD_2 = (e_2 - 2*e_1)/(2h)``, 0 afterwards;
    - without filter ``dDf = dD``; with it ``dDf_m = (1 - alpha)*dDf_(m-1) + alpha*dD_m``,
      a difference that decays by ``1 - alpha`` per step;
    - with derivative on measurement ``-y`` takes the place of ``e`` in ``dD``.

    :func:`loop_start` gives the state with which a state-space form of the loop
    reproduces the start-up exactly.

    Parameters
    ----------
    gains : mapping
        ``{"kp", "ki", "kd"}``.
    settings : SimulationSettings or mapping, optional
        Integral rule ``trapezoid`` or ``rectangle``, no ``w_max``, no ``accel_max``.

    Returns
    -------
    control.TransferFunction

    Raises
    ------
    ValueError
        A Simpson rule (period 2: no transfer function), saturation or a rate
        limit (nonlinear), naming the setting.

    Examples
    --------
    >>> c = to_control({"kp": 2.0, "ki": 1.0, "kd": 0.0}, {"integral": "trapezoid", "h": 0.5})
    >>> c.num[0][0].tolist(), c.den[0][0].tolist()   # 2 + 0.25*(z + 1)/(z - 1)
    ([2.25, -1.75], [1.0, -1.0])
    """
    import control

    kp, ki, kd = gain_values(gains)
    s = _time_invariant(_linear(export_settings(settings)))
    one, integral, derivative = frequency_model(s).basis
    pi_terms = [(g, nd) for g, nd in ((kp, one), (ki, integral)) if g != 0]
    d_terms = [(kd, derivative)] if kd != 0 else []
    name = "tuner_pid"
    b, c, kff = s.setpoint_weight, s.c_weight, s.feedforward
    if b == 1 and c == 1 and kff == 0:
        num, den = _rational_sum(pi_terms + d_terms)
        return control.tf(num, den, s.h, inputs="e", outputs="w", name=name)
    # u = C_r r - C_y y: C_r = b kp + kff + ki I + c kd D, C_y = kp + ki I + kd D
    r_terms = [(g, nd) for g, nd in ((b * kp + kff, one), (ki, integral), (c * kd, derivative))
               if g != 0]
    num_r, den_r = _rational_sum(r_terms) if r_terms else ([0.0], [1.0])
    num_y, den_y = _rational_sum([(-g, nd) for g, nd in pi_terms + d_terms])
    return control.tf([[num_r, num_y]], [[den_r, den_y]], s.h, inputs=["r", "y"],
                      outputs=["w"], name=name)


# ----------------------------------------------------------------------------
# the loop's blocks, in the state coordinates of the module docstring


@dataclass(frozen=True)
class _Layout:
    """The loop of one setting: its dynamics, stencil rows and state names."""

    dyn: object  # tuner.loop.Dynamics
    z0: np.ndarray
    rows: np.ndarray  # (last + 1, 9): stencil rows by step m (row 0 unused)
    on_measurement: bool  # the derivative's input is not the error (c != 1)
    c: float  # the derivative's set-point weight: g = c*r - y (0 on measurement)
    nb: float  # 1 - b
    kff: float
    e_depth: int
    y_depth: int
    running_sum: bool  # ki != 0: with ki = 0 S never feeds back and is left out

    @property
    def period(self):
        return self.dyn.period

    @property
    def plant_states(self):
        return tuple(f"z{i}" for i in range(self.dyn.order))

    @property
    def controller_states(self):
        return (tuple(f"e_m-{j}" for j in range(1, self.e_depth + 1))
                + tuple(f"{self.g_name}_m-{j}" for j in range(1, self.y_depth + 1))
                + (("S",) if self.running_sum else ())
                + (("Df",) if self.dyn.has_filter else ()))

    @property
    def g_name(self):
        """The derivative input's history: ``y`` (``g = -y``) or ``g`` (``c*r - y``)."""
        return "y" if self.c == 0 else "g"

    @property
    def lag_states(self):
        return ("wa",) if self.dyn.has_lag else ()

    @property
    def delay_states(self):
        return tuple(f"v_m-{j}" for j in range(1, self.dyn.delay + 1))

    @property
    def states(self):
        return self.plant_states + self.controller_states + self.lag_states + self.delay_states


def _depth(parts):
    """The largest lag (1 or 2; 0 for none) with a non-zero coefficient in ``parts``
    (rows by step, columns the coefficients of e_m, e_(m-1), e_(m-2))."""
    used = np.flatnonzero(np.any(parts != 0.0, axis=0))
    return int(used.max()) if used.size else 0


def _layout(s, ki):
    loop_ = describe(s)
    dyn = loop_.dynamics
    last = STEADY_FROM + dyn.period - 1
    rows = stencil_table(dyn.integral, dyn.derivative, last, dyn.h, start=s.start)
    used = rows[1:]
    integral = max(_depth(used[:, 0:3]), _depth(used[:, 3:6]))
    derivative = _depth(used[:, 6:9])
    c = s.c_weight
    on_measurement = c != 1
    if on_measurement:
        e_depth, y_depth = integral, derivative
    else:
        e_depth, y_depth = max(integral, derivative), 0
    return _Layout(dyn=dyn, z0=np.asarray(loop_.z0, dtype=float), rows=rows,
                   on_measurement=on_measurement, c=float(c), nb=1.0 - s.setpoint_weight,
                   kff=float(s.feedforward), e_depth=e_depth, y_depth=y_depth,
                   running_sum=ki != 0)


def _controller_block(lay, row, gains):
    """The controller with stencil ``row`` as a state space from ``(r, y)`` to ``w``."""
    import control

    kp, ki, kd = gains
    names = lay.controller_states
    n = len(names)
    idx = {name: i for i, name in enumerate(names)}

    def unit(name):
        v = np.zeros(n + 2)  # the state, then the inputs r, y
        if name in idx:
            v[idx[name]] = 1.0
        return v

    r_in, y_in = np.zeros(n + 2), np.zeros(n + 2)
    r_in[n], y_in[n + 1] = 1.0, 1.0
    e = [r_in - y_in, unit("e_m-1"), unit("e_m-2")]
    if not lay.on_measurement:
        g = e
    elif lay.c == 0:
        g = [-y_in, -unit("y_m-1"), -unit("y_m-2")]
    else:
        g = [lay.c * r_in - y_in, unit("g_m-1"), unit("g_m-2")]
    s_new = unit("S") + sum(row[j] * e[j] for j in range(3))
    integ = s_new + sum(row[3 + j] * e[j] for j in range(3))
    deriv = sum(row[6 + j] * g[j] for j in range(3))
    alpha = lay.dyn.alpha
    if lay.dyn.has_filter:
        deriv = (1.0 - alpha) * unit("Df") + alpha * deriv
    w = kp * (e[0] - lay.nb * r_in) + ki * integ + kd * deriv + lay.kff * r_in
    new = {"S": s_new, "Df": deriv, "e_m-1": e[0], "e_m-2": unit("e_m-1"), "y_m-1": y_in,
           "y_m-2": unit("y_m-1"), "g_m-1": g[0], "g_m-2": unit("g_m-1")}
    ab = np.array([new[name] for name in names])
    return control.ss(ab[:, :n], ab[:, n:], w[None, :n], w[None, n:], lay.dyn.h,
                      inputs=["r", "y"], outputs=["w"], states=list(names), name="pid")


def _plant_blocks(lay):
    """Lag, delay line and plant, from the command ``w`` (and ``d``) to ``y``: the
    blocks and the name of the signal the disturbance junction feeds."""
    import control

    dyn, h = lay.dyn, lay.dyn.h
    blocks = []
    w = "w"
    if dyn.has_lag:  # wa_m = wa_(m-1) + beta*(w_m - wa_(m-1)), output wa_m
        b = dyn.beta
        blocks.append(control.ss([[1.0 - b]], [[b]], [[1.0 - b]], [[b]], h, inputs=["w"],
                                 outputs=["wa"], states=["wa"], name="lag"))
        w = "wa"
    plant_in = "v"
    if dyn.delay:  # a shift register: the plant gets v_(m-d)
        d = dyn.delay
        blocks.append(control.ss(np.eye(d, k=-1), np.eye(d, 1), np.eye(1, d, d - 1),
                                 np.zeros((1, 1)), h, inputs=["v"], outputs=["p"],
                                 states=list(lay.delay_states), name="delay"))
        plant_in = "p"
    a, b, c = dyn.matrices()
    # the plant sampled at dt_kin, stepped once per controller step h
    plant = control.ss(a, b[:, None], c[None, :], np.zeros((1, 1)), h, inputs=[plant_in],
                       outputs=["y"], states=list(lay.plant_states), name="plant")
    return [plant] + blocks, w


def _step_system(lay, row, gains, name):
    """The closed loop over one controller step with stencil ``row``."""
    import control

    h = lay.dyn.h
    blocks, applied = _plant_blocks(lay)
    plant, actuator = blocks[0], blocks[1:]
    junction = control.summing_junction(inputs=[applied, "d"], output="v", dt=h, name="dist")
    syslist = [plant, _controller_block(lay, row, gains), *actuator, junction]
    cl = control.interconnect(syslist, inplist=["r", "d"], outlist=["y", "w"], dt=h)
    expected = [f"{sys.name}_{x}" for sys in syslist for x in sys.state_labels]
    if list(cl.state_labels) != expected:  # the coordinates every caller relies on
        raise RuntimeError(f"control.interconnect ordered the states {cl.state_labels}, "
                           f"expected {expected}")
    return control.ss(cl.A, cl.B, cl.C, cl.D, h, inputs=list(INPUTS), outputs=list(OUTPUTS),
                      states=list(lay.states), name=name)


def _lift(odd, even, lay):
    """The two steps of a period as one step of ``dt = 2h`` (inputs and outputs stacked)."""
    import control

    a1, b1, c1, d1 = odd.A, odd.B, odd.C, odd.D
    a2, b2, c2, d2 = even.A, even.B, even.C, even.D
    a = a2 @ a1
    b = np.hstack([a2 @ b1, b2])
    c = np.vstack([c1, c2 @ a1])
    d = np.block([[d1, np.zeros_like(d2)], [c2 @ b1, d2]])
    return control.ss(a, b, c, d, 2.0 * lay.dyn.h, inputs=list(LIFTED_INPUTS),
                      outputs=list(LIFTED_OUTPUTS), states=list(lay.states),
                      name=LOOP_NAMES[2])


def loop(gains: Mapping[str, float], settings: SimulationSettings | Mapping[str, Any] | None = None,
         plant: Any = None) -> Any:
    """The closed loop as a python-control ``StateSpace``, exactly as tuner simulates it.

    Time-invariant rules (trapezoid, rectangle): ``dt = h``, inputs ``INPUTS =
    ("r", "d")`` (the reference ``r_k`` and the input disturbance ``d_k``, added
    to the actuator's output before the delay, as the simulator's
    ``disturbance``), outputs ``OUTPUTS = ("y", "u")``: the plant output ``y_k``
    (the robot's distance ``x``) and ``u_k``, the command ``w`` the controller
    computes at sample ``k`` (before the motor lag and the disturbance; what
    ``tuner simulate`` records as ``w``). The states are named as in the module
    docstring. The system is the loop once started (its steady stencil rows);
    ``control.forced_response(sys, inputs=u, initial_state=loop_start(...).state(u))``
    reproduces the start-up samples too.

    Simpson rules (period 2): the exact lifted loop over two steps, ``dt = 2h``,
    named ``"tuner_loop_lifted_2h"``: the state before every odd step ``m >= 3``
    (sample ``k = m - 1`` even), inputs ``LIFTED_INPUTS = (r[0], d[0], r[1], d[1])``
    stacked over the two steps (``[0]`` sample ``k``, ``[1]`` sample ``k + 1``),
    outputs ``LIFTED_OUTPUTS = (y[0], u[0], y[1], u[1])`` likewise. Its
    eigenvalues are those of :func:`tuner.stability.monodromy`.
    :meth:`LoopStart.inputs` and :meth:`LoopStart.outputs` stack and unstack.

    Sensor noise is not an input (with derivative on the error, noise ``n`` acts
    as the reference ``r - n``). The plant is sampled at ``dt_kin`` and stepped
    once per ``h`` (paper mode's ``dt_kin = 2h`` mismatch included).

    Parameters
    ----------
    gains : mapping
        ``{"kp", "ki", "kd"}``.
    settings : SimulationSettings or mapping, optional
        The loop (paper mode by default); no ``w_max``, no ``accel_max``.
    plant : Plant, python-control system or mapping, optional
        Replaces ``settings.plant`` (see :class:`~tuner.settings.SimulationSettings`).

    Returns
    -------
    control.StateSpace

    Raises
    ------
    ValueError
        Saturation or a rate limit (the loop is nonlinear), or a plant the
        simulator cannot use; the message names the setting.

    Examples
    --------
    >>> import numpy as np, control
    >>> from tuner import simulate
    >>> s = {"integral": "trapezoid", "horizon": 5.0}
    >>> sys = loop({"kp": 10.8, "ki": 17.7, "kd": 3.2}, s)
    >>> sys.input_labels, sys.output_labels, sys.dt
    (['r', 'd'], ['y', 'u'], 0.01)
    >>> u = np.vstack([np.ones(501), np.zeros(501)])        # a unit step, no disturbance
    >>> x0 = loop_start({"kp": 10.8, "ki": 17.7, "kd": 3.2}, s).state(u)
    >>> resp = control.forced_response(sys, inputs=u, initial_state=x0)
    >>> res = simulate(10.8, 17.7, 3.2, **s)
    >>> bool(np.allclose(resp.outputs[0], res.x, rtol=0, atol=1e-12))
    True
    """
    kp, ki, kd = gain_values(gains)
    lay = _layout(_loop_settings(settings, plant), ki)
    g = (kp, ki, kd)
    first = STEADY_FROM
    if lay.period == 1:
        return _step_system(lay, lay.rows[first], g, LOOP_NAMES[1])
    return _lift(_step_system(lay, lay.rows[first], g, "odd"),
                 _step_system(lay, lay.rows[first + 1], g, "even"), lay)


# ----------------------------------------------------------------------------
# the exact initial state


def _affine_steps(lay, gains):
    """The start-up steps m = 1, 2 as affine maps of ``xi = (1, r_0, d_0, r_1, d_1)``:
    the state before step 1, 2 and 3 (n x 5) and the output y at samples 0, 1."""
    x_init = np.zeros((len(lay.states), 5))
    x_init[:lay.dyn.order, 0] = lay.z0
    u0, u1 = np.zeros((2, 5)), np.zeros((2, 5))
    u0[0, 1], u0[1, 2], u1[0, 3], u1[1, 4] = 1.0, 1.0, 1.0, 1.0
    one = _step_system(lay, lay.rows[1], gains, "m1")
    two = _step_system(lay, lay.rows[2], gains, "m2")
    x1 = one.A @ x_init + one.B @ u0
    x2 = two.A @ x1 + two.B @ u1
    y0, y1 = one.C[0] @ x_init, two.C[0] @ x1  # y has no feedthrough
    return x_init, x1, x2, (y0, y1), (u0[0], u1[0])


def _fictitious_past(lay, ys, refs):
    """The controller's past (as affine forms in ``xi``) for which the steady stencil
    reproduces the start-up rows ``m = 1, 2``: ``{state name: form}``.

    With the derivative's input ``g`` (``e``, or ``-y`` on measurement), the steady
    derivative at ``m = 1, 2`` over ``(g_m, g_(m-1), g_(m-2))`` with unknown ``g_0,
    g_-1`` must equal the start-up row's over the true past (zeros); the running
    sum ``S_0`` then makes ``S_1`` agree. Every start-up condition (S, I and D at
    both steps) is checked afterwards.
    """
    rows = lay.rows
    steady, first, second = rows[STEADY_FROM], rows[1], rows[2]
    e = [refs[i] - ys[i] for i in range(2)]  # e_1, e_2
    g = (e if not lay.on_measurement else [lay.c * refs[i] - ys[i] for i in range(2)])
    zero = np.zeros(5)
    # unknowns g_0, g_-1: coefficient rows of the conditions at m = 1 and m = 2
    d_st, d1, d2 = steady[6:9], first[6:9], second[6:9]
    lhs = np.array([[d_st[1], d_st[2]], [d_st[2], 0.0]])
    rhs = np.array([(d1[0] - d_st[0]) * g[0],
                    (d2[0] - d_st[0]) * g[1] + (d2[1] - d_st[1]) * g[0]])
    # (2, 5): g_0, g_-1; least squares leaves a lag no steady row reads at 0
    past_g = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    if lay.on_measurement:
        past_e = [zero, zero]  # the integral's past stays the true one
    else:
        past_e = [past_g[0], past_g[1]]
    s_st, i_st = steady[0:3], steady[3:6]

    def hist(m, seq, past):  # (x_m, x_(m-1), x_(m-2)) with the fictitious past
        full = {1: seq[0], 2: seq[1], 0: past[0], -1: past[1]}
        return [full[m], full[m - 1], full[m - 2]]

    def apply(coef, vals):
        return sum(cf * v for cf, v in zip(coef, vals))

    s0 = apply(first[0:3], hist(1, e, [zero, zero])) - apply(s_st, hist(1, e, past_e))
    # the conditions, true minus steady-with-past; all must vanish identically
    true_s1 = apply(first[0:3], hist(1, e, [zero, zero]))
    st_s1 = s0 + apply(s_st, hist(1, e, past_e))
    true_s2 = true_s1 + apply(second[0:3], hist(2, e, [zero, zero]))
    st_s2 = st_s1 + apply(s_st, hist(2, e, past_e))
    residuals = [
        true_s1 - st_s1, true_s2 - st_s2,
        apply(first[3:6], hist(1, e, [zero, zero])) - apply(i_st, hist(1, e, past_e)),
        apply(second[3:6], hist(2, e, [zero, zero])) - apply(i_st, hist(2, e, past_e)),
        apply(d1, hist(1, g, [zero, zero])) - apply(d_st, hist(1, g, past_g)),
        apply(d2, hist(2, g, [zero, zero])) - apply(d_st, hist(2, g, past_g)),
    ]
    scale = max(1.0, *(np.abs(x).max() for x in (*e, *g, s0)))
    if max(np.abs(r).max() for r in residuals) > _START_TOL * scale:
        raise ValueError(f"integral: no fictitious past reproduces the start-up of "
                         f"{lay.dyn.integral!r} with {lay.dyn.derivative!r}")
    past = {"S": s0}
    for j in (1, 2):
        past[f"e_m-{j}"] = past_e[j - 1]
        # stored as measurements, y = -g (c = 0), or as the inputs g themselves
        past[f"y_m-{j}"] = -past_g[j - 1] if lay.on_measurement and lay.c == 0 else zero
        past[f"g_m-{j}"] = past_g[j - 1] if lay.on_measurement else zero
    return past


def loop_start(gains: Mapping[str, float],
               settings: SimulationSettings | Mapping[str, Any] | None = None,
               plant: Any = None) -> LoopStart:
    """The exact initial state of :func:`loop`'s system (see the module docstring).

    Time-invariant rules: the state at sample 0 from which the steady system
    reproduces the simulator from the first sample on, start-up steps included:
    the plant at its initial state, filter, lag and delay line at rest, and the
    controller's fictitious past for which the steady stencil rows compute the
    start-up rows. Simpson rules: the state before step 3 (sample 2), where the
    lifted system starts; samples 0 and 1 are the start-up.

    Parameters
    ----------
    gains, settings, plant
        As for :func:`loop`.

    Returns
    -------
    LoopStart
        ``state(u)`` is the ``initial_state`` for ``control.forced_response``.

    Examples
    --------
    >>> start = loop_start({"kp": 1.0, "ki": 2.0, "kd": 0.5},
    ...                    {"integral": "rectangle", "derivative": "backward2"})
    >>> start.states
    ('z0', 'e_m-1', 'S')
    >>> start.gain[1:, :2].tolist()   # e_0 = e_1 = r_0 (no derivative kick), S_0 = -h*e_0
    [[1.0, 0.0], [-0.01, 0.0]]
    """
    kp, ki, kd = gain_values(gains)
    lay = _layout(_loop_settings(settings, plant), ki)
    x_init, _, x2, ys, refs = _affine_steps(lay, (kp, ki, kd))
    if lay.period == 1:
        x0 = x_init.copy()
        past = _fictitious_past(lay, ys, refs)
        for i, name in enumerate(lay.states):
            if name in past:
                x0[i] = past[name]
        sample = 0
    else:
        x0, sample = x2, 2
    offset, gain = x0[:, 0] + 0.0, x0[:, 1:] + 0.0  # copies, with -0.0 as 0.0
    for arr in (offset, gain):
        arr.setflags(write=False)
    return LoopStart(offset=offset, gain=gain, sample=sample, period=lay.period,
                     states=lay.states)


def sampled_plant(settings: SimulationSettings | Mapping[str, Any] | None = None,
                  plant: Any = None) -> Any:
    """The actuator and plant from the command ``w`` to ``y`` at the controller step.

    Motor lag, input delay and the plant sampled at ``dt_kin``, as one
    ``control.StateSpace`` with ``dt = h`` (input ``"w"``, output ``"y"``, the
    states of :func:`loop` without the controller's): ``P(z)`` of
    :mod:`tuner.frequency`, so ``to_control(...) * sampled_plant(...)`` is the loop
    transfer function and ``control.feedback`` of it the loop from ``r`` to ``y``.

    Examples
    --------
    >>> p = sampled_plant({"dt_kin": 0.01})   # the robot r/s: r*dt_kin/(z - 1)
    >>> p.A.tolist(), p.B.tolist(), p.dt
    ([[1.0]], [[0.0005]], 0.01)
    """
    import control

    lay = _layout(_loop_settings(settings, plant), 0.0)
    blocks, applied = _plant_blocks(lay)
    plant_, actuator = blocks[0], blocks[1:]
    # no disturbance: the actuator's output is the plant's input
    link = control.summing_junction(inputs=[applied], output="v", dt=lay.dyn.h, name="dist")
    sys = control.interconnect([plant_, *actuator, link], inplist=["w"], outlist=["y"],
                               dt=lay.dyn.h)
    states = lay.plant_states + lay.lag_states + lay.delay_states
    return control.ss(sys.A, sys.B, sys.C, sys.D, lay.dyn.h, inputs=["w"], outputs=["y"],
                      states=list(states), name="tuner_plant")
