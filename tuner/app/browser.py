"""Driving the app in a headless Chromium: what the tests, the benchmark and the screenshot share.

:func:`start_server` runs ``tuner app`` in a subprocess and reads its URL;
:func:`launch` starts the system's Chromium (Debian's ``chromium``) through
Playwright, never a browser Playwright downloads; the helpers read what the page
drew from its DOM (the metrics table's ``data-key``/``data-value`` cells, pierced
through Bokeh's shadow roots by Playwright's selectors) and from BokehJS's models.
"""

import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["CHROMIUM_ARGS", "browser_missing", "chromium_path", "click_map", "draws", "gains",
           "launch", "metric", "press_slider", "select", "source", "start_server", "status",
           "stop_server", "type_into", "wait_drawn", "wait_job"]

#: Flags of a headless Chromium in a container (no sandbox, no GPU, no background traffic).
CHROMIUM_ARGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run")
_ROOT = Path(__file__).resolve().parents[2]


def chromium_path():
    """The system Chromium (``chromium`` on ``PATH``, else ``/usr/bin/chromium``) or ``None``."""
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found:
        return found
    return "/usr/bin/chromium" if os.access("/usr/bin/chromium", os.X_OK) else None


def browser_missing():
    """Why the browser tests cannot run here (a sentence), or ``None``."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright is not installed (pip install '.[test]')"
    if chromium_path() is None:
        return "no system Chromium (apt-get install chromium; .ci/run installs it)"
    return None


def launch(playwright):
    """A headless Chromium of the system, with a fresh profile (Playwright's own)."""
    return playwright.chromium.launch(executable_path=chromium_path(), headless=True,
                                      args=list(CHROMIUM_ARGS))


def start_server(*args, cwd=None, timeout=120.0):
    """Run ``tuner app ARGS --port 0`` and return ``(process, url)`` once it listens.

    The server runs from this checkout (``PYTHONPATH``) in ``cwd`` (a fresh temporary
    folder by default, so that anything it wrote would show).
    """
    cwd = cwd or tempfile.mkdtemp(prefix="tuner-app-")
    env = {**os.environ, "PYTHONPATH": str(_ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
           "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "tuner.cli", "app", *map(str, args),
                             "--port", "0"], cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            err = proc.stderr.read()
            raise RuntimeError(f"tuner app exited ({proc.wait()}): {err.strip()[-2000:]}")
        found = re.search(r"(http://\S+/)", line)
        if found:
            return proc, found.group(1)
    stop_server(proc)
    raise RuntimeError(f"tuner app printed no URL within {timeout:g} s")


def stop_server(proc, timeout=60.0):
    """Stop the server (SIGINT, as Ctrl-C would) and return its stderr."""
    import signal

    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.stderr.read()


def draws(page):
    """How many draws the page has made (the metrics table's ``data-draw``)."""
    return int(page.locator(".tuner-metrics table.m").get_attribute("data-draw"))


def wait_drawn(page, after, timeout=60.0):
    """Wait until the page has drawn more than ``after`` times; returns the count."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        n = draws(page)
        if n > after:
            return n
        page.wait_for_timeout(20)
    raise TimeoutError(f"the page did not draw again within {timeout:g} s (draw {after})")


def gains(page):
    """The drawn gains ``{gain: float}`` (full precision)."""
    out = {}
    for el in page.locator(".tuner-metrics [data-gain]").all():
        out[el.get_attribute("data-gain")] = float(el.get_attribute("data-value"))
    return out


def metric(page, key):
    """``(text, value)`` of one cell of the metrics table: what it shows and its value."""
    cell = page.locator(f'.tuner-metrics td[data-key="{key}"]')
    raw = cell.get_attribute("data-value")
    value = {"None": None, "True": True, "False": False}.get(raw)
    if raw not in ("None", "True", "False"):
        value = float(raw)
    return cell.inner_text(), value, "bad" in (cell.get_attribute("class") or "")


def status(page):
    """``(job, state, text)`` of the engine line: the session's job count, its state
    (running, done, note, failed, cancelled) and what it says."""
    span = page.locator(".tuner-status span[data-job]")
    if span.count() == 0:
        return 0, "", ""
    return int(span.get_attribute("data-job")), span.get_attribute("data-state"), \
        span.inner_text()


def wait_job(page, after, states=("done", "note"), pattern="", timeout=120.0):
    """Wait until a job numbered above ``after`` is in one of ``states`` and its text
    matches the regular expression ``pattern``; returns its :func:`status`."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job, state, text = status(page)
        if job > after and state in states and re.search(pattern, text):
            return job, state, text
        if job > after and state == "failed":
            raise RuntimeError(f"job {job} failed: {text}")
        page.wait_for_timeout(50)
    raise TimeoutError(f"no job after {after} reached {states} in {timeout:g} s: "
                       f"{status(page)}")


def press_slider(page, name, key="ArrowRight"):
    """Press a key on a slider's handle (``name``: ``slider_kp``, ``ms``, ...): the
    slider moves by one step, as a person's keyboard moves it."""
    page.locator(f".tuner-{name} .noUi-handle").first.press(key)


def type_into(page, name, text):
    """Type ``text`` into a text field and commit it (Enter), as a person would."""
    box = page.locator(f".tuner-{name} input, .tuner-{name} textarea").first
    box.fill(text)
    box.press("Enter" if box.evaluate("e => e.tagName") == "INPUT" else "Tab")


def select(page, name, value):
    """Choose ``value`` in a drop-down (an option whose label is ``value`` or starts with
    ``"value: "``; BokehJS gives its options their labels as values)."""
    box = page.locator(f".tuner-{name} select").first
    labels = box.evaluate("e => Array.from(e.options).map((o) => o.textContent)")
    index = next(i for i, text in enumerate(labels)
                 if text == value or text.startswith(f"{value}: "))
    box.select_option(index=index)


def source(page, name):
    """The columns of a named data source of the page, as BokehJS holds them."""
    return page.evaluate("""name => {
        const s = Bokeh.documents[0].get_model_by_name(name);
        return Object.fromEntries(Object.entries(s.data).map(([k, v]) => [k, Array.from(v)]));
    }""", name)


def click_map(page, x, y):
    """Click the stability map at the gains ``(x, y)`` (data coordinates): a real mouse
    click at the pixel BokehJS maps them to."""
    point = page.evaluate("""([x, y]) => {
        const fig = Bokeh.documents[0].get_model_by_name("map_figure");
        const view = Bokeh.index.find_one(fig);
        const box = view.canvas_view.el.getBoundingClientRect();
        return [box.left + view.frame.x_scale.compute(x), box.top + view.frame.y_scale.compute(y)];
    }""", [x, y])
    page.mouse.click(*point)
