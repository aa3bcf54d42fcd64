"""Sweeps: a scene's stage angles cut into batches, each one kernel launch.

A frame's strip depends only on the scene, the seed and the frame's index in its sweep,
never on the batch it is rendered in, so any subset of batches can be rendered, saved,
and the rest rendered later (resume) with an identical result.
"""

from __future__ import annotations

from collections.abc import Callable, Container, Iterator

import numpy as np

from render.tracer import StripTracer
from scenes.schema import Scene


def batch_slices(n_frames: int, batch_frames: int) -> list[slice]:
    """The sweep's batches: consecutive frame ranges of ``batch_frames`` (last may be short)."""
    return [slice(i, min(i + batch_frames, n_frames)) for i in range(0, n_frames, batch_frames)]


def render_batches(scene: Scene, stage_angle_rad: np.ndarray, *, skip: Container[int] = (),
                   tracer: StripTracer | None = None,
                   on_batch: Callable[[int, int], None] | None = None,
                   ) -> Iterator[tuple[int, np.ndarray]]:
    """Render the sweep batch by batch.

    Parameters
    ----------
    scene : Scene
        Resolved scene (spp, seed and batch size from ``scene.render``).
    stage_angle_rad : array (n,)
        Stage angles (rad), frame k at ``stage_angle_rad[k]``.
    skip : container of int
        Batch numbers already done (for resuming).
    tracer : StripTracer, optional
        Reuse a tracer built for this scene.
    on_batch : callable(batch, n_frames), optional
        Called after each batch (progress).

    Yields
    ------
    (batch number, strips (frames in batch, n_pixels) float32 in W m^-2 nm^-1)
    """
    angles = np.asarray(stage_angle_rad, dtype=float)
    slices = batch_slices(len(angles), scene.render.batch_frames)
    todo = [b for b in range(len(slices)) if b not in skip]
    if not todo:
        return
    tracer = tracer or StripTracer(scene)
    for b in todo:
        sl = slices[b]
        strips = tracer.render(angles[sl], np.arange(sl.start, sl.stop))
        if on_batch:
            on_batch(b, sl.stop - sl.start)
        yield b, strips


def render_sweep(scene: Scene, stage_angle_rad: np.ndarray | None = None) -> np.ndarray:
    """All strips of a sweep (n, n_pixels) float32, in memory (default: the scene's sweep)."""
    angles = scene.sweep.angles_rad() if stage_angle_rad is None else stage_angle_rad
    out = np.empty((len(angles), scene.ccd.n_pixels), np.float32)
    slices = batch_slices(len(angles), scene.render.batch_frames)
    for b, strips in render_batches(scene, angles):
        out[slices[b]] = strips
    return out
