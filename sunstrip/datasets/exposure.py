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

Beside the record, the attribute ``checksums`` (:class:`StoreChecks`) holds, for every
array (the coordinates too), its metadata as written and the CRC-32C its chunk files end
in, by chunk index: read back from the files when the store is sealed
(:func:`finish_store`), so the writers pay nothing more. A reader checks the metadata
(consolidated and per array: type, byte order, codecs, shape) against it on open, and
each chunk file's CRC-32C before that chunk is read: a chunk missing or replaced by a
directory (which Zarr would read as the fill value), one copied from another exposure or
from another place of this one, and a rewritten coordinate are each one line, never data.
A store without them (made before they were) or with a null one is refused.

Codecs, chosen by ``benchmarks/expose.py`` (docs/benchmarks.md): DN are stored
uncompressed (on the 2 cores the compressors cost the workers more time than the disk
saves: LZ4 halves the bytes, Zstd takes them to 0.44, both slow expose down); flags
(almost all zero) go through Blosc LZ4. ``DN_CODECS`` are the ones compared.
"""

from __future__ import annotations

import os
import stat
import uuid
import warnings
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, Literal

import numpy as np
import zarr
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from zarr.codecs import BloscCodec, BloscShuffle, Crc32cCodec, ZstdCodec

from detector.model import ADC_HIGH, ADC_LOW, FULL_WELL, NON_FINITE
from scenes.load import _one_line
from sunstrip.datasets.conventions import (
    GLOBAL_KEYS,
    UNITS_CF,
    decode_record,
    encode_record,
    global_attributes,
    history_line,
)
from sunstrip.datasets.files import DatasetError, fsync_tree, one_line, read_json
from sunstrip.datasets.models import CHANNEL_SUFFIX, Crc32, Exposure, parse_exposure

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
                 else {"long_name": "ADC output", "units": UNITS_CF["dn"]})
        group.create_array(name, shape=shape, chunks=(chunk_frames, *shape[1:]), dtype=dtype,
                           compressors=_codecs(name, dtype, dn_codec), fill_value=0,
                           chunk_key_encoding={"name": "default", "separator": "."},
                           dimension_names=DIMS, config=_ARRAY_CONFIG,
                           attributes=attrs | {"coordinates": " ".join(COORDINATES)})
    for name, values in (("stage_angle_deg", stage_angle_deg),
                         ("cross_angle_deg", cross_angle_deg)):
        array = group.create_array(name, shape=(n_frames,), chunks=(n_frames,),
                                   dtype=np.float64, fill_value=np.nan, dimension_names=("frame",),
                                   compressors=[ZstdCodec(level=0), Crc32cCodec()],
                                   attributes={"units": UNITS_CF["angle"],
                                               "long_name": COORDINATES[name],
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
    """Write the exposure record and the store's checksums (:func:`seal`) as its
    attributes, consolidate the metadata and, when ``durable``, fsync every file and
    directory of the store."""
    checks = seal(path, record)
    cf = global_attributes("sunstrip exposure: CCD frames in DN", config_hash=record.config_hash,
                           sunstrip_version=record.versions.sunstrip,
                           history=history_line("sunstrip expose", record.created_utc))
    with _quiet():
        group = zarr.open_group(path, mode="r+")
        group.attrs.update(cf | encode_record(record.to_dict() | {
            CHECKSUMS: checks.model_dump(mode="json")}))
        zarr.consolidate_metadata(path)
    if durable:
        fsync_tree(path, skip=_is_data_chunk)  # ChunkWriter fsynced the chunks


def _is_data_chunk(name: str) -> bool:
    return name.startswith("c.")


CHECKSUMS = "checksums"
"""The store's attribute beside the exposure record's fields (:class:`StoreChecks`)."""
RECORD_JSON = {"detector", "channels", "flag_bits", "units", "durable", "versions", CHECKSUMS}
"""The attributes stored as JSON text (:func:`~sunstrip.datasets.conventions.encode_record`:
netCDF takes no mappings or booleans); a store made before holds them as JSON values."""


class _Checks(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class ArrayChecks(_Checks):
    """One array of the store: its metadata as written (its ``zarr.json`` but the
    attributes) and the CRC-32C its chunk files end in, by chunk index along frames."""

    metadata: dict[str, Any]
    chunk_crc32c: list[Crc32] = Field(min_length=1)


class StoreChecks(_Checks):
    """The ``checksums`` attribute: :class:`ArrayChecks` of every array, by name."""

    kind: Literal["sunstrip.exposure-checksums"] = "sunstrip.exposure-checksums"
    arrays: dict[str, ArrayChecks]


def array_names(channels: list[str]) -> list[str]:
    """Every array of a store: the data variables, then the coordinates."""
    return [*variable_names(channels), *sorted(COORDINATES)]


def _array_metadata(meta: Any, where: str) -> dict[str, Any]:
    """An array's metadata (its ``zarr.json``, or its entry in the consolidated one), less
    its attributes."""
    if not isinstance(meta, dict):
        raise DatasetError(f"{where}: not a Zarr array's metadata")
    return {k: v for k, v in meta.items() if k != "attributes"}


def _chunk_keys(array: zarr.Array) -> list[str]:
    """The names of an array's chunk files, by chunk index along frames."""
    n_chunks = -(-array.shape[0] // array.chunks[0])
    rest = (0,) * (array.ndim - 1)
    return [array.metadata.encode_chunk_key((i, *rest)) for i in range(n_chunks)]


def chunk_crc32c(file: Path) -> int:
    """The CRC-32C a chunk file ends in (Zarr's ``crc32c`` codec: 4 bytes, little-endian
    on every machine this runs on), read without following a link.

    Raises
    ------
    DatasetError
        Missing (Zarr would read the fill value), not a regular file, or too short.
    """
    try:
        fd = os.open(file, os.O_RDONLY | os.O_CLOEXEC | os.O_NOFOLLOW | os.O_NONBLOCK)
    except FileNotFoundError as err:
        raise DatasetError(f"{file}: missing (a hole in the exposure; it would read as the "
                           "fill value)") from err
    except OSError as exc:
        raise DatasetError(f"{file}: not a chunk file ({one_line(exc.strerror or exc)})") \
            from exc
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise DatasetError(f"{file}: not a chunk file (not a regular file)")
        if info.st_size < 4:
            raise DatasetError(f"{file}: cut short ({info.st_size} bytes)")
        tail = os.pread(fd, 4, info.st_size - 4)
    except OSError as exc:
        raise DatasetError(f"{file}: cannot read ({one_line(exc.strerror or exc)})") from exc
    finally:
        os.close(fd)
    return int.from_bytes(tail, "little")


def seal(path: Path, record: Exposure) -> StoreChecks:
    """The checksums of a store whose chunks are all written: every array's metadata and
    the CRC-32C each of its chunk files ends in (4 bytes read per chunk file)."""
    with _quiet():
        group = zarr.open_group(path, mode="r", use_consolidated=False)
        arrays = {}
        for name in array_names(record.channels):
            array = group[name]
            own = path / name / "zarr.json"
            arrays[name] = ArrayChecks(metadata=_array_metadata(read_json(own), str(own)),
                                       chunk_crc32c=[chunk_crc32c(path / name / k)
                                                     for k in _chunk_keys(array)])
    return StoreChecks(arrays=arrays)


def parse_checks(data: Any, where: str, run: Path) -> StoreChecks:
    """Validate a store's ``checksums`` attribute; refuse a store without one."""
    if data is None:
        raise DatasetError(f"{where}: no per-chunk checksums (made by an older sunstrip, or "
                           f"removed); run `sunstrip expose {run}` again")
    if not isinstance(data, dict):
        raise DatasetError(f"{where}: {CHECKSUMS}: not an object")
    try:
        return StoreChecks.model_validate(data)
    except ValidationError as exc:
        raise DatasetError(f"{where}: {CHECKSUMS}.{_one_line(exc)}") from exc


def _first_difference(have: dict, want: dict) -> str:
    for key in sorted(set(have) | set(want)):
        if have.get(key) != want.get(key):
            shown = one_line(have[key])[:120] if key in have else "missing"
            return f"{key} is {shown}, written as {one_line(want.get(key, 'none'))[:120]}"
    return ""


class _CheckedArray:
    """An array of a store as Dask reads it (:meth:`ExposureReader.to_xarray`): every
    block through :meth:`ExposureReader.read`, its chunks' checksums first."""

    def __init__(self, reader: ExposureReader, name: str):
        self.reader, self.name = reader, name
        array = reader.arrays[name]
        self.shape, self.dtype, self.ndim = array.shape, array.dtype, array.ndim

    def __getitem__(self, key):
        key = key if isinstance(key, tuple) else (key,)
        frames = range(self.shape[0])[key[0]] if isinstance(key[0], slice) else None
        if frames is None or frames.step != 1:
            return self.reader.read(self.name, 0, self.shape[0])[key]
        if len(frames) == 0:
            return np.empty((0, *self.shape[1:]), self.dtype)[(slice(None), *key[1:])]
        block = self.reader.read(self.name, frames.start, frames.stop)
        return block[(slice(None), *key[1:])]


class ExposureReader:
    """A checked, open exposure store: its record, its arrays by name, pieces of them.

    Attributes
    ----------
    record : Exposure
    checks : StoreChecks
    arrays : name -> zarr.Array, the data variables
    coordinates : name -> float64 (n_frames,), the truth angles, checked

    Raises
    ------
    DatasetError
        (from the constructor) the store is missing or unreadable, its record or
        checksums malformed or missing, its metadata not as written, its arrays not what
        the record says, a chunk file missing or not a file, a coordinate damaged; (from
        :meth:`read`) a chunk is damaged or not this exposure's.
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        where = f"{self.path} (attributes)"
        if not self.path.is_dir():
            raise DatasetError(f"{self.path}: missing or not a Zarr store")
        root = read_json(self.path / "zarr.json")
        attrs = root.get("attributes") if isinstance(root, dict) else None
        if not isinstance(attrs, dict):
            raise DatasetError(f"{self.path}/zarr.json: not a Zarr group's metadata")
        attrs = decode_record({k: v for k, v in attrs.items() if k not in GLOBAL_KEYS},
                              RECORD_JSON, where)
        checks = attrs.pop(CHECKSUMS, None)
        self.record = parse_exposure(attrs, where)
        r = self.record
        try:
            with _quiet():
                group = zarr.open_group(self.path, mode="r", use_consolidated=True)
        except FileNotFoundError as err:
            raise DatasetError(f"{self.path}: missing or not a Zarr store") from err
        except Exception as exc:
            raise DatasetError(f"{self.path}/zarr.json: unreadable ({one_line(exc)})") from exc
        shape = (r.n_frames, r.realizations, r.n_pixels)
        arrays = {}
        for name in array_names(r.channels):
            if name in COORDINATES:
                dtype, want = np.dtype(np.float64), ((r.n_frames,), (r.n_frames,))
            else:
                dtype = np.dtype("uint8" if name.startswith("flags") else r.dn_dtype)
                want = (shape, (r.chunk_frames, *shape[1:]))
            try:
                array = group[name]
            except KeyError as err:
                raise DatasetError(f"{self.path}/{name}: missing") from err
            if (not isinstance(array, zarr.Array) or (array.shape, array.chunks) != want
                    or array.dtype != dtype):
                raise DatasetError(f"{self.path}/{name}: not {dtype} {want[0]} in chunks of "
                                   f"{want[1][0]} frames")
            arrays[name] = array
        self.checks = parse_checks(checks, where, self.path.parent)
        self._check_metadata(root)
        self._keys = {}
        for name, array in arrays.items():
            keys = self._keys[name] = _chunk_keys(array)
            if len(self.checks.arrays[name].chunk_crc32c) != len(keys):
                raise DatasetError(f"{where}: {CHECKSUMS}: {name} has "
                                   f"{len(self.checks.arrays[name].chunk_crc32c)} chunk "
                                   f"checksums for {len(keys)} chunks")
            _check_chunk_files(self.path / name, keys)
        self.arrays = {n: a for n, a in arrays.items() if n not in COORDINATES}
        self.coordinates = {}
        for name in sorted(COORDINATES):
            self._check_chunk(name, 0)
            try:
                values = np.asarray(arrays[name][:], np.float64)
            except Exception as exc:
                raise DatasetError(f"{self.path}/{name}: unreadable, a damaged chunk "
                                   f"({one_line(exc)})") from exc
            if not np.isfinite(values).all():
                raise DatasetError(f"{self.path}/{name}: holds NaN or infinite angles")
            self.coordinates[name] = values

    def _check_metadata(self, root: dict) -> None:
        """Every array's metadata, consolidated and its own, as written (type, byte order,
        codecs, shape, chunks, fill value)."""
        consolidated = root.get("consolidated_metadata")
        entries = consolidated.get("metadata") if isinstance(consolidated, dict) else None
        if not isinstance(entries, dict):
            raise DatasetError(f"{self.path}/zarr.json: no consolidated metadata")
        for name, checks in self.checks.arrays.items():
            if name not in self._names():
                raise DatasetError(f"{self.path} (attributes): {CHECKSUMS}: an array "
                                   f"{name!r} the store does not have")
            want = checks.metadata
            if not want.get("codecs") or want["codecs"][-1] != {"name": "crc32c"}:
                raise DatasetError(f"{self.path} (attributes): {CHECKSUMS}: {name}'s codecs "
                                   "do not end in crc32c")
            own = self.path / name / "zarr.json"
            for where, meta in ((f"{self.path}/zarr.json (consolidated, {name})",
                                 entries.get(name)), (str(own), read_json(own))):
                have = _array_metadata(meta, where)
                if have != want:
                    raise DatasetError(f"{where}: not the metadata written "
                                       f"({_first_difference(have, want)}): its type, byte "
                                       "order or codecs would misread the chunks")
        missing = sorted(set(self._names()) - set(self.checks.arrays))
        if missing:
            raise DatasetError(f"{self.path} (attributes): {CHECKSUMS}: none for {missing}")

    def _names(self) -> list[str]:
        return array_names(self.record.channels)

    def _check_chunk(self, name: str, index: int) -> None:
        """Chunk ``index`` of array ``name`` is this exposure's: its file ends in the
        CRC-32C recorded for it (Zarr then checks the bytes against that CRC-32C)."""
        file = self.path / name / self._keys[name][index]
        got, want = chunk_crc32c(file), self.checks.arrays[name].chunk_crc32c[index]
        if got != want:
            raise DatasetError(f"{file}: not this exposure's chunk {index} (CRC-32C {got:08x}, "
                               f"recorded {want:08x}): damaged, or copied from another "
                               f"exposure; run `sunstrip expose {self.path.parent}` again")

    def read(self, name: str, f0: int, f1: int) -> np.ndarray:
        """Frames ``f0 .. f1 - 1`` of array ``name``: (f1 - f0, realizations, pixels)."""
        step = self.record.chunk_frames
        for index in range(f0 // step, -(-f1 // step)):
            self._check_chunk(name, index)
        try:
            return self.arrays[name][f0:f1]
        except Exception as exc:
            raise DatasetError(f"{self.path}/{name}: frames {f0}..{f1 - 1} unreadable, a "
                               f"damaged chunk ({one_line(exc)})") from exc

    def to_xarray(self):
        """The store as a lazy xarray.Dataset (Dask arrays, one chunk per store chunk,
        each read through :meth:`read`; the coordinates as checked)."""
        import dask.array as da
        import xarray as xr

        with _quiet():
            view = xr.open_zarr(self.path, consolidated=True, chunks={})
        view.attrs.pop(CHECKSUMS, None)
        token = uuid.uuid4().hex
        for name, array in self.arrays.items():
            lazy = da.from_array(_CheckedArray(self, name), chunks=array.chunks,
                                 name=f"sunstrip-{name}-{token}", lock=False, fancy=False,
                                 asarray=False, meta=np.empty((0,) * array.ndim, array.dtype))
            view[name] = view[name].copy(data=lazy)
        return view.assign_coords({name: ("frame", values, view[name].attrs)
                                   for name, values in self.coordinates.items()})


def _check_chunk_files(directory: Path, keys: list[str]) -> None:
    """An array's directory holds its chunk files, each a regular file, and no others."""
    try:
        found = {e.name: e.is_file(follow_symlinks=False) for e in os.scandir(directory)
                 if e.name != "zarr.json"}
    except OSError as exc:
        raise DatasetError(f"{directory}: {one_line(exc.strerror or exc)}") from exc
    if keys[0].startswith("c/"):  # a nested key: c/0
        try:
            found = {f"c/{e.name}": e.is_file(follow_symlinks=False)
                     for e in os.scandir(directory / "c")}
        except OSError as exc:
            raise DatasetError(f"{directory}/c: {one_line(exc.strerror or exc)}") from exc
    for key in keys:
        if key not in found:
            raise DatasetError(f"{directory}/{key}: missing (a hole in the exposure; it would "
                               "read as the fill value)")
        if not found[key]:
            raise DatasetError(f"{directory}/{key}: not a chunk file (not a regular file)")
    extra = sorted(n for n in set(found) - set(keys) if n.startswith("c"))
    if extra:
        raise DatasetError(f"{directory}: {len(extra)} chunk files the store does not have "
                           f"({extra[0]}, ...)")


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


UNITS = {"dn": UNITS_CF["dn"],
         "flags": ", ".join(f"{bit} {name}" for name, bit in FLAG_BITS.items()),
         "stage_angle_deg": UNITS_CF["angle"], "cross_angle_deg": UNITS_CF["angle"]}
