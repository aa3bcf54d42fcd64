"""One trade-study point: the figures of ``summary.json`` for one scene and estimator.

The strips come from a function passed in (the Mitsuba render from the ``sunstrip``
layer, or :func:`analytic_strips`, the closed-form projection of the limb-darkened disc
behind an ideal lens), so this module stays free of Mitsuba. Everything else reuses
:mod:`validation.cases`, :mod:`validation.experiment` and :mod:`validation.budget`, with
fixed seeds: a point's figures are a pure function of its scene, estimator and settings.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from centroid.estimators import NO_SUN, SATURATED
from centroid.registry import NEEDS_REFERENCE, EstimatorSpec, Reference, estimate
from detector.model import conversion, signal_dn
from detector.noise import expose_frames
from scenes import sun as sunlib
from scenes.schema import Scene
from validation import cases, experiment
from validation.budget import eq4_sigma_px, profile_stats
from validation.profile import ideal_lens_strip
from validation.trade_schema import Settings

#: strips(scene, angles_rad, spp, seed) -> (n, n_pixels) irradiance, W m^-2 nm^-1.
StripFn = Callable[[Scene, np.ndarray, int, int], np.ndarray]

#: Fixed angles (random error) as fractions of the half field: +-0.8 deg for the preset.
FIXED_FRACTIONS = (-2 / 3, -1 / 3, 0.0, 1 / 3, 2 / 3)
#: Where the one-pixel S-curve starts (fraction of the half field: 0.3 deg for the preset).
S_CURVE_FRACTION = 0.25
#: The central field, clear of truncation (fraction of the half field: 0.8 deg).
CENTRAL_FRACTION = 2 / 3
DERIVATIVE_STEP_PX = 0.05
S_CURVE_STEPS = 101
EDGE_ESTIMATORS = ("edge", "edge_midpoint")
EXPERIMENT_FIGURES = (
    "uncalibrated_max_error_arcsec", "calibrated_max_error_arcsec",
    "calibrated_max_error_spread_arcsec",
    "calibrated_max_error_untruncated_arcsec", "calibrated_max_error_central_arcsec",
    "calibrated_3sigma_arcsec", "calibrated_3sigma_untruncated_arcsec",
    "calibrated_3sigma_total_arcsec", "subdivision")

#: The figures of a point, in the order of the results table.
FIGURES = (
    "pixel_angle_arcsec", "fov_deg", "n_positions", "peak_fill", "pixels_covered",
    "normalized_area",
    "centroid_sigma_arcsec", "a6_sigma_arcsec", "exact_sigma_arcsec",
    "predicted_delta_arcsec", "crlb_sigma_arcsec", "efficiency", "physical_sigma_arcsec",
    "physical_predicted_sigma_arcsec", "s_curve_pp_arcsec", "uncalibrated_max_error_arcsec",
    "calibrated_max_error_arcsec", "calibrated_max_error_spread_arcsec",
    "calibrated_max_error_untruncated_arcsec",
    "calibrated_max_error_central_arcsec", "central_field_deg", "calibrated_3sigma_arcsec",
    "calibrated_3sigma_untruncated_arcsec", "calibrated_3sigma_total_arcsec", "subdivision",
    "budget_sigma_arcsec", "budget_subdivision",
)


def ratio(a: float, b: float) -> float:
    """a / b with the limits spelt out: +-inf for a non-zero a over 0, NaN for 0 / 0 or NaN."""
    if math.isnan(a) or math.isnan(b) or (a == 0 and b == 0):
        return math.nan
    if b == 0:
        return math.copysign(math.inf, a)
    return a / b


def point_note(figures: dict[str, float]) -> str:
    """Why some of a point's figures are undefined or infinite ("" when none is)."""
    notes = []
    if math.isnan(figures.get("calibrated_max_error_arcsec", math.nan)):
        fill = figures.get("peak_fill", math.nan)
        notes.append("undefined: no calibration angle gives a position ("
                     + (f"the peak fills {fill:.2g} of the well: saturated" if fill >= 1
                        else "saturated or no Sun") + ")")
    elif figures.get("calibrated_3sigma_arcsec") == 0:
        notes.append("the random 3 sigma is 0 (a quantised estimator's answer did not move "
                     "with the noise): the subdivision is infinite")
    if figures.get("centroid_sigma_arcsec") == 0:
        notes.append("the fixed angles' sigma is 0: the efficiency is undefined")
    if figures.get("budget_sigma_arcsec") == 0:
        notes.append("the budget's sigma is 0: its subdivision is infinite")
    return "; ".join(notes)


