"""`sunstrip error-model` on a reproduce output: the flown sensor's grid (temperature,
solar distance, sensors), validated on sweeps held out of it.

The fixture is a reproduce output's two lab-to-flight renders the model starts from
(``flight-calibration``, ``flight-test``, the plan's requests at fewer samples); the
error-model job renders the rest of its grid into the same cache.
"""

import dataclasses
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from centroid.angles import two_axis_direction
from scenes.load import load_scene
from scenes.units import ARCSEC
from sunstrip.cli import app
from sunstrip.datasets import Dataset
from sunstrip.error_model_reproduce import cache_run
from sunstrip.gnc import SunSensorModel
from sunstrip.reproduce_job import PRESET_SPEC
from sunstrip.reproduce_plan import QUICK, cached_run, render_requests
from validation.experiment import reference_from_frames
from validation.sensors import sensor_monte_carlo

runner = CliRunner()
LABELS = ("flight-calibration", "flight-test")
K = 8
GRID = ["--nodes", "601", "--realizations", str(K)]


@pytest.fixture(scope="module")
def output(tmp_path_factory):
    """A reproduce output's summary.json and the cache entries error-model starts from."""
    out = tmp_path_factory.mktemp("repro") / "report"
    scene = load_scene("feng1987_mono")
    sizes = dataclasses.replace(QUICK, sweep_spp=8)
    for req in render_requests(scene, sizes):
        if req.label in LABELS:
            cached_run(req.scene(scene, sizes), out / "cache", req.label)
    (out / "summary.json").write_text(json.dumps({"plan": "quick"}))
    return out


def _model(output, path, *args):
    result = runner.invoke(app, ["error-model", str(output), "--out", str(path), *GRID,
                                 *args])
    assert result.exit_code == 0, result.output
    return json.loads(path.read_text()), result.output


def test_the_model_has_temperature_and_distance_axes_and_holds_between_them(output,
                                                                             tmp_path):
    path = tmp_path / "m.json"
    model, printed = _model(output, path, "--temperatures-c", "20,40", "--distances", "9")
    g = model["grid"]
    assert g["temperature_c"] == [20.0, 40.0] and len(g["distance_au"]) == 9
    au = g["distance_au"]
    assert au[0] < 0.984 and au[4] == model["reference_distance_au"] == 1.0 < 1.016 < au[8]
    assert model["reference_temperature_c"] == 20.0
    semi = model["conditions"]["semidiameter_arcsec"]
    assert semi[0] > semi[4] > semi[8]                  # the disc is larger at perihelion
    # held out: midpoints between the nodes at 20 C and 1 AU, at 30 C (between two
    # temperature nodes) and at a distance between two distance nodes
    v = model["validation"]
    assert v["source"] == "test" and v["passed"], printed
    labels = [h["label"] for h in v["held_out"]]
    au_held = [float(s.split("C-")[1].removesuffix("au")) for s in labels]
    assert len(labels) == 3 and sum("+30C" in s for s in labels) == 1
    assert sum(min(abs(np.asarray(au) - d)) > 1e-3 for d in au_held) == 1
    for h in v["held_out"]:
        x = h["axes"]["x"]
        assert x["passed"] and abs(x["mean_z"]) <= 0.2 and 0.8 <= x["std_z"] <= 1.25, h
        assert x["beyond_3_sigma"] <= 0.01, h
    # the thermal error is in the tables: 20 C away from the build (calibrated at 20 C),
    # the bias grows (measured here: rms 1.11" at 40 C, 0.83" at 20 C)
    sm = SunSensorModel(path)
    a = np.deg2rad(np.linspace(-0.9, 0.9, 181))
    v_body = two_axis_direction(a, np.zeros_like(a))
    rms = {t: np.sqrt(np.nanmean(sm.expected(v_body, temperature_c=t).bias_rad[:, 0] ** 2))
           / ARCSEC for t in (20.0, 40.0)}
    assert rms[40.0] > 1.2 * rms[20.0], rms
    # outside the tables nothing is given
    assert not sm.expected(v_body, temperature_c=45.0).valid.any()


