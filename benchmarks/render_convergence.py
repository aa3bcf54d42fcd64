"""Convergence of both integrators, and the default grid against a converged Monte Carlo.

Usage::

    python benchmarks/render_convergence.py [--quick] [--out docs/render_convergence.png]

Part 1 (the plot): the preset's per-pixel error (rms over lit pixels, over the peak)
and centroid error against the rays traced per frame, at three stage angles, for the
deterministic integrator on a ladder of grids and for the stochastic tracer at spp from
16 to 16384 (its error over several seeds). The reference is the deterministic
integrator on a 64 x 4 x 4096 grid.

Part 2 (the table): the default grid against a converged stochastic render of each
preset (``feng1987_mono``, ``feng1987`` (the band), ``feng1987_2axis`` with cross angles), the mean
of 4 seeds at 65536 spp: the worst pixel over the peak and the centroid difference, next
to the reference's own noise (the standard error of the mean over its seeds).

``--quick`` shrinks everything to a smoke test; its numbers are not meant to be quoted.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.render_sweep import ERROR_ANGLES_DEG, centroid, pixel_errors

#: Deterministic grids of the ladder: (aperture nodes, chord nodes, disc steps).
LADDER = ((2, 1, 16), (4, 1, 32), (4, 2, 64), (8, 2, 64), (8, 2, 128), (16, 2, 128),
          (16, 2, 256), (32, 2, 512), (32, 4, 1024))
#: Monte Carlo samples per pixel of the stochastic curve, and seeds at each.
STOCHASTIC_SPP = (16, 64, 256, 1024, 4096, 16384)
STOCHASTIC_SEEDS = 8
#: Cross angles (deg) of the two-axis preset's frames in part 2.
CROSS_DEG = (0.6, -1.0, 0.2)


def _grid(scene, na: int, nv: int, ns: int):
    from scenes.load import replace

    return replace(scene, {"render.aperture_nodes": na, "render.chord_nodes": nv,
                           "render.disc_steps": ns, "render.integrator": "deterministic"})


def ladder(quick: bool) -> dict:
    """Errors of both integrators against the fine reference (the plot's data)."""
    from render.tracer import StripTracer
    from scenes.load import load_scene, replace

    scene = replace(load_scene("feng1987_mono"), {"render.diffraction": False})  # the rays
    theta = np.deg2rad(ERROR_ANGLES_DEG)
    ref = StripTracer(_grid(scene, *((32, 3, 1024) if quick else (64, 4, 4096)))).render(
        theta, np.arange(3)).astype(float)
    rows = {"deterministic": [], "stochastic": []}
    for na, nv, ns in LADDER[:5] if quick else LADDER:
        tracer = StripTracer(_grid(scene, na, nv, ns))
        strips = tracer.render(theta, np.arange(3))
        rms, worst = pixel_errors(strips, ref)
        rows["deterministic"].append((tracer.image.traced_per_frame, rms, worst,
                                      float(np.abs(centroid(strips) - centroid(ref)).max()),
                                      f"{na}x{nv}x{ns}"))
    mc = replace(scene, {"render.integrator": "stochastic"})
    for spp in STOCHASTIC_SPP[:3] if quick else STOCHASTIC_SPP:
        runs = np.array([StripTracer(mc, spp=spp, seed=s).render(theta, np.arange(3))
                         for s in range(STOCHASTIC_SEEDS)])
        rms, worst = pixel_errors(runs, ref)
        err = np.sqrt(np.mean((centroid(runs) - centroid(ref)) ** 2))
        rows["stochastic"].append((spp * scene.ccd.n_pixels, rms, worst, float(err),
                                   f"{spp} spp"))
    return rows


def figure(rows: dict):
    """Two panels: per-pixel error and centroid error against rays per frame."""
    from matplotlib.figure import Figure

    from report.plots import style_axes

    fig = Figure(figsize=(10.0, 4.0), layout="constrained")
    axes = fig.subplots(1, 2)
    for name, marker, colour in (("deterministic", "o-", "C0"), ("stochastic", "s--", "C1")):
        data = np.array([r[:4] for r in rows[name]], dtype=float)
        axes[0].loglog(data[:, 0], data[:, 1], marker, color=colour, label=f"{name}: rms")
        axes[0].loglog(data[:, 0], data[:, 2], marker, color=colour, alpha=0.35,
                       label=f"{name}: worst pixel")
        axes[1].loglog(data[:, 0], data[:, 3], marker, color=colour, label=name)
    for ax, target in ((axes[0], 1e-3), (axes[1], 1e-4)):
        ax.axhline(target, color="grey", linewidth=0.8, linestyle=":")
    for name, label, text in (("deterministic", "16x2x256", "default grid"),
                              ("stochastic", "256 spp", "256 spp (the old default)")):
        for r in rows[name]:
            if r[4] == label:
                axes[0].annotate(text, (r[0], r[1]), textcoords="offset points",
                                 xytext=(-30, -14), fontsize="small")
    style_axes(axes[0], "rays traced per frame", "per-pixel error / peak",
               "per pixel (dotted: 1e-3)", legend=True)
    style_axes(axes[1], "rays traced per frame", "centroid error (px; stochastic: rms)",
               "centroid (dotted: 1e-4)", legend=True)
    fig.suptitle("feng1987 preset, stage angles -0.8, 0.3, 0.8 deg: error against a "
                 "64 x 4 x 4096 grid", fontsize="medium")
    return fig


def converged(quick: bool) -> list[tuple]:
    """The default grid of each preset against a converged stochastic render."""
    from render.sweep import make_tracer
    from scenes.load import load_scene, replace

    spp, seeds = (4096, 2) if quick else (65536, 4)
    theta = np.deg2rad(ERROR_ANGLES_DEG)
    out = []
    for name in ("feng1987_mono", "feng1987", "feng1987_2axis"):
        scene = replace(load_scene(name), {"render.diffraction": False})   # the rays
        channels = ("x", "y") if scene.ccd.channels == "xy" else ("x",)
        cross = np.deg2rad(CROSS_DEG) if scene.ccd.channels == "xy" else 0.0
        band = scene.spectrum.samples if scene.spectrum.kind == "band" else 1
        det_tracer = make_tracer(scene)
        for ch in channels:
            det = det_tracer.render(theta, np.arange(3), cross, ch).astype(float)
            start = time.perf_counter()
            runs = np.array([make_tracer(replace(scene, {
                "render.integrator": "stochastic", "render.spp": spp * band,
                "render.seed": 1000 + s})).render(theta, np.arange(3), cross, ch)
                for s in range(seeds)], dtype=float)
            mean = runs.mean(0)
            peak = mean.max(axis=1)
            se = runs.std(0, ddof=1).max(axis=1) / np.sqrt(seeds) / peak
            worst = (np.abs(det - mean).max(axis=1) / peak)
            c = centroid(runs)
            dc = np.abs(centroid(det) - c.mean(0))
            se_c = c.std(0, ddof=1) / np.sqrt(seeds)
            out.append((f"{name} {ch}", float(worst.max()), float(se.max()),
                        float(dc.max()), float(se_c.max()), time.perf_counter() - start))
    return out


def main(argv: list[str] | None = None) -> None:
    """Measure, save the plot, print both tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (smoke test)")
    parser.add_argument("--out", type=Path, default=Path("docs/render_convergence.png"))
    args = parser.parse_args(argv)
    from report.plots import save_figure

    rows = ladder(args.quick)
    save_figure(figure(rows), args.out)
    print(f"convergence (errors at {ERROR_ANGLES_DEG} deg, against the deterministic "
          f"integrator on its finest grid; plot: {args.out})")
    print(f"{'':12}{'grid / spp':>14}{'rays/frame':>12}{'rms/peak':>11}{'worst/peak':>12}"
          f"{'centroid px':>13}")
    for name in rows:
        for rays, rms, worst, cen, label in rows[name]:
            print(f"{name:12}{label:>14}{rays:>12.3g}{rms:>11.2e}{worst:>12.2e}{cen:>13.2e}")
    print("\ndefault grid against a converged stochastic render (mean of the seeds; "
          "the reference's own noise beside each difference)")
    print(f"{'':22}{'worst/peak':>12}{'its noise':>11}{'centroid px':>13}{'its noise':>11}"
          f"{'time s':>8}")
    for label, worst, se, dc, se_c, secs in converged(args.quick):
        print(f"{label:22}{worst:>12.2e}{se:>11.2e}{dc:>13.2e}{se_c:>11.2e}{secs:>8.0f}")


if __name__ == "__main__":
    main()
