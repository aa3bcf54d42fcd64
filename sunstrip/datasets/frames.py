"""``frames.exr``: the irradiance frames, written and read whole by the OpenEXR library.

One single-part scanline image, uncompressed FLOAT channels ``irradiance`` (and
``irradiance_y`` for a two-axis head), width = CCD pixels, height = frames (row 0 first),
and string attributes ``sunstrip_config_hash``, ``sunstrip_units``, ``sunstrip_scene``. Any
image tool shows it. The header is compared, attribute by attribute, with what this module
writes before the pixels are read; the manifest records the CRC-32 of the whole file,
computed beside the library's read, so a damaged file (any byte, header or pixels) or
another render's file is one line, never a traceback nor silently wrong values.

Notes on the OpenEXR 3.5 Python bindings, learned by experiment:

* ``OpenEXR.File(header, channels)`` mutates ``header`` (adds ``dataWindow`` and
  ``displayWindow``), so a fresh dict is built per write;
* the writer ignores array strides, so arrays are made contiguous first;
* a truncated or corrupt file does not always raise from the constructor: it may print a
  warning on ``sys.stdout`` and yield zero parts; the reader captures that text.
"""

from __future__ import annotations

import contextlib
import io
import os
import threading
import zlib
from pathlib import Path

import numpy as np
import OpenEXR

from sunstrip.datasets.files import (
    DatasetError,
    fsync_directory,
    one_line,
    remove_path,
    write_failure,
)

EXR_START = bytes.fromhex("762f3101") + (2).to_bytes(4, "little")
"""Magic number and version field of a single-part scanline OpenEXR file (no flags)."""

COMPRESSION = OpenEXR.NO_COMPRESSION
"""Uncompressed, as layout 1 was: the library reads it several times faster than ZIP,
while expose's workers wait for it (docs/benchmarks.md); 600 bytes a frame on disk."""
THREADS = os.cpu_count() or 1
"""The library's threads for (de)compressing the chunks of one file."""


def file_crc32(path: Path) -> int:
    """CRC-32 of a file's bytes (read in 16 MiB pieces)."""
    crc = 0
    with open(path, "rb") as f:
        while piece := f.read(1 << 24):
            crc = zlib.crc32(piece, crc)
    return crc


def write_frames(path: Path, channels: dict[str, np.ndarray], attributes: dict[str, str]
                 ) -> int:
    """Write a strip stack to ``path`` (a temporary; the caller renames it), fsynced.

    Parameters
    ----------
    channels : name -> (n_frames, n_pixels) float32
    attributes : the ``sunstrip_*`` string attributes

    Returns
    -------
    int
        The CRC-32 of the file written.

    Raises
    ------
    DatasetError
        The write failed (a full disk: the library's ``RuntimeError: Failed to write
        pixel data``, or the fsync's OSError), naming the file the temporary stands for.
    """
    header = {"compression": COMPRESSION, "type": OpenEXR.scanlineimage} | attributes
    pixels = {name: np.ascontiguousarray(a, np.float32) for name, a in channels.items()}
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            OpenEXR.File(header, pixels, num_threads=THREADS).write(str(path))
        with open(path, "rb") as f:
            os.fsync(f.fileno())
    except (OSError, RuntimeError) as exc:
        remove_path(path)
        raise write_failure(path, _library_reason(exc)) from exc
    except BaseException:
        remove_path(path)
        raise
    with contextlib.suppress(OSError):
        fsync_directory(path.parent)
    return file_crc32(path)


def _library_reason(exc: BaseException) -> BaseException:
    """The reason in the library's message, without the temporary's name: ``Failed to
    write pixel data to image file "PATH". No space left on device.`` gives the last
    sentence."""
    if isinstance(exc, OSError) or '". ' not in str(exc):
        return exc
    return RuntimeError(one_line(str(exc).rsplit('". ', 1)[1]).rstrip("."))