def test_the_same_inputs_give_the_same_model(output, tmp_path):
    one = ("--temperatures-c", "20", "--distances", "1")
    a, _ = _model(output, tmp_path / "a.json", *one)
    b, _ = _model(output, tmp_path / "b.json", *one)
    for d in (a, b):
        d["provenance"].pop("created_utc")
    assert a == b and a["validation"]["passed"]


def test_a_population_of_sensors_spreads_like_the_sensor_monte_carlo(output, tmp_path):
    """--sensors 20: each sensor its own PRNU, dark pattern and calibration. Flown through
    SunSensorModel.measure, the spread over the sensors of the largest error on the test
    angles matches the sensor Monte Carlo's (the same sensors exposed and reduced by the
    validation code, a path independent of the model's) at p50 and p95 within 10 %."""
    n = 20
    model, _ = _model(output, tmp_path / "pop.json", "--sensors", str(n),
                      "--temperatures-c", "20", "--distances", "1")
    assert len(model["grid"]["sensor_seeds"]) == n and model["validation"]["passed"]
    sm = SunSensorModel(tmp_path / "pop.json")
    cache = output / "cache"
    with Dataset.open(cache_run(cache, "flight-calibration")) as ds:
        cal, cal_angle = ds.frames()["irradiance"], np.deg2rad(ds.manifest.stage_angle_deg)
        scene = ds.manifest.resolved_scene
    nodes = model["grid"]["angle_x_deg"]
    with Dataset.open(cache_run(cache, f"gnc-nodes-+20C-{1.0:.5f}au")) as ds:
        test = ds.frames()["irradiance"]
        assert np.allclose(ds.manifest.stage_angle_deg, nodes)
    (mc,) = sensor_monte_carlo(cal, cal_angle, test, np.deg2rad(nodes), scene, sensors=n,
                               realizations=K, specs=(PRESET_SPEC,),
                               reference=reference_from_frames(cal))
    assert list(mc.sensor_seeds) == model["grid"]["sensor_seeds"]
    a = np.deg2rad(np.repeat(nodes, K))
    v = two_axis_direction(a, np.zeros_like(a))
    flown = []
    rng = np.random.default_rng(np.random.SeedSequence(11))
    for k in range(n):
        m = sm.measure(v, rng, sensor=k)
        ok = m.valid[:, 0]
        flown.append(np.max(np.abs(m.angle_rad[ok, 0] - m.true_angle_rad[ok, 0])) / ARCSEC)
    for q in (50, 95):
        want, got = mc.percentile("max_error_arcsec", q), np.percentile(flown, q)
        assert abs(got / want - 1) < 0.10, (q, got, want)
    # the sensors differ: a draw per run picks among them
    assert len({sm.draw_sensor(np.random.default_rng(s)) for s in range(40)}) > 5
    with pytest.raises(ValueError, match="sensor"):
        sm.measure(v[:1], rng, sensor=n)


def test_the_cache_is_not_an_output(output):
    target = next((output / "cache").iterdir()) / "manifest.json"
    result = runner.invoke(app, ["error-model", str(output), "--out", str(target)])
    assert result.exit_code == 2 and "inside the reproduce cache" in result.output


@pytest.mark.parametrize(("args", "needle"), [
    (["--sensors", "0"], "--sensors"),
    (["--temperatures-c", "a,b"], "--temperatures-c"),
    (["--distances", "0"], "--distances"),
    (["--nodes", "3"], "--nodes"),
])
def test_bad_grid_options_are_one_line(output, tmp_path, args, needle):
    result = runner.invoke(app, ["error-model", str(output), "--out",
                                 str(tmp_path / "m.json"), *args])
    assert result.exit_code == 2 and needle in result.output
    assert len(result.output.strip().splitlines()) == 1


def test_a_directory_without_renders_is_one_line(tmp_path):
    (tmp_path / "summary.json").write_text(json.dumps({"plan": "quick"}))
    result = runner.invoke(app, ["error-model", str(tmp_path), "--out",
                                 str(tmp_path / "m.json")])
    assert result.exit_code == 2 and "no 'flight-calibration' render" in result.output
    assert len(result.output.strip().splitlines()) == 1
