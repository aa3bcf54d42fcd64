"""The lab's collimator and the lab's air through the same tracer as the Sun."""

import numpy as np
import pytest

from render.lens import lens_geometry
from render.spectral import BandTracer
from render.sun import disc_model
from render.sweep import render_sweep
from render.tracer import StripTracer
from scenes import operating, thermal
from scenes.load import load_scene, replace
from validation.profile import centroid_px

#: Stage angles: on axis, off axis, and truncated at the array's end.
ANGLES_DEG = np.array([0.0, 0.6, 1.1])


def _sun_as_collimator(scene):
    """A collimator with the Sun's angular size, limb darkening, spectrum and irradiance."""
    return replace(scene, {"source.kind": "collimator",
                           "source.diameter_arcsec": 2 * scene.sun.semidiameter_arcsec,
                           "source.profile": "solar", "source.lamp": "solar",
                           "source.spectral_irradiance_w_m2_nm":
                               scene.sun.spectral_irradiance_w_m2_nm})


def _render(scene, cls=StripTracer):
    return cls(scene).render(np.deg2rad(ANGLES_DEG), np.arange(len(ANGLES_DEG)))


@pytest.mark.parametrize("preset, cls", [("feng1987_mono", StripTracer),
                                         ("feng1987", BandTracer)])
def test_a_collimator_like_the_sun_renders_the_sun(preset, cls):
    sun = load_scene(preset)
    lab = _sun_as_collimator(sun)
    a, b = _render(sun, cls), _render(lab, cls)
    # the deterministic image carries ~1e-5 of the peak of integration error and the two
    # go through one tracer: they must agree far inside it
    assert np.abs(a - b).max() <= 1e-6 * a.max()


def test_the_default_lab_source_is_not_the_sun():
    sun = load_scene("feng1987_mono")
    lab = replace(sun, {"source.kind": "collimator", "source.medium": "air"})
    a, b = _render(sun), _render(lab)
    assert disc_model(lab).limb_coefficients == (1.0,)
    # a uniform disc of the same irradiance has a lower peak and steeper edges
    assert b[0].max() < a[0].max()
    assert np.abs(a - b).max() > 1e-2 * a.max()
    # a whole image's centroid is the disc's centre, whatever the profile (to 1e-3 px)
    assert abs(centroid_px(a[0]) - centroid_px(b[0])) < 1e-3


def test_a_lamp_spectrum_reweights_a_band_render():
    sun = _sun_as_collimator(load_scene("feng1987"))
    lamp = replace(sun, {"source.lamp": "blackbody", "source.lamp_temperature_k": 3000.0})
    a, b = _render(sun, BandTracer), _render(lamp, BandTracer)
    assert np.abs(a - b).max() > 1e-3 * a.max()
    # relative to the 700.875 nm reference, a 3000 K lamp has more red than the Sun
    sun_t, lamp_t = BandTracer(sun), BandTracer(lamp)
    red = [t.setup.disc.central_radiance for t in (sun_t.tracers[-1], lamp_t.tracers[-1])]
    blue = [t.setup.disc.central_radiance for t in (sun_t.tracers[0], lamp_t.tracers[0])]
    assert red[1] > red[0] and blue[1] < blue[0]


def test_the_operating_temperature_reaches_the_tracer():
    preset = load_scene("feng1987_mono")
    warm = replace(preset, {"thermal.temperature_c": 60.0})
    g0, g1 = lens_geometry(preset), lens_geometry(warm)
    assert g1.radius_mm / g0.radius_mm == pytest.approx(1 + 40 * 7.1e-6, rel=1e-12)
    assert g1.flat_z_mm / g0.flat_z_mm == pytest.approx(1 + 40 * 23.6e-6, rel=1e-12)
    t0, t1 = StripTracer(preset), StripTracer(warm)
    assert t1.setup.index > t0.setup.index


def _scale_px_per_tan(scene, half_px: int = 25) -> float:
    """Pixels per unit tan(stage angle): the slope of the whole images' centroids.

    Each centroid is taken over +-``half_px`` pixels around its image (the 33-pixel band
    and its edges; a diffraction image's far wings, clipped by the array's ends, would
    pull a whole-strip centroid towards the middle by an amount that moves with focus).
    """
    x = np.arange(scene.ccd.n_pixels)
    centroid = []
    for row in render_sweep(scene).astype(np.float64):
        c = int(np.argmax(np.convolve(row, np.ones(33), "same")))
        w = np.where(np.abs(x - c) <= half_px, row, 0.0)
        centroid.append((w * x).sum() / w.sum())
    return float(np.polyfit(np.tan(scene.sweep.angles_rad()), centroid, 1)[0])


def test_the_die_expansion_takes_back_part_of_the_housings_image_scale():
    # five whole images over +-0.8 deg, at the build temperature and 40 K warmer
    cold = replace(load_scene("feng1987_mono"), {"sweep.count": 5, "sweep.start_deg": -0.8,
                                  "sweep.stop_deg": 0.8})
    warm = replace(cold, {"thermal.temperature_c": 60.0})
    assert warm.operating_pitch_um / cold.operating_pitch_um - 1 == pytest.approx(
        thermal.SILICON_CTE_PER_K * 40.0, rel=1e-9)
    assert StripTracer(warm).setup.pitch_mm == pytest.approx(warm.operating_pitch_um * 1e-3)
    measured = _scale_px_per_tan(warm) / _scale_px_per_tan(cold) - 1
    combined = operating.pixel_scale_change(warm)        # housing and lens, less the die
    housing_only = operating.plate_scale_change(warm)    # the image in mm
    assert combined == pytest.approx((1 + housing_only) / (1 + 2.6e-6 * 40) - 1, rel=1e-12)
    assert measured == pytest.approx(combined, rel=0.03)
    # the die's share (~11 % of the housing's) is well outside that tolerance
    assert abs(measured / housing_only - 1) > 0.08


def test_at_the_reference_temperature_the_die_changes_nothing():
    preset = replace(load_scene("feng1987_mono"), {"sweep.count": 3, "sweep.start_deg": -0.5,
                                    "sweep.stop_deg": 0.5})
    # another build temperature, operated at it: the same sensor, bit for bit
    other = replace(preset, {"thermal.temperature_c": 40.0,
                             "thermal.reference_temperature_c": 40.0})
    assert preset.operating_pitch_um == other.operating_pitch_um == preset.ccd.pitch_um
    assert StripTracer(preset).setup.pitch_mm == preset.ccd.pitch_um * 1e-3
    assert np.array_equal(render_sweep(preset), render_sweep(other))
