"""`sunstrip reproduce --quick`: the report, its figures, summary.json, and the render cache."""

import json
import re
from html import unescape

import pytest
from typer.testing import CliRunner

import sunstrip.reproduce_plan as job_plan
from sunstrip.cli import app

runner = CliRunner()

KEYS = {"pixel_angle_arcsec", "fov_deg", "n_positions", "pixels_covered", "normalized_area",
        "edge_max_error_arcsec", "centroid_sigma_arcsec", "predicted_delta_arcsec",
        "crlb_sigma_arcsec", "s_curve_pp_arcsec", "uncalibrated_max_error_arcsec",
        "calibrated_max_error_arcsec", "calibrated_3sigma_arcsec", "subdivision",
        "subdivision_max_error", "subdivision_three_sigma", "calibrated_p99_error_arcsec",
        "calibrated_rms_error_arcsec", "systematic_rms_arcsec",
        "field_half_deg", "noise_free_max_error_arcsec", "calibrated_max_error_untruncated_arcsec"}
NESTED = {"sensor_monte_carlo": {"sensors", "max_error_p50_arcsec", "max_error_p95_arcsec",
                                 "three_sigma_p50_arcsec"},
          "best_estimator": {"name", "sigma_arcsec", "crlb_arcsec", "efficiency"},
          "readings": {"delta", "prnu", "full_well_e"},
          "transfer": {"lab_source", "max_error_arcsec", "self_max_error_arcsec"},
          "thermal": {"temperatures_c", "max_error_arcsec", "compensated_max_error_arcsec"},
          "tolerance_monte_carlo": {"instruments", "max_error_p50_arcsec",
                                    "max_error_p95_arcsec", "dominant"},
          "unknowns": {"points", "parameters", "rows", "shares", "conditional"}}
