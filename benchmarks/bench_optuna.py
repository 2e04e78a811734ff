"""The optuna engine's trials per second on each storage, against optuna's own TPE.

Prints one JSON object. For the config's first single-objective optuna engine
(``configs/baseline.yaml``: TPE, 300 trials, batch 16) on the config's objective:

* ``engine``: for each storage, the engine's trials per second, ``tune()`` from
  start to result as ``tuner run`` times it (study set-up, sampling, the batched
  simulations, storage writes, the final re-simulation): ``memory``, ``journal``
  (the default: one process writes it once per batch), ``sqlite`` (a file in a
  temporary folder) and, with ``--url``, a database such as PostgreSQL;
* ``trivial_tpe``: optuna's TPE with the same sampler settings
  (``tuner.engines.optuna_engine.make_sampler``), parameters, bounds, batched
  ask/suggest/tell with the start enqueued and trial count, in memory, on a
  trivial function (sum of squares) -- optuna's own cost of those trials;
* ``ratio``: the engine's time over the trivial time, each pair measured in the
  same repeat. The target (issue 13) is ``ratio <= 2`` for the default storage.

The machine's load changes between and within runs, so every repeat is kept,
with the range; the order of the sides rotates from one repeat to the next.
The simulator is compiled (or loaded from numba's cache) before timing.

Run: ``python benchmarks/bench_optuna.py [--config configs/baseline.yaml] [--repeat 3]
[--storages memory,journal,sqlite] [--url postgresql+psycopg2://...]``
"""

import argparse
import json
import tempfile
import time
import uuid
from pathlib import Path

from _machine import machine

ROOT = Path(__file__).resolve().parent.parent
TARGET_RATIO = 2.0
STORAGES = ("memory", "journal", "sqlite")


def trivial_tpe(objective, trials, batch, seed, start):
    """Seconds for optuna's TPE to run ``trials`` trials on a trivial cost, batched as the engine.

    The same pattern as the engine (enqueue the start, ask a batch, suggest
    every trial, then tell them all) matters: with the constant liar, the
    RUNNING trials of a batch are part of what TPE sees while sampling it.
    """
    import numpy as np
    import optuna

    from tuner.engines.optuna_engine import make_sampler

    names = list(objective.free)
    lower, upper = objective.lower, objective.upper
    t0 = time.perf_counter()
    study = optuna.create_study(storage=optuna.storages.InMemoryStorage(),
                                sampler=make_sampler("tpe", seed, batch), direction="minimize")
    study.enqueue_trial({g: float(start[g]) for g in names})
    told = 0
    while told < trials:
        asked = [study.ask() for _ in range(min(batch, trials - told))]
        z = np.array([[t.suggest_float(g, float(lower[i]), float(upper[i]))
                       for i, g in enumerate(names)] for t in asked])
        cost = (((z - lower) / (upper - lower) - 0.5) ** 2).sum(axis=1)
        for t, c in zip(asked, cost):
            study.tell(t, float(c))
        told += len(asked)
    return time.perf_counter() - t0


def _spec(kind, folder, url):
    if kind == "memory":
        return "memory"
    if kind == "journal":
        return f"journal:{folder / 'optuna.journal'}"
    if kind == "sqlite":
        return f"sqlite:///{folder / 'optuna.db'}"
    return url


def _engine_seconds(objective, model, spec, seed, start, study_name):
    """Seconds and finished trials of the config's optuna engine on storage ``spec``."""
    engine = model.to_engine(seed=seed, start=start, storage=spec, study_name=study_name)
    t0 = time.perf_counter()
    res = engine.tune(objective)
    return time.perf_counter() - t0, res.extra["trials_complete"]


def _summary(values):
    return {"each": values, "range": [min(values), max(values)]}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "configs" / "baseline.yaml"))
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--storages", default=",".join(STORAGES),
                        help=f"comma-separated, of {', '.join(STORAGES)}")
    parser.add_argument("--url", help="also a database URL (a new study per repeat, deleted after)")
    args = parser.parse_args()
    kinds = [k for k in args.storages.split(",") if k]
    unknown = sorted(set(kinds) - set(STORAGES))
    if unknown or args.repeat < 1:
        parser.error(f"unknown storages {unknown}" if unknown else "--repeat must be >= 1")
    if args.url:
        kinds.append("url")

    import optuna

    from tuner.config import ENGINE_ENTRIES
    from tuner.study import prepare_study

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    cfg, objective, engines = prepare_study(args.config)
    models = [e.model for e in engines if e.name == "optuna" and not e.model.multi_objective]
    if not models:
        parser.error(f"{args.config} has no single-objective optuna engine")
    model = models[0]
    seed = cfg.seed if model.seed is None else model.seed
    start = cfg.reference.model_dump()
    objective.evaluate(objective.clip(objective.lower[None, :]))  # compile or load the cache

    trials = model.trials  # a new study finishes exactly this many
    trivial, engine = [], {k: {"seconds": [], "ratio": []} for k in kinds}
    with tempfile.TemporaryDirectory(prefix="tuner-bench-optuna-") as tmp:
        for r in range(args.repeat):
            sides = ["trivial", *kinds]
            sides = sides[r % len(sides):] + sides[:r % len(sides)]
            seconds = {}
            for side in sides:
                if side == "trivial":
                    seconds[side] = trivial_tpe(objective, trials, model.batch, seed, start)
                    continue
                folder = Path(tmp) / f"{side}-{r}"
                folder.mkdir()
                name = f"bench-{uuid.uuid4().hex[:12]}"
                try:
                    seconds[side], done = _engine_seconds(
                        objective, model, _spec(side, folder, args.url), seed, start, name)
                finally:
                    if side == "url":
                        optuna.delete_study(study_name=name, storage=args.url)
                if done != trials:
                    raise RuntimeError(f"{side}: {done} trials finished, not {trials}")
            trivial.append(trials / seconds["trivial"])
            for k in kinds:
                engine[k]["seconds"].append(seconds[k])
                engine[k]["ratio"].append(seconds[k] / seconds["trivial"])

    default = ENGINE_ENTRIES["optuna"].model_fields["storage"].default
    doc = {
        "machine": machine(),
        "config": args.config, "sampler": model.sampler, "trials": trials, "batch": model.batch,
        "repeat": args.repeat, "default_storage": default,
        "trivial_tpe_trials_per_s": _summary(trivial),
        "engine": {k: {"storage": args.url if k == "url" else k,
                       "trials_per_s": _summary([trials / s for s in v["seconds"]]),
                       "ratio": _summary(v["ratio"])} for k, v in engine.items()},
        "target_ratio": TARGET_RATIO,
    }
    if default in engine:
        doc["default_within_target"] = max(engine[default]["ratio"]) <= TARGET_RATIO
    if model.sampler != "tpe":
        doc["note"] = "the trivial reference is always TPE, as the target is stated"
    print(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()
