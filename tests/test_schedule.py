"""Gain scheduling (issue 23): the interpolation, the scheduled simulator against an
independent transcription, bumpless switching, and stability per frozen point."""

import numpy as np
import pytest
from hypothesis import given, settings as hsettings, strategies as st

from tests.reference_loop import backward3, simpson_paper_integral
from tuner import simulate, simulate_many
from tuner.schedule import GainSchedule, interpolate
from tuner.settings import make_settings
from tuner.stability import frozen_stability, is_stable, spectral_radius

LAG2 = {"tf": {"num": [1.0], "den": [1.0, 1.2, 1.0]}}
LAG3 = {"tf": {"num": [1.0], "den": [1.0, 3.0, 3.0, 1.0]}}


@hsettings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-5, 5), min_size=2, max_size=6, unique=True),
       st.data())
def test_interpolate_is_numpys_interp(points, data):
    bp = np.sort(np.asarray(points))
    if np.min(np.diff(bp)) < 1e-3:
        return
    values = data.draw(st.lists(st.floats(-10, 10), min_size=len(bp), max_size=len(bp)))
    sigma = np.asarray(data.draw(st.lists(st.floats(-8, 8), min_size=1, max_size=10)))
    np.testing.assert_allclose(interpolate(bp, values, sigma), np.interp(sigma, bp, values),
                               rtol=1e-12, atol=1e-12)
    # a breakpoint's own value, exactly
    assert interpolate(bp, values, bp).tolist() == [float(v) for v in values]


def _slow_scheduled_paper(table, breakpoints, on, ref, noise, h=0.01, dt_kin=0.02, r=0.05):
    """The paper's loop (whole-history Simpson, 3-point derivative, at rest) with gains
    np.interp'ed at every sample on the set-point or the measured distance, and the
    integral taken of ki(sigma_k)*e_k."""
    kp_t, ki_t, kd_t = (np.asarray(t, dtype=float) for t in table)
    x, e, q = [0.0], [], []
    for k in range(len(ref) - 1):
        y = x[-1] + noise[k]
        sigma = ref[k] if on == "reference" else y
        kp, ki, kd = (np.interp(sigma, breakpoints, t) for t in (kp_t, ki_t, kd_t))
        e.append(ref[k] - y)
        q.append(ki * e[-1])
        w = kp * e[-1] + simpson_paper_integral(np.asarray(q), h) + kd * backward3(np.asarray(e), h)
        x.append(x[-1] + w * r * dt_kin)
    return np.asarray(x)


@pytest.mark.parametrize("on", ["reference", "measurement"])
def test_scheduled_paper_loop_is_the_slow_transcription(on):
    bp = (0.6, 1.0, 1.4)
    table = ([6.0, 10.8, 14.0], [8.0, 17.7, 12.0], [1.0, 3.2, 2.0])
    s = make_settings(reference_shape="sine", ref=1.0, sine_amplitude=0.5, sine_frequency=0.15,
                      horizon=8.0, noise_std=0.002 if on == "measurement" else 0.0, seed=4,
                      schedule_signal=on, schedule_breakpoints=bp)
    res = simulate(*table, settings=s)
    noise = res.ref - (res.e + res.x)  # e = seen - x, seen = ref - noise
    want = _slow_scheduled_paper(table, bp, on, res.ref, noise)
    assert np.max(np.abs(res.x - want)) < 1e-9
    # the gains did vary over the run: a fixed triple is another trajectory
    assert np.max(np.abs(res.x - simulate(10.8, 17.7, 3.2, settings=make_settings(
        s, schedule_signal="none", schedule_breakpoints=())).x)) > 1e-3


_LOOPS = [dict(), dict(w_max=8.0), dict(w_max=8.0, anti_windup="back-calculation",
                                         tracking_time=0.3),
          dict(plant=LAG2, h=0.05, dt_kin=0.05, horizon=15.0, derivative_filter=0.1,
               noise_std=0.001, w_max=1.6, start="running"),
          dict(plant={**LAG2, "delay": 0.1}, h=0.05, dt_kin=0.05, horizon=15.0, b=0.5, c=0.2)]
# (each loop is a kernel form of its own, compiled on first use: the cases share the forms
# of the other tests here where they can)


