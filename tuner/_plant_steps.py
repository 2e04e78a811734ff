"""The plant's state-space step over a block, per plant order (generated).

Do not edit: ``python tuner/_codegen.py > tuner/_plant_steps.py`` writes this file
(see :mod:`tuner._codegen`). ``step_<n>_odd`` reads the state from the first set
of rows and writes the second, ``step_<n>_even`` the other way round; ``pm``
holds ``A`` by rows, ``B`` and ``C``. Each computes ``z' = A z + B v`` and
``y = C z'`` for the triples of one block; ``hints`` as in :mod:`tuner._llvm_hints`.
"""

from numba import literally, njit

from tuner._llvm_hints import _inline_into_callers, _prefer_wide_vectors
from tuner._rows import _BLOCK, _GV, _GX, _GZ

# block rows layout stamp e8625eff79dbb099 (see tuner._rows.layout_stamp)

__all__ = ["step_1_even", "step_1_odd", "step_2_even", "step_2_odd", "step_3_even", "step_3_odd", "step_4_even", "step_4_odd", "step_8_even", "step_8_odd"]


@njit(cache=True, nogil=True, error_model="numpy")
def step_1_odd(st, nb, pm, hints):
    """Order 1: read the state from rows _GZ, write it to rows _GZ + 1 * _BLOCK."""
    literally(hints)
    _prefer_wide_vectors(hints)
    _inline_into_callers(hints)
    a0_0, b0, c0 = pm[0:3]
    for j in range(nb):
        v = st[_GV + j]
        z0 = st[_GZ + 0 * _BLOCK + j]
        n0 = a0_0 * z0 + b0 * v
        st[_GZ + 1 * _BLOCK + 0 * _BLOCK + j] = n0
        st[_GX + j] = c0 * n0


@njit(cache=True, nogil=True, error_model="numpy")
def step_1_even(st, nb, pm, hints):
    """Order 1: read the state from rows _GZ + 1 * _BLOCK, write it to rows _GZ."""
    literally(hints)
    _prefer_wide_vectors(hints)
    _inline_into_callers(hints)
    a0_0, b0, c0 = pm[0:3]
    for j in range(nb):
        v = st[_GV + j]
        z0 = st[_GZ + 1 * _BLOCK + 0 * _BLOCK + j]
        n0 = a0_0 * z0 + b0 * v
        st[_GZ + 0 * _BLOCK + j] = n0
        st[_GX + j] = c0 * n0


@njit(cache=True, nogil=True, error_model="numpy")
def step_2_odd(st, nb, pm, hints):
    """Order 2: read the state from rows _GZ, write it to rows _GZ + 2 * _BLOCK."""
    literally(hints)
    _prefer_wide_vectors(hints)
    _inline_into_callers(hints)
    a0_0, a0_1, a1_0, a1_1, b0, b1, c0, c1 = pm[0:8]
    for j in range(nb):
        v = st[_GV + j]
        z0 = st[_GZ + 0 * _BLOCK + j]
        z1 = st[_GZ + 1 * _BLOCK + j]
        n0 = a0_0 * z0 + a0_1 * z1 + b0 * v
        n1 = a1_0 * z0 + a1_1 * z1 + b1 * v
        st[_GZ + 2 * _BLOCK + 0 * _BLOCK + j] = n0
        st[_GZ + 2 * _BLOCK + 1 * _BLOCK + j] = n1
        st[_GX + j] = c0 * n0 + c1 * n1


@njit(cache=True, nogil=True, error_model="numpy")
def step_2_even(st, nb, pm, hints):
    """Order 2: read the state from rows _GZ + 2 * _BLOCK, write it to rows _GZ."""
    literally(hints)
    _prefer_wide_vectors(hints)
    _inline_into_callers(hints)
    a0_0, a0_1, a1_0, a1_1, b0, b1, c0, c1 = pm[0:8]
    for j in range(nb):
        v = st[_GV + j]
        z0 = st[_GZ + 2 * _BLOCK + 0 * _BLOCK + j]
        z1 = st[_GZ + 2 * _BLOCK + 1 * _BLOCK + j]
        n0 = a0_0 * z0 + a0_1 * z1 + b0 * v
        n1 = a1_0 * z0 + a1_1 * z1 + b1 * v
        st[_GZ + 0 * _BLOCK + j] = n0
        st[_GZ + 1 * _BLOCK + j] = n1
        st[_GX + j] = c0 * n0 + c1 * n1


