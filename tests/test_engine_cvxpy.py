"""The cvxpy engine: frequency response, constraints on the grid, verification, determinism."""

import numpy as np
import pytest

import control
from tuner.frequency import frequency_grid, frequency_model
from tuner.engines.cvxpy_engine import CvxpyEngine
from tuner.objective import Objective
from tuner.settings import make_settings
from tuner.simulator import simulate

WIDE = {"kp": (0.0, 1e4), "ki": (0.0, 1e6), "kd": (0.0, 100.0)}


@pytest.fixture(scope="module")
def wide():
    """A design whose Ms bound is active (the default bounds pin ki at 40 first)."""
    objective = Objective(bounds=WIDE)
    return objective, CvxpyEngine(ms=1.4, sweep=(1.2, 2.0)).tune(objective)


def _loop_response(model, gains, omega):
    p, b = model.response(omega)
    return p * (b.T @ np.asarray(gains))


def test_frequency_response_matches_python_control():
    s = make_settings()  # paper mode: Simpson is designed as trapezoid
    h, g = s.h, s.r * s.dt_kin
    kp, ki, kd = 10.8, 17.7, 3.2
    plant = control.tf([g], [1, -1], dt=h)
    integral = control.tf([h / 2, h / 2], [1, -1], dt=h)
    derivative = control.tf([3, -4, 1], [2 * h, 0, 0], dt=h)
    loop = plant * (kp + ki * integral + kd * derivative)
    omega = frequency_grid(h, 50)
    expected = np.squeeze(control.frequency_response(loop, omega).complex)
    got = _loop_response(frequency_model(s, approximate=True), (kp, ki, kd), omega)
    # python-control evaluates polynomials in z, which loses digits near z = 1 (checked
    # against 40-digit arithmetic, the factored form here is the accurate one)
    np.testing.assert_allclose(got, expected, rtol=1e-7)


def test_frequency_response_with_filter_and_lag_matches_python_control():
    s = make_settings(integral="rectangle", derivative="backward2", derivative_filter=0.05,
                      motor_tau=0.03)
    h, g = s.h, s.r * s.dt_kin
    beta = -np.expm1(-s.dt_kin / s.motor_tau)
    alpha = h / (s.derivative_filter + h)
    plant = control.tf([g * beta, 0], [1, -1]) * control.tf([1], [1, -(1 - beta)])
    plant = control.tf(plant.num, plant.den, dt=h)
    integral = control.tf([h], [1, -1], dt=h)
    derivative = control.tf([alpha, -alpha], [h, -h * (1 - alpha)], dt=h)
    loop = plant * (3.0 + 2.0 * integral + 0.5 * derivative)
    omega = frequency_grid(h, 40)
    expected = np.squeeze(control.frequency_response(loop, omega).complex)
    np.testing.assert_allclose(_loop_response(frequency_model(s, approximate=True), (3.0, 2.0, 0.5), omega), expected,
                               rtol=1e-7)


def test_sensitivity_matches_dft_of_simulated_rectangle_loop():
    # rectangle PI has no start-up rows, so the simulator is exactly the LTI loop
    s = make_settings(integral="rectangle", horizon=60.0)
    kp, ki = 20.0, 40.0
    e = simulate(kp, ki, 0.0, settings=s).e
    impulse = np.diff(np.concatenate(([0.0], e)))  # step -> impulse response of S
    omega = frequency_grid(s.h, 30)
    dft = np.array([np.sum(impulse * np.exp(-1j * w * s.h * np.arange(impulse.size))) for w in omega])
    sens = 1.0 / (1.0 + _loop_response(frequency_model(s, approximate=True), (kp, ki, 0.0), omega))
    np.testing.assert_allclose(dft, sens, rtol=1e-8, atol=1e-10)


def test_sensitivity_matches_dft_of_lti_trapezoid_loop():
    # an independent transcription of the time-invariant trapezoid/backward3 loop
    s = make_settings(integral="trapezoid")
    h, g, (kp, ki, kd) = s.h, s.r * s.dt_kin, (10.8, 17.7, 3.2)
    n = 60000
    e, x, integ = np.zeros(n), 0.0, 0.0
    for m in range(n):
        e[m] = 1.0 - x
        e1 = e[m - 1] if m >= 1 else 0.0
        e2 = e[m - 2] if m >= 2 else 0.0
        integ += h / 2 * (e[m] + e1)
        w = kp * e[m] + ki * integ + kd * (3 * e[m] - 4 * e1 + e2) / (2 * h)
        x += g * w
    impulse = np.diff(np.concatenate(([0.0], e)))
    omega = frequency_grid(h, 25)
    dft = np.array([np.sum(impulse * np.exp(-1j * w * h * np.arange(n))) for w in omega])
    sens = 1.0 / (1.0 + _loop_response(frequency_model(s, approximate=True), (kp, ki, kd), omega))
    np.testing.assert_allclose(dft, sens, rtol=1e-7, atol=1e-9)


