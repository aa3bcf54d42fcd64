"""Benchmark: the peak memory of `sunstrip render`, against the render before the datasets
package (issue 12), measured in the same run.

Renders sweeps of 1e4 and 2e5 frames (``--spp 1`` so that the large one takes a minute,
batches of 1000 frames) in a fresh process each, once with this tree and once with the
commit given by ``--before`` (checked out into a temporary git worktree and put first on
``PYTHONPATH``), and prints each process's peak RSS and wall time. The render before kept
every batch and concatenated them (the sweep held twice); this one streams the batches
to its resume area and assembles the frames once.

Usage: python benchmarks/render_memory.py [--before COMMIT] [--frames 10000 200000]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from child_rss import PEAK_RSS

ROOT = Path(__file__).resolve().parents[1]
BEFORE = "6178aa2"
"""The last commit of the hand-written EXR container (main before issue 12)."""

CHILD = PEAK_RSS + """
from scenes.load import load_scene, replace
from sunstrip.render_job import run_render
n, out = int(sys.argv[1]), Path(sys.argv[2])
scene = replace(load_scene("feng1987_mono"),
                {"sweep.count": n, "render.spp": 1, "render.batch_frames": 1000})
t0 = time.perf_counter()
run_render(scene, out, force=True)
print(json.dumps({"wall_s": time.perf_counter() - t0,
                  "rss": peak_rss(resource.getrusage(resource.RUSAGE_SELF)),
                  "module": __import__("sunstrip.render_job").render_job.__file__}))
"""


def peak(n_frames: int, out: Path, pythonpath: str | None) -> dict:
    env = dict(os.environ)
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    done = subprocess.run([sys.executable, "-c", CHILD, str(n_frames), str(out)], env=env,
                          check=True, capture_output=True, text=True, cwd=out.parent)
    shutil.rmtree(out, ignore_errors=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--before", default=BEFORE)
    p.add_argument("--frames", type=int, nargs="+", default=[10_000, 200_000])
    args = p.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="sunstrip-render-mem-", dir=Path.cwd()))
    old = tmp / "before"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(old),
                    args.before], check=True, capture_output=True)
    rows = []
    try:
        for n in args.frames:
            for label, path in ((f"before ({args.before})", str(old)), ("this tree", None)):
                r = peak(n, tmp / "run", path)
                assert (path or str(ROOT)) in r["module"], r["module"]
                rows.append((n, label, r))
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)],
                       check=False, capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)
    print("render peak RSS (one process; spp 1, batches of 1000 frames)")
    print(f"{'frames':>8}  {'code':<22}{'peak RSS MiB':>14}{'wall s':>9}  sweep MiB")
    for n, label, r in rows:
        print(f"{n:>8}  {label:<22}{r['rss'] / 2**20:>14.0f}{r['wall_s']:>9.1f}  "
              f"{n * 150 * 4 / 2**20:.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
