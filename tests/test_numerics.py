import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from reference_loop import backward3, simpson_paper_integral
from tuner.numerics import (
    DERIVATIVE_RULES,
    INTEGRAL_RULES,
    derivative_stencil,
    differentiate,
    filter_coefficient,
    integral_stencil,
    integrate,
    stencil_table,
)

coef = st.floats(-10, 10, allow_nan=False)
steps = st.floats(1e-3, 1.0)


def _slow_integral(rule, e, h):
    """Whole-history forms, one per prefix: O(n^2)."""
    out = []
    for m in range(1, len(e) + 1):
        p = np.asarray(e[:m])
        if rule == "simpson-paper":
            out.append(simpson_paper_integral(p, h))
        elif rule == "simpson":
            out.append(simpson_paper_integral(p, h, quirk=False))
        elif rule == "trapezoid":
            out.append(h * (p.sum() - (p[0] + p[-1]) / 2) if m > 1 else 0.0)
        else:
            out.append(h * p[:-1].sum())
    return np.asarray(out)


@pytest.mark.parametrize("rule", INTEGRAL_RULES)
@settings(max_examples=40, deadline=None)
@given(data=st.lists(st.floats(-100, 100), min_size=1, max_size=60), h=steps)
def test_integral_recurrence_equals_whole_history(rule, data, h):
    e = np.asarray(data)
    fast = integrate(rule, e, h)
    slow = _slow_integral(rule, e, h)
    np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=1e-12 * h * len(e) * 100)


@settings(max_examples=60, deadline=None)
@given(c=st.tuples(coef, coef, coef, coef), h=steps, half=st.integers(1, 40))
def test_simpson_exact_on_cubics(c, h, half):
    n = 2 * half + 1  # odd point count
    t = np.arange(n) * h
    e = c[0] + c[1] * t + c[2] * t**2 + c[3] * t**3
    exact = c[0] * t + c[1] * t**2 / 2 + c[2] * t**3 / 3 + c[3] * t**4 / 4
    for rule in ("simpson", "simpson-paper"):
        got = integrate(rule, e, h)
        scale = 1 + np.max(np.abs(exact))
        # odd m (index m-1 even): pure Simpson, exact on cubics; the paper's quirk
        # only perturbs even m
        odd = slice(0, n, 2)
        np.testing.assert_allclose(got[odd], exact[odd], atol=1e-10 * scale)


@settings(max_examples=60, deadline=None)
@given(c=st.tuples(coef, coef), h=steps, n=st.integers(2, 60))
def test_trapezoid_exact_on_lines(c, h, n):
    t = np.arange(n) * h
    got = integrate("trapezoid", c[0] + c[1] * t, h)
    exact = c[0] * t + c[1] * t**2 / 2
    np.testing.assert_allclose(got, exact, atol=1e-10 * (1 + np.max(np.abs(exact))))


@settings(max_examples=60, deadline=None)
@given(c=st.tuples(coef, coef, coef), h=steps, n=st.integers(3, 60))
def test_backward3_exact_on_quadratics(c, h, n):
    t = np.arange(n) * h
    e = c[0] + c[1] * t + c[2] * t**2
    got = differentiate("backward3", e, h)
    exact = c[1] + 2 * c[2] * t
    # from m = 3 on the 3-point rule applies
    np.testing.assert_allclose(got[2:], exact[2:], atol=1e-7 * (1 + np.max(np.abs(e))) / h)


@settings(max_examples=40, deadline=None)
@given(data=st.lists(st.floats(-100, 100), min_size=1, max_size=40), h=steps)
def test_derivatives_equal_whole_history(data, h):
    e = np.asarray(data)
    slow3 = [backward3(e[:m], h) for m in range(1, len(e) + 1)]
    np.testing.assert_allclose(differentiate("backward3", e, h), slow3, rtol=1e-12, atol=1e-9 / h)
    slow2 = [0.0] + [(e[m] - e[m - 1]) / h for m in range(1, len(e))]
    np.testing.assert_allclose(differentiate("backward2", e, h), slow2, rtol=1e-12, atol=1e-9 / h)


def test_paper_quirk_at_m2():
    h = 0.01
    s = integral_stencil("simpson-paper", 2, h)
    assert s[:3] == (0.0, 0.0, 0.0)
    assert s[3] == pytest.approx(h / 2) and s[4] == pytest.approx(2 * h / 3 + h / 2)
    assert integral_stencil("simpson", 2, h)[3:] == (h / 2, h / 2, 0.0)


def test_stencil_table_rows_match_stencils():
    for rule in INTEGRAL_RULES:
        for drule in DERIVATIVE_RULES:
            table = stencil_table(rule, drule, 25, 0.02)
            for m in range(1, 26):
                want = integral_stencil(rule, m, 0.02) + derivative_stencil(drule, m, 0.02)
                assert tuple(table[m]) == want


@pytest.mark.parametrize("rule", INTEGRAL_RULES)
def test_every_integral_row_has_a_zero_half(rule):
    """Each step either extends the running sum (i0..i2 zero) or adds a partial panel to
    it (s0..s2 zero): the simulation kernels compute only the other half."""
    table = stencil_table(rule, "backward3", 60, 0.02)[1:]
    assert np.all(np.all(table[:, 0:3] == 0, axis=1) | np.all(table[:, 3:6] == 0, axis=1))


def test_a_row_with_both_halves_is_refused(monkeypatch):
    import tuner.loop
    from tuner import simulate

    def both(*args, **kwargs):
        table = stencil_table(*args, **kwargs)
        table[5, 3] = 1e-3
        return table

    monkeypatch.setattr(tuner.loop, "stencil_table", both)
    try:
        with pytest.raises(RuntimeError, match="both halves"):
            simulate(1.0, 1.0, 0.1, integral="trapezoid", horizon=1.25)
    finally:
        tuner.loop._describe.cache_clear()  # the loop described with the patched table


@pytest.mark.parametrize("bad", [0, -1, 1.5])
def test_bad_step_index(bad):
    with pytest.raises(ValueError):
        integral_stencil("simpson", bad, 0.01)


def test_unknown_rules_and_filter():
    with pytest.raises(ValueError, match="integral rule"):
        integral_stencil("midpoint", 1, 0.01)
    with pytest.raises(ValueError, match="derivative rule"):
        derivative_stencil("central", 1, 0.01)
    with pytest.raises(ValueError):
        filter_coefficient(-1.0, 0.01)
    assert filter_coefficient(0.0, 0.01) == 1.0
    assert filter_coefficient(0.01, 0.01) == 0.5
