"""Wall time of ``tuner run`` on a config, and the optuna engine's overhead per trial.

Prints one JSON object:

* ``run``: ``tuner.study.run_study`` on the config (default
  ``configs/baseline.yaml``) into a temporary folder, as ``tuner run`` does:
  the total wall time and, per engine, its wall time and evaluations (the
  optuna engine with the config's storage, sqlite by default);
* ``optuna``: the config's optuna engine again, but with in-memory storage, on
  the real objective, against optuna's own TPE on a trivial function (sum of
  squares) with the same sampler configuration
  (``tuner.engines.optuna_engine._sampler``), the same three parameters and
  bounds, the same batched ask/tell (start enqueued) and trial count, in memory. ``ratio`` is
  the engine's time per trial over the trivial one's; the project's target is
  ``ratio <= 1.2``. Each side is the best of ``--repeat`` runs, after a warm-up
  that compiles the simulator.

Run: ``python benchmarks/bench_run.py [--config configs/baseline.yaml] [--repeat 3]``
"""

import argparse
import json
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TARGET_RATIO = 1.2


def _trivial_tpe(objective, trials, batch, seed, start):
    """Seconds for optuna's TPE to run ``trials`` trials on a trivial cost, batched as the engine.

    The same pattern as the engine (enqueue the start, ask a batch, suggest
    every trial, then tell them all) matters: with the constant liar, the
    RUNNING trials of a batch are part of what TPE sees while sampling it.
    """
    import numpy as np
    import optuna

    from tuner.engines.optuna_engine import _sampler

    names = list(objective.free)
    lower, upper = objective.lower, objective.upper
    study = optuna.create_study(storage=optuna.storages.InMemoryStorage(),
                                sampler=_sampler("tpe", seed, batch, False), direction="minimize")
    study.enqueue_trial({g: float(start[g]) for g in names})
    t0 = time.perf_counter()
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


def _engine_memory(objective, model, seed, start):
    """Seconds for the config's optuna engine, storage in memory, on the real objective."""
    from tuner.engines import make_engine

    kwargs = {k: v for k, v in model.model_dump().items() if k not in ("name", "storage", "seed")}
    engine = make_engine("optuna", storage="memory", seed=seed, start=start, **kwargs)
    t0 = time.perf_counter()
    res = engine.tune(objective)
    return time.perf_counter() - t0, res


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "configs" / "baseline.yaml"))
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    import optuna

    from tuner.study import prepare_study, run_study

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    cfg, objective, engines = prepare_study(args.config)
    t0 = time.perf_counter()
    objective.evaluate(objective.clip(objective.lower[None, :]))  # compile or load the cache
    warmup = time.perf_counter() - t0

    with tempfile.TemporaryDirectory(prefix="tuner-bench-") as tmp:
        t0 = time.perf_counter()
        outcome = run_study(args.config, Path(tmp) / "run")
        total = time.perf_counter() - t0
    run = {"config": args.config, "wall_time_s": total, "engines": [
        {"engine": e["engine"], "label": e["label"], "wall_time_s": e["wall_time_s"],
         "evaluations": e["evaluations"], "status": e["status"],
         "storage": e["settings"].get("storage")}
        for e in outcome.results["engines"]]}

    doc = {"run": run, "warmup_s": warmup}
    models = [e.model for e in engines if e.name == "optuna" and not e.model.multi_objective]
    if models:
        model = models[0]
        seed = cfg.seed if model.seed is None else model.seed
        start = cfg.reference.model_dump()
        # alternate the two sides so that a change in the shared machine's load
        # between them does not bias the ratio; keep the best of each
        engine_s, trivial_s, res = float("inf"), float("inf"), None
        for _ in range(args.repeat):
            t, r = _engine_memory(objective, model, seed, start)
            if t < engine_s:
                engine_s, res = t, r
            trials = r.extra["trials_complete"]
            trivial_s = min(trivial_s, _trivial_tpe(objective, trials, model.batch, seed, start))
        ratio = (engine_s / trials) / (trivial_s / trials)
        doc["optuna"] = {
            "sampler": model.sampler, "trials": trials, "batch": model.batch, "repeat": args.repeat,
            "engine_memory_s": engine_s, "engine_trials_per_s": trials / engine_s,
            "engine_evaluations": res.evaluations,
            "trivial_tpe_s": trivial_s, "trivial_trials_per_s": trials / trivial_s,
            "ratio": ratio, "target_ratio": TARGET_RATIO, "within_target": ratio <= TARGET_RATIO,
        }
        if model.sampler != "tpe":
            doc["optuna"]["note"] = "the trivial reference is always TPE, as the target is stated"
    print(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()
