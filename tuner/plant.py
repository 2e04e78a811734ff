"""Plants: the system the controller drives, kept in one form (a SISO state space).

Any plant is held as python-control's ecosystem holds it, a state space
``(A, B, C, D)``, continuous (``dt is None``) or discrete (sample time ``dt``),
plus an input dead time ``delay`` (s). Transfer functions, zero-pole-gain forms
and the YAML mappings of the configs are converted to it once, here
(:meth:`Plant.from_control`, :meth:`Plant.from_config`), so every back-end
(simulator, exact stability, CasADi, frequency response) reads the same matrices.

The paper's robot is one plant among others: ``r/s`` from wheel speed to
distance (:meth:`Plant.robot`). With no plant given, the simulator uses the robot
with the settings' wheel radius ``r`` through its bit-exact integrator path.

Discretisation (:meth:`Plant.discretize`): a continuous plant is sampled by
zero-order hold at the plant step ``dt_kin`` (``scipy.signal.cont2discrete``,
exact up to rounding); a discrete plant must already have ``dt == dt_kin``. The
loop then applies ``z_m = Ad z_{m-1} + Bd u_m`` once per controller step, so
``dt_kin = 2h`` is the paper's mismatch for any plant. A delay must be a whole
number of plant steps; it enters the loop as that many steps of input delay.
Plants must be strictly proper after discretisation (``D == 0``): with a direct
feedthrough the PID and the plant would form an algebraic loop.
"""

import json
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tuner._checks import check_number
from tuner.defaults import WHEEL_RADIUS
from tuner.limits import MAX_DELAY_STEPS, MAX_MODEL_ORDER

__all__ = ["DiscretePlant", "Plant", "PlantError", "as_plant"]

#: Keys of a plant mapping (``plant:`` in the YAML configs).
FORMS = ("tf", "zpk", "ss", "robot")
_EXTRA_KEYS = ("delay", "dt")
#: Relative tolerance for a delay being a whole number of plant steps, and a
#: discrete plant's sample time matching the plant step.
_STEP_TOL = 1e-9


class PlantError(ValueError):
    """A plant that cannot be used; the message names the key (``tf.den: ...``)."""


