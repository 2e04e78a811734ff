"""The page's fields read into one :class:`Problem`, every failure one line naming the field.

Numbers are read with ``float`` (never evaluated), plant mappings as safe YAML with
duplicate keys refused (:func:`tuner.yaml_io.parse_yaml`) and checked by
:meth:`tuner.plant.Plant.from_config`, uploads against the sizes of
:mod:`tuner.limits`.
"""

import base64
import binascii
from dataclasses import dataclass, field

from tuner._checks import parse_float
from tuner.defaults import GAINS
from tuner.design import CRITERIA, STRUCTURE_TUNES, STRUCTURES
from tuner.errors import InputError
from tuner.frequency import LTI_RULES
from tuner.limits import MAX_TABLE_BYTES, MAX_YAML_BYTES
from tuner.numerics import DERIVATIVE_RULES

__all__ = ["DERIVATIVES", "INTEGRALS", "PAGE_STRUCTURES", "Problem", "decode_upload", "number",
           "parse_bounds", "plant_mapping", "read_log_upload"]

#: Structures the page offers: the one-degree-of-freedom ones (its sliders, plots and
#: exports are of kp, ki, kd; the 2-DOF and filtered forms are tuner tune's).
PAGE_STRUCTURES = tuple(k for k in STRUCTURES if k not in STRUCTURE_TUNES)

#: Integral rules the page offers: the time-invariant ones (margins, Ms and Bode defined).
INTEGRALS = LTI_RULES
#: Derivative rules the page offers.
DERIVATIVES = DERIVATIVE_RULES


@dataclass(frozen=True)
class Problem:
    """What the page tunes and draws: the arguments of :func:`tuner.tune` and the limit.

    Attributes
    ----------
    plant : dict
        The plant mapping (``docs/plants.md``), checked.
    name : str
        How the page names the plant (a benchmark's name, ``pasted``, a file name).
    structure : {"P", "PI", "PD", "PID"}
    h : float
        Controller and plant step (s).
    integral, derivative : str
    criterion : {"load", "setpoint"}
        What the tuning minimises the IAE of.
    horizon : float or None
        Simulated time (s); ``None``: derived from the plant (:func:`tuner.tune`).
    ms : float or None
        The ``Ms`` target of the robustness slider.
    pm, gm, overshoot : float or None
        Least phase margin (deg), least gain margin, largest set-point overshoot (%).
    w_max : float or None
        Limit of the control signal (simulated and drawn; the tuning is linear).
    bounds : dict
        Given bounds ``{gain: (low, high)}`` (the others are derived).
    """

    plant: dict
    name: str
    structure: str = "PID"
    h: float = 0.1
    integral: str = "trapezoid"
    derivative: str = "backward2"
    criterion: str = "load"
    horizon: float | None = None
    ms: float | None = 1.4
    pm: float | None = None
    gm: float | None = None
    overshoot: float | None = None
    w_max: float | None = None
    bounds: dict = field(default_factory=dict)

    def __post_init__(self):
        for key, value, choices in (("structure", self.structure, PAGE_STRUCTURES),
                                    ("criterion", self.criterion, CRITERIA),
                                    ("integral", self.integral, INTEGRALS),
                                    ("derivative", self.derivative, DERIVATIVES)):
            if value not in choices:
                raise InputError(f"{key}: unknown {value!r}; expected one of {', '.join(choices)}")
        unknown = sorted(set(self.bounds) - set(GAINS))
        if unknown:
            raise InputError(f"bounds.{unknown[0]}: unknown gain; expected kp, ki or kd")

    def tune_arguments(self):
        """The keyword arguments of :func:`tuner.tune` (plant and structure included)."""
        return {"plant": self.plant, "structure": self.structure, "h": self.h, "ms": self.ms,
                "pm": self.pm, "gm": self.gm, "objective": self.criterion,
                "overshoot": self.overshoot, "integral": self.integral,
                "derivative": self.derivative, "bounds": dict(self.bounds) or None,
                "horizon": self.horizon}


