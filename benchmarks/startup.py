"""Benchmark: the start-up of the small commands against `sunstrip --version`.

Makes one small dataset in a temporary directory (``feng1987_mono``, ``--spp 4``, 81 stage
angles from -1 to 1 deg; exposed; calibrated), then times, each in a fresh process, the
commands a user runs on it:

* ``sunstrip --version`` (the baseline: the interpreter, the CLI and its option parser);
* ``sunstrip inspect DIR`` (the summary; figures only with ``--figures``);
* ``sunstrip reduce DIR --cal cal.json --out x.csv``;
* ``sunstrip calibrate DIR --out c.json``;
* and, for information (not held to the limit), ``inspect --figures``: the summary and
  its two figures (matplotlib).

The commands alternate (the order rotated in each round, ``--repeats`` rounds), so that a
load from other jobs falls on all of them alike; each command's median is printed beside
its ratio to the median of ``--version`` of the same run. Then the modules that take the
longest to import in ``sunstrip inspect`` (``python -X importtime``; per package: "self",
its own modules' time, and "outermost", the cumulative time of the imports of it from
other packages, what loading it costs with its dependencies). ``--baseline DIR``
times another source tree the same way, interleaved with this one, each on a dataset it
made itself (``git archive HEAD | tar -x -C DIR`` gives the last commit): a before and an
after measured in one run, with this interpreter and its packages.

Exits with status 1 when a command's median exceeds 3 x ``--version``'s (issue 22, item
7): a benchmark, not a unit test; a shared machine's noise moves single runs by tens of
per cent.

Usage: python benchmarks/startup.py [--repeats R] [--baseline DIR] [--top N]
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIMIT = 3.0
"""A small command may take this many times ``--version``'s wall time."""
#: The CLI as its console script runs it, in this interpreter (so -X importtime works).
ENTRY = "import sys; from sunstrip.cli import main; sys.argv[0] = 'sunstrip'; main()"
COMMANDS = {
    "--version": (ENTRY, ["--version"]),
    "inspect": (ENTRY, ["inspect", "d"]),
    "reduce": (ENTRY, ["reduce", "d", "--cal", "cal.json", "--out", "x.csv"]),
    "calibrate": (ENTRY, ["calibrate", "d", "--out", "c.json"]),
    "inspect --figures": (ENTRY, ["inspect", "d", "--figures"]),
}
HELD = ("inspect", "reduce", "calibrate")
"""The commands held to :data:`LIMIT`."""


def _env(tree: Path) -> dict[str, str]:
    """The environment that makes ``tree``'s packages the ones imported (.pyc written)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    return env | {"PYTHONPATH": str(tree)}


def _run(tree: Path, command: tuple[str, list[str]], cwd: Path, *extra: str
         ) -> subprocess.CompletedProcess:
    entry, args = command
    if "--figures" in args and not any("--figures" in f.read_text()
                                       for f in (tree / "sunstrip").glob("cli*.py")):
        args = [a for a in args if a != "--figures"]  # an older tree drew them always
    done = subprocess.run([sys.executable, *extra, "-c", entry, *args], cwd=cwd,
                          env=_env(tree), capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"sunstrip {' '.join(args)} (tree {tree}) failed:\n"
                         f"{done.stderr.strip()}")
    return done


def make_dataset(tree: Path, work: Path) -> None:
    """The 81-frame dataset ``work/d``, exposed, and its calibration ``work/cal.json``, made
    by ``tree`` (so that a baseline reads a dataset of its own layout)."""
    work.mkdir()
    for args in (["render", "feng1987_mono", "--spp", "4", "--angles-deg", "-1:1:81",
                  "--out", "d"], ["expose", "d"], ["calibrate", "d", "--out", "cal.json"]):
        _run(tree, (ENTRY, args), work)


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def time_commands(trees: dict[str, Path], work: Path, repeats: int
                  ) -> dict[tuple[str, str], list[tuple[float, float]]]:
    """(wall, CPU) seconds of every (tree, command), ``repeats`` each, interleaved (each
    tree on its own dataset, ``work/LABEL``). The CPU time (user + system, the process's
    threads together) moves less with other jobs' load than the wall time."""
    jobs = [(label, name) for label in trees for name in COMMANDS]
    times: dict[tuple[str, str], list[tuple[float, float]]] = {job: [] for job in jobs}
    for label, name in jobs:  # one untimed round: the page cache and .pyc files are warm
        _run(trees[label], COMMANDS[name], work / label)
    for r in range(repeats):
        for label, name in jobs[r % len(jobs):] + jobs[:r % len(jobs)]:
            t0, c0 = time.perf_counter(), _cpu_s()
            _run(trees[label], COMMANDS[name], work / label)
            times[label, name].append((time.perf_counter() - t0, _cpu_s() - c0))
    return times


