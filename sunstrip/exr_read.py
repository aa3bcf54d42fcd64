"""OpenEXR reads in bounded memory: uncompressed scanline parts as memory maps, ZIP
parts (the sparse flags of ``exposed.exr``) decoded chunk by chunk.

Files of other layouts (tiled, deep, other compressions, decreasing line order) are
refused with :class:`~sunstrip.exr_format.NotStreamable` by :class:`ExrRows`;
:func:`read_channel` then reads them whole through the OpenEXR library.
"""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np

from sunstrip.dataset import DatasetError, _one_line
from sunstrip.exr_format import (
    NO_COMPRESSION,
    STANDARD,
    UNSTREAMABLE,
    ZIP_COMPRESSION,
    ZIP_LINES,
    NeedMore,
    NotStreamable,
    parse_headers,
    zip_decode,
)

_TABLE_CHUNK = 1 << 17
"""Offset-table entries checked per read (1 MiB)."""


class ExrRows:
    """A memory map of the uncompressed part of a scanline EXR: ``rows[name]`` is
    (height, width).

    The part is the only one of a single-part file, or the first of a multi-part file
    (whose other parts :meth:`read_part` decodes).

    Attributes
    ----------
    attributes : dict of the part's custom string header attributes
    channels : dict name -> numpy dtype
    width, height : int
    parts : list of the part names (``[None]`` for a single-part file)

    Raises
    ------
    DatasetError
        If the file is missing or unreadable, not an OpenEXR file, truncated or corrupt,
        or (NotStreamable) not laid out as an uncompressed scanline part with increasing
        line order and contiguous rows. The message is one line naming the file.
    """

    def __init__(self, path):
        self.path = Path(path)
        name = str(self.path)
        try:
            self._size = self.path.stat().st_size
            with open(self.path, "rb") as f:
                headers, end = _read_headers(name, f, self._size)
                self._headers = headers
                attrs = headers[0]
                self.width, self.height = _window(name, attrs)
                if attrs.get("compression") != NO_COMPRESSION:
                    raise NotStreamable(f"{name}: compressed EXR; only uncompressed files "
                                        "stream")
                self.channels = attrs["channels"]
                self.attributes = {k: v for k, v in attrs.items()
                                   if isinstance(v, str) and k not in STANDARD}
                self.parts = [h.get("name") for h in headers]
                multi = len(headers) > 1
                self._tables = [end]
                for h in headers:
                    self._tables.append(self._tables[-1] + 8 * _chunk_count(name, h))
                prefix = [("part", "<i4")] if multi else []
                row_dtype = np.dtype(prefix + [("y", "<i4"), ("size", "<i4")]
                                     + [(n, dt, (self.width,))
                                        for n, dt in self.channels.items()])
                start = self._tables[-1]
                expected = start + self.height * row_dtype.itemsize
                if self._size < expected:
                    raise DatasetError(f"{name}: truncated ({self._size} bytes, expected "
                                       f"{expected})")
                _check_offsets(name, f, end, start, self.height, row_dtype.itemsize)
        except FileNotFoundError:
            raise DatasetError(f"{name}: missing") from None
        except OSError as exc:
            reason = _one_line(exc.strerror or str(exc))
            raise DatasetError(f"{name}: cannot read ({reason})") from None
        self._map = np.memmap(self.path, row_dtype, mode="r", offset=start, shape=(self.height,))
        ys, sizes = self._map["y"][[0, -1]], self._map["size"][[0, -1]]
        head = 12 if multi else 8
        if ys.tolist() != [0, self.height - 1] or (sizes != row_dtype.itemsize - head).any() or (
                multi and self._map["part"][[0, -1]].any()):
            raise DatasetError(f"{name}: unexpected row layout (scan line headers)")

    def __getitem__(self, channel: str) -> np.ndarray:
        if channel not in self.channels:
            raise DatasetError(f"{self.path}: no channel {channel!r}")
        return self._map[channel]

    def read_part(self, part: str, rows: tuple[int, int] | None = None
                  ) -> dict[str, np.ndarray]:
        """Decode a ZIP (or uncompressed) part of a multi-part file: its channels as
        (height, width) arrays, or only rows ``first .. last - 1`` of them (``rows``).

        Memory: the rows decoded. Identical chunks (all-zero ones, typically) are inflated
        once.
        """
        name = str(self.path)
        if part not in self.parts[1:]:
            raise DatasetError(f"{name}: no part {part!r} besides the first "
                               f"(parts: {self.parts})")
        index = self.parts.index(part)
        attrs = self._headers[index]
        if _window(name, attrs) != (self.width, self.height):
            raise NotStreamable(f"{name}: part {part!r} has another data window")
        compression = attrs.get("compression")
        if compression not in (NO_COMPRESSION, ZIP_COMPRESSION):
            raise NotStreamable(f"{name}: part {part!r}: compression {compression} is "
                                "neither none nor ZIP")
        lines = ZIP_LINES if compression == ZIP_COMPRESSION else 1
        channels = attrs["channels"]
        line_dtype = np.dtype([(n, dt, (self.width,)) for n, dt in channels.items()])
        n_chunks = _chunk_count(name, attrs)
        if n_chunks != -(-self.height // lines):
            raise DatasetError(f"{name}: part {part!r}: {n_chunks} chunks for "
                               f"{self.height} lines")
        first, last = (0, self.height) if rows is None else rows
        if not 0 <= first <= last <= self.height:
            raise ValueError(f"rows {first}..{last} outside 0..{self.height}")
        out = np.empty(last - first, line_dtype)
        cache: dict[bytes, bytes] = {}
        try:
            with open(self.path, "rb") as f:
                f.seek(self._tables[index])
                table = np.frombuffer(f.read(8 * n_chunks), "<u8")
                if table.size != n_chunks:
                    raise DatasetError(f"{name}: truncated (offset table of {part!r})")
                for i in range(first // lines, -(-last // lines)):
                    offset = int(table[i])
                    lo = i * lines
                    hi = min(lo + lines, self.height)
                    raw_size = (hi - lo) * line_dtype.itemsize
                    f.seek(offset)
                    head = np.frombuffer(f.read(12), "<i4")
                    if head.size != 3 or head[0] != index or head[1] != lo or not (
                            0 < head[2] <= raw_size) or offset + 12 + head[2] > self._size:
                        raise DatasetError(f"{name}: corrupt chunk {i} of part {part!r}")
                    data = f.read(int(head[2]))
                    if len(data) < raw_size:
                        if data not in cache:
                            cache[data] = zip_decode(data, raw_size)
                        data = cache[data]
                    a, b = max(lo, first), min(hi, last)
                    out[a - first:b - first] = np.frombuffer(data, line_dtype)[a - lo:b - lo]
        except (zlib.error, ValueError):
            raise DatasetError(f"{name}: corrupt chunk data in part {part!r}") from None
        except OSError as exc:
            raise DatasetError(f"{name}: cannot read ({_one_line(str(exc))})") from None
        return {n: out[n] for n in channels}


def _window(name: str, attrs: dict) -> tuple[int, int]:
    x0, y0, x1, y1 = attrs["dataWindow"]
    width, height = x1 - x0 + 1, y1 - y0 + 1
    if width < 1 or height < 1:
        raise DatasetError(f"{name}: corrupt header (empty data window)")
    return width, height


def _chunk_count(name: str, attrs: dict) -> int:
    if "chunkCount" in attrs:
        return attrs["chunkCount"]
    lines = ZIP_LINES if attrs.get("compression") == ZIP_COMPRESSION else 1
    return -(-_window(name, attrs)[1] // lines)


def _read_headers(name: str, f, size: int) -> tuple[list[dict], int]:
    """Parse the headers from ``f``, reading more than the first 1 MiB when needed."""
    limit = 1 << 20
    while True:
        f.seek(0)
        head = f.read(min(size, limit))
        try:
            version, headers, end = parse_headers(name, head)
        except NeedMore:
            if len(head) >= size:
                raise DatasetError(f"{name}: truncated or corrupt header") from None
            limit *= 4
            continue
        break
    if version & 0xFF != 2:
        raise DatasetError(f"{name}: unsupported OpenEXR version {version & 0xFF}")
    if version & UNSTREAMABLE or any(h.get("type", "scanlineimage") != "scanlineimage"
                                     for h in headers):
        raise NotStreamable(f"{name}: tiled or deep EXR; only scanline files stream")
    for h in headers:
        if "channels" not in h or "dataWindow" not in h:
            raise DatasetError(f"{name}: corrupt header (no channels or dataWindow)")
        if h.get("lineOrder", 0) != 0:
            raise NotStreamable(f"{name}: line order is not increasing y; cannot stream")
    return headers, end


def _check_offsets(name: str, f, end: int, start: int, height: int, row_size: int) -> None:
    """Check that the offset table gives the contiguous increasing-y row layout."""
    f.seek(end)
    for first in range(0, height, _TABLE_CHUNK):
        count = min(_TABLE_CHUNK, height - first)
        table = np.frombuffer(f.read(8 * count), "<u8")
        want = start + (first + np.arange(count, dtype=np.uint64)) * np.uint64(row_size)
        if table.size != count or not np.array_equal(table, want):
            raise DatasetError(f"{name}: unexpected row layout (offset table)")


def read_channel(path, channel: str) -> tuple[np.ndarray, dict[str, str]]:
    """One channel (height, width) and the custom attributes of any scanline EXR.

    Uncompressed files are memory-mapped (read lazily, bounded memory); compressed,
    tiled or otherwise unstreamable ones (from other tools) are read whole through the
    OpenEXR library. Raises DatasetError (one line, naming the file) as
    :class:`ExrRows` and :func:`sunstrip.dataset.read_strips_exr` do.
    """
    try:
        rows = ExrRows(path)
    except NotStreamable:
        from sunstrip.dataset import read_strips_exr

        channels, attributes = read_strips_exr(path, channel)
        return channels[channel], attributes
    return rows[channel], rows.attributes
