"""The workspace of tools/fault_campaign.py: its small datasets, the case record, and
the copies and restores every case kind uses."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SEGMENT = ["--segment-arcmin", "20"]
SMALL = ["--spp", "4", "--angles-deg", "-1:1:5"]


@dataclass
class Case:
    """One command against the workspace and what it may do.

    ``expect``: "refuse" (exit 2 required), "ok" (exit 0 required) or "any" (either,
    judged on tracebacks, hangs, data loss and messages alone); ``allowed``: paths
    (relative to the workspace) an exit 0 may write; ``prepare(work, case_dir)`` makes
    the case's damaged copy; ``cleanup(work)`` removes it.
    """

    kind: str
    name: str
    args: list[str]
    expect: str = "any"
    allowed: tuple[str, ...] = ()
    prepare: Callable[[Path, Path], None] | None = None
    cleanup: Callable[[Path], None] | None = None
    child: bool = False
    signal_after_s: float | None = None
    signal: int = signal.SIGTERM
    fsize_limit: int | None = None
    tags: dict = field(default_factory=dict)


def _cli(work: Path, *args: str) -> None:
    done = subprocess.run([sys.executable, "-m", "sunstrip.cli", *args], cwd=work,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True,
                          text=True)
    if done.returncode:
        raise SystemExit(f"workspace: sunstrip {' '.join(args)} failed:\n{done.stdout}"
                         f"{done.stderr}")


def build_workspace(work: Path) -> Path:
    """d (feng1987_mono, 21 angles, exposed x4) and its calibration c.json; t, d's
    held-out sweep (exposed, another seed); m.json, d's error model; o, another design
    (100 pixels) and its calibration co.json; xy, a two-axis render; big, a longer sweep
    for the interruptions; scene.toml and study.toml."""
    work.mkdir(parents=True, exist_ok=True)
    if (work / "m.json").exists():
        return work
    preset = (ROOT / "scenes" / "feng1987_mono.toml").read_text()
    (work / "scene.toml").write_text(preset)
    (work / "o.toml").write_text(preset.replace("n_pixels = 150", "n_pixels = 100"))
    (work / "study.toml").write_text(
        'base = "feng1987_mono"\ncombine = "product"\n\n[vary]\n'
        '"ccd.pitch_um" = [20.0, 27.0]\n\n[settings]\nsweep_count = 41\n'
        'realizations = 20\nsweep_realizations = 2\n')
    steps = [
        ["render", "feng1987_mono", "--out", "d", "--spp", "4", "--angles-deg", "-1:1:21"],
        ["render", "feng1987_mono", "--out", "t", "--spp", "4", "--angles-deg",
         "-0.95:0.95:20"],
        ["render", "o.toml", "--out", "o", "--spp", "4", "--angles-deg", "-0.5:0.5:21"],
        ["render", "feng1987_2axis", "--out", "xy", "--spp", "4", "--angles-deg", "-1:1:9"],
        ["render", "feng1987_mono", "--out", "big", "--spp", "16", "--angles-deg",
         "-1.2:1.2:2401"],
        ["expose", "d", "--realizations", "4", "--seed", "1"],
        ["expose", "t", "--realizations", "4", "--seed", "2"],
        ["expose", "o", "--realizations", "2"],
        ["expose", "big", "--realizations", "2"],
        ["calibrate", "d", "--out", "c.json", *SEGMENT],
        ["calibrate", "o", "--out", "co.json", *SEGMENT],
        ["error-model", "d", "--cal", "c.json", "--test", "t", "--out", "m.json", "--force"],
    ]
    for args in steps:
        _cli(work, *args)
    (work / PRISTINE).mkdir()
    for name in RESTORED:
        shutil.copy2(work / name, work / PRISTINE / name)
    os.symlink("t/manifest.json", work / "link_manifest")
    os.symlink("t", work / "link_dir")
    return work


PRISTINE = ".pristine"
"""Where the workspace keeps copies of the user's files a case may replace."""
RESTORED = ("c.json", "m.json", "study.toml")


def restore(work: Path) -> None:
    """Put back any of :data:`RESTORED` a case replaced (legitimately: an old output)."""
    for name in RESTORED:
        kept = work / PRISTINE / name
        if not (work / name).is_file() or (work / name).read_bytes() != kept.read_bytes():
            if (work / name).is_dir():
                shutil.rmtree(work / name)
            shutil.copy2(kept, work / name)


def data_files(root: Path) -> list[str]:
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*")
                  if p.is_file() and p.name != ".lock")

def remove_case(work: Path) -> None:
    shutil.rmtree(work / "case", ignore_errors=True)


def copy_dataset(work: Path, case_dir: Path) -> None:
    shutil.rmtree(case_dir, ignore_errors=True)
    case_dir.mkdir()
    shutil.copytree(work / "d", case_dir / "d", symlinks=True)


def copy_big(work: Path, case_dir: Path) -> None:
    shutil.rmtree(case_dir, ignore_errors=True)
    case_dir.mkdir()
    shutil.copytree(work / "big", case_dir / "big", symlinks=True)
