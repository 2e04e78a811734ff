"""Relay autotuning (tuner.relay, tuner.limit_cycle, tuner.relay_gains) on simulated logs.

Independent forms: the limit cycle's closed form against solve_ivp of the
continuous relay loop (delay and switching events); the describing function's
prediction and the exact ultimate point of the sampled loop (tuner.stability,
through classical.ultimate_gain) against the relay's Ku and Tu; the fitted
model against the plant the log was simulated from. The cases here are this
file's own, not the issue's.
"""

import json
import math
import re

import numpy as np
import pytest
import yaml
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from tuner.cli import main
from tuner.config import load_hardware_config
from tuner.engines.classical import ultimate_gain
from tuner.errors import InputError
from tuner.io import write_csv
from tuner.limit_cycle import fopdt_from_limit_cycle, fopdt_limit_cycle
from tuner.logs import log_from_arrays
from tuner.plant import Plant
from tuner.relay import analyze_relay
from tuner.relay_experiment import make_relay, simulate_relay
from tuner.relay_gains import assess, candidates, hardware_config
from tuner.settings import make_settings
from tuner.stability import spectral_radius

# a first-order-plus-delay plant of our own
K, TAU, DELAY = 1.7, 2.3, 0.8
FOPDT = {"tf": {"num": [K], "den": [TAU, 1.0]}, "delay": DELAY}
PLAN = dict(h=0.05, setpoint=1.0, amplitude=1.0, bias=0.25, hysteresis=0.04, max_duration=200.0,
            cycles=8)
LAG4 = {"zpk": {"poles": [-1.0] * 4, "gain": 1.0}}  # 1/(s+1)^4: Ku = 4, Tu = 2 pi exactly


def _relay(plant, noise=0.0, seed=0, **plan):
    p = make_relay(**{**PLAN, **plan})
    return p, simulate_relay(p, plant=plant, noise_std=noise, seed=seed)


# -- the limit cycle ----------------------------------------------------------------

def _continuous_relay(k, tau, delay, high, low, y_up, y_down, cycles=6):
    """solve_ivp of tau y' = k u(t - delay) - y with a relay on y (from rest, input 0
    before t = 0): the switch times and the output at each extreme (t_switch + delay)."""
    switches, state, y, t = [(0.0, high)], high, 0.0, 0.0
    extremes = []

    def applied(time):
        past = [u for ts, u in switches if ts + delay <= time + 1e-12]
        return past[-1] if past else 0.0

    while len([s for s in switches if s[1] == high]) <= cycles:
        nxt = min((ts + delay for ts, _ in switches if ts + delay > t + 1e-12), default=np.inf)
        v = applied(t)
        level = y_down if state == high else y_up
        event = lambda _, z: z[0] - level  # noqa: E731
        event.terminal = True
        end = t + 100.0 * tau if not np.isfinite(nxt) else nxt
        sol = solve_ivp(lambda _, z: [(k * v - z[0]) / tau], (t, end), [y], events=event,
                        rtol=1e-12, atol=1e-14, max_step=tau / 20)
        t, y = float(sol.t[-1]), float(sol.y[0, -1])
        if sol.status == 1:  # a threshold: the relay switches
            t, y = float(sol.t_events[0][0]), level
            state = low if state == high else high
            switches.append((t, state))
        elif np.isfinite(nxt) and any(abs(ts + delay - t) < 1e-9 for ts, _ in switches[1:]):
            extremes.append(y)
    return [ts for ts, _ in switches], extremes


def test_closed_form_limit_cycle_is_the_continuous_relay_loop():
    k, tau, delay, high, low, y_up, y_down = 1.3, 0.9, 0.35, 1.4, -0.6, 0.45, 0.6
    times, extremes = _continuous_relay(k, tau, delay, high, low, y_up, y_down)
    lc = fopdt_limit_cycle(k, tau, delay, high, low, y_up, y_down)
    # the last whole cycle: up-switch at times[-3], down at times[-2], up at times[-1]
    assert times[-2] - times[-3] == pytest.approx(lc.high_time, rel=1e-9)
    assert times[-1] - times[-2] == pytest.approx(lc.low_time, rel=1e-9)
    assert max(extremes[-2:]) == pytest.approx(lc.y_max, rel=1e-9)
    assert min(extremes[-2:]) == pytest.approx(lc.y_min, rel=1e-9)
    sol = fopdt_from_limit_cycle(lc.high_time, lc.low_time, high, low, y_up, y_down, k)
    assert (sol.tau, sol.delay) == pytest.approx((tau, delay), rel=1e-9)
    # a symmetric cycle says nothing about tau: no answer rather than a wrong one
    sym = fopdt_limit_cycle(k, tau, delay, 1.0, -1.0, -0.05, 0.05)
    assert fopdt_from_limit_cycle(sym.high_time, sym.low_time, 1.0, -1.0, -0.05, 0.05, k) is None
    with pytest.raises(ValueError, match="the relay cannot oscillate"):
        fopdt_limit_cycle(k, tau, delay, 0.3, low, y_up, y_down)


