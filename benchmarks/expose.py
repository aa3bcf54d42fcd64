"""Benchmark: `sunstrip expose` throughput and memory, side by side with its baselines.

Prints, in one run, on synthetic datasets of N frames x K realizations cycled from real
rendered strips:

* ``expose`` end to end (``sunstrip.expose_job.run_expose``: 2 worker processes, memory
  maps, the two-part exposed.exr), durable (fsync before the rename, the default) and
  page-cache only (``durable=False``): strips per second (best and median of the repeats)
  and the peak resident memory of the process tree, for two dataset sizes (memory must
  not grow with the size);
* the disk: the same number of bytes written and fsynced by one ``write`` (the ceiling
  of any durable writer of that file);
* the detector alone (no files) on 2 processes;
* the normal deviates: ``Generator.standard_normal`` (numpy's ziggurat) against
  :func:`detector.noise.standard_normal` (Box-Muller on raw bits);
* the textbook per-frame loop: one ``SeedSequence`` and Generator per frame and
  realization, exact Poisson shot noise plus Gaussian read noise.

* the page cache: the same bytes written by 2 processes with ``pwrite`` (no compute, no
  fsync), the floor of the kernel's cost for that file.

Every timed run starts from a quiet page cache (``os.sync``) and writes a new file. One
untimed run per dataset comes first: on this virtual machine the first gigabyte a process
tree writes costs ~10x the next (the host backs the guest's fresh pages); the page-cache
row shows that spread too.

Usage: python benchmarks/expose.py [--quick] [--repeats R] [--large]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import resource
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from detector.model import conversion
from detector.noise import FRAME_BLOCK, expose_block, standard_normal
from render.tracer import StripTracer
from scenes.load import config_hash, load_scene, replace
from sunstrip.dataset import atomic_write_json
from sunstrip.expose_job import EXPOSED, run_expose
from sunstrip.exr_write import ExrRowWriter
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
    atomic_write_json(out / MANIFEST, render_manifest(scene, h, np.zeros(n_frames), 0.0))


def _peak_rss_gib() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return max(own, kids) / 2**20


def expose_rates(out: Path, k: int, durable: bool, repeats: int) -> tuple[list[float], int]:
    """Strips/s of each repeat (each into a fresh exposed.exr) and the file's size."""
    n_frames = None
    rates, size = [], 0
    for _ in range(repeats):
        (out / EXPOSED).unlink(missing_ok=True)
        os.sync()
        t0 = time.perf_counter()
        manifest = run_expose(out, realizations=k, noise_seed=1, workers=2, durable=durable)
        wall = time.perf_counter() - t0
        n_frames = manifest["n_frames"]
        rates.append(n_frames * k / wall)
        size = (out / EXPOSED).stat().st_size
    return rates, size


def disk_rates(directory: Path, nbytes: int, repeats: int) -> list[float]:
    """Bytes/s of writing ``nbytes`` (random, in 64 MiB writes) and fsyncing them."""
    block = np.random.default_rng(0).integers(0, 256, 64 << 20, dtype=np.uint8).tobytes()
    rates = []
    for _ in range(repeats):
        path = directory / "disk.bin"
        path.unlink(missing_ok=True)
        os.sync()
        t0 = time.perf_counter()
        with open(path, "wb") as f:
            left = nbytes
            while left > 0:
                f.write(block[:min(left, len(block))])
                left -= len(block)
            f.flush()
            os.fsync(f.fileno())
        rates.append(nbytes / (time.perf_counter() - t0))
        path.unlink()
    return rates


def _pwrite_task(args) -> None:
    path, chunk, blocks = args
    fd = os.open(path, os.O_WRONLY)
    try:
        for i in blocks:
            os.pwrite(fd, chunk, i * len(chunk))
    finally:
        os.close(fd)


