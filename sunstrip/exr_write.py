"""Streaming OpenEXR writes: row block by row block, from one or many processes,
atomically renamed into place, so datasets of any length pass in bounded memory.

The OpenEXR Python bindings write whole images only. :class:`ExrRowWriter` writes the
layouts of :mod:`sunstrip.exr_format` itself:

* a single-part uncompressed scanline file (``frames.exr``), row by row or, after
  :meth:`ExrRowWriter.allocate`, at random from worker processes;
* a two-part file (``exposed.exr``): an uncompressed part of dense channels (mapped by
  readers) and a ZIP part of *sparse* channels, mostly zero (the detector's flags),
  whose all-zero 16-line chunks take ~28 bytes instead of 16 x 300.

Files written here are read by the OpenEXR library (tests check both layouts).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sunstrip.dataset import DatasetError, _remove_quietly, _temp_path
from sunstrip.exr_format import (
    STANDARD,
    ZIP_COMPRESSION,
    ZIP_LINES,
    Part,
    check_name,
    file_header,
    pixel_dtype,
    zip_encode,
)
from sunstrip.row_io import RowTarget

_TABLE_ROWS = 1 << 20
"""Offset-table entries computed and written at a time."""


class ExrRowWriter:
    """Write a scanline EXR in row blocks; atomic on :meth:`close`.

    Parameters
    ----------
    path : path
        Target file; a hidden temp file beside it is renamed onto it when all rows are in.
    width, height : int
        Columns (pixels) and rows of the image.
    channels : mapping name -> numpy dtype
        The uncompressed (dense) channels: ``float32`` (FLOAT), ``float16`` (HALF) or
        ``uint32`` (UINT); at least one.
    attributes : mapping str -> str
        Custom header attributes (names up to 31 bytes, like channel names).
    sparse : mapping name -> numpy dtype, optional
        Channels of a second, ZIP-compressed part for mostly-zero data. The file is then
        multi-part, its parts named ``part_names``; the sparse chunks are added in row
        order with :meth:`append_sparse` after :meth:`allocate`.
    part_names : (str, str)
    durable : bool
        fsync the file before the rename: a power cut after the rename cannot lose it.
        False keeps only the atomicity (the rename). (Rows written through
        :class:`~sunstrip.row_io.RowTarget` go by O_DIRECT anyway, mostly.)

    Use as a context manager; an exception inside removes the temp file and leaves any
    existing target untouched.

    Raises
    ------
    ValueError
        For a bad size, channel or attribute (nothing is written), and from the write
        methods and :meth:`close` for wrong arrays, order or row count.
    DatasetError
        From :meth:`allocate` when the disk cannot hold the file (one line).
    """

    def __init__(self, path, width: int, height: int, channels: Mapping[str, np.dtype],
                 attributes: Mapping[str, str], *, sparse: Mapping[str, np.dtype] | None = None,
                 part_names: tuple[str, str] = ("dense", "sparse"), durable: bool = True):
        if width < 1 or height < 1:
            raise ValueError(f"image size {width} x {height}: both must be >= 1")
        if not channels:
            raise ValueError("channels: at least one channel is required")
        self.path, self.width, self.height = Path(path), int(width), int(height)
        self.durable = durable
        self.parts = [self._part(channels, 0, part_names[0] if sparse else None)]
        if sparse:
            if set(sparse) & set(channels):
                raise ValueError(f"channels {sorted(set(sparse) & set(channels))}: both dense "
                                 "and sparse")
            for name in part_names:
                check_name("part", name)
            self.parts.append(self._part(sparse, ZIP_COMPRESSION, part_names[1]))
        self.dtypes = self.parts[0].channels
        for key, value in attributes.items():
            check_name("attribute", key)
            if key in STANDARD or not isinstance(value, str):
                raise ValueError(f"attribute {key!r}: must be a custom name -> str")
        prefix = [("part", "<i4")] if sparse else []
        self.row_dtype = np.dtype(prefix + [("y", "<i4"), ("size", "<i4")]
                                  + [(n, dt, (self.width,)) for n, dt in self.dtypes.items()])
        header = file_header(self.parts, self.width, self.height, attributes)
        n_sparse = self.parts[1].chunk_count(self.height) if sparse else 0
        self._sparse_table = len(header) + 8 * self.height
        self._start = self._sparse_table + 8 * n_sparse
        self._sparse_done = 0
        self._zero_chunks: dict[int, bytes] = {}
        self.rows_written = 0
        self._closed = False
        self._tmp = _temp_path(self.path, ".tmp.exr")
        self._file = open(self._tmp, "xb")  # closed in close() / abort()
        try:
            self._file.write(header)
            for first in range(0, self.height, _TABLE_ROWS):  # in pieces: bounded memory
                rows = np.arange(first, min(first + _TABLE_ROWS, self.height), dtype=np.uint64)
                offsets = np.uint64(self._start) + rows * np.uint64(self.row_dtype.itemsize)
                self._file.write(offsets.astype("<u8").tobytes())
            # the sparse table: sized by allocate(), filled in by append_sparse()
            self._file.seek(8 * n_sparse, os.SEEK_CUR)
        except BaseException:
            self.abort()
            raise

    @staticmethod
    def _part(channels: Mapping[str, np.dtype], compression: int, name: str | None) -> Part:
        for n in channels:
            check_name("channel", n)
        return Part({n: pixel_dtype(f"channel {n!r}", channels[n]) for n in sorted(channels)},
                    compression, name)

    def write_rows(self, rows: Mapping[str, np.ndarray]) -> None:
        """Append the next rows of a single-part file: each channel an array
        (n_rows, width) of its dtype; ``rows`` must hold exactly the writer's channels,
        all with the same row count."""
        if self._closed:
            raise ValueError(f"{self.path}: writer is closed")
        if len(self.parts) > 1:
            raise ValueError(f"{self.path}: a two-part file is written through allocate()")
        n = _row_count(rows, self.dtypes, self.width)
        if self.rows_written + n > self.height:
            raise ValueError(f"{self.path}: more than {self.height} rows")
        block = np.empty(n, self.row_dtype)
        block["y"] = np.arange(self.rows_written, self.rows_written + n)
        block["size"] = self.row_dtype.itemsize - 8
        for name in self.dtypes:
            block[name] = rows[name]
        self._file.write(block.tobytes())
        self.rows_written += n

    def allocate(self) -> RowTarget:
        """Size the file for all dense rows and hand them out for random access.

        The returned (picklable) :class:`~sunstrip.row_io.RowTarget` writes whole rows,
        their chunk header included, at their place, from this or from worker processes
        (O_DIRECT for whole pages); :meth:`close` then finishes the file (it trusts that
        every row was written).
        """
        if self._closed or self.rows_written:
            raise ValueError(f"{self.path}: allocate() must come before any rows")
        self._file.flush()
        size = self._start + self.height * self.row_dtype.itemsize
        try:
            self._file.truncate(size)
            if hasattr(os, "posix_fallocate"):  # the disk space up front: a full disk
                os.posix_fallocate(self._file.fileno(), 0, size)  # fails here, not later
        except OSError as exc:
            raise DatasetError(f"{self.path}: cannot allocate {size} bytes "
                               f"({exc.strerror or exc})") from None
        self._file.seek(0, os.SEEK_END)
        self.rows_written = self.height
        return RowTarget(self._tmp, self._start, self.row_dtype, self.height,
                         len(self.parts) > 1, self.durable)

    def sparse_target(self) -> SparseTarget:
        """The (picklable) encoder of the sparse part's chunks, for worker processes."""
        if len(self.parts) < 2:
            raise ValueError(f"{self.path}: no sparse part")
        return SparseTarget(self.width, self.height, self.parts[1].channels)

    def append_sparse(self, first_row: int, chunks: list[bytes | None]) -> None:
        """Append encoded sparse chunks (:meth:`SparseTarget.encode`), in row order.

        ``first_row`` must be where the previous call ended (0 at first).
        """
        if self._closed or self.rows_written != self.height or len(self.parts) < 2:
            raise ValueError(f"{self.path}: append_sparse() needs allocate() on a two-part file")
        done = self._sparse_done
        if first_row != done * ZIP_LINES:
            raise ValueError(f"{self.path}: sparse rows from {first_row}, expected "
                             f"{done * ZIP_LINES}")
        if done + len(chunks) > self.parts[1].chunk_count(self.height):
            raise ValueError(f"{self.path}: more than {self.height} sparse rows")
        payloads = [self._zero_chunk(i) if c is None else c
                    for i, c in enumerate(chunks, start=done)]
        sizes = np.fromiter(map(len, payloads), np.int64, len(payloads))
        heads = np.empty((len(payloads), 3), "<i4")
        heads[:, 0] = 1
        heads[:, 1] = (done + np.arange(len(payloads))) * ZIP_LINES
        heads[:, 2] = sizes
        ends = self._file.tell() + np.cumsum(sizes + 12)
        self._file.write(b"".join(b for pair in zip(heads, payloads, strict=True)
                                  for b in (pair[0].tobytes(), pair[1])))
        # their offsets straight into the table: memory does not grow with the file
        os.pwrite(self._file.fileno(), (ends - sizes - 12).astype("<u8").tobytes(),
                  self._sparse_table + 8 * done)
        self._sparse_done += len(payloads)

    def _zero_chunk(self, index: int) -> bytes:
        """The payload of sparse chunk ``index`` when all zero (one per line count)."""
        lines = min(ZIP_LINES, self.height - index * ZIP_LINES)
        if lines not in self._zero_chunks:
            self._zero_chunks[lines] = self.sparse_target().zero_chunk(lines)
        return self._zero_chunks[lines]

    def close(self) -> None:
        """Finish: check the row counts, flush, fsync (``durable``) and rename onto the
        target.

        On any failure the temp file is removed and the target is left untouched.
        """
        if self._closed:
            return
        if self.rows_written != self.height:
            self.abort()
            raise ValueError(f"{self.path}: {self.rows_written} of {self.height} rows written")
        if len(self.parts) > 1 and self._sparse_done != self.parts[1].chunk_count(self.height):
            self.abort()
            raise ValueError(f"{self.path}: {self._sparse_done * ZIP_LINES} of "
                             f"{self.height} sparse rows written")
        try:
            self._file.flush()
            if self.durable:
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


