"""The mission's geometry against independent computations: eclipse contacts from a
conical shadow (its own bisection on sgp4 positions and astropy's Sun), and the visible
fraction of the disc against the closed-form overlap of two discs."""

import math

import numpy as np
import pytest

from scenes.mission import EARTH_RADIUS_KM, mission_from_dict
from scenes.orbit import (
    AU_KM,
    astropy_sun_teme_km,
    contact_times,
    occultation,
    satellite_teme_km,
    sun_track,
    visible_fraction,
)
from scenes.sun import SEMIDIAMETER_1AU_ARCSEC, limb_intensity
from scenes.units import ARCSEC

SENTINEL_2A = ["1 40697U 15028A   24337.14457616  .00000519  00000-0  21480-3 0  9998",
               "2 40697  98.5704  48.9920 0001011  93.0957 267.0342 14.30811188493363"]


def _cone_shadow(r, sun):
    """Penumbra and umbra functions (negative inside) of the Earth's conical shadow.

    The penumbra's cone has its vertex between the Earth and the Sun at x_p = R_E d /
    (R_S + R_E), half-angle asin((R_S + R_E) / d), opening away from the Sun; the
    umbra's its vertex behind the Earth at x_u = R_E d / (R_S - R_E), half-angle
    asin((R_S - R_E) / d), opening towards the Sun; both only on the Earth's night side.
    """
    r_sun = AU_KM * math.sin(SEMIDIAMETER_1AU_ARCSEC * ARCSEC)
    d = np.linalg.norm(sun, axis=1)
    s = sun / d[:, None]
    out = []
    for sign in (1, -1):
        x = EARTH_RADIUS_KM * d / (r_sun + sign * EARTH_RADIUS_KM)
        half = np.arcsin((r_sun + sign * EARTH_RADIUS_KM) / d)
        vertex = sign * x[:, None] * s
        rel = r - vertex
        axis = -s if sign == 1 else s
        cosang = np.sum(rel * axis, axis=1) / np.linalg.norm(rel, axis=1)
        behind = np.sum(r * s, axis=1) < 0.5 * EARTH_RADIUS_KM   # not the cone's day side
        out.append(np.where(behind, np.arccos(np.clip(cosang, -1, 1)) - half, 1.0))
    return out


def test_eclipse_contacts_agree_with_a_conical_shadow_over_a_day():
    from sgp4.api import Satrec, jday

    m = mission_from_dict({"orbit": {"tle": SENTINEL_2A}}, "test")
    t = np.arange(0.0, 86400.0 + 1, 10.0)
    track = sun_track(m, t)

    def edge_of(times):
        return occultation(m, satellite_teme_km(m, times)[0], track(times)).edge

    mine = contact_times(edge_of, t, edge_of(t))
    # independent: sgp4 called here, the Sun from astropy at 60 s nodes, linear between
    sat = Satrec.twoline2rv(*SENTINEL_2A)
    e = m.epoch_utc
    jd, fr = jday(e.year, e.month, e.day, e.hour, e.minute, e.second + e.microsecond * 1e-6)
    nodes = np.arange(-60.0, 86400.0 + 121, 60.0)
    sun_nodes = astropy_sun_teme_km(m, nodes)

    def shadow(times):
        _, r, _ = sat.sgp4_array(np.full(len(times), jd), fr + times / 86400.0)
        sun = np.stack([np.interp(times, nodes, sun_nodes[:, k]) for k in range(3)], axis=1)
        return _cone_shadow(r, sun)

    theirs = []
    funcs = shadow(t)
    for which, name in ((0, "penumbra"), (1, "umbra")):
        g = funcs[which]
        for k in np.flatnonzero(np.sign(g[:-1]) != np.sign(g[1:])):
            lo, hi = t[k], t[k + 1]
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                inside = shadow(np.array([mid]))[which][0] < 0
                if inside == (g[k] < 0):
                    lo = mid
                else:
                    hi = mid
            theirs.append((f"{name}_{'exit' if g[k] < 0 else 'entry'}", 0.5 * (lo + hi)))
    theirs.sort(key=lambda c: c[1])
    assert len(mine) == len(theirs) >= 4 * 13           # ~14 eclipses in a day
    assert [k for k, _ in mine] == [k for k, _ in theirs]
    gap = np.abs(np.array([a for _, a in mine]) - np.array([b for _, b in theirs]))
    assert gap.max() < 1.0


def _lens_fraction(edge, radius):
    """1 - the area of two discs' overlap / pi: the unit disc, a circle at D = edge + radius."""
    d = edge + radius
    a1 = np.arccos((d * d + 1 - radius**2) / (2 * d))
    a2 = np.arccos((d * d + radius**2 - 1) / (2 * d * radius))
    k = np.sqrt((-d + 1 + radius) * (d + 1 - radius) * (d - 1 + radius) * (d + 1 + radius))
    return 1 - (a1 + radius**2 * a2 - 0.5 * k) / np.pi


@pytest.mark.parametrize("radius", [1.2, 30.0, 240.0])
def test_uniform_visible_fraction_is_the_two_disc_overlap(radius):
    edge = np.linspace(-0.999, 0.999, 41)
    got = visible_fraction(edge, radius)
    assert np.abs(got - _lens_fraction(edge, radius)).max() < 1e-3
    assert visible_fraction(np.array([1.5, -1.5]), radius).tolist() == [1.0, 0.0]


def test_limb_darkened_fraction_is_the_intensity_weighted_share():
    coeffs = (0.37885, 1.25553, -1.70908, 2.19647, -1.59554, 0.47378)
    n = 1500
    x = (np.arange(n) + 0.5) / n * 2 - 1
    px, py = np.meshgrid(x, x)
    inside = px**2 + py**2 < 1
    w = np.where(inside, limb_intensity(np.sqrt(np.clip(1 - px**2 - py**2, 0, 1)), coeffs), 0)
    radius = 30.0
    for edge in (-0.6, 0.0, 0.7):
        hidden = (px - (edge + radius)) ** 2 + py**2 < radius**2
        brute = w[~hidden].sum() / w.sum()
        assert visible_fraction(edge, radius, coeffs)[0] == pytest.approx(brute, abs=1e-3)
    # limb darkening dims the limb: a thin cut hides less power than its area share
    assert visible_fraction(0.9, radius, coeffs)[0] > _lens_fraction(0.9, radius)
