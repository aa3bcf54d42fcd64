"""`sunstrip calibrate` and `reduce`: a calibration JSON, a CSV of angles, one-line errors."""

import csv
import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from sunstrip.cli import app
from sunstrip.datasets.angles import read_parquet_metadata

runner = CliRunner()


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("red") / "run"
    ok = runner.invoke(app, ["render", "feng1987_mono", "--out", str(out), "--spp", "8",
                             "--angles-deg", "-1.0:1.0:241"])
    assert ok.exit_code == 0, ok.output
    return out


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_noise_free_calibration_makes_the_error_small(run, tmp_path):
    cal = tmp_path / "cal.json"
    result = runner.invoke(app, ["calibrate", str(run), "--out", str(cal)])
    assert result.exit_code == 0, result.output
    data = json.loads(cal.read_text())
    assert data["tables"]["whole"]["kind"] == "piecewise_linear"
    assert data["meta"]["source"] == "irradiance" and data["field"] == "whole"
    assert data["reduction"]["estimator"]["name"] == "centroid"

    out = tmp_path / "angles.csv"
    result = runner.invoke(app, ["reduce", str(run), "--cal", str(cal), "--out", str(out)])
    assert result.exit_code == 0, result.output
    rows = _rows(out)
    assert len(rows) == 241 and list(rows[0]) == ["frame", "realization", "stage_angle_deg",
                                                  "truth_arcsec", "measured_arcsec",
                                                  "error_arcsec", "position_px", "flag"]
    err = np.array([float(r["error_arcsec"]) for r in rows if r["flag"] == "0"])
    # noise-free: what remains is the one-pixel S-curve of the 10 % threshold (~0.02-0.04 px),
    # which 5-arcmin segments cannot follow, plus the render noise of 8 spp
    assert len(err) > 200 and np.abs(err).max() < 3.0
    truth = np.array([float(r["truth_arcsec"]) for r in rows])
    assert truth[0] == pytest.approx(-3600.0)
    table = np.genfromtxt(out, delimiter=",", names=True)
    assert table["error_arcsec"].shape == (241,)
    parquet = pq.read_table(out.with_suffix(".parquet"))
    assert parquet.column_names == list(rows[0]) and parquet.num_rows == 241
    np.testing.assert_allclose(parquet["truth_arcsec"].to_numpy(), truth, atol=5e-7)
    assert read_parquet_metadata(out.with_suffix(".parquet"))["source"] == "irradiance"

    lens = tmp_path / "lens.csv"
    assert runner.invoke(app, ["reduce", str(run), "--out", str(lens)]).exit_code == 0
    raw = np.array([float(r["error_arcsec"]) for r in _rows(lens) if r["flag"] == "0"])
    assert np.abs(raw).max() > np.abs(err).max()      # calibration helps


def test_exposed_data_and_other_estimators(run, tmp_path):
    assert runner.invoke(app, ["expose", str(run), "--realizations", "2"]).exit_code == 0
    for name in ("windowed", "template", "edge_midpoint"):
        cal = tmp_path / f"{name}.json"
        result = runner.invoke(app, ["calibrate", str(run), "--out", str(cal),
                                     "--estimator", name, "--kind", "spline"])
        assert result.exit_code == 0, result.output
        out = tmp_path / f"{name}.csv"
        result = runner.invoke(app, ["reduce", str(run), "--cal", str(cal), "--out", str(out)])
        assert result.exit_code == 0, result.output
        rows = _rows(out)
        assert len(rows) == 2 * 241 and {r["realization"] for r in rows} == {"0", "1"}
        err = np.array([float(r["error_arcsec"]) for r in rows if r["flag"] == "0"])
        assert np.sqrt(np.mean(err**2)) < (40.0 if name == "edge_midpoint" else 10.0)


