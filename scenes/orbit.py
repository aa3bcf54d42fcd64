"""Orbit, Sun, attitude and eclipse geometry of a mission: pure numpy on arrays of time.

Every vector is in TEME (SGP4's frame: the true equator and mean equinox of date), km
and km/s; times are seconds after the mission's epoch. The satellite comes from SGP4
(``sgp4``) or a two-body Kepler orbit, the Sun from astropy's built-in ephemeris
(``get_sun``, VSOP87 through ERFA; nothing downloaded) carried into TEME by astropy's own
frame transformation, at nodes every :data:`SUN_NODE_S` and a cubic spline between them
(the Sun moves ~1 deg a day: the spline's error is far below a milliarcsecond).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scenes import sun as sunlib
from scenes.mission import EARTH_RADIUS_KM, Mission

#: The Earth's gravitational parameter (km^3 s^-2), WGS-84 (the Kepler orbit's).
EARTH_MU_KM3_S2 = 398600.4418
#: The astronomical unit (km), IAU 2012 (exact).
AU_KM = 149597870.7
#: The Sun is computed by astropy at nodes this far apart (s), splined between.
SUN_NODE_S = 600.0


def satellite_teme_km(mission: Mission, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The satellite's position (n, 3) km and velocity (n, 3) km/s at ``t_s``.

    Raises
    ------
    ValueError
        SGP4 fails at some time (a decayed orbit), naming the time.
    """
    t = np.asarray(t_s, dtype=float)
    orbit = mission.orbit
    if orbit.tle is None:
        return _kepler(orbit, t)
    from sgp4.api import Satrec, jday

    sat = Satrec.twoline2rv(*orbit.tle)
    e = mission.epoch_utc
    jd, fr = jday(e.year, e.month, e.day, e.hour, e.minute, e.second + e.microsecond * 1e-6)
    err, r, v = sat.sgp4_array(np.full(t.shape, jd), fr + t / 86400.0)
    if err.any():
        k = int(np.argmax(err != 0))
        raise ValueError(f"mission.orbit.tle: SGP4 fails {t[k]:.0f} s after the epoch "
                         f"(error {int(err[k])})")
    return r, v