@dataclass(frozen=True)
class DiscretePlant:
    """A plant sampled at the plant step: ``z_m = a z_{m-1} + b u_m``, ``y_m = c z_m``.

    Attributes
    ----------
    a : ndarray, shape (n, n)
    b, c : ndarray, shape (n,)
    dt : float
        The plant step (s).
    delay_steps : int
        Input delay in plant steps.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    dt: float
    delay_steps: int

    @property
    def order(self):
        """Number of plant states."""
        return self.b.shape[0]


@dataclass(frozen=True)
class Plant:
    """A SISO linear plant with an optional input delay.

    Build one with :meth:`from_control`, :meth:`from_config` or :meth:`robot`;
    the constructor takes the state-space matrices directly.

    Parameters
    ----------
    a : tuple of tuple of float
        ``A``, ``n x n``.
    b, c : tuple of float
        ``B`` (input column) and ``C`` (output row), length ``n``.
    d : float
        Direct feedthrough; must be 0 (strictly proper).
    dt : float or None
        ``None`` for a continuous plant, else its sample time (s).
    delay : float
        Input dead time (s), ``>= 0``.
    robot_r : float or None
        Set for the paper's robot ``r/s`` (its wheel radius).

    Examples
    --------
    >>> import control
    >>> p = Plant.from_control(control.tf([1.0], [1.0, 1.0]), delay=0.1)
    >>> p.order, p.delay
    (1, 0.1)
    >>> Plant.from_config({"tf": {"num": [1.0], "den": [1.0, 1.0]}, "delay": 0.1}) == p
    True
    """

    a: tuple
    b: tuple
    c: tuple
    d: float = 0.0
    dt: float | None = None
    delay: float = 0.0
    robot_r: float | None = None
    # the mapping this plant was read from, for to_config(); not part of identity
    source: str = field(default="", compare=False, repr=False)

    def __post_init__(self):
        a = np.asarray(self.a, dtype=float)
        b = np.asarray(self.b, dtype=float).ravel()
        c = np.asarray(self.c, dtype=float).ravel()
        n = b.shape[0]
        if n < 1:
            raise PlantError("ss: the plant needs at least one state")
        _check_order("ss", n)
        if a.shape != (n, n) or c.shape != (n,):
            raise PlantError(f"ss: A must be {n}x{n} and C 1x{n} for a B of {n} rows "
                             f"(got A {a.shape}, C {c.shape})")
        for name, value in (("A", a), ("B", b), ("C", c), ("D", np.asarray(self.d, dtype=float))):
            if not np.all(np.isfinite(value)):
                raise PlantError(f"ss.{name}: must be finite")
        _check_strictly_proper("D", self.d)
        _check_time("dt", self.dt, allow_none=True)
        _check_time("delay", self.delay, allow_zero=True)
        # canonical, hashable storage
        object.__setattr__(self, "a", tuple(tuple(float(v) for v in row) for row in a))
        object.__setattr__(self, "b", tuple(float(v) for v in b))
        object.__setattr__(self, "c", tuple(float(v) for v in c))
        object.__setattr__(self, "d", float(self.d))
        object.__setattr__(self, "dt", None if self.dt is None else float(self.dt))
        object.__setattr__(self, "delay", float(self.delay))

    # -- construction ---------------------------------------------------------
    @classmethod
    def robot(cls, r=WHEEL_RADIUS, delay=0.0):
        """The paper's robot: distance ``x' = r*w`` (``r/s`` from wheel speed ``w``)."""
        _check_number("robot.r", r, positive=True)
        source = {"robot": {"r": float(r)}}
        if delay:
            source["delay"] = float(delay)
        return cls(a=((0.0,),), b=(float(r),), c=(1.0,), delay=delay, robot_r=float(r),
                   source=json.dumps(source))

    @classmethod
    def from_control(cls, sys, delay=0.0):
        """A plant from a python-control ``TransferFunction`` or ``StateSpace``.

        Parameters
        ----------
        sys : control.TransferFunction or control.StateSpace
            SISO; continuous (``dt == 0``) or discrete with a numeric ``dt``.
        delay : float
            Input dead time (s).
        """
        import control

        if not isinstance(sys, (control.TransferFunction, control.StateSpace)):
            raise PlantError(f"plant: expected a python-control TransferFunction or StateSpace "
                             f"(got {type(sys).__name__})")
        if sys.ninputs != 1 or sys.noutputs != 1:
            raise PlantError(f"plant: must be SISO (got {sys.ninputs} inputs, {sys.noutputs} outputs)")
        dt = sys.dt
        if dt is True:
            raise PlantError("dt: a discrete plant needs a numeric sample time (got dt=True)")
        if dt is None:
            dt = 0
        _check_order("plant", sys.nstates if isinstance(sys, control.StateSpace)
                     else len(sys.den[0][0]) - 1)
        try:
            ss = control.ss(sys)
        except ValueError as exc:
            raise PlantError(f"plant: cannot be realised as a state space ({exc}); a transfer "
                             "function must have deg(num) < deg(den)") from None
        if ss.nstates == 0:
            raise PlantError("plant: has no states (a static gain); the loop needs dynamics")
        source = {"ss": {"A": ss.A.tolist(), "B": ss.B.ravel().tolist(),
                         "C": ss.C.ravel().tolist(), "D": float(ss.D[0, 0])}}
        # the mapping must hold the whole plant, else to_config() drops them
        if dt != 0:
            source["dt"] = float(dt)
        _check_number("delay", delay, nonnegative=True)
        if delay:
            source["delay"] = float(delay)
        return cls._build(ss.A, ss.B, ss.C, ss.D[0, 0], None if dt == 0 else float(dt), delay,
                          source)

    @classmethod
    def from_config(cls, mapping):
        """A plant from a YAML mapping.

        Forms (exactly one of the first four keys, plus the optional ones)::

            {tf: {num: [...], den: [...]}}                 # highest power first
            {zpk: {zeros: [...], poles: [...], gain: k}}   # complex values as [re, im]
            {ss: {A: [[...]], B: [...], C: [...], D: 0}}
            {robot: {r: 0.05}}                             # the paper's robot r/s
            delay: seconds                                  # input dead time
            dt: seconds                                     # the plant is discrete

        Errors name the key (``tf.den: ...``); callers prefix their own path.
        """
        if isinstance(mapping, Plant):
            return mapping
        if not isinstance(mapping, dict):
            raise PlantError(f"plant: must be a mapping with one of {', '.join(FORMS)} "
                             f"(got {type(mapping).__name__})")
        unknown = sorted(set(mapping) - set(FORMS) - set(_EXTRA_KEYS), key=str)
        if unknown:
            raise PlantError(f"{unknown[0]}: unknown key; expected one of "
                             f"{', '.join(FORMS + _EXTRA_KEYS)}")
        forms = [k for k in FORMS if k in mapping]
        if len(forms) != 1:
            raise PlantError(f"plant: needs exactly one of {', '.join(FORMS)} (got "
                             f"{', '.join(forms) or 'none'})")
        form = forms[0]
        delay = mapping.get("delay", 0.0)
        _check_number("delay", delay, nonnegative=True)
        dt = mapping.get("dt")
        if dt is not None:
            _check_number("dt", dt, positive=True)
        body = mapping[form]
        source = json.dumps(_plain(mapping))
        if form == "ss":
            return cls._from_ss_mapping(body, dt, delay, source)
        if form == "robot":
            body = {} if body is None else body
            _keys(body, "robot", required=(), optional=("r",))
            if dt is not None:
                raise PlantError("dt: the robot is a continuous plant; leave dt out")
            plant = cls.robot(body.get("r", WHEEL_RADIUS), delay)
            return cls(plant.a, plant.b, plant.c, plant.d, None, plant.delay, plant.robot_r, source)
        import control

        if form == "tf":
            _keys(body, "tf", required=("num", "den"))
            _check_length(body["den"], "tf.den", extra=1)
            _check_length(body["num"], "tf.num", extra=1)
            num = _vector(body["num"], "tf.num")
            den = _vector(body["den"], "tf.den")
            if den[0] == 0:
                raise PlantError("tf.den: the leading coefficient must be non-zero")
            if np.all(num == 0):
                raise PlantError("tf.num: all coefficients are zero (no plant gain)")
            num = np.trim_zeros(num, "f")
            if num.shape[0] >= den.shape[0]:
                raise PlantError(f"tf: not strictly proper (numerator degree {num.shape[0] - 1} >= "
                                 f"denominator degree {den.shape[0] - 1}); the PID and the plant "
                                 "would form an algebraic loop")
            sys = control.tf(num, den)
        else:
            _keys(body, "zpk", required=("poles", "gain"), optional=("zeros",))
            _check_length(body["poles"], "zpk.poles")
            _check_length(body.get("zeros", []), "zpk.zeros")
            zeros = _roots(body.get("zeros", []), "zpk.zeros")
            poles = _roots(body["poles"], "zpk.poles")
            if poles.shape[0] == 0:
                raise PlantError("zpk.poles: needs at least one pole")
            _check_number("zpk.gain", body["gain"])
            if body["gain"] == 0:
                raise PlantError("zpk.gain: must be non-zero")
            if zeros.shape[0] >= poles.shape[0]:
                raise PlantError(f"zpk: not strictly proper ({zeros.shape[0]} zeros, "
                                 f"{poles.shape[0]} poles)")
            for name, roots in (("zeros", zeros), ("poles", poles)):
                if not np.allclose(np.sort_complex(roots), np.sort_complex(roots.conj()),
                                   rtol=1e-12, atol=0.0):
                    raise PlantError(f"zpk.{name}: complex values must come in conjugate pairs")
            sys = control.zpk(zeros, poles, float(body["gain"]))
        ss = control.ss(sys)
        return cls._build(ss.A, ss.B, ss.C, 0.0, dt, delay, source)
    @classmethod
    def _from_ss_mapping(cls, body, dt, delay, source):
        _keys(body, "ss", required=("A", "B", "C"), optional=("D",))
        _check_length(body["A"], "ss.A")
        a = _matrix(body["A"], "ss.A")
        n = a.shape[0]
        if a.shape != (n, n) or n == 0:
            raise PlantError(f"ss.A: must be a non-empty square matrix (got shape {a.shape})")
        b = _vector(body["B"], "ss.B", flatten=True)
        c = _vector(body["C"], "ss.C", flatten=True)
        if b.shape[0] != n:
            raise PlantError(f"ss.B: must have {n} rows for a {n}x{n} A (got {b.shape[0]})")
        if c.shape[0] != n:
            raise PlantError(f"ss.C: must have {n} columns for a {n}x{n} A (got {c.shape[0]})")
        d = body.get("D", 0.0)
        d = _vector(d, "ss.D", flatten=True) if isinstance(d, list) else d
        if isinstance(d, np.ndarray):
            if d.shape[0] != 1:
                raise PlantError("ss.D: must be one number (a SISO plant)")
            d = float(d[0])
        _check_number("ss.D", d)
        _check_strictly_proper("ss.D", d)
        return cls._build(a, b, c, float(d), dt, delay, source)

    @classmethod
    def _build(cls, a, b, c, d, dt, delay, source):
        try:
            return cls(a=np.asarray(a, dtype=float), b=np.asarray(b, dtype=float).ravel(),
                       c=np.asarray(c, dtype=float).ravel(), d=float(d), dt=dt, delay=delay,
                       source=json.dumps(source) if isinstance(source, dict) else source)
        except PlantError:
            raise
        except (TypeError, ValueError) as exc:
            raise PlantError(f"plant: {exc}") from None

    # -- views ----------------------------------------------------------------
    @property
    def order(self):
        """Number of states (without the delay)."""
        return len(self.b)

    @property
    def is_robot(self):
        """Whether this is the paper's robot ``r/s`` (see :meth:`robot`)."""
        return self.robot_r is not None

    @property
    def continuous(self):
        """Whether the plant is continuous (discretised by ZOH at the plant step)."""
        return self.dt is None

    def to_control(self):
        """The plant as a python-control ``StateSpace`` (the delay is not included)."""
        import control

        return control.ss(np.array(self.a), np.array(self.b)[:, None], np.array(self.c)[None, :],
                          [[self.d]], 0 if self.dt is None else self.dt)

    def to_config(self):
        """The plant as a YAML mapping (the form it was given in, when known)."""
        if self.source:
            return json.loads(self.source)
        out = {"ss": {"A": [list(r) for r in self.a], "B": list(self.b), "C": list(self.c),
                      "D": self.d}}
        if self.dt is not None:
            out["dt"] = self.dt
        if self.delay:
            out["delay"] = self.delay
        return out

    def discretize(self, dt_kin):
        """The plant sampled at the plant step ``dt_kin``.

        Continuous plants are sampled by zero-order hold; discrete plants must
        have ``dt == dt_kin``. The delay must be a whole number of plant steps.

        Returns
        -------
        DiscretePlant

        Raises
        ------
        PlantError
            ``dt`` differs from ``dt_kin``, or ``delay`` is not a multiple of it.
        """
        a = np.array(self.a)
        b = np.array(self.b)
        c = np.array(self.c)
        if self.dt is not None and abs(self.dt - dt_kin) > _STEP_TOL * dt_kin:
            raise PlantError(f"dt: the discrete plant's sample time {self.dt:g} s must equal the "
                             f"plant step dt_kin = {dt_kin:g} s")
        steps = self.delay / dt_kin
        if abs(steps - round(steps)) > _STEP_TOL * max(1.0, steps):
            raise PlantError(f"delay: {self.delay:g} s is not a whole number of plant steps "
                             f"dt_kin = {dt_kin:g} s")
        if round(steps) > MAX_DELAY_STEPS:
            raise PlantError(f"delay: {self.delay:g} s is {round(steps):,} plant steps of dt_kin "
                             f"= {dt_kin:g} s; at most {MAX_DELAY_STEPS} (every delayed step is "
                             "a state of the exact stability analysis)")
        if self.dt is None:
            from scipy.signal import cont2discrete

            with np.errstate(all="ignore"):
                ad, bd, _, _, _ = cont2discrete((a, b[:, None], c[None, :], np.zeros((1, 1))),
                                                dt_kin, method="zoh")
            if not (np.all(np.isfinite(ad)) and np.all(np.isfinite(bd))):
                fastest = float(np.max(np.abs(np.linalg.eigvals(a))))
                raise PlantError(f"plant: sampling it at dt_kin = {dt_kin:g} s overflows (a pole "
                                 f"of modulus {fastest:.3g} rad/s); rescale the model or drop "
                                 "the pole far beyond the plant step")
            a, b = ad, bd.ravel()
        for arr in (a, b, c):
            arr.setflags(write=False)
        return DiscretePlant(a=a, b=b, c=c, dt=float(dt_kin), delay_steps=int(round(steps)))


