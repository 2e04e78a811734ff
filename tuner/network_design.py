"""Default bounds of a network's gains, by sequential loop closing (inner loops first).

A single loop's ``tuner tune`` derives its box from the plant's ultimate gain ``Ku``
and period ``Tu`` (:func:`tuner.design.derive_bounds`). A network has one such point
per loop, and each depends on the loops already closed: a cascade's outer loop sees
the plant through its closed inner loop. :func:`derive_bounds` takes the controllers
inner first (the reverse of the evaluation order, where every set-point's source
comes first) and, for each,

1. closes the loops already taken at their Tyreus–Luyben PI (:func:`tuner.rules.
   tyreus_luyben`; P only where the config fixes ``ki``) and leaves the ones not yet
   taken open (gains zero); fixed gains keep their values throughout;
2. finds ``Ku``, where the network loses stability as this controller's ``kp`` grows
   (``ki = kd = 0``): the exact spectral radius of the network's one-period map
   (:func:`tuner.network_analysis.stability`; local about the operating point for a
   nonlinear plant), scanned over ``kp`` from 1e-6 to 1e6 and refined by Brent's
   method (the upper end of the stable range, as for one loop);
3. takes ``Tu`` from the critical eigenvalue ``lambda`` there: ``Tu = 2 pi p h /
   |arg lambda|`` (``p`` the rules' period; for ``p = 2`` the slower of the two
   frequencies the map over two steps cannot tell apart);
4. bounds ``kp <= Ku``, ``ki <= 2 Ku/Tu``, ``kd <= 0.3 Ku Tu``
   (:data:`tuner.defaults.BOUND_FACTORS`, the single loop's factors), lower bounds 0.

:func:`close_loops` is the same walk with the loops closed at the gains of another
ultimate-point rule (Ziegler–Nichols, say): the ``classical`` engine's design of a
network, loop by loop.
"""

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from tuner.defaults import BOUND_FACTORS, GAINS
from tuner.network import Network
from tuner.network_analysis import OperatingPoint, monodromy
from tuner.stability import NoLossOfStability, first_loss

__all__ = ["LoopScales", "close_loops", "derive_bounds"]

#: The scan of each controller's kp for its ultimate gain.
_SCAN = np.geomspace(1e-6, 1e6, 241)


@dataclass(frozen=True)
class LoopScales:
    """One loop's ultimate point with the loops before it closed.

    Attributes
    ----------
    loop : str
    ku : float
        Ultimate gain (the controller's output per unit of its error).
    tu : float
        Ultimate period (s).
    closed : dict
        The gains the loops taken before it were closed with (``"loop.kp"``...).
    bounds : dict
        ``{"loop.gain": (0, high)}`` of its free gains.
    gains : dict
        The gains this loop was then closed with (``"loop.kp"``...; fixed ones kept).
    """

    loop: str
    ku: float
    tu: float
    closed: dict
    bounds: dict
    gains: dict

    def to_dict(self) -> dict:
        return {"loop": self.loop, "ku": self.ku, "tu": self.tu, "closed": dict(self.closed),
                "bounds": {k: list(v) for k, v in self.bounds.items()},
                "gains": dict(self.gains)}


def _radius_and_angle(net, gains, op):
    """The spectral radius of the one-period map and the angle of its largest eigenvalue."""
    mono = monodromy(net, gains, operating_point=op)
    if not mono.size:
        return 0.0, 0.0
    lam = np.linalg.eigvals(mono)
    i = int(np.argmax(np.abs(lam)))
    return float(abs(lam[i])), float(abs(np.angle(lam[i])))


def _ultimate(net, name, gains, op, period):
    key = f"{name}.kp"

    def excess(kp):
        return _radius_and_angle(net, {**gains, key: float(kp)}, op)[0] - 1.0

    try:
        ku = first_loss(excess, _SCAN)
    except NoLossOfStability as exc:
        raise ValueError(
            f"bounds: cannot derive {name}'s: no kp of {name} from {_SCAN[0]:.0e} to "
            f"{_SCAN[-1]:.0e} makes the network stable with the loops inside it closed (and the "
            "others open); give bounds for it" if not exc.stable_anywhere else
            f"bounds: cannot derive {name}'s: the network does not lose stability for kp of "
            f"{name} up to {_SCAN[-1]:.0e}; give bounds for it") from None
    _, angle = _radius_and_angle(net, {**gains, key: ku * (1 + 1e-9)}, op)
    if angle <= 1e-12:
        raise ValueError(f"bounds: cannot derive {name}'s: at its ultimate gain {ku:.6g} the "
                         "network's critical mode does not oscillate (z = 1); give bounds for it")
    return float(ku), float(2.0 * math.pi * period * net.h / angle)


