"""Closed-form strip profiles: the limb-darkened disc projected onto one axis.

An independent model of what an ideal cylindrical lens makes of the Sun, used to check
the renderer. Pure numpy.
"""

from __future__ import annotations

import numpy as np
from scipy.special import gamma


def chord_coefficients(n_terms: int) -> np.ndarray:
    """c_k = sqrt(pi) Gamma(k/2 + 1) / Gamma(k/2 + 3/2), k = 0 .. n_terms - 1."""
    k = np.arange(n_terms)
    return np.sqrt(np.pi) * gamma(k / 2 + 1) / gamma(k / 2 + 1.5)


def projected_disc(u, radius, coeffs):
    """Integral of I(mu)/I(1) across the disc along a chord at offset ``u`` from its centre.

    Parameters
    ----------
    u : array
        Offset of the chord from the centre, same unit as ``radius`` (e.g. rad).
    radius : float
        Disc radius.
    coeffs : sequence
        a_k of I(mu)/I(1) = sum_k a_k mu^k.

    Returns
    -------
    array
        The chord integral, in the unit of ``radius`` (0 outside the disc).

    Notes
    -----
    With mu = sqrt(1 - (u^2 + v^2)/R^2) (small angles),
    P(u) = R sum_k a_k c_k (1 - u^2/R^2)^((k+1)/2)  (paper-notes, "projection").
    For a uniform disc this is the chord length 2 sqrt(R^2 - u^2).
    """
    q = np.clip(1.0 - (np.asarray(u, dtype=float) / radius) ** 2, 0.0, None)
    c = chord_coefficients(len(coeffs))
    return radius * sum(a * ck * q ** ((k + 1) / 2) for k, (a, ck) in enumerate(zip(coeffs, c,
                                                                                    strict=True)))


def ideal_lens_strip(*, n_pixels: int, pitch_mm: float, focal_length_mm: float,
                     aperture_mm: float, transmittance: float, central_radiance: float,
                     semidiameter_rad: float, coeffs, image_centre_mm: float = 0.0,
                     subsamples: int = 512) -> np.ndarray:
    """Pixel-averaged irradiance (units of ``central_radiance`` x sr) behind an ideal lens.

    Notes
    -----
    An ideal cylindrical lens of focal length f and clear width D maps the direction
    offset u (rad, along the measuring axis) to x = f u on the CCD. The power per unit
    band length through the aperture from the strip [u, u + du] is D L0 P(u) du, so the
    irradiance is E(x) = T D L0 P(x / f) / f, averaged here over each pixel with a
    midpoint rule of ``subsamples`` points. Pixel i spans [(i - n/2) p, (i + 1 - n/2) p].
    """
    edges = (np.arange(n_pixels) - n_pixels / 2) * pitch_mm
    sub = (np.arange(subsamples) + 0.5) / subsamples * pitch_mm
    x = edges[:, None] + sub[None, :] - image_centre_mm
    e = projected_disc(x / focal_length_mm, semidiameter_rad, coeffs)
    return transmittance * aperture_mm * central_radiance / focal_length_mm * e.mean(axis=1)


def centroid_px(strips: np.ndarray) -> np.ndarray:
    """Noise-free centroid sum(i v) / sum(v) over the whole strip, in pixel indices."""
    strips = np.asarray(strips, dtype=float)
    i = np.arange(strips.shape[-1])
    return (strips * i).sum(-1) / strips.sum(-1)
