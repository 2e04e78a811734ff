"""The classical engine: exact ultimate gain, rule formulas, fixed gains, verification."""

import numpy as np
import pytest

from tuner.engines.classical import ClassicalEngine, first_order_model, ultimate_gain
from tuner.objective import Objective
from tuner.settings import make_settings
from tuner.simulator import simulate, simulate_many

WIDE = {"kp": (0.0, 1e4), "ki": (0.0, 1e6), "kd": (0.0, 100.0)}


@pytest.mark.parametrize("overrides", [{}, {"dt_kin": 0.01}, {"motor_tau": 0.05}])
def test_ultimate_gain_brackets_long_p_only_simulation(overrides):
    s = make_settings(horizon=120.0, **overrides)
    ku, tu = ultimate_gain(s)
    batch = simulate_many([0.99 * ku, 1.01 * ku], [0.0, 0.0], [0.0, 0.0], settings=s, store=True)
    final_error = np.abs(batch.x[:, -1] - s.ref)
    assert not batch.diverged[0] and final_error[0] < 1e-9
    assert batch.diverged[1] or final_error[1] > 1e3
    assert tu == pytest.approx(2 * s.h, rel=1e-12)  # critical eigenvalue -1: period two steps


def test_ultimate_gain_closed_forms():
    s = make_settings()
    assert ultimate_gain(s)[0] == pytest.approx(2.0 / (s.r * s.dt_kin), rel=1e-12)
    lag = make_settings(motor_tau=0.05)
    beta = -np.expm1(-lag.dt_kin / lag.motor_tau)
    # (1 - q)(1 - (1 - beta) q) + kp g beta q = 0 at q = -1
    expected = 2.0 * (2.0 - beta) / (lag.r * lag.dt_kin * beta)
    assert ultimate_gain(lag)[0] == pytest.approx(expected, rel=1e-12)


def test_oscillation_above_ku_alternates_sign():
    s = make_settings(horizon=2.0)
    ku, _ = ultimate_gain(s)
    e = simulate(1.01 * ku, 0.0, 0.0, settings=s).e[50:]
    assert np.all(np.sign(e[1:]) == -np.sign(e[:-1]))


def test_rule_formulas_inside_wide_bounds():
    objective = Objective(bounds=WIDE)
    engine = ClassicalEngine()
    s = objective.scenarios[0].settings
    k_prime, theta = s.r * s.dt_kin / s.h, s.h
    simc, _ = engine.rule_gains(objective, "simc")
    assert simc["kp"] == pytest.approx(1 / (k_prime * 2 * theta))
    assert simc["ki"] == pytest.approx(simc["kp"] / (8 * theta))
    assert simc["kd"] == 0.0
    ku, tu = ultimate_gain(s)
    zn, _ = engine.rule_gains(objective, "zn-pid")
    assert zn == pytest.approx({"kp": 0.6 * ku, "ki": 0.6 * ku / (tu / 2), "kd": 0.6 * ku * tu / 8})
    zn_pi, _ = engine.rule_gains(objective, "zn-pi")
    assert zn_pi == pytest.approx({"kp": 0.45 * ku, "ki": 0.45 * ku * 1.2 / tu, "kd": 0.0})


def test_simc_auto_respects_bounds():
    objective = Objective()
    gains, info = ClassicalEngine(tau_c="auto").rule_gains(objective, "simc")
    assert gains["kp"] <= objective.bounds["kp"][1] * (1 + 1e-12)
    assert gains["ki"] <= objective.bounds["ki"][1] * (1 + 1e-12)
    assert info["tau_c"] >= info["theta"]


def test_best_picks_lowest_cost_and_is_resimulated():
    objective = Objective()
    result = ClassicalEngine(rule="best").tune(objective)
    costs = [c["cost"] for c in result.extra["candidates"]]
    assert result.cost == pytest.approx(min(costs), rel=1e-12)
    assert result.evaluations == len(costs)
    g = result.gains
    sim = simulate(g["kp"], g["ki"], g["kd"], settings=objective.scenarios[0].settings)
    assert result.metrics["step"] == sim.metrics.to_dict()
    # a rule is rarely the optimum of the objective, and the verdict says so
    assert result.status in ("ok", "suboptimal") and result.stable


