"""Throughput of the batch closed loop: paper mode, each loop feature, other plants.

Prints one JSON object. ``sims_per_s`` is simulations per second on ``n``
random gain triples (Kp in [0, 30], Ki in [0, 40], Kd in [0, 6]) in paper mode,
computing the metrics issue 2 asks of ``simulate_many`` (``REQUIRED``:
overshoot, settling time, steady-state error, IAE and peak |w|, plus the
diverged and settled flags, which always come). Beside it:

* the same with only the paper's three criteria (``OBJECTIVE``, what the
  baseline objective asks for) and with every metric;
* ``features``: each loop feature (saturation with clamping and with
  back-calculation, rate limit, motor lag, derivative filter, noise, a
  disturbance, derivative on measurement, and combinations) and
  ``plants``: other plants of 1 to 4 states (python-control transfer
  functions, one with an input delay), each for the ``REQUIRED`` and ``OBJECTIVE``
  sets, as simulations per second and as the ratio to paper mode measured in the
  same process right before it (issue 13 asks >= 0.5 for the features, issue 10
  >= 0.3 for plants of up to 4 states);
* the first-call time of each (compile, or load from numba's cache), numba's
  thread count and the scalar ``simulate`` latency after warm-up;
* ``against_plain``: paper mode against the plain reference kernel of
  ``benchmarks/_plain.py`` (the same loop and numbers, written straightforwardly),
  for both metric sets, on numba's threads and on one thread, as ``ratio_to_plain``
  (tuner's throughput over the plain kernel's; ``same_numbers`` checks the outputs);
* ``machine``: the CPU model and vector flags; ``hints``: the code-generation hints
  the kernels were compiled with on this CPU (``tuner._hints``).

The machine's speed varies between processes; ratios are measured back to back,
interleaved, best of ``--repeat``.

Run: ``python benchmarks/bench_simulate.py [--n 1000000] [--repeat 5] [--quick | --plain-only]``
(``--quick`` measures the features and plants on n/10 triples; ``--plain-only`` only
the comparison with the plain kernel).
"""

import argparse
import json
import time

import control
import numba
import numpy as np

from _machine import machine
from _plain import interleaved, paper_metrics
from tuner import simulate, simulate_many
from tuner._hints import FAMILIES, chosen
from tuner._llvm_hints import hint_names
from tuner.settings import make_settings

REQUIRED = ("overshoot", "settling_time", "steady_state_error", "iae", "peak_w")
OBJECTIVE = ("overshoot", "settling_time", "steady_state_error")

FEATURES = {
    "saturation (clamping)": {"w_max": 15.0},
    "saturation (back-calculation)": {"w_max": 15.0, "anti_windup": "back-calculation"},
    "rate limit": {"accel_max": 200.0},
    "motor lag": {"motor_tau": 0.05},
    "derivative filter": {"derivative_filter": 0.02},
    "noise": {"noise_std": 0.01},
    "disturbance": {"disturbance": 0.5, "disturbance_start": 5.0},
    "derivative on measurement": {"derivative_on": "measurement"},
    "saturation + lag": {"w_max": 15.0, "motor_tau": 0.05},
    "saturation + lag + filter + noise": {"w_max": 20.0, "motor_tau": 0.03,
                                          "derivative_filter": 0.02, "noise_std": 0.005},
}


def _plants():
    """Plants of 1 to 4 states in the robot's units: r/s with 1 to 3 lags of 50 ms."""
    lag = control.tf([1.0], [0.05, 1.0])
    base = control.tf([0.05], [1.0, 0.0])
    out = {"r/s as a transfer function (1 state)": {"plant": base}}
    for n in (1, 2, 3):
        out[f"r/s with {n} lag(s) ({n + 1} states)"] = {"plant": base * lag ** n}
    out["r/s with 1 lag and a 40 ms delay (2 states + 2 delay steps)"] = {
        "plant": {"tf": {"num": [0.05], "den": [0.05, 1.0, 0.0]}, "delay": 0.04}}
    return out


def _best(kp, ki, kd, settings, metrics, repeat):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        batch = simulate_many(kp, ki, kd, settings=settings, metrics=metrics)
        best = min(best, time.perf_counter() - t0)
    return best, batch


def _first(kp, ki, kd, settings, metrics):
    t0 = time.perf_counter()
    simulate_many(kp[:100], ki[:100], kd[:100], settings=settings, metrics=metrics)
    return time.perf_counter() - t0