def _kepler(orbit, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two-body position and velocity.

    Notes
    -----
    M = M0 + n t with n = sqrt(mu / a^3); Kepler's equation E - e sin E = M by Newton's
    method; in the perifocal frame r = a (cos E - e, sqrt(1 - e^2) sin E), v = n a^2 / r
    (-sin E, sqrt(1 - e^2) cos E); then R_z(Omega) R_x(i) R_z(omega).
    """
    a, e = orbit.semi_major_axis_km, orbit.eccentricity
    n = math.sqrt(EARTH_MU_KM3_S2 / a**3)
    m = np.deg2rad(orbit.mean_anomaly_deg) + n * t
    big_e = m.copy()
    for _ in range(30):
        big_e -= (big_e - e * np.sin(big_e) - m) / (1 - e * np.cos(big_e))
    ce, se, q = np.cos(big_e), np.sin(big_e), math.sqrt(1 - e * e)
    dist = a * (1 - e * ce)
    pos = np.stack([a * (ce - e), a * q * se, np.zeros_like(t)], axis=-1)
    vel = np.stack([-se, q * ce, np.zeros_like(t)], axis=-1) * (n * a * a / dist)[:, None]
    rot = _rz(np.deg2rad(orbit.raan_deg)) @ _rx(np.deg2rad(orbit.inclination_deg)) \
        @ _rz(np.deg2rad(orbit.arg_perigee_deg))
    return pos @ rot.T, vel @ rot.T


def _rz(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rx(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def sun_track(mission: Mission, t_s: np.ndarray):
    """The Sun's geocentric position as a function of time over ``t_s``'s span (a cubic
    spline through astropy's Sun at nodes :data:`SUN_NODE_S` apart): t -> (n, 3) km."""
    from scipy.interpolate import CubicSpline

    t = np.asarray(t_s, dtype=float)
    lo, hi = float(t.min()) - SUN_NODE_S, float(t.max()) + SUN_NODE_S
    nodes = np.linspace(lo, hi, max(4, int(np.ceil((hi - lo) / SUN_NODE_S)) + 1))
    return CubicSpline(nodes, astropy_sun_teme_km(mission, nodes), axis=0)


def sun_teme_km(mission: Mission, t_s: np.ndarray) -> np.ndarray:
    """The Sun's geocentric position (n, 3) km at ``t_s``: astropy's apparent Sun, in TEME."""
    return sun_track(mission, t_s)(np.asarray(t_s, dtype=float))


def astropy_sun_teme_km(mission: Mission, t_s: np.ndarray) -> np.ndarray:
    """astropy's Sun (``get_sun``, its built-in ephemeris) in its TEME frame, (n, 3) km,
    with IERS downloads off (the bundled tables; past them astropy extrapolates)."""
    import warnings

    import astropy.units as u
    from astropy.coordinates import TEME, get_sun
    from astropy.time import Time
    from astropy.utils import iers

    with iers.conf.set_temp("auto_download", False), warnings.catch_warnings():
        warnings.simplefilter("ignore")       # "predictive values", "leap seconds expired"
        times = Time(mission.epoch_utc) + np.asarray(t_s, dtype=float) * u.s
        teme = get_sun(times).transform_to(TEME(obstime=times))
        return teme.cartesian.xyz.to_value(u.km).T


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _rotate(v: np.ndarray, axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues: each v (n, 3) turned by ``angle`` (n,) about the unit ``axis`` (3,)."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    return v * c + np.cross(axis, v) * s + np.outer(v @ axis, axis) * (1 - c)


def _taking(u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The smallest rotation matrix taking the unit vector u to the unit vector w."""
    k, c = np.cross(u, w), float(u @ w)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + kx + kx @ kx / (1 + c)


def held_sun_direction(offset_deg: float, cross_offset_deg: float) -> np.ndarray:
    """The Sun's unit vector in the head's frame at stage angles (a, b) in degrees.

    Notes
    -----
    The stage convention of :func:`render.sun.sun_direction`: (-tan a, -tan b, 1) / norm.
    """
    a, b = math.radians(offset_deg), math.radians(cross_offset_deg)
    c = np.array([-math.tan(a), -math.tan(b), 1.0])
    return c / np.linalg.norm(c)


def to_head(mission: Mission, t_s: np.ndarray, r_km: np.ndarray, v_km_s: np.ndarray,
            sun_km: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Inertial ``vectors`` (n, 3) in the sensor head's frame at each time, (n, 3).

    Notes
    -----
    Sun-pointing: the basis B (z_B the Sun seen from the satellite, y_B the orbit's
    normal h = r x v made perpendicular to it, x_B = y_B x z_B) turned by the smallest
    rotation Q taking z to the held Sun direction. Tumble: that attitude at t = 0, then
    the head turned by omega t about its axis A (fixed in inertial space), so a fixed
    vector reads R(A, -omega t) Q B v. Nadir: body z = -r/|r|, y = -h/|h|, x = y x z; the
    head's axes in the body are the columns of R_z(yaw) R_y(pitch) R_x(roll).
    """
    att = mission.attitude
    if att.mode == "nadir":
        z, y = -_unit(r_km), -_unit(np.cross(r_km, v_km_s))
        body = np.stack([np.cross(y, z), y, z], axis=1)          # rows: body axes
        m = mission.mounting
        mount = _rz(math.radians(m.yaw_deg)) @ _ry(math.radians(m.pitch_deg)) \
            @ _rx(math.radians(m.roll_deg))
        return np.einsum("ji,njk,nk->ni", mount, body, vectors)
    if att.mode == "tumble":                                    # the epoch's, then turning
        r0, v0 = satellite_teme_km(mission, np.zeros(1))
        basis = np.broadcast_to(_sun_basis(r0, v0, sun_teme_km(mission, np.zeros(1))),
                                (len(vectors), 3, 3))
    else:
        basis = _sun_basis(r_km, v_km_s, sun_km)
    q = _taking(np.array([0.0, 0.0, 1.0]),
                held_sun_direction(att.offset_deg, att.cross_offset_deg))
    head = np.einsum("ij,njk,nk->ni", q, basis, vectors)
    if att.mode == "tumble":
        axis = np.asarray(att.tumble_axis, dtype=float)
        head = _rotate(head, axis / np.linalg.norm(axis),
                       -np.deg2rad(att.tumble_rate_deg_s) * np.asarray(t_s, dtype=float))
    return head


def _sun_basis(r_km, v_km_s, sun_km) -> np.ndarray:
    """Rows x_B, y_B, z_B (n, 3, 3): z_B the Sun from the satellite, y_B the orbit normal."""
    s = _unit(sun_km - r_km)
    normal = _unit(np.cross(r_km, v_km_s))
    y = _unit(normal - np.sum(normal * s, axis=1, keepdims=True) * s)
    return np.stack([np.cross(y, s), y, s], axis=1)


def stage_angles_rad(head: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The stage angles (a, b) of head-frame directions: a = atan2(-x, z), b = atan2(-y, z)."""
    return np.arctan2(-head[:, 0], head[:, 2]), np.arctan2(-head[:, 1], head[:, 2])


@dataclass(frozen=True)
class Occultation:
    """The Earth against the Sun's disc at each time, in the Sun's disc radii.

    Attributes
    ----------
    sun_semidiameter_rad : R, the Sun's angular radius from the satellite
    earth_radius_rad : rho, the Earth's (with ``mission.atmosphere_km``)
    separation_rad : the angle between their centres
    edge : (s - rho) / R, the Earth's limb's distance from the Sun's centre (disc radii;
        1 first contact, -1 second, below -1 total)
    radius : tan(rho) / R, the limb's circle in the Sun's tangent plane (disc radii)

    Notes
    -----
    The limb is a small circle of angular radius rho; its geodesic curvature is cot rho,
    so across the Sun's disc it is the plane circle of radius tan rho (disc radii:
    tan rho / R) whose nearest point lies at ``edge``: a straight edge as rho -> 90 deg.
    """

    sun_semidiameter_rad: np.ndarray
    earth_radius_rad: np.ndarray
    separation_rad: np.ndarray
    edge: np.ndarray
    radius: np.ndarray


def occultation(mission: Mission, r_km: np.ndarray, sun_km: np.ndarray,
                shell_km: float | None = None) -> Occultation:
    """The Earth's limb against the Sun seen from ``r_km`` (n, 3) with the Sun at ``sun_km``;
    the limb the shell ``shell_km`` above the radius (default ``mission.atmosphere_km``)."""
    to_sun = sun_km - r_km
    dist = np.linalg.norm(r_km, axis=1)
    big_r = np.array([sunlib.semidiameter_rad(d / AU_KM)
                      for d in np.linalg.norm(to_sun, axis=1)])
    shell = mission.atmosphere_km if shell_km is None else shell_km
    rho = np.arcsin(np.clip((EARTH_RADIUS_KM + shell) / dist, -1, 1))
    cross = np.linalg.norm(np.cross(to_sun, -r_km), axis=1)
    sep = np.arctan2(cross, np.sum(to_sun * -r_km, axis=1))
    return Occultation(big_r, rho, sep, (sep - rho) / big_r, np.tan(rho) / big_r)


def visible_fraction(edge, radius, limb_coefficients=(1.0,), nodes: int = 256,
                     transmission=None) -> np.ndarray:
    """The share of the disc's power not behind the limb (1 whole, 0 total), intensity-weighted.

    Parameters
    ----------
    edge, radius : arrays
        :class:`Occultation`'s (disc radii).
    limb_coefficients : a_k of I(mu)/I(1) = sum_k a_k mu^k ((1,): a uniform disc)
    transmission : callable, optional
        u (n, ...) disc radii beyond the limb, row k the step k -> the rays' transmission
        (:func:`scenes.atmosphere.transmission`); None: the limb alone (opaque).

    Notes
    -----
    With the occulting circle's centre at D = edge + radius, the ring of radius r on the
    disc is hidden over the angle 2 alpha(r), cos alpha = (r^2 + D^2 - radius^2) / (2 r D)
    (written r^2 + edge (2 radius + edge) to keep its digits), so

        1 - f = int_0^1 I(mu(r)) r 2 alpha(r) dr / (2 pi int_0^1 I(mu(r)) r dr),

    mu = sqrt(1 - r^2). The integral is cut at r = |edge|, where alpha has a square-root
    kink, and each piece is Gauss-Legendre in t with r = lo + (hi - lo) t^2. With a
    transmission T the ring's visible arc is weighted by it: 1 - alpha / pi becomes
    int_alpha^pi T(u(phi)) dphi / pi (Gauss-Legendre in phi), u = (q^2 - radius^2) /
    (q + radius) the point's distance beyond the limb, q^2 = r^2 + D^2 - 2 r D cos phi.
    """
    edge = np.atleast_1d(np.asarray(edge, dtype=float))
    radius = np.broadcast_to(np.asarray(radius, dtype=float), edge.shape)
    x, w = np.polynomial.legendre.leggauss(nodes)
    t, tw = 0.5 * (x + 1), 0.5 * w
    cut = np.clip(np.abs(edge), 0.0, 1.0)[:, None]
    pieces = []
    for lo, hi in ((np.zeros_like(cut), cut), (cut, np.ones_like(cut))):
        r = lo + (hi - lo) * t * t
        pieces.append((r, tw * 2 * t * (hi - lo)))
    r = np.concatenate([p[0] for p in pieces], axis=1)
    dr = np.concatenate([p[1] for p in pieces], axis=1)
    big_d = (edge + radius)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        cos_a = (r * r + edge[:, None] * (2 * radius[:, None] + edge[:, None])) / (2 * r * big_d)
    alpha = np.arccos(np.clip(np.nan_to_num(cos_a, nan=1.0, posinf=1.0, neginf=-1.0), -1, 1))
    weight = sunlib.limb_intensity(np.sqrt(np.clip(1 - r * r, 0, None)), limb_coefficients) \
        * r * dr
    if transmission is None:
        hidden = np.sum(weight * alpha, axis=1) / (np.pi * np.sum(weight, axis=1))
    else:
        xg, wg = np.polynomial.legendre.leggauss(32)
        phi = alpha[..., None] + (np.pi - alpha[..., None]) * 0.5 * (xg + 1)
        q2_r2 = (r * r + edge[:, None] * (2 * radius[:, None] + edge[:, None]))[..., None] \
            - 2 * (r * big_d)[..., None] * np.cos(phi)
        u = q2_r2 / (np.sqrt(np.maximum(q2_r2 + radius[:, None, None] ** 2, 0)) +
                     radius[:, None, None])
        arc = 0.5 * (np.pi - alpha) * np.sum(wg * transmission(u), axis=-1)
        hidden = 1.0 - np.sum(weight * arc, axis=1) / (np.pi * np.sum(weight, axis=1))
    # beyond the contacts the answer is exact (the quadrature's rounding would leave 1e-16)
    whole = edge >= 1 if transmission is None else np.zeros(edge.shape, bool)
    return np.where(whole, 1.0, np.where(edge <= -1, 0.0, np.clip(1.0 - hidden, 0, 1)))


def contact_times(edge_of, t_s: np.ndarray, edge: np.ndarray) -> list[tuple[str, float]]:
    """Where the limb's ``edge`` crosses +1 (penumbra) and -1 (umbra), refined (s).

    ``edge_of(t)`` evaluates the edge at any times (a vectorised function); ``edge`` is
    its value at ``t_s``. Each sign change of edge - 1 or edge + 1 between samples is
    refined by Brent's method to 1 ms. Returns (kind, t) sorted by time, kind one of
    ``penumbra_entry``, ``umbra_entry``, ``umbra_exit``, ``penumbra_exit``.
    """
    from scipy.optimize import brentq

    out = []
    for level, name in ((1.0, "penumbra"), (-1.0, "umbra")):
        g = edge - level
        for k in np.flatnonzero(np.sign(g[:-1]) * np.sign(g[1:]) < 0):
            when = brentq(lambda x, at=level: float(edge_of(np.array([x]))[0]) - at,
                          float(t_s[k]), float(t_s[k + 1]), xtol=1e-3)
            out.append((f"{name}_{'entry' if g[k] > 0 else 'exit'}", float(when)))
    return sorted(out, key=lambda e: e[1])
