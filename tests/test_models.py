import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tuner.models import diff_drive_step, lag_coefficient, lag_step, rate_limit, saturate, straight_line_step


@given(w=st.lists(st.floats(-50, 50), min_size=1, max_size=200),
       r=st.floats(0.01, 0.5), dt=st.floats(1e-3, 0.1), b=st.floats(0.01, 1.0))
def test_equal_wheels_reproduce_1d_model_exactly(w, r, dt, b):
    x1 = 0.0
    x, y, th = 0.0, 0.0, 0.0
    for wm in w:
        x1 = straight_line_step(x1, wm, r, dt)
        x, y, th = diff_drive_step(x, y, th, wm, wm, r, b, dt)
        assert x == x1  # bit for bit
        assert y == 0.0 and th == 0.0


def test_paper_order_of_operations():
    # the paper: x(end) + w*0.05*t
    assert straight_line_step(0.3, 7.1, 0.05, 0.02) == 0.3 + 7.1 * 0.05 * 0.02


def test_turning_and_heading():
    x, y, th = diff_drive_step(0.0, 0.0, 0.0, 2.0, 0.0, 0.05, 0.1, 0.1)
    assert th == pytest.approx(0.05 / 0.2 * 2.0 * 0.1)
    assert x == pytest.approx(0.05 * 0.1) and y == 0.0
    x, y, th = diff_drive_step(0.0, 0.0, math.pi / 2, 1.0, 1.0, 0.05, 0.1, 0.1)
    assert x == pytest.approx(0.0, abs=1e-15) and y == pytest.approx(0.005)


def test_actuator_pieces():
    assert saturate(5.0, 2.0) == 2.0 and saturate(-5.0, 2.0) == -2.0 and saturate(1.0, 2.0) == 1.0
    assert rate_limit(10.0, 1.0, 0.5) == 1.5 and rate_limit(-10.0, 1.0, 0.5) == 0.5
    assert lag_coefficient(0.0, 0.02) == 1.0
    beta = lag_coefficient(0.1, 0.02)
    assert beta == pytest.approx(1 - np.exp(-0.2))
    # the discrete lag is the exact step response of tau*w' + w = u
    w = 0.0
    for _ in range(50):
        w = lag_step(w, 1.0, beta)
    assert w == pytest.approx(1 - np.exp(-50 * 0.02 / 0.1), rel=1e-12)


def test_hypothesis_has_no_deadline():
    # the first call of a numba function compiles it: a wall-clock deadline made
    # the property tests above fail on a cold cache (tests/conftest.py)
    from hypothesis import settings

    assert settings.default.deadline is None