def as_plant(value: Any, where: str = "plant") -> Plant | None:
    """``value`` as a :class:`Plant`: a Plant, a python-control system, a mapping, or the
    path of a YAML file holding one.

    ``None`` stays ``None`` (the default robot). Errors are :class:`PlantError`
    prefixed with ``where``.
    """
    if value is None or isinstance(value, Plant):
        return value
    if isinstance(value, (str, os.PathLike)):
        return _plant_file(value, where)
    try:
        if isinstance(value, dict):
            return Plant.from_config(value)
        import control

        if isinstance(value, (control.TransferFunction, control.StateSpace)):
            return Plant.from_control(value)
    except PlantError as exc:
        msg = str(exc)
        raise PlantError(msg if msg.startswith(where) else f"{where}.{msg}") from None
    raise PlantError(f"{where}: expected a tuner.Plant, a python-control TransferFunction or "
                     f"StateSpace, or a mapping (got {type(value).__name__})")


def _plant_file(path, where):
    """The plant mapping of a YAML file (``model.yaml`` of ``tuner identify --out``)."""
    from tuner.errors import InputError
    from tuner.yaml_io import load_yaml

    try:
        mapping = load_yaml(path)
    except InputError as exc:
        raise PlantError(f"{where}: {exc}") from None
    try:
        return Plant.from_config(mapping)
    except PlantError as exc:
        raise PlantError(f"{where} {path}: {exc}") from None


