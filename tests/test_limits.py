"""Every input has a stated limit (tuner.limits), checked before the work starts (issue 26).

A larger input is bad input: exit 2, one line naming the file or key and the limit,
quickly, never a hang, a MemoryError or an overflow deep inside a computation.
"""

import contextlib
import io
import time

import numpy as np
import pytest

from tuner import limits, stability
from tuner.cli import main
from tuner.errors import InputError
from tuner.io import write_csv
from tuner.logs import log_from_arrays, read_log
from tuner.plant import Plant, PlantError
from tuner.stability import is_stable, spectral_radius


def _run(*argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def _refused(argv, *needles):
    t0 = time.perf_counter()
    code, out, err = _run(*argv)
    assert code == 2 and out == "" and err.count("\n") == 1, err
    assert "internal error" not in err and all(n in err for n in needles), err
    return time.perf_counter() - t0


def _margins(plant_file, *extra):
    return ["margins", "--kp", "1", "--ki", "0.5", "--kd", "0", "--plant", plant_file,
            "--integral", "trapezoid", *extra]


def test_a_50_mb_plant_file_is_refused_at_once(tmp_path):
    """A valid transfer function with a 50 MB den: margins hung (400 s, 3.9 GB and growing)."""
    path = tmp_path / "big.yaml"
    with path.open("w") as fh:
        fh.write("tf: {num: [1.0], den: [1.0")
        fh.write(", 1.0" * 10_000_000)
        fh.write("]}\n")
    assert path.stat().st_size > 50_000_000
    seconds = _refused(_margins(path), str(path), f"{limits.MAX_YAML_BYTES:,}", "tuner.limits")
    assert seconds < 5.0


def test_a_plant_mapping_beyond_the_largest_model_is_refused_before_it_is_built():
    den = [1.0] * (limits.MAX_MODEL_ORDER + 2)
    with pytest.raises(PlantError, match=rf"tf.den: order {limits.MAX_MODEL_ORDER + 1}; "):
        Plant.from_config({"tf": {"num": [1.0], "den": den}})
    with pytest.raises(PlantError, match="ss: order"):
        n = limits.MAX_MODEL_ORDER + 1
        Plant(a=np.eye(n), b=np.ones(n), c=np.ones(n))


def test_a_plant_beyond_the_simulators_order_names_the_plant_file(tmp_path):
    """The one plant error that did not name --plant FILE."""
    path = tmp_path / "p40.yaml"
    path.write_text(f"tf: {{num: [1.0], den: [{', '.join(['1.0'] * 41)}]}}\n")
    _refused(["simulate", "--plant", path, "--dt-kin", "0.01"], f"--plant {path}: ",
             f"40 states; the simulator takes plants of at most {limits.MAX_PLANT_ORDER}")


def test_a_delay_of_1000_s_is_refused_not_a_memory_error(tmp_path):
    """'internal error: MemoryError: Unable to allocate 74.5 GiB' (the lifted state)."""
    path = tmp_path / "d.yaml"
    path.write_text("tf: {num: [1.0], den: [1.0, 1.0]}\ndelay: 1000\n")
    for argv in (_margins(path), ["simulate", "--plant", path],
                 ["boundary", "--axis", "kp", "--ki", "0.5", "--kd", "0", "--plant", path]):
        _refused(argv, f"--plant {path}: delay: 1000 s is 50,000 plant steps",
                 f"at most {limits.MAX_DELAY_STEPS}")


def test_a_plant_whose_sampling_overflows_is_refused(tmp_path):
    """den [1e-300, 1, 1]: simulate exited 0 with every metric null, margins said numpy's
    'Array must not contain infs or NaNs'."""
    path = tmp_path / "o.yaml"
    path.write_text("tf: {num: [1.0], den: [1e-300, 1.0, 1.0]}\n")
    for argv in (["simulate", "--plant", path, "--dt-kin", "0.01"], _margins(path)):
        _refused(argv, f"--plant {path}: plant: sampling it at dt_kin", "overflows")


def test_the_lifted_state_has_its_limit(monkeypatch):
    monkeypatch.setattr(stability, "MAX_LIFTED_STATES", 12)
    stability._model_for.cache_clear()
    try:
        with pytest.raises(ValueError, match=r"the lifted loop has \d+ states .* at most 12"):
            spectral_radius(1.0, 0.5, 0.0, plant={"tf": {"num": [1.0], "den": [1.0, 1.0]},
                                                  "delay": 0.2}, dt_kin=0.02)
    finally:
        stability._model_for.cache_clear()


def test_long_delays_are_decided_in_chunks_of_bounded_memory(monkeypatch):
    """A batch on a loop with a long delay: the monodromy matrices of every point at once
    took n*n*points numbers; in chunks the answers are the same."""
    plant = {"tf": {"num": [1.0], "den": [1.0, 1.0]}, "delay": 0.3}
    kp = np.linspace(0.0, 20.0, 41)
    whole = spectral_radius(kp, 0.4, 0.1, plant=plant, dt_kin=0.02, integral="trapezoid")
    monkeypatch.setattr(stability, "_CHUNK_VALUES", 3 * 20 * 20)  # 3 points a chunk
    chunked = spectral_radius(kp, 0.4, 0.1, plant=plant, dt_kin=0.02, integral="trapezoid")
    assert np.array_equal(whole, chunked)
    stable = is_stable(kp, 0.4, 0.1, plant=plant, dt_kin=0.02, integral="trapezoid")
    assert np.array_equal(stable, whole < 1.0) and 0 < stable.sum() < kp.size


def _log_file(path, y_scale=1.0, n=100):
    t = 0.01 * np.arange(n)
    u = (t > 0.1).astype(float)
    write_csv(path, {"t": t, "u": u, "y": y_scale * np.cumsum(u) * 0.01})
    return path


def test_log_values_that_would_overflow_are_refused(tmp_path):
    """y near 1e300: ten overflow warnings, then 'internal error: OverflowError'."""
    path = _log_file(tmp_path / "big.csv", y_scale=1e300)
    model = tmp_path / "m.yaml"
    model.write_text("tf: {num: [20.0], den: [1.0, 20.0]}\n")
    for argv in (["identify", path, "--model", "fopdt"],
                 ["vrft", path, "--reference-model", model]):
        _refused(argv, f"{path}: line 13 (data row 12), column y: 1e+298 is beyond",
                 f"{limits.MAX_LOG_VALUE:g}")
    with pytest.raises(InputError, match="column u: -1e\\+101 is beyond"):
        log_from_arrays(0.1 * np.arange(12), np.full(12, -1e101), np.zeros(12))
    _log_file(tmp_path / "fine.csv", y_scale=1e90)
    read_log(tmp_path / "fine.csv")  # within the limit


def test_rows_and_bytes_of_a_table_have_their_limits(tmp_path, monkeypatch):
    path = _log_file(tmp_path / "log.csv", n=60)
    monkeypatch.setattr("tuner.logs.MAX_TABLE_ROWS", 50)
    with pytest.raises(InputError, match=f"{path}: 60 data rows; a table may hold at most 50"):
        read_log(path)
    monkeypatch.setattr("tuner.io.MAX_TABLE_BYTES", 100)
    size = path.stat().st_size
    with pytest.raises(InputError, match=f"{path}: {size:,} bytes; a log may hold at most 100"):
        read_log(path)


def test_a_reference_csv_beyond_the_limit_is_refused(tmp_path, monkeypatch):
    from tuner.settings import make_settings
    from tuner.simulator import simulate

    path = tmp_path / "ref.csv"
    path.write_text("t,ref\n" + "".join(f"{k},{1.0}\n" for k in range(50)))
    monkeypatch.setattr("tuner.loop.MAX_TABLE_BYTES", 100)
    with pytest.raises(ValueError, match=r"reference_csv: .*ref.csv: \d+ bytes; a reference"):
        simulate(1.0, 0.0, 0.0, settings=make_settings(reference_shape="csv",
                                                       reference_csv=str(path)))


def test_the_documented_limits_are_those_of_tuner_limits():
    """docs/plants.md and docs/data.md state the limits; they must not drift from the code."""
    from pathlib import Path

    docs = Path(__file__).resolve().parent.parent / "docs"
    plants, data = (" ".join((docs / name).read_text().split())  # lines joined
                    for name in ("plants.md", "data.md"))
    mib = f"{limits.MAX_YAML_BYTES >> 20} MiB of YAML"
    assert mib in plants and f"YAML files (plants, reference models, configs) of at most " \
        f"{limits.MAX_YAML_BYTES >> 20} MiB" in data
    assert f"at most {limits.MAX_MODEL_ORDER} states" in plants
    assert f"the simulator's loop at most {limits.MAX_PLANT_ORDER}" in plants
    assert f"the delay at most {limits.MAX_DELAY_STEPS} plant steps" in plants
    assert f"most {limits.MAX_LIFTED_STATES} states" in plants
    assert f"at most {limits.MAX_TABLE_BYTES >> 20} MiB and {limits.MAX_TABLE_ROWS:,} data rows" \
        in data
    assert f"magnitude at most {limits.MAX_LOG_VALUE:.0e}".replace("e+", "e") in data
