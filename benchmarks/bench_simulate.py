"""Throughput of the batch closed loop in paper mode.

Prints one JSON object: simulations per second on ``n`` random gain triples
(Kp in [0, 30], Ki in [0, 40], Kd in [0, 6]) with every metric, and with only the
paper's three criteria (what the baseline objective asks for), the number of samples per run,
the compile/first-call time (measured separately) and the scalar ``simulate``
latency after warm-up.

Run: ``python benchmarks/bench_simulate.py [--n 1000000] [--repeat 3]``
"""

import argparse
import json
import time

import numpy as np

from tuner import simulate, simulate_many


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1_000_000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    rng = np.random.default_rng(args.seed)
    kp = rng.uniform(0, 30, args.n)
    ki = rng.uniform(0, 40, args.n)
    kd = rng.uniform(0, 6, args.n)

    t0 = time.perf_counter()
    simulate_many(kp[:10], ki[:10], kd[:10])  # compile or load from cache
    first_call = time.perf_counter() - t0

    best = np.inf
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        batch = simulate_many(kp, ki, kd)
        best = min(best, time.perf_counter() - t0)

    # what an objective with the paper's three criteria asks the kernel for
    lean = ("overshoot", "settling_time", "steady_state_error")
    simulate_many(kp[:10], ki[:10], kd[:10], metrics=lean)
    best_lean = np.inf
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        simulate_many(kp, ki, kd, metrics=lean)
        best_lean = min(best_lean, time.perf_counter() - t0)

    simulate(10.8, 17.7, 3.2)
    lat = []
    for _ in range(50):
        t0 = time.perf_counter()
        simulate(10.8, 17.7, 3.2)
        lat.append(time.perf_counter() - t0)

    print(json.dumps({
        "sims_per_s": args.n / best,
        "sims_per_s_objective_metrics": args.n / best_lean,
        "steps": batch.settings.steps + 1,
        "n": args.n,
        "batch_seconds": best,
        "first_call_seconds": first_call,
        "scalar_simulate_ms_median": 1e3 * float(np.median(lat)),
        "diverged_fraction": float(np.mean(batch.diverged)),
    }))


if __name__ == "__main__":
    main()
