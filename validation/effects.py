"""Physics effects scored against the preset: the solar distance (a 1 AU calibration at
other distances) and band rendering (against monochrome).

Functions of noise-free rendered strips (W m^-2 nm^-1) and their angles; no Mitsuba here.
Positions in pixels, angles in rad inside, arcsec in the results.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from centroid.estimators import DEFAULT_THRESHOLD_FRACTION, threshold_centroid
from centroid.reduction import Reduction
from scenes.schema import Scene
from validation.experiment import calibrate_sweep, score

if TYPE_CHECKING:
    from validation.cases import MethodError



@dataclass(frozen=True)
class SolarDistance:
    """A calibration made at 1 AU applied at other distances (noise-free strips).

    Attributes
    ----------
    estimator : the reduction's estimator
    label, au : each distance's name and value
    max_central_arcsec : largest error within +-``central_deg``
    max_arcsec : largest error over the whole field (truncated images included)
    """

    estimator: str
    label: tuple[str, ...]
    au: tuple[float, ...]
    central_deg: float
    max_central_arcsec: np.ndarray
    max_arcsec: np.ndarray


def solar_distance(cal_irr: np.ndarray, cal_angle_rad: np.ndarray, others, scene: Scene,
                   reduction: Reduction, *, central_deg: float = 0.8,
                   segment_arcmin: float = 5.0) -> SolarDistance:
    """Calibrate on the 1 AU sweep; score sweeps at other distances with it.

    ``others``: sequence of (label, au, irradiance, angle_rad); ``reduction`` works on
    irradiance (bias 0). The centroid is immune to a symmetric change of the image to
    first order (the disc grows by 1.7 % from 1 AU to perihelion); what moves is the
    S-curve and, above all, the truncated centroid, whose value depends on how much of the
    disc is left. A template fit is told the disc's size (the template stretched by
    1 / au, the distance being known from the ephemeris).
    """
    n = scene.ccd.n_pixels
    cal = calibrate_sweep(reduction, np.asarray(cal_irr)[:, None, :], None, cal_angle_rad, n,
                          segment_arcmin=segment_arcmin)
    labels, aus, central, whole = [], [], [], []
    for label, au, irr, angle in others:
        exp = score(cal, np.asarray(irr)[:, None, :], None, angle, scene, disc_scale=1.0 / au)
        labels.append(label)
        aus.append(float(au))
        central.append(exp.max_error_within(central_deg))
        whole.append(exp.max_error())
    return SolarDistance(reduction.spec.name, tuple(labels), tuple(aus), central_deg,
                         np.asarray(central), np.asarray(whole))


# ------------------------------------------------------------------------------ spectrum

@dataclass(frozen=True)
class BandEffect:
    """A band render against the monochrome one (pixels).

    Attributes
    ----------
    angle_deg, centroid_shift_px : band minus monochrome centroid (10 % threshold) at the
        fixed angles
    thresholds, mono_pp_px, band_pp_px : the S-curve's peak to peak in both renders
    """

    angle_deg: np.ndarray
    centroid_shift_px: np.ndarray
    thresholds: tuple[float, ...]
    mono_pp_px: np.ndarray
    band_pp_px: np.ndarray


def band_effect(mono: np.ndarray, band: np.ndarray, angle_deg: np.ndarray,
                mono_method: MethodError, band_method: MethodError,
                threshold_fraction: float = DEFAULT_THRESHOLD_FRACTION) -> BandEffect:
    """How far band rendering moves the centroid and the S-curve (same angles, same sweep)."""
    c = [threshold_centroid(x, threshold_fraction=threshold_fraction).position_px
         for x in (mono, band)]
    return BandEffect(np.asarray(angle_deg), c[1] - c[0], mono_method.thresholds,
                      mono_method.peak_to_peak_px, band_method.peak_to_peak_px)
