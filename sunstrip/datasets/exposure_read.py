"""Reading ``exposed.zarr``: the record, the checks on open, the checked pieces, the view.

A reader checks the metadata (consolidated and per array: type, byte order, codecs,
shape) against the store's ``checksums`` on open, and each chunk file's CRC-32C before
that chunk is read: a chunk missing or replaced by a directory (which Zarr would read as
the fill value), one copied from another exposure or from another place of this one, and
a rewritten coordinate are each one line, never data. A store without checksums (made
before they were) or with a null one is refused. A store of schema 2
(:mod:`~sunstrip.datasets.exposure_layout`) is read with the schema 3 names, its index
coordinates derived from the record, and a one-line :attr:`ExposureReader.note`.
"""

from __future__ import annotations

import uuid
from pathlib import Path

import numpy as np
import zarr

from sunstrip.datasets.conventions import GLOBAL_KEYS, decode_record
from sunstrip.datasets.exposure_checks import (
    StoreChecks,
    array_metadata,
    check_chunk_files,
    chunk_crc32c,
    chunk_keys,
    first_difference,
    parse_checks,
)
from sunstrip.datasets.exposure_layout import (
    ANGLES,
    CHECKSUMS,
    COORDINATES,
    DIMS,
    LEGACY_ANGLES,
    LEGACY_NOTE,
    RECORD_JSON,
    array_names,
    coordinate_names,
    coordinate_shape,
    quiet,
    variable_names,
)
from sunstrip.datasets.files import DatasetError, one_line, read_json
from sunstrip.datasets.models import Exposure, parse_exposure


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
    coordinates : name -> numpy array, the coordinates as checked, by their schema 3
        names (a schema 2 store's index coordinates derived from the record; it has no
        ``pixel_position_mm``)
    note : str or None
        One line for a store of the layout before (schema 2); None for a current one.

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
        self.record: Exposure = parse_exposure(attrs, where)
        legacy = self.record.schema_version < 3
        self.note = LEGACY_NOTE if legacy else None
        arrays = self._open_arrays()
        self.checks: StoreChecks = parse_checks(checks, where, self.path.parent)
        self._check_metadata(root)
        self._keys = {}
        for name, array in arrays.items():
            keys = self._keys[name] = chunk_keys(array)
            if len(self.checks.arrays[name].chunk_crc32c) != len(keys):
                raise DatasetError(f"{where}: {CHECKSUMS}: {name} has "
                                   f"{len(self.checks.arrays[name].chunk_crc32c)} chunk "
                                   f"checksums for {len(keys)} chunks")
            check_chunk_files(self.path / name, keys)
        self.arrays = {n: arrays[n] for n in variable_names(self.record.channels)}
        self.coordinates = self._read_coordinates(arrays)

    def _sizes(self) -> dict[str, int]:
        r = self.record
        return dict(zip(DIMS, (r.n_frames, r.realizations, r.n_pixels), strict=True))

    def _open_arrays(self) -> dict[str, zarr.Array]:
        """Every array the record says the store has, each of the type and shape it says."""
        r = self.record
        try:
            with quiet():
                group = zarr.open_group(self.path, mode="r", use_consolidated=True)
        except FileNotFoundError as err:
            raise DatasetError(f"{self.path}: missing or not a Zarr store") from err
        except Exception as exc:
            raise DatasetError(f"{self.path}/zarr.json: unreadable ({one_line(exc)})") from exc
        shape = (r.n_frames, r.realizations, r.n_pixels)
        coordinates = set(coordinate_names(r.schema_version))
        arrays = {}
        for name in self._names():
            if name in coordinates:
                want_shape, dtype = coordinate_shape(name, self._sizes())
                want = (want_shape, want_shape)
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
                                   f"{want[1][0]} {'frames' if len(want[0]) > 1 else ''}"
                                   .rstrip())
            arrays[name] = array
        return arrays

    def _read_coordinates(self, arrays: dict[str, zarr.Array]) -> dict[str, np.ndarray]:
        """The coordinates, each chunk checked, each value as it must be (indices 0 .. n -
        1, finite positions and angles), by their schema 3 names."""
        sizes = self._sizes()
        out = {}
        for name in coordinate_names(self.record.schema_version):
            self._check_chunk(name, 0)
            try:
                values = arrays[name][:]
            except Exception as exc:
                raise DatasetError(f"{self.path}/{name}: unreadable, a damaged chunk "
                                   f"({one_line(exc)})") from exc
            name_3 = LEGACY_ANGLES.get(name, name)
            if name_3 in DIMS and not np.array_equal(values, np.arange(sizes[name_3])):
                raise DatasetError(f"{self.path}/{name}: not the indices 0 .. "
                                   f"{sizes[name_3] - 1}")
            if not np.isfinite(values).all():
                what = "angles" if name_3 in ANGLES else "positions"
                raise DatasetError(f"{self.path}/{name}: holds NaN or infinite {what}")
            out[name_3] = values
        for dim in DIMS:  # a schema 2 store has none
            out.setdefault(dim, np.arange(sizes[dim]))
        return out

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
                have = array_metadata(meta, where)
                if have != want:
                    raise DatasetError(f"{where}: not the metadata written "
                                       f"({first_difference(have, want)}): its type, byte "
                                       "order or codecs would misread the chunks")
        missing = sorted(set(self._names()) - set(self.checks.arrays))
        if missing:
            raise DatasetError(f"{self.path} (attributes): {CHECKSUMS}: none for {missing}")

    def _names(self) -> list[str]:
        return array_names(self.record.channels, self.record.schema_version)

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
        each read through :meth:`read`; the coordinates as checked, by their schema 3
        names and attributes; a schema 2 store's :attr:`note` as the attribute ``note``)."""
        import dask.array as da
        import xarray as xr

        try:
            with quiet():
                view = xr.open_zarr(self.path, consolidated=True, chunks={})
        except Exception as exc:
            raise DatasetError(f"{self.path}: unreadable ({one_line(exc)})") from exc
        view.attrs.pop(CHECKSUMS, None)
        token = uuid.uuid4().hex
        for name, array in self.arrays.items():
            lazy = da.from_array(_CheckedArray(self, name), chunks=array.chunks,
                                 name=f"sunstrip-{name}-{token}", lock=False, fancy=False,
                                 asarray=False, meta=np.empty((0,) * array.ndim, array.dtype))
            view[name] = view[name].copy(data=lazy)
        view = view.drop_vars([n for n in LEGACY_ANGLES if n in view.variables])
        if self.note:
            view.attrs["note"] = self.note
        return view.assign_coords({name: (COORDINATES[name][0], values, COORDINATES[name][2])
                                   for name, values in self.coordinates.items()})
