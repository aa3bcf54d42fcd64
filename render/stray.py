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


def earth_paths(tracer, f, j, u, shift_buf):
    """Light from the Earth's disc: bins and weights (per unit band length, like the Sun's).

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
    centre = mi.Vector3f(*e["centre"])
    radiance = dr.select(dr.dot(t, centre) > e["cos_radius"], e["radiance"], 0.0)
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
