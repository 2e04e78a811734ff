"""Gains from a relay experiment, checked on its model, and the hand-off to ``tuner ask``.

:func:`candidates` applies the rules of :mod:`tuner.rules`: Ziegler–Nichols and
Tyreus–Luyben to the relay's ultimate point ``(Ku, Tu)``, AMIGO to the fitted
first-order-plus-delay model. :func:`assess` checks any gains on a plant model in
tuner's sampled loop at the experiment's step: the exact spectral radius
(:mod:`tuner.stability`) and the margins and ``Ms`` (:mod:`tuner.frequency`).
It takes the model as a plant mapping, so gains from anywhere (a rule, an
optimiser run on :attr:`tuner.relay.RelayAnalysis.plant`) are checked alike.
:func:`hardware_config` writes the ``tuner ask`` study that refines the
recommended gains on the hardware.
"""

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from tuner.defaults import GAINS, SAFE_GAIN_MARGIN
from tuner.errors import InputError

__all__ = ["CONTROLLER_SETTINGS", "Candidate", "LoopCheck", "UltimatePoint", "assess",
           "candidates", "check_controller", "hardware_config", "hardware_yaml",
           "model_ultimate_point", "recommend"]

#: The controller settings the gains are checked with (the loop is the model's, at h).
CONTROLLER_SETTINGS = ("integral", "derivative", "derivative_filter", "derivative_on")
#: The checks' default: a time-invariant integral rule, so that the margins exist.
_CONTROLLER = {"integral": "trapezoid"}
#: Rules in the order of preference for the hand-off (the most robust first).
_PREFERENCE = ("tune-pid", "tune-pi", "amigo-pid", "amigo-pi", "tyreus-luyben-pid",
               "tyreus-luyben-pi", "ziegler-nichols-pid", "ziegler-nichols-pi")
#: A trial of the hand-off lasts this many (T + L) of the model, or periods Tu without one.
_TRIAL_SPANS = (10.0, 5.0)
#: The hand-off's search box: from 0 to this multiple of the largest rule gain.
_BOX = 3.0


@dataclass(frozen=True)
class LoopCheck:
    """Gains on a plant model in tuner's sampled loop (see :func:`assess`).

    Attributes
    ----------
    stable : bool
        Exact: the spectral radius of the loop's monodromy matrix is below 1.
    spectral_radius : float
    gain_margin, phase_margin, ms, crossover_frequency : float or None
        :func:`tuner.frequency.margins` (phase margin in degrees, frequency in
        rad/s; None where not finite); all None for the Simpson rules, whose loop
        has no transfer function.
    """

    stable: bool
    spectral_radius: float
    gain_margin: float | None
    phase_margin: float | None
    ms: float | None
    crossover_frequency: float | None

    def to_dict(self):
        return dict(self.__dict__)


@dataclass(frozen=True)
class UltimatePoint:
    """Ultimate gain and period (s) of a loop's P-only controller."""

    ku: float
    tu: float


@dataclass(frozen=True)
class Candidate:
    """One rule's gains, what they came from (``"relay"``: the ultimate point;
    ``"model"``: the fitted model) and their check on the fitted model (None without one)."""

    gains: object  # tuner.rules.RuleGains
    source: str
    check: LoopCheck | None

    def to_dict(self):
        return {**self.gains.to_dict(), "source": self.source,
                "check": None if self.check is None else self.check.to_dict()}


def check_controller(controller: Mapping[str, Any] | None) -> dict[str, Any]:
    """The controller settings of the checks, default ``{"integral": "trapezoid"}``
    (given settings replace those defaults). ``TypeError`` for a setting outside
    :data:`CONTROLLER_SETTINGS`, :class:`~tuner.errors.InputError` for a bad value."""
    from tuner.settings import make_settings

    if controller is not None and not isinstance(controller, dict):
        raise TypeError(f"controller: must be a mapping of settings (got "
                        f"{type(controller).__name__})")
    out = {**_CONTROLLER, **(controller or {})}
    unknown = sorted(set(out) - set(CONTROLLER_SETTINGS))
    if unknown:
        raise TypeError(f"controller: unknown setting {unknown[0]!r}; the checks take "
                        f"{', '.join(CONTROLLER_SETTINGS)} (the plant and h are the model's)")
    try:
        make_settings(**out)
    except ValueError as exc:
        raise InputError(f"controller.{exc}") from None
    return out


