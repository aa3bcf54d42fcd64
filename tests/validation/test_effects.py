"""validation.effects on closed-form strips (no rendering): the solar distance and band
effects, each against what it must give."""

import numpy as np
import pytest

from centroid.registry import EstimatorSpec
from render.sun import disc_model
from scenes.load import load_scene
from validation import cases, effects
from validation.experiment import build_reduction, peaks_above, reference_from_frames
from validation.profile import ideal_lens_strip

ARCSEC = np.deg2rad(1 / 3600)


@pytest.fixture(scope="module")
def sweep():
    """Closed-form strips over +-1.2 deg (the lens as f tan(angle)), and their angles."""
    scene = load_scene("feng1987_mono")
    d = disc_model(scene)
    n, pitch_mm, f_mm = scene.ccd.n_pixels, scene.ccd.pitch_um * 1e-3, scene.lens.focal_length_mm
    angle = np.deg2rad(np.linspace(-1.2, 1.2, 241))

    def strips(scale=1.0):
        return np.stack([ideal_lens_strip(
            n_pixels=n, pitch_mm=pitch_mm, focal_length_mm=f_mm,
            aperture_mm=scene.lens.aperture_mm, transmittance=0.918,
            central_radiance=d.central_radiance, semidiameter_rad=d.semidiameter_rad * scale,
            coeffs=d.limb_coefficients, image_centre_mm=f_mm * np.tan(a))
            for a in angle]).astype(np.float32)

    return angle, strips


def _reduction(name, strips, scene):
    spec = EstimatorSpec(name=name)
    ref = reference_from_frames(strips) if name != "centroid" else None
    return build_reduction(spec, peaks_above(strips, 0.0), scene, bias_dn=0.0, reference=ref,
                           weighted=False)


def test_the_same_distance_scores_the_calibration_residual_only(sweep):
    angle, strips = sweep
    scene = load_scene("feng1987_mono")
    at_1au = strips()
    others = [("1 AU", 1.0, at_1au, angle), ("perihelion", 0.983, strips(1.017), angle)]
    result = effects.solar_distance(at_1au, angle, others, scene,
                                    _reduction("centroid", at_1au, scene))
    assert result.label == ("1 AU", "perihelion") and result.au == (1.0, 0.983)
    assert result.estimator == "centroid"
    # inside +-0.8 deg: the 5' segments' residual of a noise-free sweep, at either size
    # (a symmetric change of the image does not move the centroid, to first order)
    assert (result.max_central_arcsec < 2.0).all()
    # over the whole field the truncated centroid depends on how much disc is left
    assert result.max_arcsec[1] > result.max_arcsec[0] + 5.0
    # a template fit told the disc's size follows it into the truncated zone
    aware = effects.solar_distance(at_1au, angle, others, scene,
                                   _reduction("truncation_aware", at_1au, scene))
    assert aware.max_arcsec[1] < 0.2 * result.max_arcsec[1]


def test_an_identical_band_render_moves_nothing(sweep):
    angle, strips = sweep
    mono = strips()
    method = cases.method_error(mono[100:141], angle[100:141])
    result = effects.band_effect(mono, mono, np.rad2deg(angle), method, method)
    assert np.array_equal(result.centroid_shift_px, np.zeros(len(angle)))
    assert result.thresholds == method.thresholds
    assert np.array_equal(result.mono_pp_px, result.band_pp_px)
    shifted = effects.band_effect(mono, np.roll(mono, 1, axis=1), np.rad2deg(angle), method,
                                  method)
    central = np.abs(angle) < np.deg2rad(0.8)
    np.testing.assert_allclose(shifted.centroid_shift_px[central], 1.0, atol=1e-4)  # float32
