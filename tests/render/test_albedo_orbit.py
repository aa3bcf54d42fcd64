"""A mission step's own Earth through the tracer: lit by the Sun (a Lambertian sphere) in
place of the scene's fixed uniform disc; and the Sun's rays grazing the atmosphere dimmed
as the transmitted share says."""

import numpy as np
import pytest

from render.stray import earth_views
from render.sweep import make_tracer
from scenes.atmosphere import transmission
from scenes.load import load_scene, replace
from scenes.mission import EARTH_RADIUS_KM
from scenes.orbit import visible_fraction

GAMMA_DEG, ALTITUDE_KM = 63.0, 786.0


@pytest.fixture(scope="module")
def lit():
    scene = replace(load_scene("feng1987_mono"), {
        "render.spp": 4, "stray.earth_albedo": 0.3, "stray.earth_angle_deg": GAMMA_DEG,
        "stray.earth_radius_deg": float(np.degrees(np.arcsin(
            EARTH_RADIUS_KM / (EARTH_RADIUS_KM + ALTITUDE_KM))))})
    tracer = make_tracer(scene)
    dark = make_tracer(replace(scene, {"stray.earth_albedo": 0.0}))
    a = np.deg2rad([0.3, -0.5])
    return tracer, dark, a


def _view(sun):
    g = np.deg2rad(GAMMA_DEG)
    earth = (EARTH_RADIUS_KM + ALTITUDE_KM) * np.array([[-np.sin(g), 0.0, np.cos(g)]] * 2)
    return earth_views(earth, np.array([sun] * 2, dtype=float))


def test_the_night_side_sends_nothing(lit):
    tracer, dark, a = lit
    centre = _view((0, 0, 1))[0, :3]
    night = tracer.render(a, np.arange(2), earth_view=_view(centre))   # the Sun behind it
    assert np.array_equal(night, dark.render(a, np.arange(2)))


def test_a_full_earth_is_the_uniform_disc_times_its_cosines(lit):
    """Lit from behind the satellite (the Sun at -e) every visible point has cos z = n.(-e)
    in [cos_min, 1]; the same paths give the fixed disc's uniform radiance."""
    tracer, dark, a = lit
    view = _view(-_view((0, 0, 1))[0, :3])
    base = dark.render(a, np.arange(2)).sum(axis=1, dtype=float)
    full = tracer.render(a, np.arange(2), earth_view=view).sum(axis=1, dtype=float) - base
    uniform = tracer.render(a, np.arange(2)).sum(axis=1, dtype=float) - base
    assert np.all(uniform > 0)
    # the smallest cos z over the disc's part in the array's window (numpy, same formula)
    e = view[0, :3]
    xi, eta = np.meshgrid(np.linspace(-0.09, 0.09, 301), np.linspace(-0.11, 0.11, 301))
    t = np.stack([xi.ravel(), eta.ravel(), np.ones(xi.size)], axis=1)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    b, d = t @ e, view[0, 7]
    seen = b > view[0, 3]
    lam = d * b[seen] - np.sqrt(1 - d * d * (1 - b[seen] ** 2))
    cos_z = (lam[:, None] * t[seen] - d * e) @ -e
    assert np.all(full <= uniform * (1 + 1e-4))
    assert np.all(full >= uniform * cos_z.min() * (1 - 1e-4))
    assert cos_z.min() > 0.85                  # near the limb, cos z ~ sin rho = 0.89


def test_the_dimmed_disc_sends_its_transmitted_share():
    scene = replace(load_scene("feng1987_mono"), {"render.spp": 4})
    a = np.deg2rad([0.3])
    whole = make_tracer(scene).render(a, np.arange(1)).sum()
    d_km, big_r = 42164.0, 4.65e-3
    rho = float(np.arcsin(EARTH_RADIUS_KM / d_km))
    radius, limb = np.tan(rho) / big_r, scene.sun.limb_coefficients
    for edge in (1.05, 0.3):
        ext = (d_km, rho, big_r, 0.01, 8.0)
        cut = make_tracer(scene, ((edge + radius, 0.0), radius, ext)).render(a, np.arange(1))
        want = visible_fraction(np.array([edge]), np.array([radius]), limb, transmission=(
            lambda u: transmission(u, d_km, rho, big_r, 0.01, 8.0)))[0]
        assert cut.sum() / whole == pytest.approx(want, abs=2e-3)
        assert want < 0.999
