"""`sunstrip optimize` on real local Dask clusters: the same trials on 1 and 2 workers, a
resumed study repeats no finished trial, a render-verified best design that loads, and
bad study files refused in one line."""

import csv
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from scenes.load import load_scene, scene_inputs
from sunstrip.cli import app
from sunstrip.optimize_job import run_optimize
from validation.optimize_select import pareto_ranks, promising

runner = CliRunner()
SETTINGS = """
[settings]
sweep_count = 41
sweep_spp = 4
fixed_spp = 4
s_curve_spp = 4
realizations = 10
segment_arcmin = 10.0
"""
STUDY = """
base = "feng1987_mono"
seed = 7
[parameters]
"ccd.pitch_um" = { low = 20.0, high = 34.0 }
"lens.focal_length_mm" = { low = 80.0, high = 120.0 }
"estimator.threshold_fraction" = { low = 0.05, high = 0.3 }
"estimator.name" = { choices = ["centroid", "windowed"] }
[[objectives]]
figure = "head_length_mm"
[[objectives]]
figure = "calibrated_max_error_arcsec"
[[constraints]]
figure = "fov_deg"
min = 2.2
[budget]
trials = 8
batch = 4
[promote]
count = 0
""" + SETTINGS


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _rows(out: Path) -> list[dict]:
    with open(out / "trials.csv", newline="") as f:
        return list(csv.DictReader(f))


PARAMS = ("trial", "state", "ccd.pitch_um", "lens.focal_length_mm",
          "estimator.threshold_fraction", "estimator.name",
          "analytic_calibrated_max_error_arcsec", "analytic_head_length_mm")


@pytest.fixture(scope="module")
def client():
    """The project's local cluster of one worker, shared by the tests (each cluster start
    costs seconds), as ``--scheduler``."""
    from sunstrip.trade_job import cluster_client

    with cluster_client(1, None) as c:
        yield c


@pytest.fixture(scope="module")
def cluster(client):
    return client.scheduler.address


def test_local_workers_run_without_the_nannys_malloc_trim_and_profiler(client):
    """The two Dask defaults that made a render in a worker 1.7-2x slower than in a plain
    process (docs/benchmarks.md)."""
    import os

    import dask

    def settings():
        return (os.environ.get("MALLOC_TRIM_THRESHOLD_"),
                dask.config.get("distributed.worker.profile.enabled"),
                os.environ.get("OMP_NUM_THREADS"))

    assert set(client.run(settings).values()) == {(None, False, "1")}


@pytest.fixture(scope="module")
def searched(tmp_path_factory, cluster):
    root = tmp_path_factory.mktemp("optimize")
    study = _write(root / "study.toml", STUDY)
    runs = {2: run_optimize(study, root / "w2", workers=2),
            1: run_optimize(study, root / "w1", scheduler=cluster)}
    return root, study, runs


def test_the_same_seed_gives_the_same_trials_on_one_and_two_workers(searched):
    root, _, runs = searched
    assert runs[2].workers == 2 and runs[1].workers == 1
    one, two = _rows(root / "w1"), _rows(root / "w2")
    assert len(one) == 8 and [r["trial"] for r in one] == [str(i) for i in range(8)]
    assert [[r[k] for k in PARAMS] for r in one] == [[r[k] for k in PARAMS] for r in two]
    assert len({r["ccd.pitch_um"] for r in one}) == 8  # the sampler drew 8 designs
    assert (root / "w1" / "trials.parquet").stat().st_size > 0
    assert "## Parameter importances" in (root / "w1" / "report.md").read_text()


def test_an_interrupted_study_resumes_without_repeating_a_trial(searched, cluster, tmp_path):
    root, study, _ = searched
    out = tmp_path / "cut"

    def stop_after_five(number: int, _state: str) -> None:
        if number == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_optimize(study, out, scheduler=cluster, on_trial=stop_after_five)
    again = run_optimize(study, out, scheduler=cluster)
    # trials 6 and 7 were asked but not told: computed now with the parameters they were
    # given; 0 to 5 were finished and are not computed again
    assert again.computed == (6, 7)
    rows = _rows(out)
    assert [r["trial"] for r in rows] == [str(i) for i in range(8)]
    assert [[r[k] for k in PARAMS] for r in rows] == \
        [[r[k] for k in PARAMS] for r in _rows(root / "w1")]
    more = _write(tmp_path / "more.toml", STUDY.replace("trials = 8", "trials = 10"))
    result = runner.invoke(app, ["optimize", str(more), "--out", str(out),  # a larger budget
                                 "--scheduler", cluster])
    assert result.exit_code == 0, result.output
    assert "10 trials (2 computed now" in result.output
    assert [r["trial"] for r in _rows(out)] == [str(i) for i in range(10)]