# -- the experiment ------------------------------------------------------------------

def test_relay_run_switches_with_hysteresis_and_stops_safely():
    plan, run = _relay(FOPDT)
    assert run.stop == "done"
    e = plan.setpoint - run.y
    up = np.flatnonzero((run.u[1:] == plan.high) & (run.u[:-1] == plan.low)) + 1
    down = np.flatnonzero((run.u[1:] == plan.low) & (run.u[:-1] == plan.high)) + 1
    assert np.all(e[up] > plan.hysteresis) and np.all(e[up - 1] <= plan.hysteresis)
    assert np.all(e[down] < -plan.hysteresis) and np.all(e[down - 1] >= -plan.hysteresis)
    # it stops at rest where it would have switched up for the (cycles + 1)-th time
    assert len(up) == plan.cycles and run.u[-1] == plan.rest and e[-1] > plan.hysteresis
    assert np.all(run.t == plan.h * np.arange(len(run.t)))
    with pytest.raises(TypeError, match="w_max: not a setting of a relay run"):
        simulate_relay(plan, plant=FOPDT, w_max=3.0)
    for bad, needle in ((dict(bias=1.0), "bias: |bias| must be < amplitude"),
                        (dict(cycles=2), "cycles: must be >= 3"),
                        (dict(y_max=1.01), "y_max: must be above setpoint + hysteresis"),
                        (dict(amplitude=-1.0), "amplitude: must be > 0")):
        with pytest.raises(ValueError, match=re.escape(needle)):
            make_relay(**{**PLAN, **bad})
    with pytest.raises(TypeError, match="cycle: unknown key"):
        make_relay(**PLAN, cycle=3)


# -- accuracy -----------------------------------------------------------------------

def test_fopdt_from_a_clean_relay_log_within_two_percent():
    plan, run = _relay(FOPDT)
    res = analyze_relay(run.log(), plan)
    truth = {"k": K, "tau": TAU, "delay": DELAY}
    for name, value in truth.items():
        assert res.model.params[name] == pytest.approx(value, rel=0.02)
        assert res.limit_cycle_model[name].value == pytest.approx(value, rel=0.02)
    assert res.model.plant == {"tf": {"num": [pytest.approx(K)], "den": [pytest.approx(TAU), 1.0]},
                               "delay": DELAY}
    # the model's exact ultimate point is the plant's
    assert (res.model_ultimate.ku, res.model_ultimate.tu) == pytest.approx(ultimate_gain(
        make_settings(plant=FOPDT, h=plan.h, dt_kin=plan.h, horizon=1.0)), rel=1e-6)


@pytest.mark.parametrize("seed", [1, 2])
def test_fopdt_from_a_noisy_relay_log_within_three_standard_errors(seed):
    plan, run = _relay(FOPDT, noise=0.01, seed=seed)
    res = analyze_relay(run.log(), plan)
    assert 0.007 < res.noise_std < 0.013  # the noise the analysis sees
    for name, value in {"k": K, "tau": TAU, "delay": DELAY}.items():
        assert abs(res.model.params[name] - value) < 3 * res.model.stderr[name], name
    assert res.ku.stderr > 0 and res.tu.stderr > 0 and res.amplitude.stderr > 0


