"""PID tuning rules: from the ultimate point (Ziegler–Nichols, Tyreus–Luyben) and from a
first-order-plus-delay model (AMIGO).

Each rule gives the ideal (ISA) form ``Kc (e + 1/Ti int e dt + Td de/dt)`` and its
parallel gains ``kp = Kc``, ``ki = Kc/Ti``, ``kd = Kc*Td``, the form of tuner's
controller (``w = kp*e + ki*I + kd*D``, time in seconds).

=========================  ==========================  ============  ==========
rule, structure            ``Kc``                      ``Ti``        ``Td``
=========================  ==========================  ============  ==========
Ziegler–Nichols P          ``0.5 Ku``
Ziegler–Nichols PI         ``0.45 Ku``                 ``Tu/1.2``
Ziegler–Nichols PID        ``0.6 Ku``                  ``Tu/2``      ``Tu/8``
Tyreus–Luyben PI           ``Ku/3.2``                  ``2.2 Tu``
Tyreus–Luyben PID          ``Ku/2.2``                  ``2.2 Tu``    ``Tu/6.3``
=========================  ==========================  ============  ==========

AMIGO (Åström and Hägglund 2004) for ``K e^{-Ls}/(Ts + 1)`` (and for ``Kv e^{-Ls}/s``,
:func:`amigo_integrating`):

- PI: ``Kc = 0.15/K + (0.35 - LT/(L + T)^2) T/(K L)``,
  ``Ti = 0.35 L + 13 L T^2/(T^2 + 12 L T + 7 L^2)``;
- PID: ``Kc = (0.2 + 0.45 T/L)/K``, ``Ti = (0.4 L + 0.8 T)/(L + 0.1 T) L``,
  ``Td = 0.5 L T/(0.3 L + T)``

(the PID's set-point weights are left out: tuner's controller acts on the error).
Tyreus–Luyben trade Ziegler–Nichols' quarter decay for robustness; AMIGO aims at
``Ms`` about 1.4.

References
----------
J. G. Ziegler, N. B. Nichols, "Optimum settings for automatic controllers", Trans.
ASME 64 (1942) 759-768. B. D. Tyreus, W. L. Luyben, "Tuning PI controllers for
integrator/dead time processes", Ind. Eng. Chem. Res. 31 (1992) 2625-2628. K. J.
Åström, T. Hägglund, "Revisiting the Ziegler-Nichols step response method for PID
control", J. Process Control 14 (2004) 635-650; "Advanced PID Control", ISA 2006,
ch. 7.

Examples
--------
>>> from tuner.rules import amigo, ziegler_nichols
>>> {k: round(v, 9) for k, v in ziegler_nichols(4.0, 6.0, "PID").gains.items()}
{'kp': 2.4, 'ki': 0.8, 'kd': 1.8}
>>> amigo(2.0, 1.5, 0.5, "PI").kc
0.31875
"""

import math
from dataclasses import dataclass

from tuner._checks import check_number
from tuner.defaults import GAINS

__all__ = ["RULES", "RuleGains", "amigo", "amigo_integrating", "tyreus_luyben",
           "ziegler_nichols"]

#: ``(Kc/Ku, Ti/Tu, Td/Tu)`` of the ultimate-point rules (``Ti`` None: no integral action).
_ULTIMATE: dict[str, dict[str, tuple[float, float | None, float]]] = {
    "ziegler-nichols": {"P": (0.5, None, 0.0), "PI": (0.45, 1.0 / 1.2, 0.0),
                        "PID": (0.6, 0.5, 0.125)},
    "tyreus-luyben": {"PI": (1.0 / 3.2, 2.2, 0.0), "PID": (1.0 / 2.2, 2.2, 1.0 / 6.3)},
}

#: Rule name -> the structures it has.
RULES = {**{rule: tuple(table) for rule, table in _ULTIMATE.items()}, "amigo": ("PI", "PID")}


