"""`sunstrip error-model` on an exposed dataset: the model reproduces its own dataset and
holds between its nodes.

The dataset sweeps past the field (-1.6..1.6 deg): whole images, truncated images and
no Sun, on the documented grid (nodes every 14.4", a quarter pixel), with a held-out
sweep at the midpoints (another noise seed) and a calibration sweep of its own. The
figures the model must reproduce are computed here from ``sunstrip reduce``'s angles.csv
with the same calibration, a code path independent of the model's.
"""

import json
import shutil
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from typer.testing import CliRunner

import scenes
from centroid.angles import two_axis_direction
from scenes.units import ARCSEC
from sunstrip.cli import app
from sunstrip.gnc import SunSensorModel
from sunstrip.gnc.model import SCHEMA_PATH, json_schema, schema_text

runner = CliRunner()
K = 8
N = 801                                  # -1.6..1.6 deg every 14.4"
#: (node sweep, its held-out midpoints) of the grids tried: documented, coarser, aliased
GRIDS = {"14.4": ("-1.6:1.6:801", "-1.598:1.598:800"),
         "24": ("-1.6:1.6:481", "-1.596666667:1.596666667:480"),
         "57.6": ("-1.6:1.6:201", "-1.592:1.592:200")}


def _ok(args):
    result = runner.invoke(app, [str(a) for a in args])
    assert result.exit_code == 0, result.output
    return result


def _table(csv_path, n):
    t = np.genfromtxt(csv_path, delimiter=",", names=True)
    return (t["error_arcsec"].reshape(n, K), t["flag"].astype(np.uint8).reshape(n, K),
            t["stage_angle_deg"].reshape(n, K)[:, 0])


def _sweep(out, angles, seed):
    _ok(["render", "feng1987_mono", "--out", out, "--spp", "16", "--angles-deg", angles])
    _ok(["expose", out, "--realizations", K, "--seed", seed])


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    d = tmp_path_factory.mktemp("gnc")
    _sweep(d / "calrun", "-1.6:1.6:641", 7)
    _ok(["calibrate", d / "calrun", "--out", d / "cal.json", "--estimator",
         "truncation_aware"])
    for name, (nodes, held) in GRIDS.items():
        _sweep(d / f"run{name}", nodes, 1)
        _sweep(d / f"held{name}", held, 2)
    (d / "run").symlink_to(d / "run14.4")
    result = _ok(["error-model", d / "run", "--cal", d / "cal.json", "--test",
                  d / "held14.4", "--out", d / "model.json"])
    (d / "stdout.txt").write_text(result.output)
    _ok(["reduce", d / "run", "--cal", d / "cal.json", "--out", d / "angles.csv"])
    return d


def test_bias_at_the_nodes_is_the_mean_calibrated_error(made):
    model = json.loads((made / "model.json").read_text())
    err, _, angle = _table(made / "angles.csv", N)
    np.testing.assert_allclose(model["grid"]["angle_x_deg"], angle, atol=1e-9)
    ok = np.isfinite(err)
    valid = 2 * ok.sum(axis=1) > K
    mean = np.where(valid, np.nansum(err, axis=1) / np.maximum(ok.sum(axis=1), 1), np.nan)
    bias = np.asarray(model["axes"]["x"]["bias_arcsec"], dtype=float)[0, 0, 0, 0]
    assert np.array_equal(np.isfinite(bias), valid)
    worst = np.nanmax(np.abs(bias - mean))
    assert worst < 0.1, worst           # measured: ~1e-6" (the CSV's rounding)
    assert valid.sum() > 650 and (~valid).sum() > 50   # no Sun beyond +-1.46 deg


def _pooled(err, rows):
    e = err[rows]
    ok = np.isfinite(e)
    use = ok.sum(axis=1) >= 2
    e, ok = e[use], ok[use]
    mean = np.nansum(e, axis=1) / ok.sum(axis=1)
    ss = np.nansum((e - mean[:, None]) ** 2)
    return np.sqrt(ss / (ok.sum(axis=1) - 1).sum())