def _describing_function(plant, d, eps):
    """Ku and Tu the describing function predicts: -1/N(a) = G(jw) with
    N(a) = 4d/(pi a) (sqrt(1 - (eps/a)^2) - j eps/a), so Im G = -pi eps/(4d) and
    Ku = 4d/(pi sqrt(a^2 - eps^2)) = -1/Re G."""
    sys = Plant.from_config(plant).to_control()

    def g(w):
        return complex(sys(1j * w))

    target = -math.pi * eps / (4 * d)
    ws = np.geomspace(1e-2, 1e2, 4000)
    im = np.array([g(w).imag for w in ws]) - target
    i = next(i for i in range(len(ws) - 1) if im[i] * im[i + 1] <= 0 and g(ws[i]).real < 0)
    w = brentq(lambda w: g(w).imag - target, ws[i], ws[i + 1], xtol=1e-14)
    return -1.0 / g(w).real, 2 * math.pi / w, g(w)


def test_higher_order_plant_ku_tu_against_describing_function_and_exact_point():
    # 1/(s+1)^4 without hysteresis: the describing function's Ku = 4, Tu = 2 pi; the
    # sampled loop's exact ultimate point differs by the hold (-0.5 %, +0.25 %). The relay's
    # peak amplitude carries the output's harmonics (+2 %), so its Ku is 2 % low, Tu 1 % long
    plan, run = _relay(LAG4, h=0.01, setpoint=0.0, bias=0.0, hysteresis=0.0, cycles=8)
    res = analyze_relay(run.log(), plan)
    assert len(res.cycles) == plan.cycles
    ku_df, tu_df, _ = _describing_function(LAG4, 1.0, 0.0)
    assert (ku_df, tu_df) == pytest.approx((4.0, 2 * math.pi), rel=1e-9)
    ku_exact, tu_exact = ultimate_gain(make_settings(plant=LAG4, h=0.01, dt_kin=0.01,
                                                     horizon=1.0))
    assert res.ku.value == pytest.approx(ku_df, rel=0.03)
    assert res.tu.value == pytest.approx(tu_df, rel=0.015)
    assert res.ku.value == pytest.approx(ku_exact, rel=0.03)
    assert res.tu.value == pytest.approx(tu_exact, rel=0.015)
    assert res.amplitude.value == pytest.approx(4 / (math.pi * ku_df), rel=0.03)
    assert res.model is None and "symmetric" in res.model_note  # no bias: no model


def test_hysteresis_correction_matches_the_describing_function():
    # with eps the relay finds -1/N(a) = -(pi/4d)(sqrt(a^2 - eps^2) + j eps): the corrected
    # Ku is -1/Re G there; the uncorrected 4d/(pi a) = 1/|G| is off by sqrt(1 - (eps/a)^2)
    eps = 0.12
    plan, run = _relay(LAG4, h=0.01, setpoint=0.0, bias=0.0, hysteresis=eps, cycles=8)
    res = analyze_relay(run.log(), plan)
    ku_df, tu_df, g = _describing_function(LAG4, 1.0, eps)
    a = res.amplitude.value
    uncorrected = 4.0 / (math.pi * a)
    assert res.ku.value == pytest.approx(4.0 / (math.pi * math.sqrt(a * a - eps * eps)))
    assert abs(res.ku.value / ku_df - 1) < 0.04
    assert abs(uncorrected / ku_df - 1) > 2 * abs(res.ku.value / ku_df - 1)
    assert res.tu.value == pytest.approx(tu_df, rel=0.02)


@pytest.mark.parametrize("tau,delay,low,high", [(5.0, 0.5, 0.78, 0.86), (0.2, 2.0, 1.15, 1.27)])
def test_describing_function_error_on_first_order_plus_delay(tau, delay, low, high):
    # the relay's Ku against the exact one: a lag-dominant plant's output is near a
    # triangle wave (peak a = pi^2/8 of its fundamental: Ku about -19 %), a delay-dominant
    # one's near a square wave (a = pi/4 of its fundamental: Ku up to +27 %)
    plant = {"tf": {"num": [1.0], "den": [tau, 1.0]}, "delay": delay}
    plan, run = _relay(plant, setpoint=0.0, bias=0.0, hysteresis=0.0, cycles=5)
    res = analyze_relay(run.log(), plan)
    ku, tu = ultimate_gain(make_settings(plant=plant, h=plan.h, dt_kin=plan.h, horizon=1.0))
    assert low < res.ku.value / ku < high


# -- gains and the hand-off --------------------------------------------------------------

