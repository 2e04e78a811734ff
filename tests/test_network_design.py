"""Default bounds of a network by sequential loop closing (tuner.network_design), against
python-control's gain margins of the same discrete loops, written out here."""

import math

import control
import numpy as np
import pytest
import yaml

from test_network import _cascade_plant
from tuner.cli import main
from tuner.network import Controller, Network
from tuner.network_design import derive_bounds
from tuner.rules import tyreus_luyben

H = 0.05


def _pi(kp, ki, e, c):
    """The trapezoid PI as a discrete transfer function (the network's default rule); a
    static gain for ki = 0 (no cancelled pole at z = 1 left in the loop)."""
    if ki == 0:
        return control.tf([kp], [1], H, inputs=e, outputs=c)
    return control.tf([kp + ki * H / 2, -kp + ki * H / 2], [1, -1], H, inputs=e, outputs=c)


def _ultimate(open_loop):
    """Ku and Tu of a discrete open loop under P control, from the poles python-control
    gives the closed loop (its margins miss a phase crossover at the Nyquist frequency,
    where a first-order lag's sampled loop has it)."""
    from scipy.optimize import brentq

    def excess(k):
        return np.max(np.abs(control.feedback(k * open_loop, 1).poles())) - 1.0

    ks = np.geomspace(1e-4, 1e4, 161)
    rho = np.array([excess(k) for k in ks])
    i = int(np.flatnonzero((rho[:-1] < 0) & (rho[1:] >= 0))[0])
    ku = brentq(excess, ks[i], ks[i + 1], xtol=1e-13 * ks[i])
    poles = control.feedback(ku * (1 + 1e-9) * open_loop, 1).poles()
    angle = abs(np.angle(poles[np.argmax(np.abs(poles))]))
    return ku, 2.0 * math.pi * H / angle


def _cascade(horizon=1.0, **kw):
    return Network(_cascade_plant(), [
        Controller("outer", measures="y2", setpoint="r"),
        Controller("inner", measures="y1", setpoint="outer", drives="u"),
    ], signals={"r": 1.0}, inputs={"d": 0.0}, h=H, horizon=horizon, **kw)


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("fixed", [{}, {"inner.ki": 0.0, "outer.kd": 0.0}])
def test_a_cascade_is_closed_inner_first_at_python_controls_margins(fixed):
    scales = {s.loop: s for s in derive_bounds(_cascade(), fixed=fixed)}
    assert list(scales) == ["inner", "outer"]
    plant_d = control.sample_system(_cascade_plant(), H, method="zoh")
    # the inner loop alone (the outer open): P from u to y1
    ku, tu = _ultimate(plant_d[0, 0])
    inner = scales["inner"]
    assert inner.ku == pytest.approx(ku, rel=1e-6) and inner.tu == pytest.approx(tu, rel=1e-6)
    # the outer loop through the inner one, closed at its Tyreus-Luyben PI (P if ki fixed)
    tl = tyreus_luyben(inner.ku, inner.tu, "PI").gains
    ki = fixed.get("inner.ki", tl["ki"])
    closed = control.interconnect(
        [plant_d, control.summing_junction(["c2", "-y1"], "e1", dt=H),
         _pi(tl["kp"], ki, "e1", "u")], inputs=["c2", "d"], outputs=["y2"])
    ku, tu = _ultimate(closed[0, 0])
    outer = scales["outer"]
    assert outer.ku == pytest.approx(ku, rel=1e-6) and outer.tu == pytest.approx(tu, rel=1e-6)
    assert outer.closed["inner.kp"] == pytest.approx(tl["kp"], rel=1e-15)
    # the single loop's factors, lower bounds 0, only the free gains
    for s in scales.values():
        want = {"kp": s.ku, "ki": 2.0 * s.ku / s.tu, "kd": 0.3 * s.ku * s.tu}
        for key, (lo, hi) in s.bounds.items():
            assert lo == 0.0 and hi == pytest.approx(want[key.split(".")[1]], rel=1e-15)
        assert not set(s.bounds) & set(fixed)
    assert set(scales["inner"].bounds) | set(scales["outer"].bounds) == (
        set(_cascade().parameters) - set(fixed))