def analytic_strips(scene: Scene, angles_rad: np.ndarray, spp: int = 0,
                    seed: int = 0) -> np.ndarray:
    """Noise-free strips behind an ideal lens, image centred at x = f tan(angle).

    :func:`validation.profile.ideal_lens_strip` at every angle (``spp`` and ``seed`` are
    ignored: there is no Monte Carlo). Monochrome at
    ``sun.wavelength_nm``; the source's disc (the Sun, or a collimator's); no aberrations,
    no defocus, no misalignment, no medium or temperature (an ideal lens).

    Returns
    -------
    (n, n_pixels) float32, W m^-2 nm^-1
    """
    del spp, seed
    f = scene.lens.focal_length_mm
    radius, coeffs, irradiance = scene.source_disc
    l0 = sunlib.central_radiance(irradiance, radius, coeffs)
    return ideal_lens_strip(
        n_pixels=scene.ccd.n_pixels, pitch_mm=scene.ccd.pitch_um * 1e-3, focal_length_mm=f,
        aperture_mm=scene.lens.aperture_mm, transmittance=scene.lens_transmittance,
        central_radiance=l0, semidiameter_rad=radius, coeffs=coeffs,
        image_centre_mm=f * np.tan(np.asarray(angles_rad, dtype=np.float64))
    ).astype(np.float32)


def s_curve_pp_px(s_irr: np.ndarray, s_angle_rad: np.ndarray, spec: EstimatorSpec,
                  reference: Reference | None = None) -> float:
    """Peak to peak (px) of the estimator's error over one pixel, noise-free (``reference``:
    the template of the estimators that fit one).

    The truth is :func:`validation.cases.method_error`'s straight line through the
    zero-threshold centroid; for the thresholded centroid this is its S-curve.
    """
    truth = cases.method_error(s_irr, s_angle_rad, thresholds=(0.0,)).position_px
    pos = estimate(spec, np.asarray(s_irr, np.float64), reference=reference).position_px
    return float(np.ptp(pos - truth))


@dataclass(frozen=True)
class PointStrips:
    """The noise-free strips of one point (irradiance, W m^-2 nm^-1) and their angles.

    Attributes
    ----------
    cal, cal_angle_rad : calibration sweep over +- ``field_fraction`` of the half field
    test, test_angle_rad : test sweep, between the calibration angles
    fixed, fixed_deg : the fixed angles (:data:`FIXED_FRACTIONS` of the half field)
    derivative : d(fixed strips)/d(image position), per pixel, symmetric difference
    s_curve, s_angle_rad : one pixel in 1/100 px steps
    """

    cal: np.ndarray
    cal_angle_rad: np.ndarray
    test: np.ndarray
    test_angle_rad: np.ndarray
    fixed: np.ndarray
    fixed_deg: np.ndarray
    derivative: np.ndarray
    s_curve: np.ndarray
    s_angle_rad: np.ndarray


def point_strips(scene: Scene, settings: Settings, strips: StripFn,
                 lab: Scene | None = None) -> PointStrips:
    """Produce (render or compute) every strip a point needs, with fixed seeds.

    With a ``lab`` scene the calibration sweep is the lab's (the test sweep and the rest
    stay the point's own: the flight).
    """
    st = settings
    half = scene.half_field_deg
    px_deg = scene.pixel_angle_arcsec / 3600
    span = st.field_fraction * half
    step = 2 * span / (st.sweep_count - 1)
    cal_angle = np.deg2rad(np.linspace(-span, span, st.sweep_count))
    test_angle = np.deg2rad(np.linspace(-span + step / 2, span - step / 2, st.sweep_count - 1))
    fixed_deg = np.asarray(FIXED_FRACTIONS) * half
    h = DERIVATIVE_STEP_PX * px_deg
    minus = strips(scene, np.deg2rad(fixed_deg - h), st.fixed_spp, st.seed + 3)
    plus = strips(scene, np.deg2rad(fixed_deg + h), st.fixed_spp, st.seed + 3)
    s0 = S_CURVE_FRACTION * half
    s_angle = np.deg2rad(np.linspace(s0, s0 + px_deg, S_CURVE_STEPS))
    return PointStrips(
        cal=strips(lab or scene, cal_angle, st.sweep_spp, st.seed), cal_angle_rad=cal_angle,
        test=strips(scene, test_angle, st.sweep_spp, st.seed + 1), test_angle_rad=test_angle,
        fixed=strips(scene, np.deg2rad(fixed_deg), st.fixed_spp, st.seed + 2),
        fixed_deg=fixed_deg,
        derivative=(plus.astype(np.float64) - minus) / (2 * DERIVATIVE_STEP_PX),
        s_curve=strips(scene, s_angle, st.s_curve_spp, st.seed + 4), s_angle_rad=s_angle)