@pytest.mark.parametrize("loop", _LOOPS)
@pytest.mark.parametrize("on", ["reference", "measurement"])
def test_a_flat_schedule_is_the_fixed_gains(loop, on):
    loop = dict(loop)
    structure = {k: loop.pop(k) for k in ("b", "c") if k in loop}
    s = make_settings(**loop)
    gains = (10.8, 17.7, 3.2) if s.is_robot else (1.5, 0.8, 0.6)
    fixed = simulate(*gains, settings=s, **structure)
    flat = simulate(*([g, g] for g in gains), settings=make_settings(
        s, schedule_signal=on, schedule_breakpoints=(-1.0, 3.0)), **structure)
    scale = np.max(np.abs(fixed.w))
    # the same loop: the integral of ki*e is ki times the integral of e, up to rounding
    assert np.max(np.abs(flat.w - fixed.w)) <= 1e-11 * scale
    assert np.max(np.abs(flat.x - fixed.x)) <= 1e-11 * max(1.0, np.max(np.abs(fixed.x)))
    if s.w_max is not None:
        assert fixed.metrics.saturation > 0  # the saturated branch is what is compared


def test_scheduled_batch_is_each_run():
    s = make_settings(plant=LAG2, h=0.05, dt_kin=0.05, horizon=10.0, reference_shape="sine",
                      sine_amplitude=0.8, schedule_signal="measurement",
                      schedule_breakpoints=(0.0, 0.5, 1.5))
    rng = np.random.default_rng(2)
    n = 70  # more than one block
    kp, ki, kd = rng.uniform(0.5, 2, (n, 3)), rng.uniform(0.1, 1, (n, 3)), rng.uniform(0, 1, (n, 3))
    batch = simulate_many(kp, ki, kd, settings=s, store=True, metrics=["iae"])
    assert batch.kp.shape == (n, 3)
    for j in (0, 31, 64, 69):
        one = simulate(kp[j], ki[j], kd[j], settings=s)
        assert np.array_equal(batch.x[j], one.x)
        assert batch.metrics["iae"][j] == pytest.approx(one.metrics.iae, rel=1e-12)
    assert one.gains["kp[2]"] == kp[69, 2]


def test_switching_is_bumpless(tmp_path):
    """A set-point step moves the schedule across a ki breakpoint while the integral holds
    a disturbance's compensation. With set-point weights b = c = 0 the reference enters
    through the integral only, so the command moves by a step of the integral at most,
    where ki(sigma) times the integral of e would jump by the change of ki times it."""
    csv = tmp_path / "ref.csv"
    csv.write_text("t,ref\n0,1.0\n24.99,1.0\n25.0,1.1\n40,1.1\n")
    s = make_settings(plant=LAG2, h=0.05, dt_kin=0.05, horizon=40.0, reference_shape="csv",
                      reference_csv=str(csv), disturbance=-0.5, schedule_signal="reference",
                      schedule_breakpoints=(1.0, 1.05))
    kp, ki_old, ki_new = 1.2, 0.8, 2.0
    res = simulate([kp, kp], [ki_old, ki_new], [0.3, 0.3], settings=s, b=0.0, c=0.0)
    k = int(round(25.0 / s.h))
    assert res.ref[k - 1] == 1.0 and res.ref[k] == pytest.approx(1.1)
    assert abs(res.x[k - 1] - 1.0) < 1e-3  # at rest before the step
    integral_term = res.w[k - 1] + kp * res.x[k - 1]  # w = kp*(0*r - y) + I + kd*D(0*r - y)
    naive_jump = (ki_new / ki_old - 1.0) * integral_term
    assert abs(naive_jump) > 2.0
    assert abs(res.w[k] - res.w[k - 1]) < 0.01 * abs(naive_jump)


