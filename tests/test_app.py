"""``tuner app`` in a real headless Chromium (Debian's ``chromium``, driven by Playwright).

One server (a subprocess on a free port, in an empty working folder) and one page serve
the tests in file order, as a person would use them: the page opens with tuner.tune's
design, a slider moves, the map is clicked, engines run and are cancelled, exports and
the config download, a log is identified, bad input is typed. Every number read from the
page is checked against tuner's own command line (``tuner simulate``, ``tuner margins``,
``tuner export``, ``tuner run``) or functions for the same gains. No timing is asserted.

Skipped, with the reason, where Playwright or the system Chromium is missing
(``.ci/run`` installs Chromium with apt-get when it is).
"""

import json
import math

import numpy as np
import pytest
import yaml

from tuner.app import browser
from tuner.cli import main

MISSING = browser.browser_missing()
pytestmark = pytest.mark.skipif(MISSING is not None, reason=str(MISSING))

PLANT = {"tf": {"num": [1.0], "den": [1.0, 3.0, 3.0, 1.0]}}
H, HORIZON = 0.1, 50.0
# the page's loop on the command line: consistent mode, the tuned rules
LOOP = ["--h", str(H), "--dt-kin", str(H), "--horizon", str(HORIZON), "--integral",
        "trapezoid", "--derivative", "backward2"]
SCENARIOS = {"setpoint": ["--ref", "1", "--disturbance", "0"],
             "load": ["--ref", "0", "--disturbance", "1"]}


