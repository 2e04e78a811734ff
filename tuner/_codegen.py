"""Generate ``tuner/_plant_steps.py``: the plant's state-space step, one function per order.

``python tuner/_codegen.py > tuner/_plant_steps.py`` writes it (run as a
script: importing the package needs the generated file); a test checks the
committed file equals this output. Written out, the step keeps the plant's
coefficients in scalar locals and every state in its own fixed row of the block
state, which is what lets LLVM vectorise the loop over a block's triples (the
same loops written with ``range(nz)`` and tuple indexing compiled to scalar code
that indexed the tuple through memory, 10-100x slower).
"""

import importlib.util
import sys
from pathlib import Path

__all__ = ["ORDERS", "source"]

#: Plant orders with a step of their own (a plant takes the smallest that fits). Three
#: states have their own: padded to four, the plant pass did 16 products for 9
#: (3-state plants at 0.31-0.33x paper mode).
ORDERS = (1, 2, 3, 4, 8)


def _step(nz, name, z_in, z_out):
    coef = ([f"a{i}_{q}" for i in range(nz) for q in range(nz)] + [f"b{i}" for i in range(nz)]
            + [f"c{i}" for i in range(nz)])
    lines = [
        "",
        "",
        "@njit(cache=True, nogil=True, error_model=\"numpy\")",
        f"def {name}(st, nb, pm, hints):",
        f'    """Order {nz}: read the state from rows {z_in}, write it to rows {z_out}."""',
        "    literally(hints)",
        "    _prefer_wide_vectors(hints)",
        "    _inline_into_callers(hints)",
    ]
    # unpack the coefficients a few per line
    for start in range(0, len(coef), 8):
        part = coef[start:start + 8]
        lines.append(f"    {', '.join(part)} = pm[{start}:{start + len(part)}]" if len(part) > 1
                     else f"    {part[0]} = pm[{start}]")
    lines += ["    for j in range(nb):", "        v = st[_GV + j]"]
    lines += [f"        z{q} = st[{z_in} + {q} * _BLOCK + j]" for q in range(nz)]
    for i in range(nz):
        terms = [f"a{i}_{q} * z{q}" for q in range(nz)] + [f"b{i} * v"]
        lines.append(f"        n{i} = " + " + ".join(terms))
    lines += [f"        st[{z_out} + {i} * _BLOCK + j] = n{i}" for i in range(nz)]
    lines.append("        st[_GX + j] = " + " + ".join(f"c{i} * n{i}" for i in range(nz)))
    return lines


def _layout_stamp():
    # by path: run as a script, the package cannot be imported before this file exists
    spec = importlib.util.spec_from_file_location("_rows", Path(__file__).with_name("_rows.py"))
    rows = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rows)
    return rows.layout_stamp()


def source():
    """The text of ``tuner/_plant_steps.py``."""
    lines = [
        '"""The plant\'s state-space step over a block, per plant order (generated).',
        "",
        "Do not edit: ``python tuner/_codegen.py > tuner/_plant_steps.py`` writes this file",
        "(see :mod:`tuner._codegen`). ``step_<n>_odd`` reads the state from the first set",
        "of rows and writes the second, ``step_<n>_even`` the other way round; ``pm``",
        "holds ``A`` by rows, ``B`` and ``C``. Each computes ``z' = A z + B v`` and",
        "``y = C z'`` for the triples of one block; ``hints`` as in :mod:`tuner._llvm_hints`.",
        '"""',
        "",
        "from numba import literally, njit",
        "",
        "from tuner._llvm_hints import _inline_into_callers, _prefer_wide_vectors",
        "from tuner._rows import _BLOCK, _GV, _GX, _GZ",
        "",
        f"# block rows layout stamp {_layout_stamp()} (see tuner._rows.layout_stamp)",
        "",
        "__all__ = [" + ", ".join(f'"step_{n}_{p}"' for n in ORDERS for p in ("even", "odd")) + "]",
    ]
    for nz in ORDERS:
        a, b = "_GZ", f"_GZ + {nz} * _BLOCK"
        lines += _step(nz, f"step_{nz}_odd", a, b)
        lines += _step(nz, f"step_{nz}_even", b, a)
    return "\n".join(lines) + "\n"


if __name__ == "__main__":  # python tuner/_codegen.py > tuner/_plant_steps.py
    sys.stdout.write(source())