def test_reduce_in_small_pieces_writes_the_same_file(run, tmp_path, monkeypatch):
    import sunstrip.datasets.view as view

    assert runner.invoke(app, ["expose", str(run), "--realizations", "3",
                               "--detector", str(_small_well(tmp_path))]).exit_code == 0
    whole = tmp_path / "whole.csv"
    assert runner.invoke(app, ["reduce", str(run), "--out", str(whole)]).exit_code == 0
    monkeypatch.setattr(view, "CHUNK_STRIPS", 7)  # one chunk a piece
    pieces = tmp_path / "pieces.csv"
    assert runner.invoke(app, ["reduce", str(run), "--out", str(pieces)]).exit_code == 0
    a, b = _rows(whole), _rows(pieces)
    assert [(r["frame"], r["realization"], r["flag"]) for r in a] == [
        (r["frame"], r["realization"], r["flag"]) for r in b]
    # float32 sums differ in the last bits with the batch's shape, nothing more
    pa, pb = (np.array([float(r["position_px"] or "nan") for r in rows]) for rows in (a, b))
    np.testing.assert_allclose(pb, pa, rtol=0, atol=1e-4)
    assert any(int(r["flag"]) & 4 for r in a)  # saturated strips came through the pieces


def _small_well(tmp_path):
    det = tmp_path / "det.toml"
    det.write_text("[detector]\nfull_well_e = 9000.0\n")  # the peak (~1e5 e-) saturates
    return det


@pytest.mark.parametrize(("args", "needle"), [
    (["calibrate", "{run}", "--out", "{tmp}/c.json", "--estimator", "magic"], "--estimator"),
    (["calibrate", "{run}", "--out", "{tmp}/c.json", "--kind", "cubic"], "--kind"),
    (["calibrate", "{run}", "--out", "{tmp}/c.json", "--threshold-fraction", "2"],
     "--threshold-fraction"),
    (["reduce", "{run}", "--out", "{tmp}/a.csv", "--cal", "{tmp}/none.json"], "none.json"),
    (["reduce", "{run}", "--out", "{tmp}/a.csv", "--cal", "{tmp}/bad.json"], "bad.json"),
    (["reduce", "{tmp}/nothing", "--out", "{tmp}/a.csv"], "manifest.json"),
])
def test_bad_input_is_one_line(run, tmp_path, args, needle):
    (tmp_path / "bad.json").write_text('{"format": "x"}')
    result = runner.invoke(app, [a.format(run=run, tmp=tmp_path) for a in args])
    assert result.exit_code == 2
    assert needle in result.output and len(result.output.strip().splitlines()) == 1


