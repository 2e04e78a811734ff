"""Stability and loop-by-loop margins of a :class:`~tuner.network.Network`.

Both read the network's one-step map from the simulator itself: one step of the
controllers and the plant (:func:`tuner.network_sim._controllers`, the mixing, the
sampled plant) applied to unit states is the map's matrix, column by column. Nothing
about the rules is written out a second time, so a new rule gets its analysis for free.

- **Linear plants**: the map is exact. The loop is periodic in the controllers' rules
  (period 2 for the Simpson rules), and it is stable when the spectral radius of the
  product over one period (the monodromy matrix) is below 1: an exact test, as
  :mod:`tuner.stability` has it for one loop. Output and input limits are left out
  (the small-signal loop).
- **Nonlinear plants**: the same about an :class:`OperatingPoint`, from the Jacobians of
  the simulated plant step (its integrator included) by central differences: local
  stability, labelled ``local``.

Margins are per loop: the loop is opened at one controller's output (into the plant's
inputs or into the inner loop's set-point), the other loops closed. ``L`` is the
return ratio there; ``Ms = max |1/(1 + L)|`` and ``Mt = max |L/(1 + L)|`` on the unit
circle (a log grid refined about its peak), the gain margin the least factor that puts
``L`` on -1 at a phase crossover and the phase margin the least over the gain
crossovers (each crossing found by Brent's method). Margins need time-invariant rules
(not the Simpson rules), as the single loop's do.
"""

import math
from dataclasses import dataclass, replace
from typing import Any, Mapping

import numpy as np
from numba import njit

from tuner.network import Network, NetworkError, _Linear
from tuner.network_sim import (_DF, _E1, _E2, _LAG, _NSLOTS, _PHASE, _S, _STEPS, _WPREV,
                               _builtin, _builtin_advance, _controllers, _gain_batch, _inputs,
                               _plan)
from tuner.nonlinear import _advance, advance_numpy
from tuner.numerics import PERIOD, STEADY_FROM, filter_coefficient

__all__ = ["MARGINS", "LoopMargins", "NetworkStability", "OperatingPoint", "loop_basis",
           "loop_margins", "margin_values", "monodromy", "require_time_invariant",
           "sampled_model", "stability"]

# the frequency grid of the margins: points per decade, its lowest frequency times h,
# and the refinement rounds at a peak
_PER_DECADE = 200
_LOWEST = 1e-4
_REFINE = 3


@dataclass(frozen=True)
class OperatingPoint:
    """Where a nonlinear plant is linearised: state ``x`` and inputs ``u`` (a rest point
    of the loop: every controller's error zero and its command steady)."""

    x: tuple
    u: tuple = ()


@dataclass(frozen=True)
class NetworkStability:
    """Stability of a network's small-signal loop.

    Attributes
    ----------
    spectral_radius : float
        Of the monodromy matrix (one period of the rules).
    stable : bool
    local : bool
        About an operating point of a nonlinear plant (not global).
    period : int
    """

    spectral_radius: float
    stable: bool
    local: bool
    period: int

    @property
    def label(self) -> str:
        return "local (linearised about the operating point)" if self.local else "exact"


@dataclass(frozen=True)
class LoopMargins:
    """Margins of one loop opened at its controller's output, the others closed."""

    loop: str
    gain_margin: float
    phase_margin: float
    ms: float
    mt: float
    crossover: float
    local: bool

    def to_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in self.__dict__.items()}


def _jacobian(fn, at, rel=np.finfo(float).eps ** (1 / 3)):
    cols = []
    for i in range(at.size):
        d = rel * max(1.0, abs(at[i]))
        hi, lo = at.copy(), at.copy()
        hi[i] += d
        lo[i] -= d
        cols.append((fn(hi) - fn(lo)) / (hi[i] - lo[i]))
    return np.stack(cols, axis=1) if cols else np.zeros((fn(at).size, 0))


def sampled_model(net: Network, operating_point: OperatingPoint | None = None) -> _Linear:
    """The plant as the loop samples it, ``x+ = A x + B u``, ``y = C x + D u``: exact for a
    linear plant; for a nonlinear one the Jacobians of its simulated step (integrator and
    substeps included) about ``operating_point``."""
    plant = net.plant
    if net.linear:
        return plant.sampled(net.plant_step)
    if operating_point is None:
        raise NetworkError("operating_point: a nonlinear plant's stability and margins are "
                           "local: give the state and inputs to linearise about")
    x = np.asarray(operating_point.x, dtype=float).reshape(-1)
    u = np.asarray(operating_point.u if len(operating_point.u) else np.zeros(plant.ninputs),
                   dtype=float).reshape(-1)
    return net.derived(("linearised", x.tobytes(), u.tobytes()),
                       lambda: _linearised(net, x, u))