def _against_paper(kp, ki, kd, cases, repeat):
    """Throughput of each case and its ratio to paper mode, measured back to back."""
    paper = make_settings()
    out = {}
    for name, overrides in cases.items():
        s = make_settings(**overrides)
        row = {}
        for label, metrics in (("required", REQUIRED), ("objective", OBJECTIVE)):
            first = _first(kp, ki, kd, s, metrics)
            t_case, _ = _best(kp, ki, kd, s, metrics, repeat)
            t_paper, _ = _best(kp, ki, kd, paper, metrics, repeat)
            row[label] = {"sims_per_s": kp.shape[0] / t_case, "ratio_to_paper": t_paper / t_case,
                          "first_call_seconds": first}
        out[name] = row
    return out


def _against_plain(kp, ki, kd, repeat):
    """Paper mode against the plain reference kernel, per thread count and metric set."""
    n = kp.shape[0]
    default = numba.get_num_threads()
    out = {}
    try:
        for threads in dict.fromkeys((default, 1)):
            numba.set_num_threads(threads)
            row = {}
            for label, metrics in (("required", REQUIRED), ("objective", OBJECTIVE)):
                best, res = interleaved(
                    {"tuner": lambda m=metrics: simulate_many(kp, ki, kd, metrics=m),
                     "plain": lambda m=metrics: paper_metrics(kp, ki, kd, m)}, repeat)
                same = all(res["tuner"].metrics[m].tobytes() == res["plain"][m].tobytes()
                           for m in metrics)
                row[label] = {"sims_per_s": n / best["tuner"],
                              "plain_sims_per_s": n / best["plain"],
                              "ratio_to_plain": best["plain"] / best["tuner"],
                              "same_numbers": bool(same)}
            out[f"{threads} thread{'s' if threads > 1 else ''}"] = row
    finally:
        numba.set_num_threads(default)
    return out


def _context():
    """The machine and the hints, for every JSON this script prints."""
    return {"machine": machine(),
            "hints": {family: hint_names(chosen(family)) for family in FAMILIES}}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1_000_000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true",
                        help="features and plants on n/10 triples")
    parser.add_argument("--plain-only", action="store_true",
                        help="only paper mode against the plain reference kernel")
    args = parser.parse_args()

    rng = np.random.default_rng(args.seed)
    kp = rng.uniform(0, 30, args.n)
    ki = rng.uniform(0, 40, args.n)
    kd = rng.uniform(0, 6, args.n)
    paper = make_settings()
    if args.plain_only:
        print(json.dumps({**_context(), "n": args.n,
                          "against_plain": _against_plain(kp, ki, kd, args.repeat)}, indent=1))
        return

    # one untimed full-size run: the threads, first-touch memory and the CPU clock
    # settle (the first full-size call measured up to 2x slower here)
    first_call = _first(kp, ki, kd, paper, REQUIRED)
    simulate_many(kp, ki, kd, metrics=REQUIRED)
    best, batch = _best(kp, ki, kd, paper, REQUIRED, args.repeat)
    first_lean = _first(kp, ki, kd, paper, OBJECTIVE)
    best_lean, _ = _best(kp, ki, kd, paper, OBJECTIVE, args.repeat)
    first_all = _first(kp, ki, kd, paper, None)
    best_all, _ = _best(kp, ki, kd, paper, None, args.repeat)

    against_plain = _against_plain(kp, ki, kd, args.repeat)
    m = max(args.n // 10, 1000) if args.quick else args.n
    features = _against_paper(kp[:m], ki[:m], kd[:m], FEATURES, args.repeat)
    plants = _against_paper(kp[:m], ki[:m], kd[:m], _plants(), args.repeat)

    simulate(10.8, 17.7, 3.2)
    lat = []
    for _ in range(50):
        t0 = time.perf_counter()
        simulate(10.8, 17.7, 3.2)
        lat.append(time.perf_counter() - t0)

    print(json.dumps({
        **_context(),
        "sims_per_s": args.n / best,
        "metrics": list(REQUIRED),
        "sims_per_s_objective_metrics": args.n / best_lean,
        "sims_per_s_all_metrics": args.n / best_all,
        "steps": batch.settings.steps + 1,
        "n": args.n,
        "batch_seconds": best,
        "first_call_seconds": {"required": first_call, "objective": first_lean, "all": first_all},
        "against_plain": against_plain,
        "features": features,
        "plants": plants,
        "features_plants_n": m,
        "threads": numba.get_num_threads(),
        "scalar_simulate_ms_median": 1e3 * float(np.median(lat)),
        "diverged_fraction": float(np.mean(batch.diverged)),
    }, indent=1))


if __name__ == "__main__":
    main()
