"""Process set-up for render workers (trade studies on Dask): Mitsuba once, one thread.

A worker process that renders calls :func:`init_worker` before its first render; later
calls return at once. With one Dr.Jit thread per worker process, N workers use N cores
and a study's speed-up follows the number of workers.
"""

from __future__ import annotations

from functools import cache

import numpy as np

from render.variant import describe, use_variant
from scenes.schema import Scene


@cache
def init_worker(threads: int = 1, variant: str | None = None) -> dict[str, str]:
    """Select the Mitsuba variant and cap Dr.Jit's thread pool (once per process).

    Returns the variant and versions (:func:`render.variant.describe`).
    """
    use_variant(variant)
    import drjit as dr

    if threads > 0:
        dr.set_thread_count(threads)
    return describe()


def render_strips(scene: Scene, angles_rad: np.ndarray, spp: int, seed: int) -> np.ndarray:
    """Detector-noise-free strips (n, n_pixels) float32 of ``scene`` at ``angles_rad``
    (W m^-2 nm^-1).

    The Mitsuba path (:func:`render.sweep.render_sweep`, band or monochrome) with the
    given Monte Carlo samples per pixel and seed (the scene's integrator decides what they
    drive: the stray light, and the image too if it is ``"stochastic"``).
    """
    from render.sweep import render_sweep
    from scenes.load import replace

    init_worker()
    sc = replace(scene, {"render.spp": int(spp), "render.seed": int(seed)}, source="trade")
    return render_sweep(sc, np.asarray(angles_rad, dtype=float))
