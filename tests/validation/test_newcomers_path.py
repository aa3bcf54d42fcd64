"""A newcomer's traps (issue 22): an older dataset, an uncalibrated reduce, the trade
table's noise models and base, the report's opening verdict, the help texts, runs/."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from typer.testing import CliRunner

from report.narrative import paper_tally, tally_text, verdict
from scenes.load import config_hash, load_scene, replace
from sunstrip.cli import app
from sunstrip.datasets import Dataset, DatasetError
from sunstrip.datasets.angles import read_parquet_metadata
from sunstrip.datasets.models import irradiance_channels
from sunstrip.render_job import render_manifest
from validation.summary import _row

ROOT = Path(__file__).resolve().parents[2]
runner = CliRunner()


def _run(path: Path, count: int = 121) -> Path:
    """A committed run directory of synthetic frames (a Gaussian band following the angle)."""
    scene = replace(load_scene("feng1987_mono"), {"sweep.count": count, "render.spp": 4})
    stage, cross = scene.sweep.grid_rad()
    n = scene.ccd.n_pixels
    centre = (n - 1) / 2 + scene.lens.focal_length_mm * np.tan(stage) / (
        scene.ccd.pitch_um * 1e-3)
    band = (20 * np.exp(-((np.arange(n)[None] - centre[:, None]) / 8.0) ** 2)).astype(
        np.float32)
    h = config_hash(scene)
    with Dataset.for_render(path, h, force=True) as ds:
        ds.commit_render({irradiance_channels(scene)[0]: band},
                         render_manifest(scene, h, stage, 0.5, cross))
    return path


# ----------------------------------------------------------------- an older dataset

@pytest.mark.parametrize("change", ["missing", "renamed"])
def test_a_dataset_of_an_older_version_says_render_it_again(tmp_path, change):
    run = _run(tmp_path / "run")
    manifest = json.loads((run / "manifest.json").read_text())
    detector = manifest["scene"]["detector"]
    value = detector.pop("prnu_fraction")
    if change == "renamed":
        detector["prnu_percent"] = 100 * value
    (run / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError) as err, Dataset.open(run):
        pass
    text = str(err.value)
    assert text.startswith(f"{run / 'manifest.json'}: made by an older sunstrip (")
    assert text.endswith("): render it again") and "prnu_" in text and "\n" not in text
    result = runner.invoke(app, ["inspect", str(run)])
    assert result.exit_code == 2 and "render it again" in result.output


def test_a_damaged_value_is_not_called_an_older_version(tmp_path):
    run = _run(tmp_path / "run")
    manifest = json.loads((run / "manifest.json").read_text())
    manifest["scene"]["ccd"]["pitch_um"] = -1.0
    (run / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError) as err, Dataset.open(run):
        pass
    assert "older" not in str(err.value) and "ccd.pitch_um" in str(err.value)


# ----------------------------------------------------------------- reduce without --cal

def test_reduce_without_a_calibration_says_its_angles_are_uncalibrated(tmp_path):
    run = _run(tmp_path / "run")
    out = tmp_path / "angles.csv"
    result = runner.invoke(app, ["reduce", str(run), "--out", str(out)])
    assert result.exit_code == 0, result.output
    notes = [line for line in result.stdout.splitlines() if line.startswith("note: ")]
    assert len(notes) == 1 and "uncalibrated" in notes[0] and "--cal" in notes[0]
    meta = read_parquet_metadata(out.with_suffix(".parquet"))
    assert meta["calibrated"] == "no" and "uncalibrated" in meta["note"]

    cal = tmp_path / "cal.json"
    assert runner.invoke(app, ["calibrate", str(run), "--out", str(cal)]).exit_code == 0
    result = runner.invoke(app, ["reduce", str(run), "--cal", str(cal), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "uncalibrated" not in result.output
    meta = read_parquet_metadata(out.with_suffix(".parquet"))
    assert meta["calibrated"] == "yes" and "note" not in meta


# ----------------------------------------------------------------- the trade report

def _trade_markdown(tmp_path: Path, study_text: str, figures: dict) -> str:
    from report.trade import build_report
    from sunstrip.trade_job import _rows, build_tasks
    from validation.trade import FIGURES
    from validation.trade_schema import plan_study

    study = tmp_path / "study.toml"
    study.write_text(study_text)
    plan = plan_study(study)
    tasks = build_tasks(plan, ("analytic",))
    records = {t.hash: {"figures": dict.fromkeys(FIGURES, 1.0) | figures} for t in tasks}
    rows = list(_rows(plan, tasks, records))
    markdown, _ = build_report(tmp_path, plan, rows, computed=len(rows), cached=0, failed=0,
                               wall_s=1.0)
    return markdown


def test_the_trade_table_names_each_noise_model(tmp_path):
    md = _trade_markdown(tmp_path, '[vary]\n"ccd.pitch_um" = [20.0, 27.0]\n',
                         {"physical_sigma_arcsec": 0.4})
    header = next(line for line in md.splitlines()
                  if line.startswith("| fidelity | role")).replace("\\_", "_")
    assert "centroid_sigma_arcsec (white noise)" in header
    assert "crlb_sigma_arcsec (white noise)" in header
    assert "physical_sigma_arcsec (physical noise)" in header
    flat = " ".join(md.replace("\\_", "_").split())
    assert "white-noise model" in flat and "`detector.paper_delta`" in flat
    assert "physical_sigma_arcsec" in flat and "results.csv" in flat
    # the shipped preset is the paper's design
    assert "the star is the paper's design (preset feng1987)" in flat


def test_a_white_noise_study_points_to_where_the_physical_sigma_would_be(tmp_path):
    md = _trade_markdown(tmp_path, '[fixed]\n"detector.noise_model" = "paper"\n'
                         '[vary]\n"detector.paper_delta" = [0.005, 0.01]\n',
                         {"physical_sigma_arcsec": float("nan")})
    header = next(line for line in md.splitlines()
                  if line.startswith("| fidelity | role")).replace("\\_", "_")
    assert "(white noise)" in header and "physical_sigma_arcsec" not in header
    assert "results.csv's `physical_sigma_arcsec`" in " ".join(md.replace("\\_", "_").split())


def test_the_caption_calls_only_the_preset_the_papers_design(tmp_path):
    (tmp_path / "mine.toml").write_text('base = "feng1987"\n[lens]\nfocal_length_mm = 80.0\n')
    md = _trade_markdown(tmp_path, 'base = "mine.toml"\n[vary]\n"ccd.pitch_um" = [20.0, 27.0]\n',
                         {})
    flat = " ".join(md.replace("\\_", "_").split())
    assert "paper's design" not in flat and "the star is the base scene (mine.toml)" in flat


# ----------------------------------------------------------------- the report's verdict

def _table() -> list[dict]:
    px = 57.75
    rows = [
        _row("pixel angle (arcsec)", "pixel_angle", px, key="pixel_angle_arcsec"),
        _row("normalised area A (uniform pixels)", "area", 0.72, key="normalized_area"),
        _row("random sigma, white noise delta = 1/100 as 1 sigma (arcsec; A6)", "delta",
             1.58, key="centroid_sigma_arcsec"),
        _row("random sigma, preset noise (arcsec)", "sigma", 0.38, fitted="chosen",
             key="physical_sigma_arcsec"),
        _row("max error after calibration, whole field (arcsec)", "max_error", 2.19,
             key="calibrated_max_error_arcsec"),
        _row("subdivision (pixel / max error)", "subdivision", px / 2.19, pixel_arcsec=px,
             key="subdivision_max_error"),
        _row("subdivision by the random 3 sigma", None, 49.5, key="subdivision_three_sigma"),
    ]
    return rows


def test_rows_better_than_the_paper_are_counted_apart_from_those_that_miss_it():
    t = paper_tally(_table())
    assert [r["key"] for r in t["within"]] == ["pixel_angle_arcsec"]
    assert [r["key"] for r in t["better"]] == ["centroid_sigma_arcsec"]   # 1.58" < 1.85"
    assert [r["key"] for r in t["missed"]] == ["normalized_area", "calibrated_max_error_arcsec",
                                                "subdivision_max_error"]
    assert [r["key"] for r in t["fitted"]] == ["physical_sigma_arcsec"]
    assert tally_text(_table()) == ("1 of 5 predicted rows within the paper's figures, 1 "
                                    "better than them, 3 miss them (1 more fitted to them)")
    # a larger subdivision than the paper's is better, not a miss
    better = _row("subdivision", "subdivision", 40.0, pixel_arcsec=57.75, key="subdivision")
    better["vs_paper"], better["paper_tolerance"] = False, "28.88-35"
    assert paper_tally([better])["better"] == [better]


def test_the_report_opens_with_its_one_sentence_verdict(monkeypatch):
    import report.narrative
    from report import reproduce
    from report.document import to_markdown
    from validation import summary
    from validation.unknowns_summary import annotate

    m = {"calibrated_max_error_arcsec": 2.19, "field_half_deg": 1.2,
         "estimator": "truncation_aware", "table": _table()}
    text = verdict(m)
    assert text.startswith("Verdict: the largest calibrated error over the whole +-1.2 deg "
                           "field (`truncation_aware`) is 2.19\" at the preset point, which "
                           "misses the paper's 2\" by 0.19\"")
    assert "1 better than them (random sigma, white noise delta = 1/100 as 1 sigma: 1.58\" " \
           "against the paper's 1.9\")" in text and text.count(". ") == 0
    m["unknowns"] = {"n_points": 64, "rows": {"max_error_arcsec": {
        "holds_fraction": 0.2, "median": 2.48, "p5": 1.77, "p95": 5.55}}}
    assert verdict(m).startswith("Verdict: the paper's < 2\" holds in 20 % (+-5 %) of what "
                                 "the paper leaves open (64 points; median 2.48\"")

    monkeypatch.setattr(report.narrative, "narrative", lambda r, m: [])
    annotate(m["table"], None)
    r = SimpleNamespace(timing=summary.Timing(1.0, 2, 0, 1.0, 1.0), plan_name="quick",
                        scene=SimpleNamespace(name="feng1987"), flight=None)
    blocks = reproduce._blocks(r, m)
    md = to_markdown(blocks)
    lines = [line for line in md.splitlines() if line.strip()]
    assert lines[0].startswith("# sunstrip reproduce: feng1987")
    # the verdict, before the table and every section
    assert lines[1].startswith("Verdict: the paper's < 2\" holds in 20 %")
    assert lines[1].endswith("3 miss them (1 more fitted to them).")
    assert lines.index(next(x for x in lines if x.startswith("| quantity |"))) > 1


# ----------------------------------------------------------------- help texts, runs/

def test_render_help_names_the_presets_and_the_defaults():
    from scenes.load import presets

    result = runner.invoke(app, ["render", "--help"], terminal_width=200)
    text = " ".join(result.output.split())
    assert result.exit_code == 0 and all(name in text for name in presets())
    scene = load_scene("feng1987")
    sw = scene.sweep
    assert f"render.spp (feng1987: {scene.render.spp})" in text
    assert f"(feng1987: {sw.start_deg:g}:{sw.stop_deg:g}:{sw.count})" in text
    assert f"render.seed (feng1987: {scene.render.seed})" in text
    assert 'base = "feng1987"' in text


def test_reproduce_quick_says_what_it_does_and_promises_no_time():
    result = runner.invoke(app, ["reproduce", "--help"], terminal_width=200)
    text = " ".join(result.output.split())
    assert result.exit_code == 0 and "90 s" not in text
    assert "301-angle sweeps" in text and "8 sensors" in text


def test_runs_is_ignored_and_the_readme_opens_with_its_title():
    assert {"/runs/", "runs/"} & set((ROOT / ".gitignore").read_text().splitlines())
    readme = (ROOT / "README.md").read_text()
    assert readme.startswith("# sunstrip\n") and "```" not in readme.split("\n", 1)[0]
    first = readme.split("\n## ", 1)[0]
    assert "make demo" in first and "make test" in first
