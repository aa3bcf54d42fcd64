"""The ``expose`` job: ``frames.exr`` through the detector into ``exposed.exr``.

Streams in blocks of :data:`detector.noise.FRAME_BLOCK` frames: worker processes read
their frames from a memory map of ``frames.exr`` and write their rows straight into a
memory map of the preallocated (hidden, temporary) ``exposed.exr``, which is renamed onto
the target once every block is in. Memory stays bounded whatever the dataset's size;
an interrupted run leaves the old files as they were, and running it again gives the
same bytes (every frame's noise is a pure function of seed, frame and realization).

``exposed.exr`` is a two-part OpenEXR file whose row (scan line) f * K + r is frame f,
realization r. Part ``dn``, uncompressed (memory-mapped by readers): channel ``dn``
(UINT, the ADC output in DN; ``dn_y`` too for a two-axis head). Part ``flags``, ZIP:
channel ``flags`` (HALF holding the small integer of the bits 1 full well, 2 ADC high
clip, 4 ADC low clip, exact in HALF). Flags are rare, so that part costs ~2 bytes per
strip, against 600 for the DN: 612 bytes a strip in all, half of one UINT file of both.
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
from sunstrip.exr_read import ExrRows
from sunstrip.exr_write import ExrRowWriter, SparseTarget
from sunstrip.render_job import FRAMES, MANIFEST, load_dataset
from sunstrip.row_io import BackgroundRows, RowTarget

EXPOSED = "exposed.exr"
#: Channel-name suffixes: the x channel's names have none, the y channel's "_y".
CHANNEL_SUFFIX = ("", "_y")
CHUNK_STRIPS = 1 << 16
"""Strips read at a time by the readers of an exposure (reduce, inspect): ~40 MB of DN."""
FLAG_NOTE = f"flags bits: {FULL_WELL} full well, {ADC_HIGH} ADC clipped high, {ADC_LOW} low"


def run_expose(out: Path, *, realizations: int = 1, noise_seed: int = 0,
               detector: dict | None = None, detector_source: str = "detector",
               workers: int | None = None, durable: bool = True,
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
    durable : bool
        fsync ``exposed.exr`` before renaming it into place (see
        :class:`~sunstrip.exr_write.ExrRowWriter`); False: atomic, not power-cut safe.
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
    suffixes = CHANNEL_SUFFIX[:len(convs)]
    writer = ExrRowWriter(out / EXPOSED, n_pix, n_frames * realizations,
                          {f"dn{s}": np.uint32 for s in suffixes}, attrs,
                          sparse={f"flags{s}": np.float16 for s in suffixes},
                          part_names=("dn", "flags"), durable=durable)
    try:
        init = (str(out / FRAMES), writer.allocate(), writer.sparse_target(), convs,
                noise_seed, realizations)
        n_workers = max(1, min(workers or mp.cpu_count(), len(blocks)))
        if n_workers == 1:
            _start_worker(*init)
            try:
                for b in blocks:
                    _add_flags(writer, progress, *_expose_block_task(b))
            finally:
                _stop_worker()
        else:
            ctx = mp.get_context("fork")
            barrier = ctx.Barrier(n_workers, timeout=600)
            with ctx.Pool(n_workers, _start_worker, (*init, barrier)) as pool:
                # in block order: the flags part is appended as it comes
                for result in pool.imap(_expose_block_task, blocks):
                    _add_flags(writer, progress, *result)
                pool.map(_flush_task, range(n_workers), chunksize=1)  # every row written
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
        "channels": {**{f"dn{s}": "part dn: DN (UINT)" for s in suffixes},
                     **{f"flags{s}": f"part flags: HALF, {FLAG_NOTE}" for s in suffixes}},
        "durable": durable,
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


_WORKER: dict = {}
"""This process's state for :func:`_expose_block_task` (see :func:`_start_worker`)."""


