"""Streaming OpenEXR: write uncompressed scanline images row block by row block, and
read them back as memory maps, so datasets of any length pass in bounded memory.

The OpenEXR Python bindings write and read whole images only. An *uncompressed*
single-part scanline file has a fixed layout, which this module writes and maps itself:

    magic, version 2 | attributes ... \\0 | offset table (height x uint64) |
    per row: int32 y, int32 byte count, then each channel's ``width`` values in the
    channel list's (alphabetical) order, little-endian.

Files written here are read by the OpenEXR library (a test checks it), and uncompressed
files written by the library (single part, scanline, increasing line order) are mapped
here. Pixel types: FLOAT (float32) and UINT (uint32).
"""

from __future__ import annotations

import os
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sunstrip.dataset import (
    EXR_MAGIC,
    DatasetError,
    _one_line,
    _remove_quietly,
    _temp_path,
)

_PIXEL_TYPES = {np.dtype("<u4"): 0, np.dtype("<f4"): 2}
_DTYPES = {0: np.dtype("<u4"), 1: np.dtype("<f2"), 2: np.dtype("<f4")}
_STANDARD = {"channels", "compression", "dataWindow", "displayWindow", "lineOrder",
             "pixelAspectRatio", "screenWindowCenter", "screenWindowWidth", "type", "name",
             "version", "chunkCount", "tiles", "view", "multiView"}
_MAX_NAME = 31
"""Longest attribute or channel name (bytes) without the EXR "long names" flag."""
_FLAGS_UNSTREAMABLE = 0x200 | 0x800 | 0x1000
"""Version flags for tiled, deep and multi-part files."""
_TABLE_CHUNK = 1 << 17
"""Offset-table entries checked per read (1 MiB)."""


class _NotStreamable(DatasetError):
    """A valid EXR whose layout is not the uncompressed scanline one (read it whole)."""


class _NeedMore(Exception):
    """The header runs past the bytes read so far."""


def _attr(name: str, kind: str, payload: bytes) -> bytes:
    return name.encode() + b"\0" + kind.encode() + b"\0" + struct.pack("<i", len(payload)) + payload


def _check_name(what: str, name) -> None:
    if not isinstance(name, str) or not name or "\0" in name:
        raise ValueError(f"{what} {name!r}: must be a non-empty string without NUL")
    if len(name.encode()) > _MAX_NAME:
        raise ValueError(f"{what} {name!r}: longer than {_MAX_NAME} bytes")


