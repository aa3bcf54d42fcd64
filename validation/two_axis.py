"""Two-axis heads: cross-axis coupling, before and after a two-dimensional calibration.

Pure numpy on rendered (or exposed) strips of both channels over a 2-D stage grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from centroid.calibration import fit_calibration, fit_calibration_2d
from centroid.estimators import DEFAULT_THRESHOLD_FRACTION, threshold_centroid
from scenes.units import ARCMIN, ARCSEC


@dataclass(frozen=True)
class Coupling:
    """Cross-axis coupling of both channels on a (cross, stage) grid, arcsec.

    Attributes
    ----------
    stage_deg, cross_deg : the grid's axes (the x channel measures the stage angle, the
        y channel the cross angle)
    shift_x, shift_y : how far each channel's reading moves with the *other* angle,
        against its reading at the other angle's zero (pixels converted to arcsec)
    error_1d_x, error_1d_y : each angle's error after a one-axis calibration fitted on
        the row at the other angle's zero
    error_2d_x, error_2d_y : the same after the 2-D (piecewise-bilinear) calibration
    Both are fitted on half the grid (a checkerboard) and scored on the other half (NaN on
    the fitting half), so they compare out of sample.
    """

    stage_deg: np.ndarray
    cross_deg: np.ndarray
    shift_x: np.ndarray
    shift_y: np.ndarray
    error_1d_x: np.ndarray
    error_1d_y: np.ndarray
    error_2d_x: np.ndarray
    error_2d_y: np.ndarray

    def worst(self, name: str, within_deg: float | None = None) -> float:
        """Largest |value| of a field; optionally only where the measured angle is within
        +-``within_deg`` (the x channel's stage angle, the y channel's cross angle)."""
        a = getattr(self, name)
        if within_deg is not None:
            if name.endswith("_x"):
                a = a[:, np.abs(self.stage_deg) <= within_deg]
            else:
                a = a[np.abs(self.cross_deg) <= within_deg, :]
        return float(np.nanmax(np.abs(a)))

MIN_GRID = 9
"""The smallest side of a grid the coupling study calibrates on (a checkerboard half of
its zero row and column)."""


def coupling_study(frames: np.ndarray, stage_rad: np.ndarray, cross_rad: np.ndarray, *,
                   count: int, cross_count: int, pixel_angle_arcsec: float,
                   threshold_fraction: float = DEFAULT_THRESHOLD_FRACTION) -> Coupling:
    """Coupling of a two-axis render: frames (n, 2, n_pixels), cross angle outer.

    Parameters
    ----------
    frames : noise-free strips of channels x and y
    stage_rad, cross_rad : (n,) the grid, ``cross_count`` blocks of ``count`` stage angles
    """
    if frames.ndim != 3 or frames.shape[1] != 2:
        raise ValueError("coupling_study needs the frames of a two-axis render (n, 2, n_px)")
    if cross_count < MIN_GRID or count < MIN_GRID:
        raise ValueError("coupling_study needs at least a 9 x 9 grid (a checkerboard half "
                         "of the zero row and column must calibrate)")
    shape = (cross_count, count)
    pos = threshold_centroid(frames, threshold_fraction=threshold_fraction).position_px
    x, y = pos[:, 0].reshape(shape), pos[:, 1].reshape(shape)
    a, b = stage_rad.reshape(shape), cross_rad.reshape(shape)
    j0 = int(np.argmin(np.abs(b[:, 0])))      # the cross angle nearest zero
    i0 = int(np.argmin(np.abs(a[0])))         # the stage angle nearest zero
    shift_x = (x - x[j0][None, :]) * pixel_angle_arcsec
    shift_y = (y - y[:, i0][:, None]) * pixel_angle_arcsec
    # both calibrations are fitted on a checkerboard half of the grid (the 1-D one on the
    # row at the other angle's zero) and scored on the other half: out of sample alike
    fit = (np.add.outer(np.arange(shape[0]) - j0, np.arange(shape[1]) - i0) % 2) == 0
    # on a grid coarser than the 5' segments, the 1-D table's knots are its own points
    xs, ys = x[j0][fit[j0]], y[:, i0][fit[:, i0]]
    cal_x = fit_calibration(xs, a[j0][fit[j0]], knots_px=np.unique(xs))
    cal_y = fit_calibration(ys, b[:, i0][fit[:, i0]], knots_px=np.unique(ys))
    e1x = np.where(fit, np.nan, (cal_x(x) - a) / ARCSEC)
    e1y = np.where(fit, np.nan, (cal_y(y) - b) / ARCSEC)
    # knots on the grid's own angles, each axis with its own step: no segment shorter than
    # the step; the coupling's knots three steps apart or more (at exactly two, with a
    # knot on every row of the other axis, an alternating mode of the coefficients has no
    # data in a checkerboard half: the fit is singular)
    stage_step = np.ptp(a[0]) / (count - 1)
    cross_step = np.ptp(b[:, 0]) / (cross_count - 1)
    c2x = fit_calibration_2d(x[fit], y[fit], a[fit], b[fit], along="x",
                             segment_rad=max(5 * ARCMIN, stage_step),
                             cross_segment_rad=max(20 * ARCMIN, 3 * cross_step))
    c2y = fit_calibration_2d(x[fit], y[fit], b[fit], a[fit], along="y",
                             segment_rad=max(5 * ARCMIN, cross_step),
                             cross_segment_rad=max(20 * ARCMIN, 3 * stage_step))
    e2x = np.where(fit, np.nan, (c2x(x, y) - a) / ARCSEC)
    e2y = np.where(fit, np.nan, (c2y(x, y) - b) / ARCSEC)
    return Coupling(np.rad2deg(a[0]), np.rad2deg(b[:, 0]), shift_x, shift_y, e1x, e1y, e2x,
                    e2y)