def _start_worker(frames_path: str, target: RowTarget, sparse: SparseTarget, convs: list,
                  noise_seed: int, k: int, barrier=None) -> None:
    """Open the frames map and the target once per process, not once per block; a thread
    writes the rows while the next block is computed."""
    _WORKER.update(source=ExrRows(frames_path), rows=BackgroundRows(target, FRAME_BLOCK * k),
                   sparse=sparse, convs=convs, noise_seed=noise_seed, k=k, flags=None,
                   barrier=barrier)


def _stop_worker() -> None:
    if "rows" in _WORKER:
        _WORKER["rows"].close()
    _WORKER.clear()


def _flush_task(_) -> None:
    """Wait for this worker's writes; the barrier holds it until every worker has taken
    one flush task (so that each takes exactly one)."""
    try:
        _WORKER["rows"].flush()
    finally:
        _WORKER["barrier"].wait()


def _expose_block_task(block: int) -> tuple[int, int, list[bytes | None]]:
    """Expose frame block ``block`` into its dense rows of the target (queued for
    writing); return the first row, the frames done and the block's encoded flag chunks."""
    w = _WORKER
    source, k = w["source"], w["k"]
    lo = block * FRAME_BLOCK
    hi = min((block + 1) * FRAME_BLOCK, source.height)
    n = hi - lo
    rows = w["rows"].rows(lo * k, n * k)
    if w["flags"] is None:
        w["flags"] = {name: np.empty((FRAME_BLOCK * k, source.width), dt)
                      for name, dt in w["sparse"].dtypes.items()}
    flags = {name: a[:n * k] for name, a in w["flags"].items()}
    n_pix = source.width
    for channel, (conv, suffix) in enumerate(zip(w["convs"], CHANNEL_SUFFIX, strict=False)):
        irradiance = np.asarray(source["irradiance" + suffix][lo:hi])
        expose_block(irradiance, conv, noise_seed=w["noise_seed"], block=block,
                     realizations=k, channel=channel,
                     out=(rows["dn" + suffix].reshape(n, k, n_pix),
                          flags["flags" + suffix].reshape(n, k, n_pix)))
    w["rows"].submit(rows)
    return lo * k, n, w["sparse"].encode(lo * k, flags)


def _add_flags(writer: ExrRowWriter, progress, first_row: int, n: int,
               chunks: list[bytes | None]) -> None:
    writer.append_sparse(first_row, chunks)
    if progress:
        progress(n)


def frame_pieces(n_frames: int, k: int):
    """(f0, f1) ranges of frames holding at most :data:`CHUNK_STRIPS` strips of K
    realizations each (at least one frame), for the readers of an exposure."""
    step = max(1, CHUNK_STRIPS // k)
    for f0 in range(0, n_frames, step):
        yield f0, min(f0 + step, n_frames)


def open_exposed(out: Path, channel: str = "x"):
    """Manifest, DN frames (n_frames, K, n_pixels) as a read-only uint32 memory map, and a
    reader of the flags: ``flags(f0, f1)`` gives frames f0 .. f1 - 1, (f1 - f0, K,
    n_pixels) uint8 (their bits, as the detector's ``FULL_WELL`` etc.). ``channel`` "y":
    a two-axis head's y channel. Memory stays bounded by what is read."""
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

    def flags(f0: int, f1: int) -> np.ndarray:
        part = rows.read_part("flags", (f0 * k, f1 * k))["flags" + suffix]
        return np.asarray(part, np.uint8).reshape(f1 - f0, k, n_pix)

    return manifest, rows["dn" + suffix].reshape(shape), flags


def load_exposed(out: Path, channel: str = "x") -> tuple[dict, np.ndarray, np.ndarray]:
    """Manifest, DN frames (n_frames, K, n_pixels) and flags of an exposed run directory
    (``channel`` "y": a two-axis head's y channel).

    The DN frames are a read-only uint32 memory map; the flags are read whole into a
    uint8 array of the same shape (see :func:`open_exposed` to read them in pieces).
    """
    manifest, dn, flags = open_exposed(out, channel)
    return manifest, dn, flags(0, dn.shape[0])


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
