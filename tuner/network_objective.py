"""Several loops as one objective: every controller's gains -> one finite cost.

A :class:`NetworkObjective` holds scenarios (each a :class:`~tuner.network.Network`
with the same controllers: a set-point step, a load disturbance, a hand's path) and
weights and constraints **per loop**, named ``"loop.metric"``:

    cost = sum over scenarios of weight * sum_{loop.metric} w * metric

The metrics are each loop's (:func:`tuner.metrics.compute_metrics` of the output it
measures against its set-point, its command as the effort), and ``ms``, ``mt``,
``gain_margin`` and ``phase_margin`` of the loop opened at its controller's output with
the others closed (:func:`tuner.network_analysis.loop_margins`).

Failure is priced as :class:`tuner.objective.Objective` prices it: an unstable point
(exact for linear plants; about the scenario's operating point, local, for nonlinear
ones; a diverged simulation for a nonlinear plant without one) costs
``UNSTABLE_PENALTY * (1 + excess)``; a violated constraint adds ``CONSTRAINT_PENALTY``
times its relative violation. Its parameters are ``"loop.kp"``, ``"loop.ki"``,
``"loop.kd"`` of every controller; the engines nelder-mead, optuna and auto tune them
all jointly, classical and cvxpy loop by loop (:data:`tuner.engines.NETWORK_ENGINES`).
"""

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from tuner._checks import did_you_mean
from tuner.metrics import CONSTRAINABLE, METRIC_NAMES
from tuner.network import GAIN_NAMES, Network, NetworkError
from tuner.network_analysis import (OperatingPoint, margin_values, require_time_invariant,
                                    sampled_model, stability)
from tuner.network_sim import network_metrics, simulate_network
from tuner.objective import CONSTRAINT_PENALTY, UNSTABLE_PENALTY, Constraint, Evaluation

__all__ = ["LoopConstraint", "NetworkObjective", "NetworkScenario"]

#: Metrics of the loop opened at its controller (the rest are the simulation's).
_FREQUENCY = ("gain_margin", "phase_margin", "ms", "mt")
_WEIGHTED = tuple(m for m in METRIC_NAMES if m != "saturation") + ("ms", "mt")


@dataclass(frozen=True)
class NetworkScenario:
    """One case the gains must handle: a network (its signals), a weight and, for a
    nonlinear plant, the operating point of its local stability and margins."""

    name: str
    network: Network
    weight: float = 1.0
    operating_point: OperatingPoint | None = None


@dataclass(frozen=True)
class LoopConstraint:
    """A bound on one loop's metric; ``metric`` reads ``"loop.name"``."""

    loop: str
    name: str
    min: float | None = None
    max: float | None = None

    def __post_init__(self):
        # the single loop's checks and words
        object.__setattr__(self, "_bound", Constraint(self.name, self.min, self.max))

    @property
    def metric(self) -> str:
        return f"{self.loop}.{self.name}"

    @property
    def frequency_domain(self) -> bool:
        return self.name in _FREQUENCY

    def slack(self, values):
        return self._bound.slack(values)

    def violation(self, values):
        return self._bound.violation(values)


def _split(key, loops, allowed, what):
    loop, _, name = str(key).rpartition(".")
    if loop not in loops:
        raise NetworkError(f"{what}.{key}: unknown loop {loop!r}; the loops are "
                           f"{', '.join(loops)} (name a metric as loop.metric)")
    if name not in allowed:
        raise NetworkError(f"{what}.{key}: unknown metric {name!r}"
                           f"{did_you_mean(name, allowed)}; expected one of "
                           f"{', '.join(allowed)}")
    return loop, name


