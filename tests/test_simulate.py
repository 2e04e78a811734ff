
import numpy as np
import pytest

from reference_loop import paper_loop
from tuner import simulate, simulate_many
from tuner.metrics import compute_metrics

PAPER_TRIPLES = [(10.8, 17.7, 3.2), (5.0, 17.7, 3.2), (10.8, 30.0, 3.2), (10.8, 17.7, 5.1)]


def _random_triples(count, seed=1):
    rng = np.random.default_rng(seed)
    return list(zip(rng.uniform(0, 30, count), rng.uniform(0, 40, count), rng.uniform(0, 6, count)))


def _rel_err(a, b):
    """Max error relative to the trajectory's running magnitude (diverging runs grow)."""
    scale = np.maximum.accumulate(np.maximum(np.abs(b), 1.0))
    return float(np.max(np.abs(a - b) / scale))


@pytest.mark.parametrize("gains", PAPER_TRIPLES + _random_triples(20))
def test_paper_mode_equals_quadratic_transcription(gains):
    slow = paper_loop(*gains)
    fast = simulate(*gains).x
    finite = np.isfinite(slow)
    assert np.array_equal(finite, np.isfinite(fast))
    assert _rel_err(fast[finite], slow[finite]) <= 1e-12


def test_corrected_simpson_drops_the_quirk():
    slow = paper_loop(10.8, 17.7, 3.2, quirk=False)
    fast = simulate(10.8, 17.7, 3.2, integral="simpson").x
    assert _rel_err(fast, slow) <= 1e-12
    assert _rel_err(simulate(10.8, 17.7, 3.2).x, slow) > 1e-6


def test_baseline_figures_pinned():
    res = simulate(10.8, 17.7, 3.2)
    m = res.metrics
    slow = paper_loop(10.8, 17.7, 3.2)
    ref = compute_metrics(res.t, slow, np.ones_like(slow), res.w)
    assert m.overshoot == pytest.approx(40.15131291499, abs=1e-9)
    assert m.overshoot == pytest.approx(ref.overshoot, abs=1e-9)
    assert round(m.overshoot, 2) == 40.15
    # sample times are exact multiples of h
    assert m.peak_time == 223 * 0.01 == ref.peak_time
    assert m.settling_time == 903 * 0.01 == ref.settling_time
    assert m.rise_time == pytest.approx(0.87, abs=1e-12)
    assert m.rise_time == ref.rise_time
    assert m.steady_state_error < 1e-6
    assert m.settled and not m.diverged
    assert res.t.shape == (3001,) and res.x.shape == (3001,)


def test_unstable_paper_gain_diverges_slowly():
    m = simulate(10.8, 17.7, 5.1).metrics
    assert not m.settled
    assert m.settling_time is None


def test_batch_equals_scalar_and_trajectory_metrics():
    triples = PAPER_TRIPLES + _random_triples(50, seed=7)
    kp, ki, kd = (np.array(v) for v in zip(*triples))
    batch = simulate_many(kp, ki, kd, store=True)
    for i, g in enumerate(triples):
        single = simulate(*g)
        assert np.array_equal(batch.x[i], single.x, equal_nan=True)
        m = single.metrics
        if m.diverged:
            assert batch.diverged[i]
            continue
        assert not batch.diverged[i]
        for name in ("overshoot", "peak_time", "steady_state_error", "iae", "ise", "itae",
                     "effort", "peak_w", "w_std"):
            assert batch.metrics[name][i] == pytest.approx(getattr(m, name), rel=1e-9, abs=1e-12), name
        for name in ("settling_time", "rise_time"):
            value = getattr(m, name)
            if value is None:
                assert np.isnan(batch.metrics[name][i])
            else:
                assert batch.metrics[name][i] == pytest.approx(value, abs=1e-12)
        assert batch.settled[i] == m.settled


def test_unstored_batch_matches_stored():
    kp, ki, kd = (np.array(v) for v in zip(*_random_triples(300, seed=3)))
    a = simulate_many(kp, ki, kd)
    b = simulate_many(kp, ki, kd, store=True)
    assert a.x is None and b.x.shape == (300, 3001)
    for name in a.metrics:
        # the two kernels may contract different products into FMAs
        np.testing.assert_allclose(a.metrics[name], b.metrics[name], rtol=1e-9, atol=1e-12,
                                   equal_nan=True)
    assert np.array_equal(a.diverged, b.diverged)


