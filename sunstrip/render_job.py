"""The ``render`` job on disk: resumable batches, then ``frames.exr`` and ``manifest.json``.

Layout of a run directory while rendering::

    DIR/.partial-<hash12>/batch_00003.npy   one finished batch (written atomically)
    DIR/frames.exr                          written once all batches exist
    DIR/manifest.json                       written last; then .partial-* is removed

An interrupted run leaves its finished batches; the same command resumes from them.
Because every frame depends only on (scene, seed, frame index), the result is identical
to an uninterrupted run.
"""

from __future__ import annotations

import io
import json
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
from sunstrip.dataset import DatasetError, atomic_write_bytes, atomic_write_json
from sunstrip.exr_read import read_channel
from sunstrip.exr_write import write_exr

FRAMES = "frames.exr"
MANIFEST = "manifest.json"
IRRADIANCE_UNITS = "W m^-2 nm^-1"
UNITS_NOTE = (f"irradiance (x channel), irradiance_y (y channel of a two-axis head): "
              f"pixel-averaged spectral irradiance on the CCD in {IRRADIANCE_UNITS}; rows: "
              "frames in manifest stage_angle_deg / cross_angle_deg order; columns: pixel")


def existing_hash(out: Path) -> str | None:
    """Config hash of a finished dataset in ``out`` (manifest and frames agree), else None."""
    try:
        manifest = json.loads((out / MANIFEST).read_text())
        _, attrs = read_channel(out / FRAMES, "irradiance")
    except (OSError, ValueError, DatasetError):
        return None
    h = manifest.get("config_hash")
    return h if h and attrs.get("sunstrip_config_hash") == h else None


def run_render(scene: Scene, out: Path, *, force: bool = False,
               progress: Callable[[int, int], None] | None = None,
               on_start: Callable[[int, int], None] | None = None) -> dict:
    """Render ``scene``'s sweep into ``out``; resume finished batches; return the manifest.

    Parameters
    ----------
    progress : callable(frames_done_now, frames_total), optional
    on_start : callable(frames_already_done, frames_total), optional

    Raises
    ------
    DatasetError
        ``out`` holds a dataset of another configuration and ``force`` is not set.
    """
    t0 = time.perf_counter()
    h = config_hash(scene)
    out.mkdir(parents=True, exist_ok=True)
    if not force and (out / MANIFEST).exists():
        try:
            old = json.loads((out / MANIFEST).read_text()).get("config_hash")
        except (OSError, ValueError):
            old = None
        if old != h:
            raise DatasetError(f"{out}: holds a dataset of another configuration "
                               f"(hash {str(old)[:12]}); pass --force to replace it")
    partial = out / f".partial-{h[:12]}"
    partial.mkdir(exist_ok=True)
    angles, cross = scene.sweep.grid_rad()
    slices = batch_slices(len(angles), scene.render.batch_frames)
    shape = (2, scene.ccd.n_pixels) if scene.ccd.channels == "xy" else (scene.ccd.n_pixels,)
    done = {b: strips for b in range(len(slices))
            if (strips := _load_batch(partial, b, slices[b], shape)) is not None}
    if on_start:
        on_start(sum(slices[b].stop - slices[b].start for b in done), len(angles))

    for b, strips in render_batches(scene, angles, cross_angle_rad=cross, skip=done.keys()):
        buf = io.BytesIO()
        np.save(buf, strips)
        atomic_write_bytes(partial / f"batch_{b:05d}.npy", buf.getvalue())
        done[b] = strips
        if progress:
            progress(slices[b].stop - slices[b].start, len(angles))

    frames = np.concatenate([done[b] for b in range(len(slices))])
    channels = ({"irradiance": frames[:, 0], "irradiance_y": frames[:, 1]}
                if frames.ndim == 3 else {"irradiance": frames})
    write_exr(out / FRAMES, channels,
              {"sunstrip_config_hash": h, "sunstrip_units": UNITS_NOTE,
               "sunstrip_scene": scene.name})
    manifest = render_manifest(scene, h, angles, time.perf_counter() - t0, cross)
    atomic_write_json(out / MANIFEST, manifest)
    shutil.rmtree(partial, ignore_errors=True)
    return manifest


def _load_batch(partial: Path, b: int, sl: slice, shape: tuple) -> np.ndarray | None:
    """A finished batch, or None when absent or unreadable (it is then rendered again)."""
    try:
        strips = np.load(partial / f"batch_{b:05d}.npy", allow_pickle=False)
    except (OSError, ValueError):
        return None
    ok = strips.dtype == np.float32 and strips.shape == (sl.stop - sl.start, *shape)
    return strips if ok else None


def render_manifest(scene: Scene, h: str, angles: np.ndarray, wall_s: float,
                    cross: np.ndarray | None = None) -> dict:
    """The manifest of a render: resolved scene, truth angles, provenance, wall time (s)."""
    mitsuba = describe()
    return {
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
        "channels": {"irradiance": IRRADIANCE_UNITS} | (
            {"irradiance_y": IRRADIANCE_UNITS} if scene.ccd.channels == "xy" else {}),
        "units_note": UNITS_NOTE,
        "variant": mitsuba["variant"],
        "versions": {"sunstrip": __version__, "mitsuba": mitsuba["mitsuba"],
                     "drjit": mitsuba["drjit"], "numpy": np.__version__,
                     "python": platform.python_version()},
        "wall_time_s": round(wall_s, 3),
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def load_dataset(out: Path) -> tuple[dict, np.ndarray]:
    """The manifest and the irradiance frames (n, n_pixels) of a rendered run directory.

    The frames are a read-only memory map of ``frames.exr`` (uncompressed files).
    """
    try:
        manifest = json.loads((out / MANIFEST).read_text())
    except FileNotFoundError:
        raise DatasetError(f"{out / MANIFEST}: missing (is {out} a render output?)") from None
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{out / MANIFEST}: unreadable ({exc})") from None
    frames, attrs = read_channel(out / FRAMES, "irradiance")
    if attrs.get("sunstrip_config_hash") != manifest.get("config_hash"):
        raise DatasetError(f"{out / FRAMES}: config hash does not match {out / MANIFEST}")
    if frames.shape != (manifest.get("n_frames"), manifest.get("n_pixels")):
        raise DatasetError(f"{out / FRAMES}: shape {frames.shape} does not match the manifest")
    return manifest, frames
