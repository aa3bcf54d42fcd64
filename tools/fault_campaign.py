"""A fault campaign against the CLI (issue 22; cases in campaign_cases.py, campaign_children.py,
workspace in campaign_workspace.py): bad paths, damaged datasets and records,
hostile option values and scenes, interrupted jobs and full disks, each a case run against
a workspace of small datasets, and classified.

Every case runs one ``sunstrip`` command (in this process through typer's runner, or in a
child process, through the program's entry point, where a signal or a file-size limit is
the fault) and is judged on:

* **traceback**: an exception other than the CLI's own exit, "Traceback" in the output,
  or an exit status other than 0, 2, 130 (Ctrl-C) and 143 (SIGTERM);
* **hang**: no answer within the case's time limit;
* **data loss**: a file outside the case's allowed outputs changed, appeared or vanished
  (size, mtime and inode of every file of the workspace, before and after; ``.lock``
  files aside); a refused command (exit 2) may change nothing at all, one cut by a signal
  or a full disk only its own outputs;
* **accepted**: a case that must be refused (a mismatch, a damaged record, a value no
  instrument has) exited 0;
* **litter**: a hidden temporary (``.NAME.PID.TOKEN.tmp``) left behind;
* **message**: a refusal whose error is not one line, the last.

Usage: python tools/fault_campaign.py [--kinds K,K] [--limit N] [--keep DIR] [--list]
Prints a table per kind and the cases that failed; exits 1 if any did.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))

from campaign_cases import damage, options, records, scenes, targets  # noqa: E402
from campaign_children import disks, locks, signals  # noqa: E402
from campaign_workspace import Case, build_workspace, restore  # noqa: E402

KINDS = {"targets": targets, "damage": damage, "records": records, "options": options,
         "scenes": scenes, "locks": locks, "disks": disks, "signals": signals}

TIME_LIMIT_S = 90.0
"""A case that has not answered by then is a hang."""
OK_CODES = {0, 2, 130, 143}


class _Hang(Exception):
    pass


def _alarm(signum, frame):
    raise _Hang


def snapshot(root: Path) -> dict[str, tuple[int, int, int]]:
    """(size, mtime_ns, inode) of every file and link under ``root``, locks aside."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in filenames + [d for d in dirnames if os.path.islink(os.path.join(dirpath, d))]:
            if name == ".lock":
                continue
            p = os.path.join(dirpath, name)
            st = os.lstat(p)
            out[os.path.relpath(p, root)] = (st.st_size, st.st_mtime_ns, st.st_ino)
    return out


def _in_process(args: list[str], cwd: Path) -> tuple[int | None, str, str]:
    """(exit status or None for a hang, output, the exception's name or "")."""
    from typer.testing import CliRunner

    from sunstrip.cli import app

    old, handler = os.getcwd(), signal.signal(signal.SIGALRM, _alarm)
    os.chdir(cwd)
    signal.setitimer(signal.ITIMER_REAL, TIME_LIMIT_S)
    try:
        result = CliRunner().invoke(app, args)
    except _Hang:
        return None, "", "hang"
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, handler)
        os.chdir(old)
    exc = result.exception
    if isinstance(exc, _Hang):
        return None, result.output, "hang"
    name = "" if exc is None or isinstance(exc, SystemExit) else type(exc).__name__
    return result.exit_code, result.output, name


