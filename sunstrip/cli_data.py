"""The commands that make and look at a run directory: render, expose, inspect,
coupling, export (each a thin shell over its job module)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from sunstrip.cli_shell import (
    SCENE_HELP,
    UsageError,
    app,
    console,
    guarded,
    out_console,
    parse_angles,
    progress_bar,
)


@app.command()
@guarded
def render(
    config: Annotated[str, typer.Argument(help=SCENE_HELP)],
    out: Annotated[Path, typer.Option("--out", help="run directory to write")],
    spp: Annotated[int | None, typer.Option(
        help="Monte Carlo paths per frame / pixels: the stray light, and the image with "
             "render.integrator = stochastic (the default image has no samples); default: "
             "the scene's render.spp (feng1987: 512)")]
    = None,
    angles_deg: Annotated[str | None, typer.Option(
        "--angles-deg", help="stage sweep START:STOP:COUNT in degrees; default: the "
        "scene's [sweep] (feng1987: -1.2:1.2:901)")] = None,
    seed: Annotated[int | None, typer.Option(
        help="render seed; default: the scene's render.seed (feng1987: 0)")] = None,
    variant: Annotated[str | None, typer.Option(
        help="Mitsuba variant: llvm_ad_mono (default) or cuda_ad_mono")] = None,
    force: Annotated[bool, typer.Option(help="render again, replacing the dataset (of "
                                        "another config too) and what was made from it")]
    = False,
):
    """Render the scene's stage sweep to OUT/frames.exr and OUT/manifest.json."""
    from render.variant import use_variant
    from scenes.load import config_hash, load_scene, replace
    from sunstrip.datasets import rendered_hash
    from sunstrip.render_job import run_render

    scene = load_scene(config)
    updates: dict = {}
    if spp is not None:
        updates["render.spp"] = spp
    if seed is not None:
        updates["render.seed"] = seed
    if angles_deg is not None:
        start, stop, count = parse_angles(angles_deg)
        updates |= {"sweep.start_deg": start, "sweep.stop_deg": stop, "sweep.count": count}
    if updates:
        scene = replace(scene, updates, source="command line")
    use_variant(variant)
    if not force and rendered_hash(out) == config_hash(scene):
        console.print(f"{out}: already rendered with this configuration; nothing to do")
        return
    bar = progress_bar(transient=True)
    task = bar.add_task(f"render {scene.name}", total=scene.sweep.n_frames)

    def start(done: int, total: int) -> None:  # the bar shows once the directory is ours
        bar.update(task, completed=done)
        bar.start()

    try:
        manifest = run_render(scene, out, force=force, on_start=start,
                              progress=lambda n, total: bar.advance(task, n))
    finally:
        bar.live.stop()  # transient: no blank line before an error
    console.print(f"wrote {out / 'frames.exr'} ({manifest['n_frames']} frames x "
                  f"{manifest['n_pixels']} pixels, {manifest['wall_time_s']:.1f} s)")


@app.command()
@guarded
def expose(
    run_dir: Annotated[Path, typer.Argument(help="a rendered run directory")],
    realizations: Annotated[int, typer.Option(help="noisy frames K per stage angle")] = 1,
    seed: Annotated[int, typer.Option(help="seed of the temporal noise")] = 0,
    detector: Annotated[Path | None, typer.Option(
        help="TOML file whose [detector] keys replace the scene's")] = None,
    workers: Annotated[int | None, typer.Option(help="processes (default: all CPUs)")] = None,
):
    """Turn RUN_DIR/frames.exr into CCD frames in DN: RUN_DIR/exposed.zarr."""
    from sunstrip.datasets import EXPOSED
    from sunstrip.datasets.exposure import store_bytes
    from sunstrip.expose_job import read_detector_table, run_expose

    if realizations < 1:
        raise UsageError(f"--realizations: {realizations} must be >= 1")
    if seed < 0:
        raise UsageError(f"--seed: {seed} must be >= 0")
    if workers is not None and workers < 1:
        raise UsageError(f"--workers: {workers} must be >= 1")
    det = read_detector_table(detector) if detector else None
    bar = progress_bar(transient=True)
    task = bar.add_task("expose", total=None)

    def start(n_frames: int) -> None:
        bar.update(task, total=n_frames)
        bar.start()

    try:
        info = run_expose(run_dir, realizations=realizations, noise_seed=seed, detector=det,
                          detector_source=str(detector), workers=workers, on_start=start,
                          progress=lambda n: bar.advance(task, n))
    finally:
        bar.live.stop()  # transient: no blank line before an error
    size_mib = store_bytes(run_dir / EXPOSED) / 2**20
    console.print(f"wrote {run_dir / EXPOSED} ({info['n_frames']} frames x "
                  f"{realizations} realizations, {size_mib:.1f} MiB, "
                  f"{info['wall_time_s']:.2f} s, {info['strips_per_s']:.3g} strips/s)")


