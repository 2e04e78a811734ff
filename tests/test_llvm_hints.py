"""The code-generation hints of tuner._llvm_hints: each bit lands on the function that
asks for it and nowhere else, and no form changes a number."""

import itertools
import re

import numpy as np
import pytest
from numba import njit

from tuner._llvm_hints import (ALL_HINTS, HINT_NAMES, INLINE_STEPS, MASKED_STORES, NO_HINTS,
                            WIDE_VECTORS, _index_if, _inline_into_callers, _prefer_wide_vectors,
                            _running_max, _running_min, hint_bits, hint_names)


def _hinted(hints):
    @njit
    def f(a):
        _prefer_wide_vectors(hints)
        _inline_into_callers(hints)
        s = 0.0
        for x in a:
            s += x
        return s
    return f


def _attributes(dispatcher):
    ir = dispatcher.inspect_llvm(dispatcher.signatures[0])
    define = next(line for line in ir.splitlines()
                  if line.startswith("define") and "cpython" not in line and "_hinted" in line)
    groups = re.findall(r"#(\d+)", define)
    return " ".join(line for line in ir.splitlines()
                    if any(line.startswith(f"attributes #{g} ") for g in groups)) + define


@pytest.mark.parametrize("hints", [NO_HINTS, WIDE_VECTORS, INLINE_STEPS, ALL_HINTS])
def test_each_hint_marks_the_calling_function_only_with_its_bit(hints):
    a = np.arange(5.0)
    f = _hinted(hints)
    assert f(a) == 10.0
    attrs = _attributes(f)
    assert ('"prefer-vector-width"="512"' in attrs) == bool(hints & WIDE_VECTORS)
    assert ("alwaysinline" in attrs) == bool(hints & INLINE_STEPS)


def test_hints_must_be_constants():
    @njit
    def f(hints):
        _prefer_wide_vectors(hints)

    with pytest.raises(Exception, match="compile-time constant"):
        f(1)


_VALUES = np.array([-np.inf, -2.5, -0.0, 0.0, 1.0, 3.0, np.inf, np.nan])


def _forms(masked):
    hints = MASKED_STORES if masked else NO_HINTS

    @njit
    def f(old, new, flags, ks):
        mx = np.empty((old.size, new.size))
        mn = np.empty_like(mx)
        for i in range(old.size):
            for j in range(new.size):
                mx[i, j] = _running_max(old[i], new[j], hints)
                mn[i, j] = _running_min(old[i], new[j], hints)
        picked = np.empty(flags.size)
        for i in range(flags.size):
            picked[i] = _index_if(flags[i], ks[i], ks[-1 - i], hints)
        return mx, mn, picked
    return f


@pytest.mark.parametrize("masked", [False, True])
def test_every_form_computes_what_python_does(masked):
    """Python's max, min and conditional, to the bit (signed zeros included), for a
    running extreme that is not NaN and for whole-number indices."""
    old = _VALUES[:-1]  # a running extreme is never NaN
    new = _VALUES
    flags = np.array([True, False, True, False])
    ks = np.array([-1.0, 0.0, 17.0, 3000.0])
    mx, mn, picked = _forms(masked)(old, new, flags, ks)
    want_max = np.array([[max(a, b) for b in new] for a in old])
    want_min = np.array([[min(a, b) for b in new] for a in old])
    want_pick = np.array([k if c else o for c, k, o in zip(flags, ks, ks[::-1])])
    assert mx.tobytes() == want_max.tobytes()
    assert mn.tobytes() == want_min.tobytes()
    assert picked.tobytes() == want_pick.tobytes()


def test_hint_names_round_trip():
    for r in range(len(HINT_NAMES) + 1):
        for names in itertools.combinations(HINT_NAMES, r):
            assert hint_names(hint_bits(names)) == list(names)
    assert hint_bits([]) == NO_HINTS and hint_bits(list(HINT_NAMES)) == ALL_HINTS
    with pytest.raises(ValueError, match="unknown kernel hint 'fast'"):
        hint_bits(["inline", "fast"])
