"""Benchmark: wall time of `sunstrip reproduce`, quick and full, cold cache and warm.

Targets: --quick <= 90 s, full <= 10 minutes, on the 2-core machine. Each run is a fresh
process (the command a user types), timed as a whole.

Usage: python benchmarks/reproduce.py [--quick-only] [--keep DIR]

``--keep DIR`` keeps the runs' outputs (DIR/quick, DIR/full) instead of a temporary
directory, so the benchmark's cold full run is also the run whose numbers are reported.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _time(args: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "sunstrip.cli", *args], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick-only", action="store_true")
    p.add_argument("--keep", type=Path, help="keep the outputs here (must not exist)")
    args = p.parse_args(argv)
    if args.keep is not None:
        args.keep.mkdir(parents=True)
    tmp = args.keep or Path(tempfile.mkdtemp(prefix="sunstrip-repro-"))
    rows = []
    try:
        for mode in (["--quick"], [] if not args.quick_only else None):
            if mode is None:
                continue
            out = tmp / ("quick" if mode else "full")
            cold = _time(["reproduce", *mode, "--out", str(out)])
            warm = _time(["reproduce", *mode, "--out", str(out)])
            rows.append(("reproduce --quick" if mode else "reproduce (full)", cold, warm,
                         90.0 if mode else 600.0))
    finally:
        if args.keep is None:
            shutil.rmtree(tmp, ignore_errors=True)
    print("reproduce benchmark (2-core machine, whole command in a fresh process)")
    print(f"{'run':<22}{'cold cache s':>14}{'warm cache s':>14}{'target s':>10}")
    for name, cold, warm, target in rows:
        print(f"{name:<22}{cold:>14.1f}{warm:>14.1f}{target:>10.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
