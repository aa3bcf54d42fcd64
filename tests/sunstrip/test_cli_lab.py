"""The lab through the CLI: a collimator scene rendered, calibrated, applied to the Sun."""

import json
import re

from typer.testing import CliRunner

from scenes.load import resolve_path
from sunstrip.cli import app

runner = CliRunner()

LAB = '''
[source]
kind = "collimator"
diameter_arcsec = 1800.0
profile = "uniform"
medium = "air"

[thermal]
temperature_c = 25.0
'''


def _lab_scene(tmp_path):
    """The preset's file with its [source] and [thermal] sections replaced by the lab's."""
    body = resolve_path("feng1987_mono").read_text()
    for section in ("source", "thermal"):
        body, n = re.subn(rf"\n\[{section}\][^\n]*\n(?:[^\[\n][^\n]*\n)*", "\n", body)
        assert n == 1, section
    path = tmp_path / "lab.toml"
    path.write_text(body + LAB)
    return path


def test_a_collimator_calibration_applies_to_a_sun_sweep(tmp_path):
    lab, sun = tmp_path / "lab", tmp_path / "sun"
    for config, out, angles in (("feng1987_mono", sun, "-1.19:1.19:120"),
                                (str(_lab_scene(tmp_path)), lab, "-1.2:1.2:121")):
        res = runner.invoke(app, ["render", config, "--out", str(out), "--angles-deg", angles])
        assert res.exit_code == 0, res.output
    cal = tmp_path / "cal.json"
    res = runner.invoke(app, ["calibrate", str(lab), "--out", str(cal), "--estimator",
                              "truncation_aware", "--test", str(sun)])
    assert res.exit_code == 0, res.output
    meta = json.loads(cal.read_text())["meta"]
    assert meta["semidiameter_arcsec"] == 900.0      # the collimator's, not the Sun's
    out = tmp_path / "angles.csv"
    res = runner.invoke(app, ["reduce", str(sun), "--cal", str(cal), "--out", str(out)])
    assert res.exit_code == 0, res.output
    manifest = json.loads((lab / "manifest.json").read_text())
    assert "collimator" in json.dumps(manifest)
