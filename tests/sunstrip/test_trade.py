"""`sunstrip trade` on a real local Dask cluster: same results on 1 and 2 workers, resume,
and bad study files refused before any work."""

import csv
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from sunstrip.cli import app
from sunstrip.trade_job import POINTS, run_trade

runner = CliRunner()
TINY = """
base = "feng1987_mono"
[settings]
sweep_count = 41
sweep_spp = 4
fixed_spp = 16
s_curve_spp = 16
realizations = 20
"""
ANALYTIC = TINY + """
[vary]
"ccd.pitch_um" = [20.0, 27.0]
"estimator.threshold_fraction" = [0.1, 0.2]
"""
RENDERED = TINY.replace("[settings]", 'combine = "zip"\n[settings]') + """
[vary]
"lens.focal_length_mm" = [90.0, 96.43]
"estimator.name" = ["centroid", "windowed"]
"""


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _rows(out: Path) -> list[dict]:
    with open(out / "results.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def studies(tmp_path_factory):
    root = tmp_path_factory.mktemp("trade")
    a = _write(root / "analytic.toml", ANALYTIC)
    r = _write(root / "rendered.toml", RENDERED)
    runs = {}
    for workers in (2, 1):
        runs["analytic", workers] = run_trade(a, root / f"a{workers}", workers=workers)
        runs["render", workers] = run_trade(r, root / f"r{workers}", fidelities=("render",),
                                            workers=workers)
    return root, a, runs


def test_two_workers_and_one_give_identical_results(studies):
    root, _, runs = studies
    # the analytic grid holds the base design (27 um, 10 %); the rendered one does not
    for fid, prefix, n, tasks in (("analytic", "a", 4, 4), ("render", "r", 2, 3)):
        assert runs[fid, 2].workers == 2 and runs[fid, 1].workers == 1
        assert len(runs[fid, 2].computed) == len(runs[fid, 1].computed) == tasks
        two, one = root / f"{prefix}2", root / f"{prefix}1"
        assert (two / "results.csv").read_bytes() == (one / "results.csv").read_bytes()
        assert sorted(p.name for p in (two / POINTS).iterdir()) \
            == sorted(p.name for p in (one / POINTS).iterdir())
        rows = _rows(two)
        assert len(rows) == tasks and {r["fidelity"] for r in rows} == {fid}
        assert sum(r["role"] != "base design" for r in rows) == n
        for row in rows:
            assert row["error"] == ""
            for key in ("centroid_sigma_arcsec", "calibrated_max_error_arcsec", "fov_deg",
                        "subdivision", "s_curve_pp_arcsec", "crlb_sigma_arcsec"):
                assert math.isfinite(float(row[key])) and float(row[key]) > 0


def test_outputs_report_plots_and_the_study_copy(studies, travels, tmp_path):
    root, a, _ = studies
    out = root / "a2"
    assert (out / "analytic.toml").read_text() == a.read_text()
    assert (out / "results.parquet").read_bytes()[:4] == b"PAR1"
    md = (out / "report.md").read_text()
    for name in ("pareto.png", "vs_ccd_pitch_um.png", "vs_estimator_threshold_fraction.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG" and name in md
    assert len(travels(out / "report.html", tmp_path / "elsewhere").images) == 3
    rows = _rows(out)
    assert {r["role"] for r in rows} == {"grid", "grid, base design"}
    import pyarrow.parquet as pq

    table = pq.read_table(out / "results.parquet")
    assert table.num_rows == 4 and "calibrated_max_error_arcsec" in table.column_names
    import cf_units  # CF: every numeric column's units parse, the global attributes there

    meta = table.schema.metadata
    assert meta[b"Conventions"] == b"CF-1.10" and b"sunstrip" in meta[b"source"]
    numeric = [f for f in table.schema if f.type.num_fields == 0 and f.metadata
               and b"units" in f.metadata]
    assert {f.name for f in numeric} >= {"fov_deg", "calibrated_max_error_arcsec"}
    for f in numeric:
        cf_units.Unit(f.metadata[b"units"].decode())
    assert table.schema.field("fov_deg").metadata[b"units"] == b"degree"
    assert table.schema.field("ccd.pitch_um").metadata[b"units"] == b"um"


def test_rendered_figures_are_close_to_the_analytic_ones_and_compared(studies):
    root, _, _ = studies
    rendered = {r["lens.focal_length_mm"]: r for r in _rows(root / "r1")}
    both = root / "r1"
    run = run_trade(both / "rendered.toml", both, fidelities=("analytic",), workers=1)
    assert len(run.computed) == 3  # only the new fidelity's points
    analytic = {r["lens.focal_length_mm"]: r for r in _rows(both)}
    for f, row in rendered.items():
        assert float(row["pixels_covered"]) == pytest.approx(
            float(analytic[f]["pixels_covered"]), abs=2)
    assert "Analytic against render" in (both / "report.md").read_text()
    assert "3 points have both fidelities" in (both / "report.md").read_text()


def test_an_interrupted_study_resumes_without_recomputing(studies, tmp_path):
    root, a, _ = studies
    out = tmp_path / "resume"
    done = []

    def stop_after_two(h, ok):
        done.append(h)
        if len(done) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_trade(a, out, workers=2, on_done=stop_after_two)
    cached = {p.stem for p in (out / POINTS).glob("*.json")}
    assert cached == set(done)
    assert not (out / "results.csv").exists()
    run = run_trade(a, out, workers=2)
    assert set(run.cached) == cached and len(run.computed) == 2
    assert not set(run.computed) & cached
    assert (out / "results.csv").read_bytes() == (root / "a2" / "results.csv").read_bytes()
    victim = sorted(cached)[0]
    (out / POINTS / f"{victim}.json").unlink()
    again = run_trade(a, out, workers=1)
    assert again.computed == (victim,)


@pytest.mark.parametrize(("body", "needle"), [
    ('[vary]\n"ccd.pitch_mm" = [27.0]', "unknown key"),
    ('[vary]\n"detector.prnu_fraction" = [0.1, 0.7]', "prnu_fraction"),
    ('[vary]\n"ccd.pitch_um" = []', "empty"),
    ('combine = "zip"\n[vary]\n"ccd.pitch_um" = [20.0, 27.0]\n"ccd.n_pixels" = [150]',
     "equal length"),
])
def test_bad_studies_are_refused_with_one_line_and_nothing_written(tmp_path, body, needle):
    study = _write(tmp_path / "bad.toml", body)
    out = tmp_path / "out"
    result = runner.invoke(app, ["trade", str(study), "--out", str(out)])
    assert result.exit_code == 2
    text = result.output.strip()
    assert needle in text and "Traceback" not in text and len(text.splitlines()) == 1
    assert not out.exists()


def test_bad_options_are_refused(tmp_path):
    study = _write(tmp_path / "ok.toml", ANALYTIC)
    for args, needle in ((["--fidelity", "exact"], "--fidelity"), (["--workers", "0"],
                                                                   "--workers"),
                         (["--scheduler", "localhost:1"], "--scheduler")):
        result = runner.invoke(app, ["trade", str(study), "--out", str(tmp_path / "o"), *args])
        assert result.exit_code == 2 and needle in result.output
        assert len(result.output.strip().splitlines()) == 1


def test_the_same_study_on_an_existing_cluster(studies, tmp_path):
    import logging

    from distributed import LocalCluster

    root, a, _ = studies
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=logging.CRITICAL) as cluster:
        result = runner.invoke(app, ["trade", str(a), "--out", str(tmp_path / "s"),
                                     "--scheduler", cluster.scheduler_address])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "s" / "results.csv").read_bytes() \
        == (root / "a2" / "results.csv").read_bytes()


