"""What the outputs say (issue 15): each name and number a user reads, read back from
the real outputs (report.md, results.json, the CLI's text and JSON, the figures)."""

import json
import math

import numpy as np
import pytest

from tuner.result import FINISHED
from tuner import simulate
from tuner.cli import main
from tuner.modes import StepMode
from tuner.stability import analyze, boundary

PAPER = {"kp": 10.8, "ki": 17.7}


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


# ----------------------------------------------------------------------------
# 2. the boundary's critical mode: per step and over the period, both named


def _tail_step_factor(e, period):
    """Per-step factor of the slowest mode from a simulated error: the ratio of the
    error one period apart, its period-th root, signed like e[m+1]/e[m]."""
    m = len(e) - 1 - 2 * period
    over_period = e[m + period] / e[m]
    step_sign = np.sign(e[m + 1] / e[m])
    return step_sign * abs(over_period) ** (1.0 / period)


@pytest.mark.parametrize("kw, period, h", [
    ({}, 2, 0.01),                              # paper: Simpson's period 2
    ({"integral": "trapezoid"}, 1, 0.01),
    ({"h": 0.005, "hi": 40.0}, 2, 0.005),       # Nyquist moves with h
])
def test_sample_rate_mode_is_named_per_step_and_per_period(kw, period, h):
    b = boundary("kd", **PAPER, **kw)
    kd = b.boundary
    settings = {k: v for k, v in kw.items() if k != "hi"}
    # independent: the simulated error on the boundary, after the other modes died out
    e = simulate(10.8, 17.7, kd, horizon=120.0, **settings).e
    assert np.all(e[-50:-1] * e[-49:] < 0)  # sign flip at every step
    assert b.per_step_factor == pytest.approx(_tail_step_factor(e, period), abs=1e-4)
    assert b.per_step_factor == pytest.approx(-1.0, abs=1e-9)
    assert b.per_step_factor ** period == pytest.approx(b.monodromy_eigenvalue, abs=1e-9)
    assert b.period == period and b.h == h
    mode = b.per_step_mode
    assert mode.nyquist and mode.frequency == pytest.approx(math.pi / h, rel=1e-12)
    assert mode.frequency_hz == pytest.approx(1 / (2 * h), rel=1e-12)
    d = b.to_dict()
    # the old key stays, with the same number under its full name beside it
    assert d["eigenvalue"] == d["monodromy_eigenvalue"] == pytest.approx([(-1) ** period, 0.0])
    assert d["per_step_factor"] == pytest.approx([-1.0, 0.0], abs=1e-9)
    assert d["mode_frequency"]["nyquist"] is True
    assert d["mode_frequency"]["hz"] == pytest.approx(1 / (2 * h))
    assert d["mode_frequency"]["rad_per_s"] == pytest.approx(math.pi / h)
    assert d["period"] == period


def test_oscillatory_crossing_frequency_matches_a_long_simulation():
    # the low-kp crossing at (ki, kd) = (17.7, 3.2) is a slow oscillatory pair
    b = boundary("kp", lo=0.0, hi=2000.0, ki=17.7, kd=3.2)
    mode = b.per_step_mode
    assert not mode.nyquist and mode.growth == pytest.approx(1.0, abs=1e-9)
    assert mode.factor ** 2 == pytest.approx(b.monodromy_eigenvalue, abs=1e-12)
    res = simulate(b.boundary, 17.7, 3.2, horizon=600.0)
    half = len(res.e) // 2
    e, t = res.e[half:], res.t[half:]
    flips = np.nonzero(np.signbit(e[1:]) != np.signbit(e[:-1]))[0]
    measured_hz = (len(flips) - 1) / 2 / (t[flips[-1]] - t[flips[0]])
    assert mode.frequency_hz == pytest.approx(measured_hz, rel=1e-3)
    assert b.to_dict()["mode_frequency"]["nyquist"] is False


