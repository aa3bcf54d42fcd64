"""Benchmark: cost per frame of each added physical effect against the monochrome
single-axis frame, measured in one run (the preset, its default spp and grid, 64-frame
batches), for the deterministic image (the default) and the stochastic one side by side.

Usage: python benchmarks/effects.py

Stray light stays Monte Carlo under both integrators (at the preset's spp); a band frame
renders each wavelength sample's image on the whole grid (deterministic) or shares the
spp among the samples (stochastic).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from render.sweep import render_sweep
from scenes.load import load_scene, replace

N_FRAMES = 192


def per_frame_s(scene, repeats: int = 3) -> tuple[float, float]:
    """(setup + first sweep, best steady sweep) seconds per frame."""
    angles = np.deg2rad(np.linspace(-1.0, 1.0, N_FRAMES))
    t0 = time.perf_counter()
    render_sweep(scene, angles)
    first = (time.perf_counter() - t0) / N_FRAMES
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        render_sweep(scene, angles)
        best = min(best, time.perf_counter() - t0)
    return first, best / N_FRAMES


def main() -> int:
    base = load_scene("feng1987_mono")
    cases = [
        ("monochrome, one axis (baseline)", base),
        ("two axes (both channels)", replace(base, {"ccd.channels": "xy"})),
        ("band 450-1000 nm, 8 samples, same spp", replace(base, {"spectrum.kind": "band"})),
        ("misaligned (lens and CCD tilted, decentred)", replace(base, {
            "misalignment.lens_tilt_deg": 0.5, "misalignment.lens_decentre_um": 20.0,
            "misalignment.ccd_tilt_deg": 1.0, "misalignment.ccd_rotation_deg": 2.0})),
        ("solar distance from a date (perihelion)", replace(base, {"sun.date": "2026-01-03"})),
        ("stray light: the lens's two-bounce ghost", replace(base, {"stray.lens_ghosts": True})),
        ("CCD window and its two ghosts", replace(base, {"stray.ccd_window": True,
                                                         "stray.window_ghosts": True})),
        ("housing walls (diffuse) + CCD scatter", replace(base, {"stray.housing": True,
                                                                 "stray.ccd_scatter": 0.02})),
        ("Earth albedo, limb in the field", replace(base, {"stray.earth_albedo": 0.3,
                                                           "stray.earth_angle_deg": 63.8})),
        ("sunspot (1 % of the disc)", replace(base, {"sun.sunspot_area_fraction": 0.01})),
    ]
    integrators = ("deterministic", "stochastic")
    rows = [(name, *(per_frame_s(replace(sc, {"render.integrator": i}))[1] for i in integrators))
            for name, sc in cases]
    ref = rows[0][1:]
    print(f"effects benchmark: {N_FRAMES} frames, spp {base.render.spp}, grid "
          f"{base.render.aperture_nodes} x {base.render.chord_nodes} x "
          f"{base.render.disc_steps}, 2-core machine (render_sweep builds its tracer each "
          "time; best steady sweep of 3 after a first one that also compiles the kernels)")
    print(f"{'effect':<46}{'determ. ms/frame':>18}{'x baseline':>12}{'stoch. ms/frame':>17}"
          f"{'x baseline':>12}{'det / stoch':>13}")
    for name, det, mc in rows:
        print(f"{name:<46}{1e3 * det:>18.2f}{det / ref[0]:>12.2f}{1e3 * mc:>17.2f}"
              f"{mc / ref[1]:>12.2f}{det / mc:>13.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
