"""Estimators: shift equivariance, the paper's invariance claims, exact centres, flags."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from centroid.estimators import (
    NO_SUN,
    SATURATED,
    TRUNCATED,
    edge_position,
    threshold_centroid,
)
from centroid.registry import NAMES, EstimatorSpec, Reference, estimate
from centroid.template import template_from_strips

N = 150


@pytest.fixture(scope="module")
def reference(profile):
    centres = np.linspace(40, 110, 701)
    t = template_from_strips(np.stack([profile(c) for c in centres]), centres)
    return Reference(t, profile(74.5), 74.5)


#: Documented tolerance (px) of each estimator's shift equivariance on this profile. The
#: Gaussian fit's own S-curve on it reaches 0.054 px (measured over 1501 centres from 40
#: to 115 px), so a shift can err by twice that: 0.11 px (a drawn example once found it).
TOLERANCE = {"centroid": 0.05, "truncation_aware": 0.05, "edge": 1.0, "edge_midpoint": 1.0,
             "windowed": 0.01, "parabola": 0.05, "gaussian": 0.11, "template": 0.01,
             "phase": 0.02}


@settings(max_examples=25, deadline=None)
@given(centre=st.floats(40, 100), shift=st.floats(-15, 15))
@pytest.mark.parametrize("name", NAMES)
def test_shifting_the_profile_shifts_the_answer(profile, reference, name, centre, shift):
    spec = EstimatorSpec(name=name)
    a = estimate(spec, profile(centre)[None], reference=reference).position_px[0]
    b = estimate(spec, profile(centre + shift)[None], reference=reference).position_px[0]
    assert b - a == pytest.approx(shift, abs=TOLERANCE[name])


# the first edge sits a solar radius before the centre by construction: not a centre estimate
@pytest.mark.parametrize("name", [n for n in NAMES if n != "edge"])
@pytest.mark.parametrize("centre", [60.0, 74.5, 91.0, 100.5])
def test_symmetric_profile_gives_its_exact_centre(profile, reference, name, centre):
    got = estimate(EstimatorSpec(name=name), profile(centre)[None],
                   reference=reference).position_px[0]
    exact = 1e-9 if name not in ("template", "phase", "edge_midpoint") else 0.01
    assert got == pytest.approx(centre, abs=exact)


@settings(max_examples=40, deadline=None)
@given(centre=st.floats(30, 120), scale=st.floats(0.25, 4.0))
def test_centroid_with_relative_threshold_ignores_intensity_and_gain(profile, centre, scale):
    a = threshold_centroid(profile(centre)[None], threshold_fraction=0.2).position_px
    b = threshold_centroid(profile(centre, scale)[None], threshold_fraction=0.2).position_px
    assert b == pytest.approx(a, abs=1e-10)


@settings(max_examples=40, deadline=None)
@given(centre=st.sampled_from([50.0, 50.5, 74.5, 99.0]), scale=st.floats(0.25, 4.0),
       threshold=st.floats(0.0, 0.2))
def test_symmetric_change_does_not_move_the_fixed_threshold_centroid(profile, centre, scale,
                                                                    threshold):
    got = threshold_centroid(profile(centre, scale)[None], threshold=threshold).position_px[0]
    assert got == pytest.approx(centre, abs=1e-9)


def test_edge_method_moves_with_intensity_and_shows_half_pixel_quantisation(profile):
    peak = profile(74.5).max()
    threshold = 0.3 * peak
    edges = [edge_position(profile(74.5, s)[None], threshold=threshold).position_px[0]
             for s in (0.5, 1.0, 2.0, 4.0)]
    assert len(set(edges)) > 1                     # it moves with intensity
    centres = 60 + np.arange(0, 1, 0.01)
    x1 = edge_position(np.stack([profile(c) for c in centres]),
                       threshold=threshold).position_px
    err = (x1 - centres) - np.mean(x1 - centres)
    assert 0.9 < np.ptp(err) <= 1.0 + 1e-9         # +-0.5 px
    assert np.all(x1 == np.round(x1))


def test_flags_no_sun_truncated_saturated(profile):
    strips = np.stack([np.zeros(N), profile(5.0), profile(74.5)])
    sat = np.zeros_like(strips, dtype=np.uint8)
    sat[2, 74] = 1
    est = threshold_centroid(strips, threshold_fraction=0.1, saturated=sat)
    assert est.flag[0] & NO_SUN and np.isnan(est.position_px[0])
    assert est.flag[1] & TRUNCATED and est.flag[2] == SATURATED
    assert not est.valid.any()


def test_batches_of_any_shape_and_dtype(profile):
    strips = np.stack([profile(c) for c in (50.0, 70.0, 90.0, 110.0)]).reshape(2, 2, N)
    est = threshold_centroid(strips.astype(np.float32), threshold_fraction=0.1, chunk=3)
    flat = threshold_centroid(strips.reshape(4, N), threshold_fraction=0.1)
    assert est.position_px.shape == (2, 2)
    assert np.allclose(est.position_px.ravel(), flat.position_px, atol=1e-4)


def test_estimators_ignore_a_constant_background(profile, reference):
    for name in ("windowed", "template"):
        spec = EstimatorSpec(name=name)
        a = estimate(spec, profile(71.3)[None], reference=reference).position_px[0]
        b = estimate(spec, profile(71.3, background=0.05)[None],
                     reference=reference).position_px[0]
        assert b == pytest.approx(a, abs=0.01)


def test_bad_settings_are_named(profile):
    with pytest.raises(ValueError, match="estimator"):
        EstimatorSpec(name="magic")
    with pytest.raises(ValueError, match="threshold_fraction"):
        EstimatorSpec(threshold_fraction=1.5)
    with pytest.raises(ValueError, match="exactly one"):
        threshold_centroid(profile(70)[None])
