"""Tests of the CasADi engine: unrolled loop, gradients, stability constraints, tuning."""

import casadi as ca
import numpy as np
import pytest

from tuner.objective import Objective, Scenario, scenario
from tuner.settings import make_settings
from tuner.simulator import simulate_many
from tuner.engines.casadi_engine import CasadiEngine

PAPER = {"kp": 10.8, "ki": 17.7, "kd": 3.2}
PAPER_COST = 49.181341996695075

# settings whose symbolic loop must match the simulator and whose monodromy
# must match the eigenvalues; short horizons keep the tests fast
VARIANTS = [
    {},
    {"integral": "simpson"},
    {"integral": "trapezoid", "derivative": "backward2"},
    {"integral": "rectangle"},
    {"derivative_filter": 0.05},
    {"motor_tau": 0.1},
    {"dt_kin": 0.01, "r": 0.07},
]


def _objective(weights=None, horizon=5.0, **settings):
    sc = Scenario(name="s", settings=make_settings(horizon=horizon, **settings))
    return Objective([sc], weights=weights)


@pytest.mark.parametrize("overrides", VARIANTS + [
    {"reference_shape": "ramp", "disturbance": 0.5, "disturbance_start": 1.0},
    {"reference_shape": "sine", "derivative_on": "measurement"},
    {"noise_std": 0.002, "seed": 3},
])
def test_unrolled_loop_matches_simulator(overrides):
    # ISE and IAE need no smoothing, so the surrogate is the exact metric when the
    # symbolic loop reproduces the simulator step for step
    obj = _objective(weights={"ise": 1.0}, **overrides)
    model = CasadiEngine().model(obj)
    rng = np.random.default_rng(1)
    for _ in range(3):
        z = rng.uniform([5, 1, 0.5], [15, 10, 3])
        exact = simulate_many(*[[v] for v in z], settings=obj.scenarios[0].settings).metrics["ise"][0]
        assert float(model.cost(z)) == pytest.approx(exact, rel=1e-10)


@pytest.mark.parametrize("surrogate", ["itae", "band"])
def test_gradient_matches_central_differences(surrogate):
    obj = Objective(weights={"overshoot": 1.0, "settling_time": 1.0, "steady_state_error": 100.0,
                             "iae": 1.0, "effort": 0.01})
    model = CasadiEngine(surrogate=surrogate, softmax_sharpness=3.0).model(obj)
    z = ca.MX.sym("z", 3)
    grad = ca.Function("grad", [z], [ca.gradient(model.cost(z), z)])
    for point in ([10.8, 17.7, 3.2], [14.0, 6.0, 1.5]):
        point = np.array(point)
        g = np.asarray(grad(point)).ravel()
        fd = np.empty(3)
        for i in range(3):
            step = 1e-5 * max(1.0, abs(point[i]))
            hi, lo = point.copy(), point.copy()
            hi[i] += step
            lo[i] -= step
            fd[i] = (float(model.cost(hi)) - float(model.cost(lo))) / (2 * step)
        np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6 * np.abs(g).max())


@pytest.mark.parametrize("overrides", VARIANTS)
@pytest.mark.parametrize("margin", [0.0, 1e-2])
def test_jury_constraints_agree_with_eigenvalues(overrides, margin):
    obj = _objective(horizon=1.0, **overrides)
    model = CasadiEngine(margin=margin).model(obj)
    rng = np.random.default_rng(7)
    # two ranges, so that every variant sees both stable and unstable gains
    z = np.vstack([rng.uniform([0, 0, 0], [60, 80, 12], size=(200, 3)),
                   rng.uniform([0, 0, 0], [600, 800, 120], size=(200, 3))])
    agree = stable = 0
    for zi in z:
        radius = np.abs(np.linalg.eigvals(np.array(model.monodromy[0](zi)))).max()
        if abs(radius - (1 - margin)) < 1e-7:
            continue  # on the boundary either answer is right
        inside = np.asarray(model.stability(zi)).min() >= 0
        assert inside == (radius < 1 - margin), (zi, radius)
        agree += 1
        stable += inside
    assert agree > 350 and 20 < stable < agree - 20


