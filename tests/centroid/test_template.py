"""Template fits on closed-form profiles: the spline template, the truncated image, and the
noise-weighted fit's efficiency against the Cramer-Rao bound."""

import json

import numpy as np
import pytest

from centroid.estimators import TRUNCATED, threshold_centroid
from centroid.template import (
    NoiseModel,
    Template,
    template_fit,
    template_from_strips,
    truncation_aware,
)
from validation.budget import crlb_sigma_px

N = 150
PIXEL_ARCSEC = 57.75


@pytest.fixture(scope="module")
def template(profile):
    centres = np.linspace(40, 110, 701)
    return template_from_strips(profile(centres), centres)


def test_the_spline_template_reproduces_the_profile(profile, template):
    peak = profile(74.5).max()
    for c in (50.37, 74.5, 99.91):
        t, _ = template(np.arange(N) - c)
        assert np.abs(t * peak - profile(c)).max() <= 1e-3 * peak


def test_template_survives_json_and_scales_with_the_disc(template):
    again = Template.from_dict(json.loads(json.dumps(template.to_dict())))
    s = np.linspace(-20, 20, 401)
    assert np.array_equal(again(s)[0], template(s)[0])
    wide = template.scaled(1.02)
    np.testing.assert_allclose(wide(s * 1.02)[0], template(s)[0], atol=1e-12)
    with pytest.raises(ValueError, match="template"):
        Template.from_dict({"knots_px": [0, 1], "coefficients": [1.0, 2.0]})


@pytest.mark.parametrize("centre", [135.0, 142.3, 149.0, 151.5, 9.7, 1.2])
def test_truncation_aware_recovers_a_truncated_image_within_0_05_arcsec(profile, template, centre):
    strip = profile(centre)[None]
    est = truncation_aware(strip, template, threshold=0.1 * profile(74.5).max())
    assert est.flag[0] & TRUNCATED
    assert abs(est.position_px[0] - centre) * PIXEL_ARCSEC <= 0.05
    centroid = threshold_centroid(strip, threshold=0.1 * profile(74.5).max()).position_px[0]
    assert abs(centroid - centre) * PIXEL_ARCSEC > 10      # what the centroid makes of it


def test_whole_images_keep_the_centroid(profile, template):
    strips = profile(np.array([60.2, 88.8]))
    th = 0.1 * strips.max()
    est = truncation_aware(strips, template, threshold=th)
    np.testing.assert_array_equal(est.position_px,
                                  threshold_centroid(strips, threshold=th).position_px)


def test_noise_weighted_fit_reaches_the_cramer_rao_bound(profile, template):
    """Shot + read noise at the preset's levels (1e5 e- peak, 125 e-/DN, 100 e- read).

    The efficiency (bound / sigma)^2 of an efficient estimator is 1; from K realizations
    its estimate has a relative standard error of about sqrt(8 / K) (the variance's is
    sqrt(2 / K), squared ratio: twice that), 4.5 % for K = 4000. The test asks >= 0.9 (the
    issue's target) and no more than 1 + 4 standard errors (a super-efficient answer would
    mean the fit sticks to its start).
    """
    gain, read_e, peak_e, k = 125.0, 100.0, 1.0e5, 4000
    noise = NoiseModel(gain, np.sqrt(read_e**2 + gain**2 / 12) / gain)
    rng = np.random.default_rng(np.random.SeedSequence(2026, spawn_key=(1,)))
    scale = peak_e / gain / profile(74.5).max()
    for centre in (60.3, 81.7):
        mu = scale * profile(centre)
        var = noise.variance(mu)
        strips = mu + np.sqrt(var) * rng.standard_normal((k, N))
        start = threshold_centroid(strips, threshold=0.1 * mu.max()).position_px
        x = template_fit(strips, template, start, noise=noise)
        h = 0.01
        deriv = scale * (profile(centre + h) - profile(centre - h)) / (2 * h)
        efficiency = (crlb_sigma_px(deriv, np.sqrt(var)) / x.std(ddof=1)) ** 2
        assert 0.9 <= efficiency <= 1 + 4 * np.sqrt(8 / k)
        assert abs(x.mean() - centre) < 4 * x.std() / np.sqrt(k) + 1e-3


def test_few_sub_pixel_phases_spread_the_knots_or_refuse(profile):
    # centres 5.05 px apart (a two-axis grid's other axis): phases 0.05 px apart at best
    sparse = 40.0 + 5.05 * np.arange(14)
    t = template_from_strips(profile(sparse), sparse)
    assert np.all(np.isfinite(t.coefficients))
    c = 71.3
    assert np.abs(t(np.arange(N) - c)[0] * profile(74.5).max() - profile(c)).max() \
        < 0.02 * profile(74.5).max()
    one_phase = 40.0 + 5.0 * np.arange(14)       # every image at the same phase
    with pytest.raises(ValueError, match="sub-pixel phases"):
        template_from_strips(profile(one_phase), one_phase)