@njit(cache=True, nogil=True, error_model="numpy")
def step_3_odd(st, nb, pm, hints):
    """Order 3: read the state from rows _GZ, write it to rows _GZ + 3 * _BLOCK."""
    literally(hints)
    _prefer_wide_vectors(hints)
    _inline_into_callers(hints)
    a0_0, a0_1, a0_2, a1_0, a1_1, a1_2, a2_0, a2_1 = pm[0:8]
    a2_2, b0, b1, b2, c0, c1, c2 = pm[8:15]
    for j in range(nb):
        v = st[_GV + j]
        z0 = st[_GZ + 0 * _BLOCK + j]
        z1 = st[_GZ + 1 * _BLOCK + j]
        z2 = st[_GZ + 2 * _BLOCK + j]
        n0 = a0_0 * z0 + a0_1 * z1 + a0_2 * z2 + b0 * v
        n1 = a1_0 * z0 + a1_1 * z1 + a1_2 * z2 + b1 * v
        n2 = a2_0 * z0 + a2_1 * z1 + a2_2 * z2 + b2 * v
        st[_GZ + 3 * _BLOCK + 0 * _BLOCK + j] = n0
        st[_GZ + 3 * _BLOCK + 1 * _BLOCK + j] = n1
        st[_GZ + 3 * _BLOCK + 2 * _BLOCK + j] = n2
        st[_GX + j] = c0 * n0 + c1 * n1 + c2 * n2


@njit(cache=True, nogil=True, error_model="numpy")
def step_3_even(st, nb, pm, hints):
    """Order 3: read the state from rows _GZ + 3 * _BLOCK, write it to rows _GZ."""
    literally(hints)
    _prefer_wide_vectors(hints)
    _inline_into_callers(hints)
    a0_0, a0_1, a0_2, a1_0, a1_1, a1_2, a2_0, a2_1 = pm[0:8]
    a2_2, b0, b1, b2, c0, c1, c2 = pm[8:15]
    for j in range(nb):
        v = st[_GV + j]
        z0 = st[_GZ + 3 * _BLOCK + 0 * _BLOCK + j]
        z1 = st[_GZ + 3 * _BLOCK + 1 * _BLOCK + j]
        z2 = st[_GZ + 3 * _BLOCK + 2 * _BLOCK + j]
        n0 = a0_0 * z0 + a0_1 * z1 + a0_2 * z2 + b0 * v
        n1 = a1_0 * z0 + a1_1 * z1 + a1_2 * z2 + b1 * v
        n2 = a2_0 * z0 + a2_1 * z1 + a2_2 * z2 + b2 * v
        st[_GZ + 0 * _BLOCK + j] = n0
        st[_GZ + 1 * _BLOCK + j] = n1
        st[_GZ + 2 * _BLOCK + j] = n2
        st[_GX + j] = c0 * n0 + c1 * n1 + c2 * n2


@njit(cache=True, nogil=True, error_model="numpy")
def step_4_odd(st, nb, pm, hints):
    """Order 4: read the state from rows _GZ, write it to rows _GZ + 4 * _BLOCK."""
    literally(hints)
    _prefer_wide_vectors(hints)
    _inline_into_callers(hints)
    a0_0, a0_1, a0_2, a0_3, a1_0, a1_1, a1_2, a1_3 = pm[0:8]
    a2_0, a2_1, a2_2, a2_3, a3_0, a3_1, a3_2, a3_3 = pm[8:16]
    b0, b1, b2, b3, c0, c1, c2, c3 = pm[16:24]
    for j in range(nb):
        v = st[_GV + j]
        z0 = st[_GZ + 0 * _BLOCK + j]
        z1 = st[_GZ + 1 * _BLOCK + j]
        z2 = st[_GZ + 2 * _BLOCK + j]
        z3 = st[_GZ + 3 * _BLOCK + j]
        n0 = a0_0 * z0 + a0_1 * z1 + a0_2 * z2 + a0_3 * z3 + b0 * v
        n1 = a1_0 * z0 + a1_1 * z1 + a1_2 * z2 + a1_3 * z3 + b1 * v
        n2 = a2_0 * z0 + a2_1 * z1 + a2_2 * z2 + a2_3 * z3 + b2 * v
        n3 = a3_0 * z0 + a3_1 * z1 + a3_2 * z2 + a3_3 * z3 + b3 * v
        st[_GZ + 4 * _BLOCK + 0 * _BLOCK + j] = n0
        st[_GZ + 4 * _BLOCK + 1 * _BLOCK + j] = n1
        st[_GZ + 4 * _BLOCK + 2 * _BLOCK + j] = n2
        st[_GZ + 4 * _BLOCK + 3 * _BLOCK + j] = n3
        st[_GX + j] = c0 * n0 + c1 * n1 + c2 * n2 + c3 * n3