def test_sigma_is_the_scatter_of_the_realizations(made, tmp_path):
    model = json.loads((made / "model.json").read_text())
    axis = model["axes"]["x"]
    err, _, angle = _table(made / "angles.csv", N)
    valid = np.isfinite(np.asarray(axis["bias_arcsec"], dtype=float)[0, 0, 0, 0])
    edges = np.asarray(axis["sigma"]["edges_deg"])
    sigma = np.asarray(axis["sigma"]["sigma_arcsec"], dtype=float)[0, 0]
    b = np.clip(np.searchsorted(edges, angle, side="right") - 1, 0, len(sigma) - 1)
    for i in np.flatnonzero(np.isfinite(sigma)):
        got = _pooled(err, valid & (b == i))
        assert abs(sigma[i] / got - 1) < 0.10, (i, sigma[i], got)   # measured: < 1e-5
    # and against realizations the model never saw: another noise seed, same frames
    other = tmp_path / "other"
    shutil.copytree(made / "run", other, ignore=shutil.ignore_patterns("exposed.zarr"))
    _ok(["expose", other, "--realizations", K, "--seed", "2"])
    _ok(["reduce", other, "--cal", made / "cal.json", "--out", tmp_path / "a.csv"])
    err2 = _table(tmp_path / "a.csv", N)[0]
    truncated = np.zeros(len(angle), bool)
    for lo, hi in axis["truncated_deg"]:
        truncated |= (angle >= lo - 1e-9) & (angle <= hi + 1e-9)
    a = np.deg2rad(angle)
    expected = SunSensorModel(made / "model.json").expected(
        two_axis_direction(a, np.zeros_like(a)))
    for zone in (valid & ~truncated, valid & truncated):
        # the model's sigma at those nodes, pooled the way the scatter is
        predicted = np.sqrt(np.mean(expected.sigma_rad[zone, 0] ** 2)) / ARCSEC
        scatter = _pooled(err2, zone)
        # two independent estimates from dof = nodes x (K - 1) each: the ratio of their
        # sigmas has a relative standard error of about sqrt(2 / (2 dof)); allow 4 of them
        dof = int(zone.sum()) * (K - 1)
        bound = max(0.10, 4 * np.sqrt(1.0 / dof))
        assert abs(predicted / scatter - 1) < bound, (predicted, scatter, bound)


def test_validity_is_what_the_dataset_flags_give(made):
    sm = SunSensorModel(made / "model.json")
    err, flags, angle = _table(made / "angles.csv", N)
    a = np.deg2rad(angle)
    m = sm.measure(two_axis_direction(a, np.zeros_like(a)), np.random.default_rng(0))
    finite = np.isfinite(err)
    agree = finite.all(axis=1) | ~finite.any(axis=1)       # every realization alike
    same_flags = (flags == flags[:, :1]).all(axis=1)
    rows = agree & same_flags
    assert rows.sum() > 750
    assert np.array_equal(m.valid[rows, 0], finite[rows, 0])
    assert np.array_equal(m.flags[rows, 0], flags[rows, 0])
    assert (flags[rows, 0] & 1).any() and (flags[rows, 0] & 2).any()   # no Sun, truncated
    assert not m.valid[:, 1].any()                          # one axis: y not measured


def test_the_model_validates_against_its_schema(made):
    schema = json.loads(SCHEMA_PATH.read_text())
    assert SCHEMA_PATH.read_text() == schema_text() and schema == json_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    data = json.loads((made / "model.json").read_text())
    jsonschema.Draft202012Validator(schema).validate(data)
    broken = dict(data)
    broken.pop("timing")
    with pytest.raises(jsonschema.ValidationError, match="timing"):
        jsonschema.validate(broken, schema)
    assert data["provenance"]["realizations"] == K and data["provenance"]["source"] == "dataset"
    assert len(data["provenance"]["detector_hash"]) == 64


