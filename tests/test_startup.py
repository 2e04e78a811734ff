"""How the controller starts (issue 21): ``start="running"`` against python-control, and the
plant-neutral defaults.

A running controller is one that has been running with the loop at rest: its rules'
transfer functions from zero initial conditions. For a set-point step the closed loop is
then python-control's ``feedback(C*P, 1)`` step response, with ``P`` the plant sampled by
zero-order hold (and its delay) and ``C`` the PID's transfer function written out here.
"""

import control
import numpy as np
import pytest

from tuner import Plant, simulate
from tuner.settings import make_settings

H = 0.01
# a lag pair with a 30 ms input delay (three controller steps)
PLANT = control.tf([1.0], [0.2, 1.2, 1.0])
DELAY = 0.03


def _pid(kp, ki, kd, integral, derivative, h=H):
    """The PID's transfer function, written out from the rules' steady stencils."""
    z = control.tf([1.0, 0.0], [1.0], h)
    integ = {"trapezoid": h / 2 * (z + 1) / (z - 1), "rectangle": h / (z - 1)}[integral]
    deriv = {"backward2": (z - 1) / (h * z),
             "backward3": (3 * z * z - 4 * z + 1) / (2 * h * z * z)}[derivative]
    return kp + ki * integ + kd * deriv


@pytest.mark.parametrize("integral", ["trapezoid", "rectangle"])
@pytest.mark.parametrize("derivative", ["backward2", "backward3"])
def test_running_is_python_controls_feedback_step(integral, derivative):
    gains = (3.0, 2.0, 0.2)
    plant = Plant.from_control(PLANT, delay=DELAY)
    res = simulate(*gains, plant=plant, h=H, horizon=8.0, integral=integral,
                   derivative=derivative)
    assert res.settings.start == "running"  # a plant's default
    p = control.c2d(control.ss(PLANT), H, "zoh") * control.tf([1.0], [1.0, 0.0, 0.0, 0.0], H)
    loop = control.feedback(_pid(*gains, integral, derivative) * p, 1)
    y = control.step_response(loop, T=np.arange(res.t.shape[0]) * H).outputs
    assert np.max(np.abs(res.x - y)) <= 1e-9
    # the derivative kick is in the command: the first step sees the whole jump
    first = {"backward2": 1.0 / H, "backward3": 1.5 / H}[derivative]
    extra = {"trapezoid": H / 2, "rectangle": 0.0}[integral]
    assert res.w[0] == pytest.approx(gains[0] + gains[1] * extra + gains[2] * first, rel=1e-12)


def test_at_rest_hides_the_kick_that_running_shows():
    plant = Plant.from_control(PLANT, delay=DELAY)
    kw = dict(plant=plant, h=H, horizon=8.0, derivative="backward3")
    rest = simulate(4.0, 1.0, 0.3, start="at-rest", **kw)
    running = simulate(4.0, 1.0, 0.3, **kw)
    assert rest.w[0] == pytest.approx(4.0)  # no derivative at the first step
    assert running.w[0] == pytest.approx(4.0 + 1.0 * H / 2 + 0.3 * 1.5 / H)  # trapezoid
    assert running.metrics.peak_w > 10 * rest.metrics.peak_w
    assert np.max(np.abs(running.x - rest.x)) > 1e-3  # a response of its own
    # derivative on the measurement: no kick either way, and the same response
    on_y = {**kw, "derivative_on": "measurement"}
    assert simulate(4.0, 1.0, 0.3, **on_y).metrics.peak_w == pytest.approx(
        rest.metrics.peak_w, rel=0.2)


def test_a_load_step_from_rest_is_the_same_for_both_starts():
    plant = Plant.from_control(PLANT, delay=DELAY)
    kw = dict(plant=plant, h=H, horizon=8.0, ref=0.0, disturbance=1.0, integral="trapezoid",
              derivative="backward2")
    a, b = simulate(3.0, 2.0, 0.2, start="at-rest", **kw), simulate(3.0, 2.0, 0.2, **kw)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.w, b.w)


def test_the_robot_keeps_the_papers_defaults_and_other_plants_get_neutral_ones():
    robot = make_settings()
    assert (robot.dt_kin, robot.integral, robot.start) == (0.02, "simpson-paper", "at-rest")
    delayed = make_settings(plant=Plant.robot(0.05, delay=0.02))
    assert (delayed.dt_kin, delayed.integral, delayed.start) == (0.02, "simpson-paper", "at-rest")
    other = make_settings(plant=PLANT, h=0.05)
    assert (other.dt_kin, other.integral, other.start) == (0.05, "trapezoid", "running")
    discrete = make_settings(plant=control.tf([0.1], [1.0, -0.9], 0.02))
    assert discrete.dt_kin == 0.02  # its own sample time
    # a default is resolved again for a new plant; a value given is kept
    assert make_settings(robot, plant=PLANT).dt_kin == robot.h
    assert make_settings(make_settings(dt_kin=0.05), plant=PLANT).dt_kin == 0.05
    assert make_settings(other, plant=None).integral == "simpson-paper"
    assert other.paper_defaults() == {"h": 0.05, "horizon": 30.0}
    assert robot.paper_defaults() == {}
