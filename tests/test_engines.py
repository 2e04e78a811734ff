"""One contract, every engine, the same reference problem."""

import numpy as np
import pytest

from tuner import simulate
from tuner.engines import ENGINES, make_engine
from tuner.engines._base import CHECK_TOL
from tuner.objective import Objective, scenario
from tuner.result import TuneResult

PAPER = {"kp": 10.8, "ki": 17.7, "kd": 3.2}


def _vrft_data():
    """An open-loop log of the paper's robot in its loop's timing (x moves r*dt_kin*w per
    sample) and the closed loop a trapezoid PID with the paper's gains makes of it."""
    import control

    from tuner.logs import log_from_arrays

    h, g = 0.01, 0.05 * 0.02
    w = np.repeat(np.random.default_rng(0).choice([-1.0, 1.0], 60), 25)
    w[:5] = 0.0
    x = np.concatenate([[0.0], np.cumsum(g * w[:-1])])
    z = control.tf([1, 0], [1], h)
    pid = PAPER["kp"] + PAPER["ki"] * h / 2 * (z + 1) / (z - 1) + PAPER["kd"] * (z - 1) / (h * z)
    model = control.feedback(pid * control.tf([g], [1, -1], h), 1)
    return {"log": log_from_arrays(h * np.arange(w.size), w, x), "reference_model": model}


# small budgets: the contract, not the optimum, is under test here
SMALL = {
    "nelder-mead": {"budget": 120, "restarts": 2},
    "optuna": {"trials": 48, "batch": 16},
    "casadi": {"starts": 1, "max_iter": 30},
    "cvxpy": {"max_iter": 8},
    "classical": {},
    "vrft": _vrft_data(),
    "auto": {"samples": 64, "polish": 1, "polish_budget": 20, "final_budget": 20},
}


def _objective(**kw):
    # the paper's step on a 15 s horizon keeps the contract suite quick
    return Objective([scenario("step", horizon=15.0)], **kw)


@pytest.fixture(scope="module", params=sorted(ENGINES))
def engine_name(request):
    return request.param


def _tune(name, objective, seed=0):
    return make_engine(name, seed=seed, start=PAPER, **SMALL.get(name, {})).tune(objective)


def _verdict_is_honest(res, objective):
    """``ok`` only where the local check from the answer found nothing better by more
    than its tolerance; ``suboptimal`` with that better point, re-evaluated here."""
    assert res.status in ("ok", "suboptimal"), res.message
    check = res.extra["check"]
    better = objective(objective.free_vector(check["gains"]))
    assert better == pytest.approx(check["cost"], rel=1e-12)
    if res.status == "suboptimal":
        assert better < res.cost * (1 - CHECK_TOL) and "not a local optimum" in res.message
    else:
        assert better >= res.cost * (1 - CHECK_TOL)


def test_contract(engine_name):
    objective = _objective()
    res = _tune(engine_name, objective)
    assert isinstance(res, TuneResult) and res.engine == engine_name
    _verdict_is_honest(res, objective)
    g = res.gains
    for k in ("kp", "ki", "kd"):
        lo, hi = objective.bounds[k]
        assert lo <= g[k] <= hi
    # the reported cost and metrics are a re-simulation of the reported gains
    assert res.cost == pytest.approx(objective([g["kp"], g["ki"], g["kd"]]), rel=1e-12)
    sim = simulate(g["kp"], g["ki"], g["kd"], horizon=15.0).metrics.to_dict()
    assert res.metrics["step"] == sim
    assert res.stable
    assert res.evaluations > 0 and res.wall_time_s > 0
    costs = [c for _, c in res.trace]
    assert all(a >= b for a, b in zip(costs, costs[1:]))
    assert res.seed == 0 and isinstance(res.settings, dict)
    assert res.to_dict()["gains"] == g


def test_no_worse_than_start(engine_name):
    if engine_name in ("cvxpy", "classical", "vrft"):
        pytest.skip("design rules do not start from the reference gains")
    objective = _objective()
    res = _tune(engine_name, objective)
    assert res.cost <= objective([PAPER["kp"], PAPER["ki"], PAPER["kd"]]) + 1e-9


def test_same_seed_same_gains(engine_name):
    a = _tune(engine_name, _objective(), seed=3)
    b = _tune(engine_name, _objective(), seed=3)
    assert a.gains == b.gains and a.cost == b.cost


def test_fixed_gains_are_respected(engine_name):
    objective = _objective(fixed={"kd": 0.0})
    res = _tune(engine_name, objective)
    assert res.gains["kd"] == 0.0
    _verdict_is_honest(res, objective)


def test_unknown_setting_raises(engine_name):
    with pytest.raises(TypeError):
        make_engine(engine_name, no_such_setting=1)


