"""Rule-based PID baselines for any plant: SIMC (half rule) and Ziegler–Nichols (exact Ku)."""

import dataclasses
import warnings
from dataclasses import dataclass
from typing import Literal, Optional, Union

import numpy as np
from pydantic import Field

from tuner._schema import NonNegative, Positive
from tuner.result import FAILED
from tuner.engines._base import Engine, EngineSettings, Tracker, finish, gains_only
from tuner.loop import describe
from tuner.rules import amigo as amigo_rule, amigo_integrating, ziegler_nichols

__all__ = ["ClassicalEngine", "ClassicalSettings", "FirstOrderModel", "amigo",
           "first_order_model", "ultimate_gain"]

_RULES = ("simc", "amigo", "zn-pid", "zn-pi", "best")
#: Numerator coefficients below this fraction of the largest are round-off.
_ROUNDOFF = 1e-10
#: Poles (or zeros) closer than this, relative, are one repeated pole: the root finder
#: splits an 8-fold root by about eps**(1/8) ~ 1e-2.
_CLUSTER = 2e-2
_SCAN = 600  # log-spaced P gains scanned for the stability boundary before refinement


def ultimate_gain(settings):
    """Ultimate gain and period of the P-only loop, exactly.

    ``Ku`` is where the P-only loop (``ki = kd = 0``) loses stability, from the
    exact spectral radius (:mod:`tuner.stability`): scanned over ``kp`` and
    refined by Brent's method; for an open-loop unstable plant it is the upper
    end of the stable range. ``Tu`` is ``2*pi`` over the frequency of the
    critical mode at ``Ku`` (per controller step, see :mod:`tuner.modes`). For
    the robot without lag the P loop is ``e_{m+1} = (1 - g*kp)*e_m``: ``Ku = 2/g``,
    the critical eigenvalue -1 and ``Tu = 2h`` (the Nyquist frequency).

    Parameters
    ----------
    settings : SimulationSettings

    Returns
    -------
    ku : float
        Ultimate gain (plant input per unit of error).
    tu : float
        Ultimate period (s).

    Raises
    ------
    ValueError
        The P-only loop is never stable or never loses stability in the scan.

    Examples
    --------
    The paper's robot: ``g = r*dt_kin = 0.001``, so ``Ku = 2/g`` and ``Tu = 2h``.

    >>> from tuner.settings import make_settings
    >>> ku, tu = ultimate_gain(make_settings())
    >>> round(ku, 6), round(tu, 9)
    (2000.0, 0.02)
    """
    from tuner.modes import StepMode
    from tuner.stability import NoLossOfStability, analyze, first_loss, spectral_radius

    s = settings
    guess = 1.0 / describe(s).dynamics.crossover_gain()  # the robot: exactly Ku = 2/g
    kp = np.geomspace(guess * 1e-4, guess * 1e4, _SCAN)
    zero = np.zeros_like(kp)
    rho = spectral_radius(kp, zero, zero, settings=s) - 1.0
    try:
        ku = first_loss(lambda k: spectral_radius(k, 0.0, 0.0, settings=s) - 1.0, kp, rho)
    except NoLossOfStability as exc:
        raise ValueError("the P-only loop is not stable for any kp; no ultimate gain"
                         if not exc.stable_anywhere else
                         "the P-only loop does not lose stability for kp up to "
                         f"{kp[-1]:.3g}; no finite ultimate gain") from None
    report = analyze(ku, 0.0, 0.0, settings=s)
    mode = StepMode.from_period(report.critical_eigenvalue, report.step_ratios, h=s.h)
    return float(ku), float(2.0 * np.pi / mode.frequency)


@dataclass(frozen=True)
class FirstOrderModel:
    """A first- or second-order-plus-dead-time approximation of the plant (Skogestad's
    half rule), in the controller's time (see :func:`first_order_model`).

    Attributes
    ----------
    integrating : bool
        ``k/s`` (k the velocity gain) instead of ``k/(tau1 s + 1)``.
    k : float
        Static gain, or the integrating process's velocity gain.
    tau1, tau2 : float
        Time constants of the FOPDT (``tau2 = 0``) or SOPDT approximation (s);
        ``tau1`` is ``inf`` for an integrating process.
    theta : float
        Effective delay (s), the loop's one-step delay included.
    """

    integrating: bool
    k: float
    tau1: float
    tau2: float
    theta: float


