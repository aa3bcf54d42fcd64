"""Dataset files at the edges of the pipeline: atomic writes, whole-file OpenEXR reads.

A *strip stack* is a set of named 2-D channels of shape ``(n_rows, n_columns)``: one row
per stage angle, one column per CCD pixel, FLOAT (float32) or UINT (uint32, e.g. DN
counts) pixels. It is stored as a single-part OpenEXR scanline image (``width =
n_columns``, ``height = n_rows``, row 0 first) with free-form string header attributes
(``sunstrip_config_hash``, ``sunstrip_units``, ...). The product writes these files with
:mod:`sunstrip.exr_write` (uncompressed, so they stream and memory-map, see
:mod:`sunstrip.exr_read`);
:func:`read_strips_exr` reads any such file whole through the OpenEXR library, compressed
ones from other tools included.

Notes on the OpenEXR 3.5 Python bindings, learned by experiment:

* ``OpenEXR.File(header, channels)`` mutates ``header`` (adds ``dataWindow`` and
  ``displayWindow``), so a fresh dict is built per write.
* The writer ignores array strides: a non C-contiguous view is written in memory order,
  so arrays must be made contiguous before writing.
* Without ``separate_channels=True`` the reader merges channels named R, G, B (and A) into
  one "RGB" array.
* A truncated or corrupt file does not raise from the constructor: it prints a warning on
  ``sys.stdout`` and yields a file with zero parts. The reader captures that warning (by
  redirecting ``sys.stdout`` for the duration of the read) and turns it into a
  :class:`DatasetError`; the C library's own messages still go to file descriptor 2.
* EXR has no checksums, and ZIP stores a chunk raw when it does not compress (e.g. noisy
  data), so damage inside such a chunk (or anywhere in an uncompressed file) reads back
  silently as wrong values.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import secrets
from typing import Any

import numpy as np
import OpenEXR

__all__ = [
    "DatasetError",
    "atomic_text_writer",
    "atomic_write_bytes",
    "atomic_write_json",
    "read_strips_exr",
    "start_writeback",
]

EXR_MAGIC = bytes.fromhex("762f3101")
"""First four bytes of every OpenEXR file (20000630 as a little-endian int32)."""

_STANDARD_ATTRIBUTES = frozenset(
    {
        "channels",
        "chunkCount",
        "compression",
        "dataWindow",
        "displayWindow",
        "lineOrder",
        "multiView",
        "name",
        "pixelAspectRatio",
        "screenWindowCenter",
        "screenWindowWidth",
        "tiles",
        "type",
        "version",
        "view",
    }
)


class DatasetError(Exception):
    """A dataset file is missing, unreadable or malformed.

    The message is a single line of the form ``"<path>: <reason>"``.
    """


def _one_line(text: str) -> str:
    """Collapse all whitespace runs (newlines included) to single spaces."""
    return " ".join(text.split())


def _temp_path(path: str | os.PathLike[str], suffix: str) -> str:
    """Return a unique hidden temp path next to ``path``: ``.<name>.<token><suffix>``."""
    directory, name = os.path.split(os.path.abspath(path))
    return os.path.join(directory, f".{name}.{os.getpid()}.{secrets.token_hex(4)}{suffix}")


def _remove_quietly(path: str) -> None:
    """Remove ``path`` if it exists; never raise."""
    with contextlib.suppress(OSError):
        os.remove(path)


def _load_sync_file_range():
    """libc's ``sync_file_range`` (Linux) or None."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        func = libc.sync_file_range
    except (OSError, AttributeError):
        return None
    func.argtypes = (ctypes.c_int, ctypes.c_int64, ctypes.c_int64, ctypes.c_uint)
    func.restype = ctypes.c_int
    return func


_SYNC_FILE_RANGE = _load_sync_file_range()
_SYNC_FILE_RANGE_WRITE = 2


