"""The analytic budget against hand-computed cases and the paper's worked example."""

import numpy as np
import pytest

from validation.budget import (
    a6_sigma_px,
    centroid_sigma_px,
    crlb_sigma_px,
    eq4_sigma_px,
    profile_stats,
    to_arcsec,
)


def test_papers_worked_example():
    # delta = 1/100, n = 30, A = 1/2: Delta = 0.032 px, x 58" = 1.9"
    d = eq4_sigma_px(30, 0.5, 0.01)
    assert d == pytest.approx(0.0316, abs=5e-4)
    assert to_arcsec(d, 58.0) == pytest.approx(1.83, abs=0.01)   # the paper rounds to 1.9"


def test_a6_by_hand_and_its_limit_eq4():
    # n = 3, A = 1, A_m = 1, sigma = 1: (9 - 1) / (12 * 3) = 2/9
    assert a6_sigma_px(3, 1.0, 1.0, 1.0) == pytest.approx(np.sqrt(2 / 9))
    n, area, peak, sigma = 400, 0.6, 2.0, 0.02
    assert a6_sigma_px(n, area, peak, sigma) == pytest.approx(
        eq4_sigma_px(n, area, sigma / peak), rel=1e-5)


def test_profile_stats_of_a_rectangle_and_a_triangle():
    rect = np.r_[np.zeros(5), np.full(10, 3.0), np.zeros(5)]
    s = profile_stats(rect, 1.0)
    assert (s.n, s.area, s.peak, s.centre_px) == (10, 1.0, 2.0, 9.5)
    tri = np.r_[0, 1, 2, 3, 2, 1, 0].astype(float)
    s = profile_stats(tri, 0.0)
    assert s.n == 5 and s.area == pytest.approx(9 / 15) and s.centre_px == 3.0


def test_exact_variance_equals_a6_for_equal_noise_and_a_symmetric_image():
    tri = np.r_[np.zeros(3), np.arange(1, 11), np.arange(9, 0, -1), np.zeros(3)].astype(float)
    s = profile_stats(tri, 0.0)
    assert centroid_sigma_px(tri, 0.0, 0.1) == pytest.approx(
        a6_sigma_px(s.n, s.area, s.peak, 0.1), rel=1e-12)


def test_exact_variance_matches_monte_carlo():
    rng = np.random.default_rng(0)
    prof = np.exp(-0.5 * ((np.arange(40) - 19.3) / 4.0) ** 2) * 100
    sig = 0.5 + 0.05 * np.sqrt(prof)
    thr = 10.0
    x = prof + sig * rng.standard_normal((20000, 40))
    v = np.clip(x - thr, 0, None) * (prof > thr)      # the mask held fixed, as propagated
    xc = (v * np.arange(40)).sum(1) / v.sum(1)
    assert xc.std() == pytest.approx(centroid_sigma_px(prof, thr, sig), rel=0.03)


def test_crlb_by_hand():
    # two pixels with slopes 3 and 4, unit noise: 1 / sqrt(9 + 16) = 0.2
    assert crlb_sigma_px(np.array([3.0, -4.0]), 1.0) == pytest.approx(0.2)
    assert crlb_sigma_px(np.array([3.0, 4.0]), np.array([1.0, 2.0])) == pytest.approx(
        1 / np.sqrt(9 + 4))
