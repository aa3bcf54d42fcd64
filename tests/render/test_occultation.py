"""The Earth's limb across the solar disc, through the tracer: the strip's power is the
visible share of the disc (a uniform disc: the closed-form overlap of two discs)."""

import numpy as np
import pytest

from render.sweep import make_tracer
from scenes.load import load_scene, replace


def _lens_fraction(edge, radius):
    d = edge + radius
    a1 = np.arccos((d * d + 1 - radius**2) / (2 * d))
    a2 = np.arccos((d * d + radius**2 - 1) / (2 * d * radius))
    k = np.sqrt((-d + 1 + radius) * (d + 1 - radius) * (d - 1 + radius) * (d + 1 + radius))
    return 1 - (a1 + radius**2 * a2 - 0.5 * k) / np.pi


@pytest.mark.parametrize(("edge", "radius", "angle"), [(0.5, 240.0, 0.3), (-0.5, 1.5, 4.0)])
def test_the_cut_disc_sends_its_visible_share(edge, radius, angle):
    scene = replace(load_scene("feng1987_mono"), {"sun.limb_darkening": "uniform",
                                                  "render.spp": 4})
    a = np.deg2rad([0.3])
    whole = make_tracer(scene).render(a, np.arange(1))
    centre = (edge + radius) * np.array([np.cos(angle), np.sin(angle)])
    cut = make_tracer(scene, (tuple(centre), radius)).render(a, np.arange(1))
    assert cut.sum() / whole.sum() == pytest.approx(_lens_fraction(edge, radius), abs=1e-3)
    # the image of the part left moves: its centroid is not the whole disc's
    px = np.arange(whole.shape[1])
    assert abs((cut[0] * px).sum() / cut.sum() - (whole[0] * px).sum() / whole.sum()) > 0.05
