"""An independent wave-optics reference for the renderer's diffraction (numpy, no Mitsuba).

The lens is traced exactly in its meridional plane (the cylinder's circle and the flat
face, Snell's law in vector form, the optical path length of every ray from one incoming
plane wave), not through the renderer's mesh; the phase comes from the path lengths, not
from the rays' directions as in :mod:`render.diffraction`; the field is propagated by
the Huygens-Fresnel integral (every exit point a cylindrical wavelet) or handed to an
outside package (hcipy) as a pupil.
"""

from __future__ import annotations

import numpy as np

from scenes.optics import fresnel_transmittance


def _refract(d, normal, eta):
    """Snell: unit rows d (N, 2) through a face whose unit normals face the incoming ray."""
    cos_i = -(d * normal).sum(1, keepdims=True)
    k = 1.0 - eta**2 * (1.0 - cos_i**2)
    return eta * d + (eta * cos_i - np.sqrt(k)) * normal, cos_i[:, 0]


def trace(geom, index: float, stage_rad: float, a_mm: np.ndarray):
    """Rays of the plane wave from stage angle ``stage_rad`` through the stop at ``a_mm``.

    Returns exit points on the flat face (N, 2) as (x, z), exit directions (N, 2), the
    optical path from the common wavefront (mm) and the Fresnel transmittance.
    """
    k = np.array([np.sin(stage_rad), -np.cos(stage_rad)])
    stop = np.stack([a_mm, np.full_like(a_mm, geom.rim_z_mm)], 1)
    top = np.array([0.0, geom.vertex_z_mm + 1.0])
    start = stop - k * ((stop - top) @ k)[:, None]         # on one wavefront
    centre = np.array([0.0, geom.centre_z_mm])
    # the cylinder: |start + t k - centre| = R, the upper root
    oc = start - centre
    b = oc @ k
    t1 = -b - np.sqrt(b**2 - ((oc**2).sum(1) - geom.radius_mm**2))
    p1 = start + t1[:, None] * k
    n1 = (p1 - centre) / geom.radius_mm
    d1, cos1 = _refract(np.broadcast_to(k, p1.shape), n1, 1.0 / index)
    t2 = (geom.flat_z_mm - p1[:, 1]) / d1[:, 1]
    p2 = p1 + t2[:, None] * d1
    n2 = np.broadcast_to(np.array([0.0, 1.0]), p2.shape)   # facing the ray inside
    d2, cos2 = _refract(d1, n2, index)
    opl = t1 + index * t2
    return p2, d2, opl, fresnel_transmittance(cos1, index) * fresnel_transmittance(cos2,
                                                                                 1 / index)


def landing(exit_p, exit_d, z_mm: float = 0.0):
    """Where rays meet the plane z (the CCD): x (mm)."""
    return exit_p[:, 0] + (z_mm - exit_p[:, 1]) * exit_d[:, 0] / exit_d[:, 1]


def pupil_for_hcipy(geom, index: float, stage_rad: float, wavelength_mm: float,
                    n_rays: int = 8192):
    """The exit wave as a pupil over s = x-direction cosine towards the chief landing.

    Returns (s (n,), complex field (n,) on a uniform s grid, chief landing x (mm)).
    The phase is k (optical path + |P0 - E|): the wavelet from each exit point E to the
    chief ray's landing P0, exact.
    """
    a = (np.arange(n_rays) + 0.5) / n_rays * geom.aperture_mm - geom.aperture_mm / 2
    p, _, opl, t = trace(geom, index, stage_rad, a)
    pc, dc, _, _ = trace(geom, index, stage_rad, np.array([0.0]))
    x0 = landing(pc, dc)[0]
    ref = np.array([x0, 0.0])
    r = np.linalg.norm(ref - p, axis=1)
    s = (ref[0] - p[:, 0]) / r
    phase = 2 * np.pi / wavelength_mm * (opl + r)
    density = t / np.abs(np.gradient(s))
    order = np.argsort(s)
    s, phase, density = s[order], phase[order], density[order]
    grid = np.linspace(s[0], s[-1], n_rays)
    field = np.sqrt(np.interp(grid, s, density)) * np.exp(1j * np.interp(grid, s, phase))
    return grid, field, x0


def huygens_intensity(geom, index: float, stage_rad: float, wavelength_mm: float,
                      x_mm: np.ndarray, n_rays: int = 1024) -> np.ndarray:
    """Intensity on the CCD (z = 0) at ``x_mm`` from one plane wave, by the Huygens-Fresnel
    integral over the exit face (Rayleigh-Sommerfeld's first form in two dimensions, far
    from the face: U(P) = lambda^-1/2 int U(E) cos theta_r exp(i k (L + r)) / sqrt(r) dxi,
    theta_r between the face's normal and E -> P, |U(E)|^2 the wave's intensity there:
    its power per unit length of the face over the cosine of its rays).
    """
    a = (np.arange(n_rays) + 0.5) / n_rays * geom.aperture_mm - geom.aperture_mm / 2
    p, d, opl, t = trace(geom, index, stage_rad, a)
    dxi = np.abs(np.gradient(p[:, 0]))
    amp = np.sqrt(t * (geom.aperture_mm / n_rays) / dxi / np.abs(d[:, 1]))
    k = 2 * np.pi / wavelength_mm
    mid = len(opl) // 2
    out = np.empty(len(x_mm))
    for lo in range(0, len(x_mm), 256):
        xs = x_mm[lo: lo + 256, None]
        r = np.hypot(xs - p[None, :, 0], p[None, :, 1])
        wave = amp * dxi * (p[None, :, 1] / r) / np.sqrt(r) \
            * np.exp(1j * k * ((opl + r) - (opl[mid] + r[:, mid: mid + 1])))
        out[lo: lo + 256] = np.abs(wave.sum(1)) ** 2
    return out / wavelength_mm


