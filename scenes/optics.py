"""Glass dispersion and the first-order and exact meridional optics of a plano-convex
cylindrical lens, in pure numpy.

Lengths are in millimetres, wavelengths in nanometres, angles in radians.
The lens's curved face looks at the Sun (+z), its flat face at the CCD; light travels
towards -z. These functions resolve a scene (lens radius from focal length, CCD at best
focus); the renderer then traces the same lens as a Mitsuba mesh.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: SCHOTT N-BK7 Sellmeier coefficients: B (dimensionless) and C (um^2).
N_BK7_B = (1.03961212, 0.231792344, 1.01046945)
N_BK7_C_UM2 = (0.00600069867, 0.0200179144, 103.560653)

GLASSES = {"N-BK7": (N_BK7_B, N_BK7_C_UM2)}


def sellmeier_index(wavelength_nm, b=N_BK7_B, c_um2=N_BK7_C_UM2):
    """Refractive index from the Sellmeier equation.

    Parameters
    ----------
    wavelength_nm : float or array
        Vacuum wavelength in nm.
    b, c_um2 : sequence of 3 floats
        Sellmeier coefficients (C in um^2).

    Notes
    -----
    n^2 - 1 = sum_k B_k lambda^2 / (lambda^2 - C_k), lambda in um.
    """
    lam2 = (np.asarray(wavelength_nm, dtype=float) * 1e-3) ** 2
    n2 = 1.0 + sum(bk * lam2 / (lam2 - ck) for bk, ck in zip(b, c_um2, strict=True))
    return np.sqrt(n2)


def glass_index(glass: str, wavelength_nm, ext_index: float = 1.0, melt_offset: float = 0.0):
    """Index of a named glass relative to the surrounding medium (dimensionless).

    Notes
    -----
    n_rel = (n_Sellmeier(lambda) + Delta n_melt) / n_medium: a melt's deviation from the
    catalogue, Delta n_melt, taken as the same at every wavelength (the Abbe number's
    standard tolerance, +-0.8 %, would move n(700 nm) - n_d by up to 3e-5: left out).
    """
    b, c = GLASSES[glass]
    return (sellmeier_index(wavelength_nm, b, c) + melt_offset) / ext_index


def plano_convex_radius_mm(focal_length_mm: float, index: float) -> float:
    """Radius of curvature (mm) of a plano-convex lens of given effective focal length.

    Notes
    -----
    With one flat face the thick-lens power is that of the curved face alone,
    1/f = (n - 1)/R, whatever the thickness.
    """
    return focal_length_mm * (index - 1.0)


def sag_mm(radius_mm: float, half_aperture_mm: float) -> float:
    """Sag (mm) of a circular face of radius R at height h: R - sqrt(R^2 - h^2)."""
    return radius_mm - np.sqrt(radius_mm**2 - half_aperture_mm**2)


def paraxial_back_focal_distance_mm(focal_length_mm: float, thickness_mm: float,
                                    index: float) -> float:
    """Flat face to paraxial focus (mm): BFD = f - t/n, plano-convex lens, curved side first."""
    return focal_length_mm - thickness_mm / index


def normal_transmittance(index: float, faces: int = 2) -> float:
    """Power transmittance at normal incidence through ``faces`` uncoated faces of a glass
    of relative ``index``: (1 - ((n - 1) / (n + 1))^2)^faces (no absorption)."""
    return (1.0 - ((index - 1.0) / (index + 1.0)) ** 2) ** faces


def fresnel_transmittance(cos_i, eta):
    """Unpolarised Fresnel power transmittance at a dielectric interface.

    Parameters
    ----------
    cos_i : array
        Cosine of the incidence angle (> 0).
    eta : float
        Index of the far medium over the near one.
    """
    cos_i = np.asarray(cos_i, dtype=float)
    sin_t2 = (1.0 - cos_i**2) / eta**2
    cos_t = np.sqrt(np.clip(1.0 - sin_t2, 0.0, None))
    rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    t = 1.0 - 0.5 * (rs**2 + rp**2)
    return np.where(sin_t2 < 1.0, t, 0.0)


@dataclass(frozen=True)
class MeridionalFan:
    """An on-axis collimated fan traced exactly through the lens.

    Attributes
    ----------
    x_flat_mm : heights where the rays leave the flat face (mm)
    slope : dx/dz of the exiting rays (dimensionless, per mm travelled towards -z)
    weight : Fresnel transmittance of both faces times the aperture weight
    """

    x_flat_mm: np.ndarray
    slope: np.ndarray
    weight: np.ndarray


def trace_on_axis_fan(radius_mm: float, thickness_mm: float, aperture_mm: float,
                      index: float, n_rays: int = 4001) -> MeridionalFan:
    """Exact meridional trace of an on-axis collimated beam filling the aperture.

    The curved face has its vertex at z = thickness and its centre of curvature at
    z = thickness - R; the flat face is z = 0. Rays arrive along -z at heights h
    spread uniformly (midpoint rule) over the aperture.
    """
    h = (np.arange(n_rays) + 0.5) / n_rays * aperture_mm - aperture_mm / 2
    z_centre = thickness_mm - radius_mm
    z1 = z_centre + np.sqrt(radius_mm**2 - h**2)          # hit on the curved face
    normal = np.stack([h, z1 - z_centre]) / radius_mm       # outward normal
    d_in = np.array([0.0, -1.0])[:, None] * np.ones_like(h)
    cos_i = -(normal * d_in).sum(0)
    d1 = _refract(d_in, normal, cos_i, 1.0 / index)
    t1 = fresnel_transmittance(cos_i, index)
    # to the flat face z = 0
    s = -z1 / d1[1]
    x2 = h + s * d1[0]
    n2 = np.array([0.0, -1.0])[:, None] * np.ones_like(h)
    cos_i2 = (n2 * d1).sum(0)
    d2 = _refract(d1, -n2, cos_i2, index)
    t2 = fresnel_transmittance(cos_i2, 1.0 / index)
    return MeridionalFan(x_flat_mm=x2, slope=d2[0] / d2[1], weight=t1 * t2)


def _refract(d, n_facing, cos_i, eta_ratio):
    """Snell refraction of unit rows d (2, N) at normals facing the incoming ray.

    eta_ratio = n_incident / n_transmitted; n_facing points against d.
    """
    k = 1.0 - eta_ratio**2 * (1.0 - cos_i**2)
    return eta_ratio * d + (eta_ratio * cos_i - np.sqrt(k)) * n_facing


def best_focus_distance_mm(radius_mm: float, thickness_mm: float, aperture_mm: float,
                           index: float) -> float:
    """Distance (mm) from the flat face to the plane of least RMS blur, on axis.

    Notes
    -----
    The landing height in a plane a distance d below the flat face is
    x(d) = x_2 - d * s, with s the exit slope dx/dz. The Fresnel-weighted mean of
    x(d)^2 over the fan is a quadratic in d, minimised in closed form by
    d* = sum w x_2 s / sum w s^2. This is the plane where the band's edge is sharpest
    (minimum second moment of the line-spread function), slightly inside the paraxial
    focus because of the face's spherical (cylindrical) aberration.
    """
    fan = trace_on_axis_fan(radius_mm, thickness_mm, aperture_mm, index)
    w, x2, s = fan.weight, fan.x_flat_mm, fan.slope
    return float(np.sum(w * x2 * s) / np.sum(w * s * s))
