"""Wall time of ``tuner.tune`` (warm) per plant and structure, and of the plants study.

Prints one JSON object: for each plant of ``PLANTS`` (those of tests/test_design.py and
configs/plants.yaml's lag3) and each structure, the best of ``--repeat`` warm calls of
``tuner.tune`` (engine ``auto``, default settings), its IAE and Ms; with ``--plants``
also the wall time of ``tuner run configs/plants.yaml`` (every engine at its defaults)
in a fresh process. The targets (issue 20): PI <= 3 s, PID <= 10 s, the plants study
<= 2 minutes. The machine's load varies between runs: the JSON says what it was.

Run: ``python benchmarks/bench_tune.py [--repeat 3] [--plants]``
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import control
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
TARGETS_S = {"PI": 3.0, "PID": 10.0, "plants": 120.0}
# name: (continuous plant, input delay (s), controller step h (s))
PLANTS = {
    "lag3": (control.tf([1.0], [1.0, 3.0, 3.0, 1.0]), 0.0, 0.1),
    "lag-delay": (control.tf([1.0], [0.5, 1.5, 1.0]), 0.5, 0.05),
    "lag6": (control.tf([1.0], np.poly([-1.0] * 6)), 0.0, 0.2),
    "rhp-zero": (control.tf([-2.0, 1.0], [2.0, 3.0, 1.0]), 0.0, 0.1),
    "int-delay": (control.tf([2.0], [1.0, 0.0]), 0.3, 0.05),
    "dead": (control.tf([1.0], [0.5, 1.0]), 3.0, 0.1),
}


def _tune_times(repeat):
    import tuner
    from tuner.plant import Plant

    out = {}
    for name, (sys_, delay, h) in PLANTS.items():
        plant = Plant.from_control(sys_, delay=delay)
        for structure in ("PI", "PID"):
            tuner.tune(plant, structure, h=h)  # warm: kernels compiled, caches filled
            times, d = [], None
            for _ in range(repeat):
                t0 = time.perf_counter()
                d = tuner.tune(plant, structure, h=h)
                times.append(time.perf_counter() - t0)
            out[f"{name}/{structure}"] = {"best_s": min(times), "times_s": times, "iae": d.iae,
                                          "ms": d.ms, "status": d.status,
                                          "target_s": TARGETS_S[structure]}
    return out


def _plants_time():
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "tuner.cli", "run", "configs/plants.yaml",
                               "--out", str(Path(tmp) / "out"), "--quiet"], cwd=ROOT,
                              capture_output=True, text=True)
        seconds = time.perf_counter() - t0
        if proc.returncode != 0:
            raise RuntimeError(f"tuner run exited {proc.returncode}: {proc.stderr.strip()}")
        doc = json.loads((Path(tmp) / "out" / "results.json").read_text())
    return {"wall_s": seconds, "target_s": TARGETS_S["plants"],
            "engines_s": {k: v["wall_time_s"] for k, v in doc["engine_time"].items()}}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--plants", action="store_true", help="also time configs/plants.yaml")
    args = parser.parse_args()
    result = {"machine": machine(), "tune": _tune_times(args.repeat)}
    if args.plants:
        result["plants_study"] = _plants_time()
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