def test_step_mode_picks_the_root_the_ratios_point_to():
    # one period of two steps, both turning by -1: the factor is -1, not +1
    assert StepMode.from_period(1.0, (-0.5 - 0j, -2.0 + 0j)).factor == -1
    # both steps nearly +1: the slow mode, factor +1
    assert StepMode.from_period(1.0, (0.5, 2.0)).factor == 1
    # a complex eigenvalue: the root near the ratios' direction
    theta = 0.3
    ratios = (np.exp(1j * (np.pi - theta / 2)), np.exp(1j * (np.pi - theta / 2)))
    mode = StepMode.from_period(np.prod(ratios), ratios, h=0.1)
    assert mode.factor == pytest.approx(ratios[0])
    assert mode.angle == pytest.approx(np.pi - theta / 2) and not mode.nyquist
    assert mode.frequency == pytest.approx((np.pi - theta / 2) / 0.1)
    # a mode that never reaches the error: unknown, not guessed
    assert StepMode.from_period(1.0, (complex("nan"), 1.0)) is None
    assert StepMode(-1 + 0j).frequency is None and StepMode(-1 + 0j).nyquist


def test_stability_report_names_both_eigenvalues():
    rep = analyze(10.8, 17.7, 5.1)
    assert rep.monodromy_eigenvalue == rep.critical_eigenvalue
    assert rep.per_step_factor.real < 0 and rep.per_step_factor.imag == 0
    assert abs(rep.per_step_factor) == pytest.approx(rep.per_step_growth, rel=1e-12)
    d = rep.to_dict()
    assert d["monodromy_eigenvalue"] == d["critical_eigenvalue"]
    assert d["per_step_factor"] == pytest.approx([-rep.per_step_growth, 0.0])
    assert d["mode_frequency"]["nyquist"] is True and d["mode_frequency"]["hz"] is None


def test_boundary_command_prints_both_modes(capsys):
    code, out, err = run(capsys, "boundary", "--axis", "kd", "--kp", "10.8", "--ki", "17.7")
    assert code == 0 and err == ""
    assert "critical eigenvalue" not in out
    mode_line = next(line for line in out.splitlines() if "per-step mode" in line)
    assert "factor -1 per controller step" in mode_line
    assert "50 Hz" in mode_line and "314.159 rad/s" in mode_line and "Nyquist" in mode_line
    eig_line = next(line for line in out.splitlines() if "monodromy eigenvalue" in line)
    assert "2-step period): +1;" in eig_line and "-0.5, -2" in eig_line
    code, out, _ = run(capsys, "boundary", "--axis", "kd", "--kp", "10.8", "--ki", "17.7", "--json")
    d = json.loads(out)
    assert d["monodromy_eigenvalue"] == pytest.approx([1.0, 0.0])
    assert d["per_step_factor"] == pytest.approx([-1.0, 0.0])
    assert d["mode_frequency"]["nyquist"] is True and d["mode_frequency"]["hz"] == pytest.approx(50.0)
    # no crossing: the keys are there, empty
    code, out, _ = run(capsys, "boundary", "--axis", "kd", "--kp", "10.8", "--ki", "17.7",
                       "--hi", "4", "--json")
    d = json.loads(out)
    assert d["per_step_factor"] is None and d["mode_frequency"] is None and d["period"] is None


# ----------------------------------------------------------------------------
# 1, 3, 4: a real study with two optuna engines, read back from its outputs

ENGINES = [
    {"name": "nelder-mead", "budget": 40, "restarts": 1},
    {"name": "optuna", "sampler": "cmaes", "trials": 32},               # sqlite storage, shared
    {"name": "optuna", "sampler": "tpe", "multi_objective": True, "trials": 32},
    {"name": "cvxpy", "sweep": [1.2, 2.0]},
    {"name": "classical"},
]
LABELS = ["nelder-mead", "optuna (cmaes)", "optuna (tpe, multi-objective)", "cvxpy", "classical"]


def _write_config(path, engines, **top):
    import yaml

    doc = {"name": path.stem, "simulation": {"horizon": 15.0}, "engines": engines, **top}
    path.write_text(yaml.safe_dump(doc))
    return path


def _run_capturing_figures(argv):
    """Run the CLI and keep every figure it saves, by file name."""
    import tuner.plots

    figures = {}
    save = tuner.plots.save_figure

    def keep(fig, path, force=False, option=None):
        figures[path.name] = fig
        save(fig, path, force=force, option=option)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(tuner.plots, "save_figure", keep)
        assert main(argv) == 0
    return figures


