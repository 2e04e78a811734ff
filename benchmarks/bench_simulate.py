"""Throughput of the batch closed loop in paper mode.

Prints one JSON object. ``sims_per_s`` is simulations per second on ``n``
random gain triples (Kp in [0, 30], Ki in [0, 40], Kd in [0, 6]) computing the
metrics issue 2 asks of ``simulate_many`` (``REQUIRED``: overshoot, settling
time, steady-state error, IAE and peak |w|, plus the diverged and settled
flags, which always come). Beside it: the same with only the paper's three criteria
(what the baseline objective asks for) and with every metric, the number of
samples per run, the compile/first-call time (measured separately, per metric
set; the first, for the required set, comes after one untimed full-size run),
numba's thread count and the scalar ``simulate`` latency after warm-up.

Run: ``python benchmarks/bench_simulate.py [--n 1000000] [--repeat 5]``
"""

import argparse
import json
import time

import numba
import numpy as np

from tuner import simulate, simulate_many

REQUIRED = ("overshoot", "settling_time", "steady_state_error", "iae", "peak_w")
OBJECTIVE = ("overshoot", "settling_time", "steady_state_error")


def _best_time(kp, ki, kd, metrics, repeat):
    t0 = time.perf_counter()
    simulate_many(kp[:100], ki[:100], kd[:100], metrics=metrics)  # compile or load from cache
    first_call = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        batch = simulate_many(kp, ki, kd, metrics=metrics)
        best = min(best, time.perf_counter() - t0)
    return best, first_call, batch


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1_000_000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    rng = np.random.default_rng(args.seed)
    kp = rng.uniform(0, 30, args.n)
    ki = rng.uniform(0, 40, args.n)
    kd = rng.uniform(0, 6, args.n)

    # one untimed full-size run: the thread pool, first-touch memory and the CPU
    # clock settle (the first full-size call measured up to 2x slower here)
    t0 = time.perf_counter()
    simulate_many(kp[:100], ki[:100], kd[:100], metrics=REQUIRED)  # compile or load from cache
    first_call = time.perf_counter() - t0
    simulate_many(kp, ki, kd, metrics=REQUIRED)
    best, _, batch = _best_time(kp, ki, kd, REQUIRED, args.repeat)
    best_lean, first_lean, _ = _best_time(kp, ki, kd, OBJECTIVE, args.repeat)
    best_all, first_all, _ = _best_time(kp, ki, kd, None, args.repeat)

    simulate(10.8, 17.7, 3.2)
    lat = []
    for _ in range(50):
        t0 = time.perf_counter()
        simulate(10.8, 17.7, 3.2)
        lat.append(time.perf_counter() - t0)

    print(json.dumps({
        "sims_per_s": args.n / best,
        "metrics": list(REQUIRED),
        "sims_per_s_objective_metrics": args.n / best_lean,
        "sims_per_s_all_metrics": args.n / best_all,
        "steps": batch.settings.steps + 1,
        "n": args.n,
        "batch_seconds": best,
        "first_call_seconds": {"required": first_call, "objective": first_lean, "all": first_all},
        "threads": numba.get_num_threads(),
        "scalar_simulate_ms_median": 1e3 * float(np.median(lat)),
        "diverged_fraction": float(np.mean(batch.diverged)),
    }))


if __name__ == "__main__":
    main()
