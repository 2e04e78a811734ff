"""Accuracy of relay autotuning on simulated relay experiments (the figures of docs/relay.md).

Prints JSON: the first-order-plus-delay model's errors without noise and its
normalised errors (estimate - truth)/stderr over seeds with noise; the relay's Ku
and Tu on 1/(s+1)^4 against the describing function and the sampled loop's exact
ultimate point; the describing function's error on K e^{-Ls}/(Ts + 1) over L/T;
the wall time of one analysis.
Run: ``python benchmarks/bench_relay.py [--seeds 20]``
"""

import argparse
import json
import math
import time

import numpy as np

from _machine import machine
from tuner.engines.classical import ultimate_gain
from tuner.relay import analyze_relay
from tuner.relay_experiment import make_relay, simulate_relay
from tuner.settings import make_settings

K, TAU, DELAY = 1.7, 2.3, 0.8
FOPDT = {"tf": {"num": [K], "den": [TAU, 1.0]}, "delay": DELAY}
PLAN = dict(h=0.05, setpoint=1.0, amplitude=1.0, bias=0.25, hysteresis=0.04, max_duration=200.0,
            cycles=8)
TRUTH = {"k": K, "tau": TAU, "delay": DELAY}


def _exact(plant, h):
    return ultimate_gain(make_settings(plant=plant, h=h, dt_kin=h, horizon=1.0))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    args = parser.parse_args()
    out = {}
    plan = make_relay(**PLAN)
    t0 = time.perf_counter()
    clean = analyze_relay(simulate_relay(plan, plant=FOPDT).log(), plan)
    out["analysis_seconds"] = time.perf_counter() - t0
    out["noiseless_relative_error"] = {
        "fit": {k: clean.model.params[k] / v - 1 for k, v in TRUTH.items()},
        "closed_form": {k: clean.limit_cycle_model[k].value / v - 1 for k, v in TRUTH.items()}}
    z = {k: [] for k in TRUTH}
    for seed in range(args.seeds):
        res = analyze_relay(simulate_relay(plan, plant=FOPDT, noise_std=0.01, seed=seed).log(),
                            plan)
        for k, v in TRUTH.items():
            z[k].append((res.model.params[k] - v) / res.model.stderr[k])
    out["noise_0.01_normalised_error"] = {
        k: {"within_3": float(np.mean(np.abs(v) < 3)), "std": float(np.std(v, ddof=1)),
            "mean": float(np.mean(v))} for k, v in z.items()}
    lag4 = {"zpk": {"poles": [-1.0] * 4, "gain": 1.0}}
    for h in (0.01, 0.05):
        p = make_relay(h=h, setpoint=0.0, amplitude=1.0, max_duration=200.0, cycles=8)
        res = analyze_relay(simulate_relay(p, plant=lag4).log(), p)
        ku, tu = _exact(lag4, h)
        out[f"lag4_h{h:g}"] = {"ku": res.ku.value, "tu": res.tu.value,
                               "vs_describing_function": [res.ku.value / 4 - 1,
                                                          res.tu.value / (2 * math.pi) - 1],
                               "vs_exact_sampled": [res.ku.value / ku - 1, res.tu.value / tu - 1]}
    ratios = {}
    for ratio in (0.1, 0.3, 1.0, 3.0, 10.0):
        tau, delay = (1.0, ratio) if ratio <= 1 else (1.0 / ratio, 1.0)
        plant = {"tf": {"num": [1.0], "den": [tau, 1.0]}, "delay": round(delay / 0.01) * 0.01}
        p = make_relay(h=0.01, setpoint=0.0, amplitude=1.0, max_duration=200.0, cycles=6)
        res = analyze_relay(simulate_relay(p, plant=plant).log(), p)
        ku, tu = _exact(plant, 0.01)
        ratios[f"L/T={ratio:g}"] = [res.ku.value / ku - 1, res.tu.value / tu - 1]
    out["fopdt_describing_function_error_ku_tu"] = ratios
    print(json.dumps({"machine": machine(), **out}, indent=2))


if __name__ == "__main__":
    main()
