"""Stray light: the face programs besides the image, and the Earth's disc as a source.

A face program is the list of (face, lobe) events a path goes through: "front" and
"back" (the lens's curved and flat faces), "wtop" and "wbot" (the CCD window's), "ccd"
(the CCD's surface), "housing" (a wall); lobes "T" transmit, "R" reflect, "D" diffuse.
Every program but the image's stays Monte Carlo (:class:`render.tracer.StripTracer`).
"""

from __future__ import annotations

import numpy as np

from render.variant import mitsuba

#: Face events of the image-forming path and of the lens's two-bounce ghost; with a CCD
#: window, the plate's faces, and the two ghosts the CCD's reflection makes with it.
DIRECT = (("front", "T"), ("back", "T"))
GHOST = (("front", "T"), ("back", "R"), ("front", "R"), ("back", "T"))
THROUGH_WINDOW = (("wtop", "T"), ("wbot", "T"))
HOUSING = (("ccd", "R"), ("housing", "D"))
WINDOW_GHOSTS = ((("ccd", "R"), ("wbot", "R")),
                 (("ccd", "R"), ("wbot", "T"), ("wtop", "R"), ("wbot", "T")))


def stray_needs_rng(programs) -> bool:
    """Whether a program has a diffuse event (it draws independent numbers)."""
    return any(lobe == "D" for program in programs for _, lobe in program)


def face_programs(stray) -> list[tuple]:
    """The face programs a scene's stray-light settings ask for; the image's first."""
    window = THROUGH_WINDOW if stray.ccd_window else ()
    programs = [DIRECT + window]
    if stray.lens_ghosts:
        programs.append(GHOST + window)
    if stray.window_ghosts:
        programs += [DIRECT + window + ghost for ghost in WINDOW_GHOSTS]
    if stray.ccd_lens_ghost:
        up = tuple(reversed(window))       # the same plate, crossed upwards
        programs.append(DIRECT + window + (("ccd", "R"),) + up + (("back", "R"),) + window)
    if stray.housing:
        programs.append(DIRECT + window + HOUSING)
        if stray.ccd_scatter > 0:
            programs.append(DIRECT + window + (("ccd", "D"), ("housing", "D")))
    return programs


def earth_constants(scene, setup) -> dict:
    """Per-sweep constants of the Earth's disc and of its sampling window."""
    st, g = scene.stray, setup.geom
    gamma = np.deg2rad(st.earth_angle_deg)
    half_array = 0.5 * setup.n_pixels * setup.pitch_mm
    return {
        "centre": (float(-np.sin(gamma)), 0.0, float(np.cos(gamma))),
        "cos_radius": float(np.cos(np.deg2rad(st.earth_radius_deg))),
        "radiance": float(st.earth_albedo * scene.sun.spectral_irradiance_w_m2_nm / np.pi),
        "x_window": float((half_array + 0.5 * g.aperture_mm + 1.0) / g.flat_z_mm),
        "y_window": float(0.5 * g.length_mm / g.vertex_z_mm),
        "band_mm": float(scene.ccd.pixel_height_um * 1e-3 + 0.6),
        "pixel_h_mm": float(scene.ccd.pixel_height_um * 1e-3),
    }


#: Floats per frame of an Earth view (:func:`earth_views`): its centre's unit vector,
#: the cosine of its angular radius, the Sun's unit vector (head frame), its distance.
EARTH_VIEW = 8


def earth_views(earth_head_km: np.ndarray, sun_head: np.ndarray) -> np.ndarray:
    """Per-frame Earth geometry (n, :data:`EARTH_VIEW`) from the Earth's centre (n, 3) km
    and the Sun's direction (n, 3), both in the head's frame (a mission's steps).

    Columns: the centre's unit vector, cos rho (sin rho = R_E / d), the Sun's unit vector,
    d / R_E (d the distance to the Earth's centre).
    """
    from scenes.mission import EARTH_RADIUS_KM

    d = np.linalg.norm(earth_head_km, axis=1, keepdims=True)
    ratio = d / EARTH_RADIUS_KM
    sun = sun_head / np.linalg.norm(sun_head, axis=1, keepdims=True)
    return np.hstack([earth_head_km / d, np.sqrt(1 - 1 / ratio**2), sun, ratio])


