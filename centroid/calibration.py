"""Calibration: measured position (pixels) to Sun angle (rad), from a calibration sweep.

The paper's correction is piecewise linear with one segment every 5 arcmin; a smooth
alternative is a least-squares cubic spline. Both are fitted to (position, truth angle)
pairs and applied to positions; both serialise to plain dicts (JSON) without pickle.
The package does no file I/O: the CLI writes the dicts.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from scenes.units import ARCMIN, ARCSEC

FORMAT = "sunstrip.calibration/1"


@dataclass(frozen=True)
class Calibration:
    """A position-to-angle map.

    Attributes
    ----------
    kind : "piecewise_linear" or "spline"
    knots_px : increasing positions (pixels) of the segment ends / spline knots
    values : piecewise linear: the angle (rad) at each knot; spline: B-spline
        coefficients (rad)
    degree : 1 (piecewise linear) or 3 (spline)
    meta : free information (estimator, segment size, fit residuals ...)
    """

    kind: str
    knots_px: np.ndarray
    values: np.ndarray
    degree: int
    meta: dict = field(default_factory=dict)

    def __call__(self, position_px) -> np.ndarray:
        """Angles (rad) for positions (pixels); NaN in, NaN out; linear beyond the ends."""
        x = np.asarray(position_px, dtype=np.float64)
        if self.kind == "piecewise_linear":
            k, v = self.knots_px, self.values
            out = np.interp(x, k, v)
            lo, hi = x < k[0], x > k[-1]
            out = np.where(lo, v[0] + (x - k[0]) * (v[1] - v[0]) / (k[1] - k[0]), out)
            out = np.where(hi, v[-1] + (x - k[-1]) * (v[-1] - v[-2]) / (k[-1] - k[-2]), out)
            return np.where(np.isnan(x), np.nan, out)
        from scipy.interpolate import BSpline

        spline = BSpline(self._full_knots(), self.values, self.degree, extrapolate=True)
        return np.where(np.isnan(x), np.nan, spline(np.nan_to_num(x)))

    def _full_knots(self) -> np.ndarray:
        k = self.knots_px
        return np.concatenate([[k[0]] * self.degree, k, [k[-1]] * self.degree])

    def to_dict(self) -> dict:
        """A JSON-ready dict (``format`` tags the layout)."""
        return {"format": FORMAT, "kind": self.kind, "degree": self.degree,
                "knots_px": self.knots_px.tolist(), "values_rad": self.values.tolist(),
                "meta": self.meta}

    @classmethod
    def from_dict(cls, data: dict) -> Calibration:
        """Inverse of :meth:`to_dict`; ValueError (naming the key) on a malformed dict."""
        if data.get("format") != FORMAT:
            raise ValueError(f"format: expected {FORMAT!r}, got {data.get('format')!r}")
        kind = data.get("kind")
        if kind not in ("piecewise_linear", "spline"):
            raise ValueError(f"kind: {kind!r} is not piecewise_linear or spline")
        try:
            knots = np.asarray(data["knots_px"], dtype=np.float64)
            values = np.asarray(data["values_rad"], dtype=np.float64)
            degree = int(data["degree"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"knots_px/values_rad/degree: {exc}") from exc
        if knots.ndim != 1 or len(knots) < 2 or np.any(np.diff(knots) <= 0):
            raise ValueError("knots_px: need >= 2 strictly increasing positions")
        expected = len(knots) if kind == "piecewise_linear" else len(knots) + degree - 1
        if values.shape != (expected,) or not np.all(np.isfinite(values)):
            raise ValueError(f"values_rad: expected {expected} finite values")
        return cls(kind, knots, values, degree, dict(data.get("meta", {})))


def _design(x: np.ndarray, knots: np.ndarray, degree: int) -> np.ndarray:
    """B-spline design matrix (len(x), n_basis) on clamped knots (x clipped to them)."""
    if degree == 1:  # the hat functions, without loading scipy.interpolate (~1 s)
        return _hat_design(x, knots)
    from scipy.interpolate import BSpline

    full = np.concatenate([[knots[0]] * degree, knots, [knots[-1]] * degree])
    return BSpline.design_matrix(np.clip(x, knots[0], knots[-1]), full, degree).toarray()


def _hat_design(x: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """Degree-1 design matrix: the hat functions on the knots, as scipy's
    ``BSpline.design_matrix`` computes them (the same interval, the same arithmetic: a
    point on an inner knot belongs to the segment it starts, the last knot to the last
    segment)."""
    x = np.clip(np.asarray(x, dtype=np.float64), knots[0], knots[-1])
    i = np.clip(np.searchsorted(knots, x, side="right") - 1, 0, len(knots) - 2)
    w = 1.0 / (knots[i + 1] - knots[i])
    rows = np.arange(len(x))
    a = np.zeros((len(x), len(knots)))
    a[rows, i] = w * (knots[i + 1] - x)
    a[rows, i + 1] = w * (x - knots[i])
    return a


def stage_knot_indices(angle_rad: np.ndarray, segment_rad: float) -> np.ndarray:
    """Which of the increasing calibration angles carry a knot.

    The angles' span is cut into the fewest equal segments no longer than ``segment_rad``
    and each cut is moved to the nearest calibration angle (the dividing head's steps),
    the first and last angles included.

    Raises
    ------
    ValueError
        The sweep's step is coarser than a segment (two cuts fall on one angle), or fewer
        than 2 angles.
    """
    a = np.asarray(angle_rad, dtype=np.float64)
    if len(a) < 2:
        raise ValueError(f"calibration: {len(a)} calibration angle(s), need >= 2")
    if not (np.isfinite(segment_rad) and segment_rad > 0):
        raise ValueError(f"segment: {segment_rad / ARCMIN:g}' must be a finite length > 0")
    n_seg = max(1, int(np.ceil((a[-1] - a[0]) / segment_rad - 1e-9)))
    cuts = np.linspace(a[0], a[-1], n_seg + 1)
    idx = np.searchsorted(a, cuts).clip(1, len(a) - 1)
    idx = np.where(cuts - a[idx - 1] <= a[idx] - cuts, idx - 1, idx)
    if np.any(np.diff(idx) <= 0):
        step = np.max(np.diff(a)) / ARCMIN
        raise ValueError(f"calibration: the sweep's step ({step:.3g}') is coarser than a "
                         f"segment ({(a[-1] - a[0]) / n_seg / ARCMIN:.3g}'): every segment "
                         "needs >= 2 calibration angles; use longer segments or a finer sweep")
    return idx


def fit_calibration(position_px, angle_rad, *, segment_rad: float = 5 * ARCMIN,
                    kind: str = "piecewise_linear", knots_px=None, weights=None,
                    meta: dict | None = None) -> Calibration:
    """Fit a position-to-angle calibration to a calibration sweep.

    Parameters
    ----------
    position_px, angle_rad : arrays
        Measured positions and the stage's truth angles (angles may repeat: several
        realizations per angle); NaN positions are ignored.
    segment_rad : float
        Segment length (rad) of the table, in stage angle: knots sit at calibration angles
        (:func:`stage_knot_indices`), at the mean position measured there.
    kind : "piecewise_linear" (degree 1) or "spline" (least-squares cubic, same knots)
    knots_px : array, optional
        Explicit knots (pixels), overriding ``segment_rad``.
    weights : array, optional
        Weight of each point (e.g. the number of realizations a mean stands for).

    Raises
    ------
    ValueError
        Fewer than 4 positions, a sweep coarser than the segments, or a table that is not
        increasing (positions that do not grow with the angle).

    Notes
    -----
    Weighted least squares over the B-spline basis of the given degree: for degree 1 the
    basis functions are the hat functions, so the fit is the continuous piecewise-linear
    function closest to the data; it reproduces a piecewise-linear truth whose breaks sit
    at the knots exactly.
    """
    x = np.asarray(position_px, dtype=np.float64).ravel()
    y = np.asarray(angle_rad, dtype=np.float64).ravel()
    w = np.ones_like(x) if weights is None else np.asarray(weights, np.float64).ravel()
    ok = np.isfinite(x) & np.isfinite(y) & (w > 0)
    x, y, w = x[ok], y[ok], w[ok]
    if len(x) < 4:
        raise ValueError(f"calibration needs >= 4 valid positions, got {len(x)}")
    degree = {"piecewise_linear": 1, "spline": 3}.get(kind)
    if degree is None:
        raise ValueError(f"kind {kind!r}: piecewise_linear or spline")
    if knots_px is None:
        angles, inverse = np.unique(y, return_inverse=True)
        mean = np.bincount(inverse, w * x) / np.bincount(inverse, w)
        knots = mean[stage_knot_indices(angles, segment_rad)]
        if np.any(np.diff(knots) <= 0):
            raise ValueError("calibration: the mean position does not grow with the stage "
                             "angle between two knots (segments too short for the noise, or "
                             "no image there)")
    else:
        knots = np.asarray(knots_px, dtype=np.float64)
    sw = np.sqrt(w)
    a = _design(x, knots, degree)
    coef, *_ = np.linalg.lstsq(a * sw[:, None], y * sw, rcond=None)
    if degree == 1 and np.any(np.diff(coef) <= 0):
        raise ValueError("calibration: the fitted table is not increasing; the sweep is "
                         "too coarse or too noisy for these segments")
    resid = y - a @ coef
    info = {"n_points": len(x), "segment_arcmin": segment_rad / ARCMIN,
            "rms_residual_arcsec": float(np.sqrt(np.average(resid**2, weights=w)) / ARCSEC),
            "max_residual_arcsec": float(np.abs(resid).max() / ARCSEC)} | (meta or {})
    # degree 1: the hat-function coefficients are the angles at the knots
    return Calibration(kind, knots, coef, degree, info)


@dataclass(frozen=True)
class Calibration2D:
    """A two-axis map: both channels' positions (pixels) to one angle (rad).

    Piecewise bilinear on a tensor grid of knots (the two-dimensional form of the paper's
    piecewise-linear table): angle = sum_jk c_jk h_j(x) h_k(y), h the hat functions.
    """

    knots_x_px: np.ndarray
    knots_y_px: np.ndarray
    values: np.ndarray
    meta: dict = field(default_factory=dict)

    def __call__(self, x_px, y_px) -> np.ndarray:
        x = np.asarray(x_px, dtype=np.float64)
        y = np.asarray(y_px, dtype=np.float64)
        bad = np.isnan(x) | np.isnan(y)
        hx = _design(np.nan_to_num(x).ravel(), self.knots_x_px, 1)
        hy = _design(np.nan_to_num(y).ravel(), self.knots_y_px, 1)
        out = np.einsum("nj,jk,nk->n", hx, self.values, hy).reshape(x.shape)
        return np.where(bad, np.nan, out)

    def to_dict(self) -> dict:
        return {"format": FORMAT, "kind": "bilinear_2d", "knots_x_px": self.knots_x_px.tolist(),
                "knots_y_px": self.knots_y_px.tolist(), "values_rad": self.values.tolist(),
                "meta": self.meta}


def _grid_knots(position: np.ndarray, angle: np.ndarray, segment_rad: float) -> np.ndarray:
    """Knots (pixels) at the mean position of the calibration angles picked by
    :func:`stage_knot_indices` (the angles repeat over the other axis of a grid)."""
    angles, inverse = np.unique(angle, return_inverse=True)
    mean = np.bincount(inverse, position) / np.bincount(inverse)
    knots = mean[stage_knot_indices(angles, segment_rad)]
    if np.any(np.diff(knots) <= 0):
        raise ValueError("calibration: the mean position does not grow with the angle")
    return knots


def fit_calibration_2d(x_px, y_px, angle_rad, cross_angle_rad, *, along: str = "x",
                       segment_rad: float = 5 * ARCMIN, cross_segment_rad: float = 20 * ARCMIN,
                       meta: dict | None = None) -> Calibration2D:
    """Least-squares piecewise-bilinear calibration of one angle over both positions.

    Parameters
    ----------
    x_px, y_px : both channels' measured positions for each calibration point
    angle_rad : the truth angle this map returns (the x channel's for ``along="x"``)
    cross_angle_rad : the other truth angle (it places the other axis's knots)
    along : the channel that measures the angle: its knots are ``segment_rad`` apart in
        its angle; the other channel's (which only carries the coupling)
        ``cross_segment_rad`` apart in the other angle; every knot at the mean position of
        a calibration angle, as in :func:`fit_calibration`
    """
    x = np.asarray(x_px, dtype=np.float64)
    y = np.asarray(y_px, dtype=np.float64)
    a = np.asarray(angle_rad, dtype=np.float64)
    b = np.asarray(cross_angle_rad, dtype=np.float64)
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(a) & np.isfinite(b)
    x, y, a, b = x[ok], y[ok], a[ok], b[ok]
    own, other = (x, y) if along == "x" else (y, x)
    k_own = _grid_knots(own, a, segment_rad)
    k_other = _grid_knots(other, b, cross_segment_rad)
    kx, ky = (k_own, k_other) if along == "x" else (k_other, k_own)
    hx, hy = _design(x, kx, 1), _design(y, ky, 1)
    design = (hx[:, :, None] * hy[:, None, :]).reshape(len(x), -1)
    coef, *_ = np.linalg.lstsq(design, a, rcond=None)
    resid = a - design @ coef
    info = {"n_points": len(x), "along": along,
            "rms_residual_arcsec": float(np.sqrt(np.mean(resid**2)) / ARCSEC)} | (meta or {})
    return Calibration2D(kx, ky, coef.reshape(len(kx), len(ky)), info)