def derive_bounds(net: Network, *, fixed: Mapping[str, float] | None = None,
                  free: Any = None,
                  operating_point: OperatingPoint | None = None) -> tuple[LoopScales, ...]:
    """Each loop's ultimate point and the bounds of its free gains (module docstring).

    Parameters
    ----------
    net : Network
        A network with a linear plant, or a nonlinear one with ``operating_point``.
    fixed : mapping, optional
        Parameters held (``{"inner.kd": 0.0}``); their loops keep them while the
        others are taken.
    free : iterable of str, optional
        The parameters to bound (default: every parameter not fixed).
    operating_point : OperatingPoint, optional
        Where a nonlinear plant is linearised.

    Returns
    -------
    tuple of LoopScales
        Inner loops first.

    Raises
    ------
    ValueError
        A loop with no ultimate point (never stable, never losing stability, or losing
        it without oscillating): one line naming the loop.

    Examples
    --------
    >>> import control
    >>> from tuner.network import Controller
    >>> plant = control.tf(1, [1, 2, 1], inputs="u", outputs="y")
    >>> net = Network(plant, [Controller("pi", measures="y", drives="u")], h=0.1)
    >>> (scales,) = derive_bounds(net)
    >>> round(scales.ku, 4), round(scales.tu, 4), scales.bounds["pi.kp"][1] == scales.ku
    (41.4133, 0.9971, True)
    """
    from tuner.rules import tyreus_luyben

    def cautious(name, ku, tu, free, gains):
        # the inner loops at their Tyreus-Luyben PI: a slow, well-damped closing
        design = tyreus_luyben(ku, tu, "PI").gains
        return {"kp": design["kp"], "ki": design["ki"], "kd": 0.0}

    return close_loops(net, cautious, fixed=fixed, free=free, operating_point=operating_point)


def close_loops(net: Network, design: Callable[[str, float, float, frozenset, dict], Mapping],
                *, fixed: Mapping[str, float] | None = None, free: Any = None,
                operating_point: OperatingPoint | None = None) -> tuple[LoopScales, ...]:
    """Sequential loop closing, inner loops first (module docstring).

    Each loop's ultimate point is found with the loops before it closed at the gains
    ``design`` gave them and the loops after it open; then the loop is closed at
    ``design(name, ku, tu, free, gains)`` (a mapping of ``"kp"``, ``"ki"``, ``"kd"``;
    ``free`` the loop's gains that are not fixed, as ``{"kp", "ki"}``; ``gains`` the
    network's gains as they stand, ``"loop.kp"``...). Fixed gains keep their values
    throughout.

    Parameters
    ----------
    net : Network
        A network with a linear plant, or a nonlinear one with ``operating_point``.
    design : callable
        The rule the loops are closed with.
    fixed, free, operating_point
        As for :func:`derive_bounds`.

    Returns
    -------
    tuple of LoopScales
        Inner loops first; ``gains`` of each are the ones ``design`` gave it.

    Raises
    ------
    ValueError
        A loop with no ultimate point: one line naming the loop.

    Examples
    --------
    Ziegler–Nichols' PI on every loop of a one-loop network is the rule on its ``Ku``:

    >>> import control
    >>> from tuner.network import Controller
    >>> from tuner.rules import ziegler_nichols
    >>> plant = control.tf(1, [1, 2, 1], inputs="u", outputs="y")
    >>> net = Network(plant, [Controller("pi", measures="y", drives="u")], h=0.1)
    >>> zn = lambda name, ku, tu, free, gains: ziegler_nichols(ku, tu, "PI").gains
    >>> (pi,) = close_loops(net, zn, fixed={"pi.kd": 0.0})
    >>> round(pi.gains["pi.kp"] / pi.ku, 6), pi.gains["pi.kd"]
    (0.45, 0.0)
    """
    from tuner.network_analysis import _period

    if not net.linear and operating_point is None:
        raise ValueError("bounds: a nonlinear plant's are derived about an operating point; "
                         "give the scenario one, or give bounds")
    fixed = dict(fixed or {})
    want = set(net.parameters) - set(fixed) if free is None else set(free)
    period = _period(net)
    gains = {p: 0.0 for p in net.parameters}
    gains.update(fixed)
    out = []
    for index in reversed(net.order):
        name = net.controllers[index].name
        # this loop's gains are still their start (0, or fixed): ki = kd = 0 unless fixed
        ku, tu = _ultimate(net, name, gains, operating_point, period)
        scale = {"kp": ku, "ki": ku / tu, "kd": ku * tu}
        bounds = {f"{name}.{g}": (0.0, float(BOUND_FACTORS[g] * scale[g])) for g in GAINS
                  if f"{name}.{g}" in want}
        closed = dict(gains)
        rule = design(name, ku, tu, frozenset(g for g in GAINS if f"{name}.{g}" not in fixed),
                      dict(gains))
        for g in GAINS:
            key = f"{name}.{g}"
            gains[key] = fixed[key] if key in fixed else float(rule.get(g, 0.0))
        own = {f"{name}.{g}": gains[f"{name}.{g}"] for g in GAINS}
        out.append(LoopScales(loop=name, ku=ku, tu=tu, closed=closed, bounds=bounds, gains=own))
    return tuple(out)
