"""The reduced angles: ``angles.csv`` and ``angles.parquet``, one row per strip.

Both are written piece by piece (bounded memory) to temporaries and renamed into place
together at the end; the Parquet file carries the CSV's columns with their types and the
reduction's description (run, config hash, source, estimator) and CF-1.10's global
attributes as key-value metadata, and each column's UDUNITS ``units`` and ``long_name`` as
its field's metadata (:data:`COLUMN_CF`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from sunstrip.datasets.conventions import UNITS_CF
from sunstrip.datasets.files import (
    DatasetError,
    fsync_directory,
    remove_path,
    remove_stale_temps,
    temp_path,
)

INTEGER_COLUMNS = ("frame", "realization", "flag")
EXACT_COLUMNS = ("stage_angle_deg", "cross_angle_deg")
"""Columns written with every digit (repr), the others with 6 decimals ("" for NaN)."""
COLUMN_CF = {
    "frame": ("index", "frame index"), "realization": ("index", "noise realization index"),
    "stage_angle_deg": ("angle", "stage angle (truth)"),
    "cross_angle_deg": ("angle", "cross angle (truth)"),
    "truth_arcsec": ("angle_arcsec", "true angle of the channel"),
    "measured_arcsec": ("angle_arcsec", "measured angle"),
    "error_arcsec": ("angle_arcsec", "measured minus true angle"),
    "position_px": ("position_px", "image centroid, pixel index"),
    "flag": ("flag", "strip flags")}
"""Each column's unit (a key of UNITS_CF) and long name, written as its field's metadata."""


def column_metadata(name: str) -> dict[str, str]:
    """A column's CF metadata: ``units`` (UDUNITS) and ``long_name``."""
    unit, long_name = COLUMN_CF[name]
    return {"units": UNITS_CF[unit], "long_name": long_name}


def _text(name: str, values: np.ndarray) -> list[str]:
    if name in INTEGER_COLUMNS:
        return list(map(str, values.tolist()))
    if name in EXACT_COLUMNS:
        return [repr(v) for v in values.tolist()]
    return ["" if v != v else f"{v:.6f}" for v in values.tolist()]


def csv_lines(columns: dict[str, np.ndarray]) -> list[str]:
    """The CSV lines of one piece (every column the same length), column by column."""
    cols = [_text(name, np.asarray(v)) for name, v in columns.items()]
    return [",".join(row) + "\n" for row in zip(*cols, strict=True)]


class AngleTable:
    """A writer of the angle table as CSV and Parquet (a context manager).

    Parameters
    ----------
    csv_path : the CSV to write; the Parquet file goes beside it (``.parquet``)
    names : the column names, in order
    metadata : the Parquet file's key-value metadata (dicts become JSON)
    """

    def __init__(self, csv_path: Path, names: tuple[str, ...], metadata: dict[str, str]):
        self.csv_path = Path(csv_path)
        self.parquet_path = parquet_path(self.csv_path)
        self.names = names
        if not self.csv_path.parent.is_dir():
            raise DatasetError(f"{self.csv_path}: its directory {self.csv_path.parent} does "
                               "not exist")
        for target in (self.csv_path, self.parquet_path):
            remove_stale_temps(target.parent, target.name)
        self._tmp_csv, self._tmp_parquet = temp_path(self.csv_path), temp_path(self.parquet_path)
        import pyarrow as pa  # here, not at import: calibrate loads this module, writes no table
        import pyarrow.parquet as pq

        types = [pa.int64() if n in INTEGER_COLUMNS else pa.float64() for n in names]
        schema = pa.schema([pa.field(n, t, metadata=column_metadata(n))
                            for n, t in zip(names, types, strict=True)],
                           metadata=describe(metadata))
        self._csv = None
        try:
            self._csv = open(self._tmp_csv, "x", encoding="utf-8", newline="")
            self._parquet = pq.ParquetWriter(self._tmp_parquet, schema)
        except OSError as exc:  # either temporary may exist by then (a full disk)
            if self._csv is not None:
                self._csv.close()
            remove_path(self._tmp_csv)
            remove_path(self._tmp_parquet)
            raise DatasetError(f"{self.csv_path}: {exc.strerror or exc}") from exc
        self._csv.write(",".join(names) + "\n")

    def write(self, columns: dict[str, np.ndarray]) -> None:
        """Append rows: one array per column, in :attr:`names` order."""
        if tuple(columns) != self.names:
            raise ValueError(f"columns {tuple(columns)}, expected {self.names}")
        import pyarrow as pa

        self._csv.writelines(csv_lines(columns))
        schema = self._parquet.schema
        self._parquet.write_table(pa.Table.from_arrays(
            [_arrow_column(v, schema.field(n).type) for n, v in columns.items()],
            schema=schema))

    def __enter__(self) -> AngleTable:
        return self

    def __exit__(self, kind, *exc) -> None:
        try:
            self._parquet.close()
            self._csv.flush()
            os.fsync(self._csv.fileno())
            self._csv.close()
            if kind is None:
                for tmp in (self._tmp_parquet, self._tmp_csv):
                    with open(tmp, "rb") as f:
                        os.fsync(f.fileno())
                os.replace(self._tmp_parquet, self.parquet_path)
                os.replace(self._tmp_csv, self.csv_path)
                fsync_directory(self.csv_path.parent)
        except OSError as exc:  # a full disk, say: name the table, not its temporaries
            raise DatasetError(f"{self.csv_path}: {exc.strerror or exc}") from exc
        finally:
            self._csv.close()
            remove_path(self._tmp_csv)
            remove_path(self._tmp_parquet)


def _arrow_column(values, arrow_type):
    """A column as an Arrow array without nulls (NaN stays a value), made from the numpy
    buffer: ``pa.array`` of a numpy array loads pandas (half a second) to ask whether it
    is categorical."""
    import pyarrow as pa

    dtype = np.int64 if pa.types.is_integer(arrow_type) else np.float64
    data = np.ascontiguousarray(np.asarray(values).astype(dtype, casting="safe", copy=False))
    return pa.Array.from_buffers(arrow_type, data.size, [None, pa.py_buffer(data.ravel())])


def parquet_path(csv_path: Path) -> Path:
    """The Parquet file beside a CSV: the same name, suffix ``.parquet``."""
    return Path(csv_path).with_suffix(".parquet")


def read_parquet_metadata(path: Path) -> dict[str, str]:
    """The key-value metadata of an angle table's Parquet file (for tests and users)."""
    import pyarrow.parquet as pq

    meta = pq.read_schema(path).metadata or {}
    return {k.decode(): v.decode() for k, v in meta.items() if not k.startswith(b"ARROW")}


def describe(meta: dict) -> dict[str, str]:
    """Metadata values as strings (dicts as JSON)."""
    return {k: v if isinstance(v, str) else json.dumps(v, sort_keys=True)
            for k, v in meta.items()}