def test_unknown_setting_raises_type_error():
    with pytest.raises(TypeError, match="unknown setting 'hh'"):
        simulate(1, 1, 1, hh=0.1)
    with pytest.raises(TypeError):
        simulate_many([1], [1], [1], bogus=1)


@pytest.mark.parametrize("key,value", [("h", -0.01), ("horizon", 0.0), ("dt_kin", float("nan")),
                                       ("r", float("inf")), ("integral", "euler"),
                                       ("horizon", 30.005), ("band", 1.5), ("seed", -1)])
def test_bad_settings_raise_value_error(key, value):
    with pytest.raises(ValueError, match=key):
        simulate(1, 1, 1, **{key: value})


def test_bad_gains():
    with pytest.raises(ValueError, match="kp"):
        simulate_many([1, np.nan], [1, 1], [1, 1])
    with pytest.raises(ValueError, match="same length"):
        simulate_many([1, 2], [1], [1, 1])
    with pytest.raises(TypeError):
        simulate([1, 2], 1, 1)


def test_metrics_on_demand_are_the_same_numbers():
    kp, ki, kd = (np.array(v) for v in zip(*_random_triples(200, seed=11)))
    full = simulate_many(kp, ki, kd)
    for wanted in (("overshoot",), ("rise_time",), ("ise", "settling_time"), ("iae", "peak_w"),
                   ("peak_w", "rise_time")):
        part = simulate_many(kp, ki, kd, metrics=wanted)
        assert set(wanted) <= set(part.metrics)
        assert "settling_time" in part.metrics and "steady_state_error" in part.metrics
        for name, value in part.metrics.items():
            assert np.array_equal(value, full.metrics[name], equal_nan=True), name
        assert np.array_equal(part.settled, full.settled)
        assert np.array_equal(part.diverged, full.diverged)
    assert "iae" not in simulate_many(kp, ki, kd, metrics=["overshoot"]).metrics
    with pytest.raises(ValueError, match="metrics"):
        simulate_many(kp, ki, kd, metrics=["bogus"])


@pytest.mark.parametrize("integral", ["simpson-paper", "simpson", "trapezoid", "rectangle"])
def test_split_stencil_form_is_the_general_form(integral):
    """The linear kernel runs only the non-zero half of each integral stencil; the
    general kernel (taken for stored runs) runs all of it: the same numbers, up to
    the products each compiled loop contracts into FMAs."""
    kp, ki, kd = (np.array(v) for v in zip(*_random_triples(300, seed=5)))
    fast = simulate_many(kp, ki, kd, integral=integral)
    full = simulate_many(kp, ki, kd, integral=integral, store=True)
    ok = ~full.diverged
    assert ok.sum() > 200
    assert np.array_equal(fast.diverged, full.diverged)
    for name in fast.metrics:
        np.testing.assert_allclose(fast.metrics[name][ok], full.metrics[name][ok], rtol=1e-9,
                                   atol=1e-12, equal_nan=True, err_msg=name)


def test_every_kernel_has_its_own_cache_key():
    """numba keys a cached closure on its code and cell values: two kernels with
    equal cells would load each other's machine code (say, serial for parallel, or
    one set of code-generation hints for another)."""
    import tuner.simulator as sim
    from tuner._llvm_hints import ALL_HINTS, NO_HINTS

    hints = range(ALL_HINTS + 1)
    kernels = [sim._make_plain_kernel(sums, rise, h) for sums in (sim._NO_SUMS, sim._BASIC_SUMS,
               sim._ALL_SUMS) for rise in (False, True) for h in hints]
    kernels += [sim._make_general_kernel(*form, h, lean) for form in sim._GENERAL_FORMS
                for h in (NO_HINTS, ALL_HINTS) for lean in (False, True)]
    cells = {tuple((type(c.cell_contents), c.cell_contents) for c in k.py_func.__closure__)
             for k in kernels}
    assert len(cells) == len(kernels)
