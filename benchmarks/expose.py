"""Benchmark: `sunstrip expose` into exposed.zarr, side by side with its baselines.

Prints, in one run, on synthetic datasets of N frames x K realizations cycled from real
rendered strips (each expose a fresh process, so its peak RSS is its own):

* the DN codecs (none, Blosc LZ4 byte- and bit-shuffle, Blosc Zstd-1 bit-shuffle; every
  chunk also checksummed, crc32c): strips/s, bytes per strip on disk and CPU time per
  strip, durable (every chunk fsynced, then the store, before it is renamed into place);
  and the chosen one with the fsynced chunks' pages left in the page cache (no
  ``posix_fadvise``);
* ``expose`` of the largest dataset (``--large``: 1e6 frames x 10) with the chosen codec
  and with LZ4, durable: strips/s of each repeat, the peak RSS of the parent and of a
  worker process;
* the disk: the same number of bytes written and fsynced by one ``write`` (the ceiling of
  any durable writer of that store);
* the detector alone (no files, uint16 output) on 2 processes;
* the textbook per-frame loop: one ``SeedSequence`` and Generator per frame and
  realization, exact Poisson shot noise plus Gaussian read noise;
* the normal deviates: ``Generator.standard_normal`` (numpy's ziggurat) against
  :func:`detector.noise.standard_normal` (Box-Muller on raw bits).

Every timed run starts from a quiet page cache (``os.sync``) and writes a new store.

Usage: python benchmarks/expose.py [--quick] [--repeats R] [--large]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from child_rss import PEAK_RSS

from detector.model import conversion
from detector.noise import FRAME_BLOCK, expose_block, standard_normal
from render.tracer import StripTracer
from scenes.load import config_hash, load_scene, replace
from sunstrip.datasets import EXPOSED, Dataset
from sunstrip.datasets.exposure import DN_CODEC, DN_CODECS, store_bytes
from sunstrip.render_job import render_manifest

CHILD = PEAK_RSS + """
import sunstrip.datasets.exposure
from sunstrip.expose_job import run_expose
out, k, codec = Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
if sys.argv[4:] == ["keep-pages"]:  # the page cache keeps the fsynced chunks
    sunstrip.datasets.exposure._DONTNEED = None
t0 = time.perf_counter()
run_expose(out, realizations=k, noise_seed=1, workers=2, dn_codec=codec)
wall = time.perf_counter() - t0
own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
print(json.dumps({"wall_s": wall, "parent_rss": peak_rss(own),
                  "worker_rss": kids.ru_maxrss * 1024,
                  "parent_cpu_s": own.ru_utime + own.ru_stime,
                  "worker_cpu_s": kids.ru_utime + kids.ru_stime,
                  "worker_sys_s": kids.ru_stime}))
"""


def make_dataset(out: Path, n_frames: int, seed_strips: np.ndarray, scene) -> None:
    """A run directory of n_frames strips cycled from real rendered ones."""
    scene = replace(scene, {"sweep.count": n_frames})
    h = config_hash(scene)
    stage, cross = scene.sweep.grid_rad()
    frames = seed_strips[np.arange(n_frames) % len(seed_strips)]
    with Dataset.for_render(out, h, force=True) as ds:
        ds.commit_render({"irradiance": frames}, render_manifest(scene, h, stage, 0.0, cross))


def expose_run(out: Path, k: int, codec: str, *extra: str) -> dict:
    """One durable expose in a fresh process: wall time, peak RSS, the store's bytes."""
    shutil.rmtree(out / EXPOSED, ignore_errors=True)
    os.sync()
    done = subprocess.run([sys.executable, "-c", CHILD, str(out), str(k), codec, *extra],
                          check=True, capture_output=True, text=True)
    result = json.loads(done.stdout.strip().splitlines()[-1])
    result["bytes"] = store_bytes(out / EXPOSED)
    return result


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


def _compute_task(args) -> int:
    strips, conv, block, k = args
    shape = (strips.shape[0], k, strips.shape[1])
    expose_block(strips, conv, noise_seed=3, block=block, realizations=k,
                 out=(np.empty(shape, np.uint16), np.empty(shape, np.uint8)))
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
        dn.astype(np.uint16)
    return n / (time.perf_counter() - t0)


def _cpu(runs: list[dict], n: int) -> str:
    """Bytes per strip and CPU per strip (us: workers, of which system; parent), median."""
    med = {k: statistics.median(r[k] for r in runs) * 1e6 / n
           for k in ("worker_cpu_s", "worker_sys_s", "parent_cpu_s")}
    return (f"{runs[-1]['bytes'] / n:.1f} B/strip; CPU us/strip: workers "
            f"{med['worker_cpu_s']:.2f} (system {med['worker_sys_s']:.2f}), parent "
            f"{med['parent_cpu_s']:.2f}")