def _legend(fig):
    return [t.get_text() for t in fig.axes[0].get_legend().get_texts()]


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("outputs")
    out = tmp / "out"
    figures = _run_capturing_figures(
        ["run", str(_write_config(tmp / "two_optuna.yaml", ENGINES)), "--out", str(out), "--quiet"])
    doc = json.loads((out / "results.json").read_text())
    return out, doc, (out / "report.md").read_text(), figures


def _table_rows(report):
    rows = [line for line in report.splitlines() if line.startswith("| ")]
    return [[cell.strip() for cell in row.strip("|").split("|")] for row in rows[1:]]


def test_every_engine_entry_is_named_by_its_label(study):
    out, doc, report, figures = study
    assert [e["label"] for e in doc["engines"]] == LABELS
    assert [e["engine"] for e in doc["engines"]] == [e["name"] for e in ENGINES]
    for e in doc["engines"]:
        # every engine ran to its end; one that is not "ok" is named in the conclusions
        assert e["status"] in FINISHED, (e["label"], e["message"])
        if e["status"] != "ok":
            assert any(c.startswith(f"Engine {e['label']} is {e['status']}: ")
                       for c in doc["conclusions"])
    assert doc["seeds"] == {"study": 0, **{label: 0 for label in LABELS}}
    # report.md: one row per entry, by label, after the paper gains' row
    assert [row[0] for row in _table_rows(report)] == ["paper gains"] + LABELS
    # the step plot and the convergence plot, legends read back from the figures
    step = _legend(figures["step.png"])
    assert [t.split(":")[0] for t in step] == ["paper gains"] + LABELS + ["set-point"]
    by_label = {e["label"]: e for e in doc["engines"]}
    assert _legend(figures["convergence.png"]) == [
        f"{label} ({by_label[label]['cost']:.3g})" for label in LABELS]
    multi = by_label["optuna (tpe, multi-objective)"]
    assert _legend(figures["pareto.png"]) == [
        f"optuna (tpe, multi-objective) ({len(multi['extra']['pareto'])} points)"]
    # trajectories.csv: one column per entry (the comma in a label is quoted)
    import csv

    with open(out / "trajectories.csv", newline="") as fh:
        header = next(csv.reader(fh))
    assert header == (["step.t", "step.setpoint", "step.x.reference"]
                      + [f"step.x.{label}" for label in LABELS])
    data = np.loadtxt(out / "trajectories.csv", delimiter=",", skiprows=1)
    g = multi["gains"]
    again = simulate(g["kp"], g["ki"], g["kd"], horizon=15.0).x
    assert np.array_equal(data[:, header.index("step.x.optuna (tpe, multi-objective)")], again)


def test_two_optuna_engines_keep_separate_studies_in_one_storage(study):
    import optuna

    out, doc, _, _ = study
    names = [e["settings"]["study_name"] for e in doc["engines"] if e["engine"] == "optuna"]
    assert names == ["two_optuna: optuna (cmaes)", "two_optuna: optuna (tpe, multi-objective)"]
    from optuna.storages.journal import JournalFileBackend, JournalStorage

    # the default storage: one journal file in the run folder for both entries
    storage = JournalStorage(JournalFileBackend(str(out / "optuna.journal")))
    stored = {s.study_name: s for s in optuna.get_all_study_summaries(storage)}
    assert set(stored) == set(names)
    for name in names:
        trials = optuna.load_study(study_name=name, storage=storage).trials
        assert sum(t.state == optuna.trial.TrialState.COMPLETE for t in trials) == 32
    assert len(optuna.load_study(study_name=names[1], storage=storage).directions) == 2


