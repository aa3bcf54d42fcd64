"""Misalignment renders: zero is nominal, and each error moves the image as optics says."""

import numpy as np
import pytest

from render.tracer import StripTracer
from scenes.load import load_scene, replace
from validation.profile import centroid_px
from validation.tolerances import perturbed, sensitivities

ANGLES = np.deg2rad([-0.8, 0.0, 0.6])


@pytest.fixture(scope="module")
def preset():
    return replace(load_scene("feng1987_mono"), {"render.diffraction": False})   # the rays' image


def _centroids(scene):
    return centroid_px(StripTracer(scene).render(ANGLES, np.arange(3)))


@pytest.fixture(scope="module")
def nominal(preset):
    return StripTracer(preset).render(ANGLES, np.arange(3))


@pytest.mark.parametrize("key", ["misalignment.ccd_tilt_deg", "misalignment.ccd_rotation_deg",
                                 "misalignment.lens_decentre_um", "misalignment.lens_tilt_deg"])
def test_zero_misalignment_is_the_nominal_scene(preset, nominal, key):
    again = StripTracer(replace(preset, {key: 0.0})).render(ANGLES, np.arange(3))
    assert np.array_equal(again, nominal)


def test_lens_decentre_moves_the_image_by_the_decentre(preset, nominal):
    shifted = _centroids(replace(preset, {"misalignment.lens_decentre_um": 100.0}))
    move_um = (shifted - centroid_px(nominal)) * preset.ccd.pitch_um
    assert move_um == pytest.approx([100.0] * 3, rel=0.02)


def test_ccd_rotation_stretches_the_row_by_one_over_cos(preset, nominal):
    phi = np.deg2rad(5.0)
    turned = _centroids(replace(preset, {"misalignment.ccd_rotation_deg": 5.0}))
    centre = (preset.ccd.n_pixels - 1) / 2
    expected = centre + (centroid_px(nominal) - centre) / np.cos(phi)
    assert turned == pytest.approx(expected, abs=2e-3)


def test_ccd_tilt_follows_the_plane_geometry(preset, nominal):
    tau = np.deg2rad(3.0)
    tilted = _centroids(replace(preset, {"misalignment.ccd_tilt_deg": 3.0}))
    centre = (preset.ccd.n_pixels - 1) / 2
    x0 = (centroid_px(nominal) - centre) * preset.ccd.pitch_um * 1e-3
    slope = np.tan(ANGLES)                    # the chief ray's dx per unit of -z
    expected = centre + x0 / (np.cos(tau) * (1 + slope * np.tan(tau))) \
        / (preset.ccd.pitch_um * 1e-3)
    moved = tilted - centroid_px(nominal)
    assert np.abs(moved[[0, 2]]).min() > 0.01
    assert tilted == pytest.approx(expected, abs=0.15 * np.abs(moved).max() + 2e-3)


def test_sensitivity_study_reports_every_misalignment(preset):
    angles = np.deg2rad([-0.5, 0.0, 0.5])
    strips = {label: StripTracer(replace(preset, updates)).render(angles, np.arange(3))
              for label, updates in perturbed()}
    out = sensitivities(preset, strips, angles_deg=(-0.5, 0.0, 0.5))
    by_key = {s.key: s for s in out}
    decentre = by_key["misalignment.lens_decentre_um"].per_unit_arcsec
    # 1 um of decentre moves the image 1 um = 1/27 px
    assert decentre == pytest.approx([preset.pixel_angle_arcsec / 27] * 3, rel=0.05)
    assert all(np.isfinite(s.per_unit_arcsec).all() for s in out)
