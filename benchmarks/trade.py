"""Benchmark: a 16-point rendered trade study on 1 worker and on 2 workers.

Targets (2-core machine): speed-up >= 1.7x with 2 workers, each worker's peak memory
<= 2 GiB. Each run starts from an empty cache on a fresh local cluster of worker
processes (one thread each); the study time includes each worker's Mitsuba start-up,
the cluster's own start is shown apart. Results must be byte-identical.

Usage: python benchmarks/trade.py [--points-per-axis 8]
"""

from __future__ import annotations

import argparse
import logging
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

# benchmarks/centroid.py is named like the package: keep this folder off the import path
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).parent]
from distributed import Client, LocalCluster  # noqa: E402

from sunstrip.trade_job import THREAD_ENV, run_trade  # noqa: E402

STUDY = """
base = "feng1987"
description = "benchmark: 16 rendered points (pitch x focal length)"
[vary]
"ccd.pitch_um" = [20.0, 27.0]
"lens.focal_length_mm" = [{focals}]
[settings]
sweep_count = 301
sweep_spp = 64
fixed_spp = 1024
s_curve_spp = 1024
realizations = 200
"""


def _peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run(study: Path, out: Path, workers: int) -> dict:
    t0 = time.perf_counter()
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=logging.CRITICAL,
                      env=THREAD_ENV) as cluster, Client(cluster) as client:
        start_s = time.perf_counter() - t0
        result = run_trade(study, out, fidelities=("render",),
                           scheduler=cluster.scheduler_address)
        peaks = client.run(_peak_rss_mib)
    per_point = []
    for h in result.computed:
        import json

        per_point.append(json.loads((out / "points" / f"{h}.json").read_text())["meta"]["wall_s"])
    return {"workers": workers, "wall_s": result.wall_s, "cluster_start_s": start_s,
            "points": len(result.computed), "peak_mib": sorted(peaks.values()),
            "point_s": sum(per_point) / len(per_point),
            "csv": (out / "results.csv").read_bytes()}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--points-per-axis", type=int, default=8,
                   help="focal lengths (x 2 pitches = points)")
    args = p.parse_args(argv)
    n = args.points_per_axis
    focals = ", ".join(f"{70.0 + 8.0 * k:.2f}" for k in range(n - 1)) + ", 96.43"
    tmp = Path(tempfile.mkdtemp(prefix="sunstrip-trade-"))
    try:
        study = tmp / "bench.toml"
        study.write_text(STUDY.format(focals=focals))
        one = run(study, tmp / "w1", 1)
        two = run(study, tmp / "w2", 2)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"trade benchmark: {one['points']}-point rendered study (2-core machine, "
          "fresh cache, one thread per worker)")
    print(f"{'':<34}{'1 worker':>12}{'2 workers':>12}")
    print(f"{'study wall time (s)':<34}{one['wall_s']:>12.1f}{two['wall_s']:>12.1f}")
    print(f"{'cluster start (s, not included)':<34}{one['cluster_start_s']:>12.1f}"
          f"{two['cluster_start_s']:>12.1f}")
    print(f"{'mean time per point in a worker (s)':<34}{one['point_s']:>12.2f}"
          f"{two['point_s']:>12.2f}")
    fmt = lambda mib: " / ".join(f"{m:.0f}" for m in mib)  # noqa: E731
    print(f"{'peak RSS per worker (MiB)':<34}{fmt(one['peak_mib']):>12}"
          f"{fmt(two['peak_mib']):>12}")
    speed = one["wall_s"] / two["wall_s"]
    worst = max(one["peak_mib"] + two["peak_mib"])
    print(f"speed-up: {speed:.2f}x (target >= 1.7x); largest worker peak {worst:.0f} MiB "
          f"(target <= 2048 MiB); identical results: "
          f"{'yes' if one['csv'] == two['csv'] else 'NO'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