@pytest.mark.parametrize(("args", "needle"), [
    (["error-model", "{run}", "--out", "{tmp}/m.json"], "--cal"),
    (["error-model", "{run}", "--out", "{tmp}/m.json", "--cal", "{tmp}/none.json"],
     "none.json"),
    (["error-model", "{run}", "--out", "{run}/manifest.json", "--cal", "{d}/cal.json"],
     "--out"),
    (["error-model", "{run}", "--out", "{tmp}/m.json", "--cal", "{d}/cal.json",
      "--format", "xml"], "--format"),
    (["error-model", "{run}", "--out", "{tmp}/m.json", "--cal", "{d}/cal.json",
      "--mounting-deg", "1,2"], "--mounting-deg"),
    (["error-model", "{run}", "--out", "{tmp}/m.json", "--cal", "{d}/cal.json",
      "--mounting-seq", "114"], "--mounting-seq"),
    (["error-model", "{run}", "--out", "{tmp}/m.json", "--cal", "{d}/cal.json",
      "--filter-alpha", "0"], "--filter-alpha"),
    (["error-model", "{tmp}/nothing", "--out", "{tmp}/m.json"], "manifest.json"),
    (["error-model", "{tmp}/bad.json", "--out", "{tmp}/m.json", "--format", "42"],
     "bad.json"),
    (["error-model", "{run}", "--out", "{tmp}/m.json", "--cal", "{d}/cal.json",
      "--realizations", "3"], "--realizations"),
    (["error-model", "{d}/model.json", "--out", "{tmp}/m.json"], "--format 42"),
    (["error-model", "{d}/model.json", "--out", "{tmp}/m.txt", "--format", "42",
      "--dtsim", "0"], "--dtsim"),
])
def test_bad_input_is_one_line(made, tmp_path, args, needle):
    (tmp_path / "bad.json").write_text('{"format": "sunstrip.error_model/1"}')
    result = runner.invoke(app, [a.format(run=made / "run", tmp=tmp_path, d=made)
                                 for a in args])
    assert result.exit_code == 2, result.output
    assert needle in result.output and len(result.output.strip().splitlines()) == 1


def test_a_dataset_of_one_realization_is_refused(made, tmp_path):
    one = tmp_path / "one"
    shutil.copytree(made / "run", one, ignore=shutil.ignore_patterns("exposed.zarr"))
    result = runner.invoke(app, ["error-model", str(one), "--cal", str(made / "cal.json"),
                                 "--out", str(tmp_path / "m.json")])
    assert result.exit_code == 2 and "realizations" in result.output
    _ok(["expose", one, "--realizations", 1])
    result = runner.invoke(app, ["error-model", str(one), "--cal", str(made / "cal.json"),
                                 "--out", str(tmp_path / "m.json")])
    assert result.exit_code == 2 and "2 or more realizations" in result.output


def test_the_42_block_from_a_dataset(made, tmp_path):
    out = tmp_path / "fss.txt"
    result = _ok(["error-model", made / "run", "--cal", made / "cal.json", "--format", "42",
                  "--out", out, "--mounting-deg", "70,0,0", "--mounting-seq", "231",
                  "--test", made / "held14.4"])        # scored through the mounting
    lines = out.read_text().splitlines()
    assert lines[0].startswith("*") and lines[2].startswith("=") and len(lines) == 10
    assert lines[4].split("!")[0].split() == ["70", "0", "0", "231"]
    notes = out.with_suffix(".notes.txt").read_text()
    assert "bias table" in notes and "what 42 cannot represent" in result.output


