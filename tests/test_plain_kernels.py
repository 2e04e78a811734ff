"""The plain reference kernels of benchmarks/_plain.py give tuner's numbers, so the
benchmarks' ratios compare the same work (the kernels share no code with tuner's)."""

import importlib.util
import sys
from pathlib import Path

import numpy as np

from tuner import simulate_many
from tuner.settings import make_settings
from tuner.stability import _build_model, _stable_kernel, is_stable

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "_plain.py"
_SPEC = importlib.util.spec_from_file_location("_plain", _PATH)
plain = importlib.util.module_from_spec(_SPEC)
sys.modules.setdefault(_SPEC.name, plain)  # numba's cache finds a kernel's module by name
_SPEC.loader.exec_module(plain)

REQUIRED = ("overshoot", "settling_time", "steady_state_error", "iae", "peak_w")


def _gains(n, seed):
    rng = np.random.default_rng(seed)
    kp, ki, kd = rng.uniform(0, 30, n), rng.uniform(0, 40, n), rng.uniform(0, 6, n)
    kd[:5] = 1e250  # runs that overflow
    ki[5:10] = 0.0  # the reduced polynomial of the stability test
    return kp, ki, kd


def test_the_plain_paper_kernel_gives_tuners_numbers():
    kp, ki, kd = _gains(200, 11)  # 4 blocks, the last one partial
    ours = simulate_many(kp, ki, kd, metrics=REQUIRED)
    ref = plain.paper_metrics(kp, ki, kd, REQUIRED)
    assert ours.diverged.any() and ours.settled.any() and not ours.settled.all()
    for name in REQUIRED:
        assert ref[name].tobytes() == ours.metrics[name].tobytes(), name
    assert np.array_equal(ref["settled"], ours.settled)
    assert np.array_equal(ref["diverged"], ours.diverged)


def test_the_plain_schur_cohn_gives_tuners_verdicts():
    kp, ki, kd = _gains(3000, 12)
    model = _build_model(make_settings())
    ours = np.empty(kp.shape[0], dtype=np.int8)
    _stable_kernel(0, (kp.shape[0] + 511) // 512, kp, ki, kd, model.expo, model.full,
                   model.reduced, ours)
    codes = plain.stable_codes(kp, ki, kd, model)
    assert set(np.unique(codes)) >= {0, 1}
    assert np.array_equal(codes, ours)
    assert np.array_equal(plain.is_stable(kp, ki, kd, model), is_stable(kp, ki, kd))
