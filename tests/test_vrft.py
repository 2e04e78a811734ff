"""VRFT (tuner.vrft): exact gains on achievable models, the flexible-transmission benchmark
against an independently built least-squares problem, instrumental variables under noise."""

import json

import control
import numpy as np
import pytest
from scipy.linalg import solve_triangular
from scipy.signal import lfilter

from reference_loop import backward3, simpson_paper_integral
from tuner.cli import main
from tuner.errors import InputError
from tuner.io import write_csv
from tuner.logs import log_from_arrays
from tuner.plant import Plant
from tuner.stability import gain_margin, is_stable
from tuner.vrft import GAINS, read_reference_model, vrft

H = 0.01
ROBOT = control.c2d(control.tf([0.05], [1, 0]), H)        # the robot, consistent mode (dt_kin = h)
LAGS = control.c2d(control.tf([1.0], [0.5, 1.5, 1.0]), 0.05)  # 1/((s + 1)(0.5 s + 1))


def pid_tf(gains, integral, derivative, h, dt):
    """The PID's transfer function, from the rules' steady stencils (written out here)."""
    kp, ki, kd = gains
    z = control.tf([1, 0], [1], dt)
    c = kp + 0 * z
    if ki:
        c = c + ki * {"trapezoid": h / 2 * (z + 1) / (z - 1), "rectangle": h / (z - 1)}[integral]
    if kd:
        c = c + kd * {"backward2": (z - 1) / (h * z),
                      "backward3": (1.5 * z**2 - 2 * z + 0.5) / (h * z**2)}[derivative]
    return c


def reference_model(plant, gains, integral, derivative, h=None):
    dt = plant.dt
    return control.feedback(pid_tf(gains, integral, derivative, h or dt, dt) * plant, 1)