# -- helpers ------------------------------------------------------------------

def _roots(value, where):
    if not isinstance(value, list):
        raise PlantError(f"{where}: must be a list of numbers or [re, im] pairs")
    out = []
    for i, v in enumerate(value):
        if isinstance(v, list):
            if len(v) != 2:
                raise PlantError(f"{where}[{i}]: a complex value is a pair [re, im]")
            _check_number(f"{where}[{i}]", v[0])
            _check_number(f"{where}[{i}]", v[1])
            out.append(complex(v[0], v[1]))
        else:
            _check_number(f"{where}[{i}]", v)
            out.append(complex(v))
    return np.array(out, dtype=complex)


def _vector(value, where, flatten=False):
    if flatten and isinstance(value, list) and value and all(isinstance(v, list) for v in value):
        # a column [[1], [2]] or a row [[1, 2]]
        if all(len(v) == 1 for v in value):
            value = [v[0] for v in value]
        elif len(value) == 1:
            value = value[0]
    if not isinstance(value, list) or not value:
        raise PlantError(f"{where}: must be a non-empty list of numbers")
    for i, v in enumerate(value):
        _check_number(f"{where}[{i}]", v)
    return np.array(value, dtype=float)


def _matrix(value, where):
    if not isinstance(value, list) or not value or not all(isinstance(r, list) for r in value):
        raise PlantError(f"{where}: must be a list of rows (lists of numbers)")
    width = len(value[0])
    for i, row in enumerate(value):
        if len(row) != width:
            raise PlantError(f"{where}[{i}]: rows must have the same length ({width})")
        for j, v in enumerate(row):
            _check_number(f"{where}[{i}][{j}]", v)
    return np.array(value, dtype=float)