def test_gains_checked_on_the_model_and_handed_to_ask(tmp_path):
    plan, run = _relay(FOPDT)
    res = analyze_relay(run.log(), plan)
    assert set(res.candidates) == {"ziegler-nichols-pi", "ziegler-nichols-pid",
                                   "tyreus-luyben-pi", "tyreus-luyben-pid", "amigo-pi",
                                   "amigo-pid"}
    s = make_settings(plant=res.plant, h=plan.h, dt_kin=plan.h, integral="trapezoid", horizon=1.0)
    for c in res.candidates.values():
        assert c.check.spectral_radius == pytest.approx(spectral_radius(**c.gains.gains,
                                                                        settings=s), rel=1e-12)
    best = res.candidates[res.recommended]
    assert best.check.stable and best.check.gain_margin >= 2.0
    # the recommended gains on the true plant: stable, with the margins found on the model
    on_truth = assess(best.gains.gains, FOPDT, h=plan.h)
    assert on_truth.stable
    assert on_truth.gain_margin == pytest.approx(best.check.gain_margin, rel=1e-3)
    # the hand-off: a valid hardware config starting there, checked on the model
    path = tmp_path / "hardware.yaml"
    path.write_text(yaml.safe_dump(hardware_config(res)))
    cfg, settings = load_hardware_config(path)
    assert cfg.start.model_dump() == best.gains.gains and cfg.safety is not None
    assert settings.plant == Plant.from_config(res.plant) and settings.h == plan.h
    with pytest.raises(InputError, match="rule: 'simc' is not a candidate"):
        hardware_config(res, rule="simc")
    assert assess(best.gains.gains, res.plant, h=plan.h) == best.check
    # checking on a plant needs the step: said so, not a TypeError from deep in the settings
    with pytest.raises(TypeError, match="h: the controller step is needed"):
        candidates(1.0, 1.0, plant=res.plant)


def test_without_a_plan_and_with_a_coarse_sensor():
    # no plan: levels from u, hysteresis 0, rest 0: the plan's answer when those hold, but
    # for the last cycle, which only the plan tells from a stop at the time limit
    plan, run = _relay(FOPDT, hysteresis=0.0)
    with_plan, without = analyze_relay(run.log(), plan), analyze_relay(run.log())
    assert (without.high, without.low, without.hysteresis) == (plan.high, plan.low, 0.0)
    assert without.cycles == with_plan.cycles[:-1]
    assert without.ku.value == pytest.approx(with_plan.ku.value, rel=0.01)
    assert without.model.params == pytest.approx(with_plan.model.params, rel=1e-9, abs=1e-12)
    # a sensor quantised to 1/60 of the amplitude leaves equal samples at the peaks: not clipping
    coarse = run.log().y.round(2)
    res = analyze_relay(log_from_arrays(run.t, run.u, coarse), plan)
    assert res.ku.value == pytest.approx(with_plan.ku.value, rel=0.02)


# -- the command line and bad input ------------------------------------------------------

def _write_plan(path, **values):
    path.write_text(yaml.safe_dump({**PLAN, **values}))
    return path


