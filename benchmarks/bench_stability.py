"""Throughput of the exact stability test ``tuner.stability.is_stable``.

Prints one JSON object: points per second of ``is_stable`` on ``n`` random gain
triples (Kp in [0, 30], Ki in [0, 40], Kd in [0, 6]; paper mode unless
``--consistent``), the compile/first-call time measured separately, the stable
fraction, and the scalar ``spectral_radius`` latency; then the same rate for
the plants of ``bench_simulate.py`` (``plants``: r/s alone and with 1 to 3 lags of 50 ms,
and one with a delay; issue 10 asks at least 1 M points/s for 4 states);
``against_plain``: ``is_stable`` against the plain vectorised Schur-Cohn reference of
``benchmarks/_plain.py`` (the same polynomial and verdicts, written straightforwardly),
interleaved, best of ``--repeat``, on numba's threads and on one thread, as
``ratio_to_plain`` (tuner's throughput over the plain kernel's); ``machine``: the CPU
model and vector flags.

Run: ``python benchmarks/bench_stability.py [--n 1000000] [--repeat 5] [--plain-only]``
"""

import argparse
import json
import time

import numba
import numpy as np

from _machine import machine
from _plain import interleaved
from _plain import is_stable as plain_is_stable
from bench_simulate import _plants
from tuner.settings import make_settings
from tuner.stability import _build_model, is_stable, spectral_radius


def _best(repeat, fn, *args, **kwargs):
    """The fastest of ``repeat`` calls, in seconds, and the last call's result."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        best = min(best, time.perf_counter() - t0)
    return best, out


def _against_plain(kp, ki, kd, settings, repeat):
    """``is_stable`` against the plain Schur-Cohn kernel, per thread count."""
    s = make_settings(**settings)
    model = _build_model(s)  # the fitted polynomial both evaluate
    default = numba.get_num_threads()
    out = {}
    try:
        for threads in dict.fromkeys((default, 1)):
            numba.set_num_threads(threads)
            best, res = interleaved({"tuner": lambda: is_stable(kp, ki, kd, settings=s),
                                     "plain": lambda: plain_is_stable(kp, ki, kd, model, s)},
                                    repeat)
            out[f"{threads} thread{'s' if threads > 1 else ''}"] = {
                "points_per_s": kp.shape[0] / best["tuner"],
                "plain_points_per_s": kp.shape[0] / best["plain"],
                "ratio_to_plain": best["plain"] / best["tuner"],
                "same_verdicts": bool(np.array_equal(res["tuner"], res["plain"]))}
    finally:
        numba.set_num_threads(default)
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1_000_000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--consistent", action="store_true", help="dt_kin = h instead of paper mode")
    parser.add_argument("--plain-only", action="store_true",
                        help="only is_stable against the plain Schur-Cohn kernel")
    args = parser.parse_args()
    settings = {"dt_kin": 0.01} if args.consistent else {}

    rng = np.random.default_rng(args.seed)
    kp = rng.uniform(0, 30, args.n)
    ki = rng.uniform(0, 40, args.n)
    kd = rng.uniform(0, 6, args.n)
    if args.plain_only:
        print(json.dumps({"machine": machine(), "n": args.n, "settings": settings or "paper",
                          "against_plain": _against_plain(kp, ki, kd, settings, args.repeat)}))
        return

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

    against_plain = _against_plain(kp, ki, kd, settings, args.repeat)
    print(json.dumps({
        "machine": machine(),
        "points_per_s": args.n / best,
        "n": args.n,
        "batch_seconds": best,
        "first_call_seconds": first_call,
        "stable_fraction": float(np.mean(stable)),
        "scalar_spectral_radius_ms_median": 1e3 * float(np.median(lat)),
        "settings": settings or "paper",
        "plants": plants,
        "against_plain": against_plain,
    }))


if __name__ == "__main__":
    main()