def disc_profile(scene, n_psi: int, n_chord: int = 32):
    """The disc along the measuring axis: midpoints psi (p_x = sin psi) and the weights
    of sum_psi w f(p_x) = int dp_x int dp_y L(p) dOmega / (dp_x dp_y) f(p_x) (W m^-2 nm^-1).

    Notes
    -----
    The radiance L0 I(mu) with mu^2 = (1 - |p|^2) / (1 + tan^2 R |p|^2) and dOmega /
    (dp_x dp_y) = tan^2 R / (1 + tan^2 R |p|^2)^(3/2) (the gnomonic plane, exact); the
    chord p_y = sqrt(1 - p_x^2) sin phi, so both integrands are smooth in psi and phi.
    """
    from scenes import sun

    semi, coeffs, irradiance = scene.source_disc
    tr = np.tan(semi)
    l0 = sun.central_radiance(irradiance, semi, coeffs)
    psi = ((np.arange(n_psi) + 0.5) / n_psi - 0.5) * np.pi    # midpoints: the image of
    wpsi = np.full(n_psi, np.pi / n_psi)                     # each a shifted LSF
    phi, wphi = np.polynomial.legendre.leggauss(n_chord)
    phi, wphi = phi * np.pi / 2, wphi * np.pi / 2
    px = np.sin(psi)[:, None]
    half = np.sqrt(1 - px**2)
    py = half * np.sin(phi)[None, :]
    p2 = px**2 + py**2
    mu = np.sqrt(np.clip((1 - p2) / (1 + tr**2 * p2), 0, None))
    dens = l0 * sun.limb_intensity(mu, coeffs) * tr**2 / (1 + tr**2 * p2) ** 1.5
    chord = (dens * half * np.cos(phi)[None, :] * wphi[None, :]).sum(1)
    return psi, wpsi * np.cos(psi) * chord, tr


def huygens_strip(scene, geom, index: float, stage_rad: float, wavelength_mm: float,
                  pixels: np.ndarray, n_psi: int = 320, n_rays: int = 512,
                  step_mm: float = 0.75e-3) -> np.ndarray:
    """The Sun's strip (pixel-averaged irradiance, W m^-2 nm^-1) on ``pixels`` (consecutive):
    the incoherent sum over the disc's directions of each plane wave's Huygens-Fresnel
    image (:func:`huygens_intensity`), each weighted by its radiance, solid angle and
    cosine, averaged over the midpoints of equal parts (at most ``step_mm``) of each pixel."""
    pitch = scene.ccd.pitch_um * 1e-3
    n = scene.ccd.n_pixels
    per = int(np.ceil(pitch / step_mm))
    m = per * len(pixels)
    lo = (pixels[0] - n / 2) * pitch
    x = lo + (np.arange(m) + 0.5) * (pitch / per)
    psi, w, tr = disc_profile(scene, n_psi)
    total = np.zeros(m)
    for p, wk in zip(np.sin(psi), w, strict=True):
        theta = stage_rad - np.arctan(tr * p)
        total += wk * np.cos(theta) * huygens_intensity(geom, index, theta, wavelength_mm,
                                                        x, n_rays)
    return total.reshape(len(pixels), per).mean(1)


def hcipy_lsf(geom, index: float, stage_rad: float, wavelength_mm: float,
              offsets_mm: np.ndarray) -> np.ndarray:
    """The LSF at ``offsets_mm`` from the chief ray's landing, by hcipy's Fraunhofer
    propagator from the independent pupil (:func:`pupil_for_hcipy`), peak-normalised.

    Notes
    -----
    hcipy's focal field is int E(q) exp(-2 pi i q x / (lambda F)) dq, so the pupil on
    q = -s F gives int E exp(i k s x) ds, the renderer's form (F is arbitrary).
    """
    import warnings

    import hcipy

    s, field, _ = pupil_for_hcipy(geom, index, stage_rad, wavelength_mm)
    focal = 100.0
    q, field = -s[::-1] * focal, field[::-1]
    pupil = hcipy.make_uniform_grid([len(q)], [q[-1] - q[0] + (q[1] - q[0])],
                                    center=0.5 * (q[0] + q[-1]))
    with warnings.catch_warnings():     # an unstructured focal grid has no cell weights
        warnings.simplefilter("ignore", UserWarning)
        out = hcipy.CartesianGrid(hcipy.UnstructuredCoords([np.asarray(offsets_mm, float)]))
        prop = hcipy.FraunhoferPropagator(pupil, out, focal_length=focal)
        power = np.asarray(prop.forward(hcipy.Wavefront(hcipy.Field(field, pupil),
                                                        wavelength_mm)).power)
    return power / power.max()


def fwhm(values: np.ndarray, step: float) -> float:
    """Full width at half maximum of a sampled peak (linear interpolation at each side)."""
    v = np.asarray(values, float) / np.max(values)
    top = int(np.argmax(v))
    lo = top - np.argmax(v[top::-1] < 0.5)
    hi = top + np.argmax(v[top:] < 0.5)
    left = lo + (0.5 - v[lo]) / (v[lo + 1] - v[lo])
    right = hi - 1 + (v[hi - 1] - 0.5) / (v[hi - 1] - v[hi])
    return float((right - left) * step)