def test_settings_are_declared_once_and_the_config_entry_follows(engine_name):
    from tuner.config import ENGINE_ENTRIES

    cls = ENGINES[engine_name]
    assert cls.name == engine_name
    fields = cls.Settings.model_fields
    assert {"seed", "start"} <= set(fields)
    for key, f in fields.items():
        assert f.description, f"{engine_name}.{key}: no description"
    entry = ENGINE_ENTRIES[engine_name].model_fields
    assert set(entry) == (set(fields) - set(cls.runtime)) | {"name", "label"}
    for key in set(entry) - {"name", "label", "seed"}:
        # the config's default is the engine's own, unless the engine says otherwise
        want = cls.config_defaults.get(key, fields[key].default)
        assert entry[key].default == want, key


@pytest.mark.parametrize("bad", [{"seed": -1}, {"seed": True}, {"seed": 1.5}, {"seed": "0"}])
def test_a_bad_seed_is_refused_naming_it(engine_name, bad):
    with pytest.raises((TypeError, ValueError), match="^seed: "):
        make_engine(engine_name, **SMALL.get(engine_name, {}), **bad)


def test_settings_of_the_wrong_type_are_refused_not_coerced():
    for name, bad in [("nelder-mead", {"budget": True}), ("nelder-mead", {"budget": 2.5}),
                      ("optuna", {"trials": "10"}), ("cvxpy", {"n_freq": 9}),
                      ("casadi", {"max_iter": 0})]:
        key = next(iter(bad))
        with pytest.raises((TypeError, ValueError), match=f"^{key}: "):
            make_engine(name, **bad)


def test_unknown_engine():
    with pytest.raises(ValueError, match="unknown engine"):
        make_engine("simulated-annealing")


def test_objective_failure_is_priced_not_nan():
    objective = _objective()
    ev = objective.evaluate(np.array([[10.8, 17.7, 5.9], [30, 40, 6], [0.0, 0.0, 0.0]]))
    assert np.all(np.isfinite(ev.cost))
    assert not ev.stable[0] and not ev.stable[1]
    assert ev.cost[0] >= 1e4 and ev.cost[1] >= 1e4


def test_optuna_multi_objective_pareto_front(tmp_path):
    objective = _objective()
    res = make_engine("optuna", sampler="nsga2", multi_objective=True, trials=48, batch=16,
                      seed=0, start=PAPER).tune(objective)
    front = res.extra["pareto"]
    assert res.extra["pareto_metrics"] == ["overshoot", "settling_time"]
    assert len(front) >= 1
    values = np.array([p["values"] for p in front])
    # no point of the front dominates another
    for i in range(len(values)):
        others = np.delete(values, i, axis=0)
        assert not np.any(np.all(others <= values[i], axis=1) & np.any(others < values[i], axis=1))
    assert res.cost == pytest.approx(min(p["cost"] for p in front))
    from tuner.plots import plot_pareto

    fig = plot_pareto([res], tmp_path / "pareto.png")
    assert (tmp_path / "pareto.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == [
        f"optuna ({len(front)} points)"]


def test_optuna_gp_sampler_needs_the_gp_extra():
    try:
        import torch  # noqa: F401
    except ImportError:
        with pytest.raises(ValueError, match=r"tuner\[gp\]"):
            make_engine("optuna", sampler="gp", trials=4).tune(_objective())
        return
    res = make_engine("optuna", sampler="gp", trials=12, batch=4, seed=0, start=PAPER).tune(_objective())
    assert res.status == "ok" and res.evaluations == 12


def test_optuna_without_a_feasible_trial_reports_the_lowest_priced_cost():
    # max|S| >= 1 for this loop (Bode's sensitivity integral), so no trial is feasible;
    # optuna's best_trial then raises, and the engine must still report a point
    objective = Objective([scenario("step", horizon=5.0, integral="trapezoid", dt_kin=0.01)],
                          constraints={"ms": {"max": 1.0}})
    res = make_engine("optuna", trials=16, batch=8, seed=0, start=PAPER).tune(objective)
    assert res.status == "infeasible" and not res.feasible
    assert res.extra["feasible_trials"] == 0
    assert res.metrics["step"]["ms"] > 1.0
    assert res.cost == pytest.approx(min(c for _, c in res.trace), rel=1e-12)


