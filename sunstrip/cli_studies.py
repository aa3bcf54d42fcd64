"""The commands that run studies: reproduce, trade, optimize and mission."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sunstrip.cli_shell import (
    UsageError,
    app,
    check_workers,
    console,
    guarded,
    out_console,
    progress_bar,
)
from sunstrip.plain_progress import PlainProgress

#: A trade study larger than this needs --yes.
LARGE_STUDY = 10_000


@app.command()
@guarded
def reproduce(
    preset: Annotated[str, typer.Argument(help="scene preset or TOML file")] = "feng1987",
    out: Annotated[Path, typer.Option("--out", help="report directory")] = Path(
        "out/reproduce"),
    quick: Annotated[bool, typer.Option(help="the tests' smaller run: 301-angle sweeps, "
                                        "fewer samples and realizations, 8 sensors, 20 "
                                        "instruments, 16 points of the paper's unknowns, "
                                        "181-angle lab-to-flight sweeps and no band "
                                        "transfer; its numbers are noisier than the full "
                                        "run's")]
    = False,
    workers: Annotated[int, typer.Option(
        help="tolerance Monte Carlo: 1 runs it in this process; more: local Dask workers")]
    = 1,
    scheduler: Annotated[str | None, typer.Option(
        help="tolerance Monte Carlo on this Dask scheduler (tcp://HOST:PORT)")] = None,
):
    """The paper's experiment and the validation cases: OUT/report.md, .html, summary.json."""
    from scenes.load import load_scene
    from sunstrip.datasets import guard_output_dir
    from sunstrip.reproduce_job import run_reproduce

    check_workers(workers, scheduler)
    load_scene(preset)  # a bad preset fails here, before the progress bar
    guard_output_dir(out, "reproduce")
    # a log (not a terminal) gets a line per step and one at least every 30 s
    with progress_bar() if console.is_terminal else PlainProgress(console) as bar:
        task = bar.add_task("reproduce", total=None)

        def progress(message: str, done: int, total: int) -> None:
            bar.update(task, description=message, completed=done, total=total)

        summary = run_reproduce(preset, out, quick=quick, workers=workers,
                                scheduler=scheduler, progress=progress)
        bar.update(task, description="reproduce: done")
    from report.narrative import tally_text

    # within, better than or missing the paper's figures; "fitted": chosen from them
    tally = tally_text(summary["table"])
    space = summary.get("unknowns")
    verdict = "" if not space else (
        f"over the paper's unknowns ({space['n_points']} points) its < 2\" holds in "
        f"{100 * space['rows']['max_error_arcsec']['holds_fraction']:.0f} %, median max "
        f"error {space['rows']['max_error_arcsec']['median']:.2f}\"; the preset point: ")
    console.print(f"wrote {out / 'report.md'}, report.html, summary.json: {tally}; "
                  f"{verdict}calibrated max error "
                  f"{summary['calibrated_max_error_arcsec']:.2f}\" over the field "
                  f"({summary['estimator']}), random 3 sigma "
                  f"{summary['calibrated_3sigma_arcsec']:.2f}\", subdivision (pixel / max "
                  f"error) {summary['subdivision_max_error']:.1f}",)


@app.command()
@guarded
def mission(
    scene: Annotated[Path, typer.Argument(help="a scene file with a [mission] section")],
    out: Annotated[Path, typer.Option("--out", help="directory for summary.json, the "
                                      "series, the report and its figures")],
    cal: Annotated[Path, typer.Option(help="the ground calibration (sunstrip calibrate, "
                                      "on exposed strips)")],
    recal: Annotated[Path | None, typer.Option(
        help="an in-orbit re-calibration: the end-of-life field reduced with it too "
             "(needs the scene's [ageing])")] = None,
    force: Annotated[bool, typer.Option(
        help="use a --cal of another design all the same")] = False,
):
    """The sensor along its orbit: eclipses with the penumbra rendered, the calibrated
    error along the orbit, against the disc's visible fraction and over the field."""
    from sunstrip.mission_job import run_mission

    summary = run_mission(scene, out, cal, recal_path=recal, force=force,
                          say=lambda line: console.print(line, markup=False))
    w = summary["whole_sun"]
    out_console.print(f"whole Sun: {w['valid']}/{w['strips']} strips, error "
                      + (f"{w['mean_arcsec']:.3f}\" mean, {w['rms_arcsec']:.3f}\" rms"
                         if w["valid"] else "n/a"))