def import_times(tree: Path, work: Path) -> list[tuple[str, float, float]]:
    """(package, self seconds summed over its modules, cumulative seconds of its outermost
    imports) for ``sunstrip inspect``, from ``-X importtime``."""
    err = _run(tree, COMMANDS["inspect"], work, "-X", "importtime").stderr
    rows = [(int(m[1]) * 1e-6, int(m[2]) * 1e-6, len(m[3]), m[4].split(".")[0])
            for m in map(re.compile(r"import time:\s+(\d+) \|\s+(\d+) \| ( *)(\S+)").match,
                         err.splitlines()) if m]
    own: dict[str, float] = {}
    outermost: dict[str, float] = {}
    parents: list[tuple[int, str]] = []  # a module's importers: printed after it
    for self_s, cum_s, depth, package in reversed(rows):
        while parents and parents[-1][0] >= depth:
            parents.pop()
        own[package] = own.get(package, 0.0) + self_s
        if not parents or parents[-1][1] != package:  # imported from another package
            outermost[package] = outermost.get(package, 0.0) + cum_s
        parents.append((depth, package))
    return sorted(((p, own[p], outermost[p]) for p in own), key=lambda r: -r[1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per command")
    parser.add_argument("--baseline", type=Path, help="another source tree, timed alongside")
    parser.add_argument("--top", type=int, default=15, help="import-time rows to print")
    opts = parser.parse_args()
    trees = {"this": ROOT}
    if opts.baseline is not None:
        trees = {"baseline": opts.baseline.resolve()} | trees
    load = os.getloadavg()
    work = Path(tempfile.mkdtemp(prefix="sunstrip-startup-"))
    try:
        for label, tree in trees.items():
            make_dataset(tree, work / label)
        times = time_commands(trees, work, opts.repeats)
        imports = {label: import_times(tree, work / label) for label, tree in trees.items()}
    finally:
        shutil.rmtree(work, ignore_errors=True)

    print(f"{sys.platform}, {os.cpu_count()} CPUs, load average {load[0]:.2f} at the start, "
          f"{os.getloadavg()[0]:.2f} at the end; {opts.repeats} runs each, interleaved, each "
          "a fresh process")
    worst = 0.0
    for label in trees:
        base = statistics.median(w for w, _ in times[label, "--version"])
        base_cpu = statistics.median(c for _, c in times[label, "--version"])
        print(f"\n{label} ({trees[label]}): wall time median, min, median / --version's; "
              "CPU time median, / --version's; the wall times")
        for name in COMMANDS:
            wall, cpu = zip(*times[label, name], strict=True)
            ratio = statistics.median(wall) / base
            if label == "this" and name in HELD:
                worst = max(worst, ratio)
            print(f"  {name:<20}{statistics.median(wall):>6.2f}s{min(wall):>6.2f}s"
                  f"{ratio:>7.2f}x  cpu {statistics.median(cpu):>5.2f}s"
                  f"{statistics.median(cpu) / base_cpu:>6.2f}x  "
                  f"({' '.join(f'{x:.2f}' for x in wall)})")
    for label, rows in imports.items():
        total = sum(own for _, own, _ in rows)
        print(f"\nimports of `sunstrip inspect`, {label}: {total:.2f} s in all (one run); "
              f"the packages that take longest")
        print(f"  {'package':<22}{'self':>8}{'outermost':>11}")
        for package, own, cum in rows[:opts.top]:
            print(f"  {package:<22}{own:>7.3f}s{cum:>10.3f}s")
    verdict = "within" if worst <= LIMIT else "OVER"
    print(f"\nworst command of this tree: {worst:.2f}x --version ({verdict} the {LIMIT:g}x "
          "limit)")
    return 0 if worst <= LIMIT else 1


if __name__ == "__main__":
    sys.exit(main())