def test_the_shipped_noise_study_runs_without_a_failed_point(tmp_path):
    study = Path(__file__).resolve().parents[2] / "scenes" / "trades" / "noise_threshold.toml"
    result = runner.invoke(app, ["trade", str(study), "--out", str(tmp_path / "n")])
    assert result.exit_code == 0, result.output
    assert "0 failed" in " ".join(result.output.split())
    rows = _rows(tmp_path / "n")
    assert not any(r["error"] for r in rows)
    zero = [r for r in rows if r["note"]]
    # a quantised estimator whose answer never moved: an infinite subdivision, said so
    assert zero and all(r["subdivision"] == "inf" and "3 sigma is 0" in r["note"] for r in zero)
    report = (tmp_path / "n" / "report.md").read_text()
    assert "Points that failed or have undefined figures" in report


def test_an_undefined_point_says_why_and_a_failed_one_its_exception(tmp_path, monkeypatch):
    import sunstrip.trade_job as job

    study = _write(tmp_path / "sat.toml", TINY + '[vary]\n"detector.full_well_e" = [500.0]\n')
    run = run_trade(study, tmp_path / "s", workers=1)
    row = next(r for r in run.rows if r["role"] == "grid")
    assert math.isnan(row["calibrated_max_error_arcsec"]) and "saturated" in row["note"]

    def broken(payload):
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(job, "compute_point", broken)
    other = _write(tmp_path / "other.toml", ANALYTIC)
    run = run_trade(other, tmp_path / "f", workers=1)
    assert run.failed and all(r["error"].startswith("ZeroDivisionError: float division")
                              for r in run.rows)
    assert "ZeroDivisionError" in (tmp_path / "f" / "report.md").read_text()


def test_a_study_of_more_than_ten_thousand_points_needs_yes(tmp_path):
    values = ", ".join(str(20.0 + k / 1000) for k in range(10001))
    study = _write(tmp_path / "big.toml", TINY + f'[vary]\n"ccd.pitch_um" = [{values}]\n')
    result = runner.invoke(app, ["trade", str(study), "--out", str(tmp_path / "b")])
    assert result.exit_code == 2 and "--yes" in result.output
    assert len(result.output.strip().splitlines()) == 1 and not (tmp_path / "b").exists()
