"""The paper's experiment: calibrate on one sweep, test on an independent noisy sweep.

Feng's table: more than 900 positions over the whole field, a piecewise-linear correction
with one segment every 5 arcmin, then the error everywhere in the field below 2", the
random part sigma = 0.4" (3 sigma = 1.2"), so a "30-point subdivision" of the 58" pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from centroid.angles import position_to_angle
from centroid.calibration import ARCMIN, fit_calibration
from centroid.estimators import NO_SUN, SATURATED, TRUNCATED
from centroid.registry import EstimatorSpec, estimate
from scenes.schema import Scene

ARCSEC = ARCMIN / 60


@dataclass(frozen=True)
class Experiment:
    """Errors of the test sweep (arcsec), per strip (frames, realizations).

    Attributes
    ----------
    test_angle_deg : (n,) truth
    uncalibrated_arcsec, calibrated_arcsec : (n, K) errors through the lens model and
        through the calibration; NaN where the Sun is missing or saturated
    truncated : (n, K) the image touches the array's end (kept: the calibration follows
        the truncated centroid, which stays monotonic)
    segment_arcmin, n_calibration : the calibration's segment and its number of angles
    """

    test_angle_deg: np.ndarray
    uncalibrated_arcsec: np.ndarray
    calibrated_arcsec: np.ndarray
    truncated: np.ndarray
    segment_arcmin: float
    n_calibration: int

    def _valid(self, whole_field: bool) -> np.ndarray:
        ok = np.isfinite(self.calibrated_arcsec)
        return ok if whole_field else ok & ~self.truncated

    def max_error(self, calibrated: bool = True, whole_field: bool = True) -> float:
        e = self.calibrated_arcsec if calibrated else self.uncalibrated_arcsec
        return float(np.abs(e[self._valid(whole_field)]).max())

    def max_error_within(self, limit_deg: float) -> float:
        """Largest calibrated error at |angle| <= ``limit_deg`` (arcsec)."""
        inside = (np.abs(self.test_angle_deg) <= limit_deg)[:, None] \
            & np.isfinite(self.calibrated_arcsec)
        return float(np.abs(self.calibrated_arcsec[inside]).max())

    def three_sigma(self, whole_field: bool = True) -> float:
        """3 x the standard deviation of all calibrated errors (systematic and random)."""
        return float(3 * self.calibrated_arcsec[self._valid(whole_field)].std())

    def random_sigma(self, whole_field: bool = False) -> float:
        """Scatter over realizations at fixed angles (the random part), pooled, arcsec.

        The paper's sigma = 0.4" came from hundreds of repeats at fixed points: this is
        that measurement, sum of squared deviations from each angle's mean over
        sum (K_valid - 1).
        """
        ok = self._valid(whole_field)
        counts = ok.sum(axis=1)
        use = counts >= 2
        if not use.any():
            return float("nan")
        e = np.where(ok, self.calibrated_arcsec, 0.0)[use]
        mean = e.sum(axis=1, keepdims=True) / counts[use, None]
        dev = np.where(ok[use], e - mean, 0.0)
        return float(np.sqrt((dev**2).sum() / (counts[use] - 1).sum()))

    def field_deg(self, whole_field: bool) -> tuple[float, float]:
        """Range of test angles with valid estimates."""
        ok = self._valid(whole_field).any(axis=1)
        return float(self.test_angle_deg[ok].min()), float(self.test_angle_deg[ok].max())


def paper_experiment(cal_dn: np.ndarray, cal_flags: np.ndarray, cal_angle_rad: np.ndarray,
                     test_dn: np.ndarray, test_flags: np.ndarray, test_angle_rad: np.ndarray,
                     scene: Scene, *, spec: EstimatorSpec | None = None,
                     segment_arcmin: float = 5.0, keep_truncated: bool = True) -> Experiment:
    """Calibrate on one exposed sweep, apply to another.

    Parameters
    ----------
    cal_dn, test_dn : (n, K, n_pixels) DN frames; cal_flags, test_flags their pixel flags
    cal_angle_rad, test_angle_rad : (n,) truth angles
    spec : the estimator (default: the paper's thresholded centroid, 10 % of the peak)
    keep_truncated : use frames whose image touches the array's end. Right for the
        centroid (it stays monotonic there), wrong for the first edge (it sticks at 0).
    """
    spec = spec or EstimatorSpec()

    def positions(dn, flags):
        est = estimate(spec, np.asarray(dn, np.float64), saturated=flags)
        cut = (est.flag & TRUNCATED) > 0
        bad = ((est.flag & (NO_SUN | SATURATED)) > 0) | (cut & (not keep_truncated))
        return np.where(bad, np.nan, est.position_px), cut

    cal_pos, _ = positions(cal_dn, cal_flags)
    with np.errstate(invalid="ignore"):
        counts = np.isfinite(cal_pos).sum(axis=1)
        mean = np.where(counts > 0, np.nansum(cal_pos, axis=1) / np.maximum(counts, 1), np.nan)
    cal = fit_calibration(mean, cal_angle_rad, segment_rad=segment_arcmin * ARCMIN)
    pos, truncated = positions(test_dn, test_flags)
    truth = np.asarray(test_angle_rad)[:, None]
    lens = position_to_angle(pos, pitch_um=scene.ccd.pitch_um,
                             focal_length_mm=scene.lens.focal_length_mm,
                             n_pixels=scene.ccd.n_pixels)
    return Experiment(np.rad2deg(np.asarray(test_angle_rad)), (lens - truth) / ARCSEC,
                      (cal(pos) - truth) / ARCSEC, truncated, segment_arcmin,
                      int(np.isfinite(mean).sum()))