def _row(name: str, rates: list[float], note: str = "") -> str:
    runs = " ".join(f"{r / 1e6:.2f}" for r in rates)
    return (f"{name:<44}{max(rates) / 1e6:>8.2f}{statistics.median(rates) / 1e6:>8.2f}  "
            f"{runs:<18} {note}")


def codec_rows(out: Path, n_frames: int, k: int, strips, scene, repeats: int) -> list[str]:
    """The DN codecs compared on one dataset (and the chosen one without posix_fadvise)."""
    make_dataset(out, n_frames, strips, scene)
    expose_run(out, k, DN_CODEC)  # warm-up, untimed
    n = n_frames * k
    lines = [f"DN codecs, {n_frames} frames x {k}, durable (1e6 strips/s: best, median, "
             "every run; bytes per strip on disk)"]
    for codec in DN_CODECS:
        runs = [expose_run(out, k, codec) for _ in range(repeats)]
        lines.append(_row(f"  {codec}", [n / r["wall_s"] for r in runs], _cpu(runs, n)))
    runs = [expose_run(out, k, DN_CODEC, "keep-pages") for _ in range(repeats)]
    lines.append(_row(f"  {DN_CODEC}, fsynced pages left in the page cache",
                      [n / r["wall_s"] for r in runs], _cpu(runs, n)))
    shutil.rmtree(out)
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--large", action="store_true", help="add 1e6 frames x 10 (1e7 strips)")
    p.add_argument("--no-codecs", action="store_true", help="skip the comparison of codecs")
    args = p.parse_args(argv)
    load_start = os.getloadavg()
    scene = replace(load_scene("feng1987_mono"), {"render.spp": 16})
    strips = StripTracer(scene).render(np.deg2rad(np.linspace(-1.2, 1.2, 97)), np.arange(97))
    codec_set = (20_000, 10) if args.quick else (200_000, 10)
    large = [(1_000_000, 10)] if args.large else []
    lines = []
    tmp = Path(tempfile.mkdtemp(prefix="sunstrip-bench-", dir=Path.cwd()))
    try:
        for n_frames, k in [] if args.no_codecs else [codec_set]:
            lines += codec_rows(tmp / "codecs", n_frames, k, strips, scene, args.repeats)
        for n_frames, k in large:
            out = tmp / f"run{n_frames}"
            make_dataset(out, n_frames, strips, scene)
            expose_run(out, k, DN_CODEC)  # warm-up, untimed
            n = n_frames * k
            lines.append(f"expose {n_frames} frames x {k}, durable")
            size = 0
            for codec in dict.fromkeys((DN_CODEC, "lz4-shuffle")):
                runs = [expose_run(out, k, codec) for _ in range(args.repeats)]
                size = max(size, runs[-1]["bytes"])
                rss = max(r["parent_rss"] for r in runs) / 2**30
                wrss = max(r["worker_rss"] for r in runs) / 2**30
                lines.append(_row(f"  {codec}", [n / r["wall_s"] for r in runs],
                                  f"{_cpu(runs, n)}, {runs[-1]['bytes'] / 2**30:.2f} GiB; "
                                  f"peak RSS parent {rss:.2f} GiB, worker {wrss:.2f} GiB"))
            disk = disk_rates(tmp, size, args.repeats)
            lines.append(_row(f"  disk write+fsync of {size / 2**30:.2f} GiB (as strips "
                              "of the uncompressed store)",
                              [r / (size / n) for r in disk], f"{max(disk) / 2**30:.2f} GiB/s"))
            shutil.rmtree(out)
        n_blocks = 8 if args.quick else 400
        lines.append(_row(f"detector alone, 2 processes, {n_blocks * FRAME_BLOCK} x 10",
                          [compute_only_strips_per_s(strips, scene, n_blocks, 10)]))
        n_base = 2_000 if args.quick else 20_000
        lines.append(_row(f"baseline loop, {n_base} x 1", [baseline_strips_per_s(strips, scene,
                                                                                  n_base)]))
        zig, bm = normal_ns()
        lines.append(f"normal deviates: numpy ziggurat {zig:.2f} ns, Box-Muller {bm:.2f} ns "
                     f"({zig / bm:.1f}x)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print("expose benchmark (strips of 150 pixels; target >= 1e6 strips/s on 2 cores)")
    print(f"{'':<44}{'best':>8}{'median':>8}  every run (1e6 strips/s)")
    print("\n".join(lines))
    print("load average (1, 5, 15 min) at the start {:.2f} {:.2f} {:.2f}, at the end "
          "{:.2f} {:.2f} {:.2f}: other jobs on the 2 cores lower every rate (the detector-alone "
          "row shows by how much)".format(*load_start, *os.getloadavg()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