class NetworkObjective:
    """Gains of every loop -> cost, in batch; see the module docstring.

    Parameters
    ----------
    scenarios : sequence of NetworkScenario or Network
    weights : mapping of str to float
        ``{"outer.iae": 1.0, ...}``.
    constraints : mapping of str to mapping
        ``{"outer.ms": {"max": 1.6}}``.
    bounds : mapping of str to (low, high)
        Of every tuned parameter (``"outer.kp"``, ...); :func:`tuner.network_design.
        derive_bounds` derives them by sequential loop closing.
    fixed : mapping of str to float
        Parameters held (``{"inner.kd": 0.0}``: PI).
    derived_bounds : sequence of LoopScales, optional
        Where bounds came from :func:`tuner.network_design.derive_bounds`: reported by
        :meth:`describe`.
    """

    schedule = None
    uncertainty = None

    def __init__(self, scenarios: Any, *, weights: Mapping, constraints: Mapping | None = None,
                 bounds: Mapping | None = None, fixed: Mapping | None = None,
                 derived_bounds: Any = ()):
        self.derived_bounds = tuple(derived_bounds)
        scs = [s if isinstance(s, NetworkScenario) else NetworkScenario(f"case{i}", s)
               for i, s in enumerate(scenarios)]
        if not scs:
            raise NetworkError("scenarios: need at least one")
        names = [s.name for s in scs]
        if len(set(names)) != len(names):
            raise NetworkError(f"scenarios: names repeat ({', '.join(names)})")
        first = scs[0].network
        for s in scs:
            if not isinstance(s.network, Network):
                raise NetworkError(f"scenario {s.name!r}: expected a Network")
            if s.network.names != first.names:
                raise NetworkError(f"scenario {s.name!r}: its controllers "
                                   f"({', '.join(s.network.names)}) are not the first "
                                   f"scenario's ({', '.join(first.names)})")
        for s in scs:
            if s.operating_point is not None and not s.network.linear:
                try:  # its size and values, once (the linearisation is kept)
                    sampled_model(s.network, s.operating_point)
                except NetworkError as exc:
                    raise NetworkError(f"scenarios.{s.name}.{exc}") from None
        self.scenarios = tuple(scs)
        self.loops = first.names
        self.parameters = first.parameters
        self.weights = {}
        for key, w in dict(weights).items():
            _split(key, self.loops, _WEIGHTED, "weights")
            if not (isinstance(w, (int, float)) and math.isfinite(w) and w >= 0):
                raise NetworkError(f"weights.{key}: expected a finite weight >= 0 (got {w!r})")
            self.weights[key] = float(w)
        if not any(self.weights.values()):
            raise NetworkError("weights: give at least one positive weight (loop.metric: w)")
        bounded = []
        for key, spec in dict(constraints or {}).items():
            loop, name = _split(key, self.loops, CONSTRAINABLE, "constraints")
            if not isinstance(spec, Mapping) or set(spec) - {"min", "max"} or not spec:
                raise NetworkError(f"constraints.{key}: expected a mapping with min and/or max")
            try:
                bounded.append(LoopConstraint(loop, name, spec.get("min"), spec.get("max")))
            except ValueError as exc:
                raise NetworkError(str(exc).replace(f"constraints.{name}",
                                                    f"constraints.{key}")) from None
        self.constraints = tuple(bounded)
        margins = [f"constraints.{c.metric}" for c in self.constraints if c.frequency_domain] + [
            f"weights.{k}" for k, w in self.weights.items()
            if w and k.rpartition(".")[2] in _FREQUENCY]
        if margins and not any(self._analysable(s) for s in scs):
            raise NetworkError(f"{margins[0]}: margins need a linear plant or a scenario with an "
                               "operating point (a nonlinear plant is linearised there)")
        if margins:
            for s in scs:  # the loops margins are defined for, refused before any run
                require_time_invariant(s.network, margins[0])
        self.fixed = {}
        for key, v in dict(fixed or {}).items():
            if key not in self.parameters:
                raise NetworkError(f"fixed.{key}: unknown parameter; expected one of "
                                   f"{', '.join(self.parameters)}")
            self.fixed[key] = float(v)
        self.free = tuple(p for p in self.parameters if p not in self.fixed)
        self.tuned = self.free
        if not self.free:
            raise NetworkError("fixed: every parameter is fixed; nothing to tune")
        bounds = dict(bounds or {})
        for key in bounds:
            if key not in self.parameters:
                raise NetworkError(f"bounds.{key}: unknown parameter; expected one of "
                                   f"{', '.join(self.parameters)}")
        both = [p for p in bounds if p in self.fixed]
        if both:
            raise NetworkError(f"bounds.{both[0]}: the parameter is fixed (fixed.{both[0]}); "
                               "give it in one of them")
        missing = [p for p in self.free if p not in bounds]
        if missing:
            raise NetworkError(f"bounds.{missing[0]}: required (a network has no default "
                               f"bounds: give [low, high] for every tuned gain)")
        self.bounds = {}
        for p in self.free:
            try:
                lo, hi = (float(v) for v in bounds[p])
            except (TypeError, ValueError):
                raise NetworkError(f"bounds.{p}: expected [low, high] (got {bounds[p]!r})") \
                    from None
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise NetworkError(f"bounds.{p}: expected finite low < high (got "
                                   f"{bounds[p]!r})")
            if lo < 0:
                raise NetworkError(f"bounds.{p}: gains are >= 0 (got low {lo:g}); a loop of "
                                   f"the other sign is action: direct")
            self.bounds[p] = (lo, hi)
        self.lower = np.array([self.bounds[p][0] for p in self.free])
        self.upper = np.array([self.bounds[p][1] for p in self.free])

    # -- the engines' interface ----------------------------------------------
    @property
    def dimension(self) -> int:
        return len(self.free)

    def bound(self, name: str) -> tuple:
        return self.bounds[name]

    def clip(self, z):
        """Project free vectors onto the bounds (the shape kept)."""
        return np.clip(np.asarray(z, dtype=float), self.lower, self.upper)

    def free_vector(self, gains: Mapping) -> np.ndarray:
        return np.array([float(gains[p]) for p in self.free])

    def gains_dict(self, z) -> dict:
        z = np.ravel(np.asarray(z, dtype=float))
        values = dict(zip(self.free, (float(v) for v in z)))
        return {p: values.get(p, self.fixed.get(p)) for p in self.parameters}

    def full(self, z) -> np.ndarray:
        """Gain arrays ``(n, n_loops, 3)`` of free vectors ``z`` (the fixed ones filled in)."""
        z = np.atleast_2d(np.asarray(z, dtype=float))
        out = np.zeros((z.shape[0], len(self.parameters)))
        for i, p in enumerate(self.parameters):
            out[:, i] = z[:, self.free.index(p)] if p in self.free else self.fixed[p]
        return out.reshape(z.shape[0], len(self.loops), len(GAIN_NAMES))

    def path_point(self, z) -> tuple:
        """``(kp, ki, kd)`` of the first loop: the engines' path of the best point."""
        g = self.full(z)[0, 0]
        return float(g[0]), float(g[1]), float(g[2])

    def __call__(self, z) -> float:
        return float(self.evaluate(np.atleast_2d(z)).cost[0])

    # -- the cost -------------------------------------------------------------
    def _frequency_names(self):
        keys = {k for k, w in self.weights.items() if w and k.rpartition(".")[2] in _FREQUENCY}
        keys |= {c.metric for c in self.constraints if c.frequency_domain}
        return keys

    @staticmethod
    def _analysable(sc):
        """A scenario whose loops have a stability and margins: a linear plant, or a
        nonlinear one with an operating point."""
        return sc.network.linear or sc.operating_point is not None

    @staticmethod
    def _analysis_key(sc):
        """What a scenario's stability and margins depend on (not its signals): the
        scenarios that share it share them."""
        net = sc.network
        op = sc.operating_point
        key = (id(net.plant), net.h, net.plant_step, net.substeps, net.integrator,
               net.integral, net.derivative, net.controllers,
               None if op is None else (tuple(op.x), tuple(op.u)))
        try:
            hash(key)
        except TypeError:
            return id(sc)
        return key

    def _analysis(self, sc, gains, stable):
        """Stability, its excess and the frequency metrics of the rows ``stable``."""
        net = sc.network
        n = gains.shape[0]
        ok = np.ones(n, dtype=bool)
        excess = np.zeros(n)
        for j in range(n):
            st = stability(net, gains[j], operating_point=sc.operating_point)
            ok[j] = st.stable
            excess[j] = max(st.spectral_radius - 1.0, 0.0)
        wanted = {}
        m = {}
        for key in self._frequency_names():
            loop, _, name = key.rpartition(".")
            wanted.setdefault(loop, set()).add(name)
            m[key] = np.full(n, np.nan)
        if wanted:
            for j in np.flatnonzero(ok & stable):
                values = margin_values(net, gains[j], wanted, operating_point=sc.operating_point)
                for loop, names in wanted.items():
                    for name in names:
                        m[f"{loop}.{name}"][j] = values[loop][name]
        return ok, excess, m

    def _scenario(self, sc, gains, shared):
        """Metric arrays ``{"loop.metric": (n,)}``, stability and its excess; ``shared``
        holds the analyses of this batch by :meth:`_analysis_key`."""
        net = sc.network
        n = gains.shape[0]
        arrays = network_metrics(net, gains)
        m = {f"{loop}.{name}": arrays[loop][name] for loop in self.loops
             for name in METRIC_NAMES}
        stable = ~np.logical_or.reduce([arrays[loop]["diverged"] for loop in self.loops])
        excess = np.zeros(n)
        if self._analysable(sc):
            key = self._analysis_key(sc)
            if key not in shared:
                # margins of every row that may be stable: another scenario's runs differ
                shared[key] = self._analysis(sc, gains, np.ones(n, dtype=bool))
            ok, excess, freq = shared[key]
            stable = stable & ok
            m.update(freq)
        return m, stable, excess

    def evaluate(self, z, screen: bool = False) -> Evaluation:
        """Cost of a batch of free vectors ``z`` (shape ``(n, d)``); ``screen`` is accepted
        for the engines' interface (the margins are always refined)."""
        gains = self.full(self.clip(np.atleast_2d(z)))
        n = gains.shape[0]
        stable = np.ones(n, dtype=bool)
        violation = np.zeros(n)
        slack = np.full((n, len(self.constraints)), np.inf)
        costs: dict = {}
        metrics: dict = {}
        shared: dict = {}
        for sc in self.scenarios:
            m, ok, excess = self._scenario(sc, gains, shared)
            cost = np.zeros(n)
            for key, w in self.weights.items():
                if not w or key not in m:
                    continue  # a margin of a scenario without a linearisation
                value = m[key]
                if key.endswith(".settling_time"):
                    value = np.where(np.isnan(value), sc.network.horizon, value)
                cost = cost + w * value
            cost = np.where(ok, cost, UNSTABLE_PENALTY * (1.0 + excess))
            cost = np.where(np.isfinite(cost), cost, UNSTABLE_PENALTY)
            part = np.zeros(n)
            for i, c in enumerate(self.constraints):
                if c.frequency_domain and not self._analysable(sc):
                    continue  # a loop without a linearisation here: the others bound it
                values = m[c.metric]
                if c.name in ("settling_time", "rise_time"):
                    values = np.where(np.isnan(values), sc.network.horizon, values)
                part = part + c.violation(values)
                slack[:, i] = np.minimum(slack[:, i], c.slack(values))
            if self.constraints:
                part = np.where(ok, part, 1.0)
                slack = np.where(ok[:, None], slack, -1.0)
            violation = violation + part
            stable &= ok
            costs[sc.name] = cost
            metrics[sc.name] = m
        base = np.zeros(n)
        for sc in self.scenarios:
            base = base + sc.weight * costs[sc.name]
        total = base
        if self.constraints:
            priced = total + CONSTRAINT_PENALTY * np.minimum(violation, UNSTABLE_PENALTY)
            total = np.where(violation > 0, priced, total)
        return Evaluation(cost=total, scenario_costs=costs, stable=stable, metrics=metrics,
                          violation=violation, base_cost=base, slack=slack)

    # -- results --------------------------------------------------------------
    def metrics_of(self, gains: Mapping) -> dict:
        """``{"scenario/loop": Metrics}`` of one gain set ``{"loop.kp": ...}``."""
        out = {}
        for sc in self.scenarios:
            res = simulate_network(sc.network, {p: v for p, v in gains.items()})
            for loop, met in res.metrics.items():
                out[f"{sc.name}/{loop}"] = met
        return out

    def instability(self, z) -> str:
        """Why a point is unstable, in words (the engines' verdict)."""
        gains = self.full(self.clip(z))[0]
        for sc in self.scenarios:
            net = sc.network
            if net.linear or sc.operating_point is not None:
                st = stability(net, gains, operating_point=sc.operating_point)
                if not st.stable:
                    return (f"unstable in scenario {sc.name!r}: spectral radius "
                            f"{st.spectral_radius:.6g} ({st.label})")
        return "diverged in simulation"

    def describe(self) -> dict:
        return {"kind": "network", "loops": list(self.loops),
                "scenarios": [{"name": s.name, "weight": s.weight,
                               "linear": s.network.linear,
                               "operating_point": None if s.operating_point is None else
                               {"x": list(s.operating_point.x),
                                "u": list(s.operating_point.u)}}
                              for s in self.scenarios],
                "weights": dict(self.weights),
                "constraints": {c.metric: {"min": c.min, "max": c.max} for c in self.constraints},
                "bounds": {p: list(b) for p, b in self.bounds.items()}, "fixed": dict(self.fixed),
                "derived_bounds": [d.to_dict() for d in self.derived_bounds]}
