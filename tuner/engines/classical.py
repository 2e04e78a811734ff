"""Rule-based PID baselines for the integrating plant: SIMC and Ziegler–Nichols."""

import numpy as np
from scipy.optimize import brentq

from tuner.engines._base import Tracker, check_number, finish
from tuner.engines._loop import _loop_model

__all__ = ["ClassicalEngine", "ultimate_gain"]

_RULES = ("simc", "zn-pid", "zn-pi", "best")
_SCAN = 4096  # frequency points scanned for phase crossings before root refinement


def ultimate_gain(settings):
    """Ultimate gain and period of the P-only loop, from its characteristic polynomial.

    With ``C = kp`` the loop ``1 + kp*P(z) = 0`` reads ``den(q) + kp*num(q) = 0``
    (``q = z^{-1}``, see :mod:`tuner.engines._loop`). A root is on the unit
    circle at ``z = e^{j w h}`` exactly when ``kp = -den/num`` there is real and
    positive; the ultimate gain ``Ku`` is the smallest such ``kp`` (small
    ``kp > 0`` is stable: the integrator pole moves inside). Without motor lag
    ``P = g/(z - 1)`` and the P loop is ``e_{m+1} = (1 - g*kp)*e_m``, so
    ``Ku = 2/g`` with the critical eigenvalue ``-1`` and ``Tu = 2h`` (the
    Nyquist frequency); with a lag the crossing is found by scanning the phase
    and refining with Brent's method.

    Parameters
    ----------
    settings : SimulationSettings

    Returns
    -------
    ku : float
        Ultimate gain (rad/s per m).
    tu : float
        Ultimate period ``2*pi/w`` (s) of the critical eigenvalue ``e^{j w h}``.
    """
    model = _loop_model(settings)
    num, den = model.plant
    h = model.h

    def ratio(w):
        q = np.exp(-1j * w * h)
        return -np.polyval(den[::-1], q) / np.polyval(num[::-1], q)

    # w = pi/h (q = -1) is real by symmetry; interior crossings are sign changes of Im
    candidates = []
    at_nyquist = ratio(np.pi / h)
    if at_nyquist.real > 0:
        candidates.append((at_nyquist.real, np.pi / h))
    grid = np.linspace(0.0, np.pi / h, _SCAN + 1)[1:-1]
    im = ratio(grid).imag
    for j in np.nonzero(np.sign(im[:-1]) * np.sign(im[1:]) < 0)[0]:
        w = brentq(lambda v: ratio(v).imag, grid[j], grid[j + 1], xtol=1e-14)
        value = ratio(w).real
        if value > 0:
            candidates.append((value, w))
    if not candidates:
        raise ValueError("the P-only loop has no finite ultimate gain for these settings")
    ku, w = min(candidates)
    return float(ku), float(2.0 * np.pi / w)


