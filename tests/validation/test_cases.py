"""The validation cases on closed-form profiles (no rendering): each against its theory."""

import numpy as np
import pytest

from render.sun import disc_model
from scenes.load import load_scene, replace
from validation import cases
from validation.budget import to_arcsec
from validation.profile import ideal_lens_strip


@pytest.fixture(scope="module")
def scene():
    return load_scene("feng1987_mono")


def _strip(scene, centre_px, aperture_mm=None):
    d = disc_model(scene)
    n = scene.ccd.n_pixels
    return ideal_lens_strip(
        n_pixels=n, pitch_mm=scene.ccd.pitch_um * 1e-3,
        focal_length_mm=scene.lens.focal_length_mm,
        aperture_mm=aperture_mm or scene.lens.aperture_mm, transmittance=0.918,
        central_radiance=d.central_radiance, semidiameter_rad=d.semidiameter_rad,
        coeffs=d.limb_coefficients,
        image_centre_mm=(centre_px - (n - 1) / 2) * scene.ccd.pitch_um * 1e-3).astype(np.float32)


def test_random_error_matches_a6_and_respects_the_bound(scene):
    centres = (60.3, 81.7)
    irr = np.stack([_strip(scene, c) for c in centres])
    h = 0.05
    deriv = np.stack([(_strip(scene, c + h).astype(float) - _strip(scene, c - h)) / (2 * h)
                      for c in centres])
    pts = cases.random_error(irr, deriv, np.array([0.1, 0.2]), scene, realizations=600)
    for p in pts:
        assert p.crlb_px <= p.sigma_px * (1 + 3 / np.sqrt(2 * p.realizations))
        if p.model == "paper":
            assert p.sigma_px == pytest.approx(p.exact_px, rel=0.1)
            if p.delta > 0.005:
                assert p.sigma_px == pytest.approx(p.a6_px, rel=0.1)


def test_s_curve_grows_with_the_threshold(scene):
    px_angle = np.deg2rad(scene.pixel_angle_arcsec / 3600)
    angles = np.arange(101) / 100 * px_angle
    irr = np.stack([_strip(scene, 70.0 + k / 100) for k in range(101)])
    m = cases.method_error(irr, angles, thresholds=(0.0, 0.1, 0.5))
    assert m.peak_to_peak_px[0] < 2e-3 < m.peak_to_peak_px[1]
    assert m.error_px.shape == (3, 101)


def test_prnu_error_grows_and_calibration_shrinks_it(scene):
    angles = np.deg2rad(np.linspace(-0.8, 0.8, 201))
    x = (scene.ccd.n_pixels - 1) / 2 + scene.lens.focal_length_mm * np.tan(angles) / 0.027
    irr = np.stack([_strip(scene, c) for c in x])
    f = cases.fixed_error(irr, angles, scene, prnu=(0.0, 0.1))
    assert f.after_max_arcsec[1] > 2 * f.after_max_arcsec[0]
    assert f.after_rms_arcsec[1] < f.before_rms_arcsec[1] / 3


def test_symmetric_changes_move_the_edge_not_the_centroid(scene):
    flat = replace(scene, {"detector.prnu_fraction": 0.0, "detector.dark_nonuniformity_sigma": 0.0})
    inv = cases.invariance(_strip(scene, 74.5), flat)   # a symmetric image, uniform pixels
    assert np.abs(inv.intensity[1]).max() < 1e-9 and np.ptp(inv.intensity[2]) >= 1
    assert np.abs(inv.threshold[1]).max() < 1e-9 and np.ptp(inv.threshold[2]) >= 1
    assert inv.relative_threshold_intensity_shift_px < 1e-9


def test_asymmetric_light_moves_the_centroid_the_expected_way(scene):
    px_angle = np.deg2rad(scene.pixel_angle_arcsec / 3600)
    angles = np.linspace(-1.2, 1.2, 121) * np.pi / 180
    x = (scene.ccd.n_pixels - 1) / 2 + scene.lens.focal_length_mm * np.tan(angles) / 0.027
    sweep = np.stack([_strip(scene, c) for c in x])
    d = disc_model(scene)
    a = cases.asymmetry(sweep, angles, _strip(scene, 70.0), scene,
                        central_radiance=d.central_radiance, transmittance=0.918)
    _, shift = a.gradient
    assert np.all(np.diff(shift) > 0) and shift[0] > 0      # light rising to the right
    frac, spot = a.sunspot
    assert np.all(spot < 0) and np.all(np.diff(spot) < 0)   # a dark spot on the +x side
    # a fully dark spot of area f at half the radius moves the centroid by about
    # -f * 0.5 R * (its limb intensity / the disc's mean): the right order of magnitude
    r_px = scene.sun.semidiameter_arcsec / scene.pixel_angle_arcsec
    assert 0.2 < -spot[-1] / (frac[-1] * 0.5 * r_px) < 2.0
    assert len(a.truncation[0]) > 0 and np.abs(a.truncation[1]).max() > 1.0
    assert to_arcsec(np.abs(a.lens[1]).max(), px_angle) < 1e-3  # ideal lens: symmetric