def evaluate_point(scene: Scene, spec: EstimatorSpec, settings: Settings,
                   strips: StripFn, lab: Scene | None = None) -> dict[str, float]:
    """The figures of ``summary.json`` for one point (arcsec unless named otherwise).

    Produces the strips (:func:`point_strips`) and scores them (:func:`point_figures`);
    with a ``lab`` scene the calibration is the lab's, the test the point's own.
    """
    return point_figures(scene, spec, settings, point_strips(scene, settings, strips, lab),
                         lab)


def point_figures(scene: Scene, spec: EstimatorSpec, settings: Settings,
                  ps: PointStrips, lab: Scene | None = None) -> dict[str, float]:
    """Score a point's strips: see :data:`FIGURES` for the keys.

    Exposes the strips with fixed noise seeds; then the random-error case at the fixed
    angles (the thresholded centroid at the point's threshold, paper noise at the point's
    ``detector.paper_delta``, and the scene's physical noise: sigma, A6, exact, eq. 4,
    Cramer-Rao bound, efficiency), the S-curve, and the paper's experiment (calibrate on
    one sweep, test on the other) with the point's estimator.
    """
    with warnings.catch_warnings():  # a saturating design has no scatter to measure
        warnings.simplefilter("ignore", RuntimeWarning)
        return _figures(scene, spec, settings, ps, lab or scene)


def _figures(scene: Scene, spec: EstimatorSpec, st: Settings,
             ps: PointStrips, lab: Scene) -> dict[str, float]:
    half = scene.half_field_deg
    px = scene.pixel_angle_arcsec
    thr = spec.threshold_fraction if spec.threshold_fraction is not None else 0.1
    physical = scene.detector.noise_model == "physical"
    cal, test, fixed = ps.cal, ps.test, ps.fixed
    reference = _reference(cal, spec)
    # an estimator that fits a template has none where no strip holds the whole image
    runs = reference is not None or spec.name not in NEEDS_REFERENCE
    rand = cases.random_error(fixed, ps.derivative, ps.fixed_deg, scene,
                              deltas=(scene.detector.paper_delta,), realizations=st.realizations,
                              threshold_fraction=thr, include_physical=physical)
    paper = [p for p in rand if p.model == "paper"]
    phys = [p for p in rand if p.model == "physical"]

    def mean(points, attr):
        return float(np.mean([getattr(p, attr) for p in points])) if points else math.nan

    conv = conversion(scene.operating_detector, scene.ccd, scene.sun.wavelength_nm)
    dn0 = signal_dn(fixed[2][None], conv)[0].astype(np.float64)
    stats = profile_stats(dn0, thr * dn0.max())
    lab_conv = conv if lab is scene else conversion(lab.operating_detector, lab.ccd,
                                                    lab.sun.wavelength_nm)
    cal_dn, cal_flags = expose_frames(cal, lab_conv, noise_seed=1,
                                      realizations=st.sweep_realizations)
    test_dn, test_flags = expose_frames(test, conv, noise_seed=2,
                                        realizations=st.sweep_realizations)
    usable = runs and _calibratable(cal_dn, cal_flags, spec, reference)
    exp = experiment.paper_experiment(cal_dn, cal_flags, ps.cal_angle_rad, test_dn, test_flags,
                                      ps.test_angle_rad, scene, spec=spec, reference=reference,
                                      segment_arcmin=st.segment_arcmin,
                                      field="untruncated" if spec.name in EDGE_ESTIMATORS
                                      else "whole") if usable else None
    sigma_px, crlb_px = mean(paper, "sigma_px"), mean(paper, "crlb_px")
    budget_px = mean(phys, "exact_px") if physical else mean(paper, "a6_px")
    central = CENTRAL_FRACTION * half
    figures = {
        "pixel_angle_arcsec": px, "fov_deg": 2 * half, "n_positions": st.sweep_count,
        "peak_fill": float(dn0.max() * scene.detector.gain_e_per_dn
                           / scene.detector.full_well_e),
        "pixels_covered": stats.n, "normalized_area": stats.area,
        "centroid_sigma_arcsec": sigma_px * px,
        "a6_sigma_arcsec": mean(paper, "a6_px") * px,
        "exact_sigma_arcsec": mean(paper, "exact_px") * px,
        "predicted_delta_arcsec": eq4_sigma_px(stats.n, stats.area,
                                               scene.detector.paper_delta) * px,
        "crlb_sigma_arcsec": crlb_px * px, "efficiency": ratio(crlb_px, sigma_px) ** 2,
        "physical_sigma_arcsec": mean(phys, "sigma_px") * px,
        "physical_predicted_sigma_arcsec": mean(phys, "exact_px") * px,
        "s_curve_pp_arcsec": (s_curve_pp_px(ps.s_curve, ps.s_angle_rad, spec, reference) * px
                              if runs else math.nan),
        "central_field_deg": central,
        **experiment_figures(exp, central, px),
        "budget_sigma_arcsec": budget_px * px,
        "budget_subdivision": ratio(1.0, 3 * budget_px),
    }
    return {k: figures[k] for k in FIGURES}


