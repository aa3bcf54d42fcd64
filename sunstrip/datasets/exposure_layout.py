"""``exposed.zarr``'s layout: its arrays' names, dimensions and CF attributes, by schema.

Schema 3 (what expose writes)::

    dn(frame, realization, pixel)      uint16 ADC output (uint32 for an ADC > 16 bits)
    flags(frame, realization, pixel)   uint8 bits: FLAG_BITS
    frame(frame), realization(realization), pixel(pixel)   int64 indices 0 .. n - 1
    pixel_position_mm(pixel)           float64, the pixel centre along the CCD (mm)
    stage_angle(frame), cross_angle(frame)   float64, the truth (degree)

(the y channel's data variables end in ``_y``). Every coordinate carries its unit as the
``units`` attribute (UDUNITS, :data:`~sunstrip.datasets.conventions.UNITS_CF`), a
``long_name``, CF's ``standard_name`` where the table has one (``realization``) and
``axis`` where CF has one (``X``: the pixel index along the array), so cf-xarray finds
the axes on ``xr.open_zarr(run / "exposed.zarr")``. The data variables' names carry no
unit (``dn``: ``count``; ``flags``: ``flag_masks``).

Schema 2 (the layout before, still read for one version): the same data variables and
only two coordinates, ``stage_angle_deg`` and ``cross_angle_deg`` (:data:`LEGACY_ANGLES`);
a reader gives them the schema 3 names and derives the index coordinates from the record.
"""

from __future__ import annotations

import warnings

import numpy as np

from detector.model import ADC_HIGH, ADC_LOW, FULL_WELL, NON_FINITE
from sunstrip.datasets.conventions import UNITS_CF
from sunstrip.datasets.models import CHANNEL_SUFFIX, EXPOSURE_SCHEMA_VERSION

#: detector.model.NON_FINITE marks a pixel whose irradiance was NaN or infinite (its DN are
#: those of zero irradiance); reduce gives a strip holding one the same bit, and no angle.
FLAG_BITS = {"full_well": FULL_WELL, "adc_high": ADC_HIGH, "adc_low": ADC_LOW,
             "non_finite_irradiance": NON_FINITE}
DIMS = ("frame", "realization", "pixel")
ANGLES = ("stage_angle", "cross_angle")
"""The truth angles' coordinates (degree, on ``frame``)."""
COORDINATES: dict[str, tuple[str, str, dict[str, str]]] = {
    "frame": ("frame", "int64", {"units": UNITS_CF["index"], "long_name": "frame index "
                                 "(the manifest's angle order)"}),
    "realization": ("realization", "int64", {"units": UNITS_CF["index"],
                                             "standard_name": "realization",
                                             "long_name": "noise realization"}),
    "pixel": ("pixel", "int64", {"units": UNITS_CF["index"], "axis": "X",
                                 "long_name": "pixel index"}),
    "pixel_position_mm": ("pixel", "float64", {"units": UNITS_CF["position_mm"],
                                               "long_name": "pixel centre along the CCD "
                                               "from the optical axis"}),
    "stage_angle": ("frame", "float64", {"units": UNITS_CF["angle"],
                                         "long_name": "stage angle (truth)"}),
    "cross_angle": ("frame", "float64", {"units": UNITS_CF["angle"],
                                         "long_name": "cross angle (truth)"}),
}
"""Schema 3's coordinates: name -> (dimension, type, attributes)."""
LEGACY_ANGLES = {"stage_angle_deg": "stage_angle", "cross_angle_deg": "cross_angle"}
"""Schema 2's coordinates, by the schema 3 name each is read as."""
LEGACY_NOTE = ("exposed.zarr of schema 2 (angles named stage_angle_deg, cross_angle_deg; "
               "no index coordinates): read as schema 3; `sunstrip expose` again writes it")
"""The one-line note a reader of a schema 2 store gives (``open_dataset``'s ``note``)."""
AUXILIARY = " ".join(n for n in COORDINATES if n not in DIMS)
"""A data variable's ``coordinates`` attribute (xarray's: the non-dimension coordinates)."""
NAN_BASE64 = "AAAAAAAA+H8="
"""A float64 NaN as xarray writes ``_FillValue`` into Zarr v3 attributes."""
UNITS = {"dn": UNITS_CF["dn"],
         "flags": ", ".join(f"{bit} {name}" for name, bit in FLAG_BITS.items()),
         **{n: a["units"] for n, (_, t, a) in COORDINATES.items() if t == "float64"}}
"""The exposure record's ``units``: every variable's unit, by name."""
CHECKSUMS = "checksums"
"""The store's attribute beside the exposure record's fields (:class:`StoreChecks`)."""
RECORD_JSON = {"detector", "channels", "flag_bits", "units", "durable", "versions", CHECKSUMS}
"""The attributes stored as JSON text (:func:`~sunstrip.datasets.conventions.encode_record`:
netCDF takes no mappings or booleans); a store made before holds them as JSON values."""


def variable_names(channels: list[str]) -> list[str]:
    """dn, flags (and dn_y, flags_y) for the CCD channels ["x"] or ["x", "y"]."""
    return [f"{v}{CHANNEL_SUFFIX[c]}" for c in channels for v in ("dn", "flags")]


def coordinate_names(schema_version: int = EXPOSURE_SCHEMA_VERSION) -> list[str]:
    """The coordinates a store of ``schema_version`` holds (sorted)."""
    return sorted(COORDINATES if schema_version >= 3 else LEGACY_ANGLES)


def array_names(channels: list[str], schema_version: int = EXPOSURE_SCHEMA_VERSION
                ) -> list[str]:
    """Every array of a store: the data variables, then the coordinates."""
    return [*variable_names(channels), *coordinate_names(schema_version)]


def coordinate_shape(name: str, sizes: dict[str, int]) -> tuple[tuple[int], np.dtype]:
    """A coordinate's shape and type (schema 3's, or a schema 2 angle's), ``sizes`` by
    dimension."""
    dim, dtype, _ = COORDINATES[LEGACY_ANGLES.get(name, name)]
    return (sizes[dim],), np.dtype(dtype)


class quiet(warnings.catch_warnings):
    """Zarr warns that consolidated metadata is not in the v3 specification (xarray reads
    it; other readers fall back to the arrays' own metadata)."""

    def __enter__(self):
        out = super().__enter__()
        warnings.filterwarnings("ignore", message="Consolidated metadata")
        return out