def earth_in_window(views: np.ndarray, x_window: float, y_window: float,
                    nodes: int = 65) -> np.ndarray:
    """Whether each view's Earth disc may reach the array: (n,) bool, conservative.

    Notes
    -----
    Only directions t = (xi, eta, 1)/|.| with |xi| <= X, |eta| <= Y can reach the array
    (:func:`earth_paths`'s window). On a grid of that window with steps (dxi, deta) every
    direction of the window is within delta = hypot(dxi, deta) / 2 (rad; an angle is never
    larger than its gnomonic distance) of a node, so the disc of angular radius rho meets
    the window only if some node lies within rho + delta of its centre.
    """
    xi, eta = np.meshgrid(np.linspace(-x_window, x_window, nodes),
                          np.linspace(-y_window, y_window, nodes // 4 + 2))
    t = np.stack([xi.ravel(), eta.ravel(), np.ones(xi.size)], axis=1)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    delta = 0.5 * np.hypot(2 * x_window / (nodes - 1), 2 * y_window / (nodes // 4 + 1))
    rho = np.arccos(np.clip(views[:, 3], -1, 1))
    best = np.max(views[:, :3] @ t.T, axis=1)
    return best > np.cos(np.minimum(rho + delta, np.pi))


def _lit(t, view):
    """The cosine of the solar zenith angle (0 at night) at the Earth's point seen along
    t, 0 off the disc: the Lambertian Earth's radiance over albedo E_sun / pi.

    Notes
    -----
    The satellite at the origin, the Earth's centre at d e (in Earth radii, e a unit
    vector), the ray lambda t meets the sphere first at lambda = d b - sqrt(1 - d^2 (1 -
    b^2)), b = t.e (inside the disc b > cos rho); there the outward normal is n = lambda t
    - d e and the Sun at s gives cos z = n.s.
    """
    import drjit as dr

    mi = mitsuba()
    e = mi.Vector3f(view[0:3])
    s = mi.Vector3f(view[4:7])
    b, d = dr.dot(t, e), view[7]
    lam = d * b - dr.sqrt(dr.maximum(1.0 - d * d * (1.0 - b * b), 0.0))
    cos_z = dr.dot(t * lam - e * d, s)
    return dr.select(b > view[3], dr.maximum(cos_z, 0.0), 0.0)


def earth_paths(tracer, f, j, u, shift_buf, view_buf=None):
    """Light from the Earth's disc: bins and weights (per unit band length, like the Sun's).

    ``view_buf`` (per frame, :func:`earth_views`' rows flattened) gives each frame its own
    Earth, lit by the Sun (a Lambertian sphere, radiance albedo E_sun cos z / pi); without
    it the Earth is the scene's fixed uniform disc (``stray.earth_*``).

    Notes
    -----
    The Earth is far off the cylinder's axis, so the Sun's shortcut (paths start at
    y = 0, the band being uniform along y) does not hold: paths start over the lens's
    length and count only where they land on the pixel row (height h). Directions
    t = (xi, eta, 1)/|.| are drawn uniformly in the window that can reach the array
    (|xi| <= X, |eta| <= Y, X from the array's half length over f, Y from the lens's
    half length over its height); the start's y is drawn in a band of height H = h +
    2 margin around the straight line that ends on the row, so dA = D H per path, and
    each path's power is divided by h to read per unit band length.
    """
    mi = mitsuba()
    import drjit as dr

    s, g, e = tracer.setup, tracer.setup.geom, tracer.earth
    per = s.paths_per_frame
    rng = mi.PCG32()
    rng.seed(mi.UInt64(dr.gather(mi.UInt32, shift_buf, f * 3 + 1)) << 32 | mi.UInt64(j),
             mi.UInt64(0x853C49E6748FEA9B))
    xi = (2.0 * u[0] - 1.0) * e["x_window"]
    eta = (2.0 * u[2] - 1.0) * e["y_window"]
    t = dr.normalize(mi.Vector3f(xi, eta, 1.0))
    if view_buf is None:
        centre = mi.Vector3f(*e["centre"])
        radiance = dr.select(dr.dot(t, centre) > e["cos_radius"], e["radiance"], 0.0)
    else:
        view = [dr.gather(mi.Float, view_buf, f * EARTH_VIEW + k) for k in range(EARTH_VIEW)]
        radiance = e["radiance"] * _lit(t, view)
    q = 1.0 + xi * xi + eta * eta           # dOmega = dxi deta / q^(3/2)
    jac = dr.rcp(q * dr.sqrt(q)) * (4.0 * e["x_window"] * e["y_window"])
    k = -t
    a = (u[1] - 0.5) * g.aperture_mm
    y_stop = eta * g.rim_z_mm + (rng.next_float32() - 0.5) * e["band_mm"]
    ray = tracer.stop_ray(k, a, y_stop)
    weight = radiance * jac * -k.z * (g.aperture_mm * e["band_mm"] / per / e["pixel_h_mm"])
    out, transmittance, active = tracer.through_lens(ray, tracer.programs[0])
    t_ccd = -out.o.z / out.d.z
    y_land = out.o.y + t_ccd * out.d.y
    active &= dr.abs(y_land) <= 0.5 * e["pixel_h_mm"]
    return tracer.pixel_bin(out, f, active & (transmittance > 0)), weight * transmittance