def test_frozen_stability_is_each_breakpoints_loop():
    s = make_settings(plant=LAG3, h=0.05, dt_kin=0.05, schedule_signal="reference",
                      schedule_breakpoints=(0.0, 1.0, 2.0))
    table = (np.array([1.0, 4.0, 30.0]), np.array([0.5, 1.0, 2.0]), np.array([0.2, 0.5, 0.0]))
    frozen = frozen_stability(*table, settings=s)
    fixed = make_settings(plant=LAG3, h=0.05, dt_kin=0.05)
    want = spectral_radius(*table, settings=fixed)
    np.testing.assert_array_equal(frozen.spectral_radius, want)
    assert frozen.label == "frozen" and frozen.breakpoints == (0.0, 1.0, 2.0)
    assert frozen.stable.tolist() == list(is_stable(*table, settings=fixed))
    assert not frozen.all_stable  # kp = 30 is past the ultimate gain 8
    batch = frozen_stability(np.stack([table[0]] * 2), np.stack([table[1]] * 2),
                             np.stack([table[2]] * 2), settings=s)
    assert batch.spectral_radius.shape == (2, 3)


@pytest.mark.parametrize("call,match", [
    (lambda: make_settings(schedule_signal="speed"), "schedule_signal: unknown value"),
    (lambda: make_settings(schedule_signal="reference"), "schedule_breakpoints: need at least two"),
    (lambda: make_settings(schedule_signal="reference", schedule_breakpoints=(1, 1)),
     "schedule_breakpoints: must be strictly increasing"),
    (lambda: make_settings(schedule_breakpoints=(0, 1)), "schedule_breakpoints: given without"),
    (lambda: make_settings(schedule_signal="reference", schedule_breakpoints=(0, float("nan"))),
     r"schedule_breakpoints\[1\]"),
    (lambda: make_settings(schedule_signal="reference", schedule_breakpoints=(0, 1), w_max=5.0,
                           anti_windup="back-calculation"), "tracking_time: back-calculation"),
    (lambda: simulate(1, 1, 1, schedule_signal="reference", schedule_breakpoints=(0, 1)),
     "kp: a gain schedule takes one value per breakpoint"),
    (lambda: simulate_many([[1, 2, 3]], [[1, 2]], [[1, 2]], schedule_signal="reference",
                           schedule_breakpoints=(0, 1)), "kp: a gain schedule takes"),
    (lambda: simulate([1, 1], [1, 1], [1, 1], schedule_signal="reference", margins=True,
                      schedule_breakpoints=(0, 1)), "margins: a gain-scheduled loop"),
    (lambda: is_stable([1, 1], [1, 1], [1, 1], schedule_signal="reference",
                       schedule_breakpoints=(0, 1)), "schedule_signal: a gain schedule makes"),
    (lambda: GainSchedule("speed", (0, 1)), "schedule.signal: unknown signal"),
    (lambda: GainSchedule("operating_point", (0,)), "schedule.breakpoints: need at least two"),
    (lambda: GainSchedule("operating_point", (0, 1), smoothness=-1), "schedule.smoothness"),
])
def test_schedule_errors_name_the_key(call, match):
    with pytest.raises((ValueError, TypeError), match=match):
        call()


# -- the objective, the engines, configs ------------------------------------------------

WHEELBASE = 3.0
SPEEDS = (4.0, 8.0, 12.0)


def _lateral(v, **more):
    """The vehicle's lateral position from its steering angle at speed v, linearised about
    the straight path (y'' = v^2/l phi), steering limited to 0.5 rad."""
    return make_settings(plant={"tf": {"num": [v * v / WHEELBASE], "den": [1.0, 0.0, 0.0]}},
                         h=0.05, horizon=8.0, w_max=0.5, derivative_on="measurement", **more)


def _steering_objective(schedule=GainSchedule("operating_point", SPEEDS), **kw):
    from tuner.objective import Objective, Scenario

    scenarios = [Scenario(f"v{v:g}", _lateral(v), operating_point=v
                          if schedule is not None and schedule.signal == "operating_point" else None)
                 for v in SPEEDS]
    return Objective(scenarios, weights={"iae": 1.0}, fixed={"ki": 0.0},
                     bounds={"kp": (0.0, 2.0), "kd": (0.0, 2.0)}, schedule=schedule, **kw)


