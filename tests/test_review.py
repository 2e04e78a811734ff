"""Regression tests from the review: bad input, numerical edge cases, output safety."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tuner import simulate, simulate_many
from tuner.cli import main

ROOT = Path(__file__).resolve().parent.parent


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _strict(text):
    def bad(token):
        raise ValueError(f"non-strict JSON token {token}")
    return json.loads(text, parse_constant=bad)


@pytest.mark.parametrize("content", ["", "t,ref\n"])
def test_csv_reference_without_rows_is_one_line_no_warning(tmp_path, content):
    # a header-only or empty CSV made numpy print a UserWarning (2 extra stderr lines)
    path = tmp_path / "ref.csv"
    path.write_text(content)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "tuner.cli", "simulate", "--scenario", "csv",
                           "--reference-csv", str(path), "--json"],
                          capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "reference_csv" in proc.stderr, proc.stderr
    assert proc.stdout == ""


def test_batch_overflowed_run_is_not_settled():
    # an overflow to NaN made the batch kernel count the NaN samples as inside the band:
    # settled=True and settling_time=0.03 s for a diverged run, unlike simulate()
    gains = [(1e300, 1e300, 1e300), (1e200, 17.7, 3.2), (1e10, 0.0, 0.0)]
    kp, ki, kd = (np.array(g) for g in zip(*gains))
    batch = simulate_many(kp, ki, kd)
    assert batch.diverged.all()
    assert not batch.settled.any()
    assert np.isnan(batch.metrics["settling_time"]).all()
    for i, g in enumerate(gains):
        m = simulate(*g).metrics
        assert m.diverged and not m.settled and m.settling_time is None
        assert bool(batch.settled[i]) == m.settled
