"""Benchmark: our StripTracer against Mitsuba's stock ``path`` integrator on the preset sweep.

Usage::

    python benchmarks/render_sweep.py [--quick]

``ours`` renders the preset's whole sweep (901 stage angles, with
:func:`render.sweep.render_sweep`: :class:`render.tracer.StripTracer` in batches of
``render.batch_frames``) at the preset's spp and measures its render-induced centroid
noise: the standard deviation over seeds of the noise-free centroid sum(i v) / sum(v)
(pixels) at three stage angles, averaged over the angles. ``stock`` measures the time per
frame and the same centroid noise of :func:`render.stock.stock_path_strips` at two spp,
checks that the noise falls as spp^-1/2, and extrapolates the spp and the sweep time it
would need to match our noise, and the noise it reaches in our time. Each contender runs
in its own spawned process, so each peak resident memory is its own.

``--quick`` shrinks the sweep, the seeds and the spp so that the run takes well under a
minute (a smoke test); its numbers are not meant to be quoted.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import os
import resource
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

#: Stage angles (deg) at which the centroid noise is measured.
NOISE_ANGLES_DEG = (-0.8, 0.3, 0.8)


@dataclass(frozen=True)
class Sizes:
    """How much each contender renders.

    Attributes
    ----------
    sweep_count : sweep positions for ours (None: the preset's)
    ours_seeds : seeds of our noise estimate
    stock_spp : the two spp of the stock measurements (low, high)
    stock_seeds : seeds per noise angle of each stock measurement
    """

    sweep_count: int | None
    ours_seeds: int
    stock_spp: tuple[int, int]
    stock_seeds: int


FULL = Sizes(sweep_count=None, ours_seeds=32, stock_spp=(256, 4096), stock_seeds=128)
QUICK = Sizes(sweep_count=65, ours_seeds=8, stock_spp=(64, 256), stock_seeds=16)


def centroid(strips: np.ndarray) -> np.ndarray:
    """Noise-free centroid sum(i v) / sum(v) (pixels) of each strip of (n, n_pixels)."""
    v = np.asarray(strips, dtype=np.float64)
    return (v * np.arange(v.shape[1])).sum(axis=1) / v.sum(axis=1)


def peak_rss_gib() -> float:
    """Peak resident memory of this process (GiB); ru_maxrss is in KiB on Linux."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def run_ours(sizes: Sizes) -> dict:
    """Time our sweep and measure our centroid noise (runs in a child process).

    Returns
    -------
    dict
        ``frames``, ``spp``, ``sweep_s`` (wall seconds, tracer setup and JIT compile
        included), ``sigma_px`` (centroid noise, pixels, mean over the noise angles),
        ``rss_gib``.
    """
    from render.sweep import render_sweep
    from render.tracer import StripTracer
    from scenes.load import load_scene, replace

    scene = load_scene()
    if sizes.sweep_count is not None:
        scene = replace(scene, {"sweep.count": sizes.sweep_count})
    start = time.perf_counter()
    strips = render_sweep(scene)  # batches of render.batch_frames, frame_index = arange
    sweep_s = time.perf_counter() - start

    theta = np.deg2rad(NOISE_ANGLES_DEG)
    cents = np.array([centroid(StripTracer(scene, seed=s).render(theta, np.arange(len(theta))))
                      for s in range(sizes.ours_seeds)])
    return {"frames": len(strips), "spp": scene.render.spp, "sweep_s": sweep_s,
            "sigma_px": float(cents.std(axis=0, ddof=1).mean()), "rss_gib": peak_rss_gib()}


def run_stock(sizes: Sizes) -> dict:
    """Time the stock ``path`` baseline and measure its centroid noise at two spp.

    Returns
    -------
    dict
        ``spp`` (the two values), ``frame_s`` (wall seconds per frame at each),
        ``sigma_px`` (centroid noise at each, pixels, mean over the noise angles),
        ``rss_gib``.
    """
    from render.stock import stock_path_strips
    from scenes.load import load_scene

    scene = load_scene()
    theta = np.deg2rad(NOISE_ANGLES_DEG)
    stock_path_strips(scene, theta, spp=sizes.stock_spp[0], seed=2**20)  # JIT warm-up
    frame_s, sigma = [], []
    for j, spp in enumerate(sizes.stock_spp):
        angles = np.repeat(theta, sizes.stock_seeds)
        start = time.perf_counter()
        strips = stock_path_strips(scene, angles, spp=spp, seed=j * len(angles))
        frame_s.append((time.perf_counter() - start) / len(angles))
        cents = centroid(strips).reshape(len(theta), sizes.stock_seeds)
        sigma.append(float(cents.std(axis=1, ddof=1).mean()))
    return {"spp": list(sizes.stock_spp), "frame_s": frame_s, "sigma_px": sigma,
            "rss_gib": peak_rss_gib()}


def in_child(fn, sizes: Sizes) -> dict:
    """Run ``fn(sizes)`` in a fresh spawned process and return its result."""
    with mp.get_context("spawn").Pool(1) as pool:
        return pool.apply(fn, (sizes,))


def report(ours: dict, stock: dict, sizes: Sizes) -> str:
    """The side-by-side table.

    Notes
    -----
    Extrapolations assume sigma proportional to spp^-1/2 (from the higher measured spp)
    and a frame time t(spp) = a + b spp through the two measured points.
    """
    n = ours["frames"]
    (s_lo, s_hi), (t_lo, t_hi), (g_lo, g_hi) = stock["spp"], stock["frame_s"], stock["sigma_px"]
    exponent = math.log(g_hi / g_lo) / math.log(s_hi / s_lo)
    b = (t_hi - t_lo) / (s_hi - s_lo)
    a = max(t_lo - b * s_lo, 0.0)
    g_ours, t_ours = ours["sigma_px"], ours["sweep_s"]
    spp_eq = s_hi * (g_hi / g_ours) ** 2
    sweep_eq = n * (a + b * spp_eq)
    spp_t = (t_ours / n - a) / b
    g_t = g_hi * math.sqrt(s_hi / spp_t) if spp_t > 0 else math.inf

    cols = ["ours", f"stock {s_lo}", f"stock {s_hi}", "stock=our noise*", "stock=our time*"]
    rows = [
        ("spp (paths per pixel)", [ours["spp"], s_lo, s_hi, spp_eq, spp_t], "{:.0f}"),
        ("time per frame (s)", [t_ours / n, t_lo, t_hi, sweep_eq / n, t_ours / n], "{:.4g}"),
        (f"sweep of {n} frames (s)", [t_ours, n * t_lo, n * t_hi, sweep_eq, t_ours], "{:.4g}"),
        ("centroid noise (px, 1 sigma)", [g_ours, g_lo, g_hi, g_ours, g_t], "{:.3g}"),
        ("peak RSS (GiB)", [ours["rss_gib"], stock["rss_gib"], stock["rss_gib"], None, None],
         "{:.3f}"),
    ]
    w0, w = 30, 17
    lines = [f"render sweep benchmark{' (--quick)' if sizes.sweep_count else ''}: "
             f"{n}-position sweep, {os.cpu_count()} CPU cores, "
             f"variant {os.environ.get('SUNSTRIP_VARIANT', 'default (llvm_ad_mono)')}",
             f"noise: std over seeds of the centroid at {NOISE_ANGLES_DEG} deg, mean of the "
             f"angles; ours {sizes.ours_seeds} seeds, stock {sizes.stock_seeds} seeds per angle",
             "", f"{'':{w0}}" + "".join(f"{c:>{w}}" for c in cols)]
    for label, values, fmt in rows:
        cells = ["-" if v is None else fmt.format(v) for v in values]
        lines.append(f"{label:{w0}}" + "".join(f"{c:>{w}}" for c in cells))
    lines += ["",
              f"stock noise exponent: sigma ~ spp^{exponent:.3f} (ideal -0.5), "
              f"{s_lo} -> {s_hi} spp",
              f"speed ratio at equal precision (stock / ours, extrapolated*): "
              f"{sweep_eq / t_ours:.3g}",
              f"precision at equal time: stock {g_t:.3g} px vs ours {g_ours:.3g} px "
              f"({g_t / g_ours:.3g}x noisier, extrapolated*)",
              "* extrapolated: sigma ~ spp^-1/2 from the higher measured spp; frame time "
              f"t = a + b spp through the measured points (a = {a:.3g} s, "
              f"b = {b:.3g} s per spp)",
              "ours: sweep time includes tracer setup and JIT compile; "
              "stock: per-frame time after a warm-up render"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Parse the command line, run both contenders, print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (smoke test)")
    sizes = QUICK if parser.parse_args(argv).quick else FULL
    ours = in_child(run_ours, sizes)
    stock = in_child(run_stock, sizes)
    print(report(ours, stock, sizes))


if __name__ == "__main__":
    main()
