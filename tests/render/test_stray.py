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