def test_cli_simulate_then_analyse(tmp_path, capsys):
    plan = _write_plan(tmp_path / "relay.yaml")
    plant = tmp_path / "plant.yaml"
    plant.write_text(yaml.safe_dump(FOPDT))
    log = tmp_path / "log.csv"
    assert main(["simulate", "--relay", str(plan), "--plant", str(plant), "--csv", str(log),
                 "--plot", str(tmp_path / "run.png"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["stop"] == "done"
    out = tmp_path / "out"
    assert main(["relay", str(log), "--relay", str(plan), "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert sorted(p.name for p in out.iterdir()) == ["hardware.yaml", "model.yaml", "relay.json",
                                                     "relay.png"]
    assert json.loads((out / "relay.json").read_text()) == doc
    assert doc["model"]["params"]["tau"] == pytest.approx(TAU, rel=1e-6)
    assert Plant.from_config(yaml.safe_load((out / "model.yaml").read_text())) == \
        Plant.from_config(doc["model"]["plant"])
    load_hardware_config(out / "hardware.yaml")
    assert main(["relay", str(log), "--relay", str(plan)]) == 0
    text = capsys.readouterr().out
    assert "Ku (hysteresis corrected)" in text and "amigo-pid" in text
    # an existing folder is refused, the folder left as it was
    assert main(["relay", str(log), "--relay", str(plan), "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err


def _bad_logs(tmp_path):
    plan, run = _relay(FOPDT)
    cols = run.columns()
    t = np.array(cols["t"])
    first_up = np.flatnonzero(np.diff(cols["u"]) > 0)[0] + 1
    yield "no cycle", {k: v[:first_up + 5] for k, v in cols.items()}, "no complete relay cycle"
    y = np.minimum(cols["y"], cols["y"].max() - 0.1)
    yield "clipped", {**cols, "y": y}, "column y: clipped"
    t2 = t.copy()
    t2[100:] += 0.01
    yield "non-uniform", {**cols, "t": t2}, "irregular sampling"
    yield "never switched", {**cols, "u": np.full(t.size, plan.high)}, "the relay never switched"
    short = {k: v[:np.flatnonzero(np.diff(cols["u"]) > 0)[2] + 2] for k, v in cols.items()}
    yield "too few steady", short, "steady cycle(s) of 2; the analysis needs 3"
    yield "not a relay", {**cols, "u": cols["u"] + 0.01 * np.sin(t)}, "is not a relay level"


def test_bad_logs_exit_2_with_one_line_and_write_nothing(tmp_path, capsys):
    plan = _write_plan(tmp_path / "relay.yaml")
    for name, columns, needle in _bad_logs(tmp_path):
        log = tmp_path / f"{name}.csv"
        write_csv(log, columns)
        out = tmp_path / f"out-{name}"
        capsys.readouterr()
        assert main(["relay", str(log), "--relay", str(plan), "--out", str(out)]) == 2, name
        err = capsys.readouterr().err
        assert needle in err and len(err.strip().splitlines()) == 1, (name, err)
        assert "Traceback" not in err and not out.exists(), name


def test_bad_plans_and_options_exit_2(tmp_path, capsys):
    plan, run = _relay(FOPDT)
    log = tmp_path / "log.csv"
    write_csv(log, run.columns())
    cases = [
        (["--relay", str(_write_plan(tmp_path / "a.yaml", h=0.02))], "differs from the relay's h"),
        (["--relay", str(_write_plan(tmp_path / "b.yaml", speed=1))], "speed: unknown key"),
        (["--relay", str(_write_plan(tmp_path / "c.yaml", amplitude=2.0))],
         "never at a relay level"),
        (["--steady-cycles", "1"], "argument --steady-cycles: must be >= 2 (got 1)"),
        (["--derivative-filter", "-1"], "derivative_filter: must be >= 0"),
    ]
    for extra, needle in cases:
        capsys.readouterr()
        assert main(["relay", str(log), *extra, "--out", str(tmp_path / "o")]) == 2, extra
        err = capsys.readouterr().err
        assert needle in err and len(err.strip().splitlines()) == 1, (extra, err)
        assert not (tmp_path / "o").exists()
    assert main(["simulate", "--relay", str(tmp_path / "a.yaml"), "--h", "0.01"]) == 2
    assert "--h: not an option of a relay run" in capsys.readouterr().err


def test_docs_relay_md_examples_run(tmp_path, monkeypatch):
    # every python block of docs/relay.md runs, in order, in a scratch folder
    from pathlib import Path

    text = (Path(__file__).resolve().parent.parent / "docs" / "relay.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 3
    monkeypatch.chdir(tmp_path)
    namespace = {}
    for block in blocks:
        exec(compile(block, "docs/relay.md", "exec"), namespace)  # noqa: S102


def test_tune_on_the_fitted_model_is_a_candidate_and_preferred():
    from tuner.design import tune

    plan, run = _relay(FOPDT)
    res = analyze_relay(run.log(), plan, tune=True)
    tuned = res.candidates["tune-pid"]
    # the gains are tuner.tune's on the fitted model, checked exactly on it
    # the loop the checks use: trapezoid, and the simulator's default 3-point derivative
    again = tune(res.model.plant, "PID", h=res.dt, derivative="backward3").gains
    assert tuned.gains.gains == pytest.approx(again, rel=1e-12)
    assert tuned.check.stable and tuned.check.ms <= 1.4 + 1e-9
    assert res.recommended == "tune-pid"
    assert "tune-pid" not in analyze_relay(run.log(), plan).candidates
