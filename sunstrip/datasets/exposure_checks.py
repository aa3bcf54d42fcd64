"""``exposed.zarr``'s checksums: every array's metadata as written and the CRC-32C its
chunk files end in, by chunk index (the store's ``checksums`` attribute).

They are read back from the files when the store is sealed (:func:`seal`), so the writers
pay nothing more. A reader (:class:`~sunstrip.datasets.exposure_read.ExposureReader`)
checks the metadata against them on open, and each chunk file's CRC-32C
(:func:`chunk_crc32c`) before that chunk is read.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any, Literal

import zarr
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from scenes.load import _one_line
from sunstrip.datasets.exposure_layout import CHECKSUMS, array_names, quiet
from sunstrip.datasets.files import DatasetError, one_line, read_json
from sunstrip.datasets.models import Crc32, Exposure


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


def array_metadata(meta: Any, where: str) -> dict[str, Any]:
    """An array's metadata (its ``zarr.json``, or its entry in the consolidated one), less
    its attributes."""
    if not isinstance(meta, dict):
        raise DatasetError(f"{where}: not a Zarr array's metadata")
    return {k: v for k, v in meta.items() if k != "attributes"}


def chunk_keys(array: zarr.Array) -> list[str]:
    """The names of an array's chunk files, by chunk index along its first dimension."""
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
    with quiet():
        group = zarr.open_group(path, mode="r", use_consolidated=False)
        arrays = {}
        for name in array_names(record.channels, record.schema_version):
            array = group[name]
            own = path / name / "zarr.json"
            arrays[name] = ArrayChecks(metadata=array_metadata(read_json(own), str(own)),
                                       chunk_crc32c=[chunk_crc32c(path / name / k)
                                                     for k in chunk_keys(array)])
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


def first_difference(have: dict, want: dict) -> str:
    """The first key (sorted) whose value differs, in words."""
    for key in sorted(set(have) | set(want)):
        if have.get(key) != want.get(key):
            shown = one_line(have[key])[:120] if key in have else "missing"
            return f"{key} is {shown}, written as {one_line(want.get(key, 'none'))[:120]}"
    return ""


def check_chunk_files(directory: Path, keys: list[str]) -> None:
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