def start_writeback(fd: int, offset: int, nbytes: int) -> None:
    """Ask the kernel to start writing a file range to disk now (no wait; best effort)."""
    if _SYNC_FILE_RANGE is not None:
        _SYNC_FILE_RANGE(fd, offset, nbytes, _SYNC_FILE_RANGE_WRITE)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically.

    The bytes go to a hidden temp file in the same directory (``.<name>.<token>.tmp``),
    which is flushed, fsynced and then renamed onto ``path`` with :func:`os.replace`.
    Readers see either the old file or the complete new one, never a partial write.

    Parameters
    ----------
    path : str or os.PathLike
        Target file. Its directory must exist.
    data : bytes
        Complete file content.

    Raises
    ------
    OSError
        If the temp file cannot be written or renamed; the temp file is removed and the
        target is left untouched.
    """
    with _atomic_file(path, "xb") as f:
        f.write(data)


def atomic_text_writer(path: str | os.PathLike[str]):
    """A text file to write in pieces, renamed onto ``path`` (after an fsync) only when
    the block ends without an exception; otherwise the temp file is removed and the
    target is left untouched (as :func:`atomic_write_bytes`, for outputs too large to
    hold in memory)."""
    return _atomic_file(path, "x", encoding="utf-8", newline="")


@contextlib.contextmanager
def _atomic_file(path: str | os.PathLike[str], mode: str, **kwargs):
    """A hidden temp file beside ``path``, flushed, fsynced and renamed onto it when the
    block ends normally; removed (the target untouched) when it raises."""
    tmp = _temp_path(path, ".tmp")
    try:
        with open(tmp, mode, **kwargs) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        _remove_quietly(tmp)
        raise


def atomic_write_json(path: str | os.PathLike[str], obj: Any) -> None:
    """Write ``obj`` as JSON to ``path`` atomically.

    Formatting is fixed so that equal objects give byte-identical files: 2-space indent,
    keys in insertion order, lists of numbers or strings on one line, ASCII only, one
    trailing newline.

    Parameters
    ----------
    path : str or os.PathLike
        Target file. Its directory must exist.
    obj : Any
        JSON-serialisable object. NaN and infinities are rejected.

    Raises
    ------
    ValueError
        If ``obj`` contains NaN or an infinity (nothing is written).
    TypeError
        If ``obj`` is not JSON-serialisable (nothing is written).
    OSError
        As for :func:`atomic_write_bytes`.
    """
    text = _json_text(obj, "") + "\n"
    atomic_write_bytes(path, text.encode("ascii"))


_CONTAINERS = {dict, list, tuple}


def _json_text(obj: Any, indent: str) -> str:
    """JSON with 2-space indented objects and lists, except that a list of scalars
    stays on one line (encoded by the C encoder: a 100k-angle manifest in ms, not s)."""
    inner = indent + "  "
    if isinstance(obj, dict):
        if not obj:
            return "{}"
        items = []
        for key, value in obj.items():
            name = key if isinstance(key, str) else json.dumps(key)  # as json does
            items.append(f"{inner}{json.dumps(name)}: {_json_text(value, inner)}")
        return "{\n" + ",\n".join(items) + "\n" + indent + "}"
    if isinstance(obj, list | tuple) and not _CONTAINERS.isdisjoint(map(type, obj)):
        return "[\n" + ",\n".join(inner + _json_text(v, inner) for v in obj) + "\n" + indent + "]"
    return json.dumps(obj, allow_nan=False)


def _check_magic(path: str) -> None:
    """Raise DatasetError unless ``path`` is a readable file starting with the EXR magic."""
    try:
        with open(path, "rb") as f:
            magic = f.read(4)
    except FileNotFoundError:
        raise DatasetError(f"{path}: missing") from None
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read ({_one_line(exc.strerror or str(exc))})") from None
    if magic != EXR_MAGIC:
        raise DatasetError(f"{path}: not an OpenEXR file")


def _open_exr(path: str) -> OpenEXR.File:
    """Open a single-part EXR file, turning every read failure into DatasetError."""
    warnings = io.StringIO()
    try:
        with contextlib.redirect_stdout(warnings):
            exr = OpenEXR.File(path, separate_channels=True)
    except Exception as exc:
        raise DatasetError(f"{path}: truncated or corrupt ({_one_line(str(exc))})") from exc
    if len(exr.parts) != 1:
        reason = _one_line(warnings.getvalue()) or f"{len(exr.parts)} image parts, expected 1"
        raise DatasetError(f"{path}: truncated or corrupt ({reason})")
    return exr


def _strip_pixels(path: str, name: str, channel: OpenEXR.Channel) -> np.ndarray:
    """Return a channel's pixels, raising DatasetError unless they are FLOAT, HALF or UINT."""
    pixels = channel.pixels
    if (
        not isinstance(pixels, np.ndarray)
        or pixels.dtype not in (np.float32, np.float16, np.uint32)
        or pixels.ndim != 2
    ):
        raise DatasetError(f"{path}: channel {name!r} is not a 2-D FLOAT, HALF or UINT channel")
    return pixels


def read_strips_exr(
    path: str | os.PathLike[str], channel: str | None = None
) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Read a whole single-part strip stack through the OpenEXR library (any compression).

    Parameters
    ----------
    path : str or os.PathLike
        OpenEXR file.
    channel : str, optional
        Name of the only channel to return; all channels when None.

    Returns
    -------
    channels : dict[str, numpy.ndarray]
        Channel name -> array of shape ``(height, width)`` = ``(n_rows, n_columns)``, row 0
        being the first row written: float32 for FLOAT channels, float16 for HALF, uint32
        for UINT channels (values as stored). Names are in the file's (sorted) order.
    attributes : dict[str, str]
        The custom string header attributes; standard OpenEXR attributes and non-string
        values are left out.

    Raises
    ------
    DatasetError
        If the file is missing or unreadable, is not an OpenEXR file, is truncated or
        corrupt, lacks ``channel``, or holds (among the channels returned) a channel that is
        not a 2-D FLOAT, HALF or UINT array. The message is one line naming the file and
        the reason.
    """
    name = os.fspath(path)
    _check_magic(name)
    exr = _open_exr(name)
    found = exr.channels()
    if channel is not None:
        if channel not in found:
            raise DatasetError(f"{name}: no channel {channel!r}")
        found = {channel: found[channel]}
    pixels = {key: _strip_pixels(name, key, value) for key, value in found.items()}
    attributes = {
        key: value
        for key, value in exr.header().items()
        if key not in _STANDARD_ATTRIBUTES and isinstance(value, str)
    }
    return pixels, attributes