def test_a_two_axis_dataset_has_tables_against_both_angles(tmp_path):
    run = tmp_path / "two"
    _ok(["render", "feng1987_2axis", "--out", run, "--spp", "16", "--angles-deg",
         "-1.2:1.2:61"])
    _ok(["expose", run, "--realizations", 3])
    _ok(["calibrate", run, "--out", tmp_path / "cx.json", "--channel", "x"])
    _ok(["calibrate", run, "--out", tmp_path / "cy.json", "--channel", "y",
         "--segment-arcmin", "10"])
    _ok(["error-model", run, "--cal", tmp_path / "cx.json", "--cal", tmp_path / "cy.json",
         "--out", tmp_path / "m.json", "--force"])      # 61 nodes: the split cannot hold
    model = json.loads((tmp_path / "m.json").read_text())
    assert model["axes_measured"] == ["x", "y"] and model["cross_field_deg"] is None
    gx, gy = (np.asarray(model["grid"][k]) for k in ("angle_x_deg", "angle_y_deg"))
    sm = SunSensorModel(tmp_path / "m.json")
    for col, ch in enumerate("xy"):
        _ok(["reduce", run, "--cal", tmp_path / f"c{ch}.json", "--channel", ch, "--out",
             tmp_path / f"{ch}.csv"])
        t = np.genfromtxt(tmp_path / f"{ch}.csv", delimiter=",", names=True)
        err = t["error_arcsec"].reshape(len(gy), len(gx), 3)    # cross angle outer
        ok = np.isfinite(err)
        valid = 2 * ok.sum(axis=-1) > 3
        mean = np.where(valid, np.nansum(err, axis=-1) / np.maximum(ok.sum(axis=-1), 1),
                        np.nan)
        bias = np.asarray(model["axes"][ch]["bias_arcsec"], dtype=float)[0, 0, 0]
        assert bias.shape == (len(gy), len(gx)) and np.array_equal(np.isfinite(bias), valid)
        # a table against both angles, node by node the dataset's mean error there
        assert np.nanmax(np.abs(bias - mean)) < 0.1
        a, b = np.meshgrid(np.deg2rad(gx), np.deg2rad(gy))
        m = sm.measure(two_axis_direction(a.ravel(), b.ravel()), np.random.default_rng(0))
        agree = ok.all(axis=-1) | ~ok.any(axis=-1)
        assert np.array_equal(m.valid[:, col][agree.ravel()], ok[..., 0].ravel()[agree.ravel()])


@pytest.mark.parametrize(("args", "victim"), [
    # issue 22's data-loss cases: the output would be one of the command's own inputs
    (["error-model", "{tmp}/m.json", "--format", "42", "--out", "{tmp}/m.json"], "m.json"),
    (["error-model", "{tmp}/x.notes.txt", "--format", "42", "--out", "{tmp}/x.txt"],
     "x.notes.txt"),
    (["error-model", "{run}", "--cal", "{tmp}/c.notes.txt", "--format", "42",
      "--out", "{tmp}/c.txt"], "c.notes.txt"),
    (["error-model", "{run}", "--cal", "{tmp}/c.json", "--out", "{tmp}/c.json"], "c.json"),
])
def test_an_output_that_is_an_input_is_refused_and_the_input_kept(made, tmp_path, args,
                                                                   victim):
    shutil.copy(made / "model.json", tmp_path / "m.json")
    shutil.copy(made / "model.json", tmp_path / "x.notes.txt")
    for name in ("c.notes.txt", "c.json"):
        shutil.copy(made / "cal.json", tmp_path / name)
    before = (tmp_path / victim).read_bytes()
    result = runner.invoke(app, [a.format(run=made / "run", tmp=tmp_path) for a in args])
    assert result.exit_code == 2, result.output
    assert "--out" in result.output and len(result.output.strip().splitlines()) == 1
    assert (tmp_path / victim).read_bytes() == before


def _model(made, tmp_path, grid, *extra):
    out = tmp_path / f"m{grid}.json"
    result = runner.invoke(app, [str(a) for a in (
        "error-model", made / f"run{grid}", "--cal", made / "cal.json", "--test",
        made / f"held{grid}", "--out", out, *extra)])
    return result, out