def _expected_header(n_frames: int, n_pixels: int, attributes: dict[str, str]) -> dict:
    window = ((0, 0), (n_pixels - 1, n_frames - 1))
    return {"dataWindow": window, "displayWindow": window, "lineOrder": "INCREASING_Y",
            "pixelAspectRatio": 1.0, "screenWindowCenter": (0.0, 0.0),
            "screenWindowWidth": 1.0, "type": "scanlineimage"} | attributes


def _plain(value):
    """A header value as plain Python (tuples of numbers, enum names, strings)."""
    if isinstance(value, tuple | list):
        return tuple(_plain(v) for v in value)
    if isinstance(value, np.ndarray):
        return tuple(value.tolist())
    if hasattr(value, "name") and not isinstance(value, str):
        return value.name
    return value


def _open(path: Path, **kwargs) -> OpenEXR.File:
    text = io.StringIO()
    try:
        with contextlib.redirect_stdout(text):
            exr = OpenEXR.File(str(path), **kwargs)
    except Exception as exc:
        raise DatasetError(f"{path}: truncated or corrupt ({one_line(exc)})") from exc
    if len(exr.parts) != 1:
        reason = one_line(text.getvalue()) or f"{len(exr.parts)} image parts, expected 1"
        raise DatasetError(f"{path}: truncated or corrupt ({reason})")
    return exr


def _check_header(path: Path, header: dict, names: list[str], expected: dict) -> None:
    if header.get("compression") != COMPRESSION:
        raise DatasetError(f"{path}: compression {_plain(header.get('compression'))} is not "
                           "none")
    chans = header.get("channels")
    got = [c.name for c in chans] if isinstance(chans, list) else None
    if got != sorted(names) or any((c.xSampling, c.ySampling, c.pLinear) != (1, 1, False)
                                   for c in chans):
        raise DatasetError(f"{path}: channels {got}, expected {sorted(names)} (unsampled)")
    header = {k: v for k, v in header.items() if k not in ("compression", "channels")}
    header.setdefault("type", "scanlineimage")  # layout 1 left it out (a single part)
    for key in sorted(set(header) | set(expected)):
        have = _plain(header[key]) if key in header else None
        if have != expected.get(key):
            shown = "missing" if key not in header else f"{one_line(have)[:80]!r}"
            raise DatasetError(f"{path}: header attribute {key} is {shown}, expected "
                               f"{one_line(expected.get(key, 'none'))[:80]!r}")


def read_frames(path: Path, *, names: list[str], n_frames: int, n_pixels: int,
                attributes: dict[str, str], crc32: int | None) -> dict[str, np.ndarray]:
    """Read and check a whole frames.exr.

    Parameters
    ----------
    names : the channel names expected
    n_frames, n_pixels : the image's height and width expected
    attributes : the ``sunstrip_*`` attributes expected, exactly
    crc32 : the file's CRC-32 expected (None is refused: nothing to check it by)

    Returns
    -------
    dict
        Channel name -> (n_frames, n_pixels) float32.

    Raises
    ------
    DatasetError
        Missing, unreadable, not a single-part scanline OpenEXR file, another checksum,
        truncated or corrupt, or a header, channel or size other than expected.
    """
    checksum = check_frames(path, names=names, n_frames=n_frames, n_pixels=n_pixels,
                            attributes=attributes, crc32=crc32)
    try:
        exr = _open(path, separate_channels=True, num_threads=THREADS)
    finally:
        checksum.verify()  # computed beside the library's read
    out = {}
    for name, channel in exr.channels().items():
        pixels = channel.pixels
        if not isinstance(pixels, np.ndarray) or pixels.dtype != np.float32 or \
                pixels.shape != (n_frames, n_pixels):
            raise DatasetError(f"{path}: channel {name!r} is not {n_frames} x {n_pixels} FLOAT")
        out[name] = pixels
    return {name: out[name] for name in names}


