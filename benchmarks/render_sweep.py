"""Benchmark: the deterministic image against the Monte Carlo tracer on the preset sweep.

Usage::

    python benchmarks/render_sweep.py [--quick] [--stock]

``deterministic`` renders the preset's whole sweep (901 stage angles, with
:func:`render.sweep.render_sweep` in batches of ``render.batch_frames``) on the default
grid (:mod:`render.grid`). ``stochastic`` renders the same sweep with
``render.integrator = "stochastic"`` (the Sobol' light tracer, the default until the
grid) at the preset's 256 spp, in the same run. Both times include the tracer's setup
and the JIT compile.

Errors are measured at three stage angles against a reference: the deterministic
integrator on a 32x finer grid (64 aperture nodes, 4 chord nodes, 4096 disc steps).
Per-pixel error: |strip - reference| / the reference's peak, rms over the lit pixels and
its worst pixel; for the stochastic tracer over ``seeds`` seeds (its error is its noise).
Centroid: the stochastic tracer's noise is the standard deviation over seeds of the
noise-free centroid sum(i v) / sum(v); the deterministic one's error is its centroid
minus the reference's (its spread over seeds is zero: it has no seed).

The stochastic tracer is also measured at 4096 spp (its steady time per frame and its
errors), and its spp and sweep time at the deterministic integrator's per-pixel error are
extrapolated from the two measured spp (error ~ spp^k with the measured k; time per
frame linear in spp). Each contender runs in its own spawned process, so each peak
resident memory is its own. ``--stock`` adds Mitsuba's stock ``path`` integrator
(:mod:`render.stock`) at 256 and 4096 spp.

``--quick`` shrinks the sweep, the seeds and the reference so that the run takes well
under a minute (a smoke test); its numbers are not meant to be quoted.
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

#: Stage angles (deg) at which the errors are measured.
ERROR_ANGLES_DEG = (-0.8, 0.3, 0.8)


@dataclass(frozen=True)
class Sizes:
    """How much each contender renders.

    Attributes
    ----------
    sweep_count : sweep positions (None: the preset's)
    seeds : seeds of the stochastic tracer's errors at 256 spp (a quarter at 4096 spp)
    high_spp : the stochastic tracer's second spp
    timing_frames : frames of the steady per-frame timing at 256 and ``high_spp``
    reference : (aperture_nodes, chord_nodes, disc_steps) of the reference grid
    stock_seeds : seeds per error angle of each stock measurement (``--stock``)
    """

    sweep_count: int | None
    seeds: int
    high_spp: int
    timing_frames: int
    reference: tuple[int, int, int]
    stock_seeds: int


FULL = Sizes(sweep_count=None, seeds=32, high_spp=4096, timing_frames=128,
             reference=(64, 4, 4096), stock_seeds=128)
QUICK = Sizes(sweep_count=65, seeds=8, high_spp=1024, timing_frames=32,
              reference=(32, 3, 1024), stock_seeds=16)


def centroid(strips: np.ndarray) -> np.ndarray:
    """Noise-free centroid sum(i v) / sum(v) (pixels) of each strip of (..., n_pixels)."""
    v = np.asarray(strips, dtype=np.float64)
    return (v * np.arange(v.shape[-1])).sum(axis=-1) / v.sum(axis=-1)


def pixel_errors(strips: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """rms over lit pixels and worst pixel of |strips - ref| / peak(ref); strips (..., n, p)."""
    err = np.abs(np.asarray(strips, dtype=float) - ref) / ref.max(axis=-1, keepdims=True)
    lit = np.broadcast_to(ref > 0, err.shape)
    return float(np.sqrt(np.mean(err[lit] ** 2))), float(err.max())


def peak_rss_gib() -> float:
    """Peak resident memory of this process (GiB); ru_maxrss is in KiB on Linux."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def _scene(sizes: Sizes, integrator: str):
    from scenes.load import load_scene, replace

    # the geometric image (the rays), the one integrator against the other
    updates = {"render.integrator": integrator, "render.diffraction": False}
    if sizes.sweep_count is not None:
        updates["sweep.count"] = sizes.sweep_count
    return replace(load_scene("feng1987_mono"), updates)


def reference(sizes: Sizes) -> np.ndarray:
    """The reference strips (3, n_pixels) at :data:`ERROR_ANGLES_DEG` (runs in a child)."""
    from render.tracer import StripTracer
    from scenes.load import replace

    na, nv, ns = sizes.reference
    scene = replace(_scene(sizes, "deterministic"), {
        "render.aperture_nodes": na, "render.chord_nodes": nv, "render.disc_steps": ns})
    theta = np.deg2rad(ERROR_ANGLES_DEG)
    return StripTracer(scene).render(theta, np.arange(len(theta))).astype(np.float64)


def _sweep_seconds(scene) -> tuple[int, float]:
    from render.sweep import render_sweep

    start = time.perf_counter()
    strips = render_sweep(scene)  # batches of render.batch_frames, frame_index = arange
    return len(strips), time.perf_counter() - start


def _frame_seconds(tracer, frames: int) -> float:
    """Steady wall seconds per frame of ``tracer`` (after one untimed warm-up batch)."""
    angles = np.deg2rad(np.linspace(-1.2, 1.2, frames))
    tracer.render(angles[:64], np.arange(min(64, frames)))
    start = time.perf_counter()
    for b in range(0, frames, 64):
        tracer.render(angles[b:b + 64], np.arange(b, min(b + 64, frames)))
    return (time.perf_counter() - start) / frames


def run_deterministic(sizes: Sizes, ref: np.ndarray) -> dict:
    """Time the default grid's sweep and measure its errors (runs in a child process)."""
    from render.tracer import StripTracer

    scene = _scene(sizes, "deterministic")
    frames, sweep_s = _sweep_seconds(scene)
    theta = np.deg2rad(ERROR_ANGLES_DEG)
    runs = np.array([StripTracer(scene, seed=s).render(theta, np.arange(len(theta)))
                     for s in range(2)])
    rms, worst = pixel_errors(runs, ref)
    tracer = StripTracer(scene)
    return {"frames": frames, "sweep_s": sweep_s, "rays": tracer.image.traced_per_frame,
            "frame_s": _frame_seconds(tracer, sizes.timing_frames), "rms": rms,
            "worst": worst, "centroid": float(np.abs(centroid(runs[0]) - centroid(ref)).max()),
            "seed_spread": float(np.abs(runs[1] - runs[0]).max()), "rss_gib": peak_rss_gib()}


def run_stochastic(sizes: Sizes, ref: np.ndarray) -> dict:
    """Time today's tracer's sweep at 256 spp; its errors and steady frame time at two spp."""
    from render.tracer import StripTracer

    scene = _scene(sizes, "stochastic")
    frames, sweep_s = _sweep_seconds(scene)
    theta = np.deg2rad(ERROR_ANGLES_DEG)
    out = {"frames": frames, "sweep_s": sweep_s, "spp": [], "rms": [], "worst": [],
           "centroid": [], "frame_s": []}
    for spp, seeds in ((scene.render.spp, sizes.seeds),
                       (sizes.high_spp, max(4, sizes.seeds // 4))):
        runs = np.array([StripTracer(scene, spp=spp, seed=s).render(theta, np.arange(3))
                         for s in range(seeds)])
        rms, worst = pixel_errors(runs, ref)
        out["spp"].append(spp)
        out["rms"].append(rms)
        out["worst"].append(worst)
        out["centroid"].append(float(centroid(runs).std(axis=0, ddof=1).mean()))
        out["frame_s"].append(_frame_seconds(StripTracer(scene, spp=spp, seed=99),
                                             sizes.timing_frames))
    out["rss_gib"] = peak_rss_gib()
    return out


def run_stock(sizes: Sizes, ref: np.ndarray) -> dict:
    """Mitsuba's stock ``path`` integrator: time per frame and errors at 256 and 4096 spp."""
    from render.stock import stock_path_strips
    from scenes.load import load_scene

    scene = load_scene()
    theta = np.deg2rad(ERROR_ANGLES_DEG)
    stock_path_strips(scene, theta, spp=64, seed=2**20)  # JIT warm-up
    out = {"spp": [256, 4096], "frame_s": [], "rms": [], "centroid": []}
    for j, spp in enumerate(out["spp"]):
        angles = np.repeat(theta, sizes.stock_seeds)
        start = time.perf_counter()
        strips = stock_path_strips(scene, angles, spp=spp, seed=j * len(angles))
        out["frame_s"].append((time.perf_counter() - start) / len(angles))
        strips = strips.reshape(len(theta), sizes.stock_seeds, -1).transpose(1, 0, 2)
        out["rms"].append(pixel_errors(strips, ref)[0])
        out["centroid"].append(float(centroid(strips).std(axis=0, ddof=1).mean()))
    out["rss_gib"] = peak_rss_gib()
    return out


def in_child(fn, *args) -> dict:
    """Run ``fn(*args)`` in a fresh spawned process and return its result."""
    with mp.get_context("spawn").Pool(1) as pool:
        return pool.apply(fn, args)


def extrapolate(spp, frame_s, rms, target: float) -> dict:
    """The stochastic tracer at a per-pixel rms error ``target``, from two measured spp.

    Notes
    -----
    rms ~ spp^k through the two points (k near -1/2 for Monte Carlo); the time per frame
    t = a + b spp through the two measured frame times.
    """
    (s0, s1), (t0, t1), (e0, e1) = spp, frame_s, rms
    k = math.log(e1 / e0) / math.log(s1 / s0)
    spp_eq = s1 * (target / e1) ** (1 / k)
    b = (t1 - t0) / (s1 - s0)
    a = max(t0 - b * s0, 0.0)
    return {"k": k, "spp": spp_eq, "frame_s": a + b * spp_eq, "a": a, "b": b}


def report(det: dict, mc: dict, stock: dict | None, sizes: Sizes) -> str:
    """The side-by-side table."""
    n = det["frames"]
    eq = extrapolate(mc["spp"], mc["frame_s"], mc["rms"], det["rms"])
    cols = ["deterministic", f"stochastic {mc['spp'][0]}", f"stochastic {mc['spp'][1]}",
            "stoch. =det err*"]
    rows = [
        ("rays (paths) traced per frame", [det["rays"], mc["spp"][0] * 150, mc["spp"][1] * 150,
                            eq["spp"] * 150], "{:.3g}"),
        (f"sweep of {n} frames (s)", [det["sweep_s"], mc["sweep_s"],
                                      n * mc["frame_s"][1], n * eq["frame_s"]], "{:.4g}"),
        ("steady time per frame (ms)", [1e3 * det["frame_s"], 1e3 * mc["frame_s"][0],
                                        1e3 * mc["frame_s"][1], 1e3 * eq["frame_s"]],
         "{:.4g}"),
        ("per-pixel error, rms (of peak)", [det["rms"], *mc["rms"], det["rms"]], "{:.2e}"),
        ("worst pixel (of peak)", [det["worst"], *mc["worst"], None], "{:.2e}"),
        ("centroid: error / noise (px)", [det["centroid"], *mc["centroid"], None], "{:.2e}"),
        ("peak RSS (GiB)", [det["rss_gib"], mc["rss_gib"], mc["rss_gib"], None], "{:.3f}"),
    ]
    w0, w = 32, 17
    lines = [f"render sweep benchmark{' (--quick)' if sizes.sweep_count else ''}: "
             f"{n}-position sweep, {os.cpu_count()} CPU cores, "
             f"variant {os.environ.get('SUNSTRIP_VARIANT', 'default (llvm_ad_mono)')}",
             f"errors at {ERROR_ANGLES_DEG} deg against the deterministic integrator on a "
             f"{'x'.join(map(str, sizes.reference))} grid; stochastic over {sizes.seeds} "
             f"and {max(4, sizes.seeds // 4)} seeds", "",
             f"{'':{w0}}" + "".join(f"{c:>{w}}" for c in cols)]
    for label, values, fmt in rows:
        cells = ["-" if v is None else fmt.format(v) for v in values]
        lines.append(f"{label:{w0}}" + "".join(f"{c:>{w}}" for c in cells))
    lines += ["",
              f"time ratio, deterministic / stochastic {mc['spp'][0]} spp sweep (same run): "
              f"{det['sweep_s'] / mc['sweep_s']:.3f} (target <= 1.5)",
              f"the deterministic frames do not depend on the seed: largest difference "
              f"between two seeds {det['seed_spread']:.1e}",
              f"stochastic error ~ spp^{eq['k']:.3f} ({mc['spp'][0]} -> {mc['spp'][1]} spp)",
              f"* extrapolated: the stochastic tracer at the deterministic per-pixel rms "
              f"needs {eq['spp']:.3g} spp, {n * eq['frame_s'] / det['sweep_s']:.3g}x the "
              f"deterministic sweep time (frame time a + b spp, a = {eq['a']:.3g} s, "
              f"b = {eq['b']:.3g} s per spp)",
              f"sweep times: the first two columns measured (the tracer's setup and JIT "
              f"compile included), the others {n} x the steady time per frame (after a "
              f"warm-up batch)"]
    if stock:
        lines += ["", "stock path integrator: " + ", ".join(
            f"{s} spp {1e3 * t:.3g} ms/frame, per-pixel rms {e:.2e}, centroid noise {c:.3g} px"
            for s, t, e, c in zip(stock["spp"], stock["frame_s"], stock["rms"],
                                  stock["centroid"], strict=True))
            + f", peak RSS {stock['rss_gib']:.3f} GiB"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Parse the command line, run the contenders, print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (smoke test)")
    parser.add_argument("--stock", action="store_true", help="also Mitsuba's stock path")
    args = parser.parse_args(argv)
    sizes = QUICK if args.quick else FULL
    ref = in_child(reference, sizes)
    det = in_child(run_deterministic, sizes, ref)
    mc = in_child(run_stochastic, sizes, ref)
    stock = in_child(run_stock, sizes, ref) if args.stock else None
    print(report(det, mc, stock, sizes))


if __name__ == "__main__":
    main()
