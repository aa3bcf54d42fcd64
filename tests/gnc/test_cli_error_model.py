"""`sunstrip error-model` on an exposed dataset: the model reproduces its own dataset.

The dataset sweeps past the field (-1.6..1.6 deg): whole images, truncated images and
no Sun. The figures the model must reproduce are computed here from ``sunstrip reduce``'s
angles.csv with the same calibration, a code path independent of the model's.
"""

import json
import shutil

import jsonschema
import numpy as np
import pytest
from typer.testing import CliRunner

from centroid.angles import two_axis_direction
from scenes.units import ARCSEC
from sunstrip.cli import app
from sunstrip.gnc import SunSensorModel
from sunstrip.gnc.model import SCHEMA_PATH, json_schema, schema_text

runner = CliRunner()
K = 4


def _ok(args):
    result = runner.invoke(app, [str(a) for a in args])
    assert result.exit_code == 0, result.output
    return result


def _table(csv_path, n):
    t = np.genfromtxt(csv_path, delimiter=",", names=True)
    return (t["error_arcsec"].reshape(n, K), t["flag"].astype(np.uint8).reshape(n, K),
            t["stage_angle_deg"].reshape(n, K)[:, 0])


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    d = tmp_path_factory.mktemp("gnc")
    run = d / "run"
    _ok(["render", "feng1987_mono", "--out", run, "--spp", "16", "--angles-deg", "-1.6:1.6:321"])
    _ok(["expose", run, "--realizations", K, "--seed", "1"])
    _ok(["calibrate", run, "--out", d / "cal.json", "--estimator", "truncation_aware"])
    _ok(["error-model", run, "--cal", d / "cal.json", "--out", d / "model.json"])
    _ok(["reduce", run, "--cal", d / "cal.json", "--out", d / "angles.csv"])
    return d


def test_bias_at_the_nodes_is_the_mean_calibrated_error(made):
    model = json.loads((made / "model.json").read_text())
    err, _, angle = _table(made / "angles.csv", 321)
    np.testing.assert_allclose(model["grid"]["angle_x_deg"], angle, atol=1e-9)
    ok = np.isfinite(err)
    valid = 2 * ok.sum(axis=1) > K
    mean = np.where(valid, np.nansum(err, axis=1) / np.maximum(ok.sum(axis=1), 1), np.nan)
    bias = np.asarray(model["axes"]["x"]["bias_arcsec"], dtype=float)[0, 0]
    assert np.array_equal(np.isfinite(bias), valid)
    worst = np.nanmax(np.abs(bias - mean))
    assert worst < 0.1, worst           # measured: ~1e-6" (the CSV's rounding)
    assert valid.sum() > 250 and (~valid).sum() > 20   # no Sun beyond +-1.46 deg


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
    err, _, angle = _table(made / "angles.csv", 321)
    valid = np.isfinite(np.asarray(axis["bias_arcsec"], dtype=float)[0, 0])
    edges = np.asarray(axis["sigma"]["edges_deg"])
    sigma = np.asarray(axis["sigma"]["sigma_arcsec"], dtype=float)[0]
    b = np.clip(np.searchsorted(edges, angle, side="right") - 1, 0, len(sigma) - 1)
    for i in np.flatnonzero(np.isfinite(sigma)):
        got = _pooled(err, valid & (b == i))
        assert abs(sigma[i] / got - 1) < 0.10, (i, sigma[i], got)   # measured: < 1e-5
    # and against realizations the model never saw: another noise seed, same frames
    other = tmp_path / "other"
    shutil.copytree(made / "run", other, ignore=shutil.ignore_patterns("exposed.zarr"))
    _ok(["expose", other, "--realizations", K, "--seed", "2"])
    _ok(["reduce", other, "--cal", made / "cal.json", "--out", tmp_path / "a.csv"])
    err2 = _table(tmp_path / "a.csv", 321)[0]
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
    err, flags, angle = _table(made / "angles.csv", 321)
    a = np.deg2rad(angle)
    m = sm.measure(two_axis_direction(a, np.zeros_like(a)), np.random.default_rng(0))
    finite = np.isfinite(err)
    agree = finite.all(axis=1) | ~finite.any(axis=1)       # every realization alike
    same_flags = (flags == flags[:, :1]).all(axis=1)
    rows = agree & same_flags
    assert rows.sum() > 300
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
                  "--out", out, "--mounting-deg", "70,0,0", "--mounting-seq", "231"])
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
         "--out", tmp_path / "m.json"])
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
        bias = np.asarray(model["axes"][ch]["bias_arcsec"], dtype=float)[0]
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