def _model_settings(plant, h, controller):
    from tuner.settings import make_settings

    # the horizon is the shortest there is: the checks read the loop, not a run
    return make_settings(plant=plant, h=h, dt_kin=h, horizon=2.0 * h,
                         **check_controller(controller))


def assess(gains: Mapping[str, float], plant: Any, *, h: float,
           controller: Mapping[str, Any] | None = None) -> LoopCheck:
    """Exact stability and margins of gains on a plant model, in tuner's sampled loop.

    The loop is tuner's controller at step ``h`` on the plant sampled by zero-order
    hold at ``h`` (``dt_kin = h``): what runs on the hardware after a relay
    experiment at ``h``.

    Parameters
    ----------
    gains : mapping
        ``{"kp", "ki", "kd"}``.
    plant : mapping, Plant or python-control system
        The model, e.g. :attr:`tuner.relay.RelayAnalysis.plant` (its delay a whole
        number of steps ``h``).
    h : float
        Controller step (s).
    controller : mapping, optional
        Settings of :data:`CONTROLLER_SETTINGS` (default ``{"integral": "trapezoid"}``).

    Returns
    -------
    LoopCheck

    Examples
    --------
    >>> c = assess({"kp": 0.5, "ki": 0.4, "kd": 0.0},
    ...            {"tf": {"num": [2.0], "den": [1.5, 1.0]}, "delay": 0.4}, h=0.05)
    >>> c.stable, c.phase_margin > 45
    (True, True)
    """
    from tuner.frequency import LTI_RULES, margins
    from tuner.stability import spectral_radius

    s = _model_settings(plant, h, controller)
    kp, ki, kd = (float(gains[g]) for g in GAINS)
    rho = float(spectral_radius(kp, ki, kd, settings=s))
    if s.integral not in LTI_RULES:
        return LoopCheck(rho < 1.0, rho, None, None, None, None)
    m = margins(kp, ki, kd, settings=s)
    finite = [float(v) if math.isfinite(v) else None
              for v in (m.gain_margin, m.phase_margin, m.ms, m.crossover_frequency)]
    return LoopCheck(rho < 1.0, rho, *finite)


def model_ultimate_point(plant: Any, h: float) -> UltimatePoint:
    """The :class:`UltimatePoint` of the P-only loop on a plant model at step ``h``,
    exactly (:func:`tuner.engines.classical.ultimate_gain`): what the relay estimates."""
    from tuner.engines.classical import ultimate_gain

    return UltimatePoint(*ultimate_gain(_model_settings(plant, h, None)))


def candidates(ku: float, tu: float, *, model: Mapping[str, float] | None = None, plant: Any = None,
               h: float | None = None, controller: Mapping[str, Any] | None = None,
               tune: bool = False) -> dict[str, Candidate]:
    """Every rule's gains, each checked on the model.

    Parameters
    ----------
    ku, tu : float
        The relay's ultimate gain and period (Ziegler–Nichols, Tyreus–Luyben).
    model : mapping, optional
        ``{"k", "tau", "delay"}`` of a first-order-plus-delay model (AMIGO).
    plant : mapping, optional
        The plant mapping the gains are checked on (:func:`assess`), with ``h``.
    h : float, optional
        The controller step of the checks; needed with ``plant``.
    controller : mapping, optional
    tune : bool
        With ``plant``: also :func:`tuner.design.tune`'s PI and PID on it (``Ms <= 1.4``,
        load IAE), as ``"tune-pi"`` and ``"tune-pid"``.

    Returns
    -------
    dict of str to Candidate
        By rule name (``"ziegler-nichols-pi"``, ..., ``"amigo-pid"``, ``"tune-pid"``).
    """
    from tuner.rules import RuleGains, amigo, tyreus_luyben, ziegler_nichols

    if plant is not None and h is None:
        raise TypeError("h: the controller step is needed to check the gains on plant")
    rules = [(f(ku, tu, s), "relay") for f in (ziegler_nichols, tyreus_luyben)
             for s in ("PI", "PID")]
    if model is not None:
        rules += [(amigo(model["k"], model["tau"], model["delay"], s), "model")
                  for s in ("PI", "PID")]
    if tune and plant is not None:
        rules += [(RuleGains.from_parallel("tune", s, _tuned(plant, s, h, controller)), "model")
                  for s in ("PI", "PID")]
    return {g.name: Candidate(g, source, None if plant is None or h is None else
                              assess(g.gains, plant, h=h, controller=controller))
            for g, source in rules}


