"""Benchmark: the batched thresholded centroid against a per-strip loop and the memory bound.

Prints, side by side in one run, strips per second for

* ``threshold_centroid`` on a float32 array (N, 150) (fixed threshold, and threshold as a
  fraction of each strip's peak),
* the same estimator called strip by strip in a Python loop (the baseline: what a
  per-strip ``centroid_com`` loop does),
* a plain read of the same array (``arr.sum()``): the memory-bandwidth bound,

and the ratios. Targets: >= 5e6 strips/s, >= 100x the loop, within 3x of the bound.

Usage: python benchmarks/centroid.py [--quick]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

# this file is named like the package it measures: keep its folder off the import path
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).parent]
from centroid.estimators import threshold_centroid  # noqa: E402


def _best_rate(fn, n: int, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return n / best


def _strips(n: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    i = np.arange(150, dtype=np.float32)
    centre = rng.uniform(20, 130, size=(n, 1)).astype(np.float32)
    u = np.clip(1 - ((i - centre) / 16.6) ** 2, 0, None)
    strips = 2500 * np.sqrt(u) + 64 + rng.normal(0, 25, size=(n, 150)).astype(np.float32)
    return strips.astype(np.float32)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    args = p.parse_args(argv)
    n = 100_000 if args.quick else 1_000_000
    n_loop = 2_000 if args.quick else 20_000
    strips = _strips(n)
    rows = [
        ("memory bound: strips.sum()", _best_rate(lambda: strips.sum(), n, 7)),
        ("batched centroid, fixed threshold",
         _best_rate(lambda: threshold_centroid(strips, threshold=300.0), n, 7)),
        ("batched centroid, 10 % of peak",
         _best_rate(lambda: threshold_centroid(strips, threshold_fraction=0.1), n, 7)),
    ]
    small = strips[:n_loop]

    def loop():
        for row in small:
            threshold_centroid(row, threshold=300.0)

    rows.append(("per-strip loop, fixed threshold", _best_rate(loop, n_loop, 1)))
    bound, batched, loop_rate = rows[0][1], rows[1][1], rows[3][1]
    print(f"centroid benchmark: float32 strips of 150 pixels, N = {n} (loop: {n_loop}), "
          "2-core machine")
    print(f"{'contender':<40}{'strips/s':>14}")
    for name, rate in rows:
        print(f"{name:<40}{rate:>14.4g}")
    print(f"batched / loop: {batched / loop_rate:.0f}x (target >= 100x); "
          f"bound / batched: {bound / batched:.2f}x (target <= 3x); "
          f"target >= 5e6 strips/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
