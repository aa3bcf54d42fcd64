"""Benchmark: time per instrument of the tolerance Monte Carlo, serial and on 2 workers.

Each run starts from an empty cache (every instrument rendered and scored). The serial
baseline (in this process) runs first, in the same invocation as the 2-worker run (a
fresh local Dask cluster of worker processes, one thread each; its start-up and each
worker's Mitsuba start are inside the timed run, the cluster's start is also shown
apart), and beside it the same 2-worker run on a cluster with Dask's own worker settings
(the baseline of ``sunstrip.trade_job.local_worker_config``). Results must be
bit-identical. ``--population N`` then runs N
instruments at the quick size (serially) and prints the percentiles and variance shares.

Usage: python benchmarks/tolerance_mc.py [--instruments 3] [--population 20]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

# benchmarks/centroid.py is named like the package: keep this folder off the import path
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).parent]
import numpy as np  # noqa: E402

from scenes.load import load_scene  # noqa: E402
from sunstrip.datasets import read_json  # noqa: E402
from sunstrip.reproduce_plan import FULL, QUICK  # noqa: E402
from sunstrip.tolerance_job import RESULTS, run_tolerance_monte_carlo  # noqa: E402

#: (name, calibration angles, test angles, realizations): reproduce's two sizes
SIZES = tuple((sz.name, *sz.tolerance_counts, sz.sweep_realizations) for sz in (QUICK, FULL))
#: Compared between the runs (not the partner scores: the last instrument's partner is
#: instrument 0, which differs between the two runs' sizes).
ARRAYS = ("max_error_arcsec", "three_sigma_arcsec", "max_error_untruncated_arcsec")


def timed(cache: Path, size, instruments: int, workers: int,
          scheduler: str | None = None) -> dict:
    _, cal, test, real = size
    t0 = time.perf_counter()
    mc = run_tolerance_monte_carlo(load_scene("feng1987_mono"), cache, instruments=instruments,
                                   cal_count=cal, test_count=test, realizations=real,
                                   workers=workers, scheduler=scheduler)
    wall = time.perf_counter() - t0
    meta = [read_json(p)["meta"] for p in (cache / RESULTS).glob("*.json")]
    return {"wall_s": wall, "per_instrument_s": wall / instruments, "mc": mc,
            "render_s": float(np.mean([m["render_s"] for m in meta])),
            "score_s": float(np.mean([m["score_s"] for m in meta]))}


def cluster_start_s() -> float:
    from sunstrip.trade_job import cluster_client

    t0 = time.perf_counter()
    with cluster_client(2, None):
        return time.perf_counter() - t0


def dask_defaults(cache: Path, size, instruments: int) -> dict:
    """The 2-worker run on a local cluster with Dask's own worker settings (its nanny's
    ``MALLOC_TRIM_THRESHOLD_``, its profiler): the baseline of
    :func:`sunstrip.trade_job.local_worker_config`. Its start is inside the timed run, as
    the project's cluster's is."""
    import logging

    from distributed import LocalCluster

    from sunstrip.trade_job import THREAD_ENV

    t0 = time.perf_counter()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=logging.CRITICAL,
                      env=THREAD_ENV) as cluster:
        res = timed(cache, size, instruments, 2, scheduler=cluster.scheduler_address)
    wall = time.perf_counter() - t0
    return res | {"wall_s": wall, "per_instrument_s": wall / instruments}


def timings(tmp: Path, instruments: int) -> None:
    print(f"cluster start (2 workers, nothing run): {cluster_start_s():.1f} s")
    print("| size | instruments | serial: s / instrument | 2 workers, Dask's defaults | "
          "2 workers | speed-up (Dask's defaults) | serial render / score (s, mean) | "
          "2 workers render / score (Dask's defaults) | identical |")
    print("|---|---|---|---|---|---|---|---|---|")
    for size in SIZES:
        one = timed(tmp / f"{size[0]}-w1", size, instruments, 1)
        base = dask_defaults(tmp / f"{size[0]}-w2d", size, 2 * instruments)
        two = timed(tmp / f"{size[0]}-w2", size, 2 * instruments, 2)
        same = all(np.array_equal(getattr(one["mc"], k), getattr(r["mc"], k)[:instruments])
                   for k in ARRAYS for r in (two, base))
        print(f"| {size[0]} ({size[1]} / {size[2]} angles, {size[3]} realizations) | "
              f"{instruments} / {2 * instruments} | {one['per_instrument_s']:.2f} | "
              f"{base['per_instrument_s']:.2f} | {two['per_instrument_s']:.2f} | "
              f"{one['per_instrument_s'] / two['per_instrument_s']:.2f}x "
              f"({one['per_instrument_s'] / base['per_instrument_s']:.2f}x) | "
              f"{one['render_s']:.2f} / {one['score_s']:.2f} | "
              f"{two['render_s']:.2f} / {two['score_s']:.2f} "
              f"({base['render_s']:.2f} / {base['score_s']:.2f}) | {same} |")


def population(tmp: Path, n: int) -> None:
    size = SIZES[0]
    res = timed(tmp / "population", size, n, 1)
    mc = res["mc"]
    print(f"\n{n} instruments at the quick size ({size[1]} / {size[2]} angles, {size[3]} "
          f"realizations, estimator {mc.estimator}): {res['wall_s']:.1f} s")
    print("| figure (arcsec) | p50 | p95 | min | max |")
    print("|---|---|---|---|---|")
    for name in ("max_error_arcsec", "three_sigma_arcsec", "max_error_untruncated_arcsec"):
        v = getattr(mc, name)
        print(f"| {name} | {mc.percentile(name, 50):.3f} | {mc.percentile(name, 95):.3f} | "
              f"{v.min():.3f} | {v.max():.3f} |")
    print("\n| share of Var(max error) | value |")
    print("|---|---|")
    for name, value in mc.shares.items():
        print(f"| {name} | {value:.3f} |")
    print(f"dominant: {mc.dominant}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--instruments", type=int, default=3,
                   help="instruments of the serial run (the 2-worker run: twice as many)")
    p.add_argument("--population", type=int, default=20,
                   help="instruments of the quick-size population run (0: none)")
    p.add_argument("--skip-timings", action="store_true")
    args = p.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="sunstrip-tolerance-"))
    try:
        if not args.skip_timings:
            timings(tmp, args.instruments)
        if args.population:
            population(tmp, args.population)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
