"""An exposed run directory as CF-1.10 arrays over its stage grid.

The frames of a sweep are its grid flattened, the cross angle outer and the stage angle
inner (:meth:`scenes.schema.Sweep.grid_rad`): frame ``f = c * count + s``. Here they take
their grid back, and the two CCD channels a ``channel`` dimension::

    dn(channel, cross, stage, realization, pixel)      count
    flags(channel, cross, stage, realization, pixel)   flag bits
    irradiance(channel, cross, stage, pixel)           W m-2 nm-1 (noise-free, the render's)

with coordinates ``stage``, ``cross`` (the truth angles, degree), ``realization``,
``pixel`` (index) and ``pixel_position`` (the pixel centre from the optical axis, mm).
Names carry no unit: each variable's ``units`` attribute does (UDUNITS).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenes.schema import Detector, Scene
from sunstrip.datasets.conventions import (
    UNITS_CF,
    encode_record,
    global_attributes,
    history_line,
    pixel_position_mm,
)
from sunstrip.datasets.exposure import FLAG_BITS, ExposureReader
from sunstrip.datasets.exposure_layout import COORDINATES
from sunstrip.datasets.files import DatasetError
from sunstrip.datasets.models import CHANNEL_SUFFIX, Manifest


@dataclass(frozen=True)
class Grid:
    """An exposure on its grid (numpy; the sweep held in memory).

    Attributes
    ----------
    scene : the manifest's scene, its detector the exposure's
    channels : ["x"] or ["x", "y"]
    stage_deg, cross_deg : (count,), (cross_count,) the truth angles, degree
    dn, flags : (channel, cross, stage, realization, pixel)
    irradiance : (channel, cross, stage, pixel) float32, W m-2 nm-1
    record : the exposure record (JSON types); manifest : the render's
    """

    scene: Scene
    channels: list[str]
    stage_deg: np.ndarray
    cross_deg: np.ndarray
    dn: np.ndarray
    flags: np.ndarray
    irradiance: np.ndarray
    record: dict
    manifest: Manifest

    @property
    def detector(self) -> Detector:
        return self.scene.detector


def on_grid(values: np.ndarray, count: int, cross_count: int) -> np.ndarray:
    """Frames ``(n_frames, ...)`` as ``(cross_count, count, ...)`` (a view, no copy)."""
    return values.reshape(cross_count, count, *values.shape[1:])


def read_grid(manifest: Manifest, frames: dict[str, np.ndarray],
              exposure: ExposureReader) -> Grid:
    """The whole exposure and its frames, on the grid.

    Raises
    ------
    DatasetError
        A chunk damaged or not this exposure's (from :meth:`ExposureReader.read`).
    """
    record = exposure.record
    scene = manifest.resolved_scene.model_copy(update={"detector": record.resolved_detector})
    sweep = scene.sweep
    n = record.n_frames
    if n != sweep.count * sweep.cross_count:
        raise DatasetError(f"{exposure.path}: {n} frames, the sweep's grid has "
                           f"{sweep.count} x {sweep.cross_count}")

    def stack(kind: str, source) -> np.ndarray:
        return np.stack([on_grid(source(f"{kind}{CHANNEL_SUFFIX[c]}"), sweep.count,
                                 sweep.cross_count) for c in record.channels])

    return Grid(scene=scene, channels=list(record.channels),
                stage_deg=np.linspace(sweep.start_deg, sweep.stop_deg, sweep.count),
                cross_deg=np.linspace(sweep.cross_start_deg, sweep.cross_stop_deg,
                                      sweep.cross_count),
                dn=stack("dn", lambda name: exposure.read(name, 0, n)),
                flags=stack("flags", lambda name: exposure.read(name, 0, n)),
                irradiance=stack("irradiance", lambda name: np.asarray(frames[name])),
                record=record.to_dict(), manifest=manifest)


def provenance(grid: Grid, what: str, when_utc: str) -> dict[str, str]:
    """CF's global attributes of an export of ``grid`` (``what``: the format)."""
    return global_attributes(f"sunstrip exposure ({what})", config_hash=grid.record[
        "config_hash"], sunstrip_version=grid.record["versions"]["sunstrip"],
        history="\n".join((history_line("sunstrip expose", grid.record["created_utc"]),
                           history_line(f"sunstrip export --format {what}", when_utc))))


def to_xarray(grid: Grid, when_utc: str):
    """The grid as an ``xarray.Dataset`` in CF-1.10 (the netCDF export's content)."""
    import xarray as xr

    dims5 = ("channel", "cross", "stage", "realization", "pixel")
    ccd = grid.scene.ccd
    coords = {
        "channel": ("channel", np.array(grid.channels), {"long_name": "CCD channel (x: "
                                                          "stage axis, y: cross axis)"}),
        "cross": ("cross", grid.cross_deg, {"units": UNITS_CF["angle"],
                                            "long_name": "cross angle (truth)"}),
        "stage": ("stage", grid.stage_deg, {"units": UNITS_CF["angle"],
                                            "long_name": "stage angle (truth)"}),
        # the store's attributes (exposure_layout.COORDINATES)
        "realization": ("realization", np.arange(grid.dn.shape[3]),
                        COORDINATES["realization"][2]),
        "pixel": ("pixel", np.arange(ccd.n_pixels), COORDINATES["pixel"][2]),
        "pixel_position": ("pixel", pixel_position_mm(ccd.n_pixels, ccd.pitch_um),
                           COORDINATES["pixel_position_mm"][2]),
    }
    data = {
        "dn": (dims5, grid.dn, {"units": UNITS_CF["dn"], "long_name": "ADC output"}),
        "flags": (dims5, grid.flags, {"long_name": "pixel flags",
                                      "flag_masks": np.array(list(FLAG_BITS.values()), np.uint8),
                                      "flag_meanings": " ".join(FLAG_BITS)}),
        "irradiance": (("channel", "cross", "stage", "pixel"), grid.irradiance,
                       {"units": UNITS_CF["irradiance"], "long_name": "pixel-averaged "
                        "spectral irradiance on the CCD (noise-free)"}),
    }
    record = {f"exposure_{k}": v for k, v in grid.record.items()}
    attrs = provenance(grid, "netcdf", when_utc) | encode_record(record | {
        "render_scene": grid.manifest.scene, "render_config_hash": grid.manifest.config_hash,
        "render_seed": grid.manifest.seed})
    return xr.Dataset(data, coords=coords, attrs=attrs)