class FrameRows:
    """Row ranges of a checked frames.exr, read by the library's scanline reader
    (``OpenEXR.InputFile``): one process's reader, with no more of the file in memory
    than the rows asked for.

    Build it with :func:`frame_rows` (in the process that reads; an OpenEXR file handle
    does not survive a fork).
    """

    def __init__(self, path: Path, n_frames: int, n_pixels: int):
        self.path, self.n_frames, self.n_pixels = Path(path), n_frames, n_pixels
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                self._file = OpenEXR.InputFile(str(path))
        except Exception as exc:
            raise DatasetError(f"{path}: truncated or corrupt ({one_line(exc)})") from exc

    def read(self, name: str, lo: int, hi: int) -> np.ndarray:
        """Frames ``lo .. hi - 1`` of channel ``name``: (hi - lo, n_pixels) float32."""
        try:
            data = self._file.channel(name, scanLine1=lo, scanLine2=hi - 1)
        except Exception as exc:
            raise DatasetError(f"{self.path}: rows {lo}..{hi - 1} of {name!r} unreadable "
                               f"({one_line(exc)})") from exc
        if not 0 <= lo < hi <= self.n_frames or len(data) != (hi - lo) * self.n_pixels * 4:
            raise DatasetError(f"{self.path}: rows {lo}..{hi - 1} of {name!r}: "
                               f"{len(data)} bytes")
        return np.frombuffer(data, np.float32).reshape(hi - lo, self.n_pixels)


class Checksum:
    """A file's CRC-32 computed in a background thread; :meth:`verify` waits for it."""

    def __init__(self, path: Path, expected: int | None):
        self.path, self.expected, self._got = path, expected, {}
        self._thread = None
        if expected is not None:
            self._thread = threading.Thread(target=self._run, daemon=True)
            self._thread.start()

    def _run(self) -> None:
        try:
            self._got["crc"] = file_crc32(self.path)
        except OSError as exc:
            self._got["error"] = one_line(exc.strerror or exc)

    def verify(self) -> None:
        """Raise DatasetError unless the file's CRC-32 is the one expected."""
        if self._thread is None:
            return
        self._thread.join()
        if "error" in self._got:
            raise DatasetError(f"{self.path}: cannot read ({self._got['error']})")
        if self._got["crc"] != self.expected:
            raise DatasetError(f"{self.path}: damaged or not this manifest's frames (CRC-32 "
                               f"{self._got['crc']:08x}, the manifest says "
                               f"{self.expected:08x})")


def check_frames(path: Path, *, names: list[str], n_frames: int, n_pixels: int,
                 attributes: dict[str, str], crc32: int | None) -> Checksum:
    """Check frames.exr's start and header now, its CRC-32 in the background: the
    :class:`Checksum` to :meth:`~Checksum.verify` before trusting what was read.

    Raises
    ------
    DatasetError
        As :func:`read_frames`, for what is checked at once.
    """
    try:
        with open(path, "rb") as f:
            start = f.read(len(EXR_START))
    except FileNotFoundError as err:
        raise DatasetError(f"{path}: missing") from err
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read ({one_line(exc.strerror or exc)})") from exc
    if start[:4] != EXR_START[:4]:
        raise DatasetError(f"{path}: not an OpenEXR file")
    if start != EXR_START:
        raise DatasetError(f"{path}: not a single-part scanline OpenEXR file (version "
                           f"field {start[4:].hex()})")
    if crc32 is None:
        raise DatasetError(f"{path}: no CRC-32 recorded for it (the manifest's frames_crc32 "
                           "is null), so it cannot be checked")
    checksum = Checksum(path, crc32)
    try:
        head = _open(path, header_only=True)
        _check_header(path, head.header(), names,
                      _expected_header(n_frames, n_pixels, attributes))
    except DatasetError:
        checksum.verify()  # a damaged file says so first
        raise
    return checksum