def test_an_operating_point_schedule_runs_each_scenario_at_its_interpolated_gains():
    from tuner.objective import Objective, Scenario

    obj = _steering_objective()
    assert obj.free == ("kp[0]", "kp[1]", "kp[2]", "kd[0]", "kd[1]", "kd[2]")
    rng = np.random.default_rng(0)
    z = rng.uniform(0.05, 1.5, (5, obj.dimension))
    got = obj.evaluate(z)
    for i, v in enumerate(SPEEDS):
        # the scenario's own plain objective at np.interp'ed gains (here: the breakpoint's)
        plain_obj = Objective([Scenario("one", _lateral(v))], weights={"iae": 1.0})
        kp = np.array([np.interp(v, SPEEDS, row[:3]) for row in z])
        kd = np.array([np.interp(v, SPEEDS, row[3:]) for row in z])
        want = plain_obj.evaluate(np.column_stack([kp, np.zeros(5), kd])).cost
        # (the sum of ramps lands on a breakpoint's value to rounding)
        np.testing.assert_allclose(got.scenario_costs[f"v{v:g}"], want, rtol=1e-12)
    # between breakpoints: the interpolated triple
    mid = Objective([Scenario("v6", _lateral(6.0), operating_point=6.0)], weights={"iae": 1.0},
                    fixed={"ki": 0.0}, bounds={"kp": (0.0, 2.0), "kd": (0.0, 2.0)},
                    schedule=GainSchedule("operating_point", SPEEDS))
    res = mid.simulate_scenario(mid.gains_dict(z[0]), mid.scenarios[0])
    want = simulate(np.interp(6.0, SPEEDS, z[0, :3]), 0.0, np.interp(6.0, SPEEDS, z[0, 3:]),
                    settings=_lateral(6.0))
    np.testing.assert_allclose(res.x, want.x, rtol=0, atol=1e-12)


def test_smoothness_prices_the_steps_between_breakpoints():
    rough = _steering_objective(GainSchedule("operating_point", SPEEDS, smoothness=10.0))
    smooth = _steering_objective()
    z = np.array([[0.5, 1.0, 0.5, 0.2, 0.2, 0.6]])
    # ((0.5/2)^2 + (0.5/2)^2) for kp, (0 + (0.4/2)^2) for kd
    extra = 10.0 * (0.0625 + 0.0625 + 0.04)
    assert rough.evaluate(z).cost[0] == pytest.approx(smooth.evaluate(z).cost[0] + extra, rel=1e-12)


def test_a_signal_schedule_prices_an_unstable_frozen_point():
    from tuner.objective import UNSTABLE_PENALTY, Objective, Scenario

    s = make_settings(plant={**LAG2, "delay": 0.2}, h=0.05, horizon=20.0)
    obj = Objective([Scenario("step", s)], weights={"iae": 1.0}, fixed={"kd": 0.0},
                    bounds={"kp": (0.0, 40.0), "ki": (0.0, 2.0)},
                    schedule=GainSchedule("measurement", (0.0, 0.5, 2.0)))
    assert obj.scenarios[0].settings.schedule_signal == "measurement"
    # kp = 30 at the last breakpoint, which the output never reaches: the run may look
    # fine, the frozen loop there is unstable
    z = np.array([[1.0, 1.0, 30.0, 0.3, 0.3, 0.3], [1.0, 1.0, 1.0, 0.3, 0.3, 0.3]])
    ev = obj.evaluate(z)
    assert ev.stable.tolist() == [False, True]
    assert ev.cost[0] >= UNSTABLE_PENALTY > ev.cost[1]


def test_black_box_engines_tune_the_table_and_beat_fixed_gains():
    from tuner.engines import make_engine

    obj = _steering_objective()
    fixed = make_engine("auto", seed=0).tune(obj.flat())
    sched = make_engine("auto", seed=0).tune(obj)
    assert sched.status == "ok" and fixed.status == "ok"
    assert sched.cost < 0.95 * fixed.cost  # a speed schedule pays on this plant
    assert set(sched.gains) >= set(obj.free)


