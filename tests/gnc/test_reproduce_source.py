"""`sunstrip error-model` on a reproduce output: its cached sweeps, three solar distances."""

import dataclasses
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from centroid.angles import two_axis_direction
from scenes.load import load_scene, replace
from sunstrip.cli import app
from sunstrip.gnc import SunSensorModel
from sunstrip.reproduce_plan import QUICK, cached_run, render_requests

runner = CliRunner()
LABELS = ("calibration", "test", "test-perihelion", "test-aphelion")


@pytest.fixture(scope="module")
def output(tmp_path_factory):
    """A reproduce output's summary.json and the cache entries error-model reads (the same
    requests as reproduce's, at fewer angles and samples)."""
    out = tmp_path_factory.mktemp("repro") / "report"
    scene = replace(load_scene("feng1987_mono"), {"sweep.count": 161})
    sizes = dataclasses.replace(QUICK, sweep_spp=8)
    for req in render_requests(scene, sizes):
        if req.label in LABELS:
            cached_run(req.scene(scene, sizes), out / "cache", req.label)
    (out / "summary.json").write_text(json.dumps({"plan": "quick"}))
    return out


def test_the_model_has_the_solar_distance_as_an_axis(output, tmp_path):
    path = tmp_path / "m.json"
    result = runner.invoke(app, ["error-model", str(output), "--out", str(path),
                                 "--realizations", "4"])
    assert result.exit_code == 0, result.output
    model = json.loads(path.read_text())
    au = model["grid"]["distance_au"]
    assert len(au) == 3 and au[0] < 0.99 < 1.0 == model["reference_distance_au"] < 1.01 < au[2]
    assert model["provenance"] | {"source": "reproduce", "realizations": 4} \
        == model["provenance"]
    (cal,) = model["provenance"]["calibrations"]
    assert cal["estimator"] == "truncation_aware" and cal["sha256"] is None   # fitted here
    x = model["axes"]["x"]
    sigma = np.asarray(x["sigma"]["sigma_arcsec"], dtype=float)
    assert sigma.shape[0] == 3 and np.isfinite(sigma).sum(axis=1).min() > 5
    semi = model["conditions"]["semidiameter_arcsec"]
    assert semi[0] > semi[1] > semi[2]                  # the disc is larger at perihelion
    # measure interpolates the distance: at a node distance it is that distance's table
    sm = SunSensorModel(path)
    grid = np.asarray(model["grid"]["angle_x_deg"])
    i0 = int(np.argmin(np.abs(grid)))
    v = two_axis_direction(np.deg2rad(grid[i0:i0 + 1]), np.zeros(1))
    e = [sm.expected(v, distance_au=d).bias_rad[0, 0] for d in au]
    table = np.asarray(x["bias_arcsec"], dtype=float)[:, 0, i0]
    np.testing.assert_allclose(np.asarray(e) / (np.pi / 648000), table, atol=1e-9)
    # the same inputs give the same model
    again = tmp_path / "again.json"
    assert runner.invoke(app, ["error-model", str(output), "--out", str(again),
                               "--realizations", "4"]).exit_code == 0
    a, b = (json.loads(p.read_text()) for p in (path, again))
    for d in (a, b):
        d["provenance"].pop("created_utc")
    assert a == b


def test_the_cache_is_not_an_output(output):
    target = next((output / "cache").iterdir()) / "manifest.json"
    result = runner.invoke(app, ["error-model", str(output), "--out", str(target)])
    assert result.exit_code == 2 and "inside the reproduce cache" in result.output


def test_a_directory_without_renders_is_one_line(tmp_path):
    (tmp_path / "summary.json").write_text(json.dumps({"plan": "quick"}))
    result = runner.invoke(app, ["error-model", str(tmp_path), "--out",
                                 str(tmp_path / "m.json")])
    assert result.exit_code == 2 and "no 'test' render" in result.output
    assert len(result.output.strip().splitlines()) == 1