@njit(cache=True, nogil=True, error_model="numpy")
def step_4_even(st, nb, pm, hints):
    """Order 4: read the state from rows _GZ + 4 * _BLOCK, write it to rows _GZ."""
    literally(hints)
    _prefer_wide_vectors(hints)
    _inline_into_callers(hints)
    a0_0, a0_1, a0_2, a0_3, a1_0, a1_1, a1_2, a1_3 = pm[0:8]
    a2_0, a2_1, a2_2, a2_3, a3_0, a3_1, a3_2, a3_3 = pm[8:16]
    b0, b1, b2, b3, c0, c1, c2, c3 = pm[16:24]
    for j in range(nb):
        v = st[_GV + j]
        z0 = st[_GZ + 4 * _BLOCK + 0 * _BLOCK + j]
        z1 = st[_GZ + 4 * _BLOCK + 1 * _BLOCK + j]
        z2 = st[_GZ + 4 * _BLOCK + 2 * _BLOCK + j]
        z3 = st[_GZ + 4 * _BLOCK + 3 * _BLOCK + j]
        n0 = a0_0 * z0 + a0_1 * z1 + a0_2 * z2 + a0_3 * z3 + b0 * v
        n1 = a1_0 * z0 + a1_1 * z1 + a1_2 * z2 + a1_3 * z3 + b1 * v
        n2 = a2_0 * z0 + a2_1 * z1 + a2_2 * z2 + a2_3 * z3 + b2 * v
        n3 = a3_0 * z0 + a3_1 * z1 + a3_2 * z2 + a3_3 * z3 + b3 * v
        st[_GZ + 0 * _BLOCK + j] = n0
        st[_GZ + 1 * _BLOCK + j] = n1
        st[_GZ + 2 * _BLOCK + j] = n2
        st[_GZ + 3 * _BLOCK + j] = n3
        st[_GX + j] = c0 * n0 + c1 * n1 + c2 * n2 + c3 * n3


