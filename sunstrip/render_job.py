"""The ``render`` job: resumable batches, then ``frames.exr`` and ``manifest.json``.

Every finished batch goes to the directory's resume area at once (``.partial-<hash12>/``,
:class:`~sunstrip.datasets.resume.ResumeArea`), and nothing of it is kept in memory; once
all exist, the frames are assembled from the files (the sweep is held once) and committed
with the manifest by :meth:`~sunstrip.datasets.Dataset.commit_render`. An interrupted run
leaves its finished batches; the same command resumes from them. Because every frame
depends only on (scene, seed, frame index), the result is identical to an uninterrupted
run.
"""

from __future__ import annotations

import contextlib
import platform
import shutil
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from render.sweep import batch_slices, render_batches
from render.variant import describe
from scenes.load import config_hash, resolved_dict
from scenes.schema import Scene
from sunstrip import __version__
from sunstrip.datasets import SCHEMA_VERSION, UNITS_NOTE, Dataset, DatasetError
from sunstrip.datasets.files import MAX_JSON_BYTES
from sunstrip.datasets.models import IRRADIANCE_UNITS, irradiance_channels
from sunstrip.resources import check_memory


def run_render(scene: Scene, out: Path, *, force: bool = False,
               progress: Callable[[int, int], None] | None = None,
               on_start: Callable[[int, int], None] | None = None) -> dict:
    """Render ``scene``'s sweep into ``out``; resume finished batches; return the manifest.

    A complete dataset of the same configuration is left as it is unless ``force``.

    Parameters
    ----------
    progress : callable(frames_done_now, frames_total), optional
    on_start : callable(frames_already_done, frames_total), optional

    Raises
    ------
    DatasetError
        ``out`` holds a dataset of another configuration (or a malformed one) and
        ``force`` is not set, or another job holds ``out``.
    """
    t0 = time.perf_counter()
    h = config_hash(scene)
    check_sizes(scene)
    with Dataset.for_render(out, h, force=force) as ds:
        if not force and ds.manifest is not None and ds.manifest.config_hash == h:
            with contextlib.suppress(DatasetError):  # damaged frames are rendered again
                ds.frames()
                return ds.manifest.to_dict()
        angles, cross = scene.sweep.grid_rad()
        slices = batch_slices(len(angles), scene.render.batch_frames)
        names = irradiance_channels(scene)
        shape = (len(names), scene.ccd.n_pixels) if len(names) > 1 else (scene.ccd.n_pixels,)
        area = ds.resume_area(h, slices, shape)
        done = area.done()
        _check_disk(out, scene, len(angles) - sum(slices[b].stop - slices[b].start
                                                  for b in done))
        if on_start:
            on_start(sum(slices[b].stop - slices[b].start for b in done), len(angles))
        for b, strips in render_batches(scene, angles, cross_angle_rad=cross, skip=done):
            area.save(b, strips)
            if progress:
                progress(slices[b].stop - slices[b].start, len(angles))
        frames = area.assemble(names)
        manifest = ds.commit_render(
            frames, render_manifest(scene, h, angles, time.perf_counter() - t0, cross))
        del frames
        shutil.rmtree(area.path, ignore_errors=True)
        return manifest.to_dict()


#: The most bytes an angle takes in the manifest (its two lists: ``-1.2345678901234567e-05, ``).
MANIFEST_BYTES_PER_FRAME = 2 * 26


def _frame_bytes(scene: Scene) -> int:
    return 4 * scene.ccd.n_pixels * len(irradiance_channels(scene))


def _sweep_name(scene: Scene) -> str:
    sw = scene.sweep
    cross = f" x sweep.cross_count {sw.cross_count}" if sw.n_frames != sw.count else ""
    return (f"sweep.count: {sw.count}{cross} frames of ccd.n_pixels {scene.ccd.n_pixels} "
            f"x {len(irradiance_channels(scene))} channel(s)")


def check_sizes(scene: Scene) -> None:
    """Refuse, before anything is touched, a sweep whose manifest sunstrip could not read
    back (:data:`~sunstrip.datasets.files.MAX_JSON_BYTES`) or whose frames (held once,
    to be written to frames.exr) do not fit in the memory available.

    Raises
    ------
    DatasetError
        Naming the sweep's fields and what they need.
    """
    n = scene.sweep.n_frames
    most = (MAX_JSON_BYTES - (256 << 10)) // MANIFEST_BYTES_PER_FRAME
    if n > most:
        raise DatasetError(f"{_sweep_name(scene)}: a manifest of about "
                           f"{n * MANIFEST_BYTES_PER_FRAME / 2**20:.0f} MiB, more than "
                           f"sunstrip reads back ({MAX_JSON_BYTES >> 20} MiB): at most "
                           f"{most} frames per run directory")
    check_memory(n * _frame_bytes(scene), _sweep_name(scene))


def _check_disk(out: Path, scene: Scene, frames_to_render: int) -> None:
    """Refuse a render the disk cannot hold: its batches still to render and frames.exr
    (the old dataset stays until the commit)."""
    need = (frames_to_render + scene.sweep.n_frames) * _frame_bytes(scene) \
        + scene.sweep.n_frames * MANIFEST_BYTES_PER_FRAME
    free = shutil.disk_usage(out).free
    if need > free:
        raise DatasetError(f"{out}: {_sweep_name(scene)} need {need / 2**30:.3g} GiB on "
                           f"disk (the batches still to render and frames.exr); "
                           f"{free / 2**30:.3g} GiB free")


def render_manifest(scene: Scene, h: str, angles: np.ndarray, wall_s: float,
                    cross: np.ndarray | None = None) -> dict:
    """The manifest of a render: resolved scene, truth angles, provenance, wall time (s)."""
    mitsuba = describe()
    return {
        "schema_version": SCHEMA_VERSION,
        "kind": "sunstrip.render",
        "config_hash": h,
        "scene": resolved_dict(scene),
        "stage_angle_deg": np.rad2deg(angles).tolist(),
        "cross_angle_deg": np.rad2deg(np.zeros_like(angles) if cross is None else cross)
        .tolist(),
        "n_frames": len(angles),
        "n_pixels": scene.ccd.n_pixels,
        "samples_per_pixel": scene.render.spp,
        "paths_per_frame": scene.render.spp * scene.ccd.n_pixels,
        "seed": scene.render.seed,
        "channels": dict.fromkeys(irradiance_channels(scene), IRRADIANCE_UNITS),
        "units_note": UNITS_NOTE,
        "variant": mitsuba["variant"],
        "versions": {"sunstrip": __version__, "mitsuba": mitsuba["mitsuba"],
                     "drjit": mitsuba["drjit"], "numpy": np.__version__,
                     "python": platform.python_version()},
        "wall_time_s": round(wall_s, 3),
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