class ExrRowWriter:
    """Write an uncompressed scanline EXR in row blocks; atomic on :meth:`close`.

    Parameters
    ----------
    path : path
        Target file; a hidden temp file beside it is renamed onto it when all rows are in.
    width, height : int
        Columns (pixels) and rows of the image.
    channels : mapping name -> numpy dtype
        ``float32`` (FLOAT) or ``uint32`` (UINT) per channel; at least one.
    attributes : mapping str -> str
        Custom header attributes (names up to 31 bytes, like channel names).

    Use as a context manager; an exception inside removes the temp file and leaves any
    existing target untouched.

    Raises
    ------
    ValueError
        For a bad size, channel or attribute (nothing is written), and from
        :meth:`write_rows` / :meth:`close` for wrong arrays or a wrong row count.
    """

    def __init__(self, path, width: int, height: int, channels: Mapping[str, np.dtype],
                 attributes: Mapping[str, str]):
        if width < 1 or height < 1:
            raise ValueError(f"image size {width} x {height}: both must be >= 1")
        if not channels:
            raise ValueError("channels: at least one channel is required")
        self.path, self.width, self.height = Path(path), int(width), int(height)
        for n in channels:
            _check_name("channel", n)
        self.names = sorted(channels)
        self.dtypes = {}
        for n in self.names:
            dt = np.dtype(channels[n])
            if dt.newbyteorder("<") not in _PIXEL_TYPES:
                raise ValueError(f"channel {n!r}: dtype {dt} is neither float32 nor uint32")
            self.dtypes[n] = dt.newbyteorder("<")
        for key, value in attributes.items():
            _check_name("attribute", key)
            if key in _STANDARD or not isinstance(value, str):
                raise ValueError(f"attribute {key!r}: must be a custom name -> str")
        self.row_dtype = np.dtype([("y", "<i4"), ("size", "<i4")]
                                  + [(n, self.dtypes[n], (self.width,)) for n in self.names])
        header = self._header(attributes)
        table = len(header) + 8 * self.height
        offsets = table + np.arange(self.height, dtype=np.uint64) * np.uint64(
            self.row_dtype.itemsize)
        self.rows_written = 0
        self._closed = False
        self._tmp = _temp_path(self.path, ".tmp.exr")
        self._file = open(self._tmp, "xb")  # closed in close() / abort()
        try:
            self._file.write(header)
            self._file.write(offsets.astype("<u8").tobytes())
        except BaseException:
            self.abort()
            raise

    def _header(self, attributes: Mapping[str, str]) -> bytes:
        chlist = b"".join(n.encode() + b"\0" + struct.pack("<iB3xii", _PIXEL_TYPES[dt], 0, 1, 1)
                          for n, dt in self.dtypes.items()) + b"\0"
        window = struct.pack("<iiii", 0, 0, self.width - 1, self.height - 1)
        parts = [EXR_MAGIC, struct.pack("<i", 2),
                 _attr("channels", "chlist", chlist),
                 _attr("compression", "compression", b"\0"),
                 _attr("dataWindow", "box2i", window),
                 _attr("displayWindow", "box2i", window),
                 _attr("lineOrder", "lineOrder", b"\0"),
                 _attr("pixelAspectRatio", "float", struct.pack("<f", 1.0)),
                 _attr("screenWindowCenter", "v2f", struct.pack("<ff", 0.0, 0.0)),
                 _attr("screenWindowWidth", "float", struct.pack("<f", 1.0))]
        parts += [_attr(k, "string", v.encode()) for k, v in sorted(attributes.items())]
        return b"".join(parts) + b"\0"

    def write_rows(self, rows: Mapping[str, np.ndarray]) -> None:
        """Append the next rows: each channel an array (n_rows, width) of its dtype.

        ``rows`` must hold exactly the writer's channels, all with the same row count.
        """
        if self._closed:
            raise ValueError(f"{self.path}: writer is closed")
        if sorted(rows) != self.names:
            raise ValueError(f"channels {sorted(rows)}: expected {self.names}")
        n = None
        for name in self.names:
            a = rows[name]
            if (not isinstance(a, np.ndarray) or a.ndim != 2 or a.shape[1] != self.width
                    or a.dtype != self.dtypes[name]):
                got = (f"{a.shape} {a.dtype}" if isinstance(a, np.ndarray)
                       else type(a).__name__)
                raise ValueError(f"channel {name!r}: expected (n, {self.width}) "
                                 f"{self.dtypes[name]}, got {got}")
            if n is not None and a.shape[0] != n:
                raise ValueError("channels differ in row count")
            n = a.shape[0]
        if self.rows_written + n > self.height:
            raise ValueError(f"{self.path}: more than {self.height} rows")
        block = np.empty(n, self.row_dtype)
        block["y"] = np.arange(self.rows_written, self.rows_written + n)
        block["size"] = self.row_dtype.itemsize - 8
        for name in self.names:
            block[name] = rows[name]
        self._file.write(block.tobytes())
        self.rows_written += n

    def allocate(self) -> RowTarget:
        """Size the file for all rows and hand them out for random access.

        The returned (picklable) :class:`RowTarget` writes whole rows, ``y`` and byte
        count included, at their place, from this or from worker processes;
        :meth:`close` then finishes the file as usual (it trusts that every row was
        written).
        """
        if self._closed or self.rows_written:
            raise ValueError(f"{self.path}: allocate() must come before any rows")
        self._file.flush()
        start = self._file.tell()
        self._file.truncate(start + self.height * self.row_dtype.itemsize)
        self.rows_written = self.height
        return RowTarget(self._tmp, start, self.row_dtype, self.height)

    def close(self) -> None:
        """Finish: check the row count, flush, fsync and rename onto the target.

        On any failure the temp file is removed and the target is left untouched.
        """
        if self._closed:
            return
        if self.rows_written != self.height:
            self.abort()
            raise ValueError(f"{self.path}: {self.rows_written} of {self.height} rows written")
        try:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            os.replace(self._tmp, self.path)
        except BaseException:
            self.abort()
            raise
        self._closed = True

    def abort(self) -> None:
        """Drop the temp file; the target is untouched."""
        self._closed = True
        try:
            self._file.close()
        except OSError:
            pass
        finally:
            _remove_quietly(self._tmp)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