@njit(cache=True, nogil=True, error_model="numpy")
def step_8_odd(st, nb, pm, hints):
    """Order 8: read the state from rows _GZ, write it to rows _GZ + 8 * _BLOCK."""
    literally(hints)
    _prefer_wide_vectors(hints)
    _inline_into_callers(hints)
    a0_0, a0_1, a0_2, a0_3, a0_4, a0_5, a0_6, a0_7 = pm[0:8]
    a1_0, a1_1, a1_2, a1_3, a1_4, a1_5, a1_6, a1_7 = pm[8:16]
    a2_0, a2_1, a2_2, a2_3, a2_4, a2_5, a2_6, a2_7 = pm[16:24]
    a3_0, a3_1, a3_2, a3_3, a3_4, a3_5, a3_6, a3_7 = pm[24:32]
    a4_0, a4_1, a4_2, a4_3, a4_4, a4_5, a4_6, a4_7 = pm[32:40]
    a5_0, a5_1, a5_2, a5_3, a5_4, a5_5, a5_6, a5_7 = pm[40:48]
    a6_0, a6_1, a6_2, a6_3, a6_4, a6_5, a6_6, a6_7 = pm[48:56]
    a7_0, a7_1, a7_2, a7_3, a7_4, a7_5, a7_6, a7_7 = pm[56:64]
    b0, b1, b2, b3, b4, b5, b6, b7 = pm[64:72]
    c0, c1, c2, c3, c4, c5, c6, c7 = pm[72:80]
    for j in range(nb):
        v = st[_GV + j]
        z0 = st[_GZ + 0 * _BLOCK + j]
        z1 = st[_GZ + 1 * _BLOCK + j]
        z2 = st[_GZ + 2 * _BLOCK + j]
        z3 = st[_GZ + 3 * _BLOCK + j]
        z4 = st[_GZ + 4 * _BLOCK + j]
        z5 = st[_GZ + 5 * _BLOCK + j]
        z6 = st[_GZ + 6 * _BLOCK + j]
        z7 = st[_GZ + 7 * _BLOCK + j]
        n0 = a0_0 * z0 + a0_1 * z1 + a0_2 * z2 + a0_3 * z3 + a0_4 * z4 + a0_5 * z5 + a0_6 * z6 + a0_7 * z7 + b0 * v
        n1 = a1_0 * z0 + a1_1 * z1 + a1_2 * z2 + a1_3 * z3 + a1_4 * z4 + a1_5 * z5 + a1_6 * z6 + a1_7 * z7 + b1 * v
        n2 = a2_0 * z0 + a2_1 * z1 + a2_2 * z2 + a2_3 * z3 + a2_4 * z4 + a2_5 * z5 + a2_6 * z6 + a2_7 * z7 + b2 * v
        n3 = a3_0 * z0 + a3_1 * z1 + a3_2 * z2 + a3_3 * z3 + a3_4 * z4 + a3_5 * z5 + a3_6 * z6 + a3_7 * z7 + b3 * v
        n4 = a4_0 * z0 + a4_1 * z1 + a4_2 * z2 + a4_3 * z3 + a4_4 * z4 + a4_5 * z5 + a4_6 * z6 + a4_7 * z7 + b4 * v
        n5 = a5_0 * z0 + a5_1 * z1 + a5_2 * z2 + a5_3 * z3 + a5_4 * z4 + a5_5 * z5 + a5_6 * z6 + a5_7 * z7 + b5 * v
        n6 = a6_0 * z0 + a6_1 * z1 + a6_2 * z2 + a6_3 * z3 + a6_4 * z4 + a6_5 * z5 + a6_6 * z6 + a6_7 * z7 + b6 * v
        n7 = a7_0 * z0 + a7_1 * z1 + a7_2 * z2 + a7_3 * z3 + a7_4 * z4 + a7_5 * z5 + a7_6 * z6 + a7_7 * z7 + b7 * v
        st[_GZ + 8 * _BLOCK + 0 * _BLOCK + j] = n0
        st[_GZ + 8 * _BLOCK + 1 * _BLOCK + j] = n1
        st[_GZ + 8 * _BLOCK + 2 * _BLOCK + j] = n2
        st[_GZ + 8 * _BLOCK + 3 * _BLOCK + j] = n3
        st[_GZ + 8 * _BLOCK + 4 * _BLOCK + j] = n4
        st[_GZ + 8 * _BLOCK + 5 * _BLOCK + j] = n5
        st[_GZ + 8 * _BLOCK + 6 * _BLOCK + j] = n6
        st[_GZ + 8 * _BLOCK + 7 * _BLOCK + j] = n7
        st[_GX + j] = c0 * n0 + c1 * n1 + c2 * n2 + c3 * n3 + c4 * n4 + c5 * n5 + c6 * n6 + c7 * n7


