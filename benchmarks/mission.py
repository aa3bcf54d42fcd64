"""Benchmark: `sunstrip mission` on a day of LEO at the default cadence, against its budget.

Prints, in one run: the wall time of the whole job (examples/mission_leo.toml: a day at
10 s, Sentinel-2A's orbit, the Sun held in the field) with its stages' counts, beside
the baseline measured in the same run: the same number of whole-Sun steps rendered as one
plain sweep (`render_sweep`, the cost floor of any mission run), and the 600 s budget.

Usage: python benchmarks/mission.py [--scene FILE] [--out DIR]  (a calibration sweep is
rendered, exposed and calibrated first, into DIR/cal)
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BUDGET_S = 600.0


def sh(*args: str) -> float:
    t0 = time.monotonic()
    subprocess.run([str(ROOT / ".venv/bin/sunstrip"), *args], check=True,
                   stdout=subprocess.DEVNULL)
    return time.monotonic() - t0


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--scene", default=str(ROOT / "examples/mission_leo.toml"))
    parser.add_argument("--out", default="/tmp/mission_bench")
    args = parser.parse_args()
    out = Path(args.out)
    cal = out / "cal"
    if not (out / "cal.json").exists():
        sh("render", "feng1987_mono", "--out", str(cal), "--angles-deg", "-1.2:1.2:481")
        sh("expose", str(cal), "--realizations", "2", "--seed", "1")
        sh("calibrate", str(cal), "--out", str(out / "cal.json"), "--estimator",
           "truncation_aware")
    wall = sh("mission", args.scene, "--out", str(out / "run"), "--cal", str(out / "cal.json"))
    summary = json.loads((out / "run" / "summary.json").read_text())

    from render.sweep import render_sweep
    from scenes.load import load_scene

    n = summary["whole_sun"]["strips"] // summary["mission"]["realizations"]
    t0 = time.monotonic()
    render_sweep(load_scene("feng1987_mono"), np.deg2rad(np.full(n, 0.3)))
    floor = time.monotonic() - t0
    print(f"{'':44s}{'wall (s)':>10s}")
    print(f"{'sunstrip mission, 1 day LEO at 10 s':44s}{wall:10.1f}")
    print(f"{f'baseline: a plain sweep of its {n} steps':44s}{floor:10.1f}")
    print(f"{'budget':44s}{BUDGET_S:10.1f}")
    print(f"steps {summary['steps']}, in field {summary['in_field_steps']}, penumbra "
          f"steps at the cadence {summary['penumbra_steps']}, contacts "
          f"{len(summary['contacts_s'])}; the job's own wall_s {summary['wall_s']:.1f}")
    sys.exit(0 if wall <= BUDGET_S else 1)


if __name__ == "__main__":
    main()