def prbs(n, seed, hold=20, rest=5):
    u = np.repeat(np.random.default_rng(seed).choice([-1.0, 1.0], n // hold + 1), hold)[:n]
    u[:rest] = 0.0  # the experiment starts at rest
    return u


def open_loop_log(plant, u, noise=None):
    y = control.forced_response(plant, U=u).outputs
    if noise is not None:
        y = y + noise
    return log_from_arrays(plant.dt * np.arange(len(u)), u, y)


def close(gains, expected, tol=1e-6):
    return all(abs(gains[g] - e) <= tol * max(1.0, abs(e)) for g, e in zip(GAINS, expected))


# -- (a) exact gains when the reference model is achievable ---------------------

LTI_CASES = [
    (ROBOT, (10.8, 17.7, 3.2), "PID", "trapezoid", "backward2"),
    (ROBOT, (10.8, 17.7, 3.2), "PID", "trapezoid", "backward3"),
    (ROBOT, (10.8, 17.7, 3.2), "PID", "rectangle", "backward3"),
    (ROBOT, (10.8, 17.7, 0.0), "PI", "trapezoid", "backward3"),
    (ROBOT, (10.8, 0.0, 3.2), "PD", "trapezoid", "backward2"),
    (LAGS, (2.0, 1.5, 0.3), "PID", "trapezoid", "backward2"),
    (LAGS, (2.0, 1.5, 0.0), "PI", "rectangle", "backward2"),
]


@pytest.mark.parametrize("prefilter", ["model", "spectrum", "none"])
@pytest.mark.parametrize("plant,gains,structure,integral,derivative", LTI_CASES)
def test_exact_gains_for_an_achievable_model(plant, gains, structure, integral, derivative,
                                             prefilter):
    m = reference_model(plant, gains, integral, derivative)
    log = open_loop_log(plant, prbs(2000, seed=1))
    res = vrft(log, m, structure=structure, integral=integral, derivative=derivative,
               prefilter=prefilter)
    assert close(res.gains, gains), res.gains
    assert res.cost < 1e-12 * np.mean(log.u ** 2) * 1e3
    assert res.structure == structure and not res.instrumental


@pytest.mark.parametrize("rule,quirk", [("simpson-paper", True), ("simpson", False)])
@pytest.mark.parametrize("h", [H, H / 2])
def test_exact_gains_with_the_simpson_rules(rule, quirk, h):
    # A Simpson PID is 2-periodic: with an LTI plant no LTI M is exactly achievable.
    # Achievable data are made the other way round: pick the virtual reference,
    # y = M rbar, e = rbar - y, and u = the Simpson PID of e (the SPEC's O(n^2)
    # transcription, tests/reference_loop.py); (u, y) then come from the plant
    # for which this M is achieved exactly by those gains.
    gains = (10.8, 17.7, 3.2)
    m = reference_model(ROBOT, gains, "trapezoid", "backward3")
    n = 600
    rbar = np.zeros(n)
    rbar[5:] = np.repeat(np.random.default_rng(2).normal(size=n // 20 + 1), 20)[:n - 5]
    y = control.forced_response(m, U=rbar).outputs
    e = rbar - y
    kp, ki, kd = gains
    u = np.array([kp * e[k] + ki * simpson_paper_integral(e[:k + 1], h, quirk)
                  + kd * backward3(e[:k + 1], h) for k in range(n)])
    res = vrft(log_from_arrays(H * np.arange(n), u, y), m, integral=rule,
               derivative="backward3", h=h)
    # the synthetic data meet the model to about 5e-7 rms (VRFT cost ~3e-13), which moves
    # the least-squares gains by ~1e-6 relative: how much depends on the CPU's BLAS
    assert close(res.gains, gains, tol=1e-5), res.gains
    assert res.h == h and res.dt == H


def test_simpson_rule_does_not_match_an_lti_model_exactly():
    # the same data and M that the trapezoid PID matches exactly
    gains = (10.8, 17.7, 3.2)
    m = reference_model(ROBOT, gains, "trapezoid", "backward3")
    log = open_loop_log(ROBOT, prbs(2000, seed=1))
    exact = vrft(log, m, integral="trapezoid", derivative="backward3")
    simpson = vrft(log, m, integral="simpson-paper", derivative="backward3")
    assert simpson.cost > 1e6 * exact.cost
    # not exact, though close: on this slowly switching input the two rules differ little
    assert not close(simpson.gains, gains, tol=1e-6)
    assert close(simpson.gains, gains, tol=1e-3)


def test_timing_is_that_of_tuner_simulate(tmp_path):
    # a closed-loop log of tuner's own loop (paper mode: h = 0.01, dt_kin = 0.02), the
    # reference stepping after a few samples so the rules' start-up sees zero error;
    # VRFT with the loop's transfer function returns the simulated gains
    from tuner import simulate

    ref_csv = tmp_path / "ref.csv"
    write_csv(ref_csv, {"t": [0.0, 0.05, 0.06, 3.0], "ref": [0.0, 0.0, 1.0, 1.0]})
    gains = (10.8, 17.7, 3.2)
    res = simulate(*gains, integral="trapezoid", derivative="backward2", reference_shape="csv",
                   reference_csv=str(ref_csv), horizon=3.0)
    log = log_from_arrays(res.t, res.w, res.x, r=res.ref)
    plant = control.c2d(control.tf([0.05 * 0.02 / 0.01], [1, 0]), 0.01)  # x_{k+1} = x_k + r dt_kin w_k
    m = reference_model(plant, gains, "trapezoid", "backward2")
    out = vrft(log, m, integral="trapezoid", derivative="backward2")
    assert close(out.gains, gains), out.gains


def test_matching_error_is_the_tuner_loop_against_the_model():
    from tuner import simulate

    gains = (10.8, 17.7, 3.2)
    m = reference_model(ROBOT, gains, "trapezoid", "backward2")
    log = open_loop_log(ROBOT, prbs(1500, seed=4))
    res = vrft(log, m, integral="trapezoid", derivative="backward2",
               plant=control.tf([0.05], [1, 0]))  # continuous: discretised at the log's step
    # the loop is held against M from a running start, as M's transfer function starts
    loop = simulate(*(res.gains[g] for g in GAINS), integral="trapezoid", derivative="backward2",
                    dt_kin=H, horizon=(len(log) - 1) * H, start="running")
    y_m = control.forced_response(m, U=np.ones(len(log))).outputs
    assert loop.x.shape == y_m.shape
    expected = np.linalg.norm(loop.x - y_m) / np.linalg.norm(y_m)
    assert res.matching_error == pytest.approx(expected, rel=1e-6, abs=1e-12)
    # the gains are exact and M is achievable: the running loop is M to rounding
    assert res.matching_error < 1e-6
    # at rest (the paper's start-up) the same gains miss M by the missing derivative kick
    rest = simulate(*(res.gains[g] for g in GAINS), integral="trapezoid", derivative="backward2",
                    dt_kin=H, horizon=(len(log) - 1) * H, start="at-rest")
    assert 0.001 < np.linalg.norm(rest.x - y_m) / np.linalg.norm(y_m) < 0.05
    # exact stability and margin of the tuned loop, as tuner.stability gives them
    opts = dict(integral="trapezoid", derivative="backward2", plant=control.tf([0.05], [1, 0]),
                dt_kin=H)
    assert res.stable is True
    assert res.gain_margin == gain_margin(*(res.gains[g] for g in GAINS), **opts)
    # against an independent form: the trapezoid PID on ROBOT is LTI, so the gain margin is
    # where the closed-loop poles of C(kappa) P cross the unit circle
    kappa = res.gain_margin
    c = pid_tf([kappa * res.gains[g] for g in GAINS], "trapezoid", "backward2", H, H)
    poles = control.feedback(c * ROBOT, 1).poles()
    assert np.max(np.abs(poles)) == pytest.approx(1.0, abs=1e-8)
    # an unstable result is reported as such (JSON: no NaN)
    bad = vrft(log, m, integral="trapezoid", derivative="backward2", plant=control.tf([5.0], [1, 0]))
    assert bad.stable is False and bad.stable == is_stable(
        *(bad.gains[g] for g in GAINS), **{**opts, "plant": control.tf([5.0], [1, 0])})
    assert json.loads(json.dumps(bad.to_dict(), allow_nan=False))["gain_margin"] is None


def test_known_plant_forms_agree():
    # a python-control system, a Plant and a plant mapping give the same report; a
    # discrete plant must be at the log's step
    log = open_loop_log(ROBOT, prbs(600, seed=3))
    m = reference_model(ROBOT, (10.8, 17.7, 3.2), "trapezoid", "backward2")
    opts = dict(integral="trapezoid", derivative="backward2")
    forms = [control.tf([0.05], [1, 0]), Plant.robot(0.05),
             {"tf": {"num": [0.05], "den": [1, 0]}}, ROBOT]
    reports = [vrft(log, m, plant=p, **opts) for p in forms]
    for r in reports[1:]:
        assert r.matching_error == pytest.approx(reports[0].matching_error, rel=1e-9)
        assert (r.stable, r.gain_margin) == pytest.approx((reports[0].stable,
                                                           reports[0].gain_margin), rel=1e-9)
    with pytest.raises(InputError, match="plant: sample time 0.02 s differs"):
        vrft(log, m, plant=control.c2d(control.tf([0.05], [1, 0]), 0.02), **opts)
    with pytest.raises(InputError, match="plant.tf.den"):
        vrft(log, m, plant={"tf": {"num": [1.0], "den": ["x"]}}, **opts)


# -- (b) the flexible transmission benchmark -----------------------------------

TS = 0.05
FLEX = control.tf([0.28261, 0.50666], [1, -1.41833, 1.58939, -1.31608, 0.88642], TS)
ALPHA = np.exp(-TS * 10.0)
# M(z) = z^-3 (1 - alpha)^2 / (1 - alpha z^-1)^2: three samples of delay, the plant's
# relative degree; powers of z^-1 below
M_B = np.array([0.0, 0.0, 0.0, (1 - ALPHA) ** 2])
M_A = np.array([1.0, -2 * ALPHA, ALPHA**2, 0.0])
FLEX_M = control.tf(M_B, M_A, TS)
BETA = {"backward2": np.array([1.0, -1.0]) / TS, "backward3": np.array([1.5, -2.0, 0.5]) / TS}


def _flex_log(n=512, seed=0):
    u = np.random.default_rng(seed).normal(size=n)
    u[:3] = 0.0
    return open_loop_log(FLEX, u)


def _solve(phi, target):
    return np.linalg.lstsq(phi, target, rcond=None)[0]


@pytest.mark.parametrize("derivative", ["backward2", "backward3"])
def test_flexible_transmission_against_the_causal_form(derivative):
    # With L = M(1 - M) the filtered virtual error is L (M^-1 - 1) y = (1 - M)^2 y:
    # no inverse of M. The controller basis (1, trapezoid, difference) as transfer
    # functions, applied after that filter (they commute: LTI, zero start).
    log = _flex_log()
    y, u = np.asarray(log.y), np.asarray(log.u)
    w = lfilter(M_A - M_B, M_A, lfilter(M_A - M_B, M_A, y))
    phi = np.column_stack([w, lfilter([TS / 2, TS / 2], [1.0, -1.0], w),
                           lfilter(BETA[derivative], [1.0], w)])
    target = lfilter(M_B, M_A, lfilter(M_A - M_B, M_A, u))
    for structure, cols in (("PID", [0, 1, 2]), ("PI", [0, 1])):
        res = vrft(log, FLEX_M, structure=structure, integral="trapezoid", derivative=derivative,
                   plant=FLEX)
        want = np.zeros(3)
        want[cols] = _solve(phi[:, cols], target)
        assert np.allclose([res.gains[g] for g in GAINS], want, rtol=1e-9, atol=1e-12)
        assert res.samples == len(log)
        assert np.isfinite(res.matching_error)


def test_flexible_transmission_unfiltered_against_a_triangular_solve():
    # L = 1: the virtual reference from the lower-triangular Toeplitz system of M's
    # impulse response (M rbar = y on the samples where it is determined)
    log = _flex_log(n=400, seed=3)
    y, u = np.asarray(log.y), np.asarray(log.u)
    n, d = len(y), 3
    g = lfilter(M_B, M_A, np.eye(1, n, 0)[0])  # impulse response, g[:3] == 0
    toeplitz = np.array([[g[i - j + d] if i >= j else 0.0 for j in range(n - d)]
                         for i in range(n - d)])
    rbar = solve_triangular(toeplitz, y[d:], lower=True)
    e = rbar - y[:n - d]
    phi = np.column_stack([e, lfilter([TS / 2, TS / 2], [1.0, -1.0], e),
                           lfilter(BETA["backward2"], [1.0], e)])
    want = _solve(phi, u[:n - d])
    res = vrft(log, FLEX_M, integral="trapezoid", derivative="backward2", prefilter="none")
    assert np.allclose([res.gains[g] for g in GAINS], want, rtol=1e-8)
    assert res.samples == n - d


# -- (c) noise: least squares is biased, instrumental variables are not --------

def test_instrumental_variables_are_unbiased_over_seeds():
    gains = (2.0, 1.5, 0.3)
    m = reference_model(LAGS, gains, "trapezoid", "backward2")
    u = prbs(1000, seed=123, hold=10)
    clean = control.forced_response(LAGS, U=u).outputs
    sigma = 0.01 * np.ptp(clean)
    t = LAGS.dt * np.arange(len(u))
    ls, iv = [], []
    for seed in range(20):
        rng = np.random.default_rng(seed)
        first = log_from_arrays(t, u, clean + rng.normal(0, sigma, len(u)))
        second = log_from_arrays(t, u, clean + rng.normal(0, sigma, len(u)))
        opts = dict(integral="trapezoid", derivative="backward2")
        ls.append([vrft(first, m, **opts).gains[g] for g in GAINS])
        res = vrft(first, m, instrument=second, **opts)
        assert res.instrumental
        iv.append([res.gains[g] for g in GAINS])
    ls, iv = np.array(ls), np.array(iv)
    truth = np.array(gains)
    sem_iv = iv.std(axis=0, ddof=1) / np.sqrt(len(iv))
    sem_ls = ls.std(axis=0, ddof=1) / np.sqrt(len(ls))
    assert np.all(np.abs(iv.mean(axis=0) - truth) <= 3 * sem_iv), (iv.mean(axis=0), sem_iv)
    assert np.all(np.abs(iv.mean(axis=0) - truth) <= 0.1 * truth)
    # plain least squares: ki and kd far off, by many of their own standard errors
    bias = np.abs(ls.mean(axis=0) - truth)
    assert np.all(bias[1:] > 10 * sem_ls[1:]) and np.all(bias[1:] > 0.3 * truth[1:]), bias


# -- bad input --------------------------------------------------------------------

def _good_log():
    return open_loop_log(ROBOT, prbs(300, seed=0))


@pytest.mark.parametrize("kwargs,needle", [
    (dict(reference_model=control.tf([0.5, 0], [1, -0.5], H)), "must be strictly proper"),
    (dict(reference_model=control.tf([1.0, 0, 0], [1.0, -0.5], H)), "improper"),
    (dict(reference_model=control.tf([1.0], [1.0, -1.5], H)), "is unstable"),
    (dict(reference_model=control.tf([1.0, 2.0], [1.0, -0.5, 0.0], H)), "zeros on or outside"),
    (dict(reference_model=control.tf([1.0], [1.0, -0.5], 0.02)), "sample time 0.02 s differs"),
    (dict(structure="PIDF"), "structure: unknown structure 'PIDF'"),
    (dict(integral="euler"), "integral: unknown integral 'euler'"),
    (dict(derivative="central"), "derivative: unknown derivative 'central'"),
    (dict(prefilter="wiener"), "prefilter: unknown prefilter 'wiener'"),
    (dict(h=-0.01), "h: must be > 0"),
    (dict(h=float("nan")), "h: must be finite"),
    (dict(ar_order=0), "ar_order: must be an integer >= 1"),
    (dict(instrument=open_loop_log(ROBOT, prbs(200, seed=0))), "must match"),
])
def test_bad_arguments_are_one_line_errors(kwargs, needle):
    args = dict(reference_model=control.tf([0.5], [1.0, -0.5], H)) | kwargs
    with pytest.raises(InputError) as err:
        vrft(_good_log(), **args)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_no_excitation_and_wrong_types():
    m = control.tf([0.5], [1.0, -0.5], H)
    flat = log_from_arrays(H * np.arange(50), np.zeros(50), np.zeros(50))
    with pytest.raises(InputError, match="input is zero throughout; nothing to tune"):
        vrft(flat, m)
    with pytest.raises(TypeError, match="python-control"):
        vrft(_good_log(), ([0.5], [1, -0.5]))
    mimo = control.ss(np.eye(2) * 0.5, np.eye(2), np.eye(2), np.zeros((2, 2)), H)
    with pytest.raises(InputError, match="single-input single-output"):
        vrft(_good_log(), mimo)
    with pytest.raises(InputError, match="not strictly proper"):
        vrft(_good_log(), m, plant=control.tf([1.0, 0.0], [1.0, -0.5], H))
    silent = log_from_arrays(H * np.arange(300), np.zeros(300), np.zeros(300))
    with pytest.raises(InputError, match="instruments are uncorrelated"):
        vrft(_good_log(), m, instrument=silent)


def test_result_json_is_strict():
    res = vrft(_good_log(), control.tf([0.5], [1.0, -0.5], H), plant=ROBOT)
    data = json.loads(json.dumps(res.to_dict(), allow_nan=False))
    assert set(data["gains"]) == set(GAINS) and data["matching_error"] == res.matching_error


# -- reference models from YAML and the command line ------------------------------

def test_reference_model_files(tmp_path):
    disc = tmp_path / "m.yaml"
    disc.write_text("tf: {num: [0.5], den: [1, -0.5]}\ndt: 0.01\n")
    m = read_reference_model(disc)          # a tuner.Plant (Plant.from_config)
    assert m.dt == 0.01 and m == Plant.from_config({"tf": {"num": [0.5], "den": [1, -0.5]},
                                                    "dt": 0.01})
    log = _good_log()
    a = vrft(log, m, integral="trapezoid", derivative="backward2")
    b = vrft(log, control.tf([0.5], [1, -0.5], H), integral="trapezoid", derivative="backward2")
    assert a.gains == pytest.approx(b.gains, rel=1e-12)
    cont = tmp_path / "c.yaml"
    cont.write_text("tf: {num: [20], den: [1, 20]}\n")
    mc = read_reference_model(cont)
    assert mc.continuous
    a = vrft(log, mc, integral="trapezoid", derivative="backward2")
    b = vrft(log, control.c2d(control.tf([20], [1, 20]), H, "zoh"), integral="trapezoid",
             derivative="backward2")
    assert a.gains == pytest.approx(b.gains, rel=1e-9)
    # an input delay in the mapping is z^-d on the sampled model
    delayed = tmp_path / "d.yaml"
    delayed.write_text("tf: {num: [20], den: [1, 20]}\ndelay: 0.02\n")
    a = vrft(log, read_reference_model(delayed), integral="trapezoid", derivative="backward2")
    zd = control.tf([1], [1, 0, 0], H)
    b = vrft(log, control.c2d(control.tf([20], [1, 20]), H, "zoh") * zd, integral="trapezoid",
             derivative="backward2")
    assert a.gains == pytest.approx(b.gains, rel=1e-9)


@pytest.mark.parametrize("text,needle", [
    ("tff: {num: [1], den: [1, 1]}\n", "tff: unknown key"),
    ("tf: {num: [1], den: [1, 1], gain: 2}\n", "tf.gain: unknown key"),
    ("tf: {num: [.nan], den: [1, 1]}\n", "tf.num[0]: must be finite"),
    ("tf: {num: [], den: [1, 1]}\n", "tf.num: must be a non-empty list"),
    ("tf: {num: ['a'], den: [1, 1]}\n", "tf.num[0]: must be a number"),
    ("tf: {num: [1], den: [1, 1]}\ndt: -1\n", "dt: must be > 0"),
    ("tf: {num: [1, 0, 0], den: [1, 1]}\n", "tf: not strictly proper"),
    ("tf: {num: [1], den: [0, 0]}\n", "tf.den: the leading coefficient must be non-zero"),
    ("tf: {num: [1], den: [1, 1]}\ndelay: -1\n", "delay: must be >= 0"),
    ("tf: {num: [1], den: [1, 1]}\ntf: {num: [1], den: [1, 1]}\n", "duplicate key"),
    ("dt: 0.1\n", "needs exactly one of tf, zpk, ss, robot"),
])
def test_bad_reference_model_files(tmp_path, text, needle):
    path = tmp_path / "m.yaml"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        read_reference_model(path)
    assert needle in str(err.value) and "\n" not in str(err.value)
    assert str(err.value).startswith(f"{path}:") and "plant:" not in str(err.value)


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _files(tmp_path):
    gains = (10.8, 17.7, 0.0)
    u = prbs(800, seed=6)
    y = control.forced_response(ROBOT, U=u).outputs
    t = H * np.arange(len(u))
    write_csv(tmp_path / "log.csv", {"t": t, "u": u, "y": y})
    write_csv(tmp_path / "inst.csv", {"t": t, "u": u, "y": y})
    m = control.tf(reference_model(ROBOT, gains, "trapezoid", "backward2"))
    num = ", ".join(repr(float(c)) for c in m.num[0][0])
    den = ", ".join(repr(float(c)) for c in m.den[0][0])
    (tmp_path / "m.yaml").write_text(f"tf: {{num: [{num}], den: [{den}]}}\ndt: {H}\n")
    return gains


def test_cli_vrft_json_equals_the_library(capsys, tmp_path):
    gains = _files(tmp_path)
    argv = ["vrft", tmp_path / "log.csv", "--reference-model", tmp_path / "m.yaml",
            "--structure", "PI", "--integral", "trapezoid", "--derivative", "backward2"]
    code, out, err = run(capsys, *argv, "--json")
    assert code == 0 and err == ""
    data = json.loads(out)
    lib = vrft(tmp_path / "log.csv", read_reference_model(tmp_path / "m.yaml"), structure="PI",
               integral="trapezoid", derivative="backward2")
    assert data == json.loads(json.dumps(lib.to_dict()))
    assert close(data["gains"], gains, tol=1e-6)
    code, out, err = run(capsys, *argv, "--instrument", tmp_path / "inst.csv")
    assert code == 0 and "kp=10.8" in out and "instrumental variables" in out
    code, out, _ = run(capsys, *argv, "--h", "0.005", "--json")
    assert code == 0 and json.loads(out)["h"] == 0.005
    (tmp_path / "robot.yaml").write_text("robot: {r: 0.05}\n")
    code, out, err = run(capsys, *argv, "--plant", tmp_path / "robot.yaml", "--json")
    data = json.loads(out)
    lib = vrft(tmp_path / "log.csv", read_reference_model(tmp_path / "m.yaml"), structure="PI",
               integral="trapezoid", derivative="backward2", plant=Plant.robot(0.05))
    assert code == 0 and data == json.loads(json.dumps(lib.to_dict()))
    assert data["stable"] is True and data["gain_margin"] > 1
    code, out, _ = run(capsys, *argv, "--plant", tmp_path / "robot.yaml")
    assert code == 0 and "stable (exact), gain margin" in out


@pytest.mark.parametrize("edit,needle", [
    (lambda p: (p / "log.csv").write_text("t,u,y\n0,1,1\n"), "1 data row(s)"),
    (lambda p: (p / "m.yaml").write_text("tf: {num: [1, 0], den: [1, -0.5]}\ndt: 0.01\n"),
     "strictly proper"),
    (lambda p: (p / "m.yaml").write_text("tf: {num: [1], den: [1, -0.5]}\ndt: 0.02\n"),
     "sample time 0.02 s differs"),
    (lambda p: (p / "m.yaml").unlink(), "no such file"),
    (lambda p: (p / "inst.csv").write_text("t,u,y\n" + "".join(f"{k},1,1\n" for k in range(20))),
     "must match"),
    (lambda p: (p / "plant.yaml").write_text("tf: {num: [1], den: [1, .nan]}\n"),
     "tf.den[1]: must be finite"),
])
def test_cli_vrft_bad_input_exit_2_one_line(capsys, tmp_path, edit, needle):
    _files(tmp_path)
    edit(tmp_path)
    before = sorted(tmp_path.iterdir())
    if not (tmp_path / "plant.yaml").exists():
        (tmp_path / "plant.yaml").write_text("robot: {r: 0.05}\n")
    before = sorted(tmp_path.iterdir())
    code, out, err = run(capsys, "vrft", tmp_path / "log.csv", "--reference-model",
                         tmp_path / "m.yaml", "--instrument", tmp_path / "inst.csv",
                         "--plant", tmp_path / "plant.yaml")
    assert code == 2 and needle in err and err.count("\n") == 1 and "Traceback" not in err
    assert out == "" and sorted(tmp_path.iterdir()) == before


# -- degenerate answers are not success (issue 26) -----------------------------------

def test_a_log_without_excitation_is_refused_as_identify_refuses_it(capsys, tmp_path):
    """u == 0 with a moving y: VRFT used to answer gains (0, 0, 0), cost 0, exit 0."""
    _files(tmp_path)
    t = H * np.arange(300)
    y = 0.01 * np.random.default_rng(3).normal(size=t.size)
    write_csv(tmp_path / "idle.csv", {"t": t, "u": np.zeros(t.size), "y": y})
    code, out, err = run(capsys, "vrft", tmp_path / "idle.csv", "--reference-model",
                         tmp_path / "m.yaml")
    assert code == 2 and out == "" and err.count("\n") == 1
    assert "column u: the input is zero throughout; nothing to tune" in err
    code, _, err = run(capsys, "identify", tmp_path / "idle.csv", "--model", "fopdt")
    assert code == 2 and "column u: the input is zero throughout; nothing to identify" in err


def _exact_log(tmp_path, plant, gains, name):
    """A log of ``plant`` and the reference model the PID ``gains`` achieve on it, from
    which VRFT recovers ``gains`` (test (a)): the answer is known in advance."""
    u = prbs(800, seed=6)
    y = control.forced_response(plant, U=u).outputs
    write_csv(tmp_path / f"{name}.csv", {"t": H * np.arange(len(u)), "u": u, "y": y})
    m = control.tf(reference_model(plant, gains, "trapezoid", "backward2"))
    num = ", ".join(repr(float(c)) for c in m.num[0][0])
    den = ", ".join(repr(float(c)) for c in m.den[0][0])
    (tmp_path / f"{name}.yaml").write_text(f"tf: {{num: [{num}], den: [{den}]}}\ndt: {H}\n")
    rules = ["--integral", "trapezoid", "--derivative", "backward2"]
    return [tmp_path / f"{name}.csv", "--reference-model", tmp_path / f"{name}.yaml", *rules]


def test_negative_gains_are_refused_unless_the_known_plant_shows_them_right(capsys, tmp_path):
    negative = -ROBOT  # a plant of negative gain: its PID has negative gains
    argv = _exact_log(tmp_path, negative, (-10.8, -17.7, 0.0), "neg")
    code, out, err = run(capsys, "vrft", *argv, "--structure", "PI")
    assert code == 2 and out == "" and err.count("\n") == 1
    assert "negative gains (kp -10.8, ki -17.7)" in err and "--force" in err
    # the known plant shows the loop stable: these gains are the right answer
    (tmp_path / "neg-plant.yaml").write_text("tf: {num: [-0.05], den: [1, 0]}\n")
    code, out, err = run(capsys, "vrft", *argv, "--structure", "PI", "--plant",
                         tmp_path / "neg-plant.yaml", "--json")
    data = json.loads(out)
    assert code == 0 and err == "" and data["status"] == "ok" and data["stable"] is True
    assert close(data["gains"], (-10.8, -17.7, 0.0))
    # --force shows a refused answer, with its status and a warning
    code, out, err = run(capsys, "vrft", *argv, "--structure", "PI", "--force", "--json")
    data = json.loads(out)
    assert code == 0 and data["status"] == "degenerate" and "negative gains" in err
    assert data["problems"] and "negative gains" in data["problems"][0]


def test_gains_of_both_signs_and_an_unstable_known_loop_are_refused(capsys, tmp_path):
    gains = (10.8, 0.0, -0.01)  # a PD whose small negative kd keeps the model's zero inside
    assert is_stable(*gains, plant=ROBOT, dt_kin=H, h=H, integral="trapezoid",
                     derivative="backward2")
    argv = _exact_log(tmp_path, ROBOT, gains, "mixed")
    code, out, err = run(capsys, "vrft", *argv, "--structure", "PD")
    assert code == 2 and "gains of both signs (kp 10.8, kd -0.01)" in err
    # PI gains that a 1000 times stronger plant cannot take
    argv = _exact_log(tmp_path, ROBOT, (10.8, 17.7, 0.0), "pi")
    (tmp_path / "strong.yaml").write_text("tf: {num: [50.0], den: [1, 0]}\n")
    assert not is_stable(10.8, 17.7, 0.0, plant={"tf": {"num": [50.0], "den": [1, 0]}},
                         dt_kin=H, h=H, integral="trapezoid", derivative="backward2")
    code, out, err = run(capsys, "vrft", *argv, "--structure", "PI", "--plant",
                         tmp_path / "strong.yaml")
    assert code == 2 and "unstable on the known plant" in err


@pytest.mark.parametrize("text,needle", [
    ("tf: {num: [1, 0], den: [1, -0.5]}\ndt: 0.01\n", "strictly proper"),
    ("tf: {num: [1], den: [1, -0.5]}\ndt: 0.02\n", "sample time 0.02 s differs"),
    ("tf: {num: [1], den: [1, -1.5]}\ndt: 0.01\n", "is unstable"),
])
def test_reference_model_errors_name_the_file(capsys, tmp_path, text, needle):
    _files(tmp_path)
    (tmp_path / "m.yaml").write_text(text)
    code, out, err = run(capsys, "vrft", tmp_path / "log.csv", "--reference-model",
                         tmp_path / "m.yaml")
    assert code == 2 and needle in err and err.startswith(f"tuner: error: {tmp_path / 'm.yaml'}: ")