def _tuned(plant, structure, h, controller):
    """:func:`tuner.design.tune`'s gains on the model, for the loop the checks use."""
    from tuner.design import tune

    s = _model_settings(plant, h, controller)
    if s.derivative_filter > 0:
        raise InputError("tune: tuner tune has no derivative filter; leave out "
                         "--derivative-filter or --tune")
    return tune(plant, structure, h=h, integral=s.integral, derivative=s.derivative).gains




def recommend(found: Mapping[str, Candidate]) -> str:
    """The candidate to start ``tuner ask`` from: in the order AMIGO PID, AMIGO PI,
    Tyreus–Luyben PID, PI, Ziegler–Nichols PID, PI, the first that passes the
    hand-off's safety check on the model (stable, gain margin at least the hardware
    config's default ``safety.gain_margin_min``), or is unchecked without a model;
    else the first stable one; else the first."""
    need = SAFE_GAIN_MARGIN

    def passes(c, margin):
        return c.check is None or (c.check.stable and (
            not margin or c.check.gain_margin is None or c.check.gain_margin >= need))

    for margin in (True, False):
        for name in _PREFERENCE:
            if name in found and passes(found[name], margin):
                return name
    return next(iter(found))


def _trial_horizon(result):
    if result.model is not None:
        span = _TRIAL_SPANS[0] * (result.model.params["tau"] + result.model.params["delay"])
    else:
        span = _TRIAL_SPANS[1] * result.tu.value
    return float(f"{result.dt * math.ceil(span / result.dt - 1e-9):.12g}")


def hardware_config(result: Any, *, name: str = "relay", rule: str | None = None) -> dict[str, Any]:
    """A hardware config for ``tuner ask`` that starts from a rule's gains.

    The search box runs from 0 to a multiple (``_BOX``) of the largest gain of any
    rule, the start is ``rule`` (default the analysis' recommendation), the trial
    is a step of the config's reference held for some time constants plus delays
    of the model (or periods ``Tu`` without one: ``_TRIAL_SPANS``), and with a
    model every suggestion is checked on it (``safety``, with the schema's default
    gain margin).

    Parameters
    ----------
    result : tuner.relay.RelayAnalysis
    name : str
        The study's name.
    rule : str, optional
        A key of ``result.candidates``.

    Returns
    -------
    dict
        The config as a mapping (:class:`tuner.config.HardwareConfig`'s keys).
    """
    rule = result.recommended if rule is None else rule
    if rule not in result.candidates:
        raise InputError(f"rule: {rule!r} is not a candidate; expected one of "
                         f"{', '.join(result.candidates)}")
    start = result.candidates[rule].gains.gains
    top = {g: max(c.gains.gains[g] for c in result.candidates.values()) for g in GAINS}
    simulation = {"h": result.dt, "dt_kin": result.dt, "horizon": _trial_horizon(result),
                  **result.controller}
    cfg = {"study": "hardware", "name": name, "simulation": simulation,
           "bounds": {g: [0.0, _BOX * top[g]] for g in GAINS}, "start": start}
    if result.plant is not None:
        simulation["plant"] = result.plant
        cfg["safety"] = {}
    return cfg


def hardware_yaml(result: Any, source: str) -> str:
    """:func:`hardware_config` as YAML text, with comments on how to run it."""
    import yaml

    cfg = hardware_config(result)
    head = [f"# tuner ask from the relay experiment {source}: start at {result.recommended}",
            f"# (tuner relay's recommendation), search from 0 to {_BOX:g}x the largest rule gain.",
            "# Each trial: a step of simulation.ref (default 1) held for the horizon; set ref",
            "# to the step you run on the hardware. Run: tuner ask hardware.yaml --study DIR"]
    if result.plant is None:
        head.append("# No model (a symmetric relay): suggestions are not checked for safety.")
    else:
        head.append("# Every suggestion is checked on the fitted model (simulation.plant).")
    return "\n".join(head) + "\n" + yaml.safe_dump(cfg, default_flow_style=None, sort_keys=False)
