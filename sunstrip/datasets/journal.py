"""Commits of several files at once: a journal, replayed after a crash.

A job that replaces more than one file (render: ``frames.exr`` and ``manifest.json``, and
the outputs derived from the old ones; expose: the ``exposed.zarr`` directory, which
``rename(2)`` cannot put over a non-empty one) first writes every new file to a
temporary, then writes the plan of the commit to ``DIR/.commit.json`` (atomically), then
carries it out, then removes the journal. Every step is idempotent:

* ``replace SRC DST``: if SRC still exists, move DST (if any) to a ``.trash-*`` name and
  rename SRC onto DST; a step whose SRC is gone was done;
* ``remove PATH``: remove PATH if it exists.

A process killed before the journal exists leaves the old dataset (its temporaries are
stale and removed later); killed after, the next writer or reader replays the journal and
gets the new one. Either way a reader never sees half of a commit, because readers and
writers exclude each other (:mod:`sunstrip.datasets.lock`).
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path

from sunstrip.datasets.files import (
    DatasetError,
    atomic_write_json,
    fsync_directory,
    one_line,
    read_json,
    remove_path,
)

JOURNAL_NAME = ".commit.json"
TRASH_PREFIX = ".trash-"


def commit(directory: Path, replace: list[tuple[Path, Path]], remove: list[Path]) -> None:
    """Replace ``(temporary, target)`` pairs and remove paths, all or nothing.

    Every path must lie in ``directory`` (names are journaled relative to it).
    """
    here = os.path.abspath(directory)
    for path in [p for pair in replace for p in pair] + list(remove):
        if os.path.abspath(path.parent) != here:
            raise ValueError(f"commit: {path} is not in {directory}")
    steps = [["replace", src.name, dst.name] for src, dst in replace]
    steps += [["remove", p.name] for p in remove]
    journal = directory / JOURNAL_NAME
    atomic_write_json(journal, {"steps": steps})
    replay(directory)


def replay(directory: Path) -> bool:
    """Finish the commit of an interrupted job, if any; True when there was one.

    Raises
    ------
    DatasetError
        The journal is unreadable (it was written atomically, so only outside damage
        does that).
    """
    journal = directory / JOURNAL_NAME
    if not journal.exists():
        return False
    data = read_json(journal)
    steps = data.get("steps") if isinstance(data, dict) else None
    if not isinstance(steps, list) or not all(_valid(s) for s in steps):
        raise DatasetError(f"{journal}: not a commit journal (remove it to keep the dataset "
                           "as it is)")
    try:
        for op, *names in steps:
            paths = [directory / n for n in names]
            if op == "replace":
                _replace(directory, *paths)
            else:
                remove_path(paths[0])
        fsync_directory(directory)
        journal.unlink()
        fsync_directory(directory)
    except OSError as exc:
        raise DatasetError(f"{directory}: cannot finish an interrupted commit "
                           f"({one_line(exc)})") from exc
    empty_trash(directory)
    return True


def _valid(step) -> bool:
    ok_names = isinstance(step, list) and all(
        isinstance(n, str) and n and "/" not in n and n not in (".", "..") for n in step[1:])
    return ok_names and ((step[0] == "replace" and len(step) == 3)
                         or (step[0] == "remove" and len(step) == 2))


def _replace(directory: Path, src: Path, dst: Path) -> None:
    if not os.path.lexists(src):
        return  # done before the interruption
    if os.path.lexists(dst):
        os.rename(dst, directory / f"{TRASH_PREFIX}{secrets.token_hex(6)}")
    os.rename(src, dst)


def empty_trash(directory: Path) -> None:
    """Remove what replaced files left behind (``.trash-*``)."""
    for entry in os.scandir(directory):
        if entry.name.startswith(TRASH_PREFIX):
            remove_path(Path(entry.path))
