"""The calibration record (``sunstrip calibrate``'s JSON file): its schema, and the design
it was made for.

A calibration is :class:`centroid.reduction.StageCalibration`'s dict. Its ``meta`` says
what it came from: the run (``run``, ``config_hash``, ``source``: exposed DN or noise-free
irradiance), the channel, the solar disc (``semidiameter_arcsec``) and the design
(``pitch_um``, ``focal_length_mm``; the pixel count is the record's ``n_pixels``).
:func:`parse_calibration` validates a file's content whole (strict types, finite numbers,
counts that agree) so that a malformed field is one line naming it;
:func:`design_difference` says whether it was made for the design of the data it is
applied to. A calibration from another sweep of the same design (another config hash)
fits: that is what a calibration is for.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from centroid.calibration import FORMAT as TABLE_FORMAT
from centroid.reduction import FIELDS, FORMAT, REGIMES
from centroid.registry import EstimatorSpec
from scenes.load import _one_line
from sunstrip.datasets.files import DatasetError

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
#: The design a calibration holds for: the record's keys and the scene's values.
DESIGN = {"n_pixels": lambda s: s.ccd.n_pixels, "pitch_um": lambda s: s.ccd.pitch_um,
          "focal_length_mm": lambda s: s.lens.focal_length_mm}


class _Record(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class _Open(_Record):
    """A record that may carry more keys than these (free information)."""

    model_config = ConfigDict(extra="allow", frozen=True, strict=True, allow_inf_nan=False)


class TableMetaRecord(_Open):
    """What a table's fit reports (printed, never computed with): typed all the same."""

    n_points: int | None = Field(None, ge=1)
    segment_arcmin: Positive | None = None
    rms_residual_arcsec: Finite | None = Field(None, ge=0)
    max_residual_arcsec: Finite | None = Field(None, ge=0)


class TableRecord(_Record):
    """One regime's position-to-angle table (:class:`centroid.calibration.Calibration`)."""

    format: Literal[TABLE_FORMAT]
    kind: Literal["piecewise_linear", "spline"]
    degree: int
    knots_px: list[Finite] = Field(min_length=2)
    values_rad: list[Finite]
    meta: TableMetaRecord = TableMetaRecord()

    @model_validator(mode="after")
    def _shape(self) -> TableRecord:
        want = 1 if self.kind == "piecewise_linear" else 3
        if self.degree != want:
            raise ValueError(f"degree: {self.degree} is not {want} (a {self.kind} table's)")
        k = self.knots_px
        if any(b <= a for a, b in itertools.pairwise(k)):
            raise ValueError("knots_px: not strictly increasing")
        expected = len(k) if want == 1 else len(k) + want - 1
        if len(self.values_rad) != expected:
            raise ValueError(f"values_rad: expected {expected} finite values, got "
                             f"{len(self.values_rad)}")
        return self


class TemplateRecord(_Record):
    knots_px: list[Finite]
    coefficients: list[Finite]
    scale: Positive = 1.0


class ReferenceRecord(_Record):
    """The noise-free reference of the estimators that fit one."""

    template: TemplateRecord
    strip: list[Finite]
    centre_px: Finite


class EstimatorRecord(_Open):
    """The estimator's settings: their types (their ranges, and which keys there are,
    are :class:`centroid.registry.EstimatorSpec`'s to check)."""

    name: str
    threshold_fraction: Finite | None = None
    threshold: Finite | None = None
    half_width_px: Finite = EstimatorSpec.half_width_px
    fit_fraction: Finite = EstimatorSpec.fit_fraction
    gain_e_per_dn: Finite | None = None
    noise_floor_dn: Finite = EstimatorSpec.noise_floor_dn


class ReductionRecord(_Record):
    estimator: EstimatorRecord
    bias_dn: Finite = 0.0
    reference: ReferenceRecord | None = None


class RegimeRecord(_Open):
    angles: int = Field(ge=1)
    segments: int = Field(ge=1)
    segment_arcmin: Positive
    rms_residual_arcsec: Finite = Field(ge=0)


class MetaRecord(_Open):
    """What the calibration came from, and its fit."""

    segment_arcmin: Positive
    regimes: dict[str, RegimeRecord]
    kind: Literal["piecewise_linear", "spline"] | None = None
    source: Literal["exposed", "irradiance"] | None = None
    run: str | None = None
    channel: Literal["x", "y"] = "x"
    config_hash: str | None = None
    semidiameter_arcsec: Positive | None = None
    pitch_um: Positive | None = None
    focal_length_mm: Positive | None = None


class CalibrationRecord(_Record):
    """A calibration file's content (:class:`centroid.reduction.StageCalibration`)."""

    format: Literal[FORMAT]
    field: Literal[FIELDS]
    n_pixels: int = Field(ge=2)
    reduction: ReductionRecord
    tables: dict[str, TableRecord]
    meta: MetaRecord

    @model_validator(mode="after")
    def _agree(self) -> CalibrationRecord:
        names = set(self.tables)
        if "whole" not in names or not names <= set(REGIMES):
            raise ValueError(f"tables: need 'whole' and only {', '.join(REGIMES)}")
        if self.field == "untruncated" and names != {"whole"}:
            raise ValueError("tables: an untruncated calibration has the whole table alone")
        if set(self.meta.regimes) != names:
            raise ValueError(f"meta.regimes: {', '.join(sorted(self.meta.regimes)) or 'none'}, "
                             f"not the tables' ({', '.join(sorted(names))})")
        ref = self.reduction.reference
        if ref is not None and len(ref.strip) != self.n_pixels:
            raise ValueError(f"reduction.reference.strip: {len(ref.strip)} values, not "
                             f"n_pixels ({self.n_pixels})")
        return self


def parse_calibration(data: Any, path: Path | str) -> CalibrationRecord:
    """Validate a calibration file's content.

    Raises
    ------
    DatasetError
        ``<path>: <field>: <reason>``, one line.
    """
    if not isinstance(data, dict):
        kind = "null" if data is None else type(data).__name__
        raise DatasetError(f"{path}: not a calibration table (a JSON {kind}, not an object)")
    if data.get("format") != FORMAT:
        raise DatasetError(f"{path}: format: expected {FORMAT!r}, got {data.get('format')!r} "
                           "(run calibrate again)")
    try:
        record = CalibrationRecord.model_validate(data)
    except ValidationError as exc:
        raise DatasetError(f"{path}: {_one_line(exc)}") from exc
    return record


def design_of(scene) -> dict[str, float]:
    """The design a calibration of ``scene`` holds for (:data:`DESIGN`)."""
    return {key: value(scene) for key, value in DESIGN.items()}


def design_difference(recorded: Mapping[str, Any], actual: Mapping[str, Any]
                      ) -> tuple[str, Any, Any] | None:
    """The first key of :data:`DESIGN` where a calibration's ``recorded`` design differs
    from the data's ``actual`` one: ``(key, recorded value or None: not recorded,
    actual value)``; None when they agree."""
    for key in DESIGN:
        mine, theirs = recorded.get(key), actual[key]
        if mine is None or not math.isclose(float(mine), float(theirs), rel_tol=1e-9):
            return key, mine, theirs
    return None