def _linearised(net, x, u):
    """:func:`sampled_model` of a nonlinear plant about ``(x, u)``."""
    plant = net.plant
    if x.size != plant.nstates or u.size != plant.ninputs or not (
            np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
        raise NetworkError(f"operating_point: expected {plant.nstates} finite states and "
                           f"{plant.ninputs} inputs (got {x.size} and {u.size})")
    p = np.asarray(plant.params, float)
    method = 0 if net.integrator == "rk4" else 1
    dt = net.plant_step
    kind = _builtin(plant)
    none = (np.zeros((0, 0)),) * 4

    def step(xx, uu):
        if kind is not None:
            return _builtin_advance(kind, 0.0, xx, uu, p, none, dt, net.substeps, method)
        if plant.compiled:
            return _advance(plant.rhs, 0.0, xx, uu, p, dt, net.substeps, method)
        return advance_numpy(plant, 0.0, xx[:, None], uu[:, None], dt, net.substeps,
                             net.integrator)[:, 0]

    a = _jacobian(lambda xx: step(xx, u), x)
    b = _jacobian(lambda uu: step(x, uu), u)
    c = _jacobian(lambda xx: plant.measure(0.0, xx, u), x)
    d = _jacobian(lambda uu: plant.measure(0.0, x, uu), u)
    return _Linear(a, b, c, d)


def _small_signal(plan):
    """The plan without set-points, signals and limits: the loop's deviations."""
    return replace(plan, sp_value=np.zeros_like(plan.sp_value),
                   signals=np.zeros_like(plan.signals),
                   exo_value=np.zeros_like(plan.exo_value),
                   limit=np.full_like(plan.limit, np.inf),
                   rate=np.full_like(plan.rate, np.inf),
                   in_limit=np.full_like(plan.in_limit, np.inf))


def _state_slots(net, gains):
    """Which controller slots are states: S where ki != 0 (a running sum that feeds
    nothing is not a mode of the loop), e_{m-1} and e_{m-2}, and the filter's state where
    there is a filter. Rows ``(controller, slot)``."""
    slots = []
    for i, c in enumerate(net.controllers):
        if gains[i, 1] != 0.0:
            slots.append((i, _S))
        slots += [(i, _E1), (i, _E2)]
        if filter_coefficient(c.tf, c.every * net.h) != 1.0:
            slots.append((i, _DF))
        if c.lag > 0:
            slots.append((i, _LAG))
        if c.every > 1:  # the output it holds between its samples
            slots.append((i, _WPREV))
    return np.array(slots, dtype=np.int64).reshape(-1, 2)


@njit(cache=True)
def _probe(m, a, b, cm, gains, slots, brk, ctl, mixing, nu):
    """The one-step map at step ``m`` as matrices: ``z+ = Phi z + Gamma v`` and the cut
    controller's command ``w = Psi z + Delta v`` (``brk = -1``: no cut). ``z`` is the
    plant state, then the controller slots ``slots``."""
    n = a.shape[0]
    nz = n + slots.shape[0]
    nc = gains.shape[0]
    (meas, sp_kind, sp_index, sp_value, direct, tables, alpha, limit, clamp, rate, beta, every,
     order, signals) = ctl
    mix, driven, exo_kind, exo_index, exo_value, in_limit, _ = mixing
    phi = np.zeros((nz, nz))
    gam = np.zeros(nz)
    psi = np.zeros(nz)
    dlt = 0.0
    for col in range(nz + 1):
        x = np.zeros(n)
        st = np.zeros((nc, _NSLOTS))
        opened = np.zeros(2)
        for i in range(nc):  # a slower controller's counters at sample m - 1
            st[i, _PHASE] = (m - 1) % every[i]
            st[i, _STEPS] = (m - 1 + every[i] - 1) // every[i]
        if col < n:
            x[col] = 1.0
        elif col < nz:
            st[slots[col - n, 0], slots[col - n, 1]] = 1.0
        else:
            opened[0] = 1.0
        y = np.zeros(cm.shape[0])
        for i in range(cm.shape[0]):
            for q in range(n):
                y[i] += cm[i, q] * x[q]
        cmd, act, err, spv = np.zeros(nc), np.zeros(nc), np.zeros(nc), np.zeros(nc)
        u = np.zeros(nu)
        _controllers(m - 1, y, st, gains, cmd, act, err, spv, meas, sp_kind, sp_index,
                     sp_value, direct, tables, alpha, limit, clamp, rate, beta, every, order,
                     signals, brk, opened)
        _inputs(m - 1, u, act, mix, driven, exo_kind, exo_index, exo_value, in_limit, signals)
        out = np.zeros(nz)
        for i in range(n):
            v = 0.0
            for q in range(n):
                v += a[i, q] * x[q]
            for q in range(nu):
                v += b[i, q] * u[q]
            out[i] = v
        for s in range(slots.shape[0]):
            out[n + s] = st[slots[s, 0], slots[s, 1]]
        if col < nz:
            phi[:, col] = out
            psi[col] = opened[1]
        else:
            gam[:] = out
            dlt = opened[1]
    return phi, gam, psi, dlt


def _period(net):
    """Samples after which the loop's one-step maps repeat: the least common multiple of
    each controller's rule period times its step ``every``."""
    return math.lcm(*(PERIOD[c.integral or net.integral] * c.every for c in net.controllers))


def _steady_from(net, period):
    """The first sample of the maps' steady ``period``: every controller's stencil rows
    from :data:`~tuner.numerics.STEADY_FROM` on, at a multiple of the period (its phase)."""
    first = STEADY_FROM * max(c.every for c in net.controllers)
    return -(-first // period) * period


def _maps(net, gains, lin, brk=-1):
    """The one-step maps of the steady steps of one period (see :func:`_probe`)."""
    plan = net.derived("small-signal plan", lambda: _small_signal(_plan(net)))
    ctl = (plan.meas, plan.sp_kind, plan.sp_index, plan.sp_value, plan.direct, plan.tables,
           plan.alpha, plan.limit, plan.clamp, plan.rate, plan.beta, plan.every, plan.order,
           plan.signals)
    mixing = (plan.mix, plan.driven, plan.exo_kind, plan.exo_index, plan.exo_value,
              plan.in_limit, plan.signals)
    slots = _state_slots(net, gains)
    period = _period(net)
    first = _steady_from(net, period)
    if net.steps < first + period:
        raise NetworkError(f"horizon: the analysis needs at least {first + period} steps")
    return [_probe(k, lin.a, lin.b, lin.c, np.ascontiguousarray(gains), slots, brk, ctl,
                   mixing, len(net.input_names))
            for k in range(first, first + period)]


def _one_gain_set(net, gains):
    batch = _gain_batch(net, gains)
    if batch.shape[0] != 1:
        raise NetworkError("gains: one gain set")
    return batch[0]


def monodromy(net: Network, gains: Any = None, *,
              operating_point: OperatingPoint | None = None) -> np.ndarray:
    """The product of the one-step maps over one period of the rules (small signal)."""
    g = _one_gain_set(net, gains)
    maps = _maps(net, g, sampled_model(net, operating_point))
    out = np.eye(maps[0][0].shape[0])
    for phi, *_ in maps:
        out = phi @ out
    return out


def stability(net: Network, gains: Any = None, *,
              operating_point: OperatingPoint | None = None) -> NetworkStability:
    """Exact (linear plant) or local (nonlinear, about ``operating_point``) stability.

    Examples
    --------
    >>> import control
    >>> from tuner.network import Controller, Network
    >>> plant = control.tf(1, [1, 1], inputs="u", outputs="y")
    >>> net = Network(plant, [Controller("pi", measures="y", drives="u", kp=2.0, ki=1.0)])
    >>> st = stability(net)
    >>> st.stable, st.label
    (True, 'exact')
    """
    mono = monodromy(net, gains, operating_point=operating_point)
    rho = float(np.max(np.abs(np.linalg.eigvals(mono)))) if mono.size else 0.0
    return NetworkStability(spectral_radius=rho, stable=bool(rho < 1.0),
                            local=not net.linear, period=_period(net))


def _return_ratio(phi, gam, psi, dlt, w, h):
    """``L = -(Psi (zI - Phi)^-1 Gamma + Delta)`` at ``z = exp(j w h)`` (the loop closes
    with ``v = w``: a negative feedback of ``-w``)."""
    z = np.exp(1j * np.atleast_1d(np.asarray(w, dtype=float)) * h)
    return _response(phi, gam, psi, float(dlt), z)


@njit(cache=True, error_model="numpy")
def _response(phi, gam, psi, dlt, z):
    """:func:`_return_ratio`'s solves, one small complex system per frequency by Gaussian
    elimination with partial pivoting (numpy's batched solve costs ten times more at
    these sizes)."""
    n = phi.shape[0]
    out = np.empty(z.size, np.complex128)
    a = np.empty((n, n), np.complex128)
    b = np.empty(n, np.complex128)
    for k in range(z.size):
        for i in range(n):
            for j in range(n):
                a[i, j] = -phi[i, j]
            a[i, i] += z[k]
            b[i] = gam[i]
        for col in range(n):
            p = col
            best = abs(a[col, col])
            for r in range(col + 1, n):
                if abs(a[r, col]) > best:
                    best = abs(a[r, col])
                    p = r
            if p != col:
                for j in range(n):
                    a[p, j], a[col, j] = a[col, j], a[p, j]
                b[p], b[col] = b[col], b[p]
            for r in range(col + 1, n):
                f = a[r, col] / a[col, col]
                if f != 0.0:
                    for j in range(col, n):
                        a[r, j] -= f * a[col, j]
                    b[r] -= f * b[col]
        acc = dlt + 0j
        for i in range(n - 1, -1, -1):
            v = b[i]
            for j in range(i + 1, n):
                v -= a[i, j] * b[j]
            b[i] = v / a[i, i]
            acc += psi[i] * b[i]
        out[k] = -acc
    return out


def _grid(h):
    lo, hi = math.log10(_LOWEST / h), math.log10(math.pi / h * (1 - 1e-12))
    return np.logspace(lo, hi, int((hi - lo) * _PER_DECADE) + 1)


def _peak(fn, w, v):
    """``max fn(omega)`` over ``(0, pi/h]``: the log grid ``w`` (``v = fn(w)``), refined
    about its peak."""
    i = int(np.nanargmax(v))
    best = float(v[i])
    for _ in range(_REFINE):
        w = np.linspace(w[max(i - 1, 0)], w[min(i + 1, w.size - 1)], 33)
        v = fn(w)
        i = int(np.nanargmax(v))
        best = max(best, float(v[i]))
    return best


def _roots(fn, w, v):
    """The roots of the scalar function ``fn`` between the sign changes of ``v = fn(w)``
    on the grid ``w`` (Brent)."""
    from scipy.optimize import brentq

    idx = np.flatnonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0)
    return [brentq(lambda x: float(fn(x)[0]), w[i], w[i + 1], xtol=1e-14 * w[i],
                   rtol=4 * np.finfo(float).eps) for i in idx]


def _crossings(loop, w, lw):
    """Gain margin (the least factor that puts ``L`` on -1 at a phase crossover), phase
    margin (the least over the gain crossovers, degrees) and its crossover frequency,
    from ``L`` on the grid ``w`` (``lw``) refined by root-finding."""
    gm = math.inf
    for wp in _roots(lambda x: np.imag(loop(x)), w, np.imag(lw)):
        re = float(np.real(loop(wp))[0])
        if re < 0:
            gm = min(gm, -1.0 / re)
    pm, wc = math.inf, math.nan
    for wg in _roots(lambda x: np.abs(loop(x)) - 1.0, w, np.abs(lw) - 1.0):
        phase = float(np.degrees(np.angle(loop(wg))[0]))
        margin = (phase + 360.0) % 360.0 - 180.0
        if margin < pm:
            pm, wc = margin, wg
    return gm, pm, wc


#: What :func:`margin_values` computes, loop by loop.
MARGINS = ("gain_margin", "phase_margin", "crossover", "ms", "mt")


def margin_values(net: Network, gains: Any = None, wanted: Mapping | None = None, *,
                  operating_point: OperatingPoint | None = None) -> dict:
    """The margins ``wanted`` (``{loop: names of MARGINS}``; default all of every loop),
    each loop opened at its controller's output with the other loops closed.

    ``L`` is evaluated once on the grid (200 points a decade from ``1e-4/h`` to the
    Nyquist frequency) and refined where asked: the peaks of ``|S|`` and ``|T|`` on finer
    grids about them, the crossovers by Brent's method.

    Returns
    -------
    dict of str to dict of str to float
    """
    require_time_invariant(net)
    if wanted is None:
        wanted = {c.name: MARGINS for c in net.controllers}
    for loop, names in wanted.items():
        if loop not in net.names:
            raise NetworkError(f"margins: unknown loop {loop!r}; the loops are "
                               f"{', '.join(net.names)}")
        bad = sorted(set(names) - set(MARGINS))
        if bad:
            raise NetworkError(f"margins: unknown margin {bad[0]!r}; expected one of "
                               f"{', '.join(MARGINS)}")
    g = _one_gain_set(net, gains)
    lin = sampled_model(net, operating_point)
    h = net.h
    w = _grid(h)
    out = {}
    for i, c in enumerate(net.controllers):
        names = set(wanted.get(c.name, ()))
        if not names:
            continue
        (phi, gam, psi, dlt), = _maps(net, g, lin, brk=i)

        def loop(x, phi=phi, gam=gam, psi=psi, dlt=dlt):
            return _return_ratio(phi, gam, psi, dlt, x, h)

        lw = loop(w)
        values = {}
        if "ms" in names:
            values["ms"] = _peak(lambda x: np.abs(1.0 / (1.0 + loop(x))), w,
                                 np.abs(1.0 / (1.0 + lw)))
        if "mt" in names:
            values["mt"] = _peak(lambda x: np.abs(loop(x) / (1.0 + loop(x))), w,
                                 np.abs(lw / (1.0 + lw)))
        if names & {"gain_margin", "phase_margin", "crossover"}:
            values["gain_margin"], values["phase_margin"], values["crossover"] = \
                _crossings(loop, w, lw)
        out[c.name] = {k: values[k] for k in MARGINS if k in names}
    return out


def require_time_invariant(net: Network, key: str | None = None) -> None:
    """Refuse, naming ``key`` (default the network's setting at fault), a network whose
    loops have no margins: a controller of another rate (``every > 1``) or a rule that
    alternates (period 2). Its lifted stability is exact all the same."""
    slow = [c for c in net.controllers if c.every > 1]
    if slow:
        raise NetworkError(f"{key or 'every'}: margins are defined for loops of one rate; "
                           f"controller {slow[0].name!r} steps every {slow[0].every} samples "
                           "(its lifted stability is exact; bound time-domain metrics instead)")
    periodic = sorted({c.integral or net.integral for c in net.controllers
                       if PERIOD[c.integral or net.integral] != 1})
    if periodic:
        raise NetworkError(f"{key or 'integral'}: margins are defined for time-invariant "
                           f"loops; the {periodic[0]!r} rule alternates with period 2")


def loop_basis(net: Network, loop: str, gains: Any = None, omega: Any = None, *,
               operating_point: OperatingPoint | None = None) -> np.ndarray:
    """The return ratio of ``loop``, opened at its controller's output with the other
    loops closed at ``gains``, per unit of each of its own gains.

    The loop is broken where its command leaves the controller, so the rest of the
    network does not depend on the loop's gains, and its return ratio is linear in them:
    ``L(omega) = kp B[0] + ki B[1] + kd B[2]`` (the convex design of
    :class:`tuner.engines.CvxpyEngine` needs that form).

    Parameters
    ----------
    net : Network
    loop : str
        The controller's name.
    gains : optional
        The network's gains (this loop's own are ignored).
    omega : array_like
        Frequencies (rad/s), up to the Nyquist ``pi/h``.
    operating_point : OperatingPoint, optional
        Where a nonlinear plant is linearised.

    Returns
    -------
    ndarray, shape (3, len(omega)), complex

    Examples
    --------
    >>> import control
    >>> from tuner.network import Controller, Network
    >>> plant = control.tf(1, [1, 1], inputs="u", outputs="y")
    >>> net = Network(plant, [Controller("pi", measures="y", drives="u")], h=0.1)
    >>> b = loop_basis(net, "pi", omega=[1.0])
    >>> z = np.exp(0.1j); p = (1 - np.exp(-0.1)) / (z - np.exp(-0.1))  # ZOH of 1/(s + 1)
    >>> bool(np.isclose(b[0, 0], p))  # kp's part is the sampled plant
    True
    """
    require_time_invariant(net)
    if loop not in net.names:
        raise NetworkError(f"loop: unknown loop {loop!r}; the loops are {', '.join(net.names)}")
    i = net.names.index(loop)
    w = np.atleast_1d(np.asarray(omega, dtype=float))
    g = _one_gain_set(net, gains).copy()
    lin = sampled_model(net, operating_point)
    out = np.empty((3, w.size), complex)
    for k in range(3):
        g[i] = 0.0
        g[i, k] = 1.0
        (phi, gam, psi, dlt), = _maps(net, g, lin, brk=i)
        out[k] = _return_ratio(phi, gam, psi, dlt, w, net.h)
    return out


def loop_margins(net: Network, gains: Any = None, *,
                 operating_point: OperatingPoint | None = None) -> dict:
    """Each loop's margins, opened at its controller's output with the other loops closed
    (:func:`margin_values` of all of them).

    Returns
    -------
    dict of str to LoopMargins
    """
    values = margin_values(net, gains, operating_point=operating_point)
    return {loop: LoopMargins(loop=loop, local=not net.linear, **v) for loop, v in values.items()}