@app.command()
@guarded
def trade(
    study: Annotated[Path, typer.Argument(help="study TOML file (base scene, [vary], ...: "
                                          "the format is docs/trades.md)")],
    out: Annotated[Path, typer.Option("--out", help="study directory to write")],
    fidelity: Annotated[str, typer.Option(
        help="analytic (closed-form, ideal lens), render (Mitsuba) or both")] = "analytic",
    workers: Annotated[int, typer.Option(help="local Dask worker processes")] = 2,
    scheduler: Annotated[str | None, typer.Option(
        help="run on an existing Dask cluster, tcp://HOST:PORT")] = None,
    yes: Annotated[bool, typer.Option(
        "--yes", help=f"run a study of more than {LARGE_STUDY} points")] = False,
):
    """A trade study: every point's figures, OUT/results.csv (.parquet) and OUT/report.md."""
    import time

    from sunstrip.datasets import guard_output_dir
    from sunstrip.trade_job import ClusterError, run_trade
    from validation.trade_schema import plan_study

    choices = {"analytic": ("analytic",), "render": ("render",),
               "both": ("analytic", "render")}
    if fidelity not in choices:
        raise UsageError(f"--fidelity: {fidelity!r} is not analytic, render or both")
    check_workers(workers, scheduler)
    plan = plan_study(study)  # a bad study fails here, with one line, before any work
    guard_output_dir(out, "trade")
    n_points = (len(plan.points) + 1) * len(choices[fidelity])
    if n_points > LARGE_STUDY and not yes:
        raise UsageError(f"{study}: {n_points} points (about {n_points / 5 / workers / 3600:.1g}"
                         f" h at 5 analytic points/s per worker); pass --yes to run it")
    with progress_bar() as bar:
        task = bar.add_task(f"trade {study.name}", total=None)
        clock = {"t0": time.perf_counter(), "done": 0, "todo": 0}

        def start(total: int, cached: int) -> None:
            bar.update(task, total=total, completed=cached)
            clock.update(t0=time.perf_counter(), todo=total - cached)

        def done(_hash: str, ok: bool) -> None:
            bar.advance(task)
            clock["done"] += 1
            if clock["done"] == min(clock["todo"], max(2 * workers, 5)) < clock["todo"]:
                rate = clock["done"] / (time.perf_counter() - clock["t0"])
                console.print(f"trade: {clock['todo']} points to compute, {rate:.3g} per "
                              f"second so far: about {clock['todo'] / rate:.0f} s in all",
                             )

        try:
            run = run_trade(study, out, fidelities=choices[fidelity], workers=workers,
                            scheduler=scheduler, on_start=start, on_done=done)
        except ClusterError as exc:
            raise UsageError(str(exc)) from exc
    for h, reason in run.failed:
        console.print(f"point {h[:12]} failed: {reason}")
    noted = [r for r in run.rows if r["note"]]
    console.print(f"wrote {out / 'results.csv'}, results.parquet, report.md: "
                  f"{len(run.rows)} rows, {len(run.computed)} computed, "
                  f"{len(run.cached)} cached, {len(run.failed)} failed, {len(noted)} with "
                  f"undefined figures (see the report), {run.wall_s:.1f} s",)
    if run.failed:
        raise typer.Exit(1)


@app.command()
@guarded
def optimize(
    study: Annotated[Path, typer.Argument(help="design-search TOML file (parameters, "
                                          "objectives, constraints: docs/optimize.md)")],
    out: Annotated[Path, typer.Option("--out", help="search directory to write (a rerun "
                                      "resumes its study)")],
    workers: Annotated[int, typer.Option(help="local Dask worker processes")] = 2,
    scheduler: Annotated[str | None, typer.Option(
        help="run on an existing Dask cluster, tcp://HOST:PORT")] = None,
):
    """A design search on Optuna: analytic trials, the best rendered, OUT/report.md."""
    from sunstrip.optimize_job import run_optimize
    from sunstrip.trade_job import ClusterError
    from validation.optimize_schema import plan_optimize

    check_workers(workers, scheduler)
    plan_optimize(study)  # a bad study fails here, with one line, before any work
    with progress_bar() as bar:
        task = bar.add_task(f"optimize {study.name}", total=None)

        def start(total: int, finished: int) -> None:
            bar.update(task, total=max(total, finished), completed=finished)

        try:
            run = run_optimize(study, out, workers=workers, scheduler=scheduler,
                               on_start=start, on_trial=lambda _n, _s: bar.advance(task))
        except ClusterError as exc:
            raise UsageError(str(exc)) from exc
    summary = run.summary
    best = summary["best"]
    console.print(f"wrote {out / 'report.md'}, trials.csv, trials.parquet: "
                  f"{summary['trials']} trials ({len(run.computed)} computed now, "
                  f"{summary['feasible_analytic']} feasible analytic), {summary['promoted']} "
                  f"rendered ({summary['feasible_render']} feasible); "
                  + (f"best design trial {best['trial']}: {out / 'best_design.toml'}"
                     if best else "no render-verified design meets the constraints")
                  + f", {run.wall_s:.1f} s")
