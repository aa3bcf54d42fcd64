"""The validation cases: random, method and fixed error, symmetric invariance, asymmetry
(the solar distance and band rendering: :mod:`validation.effects`).

Each case is a function of arrays (noise-free rendered strips in W m^-2 nm^-1, their
stage angles) and the scene, returning a small frozen result. No Mitsuba here: the
caller renders. Positions in pixels, angles in rad inside, arcsec in the results.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from centroid.angles import position_to_angle
from centroid.calibration import fit_calibration
from centroid.estimators import (
    DEFAULT_THRESHOLD_FRACTION,
    IMAGE_FRACTION,
    TRUNCATED,
    edge_position,
    threshold_centroid,
)
from centroid.reduction import Reduction, fixed_threshold
from detector.model import QUANTISATION_VAR_DN2, conversion, noise_floor_e, signal_dn
from detector.noise import expose_frames
from scenes.load import replace
from scenes.schema import Scene
from scenes.units import ARCMIN, ARCSEC
from validation.budget import (
    a6_sigma_px,
    centroid_sigma_px,
    crlb_sigma_px,
    eq4_sigma_px,
    profile_stats,
)
from validation.profile import ideal_lens_strip


def _noise_free_dn(irradiance: np.ndarray, scene: Scene) -> tuple[np.ndarray, object]:
    conv = conversion(scene.operating_detector, scene.ccd, scene.sun.wavelength_nm)
    return signal_dn(irradiance, conv).astype(np.float64) + scene.detector.bias_dn, conv


# ---------------------------------------------------------------------------- random error

def physical_sigma_dn(signal_dn_: np.ndarray, scene: Scene) -> np.ndarray:
    """Per-pixel noise sigma (DN) of the physical model for a noise-free signal above bias:
    shot (signal / g), read and quantisation."""
    g = scene.detector.gain_e_per_dn
    return np.sqrt(np.maximum(signal_dn_, 0.0) / g + (noise_floor_e(scene.detector) / g) ** 2)


@dataclass(frozen=True)
class RandomErrorPoint:
    """One angle and noise level: measured scatter against the analytic budget (pixels).

    ``model`` is ``paper`` (white noise, sigma = delta x peak) or ``physical`` (the
    scene's shot + read noise). ``efficiency`` = (bound / measured sigma)^2.
    """

    model: str
    delta: float
    angle_deg: float
    realizations: int
    n: int
    area: float
    sigma_px: float
    sigma_error_px: float
    a6_px: float
    eq4_px: float
    exact_px: float
    crlb_px: float
    efficiency: float


def random_error(irradiance: np.ndarray, derivative: np.ndarray, angles_deg: np.ndarray,
                 scene: Scene, *, deltas=(1 / 100, 1 / 2500), realizations: int = 500,
                 threshold_fraction: float = DEFAULT_THRESHOLD_FRACTION, noise_seed: int = 100,
                 include_physical: bool = True) -> tuple[RandomErrorPoint, ...]:
    """Scatter of the thresholded centroid over noisy realizations at fixed angles.

    Parameters
    ----------
    irradiance, derivative : (m, n_pixels)
        Noise-free strips at the fixed angles and their derivative with the image
        position (irradiance per pixel of shift).
    deltas : the paper-noise levels (relative sigma of the peak output)

    Notes
    -----
    The threshold is fixed per angle at bias + ``threshold_fraction`` x the noise-free
    peak signal, as eq. 2 assumes. Per pixel the analytic noise is
    sigma_i^2 = sigma^2 + 1/12 DN^2 (the ADC's quantisation); A6 and eq. 4 take the equal
    sigma, eq. 4 with delta = sigma / A_m as in the appendix's derivation.
    """
    points = []
    models = [("paper", d) for d in deltas] + ([("physical", None)] if include_physical else [])
    for model, delta in models:
        sc = scene if model == "physical" else replace(scene, {
            "detector.noise_model": "paper", "detector.paper_delta": delta,
            "detector.paper_delta_reading": "sigma"})
        mu, conv = _noise_free_dn(irradiance, sc)
        signal = mu - sc.detector.bias_dn
        dn, _ = expose_frames(irradiance.astype(np.float32), conv, noise_seed=noise_seed,
                              realizations=realizations)
        for k, angle in enumerate(angles_deg):
            threshold = sc.detector.bias_dn + threshold_fraction * signal[k].max()
            pos = threshold_centroid(dn[k].astype(np.float64), threshold=threshold).position_px
            stats = profile_stats(mu[k], threshold)
            if model == "paper":
                white = delta * signal[k].max()
                sigma_i = np.full(mu.shape[1], np.sqrt(white**2 + QUANTISATION_VAR_DN2))
            else:
                sigma_i = physical_sigma_dn(signal[k], sc)
            s_eq = float(np.sqrt(np.mean(sigma_i[mu[k] > threshold] ** 2)))
            d_dn = derivative[k] * conv.response_dn
            crlb = crlb_sigma_px(d_dn, sigma_i)
            sigma = float(np.nanstd(pos, ddof=1))
            points.append(RandomErrorPoint(
                model=model, delta=float(s_eq / stats.peak), angle_deg=float(angle),
                realizations=realizations, n=stats.n, area=stats.area, sigma_px=sigma,
                sigma_error_px=sigma / np.sqrt(2 * (realizations - 1)),
                a6_px=a6_sigma_px(stats.n, stats.area, stats.peak, s_eq),
                eq4_px=eq4_sigma_px(stats.n, stats.area, s_eq / stats.peak),
                exact_px=centroid_sigma_px(mu[k], threshold, sigma_i), crlb_px=crlb,
                efficiency=(crlb / sigma) ** 2))
    return tuple(points)


@dataclass(frozen=True)
class EstimatorPoint:
    """One estimator at one angle under the scene's own noise: scatter against the bound.

    ``efficiency`` = (bound / sigma)^2; positions in pixels.
    """

    name: str
    angle_deg: float
    realizations: int
    sigma_px: float
    sigma_error_px: float
    crlb_px: float
    efficiency: float


def estimator_efficiency(irradiance: np.ndarray, derivative: np.ndarray,
                         angles_deg: np.ndarray, scene: Scene,
                         reductions: dict[str, Reduction], *, realizations: int = 500,
                         noise_seed: int = 100) -> tuple[EstimatorPoint, ...]:
    """Scatter of each reduction's positions over noisy realizations at fixed angles.

    Parameters
    ----------
    irradiance, derivative : (m, n_pixels) noise-free strips at the fixed angles and
        their derivative with the image position (irradiance per pixel of shift)
    reductions : name -> the reduction (estimator, fixed threshold, template)

    Notes
    -----
    Every reduction sees the same DN (one exposure of the scene's detector). The bound is
    Cramer-Rao for the physical model's per-pixel sigma_i (shot, read, quantisation)
    and the rendered derivative: var >= 1 / sum_i (d mu_i / dx)^2 / sigma_i^2.
    """
    mu, conv = _noise_free_dn(irradiance, scene)
    signal = mu - scene.detector.bias_dn
    dn, flags = expose_frames(irradiance.astype(np.float32), conv, noise_seed=noise_seed,
                              realizations=realizations)
    points = []
    for k, angle in enumerate(angles_deg):
        crlb = crlb_sigma_px(derivative[k] * conv.response_dn, physical_sigma_dn(signal[k], scene))
        for name, red in reductions.items():
            pos = red.positions(dn[k], flags[k]).position_px
            sigma = float(np.nanstd(pos, ddof=1))
            points.append(EstimatorPoint(name, float(angle), realizations, sigma,
                                         sigma / np.sqrt(2 * (realizations - 1)), crlb,
                                         (crlb / sigma) ** 2))
    return tuple(points)


# ---------------------------------------------------------------------------- method error

@dataclass(frozen=True)
class MethodError:
    """The S-curve: thresholded centroid minus the true position over one pixel.

    Attributes
    ----------
    thresholds : fractions of the peak
    position_px : (m,) true positions (the zero-threshold centroid's straight line)
    error_px : (len(thresholds), m)
    peak_to_peak_px : (len(thresholds),)
    """

    thresholds: tuple[float, ...]
    position_px: np.ndarray
    error_px: np.ndarray
    peak_to_peak_px: np.ndarray


def method_error(irradiance: np.ndarray, stage_angle_rad: np.ndarray,
                 thresholds=(0.0, 0.05, 0.1, 0.2, 0.5),
                 reference_peak: float | None = None) -> MethodError:
    """S-curve of a noise-free sweep over (at least) one pixel.

    Parameters
    ----------
    thresholds : fractions of ``reference_peak`` (a fixed v_g, as the experiment has it)
        or, without it, of each strip's own peak

    Notes
    -----
    The truth is the straight line x = a + b tan(theta) fitted to the zero-threshold
    centroid (whose sampling error is far smaller; a diffracted image's wings bias it as
    the array cuts them, but smoothly with the angle: the line takes that in over the
    pixel or so of motion an S-curve sweep covers), so that the curves show the
    threshold's periodic error and not the lens's scale.
    """
    t = np.tan(np.asarray(stage_angle_rad, dtype=np.float64))
    ref = threshold_centroid(irradiance, threshold=0.0).position_px
    b, a = np.polyfit(t, ref, 1)
    truth = a + b * t

    def at(f):
        if f == 0:
            return ref
        if reference_peak is None:
            return threshold_centroid(irradiance, threshold_fraction=f).position_px
        return threshold_centroid(irradiance, threshold=f * reference_peak).position_px

    errors = np.stack([at(f) - truth for f in thresholds])
    return MethodError(tuple(thresholds), truth, errors, np.ptp(errors, axis=1))


# ----------------------------------------------------------------------------- fixed error

@dataclass(frozen=True)
class FixedError:
    """Error over a noise-free sweep (arcsec) against the PRNU, before / after calibration."""

    prnu_sigma: tuple[float, ...]
    before_max_arcsec: np.ndarray
    before_rms_arcsec: np.ndarray
    after_max_arcsec: np.ndarray
    after_rms_arcsec: np.ndarray


def fixed_error(irradiance: np.ndarray, stage_angle_rad: np.ndarray, scene: Scene, *,
                prnu=(0.0, 0.01, 0.02, 0.035, 0.05, 0.1),
                threshold_fraction: float = DEFAULT_THRESHOLD_FRACTION,
                segment_arcmin: float = 5.0) -> FixedError:
    """PRNU's fixed error: noise-free DN frames of one sensor instance per PRNU level.

    ``prnu`` are rms values of the map (``prnu_reading = "sigma"``). The threshold is
    fixed at ``threshold_fraction`` of the sweep's median peak, as in the experiment.
    Before: positions through the lens model; after: the piecewise-linear calibration
    fitted on the even frames and scored on the odd ones (out of sample). Frames whose
    image is truncated are left out.
    """
    rows = []
    for level in prnu:
        sc = replace(scene, {"detector.prnu_fraction": level, "detector.prnu_reading": "sigma"})
        mu, _ = _noise_free_dn(irradiance, sc)
        signal = mu - sc.detector.bias_dn
        est = threshold_centroid(signal, threshold=fixed_threshold(signal.max(axis=-1),
                                                                    threshold_fraction))
        ok = est.flag == 0
        pos, truth = est.position_px[ok], np.asarray(stage_angle_rad)[ok]
        before = position_to_angle(pos, pitch_um=sc.ccd.pitch_um,
                                   focal_length_mm=sc.lens.focal_length_mm,
                                   n_pixels=sc.ccd.n_pixels) - truth
        cal = fit_calibration(pos[::2], truth[::2], segment_rad=segment_arcmin * ARCMIN)
        after = cal(pos[1::2]) - truth[1::2]
        rows.append([np.abs(before).max(), np.sqrt(np.mean(before**2)),
                     np.abs(after).max(), np.sqrt(np.mean(after**2))])
    r = np.asarray(rows) / ARCSEC
    return FixedError(tuple(prnu), r[:, 0], r[:, 1], r[:, 2], r[:, 3])


# ---------------------------------------------------------------------- symmetric invariance

@dataclass(frozen=True)
class Invariance:
    """How far the centroid and the edge move under symmetric changes (pixels).

    Each entry: (factor values, centroid shift, edge shift) against the nominal.
    """

    intensity: tuple[np.ndarray, np.ndarray, np.ndarray]
    gain: tuple[np.ndarray, np.ndarray, np.ndarray]
    threshold: tuple[np.ndarray, np.ndarray, np.ndarray]
    relative_threshold_intensity_shift_px: float


def invariance(irradiance: np.ndarray, scene: Scene, *,
               scales=(0.25, 0.5, 1.0, 2.0, 4.0), gains=(2.5, 5.0, 10.0),
               thresholds=(0.05, 0.1, 0.2, 0.3, 0.5),
               threshold_fraction: float = DEFAULT_THRESHOLD_FRACTION
               ) -> Invariance:
    """Noise-free DN of one strip: intensity x0.25 .. x4, gain, threshold.

    The threshold is fixed in DN at its nominal value (bias + fraction x nominal peak
    signal) for the intensity and gain series, as a fixed-threshold firmware has it.
    """
    mu, _ = _noise_free_dn(irradiance[None], scene)
    bias = scene.detector.bias_dn
    signal = mu[0] - bias
    v_g = bias + threshold_fraction * signal.max()

    def measure(strips, th):
        c = threshold_centroid(strips, threshold=th).position_px
        e = edge_position(strips, threshold=th).position_px
        return c, e

    c0, e0 = measure(mu, v_g)

    def series(strips, ths):
        c, e = zip(*(measure(s[None], t) for s, t in zip(strips, ths, strict=True)),
                   strict=True)
        return np.concatenate(c) - c0[0], np.concatenate(e) - e0[0]

    scaled = [bias + s * signal for s in scales]
    ci, ei = series(scaled, [v_g] * len(scales))
    nominal_gain = scene.detector.gain_e_per_dn
    gained = [bias + signal * nominal_gain / g for g in gains]
    cg, eg = series(gained, [v_g] * len(gains))
    cth, eth = series([mu[0]] * len(thresholds), [bias + f * signal.max() for f in thresholds])
    rel = [threshold_centroid((s - bias)[None], threshold_fraction=threshold_fraction)
           .position_px[0] for s in scaled]
    return Invariance((np.asarray(scales), ci, ei), (np.asarray(gains), cg, eg),
                      (np.asarray(thresholds), cth, eth), float(np.ptp(rel)))


# ------------------------------------------------------------------------------- asymmetry

@dataclass(frozen=True)
class Asymmetry:
    """Centroid shifts caused by asymmetric light (pixels) and the lens's own asymmetry.

    Attributes
    ----------
    truncation : (angle_deg, error_px) near the field's ends, against the central-field line
    gradient : (slope as a fraction of the peak per 150 px, shift_px)
    sunspot : (area fraction of the disc, shift_px), spot at half the radius, fully dark
    lens : (angle_deg, centroid at 0 % minus at 50 % threshold, px), averaged over one
        pixel of image motion to remove the thresholds' S-curves
    """

    truncation: tuple[np.ndarray, np.ndarray]
    gradient: tuple[np.ndarray, np.ndarray]
    sunspot: tuple[np.ndarray, np.ndarray]
    lens: tuple[np.ndarray, np.ndarray]


def asymmetry(sweep: np.ndarray, sweep_angle_rad: np.ndarray, strip: np.ndarray,
              scene: Scene, *, central_radiance: float, transmittance: float,
              gradients=(0.001, 0.005, 0.01, 0.02, 0.05),
              spot_fractions=(0.001, 0.003, 0.01),
              threshold_fraction: float = DEFAULT_THRESHOLD_FRACTION
              ) -> Asymmetry:
    """The cases that break the centroid's symmetry.

    Parameters
    ----------
    sweep, sweep_angle_rad : a noise-free sweep over the whole field
    strip : one noise-free strip (irradiance) with the image well inside the array
    central_radiance, transmittance : the Sun's disc-centre radiance and the lens's
        transmittance, to draw the sunspot with the closed-form projection
    """
    # truncation: the error against the straight line through the central field
    est = threshold_centroid(sweep, threshold_fraction=threshold_fraction)
    t = np.tan(sweep_angle_rad)
    central = est.flag == 0
    b, a = np.polyfit(t[central], est.position_px[central], 1)
    edge = ((est.flag & TRUNCATED) > 0) & np.isfinite(est.position_px)
    truncation = (np.rad2deg(sweep_angle_rad[edge]), est.position_px[edge] - (a + b * t[edge]))

    base = threshold_centroid(strip[None], threshold_fraction=threshold_fraction).position_px[0]
    n = strip.size
    ramp = (np.arange(n) - (n - 1) / 2) / n
    grads = np.asarray(gradients)
    shifted = [threshold_centroid((strip + g * strip.max() * (ramp + 0.5))[None],
                                  threshold_fraction=threshold_fraction).position_px[0]
               for g in grads]

    # a fully dark spot of radius r = R sqrt(f), centred half a radius off the disc centre
    semidiameter = np.deg2rad(scene.sun.semidiameter_arcsec / 3600)
    coeffs = scene.sun.limb_coefficients
    mu_spot = np.sqrt(1 - 0.25)
    intensity = sum(c * mu_spot**k for k, c in enumerate(coeffs))
    f_mm = scene.lens.focal_length_mm
    spots = []
    for frac in spot_fractions:
        dip = ideal_lens_strip(
            n_pixels=n, pitch_mm=scene.ccd.pitch_um * 1e-3, focal_length_mm=f_mm,
            aperture_mm=scene.lens.aperture_mm, transmittance=transmittance,
            central_radiance=central_radiance * intensity,
            semidiameter_rad=semidiameter * np.sqrt(frac), coeffs=(1.0,),
            image_centre_mm=(base - (n - 1) / 2) * scene.ccd.pitch_um * 1e-3
            + 0.5 * semidiameter * f_mm)
        spots.append(threshold_centroid((strip - dip)[None],
                                        threshold_fraction=threshold_fraction).position_px[0])

    # lens asymmetry: a symmetric image has the same centroid at every threshold; the
    # difference also carries the thresholds' one-pixel S-curves, so it is averaged over
    # one pixel of image motion (the image's body: a diffracted image's wings, cut by
    # the array's ends, would move the whole-array centroid by where the image sits)
    zero = threshold_centroid(sweep, threshold_fraction=IMAGE_FRACTION).position_px
    half = threshold_centroid(sweep, threshold_fraction=0.5).position_px
    step_px = abs(b) * np.median(np.abs(np.diff(t)))
    diff = (zero - half)[central]
    window = min(max(1, round(1.0 / step_px)), len(diff)) if step_px > 0 else 1
    smooth = np.convolve(diff, np.ones(window) / window, mode="valid")
    angles_c = np.rad2deg(sweep_angle_rad[central])
    lens = (np.convolve(angles_c, np.ones(window) / window, mode="valid"), smooth)
    return Asymmetry(truncation, (grads, np.asarray(shifted) - base),
                     (np.asarray(spot_fractions), np.asarray(spots) - base), lens)
