"""Benchmark: `sunstrip expose` throughput and memory, against a plain per-frame baseline.

Prints, side by side in one run:

* the streaming exposure (``sunstrip.expose_job.run_expose``, worker processes, memory
  maps) of a synthetic dataset of N frames x K realizations: strips per second and the
  peak resident memory of the whole process tree, for two dataset sizes (memory must not
  grow with the size);
* the baseline: the textbook per-frame loop, one ``SeedSequence`` and Generator per
  frame and realization, exact Poisson shot noise plus Gaussian read noise, on a sample of
  frames.

Usage: python benchmarks/expose.py [--quick]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from detector.model import conversion
from detector.noise import FRAME_BLOCK, expose_block
from render.tracer import StripTracer
from scenes.load import config_hash, load_scene, replace
from sunstrip.dataset import atomic_write_json
from sunstrip.expose_job import run_expose
from sunstrip.exr_stream import ExrRowWriter
from sunstrip.render_job import FRAMES, MANIFEST, render_manifest


def _make_dataset(out: Path, n_frames: int, seed_strips: np.ndarray, scene) -> None:
    """A run directory of n_frames strips cycled from real rendered ones (streamed)."""
    out.mkdir(parents=True, exist_ok=True)
    h = config_hash(scene)
    with ExrRowWriter(out / FRAMES, seed_strips.shape[1], n_frames, {"irradiance": np.float32},
                      {"sunstrip_config_hash": h}) as w:
        for start in range(0, n_frames, 65536):
            n = min(65536, n_frames - start)
            idx = np.arange(start, start + n) % len(seed_strips)
            w.write_rows({"irradiance": seed_strips[idx]})
    angles = np.zeros(n_frames)
    manifest = render_manifest(scene, h, angles, 0.0)
    atomic_write_json(out / MANIFEST, manifest)


def _peak_rss_gib() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return max(own, kids) / 2**20


def baseline_strips_per_s(strips: np.ndarray, scene, n: int) -> float:
    """Per frame and realization: a SeedSequence, a Generator, Poisson + read noise."""
    det = scene.detector
    conv = conversion(det, scene.ccd, scene.sun.wavelength_nm)
    t0 = time.perf_counter()
    for f in range(n):
        rng = np.random.default_rng(np.random.SeedSequence(0, spawn_key=(f, 0)))
        mean_e = (strips[f % len(strips)] * conv.response_dn + conv.dark_dn) * det.gain_e_per_dn
        e = rng.poisson(mean_e) + det.read_noise_e * rng.standard_normal(mean_e.size)
        e = np.minimum(e, det.full_well_e)
        dn = np.clip(np.rint(det.bias_dn + e / det.gain_e_per_dn), 0, 2**det.adc_bits - 1)
        dn.astype(np.uint32)
    return n / (time.perf_counter() - t0)


def _compute_task(args) -> int:
    strips, conv, block, k = args
    expose_block(strips, conv, noise_seed=3, block=block, realizations=k)
    return strips.shape[0] * k


def compute_only_strips_per_s(strips: np.ndarray, scene, n_blocks: int, k: int) -> float:
    """The detector alone (no files): blocks of FRAME_BLOCK frames over 2 processes."""
    conv = conversion(scene.detector, scene.ccd, scene.sun.wavelength_nm)
    block = strips[np.arange(FRAME_BLOCK) % len(strips)]
    tasks = [(block, conv, b, k) for b in range(n_blocks)]
    with mp.get_context("fork").Pool(2) as pool:
        pool.map(_compute_task, tasks[:2])  # warm up
        t0 = time.perf_counter()
        done = sum(pool.map(_compute_task, tasks))
    return done / (time.perf_counter() - t0)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    args = p.parse_args(argv)
    scene = load_scene()
    scene = replace(scene, {"render.spp": 16})
    strips = StripTracer(scene).render(np.deg2rad(np.linspace(-1.2, 1.2, 97)), np.arange(97))
    sizes = [(20_000, 5), (100_000, 10)] if not args.quick else [(4_000, 2), (8_000, 2)]
    rows = []
    tmp = Path(tempfile.mkdtemp(prefix="sunstrip-bench-"))
    try:
        for n_frames, k in sizes:
            out = tmp / f"run{n_frames}"
            _make_dataset(out, n_frames, strips, scene)
            t0 = time.perf_counter()
            run_expose(out, realizations=k, noise_seed=1)
            wall = time.perf_counter() - t0
            size_gib = (out / "exposed.exr").stat().st_size / 2**30
            rows.append((f"streaming, {n_frames} x {k}", n_frames * k / wall, wall,
                         _peak_rss_gib(), size_gib))
            shutil.rmtree(out)
        n_blocks = 8 if args.quick else 200
        rate = compute_only_strips_per_s(strips, scene, n_blocks, 10)
        rows.append((f"detector only, {n_blocks * FRAME_BLOCK} x 10", rate,
                     n_blocks * FRAME_BLOCK * 10 / rate, float("nan"), float("nan")))
        n_base = 2_000 if args.quick else 20_000
        rate = baseline_strips_per_s(strips, scene, n_base)
        rows.append((f"baseline loop, {n_base} x 1", rate, n_base / rate, float("nan"),
                     float("nan")))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print("expose benchmark (2-core machine; strips of 150 pixels; target >= 1e6 strips/s)")
    print(f"{'contender':<28}{'strips/s':>14}{'wall s':>10}{'peak RSS GiB':>14}{'file GiB':>10}")
    for name, rate, wall, rss, size in rows:
        print(f"{name:<28}{rate:>14.4g}{wall:>10.2f}{rss:>14.3f}{size:>10.3f}")
    print(f"speed-up of streaming over the baseline loop: {rows[1][1] / rows[-1][1]:.1f}x")
    print("peak RSS is the maximum over this process and its worker processes; the render "
          "of the seed strips is included in it.\nstreaming = read frames.exr, expose, write "
          "exposed.exr (dn + flags, 1208 B per strip) and fsync it; detector only = the same "
          "arithmetic and random draws on 2 processes, no files")
    return 0


if __name__ == "__main__":
    sys.exit(main())
