"""``exposed.zarr``: the exposures, a Zarr v3 store laid out by xarray; its writer.

The layout (names, dimensions, CF attributes, by schema) is
:mod:`~sunstrip.datasets.exposure_layout`'s, the checksums
:mod:`~sunstrip.datasets.exposure_checks`', the reader
:mod:`~sunstrip.datasets.exposure_read`'s; this module writes the store and gives their
public names too. The exposure record (:class:`~sunstrip.datasets.models.Exposure`) is
the store's attributes. Chunks are whole frame blocks of the noise streams
(``chunk_frames``, a multiple of :data:`detector.noise.FRAME_BLOCK`) x all realizations x
all pixels, so every chunk is one worker's own piece of work and the values do not depend
on the chunking or the number of workers. Every chunk is written (none is left to the
fill value) and ends in a CRC-32C (Zarr's ``crc32c`` codec), so a missing or damaged chunk
is an error when it is read, never silently wrong data. The metadata is consolidated (one
read to open). Beside the record, the attribute ``checksums`` holds every array's (the
coordinates' too) metadata and chunk CRC-32C, read back when the store is sealed
(:func:`finish_store`).

Codecs, chosen by ``benchmarks/expose.py`` (docs/benchmarks.md): DN are stored
uncompressed (on the 2 cores the compressors cost the workers more time than the disk
saves: LZ4 halves the bytes, Zstd takes them to 0.44, both slow expose down); flags
(almost all zero) go through Blosc LZ4. ``DN_CODECS`` are the ones compared.
"""

from __future__ import annotations

import os
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np
import zarr
from zarr.codecs import BloscCodec, BloscShuffle, Crc32cCodec, ZstdCodec

from sunstrip.datasets.conventions import encode_record, global_attributes, history_line
from sunstrip.datasets.exposure_checks import seal
from sunstrip.datasets.exposure_layout import (
    AUXILIARY,
    CHECKSUMS,
    COORDINATES,
    DIMS,
    FLAG_BITS,
    NAN_BASE64,
    NON_FINITE,
    RECORD_JSON,
    UNITS,
    quiet,
    variable_names,
)
from sunstrip.datasets.exposure_read import ExposureReader
from sunstrip.datasets.files import fsync_tree
from sunstrip.datasets.models import Exposure

__all__ = ["CHECKSUMS", "DN_CODEC", "DN_CODECS", "FLAG_BITS", "NON_FINITE", "RECORD_JSON",
           "UNITS", "ChunkWriter", "ExposureReader", "chunk_frames_for", "codec_note",
           "create_store", "finish_store", "storage_versions", "store_bytes",
           "variable_names"]

CHUNK_BYTES = 4 << 20
"""DN bytes aimed at per chunk (a multiple of whole frame blocks, at least one)."""
DN_CODECS = {
    "none": None,
    "lz4-shuffle": {"cname": "lz4", "clevel": 5, "shuffle": BloscShuffle.shuffle},
    "lz4-bitshuffle": {"cname": "lz4", "clevel": 5, "shuffle": BloscShuffle.bitshuffle},
    "zstd1-bitshuffle": {"cname": "zstd", "clevel": 1, "shuffle": BloscShuffle.bitshuffle},
}
"""The DN compressors ``benchmarks/expose.py`` compares (Blosc; every one + crc32c)."""
DN_CODEC = "none"
FLAGS_CODEC = {"cname": "lz4", "clevel": 5, "shuffle": BloscShuffle.noshuffle}
_DONTNEED = getattr(os, "POSIX_FADV_DONTNEED", None)
"""Where the OS has ``posix_fadvise`` (Linux, BSD), the pages of a chunk file just fsynced
are dropped from the page cache: the kernel then recycles them for the next chunks rather
than backing fresh ones, which cuts a worker's system time severalfold on the 2-core
machine (docs/benchmarks.md). Elsewhere, the page cache keeps them as usual."""
_ARRAY_CONFIG = {"write_empty_chunks": True}
"""Write every chunk: a chunk equal to the fill value is not left out (so a missing chunk
file is damage), and the costly comparison with the fill value is skipped."""


