"""Wall time of one 400 x 400 stability map with simulated metrics, CSV and PNG.

Prints JSON: compute seconds (exact test + simulation of every cell) and total
seconds including writing map.csv, map.png and map.json.
Run: ``python benchmarks/bench_map.py [--points 400]``
"""

import argparse
import json
import tempfile
import time
from pathlib import Path

from _machine import machine
from tuner.maps import compute_map, write_map
from tuner.settings import SimulationSettings


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=400)
    args = parser.parse_args()
    s = SimulationSettings()
    compute_map("warm", "kp", (0, 30), 8, "kd", (0, 6), 8, {"ki": 17.7}, s)  # compile/load
    t0 = time.perf_counter()
    gm = compute_map("kp-kd", "kp", (0, 30), args.points, "kd", (0, 6), args.points,
                     {"ki": 17.7}, s)
    t1 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        write_map(gm, Path(tmp) / "kp-kd", marks=[("paper gains", {"kp": 10.8, "ki": 17.7, "kd": 3.2})])
    t2 = time.perf_counter()
    print(json.dumps({"machine": machine(), "points": args.points ** 2,
                      "compute_seconds": t1 - t0,
                      "total_seconds": t2 - t0, "cells_per_s": args.points ** 2 / (t1 - t0)}))


if __name__ == "__main__":
    main()
