"""Throughput of several loops (``tuner.network_sim.simulate_network_many``) against paper
mode (``tuner.simulate_many``), in the same process, per simulation of the same length.

Prints one JSON object:

* ``paper``: paper mode's simulations per second on ``n`` random gain triples (the
  paper's settings, 3000 steps; every metric of a network run is computed, so paper
  mode computes every metric too);
* ``robot_plane``: the two-loop robot in the plane (distance and heading PIDs, the
  differential drive integrated by RK4 with 4 substeps, per-wheel limits) following a
  hand on a sidestep, ``n`` random gain sets of both loops, same number of steps;
* ``cascade``: two PIs around a linear plant of 4 states (3/(s+2) then 10/(s+1)^3),
  same number of steps;
* each as ``sims_per_s`` and ``ratio_to_paper`` (issue 22 asks >= 0.15 for the robot,
  >= 0.25 for the cascade), best of ``--repeat``, interleaved with paper mode;
* ``machine``: the CPU model and vector flags.

Run: ``python benchmarks/bench_network.py [--n 4096] [--repeat 3]``
"""

import argparse
import json
import time

import control
import numpy as np

from _machine import machine
from tuner import simulate_many
from tuner.network import Controller, Network
from tuner.network_sim import simulate_network_many
from tuner.robot_plane import follower
from tuner.settings import make_settings

STEPS = 3000  # paper mode: 30 s at h = 0.01


def _robot(n, rng):
    h = 0.01
    t = np.arange(STEPS + 1) * h
    hand_x = 1.0 + 0.2 * t
    hand_y = np.where(t >= 5.0, 0.5, 0.0)
    net = follower(hand_x, hand_y, distance=(10.8, 17.7, 3.2), heading=(2.0, 0.5, 0.1),
                   follow=0.3, w_max=20.0, h=h, horizon=STEPS * h, dt_kin=h)
    gains = np.empty((n, 2, 3))
    gains[:, :, 0] = rng.uniform(0, 30, (n, 2))
    gains[:, :, 1] = rng.uniform(0, 40, (n, 2))
    gains[:, :, 2] = rng.uniform(0, 6, (n, 2))
    return net, gains


def _cascade(n, rng):
    h = 0.05
    inner = control.tf(3, [1, 2], inputs="v", outputs="y1")
    outer = control.tf(10, [1, 3, 3, 1], inputs="y1", outputs="y2")
    junction = control.summing_junction(["u", "d"], "v")
    plant = control.interconnect([junction, inner, outer], inputs=["u", "d"],
                                 outputs=["y1", "y2"])
    net = Network(plant, [Controller("outer", measures="y2", setpoint=1.0),
                          Controller("inner", measures="y1", setpoint="outer", drives="u")],
                  inputs={"d": 0.0}, h=h, horizon=STEPS * h)
    gains = np.zeros((n, 2, 3))
    gains[:, 0, :2] = rng.uniform(0, 0.3, (n, 2))
    gains[:, 1, 0] = rng.uniform(0, 5, n)
    gains[:, 1, 1] = rng.uniform(0, 20, n)
    return net, gains


def _rate(fn, n, repeat):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return n / best


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    n = args.n
    kp, ki, kd = rng.uniform(0, 30, n), rng.uniform(0, 40, n), rng.uniform(0, 6, n)
    settings = make_settings()
    if settings.steps != STEPS:
        raise SystemExit(f"paper mode has {settings.steps} steps, expected {STEPS}")

    def paper():
        simulate_many(kp, ki, kd, settings=settings, metrics=None)

    out = {"n": n, "steps": STEPS, "machine": machine()}
    first = {}
    t0 = time.perf_counter()
    simulate_many(kp[:2], ki[:2], kd[:2], settings=settings, metrics=None)
    first["paper"] = time.perf_counter() - t0
    for name, build in (("robot_plane", _robot), ("cascade", _cascade)):
        net, gains = build(n, rng)
        t0 = time.perf_counter()
        simulate_network_many(net, gains[:2])
        first[name] = time.perf_counter() - t0
        rates = {"paper": 0.0, name: 0.0}
        for _ in range(args.repeat):  # interleaved: the machine's speed drifts
            rates["paper"] = max(rates["paper"], _rate(paper, n, 1))
            rates[name] = max(rates[name], _rate(lambda: simulate_network_many(net, gains),
                                                 n, 1))
        out[name] = {"sims_per_s": rates[name], "paper_sims_per_s": rates["paper"],
                     "ratio_to_paper": rates[name] / rates["paper"]}
    out["first_call_s"] = first
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
