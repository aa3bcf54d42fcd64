"""The analytic error budget: the paper's eq. 4 and A6, the centroid's exact variance, the
Cramer-Rao bound, and the edge method's quantisation. Pure numpy; no Mitsuba.

Positions in pixels; :func:`to_arcsec` converts through the pixel angle (pitch / f).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The edge method's error bound: it answers in whole pixels.
EDGE_MAX_ERROR_PX = 0.5


@dataclass(frozen=True)
class ProfileStats:
    """What the budget needs of a noise-free profile above its threshold.

    Attributes
    ----------
    n : pixels covered (above the threshold)
    area : normalised area A = sum v' / (n A_m), v' = v - v_g where positive
    peak : A_m = max v' (the strips' unit)
    centre_px : the profile's thresholded centroid
    """

    n: int
    area: float
    peak: float
    centre_px: float


def profile_stats(profile: np.ndarray, threshold: float) -> ProfileStats:
    """n, A and A_m of a noise-free profile for a fixed threshold v_g (same unit)."""
    v = np.clip(np.asarray(profile, dtype=np.float64) - threshold, 0.0, None)
    n = int((v > 0).sum())
    if n == 0:
        raise ValueError("profile_stats: nothing above the threshold")
    peak = float(v.max())
    i = np.arange(v.size)
    return ProfileStats(n=n, area=float(v.sum() / (n * peak)), peak=peak,
                        centre_px=float((i * v).sum() / v.sum()))


def eq4_sigma_px(n: float, area: float, delta: float) -> float:
    """The paper's eq. 4: Delta = sqrt(n) delta / (sqrt(12) A), pixels.

    delta is the pixel fluctuation normalised to the peak (the paper's 1/100).
    Worked example: n = 30, A = 1/2, delta = 1/100 gives 0.0316 px.
    """
    return float(np.sqrt(n) * delta / (np.sqrt(12.0) * area))


def a6_sigma_px(n: float, area: float, peak: float, sigma: float) -> float:
    """The appendix's exact form A6: sigma_c^2 = (n^2 - 1) sigma^2 / (12 n A^2 A_m^2), pixels.

    Notes
    -----
    For a symmetric image covering n pixels with equal noise sigma in each,
    sum_i (i - x_c)^2 = n (n^2 - 1) / 12 and sum v' = n A A_m, so the centroid's variance
    sum_i (i - x_c)^2 sigma^2 / (sum v')^2 is A6; eq. 4 is it with n^2 - 1 ~ n^2 and
    delta = sigma / A_m.
    """
    return float(np.sqrt((n * n - 1.0) * sigma * sigma / (12.0 * n * area**2 * peak**2)))


def centroid_sigma_px(profile: np.ndarray, threshold: float, sigma_i) -> float:
    """The thresholded centroid's standard deviation for per-pixel noise sigma_i, pixels.

    Notes
    -----
    First-order propagation with the set of pixels above the threshold held fixed:
    var(x_c) = sum_i (i - x_c)^2 sigma_i^2 / (sum_i v'_i)^2 (paper notes; A6 for equal
    sigma_i and a symmetric image).
    """
    v = np.clip(np.asarray(profile, dtype=np.float64) - threshold, 0.0, None)
    s = np.broadcast_to(np.asarray(sigma_i, dtype=np.float64), v.shape)
    i = np.arange(v.size)
    above = v > 0
    xc = (i * v).sum() / v.sum()
    return float(np.sqrt(((i - xc) ** 2 * s**2)[above].sum()) / v.sum())


def crlb_sigma_px(derivative: np.ndarray, sigma_i) -> float:
    """Cramer-Rao lower bound on the position's standard deviation, pixels.

    Parameters
    ----------
    derivative : array
        d mu_i / d x0, the noise-free pixel means' derivative with the position
        (strips' unit per pixel).
    sigma_i : array or float
        Per-pixel noise standard deviation (shot + read + quantisation, or white).

    Notes
    -----
    For independent Gaussian pixel noise, var(x0_hat) >= 1 / sum_i (d mu_i/d x0)^2 / s_i^2
    (Winick 1986; Mendez et al. 2013).
    """
    d = np.asarray(derivative, dtype=np.float64)
    s = np.broadcast_to(np.asarray(sigma_i, dtype=np.float64), d.shape)
    return float(1.0 / np.sqrt(np.sum(d * d / (s * s))))


def to_arcsec(px, pixel_angle_arcsec: float):
    """Pixels to arcseconds through the pixel angle (pitch / focal length)."""
    return np.asarray(px) * pixel_angle_arcsec