def test_design_satisfies_constraints_on_grid(wide):
    _, result = wide
    assert result.status in ("ok", "suboptimal")  # its own criterion, not the cost
    designs = result.extra["designs"]
    assert [d["ms"] for d in designs] == [1.2, 1.4, 2.0]
    for d in designs:
        assert d["ok"] and d["converged"]
        assert d["max_s"] <= d["ms"] * (1 + 1e-6)
        assert d["max_s"] >= d["ms"] * (1 - 1e-4)  # active: the bounds do not bind here
        assert d["radius"] < 1.0
    kis = [d["gains"]["ki"] for d in designs]
    assert kis == sorted(kis)  # a looser Ms admits a larger integral gain


def test_mks_bound_holds_on_grid():
    objective = Objective(bounds=WIDE)
    result = CvxpyEngine(ms=1.4, sweep=(), mks=200.0).tune(objective)
    assert result.status in ("ok", "suboptimal")
    assert result.extra["max_abs_cs"] <= 200.0 * (1 + 1e-6)
    assert result.extra["max_abs_s"] <= 1.4 * (1 + 1e-6)


def test_result_is_resimulated(wide):
    objective, result = wide
    g = result.gains
    sim = simulate(g["kp"], g["ki"], g["kd"], settings=objective.scenarios[0].settings)
    assert result.metrics["step"] == sim.metrics.to_dict()
    assert result.cost == pytest.approx(objective(objective.free_vector(g)), rel=1e-12)
    chosen = [d for d in result.extra["designs"] if d["ms"] == result.extra["chosen_ms"]][0]
    assert chosen["cost"] == pytest.approx(result.cost, rel=1e-12)
    assert chosen["cost"] == min(d["cost"] for d in result.extra["designs"])


def test_criterion_disagreement_is_reported(wide):
    _, result = wide
    extra = result.extra
    assert isinstance(extra["criterion_agrees"], bool)
    note = extra["criterion_note"]
    # the note speaks of the sweep only, in words that name what differs
    assert note.startswith("within its Ms sweep (") and "agree" not in note
    picks_cheapest = not any(w in note for w in ("is not its lowest-cost", "costs more than the start"))
    assert picks_cheapest == extra["criterion_agrees"]
    cheapest = min((d for d in extra["designs"] if d["ok"]), key=lambda d: d["cost"])
    assert f"Ms={cheapest['ms']:g} (cost {cheapest['cost']:.4g})" in note


def test_deterministic_with_same_seed():
    a = CvxpyEngine(seed=3, sweep=(2.0,)).tune(Objective())
    b = CvxpyEngine(seed=3, sweep=(2.0,)).tune(Objective())
    assert a.gains == b.gains and a.cost == b.cost


def test_fixed_gains_stay_fixed():
    objective = Objective(bounds=WIDE, fixed={"kd": 0.0})
    result = CvxpyEngine(sweep=()).tune(objective)
    assert result.gains["kd"] == 0.0
    assert result.extra["max_abs_s"] <= 1.4 * (1 + 1e-6)


def test_failure_is_reported_not_raised():
    # kp fixed at 1500: |S| = 4 at Nyquist where the trapezoid integral vanishes
    result = CvxpyEngine(ms=1.3, sweep=()).tune(Objective(fixed={"kp": 1500.0, "kd": 0.0}))
    assert result.status == "failed" and "phase 1" in result.message
    tight = CvxpyEngine(sweep=(), mks=1e-3).tune(Objective())
    assert tight.status == "failed" and "infeasible" in tight.message


def test_settings_validation():
    with pytest.raises(TypeError):
        CvxpyEngine(budget=3)
    with pytest.raises(ValueError, match="ms"):
        CvxpyEngine(ms=1.0)
    with pytest.raises(ValueError, match="solver"):
        CvxpyEngine(solver="NOPE")
    with pytest.raises(ValueError, match="select"):
        CvxpyEngine(select="x")
    with pytest.raises(ValueError, match="n_freq"):
        CvxpyEngine(n_freq=2)
    assert CvxpyEngine().settings()["ms"] == 1.4
