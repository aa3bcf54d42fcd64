"""Stray light: off gives the clean strip exactly; the lens ghost adds a little light."""

import numpy as np
import pytest

from render.tracer import StripTracer
from scenes.load import load_scene, replace
from validation.profile import centroid_px

ANGLES = np.deg2rad([-0.3, 0.3])


@pytest.fixture(scope="module")
def preset():
    return replace(load_scene(), {"render.spp": 512})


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
