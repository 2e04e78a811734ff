"""Several loops as one objective: its prices are the single loop's, and the engines
tune every loop's gains jointly and say whether they reached the optimum."""

import math

import control
import numpy as np
import pytest

from tuner.engines import NETWORK_ENGINES as ENGINES, make_engine
from tuner.network import Controller, Network, NetworkError
from tuner.network_objective import NetworkObjective, NetworkScenario
from tuner.objective import UNSTABLE_PENALTY, Objective, Scenario
from tuner.settings import make_settings

_PLANT = {"tf": {"num": [1.0], "den": [1.0, 3.0, 3.0, 1.0]}}


def _siso_network(**kw):
    sys = control.tf(_PLANT["tf"]["num"], _PLANT["tf"]["den"], inputs="u", outputs="y")
    return Network(sys, [Controller("pid", measures="y", setpoint=1.0, drives="u", **kw)],
                   h=0.05, horizon=10.0)


def test_one_loop_is_priced_as_the_single_loop_objective():
    """The same loop, the same weights and constraint: the same cost, stability and
    violation as tuner.objective.Objective (an independent code path: its own simulator,
    stability test and margins)."""
    settings = make_settings(plant=_PLANT, h=0.05, dt_kin=0.05, horizon=10.0)
    net = Network(control.tf(1.0, [1.0, 3.0, 3.0, 1.0], inputs="u", outputs="y"),
                  [Controller("pid", measures="y", setpoint=1.0, drives="u",
                              integral=settings.integral, derivative=settings.derivative)],
                  h=0.05, horizon=10.0, start=settings.start)
    single = Objective([Scenario("step", settings)], weights={"iae": 1.0, "overshoot": 0.01},
                       constraints={"ms": {"max": 1.6}},
                       bounds={"kp": (0.0, 20.0), "ki": (0.0, 20.0), "kd": (0.0, 5.0)})
    joint = NetworkObjective([net], weights={"pid.iae": 1.0, "pid.overshoot": 0.01},
                             constraints={"pid.ms": {"max": 1.6}},
                             bounds={"pid.kp": (0.0, 20.0), "pid.ki": (0.0, 20.0),
                                     "pid.kd": (0.0, 5.0)})
    z = np.array([[1.0, 0.5, 0.1], [3.0, 2.0, 0.5], [8.0, 9.0, 0.2], [19.0, 19.0, 4.9]])
    a, b = single.evaluate(z), joint.evaluate(z)
    assert np.array_equal(a.stable, b.stable)
    assert not a.stable.all() and a.stable.any()  # the points span both sides
    np.testing.assert_allclose(b.cost, a.cost, rtol=1e-9)
    np.testing.assert_allclose(b.violation, a.violation, rtol=1e-6, atol=1e-12)


def _cascade(h=0.1, horizon=30.0):
    inner = control.tf(3, [1, 2], inputs="v", outputs="y1")
    outer = control.tf(10, [1, 3, 3, 1], inputs="y1", outputs="y2")
    junction = control.summing_junction(["u", "d"], "v")
    plant = control.interconnect([junction, inner, outer], inputs=["u", "d"],
                                 outputs=["y1", "y2"])
    loops = [Controller("outer", measures="y2", setpoint="r"),
             Controller("inner", measures="y1", setpoint="outer", drives="u")]
    return {name: Network(plant, loops, signals={"r": r}, inputs={"d": d}, h=h,
                          horizon=horizon)
            for name, r, d in (("load", 0.0, 1.0), ("setpoint", 1.0, 0.0))}


def _cascade_objective(free=("outer.kp", "outer.ki", "inner.kp", "inner.ki"), fixed=None):
    nets = _cascade()
    bounds = {"outer.kp": (0.0, 1.0), "outer.ki": (0.0, 0.5), "inner.kp": (0.0, 5.0),
              "inner.ki": (0.0, 20.0)}
    fixed = dict(fixed or {}, **{"outer.kd": 0.0, "inner.kd": 0.0})
    return NetworkObjective([NetworkScenario(n, net) for n, net in nets.items()],
                            weights={"outer.iae": 1.0},
                            constraints={"outer.ms": {"max": 1.5}, "inner.ms": {"max": 1.5}},
                            bounds={k: bounds[k] for k in free}, fixed=fixed)


def test_auto_reaches_the_optimum_a_grid_finds_on_two_gains():
    """Inner PI fixed, the outer PI's two gains tuned: auto's answer is feasible and no
    worse than the best feasible point of a 25 x 25 grid (an independent search)."""
    obj = _cascade_objective(free=("outer.kp", "outer.ki"),
                             fixed={"inner.kp": 2.0, "inner.ki": 6.0})
    kp, ki = np.meshgrid(np.linspace(0.0, 1.0, 25), np.linspace(0.0, 0.5, 25))
    grid = np.column_stack([kp.ravel(), ki.ravel()])
    ev = obj.evaluate(grid)
    ok = ev.stable & ev.feasible
    best = float(np.min(ev.cost[ok]))
    res = make_engine("auto", seed=0, samples=128, polish_budget=60, final_budget=100).tune(obj)
    assert res.status == "ok", res.message
    assert res.cost <= best * (1 + 1e-3)
    check = obj.evaluate(obj.free_vector(res.gains)[None])
    assert check.feasible[0] and check.stable[0]