FIGURES = ("fig4_output_5arcmin.png", "fig5_output_60arcsec.png", "error_vs_angle.png",
           "error_by_estimator.png", "sensor_monte_carlo.png", "s_curve.png",
           "sigma_vs_delta.png", "efficiency.png", "fixed_error.png", "invariance.png",
           "asymmetry.png", "thermal_sweep.png", "tolerance_monte_carlo.png",
           "unknowns_threshold.png", "unknowns_shares.png")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro") / "report"
    result = runner.invoke(app, ["reproduce", "feng1987_mono", "--quick", "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out


def test_summary_has_the_keys_and_the_table(report):
    s = json.loads((report / "summary.json").read_text())
    assert KEYS <= set(s)
    assert all(isinstance(s[k], int | float) for k in KEYS)
    for key, inner in NESTED.items():
        assert inner <= set(s[key]), key
    assert s["n_positions"] >= 900 and s["pixel_angle_arcsec"] == pytest.approx(57.75, abs=0.01)
    assert s["field_half_deg"] == pytest.approx(1.2, abs=0.01)        # the whole field
    assert s["sensor_monte_carlo"]["sensors"] >= 8
    assert s["readings"] == s["readings"] | {"delta": "three_sigma", "prnu": "max_deviation"}
    assert s["readings"]["peak_snr"] == pytest.approx(300, rel=0.02)
    for row in s["table"]:
        assert set(row) == {"quantity", "key", "paper", "simulated", "paper_tolerance",
                            "vs_paper", "fitted", "analytic", "analytic_tolerance",
                            "vs_analytic", "unknowns"}
        # "fitted" only where an input was chosen from the paper's figure, and only inside
        assert row["vs_paper"] in (True, False, None) if row["fitted"] is None \
            else row["vs_paper"] in ("fitted", False)
    rows = {r["quantity"]: r for r in s["table"]}
    # the paper's subdivision: the pixel over the largest corrected error
    px, worst = s["pixel_angle_arcsec"], s["calibrated_max_error_arcsec"]
    assert s["subdivision_max_error"] == pytest.approx(px / worst, rel=1e-12)
    assert s["subdivision"] == s["subdivision_max_error"]
    assert s["subdivision_three_sigma"] == pytest.approx(px / s["calibrated_3sigma_arcsec"])
    sub = next(r for r in s["table"] if r["quantity"].startswith("subdivision (pixel / max"))
    assert sub["simulated"] == s["subdivision_max_error"] and sub["paper"] == "30"
    whole = next(r for r in s["table"] if r["quantity"].startswith("max error after "
                                                                   "calibration, whole field +-"))
    assert sub["vs_paper"] == whole["vs_paper"]          # one rule: p / max against p / 2"
    # beside the max: a high percentile and the systematic residual
    assert 0 < s["calibrated_p99_error_arcsec"] <= worst
    assert 0 < s["systematic_rms_arcsec"] <= s["calibrated_rms_error_arcsec"] <= worst
    # the random rows' noise level was chosen from the paper's figure: fitted, not "yes"
    sigma = rows["random sigma, preset noise (arcsec; first-order propagation)"]
    three = rows["3 sigma (random) after calibration, whole field (arcsec)"]
    assert sigma["fitted"] and three["fitted"] and sigma["vs_paper"] is not True
    lo, hi = (float(x) for x in sigma["paper_tolerance"].split("-"))
    assert three["paper_tolerance"] == f"{3 * lo:.4g}-{3 * hi:.4g}"
    assert (lo <= sigma["simulated"] <= hi) == (sigma["vs_paper"] == "fitted")
    a6 = rows["random sigma, white noise delta = 1/100 as 1 sigma (arcsec; A6)"]
    assert a6["vs_analytic"] and abs(a6["simulated"] / a6["analytic"] - 1) <= 0.1
    edge = rows["edge method: max error after calibration (arcsec)"]
    assert 0.4 * 57.75 <= edge["simulated"] <= 0.75 * 57.75      # about +-0.5 px
    assert s["crlb_sigma_arcsec"] <= s["centroid_sigma_arcsec"]
    # the near-bound estimator (the target; the statistics: 500 realizations x 5)
    assert s["best_estimator"]["efficiency"] >= 0.9
    # truncation-aware estimation beats the paper's centroid over the whole field
    assert s["calibrated_max_error_arcsec"] < s["paper_algorithm"]["calibrated_max_error_arcsec"]


def test_lab_to_flight_in_the_summary(report):
    s = json.loads((report / "summary.json").read_text())
    t, th = s["transfer"], s["thermal"]
    assert t["lab_source"]["kind"] == "collimator" and t["lab_source"]["medium"] == "air"
    assert 0 < t["self_max_error_arcsec"] <= t["max_error_arcsec"]
    assert len(t["by_test_arcsec"]) == 3          # 1 AU, perihelion, aphelion
    assert th["temperatures_c"] == [-20.0, 0.0, 20.0, 40.0, 60.0]
    assert len(th["max_error_arcsec"]) == len(th["compensated_max_error_arcsec"]) == 5
    build = th["temperatures_c"].index(20.0)
    # at the build temperature the compensated table is the build's own table
    assert th["compensated_max_error_arcsec"][build] == th["max_error_arcsec"][build]
    # +-40 K from the build the housing's 0.9e-3 of scale costs arcsec; compensation helps
    for k in (0, 4):
        assert th["compensated_max_error_arcsec"][k] < th["max_error_arcsec"][k]
    mc = s["tolerance_monte_carlo"]
    assert mc["instruments"] >= 20
    assert 0 < mc["max_error_p50_arcsec"] <= mc["max_error_p95_arcsec"]
    assert mc["dominant"] in {"sensor", "lens_decentre_um", "lens_tilt_deg", "ccd_tilt_deg",
                              "ccd_rotation_deg", "defocus_um"}


def test_report_in_markdown_and_html_with_the_same_table(report, travels, tmp_path):
    md = (report / "report.md").read_text()
    html = (report / "report.html").read_text()
    s = json.loads((report / "summary.json").read_text())
    for row in s["table"]:
        assert row["quantity"] in md and row["quantity"] in unescape(html)
    if any(row["vs_paper"] == "fitted" for row in s["table"]):
        assert "| fitted |" in md and "Marked fitted: random sigma, preset noise" in md
    for name in FIGURES:
        assert (report / name).read_bytes()[:4] == b"\x89PNG"
        assert name in md
    # report.md links the PNG files; report.html, copied alone, embeds every one
    linked = re.findall(r"^!\[[^\]\n]+\]\(([\w.-]+\.png)\)$", md, re.MULTILINE)
    assert set(FIGURES) <= set(linked)
    page = travels(report / "report.html", tmp_path / "elsewhere")
    assert len(page.images) == len(linked)


def test_second_run_reads_the_renders_from_the_cache(report, monkeypatch):
    import render.tracer
    import sunstrip.reproduce_plan as plan

    def no_render(*args, **kwargs):
        raise AssertionError("rendered again")

    def no_tracer(self, *args, **kwargs):
        raise AssertionError("a tracer was built on a warm cache")

    monkeypatch.setattr(plan, "run_render", no_render)
    monkeypatch.setattr(render.tracer.StripTracer, "__init__", no_tracer)
    result = runner.invoke(app, ["reproduce", "feng1987_mono", "--quick", "--out", str(report)])
    assert result.exit_code == 0, result.output
    title = (report / "report.md").read_text().splitlines()[0]
    first = json.loads((report / "summary.json").read_text())
    # the title gives the compute time of the numbers (the renders' own time included)
    assert first["timing"]["cached"] == first["timing"]["renders"]
    assert f"{first['wall_time_s']:.0f} s" in title


def test_the_plan_renders_every_request_once_and_counts_the_progress(tmp_path):
    from scenes.load import config_hash, load_scene

    scene = load_scene("feng1987")
    requests = plan_requests = job_plan.render_requests(scene, job_plan.QUICK)
    labels = [r.label for r in requests]
    assert len(set(labels)) == len(labels) and labels[0] == "calibration"
    assert sum(label.startswith("misalign-") for label in labels) == 11
    hashes = [config_hash(r.scene(scene, job_plan.QUICK)) for r in plan_requests]
    assert len(set(hashes)) == len(hashes)            # no render done twice


def test_unknown_preset_is_one_line(tmp_path):
    result = runner.invoke(app, ["reproduce", "nonesuch", "--quick", "--out", str(tmp_path)])
    assert result.exit_code == 2 and "nonesuch" in result.output
    assert len(result.output.strip().splitlines()) == 1


def test_a_log_gets_a_line_per_step_and_a_heartbeat():
    """Issue 22: `make demo > log` showed nothing for 35 minutes; not on a terminal, the
    progress is plain lines, one per step and one at least every heartbeat."""
    import io
    import time as _time

    from rich.console import Console

    from sunstrip.plain_progress import PlainProgress

    buf = io.StringIO()
    log = Console(file=buf, force_terminal=False, width=200)
    with PlainProgress(log, heartbeat_s=0.05) as bar:
        task = bar.add_task("reproduce", total=None)
        bar.update(task, description="render: calibration", completed=1, total=4)
        _time.sleep(0.2)                               # a long step: heartbeats
        bar.update(task, description="render: test", completed=2, total=4)
    lines = buf.getvalue().splitlines()
    assert any("1/4 render: calibration" in line for line in lines)
    assert any("2/4 render: test" in line for line in lines)
    assert sum("render: calibration" in line for line in lines) >= 3   # + heartbeats