@dataclass(frozen=True)
class RuleGains:
    """The gains of one tuning rule.

    Attributes
    ----------
    rule : str
        A name of :data:`RULES`.
    structure : {"P", "PI", "PID"}
    kc, ti, td : float
        Ideal form: gain, integral time (``inf`` without integral action) and
        derivative time (s).
    """

    rule: str
    structure: str
    kc: float
    ti: float
    td: float

    @classmethod
    def from_parallel(cls, rule, structure, gains):
        """The ideal form of parallel gains ``{"kp", "ki", "kd"}`` (``kp > 0``), for gains
        that come from elsewhere (an optimiser) and are compared with the rules'.

        Examples
        --------
        >>> RuleGains.from_parallel("tuned", "PID", {"kp": 2.0, "ki": 0.5, "kd": 0.25}).ti
        4.0
        """
        kp, ki, kd = (float(check_number(g, gains[g])) for g in GAINS)
        check_number("kp", kp, positive=True)
        return cls(rule, structure, kp, kp / ki if ki else math.inf, kd / kp)

    @property
    def gains(self):
        """``{"kp", "ki", "kd"}`` of the parallel form."""
        ki = self.kc / self.ti if math.isfinite(self.ti) else 0.0
        return dict(zip(GAINS, (self.kc, ki, self.kc * self.td)))

    @property
    def kp(self):
        return self.gains["kp"]

    @property
    def ki(self):
        return self.gains["ki"]

    @property
    def kd(self):
        return self.gains["kd"]

    @property
    def name(self):
        """``"amigo-pid"``: the rule and the structure."""
        return f"{self.rule}-{self.structure.lower()}"

    def to_dict(self):
        """Plain dict for JSON (``ti`` None without integral action)."""
        return {"rule": self.rule, "structure": self.structure, "kc": self.kc,
                "ti": self.ti if math.isfinite(self.ti) else None, "td": self.td, **self.gains}


def _structure(rule, structure):
    if structure not in RULES[rule]:
        raise ValueError(f"structure: {rule} has {', '.join(RULES[rule])} (got {structure!r})")
    return structure


def _ultimate(rule, ku, tu, structure):
    check_number("ku", ku, positive=True)
    check_number("tu", tu, positive=True)
    kc, ti, td = _ULTIMATE[rule][_structure(rule, structure)]
    return RuleGains(rule, structure, kc * ku, math.inf if ti is None else ti * tu, td * tu)


def ziegler_nichols(ku: float, tu: float, structure: str = "PID") -> "RuleGains":
    """Ziegler–Nichols' ultimate-point rule (see the module docstring).

    Parameters
    ----------
    ku : float
        Ultimate gain (plant input per unit of error).
    tu : float
        Ultimate period (s).
    structure : {"P", "PI", "PID"}

    Returns
    -------
    RuleGains
    """
    return _ultimate("ziegler-nichols", ku, tu, structure)


def tyreus_luyben(ku: float, tu: float, structure: str = "PID") -> "RuleGains":
    """Tyreus–Luyben's ultimate-point rule (see the module docstring).

    Parameters
    ----------
    ku, tu : float
        Ultimate gain and period (s).
    structure : {"PI", "PID"}

    Returns
    -------
    RuleGains
    """
    return _ultimate("tyreus-luyben", ku, tu, structure)


def amigo(k: float, tau: float, delay: float, structure: str = "PID") -> "RuleGains":
    """AMIGO's rule for a first-order-plus-delay model ``k e^{-delay s}/(tau s + 1)``.

    Parameters
    ----------
    k : float
        Static gain (> 0).
    tau, delay : float
        Time constant and delay (s), both > 0.
    structure : {"PI", "PID"}

    Returns
    -------
    RuleGains
    """
    for name, value in (("k", k), ("tau", tau), ("delay", delay)):
        check_number(name, value, positive=True)
    _structure("amigo", structure)
    t, lag = float(tau), float(delay)
    if structure == "PI":
        kc = 0.15 / k + (0.35 - lag * t / (lag + t) ** 2) * t / (k * lag)
        ti = 0.35 * lag + 13.0 * lag * t * t / (t * t + 12.0 * lag * t + 7.0 * lag * lag)
        return RuleGains("amigo", structure, kc, ti, 0.0)
    kc = (0.2 + 0.45 * t / lag) / k
    ti = (0.4 * lag + 0.8 * t) / (lag + 0.1 * t) * lag
    td = 0.5 * lag * t / (0.3 * lag + t)
    return RuleGains("amigo", structure, kc, ti, td)


def amigo_integrating(kv: float, delay: float, structure: str = "PID") -> "RuleGains":
    """AMIGO's rule for an integrating process with delay ``kv e^{-delay s}/s``: PI
    ``Kc = 0.35/(kv L)``, ``Ti = 13.4 L``; PID ``Kc = 0.45/(kv L)``, ``Ti = 8 L``,
    ``Td = 0.5 L`` (Åström and Hägglund, "Advanced PID Control", section 7.6).

    Parameters
    ----------
    kv : float
        Velocity gain (> 0).
    delay : float
        Delay ``L`` (s, > 0).
    structure : {"PI", "PID"}

    Returns
    -------
    RuleGains

    Examples
    --------
    >>> amigo_integrating(2.0, 0.5, "PI").ti
    6.7
    """
    check_number("kv", kv, positive=True)
    check_number("delay", delay, positive=True)
    _structure("amigo", structure)
    lag = float(delay)
    if structure == "PI":
        return RuleGains("amigo", structure, 0.35 / (kv * lag), 13.4 * lag, 0.0)
    return RuleGains("amigo", structure, 0.45 / (kv * lag), 8.0 * lag, 0.5 * lag)
