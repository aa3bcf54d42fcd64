"""The paper's experiment: calibrate on one sweep, test on an independent noisy sweep.

Feng's table: more than 900 positions over the whole field, a piecewise-linear correction
with one segment every 5 arcmin, then the error everywhere in the field below 2", the
random part sigma = 0.4" (3 sigma = 1.2"), so a "30-point subdivision" of the 58" pixel.

The reduction is :mod:`centroid.reduction`'s, the one ``sunstrip calibrate`` and
``reduce`` use: a fixed threshold from the calibration sweep, knots in stage angle, a
table per regime (whole, truncated low, truncated high).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from centroid.angles import position_to_angle
from centroid.estimators import IMAGE_FRACTION, TRUNCATED, threshold_centroid
from centroid.reduction import (
    Reduction,
    RegimeSums,
    StageCalibration,
    fit_stage_calibration,
    fixed_threshold,
)
from centroid.registry import NEEDS_REFERENCE, EstimatorSpec, Reference
from centroid.template import template_from_strips
from detector.model import noise_floor_e
from scenes.schema import Scene
from scenes.units import ARCMIN, ARCSEC


@dataclass(frozen=True)
class Experiment:
    """Errors of the test sweep (arcsec), per strip (frames, realizations).

    Attributes
    ----------
    test_angle_deg : (n,) truth
    uncalibrated_arcsec, calibrated_arcsec : (n, K) errors through the lens model and
        through the calibration; NaN where the Sun is missing or saturated, or where the
        calibration has no table (a truncated image under ``field = "untruncated"``)
    truncated : (n, K) the image touches the array's end
    segment_arcmin, n_calibration : the calibration's segment and its number of angles
    estimator : the estimator's name
    """

    test_angle_deg: np.ndarray
    uncalibrated_arcsec: np.ndarray
    calibrated_arcsec: np.ndarray
    truncated: np.ndarray
    segment_arcmin: float
    n_calibration: int
    estimator: str = "centroid"

    def _valid(self, whole_field: bool) -> np.ndarray:
        ok = np.isfinite(self.calibrated_arcsec)
        return ok if whole_field else ok & ~self.truncated

    def max_error(self, calibrated: bool = True, whole_field: bool = True) -> float:
        e = self.calibrated_arcsec if calibrated else self.uncalibrated_arcsec
        return float(np.abs(e[self._valid(whole_field)]).max())

    def max_error_spread(self) -> float:
        """How far the calibrated max error (whole field) moves with the noise: half the
        range of the maxima of the K realizations taken one at a time, each a pass of the
        sensor over the field (arcsec; NaN with fewer than two realizations that give an
        angle).

        Notes
        -----
        With m_k = max_j |e_jk| over the valid angles j of realization k, the spread is
        (max_k m_k - min_k m_k) / 2. The max over all strips (:meth:`max_error`) is max_k
        m_k: an extreme value, so one design can look better than another by luck; two
        realizations (a trade's default) give a crude spread, more give a better one.
        """
        e = np.where(self._valid(True), np.abs(self.calibrated_arcsec), -np.inf)
        per = e.max(axis=0)
        per = per[np.isfinite(per)]
        return float((per.max() - per.min()) / 2) if per.size >= 2 else math.nan

    def max_error_within(self, limit_deg: float) -> float:
        """Largest calibrated error at |angle| <= ``limit_deg`` (arcsec)."""
        inside = (np.abs(self.test_angle_deg) <= limit_deg)[:, None] \
            & np.isfinite(self.calibrated_arcsec)
        return float(np.abs(self.calibrated_arcsec[inside]).max())

    def error_percentile(self, q: float = 99.0, whole_field: bool = True) -> float:
        """The ``q``-th percentile of the calibrated |error| over the valid strips (arcsec).

        Parameters
        ----------
        q : percentile, 0 to 100 (100 is :meth:`max_error`)
        whole_field : every strip (True) or whole images only

        Returns
        -------
        float
            NaN when no strip is valid.

        Notes
        -----
        With e_j the calibrated errors of the N valid strips (every angle, every
        realization), this is the empirical quantile Q(q / 100) of |e_j|, numpy's
        linear interpolation between order statistics, so
        ``error_percentile(q) <= max_error()`` for every q. A maximum over N ~ 900 x K
        noisy strips is an extreme order statistic, the one most moved by the noise draw;
        the 99th percentile (about the N/100-th largest) is far steadier.
        """
        e = np.abs(self.calibrated_arcsec[self._valid(whole_field)])
        return float(np.percentile(e, q)) if e.size else float("nan")

    def rms_error(self, whole_field: bool = True) -> float:
        """Root mean square of the calibrated errors of all valid strips (arcsec).

        Notes
        -----
        sqrt(sum_j e_j^2 / N) over the N valid strips: the systematic part and the random
        part together (:meth:`systematic_rms` is the systematic part alone). NaN when no
        strip is valid.
        """
        e = self.calibrated_arcsec[self._valid(whole_field)]
        return float(np.sqrt(np.mean(e**2))) if e.size else float("nan")

    def systematic_rms(self, whole_field: bool = True) -> float:
        """Root mean square over angles of each angle's mean calibrated error (arcsec).

        The calibration's residual systematic error: what a 5' table leaves of the S-curve,
        the pixels' fixed pattern and the lens, with the temporal noise averaged over the
        realizations.

        Notes
        -----
        With m_a the mean of the n_a valid calibrated errors at angle a (the angles with
        n_a >= 1),

            systematic^2 = sum_a n_a m_a^2 / sum_a n_a,

        the rms over angles, each weighted by its valid strips (the plain rms over angles
        when every angle has all K realizations). Since
        sum_j e_j^2 = sum_a n_a m_a^2 + sum_a sum_k (e_ak - m_a)^2, it is never above
        :meth:`rms_error`. The mean of K realizations still holds sigma^2 / K of the
        random part: with all K at every angle, the expectation of systematic^2 is the
        true systematic mean square plus sigma^2 / K, sigma the random scatter
        (:meth:`random_sigma`).
        """
        ok = self._valid(whole_field)
        counts = ok.sum(axis=1)
        use = counts >= 1
        if not use.any():
            return float("nan")
        mean = np.where(ok, self.calibrated_arcsec, 0.0)[use].sum(axis=1) / counts[use]
        return float(np.sqrt((counts[use] * mean**2).sum() / counts[use].sum()))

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

    def worst_angle_deg(self, whole_field: bool = True) -> float:
        """The test angle of the largest calibrated error."""
        e = np.where(self._valid(whole_field), np.abs(self.calibrated_arcsec), -1.0)
        return float(self.test_angle_deg[np.unravel_index(np.argmax(e), e.shape)[0]])


def reference_from_frames(frames: np.ndarray) -> Reference:
    """Template and reference strip from noise-free frames, each registered at its own
    centroid above :data:`centroid.estimators.IMAGE_FRACTION` of its peak (the image's
    body: a diffracted image's wings cover the whole array).

    Frames whose image touches an end of the array are left out.

    Raises
    ------
    ValueError
        Fewer than 2 untruncated frames.
    """
    frames = np.asarray(frames, dtype=np.float64)
    est = threshold_centroid(frames, threshold_fraction=IMAGE_FRACTION)
    ok = est.flag == 0
    if ok.sum() < 2:
        raise ValueError("fewer than 2 untruncated frames to build a reference")
    centre = est.position_px[ok]
    mid = int(np.argmin(np.abs(centre - (frames.shape[1] - 1) / 2)))
    return Reference(template_from_strips(frames[ok], centre), frames[ok][mid], float(centre[mid]))


def noise_weighted(spec: EstimatorSpec, scene: Scene) -> EstimatorSpec:
    """``spec`` with the scene's noise model (template fits weight by it).

    The physical model's variance is mu / g + (floor / g)^2 DN^2; the paper's white noise
    weighs every pixel alike, so it leaves ``spec`` unweighted.
    """
    det = scene.detector
    if spec.name not in ("template", "truncation_aware") or det.noise_model != "physical":
        return spec
    return dataclasses.replace(spec, gain_e_per_dn=det.gain_e_per_dn,
                               noise_floor_dn=noise_floor_e(det) / det.gain_e_per_dn)


def peaks_above(strips: np.ndarray, bias_dn: float) -> np.ndarray:
    """Each strip's peak above the bias (the input of a fixed threshold)."""
    return np.asarray(strips, np.float32).max(axis=-1) - np.float32(bias_dn)


def build_reduction(spec: EstimatorSpec, peaks_dn: np.ndarray, scene: Scene, *,
                    bias_dn: float, reference: Reference | None = None,
                    weighted: bool = True) -> Reduction:
    """The reduction a calibration sweep defines: its threshold fixed, its noise model.

    ``peaks_dn`` are the calibration strips' peaks above the bias: a threshold given as a
    fraction becomes the fixed v_g = fraction x their median
    (:func:`centroid.reduction.fixed_threshold`), as the paper's eq. 2 has it.
    ``weighted`` gives the template fits the scene's noise model (DN strips; not for
    irradiance).
    """
    spec = noise_weighted(spec, scene) if weighted else spec
    if spec.threshold is None:
        v_g = fixed_threshold(peaks_dn, spec.threshold_fraction)
        spec = dataclasses.replace(spec, threshold=v_g)
    if spec.name in NEEDS_REFERENCE and reference is None:
        raise ValueError(f"estimator {spec.name!r} needs a noise-free reference")
    return Reduction(spec, bias_dn, reference if spec.name in NEEDS_REFERENCE else None)


def calibrate_sweep(reduction: Reduction, cal_dn, cal_flags, cal_angle_rad, n_pixels: int, *,
                    segment_arcmin: float = 5.0, kind: str = "piecewise_linear",
                    field: str = "whole", meta: dict | None = None) -> StageCalibration:
    """Positions of a calibration sweep (n, K, n_pixels) and their tables."""
    est = reduction.positions(cal_dn, cal_flags)
    sums = RegimeSums(len(cal_angle_rad))
    sums.add(0, est, n_pixels)
    return fit_stage_calibration(sums, cal_angle_rad, reduction, n_pixels,
                                 segment_rad=segment_arcmin * ARCMIN, kind=kind, field=field,
                                 meta=meta)


def score(cal: StageCalibration, test_dn, test_flags, test_angle_rad, scene: Scene, *,
          disc_scale: float = 1.0) -> Experiment:
    """Apply a calibration to a test sweep (n, K, n_pixels): the errors against the truth.

    ``disc_scale`` stretches the template to the test's solar disc (R_test / R_cal).
    """
    reduction = cal.reduction.for_disc(disc_scale)
    est = reduction.positions(test_dn, test_flags)
    truth = np.asarray(test_angle_rad)[:, None]
    lens = position_to_angle(est.position_px, pitch_um=scene.ccd.pitch_um,
                             focal_length_mm=scene.lens.focal_length_mm,
                             n_pixels=scene.ccd.n_pixels)
    return Experiment(np.rad2deg(np.asarray(test_angle_rad)), (lens - truth) / ARCSEC,
                      (cal(est) - truth) / ARCSEC, (est.flag & TRUNCATED) > 0,
                      cal.meta["segment_arcmin"], int(cal.meta["regimes"]["whole"]["angles"]),
                      reduction.spec.name)


def calibrate_on(cal_dn, cal_flags, cal_angle_rad, scene: Scene, *,
                 spec: EstimatorSpec | None = None, reference: Reference | None = None,
                 segment_arcmin: float = 5.0, field: str = "whole") -> StageCalibration:
    """The calibration an exposed sweep of ``scene`` defines: its fixed threshold (from
    its peaks), its noise model and template, its tables (the paper's estimator by
    default)."""
    bias = scene.detector.bias_dn
    red = build_reduction(spec or EstimatorSpec(), peaks_above(cal_dn, bias), scene,
                          bias_dn=bias, reference=reference)
    return calibrate_sweep(red, cal_dn, cal_flags, cal_angle_rad, scene.ccd.n_pixels,
                           segment_arcmin=segment_arcmin, field=field)


def paper_experiment(cal_dn: np.ndarray, cal_flags: np.ndarray, cal_angle_rad: np.ndarray,
                     test_dn: np.ndarray, test_flags: np.ndarray, test_angle_rad: np.ndarray,
                     scene: Scene, *, spec: EstimatorSpec | None = None,
                     reference: Reference | None = None, segment_arcmin: float = 5.0,
                     field: str = "whole") -> Experiment:
    """Calibrate on one exposed sweep, apply to another.

    Parameters
    ----------
    cal_dn, test_dn : (n, K, n_pixels) DN frames; cal_flags, test_flags their pixel flags
    cal_angle_rad, test_angle_rad : (n,) truth angles
    spec : the estimator (default: the paper's thresholded centroid, 10 % of the peak)
    reference : the noise-free template the template fits need
    field : "whole" calibrates and scores every strip; "untruncated" whole images only
    """
    cal = calibrate_on(cal_dn, cal_flags, cal_angle_rad, scene, spec=spec,
                       reference=reference, segment_arcmin=segment_arcmin, field=field)
    return score(cal, test_dn, test_flags, test_angle_rad, scene)
