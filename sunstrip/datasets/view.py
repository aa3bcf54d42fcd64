"""A run directory as one lazy ``xarray.Dataset``, and the pieces the jobs read it in."""

from __future__ import annotations

import os
import weakref
from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np

from sunstrip.datasets.conventions import encode_record, pixel_position_mm
from sunstrip.datasets.exposure_layout import COORDINATES
from sunstrip.datasets.files import DatasetError, one_line
from sunstrip.datasets.models import IRRADIANCE_UNITS
from sunstrip.datasets.run_dir import Dataset

if TYPE_CHECKING:  # xarray (and pandas with it) loads with the first view, not with the
    import xarray as xr  # jobs that only read their frames in pieces

CHUNK_STRIPS = 1 << 16
"""Strips the jobs read at a time (a whole number of the store's chunks, at least one):
about 20 MB of DN and flags."""


def frame_pieces(n_frames: int, realizations: int, chunk_frames: int = 1) -> Iterator[
        tuple[int, int]]:
    """(f0, f1) frame ranges of about :data:`CHUNK_STRIPS` strips (at least one chunk of
    ``chunk_frames`` frames; piece boundaries on chunk boundaries)."""
    step = max(1, CHUNK_STRIPS // realizations) // chunk_frames * chunk_frames
    step = max(step, chunk_frames)
    for f0 in range(0, n_frames, step):
        yield f0, min(f0 + step, n_frames)


def to_xarray(ds: Dataset) -> xr.Dataset:
    """The dataset's frames, exposure (lazy), coordinates and attributes, as xarray.

    Variables ``irradiance`` (and ``irradiance_y``) ``(frame, pixel)`` from frames.exr
    (read whole); ``dn``, ``flags`` (and ``dn_y``, ``flags_y``) ``(frame, realization,
    pixel)`` from exposed.zarr as Dask arrays, one chunk per store chunk, when exposed.
    Coordinates: an index on every dimension, ``pixel_position_mm`` (pixel), the truth
    ``stage_angle`` and ``cross_angle`` (frame), schema 3's names and CF attributes
    (:mod:`~sunstrip.datasets.exposure_layout`) whatever the store's schema.
    Attributes: the exposure record's, and the render's as ``render_*``; a store of the
    schema before adds a one-line ``note``.
    """
    import xarray as xr

    m = ds.manifest
    frames = ds.frames()
    exposure = ds.exposure()
    coords = {name: (COORDINATES[name][0], values, COORDINATES[name][2]) for name, values in (
        ("frame", np.arange(m.n_frames)), ("pixel", np.arange(m.n_pixels)),
        ("stage_angle", m.stage_angle_deg), ("cross_angle", m.cross_angle_deg),
        ("pixel_position_mm", pixel_position_mm(m.n_pixels, m.resolved_scene.ccd.pitch_um)))}
    view = exposure.to_xarray() if exposure is not None else xr.Dataset(coords=coords)
    for name, (_, truth, _) in coords.items():
        if exposure is not None and name in exposure.coordinates and \
                exposure.coordinates[name].tolist() != list(truth):
            raise DatasetError(f"{exposure.path}/{name}: not the manifest's "
                               f"{'pixels' if name.startswith('pixel') else 'angles'}")
    if "pixel_position_mm" not in view.coords:  # a schema 2 store has none
        view = view.assign_coords(pixel_position_mm=coords["pixel_position_mm"])
    for name, pixels in frames.items():
        view[name] = (("frame", "pixel"), pixels,
                      {"units": IRRADIANCE_UNITS, "long_name": "pixel-averaged spectral "
                       "irradiance on the CCD"})
    view.attrs.update(encode_record({  # JSON text where netCDF takes no mapping
        "render_config_hash": m.config_hash, "render_scene": m.resolved_scene.name,
        "render_samples_per_pixel": m.samples_per_pixel, "render_seed": m.seed,
        "render_variant": m.variant, "render_versions": m.versions.model_dump(),
        "render_wall_time_s": m.wall_time_s, "render_created_utc": m.created_utc,
        "render_non_finite_pixels": m.non_finite_pixels,
    }))
    return view


def open_dataset(path: str | os.PathLike[str]) -> xr.Dataset:
    """Open a run directory as a lazy ``xarray.Dataset`` (see :func:`to_xarray`).

    The directory stays locked for reading (no render or expose can replace what is
    being read) until the dataset is closed (``ds.close()``, or ``with open_dataset(DIR)
    as ds:``) or garbage-collected.

    On read-only media the directory is read as anywhere else (a reader writes nothing).

    Raises
    ------
    DatasetError
        Missing, malformed, damaged or of the old layout; or being written; or a file
        that cannot be read (never a bare OSError).
    """
    try:
        ds = Dataset.open(path, job="open_dataset")
    except OSError as exc:
        raise DatasetError(_os_error(path, exc)) from exc
    try:
        view = to_xarray(ds)
    except OSError as exc:
        ds.close()
        raise DatasetError(_os_error(path, exc)) from exc
    except BaseException:
        ds.close()
        raise
    view.set_close(ds.close)
    weakref.finalize(view, ds.lock.release)
    return view


def _os_error(path, exc: OSError) -> str:
    """An OSError as one line naming the file."""
    return f"{exc.filename or path}: {one_line(exc.strerror or exc)}"