def first_order_model(settings, order=1):
    """Skogestad's half-rule approximation of the loop's plant, or ``None``.

    The plant is read in the controller's time: its sampled form advances one plant
    step ``dt_kin`` per controller step ``h``, so its time constants and delay
    scale by ``h/dt_kin`` (the paper's ``dt_kin = 2h`` makes the robot's velocity
    gain ``r*dt_kin/h``). With the lags sorted ``tau_1 >= tau_2 >= ...`` the half
    rule keeps ``tau_1`` (and ``tau_2`` for ``order=2``), adds half of the next lag
    to the last one kept and the other half, the smaller lags, the numerator time
    constants of right-half-plane zeros and the delay to ``theta``; the loop's own
    one-step delay (``e_m`` sees ``y_{m-1}``) adds ``h``. A motor lag is one more
    lag. Plants with complex, unstable or left-half-plane-zero dynamics (beyond
    one integrator) have no such approximation here: ``None``. Poles within 2 %
    of one another are one repeated pole (the root finder splits a repeated real
    pole of a transfer function, sometimes into a complex pair).

    Parameters
    ----------
    settings : SimulationSettings
    order : {1, 2}
        FOPDT (for PI) or SOPDT (for PID).
    """
    import control
    from scipy.signal import BadCoefficients  # scipy.signal: 0.9 s of every command's start

    s = settings
    scale = s.h / s.dt_kin
    if s.plant is None:  # the robot r/s
        poles, zeros, k_raw, delay = np.array([0.0]), np.array([]), float(s.r), 0.0
    elif not s.plant.continuous:
        return None
    else:
        with warnings.catch_warnings():
            # the state space's round-off leaves tiny leading numerator terms; cleaned below
            warnings.simplefilter("ignore", BadCoefficients)
            tf = control.tf(s.plant.to_control())
        num, den = np.ravel(tf.num[0][0]), np.ravel(tf.den[0][0])
        # those terms would be zeros far out (1e7 rad/s and beyond), some of them complex
        num = np.trim_zeros(np.where(np.abs(num) <= _ROUNDOFF * np.max(np.abs(num)), 0.0, num), "f")
        poles, zeros = np.roots(den), np.roots(num)
        delay = s.plant.delay
        k_raw = None
        if np.any(np.abs(poles) < 1e-12):
            # velocity gain of k/s * rest: lim s->0 s*G(s)
            den_s = np.polydiv(den, [1.0, 0.0])[0]
            with np.errstate(divide="ignore", invalid="ignore"):  # a double integrator
                k_raw = float(np.polyval(num, 0.0) / np.polyval(den_s, 0.0))
    poles, zeros = _real(poles), _real(zeros)
    if poles is None or zeros is None:
        return None
    integrators = int(np.sum(np.abs(poles) < 1e-12))
    if integrators > 1 or np.any(poles > 1e-12) or np.any(zeros < -1e-12):
        return None
    lags = sorted((-1.0 / p for p in poles if abs(p) >= 1e-12), reverse=True)
    if s.motor_tau > 0:
        lags = sorted(lags + [s.motor_tau], reverse=True)
    lags = [tau * scale for tau in lags]
    theta = delay * scale + sum(1.0 / z for z in zeros if z > 1e-12) * scale + s.h
    integrating = integrators == 1
    if integrating:
        k = k_raw / scale
        kept = [np.inf] + lags
    else:
        k = float(control.dcgain(s.plant.to_control()))
        kept = lags
    keep = min(order, len(kept))
    main = list(kept[:keep]) + [0.0] * (2 - keep)
    rest = kept[keep:]
    if rest:
        main[keep - 1] = main[keep - 1] + rest[0] / 2.0
        theta += rest[0] / 2.0 + sum(rest[1:])
    return FirstOrderModel(integrating=integrating, k=float(k), tau1=float(main[0]),
                           tau2=float(main[1]), theta=float(theta))


