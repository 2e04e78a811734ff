"""The generated plant steps are what the generator writes, and equal a plain loop."""

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


def test_plant_steps_file_is_generated():
    import importlib.util

    spec = importlib.util.spec_from_file_location("codegen", ROOT / "tuner" / "_codegen.py")
    codegen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(codegen)
    text = (ROOT / "tuner" / "_plant_steps.py").read_text()
    assert text == codegen.source(), "regenerate: python tuner/_codegen.py > tuner/_plant_steps.py"


@pytest.mark.parametrize("order", [1, 2, 4, 8])
def test_generated_step_is_the_state_space_update(order):
    from tuner import _plant_steps
    from tuner._rows import _BLOCK, _GV, _GX, _GZ
    from tuner._llvm_hints import NO_HINTS

    rng = np.random.default_rng(order)
    a, b, c = rng.normal(size=(order, order)), rng.normal(size=order), rng.normal(size=order)
    pm = tuple(np.concatenate([a.ravel(), b, c]))
    st = rng.normal(size=_GZ + 2 * order * _BLOCK)
    z = st[_GZ:_GZ + order * _BLOCK].reshape(order, _BLOCK).copy()
    v = st[_GV:_GV + _BLOCK].copy()
    nb = 37
    getattr(_plant_steps, f"step_{order}_odd")(st, nb, pm, NO_HINTS)
    z_new = a @ z[:, :nb] + np.outer(b, v[:nb])
    out = st[_GZ + order * _BLOCK:_GZ + 2 * order * _BLOCK].reshape(order, _BLOCK)[:, :nb]
    np.testing.assert_allclose(out, z_new, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(st[_GX:_GX + nb], c @ z_new, rtol=1e-13, atol=1e-13)
    # and back: the even step reads the second set of rows
    getattr(_plant_steps, f"step_{order}_even")(st, nb, pm, NO_HINTS)
    back = st[_GZ:_GZ + order * _BLOCK].reshape(order, _BLOCK)[:, :nb]
    np.testing.assert_allclose(back, a @ z_new + np.outer(b, v[:nb]), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ["simulator.py", "_plant_steps.py"])
def test_kernel_sources_carry_the_block_layout_stamp(name):
    # numba caches a kernel by its own file's source: a row layout change must
    # change that source too, or a stale kernel with the old offsets is loaded
    from tuner._rows import layout_stamp

    text = (ROOT / "tuner" / name).read_text()
    assert f"# block rows layout stamp {layout_stamp()} " in text, (
        f"the block rows changed: update the layout stamp comment in tuner/{name}")