def _row_count(rows: Mapping[str, np.ndarray], dtypes: Mapping[str, np.dtype],
               width: int) -> int:
    """The common row count of ``rows``, which must hold exactly ``dtypes``' channels."""
    if sorted(rows) != list(dtypes):
        raise ValueError(f"channels {sorted(rows)}: expected {list(dtypes)}")
    n = None
    for name, dtype in dtypes.items():
        a = rows[name]
        if (not isinstance(a, np.ndarray) or a.ndim != 2 or a.shape[1] != width
                or a.dtype != dtype):
            got = f"{a.shape} {a.dtype}" if isinstance(a, np.ndarray) else type(a).__name__
            raise ValueError(f"channel {name!r}: expected (n, {width}) {dtype}, got {got}")
        if n is not None and a.shape[0] != n:
            raise ValueError("channels differ in row count")
        n = a.shape[0]
    return n


@dataclass(frozen=True)
class SparseTarget:
    """Encodes rows of the sparse part into its ZIP chunks (see ``sparse_target``)."""

    width: int
    height: int
    dtypes: dict[str, np.dtype]

    def encode(self, first_row: int, rows: Mapping[str, np.ndarray]) -> list[bytes | None]:
        """The chunks of rows ``first_row ..`` (a multiple of 16; the rows a whole number
        of chunks, or reaching the last row): None for an all-zero chunk, else its bytes
        (deflated, or raw when that is no smaller)."""
        n = _row_count(rows, self.dtypes, self.width)
        if first_row % ZIP_LINES or first_row + n > self.height or (
                n % ZIP_LINES and first_row + n != self.height):
            raise ValueError(f"sparse rows {first_row}..{first_row + n}: not whole chunks")
        arrays = [rows[name] for name in self.dtypes]
        full, tail = divmod(n, ZIP_LINES)
        busy = np.zeros(full + (tail > 0), bool)
        for a in arrays:
            bits = a.view(f"u{a.itemsize}")
            busy[:full] |= bits[:full * ZIP_LINES].reshape(full, ZIP_LINES * self.width).any(1)
            if tail:
                busy[full] |= bits[full * ZIP_LINES:].any()
        out: list[bytes | None] = [None] * busy.size
        for i in np.flatnonzero(busy).tolist():
            lines = range(i * ZIP_LINES, min((i + 1) * ZIP_LINES, n))
            raw = b"".join(a[line].astype(a.dtype.newbyteorder("<"), copy=False).tobytes()
                           for line in lines for a in arrays)
            packed = zip_encode(raw)
            out[i] = packed if len(packed) < len(raw) else raw
        return out

    def zero_chunk(self, lines: int) -> bytes:
        """The deflated chunk of ``lines`` all-zero lines."""
        size = lines * self.width * sum(dt.itemsize for dt in self.dtypes.values())
        return zip_encode(bytes(size))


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
