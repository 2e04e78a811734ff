"""Experiment logs (tuner.logs): reading, checks, one-line errors."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tuner.errors import InputError
from tuner.io import write_csv
from tuner.logs import (MIN_ROWS, SAMPLING_TOLERANCE, ExperimentLog, as_log, log_from_arrays,
                        read_log)


def _write(tmp_path, text, name="log.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _rows(n=12, dt=0.1, start=0.0):
    return [f"{start + k * dt!r},{float(np.sin(k))!r},{float(np.cos(k))!r}" for k in range(n)]


def test_reads_columns_in_any_order_and_the_reference(tmp_path):
    lines = [f"{k * 0.05!r},{k!r},{2 * k!r},{3 * k!r}" for k in range(15)]
    log = read_log(_write(tmp_path, "y, t ,r,u\n" + "\n".join(lines) + "\n"))
    k = np.arange(15)
    assert np.array_equal(log.y, k * 0.05) and np.array_equal(log.t, k.astype(float))
    assert np.array_equal(log.r, 2.0 * k) and np.array_equal(log.u, 3.0 * k)
    assert log.dt == 1.0 and len(log) == 15 and log.path.name == "log.csv"


def test_open_loop_log_has_no_reference_and_is_frozen(tmp_path):
    log = read_log(_write(tmp_path, "t,u,y\n" + "\n".join(_rows()) + "\n"))
    assert log.r is None
    assert log.dt == 0.1  # mean step rounded to 12 digits: 1.1/11 is not 0.1 in binary
    with pytest.raises(dataclasses.FrozenInstanceError):
        log.dt = 1.0
    with pytest.raises(ValueError):
        log.y[0] = 5.0  # arrays are read-only


def test_blank_lines_are_skipped_but_counted_in_line_numbers(tmp_path):
    rows = _rows()
    rows[5] = "0.5,abc,1"
    text = "t,u,y\n\n" + "\n".join(rows[:3]) + "\n\n" + "\n".join(rows[3:]) + "\n"
    with pytest.raises(InputError) as err:
        read_log(_write(tmp_path, text))
    # header line 1, blank line 2, rows 1-3 on lines 3-5, blank line 6, rows 4-6 on lines 7-9
    assert "line 9 (data row 6), column u: not a number ('abc')" in str(err.value)


@pytest.mark.parametrize("edit,needle", [
    (lambda r: r.__setitem__(4, "0.4,nan,1"), "line 6 (data row 5), column u: not a finite number ('nan')"),
    (lambda r: r.__setitem__(4, "0.4,1,inf"), "line 6 (data row 5), column y: not a finite number"),
    (lambda r: r.__setitem__(2, "0.2,1,hello"), "line 4 (data row 3), column y: not a number ('hello')"),
    (lambda r: r.__setitem__(2, "0.2,,1"), "line 4 (data row 3), column u: empty field"),
    (lambda r: r.__setitem__(3, "0.3,1"), "line 5 (data row 4): 2 field(s) where the header names 3"),
    (lambda r: r.__setitem__(6, "0.5,1,1"), "line 8 (data row 7), column t: time does not increase"),
    (lambda r: r.__setitem__(6, "0.45,1,1"), "line 8 (data row 7), column t: time does not increase"),
    (lambda r: r.__setitem__(6, "0.61,1,1"), "line 8 (data row 7), column t: irregular sampling"),
    (lambda r: r.__delitem__(6), "line 8 (data row 7), column t: irregular sampling"),
])
def test_bad_rows_name_line_row_and_column(tmp_path, edit, needle):
    rows = _rows(14)
    edit(rows)
    with pytest.raises(InputError) as err:
        read_log(_write(tmp_path, "t,u,y\n" + "\n".join(rows) + "\n"))
    msg = str(err.value)
    assert needle in msg and "\n" not in msg and msg.startswith(str(tmp_path / "log.csv"))


@pytest.mark.parametrize("text,needle", [
    ("", "empty file"),
    ("\n\n", "empty file"),
    ("t,u,y\n", f"0 data row(s); a log needs at least {MIN_ROWS}"),
    ("t,u,y\n" + "\n".join(_rows(MIN_ROWS - 1)), f"9 data row(s); a log needs at least {MIN_ROWS}"),
    ("t,u,y,w\n" + "\n".join(r + ",1" for r in _rows()), "line 1: unknown column(s) 'w'"),
    ("t,u\n" + "\n".join(r.rsplit(",", 1)[0] for r in _rows()), "line 1: missing column(s) y"),
    ("t,u,y,y\n" + "\n".join(r + ",1" for r in _rows()), "line 1: column 'y' appears twice"),
    ("\nt,u,y\n" + "\n".join(_rows()), "line 1: empty"),
])
def test_bad_files_are_one_line_errors(tmp_path, text, needle):
    with pytest.raises(InputError) as err:
        read_log(_write(tmp_path, text))
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_log(tmp_path / "nope.csv")
    with pytest.raises(InputError, match="is a directory"):
        read_log(tmp_path)


def test_irregular_sampling_tolerance_is_relative_to_the_step(tmp_path):
    dt = 0.01
    t = dt * np.arange(20)
    ok, bad = t.copy(), t.copy()
    ok[7] += 0.4 * SAMPLING_TOLERANCE * dt   # moves two steps by 0.4 tol: accepted
    bad[7] += 2.0 * SAMPLING_TOLERANCE * dt  # by 2 tol: the step into row 8 is flagged
    assert log_from_arrays(ok, t, t).dt == dt
    with pytest.raises(InputError, match=r"row 8, column t: irregular sampling"):
        log_from_arrays(bad, t, t)


@settings(max_examples=40)
@given(n=st.integers(MIN_ROWS, 60), start=st.floats(-1e3, 1e3),
       dt=st.floats(1e-4, 10.0), seed=st.integers(0, 2**32 - 1), closed=st.booleans())
def test_round_trip_through_write_csv(tmp_path_factory, n, start, dt, seed, closed):
    rng = np.random.default_rng(seed)
    t = start + dt * np.arange(n)
    cols = {"t": t, "u": rng.normal(size=n), "y": rng.normal(size=n) * 1e6}
    if closed:
        cols["r"] = rng.normal(size=n)
    path = tmp_path_factory.mktemp("log") / "log.csv"
    write_csv(path, cols)
    log = read_log(path)
    for name, values in cols.items():
        assert np.array_equal(getattr(log, name), values)  # %.17g round-trips exactly
    assert (log.r is None) == (not closed)
    assert log.dt == pytest.approx(dt, rel=1e-9)


def test_arrays_are_checked_like_files():
    t = np.arange(12.0)
    log = log_from_arrays(t, t, t, r=t)
    assert isinstance(log, ExperimentLog) and log.dt == 1.0 and log.path is None
    y = t.copy()
    y[3] = np.nan
    with pytest.raises(InputError, match=r"^log: row 4, column y: not a finite number"):
        log_from_arrays(t, t, y)
    with pytest.raises(InputError, match="columns differ in length"):
        log_from_arrays(t, t[:-1], t)
    with pytest.raises(InputError, match="column u: must be one-dimensional"):
        log_from_arrays(t, np.ones((12, 2)), t)
    with pytest.raises(InputError, match="column u: not an array of numbers"):
        log_from_arrays(t, ["a"] * 12, t)
    with pytest.raises(InputError, match="row 2, column t: time does not increase"):
        log_from_arrays(np.zeros(12), t, t)


def test_as_log_takes_logs_and_paths(tmp_path):
    path = _write(tmp_path, "t,u,y\n" + "\n".join(_rows()) + "\n")
    log = read_log(path)
    assert as_log(log) is log
    for given_path in (path, str(path)):
        assert np.array_equal(as_log(given_path).y, log.y)
    with pytest.raises(TypeError, match="instrument: expected an ExperimentLog or a path"):
        as_log(np.zeros(3), "instrument")


# -- wording (issue 26) --------------------------------------------------------------

def test_a_utf8_byte_order_mark_is_not_part_of_the_first_column(tmp_path):
    """Spreadsheets write one; it was refused as the column '\\ufefft'."""
    path = tmp_path / "bom.csv"
    rows = "".join(f"{0.1 * k:.6g},1,{0.1 * k:.6g}\n" for k in range(MIN_ROWS))
    path.write_bytes(b"\xef\xbb\xbf" + f"t,u,y\n{rows}".encode())
    log = read_log(path)
    assert len(log) == MIN_ROWS and log.dt == 0.1


def test_an_offset_time_axis_is_explained_as_float_resolution(tmp_path):
    """t = 1e9 + k*0.01: refused as irregular sampling where the cause is that a double
    holds 1e9 only to 1.2e-7 s."""
    path = tmp_path / "epoch.csv"
    t = 1e9 + 0.01 * np.arange(50)
    write_csv(path, {"t": t, "u": np.ones(50), "y": np.zeros(50)})
    with pytest.raises(InputError) as err:
        read_log(path)
    msg = str(err.value)
    assert f"column t: times near 1e+09 s are stored to {np.spacing(t.max()):.3g} s" in msg
    assert "t - t[0]" in msg and "irregular" not in msg
    write_csv(path, {"t": 0.01 * np.arange(50), "u": np.ones(50), "y": np.zeros(50)}, force=True)
    assert read_log(path).dt == 0.01  # the same samples, logged from the start


@pytest.mark.parametrize("t", [
    np.array([0.0, 0.1, 0.2, 0.2, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1]),   # not increasing
    np.array([0.0, 0.1, 0.2, 0.3, 0.45, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1]),  # irregular
])
def test_time_errors_show_plain_numbers(tmp_path, t):
    """'time does not increase (np.float64(0.5) after ...)': numpy's repr leaked."""
    for make in (lambda: log_from_arrays(t, np.ones(t.size), np.zeros(t.size)),
                 lambda: read_log(write_csv(tmp_path / "t.csv",
                                            {"t": t, "u": np.ones(t.size), "y": np.zeros(t.size)},
                                            force=True) or tmp_path / "t.csv")):
        with pytest.raises(InputError) as err:
            make()
        assert "np." not in str(err.value) and "float64" not in str(err.value), str(err.value)