@njit(cache=True, nogil=True, error_model="numpy")
def step_8_even(st, nb, pm, hints):
    """Order 8: read the state from rows _GZ + 8 * _BLOCK, write it to rows _GZ."""
    literally(hints)
    _prefer_wide_vectors(hints)
    _inline_into_callers(hints)
    a0_0, a0_1, a0_2, a0_3, a0_4, a0_5, a0_6, a0_7 = pm[0:8]
    a1_0, a1_1, a1_2, a1_3, a1_4, a1_5, a1_6, a1_7 = pm[8:16]
    a2_0, a2_1, a2_2, a2_3, a2_4, a2_5, a2_6, a2_7 = pm[16:24]
    a3_0, a3_1, a3_2, a3_3, a3_4, a3_5, a3_6, a3_7 = pm[24:32]
    a4_0, a4_1, a4_2, a4_3, a4_4, a4_5, a4_6, a4_7 = pm[32:40]
    a5_0, a5_1, a5_2, a5_3, a5_4, a5_5, a5_6, a5_7 = pm[40:48]
    a6_0, a6_1, a6_2, a6_3, a6_4, a6_5, a6_6, a6_7 = pm[48:56]
    a7_0, a7_1, a7_2, a7_3, a7_4, a7_5, a7_6, a7_7 = pm[56:64]
    b0, b1, b2, b3, b4, b5, b6, b7 = pm[64:72]
    c0, c1, c2, c3, c4, c5, c6, c7 = pm[72:80]
    for j in range(nb):
        v = st[_GV + j]
        z0 = st[_GZ + 8 * _BLOCK + 0 * _BLOCK + j]
        z1 = st[_GZ + 8 * _BLOCK + 1 * _BLOCK + j]
        z2 = st[_GZ + 8 * _BLOCK + 2 * _BLOCK + j]
        z3 = st[_GZ + 8 * _BLOCK + 3 * _BLOCK + j]
        z4 = st[_GZ + 8 * _BLOCK + 4 * _BLOCK + j]
        z5 = st[_GZ + 8 * _BLOCK + 5 * _BLOCK + j]
        z6 = st[_GZ + 8 * _BLOCK + 6 * _BLOCK + j]
        z7 = st[_GZ + 8 * _BLOCK + 7 * _BLOCK + j]
        n0 = a0_0 * z0 + a0_1 * z1 + a0_2 * z2 + a0_3 * z3 + a0_4 * z4 + a0_5 * z5 + a0_6 * z6 + a0_7 * z7 + b0 * v
        n1 = a1_0 * z0 + a1_1 * z1 + a1_2 * z2 + a1_3 * z3 + a1_4 * z4 + a1_5 * z5 + a1_6 * z6 + a1_7 * z7 + b1 * v
        n2 = a2_0 * z0 + a2_1 * z1 + a2_2 * z2 + a2_3 * z3 + a2_4 * z4 + a2_5 * z5 + a2_6 * z6 + a2_7 * z7 + b2 * v
        n3 = a3_0 * z0 + a3_1 * z1 + a3_2 * z2 + a3_3 * z3 + a3_4 * z4 + a3_5 * z5 + a3_6 * z6 + a3_7 * z7 + b3 * v
        n4 = a4_0 * z0 + a4_1 * z1 + a4_2 * z2 + a4_3 * z3 + a4_4 * z4 + a4_5 * z5 + a4_6 * z6 + a4_7 * z7 + b4 * v
        n5 = a5_0 * z0 + a5_1 * z1 + a5_2 * z2 + a5_3 * z3 + a5_4 * z4 + a5_5 * z5 + a5_6 * z6 + a5_7 * z7 + b5 * v
        n6 = a6_0 * z0 + a6_1 * z1 + a6_2 * z2 + a6_3 * z3 + a6_4 * z4 + a6_5 * z5 + a6_6 * z6 + a6_7 * z7 + b6 * v
        n7 = a7_0 * z0 + a7_1 * z1 + a7_2 * z2 + a7_3 * z3 + a7_4 * z4 + a7_5 * z5 + a7_6 * z6 + a7_7 * z7 + b7 * v
        st[_GZ + 0 * _BLOCK + j] = n0
        st[_GZ + 1 * _BLOCK + j] = n1
        st[_GZ + 2 * _BLOCK + j] = n2
        st[_GZ + 3 * _BLOCK + j] = n3
        st[_GZ + 4 * _BLOCK + j] = n4
        st[_GZ + 5 * _BLOCK + j] = n5
        st[_GZ + 6 * _BLOCK + j] = n6
        st[_GZ + 7 * _BLOCK + j] = n7
        st[_GX + j] = c0 * n0 + c1 * n1 + c2 * n2 + c3 * n3 + c4 * n4 + c5 * n5 + c6 * n6 + c7 * n7
