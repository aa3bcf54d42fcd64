"""Issue 22: read-only media. Every reader (inspect, reduce, calibrate, error-model,
open_dataset) reads a dataset it cannot write, as the lock's docstring says; a writer is
refused in one line; open_dataset never raises a bare OSError.

Made read-only for real where this process can: as root (where ``chmod`` stops nothing)
a read-only bind mount in a private mount namespace (``unshare -m``), else ``chmod -R
a-w``. The same paths are also driven in-process with ``os.open`` failing as read-only
media make it fail (EROFS, EACCES), which runs anywhere."""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

import sunstrip.datasets.lock as lock_module
from sunstrip import open_dataset
from sunstrip.cli import app
from sunstrip.datasets import Dataset, DatasetError
from sunstrip.datasets.lock import DirLock
from sunstrip.expose_job import run_expose

READ_ONLY = 'mount --bind "$1" "$1" && mount -o remount,bind,ro "$1"'
OPEN = ("import sys; from sunstrip import open_dataset\n"
        "with open_dataset(sys.argv[1]) as ds:\n"
        "    print(int(ds['dn'].values.sum()), ds['flags'].values.shape)\n")


def _mount_works(probe: Path) -> bool:
    if os.geteuid() != 0 or not (shutil.which("unshare") and shutil.which("mount")):
        return False
    probe.mkdir()
    done = subprocess.run(["unshare", "-m", "sh", "-c", READ_ONLY + ' && ! touch "$1/x"',
                           "sh", str(probe)], capture_output=True)
    return done.returncode == 0 and not (probe / "x").exists()


@contextlib.contextmanager
def read_only(run: Path, tmp_path: Path):
    """Yield ``command(argv) -> argv`` that runs ``argv`` with ``run`` read-only."""
    if _mount_works(tmp_path / "probe"):
        yield lambda argv: ["unshare", "-m", "sh", "-c", READ_ONLY + ' && shift && exec "$@"',
                            "sh", str(run), *argv]
        return
    if os.geteuid() == 0:
        pytest.skip("root without mount namespaces: chmod cannot make a directory read-only")
    paths = [run, *run.rglob("*")]
    modes = {p: p.lstat().st_mode for p in paths}
    for p in paths:
        if not p.is_symlink():
            os.chmod(p, stat.S_IMODE(modes[p]) & ~0o222)
    try:
        yield lambda argv: argv
    finally:
        for p in reversed(paths):
            if not p.is_symlink():
                os.chmod(p, stat.S_IMODE(modes[p]))


def _cli(*args) -> list[str]:
    return [sys.executable, "-m", "sunstrip.cli", *map(str, args)]


@pytest.fixture
def exposed(runs, tmp_path):
    """An exposed dataset (4 realizations: error-model's scatter) and its calibration."""
    run = runs.make_run(tmp_path / "run", runs.small_scene(401))
    run_expose(run, realizations=4, workers=1)
    stale = run / f".cal.json.{_dead_pid()}.0badc0de.tmp"  # a killed job's, left behind
    stale.write_text("x")
    out = tmp_path / "out"
    out.mkdir()
    done = CliRunner().invoke(app, ["calibrate", str(run), "--out", str(out / "cal.json")])
    assert done.exit_code == 0, done.output
    assert not stale.exists()  # tidied by the calibrate, where it could write ...
    stale.write_text("x")  # ... and left again, for the read-only media
    return run, out


def _dead_pid() -> int:
    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    return int(done.stdout)


def _listing(run: Path) -> dict[str, bytes]:
    return {p.relative_to(run).as_posix(): p.read_bytes() for p in sorted(run.rglob("*"))
            if p.is_file()}


