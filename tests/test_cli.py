import json
import math

import numpy as np
import pytest

from tuner.cli import main


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_simulate_json_keys_and_values(capsys):
    code, out, err = run(capsys, "simulate", "--kp", "10.8", "--ki", "17.7", "--kd", "3.2", "--json")
    assert code == 0 and err == ""
    data = json.loads(out)
    for key in ("overshoot", "peak_time", "settling_time", "rise_time", "steady_state_error",
                "iae", "ise", "itae", "peak_w", "settled", "diverged"):
        assert key in data
    assert round(data["overshoot"], 2) == 40.15 and data["settling_time"] == 9.03


def test_simulate_csv_full_precision_and_plot(capsys, tmp_path):
    csv, png = tmp_path / "run.csv", tmp_path / "run.png"
    code, _, _ = run(capsys, "simulate", "--csv", str(csv), "--plot", str(png), "--json")
    assert code == 0
    lines = csv.read_text().splitlines()
    assert lines[0] == "t,x,e,w" and len(lines) == 3002
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    from tuner import simulate

    res = simulate(10.8, 17.7, 3.2)
    assert np.array_equal(data[:, 1], res.x)  # %.17g round-trips exactly
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # never overwritten without --force
    code, _, err = run(capsys, "simulate", "--csv", str(csv))
    assert code == 2 and "already exists" in err and err.count("\n") == 1
    assert run(capsys, "simulate", "--csv", str(csv), "--force")[0] == 0


def test_simulate_unstable_json_is_strict(capsys):
    code, out, _ = run(capsys, "simulate", "--kd", "9", "--json")
    assert code == 0
    data = json.loads(out)  # no NaN/Infinity tokens
    assert data["settled"] is False and data["settling_time"] is None


@pytest.mark.parametrize("argv,needle", [
    (["simulate", "--h", "-0.01"], "h: must be > 0"),
    (["simulate", "--kp", "nan"], "--kp"),
    (["simulate", "--horizon", "abc"], "--horizon"),
    (["simulate", "--integral", "euler"], "integral"),
    (["simulate", "--bogus", "1"], "--bogus"),
    (["simulate", "--reference-shape", "csv"], "reference_csv"),
    (["simulate", "--csv", "/nonexistent/dir/x.csv"], "does not exist"),
    (["run", "/nonexistent.yaml"], "no such file"),
    (["run", "configs"], "is a directory"),
    (["validate"], "config"),
    (["frobnicate"], "frobnicate"),
])
def test_bad_input_exit_2_one_line(capsys, argv, needle):
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert needle in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_validate_ok(capsys):
    code, out, _ = run(capsys, "validate", "configs/baseline.yaml")
    assert code == 0 and "ok" in out


def test_internal_error_exit_1(capsys, monkeypatch):

    def boom(*a, **k):
        raise RuntimeError("kaboom")

    import tuner.simulator

    monkeypatch.setattr(tuner.simulator, "simulate", boom)
    code, _, err = run(capsys, "simulate")
    assert code == 1 and "kaboom" in err and "Traceback" not in err
    code, _, err = run(capsys, "--debug", "simulate")
    assert code == 1 and "Traceback" in err


def test_finite_float_parser():
    from tuner.cli import _finite_float

    assert _finite_float("1e-3") == 1e-3
    for bad in ("inf", "nan", "x"):
        with pytest.raises(Exception):
            _finite_float(bad)
    assert math.isfinite(_finite_float("-5"))


def test_debug_goes_anywhere_on_the_line(capsys):
    """"rerun with --debug" works wherever the flag is put, before or after the command."""
    for argv in (["--debug", "simulate", "--kp", "1", "--ki", "0", "--kd", "0", "--horizon", "1"],
                 ["simulate", "--kp", "1", "--ki", "0", "--kd", "0", "--horizon", "1", "--debug"]):
        assert main(argv) == 0
        assert "unrecognized" not in capsys.readouterr().err