def chunk_frames_for(realizations: int, n_pixels: int, itemsize: int, frame_block: int,
                     blocks: int | None = None) -> int:
    """Frames per chunk: ``blocks`` frame blocks, by default as many as fill about
    :data:`CHUNK_BYTES` of DN (at least one)."""
    if blocks is None:
        blocks = max(1, round(CHUNK_BYTES / (frame_block * realizations * n_pixels * itemsize)))
    return blocks * frame_block


def _codecs(name: str, dtype: np.dtype, dn_codec: str) -> list:
    spec = FLAGS_CODEC if name.startswith("flags") else DN_CODECS[dn_codec]
    blosc = [] if spec is None else [BloscCodec(typesize=np.dtype(dtype).itemsize, **spec)]
    return [*blosc, Crc32cCodec()]


def codec_note(dn_codec: str) -> str:
    """The codecs of a store, in words (the exposure record's ``codec``)."""
    return f"dn: {dn_codec} + crc32c; flags: lz4 + crc32c"


def create_store(path: Path, *, n_frames: int, realizations: int, n_pixels: int,
                 channels: list[str], dn_dtype: str, chunk_frames: int,
                 stage_angle_deg: np.ndarray, cross_angle_deg: np.ndarray,
                 pixel_position_mm: np.ndarray, dn_codec: str = DN_CODEC) -> None:
    """Lay out an empty store at ``path`` (a temporary): the arrays' metadata and the
    coordinates (schema 3: :data:`~sunstrip.datasets.exposure_layout.COORDINATES`); the
    chunks are written by :class:`ChunkWriter`.

    The layout is xarray's for Zarr v3 (``dimension_names``, a ``coordinates`` attribute
    on each data variable naming the non-dimension coordinates, ``_FillValue`` on the
    float coordinates), written by zarr directly: xarray's ``to_zarr`` lays out the same
    metadata, but only after importing Dask and pandas, which lengthens expose's serial
    start (docs/benchmarks.md); a test reads the store with ``xr.open_zarr``.
    """
    group = zarr.create_group(path, zarr_format=3)
    shape = (n_frames, realizations, n_pixels)
    for name in variable_names(channels):
        dtype = np.dtype(np.uint8 if name.startswith("flags") else dn_dtype)
        attrs = ({"long_name": "pixel flags", "flag_masks": list(FLAG_BITS.values()),
                  "flag_meanings": " ".join(FLAG_BITS)} if name.startswith("flags")
                 else {"long_name": "ADC output", "units": UNITS["dn"]})
        group.create_array(name, shape=shape, chunks=(chunk_frames, *shape[1:]), dtype=dtype,
                           compressors=_codecs(name, dtype, dn_codec), fill_value=0,
                           chunk_key_encoding={"name": "default", "separator": "."},
                           dimension_names=DIMS, config=_ARRAY_CONFIG,
                           attributes=attrs | {"coordinates": AUXILIARY})
    values = {"frame": np.arange(n_frames), "realization": np.arange(realizations),
              "pixel": np.arange(n_pixels), "pixel_position_mm": pixel_position_mm,
              "stage_angle": stage_angle_deg, "cross_angle": cross_angle_deg}
    sizes = dict(zip(DIMS, shape, strict=True))
    for name, (dim, dtype, attrs) in COORDINATES.items():
        column = np.asarray(values[name], dtype)
        if column.shape != (sizes[dim],):
            raise ValueError(f"{name}: {column.shape} values for {dim} of {shape}")
        floats = column.dtype.kind == "f"
        array = group.create_array(
            name, shape=column.shape, chunks=column.shape, dtype=column.dtype,
            fill_value=np.nan if floats else 0, dimension_names=(dim,), config=_ARRAY_CONFIG,
            compressors=[ZstdCodec(level=0), Crc32cCodec()],
            attributes=attrs | ({"_FillValue": NAN_BASE64} if floats else {}))
        array[:] = column


