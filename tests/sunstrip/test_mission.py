"""`sunstrip mission`: bad [mission] values are one line naming the field, exit 2; a
beginning-of-life run with the Sun whole gives `sunstrip reduce`'s error on the same sweep."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from sunstrip.cli import app

runner = CliRunner()

GEO = """base = "feng1987_mono"
name = "geo_test"
[render]
spp = 4
[mission]
epoch = 2025-06-01T00:00:00Z
duration_s = 600.0
step_s = 10.0
realizations = 4
[mission.orbit]
semi_major_axis_km = 42164.0
[mission.attitude]
offset_deg = 0.3
"""


@pytest.fixture(scope="module")
def cal(tmp_path_factory):
    root = tmp_path_factory.mktemp("mission")
    run = root / "cal"
    for args in (["render", "feng1987_mono", "--out", str(run), "--spp", "4",
                  "--angles-deg", "-1.2:1.2:241"],
                 ["expose", str(run), "--realizations", "2", "--seed", "1"],
                 ["calibrate", str(run), "--out", str(root / "cal.json"),
                  "--estimator", "truncation_aware"]):
        result = runner.invoke(app, args)
        assert result.exit_code == 0, result.output
    return root


@pytest.mark.parametrize(("old", "new", "field"), [
    ("duration_s = 600.0", "duration_s = -5.0", "mission.duration_s"),
    ("step_s = 10.0", "step_s = 0.0", "mission.step_s"),
    ("realizations = 4", "realizations = 4\ncolour = 1", "mission.colour"),
    ("semi_major_axis_km = 42164.0", "semi_major_axis_km = 42164.0\neccentricity = 0.95",
     "mission.orbit.eccentricity"),
    ("semi_major_axis_km = 42164.0", 'tle = ["1 bad", "2 bad"]', "mission.orbit.tle"),
    ("offset_deg = 0.3", 'mode = "spin"', "mission.attitude.mode"),
    ("offset_deg = 0.3", "mode = \"tumble\"\ntumble_axis = [0.0, 0.0, 0.0]",
     "mission.attitude.tumble_axis"),
])
def test_bad_mission_values_are_one_line_naming_the_field(cal, old, new, field):
    scene = cal / "bad.toml"
    scene.write_text(GEO.replace(old, new))
    result = runner.invoke(app, ["mission", str(scene), "--out", str(cal / "out_bad"),
                                 "--cal", str(cal / "cal.json")])
    assert result.exit_code == 2, result.output
    text = " ".join(result.output.split())          # the console wraps its one line
    assert field in text and text.lower().startswith("error:"), result.output
    assert "Traceback" not in result.output


def test_beginning_of_life_run_gives_the_reduce_error(cal):
    scene = cal / "geo.toml"
    scene.write_text(GEO)
    out = cal / "geo"
    result = runner.invoke(app, ["mission", str(scene), "--out", str(out),
                                 "--cal", str(cal / "cal.json")])
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["contacts_s"] == [] and summary["penumbra_steps"] == 0
    whole = summary["whole_sun"]
    assert whole["valid"] == whole["strips"] == 61 * 4
    # the same geometry through render, expose, reduce: a sweep held at 0.3 deg
    same = cal / "same.toml"
    same.write_text(f'base = "feng1987_mono"\n[sun]\ndistance_au = '
                    f'{summary["sun_distance_au"]!r}\n')
    sweep = cal / "held"
    for args in (["render", str(same), "--out", str(sweep), "--spp", "4",
                  "--angles-deg", "0.3:0.3:61"],
                 ["expose", str(sweep), "--realizations", "4", "--seed", "5"],
                 ["reduce", str(sweep), "--cal", str(cal / "cal.json"),
                  "--out", str(cal / "held.csv")]):
        r = runner.invoke(app, args)
        assert r.exit_code == 0, r.output
    import pyarrow.parquet as pq

    err = pq.read_table(cal / "held.parquet").column("error_arcsec").to_numpy()
    n = len(err)
    sigma = np.sqrt(err.var() / n + whole["rms_arcsec"] ** 2 / whole["valid"])
    assert abs(whole["mean_arcsec"] - err.mean()) < 4 * sigma + 0.05
    assert whole["rms_arcsec"] == pytest.approx(np.sqrt(np.mean(err**2)), rel=0.3)
