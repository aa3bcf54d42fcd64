"""The ``expose`` job: ``frames.exr`` through the detector into ``exposed.exr``.

Streams in blocks of :data:`detector.noise.FRAME_BLOCK` frames: worker processes read
their frames from a memory map of ``frames.exr`` and write their rows straight into a
memory map of the preallocated (hidden, temporary) ``exposed.exr``, which is renamed onto
the target once every block is in. Memory stays bounded whatever the dataset's size;
an interrupted run leaves the old files as they were, and running it again gives the
same bytes (every frame's noise is a pure function of seed, frame and realization).

``exposed.exr`` rows: frame f, realization r is row f * K + r. Channels: ``dn`` (UINT,
the ADC output in DN) and ``flags`` (UINT bits: 1 full well, 2 ADC high clip, 4 ADC low
clip).
"""

from __future__ import annotations

import multiprocessing as mp
import time
import tomllib
from collections.abc import Callable
from pathlib import Path

import numpy as np

from detector.model import ADC_HIGH, ADC_LOW, FULL_WELL, conversion
from detector.noise import FRAME_BLOCK, expose_block
from scenes.load import (
    SceneError,
    detector_hash,
    scene_from_dict,
    scene_from_resolved,
    scene_inputs,
)
from scenes.schema import Scene
from sunstrip.dataset import DatasetError, atomic_write_json
from sunstrip.exr_stream import ExrRows, ExrRowWriter
from sunstrip.render_job import FRAMES, MANIFEST, load_dataset

EXPOSED = "exposed.exr"
#: Channel-name suffixes: the x channel's names have none, the y channel's "_y".
CHANNEL_SUFFIX = ("", "_y")
FLAG_NOTE = f"flags bits: {FULL_WELL} full well, {ADC_HIGH} ADC clipped high, {ADC_LOW} low"


