"""One reduction for the command line and the report: DN strips to positions to angles.

A :class:`Reduction` fixes what turns a strip into a position: the estimator with its
threshold (eq. 2: a fixed v_g, subtracted from the bias-subtracted signal), the bias and
the noise-free reference the template fits need. :func:`fit_stage_calibration` turns a
calibration sweep's positions into a :class:`StageCalibration`: one table per *regime*
(the whole image, the image running off the low or the high end of the array), with
knots in stage angle. ``sunstrip calibrate`` / ``reduce`` and ``sunstrip reproduce`` call
these same functions, so they give the same numbers on the same data. No file I/O.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, replace

import numpy as np

from centroid.calibration import Calibration, fit_calibration
from centroid.estimators import NO_SUN, NON_FINITE, SATURATED, TRUNCATED, Estimate
from centroid.registry import EstimatorSpec, Reference, estimate
from centroid.template import Template
from scenes.units import ARCMIN

FORMAT = "sunstrip.calibration/2"
#: Regimes of a strip, by its flags: 0 whole image, 1 and 2 truncated at the low / high
#: end of the array; -1 unusable (no Sun, saturated, a non-finite pixel).
REGIMES = ("whole", "truncated_low", "truncated_high")
#: Segments in the truncated zones are this fraction of the segment length: there the
#: centroid's response bends (its slope falls from 1 to about 0.55 over 16'), and a
#: piecewise-linear table's error grows as the square of the segment.
TRUNCATED_SEGMENT_FACTOR = 0.5
#: What a calibration covers and what is scored: every strip, or whole images only.
FIELDS = ("whole", "untruncated")


def fixed_threshold(peaks_dn: np.ndarray, fraction: float) -> float:
    """v_g for a sweep: ``fraction`` of the median of its strips' peaks (DN above bias).

    The firmware's threshold is one number; taking it from the calibration sweep's
    median peak makes it the fraction of a typical image's peak, whatever the exposure.
    """
    peaks = np.asarray(peaks_dn, np.float64).ravel()
    peaks = peaks[np.isfinite(peaks) & (peaks > 0)]
    if peaks.size == 0:
        raise ValueError("threshold: no strip has signal above the bias")
    return float(fraction * np.median(peaks))


def regime_of(est: Estimate, n_pixels: int) -> np.ndarray:
    """The regime index (see :data:`REGIMES`) of each estimate, -1 where unusable."""
    flag = est.flag
    low = np.nan_to_num(est.position_px, nan=0.0) < (n_pixels - 1) / 2
    reg = np.where((flag & TRUNCATED) > 0, np.where(low, 1, 2), 0)
    return np.where((flag & (NO_SUN | SATURATED | NON_FINITE)) > 0, -1, reg).astype(np.int8)


@dataclass(frozen=True)
class Reduction:
    """Strips to positions: an estimator with a fixed threshold, the bias, a reference.

    Attributes
    ----------
    spec : the estimator; its threshold is in DN above ``bias_dn``
    bias_dn : subtracted from every pixel first
    reference : the noise-free template (and strip) of the estimators that need one
    """

    spec: EstimatorSpec
    bias_dn: float = 0.0
    reference: Reference | None = None

    def positions(self, strips: np.ndarray, pixel_flags: np.ndarray | None = None) -> Estimate:
        """Positions (pixels) and flags of strips (..., n) in DN (or irradiance)."""
        signal = np.asarray(strips, np.float64) - self.bias_dn
        return estimate(self.spec, signal, saturated=pixel_flags, reference=self.reference)

    def for_disc(self, scale: float) -> Reduction:
        """The same reduction for a disc ``scale`` times larger (the template stretched)."""
        if self.reference is None or scale == 1.0:
            return self
        ref = self.reference
        return replace(self, reference=Reference(ref.template.scaled(scale), ref.strip,
                                                 ref.centre_px))

    def to_dict(self) -> dict:
        ref = self.reference
        return {"estimator": self.spec.to_dict(), "bias_dn": self.bias_dn,
                "reference": None if ref is None else {
                    "template": ref.template.to_dict(), "strip": np.asarray(ref.strip).tolist(),
                    "centre_px": ref.centre_px}}

    @classmethod
    def from_dict(cls, data: dict) -> Reduction:
        """Inverse of :meth:`to_dict`; ValueError naming the key on a malformed dict."""
        if not isinstance(data.get("estimator"), dict):
            raise ValueError("estimator: missing or not a table")
        try:
            spec = EstimatorSpec(**data["estimator"])
        except TypeError as exc:
            raise ValueError(f"estimator: {exc}") from exc
        ref = data.get("reference")
        reference = None
        if ref is not None:
            if not isinstance(ref, dict):
                raise ValueError("reference: not a table")
            try:
                strip = np.asarray(ref["strip"], np.float64)
                centre = float(ref["centre_px"])
            except (KeyError, TypeError, ValueError) as exc:
                raise ValueError(f"reference: {exc}") from exc
            reference = Reference(Template.from_dict(ref.get("template") or {}), strip, centre)
        bias = data.get("bias_dn", 0.0)
        if not isinstance(bias, int | float) or not np.isfinite(bias):
            raise ValueError(f"bias_dn: {bias!r} is not a finite number")
        return cls(spec, float(bias), reference)


class RegimeSums:
    """Per-angle, per-regime sums of positions, filled piece by piece (bounded memory)."""

    def __init__(self, n_angles: int):
        self.total = np.zeros((n_angles, len(REGIMES)))
        self.count = np.zeros((n_angles, len(REGIMES)))

    def add(self, first_frame: int, est: Estimate, n_pixels: int) -> None:
        """Add the estimates (frames, realizations) of frames ``first_frame`` on."""
        reg = regime_of(est, n_pixels).reshape(len(est.position_px), -1)
        pos = est.position_px.reshape(reg.shape)
        for r in range(len(REGIMES)):
            sel = (reg == r) & np.isfinite(pos)
            rows = slice(first_frame, first_frame + len(pos))
            self.total[rows, r] += np.where(sel, pos, 0.0).sum(axis=1)
            self.count[rows, r] += sel.sum(axis=1)

    def mean(self, regime: int) -> np.ndarray:
        """The mean position per angle in ``regime`` (NaN where it has none)."""
        c = self.count[:, regime]
        return np.where(c > 0, self.total[:, regime] / np.maximum(c, 1), np.nan)


@dataclass(frozen=True)
class StageCalibration:
    """A calibration of one reduction: a position-to-angle table per regime.

    Attributes
    ----------
    reduction : how the calibration sweep's strips became positions
    tables : regime name -> table; a regime without one gives NaN
    n_pixels : the array's length (the regimes' sides)
    field : "whole" or "untruncated" (no truncated tables)
    meta : free information (segments, residuals, provenance)
    """

    reduction: Reduction
    tables: dict[str, Calibration]
    n_pixels: int
    field: str = "whole"
    meta: dict = dataclasses.field(default_factory=dict)

    def __call__(self, est: Estimate) -> np.ndarray:
        """Angles (rad) of estimates made with :attr:`reduction`; NaN where unusable."""
        reg = regime_of(est, self.n_pixels)
        out = np.full(est.position_px.shape, np.nan)
        for r, name in enumerate(REGIMES):
            sel = reg == r
            if name in self.tables and sel.any():
                out[sel] = self.tables[name](est.position_px[sel])
        return out

    def to_dict(self) -> dict:
        """A JSON-ready dict (``format`` tags the layout)."""
        return {"format": FORMAT, "field": self.field, "n_pixels": self.n_pixels,
                "reduction": self.reduction.to_dict(),
                "tables": {k: t.to_dict() for k, t in self.tables.items()}, "meta": self.meta}

    @classmethod
    def from_dict(cls, data) -> StageCalibration:
        """Inverse of :meth:`to_dict`; ValueError naming the key on a malformed dict."""
        if not isinstance(data, dict):
            kind = "null" if data is None else type(data).__name__
            raise ValueError(f"not a calibration table (a JSON {kind}, not an object)")
        if data.get("format") != FORMAT:
            raise ValueError(f"format: expected {FORMAT!r}, got {data.get('format')!r} "
                             "(run calibrate again)")
        if data.get("field") not in FIELDS:
            raise ValueError(f"field: {data.get('field')!r} is not one of {', '.join(FIELDS)}")
        n = data.get("n_pixels")
        if not isinstance(n, int) or n < 2:
            raise ValueError(f"n_pixels: {n!r} is not a pixel count")
        tables = data.get("tables")
        if not isinstance(tables, dict) or "whole" not in tables \
                or not set(tables) <= set(REGIMES):
            raise ValueError(f"tables: need 'whole' and only {', '.join(REGIMES)}")
        parsed = {}
        for name, table in tables.items():
            try:
                parsed[name] = Calibration.from_dict(table)
            except (ValueError, AttributeError, TypeError) as exc:
                raise ValueError(f"tables.{name}: {exc}") from exc
        reduction = Reduction.from_dict(data.get("reduction") or {})
        meta = data.get("meta", {})
        return cls(reduction, parsed, n, data["field"], dict(meta) if isinstance(meta, dict)
                   else {})


def fit_stage_calibration(sums: RegimeSums, angle_rad: np.ndarray, reduction: Reduction,
                          n_pixels: int, *, segment_rad: float = 5 * ARCMIN,
                          kind: str = "piecewise_linear", field: str = "whole",
                          meta: dict | None = None) -> StageCalibration:
    """Fit one table per regime to a calibration sweep's mean positions.

    Parameters
    ----------
    sums : the sweep's positions, summed per angle and regime
    angle_rad : (n_angles,) the stage's truth angles, increasing
    segment_rad : segment length of the whole-image table; the truncated zones get
        ``TRUNCATED_SEGMENT_FACTOR`` of it, but no less than two of the sweep's steps
    field : "whole" fits the truncated regimes too (when they have >= 4 angles);
        "untruncated" fits the whole-image table only

    Notes
    -----
    Each regime's table has its knots at its own calibration angles
    (:func:`centroid.calibration.stage_knot_indices`), so its ends are knots: the onset of
    truncation is a knot on both sides, and no segment straddles the change from a whole
    to a truncated image (where the centroid's slope breaks, and where the truncation-aware
    estimator changes method). Means are weighted by the number of realizations in them.
    """
    if field not in FIELDS:
        raise ValueError(f"field: {field!r} is not one of {', '.join(FIELDS)}")
    angle = np.asarray(angle_rad, np.float64)
    tables, info = {}, {}
    for r, name in enumerate(REGIMES):
        if r and field == "untruncated":
            break
        mean, count = sums.mean(r), sums.count[:, r]
        rows = np.isfinite(mean)
        if r and rows.sum() < 4:
            continue
        seg = segment_rad
        if r:   # shorter segments where truncated, but at least two of the sweep's steps
            step = float(np.median(np.diff(np.unique(angle[rows]))))
            seg = min(segment_rad, max(TRUNCATED_SEGMENT_FACTOR * segment_rad, 2 * step))
        try:
            tables[name] = fit_calibration(mean[rows], angle[rows], weights=count[rows],
                                           segment_rad=seg, kind=kind)
        except ValueError as exc:
            hint = " (or calibrate whole images only: field untruncated)" if r else ""
            raise ValueError(f"{name} images: {exc}{hint}") from exc
        info[name] = {"angles": int(rows.sum()), "segments": len(tables[name].knots_px) - 1,
                      "segment_arcmin": seg / ARCMIN,
                      "rms_residual_arcsec": tables[name].meta["rms_residual_arcsec"]}
    return StageCalibration(reduction, tables, n_pixels, field,
                            {"segment_arcmin": segment_rad / ARCMIN, "kind": kind,
                             "regimes": info} | (meta or {}))
