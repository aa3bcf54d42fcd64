"""Files at the edges: one-line errors, atomic writes, fsyncs, stale temporaries.

Every file the product writes goes to a hidden temporary beside its target,
``.<name>.<pid>.<token>.tmp`` (a directory for a Zarr store), is fsynced and then renamed
onto the target, so a reader sees the old file or the complete new one. A temporary left
by a killed process is removed the next time its directory is opened by a writer
(:func:`remove_stale_temps`) or the same target is written again.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = [
    "DatasetError",
    "atomic_write_bytes",
    "atomic_write_json",
    "fsync_directory",
    "fsync_tree",
    "json_text",
    "one_line",
    "read_json",
    "remove_path",
    "remove_stale_temps",
    "temp_path",
    "write_durable",
]

TEMP_SUFFIX = ".tmp"


class DatasetError(Exception):
    """A dataset file is missing, unreadable, malformed, locked or refused.

    The message is a single line of the form ``"<path>: <reason>"``.
    """


def one_line(text: object) -> str:
    """Collapse all whitespace runs (newlines included) to single spaces."""
    return " ".join(str(text).split())


def temp_path(path: str | os.PathLike[str]) -> Path:
    """A unique hidden temporary beside ``path``: ``.<name>.<pid>.<token>.tmp``."""
    target = Path(os.path.abspath(path))
    return target.with_name(f".{target.name}.{os.getpid()}.{secrets.token_hex(4)}{TEMP_SUFFIX}")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def _temp_owner(name: str) -> int | None:
    """The pid in a temporary's name ``.<target>.<pid>.<token>.tmp``, or None."""
    parts = name.split(".")
    if not (name.startswith(".") and name.endswith(TEMP_SUFFIX) and len(parts) >= 5):
        return None
    return int(parts[-3]) if parts[-3].isdigit() else None


def remove_path(path: Path) -> None:
    """Remove a file or a directory tree if it exists; never raise."""
    with contextlib.suppress(OSError):
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink()


def remove_stale_temps(directory: Path, target: str | None = None, *,
                       all_owners: bool = False) -> list[Path]:
    """Remove the temporaries in ``directory`` whose process is gone (every one with
    ``all_owners``, for a caller that holds the directory's exclusive lock); only those of
    ``target`` when given. Returns what was removed."""
    removed = []
    try:
        entries = list(os.scandir(directory))
    except OSError:
        return removed
    for entry in entries:
        pid = _temp_owner(entry.name)
        if pid is None or (target is not None and not entry.name.startswith(f".{target}.")):
            continue
        if all_owners or not _pid_alive(pid):
            remove_path(Path(entry.path))
            removed.append(Path(entry.path))
    return removed


def fsync_directory(path: Path) -> None:
    """fsync a directory (its entries: names created or renamed in it)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_tree(root: Path, skip: Callable[[str], bool] = lambda name: False) -> int:
    """fsync every file (but those whose name ``skip`` accepts: fsynced already), then
    every directory (deepest first) under ``root``; return the number of files."""
    n = 0
    for dirpath, _dirs, files in os.walk(root, topdown=False):
        for name in files:
            if skip(name):
                continue
            fd = os.open(os.path.join(dirpath, name), os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            n += 1
        fsync_directory(Path(dirpath))
    return n


@contextlib.contextmanager
def _atomic_file(path: str | os.PathLike[str], mode: str, **kwargs):
    """A hidden temp file beside ``path``, flushed, fsynced and renamed onto it when the
    block ends normally; removed (the target untouched) when it raises."""
    target = Path(path)
    if not target.parent.is_dir():
        raise DatasetError(f"{target}: its directory {target.parent} does not exist")
    remove_stale_temps(target.parent, target.name)
    tmp = temp_path(target)
    try:
        with open(tmp, mode, **kwargs) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except OSError as exc:
        remove_path(tmp)
        # name the file the user asked for, not the hidden temporary
        raise DatasetError(f"{target}: {exc.strerror or one_line(exc)}") from exc
    except BaseException:
        remove_path(tmp)
        raise
    with contextlib.suppress(OSError):
        fsync_directory(target.parent)


def write_durable(path: Path, data: bytes) -> None:
    """Write a new file (a temporary, renamed later by a commit) and fsync it; on failure
    remove it."""
    try:
        with open(path, "xb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    except BaseException:
        remove_path(path)
        raise


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file, fsync, rename).

    Raises
    ------
    OSError
        If the temp file cannot be written or renamed; the temp file is removed and the
        target is left untouched.
    """
    with _atomic_file(path, "xb") as f:
        f.write(data)


def atomic_write_json(path: str | os.PathLike[str], obj: Any) -> None:
    """Write ``obj`` as JSON to ``path`` atomically, formatted by :func:`json_text`.

    Raises
    ------
    ValueError
        If ``obj`` contains NaN or an infinity (nothing is written).
    TypeError
        If ``obj`` is not JSON-serialisable (nothing is written).
    OSError
        As for :func:`atomic_write_bytes`.
    """
    atomic_write_bytes(path, (json_text(obj) + "\n").encode("ascii"))


_CONTAINERS = {dict, list, tuple}


def json_text(obj: Any, indent: str = "") -> str:
    """JSON with 2-space indented objects and lists, except that a list of scalars stays
    on one line (encoded by the C encoder: a 100k-angle manifest in ms, not s). Keys in
    insertion order, ASCII only, no NaN or infinity; equal objects give equal text."""
    inner = indent + "  "
    if isinstance(obj, dict):
        if not obj:
            return "{}"
        items = []
        for key, value in obj.items():
            name = key if isinstance(key, str) else json.dumps(key)  # as json does
            items.append(f"{inner}{json.dumps(name)}: {json_text(value, inner)}")
        return "{\n" + ",\n".join(items) + "\n" + indent + "}"
    if isinstance(obj, list | tuple) and not _CONTAINERS.isdisjoint(map(type, obj)):
        return "[\n" + ",\n".join(inner + json_text(v, inner) for v in obj) + "\n" + indent + "]"
    return json.dumps(obj, allow_nan=False)


def read_json(path: Path) -> Any:
    """A JSON file's content, or DatasetError: missing, unreadable, not JSON."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as err:
        raise DatasetError(f"{path}: missing") from err
    except IsADirectoryError as err:
        raise DatasetError(f"{path}: is a directory, not a JSON file") from err
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: cannot read ({one_line(exc)})") from exc
    try:
        return json.loads(text)
    except ValueError as exc:
        raise DatasetError(f"{path}: not valid JSON ({one_line(exc)})") from exc
