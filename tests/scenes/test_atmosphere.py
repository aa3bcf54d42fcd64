"""The atmosphere's extinction at the limb: the grazing ray's optical depth against a
direct integral along the ray, and the transmitted share of the disc against a brute-force
integral over it."""

import numpy as np
import pytest
from scipy.integrate import quad

from scenes.atmosphere import grazing_depth, negligible_altitude_km, transmission
from scenes.mission import EARTH_RADIUS_KM
from scenes.orbit import visible_fraction
from scenes.sun import limb_intensity


@pytest.mark.parametrize("h_km", [0.0, 5.0, 20.0, 60.0, 120.0])
def test_grazing_depth_is_the_direct_integral_along_the_ray(h_km):
    beta0, height = 0.012, 7.5
    r0 = EARTH_RADIUS_KM + h_km
    one_side = quad(lambda s: beta0 * np.exp(-(np.hypot(r0, s) - EARTH_RADIUS_KM) / height),
                    0, np.inf, epsabs=0, epsrel=1e-12, limit=400)[0]
    assert grazing_depth(h_km, beta0, height) == pytest.approx(2 * one_side, rel=1e-8)


def test_the_negligible_altitude_has_the_negligible_depth():
    h = negligible_altitude_km(0.01, 8.0)
    assert grazing_depth(h, 0.01, 8.0) == pytest.approx(1e-6, rel=1e-6)
    assert negligible_altitude_km(0.0, 8.0) == 0.0


def test_the_transmitted_share_is_the_integral_over_the_disc():
    coeffs = (0.37885, 1.25553, -1.70908, 2.19647, -1.59554, 0.47378)
    edge, radius = np.array([0.4, -0.3, 1.05]), np.array([30.0, 30.0, 30.0])
    d_km, rho, big_r = 42164.0, np.arcsin(EARTH_RADIUS_KM / 42164.0), 4.65e-3

    def tr(u):
        return transmission(u, d_km, rho, big_r, 0.01, 8.0)

    got = visible_fraction(edge, radius, coeffs, transmission=tr)
    # brute force: a fine Cartesian grid of the disc, the limb's circle centred on +x
    x, y = np.meshgrid(*(np.linspace(-1, 1, 1401),) * 2)
    r2 = x * x + y * y
    inside = r2 < 1
    weight = np.where(inside, limb_intensity(np.sqrt(np.clip(1 - r2, 0, None)), coeffs), 0)
    for k in range(3):
        q = np.hypot(x - (edge[k] + radius[k]), y)
        t = np.where(q < radius[k], 0.0, tr(q - radius[k]))
        assert got[k] == pytest.approx((weight * t).sum() / weight.sum(), abs=2e-4)
    assert got[2] < 1.0 - 1e-3             # the limb clear of the disc, its rays dimmed
    # no extinction: the opaque limb's share
    ones = visible_fraction(edge, radius, coeffs, transmission=np.ones_like)
    assert ones == pytest.approx(visible_fraction(edge, radius, coeffs), abs=1e-9)
