"""Messages show plain numbers (issues 21 and 26): numpy 2 writes ``np.float64(0.5)`` for
``repr`` of its scalars, which leaked into errors wherever a checked value came from an
array (``time does not increase (np.float64(0.5) after ...)``)."""

import numpy as np
import pytest

from tuner.identify import model_response
from tuner.logs import log_from_arrays
from tuner.numerics import stencil_table
from tuner.settings import make_settings
from tuner.stability import boundary
from tuner.target import Target

F, I = np.float64, np.int64

CASES = {
    "time": lambda: log_from_arrays(F(0.1) * np.array([0, 1, 2, 2, 4, 5, 6, 7, 8, 9, 10, 11]),
                                    np.ones(12), np.zeros(12)),
    "irregular": lambda: log_from_arrays(np.array([0, .1, .2, .35, .4, .5, .6, .7, .8, .9, 1,
                                                   1.1]), np.ones(12), np.zeros(12)),
    "setting": lambda: make_settings(band=F(1.5)),
    "negative setting": lambda: make_settings(h=F(-0.01)),
    "horizon": lambda: make_settings(horizon=F(0.015)),
    "rule step": lambda: stencil_table("trapezoid", "backward2", 10, F(-0.1)),
    "target": lambda: Target.from_samples(np.array([0.0, 0.5, 0.5]), np.zeros(3)),
    "samples": lambda: boundary("kp", ki=1.0, kd=0.0, samples=I(2)),
    "identify": lambda: model_response("fopdt", {"gain": 1.0, "tau": F(-1.0), "delay": 0.0},
                                       np.ones(20), 0.1),
}


@pytest.mark.parametrize("name", CASES)
def test_errors_show_plain_numbers(name):
    with pytest.raises((TypeError, ValueError)) as err:
        CASES[name]()
    msg = str(err.value)
    assert "np." not in msg and "float64" not in msg and "int64" not in msg, msg
