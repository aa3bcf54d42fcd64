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
import stat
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
    "read_text_limited",
    "remove_path",
    "remove_stale_temps",
    "temp_path",
    "temp_target",
    "write_durable",
    "write_failure",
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


def fsync_path(path: Path) -> None:
    """fsync a file already closed, or a directory (its entries: names created or renamed
    in it)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


fsync_directory = fsync_path
"""fsync a directory: the name its callers read as what they do."""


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


def temp_target(path: str | os.PathLike[str]) -> Path:
    """The file a temporary of :func:`temp_path` stands for (``path`` itself when it is
    not one): what a message names."""
    path = Path(path)
    if _temp_owner(path.name) is None:
        return path
    return path.with_name(path.name[1:].rsplit(".", 3)[0])


def write_failure(path: str | os.PathLike[str], exc: BaseException) -> DatasetError:
    """The one line of a failed write (a full disk, say) of ``path`` or of its temporary:
    the file the user knows, and the reason."""
    reason = getattr(exc, "strerror", None) or one_line(exc)
    return DatasetError(f"{temp_target(path)}: cannot write ({reason}); what was there "
                        "before is intact")


def write_durable(path: Path, data: bytes) -> None:
    """Write a new file (a temporary, renamed later by a commit) and fsync it; on failure
    remove it.

    Raises
    ------
    DatasetError
        The write failed (a full disk): naming the file the temporary stands for.
    """
    try:
        with open(path, "xb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    except OSError as exc:
        remove_path(path)
        raise write_failure(path, exc) from exc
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


#: The largest JSON input read: a manifest of about 1.2 million frames (render refuses a
#: sweep whose manifest would be larger); calibrations, models and caches are far smaller.
MAX_JSON_BYTES = 64 << 20
#: The deepest nesting of lists and objects in a JSON input (the product's files: < 10).
MAX_JSON_DEPTH = 100


def _json_depth(obj: Any, limit: int) -> int:
    """How deeply ``obj``'s lists and objects nest (1 for a flat one), counted without
    recursion; stops once past ``limit``."""
    if not isinstance(obj, dict | list):
        return 0
    deepest, stack = 0, [(obj, 1)]
    while stack:
        node, depth = stack.pop()
        if depth > deepest:
            deepest = depth
            if deepest > limit:
                break
        children = node.values() if isinstance(node, dict) else node
        stack.extend((c, depth + 1) for c in children if isinstance(c, dict | list))
    return deepest


def read_text_limited(path: Path, max_bytes: int = MAX_JSON_BYTES, what: str = "file"
                      ) -> str:
    """A regular file's UTF-8 text, or DatasetError: missing, a directory, not a regular
    file (a FIFO or a device, refused without blocking on it), larger than ``max_bytes``,
    unreadable or not UTF-8."""
    try:
        st = os.stat(path)
    except FileNotFoundError as err:
        raise DatasetError(f"{path}: missing") from err
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read ({one_line(exc.strerror or exc)})") from exc
    if stat.S_ISDIR(st.st_mode):
        raise DatasetError(f"{path}: is a directory, not a {what}")
    if not stat.S_ISREG(st.st_mode):
        raise DatasetError(f"{path}: not a regular file ({_file_kind(st.st_mode)}); a "
                           f"{what} is read only from a regular file")
    try:
        # O_NONBLOCK: a FIFO put in its place since the stat does not block the open
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read ({one_line(exc.strerror or exc)})") from exc
    with os.fdopen(fd, "rb") as f:
        st = os.fstat(f.fileno())
        if not stat.S_ISREG(st.st_mode):
            raise DatasetError(f"{path}: not a regular file ({_file_kind(st.st_mode)}); a "
                               f"{what} is read only from a regular file")
        if st.st_size > max_bytes:
            raise DatasetError(f"{path}: {st.st_size / 2**20:.1f} MiB, larger than any "
                               f"{what} sunstrip reads ({max_bytes >> 20} MiB)")
        try:
            data = f.read(max_bytes + 1)
        except OSError as exc:
            raise DatasetError(f"{path}: cannot read ({one_line(exc.strerror or exc)})") \
                from exc
    if len(data) > max_bytes:  # it grew since the fstat
        raise DatasetError(f"{path}: larger than any {what} sunstrip reads "
                           f"({max_bytes >> 20} MiB)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DatasetError(f"{path}: cannot read ({one_line(exc)})") from exc


def _file_kind(mode: int) -> str:
    for test, name in ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device")):
        if test(mode):
            return name
    return "not a plain file"


class _NotJson(str):
    """A NaN, Infinity or -Infinity token where a JSON number belongs (RFC 8259 has none;
    our writers never write one): kept while parsing, so that its field can be named."""


def _not_json_field(data: Any) -> tuple[str, str] | None:
    """(dotted field, token) of the first :class:`_NotJson` in ``data``, or None."""
    stack = [("", data)]
    while stack:
        where, obj = stack.pop()
        if isinstance(obj, _NotJson):
            return where or "(the whole file)", str(obj)
        items = obj.items() if isinstance(obj, dict) else \
            enumerate(obj) if isinstance(obj, list) else ()
        stack.extend(reversed([(f"{where}.{k}" if where else str(k), v) for k, v in items]))
    return None


def read_json(path: Path, max_bytes: int = MAX_JSON_BYTES,
              max_depth: int = MAX_JSON_DEPTH) -> Any:
    """A JSON file's content, or DatasetError: missing, not a regular file, larger than
    ``max_bytes``, unreadable, not JSON (NaN and Infinity included), or nested deeper than
    ``max_depth``."""
    text = read_text_limited(Path(path), max_bytes, "JSON file")
    try:
        data = json.loads(text, parse_constant=_NotJson)
    except RecursionError as err:  # the parser's own limit (about 1000 levels)
        raise DatasetError(f"{path}: lists or objects nested deeper than {max_depth} "
                           "levels; not a file sunstrip wrote") from err
    except ValueError as exc:
        raise DatasetError(f"{path}: not valid JSON ({one_line(exc)})") from exc
    if _json_depth(data, max_depth) > max_depth:
        raise DatasetError(f"{path}: lists or objects nested deeper than {max_depth} "
                           "levels; not a file sunstrip wrote")
    if "NaN" in text or "Infinity" in text:  # the walk only where a token may be
        bad = _not_json_field(data)
        if bad is not None:
            raise DatasetError(f"{path}: {bad[0]}: {bad[1]} is not a JSON number (sunstrip "
                               "never writes one: the file is damaged)")
    return data