@app.command()
@guarded
def inspect(
    run_dir: Annotated[Path, typer.Argument(help="a run directory")],
    ptc: Annotated[bool, typer.Option(
        "--ptc", help="draw the photon transfer curve of the dataset's detector")] = False,
    out: Annotated[Path | None, typer.Option(
        "--out", help="directory for the figures (implies --figures; default: the run "
                      "directory)")] = None,
    figures: Annotated[bool, typer.Option(
        "--figures", help="draw strips.png (and exposed.png once exposed)")] = False,
):
    """Summarise a run directory; with --figures draw strips.png and exposed.png."""
    from sunstrip.inspect_job import photon_transfer_check, summary

    title, rows, written = summary(run_dir, out, figures=figures or out is not None)
    table = Table(title=f"{run_dir}  ({title})", show_header=False)
    for k, v in rows:
        table.add_row(k, v)
    out_console.print(table)
    if written:
        out_console.print(f"wrote {', '.join(map(str, written))}")
    if not ptc:
        return
    check = photon_transfer_check(run_dir, out)
    if check.note:
        console.print(check.note)
    table = Table(title="photon transfer curve", show_header=True)
    for col in ("", "recovered", "configured", "difference"):
        table.add_column(col)
    for row in check.rows:
        table.add_row(*row)
    out_console.print(table)
    out_console.print(f"wrote {check.figure}")


@app.command()
@guarded
def coupling(
    run_dir: Annotated[Path, typer.Argument(help="a two-axis render (channels xy)")],
    out: Annotated[Path | None, typer.Option(
        "--out", help="directory for coupling.json and .png (default: the run directory)")]
    = None,
):
    """Cross-axis coupling of a two-axis render, before and after a 2-D calibration."""
    from sunstrip.inspect_job import CENTRAL_DEG, coupling_check

    worst, written = coupling_check(run_dir, out)
    table = Table(title="cross-axis coupling (worst over the grid, arcsec)")
    for col in ("", "x", "y", f"x, within {CENTRAL_DEG} deg", f"y, within {CENTRAL_DEG} deg"):
        table.add_column(col)
    for label, n in (("reading moves with the other angle", "shift"),
                     ("error after 1-D calibration", "error_1d"),
                     ("error after 2-D calibration", "error_2d")):
        table.add_row(label, *(f"{worst[f'{n}_{ax}_max{w}_arcsec']:.3f}"
                               for w in ("", f"_within_{CENTRAL_DEG}deg") for ax in ("x", "y")))
    out_console.print(table)
    out_console.print(f"wrote {', '.join(map(str, written))}")


@app.command()
@guarded
def export(
    run_dir: Annotated[Path, typer.Argument(help="an exposed run directory")],
    fmt: Annotated[str, typer.Option("--format", help="netcdf (CF-1.10, netCDF4), fits, or "
                                     "pyxel (a Pyxel detector YAML + photon frames)")],
    out: Annotated[Path, typer.Option("--out", help="file (a directory for pyxel) to write; "
                                      "it must not exist")],
    seed: Annotated[int, typer.Option(help="pyxel: the seed of its noise models")] = 0,
):
    """Export RUN_DIR's exposure on its stage grid (channel, cross, stage): docs/datasets.md."""
    from sunstrip.export.job import run_export

    done = run_export(run_dir, fmt, out, seed=seed)
    out_console.print(f"wrote {out} ({fmt}: dn {' x '.join(map(str, done['shape']))} "
                      f"(channel, cross, stage, realization, pixel); "
                      f"{len(done['files'])} {dict(fits='HDUs', pyxel='files').get(fmt, 'file')})")