def run_expose(out: Path, *, realizations: int = 1, noise_seed: int = 0,
               detector: dict | None = None, detector_source: str = "detector",
               workers: int | None = None,
               on_start: Callable[[int], None] | None = None,
               progress: Callable[[int], None] | None = None) -> dict:
    """Expose the rendered frames in ``out``; return the updated manifest.

    Parameters
    ----------
    realizations : int
        Noisy frames K per stage angle.
    noise_seed : int
        Seed of the temporal noise (the fixed pattern comes from the detector's
        ``sensor_seed``).
    detector : dict, optional
        Keys that replace those of the scene's detector section (as read by
        :func:`read_detector_table` from ``detector_source``).
    workers : int, optional
        Processes (default: the CPUs, at most the number of blocks).
    on_start : callable(n_frames), optional
        Called once everything is validated, before the first block.
    progress : callable(frames_done), optional
    """
    if realizations < 1:
        raise DatasetError(f"--realizations: {realizations} must be >= 1")
    t0 = time.perf_counter()
    manifest, frames = load_dataset(out)
    scene = _scene(manifest, detector, detector_source)
    two_axis = scene.ccd.channels == "xy"
    convs = [conversion(scene.detector, scene.ccd, scene.sun.wavelength_nm, channel=c)
             for c in range(2 if two_axis else 1)]
    n_frames, n_pix = frames.shape
    attrs = {"sunstrip_config_hash": manifest["config_hash"],
             "sunstrip_detector_hash": detector_hash(scene),
             "sunstrip_units": f"dn: ADC output (DN); {FLAG_NOTE}; row = frame * K + "
                               "realization",
             "sunstrip_realizations": str(realizations), "sunstrip_noise_seed": str(noise_seed)}
    blocks = list(range(-(-n_frames // FRAME_BLOCK)))
    if on_start:
        on_start(n_frames)
    names = {f"{kind}{suffix}": np.uint32 for kind in ("dn", "flags")
             for suffix in CHANNEL_SUFFIX[:len(convs)]}
    writer = ExrRowWriter(out / EXPOSED, n_pix, n_frames * realizations, names, attrs)
    try:
        target = writer.allocate()
        tasks = [(str(out / FRAMES), target, convs, noise_seed, b, realizations)
                 for b in blocks]
        n_workers = max(1, min(workers or mp.cpu_count(), len(blocks)))
        if n_workers == 1:
            done = map(_expose_task, tasks)
            for n in done:
                progress and progress(n)
        else:
            with mp.get_context("fork").Pool(n_workers) as pool:
                for n in pool.imap_unordered(_expose_task, tasks):
                    progress and progress(n)
        writer.close()
    except BaseException:
        writer.abort()
        raise
    wall = time.perf_counter() - t0
    manifest["exposure"] = {
        "file": EXPOSED, "detector": scene.detector.model_dump(mode="json"),
        "detector_hash": detector_hash(scene), "noise_seed": noise_seed,
        "realizations": realizations, "frame_block": FRAME_BLOCK,
        "electrons_per_dn": scene.detector.gain_e_per_dn,
        "channels": {name: ("DN (uint32)" if name.startswith("dn") else FLAG_NOTE)
                     for name in names},
        "wall_time_s": round(wall, 3),
        "strips_per_s": round(n_frames * realizations / wall, 1),
    }
    atomic_write_json(out / MANIFEST, manifest)
    return manifest


def _scene(manifest: dict, detector: dict | None, source: str) -> Scene:
    """The manifest's scene, with detector keys replaced when given."""
    scene = scene_from_resolved(manifest["scene"], source=f"{MANIFEST} scene")
    if not detector:
        return scene
    inputs = scene_inputs(scene)
    inputs["detector"] = inputs["detector"] | detector
    return scene_from_dict(inputs, source=source)


def _expose_task(task) -> int:
    frames_path, target, convs, noise_seed, block, k = task
    rows_in = ExrRows(frames_path)
    lo = block * FRAME_BLOCK
    hi = min((block + 1) * FRAME_BLOCK, rows_in.height)
    n = hi - lo
    rows = target.empty_rows(lo * k, n * k)
    n_pix = rows_in.width
    for channel, (conv, suffix) in enumerate(zip(convs, CHANNEL_SUFFIX, strict=False)):
        irradiance = np.asarray(rows_in["irradiance" + suffix][lo:hi])
        expose_block(irradiance, conv, noise_seed=noise_seed, block=block, realizations=k,
                     channel=channel, out=(rows["dn" + suffix].reshape(n, k, n_pix),
                                           rows["flags" + suffix].reshape(n, k, n_pix)))
    target.write(rows)
    return n


def load_exposed(out: Path, channel: str = "x") -> tuple[dict, np.ndarray, np.ndarray]:
    """Manifest, DN frames (n_frames, K, n_pixels) and flags of an exposed run directory
    (``channel`` "y": a two-axis head's y channel)."""
    manifest, _ = load_dataset(out)
    info = manifest.get("exposure")
    if not info:
        raise DatasetError(f"{out / MANIFEST}: no exposure (run `sunstrip expose {out}`)")
    rows = ExrRows(out / EXPOSED)
    if rows.attributes.get("sunstrip_detector_hash") != info["detector_hash"]:
        raise DatasetError(f"{out / EXPOSED}: detector hash does not match {out / MANIFEST}")
    k, n_pix = info["realizations"], manifest["n_pixels"]
    shape = (manifest["n_frames"], k, n_pix)
    if rows.height != shape[0] * k or rows.width != n_pix:
        raise DatasetError(f"{out / EXPOSED}: {rows.height} x {rows.width} does not match "
                           f"the manifest ({shape[0]} frames x {k} x {n_pix})")
    suffix = channel_suffix(channel, manifest)
    return manifest, rows["dn" + suffix].reshape(shape), rows["flags" + suffix].reshape(shape)


def channel_suffix(channel: str, manifest: dict) -> str:
    """"" for the x channel, "_y" for the y channel of a two-axis dataset (else an error)."""
    if channel == "x":
        return ""
    if channel != "y":
        raise DatasetError(f"--channel: {channel!r} is not x or y")
    if manifest["scene"]["ccd"].get("channels") != "xy":
        raise DatasetError("--channel: y needs a two-axis dataset (ccd.channels = \"xy\")")
    return "_y"


def read_detector_table(path: Path) -> dict:
    """The ``[detector]`` table of a TOML file (a scene file or a detector-only file).

    Only the keys it gives are replaced; they are validated with the rest of the scene.
    """
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SceneError(f"{path}: missing") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise SceneError(f"{path}: unreadable ({' '.join(str(exc).split())})") from None
    if not isinstance(data.get("detector"), dict):
        raise SceneError(f"{path}: no [detector] table")
    return data["detector"]