def test_fixed_gains_select_variants():
    engine = ClassicalEngine(rule="zn-pid")
    pi = engine.tune(Objective(bounds=WIDE, fixed={"kd": 0.0}))
    assert pi.gains["kd"] == 0.0 and pi.extra["info"]["variant"] == "pi"
    p_only = engine.tune(Objective(bounds=WIDE, fixed={"ki": 0.0, "kd": 0.0}))
    assert p_only.gains["kp"] == pytest.approx(0.5 * ultimate_gain(make_settings())[0])
    fixed_kp = ClassicalEngine(rule="simc").tune(Objective(bounds=WIDE, fixed={"kp": 10.0}))
    assert fixed_kp.gains["kp"] == 10.0
    assert fixed_kp.gains["ki"] == pytest.approx(10.0 / (8 * 0.01))


def test_deterministic_with_same_seed():
    a = ClassicalEngine(seed=5).tune(Objective())
    b = ClassicalEngine(seed=5).tune(Objective())
    assert a.gains == b.gains and a.cost == b.cost


def test_settings_validation():
    with pytest.raises(TypeError):
        ClassicalEngine(budget=1)
    with pytest.raises(ValueError, match="rule"):
        ClassicalEngine(rule="cohen-coon")
    with pytest.raises(ValueError, match="tau_c"):
        ClassicalEngine(tau_c=-1.0)
    with pytest.raises(ValueError, match="theta"):
        ClassicalEngine(theta=0.0)
    assert ClassicalEngine().settings()["rule"] == "best"


# (plant mapping, delay, lags sorted, RHP-zero time constants, integrating): the half
# rule's inputs written out by hand; repeated real poles given as transfer functions come
# out of the root finder as slightly complex pairs and must still count as real lags
_HALF_RULE = [
    ({"tf": {"num": [1.0], "den": [1.0, 3.0, 3.0, 1.0]}}, 0.0, [1.0, 1.0, 1.0], [], False),
    ({"tf": {"num": [1.0], "den": [1.0, 4.0, 6.0, 4.0, 1.0]}}, 0.0, [1.0] * 4, [], False),
    ({"zpk": {"poles": [-1.0, -1.0, -1.0], "gain": 1.0}}, 0.0, [1.0, 1.0, 1.0], [], False),
    ({"tf": {"num": [-0.5, 1.0], "den": [1.0, 3.0, 3.0, 1.0]}}, 0.0, [1.0, 1.0, 1.0], [0.5], False),
    ({"tf": {"num": [1.0], "den": [1.0, 3.0, 3.0, 1.0, 0.0]}}, 0.0, [1.0, 1.0, 1.0], [], True),
    ({"tf": {"num": [2.0], "den": [10.0, 1.0]}, "delay": 1.0}, 1.0, [10.0], [], False),
]


@pytest.mark.parametrize("plant, delay, lags, rhp, integrating", _HALF_RULE)
@pytest.mark.parametrize("order", [1, 2])
def test_half_rule_model_of_lag_plants(plant, delay, lags, rhp, integrating, order):
    h = 0.1
    s = make_settings(plant=plant, h=h, dt_kin=h, integral="trapezoid")
    model = first_order_model(s, order)
    assert model is not None and model.integrating is integrating
    kept = ([np.inf] if integrating else []) + lags
    keep = min(order, len(kept))
    main = kept[:keep] + [0.0] * (2 - keep)
    rest = kept[keep:]
    theta = delay + sum(rhp) + h
    if rest:
        main[keep - 1] += rest[0] / 2
        theta += rest[0] / 2 + sum(rest[1:])
    assert model.theta == pytest.approx(theta, rel=1e-9)
    assert model.tau1 == pytest.approx(main[0], rel=1e-9)
    assert model.tau2 == pytest.approx(main[1], rel=1e-9, abs=1e-12)
    gain = 2.0 if "delay" in plant else 1.0
    assert model.k == pytest.approx(gain, rel=1e-9)


def test_half_rule_refuses_a_lightly_damped_pair():
    s = make_settings(plant={"tf": {"num": [9.0], "den": [1.0, 1.6, 9.6, 9.0]}}, h=0.05,
                      dt_kin=0.05, integral="trapezoid")
    assert first_order_model(s, 1) is None
