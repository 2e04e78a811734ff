import json

import numpy as np
import pytest
import yaml

from tuner.cli import main
from tuner.maps import compute_map
from tuner.settings import SimulationSettings
from tuner.stability import spectral_radius

PNG = b"\x89PNG\r\n\x1a\n"


def _small_config(tmp_path, **extra):
    doc = yaml.safe_load(open("configs/stability.yaml"))
    for m in doc["maps"]:
        m["x"]["points"] = 24
        m["y"]["points"] = 20
    doc.update(extra)
    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_map_outputs(tmp_path, capsys):
    cfg = _small_config(tmp_path)
    out = tmp_path / "out"
    assert main(["map", str(cfg), "--out", str(out), "--quiet"]) == 0
    for name in ("kp-kd", "ki-kd"):
        folder = out / name
        assert (folder / "map.png").read_bytes()[:8] == PNG
        header = (folder / "map.csv").read_text().splitlines()[0]
        assert header == "kp,ki,kd,spectral_radius,stable,overshoot,settling_time,steady_state_error"
        data = np.loadtxt(folder / "map.csv", delimiter=",", skiprows=1)
        assert data.shape == (24 * 20, 8)
        doc = json.loads((folder / "map.json").read_text())
        assert doc["stable_fraction"] == pytest.approx(data[:, 4].mean())
        assert set(doc) >= {"axes", "fixed", "boundary", "stable_fraction"}
    assert not (out / "INCOMPLETE").exists()


def test_boundary_polyline_lies_on_the_unit_circle():
    s = SimulationSettings()
    gm = compute_map("t", "kp", (1.0, 30.0), 60, "kd", (0.0, 6.0), 60, {"ki": 17.7}, s,
                     with_metrics=False)
    assert gm.boundary
    pts = np.concatenate(gm.boundary)
    rho = spectral_radius(pts[:, 0], np.full(len(pts), 17.7), pts[:, 1])
    # vertices are refined onto the exact crossing
    assert np.max(np.abs(rho - 1.0)) < 1e-9
    # at the paper's Kp the map's boundary is the exact Kd crossing
    near = pts[np.argmin(np.abs(pts[:, 0] - 10.8))]
    from tuner.stability import boundary

    exact = boundary("kd", kp=float(near[0]), ki=17.7).boundary
    assert near[1] == pytest.approx(exact, abs=1e-9)
    assert np.array_equal(gm.stable, gm.radius < 1.0)


def test_overlay_and_errors(tmp_path, capsys):
    cfg = _small_config(tmp_path)
    results = tmp_path / "results.json"
    results.write_text(json.dumps({"engines": [
        {"engine": "nelder-mead", "gains": {"kp": 30.0, "ki": 17.7, "kd": 0.0},
         "path": [[1, 10.8, 17.7, 3.2], [50, 30.0, 17.7, 0.0]]}]}))
    assert main(["map", str(cfg), "--out", str(tmp_path / "o"), "--overlay", str(results),
                 "--quiet"]) == 0
    assert main(["map", str(cfg), "--out", str(tmp_path / "o2"), "--overlay",
                 str(tmp_path / "none.json")]) == 2
    bad = _small_config(tmp_path, simulation={"w_max": 5.0})
    assert main(["map", str(bad), "--out", str(tmp_path / "o3")]) == 2
    err = capsys.readouterr().err
    assert "none.json" in err and "w_max" in err
    doc = yaml.safe_load(open("configs/stability.yaml"))
    doc["maps"][0]["fixed"] = {"kp": 1.0}
    p = tmp_path / "f.yaml"
    p.write_text(yaml.safe_dump(doc))
    assert main(["map", str(p)]) == 2
    assert "maps[0].fixed" in capsys.readouterr().err


def test_boundary_command(capsys):
    assert main(["boundary", "--axis", "kd", "--kp", "10.8", "--ki", "17.7", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["axis"] == "kd" and d["fixed"] == {"kp": 10.8, "ki": 17.7}
    assert d["boundary"] == pytest.approx(4.97307375, abs=1e-9)
    assert d["eigenvalue"][0] == pytest.approx(1.0) and abs(d["eigenvalue"][1]) < 1e-9
    assert main(["boundary", "--axis", "kd", "--kp", "10.8"]) == 2
    assert main(["boundary", "--axis", "kd", "--kp", "10.8", "--ki", "1", "--kd", "1"]) == 2