@pytest.mark.parametrize("grid", ["14.4", "24"])
def test_between_the_nodes_the_model_holds_on_the_documented_and_a_coarser_grid(
        made, tmp_path, grid):
    """Held-out angles at the nodes' midpoints, another noise seed: the score the issue
    asks of a flown model, on strips that neither made the model nor chose its variant."""
    result, out = _model(made, tmp_path, grid)
    assert result.exit_code == 0, result.output
    v = json.loads(out.read_text())["validation"]
    assert v["source"] == "test" and v["passed"] and not v["forced"]
    assert v["node_spacing_deg"] * 3600 == pytest.approx(float(grid), rel=1e-6)
    x = v["axes"]["x"]
    assert abs(x["mean_z"]) <= 0.2 and 0.8 <= x["std_z"] <= 1.25
    assert x["beyond_3_sigma"] <= 0.01 and x["strips"] > 1500 * 14.4 / float(grid)
    assert x["bias_correlation"] > 0.9            # the bias the model gives is the sensor's
    assert "passed" in result.output and "std z" in result.output
    if grid == "24":
        # 0.42 pixel: a table alone aliases; the pixel-phase harmonics carry it
        assert "harmonics" in v["chosen"]
        table = next(r for r in v["variants"] if r["name"] == "linear table")
        assert table["shortfall"] > 1


def test_a_grid_that_aliases_is_refused_naming_its_spacing(made, tmp_path):
    """Nodes one pixel apart sample the S-curve at one phase: no variant holds."""
    result, out = _model(made, tmp_path, "57.6")
    assert result.exit_code == 2 and not out.exists()
    line = result.output.strip().splitlines()[-1]
    assert "57.6\" node spacing" in line and "1.00 pixel" in line and "--force" in line
    result, out = _model(made, tmp_path, "57.6", "--force")
    assert result.exit_code == 0, result.output
    v = json.loads(out.read_text())["validation"]
    assert not v["passed"] and v["forced"] and v["axes"]["x"]["std_z"] > 1.25
    assert "FAILED" in result.output


def test_without_held_out_strips_the_source_is_split(made, tmp_path):
    """No --test: every other node held out, the score of a model at twice the spacing
    (28.8" here, half a pixel: refused); a held-out sweep of the source's own noise seed
    or of another scene is refused."""
    result = runner.invoke(app, ["error-model", str(made / "run"), "--cal",
                                 str(made / "cal.json"), "--out", str(tmp_path / "m.json")])
    assert result.exit_code == 2
    assert "28.8\" node spacing" in result.output and "split" in result.output
    same = tmp_path / "same"
    shutil.copytree(made / "held14.4", same, ignore=shutil.ignore_patterns("exposed.zarr"))
    _ok(["expose", same, "--realizations", K, "--seed", 1])
    result = runner.invoke(app, ["error-model", str(made / "run"), "--cal",
                                 str(made / "cal.json"), "--test", str(same), "--out",
                                 str(tmp_path / "m.json")])
    assert result.exit_code == 2 and "noise seed 1" in result.output
    other, toml = tmp_path / "other", tmp_path / "another_sensor.toml"
    text = (Path(scenes.__file__).parent / "feng1987_mono.toml").read_text()
    toml.write_text(text.replace("sensor_seed = 1987", "sensor_seed = 5"))
    _ok(["render", toml, "--out", other, "--spp", "16", "--angles-deg", "-1.0:1.0:11"])
    _ok(["expose", other, "--realizations", 2, "--seed", 2])
    result = runner.invoke(app, ["error-model", str(made / "run"), "--cal",
                                 str(made / "cal.json"), "--test", str(other), "--out",
                                 str(tmp_path / "m.json")])
    assert result.exit_code == 2 and "detector.sensor_seed" in result.output
