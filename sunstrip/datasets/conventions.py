"""The CF conventions of what sunstrip writes: units, names, global attributes, records.

Every store and table carries CF-1.10's global attributes (:func:`global_attributes`),
UDUNITS units as attributes (:data:`UNITS_CF`), and its records in types every writer
accepts: netCDF, HDF5 and FITS take strings and numbers, not nested mappings or booleans,
so a record's nested values are stored as JSON strings (:func:`encode_record`) and decoded
by the readers (:func:`decode_record`), which take the native values of older stores too.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from sunstrip.datasets.files import DatasetError
from sunstrip.datasets.models import IRRADIANCE_UNITS

CONVENTIONS = "CF-1.10"
REFERENCES = ("Feng Chen, Centroid algorithm in a CCD sun sensor, Shanghai Institute of "
              "Technical Physics, 1987 (docs/paper.md)")
GLOBAL_KEYS = ("Conventions", "title", "institution", "source", "history", "references")
"""The global attributes of every store and table (not part of the records)."""
#: UDUNITS-2 units of the quantities we write (cf-units parses each).
UNITS_CF = {"angle": "degree", "angle_arcsec": "arcsec", "dn": "count", "position_mm": "mm",
            "position_px": "1", "index": "1", "irradiance": IRRADIANCE_UNITS,
            "photons": "count", "flag": "1"}


def global_attributes(title: str, *, sunstrip_version: str, config_hash: str,
                      history: str) -> dict[str, str]:
    """CF's global attributes: ``source`` names sunstrip's version and the configuration
    hash, ``history`` the command (no path: a name only, e.g. ``sunstrip expose run``)."""
    return {"Conventions": CONVENTIONS, "title": title, "institution": "sunstrip",
            "source": f"sunstrip {sunstrip_version}; config hash {config_hash}",
            "history": history, "references": REFERENCES}


def history_line(command: str, when_utc: str) -> str:
    """One line of ``history``: ``2026-12-22T07:00:00Z sunstrip expose``."""
    return f"{when_utc} {command}"


def _needs_json(value: Any) -> bool:
    return isinstance(value, Mapping | list | tuple | bool) or value is None


def encode_record(record: Mapping[str, Any]) -> dict[str, Any]:
    """A record's values as netCDF accepts them: strings and numbers as they are; a
    mapping, a list, a boolean or None as its JSON text."""
    return {k: json.dumps(v, sort_keys=True) if _needs_json(v) else v
            for k, v in record.items()}


def decode_record(attrs: Mapping[str, Any], keys: set[str], where: str) -> dict[str, Any]:
    """The inverse of :func:`encode_record` for ``keys`` (the record's non-scalar fields);
    a value that is not a string (a store made before the encoding) is taken as it is.

    Raises
    ------
    DatasetError
        A JSON text that does not parse (one line naming the attribute).
    """
    out = dict(attrs)
    for key in keys & set(out):
        if isinstance(out[key], str):
            try:
                out[key] = json.loads(out[key])
            except ValueError as exc:
                raise DatasetError(f"{where}: {key}: not JSON ({exc.args[0]})") from exc
    return out


def pixel_position_mm(n_pixels: int, pitch_um: float) -> np.ndarray:
    """Pixel centres along the CCD from the optical axis (mm), float64 (n_pixels,).

    Notes
    -----
    x_i = (i - (n - 1) / 2) b: pixel i's centre, the array centred on the axis
    (:mod:`centroid.angles`), b the pitch.
    """
    return (np.arange(n_pixels, dtype=np.float64) - (n_pixels - 1) / 2) * pitch_um * 1e-3


def run_name(path: str | os.PathLike[str]) -> str:
    """A run directory as metadata names it: its own name, never a path (a path would
    tell where the writer's files were, and is wrong on any other machine)."""
    return Path(os.path.realpath(path)).name


#: The unit a column's name ends with (the house's rule: units in every name) and its
#: UDUNITS-2 spelling; longest suffix first. A name without one is a pure number ("1").
NAME_SUFFIX_UNITS = (("_arcsec", "arcsec"), ("_arcmin", "arcmin"), ("_deg", "degree"),
                     ("_mm", "mm"), ("_um", "um"), ("_nm", "nm"), ("_px", "1"),
                     ("_dn", "count"), ("_ms", "ms"), ("_s", "s"), ("_c", "degC"),
                     ("_au", "astronomical_unit"), ("_k", "K"))


def units_from_name(name: str) -> str:
    """The UDUNITS units of a column named by the house's rule (``fov_deg``: degree,
    ``calibrated_max_error_arcsec``: arcsec); "1" for a count, ratio or label."""
    for suffix, units in NAME_SUFFIX_UNITS:
        if name.endswith(suffix):
            return units
    return "1"


def table_field_metadata(name: str) -> dict[bytes, bytes]:
    """A Parquet field's CF metadata for a column named by the house's rule."""
    return {b"units": units_from_name(name).encode(),
            b"long_name": name.replace("_", " ").encode()}


def table_schema_metadata(title: str, command: str, when_utc: str, *,
                          sunstrip_version: str, config_hash: str = "") -> dict[bytes, bytes]:
    """A results table's CF global attributes, as Parquet schema metadata."""
    attrs = global_attributes(title, sunstrip_version=sunstrip_version,
                              config_hash=config_hash or "n/a",
                              history=history_line(command, when_utc))
    return {k.encode(): v.encode() for k, v in attrs.items()}


def with_cf_metadata(table, title: str, command: str, *, sunstrip_version: str):
    """``table`` (a pyarrow Table) with each column's units and long name and the global
    attributes: what a results table written by trade or optimize carries."""
    import datetime

    import pyarrow as pa

    when = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    fields = [pa.field(f.name, f.type, metadata=table_field_metadata(f.name)
                       if pa.types.is_integer(f.type) or pa.types.is_floating(f.type)
                       else {b"long_name": f.name.replace("_", " ").encode()})
              for f in table.schema]  # a label has no units
    schema = pa.schema(fields, metadata=table_schema_metadata(
        title, command, when, sunstrip_version=sunstrip_version))
    return table.cast(schema)