def _keys(body, where, required, optional=()):
    if not isinstance(body, dict):
        raise PlantError(f"{where}: must be a mapping")
    unknown = sorted(set(body) - set(required) - set(optional), key=str)
    if unknown:
        raise PlantError(f"{where}.{unknown[0]}: unknown key; expected "
                         f"{', '.join(tuple(required) + tuple(optional))}")
    for key in required:
        if key not in body:
            raise PlantError(f"{where}.{key}: required key is missing")


def _check_order(where, order):
    if order > MAX_MODEL_ORDER:
        raise PlantError(f"{where}: order {order:,}; a plant or model has at most "
                         f"{MAX_MODEL_ORDER} states (tuner.limits)")


def _check_length(value, where, extra=0):
    """Refuse a list longer than the largest model (``extra``: coefficients beyond the
    order, 1 for a polynomial) before its elements are looked at."""
    if isinstance(value, list) and len(value) > MAX_MODEL_ORDER + extra:
        _check_order(where, len(value) - extra)


def _check_strictly_proper(where, d):
    """Refuse a feedthrough ``d != 0``, named ``where``."""
    if d != 0:
        raise PlantError(f"{where}: the plant is not strictly proper (D = {d:g}); the PID and "
                         "the plant would form an algebraic loop")


def _check_number(where, value, positive=False, nonnegative=False):
    check_number(where, value, positive=positive, nonnegative=nonnegative, error=PlantError)


def _check_time(where, value, allow_none=False, allow_zero=False):
    if value is None and allow_none:
        return
    _check_number(where, value, positive=not allow_zero, nonnegative=allow_zero)


def _plain(value):
    """A mapping with numpy scalars turned into floats (for the JSON source)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.integer, np.floating)):
        return float(value)
    return value