def page_cache_rates(directory: Path, nbytes: int, repeats: int) -> list[float]:
    """Bytes/s of 2 processes pwriting ``nbytes`` in 1.5 MiB chunks (a preallocated file)."""
    chunk = np.random.default_rng(0).integers(0, 256, 3 << 19, dtype=np.uint8).tobytes()
    n = -(-nbytes // len(chunk))
    path = directory / "cache.bin"
    rates = []
    with mp.get_context("fork").Pool(2) as pool:
        for _ in range(repeats):
            path.unlink(missing_ok=True)
            os.sync()
            with open(path, "wb") as f:
                os.posix_fallocate(f.fileno(), 0, n * len(chunk))
            t0 = time.perf_counter()
            pool.map(_pwrite_task, [(str(path), chunk, range(k, n, 2)) for k in (0, 1)])
            rates.append(n * len(chunk) / (time.perf_counter() - t0))
    path.unlink()
    return rates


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


def normal_ns(n: int = FRAME_BLOCK * 150, repeats: int = 300) -> tuple[float, float]:
    """ns per deviate: numpy's ziggurat (float32) and the Box-Muller of detector.noise."""
    rng = np.random.Generator(np.random.SFC64(1))
    z = np.empty(n, np.float32)
    out = []
    for draw in (lambda: rng.standard_normal(out=z, dtype=np.float32),
                 lambda: standard_normal(rng, n, out=z)):
        draw()
        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            for _ in range(repeats):
                draw()
            best = min(best, (time.perf_counter() - t0) / repeats / n * 1e9)
        out.append(best)
    return out[0], out[1]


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


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--large", action="store_true",
                   help="add 1e6 frames x 10 (6.2 GB written per run: past the page cache's "
                        "dirty limit, so the disk sets the pace)")
    args = p.parse_args(argv)
    scene = replace(load_scene(), {"render.spp": 16})
    strips = StripTracer(scene).render(np.deg2rad(np.linspace(-1.2, 1.2, 97)), np.arange(97))
    sizes = [(20_000, 5), (200_000, 10)] if not args.quick else [(4_000, 2), (8_000, 2)]
    if args.large:
        sizes.append((1_000_000, 10))
    rows = []
    tmp = Path(tempfile.mkdtemp(prefix="sunstrip-bench-", dir=Path.cwd()))
    try:
        for n_frames, k in sizes:
            out = tmp / f"run{n_frames}"
            _make_dataset(out, n_frames, strips, scene)
            expose_rates(out, k, True, 1)  # warm-up, untimed
            for durable in (True, False):
                rates, size = expose_rates(out, k, durable, args.repeats)
                label = "durable" if durable else "page cache"
                rows.append((f"expose {label}, {n_frames} x {k}", rates, _peak_rss_gib(),
                             size / 2**30))
            per_strip = size / (n_frames * k)
            disk = disk_rates(tmp, size, args.repeats)
            rows.append((f"disk write+fsync, {size / 2**30:.2f} GiB",
                         [r / per_strip for r in disk], float("nan"), size / 2**30))
            cache = page_cache_rates(tmp, size, args.repeats)
            rows.append((f"page cache 2 x pwrite, {size / 2**30:.2f} GiB",
                         [r / per_strip for r in cache], float("nan"), size / 2**30))
            shutil.rmtree(out)
        n_blocks = 8 if args.quick else 200
        rows.append((f"detector only, {n_blocks * FRAME_BLOCK} x 10",
                     [compute_only_strips_per_s(strips, scene, n_blocks, 10)],
                     float("nan"), float("nan")))
        n_base = 2_000 if args.quick else 20_000
        rows.append((f"baseline loop, {n_base} x 1", [baseline_strips_per_s(strips, scene, n_base)],
                     float("nan"), float("nan")))
        zig, bm = normal_ns()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print("expose benchmark (strips of 150 pixels; target >= 1e6 strips/s on 2 cores)")
    print(f"{'contender':<36}{'best /s':>11}{'median /s':>11}{'peak RSS GiB':>14}"
          f"{'file GiB':>10}  every run (1e6 strips/s)")
    for name, rates, rss, size in rows:
        runs = " ".join(f"{r / 1e6:.2f}" for r in rates)
        print(f"{name:<36}{max(rates):>11.3g}{statistics.median(rates):>11.3g}{rss:>14.3f}"
              f"{size:>10.3f}  {runs}")
    print(f"bytes per strip in exposed.exr: {per_strip:.1f}; the disk and page-cache rows "
          "give their bandwidth in those strips/s")
    print(f"normal deviates: numpy ziggurat {zig:.2f} ns, Box-Muller {bm:.2f} ns "
          f"({zig / bm:.1f}x)")
    largest_durable = rows[4 * (len(sizes) - 1)][1]
    print(f"speed-up of durable expose (largest set) over the baseline loop: "
          f"{max(largest_durable) / max(rows[-1][1]):.0f}x")
    print("peak RSS is the maximum over this process and its worker processes (the render "
          "of the seed strips included)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
