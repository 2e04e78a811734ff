"""Wall time of ``tuner run CONFIG`` as a user runs it, first and warm, and per engine.

Prints one JSON object. The command (``python -m tuner.cli run CONFIG --out
TMP --quiet``, default ``configs/baseline.yaml``) runs ``--repeat`` times in
fresh processes, each into a new temporary folder, timed from outside: process
start, imports, every engine, the output files.

* ``first_s``: the first run, which compiles the simulator's numba kernels if
  their cache is empty (with ``--cold`` it always is: the runs get a fresh,
  empty ``NUMBA_CACHE_DIR``);
* ``warm_s``: the later runs, which load the kernels from the cache; the
  target (issue 13) is a warm run within 20 s;
* ``engines``: each engine's wall time in every run, from its results.json,
  and the optuna engine's storage.

``benchmarks/bench_optuna.py`` measures the optuna engine against optuna's own
TPE. The machine's load varies between processes, so every run is kept, with
the range.

Run: ``python benchmarks/bench_run.py [--config configs/baseline.yaml] [--repeat 3] [--cold]``
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _machine import machine

ROOT = Path(__file__).resolve().parent.parent
TARGET_WARM_S = 20.0


def _run(config, out, env):
    """Seconds for one ``tuner run`` in a new process, and its results document."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "tuner.cli", "run", config, "--out", str(out),
                           "--quiet"], env=env, cwd=ROOT, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"tuner run exited {proc.returncode}: {proc.stderr.strip()}")
    return seconds, json.loads((out / "results.json").read_text())


def _range(values):
    return [min(values), max(values)] if values else None


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "configs" / "baseline.yaml"))
    parser.add_argument("--repeat", type=int, default=3, help="runs in all (the first included)")
    parser.add_argument("--cold", action="store_true",
                        help="start from an empty numba cache (a temporary NUMBA_CACHE_DIR)")
    args = parser.parse_args()
    if args.repeat < 2:
        parser.error("--repeat must be >= 2 (one first run and at least one warm run)")

    env = {**os.environ, "MPLBACKEND": "Agg"}
    runs, engines = [], {}
    with tempfile.TemporaryDirectory(prefix="tuner-bench-run-") as tmp:
        if args.cold:
            env["NUMBA_CACHE_DIR"] = str(Path(tmp) / "numba-cache")
        for i in range(args.repeat):
            seconds, doc = _run(args.config, Path(tmp) / f"run-{i}", env)
            runs.append(seconds)
            for e in doc["engines"]:
                entry = engines.setdefault(e["engine"], {"wall_time_s": [], "status": []})
                entry["wall_time_s"].append(e["wall_time_s"])
                entry["status"].append(e["status"])
                if "storage" in e["settings"]:
                    entry["storage"] = e["settings"]["storage"].split(":", 1)[0]
    warm = runs[1:]
    for entry in engines.values():
        entry["warm_range_s"] = _range(entry["wall_time_s"][1:])
    print(json.dumps({
        "machine": machine(),
        "config": args.config, "repeat": args.repeat, "cold_cache": args.cold,
        "numba_cache_dir": env.get("NUMBA_CACHE_DIR", "default (beside the sources)"),
        "first_s": runs[0], "warm_s": warm, "warm_range_s": _range(warm),
        "target_warm_s": TARGET_WARM_S, "warm_within_target": max(warm) <= TARGET_WARM_S,
        "engines": engines,
    }, indent=2))


if __name__ == "__main__":
    main()