@pytest.mark.parametrize("engine", ["classical", "cvxpy"])
def test_fixed_gain_engines_hold_the_schedule_flat_and_say_so(engine):
    from tuner.engines import make_engine
    from tuner.objective import Objective, Scenario

    sched = GainSchedule("operating_point", (1.0, 2.0))
    obj = Objective([Scenario(f"k{k:g}", make_settings(plant={"tf": {"num": [k], "den": [1.0, 3.0, 3.0, 1.0]}}, h=0.05, horizon=20.0), operating_point=k)
                     for k in (1.0, 2.0)], weights={"iae": 1.0}, schedule=sched,
                    bounds={"kp": (0.0, 5.0), "ki": (0.0, 2.0), "kd": (0.0, 3.0)})
    res = make_engine(engine, seed=0).tune(obj)
    assert "held the schedule flat" in res.message
    assert res.status != "ok"
    for g in ("kp", "ki", "kd"):
        assert res.gains[f"{g}[0]"] == res.gains[f"{g}[1]"]


def test_a_schedule_study_config_runs(tmp_path):
    from tuner.study import run_config

    scenarios = "\n".join(
        f"  - {{name: v{v:g}, operating_point: {v}, settings: {{plant: {{tf: {{num: "
        f"[{v * v / WHEELBASE!r}], den: [1, 0, 0]}}}}}}}}" for v in SPEEDS)
    cfg = tmp_path / "sched.yaml"
    cfg.write_text(f"""name: sched
simulation: {{h: 0.05, horizon: 8.0, w_max: 0.5, derivative_on: measurement}}
scenarios:
{scenarios}
schedule: {{signal: operating_point, breakpoints: [4, 8, 12], smoothness: 0.01}}
objective: {{weights: {{iae: 1.0}}}}
bounds: {{kp: [0, 2], ki: [0, 1], kd: [0, 2]}}
fixed: {{ki: 0}}
reference: {{kp: 0.2, ki: 0, kd: 0.1}}
engines: [{{name: auto, samples: 512}}, {{name: classical}}]
output: {{dir: {tmp_path / 'out'}, plots: false}}
""")
    outcome = run_config(cfg)
    assert outcome.out_dir == tmp_path / "out"  # the config's output.dir
    doc = outcome.results
    assert doc["objective"]["schedule"] == {"signal": "operating_point",
                                            "breakpoints": [4.0, 8.0, 12.0], "smoothness": 0.01}
    best = doc["engines"][0]["gains"]
    assert {f"kd[{i}]" for i in range(3)} <= set(best)
    report = (tmp_path / "out" / "report.md").read_text()
    assert "(at the breakpoints)" in report
    # classical has no model of a double integrator: the others' sentence says so
    assert doc["engines"][1]["status"] == "failed"
    assert "Every engine with a result reached" in report
    # tuner export carries the table; the step takes the operating point
    from tuner.cli import main
    from tuner.loop import loop_inputs

    out = tmp_path / "pid.py"
    assert main(["export", str(tmp_path / "out" / "results.json"), "--format", "python",
                 "--out", str(out)]) in (0, None)
    ns = {}
    exec(out.read_text(), ns)
    assert ns["SCHEDULE_SIGNAL"] == "operating_point" and ns["KD_2"] == best["kd[2]"]
    s = _lateral(8.0)
    want = simulate(best["kp[1]"], 0.0, best["kd[1]"], settings=s)
    pid, inp = ns["PID"](), loop_inputs(s)
    # the exported step on the simulated measurements gives the simulated commands
    ws = [pid.step_rm(inp.ref[k], want.x[k], 8.0) for k in range(s.steps + 1)]
    assert np.max(np.abs(np.array(ws) - want.w)) <= 1e-12 * np.max(np.abs(want.w))


@pytest.mark.parametrize("doc,match", [
    ("schedule: {signal: speed, breakpoints: [0, 1]}", "schedule.signal"),
    ("schedule: {signal: reference, breakpoints: [1, 0]}", "strictly increasing"),
    ("schedule: {signal: reference, breakpoints: [0, 1], smooth: 1}", "schedule.smooth"),
    ("schedule: {signal: operating_point, breakpoints: [0, 1]}", "operating_point: scenario"),
    ("schedule: {on: reference, breakpoints: [0, 1]}", "schedule.on: not a key of schedule"),
])
def test_bad_schedule_config_names_the_key(tmp_path, doc, match):
    from tuner.errors import ConfigError, InputError
    from tuner.study import prepare_study

    cfg = tmp_path / "c.yaml"
    cfg.write_text(f"{doc}\nengines: [{{name: auto}}]\n")
    with pytest.raises((ConfigError, InputError), match=match):
        prepare_study(cfg)
    assert not (tmp_path / "runs").exists()


