"""The LLVM hints of tuner._vectors land on the function that calls them (the paper-mode
step loop relies on both: its width and its inlining into the kernel)."""

import re

import numpy as np
from numba import njit

from tuner._vectors import _inline_into_callers, _prefer_wide_vectors


@njit
def _hinted(a):
    _prefer_wide_vectors()
    _inline_into_callers()
    s = 0.0
    for x in a:
        s += x
    return s


@njit
def _plain(a):
    return a.sum()


def _attributes(dispatcher, name):
    ir = dispatcher.inspect_llvm(dispatcher.signatures[0])
    define = next(line for line in ir.splitlines()
                  if line.startswith("define") and name in line and "cpython" not in line)
    groups = re.findall(r"#(\d+)", define)
    return " ".join(line for line in ir.splitlines()
                    if any(line.startswith(f"attributes #{g} ") for g in groups)) + define


def test_hints_mark_the_calling_function_only():
    a = np.arange(5.0)
    assert _hinted(a) == _plain(a) == 10.0
    hinted = _attributes(_hinted, "_hinted")
    assert '"prefer-vector-width"="512"' in hinted and "alwaysinline" in hinted
    plain = _attributes(_plain, "_plain")
    assert "prefer-vector-width" not in plain and "alwaysinline" not in plain
