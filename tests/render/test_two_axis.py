"""Two-axis heads: the x channel at zero cross angle is the single-axis render, swapping
the stage axes swaps the channels, and the cross-axis coupling is small and measured."""

import numpy as np
import pytest

from render.sun import sun_direction, sun_frames
from render.sweep import render_sweep
from render.tracer import StripTracer
from scenes.load import load_scene, replace
from validation.profile import centroid_px
from validation.two_axis import coupling_study


@pytest.fixture(scope="module")
def preset():
    return load_scene("feng1987_mono")


def test_zero_cross_angle_equals_the_single_axis_render(preset):
    angles = np.deg2rad(np.linspace(-1.0, 1.0, 9))
    single = render_sweep(preset, angles)
    two = render_sweep(replace(preset, {"ccd.channels": "xy"}), angles, 0.0)
    assert two.shape == (9, 2, preset.ccd.n_pixels)
    assert np.array_equal(two[:, 0], single)


@pytest.mark.parametrize(("integrator", "bound"), [("deterministic", 1e-4),
                                                   ("stochastic", 0.01)])
def test_swapping_the_axes_swaps_the_channels(preset, integrator, bound):
    tracer = StripTracer(preset, integrator=integrator)
    a, b = np.deg2rad([0.7, -0.3, 1.0]), np.deg2rad([-0.4, 0.9, 1.1])
    x_ab = tracer.render(a, np.arange(3), b, "x")
    y_ba = tracer.render(b, np.arange(3), a, "y")
    assert np.abs(x_ab - y_ba).max() < bound * x_ab.max()
    assert centroid_px(x_ab) == pytest.approx(centroid_px(y_ba), abs=0.2 * bound)


def test_frames_are_orthonormal_and_reduce_to_single_axis():
    f = sun_frames(np.deg2rad([0.5, -1.1]), np.deg2rad([0.8, 0.2]), "y")
    c, e1, e2 = f[:, 0:3], f[:, 3:6], f[:, 6:9]
    for u, v in ((c, e1), (c, e2), (e1, e2)):
        assert np.abs((u * v).sum(1)).max() < 1e-12
    th = np.deg2rad(0.9)
    assert sun_direction([th])[0] == pytest.approx([-np.sin(th), 0, np.cos(th)], abs=1e-15)


def test_cross_axis_coupling_is_small_and_zero_at_zero(preset):
    scene = replace(preset, {"ccd.channels": "xy", "sweep.count": 9, "sweep.cross_count": 9,
                             "sweep.cross_start_deg": -1.2, "sweep.cross_stop_deg": 1.2})
    stage, cross = scene.sweep.grid_rad()
    frames = render_sweep(scene)
    c = coupling_study(frames, stage, cross, count=9, cross_count=9,
                       pixel_angle_arcsec=scene.pixel_angle_arcsec)
    assert c.shift_x.shape == (9, 9) and np.all(c.shift_x[4] == 0)
    assert 0 < c.worst("shift_x") < 2.0                     # arcsec
    assert c.worst("shift_y", within_deg=0.9) < 1.0


@pytest.mark.parametrize(("count", "cross_count"), [(11, 31), (21, 21)])
def test_two_dimensional_calibration_beats_one_axis_on_any_grid(preset, count, cross_count):
    """The 2-D table's knots follow each axis's own step: a non-square grid calibrates as
    well as a square one, and the 2-D table is never worse than the 1-D one."""
    scene = replace(preset, {"ccd.channels": "xy", "sweep.count": count,
                             "sweep.cross_count": cross_count, "sweep.cross_start_deg": -1.2,
                             "sweep.cross_stop_deg": 1.2})
    stage, cross = scene.sweep.grid_rad()
    c = coupling_study(render_sweep(scene), stage, cross, count=count,
                       cross_count=cross_count, pixel_angle_arcsec=scene.pixel_angle_arcsec)
    for ax in ("x", "y"):
        assert c.worst(f"error_2d_{ax}", within_deg=0.9) < 1.0
        assert c.worst(f"error_2d_{ax}") < c.worst(f"error_1d_{ax}")
        assert c.worst(f"error_2d_{ax}", 0.9) < c.worst(f"error_1d_{ax}", 0.9)
