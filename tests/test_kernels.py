"""Every compiled form of the general simulation kernel against the slow loop.

The general kernel is compiled per (plant family, saturation part, dynamic parts):
each form keeps only its own code, so each is its own piece of machine code and
needs its own check; a linear kernel runs a plant of any order through that order's
step function, so each order is checked too. The oracle is
``test_plants._reference_run``, the loop as issue 10 words it, one step at a time,
sharing no code with ``tuner``.

The default run checks a set of cases that covers every order, every saturation
part and every dynamic part (most of which the rest of the suite compiles
anyway); ``TUNER_TEST_ALL_KERNELS=1`` checks every order in every form, which
compiles every form (a few minutes on a cold cache).
"""

import os

import numpy as np
import pytest

import tuner.simulator as sim
from test_plants import DAMPED, FIRST, H, THIRD, _Case, _realise, _reference_run, _rel_err
from tuner import Plant, simulate, simulate_many

ROBOT = _Case("robot", Plant.robot(0.05), ([[0.0]], [0.05], [1.0]))
_DEN4 = np.polymul([1.0, 2.0, 1.0], [1.0, 1.0, 4.0])
FOURTH = _Case("4/((s+1)^2 (s^2+s+4))", {"tf": {"num": [4.0], "den": _DEN4.tolist()}},
               _realise([4.0], _DEN4))
FIFTH = _Case("1/(s+1)^5", {"zpk": {"poles": [-1.0] * 5, "gain": 1.0}},
              _realise([1.0], np.poly([-1.0] * 5)))
# (case, gains, settings) per kernel order: the robot in the paper's setting, the
# others in the consistent mode (5 states take the 8-state kernel)
PLANTS = {
    "robot": (ROBOT, (10.8, 17.7, 3.2), {}),
    1: (FIRST, (1.0, 2.0, 0.05), dict(dt_kin=H, integral="trapezoid")),
    2: (DAMPED, (0.5, 1.0, 0.3), dict(dt_kin=H, integral="simpson")),
    3: (THIRD, (1.0, 0.5, 0.5), dict(dt_kin=H, integral="trapezoid", derivative="backward2")),
    4: (FOURTH, (0.3, 0.2, 0.1), dict(dt_kin=H, integral="simpson-paper")),
    8: (FIFTH, (0.5, 0.2, 0.3), dict(dt_kin=H, integral="rectangle")),
}
LIMITS = {sim._NO_LIMIT: {}, sim._CLAMPING: dict(anti_windup="clamping"),
          sim._BACK_CALCULATION: dict(anti_windup="back-calculation")}
DYNAMICS = {0: {}, sim._FILTER: dict(derivative_filter=0.03),
            sim._ACTUATOR: dict(motor_tau=0.05, accel_max=20.0),
            sim._FILTER | sim._ACTUATOR: dict(derivative_filter=0.03, motor_tau=0.05,
                                              accel_max=20.0)}
# every order, and every saturation part and dynamic part of each family at least once
# (each case compiles a full and a lean kernel, ~9 s cold; the whole matrix is 72 cases)
DEFAULT = {("robot", sim._NO_LIMIT, 0), ("robot", sim._CLAMPING, sim._FILTER),
           ("robot", sim._BACK_CALCULATION, sim._ACTUATOR),
           ("robot", sim._CLAMPING, sim._FILTER | sim._ACTUATOR),
           (1, sim._CLAMPING, sim._FILTER), (2, sim._BACK_CALCULATION, sim._ACTUATOR),
           (3, sim._NO_LIMIT, sim._FILTER | sim._ACTUATOR), (4, sim._CLAMPING, 0),
           (8, sim._CLAMPING, sim._FILTER | sim._ACTUATOR)}
ALL = os.environ.get("TUNER_TEST_ALL_KERNELS") == "1"
LEAN = ("overshoot", "settling_time", "steady_state_error", "saturation")
HORIZON = 5.0


def _family(order):
    return "robot" if order == "robot" else "linear"


#: Every case: each order (the robot's integrator, or a linear plant's step) in each form.
CASES = sorted({(order, limits, dynamics) for order in PLANTS for limits in LIMITS
                for dynamics in DYNAMICS}, key=repr)


def test_the_matrix_is_every_kernel():
    # each form also with the structure rows (2-DOF, feedforward, a filter per triple)
    # and with a gain schedule: those are checked against python-control and slow
    # transcriptions in tests/test_structures.py and tests/test_schedule.py
    assert set(sim._GENERAL_FORMS) == {(_family(order), limits, dynamics | extra)
                                       for order in PLANTS for limits in LIMITS
                                       for dynamics in DYNAMICS
                                       for extra in (0, sim._STRUCTURE, sim._SCHEDULE,
                                                     sim._STRUCTURE | sim._SCHEDULE)}
    assert len(sim._GENERAL_FORMS) == len(set(sim._GENERAL_FORMS))
    assert DEFAULT <= set(CASES)
    for family in ("robot", "linear"):
        mine = [c for c in DEFAULT if _family(c[0]) == family]
        assert {c[1] for c in mine} == set(LIMITS) and {c[2] for c in mine} == set(DYNAMICS)
    # the linear orders are the step functions' orders
    assert set(PLANTS) - {"robot"} == set(sim._ORDERS)


class _Seen:
    """The kernel factory, remembering which forms were taken."""

    def __init__(self, factory):
        self.factory = factory
        self.taken = []

    def __call__(self, family, limits, dynamics, hints, lean=False):
        self.taken.append((family, limits, dynamics))
        return self.factory(family, limits, dynamics, hints, lean)


@pytest.mark.parametrize("key", CASES, ids=repr)
def test_kernel_equals_the_slow_loop(key, monkeypatch):
    if key not in DEFAULT and not ALL:
        pytest.skip("the full kernel matrix: set TUNER_TEST_ALL_KERNELS=1")
    order, limits, dynamics = key
    case, gains, settings = PLANTS[order]
    settings = {**settings, **DYNAMICS[dynamics]}
    if limits != sim._NO_LIMIT:
        # a limit the unlimited command crosses, so the saturated branch is what is compared
        _, free = _reference_run(*gains, case, horizon=HORIZON, **settings)
        settings.update(LIMITS[limits], w_max=0.6 * float(np.max(np.abs(free))))
    seen = _Seen(sim._general_kernel)
    monkeypatch.setattr(sim, "_general_kernel", seen)
    res = simulate(*gains, plant=case.given, horizon=HORIZON, **settings)
    assert seen.taken == [(_family(order), limits, dynamics)]
    x, w = _reference_run(*gains, case, horizon=HORIZON, **settings)
    assert np.all(np.isfinite(x))
    assert _rel_err(res.x, x) <= 1e-12
    assert _rel_err(res.w, w) <= 1e-12
    if limits != sim._NO_LIMIT:
        assert res.metrics.saturation > 0
    # a batch without sums or trajectories runs the form's lean kernel: the same numbers
    # as the full kernel, which a batch with every metric runs
    batch = {m: simulate_many(*([g] for g in gains), plant=case.given, horizon=HORIZON,
                              metrics=m, **settings) for m in (LEAN, None)}
    for name in LEAN:
        assert np.array_equal(batch[LEAN].metrics[name], batch[None].metrics[name],
                              equal_nan=True), name
        single = getattr(res.metrics, name)  # None: never settled, NaN in a batch
        assert batch[LEAN].metrics[name][0] == pytest.approx(
            np.nan if single is None else single, rel=1e-12, nan_ok=True), name
