"""Row writes at random places of a preallocated file, from worker processes: O_DIRECT
for the whole 4 KiB pages of a block, plain ``pwrite`` for the rest, on a thread so that
the caller computes meanwhile (see :meth:`sunstrip.exr_write.ExrRowWriter.allocate`).

Why O_DIRECT: on the 2-core machine, writing a 5.8 GiB exposure through the page cache
cost the worker processes 11-19 s of kernel time (page allocation, reclaim, write-back)
against 9-10 s for the detector itself; written by O_DIRECT, 1.5 s.
"""

from __future__ import annotations

import errno
import os
import queue
import threading
from dataclasses import dataclass

import numpy as np

from sunstrip.dataset import start_writeback

DIRECT_ALIGN = 4096
"""Alignment (bytes) of file offsets, lengths and memory for O_DIRECT writes."""


@dataclass
class RowFiles:
    """Write descriptors of a :class:`RowTarget`'s file: buffered, and O_DIRECT where the
    file system takes it (None otherwise). Close them with :meth:`close`."""

    fd: int
    direct_fd: int | None

    def close(self) -> None:
        for fd in (self.fd, self.direct_fd):
            if fd is not None:
                os.close(fd)
        self.fd, self.direct_fd = -1, None


@dataclass(frozen=True)
class RowTarget:
    """The preallocated dense rows of an :class:`ExrRowWriter` temp file (``allocate``).

    Rows go to disk by O_DIRECT (the whole 4 KiB pages of a block: no page cache, whose
    upkeep on the 2-core machine cost more CPU than the detector itself for gigabyte
    files) and by plain ``pwrite`` for the partial pages at a block's ends (and
    everywhere when the file system refuses O_DIRECT).
    """

    path: str
    offset: int
    row_dtype: np.dtype
    height: int
    multipart: bool = False
    """The chunks start with a part number (this part's: 0)."""
    writeback: bool = True

    def empty_rows(self, first: int, n: int, scratch: np.ndarray | None = None) -> np.ndarray:
        """A buffer for rows ``first .. first + n`` with their chunk headers filled in,
        placed in memory so that its whole file pages can go by O_DIRECT.

        ``scratch``: a uint8 array of at least ``n`` rows + 4 KiB (:meth:`scratch`) to
        place it in; reusing one saves page faults.
        """
        if first < 0 or first + n > self.height:
            raise ValueError(f"rows {first}..{first + n} outside 0..{self.height}")
        nbytes = n * self.row_dtype.itemsize
        if scratch is None or scratch.dtype != np.uint8 or scratch.size < nbytes + DIRECT_ALIGN:
            scratch = np.empty(nbytes + DIRECT_ALIGN, np.uint8)
        start = self.offset + first * self.row_dtype.itemsize
        shift = (start - scratch.ctypes.data) % DIRECT_ALIGN  # memory = file, mod 4 KiB
        rows = scratch[shift:shift + nbytes].view(self.row_dtype)
        if self.multipart:
            rows["part"] = 0
        rows["y"] = np.arange(first, first + n)
        rows["size"] = self.row_dtype.itemsize - (12 if self.multipart else 8)
        return rows

    def scratch(self, n: int) -> np.ndarray:
        """Scratch memory for :meth:`empty_rows` of up to ``n`` rows."""
        return np.empty(n * self.row_dtype.itemsize + DIRECT_ALIGN, np.uint8)

    def open(self) -> RowFiles:
        """Write descriptors of the file, for repeated :meth:`write` calls (close them)."""
        fd = os.open(self.path, os.O_WRONLY)
        direct = getattr(os, "O_DIRECT", 0)
        try:
            direct_fd = os.open(self.path, os.O_WRONLY | direct) if direct else None
        except OSError:  # e.g. tmpfs: plain writes only
            direct_fd = None
        return RowFiles(fd, direct_fd)

    def write(self, rows: np.ndarray, files: RowFiles | None = None) -> None:
        """Write a buffer from :meth:`empty_rows` at its place: its whole 4 KiB pages by
        O_DIRECT when it is aligned in memory and the file takes it, the rest by
        ``pwrite`` (with ``writeback``, started to disk at once: Linux)."""
        first = int(rows["y"][0])
        own = files is None
        if own:
            files = self.open()
        try:
            data = memoryview(rows).cast("B")
            start = self.offset + first * self.row_dtype.itemsize
            end = start + len(data)
            lo = -(-start // DIRECT_ALIGN) * DIRECT_ALIGN
            hi = end // DIRECT_ALIGN * DIRECT_ALIGN
            aligned = (rows.ctypes.data + (lo - start)) % DIRECT_ALIGN == 0
            if files.direct_fd is not None and hi > lo and aligned:
                try:
                    _pwrite_all(files.direct_fd, data[lo - start:hi - start], lo)
                except OSError as exc:
                    if exc.errno not in (errno.EINVAL, errno.EOPNOTSUPP):
                        raise
                    os.close(files.direct_fd)  # not after all: plain writes from now on
                    files.direct_fd = None
                    lo = hi = start
            else:
                lo = hi = start
            for a, b in ((start, lo), (hi, end)):
                if b > a:
                    _pwrite_all(files.fd, data[a - start:b - start], a)
                    if self.writeback:
                        start_writeback(files.fd, a, b - a)
        finally:
            if own:
                files.close()


class BackgroundRows:
    """Write a :class:`RowTarget`'s rows on a thread, so that the caller computes the next
    rows while the disk takes the last ones (an O_DIRECT write waits for the device).

    ``depth`` scratch buffers take turns; :meth:`rows` hands out a free one (blocking
    while all are in flight), :meth:`submit` queues it, :meth:`flush` waits for all and
    raises the first write error (a later :meth:`submit` raises it too).
    """

    def __init__(self, target: RowTarget, max_rows: int, depth: int = 3):
        self.target, self._files = target, target.open()
        self._todo: queue.Queue = queue.Queue()
        self._free: queue.Queue = queue.Queue()
        for _ in range(depth):
            self._free.put(target.scratch(max_rows))
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="sunstrip-rows", daemon=True)
        self._thread.start()

    def rows(self, first: int, n: int) -> np.ndarray:
        """A free buffer for rows ``first .. first + n`` (see :meth:`RowTarget.empty_rows`)."""
        scratch = self._free.get()
        return self.target.empty_rows(first, n, scratch)

    def submit(self, rows: np.ndarray) -> None:
        """Queue rows from :meth:`rows` for writing."""
        if self._error is not None:
            raise self._error
        self._todo.put(rows)

    def flush(self) -> None:
        """Wait until every submitted row is written; raise the first error."""
        self._todo.join()
        if self._error is not None:
            raise self._error

    def close(self) -> None:
        """Flush, stop the thread and close the descriptors."""
        try:
            self.flush()
        finally:
            self._todo.put(None)
            self._thread.join()
            self._files.close()

    def _run(self) -> None:
        while True:
            rows = self._todo.get()
            try:
                if rows is None:
                    return
                if self._error is None:
                    self.target.write(rows, self._files)
            except BaseException as exc:  # reported by submit() / flush()
                self._error = exc
            finally:
                if rows is not None:
                    self._free.put(_scratch_of(rows))
                self._todo.task_done()


def _scratch_of(rows: np.ndarray) -> np.ndarray:
    """The uint8 scratch array a buffer from :meth:`RowTarget.empty_rows` lives in."""
    base = rows
    while base.base is not None and isinstance(base.base, np.ndarray):
        base = base.base
    return base


def _pwrite_all(fd: int, data: memoryview, pos: int) -> None:
    while data:
        done = os.pwrite(fd, data, pos)
        data, pos = data[done:], pos + done