# -- exports ------------------------------------------------------------------------------

from tests.c_harness import CC as _CC, run_harness  # noqa: E402
from tuner.export import export_text  # noqa: E402
from tuner.loop import loop_inputs  # noqa: E402
_TABLE = {"kp[0]": 6.0, "kp[1]": 10.8, "kp[2]": 14.0, "ki[0]": 8.0, "ki[1]": 17.7,
          "ki[2]": 12.0, "kd[0]": 1.0, "kd[1]": 3.2, "kd[2]": 2.0}
# the kernel forms of the loops above (the filter and the weights in an export are the
# 2-DOF exports' statements, checked in tests/test_structures.py)
_EXPORTS = [("reference", {}), ("measurement", dict(w_max=8.0, integral="trapezoid")),
            ("reference", dict(w_max=8.0, anti_windup="back-calculation", tracking_time=0.3))]


def _export_case(signal, extra):
    extra = dict(extra)
    structure = {k: extra.pop(k) for k in ("b",) if k in extra}
    s = make_settings(reference_shape="sine", ref=1.0, sine_amplitude=0.5, sine_frequency=0.15,
                      horizon=8.0, schedule_signal=signal, schedule_breakpoints=(0.6, 1.0, 1.4),
                      **extra)
    return s, structure


def _tables():
    return tuple([_TABLE[f"{g}[{i}]"] for i in range(3)] for g in ("kp", "ki", "kd"))


@pytest.mark.parametrize("signal,extra", _EXPORTS)
def test_python_export_of_a_schedule_is_the_simulator(signal, extra):
    s, structure = _export_case(signal, extra)
    ns = {}
    exec(export_text("python", {**_TABLE, **structure}, s), ns)
    assert ns["TAKES_REFERENCE"] and ns["SCHEDULE_SIGNAL"] == signal and ns["BP_2"] == 1.4
    pid = ns["PID"]()
    want = simulate(*_tables(), settings=s, **structure)
    inp = loop_inputs(s)
    x, xs, ws = s.x0, [], []
    for k in range(s.steps + 1):
        w = pid.step_rm(inp.ref[k], x)
        xs.append(x)
        ws.append(pid.w)
        x = x + w * s.r * s.dt_kin
    # the header's guarantee, 1e-12 relative (exact but for the clamped steps' rounding)
    assert np.max(np.abs(np.array(xs) - want.x)) <= 1e-12 * np.max(np.abs(want.x))
    assert np.max(np.abs(np.array(ws) - want.w)) <= 1e-12 * np.max(np.abs(want.w))


def test_python_export_on_the_operating_point_takes_it_as_an_argument():
    sched = GainSchedule("operating_point", (0.6, 1.0, 1.4))
    s = make_settings(horizon=8.0)
    ns = {}
    exec(export_text("python", _TABLE, s, schedule=sched), ns)
    for point in (0.6, 0.8, 1.25, 2.0):
        pid = ns["PID"]()
        gains = [float(np.interp(point, sched.breakpoints, t)) for t in _tables()]
        want = simulate(*gains, settings=s)
        x, ws = s.x0, []
        for k in range(s.steps + 1):
            w = pid.step(1.0 - x, point)
            ws.append(pid.w)
            x = x + w * s.r * s.dt_kin
        # the integral of ki*e against ki times the integral of e: equal to rounding
        assert np.max(np.abs(np.array(ws) - want.w)) <= 1e-12 * np.max(np.abs(want.w))


def test_exports_without_a_schedule_form_refuse_it():
    s, _ = _export_case("reference", {})
    for fmt, match in (("ros2", "control_toolbox"), ("control", "time-invariant")):
        with pytest.raises(ValueError, match=match):
            export_text(fmt, _TABLE, s)
    with pytest.raises(ValueError, match=r"gains: missing kd\[2\]"):
        export_text("python", {k: v for k, v in _TABLE.items() if k != "kd[2]"}, s)
    with pytest.raises(ValueError, match="gains: unknown key 'kd' under a gain schedule"):
        export_text("python", {"kp": 1.0, "ki": 1.0, "kd": 1.0}, s)


