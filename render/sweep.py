"""Sweeps: a scene's stage angles cut into batches, each one kernel launch.

A frame's strip depends only on the scene, the seed and the frame's index in its sweep
(its stage-angle index, for two-axis sweeps), never on the batch it is rendered in, so
any subset of batches can be rendered, saved, and the rest rendered later (resume) with
an identical result. (The deterministic image depends on neither the seed nor the index;
the Monte Carlo parts do.)
"""

from __future__ import annotations

from collections.abc import Callable, Container, Iterator

import numpy as np

from render.sun import CHANNELS
from render.tracer import StripTracer
from scenes.schema import Scene


def make_tracer(scene: Scene, occultation: tuple | None = None):
    """The scene's tracer: monochrome, or one per wavelength sample for a band; with
    ``occultation`` (centre, radius), the Earth's limb across the disc
    (:func:`render.sun.occulted`)."""
    if scene.spectrum.kind == "band":
        from render.spectral import BandTracer

        return BandTracer(scene, occultation=occultation)
    return StripTracer(scene, occultation=occultation)


def batch_slices(n_frames: int, batch_frames: int) -> list[slice]:
    """The sweep's batches: consecutive frame ranges of ``batch_frames`` (last may be short)."""
    return [slice(i, min(i + batch_frames, n_frames)) for i in range(0, n_frames, batch_frames)]


def render_batches(scene: Scene, stage_angle_rad: np.ndarray, *, cross_angle_rad=0.0,
                   skip: Container[int] = (),
                   tracer: StripTracer | None = None,
                   on_batch: Callable[[int, int], None] | None = None,
                   ) -> Iterator[tuple[int, np.ndarray]]:
    """Render the sweep batch by batch.

    Parameters
    ----------
    scene : Scene
        Resolved scene (integrator, grid, spp, seed and batch size from ``scene.render``).
    stage_angle_rad : array (n,)
        Stage angles (rad), frame k at ``stage_angle_rad[k]``.
    cross_angle_rad : float or array (n,)
        The second stage angle (rad) of each frame (two-axis heads).
    skip : container of int
        Batch numbers already done (for resuming).
    tracer : StripTracer, optional
        Reuse a tracer built for this scene.
    on_batch : callable(batch, n_frames), optional
        Called after each batch (progress).

    Yields
    ------
    (batch number, strips (frames in batch, n_pixels) float32 in W m^-2 nm^-1; for a
    two-axis head (frames in batch, 2, n_pixels), channels x then y)
    """
    angles = np.asarray(stage_angle_rad, dtype=float)
    cross = np.broadcast_to(np.asarray(cross_angle_rad, dtype=float), angles.shape)
    slices = batch_slices(len(angles), scene.render.batch_frames)
    todo = [b for b in range(len(slices)) if b not in skip]
    if not todo:
        return
    tracer = tracer or make_tracer(scene)
    channels = CHANNELS if scene.ccd.channels == "xy" else ("x",)
    for b in todo:
        sl = slices[b]
        # the random shift follows the stage angle's index: every cross angle of one stage
        # angle shares it (common random numbers: cross-axis differences carry no render
        # noise of their own); for a single-axis sweep this is the frame index
        frames = np.arange(sl.start, sl.stop) % scene.sweep.count
        strips = np.stack([tracer.render(angles[sl], frames, cross[sl], ch) for ch in channels],
                          axis=1)
        if on_batch:
            on_batch(b, sl.stop - sl.start)
        yield b, strips if scene.ccd.channels == "xy" else strips[:, 0]


def render_sweep(scene: Scene, stage_angle_rad: np.ndarray | None = None,
                 cross_angle_rad=None) -> np.ndarray:
    """All strips of a sweep, in memory (default: the scene's sweep, both axes).

    Returns (n, n_pixels) float32, or (n, 2, n_pixels) for a two-axis head.
    """
    if stage_angle_rad is None:
        stage_angle_rad, grid_cross = scene.sweep.grid_rad()
        cross_angle_rad = grid_cross if cross_angle_rad is None else cross_angle_rad
    cross = 0.0 if cross_angle_rad is None else cross_angle_rad
    angles = np.asarray(stage_angle_rad, dtype=float)
    shape = (len(angles), 2) if scene.ccd.channels == "xy" else (len(angles),)
    out = np.empty((*shape, scene.ccd.n_pixels), np.float32)
    slices = batch_slices(len(angles), scene.render.batch_frames)
    for b, strips in render_batches(scene, angles, cross_angle_rad=cross):
        out[slices[b]] = strips
    return out
