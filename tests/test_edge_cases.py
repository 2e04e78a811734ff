"""Edge cases: bad input, numerical extremes, output safety."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tuner import simulate, simulate_many
from tuner.cli import main

ROOT = Path(__file__).resolve().parent.parent


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _strict(text):
    def bad(token):
        raise ValueError(f"non-strict JSON token {token}")
    return json.loads(text, parse_constant=bad)


@pytest.mark.parametrize("content", ["", "t,ref\n"])
def test_csv_reference_without_rows_is_one_line_no_warning(tmp_path, content):
    # a header-only or empty CSV made numpy print a UserWarning (2 extra stderr lines)
    path = tmp_path / "ref.csv"
    path.write_text(content)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "tuner.cli", "simulate", "--reference-shape", "csv",
                           "--reference-csv", str(path), "--json"],
                          capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "reference_csv" in proc.stderr, proc.stderr
    assert proc.stdout == ""


def test_batch_overflowed_run_is_not_settled():
    # an overflow to NaN made the batch kernel count the NaN samples as inside the band:
    # settled=True and settling_time=0.03 s for a diverged run, unlike simulate()
    gains = [(1e300, 1e300, 1e300), (1e200, 17.7, 3.2), (1e10, 0.0, 0.0)]
    kp, ki, kd = (np.array(g) for g in zip(*gains))
    batch = simulate_many(kp, ki, kd)
    assert batch.diverged.all()
    assert not batch.settled.any()
    assert np.isnan(batch.metrics["settling_time"]).all()
    for i, g in enumerate(gains):
        m = simulate(*g).metrics
        assert m.diverged and not m.settled and m.settling_time is None
        assert bool(batch.settled[i]) == m.settled


def _config(tmp_path, text):
    path = tmp_path / "cfg.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("body,needle", [
    # validated, then the run crashed with exit 1 and left an INCOMPLETE folder
    ("simulation: {ref: 0}\n", "simulation.ref"),
    ("simulation: {reference_shape: csv, reference_csv: REF}\n", "simulation.reference_csv"),
    ("scenarios: [{name: a, settings: {x0: 1}}]\n", "scenarios[0].settings.ref"),
    ("objective: {uncertainty: {r: [-1.0, 0.06]}}\n", "objective.uncertainty.r"),
    ("objective: {uncertainty: {dt_kin: [0.0, 0.02]}}\n", "objective.uncertainty.dt_kin"),
])
@pytest.mark.parametrize("command", ["validate", "run"])
def test_config_that_cannot_run_is_rejected_before_writing(capsys, tmp_path, body, needle, command):
    empty = tmp_path / "empty.csv"
    empty.write_text("t,ref\n")
    path = _config(tmp_path, body.replace("REF", str(empty)) + "engines: [{name: classical}]\n")
    out = tmp_path / "out"
    argv = [command, str(path)] + (["--out", str(out), "--quiet"] if command == "run" else [])
    code, _, err = run(capsys, *argv)
    assert code == 2, err
    assert err.count("\n") == 1 and needle in err and "internal error" not in err
    assert not out.exists()


def test_map_config_with_zero_step_is_bad_input(capsys, tmp_path):
    path = _config(tmp_path, "simulation: {ref: 0}\nmaps:\n  - name: a\n"
                   "    x: {axis: kp, range: [0, 30], points: 4}\n"
                   "    y: {axis: kd, range: [0, 6], points: 4}\n    fixed: {ki: 17.7}\n")
    out = tmp_path / "out"
    code, _, err = run(capsys, "map", str(path), "--out", str(out), "--quiet")
    assert code == 2 and "simulation.ref" in err and err.count("\n") == 1
    assert not out.exists()


def test_uncertainty_rejects_unphysical_ranges():
    from tuner.objective import Uncertainty

    with pytest.raises(ValueError, match="ranges.r"):
        Uncertainty(ranges={"r": (-0.1, 0.05)})
    with pytest.raises(ValueError, match="ranges.motor_tau"):
        Uncertainty(ranges={"motor_tau": (-0.1, 0.05)})
    Uncertainty(ranges={"motor_tau": (0.0, 0.05), "r": (0.04, 0.06)})


def test_stability_of_overflowing_gains_is_unstable_not_an_error():
    # kp**2 overflows the monodromy polynomial: spectral_radius raised LinAlgError,
    # which also crashed Objective.evaluate on such points
    import warnings

    from tuner import stability
    from tuner.objective import Objective

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rho = stability.spectral_radius([10.8, 1e300, 1e300], [17.7, 17.7, 0.0], [3.2, 3.2, 3.2])
        assert rho[0] < 1 and np.isinf(rho[1]) and np.isinf(rho[2])
        assert stability.spectral_radius(1e300, 17.7, 3.2) == np.inf
        assert not stability.is_stable(1e300, 17.7, 3.2)
        with pytest.raises(ValueError, match="overflow"):
            stability.analyze(1e300, 17.7, 3.2)
        b = stability.boundary("kd", kp=1e300, ki=17.7)
        assert b.crossings == () or len(b.crossings) == 0
    objective = Objective(bounds={"kp": (0.0, 1e300), "ki": (0.0, 40.0), "kd": (0.0, 6.0)})
    with np.errstate(all="ignore"):
        cost = objective.evaluate(np.array([[1e300, 17.7, 3.2], [10.8, 17.7, 3.2]])).cost
    assert np.all(np.isfinite(cost)) and cost[0] > cost[1]


def test_yaml_merge_keys_and_exponent_floats(tmp_path):
    from tuner.config import load_config, load_yaml

    # '<<: *anchor' was "could not determine a constructor for the tag ...merge";
    # 1e-6 (no dot) was read as the string '1e-6' and rejected as "must be a number"
    path = _config(tmp_path, "shared: &s {h: 0.02, horizon: 10}\n")
    assert load_yaml(path)["shared"] == {"h": 0.02, "horizon": 10}
    path = _config(tmp_path, "simulation:\n  <<: {h: 0.02, horizon: 10.0}\n  horizon: 12.0\n"
                   "engines: [{name: casadi, tol: 1e-6}, {name: nelder-mead, xatol: 1E-3}]\n")
    cfg, settings = load_config(path)
    assert settings["step"].h == 0.02 and settings["step"].horizon == 12.0
    assert cfg.engines[0].tol == 1e-6 and cfg.engines[1].xatol == 1e-3
    # still strict: duplicate own keys and quoted numbers are errors
    from tuner.errors import ConfigError

    with pytest.raises(ConfigError, match="duplicate key"):
        load_yaml(_config(tmp_path, "a: 1\na: 2\n"))
    with pytest.raises(ConfigError, match="must be a number"):
        load_config(_config(tmp_path, "simulation: {h: '1e-2'}\nengines: [{name: classical}]\n"))


def test_out_below_a_file_is_bad_input(capsys, tmp_path):
    # mkdir under a regular file raised NotADirectoryError: exit 1 'internal error'
    blocker = tmp_path / "file"
    blocker.write_text("keep\n")
    path = _config(tmp_path, "engines: [{name: classical}]\n")
    code, _, err = run(capsys, "run", str(path), "--out", str(blocker / "sub"), "--quiet")
    assert code == 2 and err.count("\n") == 1 and "cannot create output folder" in err
    assert blocker.read_text() == "keep\n"


def test_saturation_fraction_counts_applied_steps_only():
    # the stored run's extra command at the last sample was counted as a saturated
    # step: saturation 1.00033 (> 1) from simulate(), 1.0 from simulate_many()
    kw = dict(w_max=5.0, accel_max=1e-300)
    scalar = simulate(10.8, 17.7, 3.2, **kw).metrics.saturation
    batch = simulate_many([10.8], [17.7], [3.2], **kw).metrics["saturation"][0]
    stored = simulate_many([10.8], [17.7], [3.2], store=True, **kw).metrics["saturation"][0]
    assert scalar == batch == stored == 1.0


def test_output_files_get_ordinary_permissions(capsys, tmp_path):
    # atomic writes via mkstemp left every output file mode 0600 (unreadable by the group)
    old = os.umask(0o022)
    try:
        csv = tmp_path / "run.csv"
        code, _, _ = run(capsys, "simulate", "--csv", str(csv), "--json")
    finally:
        os.umask(old)
    assert code == 0
    assert csv.stat().st_mode & 0o777 == 0o644


@pytest.mark.parametrize("name", sorted(p.name for p in (ROOT / "configs").glob("*.yaml")))
def test_validate_accepts_every_shipped_config(capsys, monkeypatch, name):
    # 'tuner validate' only knew tuning configs: the map config and the three
    # script studies, all runnable, were reported as bad input (exit 2)
    monkeypatch.chdir(ROOT)
    code, out, err = run(capsys, "validate", f"configs/{name}")
    assert code == 0 and err == "" and ": ok" in out


def test_validate_script_study_uses_its_schema(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    path = _config(tmp_path, "study: p_vs_pid\nbogus: 1\n")
    code, _, err = run(capsys, "validate", str(path))
    assert code == 2 and err.count("\n") == 1


# -- second round: sharp edges found in review, fixed after it ------------------

def test_bad_optuna_storage_is_bad_input(tmp_path, capsys):
    import yaml

    from tuner.cli import main

    doc = yaml.safe_load(open("configs/baseline.yaml"))
    doc["engines"] = [{"name": "optuna", "trials": 4, "storage": "foo://bar"}]
    cfg = tmp_path / "s.yaml"
    cfg.write_text(yaml.safe_dump(doc))
    assert main(["validate", str(cfg)]) == 2
    assert "storage" in capsys.readouterr().err


def test_too_many_steps_is_bad_input(capsys):
    from tuner.cli import main

    assert main(["simulate", "--horizon", "1e7", "--h", "1e-3"]) == 2
    err = capsys.readouterr().err
    assert "at most" in err and err.count("\n") == 1


def test_empty_output_path_and_bool_gains(capsys):
    from tuner import simulate
    from tuner.cli import main

    assert main(["simulate", "--csv", ""]) == 2
    assert "--csv: empty path" in capsys.readouterr().err
    with pytest.raises(TypeError):
        simulate(True, 1.0, 1.0)


def test_all_zero_weights_are_rejected():
    from tuner.objective import Objective

    with pytest.raises(ValueError, match="weights"):
        Objective(weights={})
    with pytest.raises(ValueError, match="weights"):
        Objective(weights={"overshoot": 0.0})


def test_reference_csv_with_extra_columns(tmp_path):
    from tuner import simulate

    path = tmp_path / "r.csv"
    path.write_text("t,ref,extra\n0,1,5\n30,1,5\n")
    with pytest.raises(ValueError, match="exactly two columns"):
        simulate(1, 1, 1, reference_shape="csv", reference_csv=str(path))
