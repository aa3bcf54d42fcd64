"""sunstrip.datasets: atomic writes, stale temporaries, the lock, the commit journal."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sunstrip.datasets import (
    DatasetError,
    atomic_write_bytes,
    atomic_write_json,
)
from sunstrip.datasets.files import remove_stale_temps, temp_path
from sunstrip.datasets.journal import JOURNAL_NAME, commit, replay
from sunstrip.datasets.lock import DirLock


def _names(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


def test_atomic_write_bytes_failure_leaves_target_untouched(tmp_path, monkeypatch):
    path = tmp_path / "blob.bin"
    path.write_bytes(b"old content")

    def failing_replace(src, dst):
        assert Path(src).name.startswith(".blob.bin.") and str(src).endswith(".tmp")
        raise OSError("simulated rename failure")

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(DatasetError, match="simulated") as err:
        atomic_write_bytes(path, b"new content")
    assert str(err.value).startswith(f"{path}: ") and ".tmp" not in str(err.value)
    assert path.read_bytes() == b"old content" and _names(tmp_path) == ["blob.bin"]


def test_atomic_write_json_format_and_bad_values(tmp_path):
    path = tmp_path / "meta.json"
    obj = {"z": 1, "a": [1.5, "µm"], "m": {"k": None, "e": {}}, "l": [{"x": []}, [2, 3]]}
    atomic_write_json(path, obj)
    text = path.read_text(encoding="ascii")
    assert text == ('{\n  "z": 1,\n  "a": [1.5, "\\u00b5m"],\n  "m": {\n    "k": null,\n'
                    '    "e": {}\n  },\n  "l": [\n    {\n      "x": []\n    },\n'
                    '    [2, 3]\n  ]\n}\n')
    angles = np.linspace(-0.02, 0.02, 20_001).tolist()
    atomic_write_json(path, {"angles_rad": angles})
    text = path.read_text()
    assert text.count("\n") == 3 and json.loads(text)["angles_rad"] == angles
    for bad in ({"x": float("nan")}, {"x": float("inf")}, {"x": object()}):
        with pytest.raises((ValueError, TypeError)):
            atomic_write_json(path, bad)
    assert json.loads(path.read_text())["angles_rad"] == angles and _names(tmp_path) == [
        "meta.json"]


def test_a_dead_process_temporary_is_removed_by_the_next_write(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    stale = tmp_path / f".cal.json.{dead}.0badc0de.tmp"
    stale.write_bytes(b"x" * 100)
    mine = temp_path(tmp_path / "cal.json")  # a live process's (ours): kept
    mine.write_bytes(b"y")
    other = tmp_path / f".other.json.{dead}.0badc0de.tmp"
    other.write_bytes(b"z")
    atomic_write_json(tmp_path / "cal.json", {"a": 1})
    assert not stale.exists() and mine.exists() and other.exists()
    assert remove_stale_temps(tmp_path) == [other]  # any target, dead owners only
    assert mine.exists()


def test_a_second_writer_is_refused_naming_the_holder_and_readers_share(tmp_path):
    with DirLock(tmp_path, "expose", exclusive=True):
        with pytest.raises(DatasetError) as err:
            DirLock(tmp_path, "render", exclusive=True)
        text = str(err.value)
        assert text.startswith(f"{tmp_path}: locked by expose, pid {os.getpid()}, since ")
        assert "\n" not in text
        with pytest.raises(DatasetError, match="locked by expose"):
            DirLock(tmp_path, "reduce", exclusive=False)
    with DirLock(tmp_path, "reduce", exclusive=False), \
            DirLock(tmp_path, "inspect", exclusive=False) as second:
        assert second.held and not second.try_exclusive()  # the other reader holds it
        with pytest.raises(DatasetError, match="in use by a reader"):
            DirLock(tmp_path, "expose", exclusive=True)
    with DirLock(tmp_path, "expose", exclusive=True):  # all released
        pass


def test_the_lock_of_a_killed_holder_is_free(tmp_path):
    code = ("import sys, time; from pathlib import Path; from sunstrip.datasets.lock import "
            "DirLock; l = DirLock(Path(sys.argv[1]), 'render', exclusive=True); "
            "print('held', flush=True); time.sleep(60)")
    proc = subprocess.Popen([sys.executable, "-c", code, str(tmp_path)], stdout=subprocess.PIPE,
                            text=True)
    try:
        assert proc.stdout.readline().strip() == "held"
        with pytest.raises(DatasetError, match=f"locked by render, pid {proc.pid}"):
            DirLock(tmp_path, "expose", exclusive=True)
    finally:
        proc.kill()
        proc.wait()
    with DirLock(tmp_path, "expose", exclusive=True):
        pass


def _plan(tmp_path):
    (tmp_path / "a.txt").write_text("old a")
    (tmp_path / "store").mkdir()
    (tmp_path / "store" / "chunk").write_text("old store")
    (tmp_path / "derived.png").write_text("old png")
    new_a, new_store = tmp_path / ".a.txt.1.x.tmp", tmp_path / ".store.1.x.tmp"
    new_a.write_text("new a")
    new_store.mkdir()
    (new_store / "chunk").write_text("new store")
    return ([(new_a, tmp_path / "a.txt"), (new_store, tmp_path / "store")],
            [tmp_path / "derived.png"])


def _is_new(tmp_path):
    return ((tmp_path / "a.txt").read_text() == "new a"
            and (tmp_path / "store" / "chunk").read_text() == "new store"
            and not (tmp_path / "derived.png").exists()
            and _names(tmp_path) == ["a.txt", "store"])


def test_a_commit_replaces_files_and_directories_together(tmp_path):
    replace, remove = _plan(tmp_path)
    commit(tmp_path, replace, remove)
    assert _is_new(tmp_path)
    assert not replay(tmp_path)  # nothing pending


@pytest.mark.parametrize("done", [0, 1, 2, 3])
def test_an_interrupted_commit_is_finished_by_a_replay(tmp_path, monkeypatch, done):
    replace, remove = _plan(tmp_path)
    real, calls = os.rename, []

    def dying_rename(src, dst):
        if len(calls) == done:
            raise KeyboardInterrupt  # killed after `done` renames
        calls.append(1)
        real(src, dst)

    monkeypatch.setattr(os, "rename", dying_rename)
    with pytest.raises(KeyboardInterrupt):
        commit(tmp_path, replace, remove)
    monkeypatch.setattr(os, "rename", real)
    assert (tmp_path / JOURNAL_NAME).exists()
    assert replay(tmp_path) and _is_new(tmp_path)
    assert replay(tmp_path) is False and _is_new(tmp_path)  # idempotent


def test_a_damaged_journal_is_one_line(tmp_path):
    (tmp_path / JOURNAL_NAME).write_text('{"steps": [["replace", "../x", "y"]]}')
    with pytest.raises(DatasetError, match="not a commit journal"):
        replay(tmp_path)


def test_a_symlinked_lock_is_refused_and_its_target_kept(tmp_path):
    """Issue 22: `ln -s ../victim.txt d/.lock` once had the victim emptied by a writer."""
    from sunstrip.datasets.lock import LOCK_NAME

    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    run = tmp_path / "d"
    run.mkdir()
    (run / LOCK_NAME).symlink_to(victim)
    for exclusive in (True, False):
        with pytest.raises(DatasetError, match="symbolic link"):
            DirLock(run, "expose", exclusive=exclusive)
    assert victim.read_text() == "precious\n"
    (run / LOCK_NAME).unlink()
    (run / LOCK_NAME).mkdir()
    with pytest.raises(DatasetError, match="not a regular file"):
        DirLock(run, "expose", exclusive=True)