@dataclass(frozen=True)
class RowTarget:
    """The preallocated rows of an :class:`ExrRowWriter` temp file (see ``allocate``)."""

    path: str
    offset: int
    row_dtype: np.dtype
    height: int

    def empty_rows(self, first: int, n: int) -> np.ndarray:
        """A buffer for rows ``first .. first + n`` with ``y`` and byte count filled in."""
        if first < 0 or first + n > self.height:
            raise ValueError(f"rows {first}..{first + n} outside 0..{self.height}")
        rows = np.empty(n, self.row_dtype)
        rows["y"] = np.arange(first, first + n)
        rows["size"] = self.row_dtype.itemsize - 8
        return rows

    def write(self, rows: np.ndarray) -> None:
        """Write a buffer from :meth:`empty_rows` at its place (one ``pwrite``)."""
        first = int(rows["y"][0])
        fd = os.open(self.path, os.O_WRONLY)
        try:
            view = memoryview(rows).cast("B")
            pos = self.offset + first * self.row_dtype.itemsize
            while view:
                done = os.pwrite(fd, view, pos)
                view, pos = view[done:], pos + done
        finally:
            os.close(fd)


def write_exr(path, channels: Mapping[str, np.ndarray], attributes: Mapping[str, str]) -> None:
    """Write whole 2-D channels (all the same shape) as one uncompressed EXR, atomically."""
    shapes = {getattr(a, "shape", None) for a in channels.values()}
    if len(shapes) != 1 or not isinstance(shape := next(iter(shapes)), tuple) or len(shape) != 2:
        got = sorted(map(str, shapes))
        raise ValueError(f"channels must be 2-D arrays of one shape, got {got}")
    height, width = shape
    with ExrRowWriter(path, width, height, {k: a.dtype for k, a in channels.items()},
                      attributes) as w:
        w.write_rows(channels)


class ExrRows:
    """A memory map of an uncompressed scanline EXR: ``rows[name]`` is (height, width).

    Attributes
    ----------
    attributes : dict of the custom string header attributes
    channels : dict name -> numpy dtype
    width, height : int

    Raises
    ------
    DatasetError
        If the file is missing or unreadable, not an OpenEXR file, truncated or corrupt,
        or not an uncompressed single-part scanline file with increasing line order
        (:func:`read_channel` reads those through the OpenEXR library). The message is
        one line naming the file.
    """

    def __init__(self, path):
        self.path = Path(path)
        name = str(self.path)
        try:
            size = self.path.stat().st_size
            with open(self.path, "rb") as f:
                attrs, end = _read_header(name, f, size)
                x0, y0, x1, y1 = attrs["dataWindow"]
                self.width, self.height = x1 - x0 + 1, y1 - y0 + 1
                if self.width < 1 or self.height < 1:
                    raise DatasetError(f"{name}: corrupt header (empty data window)")
                self.channels = attrs["channels"]
                self.attributes = {k: v for k, v in attrs.items()
                                   if isinstance(v, str) and k not in _STANDARD}
                row_dtype = np.dtype([("y", "<i4"), ("size", "<i4")]
                                     + [(n, dt, (self.width,))
                                        for n, dt in self.channels.items()])
                start = end + 8 * self.height
                expected = start + self.height * row_dtype.itemsize
                if size < expected:
                    raise DatasetError(f"{name}: truncated ({size} bytes, expected {expected})")
                _check_offsets(name, f, end, start, self.height, row_dtype.itemsize)
        except FileNotFoundError:
            raise DatasetError(f"{name}: missing") from None
        except OSError as exc:
            reason = _one_line(exc.strerror or str(exc))
            raise DatasetError(f"{name}: cannot read ({reason})") from None
        self._map = np.memmap(self.path, row_dtype, mode="r", offset=start, shape=(self.height,))
        ys, sizes = self._map["y"][[0, -1]], self._map["size"][[0, -1]]
        if ys.tolist() != [y0, y1] or (sizes != row_dtype.itemsize - 8).any():
            raise DatasetError(f"{name}: unexpected row layout (scan line headers)")

    def __getitem__(self, channel: str) -> np.ndarray:
        if channel not in self.channels:
            raise DatasetError(f"{self.path}: no channel {channel!r}")
        if self.channels[channel] not in _PIXEL_TYPES:
            raise DatasetError(f"{self.path}: channel {channel!r} is not a FLOAT or UINT channel")
        return self._map[channel]