@pytest.mark.parametrize("name,settings", [
    ("casadi", dict(starts=1, max_iter=60, start={"kp": 0.2, "ki": 0.05})),
    ("cvxpy", dict(ms=2.0, sweep=[], n_freq=400)),
])
def test_ms_bound_holds_exactly_not_only_on_the_frequency_grid(name, settings):
    """The engines that impose an Ms bound natively do so on a frequency grid; the exact
    peak between its points must hold it too. 1/(s+1)^3, PI, Ms <= 1.4 (the plants
    study's lag3): the first answer of each was 5e-6 (casadi) and 1.6e-4 (cvxpy) above,
    so each designs again with the bound tightened."""
    import control

    s = dict(plant=control.tf([1.0], [1.0, 3.0, 3.0, 1.0]), h=0.1, dt_kin=0.1, horizon=50.0,
             integral="trapezoid", derivative="backward2", ref=0.0, disturbance=1.0)
    objective = Objective([scenario("load", **s)], weights={"iae": 1.0},
                          bounds={"kp": (0.0, 8.0), "ki": (0.0, 10.0), "kd": (0.0, 10.0)},
                          fixed={"kd": 0.0}, constraints={"ms": {"max": 1.4}})
    res = make_engine(name, seed=0, **settings).tune(objective)
    assert res.status == "ok" and res.feasible
    assert res.metrics["load"]["ms"] <= 1.4 * (1 + 1e-6)


# -- the verdict of finish(): an answer is "ok" only when it has earned it -------------

class _Fixed:
    """An engine that answers ``z`` whatever the objective (to test the verdict)."""

    def __init__(self, z):
        self.z = np.asarray(z, dtype=float)

    def tune(self, objective):
        from tuner.engines._base import Tracker, finish

        tracker = Tracker(objective)
        tracker.evaluate(self.z[None, :])
        return finish(tracker, "fixed", {}, 0, z=self.z)


def test_an_unstable_answer_is_never_ok():
    # issue 21's case: bounds (0, 50)^2 x (0, 10), no start; any unstable answer
    objective = _objective(bounds={"kp": (0, 50), "ki": (0, 50), "kd": (0, 10)})
    res = _Fixed([10.8, 17.7, 6.0]).tune(objective)
    assert not res.stable and res.status == "unstable"
    assert "spectral radius" in res.message and res.cost >= 1e4
    res = make_engine("nelder-mead", budget=200, seed=0).tune(objective)
    assert res.status != "ok" or res.stable


def _pi_load(top):
    """PI for a load step on 1/(s+1)^2 under Ms <= 1.4, gains in [0, top]."""
    load = scenario("load", plant={"tf": {"num": [1.0], "den": [1.0, 2.0, 1.0]}}, h=0.1,
                    dt_kin=0.1, horizon=30.0, ref=0.0, disturbance=1.0, integral="trapezoid")
    return Objective([load], weights={"iae": 1.0}, fixed={"kd": 0.0},
                     bounds={"kp": (0, top), "ki": (0, top)}, constraints={"ms": {"max": 1.4}})


def test_an_infeasible_answer_is_never_ok():
    res = _Fixed([5.0, 5.0]).tune(_pi_load(10))
    assert res.stable and not res.feasible and res.status == "infeasible"
    assert "ms" in res.message and "against max 1.4" in res.message


def test_a_point_on_a_bound_face_is_called_so():
    # a PI answer with ki = 0 on its lower bound: the check leaves the face
    res = _Fixed([0.5, 0.0]).tune(_pi_load(5))
    assert res.status == "suboptimal" and "on the ki = 0 face" in res.message
    assert res.extra["check"]["gains"]["ki"] > 0


def test_auto_spreads_half_its_batch_over_the_decades_below_each_bound():
    """The global batch of ``auto``: the first half uniform over the box; the second
    log-uniform over ``[hi 10^-decades, hi]`` where a range starts at (or near) 0, and
    uniform elsewhere. Checked on counts of the points (a Sobol batch balances them)."""
    from scipy.stats import qmc

    from tuner.engines.auto import _spread

    lo, hi = np.array([0.0, 2.0, -1.0]), np.array([100.0, 4.0, 1.0])
    u = qmc.Sobol(3, scramble=True, seed=0).random(1024)
    z = _spread(u, lo, hi, 3.0)
    np.testing.assert_array_equal(z[:512], lo + u[:512] * (hi - lo))
    logs = z[512:, 0]
    assert logs.min() >= 0.1 and logs.max() <= 100.0
    # log-uniform: each decade holds a third of the points
    for a in (0.1, 1.0, 10.0):
        assert abs(np.mean((logs >= a) & (logs < 10 * a)) - 1 / 3) < 0.01
    # ranges that do not start near 0 stay uniform in the second half too
    np.testing.assert_array_equal(z[512:, 1:], lo[1:] + u[512:, 1:] * (hi - lo)[1:])
    np.testing.assert_array_equal(_spread(u, lo, hi, 0.0), lo + u * (hi - lo))
