"""The OpenEXR file layout that :mod:`sunstrip.exr_write` writes and
:mod:`sunstrip.exr_read` maps: headers, pixel types, chunk layouts and the ZIP codec.

An OpenEXR scanline file is::

    magic, version | header ... \\0 [| header ... \\0 ... \\0 (multi-part)] |
    offset table per part (chunkCount x uint64) | chunks

A chunk of a single-part file is ``int32 y, int32 byte count, data``; in a multi-part
file it starts with the ``int32`` part number. The data of an *uncompressed* part are one
scan line per chunk, each channel's ``width`` values in the channel list's (alphabetical)
order, little-endian, so a part whose chunks lie contiguous in increasing y is a plain
array of records: that is what makes the files stream and memory-map. A *ZIP* part packs
16 scan lines per chunk, reordered and delta-coded (:func:`zip_encode`) and deflated; a
chunk that would not shrink is stored raw (the reader tells by its byte count).

Pixel types: UINT (uint32), HALF (float16), FLOAT (float32).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from sunstrip.dataset import EXR_MAGIC, DatasetError

PIXEL_TYPES = {np.dtype("<u4"): 0, np.dtype("<f2"): 1, np.dtype("<f4"): 2}
"""numpy dtype -> OpenEXR pixel type."""
DTYPES = {code: dtype for dtype, code in PIXEL_TYPES.items()}
NO_COMPRESSION, ZIP_COMPRESSION = 0, 3
ZIP_LINES = 16
"""Scan lines per chunk of a ZIP part."""
MULTIPART = 0x1000
UNSTREAMABLE = 0x200 | 0x800
"""Version flags for tiled and deep files."""
STANDARD = frozenset({"channels", "compression", "dataWindow", "displayWindow", "lineOrder",
                      "pixelAspectRatio", "screenWindowCenter", "screenWindowWidth", "type",
                      "name", "version", "chunkCount", "tiles", "view", "multiView"})
MAX_NAME = 31
"""Longest attribute or channel name (bytes) without the EXR "long names" flag."""


class NotStreamable(DatasetError):
    """A valid EXR whose layout this package does not map (read it through the library)."""


class NeedMore(Exception):
    """The header runs past the bytes read so far."""


def check_name(what: str, name) -> None:
    """Raise ValueError unless ``name`` is a usable channel / attribute / part name."""
    if not isinstance(name, str) or not name or "\0" in name:
        raise ValueError(f"{what} {name!r}: must be a non-empty string without NUL")
    if len(name.encode()) > MAX_NAME:
        raise ValueError(f"{what} {name!r}: longer than {MAX_NAME} bytes")


def pixel_dtype(what: str, dtype) -> np.dtype:
    """The little-endian dtype of a channel, or ValueError for a type EXR lacks."""
    dt = np.dtype(dtype).newbyteorder("<")
    if dt not in PIXEL_TYPES:
        raise ValueError(f"{what}: dtype {np.dtype(dtype)} is not float32, float16 or uint32")
    return dt


def _attr(name: str, kind: str, payload: bytes) -> bytes:
    return name.encode() + b"\0" + kind.encode() + b"\0" + struct.pack("<i", len(payload)) + payload


@dataclass(frozen=True)
class Part:
    """One part of a file to write: channels (sorted by name), compression, name."""

    channels: dict[str, np.dtype]
    compression: int = NO_COMPRESSION
    name: str | None = None

    @property
    def lines_per_chunk(self) -> int:
        return ZIP_LINES if self.compression == ZIP_COMPRESSION else 1

    def chunk_count(self, height: int) -> int:
        return -(-height // self.lines_per_chunk)


def file_header(parts: Sequence[Part], width: int, height: int,
                attributes: Mapping[str, str]) -> bytes:
    """Magic, version and headers of a single-part (one ``Part``, no name) or multi-part
    scanline file; the custom ``attributes`` go into every part's header."""
    multi = len(parts) > 1
    window = struct.pack("<iiii", 0, 0, width - 1, height - 1)
    out = [EXR_MAGIC, struct.pack("<i", 2 | (MULTIPART if multi else 0))]
    for part in parts:
        chlist = b"".join(n.encode() + b"\0" + struct.pack("<iB3xii", PIXEL_TYPES[dt], 0, 1, 1)
                          for n, dt in part.channels.items()) + b"\0"
        attrs = [_attr("channels", "chlist", chlist),
                 _attr("compression", "compression", bytes([part.compression])),
                 _attr("dataWindow", "box2i", window),
                 _attr("displayWindow", "box2i", window),
                 _attr("lineOrder", "lineOrder", b"\0"),
                 _attr("pixelAspectRatio", "float", struct.pack("<f", 1.0)),
                 _attr("screenWindowCenter", "v2f", struct.pack("<ff", 0.0, 0.0)),
                 _attr("screenWindowWidth", "float", struct.pack("<f", 1.0))]
        if multi:
            attrs += [_attr("name", "string", part.name.encode()),
                      _attr("type", "string", b"scanlineimage"),
                      _attr("chunkCount", "int", struct.pack("<i", part.chunk_count(height)))]
        attrs += [_attr(k, "string", v.encode()) for k, v in sorted(attributes.items())]
        out += [*attrs, b"\0"]
    if multi:
        out.append(b"\0")
    return b"".join(out)


