"""Redraw latency of ``tuner app`` in a headless Chromium, measured in the browser.

For each benchmark plant of ``configs/plants.yaml`` named by ``--plants`` (those of at
most 4 states by default), the page shows the plant and its auto design, and a gain
slider is moved ``--moves`` times by the keyboard (one step a press, as a person's
arrow key moves it). Each move is timed in the page itself (``performance.now()``):

- ``update_ms``: from the key press to the server's redraw arriving in BokehJS (the
  metrics table's ``text`` changes; every plot's data comes in the same message);
- ``painted_ms``: to the second animation frame after that, when the browser has
  painted the new plots.

Both are measured once with the page idle and once while an engine (optuna) runs in the
session's worker. The target (issue 24) is a redraw in <= 100 ms for plants of <= 4
states. Prints one JSON object; the machine's load varies between runs and is in it.
With ``--screenshot PATH`` the page (the first plant after its moves, the Bode plot shown)
is saved as a PNG (``docs/app.png``).

Run: ``python benchmarks/bench_app.py [--plants lag3,lag4,int-lag3,dead-T1] [--moves 30]
[--screenshot docs/app.png]``
"""

import argparse
import json
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tuner.app import browser  # noqa: E402

TARGET_MS = 100.0

_TIMER = """() => {
    const src = Bokeh.documents[0].get_model_by_name("live");
    window.__moves = [];
    window.addEventListener("keydown", () => {
        const t0 = performance.now();
        const changed = () => {
            document.removeEventListener("tuner-drawn", changed);
            const t1 = performance.now();
            requestAnimationFrame(() => requestAnimationFrame(() => {
                window.__moves.push([t1 - t0, performance.now() - t0]);
            }));
        };
        document.addEventListener("tuner-drawn", changed);
    }, true);
}"""


def _summary(values):
    values = sorted(values)
    return {"n": len(values), "median_ms": round(statistics.median(values), 1),
            "p90_ms": round(values[int(0.9 * (len(values) - 1))], 1),
            "max_ms": round(values[-1], 1)}


def _moves(page, count):
    """Move kp ``count`` steps right and back; the timings of each move."""
    page.evaluate("() => { window.__moves = []; }")
    for i in range(count):
        before = browser.draws(page)
        browser.press_slider(page, "slider_kp", "ArrowRight" if i < count // 2 else "ArrowLeft")
        browser.wait_drawn(page, before)
        page.wait_for_function(f"() => window.__moves.length > {i}")
    timings = page.evaluate("() => window.__moves")
    return {"update": _summary([t[0] for t in timings]),
            "painted": _summary([t[1] for t in timings])}


def _screenshot(page, path):
    """The page with the Bode plot shown and the previous design beside the current one."""
    page.locator(".tuner-bode input").check()
    for _ in range(3):
        before = browser.draws(page)
        browser.press_slider(page, "slider_kd", "ArrowLeft")
        browser.wait_drawn(page, before)
    page.wait_for_timeout(500)
    page.screenshot(path=path, full_page=True)
    page.locator(".tuner-bode input").uncheck()
    page.wait_for_timeout(300)


def _plant_info(name):
    from tuner.app.sources import load_start
    from tuner.plant import Plant

    entry = next(e for e in load_start(ROOT / "configs" / "plants.yaml").entries
                 if e.name == name)
    plant = Plant.from_config(entry.plant)
    return {"states": plant.order, "delay_steps": round(plant.delay / entry.h),
            "samples": round(entry.horizon / entry.h) + 1}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plants", default="lag3,lag4,int-lag3,dead-T1")
    parser.add_argument("--moves", type=int, default=30)
    parser.add_argument("--screenshot", metavar="PATH")
    args = parser.parse_args(argv)
    missing = browser.browser_missing()
    if missing:
        print(json.dumps({"benchmark": "app", "skipped": missing}))
        return 0
    from playwright.sync_api import sync_playwright

    proc, url = browser.start_server(ROOT / "configs" / "plants.yaml")
    out = {"benchmark": "app", "target_ms": TARGET_MS, "machine": machine(), "plants": []}
    try:
        with sync_playwright() as pw:
            chromium = browser.launch(pw)
            out["chromium"] = chromium.version
            page = chromium.new_page(viewport={"width": 1700, "height": 1120})
            page.goto(url)
            page.wait_for_selector(".tuner-metrics table.m", timeout=120_000)
            page.evaluate(_TIMER)
            for i, name in enumerate(args.plants.split(",")):
                before = browser.status(page)[0] if i else 0
                if i:
                    browser.select(page, "benchmark", name)
                browser.wait_job(page, before, timeout=300)
                row = {"name": name, **_plant_info(name)}
                row["idle"] = _moves(page, args.moves)
                if i == 0 and args.screenshot:
                    _screenshot(page, args.screenshot)
                browser.select(page, "engine", "optuna")
                before = browser.status(page)[0]
                page.locator(".tuner-run button").click()
                browser.wait_job(page, before, ("running",), "evaluations")
                row["engine_running"] = _moves(page, args.moves)
                row["engine_status_after"] = browser.status(page)[2]
                page.locator(".tuner-cancel button").click()
                browser.wait_job(page, before, ("cancelled", "done", "note"), timeout=60)
                browser.select(page, "engine", "auto")
                out["plants"].append(row)
            chromium.close()
    finally:
        browser.stop_server(proc)
    worst = max(p[k]["painted"]["median_ms"] for p in out["plants"] if p["states"] <= 4
                for k in ("idle", "engine_running"))
    out["worst_median_painted_ms"] = worst
    out["meets_target"] = worst <= TARGET_MS
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
