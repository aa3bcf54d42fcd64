"""``exposed.zarr``: the exposures, a Zarr v3 store laid out by xarray.

Variables (one pair per CCD channel; the y channel's names end in ``_y``)::

    dn(frame, realization, pixel)      uint16 ADC output (uint32 for an ADC > 16 bits)
    flags(frame, realization, pixel)   uint8 bits: FLAG_BITS
    stage_angle_deg(frame), cross_angle_deg(frame)   coordinates, the truth

and the exposure record (:class:`~sunstrip.datasets.models.Exposure`) as the store's
attributes. Chunks are whole frame blocks of the noise streams (``chunk_frames``, a
multiple of :data:`detector.noise.FRAME_BLOCK`) x all realizations x all pixels, so every
chunk is one worker's own piece of work and the values do not depend on the chunking or
the number of workers. Every chunk is written (none is left to the fill value) and ends
in a CRC-32C (Zarr's ``crc32c`` codec), so a missing or damaged chunk is an error when it
is read, never silently wrong data. The metadata is consolidated (one read to open).

Codecs, chosen by ``benchmarks/expose.py`` (docs/benchmarks.md): DN are stored
uncompressed (on the 2 cores the compressors cost the workers more time than the disk
saves: LZ4 halves the bytes, Zstd takes them to 0.44, both slow expose down); flags
(almost all zero) go through Blosc LZ4. ``DN_CODECS`` are the ones compared.
"""

from __future__ import annotations

import os
import warnings
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np
import zarr
from zarr.codecs import BloscCodec, BloscShuffle, Crc32cCodec

from detector.model import ADC_HIGH, ADC_LOW, FULL_WELL, NON_FINITE
from sunstrip.datasets.files import DatasetError, fsync_tree, one_line
from sunstrip.datasets.models import CHANNEL_SUFFIX, Exposure, parse_exposure

#: detector.model.NON_FINITE marks a pixel whose irradiance was NaN or infinite (its DN are
#: those of zero irradiance); reduce gives a strip holding one the same bit, and no angle.
FLAG_BITS = {"full_well": FULL_WELL, "adc_high": ADC_HIGH, "adc_low": ADC_LOW,
             "non_finite_irradiance": NON_FINITE}
DIMS = ("frame", "realization", "pixel")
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


def variable_names(channels: list[str]) -> list[str]:
    """dn, flags (and dn_y, flags_y) for the CCD channels ["x"] or ["x", "y"]."""
    return [f"{v}{CHANNEL_SUFFIX[c]}" for c in channels for v in ("dn", "flags")]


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
                 dn_codec: str = DN_CODEC) -> None:
    """Lay out an empty store at ``path`` (a temporary): the arrays' metadata and the
    coordinates; the chunks are written by :class:`ChunkWriter`.

    The layout is xarray's for Zarr v3 (``dimension_names``, a ``coordinates`` attribute
    on each data variable, ``_FillValue`` on the float coordinates), written by zarr
    directly: xarray's ``to_zarr`` lays out the same metadata, but only after importing
    Dask and pandas, which lengthens expose's serial start (docs/benchmarks.md); a test
    reads the store with ``xr.open_zarr``.
    """
    group = zarr.create_group(path, zarr_format=3)
    shape = (n_frames, realizations, n_pixels)
    for name in variable_names(channels):
        dtype = np.dtype(np.uint8 if name.startswith("flags") else dn_dtype)
        attrs = ({"long_name": "pixel flags", "flag_masks": list(FLAG_BITS.values()),
                  "flag_meanings": " ".join(FLAG_BITS)} if name.startswith("flags")
                 else {"long_name": "ADC output", "units": "DN"})
        group.create_array(name, shape=shape, chunks=(chunk_frames, *shape[1:]), dtype=dtype,
                           compressors=_codecs(name, dtype, dn_codec), fill_value=0,
                           chunk_key_encoding={"name": "default", "separator": "."},
                           dimension_names=DIMS, config=_ARRAY_CONFIG,
                           attributes=attrs | {"coordinates": " ".join(COORDINATES)})
    for name, values in (("stage_angle_deg", stage_angle_deg),
                         ("cross_angle_deg", cross_angle_deg)):
        array = group.create_array(name, shape=(n_frames,), chunks=(n_frames,),
                                   dtype=np.float64, fill_value=np.nan, dimension_names=("frame",),
                                   attributes={"units": "deg", "long_name": COORDINATES[name],
                                               "_FillValue": _NAN_BASE64})
        array[:] = np.asarray(values, np.float64)


