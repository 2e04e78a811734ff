"""Compile an exported C header with a harness and run it on the loop's inputs (the C
export tests of tests/test_structures.py and tests/test_schedule.py)."""

import shutil
import subprocess

import numpy as np

#: A C compiler on PATH, or None (the tests that need one skip).
CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")


def run_harness(header, harness, lines, tmp_path):
    """Write ``header`` as tuner_pid.h beside ``harness``, compile them (C99, warnings as
    errors, no floating-point contraction) and run the program on the input ``lines``;
    returns its output as a 2-D array (one row per sample)."""
    (tmp_path / "tuner_pid.h").write_text(header)
    (tmp_path / "harness.c").write_text(harness)
    exe = tmp_path / "harness"
    proc = subprocess.run([CC, "-std=c99", "-Wall", "-Werror", "-ffp-contract=off", "-O2",
                           "-o", str(exe), str(tmp_path / "harness.c")], capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stderr
    out = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True,
                         text=True, check=True)
    return np.loadtxt(out.stdout.splitlines(), ndmin=2)