def test_one_loop_is_the_single_loops_ultimate_point():
    # the single loop's own derivation (tuner.engines.classical.ultimate_gain, from the
    # lifted map of tuner.stability) on the same sampled loop
    from tuner.engines.classical import ultimate_gain
    from tuner.settings import make_settings

    s = make_settings(plant={"tf": {"num": [2.0], "den": [1.0, 3.0, 2.0]}}, h=0.1, dt_kin=0.1,
                      integral="trapezoid", derivative="backward2")
    net = Network(control.tf([2.0], [1.0, 3.0, 2.0], inputs="u", outputs="y"),
                  [Controller("pid", measures="y", drives="u")], h=0.1, horizon=1.0,
                  integral="trapezoid", derivative="backward2", start=s.start)
    (scales,) = derive_bounds(net)
    ku, tu = ultimate_gain(s)
    assert scales.ku == pytest.approx(ku, rel=1e-9) and scales.tu == pytest.approx(tu, rel=1e-9)


def test_a_loop_no_p_stabilises_is_one_line_naming_it():
    # an unstable pole behind a double integrator: no proportional gain stabilises it
    plant = control.tf([1.0], np.polymul([1.0, -1.0], [1.0, 0.0, 0.0]), inputs="u", outputs="y")
    net = Network(plant, [Controller("bad", measures="y", drives="u")], h=0.1, horizon=1.0)
    with pytest.raises(ValueError, match="bounds: cannot derive bad's: no kp of bad"):
        derive_bounds(net)


def test_a_config_without_bounds_derives_them_and_reports_them(tmp_path, capsys):
    from pathlib import Path

    from tuner.studies.network import load

    root = Path(__file__).resolve().parent.parent
    cfg = yaml.safe_load((root / "configs" / "network_cascade.yaml").read_text())
    given = cfg.pop("bounds")
    path = tmp_path / "net.yaml"
    path.write_text(yaml.safe_dump(cfg))
    _, objective, nets = load(path)
    want = {k: v for s in derive_bounds(nets["load"], fixed=cfg["fixed"]) for k, v in
            s.bounds.items()}
    assert objective.bounds == want and set(want) == set(given)
    described = objective.describe()["derived_bounds"]
    assert [d["loop"] for d in described] == ["inner", "outer"]
    # some given, the others derived
    cfg["bounds"] = {"outer.kp": [0.0, 0.5]}
    path.write_text(yaml.safe_dump(cfg))
    _, objective, _ = load(path)
    assert objective.bounds["outer.kp"] == (0.0, 0.5)
    assert objective.bounds["inner.ki"] == want["inner.ki"]


