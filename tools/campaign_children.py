"""The cases of tools/fault_campaign.py that need a process of their own: signals, full
disks (a file-size limit) and a lock another process holds."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

from campaign_workspace import ROOT, SEGMENT, SMALL, Case, copy_big, copy_dataset, remove_case

# -- kind: signals, disks, locks (child processes) -------------------------------------



def signals(work: Path) -> list[Case]:
    cases = []
    jobs = {
        "expose": (["expose", "case/big", "--realizations", "64", "--workers", "2"],
                   copy_big, ()),
        "expose serial": (["expose", "case/big", "--realizations", "64", "--workers", "1"],
                          copy_big, ()),
        "render": (["render", "feng1987_mono", "--out", "case/r", "--spp", "64",
                    "--angles-deg", "-1:1:801"], lambda w, c: c.mkdir(exist_ok=True), ()),
        "reduce": (["reduce", "case/big", "--out", "case/a.csv"], copy_big, ()),
        "calibrate": (["calibrate", "case/big", "--out", "case/c.json"], copy_big, ()),
        "trade": (["trade", "study.toml", "--out", "case/tr", "--workers", "2"],
                  lambda w, c: c.mkdir(exist_ok=True), ()),
    }
    for name, (args, prepare, _) in jobs.items():
        for sig, label in ((signal.SIGTERM, "SIGTERM"), (signal.SIGINT, "SIGINT")):
            for after in (1.5, 4.0):
                cases.append(Case("signals", f"{name}: {label} after {after} s", args,
                                  allowed=("case",), prepare=prepare, cleanup=remove_case,
                                  child=True, signal_after_s=after, signal=sig))
    return cases


def disks(work: Path) -> list[Case]:
    jobs = {
        "render": (["render", "feng1987_mono", "--out", "case/r", *SMALL], None),
        "render over d": (["render", "feng1987_mono", "--out", "case/d", "--force", *SMALL],
                          copy_dataset),
        "expose": (["expose", "case/d", "--realizations", "8"], copy_dataset),
        "calibrate": (["calibrate", "d", "--out", "case/c.json", *SEGMENT], None),
        "reduce": (["reduce", "d", "--cal", "c.json", "--out", "case/a.csv"], None),
        "inspect": (["inspect", "d", "--out", "case/figs"], None),
        "error-model": (["error-model", "d", "--cal", "c.json", "--test", "t", "--force",
                         "--out", "case/m.json"], None),
        "trade": (["trade", "study.toml", "--out", "case/tr", "--workers", "1"], None),
    }
    cases = []
    for name, (args, prepare) in jobs.items():
        for limit in (0, 1024, 65536, 1 << 20):
            cases.append(Case("disks", f"{name}: files limited to {limit} bytes", args,
                              allowed=("case",),
                              prepare=prepare or (lambda w, c: c.mkdir(exist_ok=True)),
                              cleanup=remove_case, child=True, fsize_limit=limit))
    return cases


def locks(work: Path) -> list[Case]:
    """Each command on a dataset whose writer's lock another process holds."""
    commands = {
        "expose": ["expose", "case/d"], "render": ["render", "feng1987_mono", "--out",
                                                   "case/d", "--force", *SMALL],
        "inspect": ["inspect", "case/d"], "calibrate": ["calibrate", "case/d", "--out",
                                                        "case/c.json", *SEGMENT],
        "reduce": ["reduce", "case/d", "--cal", "c.json", "--out", "case/a.csv"],
        "error-model": ["error-model", "case/d", "--cal", "c.json", "--test", "t", "--force",
                        "--out", "case/m.json"],
        "calibrate --out into it": ["calibrate", "d", "--out", "case/d/c.json", *SEGMENT],
    }
    holder: dict[str, subprocess.Popen] = {}

    def prepare(work: Path, case_dir: Path) -> None:
        copy_dataset(work, case_dir)
        (case_dir / "d" / ".lock").unlink(missing_ok=True)
        code = (f"import sys, time; sys.path.insert(0, {str(ROOT)!r}); "
                "from sunstrip.datasets.lock import DirLock; "
                f"l = DirLock({str(case_dir / 'd')!r}, 'expose', exclusive=True); "
                "print('held', flush=True); time.sleep(600)")
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                                text=True)
        proc.stdout.readline()
        holder["p"] = proc

    def cleanup(work: Path) -> None:
        holder.pop("p").kill()
        remove_case(work)

    return [Case("locks", f"{name} while another expose holds it", args, expect="refuse",
                 prepare=prepare, cleanup=cleanup) for name, args in commands.items()]