def _cli_json(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(out)


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    root = tmp_path_factory.mktemp("app")
    config = yaml.safe_load((browser._ROOT / "configs" / "plants.yaml").read_text())
    config["structures"] = ["PI"]
    config["plants"] = [p for p in config["plants"] if p["name"] in ("lag3", "dead-T1")]
    path = root / "plants.yaml"
    path.write_text(yaml.safe_dump(config))
    plant = root / "plant.yaml"
    plant.write_text(yaml.safe_dump(PLANT))
    cwd = root / "cwd"
    cwd.mkdir()
    proc, url = browser.start_server(path, cwd=cwd)
    yield {"url": url, "cwd": cwd, "plant": plant, "proc": proc}
    err = browser.stop_server(proc)
    assert proc.returncode == 0, err[-3000:]
    assert "Traceback" not in err, err[-3000:]


@pytest.fixture(scope="module")
def page(app):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        chromium = browser.launch(pw)
        tab = chromium.new_page(viewport={"width": 1700, "height": 1120}, accept_downloads=True)
        tab.set_default_timeout(60_000)
        tab.goto(app["url"])
        tab.wait_for_selector(".tuner-metrics table.m")
        yield tab
        chromium.close()


def _message(page):
    box = page.locator(".tuner-message .msg")
    return box.inner_text() if box.count() else ""


def _wait_message(page, needle, timeout=30.0):
    deadline = page.evaluate("() => performance.now()") + 1000 * timeout
    while needle not in _message(page):
        assert page.evaluate("() => performance.now()") < deadline, _message(page)
        page.wait_for_timeout(50)
    return _message(page)


def test_the_page_opens_with_the_design_of_tuner_tune(page):
    import tuner

    job, state, text = browser.wait_job(page, 0, timeout=180)
    assert state == "done" and text.startswith("auto, Ms ≤ 1.4: ok"), text
    d = tuner.tune(PLANT, "PI", h=H, horizon=HORIZON)
    drawn = browser.gains(page)
    for g in ("kp", "ki", "kd"):
        assert drawn[g] == pytest.approx(d.gains[g], rel=1e-9, abs=1e-12)
    shown, ms, bad = browser.metric(page, "ms")
    assert ms == pytest.approx(d.ms, rel=1e-9) and ms <= 1.4 + 1e-9 and not bad


def test_a_slider_move_draws_what_tuner_simulate_and_margins_compute(page, app, capsys,
                                                                      tmp_path):
    before = browser.gains(page)
    for _ in range(2):
        n = browser.draws(page)
        browser.press_slider(page, "slider_kp", "ArrowRight")
        browser.wait_drawn(page, n)
    g = browser.gains(page)
    assert g["kp"] > before["kp"] and g["ki"] == before["ki"]
    gains = ["--kp", repr(g["kp"]), "--ki", repr(g["ki"]), "--kd", repr(g["kd"])]
    frame = browser.source(page, "frame")
    for name, args in SCENARIOS.items():
        csv = tmp_path / f"{name}.csv"
        m = _cli_json(capsys, "simulate", *gains, "--plant", app["plant"], *LOOP, *args,
                      "--json", "--csv", csv)
        for key in ("overshoot", "settling_time", "iae") if name == "setpoint" else (
                "iae", "settling_time"):
            text, value, _ = browser.metric(page, f"{name}.{key}")
            assert value == pytest.approx(m[key], rel=1e-12, abs=1e-15), (name, key)
            assert text.split()[0] == f"{m[key]:.6g}", (name, key, text)
        x = np.loadtxt(csv, delimiter=",", skiprows=1)[:, 1]
        drawn = np.asarray(frame[name][:x.size], dtype=float)
        np.testing.assert_allclose(drawn, x, rtol=1e-12, atol=1e-15)
    doc = _cli_json(capsys, "margins", *gains, "--plant", app["plant"], *LOOP, "--json")
    for key in ("gain_margin", "phase_margin", "crossover_frequency", "ms", "mt"):
        text, value, _ = browser.metric(page, key)
        assert value == pytest.approx(doc["frequency"][key], rel=1e-12), key
        assert text.split()[0] == f"{doc['frequency'][key]:.6g}", (key, text)
    text, value, _ = browser.metric(page, "spectral_radius")
    assert value == pytest.approx(doc["spectral_radius"], rel=1e-12)
    assert browser.metric(page, "stable")[1] is doc["stable"] is True
    # the Ms bound of the page: just tuned to the bound, a larger kp breaks it (in red)
    shown, ms, bad = browser.metric(page, "ms")
    assert bad == (ms > 1.4 * (1 + 1e-6))


def test_a_click_on_the_stability_map_moves_the_gains_there(page):
    g = browser.gains(page)
    target = (0.7 * g["kp"], 0.6 * g["ki"])
    n = browser.draws(page)
    browser.click_map(page, *target)
    browser.wait_drawn(page, n)
    moved = browser.gains(page)
    span = browser.source(page, "map")["dw"][0]  # one pixel of the map is about span/300
    assert moved["kp"] == pytest.approx(target[0], abs=span / 100)
    assert moved["ki"] == pytest.approx(target[1], abs=span / 100)
    frame = browser.source(page, "frame")
    assert frame["map_x"][0] == moved["kp"] and frame["map_y"][0] == moved["ki"]


def test_an_engine_runs_to_completion_and_its_design_is_drawn(page):
    import tuner

    browser.select(page, "engine", "classical")
    before = browser.status(page)[0]
    page.locator(".tuner-run button").click()
    _, state, text = browser.wait_job(page, before, timeout=120)
    assert text.startswith("classical"), text
    d = tuner.tune(PLANT, "PI", h=H, horizon=HORIZON, engine="classical")
    drawn = browser.gains(page)
    for g in ("kp", "ki"):
        assert drawn[g] == pytest.approx(d.gains[g], rel=1e-9)
    assert state == ("done" if d.status == "ok" else "note")


def test_the_page_keeps_drawing_while_an_engine_runs_and_cancel_stops_it(page):
    browser.select(page, "engine", "optuna")
    before = browser.status(page)[0]
    page.locator(".tuner-run button").click()
    job = browser.wait_job(page, before, ("running",), "evaluations", timeout=120)[0]
    for key in ("ArrowLeft", "ArrowRight"):  # the page answers while the engine runs
        n = browser.draws(page)
        browser.press_slider(page, "slider_kp", key)
        browser.wait_drawn(page, n)
    assert browser.status(page)[:2] == (job, "running")
    page.locator(".tuner-cancel button").click()
    _, state, text = browser.wait_job(page, job - 1, ("cancelled",), timeout=30)
    assert text.endswith("cancelled")
    browser.select(page, "engine", "auto")


@pytest.mark.parametrize("fmt", ["c", "python", "ros2"])
def test_an_export_downloads_what_tuner_export_writes(page, app, capsys, tmp_path, fmt):
    g = browser.gains(page)
    with page.expect_download() as info:
        page.locator(f".tuner-export_{fmt} button").click()
    text = open(info.value.path(), encoding="utf-8").read()
    out = tmp_path / info.value.suggested_filename
    code = main(["export", "--format", fmt, "--kp", repr(g["kp"]), "--ki", repr(g["ki"]),
                 "--kd", repr(g["kd"]), "--plant", str(app["plant"]), *LOOP,
                 *SCENARIOS["load"], "--out", str(out)])
    capsys.readouterr()
    assert code == 0
    assert text == out.read_text(encoding="utf-8")


def test_the_saved_config_is_run_by_tuner_run_to_the_page(page, capsys, tmp_path):
    with page.expect_download() as info:
        page.locator(".tuner-save_config button").click()
    path = tmp_path / info.value.suggested_filename
    info.value.save_as(path)
    g = browser.gains(page)
    code = main(["run", str(path), "--out", str(tmp_path / "run"), "--quiet"])
    capsys.readouterr()
    assert code == 0
    results = json.loads((tmp_path / "run" / "results.json").read_text())
    ref = results["reference"]
    assert ref["gains"] == g
    for scenario, key in (("load", "iae"), ("setpoint", "overshoot"),
                          ("setpoint", "settling_time"), ("load", "ms")):
        value = browser.metric(page, f"{scenario}.{key}" if key != "ms" else key)[1]
        assert ref["metrics"][scenario][key] == pytest.approx(value, rel=1e-9), (scenario, key)
    (engine,) = results["engines"]
    assert engine["engine"] == "classical"  # the engine of the page's last design
    assert engine["stable"] and engine["feasible"]


def test_a_log_is_identified_on_the_page(page, capsys, tmp_path):
    from tuner.identify import identify
    from tuner.logs import parse_log

    t = 0.1 * np.arange(200)
    u = np.where(t >= 1.0, 1.0, 0.0)
    y = np.where(t >= 1.5, 2.0 * (1.0 - np.exp(-(t - 1.5) / 3.0)), 0.0)
    text = "t,u,y\n" + "\n".join(f"{a:.17g},{b:.17g},{c:.17g}" for a, b, c in zip(t, u, y)) + "\n"
    page.locator(".tuner-log_file input").set_input_files(
        files=[{"name": "step.csv", "mimeType": "text/csv", "buffer": text.encode()}])
    _wait_message(page, "identified from the log", timeout=120)
    expected = identify(parse_log(text, "step.csv"), "auto")
    shown = yaml.safe_load(page.locator(".tuner-plant_text textarea").input_value())
    assert shown["delay"] == pytest.approx(expected.plant["delay"], rel=1e-12)
    for key in ("num", "den"):
        np.testing.assert_allclose(shown["tf"][key], expected.plant["tf"][key], rtol=1e-12)
    assert page.locator(".tuner-h input").input_value() == "0.1"


def test_bad_input_is_a_message_and_the_server_writes_nothing(page, app):
    n = browser.draws(page)
    browser.type_into(page, "h", "abc")
    assert "h: not a number ('abc')" in _wait_message(page, "h: not a number")
    browser.type_into(page, "value_kp", "1,5")
    assert "kp value: not a number ('1,5')" in _wait_message(page, "kp value")
    browser.type_into(page, "h", "0.1")
    for text, needle in (
            ("tf: {num: [1.0, 0.0, 0.0], den: [1.0, 1.0]}", "not strictly proper"),
            ("tf: {num: [1.0], den: [1.0, nan]}", "tf.den[1]"),
            ("tf: {num: [1.0], den: [1.0, 1.0]}\nfoo: 1", "foo: unknown key"),
            ('!!python/object/apply:os.system ["touch pwned"]', "could not determine a "
                                                                "constructor"),
            ("__import__('os').system('touch pwned')", "the top level must be a mapping")):
        page.locator(".tuner-plant_text textarea").fill(text)
        page.locator(".tuner-use_plant button").click()
        assert needle in _wait_message(page, needle), text
    for name, content, needle in (
            ("bad.csv", b"t,u,y\n0,1,abc\n", "bad.csv: line 2 (data row 1), column y: not a "
                                             "number ('abc')"),
            ("short.csv", b"t,u,y\n0,1,2\n", "short.csv: 1 data row(s)"),
            ("binary.csv", b"\xff\xfe\x00t", "binary.csv: not UTF-8 text")):
        page.locator(".tuner-log_file input").set_input_files(
            files=[{"name": name, "mimeType": "text/csv", "buffer": content}])
        assert needle in _wait_message(page, needle), name
    page.locator(".tuner-model_file input").set_input_files(
        files=[{"name": "model.yaml", "mimeType": "text/yaml", "buffer": b"tf: [1, 2"}])
    _wait_message(page, "model.yaml:1")
    # the server still serves the page, which still draws, and nothing was written
    assert app["proc"].poll() is None
    m = browser.draws(page)
    assert m >= n
    browser.press_slider(page, "slider_kp", "ArrowRight")
    browser.wait_drawn(page, m)
    assert sorted(p.name for p in app["cwd"].iterdir()) == []
    assert not math.isnan(browser.gains(page)["kp"])