def test_a_nonlinear_plant_without_an_operating_point_needs_its_bounds(tmp_path, capsys):
    text = """
study: network
plant:
  function: tuner.models.kinematics:follower_rates
  output: tuner.models.kinematics:follower_outputs
  states: [x, y, heading]
  inputs: [w_r, w_l, hand_x, hand_y]
  outputs: [ahead, bearing, x, y, heading]
  params: [0.05, 0.1]
controllers:
  - {name: distance, measures: ahead, setpoint: 0.3, drives: {w_r: 1.0, w_l: 1.0}}
scenarios:
  still: {inputs: {hand_x: 1.0, hand_y: 0.0}}
weights: {distance.iae: 1.0}
fixed: {distance.kd: 0.0}
engine: {name: nelder-mead}
"""
    path = tmp_path / "nl.yaml"
    path.write_text(text)
    out = tmp_path / "out"
    code = main(["run", str(path), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "bounds.distance.kp: required for a nonlinear plant unless a scenario" in err
    assert not out.exists()


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_classical_designs_a_cascade_loop_by_loop_with_ziegler_nichols():
    """The classical engine on a network: the inner PI from Ziegler-Nichols on the inner
    loop's ultimate point (outer open), the outer PI from the rule on the ultimate point
    of the loop through the inner one closed at those gains, both from python-control's
    closed-loop poles of the same discrete loops; the result is checked as every
    engine's and says it went loop by loop."""
    from tuner.engines import NETWORK_ENGINES, make_engine
    from tuner.network_objective import NetworkObjective
    from tuner.rules import ziegler_nichols

    assert "classical" in NETWORK_ENGINES
    net = _cascade()
    obj = NetworkObjective([net], weights={"outer.iae": 1.0},
                           fixed={"outer.kd": 0.0, "inner.kd": 0.0},
                           bounds={"outer.kp": (0, 50), "outer.ki": (0, 50),
                                   "inner.kp": (0, 50), "inner.ki": (0, 500)})
    res = make_engine("classical", rule="zn-pi").tune(obj)
    plant_d = control.sample_system(_cascade_plant(), H, method="zoh")
    zn_inner = ziegler_nichols(*_ultimate(plant_d[0, 0]), "PI").gains
    closed = control.interconnect(
        [plant_d, control.summing_junction(["c2", "-y1"], "e1", dt=H),
         _pi(zn_inner["kp"], zn_inner["ki"], "e1", "u")], inputs=["c2", "d"], outputs=["y2"])
    zn_outer = ziegler_nichols(*_ultimate(closed[0, 0]), "PI").gains
    for loop, zn in (("inner", zn_inner), ("outer", zn_outer)):
        for g in ("kp", "ki"):
            assert res.gains[f"{loop}.{g}"] == pytest.approx(zn[g], rel=1e-6), (loop, g)
        assert res.gains[f"{loop}.kd"] == 0.0
    assert [loop["loop"] for loop in res.extra["loops"]] == ["inner", "outer"]
    assert res.extra["loop_by_loop"] and "loop by loop, inner first" in res.message
    assert res.cost == pytest.approx(obj(obj.free_vector(res.gains)), rel=1e-12)
    assert res.status in ("ok", "suboptimal", "infeasible", "unstable")
    # a model-based rule has no network form: said, not guessed
    failed = make_engine("classical", rule="simc").tune(obj)
    assert failed.status == "failed" and "first-order model" in failed.message


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_a_loops_basis_is_python_controls_loop_per_unit_gain():
    """tuner.network_analysis.loop_basis: opened at its controller's output, the inner
    loop (outer open) is the sampled plant u -> y1 per unit kp; the outer loop (inner closed
    at a PI) is python-control's closed inner loop c2 -> y2; and the return ratio at any
    gains is the basis times them (python-control's frequency response of C P)."""
    from tuner.network_analysis import loop_basis

    net = _cascade()
    plant_d = control.sample_system(_cascade_plant(), H, method="zoh")
    omega = np.geomspace(1e-2, 0.99 * math.pi / H, 25)
    inner = loop_basis(net, "inner", omega=omega)
    want = plant_d[0, 0](np.exp(1j * omega * H))
    np.testing.assert_allclose(inner[0], want, rtol=1e-9)
    kp, ki = 2.0, 6.0
    outer = loop_basis(net, "outer", {"inner.kp": kp, "inner.ki": ki}, omega)
    closed = control.interconnect(
        [plant_d, control.summing_junction(["c2", "-y1"], "e1", dt=H), _pi(kp, ki, "e1", "u")],
        inputs=["c2", "d"], outputs=["y2"])
    np.testing.assert_allclose(outer[0], closed[0, 0](np.exp(1j * omega * H)), rtol=1e-9)
    # L of the outer PI (0.3, 0.1) is C(z) P(z): the trapezoid PI times the kp part
    c = _pi(0.3, 0.1, "e", "c")(np.exp(1j * omega * H))
    np.testing.assert_allclose(outer.T @ np.array([0.3, 0.1, 0.0]), c * outer[0], rtol=1e-9)


def _pid_network(**kw):
    s = dict(integral="trapezoid", derivative="backward2")
    return Network(control.tf([1.0], [1.0, 3.0, 3.0, 1.0], inputs="u", outputs="y"),
                   [Controller("pid", measures="y", drives="u", **s)], h=H, horizon=20.0,
                   **kw), s


def test_cvxpy_designs_one_loop_of_a_network_as_the_single_loop_engine():
    """The convex design of a one-loop network (its return ratio from the network's maps)
    reaches the single-loop engine's design at the same Ms (its own frequency model)."""
    from tuner.engines import make_engine
    from tuner.network_objective import NetworkObjective
    from tuner.objective import Objective, Scenario
    from tuner.settings import make_settings

    s = make_settings(plant={"tf": {"num": [1.0], "den": [1.0, 3.0, 3.0, 1.0]}}, h=H,
                      dt_kin=H, horizon=20.0, integral="trapezoid", derivative="backward2")
    net, _ = _pid_network(start=s.start)
    box = (0.0, 10.0)
    single = make_engine("cvxpy", sweep=[], select="ms", ms=1.4).tune(
        Objective([Scenario("step", s)], weights={"iae": 1.0},
                  bounds={g: box for g in ("kp", "ki", "kd")}))
    joint = make_engine("cvxpy", ms=1.4).tune(
        NetworkObjective([net], weights={"pid.iae": 1.0},
                         bounds={f"pid.{g}": box for g in ("kp", "ki", "kd")}))
    for g in ("kp", "ki", "kd"):
        assert joint.gains[f"pid.{g}"] == pytest.approx(single.gains[g], rel=1e-6), g
    assert joint.extra["loop_by_loop"] and "loop by loop, inner first" in joint.message


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_cvxpy_designs_a_cascade_loop_by_loop_at_each_loops_ms():
    """Inner first at its Ms bound with the outer loop open, then the outer at its bound
    through the closed inner loop: each loop's exact Ms (tuner.network_analysis) as
    designed; an Mks bound is refused in words."""
    from tuner.engines import make_engine
    from tuner.network_analysis import loop_margins
    from tuner.network_objective import NetworkObjective

    net = _cascade(horizon=30.0)
    obj = NetworkObjective([net], weights={"outer.iae": 1.0},
                           constraints={"inner.ms": {"max": 1.3}, "outer.ms": {"max": 1.6}},
                           fixed={"outer.kd": 0.0, "inner.kd": 0.0},
                           bounds={"outer.kp": (0, 5), "outer.ki": (0, 5),
                                   "inner.kp": (0, 50), "inner.ki": (0, 500)})
    res = make_engine("cvxpy", ms=1.4).tune(obj)
    assert [row["loop"] for row in res.extra["loops"]] == ["inner", "outer"]
    assert [row["ms"] for row in res.extra["loops"]] == [1.3, 1.4]  # min(ms, the bound)
    inner_alone = dict(res.gains, **{"outer.kp": 0.0, "outer.ki": 0.0})
    assert loop_margins(net, inner_alone)["inner"].ms == pytest.approx(1.3, rel=2e-3)
    assert loop_margins(net, res.gains)["outer"].ms == pytest.approx(1.4, rel=2e-3)
    assert "loop by loop, inner first" in res.message
    # the constraints see each loop with the others closed: the inner loop's Ms moves when
    # the outer closes, which a loop-by-loop design does not see, and the status says so
    ms = loop_margins(net, res.gains)
    assert (res.status == "infeasible") == (ms["inner"].ms > 1.3 * (1 + 1e-6))
    if res.status == "infeasible":
        assert "inner.ms" in res.message
    refused = make_engine("cvxpy", mks=5.0).tune(obj)
    assert refused.status == "failed" and "mks" in refused.message


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_loop_by_loop_engines_keep_a_held_loop_and_design_the_others():
    """Every gain of the inner loop fixed: classical and cvxpy design only the outer loop,
    through the inner one closed at the fixed gains; classical's outer PI is Ziegler-Nichols
    on python-control's ultimate point of that loop, and the message says the inner is held."""
    from tuner.engines import make_engine
    from tuner.network_objective import NetworkObjective
    from tuner.rules import ziegler_nichols

    kp, ki = 2.0, 6.0
    obj = NetworkObjective([_cascade(horizon=30.0)], weights={"outer.iae": 1.0},
                           fixed={"outer.kd": 0.0, "inner.kp": kp, "inner.ki": ki,
                                  "inner.kd": 0.0},
                           bounds={"outer.kp": (0, 5), "outer.ki": (0, 5)})
    plant_d = control.sample_system(_cascade_plant(), H, method="zoh")
    closed = control.interconnect(
        [plant_d, control.summing_junction(["c2", "-y1"], "e1", dt=H), _pi(kp, ki, "e1", "u")],
        inputs=["c2", "d"], outputs=["y2"])
    zn = ziegler_nichols(*_ultimate(closed[0, 0]), "PI").gains
    res = make_engine("classical", rule="zn-pi").tune(obj)
    assert res.gains["outer.kp"] == pytest.approx(zn["kp"], rel=1e-6)
    assert res.gains["outer.ki"] == pytest.approx(zn["ki"], rel=1e-6)
    assert "inner held" in res.message
    res = make_engine("cvxpy").tune(obj)
    assert (res.gains["inner.kp"], res.gains["inner.ki"]) == (kp, ki)
    assert [row["loop"] for row in res.extra["loops"]] == ["outer"]