def _reference(cal: np.ndarray, spec: EstimatorSpec) -> Reference | None:
    """The noise-free template of an estimator that fits one (truncation_aware, template,
    phase), from the point's own calibration strips, as ``reproduce`` makes it; None for
    the others, and where fewer than two strips hold the whole image."""
    if spec.name not in NEEDS_REFERENCE:
        return None
    try:
        return experiment.reference_from_frames(np.asarray(cal, np.float64))
    except ValueError:
        return None


def _calibratable(dn, flags, spec: EstimatorSpec, reference: Reference | None = None) -> bool:
    """At least 4 calibration angles give a position (not saturated, Sun present)."""
    est = estimate(spec, np.asarray(dn, np.float64), saturated=flags, reference=reference)
    return int(((est.flag & (NO_SUN | SATURATED)) == 0).any(axis=1).sum()) >= 4


def experiment_figures(exp: experiment.Experiment | None, central_deg: float,
                       pixel_arcsec: float) -> dict[str, float]:
    """The calibrated figures of the paper's experiment (NaN when nothing calibrates,
    e.g. a design that saturates the CCD everywhere)."""
    if exp is None:
        return dict.fromkeys(EXPERIMENT_FIGURES, math.nan)
    three = 3 * exp.random_sigma(whole_field=True)
    return {
        "uncalibrated_max_error_arcsec": exp.max_error(calibrated=False),
        "calibrated_max_error_arcsec": exp.max_error(),
        "calibrated_max_error_spread_arcsec": exp.max_error_spread(),
        "calibrated_max_error_untruncated_arcsec": exp.max_error(whole_field=False),
        "calibrated_max_error_central_arcsec": exp.max_error_within(central_deg),
        "calibrated_3sigma_arcsec": three,
        "calibrated_3sigma_untruncated_arcsec": 3 * exp.random_sigma(whole_field=False),
        "calibrated_3sigma_total_arcsec": exp.three_sigma(),
        "subdivision": ratio(pixel_arcsec, three),
    }


def pareto_front(fov: np.ndarray, error: np.ndarray, spread: np.ndarray | None = None
                 ) -> np.ndarray:
    """Indices of the points no other beats on both counts (wider field, smaller error
    beyond the noise), ordered by field of view.

    Parameters
    ----------
    fov, error : each point's field and its error
    spread : how far each point's error moves with the noise (NaN or None: 0); a point is
        beaten only by one whose error is smaller by more than both spreads together

    Notes
    -----
    j beats i when fov_j >= fov_i and error_j + spread_j <= error_i - spread_i, one of
    them strictly. A maximum error is an extreme value, so without the spreads the front
    runs through whichever point was lucky; with them it keeps every point the data
    cannot tell from the best.
    """
    fov, error = np.asarray(fov, float), np.asarray(error, float)
    s = np.zeros_like(error) if spread is None else np.nan_to_num(np.asarray(spread, float))
    hi, lo = error + s, error - s
    ok = np.flatnonzero(np.isfinite(fov) & np.isfinite(error))
    front = [i for i in ok if not any(
        fov[j] >= fov[i] and hi[j] <= lo[i] and (fov[j] > fov[i] or hi[j] < lo[i])
        for j in ok)]
    return np.asarray(sorted(front, key=lambda i: fov[i]), dtype=int)
