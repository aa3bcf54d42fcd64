"""The render's resume area: ``DIR/.partial-<hash12>/batch_00003.npy``, one finished batch
each (written atomically) with its CRC-32 beside it (``batch_00003.npy.crc32``), and the
frames assembled from them without the sweep in memory twice. A batch whose bytes do not
match its CRC, or without one, is damaged: it is rendered again, never assembled."""

from __future__ import annotations

import io
import zlib
from pathlib import Path

import numpy as np

from sunstrip.datasets.files import atomic_write_bytes, remove_stale_temps

PARTIAL_PREFIX = ".partial-"


class ResumeArea:
    """The finished batches of one configuration's render.

    Parameters
    ----------
    path : the area's directory (created; stale temporaries in it removed)
    slices : the sweep's batches (frame ranges)
    shape : one frame's shape, (n_pixels,) or (2, n_pixels) for a two-axis head
    """

    def __init__(self, path: Path, slices: list[slice], shape: tuple[int, ...]):
        self.path = Path(path)
        self.path.mkdir(exist_ok=True)
        remove_stale_temps(self.path, all_owners=True)
        self.slices = slices
        self.shape = tuple(shape)

    def _file(self, b: int) -> Path:
        return self.path / f"batch_{b:05d}.npy"

    def _crc_file(self, b: int) -> Path:
        return self.path / f"batch_{b:05d}.npy.crc32"

    def _open(self, b: int) -> np.ndarray | None:
        """Batch ``b``, or None when absent, damaged (its CRC-32) or not of the right shape."""
        sl = self.slices[b]
        try:
            data = self._file(b).read_bytes()
            crc = int(self._crc_file(b).read_text().strip(), 16)
            if zlib.crc32(data) != crc:
                return None
            strips = np.load(io.BytesIO(data), allow_pickle=False)
        except (OSError, ValueError):
            return None
        ok = strips.dtype == np.float32 and strips.shape == (sl.stop - sl.start, *self.shape)
        return strips if ok else None

    def done(self) -> set[int]:
        """The batches already finished (a damaged one is rendered again)."""
        return {b for b in range(len(self.slices)) if self._open(b) is not None}

    def save(self, b: int, strips: np.ndarray) -> None:
        buf = io.BytesIO()
        np.save(buf, np.ascontiguousarray(strips, np.float32))
        data = buf.getvalue()
        atomic_write_bytes(self._file(b), data)      # a crash between the two: no CRC,
        atomic_write_bytes(self._crc_file(b), f"{zlib.crc32(data):08x}\n".encode())  # redone

    def assemble(self, names: list[str]) -> dict[str, np.ndarray]:
        """Every frame, one (n_frames, n_pixels) float32 array per channel name (x first),
        filled batch by batch from the files: the sweep is held once."""
        n = self.slices[-1].stop
        out = {name: np.empty((n, self.shape[-1]), np.float32) for name in names}
        for b, sl in enumerate(self.slices):
            strips = self._open(b)
            if strips is None:
                raise FileNotFoundError(f"{self._file(b)}: missing or damaged")
            for c, name in enumerate(names):
                out[name][sl] = strips[:, c] if len(self.shape) == 2 else strips
            del strips
        return out
