"""The atmosphere's extinction of the Sun's rays grazing the Earth's limb (a mission's option).

An exponential atmosphere, extinction coefficient beta(z) = beta0 exp(-z / H) at altitude
z, spherical about the Earth's centre, crossed by straight rays (refraction left out: it
would bend and flatten the disc's image near the limb, which is not modelled). A ray
whose closest approach to the surface (its tangent altitude) is h has the optical depth
of both halves of its path: the satellite and the Sun are outside the atmosphere.

The functions take the array namespace's ``exp`` and ``sqrt`` (numpy's by default) so
that the renderer evaluates the same formula in Dr.Jit (:func:`render.sun.occulted`).
"""

from __future__ import annotations

import numpy as np

from scenes.mission import EARTH_RADIUS_KM

#: The transmission counted as whole beyond this optical depth's tangent altitude: the
#: disc's rays above it are not attenuated by more than this share.
DEPTH_NEGLIGIBLE = 1e-6


def grazing_depth(h_km, beta0_per_km: float, scale_height_km: float, exp=np.exp,
                  sqrt=np.sqrt):
    """The optical depth of a straight ray of tangent altitude ``h_km`` (>= 0) through the
    whole atmosphere.

    Notes
    -----
    With r0 = R_E + h and s the distance along the ray from the tangent point,

        tau = 2 int_0^inf beta0 exp(-(sqrt(r0^2 + s^2) - R_E) / H) ds
            = 2 beta0 exp(-h / H) H Ch(x),  x = r0 / H,

    Ch(x) = x e^x K_1(x) Chapman's function at a 90 deg zenith angle (s = r0 sinh u turns
    the integral into K_1's). For the Earth x ~ 800, where its asymptotic series
    Ch(x) = sqrt(pi x / 2) (1 + 3 / (8 x) - 15 / (128 x^2) + ...) has its next term below
    1e-8 (tested against a direct integral, and scipy's K_1).
    """
    x = (EARTH_RADIUS_KM + h_km) / scale_height_km
    chapman = sqrt(0.5 * np.pi * x) * (1.0 + 0.375 / x - 0.1171875 / (x * x))
    return 2.0 * beta0_per_km * scale_height_km * chapman * exp(-h_km / scale_height_km)


def negligible_altitude_km(beta0_per_km: float, scale_height_km: float) -> float:
    """The tangent altitude above which the depth is below :data:`DEPTH_NEGLIGIBLE` (km)."""
    from scipy.optimize import brentq

    if beta0_per_km <= 0:
        return 0.0
    f = lambda h: float(np.log(grazing_depth(h, beta0_per_km, scale_height_km))  # noqa: E731
                        - np.log(DEPTH_NEGLIGIBLE))
    if f(0.0) <= 0:
        return 0.0
    return brentq(f, 0.0, 200.0 * scale_height_km, xtol=1e-6)


def tangent_altitude_km(u, distance_km, earth_radius_rad, sun_semidiameter_rad, sin=np.sin):
    """The tangent altitude of the ray to a disc point ``u`` disc radii beyond the occulting
    limb (the opaque shell's circle, :class:`scenes.orbit.Occultation`).

    Notes
    -----
    The point lies at the angle theta = rho + R u from the Earth's centre (rho the
    shell's angular radius, R the Sun's: the local, first-order reading of the limb's
    plane circle); the ray passes the centre at d sin theta, so h = d sin theta - R_E.
    """
    return distance_km * sin(earth_radius_rad + sun_semidiameter_rad * u) - EARTH_RADIUS_KM


def transmission(u, distance_km, earth_radius_rad, sun_semidiameter_rad,
                 beta0_per_km: float, scale_height_km: float):
    """exp(-tau) of the disc's rays ``u`` disc radii beyond the limb (numpy)."""
    h = np.maximum(tangent_altitude_km(u, distance_km, earth_radius_rad,
                                       sun_semidiameter_rad), 0.0)
    return np.exp(-grazing_depth(h, beta0_per_km, scale_height_km))
