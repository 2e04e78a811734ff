"""Throughput of the exact stability test ``tuner.stability.is_stable``.

Prints one JSON object: points per second of ``is_stable`` on ``n`` random gain
triples (Kp in [0, 30], Ki in [0, 40], Kd in [0, 6]; paper mode unless
``--consistent``), the compile/first-call time measured separately, the stable
fraction, and the scalar ``spectral_radius`` latency; then the same rate for
the plants of ``bench_simulate.py`` (``plants``: r/s alone and with 1 to 3 lags of 50 ms,
and one with a delay; issue 10 asks at least 1 M points/s for 4 states).

Run: ``python benchmarks/bench_stability.py [--n 1000000] [--repeat 5]``
"""

import argparse
import json
import time

import numpy as np

from bench_simulate import _plants
from tuner.stability import is_stable, spectral_radius


def _best(repeat, fn, *args, **kwargs):
    """The fastest of ``repeat`` calls, in seconds, and the last call's result."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        best = min(best, time.perf_counter() - t0)
    return best, out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1_000_000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--consistent", action="store_true", help="dt_kin = h instead of paper mode")
    args = parser.parse_args()
    settings = {"dt_kin": 0.01} if args.consistent else {}

    rng = np.random.default_rng(args.seed)
    kp = rng.uniform(0, 30, args.n)
    ki = rng.uniform(0, 40, args.n)
    kd = rng.uniform(0, 6, args.n)

    t0 = time.perf_counter()
    is_stable(kp[:10], ki[:10], kd[:10], **settings)  # compile or load from cache
    first_call = time.perf_counter() - t0

    best, stable = _best(args.repeat, is_stable, kp, ki, kd, **settings)

    plants = {}
    for name, plant in _plants().items():  # the plants bench_simulate.py times
        with_plant = {**settings, **plant}
        is_stable(kp[:10], ki[:10], kd[:10], **with_plant)
        seconds, stable_p = _best(args.repeat, is_stable, kp, ki, kd, **with_plant)
        plants[name] = {"points_per_s": args.n / seconds,
                        "stable_fraction": float(np.mean(stable_p))}

    lat = []
    for _ in range(50):
        t0 = time.perf_counter()
        spectral_radius(10.8, 17.7, 3.2, **settings)
        lat.append(time.perf_counter() - t0)

    print(json.dumps({
        "points_per_s": args.n / best,
        "n": args.n,
        "batch_seconds": best,
        "first_call_seconds": first_call,
        "stable_fraction": float(np.mean(stable)),
        "scalar_spectral_radius_ms_median": 1e3 * float(np.median(lat)),
        "settings": settings or "paper",
        "plants": plants,
    }))


if __name__ == "__main__":
    main()