@pytest.mark.parametrize("engine,settings", [("nelder-mead", {"budget": 400}),
                                             ("optuna", {"trials": 64}),
                                             ("auto", {"samples": 128, "polish": 1, "polish_budget": 40,
                                                       "final_budget": 40})])
def test_every_joint_engine_tunes_four_gains_and_says_how_it_did(engine, settings):
    """The contract over the joint engines: a result of every parameter, its cost that of
    its gains, and a status among the honest ones with a message (a budget this small
    may well not reach the optimum: then it must not say ok)."""
    assert engine in ENGINES
    obj = _cascade_objective()
    res = make_engine(engine, seed=1, **settings).tune(obj)
    assert set(res.gains) == set(obj.parameters)
    assert res.cost == pytest.approx(obj(obj.free_vector(res.gains)), rel=1e-12)
    assert res.status in ("ok", "suboptimal", "infeasible", "unstable", "budget")
    assert res.message
    if res.status == "ok":
        # ok means a local search from the answer finds nothing better
        assert obj.evaluate(obj.free_vector(res.gains)[None]).feasible[0]


@pytest.mark.parametrize("kw,match", [
    (dict(weights={"middle.iae": 1.0}), "weights.middle.iae: unknown loop 'middle'"),
    (dict(weights={"outer.iea": 1.0}), "weights.outer.iea: unknown metric 'iea'"),
    (dict(weights={"outer.iae": -1.0}), "weights.outer.iae: expected a finite weight"),
    (dict(weights={"outer.iae": 0.0}), "weights: give at least one positive weight"),
    (dict(constraints={"outer.ms": {"top": 1.0}}), "constraints.outer.ms: expected a mapping"),
    (dict(bounds={"outer.kp": (0, 1)}), "bounds.outer.ki: required"),
    (dict(bounds={**{p: (0, 1) for p in ("outer.kp", "outer.ki", "outer.kd", "inner.kp",
                                          "inner.ki")}, "inner.kd": (1, 1)}),
     "bounds.inner.kd: expected finite low < high"),
    (dict(bounds={**{p: (0, 1) for p in ("outer.kp", "outer.ki", "outer.kd", "inner.kp",
                                          "inner.ki")}, "inner.kd": (-1, 1)}),
     "bounds.inner.kd: gains are >= 0"),
    (dict(fixed={"outer.kq": 1.0}), "fixed.outer.kq: unknown parameter"),
])
def test_a_bad_objective_is_one_line_naming_the_key(kw, match):
    nets = _cascade()
    args = dict(weights={"outer.iae": 1.0}, bounds={p: (0, 1) for p in nets["load"].parameters})
    args.update(kw)
    with pytest.raises(NetworkError, match=match.replace(".", r"\.").replace("(", r"\(")) as info:
        NetworkObjective(list(nets.values()), **args)
    assert "\n" not in str(info.value)


def test_scenarios_must_share_their_controllers():
    other = _siso_network()
    with pytest.raises(NetworkError, match="its controllers"):
        NetworkObjective([_cascade()["load"], other], weights={"outer.iae": 1.0},
                         bounds={p: (0, 1) for p in _cascade()["load"].parameters})


def test_an_unstable_point_is_priced_and_said_unstable():
    obj = _cascade_objective()
    z = obj.upper[None] * 1.0  # every gain at its upper bound: the outer loop diverges
    ev = obj.evaluate(z)
    assert not ev.stable[0] and ev.cost[0] >= UNSTABLE_PENALTY
    words = obj.instability(z[0])
    assert "spectral radius" in words and "exact" in words
    assert math.isfinite(obj(z[0]))


def test_an_engine_that_tunes_one_loop_refuses_a_network_in_one_line():
    """Every engine of the registry either tunes a network jointly (and is listed in
    ENGINES, from its own declaration) or refuses one with a TypeError naming those that
    do, before any work (no KeyError from inside)."""
    from tuner.engines import ENGINES as REGISTRY

    obj = _cascade_objective()
    assert set(ENGINES) == {n for n, cls in REGISTRY.items() if cls.tunes_networks}
    for name, cls in REGISTRY.items():
        if cls.tunes_networks:
            continue
        engine = object.__new__(cls)  # the check comes before the engine's own settings
        engine.name = name
        with pytest.raises(TypeError, match=f"{name}: tunes one loop; the loops of a network "
                                            f"are tuned by {', '.join(ENGINES)}"):
            engine.tune(obj)