def _real(roots):
    """The roots as real numbers, or ``None`` when some are complex.

    The root finder splits a repeated root of multiplicity ``m`` by about
    ``eps**(1/m)`` relative (``1/(s+1)^4``: ``-1 +- 1.4e-4`` and ``-1 +- 1.4e-4j``),
    sometimes into complex pairs: roots within ``_CLUSTER`` (relative) of one another
    are one repeated root, their mean (the mean of a cluster is well conditioned).
    """
    clusters = []
    for r in np.asarray(roots, dtype=complex):
        home = next((c for c in clusters if any(
            abs(r - q) <= _CLUSTER * max(abs(r), abs(q)) for q in c)), None)
        if home is None:
            clusters.append([r])
        else:
            home.append(r)
    out = []
    for c in clusters:
        mean = complex(np.mean(c))
        if abs(mean.imag) > 1e-9 * max(1.0, abs(mean)):
            return None
        out += [mean.real] * len(c)
    return np.array(out)


def amigo(model, derivative=True):
    """AMIGO gains ``(Kc, Ti, Td)`` (ideal form; ``Td = 0`` for PI) of the half-rule model
    (:func:`tuner.rules.amigo`, :func:`tuner.rules.amigo_integrating`).

    Parameters
    ----------
    model : FirstOrderModel
        ``tau2`` is ignored (AMIGO uses the first-order model for PID too).
    derivative : bool
        PID (True) or PI.

    Examples
    --------
    >>> m = FirstOrderModel(integrating=False, k=1.0, tau1=1.0, tau2=0.0, theta=1.0)
    >>> [round(v, 4) for v in amigo(m, derivative=False)]
    [0.25, 1.0, 0.0]
    """
    structure = "PID" if derivative else "PI"
    if model.integrating:
        rule = amigo_integrating(model.k, model.theta, structure)
    else:
        rule = amigo_rule(model.k, model.tau1, model.theta, structure)
    return rule.kc, rule.ti, rule.td


class ClassicalSettings(EngineSettings):
    """Rule-based baselines: SIMC (half-rule model) and Ziegler–Nichols from the exact Ku."""

    rule: Literal[_RULES] = Field("best", description="Rule; 'best' tries all.")
    tau_c: Optional[Union[Literal["auto"], NonNegative]] = Field(
        None, description="SIMC closed-loop time constant (s); null = theta; 'auto' = the "
                          "smallest inside the bounds.")
    theta: Optional[Positive] = Field(None, description="SIMC effective delay (s); null = the "
                                                        "half rule's (the robot: h).")


