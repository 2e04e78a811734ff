"""Renamed settings keep their old names as deprecated aliases, with a warning."""

import subprocess
import sys

import pytest

from tuner import simulate
from tuner.config import load_config
from tuner.settings import DEPRECATED_SETTINGS, make_settings


def test_old_setting_name_warns_at_the_callers_line_and_means_the_new_one():
    with pytest.warns(FutureWarning, match="scenario is deprecated; use reference_shape") as rec:
        old = simulate(10.8, 17.7, 3.2, scenario="ramp", horizon=2.0)
    assert rec[0].filename == __file__  # the user's call, not tuner's internals
    new = simulate(10.8, 17.7, 3.2, reference_shape="ramp", horizon=2.0)
    assert old.settings == new.settings and (old.x == new.x).all()


def test_old_and_new_name_together_is_an_error():
    with pytest.raises(ValueError, match="keep only reference_shape"):
        make_settings(scenario="ramp", reference_shape="sine")


@pytest.mark.parametrize("body", [
    "simulation: {scenario: ramp}\n",
    "scenarios:\n  - {name: r, settings: {scenario: ramp}}\n",
])
def test_a_config_written_for_the_old_schema_still_loads(tmp_path, body):
    path = tmp_path / "old.yaml"
    path.write_text(body + "engines: [{name: nelder-mead}]\n")
    with pytest.warns(FutureWarning, match="simulation setting scenario is deprecated"):
        _, settings = load_config(path)
    assert [s.reference_shape for s in settings.values()] == ["ramp"]


def test_cli_old_flag_warns_on_one_line_and_still_works():
    proc = subprocess.run([sys.executable, "-m", "tuner.cli", "simulate", "--scenario", "ramp",
                           "--horizon", "2", "--json"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.strip() == "tuner: warning: --scenario is deprecated; use --reference-shape"
    both = subprocess.run([sys.executable, "-m", "tuner.cli", "simulate", "--scenario", "ramp",
                           "--reference-shape", "sine"], capture_output=True, text=True)
    assert both.returncode == 2 and "keep only --reference-shape" in both.stderr
    assert "Traceback" not in both.stderr


def test_every_deprecated_name_maps_to_a_setting():
    from dataclasses import fields

    from tuner.settings import SimulationSettings
    names = {f.name for f in fields(SimulationSettings)}
    assert set(DEPRECATED_SETTINGS.values()) <= names
    assert not set(DEPRECATED_SETTINGS) & names