def parse_headers(name: str, head: bytes) -> tuple[int, list[dict], int]:
    """Version, the part headers and the offset of the first offset table.

    Raises NeedMore if ``head`` ends inside the headers, DatasetError (one line) if they
    are corrupt.
    """
    if head[:4] != EXR_MAGIC:
        raise DatasetError(f"{name}: not an OpenEXR file")
    if len(head) < 8:
        raise NeedMore
    (version,) = struct.unpack_from("<i", head, 4)
    pos, headers = 8, []
    while True:
        attrs, pos = _parse_header(name, head, pos)
        headers.append(attrs)
        if not version & MULTIPART:
            return version, headers, pos
        if pos >= len(head):
            raise NeedMore
        if head[pos] == 0:
            return version, headers, pos + 1


def _parse_header(name: str, head: bytes, pos: int) -> tuple[dict, int]:
    attrs = {}
    try:
        while True:
            if pos >= len(head):
                raise NeedMore
            if head[pos] == 0:
                return attrs, pos + 1
            a_end = head.find(b"\0", pos)
            t_end = head.find(b"\0", a_end + 1) if a_end >= 0 else -1
            if t_end < 0 or t_end + 5 > len(head):
                raise NeedMore
            key, kind = head[pos:a_end].decode(), head[a_end + 1:t_end].decode()
            (n,) = struct.unpack_from("<i", head, t_end + 1)
            if n < 0:
                raise ValueError
            if t_end + 5 + n > len(head):
                raise NeedMore
            attrs[key] = _decode(kind, head[t_end + 5:t_end + 5 + n])
            pos = t_end + 5 + n
    except (IndexError, KeyError, ValueError, struct.error, UnicodeDecodeError):
        raise DatasetError(f"{name}: truncated or corrupt header") from None


def _decode(kind: str, payload: bytes):
    if kind == "string":
        return payload.decode()
    if kind in ("compression", "lineOrder"):
        return payload[0]
    if kind == "int":
        return struct.unpack("<i", payload)[0]
    if kind == "box2i":
        return struct.unpack("<iiii", payload)
    if kind == "chlist":
        out, pos = {}, 0
        while payload[pos] != 0:
            end = payload.index(b"\0", pos)
            ptype, _, xs, ys = struct.unpack_from("<iB3xii", payload, end + 1)
            if (xs, ys) != (1, 1):
                raise ValueError("subsampled channel")
            out[payload[pos:end].decode()] = DTYPES[ptype]
            pos = end + 1 + 16
        return out
    return payload


def zip_encode(raw: bytes) -> bytes:
    """OpenEXR's ZIP pre-pass and deflate.

    Notes
    -----
    The bytes b are split into the even- and odd-indexed ones, t = (b_0, b_2, ..., b_1,
    b_3, ...), then delta-coded, d_0 = t_0, d_i = (t_i - t_(i-1) + 128) mod 256, and
    deflated (zlib format).
    """
    b = np.frombuffer(raw, np.uint8)
    t = np.concatenate([b[0::2], b[1::2]])
    d = t.copy()
    d[1:] = t[1:] - t[:-1] + np.uint8(128)  # uint8 arithmetic wraps mod 256
    return zlib.compress(d.tobytes(), 6)


def zip_decode(data: bytes, size: int) -> bytes:
    """Inverse of :func:`zip_encode` for ``size`` raw bytes (zlib.error when corrupt)."""
    d = np.frombuffer(zlib.decompress(data), np.uint8)
    if d.size != size:
        raise zlib.error(f"{d.size} bytes inflated, expected {size}")
    step = d.copy()
    step[1:] -= np.uint8(128)
    t = np.cumsum(step, dtype=np.uint8)  # wraps mod 256
    b = np.empty(size, np.uint8)
    half = (size + 1) // 2
    b[0::2], b[1::2] = t[:half], t[half:]
    return b.tobytes()