def number(name, text, *, optional=False, positive=False):
    """A number typed into the field ``name``.

    Parameters
    ----------
    name : str
        The field, as the message names it.
    text : str
    optional : bool
        An empty field is ``None``.
    positive : bool
        Must be > 0.

    Returns
    -------
    float or None

    Examples
    --------
    >>> number("h", " 0.05 ")
    0.05
    >>> number("w_max", "", optional=True) is None
    True
    >>> number("h", "abc")
    Traceback (most recent call last):
    ...
    tuner.errors.InputError: h: not a number ('abc')
    """
    text = (text or "").strip()
    if not text:
        if optional:
            return None
        raise InputError(f"{name}: needed (a number)")
    value = parse_float(text, name, InputError)
    if positive and not value > 0:
        raise InputError(f"{name}: must be > 0 (got {value:g})")
    return value


def parse_bounds(name, text):
    """``"LOW:HIGH"`` typed into a gain's bounds field: ``(low, high)``, or ``None`` if empty.

    Examples
    --------
    >>> parse_bounds("kp bounds", "0:2.5")
    (0.0, 2.5)
    >>> parse_bounds("kp bounds", "2:1")
    Traceback (most recent call last):
    ...
    tuner.errors.InputError: kp bounds: empty range 2:1 (need LOW < HIGH)
    """
    text = (text or "").strip()
    if not text:
        return None
    low, sep, high = text.partition(":")
    if not sep:
        raise InputError(f"{name}: expected LOW:HIGH (got {text[:40]!r})")
    lo, hi = number(name, low), number(name, high)
    if not lo < hi:
        raise InputError(f"{name}: empty range {lo:g}:{hi:g} (need LOW < HIGH)")
    if lo < 0:
        raise InputError(f"{name}: gains are >= 0 here (got low {lo:g})")
    return lo, hi


def plant_mapping(text, name="plant"):
    """A plant mapping from YAML text (a tf/zpk/ss mapping or a ``model.yaml``), checked.

    Parameters
    ----------
    text : str
    name : str
        How errors name the text (``plant``, an uploaded file's name).

    Returns
    -------
    dict

    Raises
    ------
    InputError
        One line: bad YAML, not a mapping, an improper or unknown form, too many states.

    Examples
    --------
    >>> plant_mapping("tf: {num: [1.0], den: [1.0, 1.0]}\\ndelay: 0.2")
    {'tf': {'num': [1.0], 'den': [1.0, 1.0]}, 'delay': 0.2}
    >>> plant_mapping("tf: {num: [1.0, 0.0, 0.0], den: [1.0, 1.0]}")
    Traceback (most recent call last):
    ...
    tuner.errors.InputError: plant: tf: not strictly proper (numerator degree 2 >= denominator degree 1); ...
    """
    from tuner.yaml_io import parse_yaml
    from tuner.loop import check_order
    from tuner.plant import Plant, PlantError

    text = text or ""
    if len(text.encode("utf-8", "replace")) > MAX_YAML_BYTES:
        raise InputError(f"{name}: more than {MAX_YAML_BYTES:,} bytes of YAML (tuner.limits)")
    if not text.strip():
        raise InputError(f"{name}: empty; paste a mapping such as tf: {{num: [1], den: [1, 1]}}")
    data = parse_yaml(text, name)
    try:
        plant = Plant.from_config(data)
        check_order(plant.order)
    except PlantError as exc:
        msg = str(exc)
        raise InputError(msg if msg.startswith("plant") else f"{name}: {msg}") from None
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: {exc}") from None
    if plant.is_robot:
        raise InputError(f"{name}: the robot form is not offered here; give its transfer "
                         "function, e.g. tf: {num: [0.05], den: [1, 0]}")
    return data


def decode_upload(content, filename, limit):
    """The text of a file uploaded by the page (base64, as Bokeh's ``FileInput`` sends it).

    Raises
    ------
    InputError
        Larger than ``limit`` bytes, not base64 or not UTF-8 text.

    Examples
    --------
    >>> decode_upload("dDogMQ==", "a.yaml", 100)
    't: 1'
    """
    try:
        raw = base64.b64decode(content or "", validate=True)
    except (binascii.Error, ValueError):
        raise InputError(f"{filename}: the upload is not readable (bad base64)") from None
    if len(raw) > limit:
        raise InputError(f"{filename}: {len(raw):,} bytes; at most {limit:,} bytes "
                         "(tuner.limits)")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"{filename}: not UTF-8 text ({exc.reason} at byte {exc.start})") \
            from None


def read_log_upload(content, filename):
    """An experiment log from an uploaded CSV file (:func:`tuner.logs.parse_log`)."""
    from tuner.logs import parse_log

    return parse_log(decode_upload(content, filename, MAX_TABLE_BYTES), filename)