def _read_header(name: str, f, size: int) -> tuple[dict, int]:
    """Parse the header from ``f``, reading more than the first 1 MiB when needed."""
    limit = 1 << 20
    while True:
        f.seek(0)
        head = f.read(min(size, limit))
        if head[:4] != EXR_MAGIC:
            raise DatasetError(f"{name}: not an OpenEXR file")
        try:
            attrs, end = _parse_header(name, head)
        except _NeedMore:
            if len(head) >= size:
                raise DatasetError(f"{name}: truncated or corrupt header") from None
            limit *= 4
            continue
        break
    (version,) = struct.unpack_from("<i", head, 4)
    if version & 0xFF != 2:
        raise DatasetError(f"{name}: unsupported OpenEXR version {version & 0xFF}")
    if version & _FLAGS_UNSTREAMABLE:
        raise _NotStreamable(f"{name}: tiled, deep or multi-part EXR; only scanline files stream")
    if "channels" not in attrs or "dataWindow" not in attrs:
        raise DatasetError(f"{name}: corrupt header (no channels or dataWindow)")
    if attrs.get("compression") != 0:
        raise _NotStreamable(f"{name}: compressed EXR; only uncompressed files stream")
    if attrs.get("lineOrder", 0) != 0:
        raise _NotStreamable(f"{name}: line order is not increasing y; cannot stream")
    return attrs, end


def _check_offsets(name: str, f, end: int, start: int, height: int, row_size: int) -> None:
    """Check that the offset table gives the contiguous increasing-y row layout."""
    f.seek(end)
    for first in range(0, height, _TABLE_CHUNK):
        count = min(_TABLE_CHUNK, height - first)
        table = np.frombuffer(f.read(8 * count), "<u8")
        want = start + (first + np.arange(count, dtype=np.uint64)) * np.uint64(row_size)
        if table.size != count or not np.array_equal(table, want):
            raise DatasetError(f"{name}: unexpected row layout (offset table)")


def _parse_header(name: str, head: bytes):
    """Attributes and end of a single-part header; _NeedMore if ``head`` ends inside it."""
    pos, attrs = 8, {}
    try:
        while True:
            if pos >= len(head):
                raise _NeedMore
            if head[pos] == 0:
                return attrs, pos + 1
            a_end = head.find(b"\0", pos)
            t_end = head.find(b"\0", a_end + 1) if a_end >= 0 else -1
            if t_end < 0 or t_end + 5 > len(head):
                raise _NeedMore
            key, kind = head[pos:a_end].decode(), head[a_end + 1:t_end].decode()
            (n,) = struct.unpack_from("<i", head, t_end + 1)
            if n < 0:
                raise ValueError
            if t_end + 5 + n > len(head):
                raise _NeedMore
            attrs[key] = _decode(kind, head[t_end + 5:t_end + 5 + n])
            pos = t_end + 5 + n
    except (IndexError, KeyError, ValueError, struct.error, UnicodeDecodeError):
        raise DatasetError(f"{name}: truncated or corrupt header") from None


def _decode(kind: str, payload: bytes):
    if kind == "string":
        return payload.decode()
    if kind in ("compression", "lineOrder"):
        return payload[0]
    if kind == "box2i":
        return struct.unpack("<iiii", payload)
    if kind == "chlist":
        out, pos = {}, 0
        while payload[pos] != 0:
            end = payload.index(b"\0", pos)
            ptype, _, xs, ys = struct.unpack_from("<iB3xii", payload, end + 1)
            if (xs, ys) != (1, 1):
                raise ValueError("subsampled channel")
            out[payload[pos:end].decode()] = _DTYPES[ptype]
            pos = end + 1 + 16
        return out
    return payload


def read_channel(path, channel: str) -> tuple[np.ndarray, dict[str, str]]:
    """One channel (height, width) and the custom attributes of any scanline EXR.

    Uncompressed files are memory-mapped (read lazily, bounded memory); compressed,
    tiled or otherwise unstreamable ones (from other tools) are read whole through the
    OpenEXR library. Raises DatasetError (one line, naming the file) as
    :class:`ExrRows` and :func:`sunstrip.dataset.read_strips_exr` do.
    """
    try:
        rows = ExrRows(path)
    except _NotStreamable:
        from sunstrip.dataset import read_strips_exr

        channels, attributes = read_strips_exr(path, channel)
        return channels[channel], attributes
    return rows[channel], rows.attributes
