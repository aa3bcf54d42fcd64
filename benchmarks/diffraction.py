"""Benchmark: the default (diffracted) render against the geometric one, same run.

Usage::

    python benchmarks/diffraction.py [--repeats 3] [--count 901]

Each contender renders the preset's sweep (``--count`` stage angles over +-1.2 deg,
:func:`render.sweep.render_sweep`) in its own spawned process, so its time includes the
tracer's set-up and the JIT compile, as a user's render does; ``--repeats`` runs of
each, alternating, and the minimum and median are printed. ``geometric`` is
``render.diffraction = false`` (the deterministic integrator before wave optics, 16
aperture nodes); ``diffracted`` the default (the centroid image on 1/16-pixel bins with
4 aperture nodes, each frame's pupil fan of 2048 rays, its LSF by FFT, the
convolution), for the fast monochrome variant and for the reference, the band preset (8
wavelength samples, each its own LSF).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _render(preset: str, count: int, diffraction: bool) -> float:
    from render.sweep import render_sweep
    from scenes.load import load_scene, replace

    scene = replace(load_scene(preset), {"render.diffraction": diffraction})
    angles = np.deg2rad(np.linspace(-1.2, 1.2, count))
    start = time.perf_counter()
    render_sweep(scene, angles)
    return time.perf_counter() - start


def in_child(*args) -> float:
    with mp.get_context("spawn").Pool(1) as pool:
        return pool.apply(_render, args)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--count", type=int, default=901)
    args = parser.parse_args(argv)
    presets = ["feng1987_mono", "feng1987"]
    print(f"{'preset':16} {'contender':11} {'min s':>7} {'median s':>9} {'runs':>24}")
    for preset in presets:
        times: dict[bool, list[float]] = {False: [], True: []}
        for _ in range(args.repeats):
            for diffraction in (False, True):
                times[diffraction].append(in_child(preset, args.count, diffraction))
        for diffraction, name in ((False, "geometric"), (True, "diffracted")):
            t = times[diffraction]
            runs = " ".join(f"{x:.2f}" for x in t)
            print(f"{preset:16} {name:11} {min(t):7.2f} {statistics.median(t):9.2f} {runs:>24}")
        ratio = min(times[True]) / min(times[False])
        print(f"{preset:16} diffracted / geometric (minimum): {ratio:.2f}x "
              f"({args.count} frames)")


if __name__ == "__main__":
    main()