def test_two_axis_dataset_reduces_both_channels(tmp_path):
    out = tmp_path / "two"
    result = runner.invoke(app, ["render", "feng1987_2axis", "--out", str(out), "--spp", "16",
                                 "--angles-deg", "-0.9:0.9:37"])
    assert result.exit_code == 0, result.output
    assert runner.invoke(app, ["expose", str(out), "--realizations", "2"]).exit_code == 0
    from sunstrip import open_dataset

    with open_dataset(out) as ds:
        dn_x, dn_y = ds["dn"].values, ds["dn_y"].values
        assert ds["irradiance_y"].shape == (37 * 31, 150)
    assert dn_x.shape == dn_y.shape and not np.array_equal(dn_x, dn_y)
    result = runner.invoke(app, ["inspect", str(out), "--figures"])
    assert result.exit_code == 0, result.output
    assert "DN range (y)" in result.output and "flagged pixels (x)" in result.output
    for name in ("strips.png", "strips_y.png", "exposed.png", "exposed_y.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG", name
    for channel in ("x", "y"):
        cal = tmp_path / f"cal_{channel}.json"
        result = runner.invoke(app, ["calibrate", str(out), "--out", str(cal),
                                     "--channel", channel])
        assert result.exit_code == 0, result.output
        csv_path = tmp_path / f"angles_{channel}.csv"
        result = runner.invoke(app, ["reduce", str(out), "--cal", str(cal), "--out",
                                     str(csv_path), "--channel", channel])
        assert result.exit_code == 0, result.output
        rows = _rows(csv_path)
        angle_key = "stage_angle_deg" if channel == "x" else "cross_angle_deg"
        assert angle_key in rows[0] and len(rows) == 37 * 31 * 2
        err = np.array([float(r["error_arcsec"]) for r in rows if r["flag"] == "0"])
        assert np.sqrt(np.mean(err**2)) < 10.0
    wrong = runner.invoke(app, ["reduce", str(out), "--cal", str(tmp_path / "cal_x.json"),
                                "--out", str(tmp_path / "a.csv"), "--channel", "y"])
    assert wrong.exit_code == 2 and "--channel" in wrong.output
    single = runner.invoke(app, ["reduce", str(tmp_path / "two"), "--out",
                                 str(tmp_path / "b.csv"), "--channel", "z"])
    assert single.exit_code == 2 and "--channel" in single.output


def test_csv_lines_format_every_column_and_leave_nan_empty():
    from sunstrip.datasets.angles import csv_lines
    from sunstrip.reduce_job import COLUMNS

    deg = np.array([0.1, 0.1, -0.25, -0.25])
    truth = deg * 3600
    measured = np.array([360.0000004, np.nan, -900.5, -899.25])
    lines = csv_lines(dict(zip(COLUMNS, (
        np.array([0, 0, 1, 1]), np.array([0, 1, 0, 1]), deg, truth, measured,
        measured - truth, np.array([74.5, np.nan, 60.125, 60.0]), np.array([0, 1, 0, 2])),
        strict=True)))
    assert lines == ["0,0,0.1,360.000000,360.000000,0.000000,74.500000,0\n",
                     "0,1,0.1,360.000000,,,,1\n",
                     "1,0,-0.25,-900.000000,-900.500000,-0.500000,60.125000,0\n",
                     "1,1,-0.25,-900.000000,-899.250000,0.750000,60.000000,2\n"]


def test_calibrate_and_reduce_give_the_reports_numbers_on_the_same_data(tmp_path):
    """The CLI's reduction and the report's (validation.experiment) are one reduction."""
    from centroid.registry import EstimatorSpec
    from scenes.load import load_scene
    from sunstrip.datasets import Dataset
    from validation.experiment import paper_experiment, reference_from_frames

    def load(run):
        with Dataset.open(run) as ds:
            ex, n = ds.exposure(), ds.manifest.n_frames
            return (np.deg2rad(ds.manifest.stage_angle_deg), ex.read("dn", 0, n),
                    ex.read("flags", 0, n), ds.frames()["irradiance"])

    cal_run, test_run = tmp_path / "cal", tmp_path / "test"
    for out, angles, seed in ((cal_run, "-1.2:1.2:241", "0"), (test_run, "-1.19:1.19:239",
                                                                "1")):
        assert runner.invoke(app, ["render", "feng1987_mono", "--out", str(out), "--spp", "16",
                                   "--angles-deg", angles, "--seed", seed]).exit_code == 0
        assert runner.invoke(app, ["expose", str(out), "--realizations", "2", "--seed",
                                   seed]).exit_code == 0
    cal = tmp_path / "cal.json"
    result = runner.invoke(app, ["calibrate", str(cal_run), "--out", str(cal), "--estimator",
                                 "truncation_aware"])
    assert result.exit_code == 0, result.output
    csv_path = tmp_path / "angles.csv"
    result = runner.invoke(app, ["reduce", str(test_run), "--cal", str(cal), "--out",
                                 str(csv_path)])
    assert result.exit_code == 0, result.output
    cli_err = np.array([float(r["error_arcsec"] or "nan") for r in _rows(csv_path)])

    cal_angle, cal_dn, cal_flags, frames = load(cal_run)
    test_angle, test_dn, test_flags, _ = load(test_run)
    exp = paper_experiment(cal_dn, cal_flags, cal_angle, test_dn, test_flags, test_angle,
                           load_scene("feng1987_mono"), spec=EstimatorSpec(name="truncation_aware"),
                           reference=reference_from_frames(frames))
    report_err = exp.calibrated_arcsec.ravel()
    assert np.array_equal(np.isnan(cli_err), np.isnan(report_err))
    np.testing.assert_allclose(cli_err, report_err, rtol=0, atol=2e-6)   # the CSV's 6 digits
    assert f"{exp.max_error():.3f}\" max" in " ".join(result.output.split())
    assert exp.truncated.any() and np.isfinite(report_err[exp.truncated.ravel()]).all()


def test_a_full_disk_names_the_file_asked_for(tmp_path, monkeypatch):
    import errno
    import os

    run = tmp_path / "run"
    assert runner.invoke(app, ["render", "feng1987_mono", "--out", str(run), "--spp", "4",
                               "--angles-deg", "-1.0:1.0:121"]).exit_code == 0

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    cal = tmp_path / "cal.json"
    result = runner.invoke(app, ["calibrate", str(run), "--out", str(cal)])
    assert result.exit_code == 2 and len(result.output.strip().splitlines()) == 1
    text = " ".join(result.output.split())
    assert f"{cal}: No space left on device" in text and ".tmp" not in text
    assert not cal.exists() and not list(tmp_path.glob(".cal.json*"))