def test_cvxpy_is_judged_once_within_its_sweep_and_once_against_the_best(study):
    _, doc, report, _ = study
    cvx = next(e for e in doc["engines"] if e["engine"] == "cvxpy")
    best = min(doc["engines"], key=lambda e: e["cost"])
    said = [c for c in doc["conclusions"] if c.startswith("cvxpy")]
    assert len(said) == 1  # one sentence, not two that read as opposites
    text = said[0]
    assert "agree" not in text  # neither "agree" nor "disagree"
    # within the sweep: the design with the largest ki against the lowest-cost design,
    # worked out here from the designs it reports
    designs = [d for d in cvx["extra"]["designs"] if d["ok"]]
    top_ki = max(d["gains"]["ki"] for d in designs)
    top = [d for d in designs if d["gains"]["ki"] >= top_ki - 1e-6 * max(1.0, top_ki)]
    cheapest = min(designs, key=lambda d: d["cost"])
    assert text.count("within its Ms sweep (1.2, 1.4, 2)") == 1
    if len(top) == len(designs):
        expected = f"every design reaches the same largest ki ({top_ki:.4g})"
    elif cheapest not in top:
        expected = "is not its lowest-cost one"
    elif len(top) > 1:
        expected = "tie for the largest ki"
    else:
        expected = "is also its lowest-cost one"
    assert expected in text
    assert f"Ms={cheapest['ms']:g} (cost {cheapest['cost']:.4g})" in text
    # against the best engine: named, with the factor
    assert best["label"] != "cvxpy"
    factor = cvx["cost"] / best["cost"]
    assert (f"against the best engine ({best['label']}, cost {best['cost']:.4g}) its gains cost "
            f"{cvx['cost']:.4g}, {factor:.1f}x as much") in text
    assert f"- {text}" in report


def test_the_reference_gains_are_named_by_where_they_come_from(study, tmp_path):
    _, doc, report, figures = study
    assert doc["reference"]["label"] == "paper gains"
    assert "reference (paper)" not in report and "for the paper gains" in report
    assert "set-point" in _legend(figures["step.png"])
    assert "reference" not in [t.split(":")[0] for t in _legend(figures["step.png"])]
    # other reference gains are "reference gains", in the table, the text and the plot
    cfg = _write_config(tmp_path / "other.yaml", [{"name": "classical"}],
                        reference={"kp": 12.0, "ki": 17.7, "kd": 3.2})
    figures = _run_capturing_figures(["run", str(cfg), "--out", str(tmp_path / "o"), "--quiet"])
    report = (tmp_path / "o" / "report.md").read_text()
    doc = json.loads((tmp_path / "o" / "results.json").read_text())
    assert doc["reference"]["label"] == "reference gains"
    assert _table_rows(report)[0][0] == "reference gains" and "paper gains" not in report
    assert _legend(figures["step.png"])[0] == "reference gains: kp=12 ki=17.7 kd=3.2"


def test_a_duplicate_label_is_bad_input(tmp_path, capsys):
    engines = [{"name": "nelder-mead", "label": "mine"}, {"name": "classical", "label": "mine"}]
    cfg = _write_config(tmp_path / "dup.yaml", engines)
    code, _, err = run(capsys, "run", str(cfg), "--out", str(tmp_path / "o"))
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert "engines[1].label: 'mine' is already the label of engines[0]" in err
    assert not (tmp_path / "o").exists()
    # a default label can collide with a given one too
    engines = [{"name": "nelder-mead", "label": "optuna"}, {"name": "optuna"}]
    code, _, err = run(capsys, "validate", str(_write_config(tmp_path / "dup2.yaml", engines)))
    assert code == 2 and "engines[1].label: 'optuna' (its default label)" in err
    for label, needle in (("reference", "names something else"), (" x", "leading or trailing"),
                          ("", "non-empty"), (5, "must be a string")):
        cfg = _write_config(tmp_path / "bad.yaml", [{"name": "classical", "label": label}])
        code, _, err = run(capsys, "validate", str(cfg))
        assert code == 2 and "engines[0].label" in err and needle in err, err


@pytest.mark.parametrize("engines, labels", [
    (ENGINES, LABELS),
    ([{"name": "optuna"}, {"name": "optuna"}], ["optuna #1", "optuna #2"]),
    ([{"name": "optuna", "label": "fast"}, {"name": "optuna"}], ["fast", "optuna"]),
    ([{"name": "optuna", "trials": 100}, {"name": "optuna", "trials": 300}],
     ["optuna (trials=100)", "optuna (trials=300)"]),
    ([{"name": "classical", "rule": "simc"}, {"name": "classical"}, {"name": "cvxpy"}],
     ["classical (simc)", "classical (best)", "cvxpy"]),
    ([{"name": "cvxpy"}, {"name": "cvxpy", "ms": 2.0}], ["cvxpy (ms=1.4)", "cvxpy (ms=2)"]),
])
def test_default_labels(engines, labels):
    from tuner.config import StudyConfig

    assert StudyConfig.model_validate({"engines": engines}).engine_labels() == labels
