"""Stray light: off gives the clean strip exactly; the lens ghost adds a little light."""

import numpy as np
import pytest

from render.tracer import StripTracer
from scenes.load import load_scene, replace
from validation.profile import centroid_px

ANGLES = np.deg2rad([-0.3, 0.3])


@pytest.fixture(scope="module")
def preset():
    return replace(load_scene("feng1987_mono"), {"render.spp": 512, "render.diffraction": False})


def test_stray_light_off_is_the_clean_strip(preset):
    clean = StripTracer(preset).render(ANGLES, np.arange(2))
    off = StripTracer(replace(preset, {"stray.lens_ghosts": False})).render(ANGLES, np.arange(2))
    assert np.array_equal(clean, off)


def test_lens_ghost_adds_a_faint_defocused_halo(preset):
    clean = StripTracer(preset).render(ANGLES, np.arange(2))
    ghost = StripTracer(replace(preset, {"stray.lens_ghosts": True})).render(ANGLES, np.arange(2))
    n = preset.lens.index_at(preset.sun.wavelength_nm)
    r2 = ((n - 1) / (n + 1)) ** 4          # two reflections at near-normal incidence
    extra = ghost.sum(axis=1) / clean.sum(axis=1) - 1
    assert np.all((ghost - clean) >= 0)
    # most of the ghost (focused ~f/3 behind the lens) spreads beyond the 4 mm array
    assert np.all((0.01 * r2 < extra) & (extra < r2))
    shift = centroid_px(ghost) - centroid_px(clean)
    centre = (preset.ccd.n_pixels - 1) / 2
    # the halo is centred nearer the axis than the image: it pulls the centroid inwards
    assert shift[0] > 0 > shift[1]
    assert np.abs(shift).max() < 0.01
    assert np.all(np.sign(centroid_px(clean) - centre) == [-1, 1])


def test_ccd_window_transmits_as_fresnel_and_keeps_the_focus(preset):
    clean = StripTracer(preset).render(ANGLES, np.arange(2))
    win = StripTracer(replace(preset, {"stray.ccd_window": True})).render(ANGLES, np.arange(2))
    n = preset.lens.index_at(preset.sun.wavelength_nm)
    plate = (1 - ((n - 1) / (n + 1)) ** 2) ** 2
    assert win.sum(axis=1) / clean.sum(axis=1) == pytest.approx([plate] * 2, rel=1e-3)
    assert centroid_px(win) == pytest.approx(centroid_px(clean), abs=2e-3)


def test_window_ghosts_move_the_centroid_as_their_geometry_says(preset):
    scene = replace(preset, {"stray.ccd_window": True})
    angles = np.deg2rad([-0.8, 0.8])
    win = StripTracer(scene).render(angles, np.arange(2))
    ghosts = StripTracer(replace(scene, {"stray.window_ghosts": True})).render(
        angles, np.arange(2))
    st = scene.stray
    n = scene.lens.index_at(scene.sun.wavelength_nm)
    r = ((n - 1) / (n + 1)) ** 2
    extra = ghosts.sum(axis=1) / win.sum(axis=1) - 1
    # the CCD's reflection, sent back by the plate's lower face, or through it and back
    # from its upper face: R_ccd (R + (1 - R)^2 R)
    assert extra == pytest.approx([st.ccd_reflectance * r * (1 + (1 - r) ** 2)] * 2, rel=0.02)
    # each ghost lands displaced by twice the path it climbs, along the chief ray:
    # 2 g tan(a) and 2 (g + t / n) tan(a); weighted by its share of the light
    slope = np.tan(angles)
    shift_mm = st.ccd_reflectance * r * (2 * st.window_gap_mm + (1 - r) ** 2 * 2
                                         * (st.window_gap_mm + st.window_thickness_mm / n))
    expected_px = shift_mm * slope / (scene.ccd.pitch_um * 1e-3) / (1 + extra)
    moved = centroid_px(ghosts) - centroid_px(win)
    assert moved == pytest.approx(expected_px, rel=0.15)


def test_ccd_lens_ghost_is_a_faint_broad_halo(preset):
    angles = np.deg2rad([-0.8, 0.8])
    clean = StripTracer(preset).render(angles, np.arange(2))
    ghost = StripTracer(replace(preset, {"stray.ccd_lens_ghost": True})).render(
        angles, np.arange(2))
    n = preset.lens.index_at(preset.sun.wavelength_nm)
    ceiling = preset.stray.ccd_reflectance * ((n - 1) / (n + 1)) ** 2
    extra = ghost.sum(axis=1) / clean.sum(axis=1) - 1
    assert np.all((0 < extra) & (extra < ceiling))
    # spread over the whole array (it crossed the lens's focal length twice more)
    assert np.all((ghost - clean)[:, [0, -1]] > 0)
    shift = centroid_px(ghost) - centroid_px(clean)
    assert shift[0] > 0 > shift[1]                       # pulled towards the axis


def test_housing_scatter_scales_with_the_albedos_and_is_batch_independent(preset):
    angles = np.deg2rad([-0.5, 0.0, 0.5])
    base = replace(preset, {"stray.housing": True, "stray.ccd_scatter": 0.02})
    clean = StripTracer(preset).render(angles, np.arange(3))
    one = StripTracer(base).render(angles, np.arange(3))
    two = StripTracer(replace(base, {"stray.housing_reflectance": 0.10})).render(
        angles, np.arange(3))
    extra1, extra2 = (one - clean).sum(axis=1), (two - clean).sum(axis=1)
    assert np.all(extra1 > 0)
    assert extra2 == pytest.approx(2 * extra1, rel=0.02)  # the same paths, twice the albedo
    alone = StripTracer(base).render(angles[1:2], np.arange(1, 2))
    assert np.array_equal(alone[0], one[1])
    assert abs(centroid_px(one)[1] - centroid_px(clean)[1]) < 1e-3   # symmetric on axis


def test_earth_albedo_lights_the_array_as_a_lambertian_sky(preset):
    angles = np.deg2rad([-0.5, 0.5])
    clean = StripTracer(preset).render(angles, np.arange(2))
    away = StripTracer(replace(preset, {"stray.earth_albedo": 0.3,
                                        "stray.earth_angle_deg": 66.0})).render(
        angles, np.arange(2))
    assert np.array_equal(away, clean)        # the limb 1.7 deg out: no direct light
    half = replace(preset, {"stray.earth_albedo": 0.3, "stray.earth_angle_deg": 64.3})
    lit = StripTracer(half).render(angles, np.arange(2))
    background = (lit - clean)[:, -12:].mean()
    # a uniform sky filling the lens as seen from the row: E = T L (D / d) (L_lens / d)
    g = half.lens
    n = g.index_at(half.sun.wavelength_nm)
    radiance = 0.3 * half.sun.spectral_irradiance_w_m2_nm / np.pi
    expected = ((1 - ((n - 1) / (n + 1)) ** 2) ** 2 * radiance * g.aperture_mm
                / half.ccd_distance_mm * g.length_mm / (half.ccd_distance_mm
                                                        + g.center_thickness_mm))
    assert background == pytest.approx(expected, rel=0.1)
    assert np.abs((lit - clean)[:, :12]).max() == 0.0   # the other half stays dark
    alone = StripTracer(half).render(angles[1:], np.arange(1, 2))
    assert np.array_equal(alone[0], lit[1])