COORDINATES = {"cross_angle_deg": "cross angle (truth)", "stage_angle_deg": "stage angle (truth)"}
_NAN_BASE64 = "AAAAAAAA+H8="
"""A float64 NaN as xarray writes ``_FillValue`` into Zarr v3 attributes."""


class _quiet(warnings.catch_warnings):
    """Zarr warns that consolidated metadata is not in the v3 specification (xarray reads
    it; other readers fall back to the arrays' own metadata)."""

    def __enter__(self):
        out = super().__enter__()
        warnings.filterwarnings("ignore", message="Consolidated metadata")
        return out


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
    """Write the exposure record as the store's attributes, consolidate the metadata and,
    when ``durable``, fsync every file and directory of the store."""
    with _quiet():
        group = zarr.open_group(path, mode="r+")
        group.attrs.update(record.to_dict())
        zarr.consolidate_metadata(path)
    if durable:
        fsync_tree(path, skip=_is_data_chunk)  # ChunkWriter fsynced the chunks


def _is_data_chunk(name: str) -> bool:
    return name.startswith("c.")


class ExposureReader:
    """A checked, open exposure store: its record, its arrays by name, pieces of them.

    Raises
    ------
    DatasetError
        (from the constructor) the store is missing or unreadable, its record malformed,
        or its arrays not what the record says; (from :meth:`read`) a chunk is damaged.
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        try:
            with _quiet():
                group = zarr.open_group(self.path, mode="r", use_consolidated=True)
                attrs = dict(group.attrs)
        except FileNotFoundError as err:
            raise DatasetError(f"{self.path}: missing or not a Zarr store") from err
        except Exception as exc:
            raise DatasetError(f"{self.path}/zarr.json: unreadable ({one_line(exc)})") from exc
        self.record = parse_exposure(attrs, f"{self.path} (attributes)")
        r = self.record
        shape = (r.n_frames, r.realizations, r.n_pixels)
        self.arrays = {}
        for name in variable_names(r.channels):
            dtype = np.dtype("uint8" if name.startswith("flags") else r.dn_dtype)
            try:
                array = group[name]
            except KeyError as err:
                raise DatasetError(f"{self.path}/{name}: missing") from err
            if (not isinstance(array, zarr.Array) or array.shape != shape
                    or array.dtype != dtype or array.chunks != (r.chunk_frames, *shape[1:])):
                raise DatasetError(f"{self.path}/{name}: not {dtype} {shape} in chunks of "
                                   f"{r.chunk_frames} frames")
            n_chunks = -(-r.n_frames // r.chunk_frames)
            try:
                found = sum(e.name.startswith("c.") for e in os.scandir(self.path / name))
            except OSError as exc:
                raise DatasetError(f"{self.path}/{name}: {one_line(exc)}") from exc
            if found != n_chunks:
                raise DatasetError(f"{self.path}/{name}: {found} chunk files of {n_chunks} "
                                   "(damaged or cut short)")
            self.arrays[name] = array

    def read(self, name: str, f0: int, f1: int) -> np.ndarray:
        """Frames ``f0 .. f1 - 1`` of array ``name``: (f1 - f0, realizations, pixels)."""
        try:
            return self.arrays[name][f0:f1]
        except Exception as exc:
            raise DatasetError(f"{self.path}/{name}: frames {f0}..{f1 - 1} unreadable, a "
                               f"damaged chunk ({one_line(exc)})") from exc

    def to_xarray(self):
        """The store as a lazy xarray.Dataset (Dask arrays, one chunk per store chunk)."""
        import xarray as xr

        with _quiet():
            return xr.open_zarr(self.path, consolidated=True, chunks={})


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


UNITS = {"dn": "DN (ADC output)",
         "flags": ", ".join(f"{bit} {name}" for name, bit in FLAG_BITS.items()),
         "stage_angle_deg": "deg", "cross_angle_deg": "deg"}