def _child(case: Case, cwd: Path) -> tuple[int | None, str, str]:
    """Run ``case`` as ``python -m sunstrip`` with its fault: a signal after a delay,
    or a file-size limit (Python ignores SIGXFSZ, so a write past it fails with EFBIG)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), COLUMNS="100")
    limit = case.fsize_limit

    def pre():
        if limit is not None:
            import resource
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    proc = subprocess.Popen([sys.executable, "-m", "sunstrip", *case.args], cwd=cwd,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, preexec_fn=pre)
    if case.signal_after_s is not None:
        time.sleep(case.signal_after_s)
        proc.send_signal(case.signal)
    try:
        out, _ = proc.communicate(timeout=TIME_LIMIT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        return None, out, "hang"
    return proc.returncode, out, ""


def judge(case: Case, code: int | None, output: str, exc: str,
          before: dict, after: dict) -> list[str]:
    """The failure classes of one case's outcome (empty: it passed)."""
    bad = []
    if code is None:
        return ["hang"]
    if exc or "Traceback" in output or code not in OK_CODES:
        bad.append("traceback")
    # a refusal changes nothing; a job cut by a signal or a full disk keeps what it finished
    allowed = set(case.allowed) if code == 0 or case.child else set()
    changed = {k for k in before.keys() | after.keys() if before.get(k) != after.get(k)}
    lost = {k for k in changed if not any(
        k == a or k.startswith(a.rstrip("/") + "/") or (a.endswith(".") and k.startswith(a))
        for a in allowed)}
    if lost:
        bad.append("data loss")
    if any(Path(k).name.startswith(".") and k.endswith(".tmp") for k in after):
        bad.append("litter")
    if case.expect == "refuse" and code == 0:
        bad.append("accepted")
    if case.expect == "ok" and code != 0:
        bad.append("refused")
    lines = output.strip().splitlines()
    if code == 2 and (sum(x.startswith("error:") for x in lines) != 1
                      or not lines[-1].startswith("error:")):
        bad.append("message")  # one line, and the last: progress may stand before it
    return bad


def run_case(case: Case, work: Path) -> tuple[list[str], str]:
    case_dir = work / "case"
    if case.prepare is not None:
        case.prepare(work, case_dir)
    before = snapshot(work)
    code, output, exc = _child(case, work) if case.child else _in_process(case.args, work)
    after = snapshot(work)
    bad = judge(case, code, output, exc, before, after)
    if case.cleanup is not None:
        case.cleanup(work)
    restore(work)
    detail = f"exit {code}{' ' + exc if exc else ''}: " + " | ".join(
        output.strip().splitlines()[-2:])[:300]
    return bad, detail


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kinds", help="comma-separated kinds (default: all)")
    parser.add_argument("--limit", type=int, help="at most this many cases per kind")
    parser.add_argument("--keep", type=Path, help="build the workspace here and keep it")
    parser.add_argument("--list", action="store_true", help="list the cases, run none")
    opts = parser.parse_args()
    kinds = opts.kinds.split(",") if opts.kinds else list(KINDS)
    work = opts.keep or Path(tempfile.mkdtemp(prefix="sunstrip-campaign-"))
    t0 = time.perf_counter()
    ws = build_workspace(work)
    cases = [c for k in kinds for c in KINDS[k](ws)[:opts.limit]]
    if opts.list:
        for c in cases:
            print(f"{c.kind:<10} {c.name}: sunstrip {' '.join(c.args)}")
        print(f"{len(cases)} cases")
        return 0
    print(f"workspace {work} built in {time.perf_counter() - t0:.0f} s; {len(cases)} cases",
          flush=True)
    tally: dict[str, Counter] = {k: Counter() for k in kinds}
    failures = []
    for i, case in enumerate(cases):
        bad, detail = run_case(case, work)
        tally[case.kind]["cases"] += 1
        for b in bad:
            tally[case.kind][b] += 1
        if bad:
            failures.append((case, bad, detail))
            print(f"  FAILED [{', '.join(bad)}] {case.kind} {case.name}", flush=True)
        if (i + 1) % 50 == 0:
            print(f"  {i + 1} of {len(cases)} cases, {len(failures)} failed, "
                  f"{time.perf_counter() - t0:.0f} s", flush=True)
    classes = ("traceback", "hang", "data loss", "litter", "accepted", "refused", "message")
    print(f"\n| kind | cases | {' | '.join(classes)} |\n|---|---|{'---|' * len(classes)}")
    for k in kinds:
        print(f"| {k} | {tally[k]['cases']} | "
              + " | ".join(str(tally[k][c]) for c in classes) + " |")
    total = sum(t["cases"] for t in tally.values())
    print(f"| all | {total} | " + " | ".join(
        str(sum(t[c] for t in tally.values())) for c in classes) + " |")
    for case, bad, detail in failures:
        print(f"\nFAILED [{', '.join(bad)}] {case.kind} {case.name}\n  sunstrip "
              f"{' '.join(case.args)}\n  {detail}")
    print(f"\n{total} cases in {time.perf_counter() - t0:.0f} s")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