class ClassicalEngine:
    """Rule-based baselines: SIMC for integrating processes and Ziegler–Nichols.

    Rules (gains in the parallel form ``kp + ki/s + kd*s``; ``ki = kp/Ti``,
    ``kd = kp*Td``):

    ``"simc"``
        Skogestad's SIMC rule for an integrating process
        ``G = k' e^{-theta s}/s``: ``Kc = 1/(k'(tau_c + theta))``,
        ``Ti = 4(tau_c + theta)``, ``tau_c = theta`` by default ("tight"
        control). Here ``k' = g/h = r*dt_kin/h`` (m/s per rad/s): the discrete
        plant ``g/(z - 1)`` is the zero-order-hold equivalent of ``k'/s``.
        ``theta`` defaults to one controller step ``h``: the loop computes
        ``e_m = ref - x_{m-1}``, so a command shows in the error one step later
        (Skogestad adds ``h/2`` for the hold; the whole step is the more
        cautious reading). With a motor lag ``tau`` the process is
        ``k' e^{-theta s}/(s(tau s + 1))`` and SIMC adds ``Td = tau`` in series
        form, converted here to parallel form. SIMC gives PI without a lag, so
        a free ``kd`` is 0 then. ``tau_c="auto"`` takes the smallest
        ``tau_c >= theta`` whose PI gains lie inside the objective's bounds.
    ``"zn-pid"``, ``"zn-pi"``
        Ziegler–Nichols ultimate-gain rules: PID ``Kp = 0.6 Ku``,
        ``Ti = Tu/2``, ``Td = Tu/8``; PI ``Kp = 0.45 Ku``, ``Ti = Tu/1.2``; with
        ``Ku`` and ``Tu`` computed exactly by :func:`ultimate_gain` (P-only loop
        ``e_{m+1} = (1 - g*kp)*e_m`` without lag: ``Ku = 2/g``, ``Tu = 2h``).
    ``"best"``
        Evaluates ``simc`` (with the given ``tau_c``), ``simc`` with
        ``tau_c="auto"``, ``zn-pid`` and ``zn-pi`` through the objective and
        reports the lowest cost; ``extra["candidates"]`` lists all.

    Fixed gains of the objective keep their values: a fixed ``kd`` turns a PID
    rule into its PI variant (``zn-pid`` -> ``zn-pi``), a fixed ``ki`` into the
    P rule (ZN ``Kp = 0.5 Ku``; SIMC ``Kc`` alone), and a fixed ``kp`` is used
    with the rule's ``Ti`` and ``Td``. Rule gains outside the objective's bounds
    are clipped to them (noted in ``extra``); the rules are derived for the
    first scenario's nominal plant. Ziegler–Nichols and tight SIMC target
    quarter-decay / fast disturbance rejection and give gains far beyond the
    paper's bounds on this plant (``Ku = 2000`` in paper mode).

    Parameters
    ----------
    rule : {"simc", "zn-pid", "zn-pi", "best"}
    tau_c : float, "auto" or None
        SIMC closed-loop time constant (s); ``None`` = ``theta``.
    theta : float or None
        Effective delay (s) for SIMC; ``None`` = ``h``.
    seed : int
        Accepted for the common engine interface; the rules are deterministic.
    start : dict, optional
        Accepted for the common engine interface; rules do not start anywhere.

    References
    ----------
    S. Skogestad, "Simple analytic rules for model reduction and PID controller
    tuning", Journal of Process Control 13 (2003) 291-309 (Table 1, integrating
    process). J. G. Ziegler, N. B. Nichols, "Optimum settings for automatic
    controllers", Transactions of the ASME 64 (1942) 759-768. K. J. Åström,
    T. Hägglund, "Advanced PID Control", ISA 2006, ch. 6.
    """

    name = "classical"

    def __init__(self, *, rule="best", tau_c=None, theta=None, seed=0, start=None):
        if rule not in _RULES:
            raise ValueError(f"rule: must be one of {', '.join(_RULES)} (got {rule!r})")
        self.rule = rule
        if tau_c is not None and tau_c != "auto":
            check_number("tau_c", tau_c, 0, strict=False)
        self.tau_c = tau_c if tau_c in (None, "auto") else float(tau_c)
        if theta is not None:
            check_number("theta", theta, 0, strict=True)
        self.theta = None if theta is None else float(theta)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed: must be an integer >= 0 (got {seed!r})")
        self.seed = seed
        self.start = start

    def settings(self):
        """The engine's settings as a dict."""
        return {"rule": self.rule, "tau_c": self.tau_c, "theta": self.theta, "seed": self.seed}

    def rule_gains(self, objective, rule, tau_c=None):
        """Unclipped gains of one rule (fixed gains applied) and what they came from.

        Parameters
        ----------
        objective : Objective
        rule : {"simc", "zn-pid", "zn-pi"}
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
            k_prime = s.r * s.dt_kin / s.h
            theta = s.h if self.theta is None else self.theta
            if tau_c == "auto":
                # Kc <= kp_hi and ki = 1/(4 k' (tau_c+theta)^2) <= ki_hi bound tau_c+theta below
                kp_hi, ki_hi = objective.bounds["kp"][1], objective.bounds["ki"][1]
                total = max(2.0 * theta, 1.0 / (k_prime * kp_hi), np.sqrt(1.0 / (4.0 * k_prime * ki_hi)))
                tau_c = total - theta
            elif tau_c is None:
                tau_c = theta
            kc = 1.0 / (k_prime * (tau_c + theta))
            ti = 4.0 * (tau_c + theta)
            td = 0.0
            if s.motor_tau > 0 and "kd" not in fixed:
                # series PID (Kc, Ti, Td=tau) -> parallel form
                td_series = s.motor_tau
                kc, ti, td = kc * (1 + td_series / ti), ti + td_series, ti * td_series / (ti + td_series)
            info = {"k_prime": k_prime, "theta": theta, "tau_c": tau_c}
        else:
            ku, tu = ultimate_gain(s)
            variant = "pid" if rule == "zn-pid" and "kd" not in fixed else "pi"
            if "ki" in fixed:
                variant = "p"
            kc, ti, td = {"pid": (0.6 * ku, tu / 2.0, tu / 8.0),
                          "pi": (0.45 * ku, tu / 1.2, 0.0),
                          "p": (0.5 * ku, np.inf, 0.0)}[variant]
            info = {"ku": ku, "tu": tu, "variant": variant}
        kp = fixed.get("kp", kc)
        gains = {"kp": kp, "ki": fixed.get("ki", kp / ti if np.isfinite(ti) else 0.0),
                 "kd": fixed.get("kd", kp * td)}
        if rule == "simc" and "ki" in fixed:
            gains["kd"] = fixed.get("kd", 0.0)
        return {k: float(v) for k, v in gains.items()}, info

    def tune(self, objective, progress=None):
        """Apply the rule(s); return a :class:`~tuner.result.TuneResult`.

        Parameters
        ----------
        objective : Objective
        progress : callable, optional
            ``progress(evaluations, best_cost)`` after the batch.
        """
        tracker = Tracker(objective, progress)
        if self.rule == "best":
            plan = [("simc", None), ("simc", "auto"), ("zn-pid", None), ("zn-pi", None)]
        else:
            plan = [(self.rule, None)]
        candidates = []
        for rule, tau_c in plan:
            gains, info = self.rule_gains(objective, rule, tau_c)
            z = objective.free_vector(gains)
            clipped = objective.clip(z)
            label = rule if tau_c is None else f"{rule}(tau_c={tau_c})"
            candidates.append({"rule": label, "raw_gains": gains, "info": info,
                               "clipped": bool(np.any(clipped != z)), "z": clipped})
        costs = tracker.evaluate(np.array([c["z"] for c in candidates]))
        for c, cost in zip(candidates, costs):
            c["cost"] = float(cost)
            c["gains"] = objective.gains_dict(c.pop("z"))
        best = int(np.argmin(costs))
        extra = {"rule": candidates[best]["rule"], "clipped": candidates[best]["clipped"],
                 "raw_gains": candidates[best]["raw_gains"], "info": candidates[best]["info"],
                 "candidates": candidates}
        return finish(tracker, self.name, self.settings(), self.seed,
                      z=objective.free_vector(candidates[best]["gains"]),
                      message=f"rule {candidates[best]['rule']}", extra=extra)