_HARNESS = r"""
#include <stdio.h>
#include "tuner_pid.h"
int main(void)
{
    long n, k;
    double x, r, dt, ref, w;
    tuner_pid c;
    if (scanf("%ld %lf %lf %lf", &n, &x, &r, &dt) != 4) return 1;
    tuner_pid_init(&c);
    for (k = 0; k <= n; k++) {
        if (scanf("%lf", &ref) != 1) return 1;
        w = tuner_pid_step_rm(&c, ref, x);
        printf("%.17g %.17g\n", x, c.w);
        x = x + w * r * dt;
    }
    return 0;
}
"""


@pytest.mark.skipif(_CC is None, reason="no C compiler (cc, gcc or clang) on PATH")
@pytest.mark.parametrize("signal,extra", _EXPORTS)
def test_c_export_of_a_schedule_is_the_simulator(signal, extra, tmp_path):
    s, structure = _export_case(signal, extra)
    inp = loop_inputs(s)
    lines = [f"{s.steps} {s.x0!r} {s.r!r} {s.dt_kin!r}"] + [f"{float(a)!r}" for a in inp.ref]
    got = run_harness(export_text("c", {**_TABLE, **structure}, s), _HARNESS, lines, tmp_path)
    want = simulate(*_tables(), settings=s, **structure)
    assert np.max(np.abs(got[:, 0] - want.x)) <= 1e-12 * np.max(np.abs(want.x))
    assert np.max(np.abs(got[:, 1] - want.w)) <= 1e-12 * np.max(np.abs(want.w))


def _lag_objective(signal="operating_point", constraints=None):
    """PID on k/(s + 1)^3 at k = 1 and 4, scheduled on k, Ms at most 1.6."""
    from tuner.objective import Objective, Scenario

    sc = [Scenario(f"k{k:g}", make_settings(plant={"tf": {"num": [k], "den": [1.0, 3.0, 3.0, 1.0]}},
                                            h=0.05, horizon=12.0),
                   operating_point=k if signal == "operating_point" else None)
          for k in (1.0, 4.0)]
    bp = (1.0, 4.0) if signal == "operating_point" else (0.0, 1.5)
    return Objective(sc, weights={"iae": 1.0}, schedule=GainSchedule(signal, bp, smoothness=0.01),
                     bounds={"kp": (0.0, 5.0), "ki": (0.0, 2.0), "kd": (0.0, 3.0)},
                     constraints={"ms": {"max": 1.6}} if constraints is None else constraints)


def test_casadi_tunes_an_operating_point_schedule_symbolically():
    """Each scenario's gains are a fixed combination of the table's entries, so casadi's
    model carries them; it reaches auto's optimum (with Ms and the smoothness term)."""
    from tuner.engines import make_engine

    obj = _lag_objective()
    cas = make_engine("casadi", seed=0).tune(obj)
    auto = make_engine("auto", seed=0).tune(obj)
    assert cas.status == "ok" and "held" not in cas.message
    assert cas.cost <= 1.01 * auto.cost
    # a schedule, not a flat table: the plant's gain changes fourfold
    assert cas.gains["kp[0]"] > 1.5 * cas.gains["kp[1]"]
    assert cas.feasible and max(m["ms"] for m in cas.metrics.values()) <= 1.6 * (1 + 1e-6)


def test_a_signal_schedule_study_writes_every_output(tmp_path):
    """A schedule on the set-point, with plots: the figures' labels and the report show the
    tables, and the report says its stability is per frozen breakpoint."""
    from tuner.study import run_config

    cfg = tmp_path / "rt.yaml"
    cfg.write_text(f"""name: rt
simulation: {{plant: {{tf: {{num: [1.0], den: [1.0, 1.2, 1.0]}}}}, h: 0.05, horizon: 10.0,
             reference_shape: sine, sine_amplitude: 0.5}}
scenarios: [{{name: sine}}]
schedule: {{signal: reference, breakpoints: [0.5, 1.5]}}
objective: {{weights: {{iae: 1.0}}}}
bounds: {{kp: [0, 3], ki: [0, 1], kd: [0, 1]}}
engines: [{{name: auto, samples: 256, polish: 1, polish_budget: 20, final_budget: 20}}]
output: {{dir: {tmp_path / 'out'}}}
""")
    out = run_config(cfg).out_dir
    assert {"step.png", "convergence.png", "report.md", "results.json",
            "trajectories.csv"} <= {p.name for p in out.iterdir()}
    report = (out / "report.md").read_text()
    assert "frozen breakpoint" in report and " / " in report