def test_every_reader_works_on_read_only_media(exposed, tmp_path):
    """Each once failed with `.lock: Read-only file system`."""
    run, out = exposed
    before = _listing(run)
    readers = {
        "inspect": _cli("inspect", run, "--out", out / "figs"),
        "reduce": _cli("reduce", run, "--out", out / "angles.csv"),
        "calibrate": _cli("calibrate", run, "--out", out / "cal2.json"),
        "error-model": _cli("error-model", run, "--cal", out / "cal.json", "--out",
                            out / "model.json", "--force"),
        "open_dataset": [sys.executable, "-c", OPEN, str(run)],
    }
    with read_only(run, tmp_path) as command:
        for name, argv in readers.items():
            done = subprocess.run(command(argv), capture_output=True, text=True)
            assert done.returncode == 0, (name, done.stdout, done.stderr)
            assert "Traceback" not in done.stderr, (name, done.stderr)
        done = subprocess.run(command(_cli("expose", run, "--realizations", "2")),
                              capture_output=True, text=True)
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert "read-only file system" in lines[0] or "not writable" in lines[0], lines
    assert _listing(run) == before  # the stale temporary too: nothing could be tidied
    for name in ("figs/strips.png", "figs/exposed.png", "angles.csv", "cal2.json",
                 "model.json"):
        assert (out / name).is_file(), name


def _failing_open(monkeypatch, code: int, under: Path) -> None:
    """os.open (as the lock calls it) fails with ``code`` for a write under ``under``."""
    real = os.open

    def fake(path, flags, *args, **kwargs):
        writes = flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT)
        if writes and Path(os.fspath(path)).is_relative_to(under):
            raise OSError(code, os.strerror(code), os.fspath(path))
        return real(path, flags, *args, **kwargs)

    monkeypatch.setattr(lock_module.os, "open", fake)


@pytest.mark.parametrize("code", [errno.EROFS, errno.EACCES])
def test_a_reader_never_needs_to_write_the_lock(runs, tmp_path, monkeypatch, code):
    run = runs.make_run(tmp_path / "run", runs.small_scene(300))
    run_expose(run, realizations=2, workers=1)
    (run / ".lock").unlink()
    (run / f".angles.csv.{_dead_pid()}.0badc0de.tmp").write_text("x")  # to be tidied
    _failing_open(monkeypatch, code, run)
    with Dataset.open(run, job="reduce") as ds:
        assert ds.lock.held and ds.exposure().read("dn", 0, 300).shape == (300, 2, 150)
    with open_dataset(run) as ds:
        assert ds["dn"].values.shape == (300, 2, 150)
    with pytest.raises(DatasetError) as err:
        Dataset.open(run, job="expose", write=True)
    text = str(err.value)
    assert "\n" not in text and text.startswith(f"{run}: ")
    assert ("read-only file system" if code == errno.EROFS else "not writable") in text


def test_open_dataset_never_raises_a_bare_oserror(runs, tmp_path, monkeypatch):
    run = runs.make_run(tmp_path / "run", runs.small_scene(300))
    real = os.open

    def failing(path, flags, *args, **kwargs):
        if os.fspath(path) == os.fspath(run):
            raise OSError(errno.EIO, os.strerror(errno.EIO), os.fspath(path))
        return real(path, flags, *args, **kwargs)

    monkeypatch.setattr(lock_module.os, "open", failing)
    with pytest.raises(DatasetError, match="Input/output error"):
        open_dataset(run)
    monkeypatch.setattr(lock_module.os, "open", real)
    (run / "frames.exr").unlink()
    (run / "frames.exr").mkdir()  # unreadable as a file
    with pytest.raises(DatasetError, match=r"frames\.exr"):
        open_dataset(run)


def _no_directory_locks(monkeypatch) -> None:
    """flock(2) fails on directories, as on some network filesystems."""
    real = lock_module.fcntl.flock

    def flock(fd, op):
        if stat.S_ISDIR(os.fstat(fd).st_mode):
            raise OSError(errno.ENOLCK, os.strerror(errno.ENOLCK))
        return real(fd, op)

    monkeypatch.setattr(lock_module.fcntl, "flock", flock)


def test_where_directories_cannot_be_locked_a_reader_of_read_only_media_goes_unlocked(
        runs, tmp_path, monkeypatch):
    run = runs.make_run(tmp_path / "run", runs.small_scene(300))
    (run / ".lock").unlink()
    _no_directory_locks(monkeypatch)
    _failing_open(monkeypatch, errno.EROFS, run)
    with Dataset.open(run, job="inspect") as ds:
        assert not ds.lock.held and "read unlocked" in ds.lock.unlocked
        assert ds.frames()["irradiance"].shape == (300, 150)
    with pytest.raises(DatasetError, match="read-only file system"):
        DirLock(run, "render", exclusive=True)
