"""Identification (tuner.identify) against an independent exact ZOH simulation of known plants."""

import json

import control
import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import cont2discrete

from tuner.cli import main
from tuner.errors import InputError
from tuner.identify import MODELS, fit_percent, identify, model_response
from tuner.io import write_csv
from tuner.logs import log_from_arrays

DT = 0.1
N = 400


def zoh_delayed(num, den, delay, u, dt):
    """Exact samples of ``num/den e^{-delay s}`` under a held input, zero before t_0.

    Independent of tuner: python-control's realisation, scipy's ZOH over the two
    parts of each interval (before and after the delayed input switches).
    """
    ss = control.tf2ss(control.tf(num, den))
    sys = (ss.A, ss.B, ss.C, ss.D)
    n = int(np.floor(delay / dt + 1e-12))
    f = delay - n * dt
    first = cont2discrete(sys, f, "zoh")[:2] if f > 1e-15 else None
    rest = cont2discrete(sys, dt - f, "zoh")[:2]
    x = np.zeros((ss.A.shape[0], 1))
    out = np.empty(len(u))
    held = lambda j: u[j] if j >= 0 else 0.0  # noqa: E731
    for k in range(len(u)):
        out[k] = (ss.C @ x).item()
        if first is not None:
            x = first[0] @ x + first[1] * held(k - n - 1)
        x = rest[0] @ x + rest[1] * held(k - n)
    return out


def tf_of(model, p):
    """(num, den, delay) of a model's parameters."""
    if model.startswith("integrator"):
        return [p["k"]], [1.0, 0.0], p.get("delay", 0.0)
    if model == "fopdt":
        return [p["k"]], [p["tau"], 1.0], p["delay"]
    return [p["k"]], [p["tau1"] * p["tau2"], p["tau1"] + p["tau2"], 1.0], p["delay"]


def step(n=N, at=2.0, dt=DT):
    return (dt * np.arange(n) >= at).astype(float)