class ClassicalEngine(Engine):
    """Rule-based baselines: SIMC (Skogestad's half rule) and Ziegler–Nichols (exact Ku).

    Rules (gains in the parallel form ``kp + ki/s + kd*s``; ``ki = kp/Ti``,
    ``kd = kp*Td``):

    ``"simc"``
        Skogestad's SIMC rules on the half-rule model of the plant
        (:func:`first_order_model`, in the controller's time): an integrating
        process ``k' e^{-theta s}/s`` gets ``Kc = 1/(k'(tau_c + theta))``,
        ``Ti = 4(tau_c + theta)``; a first-order one ``k e^{-theta s}/(tau1 s + 1)``
        gets ``Kc = tau1/(k(tau_c + theta))``, ``Ti = min(tau1, 4(tau_c + theta))``;
        for PID the second time constant becomes ``Td = tau2`` in series form,
        converted here to parallel form. ``tau_c = theta`` by default ("tight"
        control). For the robot ``k' = r*dt_kin/h`` (the discrete plant
        ``g/(z - 1)`` is the zero-order-hold equivalent of ``k'/s``) and ``theta``
        is one controller step ``h``: the loop computes ``e_m = ref - x_{m-1}``,
        so a command shows in the error one step later (Skogestad adds ``h/2``
        for the hold; the whole step is the more cautious reading); a motor lag
        ``tau`` is a second time constant. Without a second lag SIMC gives PI,
        so a free ``kd`` is 0 then. ``tau_c="auto"`` takes the smallest
        ``tau_c >= theta`` whose gains lie inside the objective's bounds. Plants
        without such a model (complex or unstable poles, left-half-plane zeros)
        skip the rule (``extra["unavailable"]``).
    ``"amigo"``
        Åström and Hägglund's AMIGO rules (:func:`amigo`, for ``Ms`` about 1.4) on the
        first-order half-rule model (PI when ``kd`` is fixed, PID otherwise); skipped
        like SIMC for plants without that model.
    ``"zn-pid"``, ``"zn-pi"``
        Ziegler–Nichols ultimate-gain rules: PID ``Kp = 0.6 Ku``,
        ``Ti = Tu/2``, ``Td = Tu/8``; PI ``Kp = 0.45 Ku``, ``Ti = Tu/1.2``; with
        ``Ku`` and ``Tu`` computed exactly for the given loop by
        :func:`ultimate_gain` (the robot's P-only loop ``e_{m+1} = (1 - g*kp)*e_m``
        without lag: ``Ku = 2/g``, ``Tu = 2h``).
    ``"best"``
        Evaluates ``simc`` (with the given ``tau_c``), ``simc`` with
        ``tau_c="auto"``, ``amigo``, ``zn-pid`` and ``zn-pi`` through the objective and
        reports the lowest cost; ``extra["candidates"]`` lists all.

    Fixed gains of the objective keep their values: a fixed ``kd`` turns a PID
    rule into its PI variant (``zn-pid`` -> ``zn-pi``), a fixed ``ki`` into the
    P rule (ZN ``Kp = 0.5 Ku``; SIMC ``Kc`` alone), and a fixed ``kp`` is used
    with the rule's ``Ti`` and ``Td``. Rule gains outside the objective's bounds
    are clipped to them (noted in ``extra``); the rules are derived for the
    first scenario's nominal plant. Ziegler–Nichols and tight SIMC target
    quarter-decay / fast disturbance rejection and give gains far beyond the
    paper's bounds on this plant (``Ku = 2000`` in paper mode).

    Settings: :class:`ClassicalSettings` (``rule``, ``tau_c``, ``theta``; ``seed`` and
    ``start`` are accepted for the common interface: the rules are deterministic and
    start nowhere).

    References
    ----------
    S. Skogestad, "Simple analytic rules for model reduction and PID controller
    tuning", Journal of Process Control 13 (2003) 291-309 (Table 1, integrating
    process). J. G. Ziegler, N. B. Nichols, "Optimum settings for automatic
    controllers", Transactions of the ASME 64 (1942) 759-768. K. J. Åström,
    T. Hägglund, "Advanced PID Control", ISA 2006, ch. 6.
    """

    name = "classical"
    Settings = ClassicalSettings
    #: A network's loops are designed loop by loop (:meth:`tune_network`), not jointly.
    tunes_networks = True
    loop_by_loop = True

    def rule_gains(self, objective, rule, tau_c=None):
        """Unclipped gains of one rule (fixed gains applied) and what they came from.

        Parameters
        ----------
        objective : Objective
        rule : {"simc", "amigo", "zn-pid", "zn-pi"}
        tau_c : float, "auto" or None
            SIMC time constant; ``None`` = the engine's setting.

        Returns
        -------
        gains : dict
            ``{"kp", "ki", "kd"}``.
        info : dict
            The rule's intermediate quantities (``Ku``, ``Tu``, ``k'``, ...).
        """
        s = objective.scenarios[0].settings
        fixed = objective.fixed
        tau_c = self.tau_c if tau_c is None else tau_c
        if rule == "simc":
            order = 2 if "kd" not in fixed and "ki" not in fixed else 1
            model = first_order_model(s, order)
            if model is None:
                raise _Unavailable("simc: the plant has no first-order-plus-delay or integrating "
                                   "approximation (complex, unstable or zero dynamics)")
            theta = model.theta if self.theta is None else self.theta
            if tau_c == "auto":
                tau_c = self._auto_tau_c(objective, model, theta)
            elif tau_c is None:
                tau_c = theta
            kc, ti, td = _simc(model, theta, tau_c)
            info = {"model": model.__dict__, "theta": theta, "tau_c": tau_c}
            if model.integrating:
                info["k_prime"] = model.k
        elif rule == "amigo":
            model = first_order_model(s, 1)
            if model is None:
                raise _Unavailable("amigo: the plant has no first-order-plus-delay or integrating "
                                   "approximation (complex, unstable or zero dynamics)")
            kc, ti, td = amigo(model, derivative="kd" not in fixed)
            info = {"model": model.__dict__}
        else:
            ku, tu = ultimate_gain(s)
            variant = "pid" if rule == "zn-pid" and "kd" not in fixed else "pi"
            if "ki" in fixed:
                variant = "p"
            zn = ziegler_nichols(ku, tu, variant.upper())
            kc, ti, td = zn.kc, zn.ti, zn.td
            info = {"ku": ku, "tu": tu, "variant": variant}
        kp = fixed.get("kp", kc)
        gains = {"kp": kp, "ki": fixed.get("ki", kp / ti if np.isfinite(ti) else 0.0),
                 "kd": fixed.get("kd", kp * td)}
        if rule in ("simc", "amigo") and "ki" in fixed:
            gains["kd"] = fixed.get("kd", 0.0)
        return {k: float(v) for k, v in gains.items()}, info

    @staticmethod
    def _auto_tau_c(objective, model, theta):
        """The smallest ``tau_c >= theta`` whose gains lie inside the objective's bounds
        (every gain of the rule falls as ``tau_c`` grows)."""
        def inside(tc):
            kc, ti, td = _simc(model, theta, tc)
            gains = {"kp": kc, "ki": kc / ti if np.isfinite(ti) else 0.0, "kd": kc * td}
            return all(abs(gains[g]) <= max(abs(lo), abs(hi))
                       for g, (lo, hi) in objective.bounds.items() if g in gains and g not in objective.fixed)

        if inside(theta):
            return theta
        lo, hi = theta, theta
        while not inside(hi):
            hi *= 2.0
            if hi > 1e12 * theta:
                return hi
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if inside(mid) else (mid, hi)
            if hi - lo <= 1e-12 * hi:
                break
        return hi

    @gains_only
    def tune(self, objective, progress=None):
        """Apply the rule(s); return a :class:`~tuner.result.TuneResult`.

        Parameters
        ----------
        objective : Objective or NetworkObjective
            A network's loops are designed loop by loop (:meth:`tune_network`).
        progress : callable, optional
            ``progress(evaluations, best_cost)`` after the batch.
        """
        if getattr(objective, "loops", None) is not None:
            return self.tune_network(objective, progress)
        return self._tune_loop(objective, progress)

    def tune_network(self, objective, progress=None):
        """Sequential loop closing, inner loops first, with an ultimate-point rule.

        Each loop's ``Ku`` and ``Tu`` are found with the loops inside it closed at their
        rule's gains and the others open (:func:`tuner.network_design.close_loops`, on
        the first scenario's network, about its operating point for a nonlinear plant);
        the loop is then closed at Ziegler–Nichols' gains for them: PID where its ``kd``
        is free (``zn-pid``), else PI, P where its ``ki`` is fixed. ``"best"`` designs the
        network with ``zn-pid`` and with ``zn-pi`` and keeps the cheaper. SIMC and AMIGO
        need a first-order model of the plant each loop sees, which a network does not
        give: asked for, the result is ``failed`` and says so. The gains are clipped to
        the objective's bounds (``extra["clipped"]``) and checked as every engine's
        (:func:`~tuner.engines._base.finish`): a rule's design is rarely the optimum,
        and the status says whether it is.

        Parameters
        ----------
        objective : NetworkObjective
        progress : callable, optional
        """
        from tuner.network_design import close_loops

        tracker = Tracker(objective, progress)
        if self.rule in ("simc", "amigo"):
            return finish(tracker, self.name, self.settings(), self.seed, status=FAILED,
                          message=f"rule {self.rule}: needs a first-order model of the plant "
                                  "each loop sees, which a network does not give; a network is "
                                  "designed loop by loop with zn-pid, zn-pi or best")
        sc = objective.scenarios[0]
        candidates, unavailable = [], []
        for rule in (("zn-pid", "zn-pi") if self.rule == "best" else (self.rule,)):
            structures = {}

            def design(name, ku, tu, free, gains, rule=rule, structures=structures):
                if not free:
                    structures[name] = "held"  # every gain fixed: the rule sets nothing
                    return {}
                structures[name] = ("P" if "ki" not in free else
                                    "PID" if rule == "zn-pid" and "kd" in free else "PI")
                zn = ziegler_nichols(ku, tu, structures[name])
                # a fixed kp is used with the rule's Ti and Td, as for one loop
                kp = zn.kc if "kp" in free else gains[f"{name}.kp"]
                return dataclasses.replace(zn, kc=kp).gains
            try:
                scales = close_loops(sc.network, design, fixed=objective.fixed,
                                     operating_point=sc.operating_point)
            except ValueError as exc:  # a loop without an ultimate point
                unavailable.append(f"{rule}: {exc}")
                continue
            raw = {p: v for loop in scales for p, v in loop.gains.items()}
            if any(c["raw_gains"] == raw for c in candidates):
                continue  # zn-pid where every kd is fixed: zn-pi's design again
            z = objective.free_vector(raw)
            clipped = objective.clip(z)
            candidates.append({"rule": rule, "raw_gains": raw, "z": clipped,
                               "clipped": bool(np.any(clipped != z)),
                               "loops": [dict(loop.to_dict(), structure=structures[loop.loop])
                                         for loop in scales]})
        if not candidates:
            return finish(tracker, self.name, self.settings(), self.seed, status=FAILED,
                          message="; ".join(unavailable), extra={"unavailable": unavailable})
        best = candidates[_price(tracker, objective, candidates)]
        steps = ", then ".join(f"{loop['loop']} {loop['structure']} (Ku {loop['ku']:.4g}, "
                               f"Tu {loop['tu']:.4g} s)" for loop in best["loops"])
        message = (f"loop by loop, inner first (sequential loop closing), rule {best['rule']}: "
                   f"{steps}" + ("; gains clipped to the bounds" if best["clipped"] else ""))
        extra = {"rule": best["rule"], "loop_by_loop": True, "clipped": best["clipped"],
                 "raw_gains": best["raw_gains"], "loops": best["loops"],
                 "candidates": candidates, "unavailable": unavailable}
        return finish(tracker, self.name, self.settings(), self.seed,
                      z=objective.free_vector(best["gains"]), message=message, extra=extra)

    def _tune_loop(self, objective, progress=None):
        """:meth:`tune` of one loop."""
        tracker = Tracker(objective, progress)
        if self.rule == "best":
            plan = [("simc", None), ("simc", "auto"), ("amigo", None), ("zn-pid", None),
                    ("zn-pi", None)]
        else:
            plan = [(self.rule, None)]
        candidates, unavailable = [], []
        for rule, tau_c in plan:
            try:
                gains, info = self.rule_gains(objective, rule, tau_c)
            except _Unavailable as exc:
                unavailable.append(str(exc))
                continue
            except ValueError as exc:  # no ultimate gain
                unavailable.append(f"{rule}: {exc}")
                continue
            z = objective.free_vector(gains)
            clipped = objective.clip(z)
            label = rule if tau_c is None else f"{rule}(tau_c={tau_c})"
            candidates.append({"rule": label, "raw_gains": gains, "info": info,
                               "clipped": bool(np.any(clipped != z)), "z": clipped})
        if not candidates:
            return finish(tracker, self.name, self.settings(), self.seed, status=FAILED,
                          message="; ".join(unavailable), extra={"unavailable": unavailable})
        best = _price(tracker, objective, candidates)
        extra = {"rule": candidates[best]["rule"], "clipped": candidates[best]["clipped"],
                 "raw_gains": candidates[best]["raw_gains"], "info": candidates[best]["info"],
                 "candidates": candidates, "unavailable": unavailable}
        return finish(tracker, self.name, self.settings(), self.seed,
                      z=objective.free_vector(candidates[best]["gains"]),
                      message=f"rule {candidates[best]['rule']}", extra=extra)


def _price(tracker, objective, candidates):
    """Each candidate's cost and gains (one batch of their clipped points ``z``); the
    index of the cheapest."""
    costs = tracker.costs(np.array([c["z"] for c in candidates]))
    for c, cost in zip(candidates, costs):
        c["cost"] = float(cost)
        c["gains"] = objective.gains_dict(c.pop("z"))
    return int(np.argmin(costs))


class _Unavailable(ValueError):
    """A rule that does not apply to this plant."""


def _simc(model, theta, tau_c):
    """SIMC gains ``(Kc, Ti, Td)`` in parallel form (Skogestad 2003, Table 1)."""
    total = tau_c + theta
    if model.integrating:
        kc, ti = 1.0 / (model.k * total), 4.0 * total
    else:
        kc, ti = model.tau1 / (model.k * total), min(model.tau1, 4.0 * total)
    td = model.tau2
    if td > 0:
        # series PID (Kc, Ti, Td) -> parallel form
        kc, ti, td = kc * (1 + td / ti), ti + td, ti * td / (ti + td)
    return kc, ti, td
