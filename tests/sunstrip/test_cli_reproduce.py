"""`sunstrip reproduce --quick`: the report, its figures, summary.json, and the render cache."""

import json
from html import escape as html_escape

import pytest
from typer.testing import CliRunner

import sunstrip.reproduce_job as job
from sunstrip.cli import app

runner = CliRunner()

KEYS = {"pixel_angle_arcsec", "fov_deg", "n_positions", "pixels_covered", "normalized_area",
        "edge_max_error_arcsec", "centroid_sigma_arcsec", "predicted_delta_arcsec",
        "crlb_sigma_arcsec", "s_curve_pp_arcsec", "uncalibrated_max_error_arcsec",
        "calibrated_max_error_arcsec", "calibrated_3sigma_arcsec", "subdivision", "table"}
FIGURES = ("fig4_output_5arcmin.png", "fig5_output_60arcsec.png", "error_vs_angle.png",
           "s_curve.png", "sigma_vs_delta.png", "efficiency.png", "fixed_error.png",
           "invariance.png", "asymmetry.png")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro") / "report"
    result = runner.invoke(app, ["reproduce", "--quick", "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out


def test_summary_has_the_keys_and_the_table(report):
    s = json.loads((report / "summary.json").read_text())
    assert KEYS <= set(s)
    assert all(isinstance(s[k], int | float) for k in KEYS - {"table"})
    assert s["n_positions"] >= 900 and s["pixel_angle_arcsec"] == pytest.approx(57.75, abs=0.01)
    for row in s["table"]:
        assert set(row) == {"quantity", "paper", "simulated", "analytic", "tolerance", "pass"}
    rows = {r["quantity"]: r for r in s["table"]}
    a6 = rows["random sigma, delta = 1/100 read as 1 sigma (arcsec)"]
    assert a6["pass"] and abs(a6["simulated"] / a6["analytic"] - 1) <= 0.1
    edge = rows["edge method: max error after calibration (arcsec)"]
    assert 0.4 * 57.75 <= edge["simulated"] <= 0.75 * 57.75      # about +-0.5 px
    assert s["crlb_sigma_arcsec"] <= s["centroid_sigma_arcsec"]


def test_report_in_markdown_and_html_with_the_same_table(report):
    md = (report / "report.md").read_text()
    html = (report / "report.html").read_text()
    s = json.loads((report / "summary.json").read_text())
    for row in s["table"]:
        assert row["quantity"] in md and html_escape(row["quantity"]) in html
    for name in FIGURES:
        assert (report / name).read_bytes()[:4] == b"\x89PNG"
        assert name in md and name in html


def test_second_run_reads_the_renders_from_the_cache(report, monkeypatch):
    def no_render(*args, **kwargs):
        raise AssertionError("rendered again")

    monkeypatch.setattr(job, "run_render", no_render)
    result = runner.invoke(app, ["reproduce", "--quick", "--out", str(report)])
    assert result.exit_code == 0, result.output


def test_unknown_preset_is_one_line(tmp_path):
    result = runner.invoke(app, ["reproduce", "nonesuch", "--quick", "--out", str(tmp_path)])
    assert result.exit_code == 2 and "nonesuch" in result.output
    assert len(result.output.strip().splitlines()) == 1
