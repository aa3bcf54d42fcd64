"""Closed-form strip profiles: the limb-darkened disc projected onto one axis.

An independent model of what an ideal cylindrical lens makes of the Sun, used to check
the renderer. Pure numpy.
"""

from __future__ import annotations

import numpy as np


def chord_coefficients(n_terms: int) -> np.ndarray:
    """c_k = sqrt(pi) Gamma(k/2 + 1) / Gamma(k/2 + 3/2), k = 0 .. n_terms - 1."""
    from scipy.special import gamma  # here: scipy.special is slow to load, inspect needs none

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


def chord_antiderivative(u: np.ndarray, radius: float, coeffs) -> np.ndarray:
    """F(u) = integral from -R to u of :func:`validation.profile.projected_disc` (rad^2).

    Notes
    -----
    With s = u / R and w = (1 + s) / 2, the integral of (1 - s^2)^a over [-1, s] is
    2^(2a + 1) B(a + 1, a + 1) I_w(a + 1, a + 1), I the regularised incomplete beta.
    """
    from scipy.special import beta, betainc

    w = (np.clip(np.asarray(u, dtype=np.float64) / radius, -1.0, 1.0) + 1.0) / 2.0
    c = chord_coefficients(len(coeffs))
    out = np.zeros_like(w)
    for k, (a_k, c_k) in enumerate(zip(coeffs, c, strict=True)):
        a = (k + 1) / 2
        out += a_k * c_k * 2 ** (2 * a + 1) * beta(a + 1, a + 1) * betainc(a + 1, a + 1, w)
    return radius * radius * out


def ideal_lens_strip(*, n_pixels: int, pitch_mm: float, focal_length_mm: float,
                     aperture_mm: float, transmittance: float, central_radiance: float,
                     semidiameter_rad: float, coeffs, image_centre_mm=0.0) -> np.ndarray:
    """Pixel-averaged irradiance (units of ``central_radiance`` x sr) behind an ideal lens.

    ``image_centre_mm`` may be an array: one strip per centre, shape (..., n_pixels).

    Notes
    -----
    An ideal cylindrical lens of focal length f and clear width D maps the direction
    offset u (rad, along the measuring axis) to x = f u on the CCD. The power per unit
    band length through the aperture from the strip [u, u + du] is D L0 P(u) du, so the
    irradiance is E(x) = T D L0 P(x / f) / f, and its average over pixel [x0, x1] is
    T D L0 (F(u1) - F(u0)) / p with F the antiderivative of P
    (:func:`chord_antiderivative`): exact. Pixel i spans [(i - n/2) p, (i + 1 - n/2) p].
    """
    edges = (np.arange(n_pixels + 1) - n_pixels / 2) * pitch_mm
    centre = np.asarray(image_centre_mm, np.float64)[..., None]
    big_f = chord_antiderivative((edges - centre) / focal_length_mm, semidiameter_rad, coeffs)
    return transmittance * aperture_mm * central_radiance / pitch_mm * np.diff(big_f, axis=-1)


def centroid_px(strips: np.ndarray) -> np.ndarray:
    """Noise-free centroid sum(i v) / sum(v) over the whole strip, in pixel indices."""
    strips = np.asarray(strips, dtype=float)
    i = np.arange(strips.shape[-1])
    return (strips * i).sum(-1) / strips.sum(-1)
