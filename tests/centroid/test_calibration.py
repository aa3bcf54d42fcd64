"""Calibration and angles: exact on piecewise-linear truth, 1 % of a smooth distortion."""

import json

import numpy as np
import pytest

from centroid.angles import (
    angle_to_position,
    position_to_angle,
    two_axis_angles,
    two_axis_direction,
)
from centroid.calibration import ARCMIN, Calibration, fit_calibration

PX = np.linspace(4.0, 146.0, 901)
RAD_PER_PX = 27e-3 / 96.43


def test_piecewise_linear_truth_is_reproduced_exactly():
    probe = fit_calibration(PX, (PX - 74.5) * RAD_PER_PX)
    knots = probe.knots_px
    rng = np.random.default_rng(3)
    at_knots = (knots - 74.5) * RAD_PER_PX + rng.normal(0, 30 * ARCMIN / 60, len(knots))
    truth = np.interp(PX, knots, at_knots)
    cal = fit_calibration(PX, truth, knots_px=knots)
    assert np.abs(cal(PX) - truth).max() < 1e-4 * ARCMIN / 60   # 1e-4 arcsec
    assert len(knots) - 1 == pytest.approx(np.ptp(PX) * RAD_PER_PX / (5 * ARCMIN), abs=1)


@pytest.mark.parametrize("kind", ["piecewise_linear", "spline"])
def test_smooth_distortion_is_reduced_below_one_percent(kind):
    size = 30 * ARCMIN / 60                                      # 30" of distortion
    truth = (PX - 74.5) * RAD_PER_PX + size * np.sin(2 * np.pi * PX / 150)
    cal = fit_calibration(PX, truth, kind=kind)
    assert np.abs(cal(PX) - truth).max() < 0.01 * size


def test_json_round_trip_and_bad_files():
    cal = fit_calibration(PX, np.arctan((PX - 74.5) * 0.027 / 96.43), kind="spline",
                          meta={"estimator": {"name": "centroid"}})
    again = Calibration.from_dict(json.loads(json.dumps(cal.to_dict())))
    assert np.array_equal(again(PX), cal(PX)) and again.meta["estimator"]["name"] == "centroid"
    bad = cal.to_dict() | {"format": "other"}
    with pytest.raises(ValueError, match="format"):
        Calibration.from_dict(bad)
    with pytest.raises(ValueError, match="knots_px"):
        Calibration.from_dict(cal.to_dict() | {"knots_px": [3.0, 1.0]})
    with pytest.raises(ValueError, match="values_rad"):
        Calibration.from_dict(cal.to_dict() | {"values_rad": [0.0]})


def test_calibration_extrapolates_linearly_and_passes_nan():
    cal = fit_calibration(PX, (PX - 74.5) * RAD_PER_PX)
    assert cal(np.array([0.0, 149.0])) == pytest.approx(
        [(0 - 74.5) * RAD_PER_PX, (149 - 74.5) * RAD_PER_PX], rel=1e-9)
    assert np.isnan(cal(np.array([np.nan])))[0]


def test_lens_model_angles():
    a = np.deg2rad(np.linspace(-1.2, 1.2, 13))
    x = angle_to_position(a, pitch_um=27, focal_length_mm=96.43, n_pixels=150)
    assert x[6] == 74.5 and x[-1] > x[0]
    assert position_to_angle(x, pitch_um=27, focal_length_mm=96.43,
                             n_pixels=150) == pytest.approx(a, abs=1e-15)


def test_two_axes_combine_into_the_sun_vector():
    ax, ay = np.deg2rad(1.0), np.deg2rad(-0.5)
    s = two_axis_direction(ax, ay)
    assert np.linalg.norm(s) == pytest.approx(1.0)
    assert np.arctan2(s[0], s[2]) == pytest.approx(ax) and np.arctan2(s[1], s[2]) == \
        pytest.approx(ay)
    theta, phi = two_axis_angles(0.0, ay)
    assert theta == pytest.approx(abs(ay)) and phi == pytest.approx(-np.pi / 2)


def test_two_dimensional_calibration_is_exact_on_a_bilinear_truth():
    from scipy.interpolate import RegularGridInterpolator

    from centroid.calibration import fit_calibration_2d

    x, y = np.meshgrid(np.linspace(10, 140, 27), np.linspace(10, 140, 27))
    x, y = x.ravel(), y.ravel()
    probe = fit_calibration_2d(x, y, (x - 74.5) * RAD_PER_PX)
    kx, ky = probe.knots_x_px, probe.knots_y_px
    rng = np.random.default_rng(1)
    table = rng.normal(0, 1e-4, (len(kx), len(ky))) + (kx[:, None] - 74.5) * RAD_PER_PX
    truth = RegularGridInterpolator((kx, ky), table)(np.stack([x, y], 1))
    cal = fit_calibration_2d(x, y, truth)      # the same data give the same knots
    assert np.abs(cal(x, y) - truth).max() < 1e-9