def test_a_promoted_trial_has_both_figures_and_the_best_design_loads(cluster, tmp_path):
    text = STUDY.replace("count = 0", "count = 1").replace("trials = 8", "trials = 4")
    study = _write(tmp_path / "one.toml", text.replace("min = 2.2", "min = 0.5"))
    run = run_optimize(study, tmp_path / "out", scheduler=cluster)
    assert len(run.render) == 1
    (number, _render), = run.render.items()
    row = next(r for r in _rows(tmp_path / "out") if r["trial"] == str(number))
    assert row["promoted"] == "True" and row["best"] == "True"
    for fid in ("analytic", "render"):
        assert float(row[f"{fid}_calibrated_max_error_arcsec"]) > 0
    # the render is its own computation, not the analytic figure copied
    assert row["analytic_s_curve_pp_arcsec"] != row["render_s_curve_pp_arcsec"]
    best = load_scene(tmp_path / "out" / "best_design.toml")
    trial = next(t for t in run.analytic if t.number == number)
    want = scene_inputs(run.plan.point(dict(trial.params), where="test").scene)
    got = scene_inputs(best)
    for key in ("name", "description"):
        want.pop(key), got.pop(key)
    assert got == want
    assert run.summary["best"]["trial"] == number


BAD = {
    "unknown key": ('"ccd.pitch_um" =', '"ccd.pitch_mm" =', "parameters.ccd.pitch_mm"),
    "empty bounds": ("low = 20.0, high = 34.0", "low = 34.0, high = 20.0",
                     "ccd.pitch_um"),
    "no choices": ('choices = ["centroid", "windowed"]', "choices = []", "estimator.name"),
    "unknown objective": ('figure = "head_length_mm"', 'figure = "head_mm"',
                          "objectives[0].figure"),
    "infeasible constraints": ("min = 2.2", "min = 2.2\nmax = 1.0", "constraints.0"),
    "contradictory constraints": ("min = 2.2", 'min = 2.2\n[[constraints]]\n'
                                  'figure = "fov_deg"\nmax = 2.0', "constraints[1]"),
    "a bound the scene refuses": ("low = 20.0, high = 34.0", "low = -1.0, high = 34.0",
                                  "parameters.ccd.pitch_um"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_study_is_one_line_naming_the_field(tmp_path, case):
    old, new, field = BAD[case]
    assert old in STUDY
    study = _write(tmp_path / "bad.toml", STUDY.replace(old, new, 1))
    result = runner.invoke(app, ["optimize", str(study), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and field in lines[0] and "Traceback" not in result.output
    assert not (tmp_path / "o").exists()


def test_another_search_in_the_same_directory_is_refused(searched, tmp_path):
    root, _, _ = searched
    other = _write(tmp_path / "other.toml", STUDY.replace("seed = 7", "seed = 8"))
    result = runner.invoke(app, ["optimize", str(other), "--out", str(root / "w1"),
                                 "--workers", "1"])
    assert result.exit_code == 2 and "another search" in result.output


def test_pareto_ranks_and_promotion_order():
    values = np.array([[1.0, 5.0], [2.0, 2.0], [3.0, 3.0], [5.0, 1.0], [4.0, 4.0]])
    assert pareto_ranks(values).tolist() == [0, 0, 1, 0, 2]
    violations = np.array([[0.0], [0.0], [0.5], [0.0], [0.1]])
    # feasible by rank then first objective; then the infeasible by violation
    assert promising(values, violations, 5).tolist() == [0, 1, 3, 4, 2]
    # trial 1 is a near-copy of trial 0: it waits for the other feasible one (3), and
    # still comes before the infeasible ones, however far from the rest they are
    positions = np.array([[0.0, 0.0], [0.01, 0.0], [0.9, 0.9], [0.5, 0.5], [1.0, 0.0]])
    assert promising(values, violations, 4, positions, spacing=0.1).tolist() == [0, 3, 1, 4]


def test_a_time_budget_stops_asking_and_a_rerun_goes_on(cluster, tmp_path):
    timed = _write(tmp_path / "timed.toml",
                   STUDY.replace("batch = 4", "batch = 4\ntimeout_s = 1e-9"))
    first = run_optimize(timed, tmp_path / "t", scheduler=cluster)
    assert first.computed == () and first.summary["trials"] == 0
    again = run_optimize(_write(tmp_path / "untimed.toml", STUDY), tmp_path / "t",
                         scheduler=cluster)  # the timeout is not part of the search
    assert again.computed == tuple(range(8))