def prbs(seed, n=N, hold=10):
    u = np.repeat(np.random.default_rng(seed).choice([-1.0, 1.0], n // hold + 1), hold)[:n]
    u[:3] = 0.0
    return u


# the robot: x_{k+1} = x_k + r*dt_kin*w_k on the controller grid t_k = k*h is k/s with k = r*dt_kin/h
ROBOT_K = 0.05 * 0.02 / 0.01

TRUTH = {
    "fopdt": {"k": 2.0, "tau": 1.5, "delay": 0.73},
    "sopdt": {"k": 1.0, "tau1": 2.0, "tau2": 0.7, "delay": 0.43},
    "integrator": {"k": ROBOT_K},
    "integrator-delay": {"k": ROBOT_K, "delay": 0.37},
}


@settings(max_examples=30)
@given(model=st.sampled_from(MODELS), k=st.floats(-5, 5).filter(lambda v: abs(v) > 1e-3),
       tau1=st.floats(0.05, 5.0), tau2=st.floats(0.05, 5.0), delay=st.floats(0.0, 2.0),
       seed=st.integers(0, 1000))
def test_model_response_is_the_exact_zoh_response(model, k, tau1, tau2, delay, seed):
    names = {"integrator": ("k",), "integrator-delay": ("k", "delay"),
             "fopdt": ("k", "tau", "delay"), "sopdt": ("k", "tau1", "tau2", "delay")}[model]
    allp = {"k": k, "tau": tau1, "tau1": tau1, "tau2": tau2, "delay": delay}
    p = {n: allp[n] for n in names}
    u = np.random.default_rng(seed).normal(size=120)
    got = model_response(model, {**p, "y0": 0.25}, u, DT)
    want = 0.25 + zoh_delayed(*tf_of(model, p), u, DT)
    assert np.allclose(got, want, rtol=1e-9, atol=1e-9 * np.max(np.abs(want)))


def test_response_is_continuous_in_the_delay_across_whole_samples():
    u = prbs(3, n=100)
    for n in (1, 2, 5):
        below = model_response("sopdt", {"k": 1, "tau1": 1, "tau2": 0.3, "delay": n * DT - 1e-9}, u, DT)
        above = model_response("sopdt", {"k": 1, "tau1": 1, "tau2": 0.3, "delay": n * DT + 1e-9}, u, DT)
        assert np.max(np.abs(below - above)) < 1e-7


@pytest.mark.parametrize("model", MODELS)
def test_noiseless_step_recovers_the_parameters_exactly(model):
    p = TRUTH[model]
    y = 0.3 + zoh_delayed(*tf_of(model, p), step(), DT)
    res = identify(log_from_arrays(DT * np.arange(N), step(), y), model)
    for name, value in {**p, "y0": 0.3}.items():
        assert res.params[name] == pytest.approx(value, rel=1e-6, abs=1e-9), name
    assert res.fit_percent > 99.999


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("seed", [0, 1])
def test_noisy_step_within_three_standard_errors_and_validation_fit(model, seed):
    p = TRUTH[model]
    u = step()
    clean = 0.3 + zoh_delayed(*tf_of(model, p), u, DT)
    noise = np.random.default_rng(seed).normal(0.0, 0.01 * np.ptp(clean), N)  # 1 % of the range
    t = DT * np.arange(N)
    uv = prbs(100 + seed)
    val = log_from_arrays(t, uv, 0.3 + zoh_delayed(*tf_of(model, p), uv, DT))  # noiseless PRBS
    res = identify(log_from_arrays(t, u, clean + noise), model, validate=val)
    assert res.model == model and not res.at_bound
    for name, value in {**p, "y0": 0.3}.items():
        se = res.stderr[name]
        assert 0 < se < np.inf
        assert abs(res.params[name] - value) <= 3 * se, (name, res.params[name], value, se)
    assert res.validation_fit_percent >= 95.0


def test_standard_errors_are_calibrated_over_seeds():
    # 3 standard errors would be easy with inflated errors: check their scale too
    p = TRUTH["fopdt"]
    u = step(n=250)
    clean = zoh_delayed(*tf_of("fopdt", p), u, DT)
    t = DT * np.arange(250)
    z = []
    for seed in range(40):
        y = clean + np.random.default_rng(seed).normal(0.0, 0.01 * np.ptp(clean), 250)
        res = identify(log_from_arrays(t, u, y), "fopdt")
        z.append([(res.params[k] - v) / res.stderr[k] for k, v in p.items()])
    spread = np.std(z, axis=0)
    assert np.all((spread > 0.6) & (spread < 1.5)), spread


@pytest.mark.parametrize("model", MODELS)
def test_auto_picks_the_true_model_by_bic(model):
    p = TRUTH[model]
    u = prbs(7)
    clean = zoh_delayed(*tf_of(model, p), u, DT)
    y = clean + np.random.default_rng(5).normal(0.0, 0.01 * np.ptp(clean), N)
    res = identify(log_from_arrays(DT * np.arange(N), u, y), "auto")
    assert res.model == model
    assert set(res.candidates) == set(MODELS)
    assert res.bic == min(c["bic"] for c in res.candidates.values())


def test_robot_log_from_tuner_simulate_gives_k_r_dt_kin_over_h():
    # the timing convention of tuner.logs is that of tuner.simulate: x[k+1] follows from w[k]
    from tuner import simulate

    res = simulate(10.8, 17.7, 3.2)  # paper mode: h = 0.01, dt_kin = 0.02, r = 0.05
    log = log_from_arrays(res.t, res.w, res.x)
    fit = identify(log, "integrator")
    assert fit.params["k"] == pytest.approx(ROBOT_K, rel=1e-9)
    assert fit.params["y0"] == pytest.approx(0.0, abs=1e-9)
    assert fit.plant == {"tf": {"num": [pytest.approx(ROBOT_K, rel=1e-9)], "den": [1.0, 0.0]}}


@pytest.mark.parametrize("model", ["integrator-delay", "fopdt", "sopdt"])
def test_plant_mapping_rounds_the_delay_and_means_what_it_says(model):
    p = TRUTH[model]
    y = zoh_delayed(*tf_of(model, p), step(), DT)
    res = identify(log_from_arrays(DT * np.arange(N), step(), y), model)
    samples = int(round(p["delay"] / DT))
    assert res.delay_samples == samples and res.plant["delay"] == pytest.approx(samples * DT)
    assert res.params["delay"] == pytest.approx(p["delay"], rel=1e-6)
    # the mapping read back by python-control, with its delay as whole samples
    tf = control.tf(res.plant["tf"]["num"], res.plant["tf"]["den"])
    d = control.c2d(tf, DT, "zoh")
    shifted = np.concatenate((np.zeros(samples), step()[:N - samples]))
    yd = control.forced_response(d, U=shifted).outputs
    rounded = {**res.params, "delay": samples * DT}
    assert np.allclose(yd + res.params["y0"], model_response(model, rounded, step(), DT), atol=1e-9)
    assert res.rounded_fit_percent == pytest.approx(fit_percent(y, yd + res.params["y0"]))
    assert res.rounded_fit_percent < res.fit_percent


def test_fixed_offset_takes_the_first_sample():
    p = TRUTH["fopdt"]
    y = 1.5 + zoh_delayed(*tf_of("fopdt", p), step(), DT)
    res = identify(log_from_arrays(DT * np.arange(N), step(), y), "fopdt", offset=False)
    assert res.params["y0"] == 1.5 and "y0" not in res.stderr
    assert res.params["tau"] == pytest.approx(1.5, rel=1e-6)


def test_fit_percent_is_matlab_compare():
    y = np.array([0.0, 1.0, 2.0, 5.0])
    yhat = np.array([0.5, 1.0, 2.0, 4.0])
    assert fit_percent(y, yhat) == pytest.approx(
        100 * (1 - np.sqrt(0.25 + 1.0) / np.sqrt(np.sum((y - 2.0) ** 2))))
    assert fit_percent(y, y) == 100.0


@pytest.mark.parametrize("call,needle", [
    (lambda log: identify(log, "arx"), "model: unknown model 'arx'"),
    (lambda log: identify(log_from_arrays(log.t, 0 * log.u, log.y), "fopdt"), "input is zero"),
    (lambda log: identify(log_from_arrays(log.t, log.u, 0 * log.y + 2), "fopdt"),
     "output never changes"),
    (lambda log: identify(log, "fopdt", validate=log_from_arrays(2 * log.t, log.u, log.y)),
     "sample time 0.2 s differs"),
    (lambda log: model_response("fopdt", {"k": 1, "tau": 1}, log.u, DT), "fopdt needs delay"),
    (lambda log: model_response("fopdt", {"k": 1, "tau": 1, "delay": 0, "gain": 2}, log.u, DT),
     "unknown parameter(s) gain"),
    (lambda log: model_response("fopdt", {"k": 1, "tau": -1, "delay": 0}, log.u, DT),
     "params.tau: must be > 0"),
    (lambda log: model_response("fopdt", {"k": 1, "tau": 1, "delay": -1}, log.u, DT),
     "params.delay: must be >= 0"),
])
def test_bad_input_is_one_line(call, needle):
    log = log_from_arrays(DT * np.arange(N), step(), zoh_delayed([1], [1, 1], 0, step(), DT))
    with pytest.raises(InputError) as err:
        call(log)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_result_json_is_strict_and_names_the_model():
    y = zoh_delayed([2.0], [1.5, 1.0], 0.73, step(), DT)
    res = identify(log_from_arrays(DT * np.arange(N), step(), y), "fopdt")
    data = json.loads(json.dumps(res.to_dict(), allow_nan=False))
    assert data["model"] == res.plant and data["model_name"] == "fopdt"
    assert set(data["params"]) == {"k", "tau", "delay", "y0"} and data["criterion"] == "bic"


# -- command line ---------------------------------------------------------------

def _log_file(path, u, y):
    write_csv(path, {"t": DT * np.arange(len(u)), "u": u, "y": y})
    return path


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_json_and_output_folder(capsys, tmp_path):
    p = TRUTH["fopdt"]
    y = 0.3 + zoh_delayed(*tf_of("fopdt", p), step(), DT)
    y += np.random.default_rng(0).normal(0, 0.01 * np.ptp(y), N)
    log = _log_file(tmp_path / "step.csv", step(), y)
    uv = prbs(9)
    val = _log_file(tmp_path / "prbs.csv", uv, 0.3 + zoh_delayed(*tf_of("fopdt", p), uv, DT))
    code, out, err = run(capsys, "identify", log, "--model", "fopdt", "--json", "--validate", val)
    assert code == 0 and err == ""
    data = json.loads(out)
    for key in ("model", "params", "stderr", "fit_percent", "validation_fit_percent"):
        assert key in data
    assert data["validation_fit_percent"] >= 95.0
    res = identify(log, "fopdt", validate=val)
    assert data["params"] == res.params and data["model"] == res.plant

    out_dir = tmp_path / "out"
    code, out, err = run(capsys, "identify", log, "--model", "fopdt", "--out", out_dir,
                         "--validate", val)
    assert code == 0 and err == ""
    assert sorted(f.name for f in out_dir.iterdir()) == ["fit.png", "identify.json", "model.yaml"]
    assert yaml.safe_load((out_dir / "model.yaml").read_text()) == res.plant
    assert json.loads((out_dir / "identify.json").read_text())["fit_percent"] == res.fit_percent
    assert (out_dir / "fit.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # never overwritten without --force
    code, _, err = run(capsys, "identify", log, "--model", "fopdt", "--out", out_dir)
    assert code == 2 and "already exists" in err and err.count("\n") == 1
    assert run(capsys, "identify", log, "--model", "fopdt", "--out", out_dir, "--force")[0] == 0


@pytest.mark.parametrize("content,needle", [
    ("t,u,y\n" + "".join(f"{k * 0.1!r},1,2\n" for k in range(5)), "5 data row(s)"),
    ("t,u,y\n" + "".join(f"{k * 0.1!r},1,{'nan' if k == 4 else 1}\n" for k in range(20)),
     "line 6 (data row 5), column y: not a finite number"),
    ("t,u,x\n" + "".join(f"{k * 0.1!r},1,2\n" for k in range(20)), "unknown column(s) 'x'"),
])
@pytest.mark.parametrize("which", ["log", "validation"])
def test_cli_bad_log_exit_2_one_line_nothing_written(capsys, tmp_path, content, needle, which):
    bad = tmp_path / "bad.csv"
    bad.write_text(content)
    good = _log_file(tmp_path / "good.csv", step(), zoh_delayed([1], [1, 1], 0.2, step(), DT))
    log, val = (bad, good) if which == "log" else (good, bad)
    out_dir = tmp_path / "out"
    code, out, err = run(capsys, "identify", log, "--model", "auto", "--out", out_dir,
                         "--validate", val)
    assert code == 2 and needle in err and err.count("\n") == 1 and "Traceback" not in err
    assert out == "" and not out_dir.exists()


def test_cli_unknown_model_and_missing_file(capsys, tmp_path):
    code, _, err = run(capsys, "identify", tmp_path / "none.csv", "--model", "fopdt")
    assert code == 2 and "no such file" in err and err.count("\n") == 1
    code, _, err = run(capsys, "identify", tmp_path / "none.csv", "--model", "arx")
    assert code == 2 and "--model" in err and err.count("\n") == 1


def test_y_fit_is_the_model_response_on_a_noisy_log():
    # y_fit is the fitted model's output, not the data reflected about it
    t = DT * np.arange(N)
    u = step()
    y = model_response("fopdt", {**TRUTH["fopdt"], "y0": 0.5}, u, DT)
    noisy = y + np.random.default_rng(5).normal(0.0, 0.05, y.size)
    res = identify(log_from_arrays(t, u, noisy), "fopdt")
    np.testing.assert_allclose(res.y_fit, model_response("fopdt", res.params, u, DT), atol=1e-12)


def test_start_is_polished_with_the_grid_and_checked():
    t = DT * np.arange(N)
    u = prbs(3)
    truth = {**TRUTH["sopdt"], "y0": 0.2}
    log = log_from_arrays(t, u, model_response("sopdt", truth, u, DT))
    res = identify(log, "sopdt", start={"tau1": 1.8, "tau2": 0.8, "delay": 0.4})
    assert res.params == pytest.approx(truth, rel=1e-7, abs=1e-9)
    for start, needle in (({"tau": 1.0}, "sopdt starts from exactly tau1, tau2, delay"),
                          ({"tau1": 1.0, "tau2": 1.0, "delay": -1.0}, "start.delay: must be >= 0")):
        with pytest.raises(InputError, match=needle):
            identify(log, "sopdt", start=start)
    with pytest.raises(InputError, match="start: needs one model, not auto"):
        identify(log, start={"tau": 1.0, "delay": 0.1})
