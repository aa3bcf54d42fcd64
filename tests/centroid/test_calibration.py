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
from centroid.calibration import Calibration, fit_calibration
from scenes.units import ARCMIN, ARCSEC

PX = np.linspace(4.0, 146.0, 901)
RAD_PER_PX = 27e-3 / 96.43


def test_piecewise_linear_truth_is_reproduced_exactly():
    probe = fit_calibration(PX, (PX - 74.5) * RAD_PER_PX)
    knots = probe.knots_px
    rng = np.random.default_rng(3)
    at_knots = (knots - 74.5) * RAD_PER_PX + rng.normal(0, 30 * ARCSEC, len(knots))
    truth = np.interp(PX, knots, at_knots)
    cal = fit_calibration(PX, truth, knots_px=knots)
    assert np.abs(cal(PX) - truth).max() < 1e-4 * ARCSEC   # 1e-4 arcsec
    assert len(knots) - 1 == pytest.approx(np.ptp(PX) * RAD_PER_PX / (5 * ARCMIN), abs=1)


@pytest.mark.parametrize("kind", ["piecewise_linear", "spline"])
def test_smooth_distortion_is_reduced_below_one_percent(kind):
    size = 30 * ARCSEC                                      # 30" of distortion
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


def test_two_dimensional_calibration_has_its_knots_on_the_grid_and_is_exact():
    from centroid.calibration import fit_calibration_2d

    rng = np.random.default_rng(1)
    a_grid = np.deg2rad(np.linspace(-1.2, 1.2, 11))            # a coarse stage axis
    b_grid = np.deg2rad(np.linspace(-1.2, 1.2, 31))            # a fine cross axis
    p = 74.5 + a_grid / RAD_PER_PX + np.cumsum(rng.uniform(0, 0.3, 11))   # monotone
    a, b = np.meshgrid(a_grid, b_grid)
    x = np.interp(a, a_grid, p)
    y = 74.5 + b / RAD_PER_PX
    step = a_grid[1] - a_grid[0]
    cal = fit_calibration_2d(x.ravel(), y.ravel(), a.ravel(), b.ravel(), along="x",
                             segment_rad=max(5 * ARCMIN, step), cross_segment_rad=20 * ARCMIN)
    np.testing.assert_allclose(cal.knots_x_px, p)                # one knot per grid column
    assert len(cal.knots_y_px) == 9                              # 2.4 deg / 20', on rows
    # the truth is piecewise linear in x with its breaks at the knots: exact between too
    xm = 0.5 * (p[1:] + p[:-1])
    am = 0.5 * (a_grid[1:] + a_grid[:-1])
    np.testing.assert_allclose(cal(x, y), a, rtol=0, atol=1e-12)
    np.testing.assert_allclose(cal(xm, np.full(10, 80.0)), am, rtol=0, atol=1e-12)