class ChunkWriter:
    """One process's writer of whole chunks into a store laid out by :func:`create_store`.

    :meth:`submit` hands the chunks starting at ``first_frame`` to a background thread,
    which encodes and writes them and, when ``durable``, fsyncs their files, while the
    caller computes the next ones (the arrays must stay unchanged until the next
    :meth:`submit` or :meth:`flush` returns). :meth:`flush` waits for the writes and
    raises the first error.
    """

    def __init__(self, path: Path, names: list[str], *, durable: bool):
        self.path = Path(path)
        self.durable = durable
        self.arrays = {n: zarr.open_array(self.path / n, mode="r+").with_config(_ARRAY_CONFIG)
                       for n in names}
        self._thread = ThreadPoolExecutor(1, thread_name_prefix="chunk-writer")
        self._pending: Future | None = None

    def submit(self, first_frame: int, arrays: dict[str, np.ndarray]) -> None:
        self.flush()
        self._pending = self._thread.submit(self.write, first_frame, arrays)

    def flush(self) -> None:
        pending, self._pending = self._pending, None
        if pending is not None:
            pending.result()

    def close(self) -> None:
        """Wait for the writes; stop the thread."""
        try:
            self.flush()
        finally:
            self._thread.shutdown()

    def write(self, first_frame: int, arrays: dict[str, np.ndarray]) -> None:
        """Encode, write (and fsync) the chunks now."""
        for name, values in arrays.items():
            target = self.arrays[name]
            step = target.chunks[0]
            if first_frame % step or not (len(values) == step or
                                          first_frame + len(values) == target.shape[0]):
                raise ValueError(f"{name}: frames {first_frame} + {len(values)} are not one "
                                 f"chunk of {step}")
            target[first_frame:first_frame + len(values)] = values
            if self.durable:
                key = target.metadata.encode_chunk_key((first_frame // step, 0, 0))
                fd = os.open(self.path / name / key, os.O_RDONLY)
                try:
                    os.fsync(fd)
                    if _DONTNEED is not None:  # on disk now: let the kernel reuse its pages
                        os.posix_fadvise(fd, 0, 0, _DONTNEED)
                finally:
                    os.close(fd)


def finish_store(path: Path, record: Exposure, *, durable: bool) -> None:
    """Write the exposure record and the store's checksums (:func:`seal`) as its
    attributes, consolidate the metadata and, when ``durable``, fsync every file and
    directory of the store."""
    checks = seal(path, record)
    cf = global_attributes("sunstrip exposure: CCD frames in DN", config_hash=record.config_hash,
                           sunstrip_version=record.versions.sunstrip,
                           history=history_line("sunstrip expose", record.created_utc))
    with quiet():
        group = zarr.open_group(path, mode="r+")
        group.attrs.update(cf | encode_record(record.to_dict() | {
            CHECKSUMS: checks.model_dump(mode="json")}))
        zarr.consolidate_metadata(path)
    if durable:
        fsync_tree(path, skip=_is_data_chunk)  # ChunkWriter fsynced the chunks


def _is_data_chunk(name: str) -> bool:
    return name.startswith("c.")


def store_bytes(path: Path) -> int:
    """Bytes of every file under a store."""
    return sum(os.path.getsize(os.path.join(d, f)) for d, _, files in os.walk(path)
               for f in files)


def storage_versions(sunstrip_version: str) -> dict[str, str]:
    """The ``versions`` of an exposure record: sunstrip's and the storage libraries'."""
    from importlib.metadata import version

    return {"sunstrip": sunstrip_version, "numpy": np.__version__,
            "xarray": version("xarray"), "zarr": zarr.__version__,
            "numcodecs": version("numcodecs")}