def test_jury_drops_integral_mode_when_ki_fixed_zero():
    obj = Objective(fixed={"ki": 0.0})
    model = CasadiEngine(margin=0.0).model(obj)
    rng = np.random.default_rng(2)
    for zi in rng.uniform([0, 0], [40, 8], size=(200, 2)):
        mono = np.array(model.monodromy[0]([zi[0], 0.0, zi[1]]))
        assert mono.shape == (3, 3)
        radius = np.abs(np.linalg.eigvals(mono)).max()
        if abs(radius - 1) > 1e-7:
            assert (np.asarray(model.stability(zi)).min() >= 0) == (radius < 1)
    # a P controller at moderate gain is stable once the integral mode is excluded
    assert np.asarray(model.stability([10.0, 0.0])).min() > 0


def test_paper_boundary_near_kd_4_9():
    model = CasadiEngine(margin=0.0).model(Objective())
    assert np.asarray(model.stability([10.8, 17.7, 4.9])).min() > 0
    assert np.asarray(model.stability([10.8, 17.7, 5.1])).min() < 0


@pytest.fixture(scope="module")
def paper_result():
    return CasadiEngine(starts=2, seed=0).tune(Objective())


def test_paper_objective_beats_paper_gains(paper_result):
    obj = Objective()
    assert obj([10.8, 17.7, 3.2]) == pytest.approx(PAPER_COST, rel=1e-9)
    res = paper_result
    assert res.status == "ok" and res.engine == "casadi"
    assert res.stable
    assert res.cost <= PAPER_COST
    assert res.cost == pytest.approx(obj(obj.free_vector(res.gains)), rel=1e-12)
    assert "Solve_Succeeded" in res.message
    assert np.isfinite(res.extra["surrogate"])
    assert res.metrics["step"]["overshoot"] < 40.0


def test_same_seed_same_result(paper_result):
    again = CasadiEngine(starts=2, seed=0).tune(Objective())
    assert again.gains == paper_result.gains
    assert again.cost == paper_result.cost
    assert again.extra["runs"] == paper_result.extra["runs"]


def test_pi_structure_with_paper_start():
    obj = Objective(fixed={"kd": 0.0})
    res = CasadiEngine(starts=2, start=PAPER).tune(obj)
    assert res.status == "ok" and res.stable
    assert res.gains["kd"] == 0.0
    assert res.cost <= obj([10.8, 17.7])
    assert res.extra["runs"][0]["start"] == {"kp": 10.8, "ki": 17.7, "kd": 0.0}


def test_worst_case_aggregate_uses_epigraph():
    obj = Objective([scenario("step", horizon=10.0), scenario("ramp", horizon=10.0, reference_shape="ramp")],
                    aggregate="worst", fixed={"ki": 5.0})
    model = CasadiEngine().model(obj)
    assert model.n_aux == 1
    res = CasadiEngine(starts=1).tune(obj)
    assert res.status == "ok" and res.stable


def test_settings_and_validation():
    eng = CasadiEngine(starts=2, seed=4)
    assert eng.settings()["starts"] == 2 and eng.settings()["seed"] == 4
    with pytest.raises(TypeError):
        CasadiEngine(budget=10)
    for bad, name in (({"starts": 0}, "starts"), ({"margin": 1.0}, "margin"),
                      ({"softmax_sharpness": 0.0}, "softmax_sharpness"),
                      ({"surrogate": "iae"}, "surrogate"), ({"max_iter": 0}, "max_iter"),
                      ({"start": {"kx": 1.0}}, "start")):
        with pytest.raises(ValueError, match=name):
            CasadiEngine(**bad)


def test_unsupported_settings_are_listed():
    obj = _objective(w_max=20.0, accel_max=100.0)
    with pytest.raises(ValueError, match="w_max.*accel_max"):
        CasadiEngine().model(obj)
    with pytest.raises(ValueError, match="weights.rise_time"):
        CasadiEngine().model(Objective(weights={"rise_time": 1.0}))


def test_all_starts_failing_gives_failed_result():
    # every kd in [5.5, 6] is unstable at the paper's kp, ki: no feasible point
    obj = Objective(bounds={"kd": (5.5, 6.0)}, fixed={"kp": 10.8, "ki": 17.7})
    res = CasadiEngine(starts=2, max_iter=50).tune(obj)
    assert res.status == "failed"
    assert "IPOPT gave no usable point" in res.message
    assert all(run["cost"] is None for run in res.extra["runs"])