def test_a_short_search_on_a_schedule_is_suboptimal_not_failed():
    """The check of an answer names the bound faces it lies on, by each parameter's bounds
    (kp[0] has kp's): a search cut short is suboptimal, with its gains (it failed with
    KeyError 'kp[0]' before)."""
    from tuner.engines import make_engine

    res = make_engine("nelder-mead", seed=0, budget=30, restarts=1).tune(
        _lag_objective(constraints={}))
    assert res.status == "suboptimal" and "not a local optimum" in res.message
    assert set(res.gains) >= {"kp[0]", "kd[1]"}


# -- ask/tell with a schedule ---------------------------------------------------------------

def test_ask_tell_hands_out_tables_each_breakpoint_safe_and_checks_the_interpolated_command(
        tmp_path, capsys):
    """Suggestions are tables on the measurement; every breakpoint's frozen loop stays stable
    along the gain ray up to the safety factor (eigenvalues, not ask's scan); the log of the
    scheduled controller is accepted, the same table's first breakpoint held flat refused;
    a schedule on the operating point is refused in one line."""
    import contextlib
    import io
    import json

    from tests.test_hardware import _json
    from tuner.cli import main
    from tuner.io import write_csv
    from tuner.schedule import parameter_name

    bp = [0.2, 0.8]
    doc = ("study: hardware\nname: sched\nseed: 2\nsimulation: {horizon: 6.0}\n"
           "objective: {weights: {iae: 1.0}}\n"
           "bounds: {kp: [0.0, 30.0], ki: [0.0, 40.0], kd: [0.0, 4.0]}\n"
           "safety: {gain_margin_min: 2.0, samples: 64}\n"
           "schedule: {signal: measurement, breakpoints: [0.2, 0.8]}\n")
    config = tmp_path / "sched.yaml"
    config.write_text(doc)
    study = tmp_path / "study"
    kappa = np.linspace(1.0, 2.0, 201)
    for i in range(3):
        code, out = _json(["ask", config, "--study", study])
        assert code == 0
        s = json.loads(out)
        g = s["gains"]
        assert set(g) == {parameter_name(k, j) for k in ("kp", "ki", "kd") for j in (0, 1)}
        assert s["schedule"]["signal"] == "measurement" and s["schedule"]["breakpoints"] == bp
        table = [np.array([g[parameter_name(k, j)] for j in (0, 1)]) for k in ("kp", "ki", "kd")]
        for j in (0, 1):
            rho = spectral_radius(kappa * table[0][j], kappa * table[1][j], kappa * table[2][j],
                                  horizon=6.0)
            assert np.all(rho < 1.0)
        res = simulate(*table, horizon=6.0, schedule_signal="measurement",
                       schedule_breakpoints=bp)
        if i == 2:  # the first breakpoint's gains throughout: not this trial's controller
            res = simulate(*(t[0] for t in table), horizon=6.0)
            assert np.max(np.abs(table[0] - table[0][0])) > 0.5  # the table is not flat
        log = tmp_path / f"log{i}.csv"
        write_csv(log, {"t": res.t, "u": res.w, "y": res.x, "r": res.ref})
        with contextlib.redirect_stdout(io.StringIO()):
            code = main(["tell", str(log), "--study", str(study), "--trial", str(s["trial"])])
        assert code == (2 if i == 2 else 0), capsys.readouterr().err
    assert "column u is not what trial" in capsys.readouterr().err
    assert main(["ask", "--study", str(study), "--status"]) == 0
    assert "best so far: trial " in capsys.readouterr().out  # a table, printed by its names
    config.write_text(doc.replace("signal: measurement", "signal: operating_point"))
    assert main(["ask", str(config), "--study", str(tmp_path / "s2")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "schedule.signal: operating_point: a trial is one run" in err[0]
    assert not (tmp_path / "s2").exists()
