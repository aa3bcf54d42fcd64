"""The photon transfer curve: variance against mean of flat fields, gain and read noise.

The detector engineer's check of a camera (Janesick, *Photon Transfer*, SPIE 2007): expose
pairs of flat fields at increasing levels; the difference of a pair removes the fixed
pattern, so per level

    mean  S = < (a + b) / 2 > - bias             (DN)
    var   V = < (a - b)^2 > / 2                  (DN^2)

and, below full well, V = S / g + (sigma_r / g)^2 + 1/12 with g in e-/DN (shot noise,
read noise, quantisation). A weighted straight-line fit gives g = 1 / slope and
sigma_r = g sqrt(intercept - 1/12).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from detector.model import (
    QUANTISATION_VAR_DN2,
    Conversion,
    electrons_per_irradiance,
    fixed_pattern,
)
from detector.noise import expose_block
from scenes.schema import Ccd, Detector


@dataclass(frozen=True)
class PhotonTransfer:
    """A measured photon transfer curve and what it says.

    Attributes
    ----------
    mean_dn, var_dn2 : per level, signal above bias (DN) and temporal variance (DN^2)
    used : levels inside the fit (below full well, no clipped pixel)
    gain_e_per_dn, read_noise_e : recovered from the fit
    gain_error_e_per_dn, read_noise_error_e : 1-sigma errors of the fit
    """

    mean_dn: np.ndarray
    var_dn2: np.ndarray
    used: np.ndarray
    gain_e_per_dn: float
    read_noise_e: float
    gain_error_e_per_dn: float
    read_noise_error_e: float


def flat_field_pairs(detector: Detector, ccd: Ccd, wavelength_nm: float, conv: Conversion,
                     *, n_levels: int = 24, pairs: int = 128, noise_seed: int = 0):
    """DN of flat-field pairs over levels from dark to ~1.2 x full well.

    Returns
    -------
    dn : (n_levels, 2 * pairs, n_pixels) float64
    flags : (n_levels, 2 * pairs, n_pixels) uint8
    """
    k = electrons_per_irradiance(detector, ccd, wavelength_nm) * fixed_pattern(
        detector, ccd.n_pixels).prnu.mean()
    electrons = np.concatenate([[0.0], np.geomspace(20.0, 1.2 * detector.full_well_e,
                                                    n_levels - 1)])
    frames = 2 * pairs
    dn = np.empty((n_levels, frames, ccd.n_pixels))
    flags = np.empty((n_levels, frames, ccd.n_pixels), np.uint8)
    for level, e in enumerate(electrons):
        flat = np.full((1, ccd.n_pixels), e / k, np.float32)
        d, f = expose_block(flat, conv, noise_seed=noise_seed, block=level, realizations=frames)
        dn[level], flags[level] = d[0], f[0]
    return dn, flags


def photon_transfer(dn: np.ndarray, flags: np.ndarray, bias_dn: float) -> PhotonTransfer:
    """Fit the photon transfer curve of flat-field pairs (levels, 2 * pairs, n_pixels).

    Notes
    -----
    Weighted least squares of V = c0 + c1 S over the unclipped levels, weights
    1 / sigma(V)^2 with sigma(V) = V sqrt(2 / N) (N independent differences per level).
    """
    a, b = dn[:, 0::2], dn[:, 1::2]
    mean = 0.5 * (a + b).mean(axis=(1, 2)) - bias_dn
    var = 0.5 * ((a - b) ** 2).mean(axis=(1, 2))
    n = a.shape[1] * a.shape[2]
    used = ~flags.any(axis=(1, 2))
    if used.sum() < 3:
        raise ValueError("photon transfer: fewer than 3 unclipped levels")
    s, v = mean[used], var[used]
    w = 1.0 / (v * np.sqrt(2.0 / n)) ** 2
    design = np.stack([np.ones_like(s), s], 1)
    cov = np.linalg.inv(design.T @ (design * w[:, None]))
    c0, c1 = cov @ (design.T @ (w * v))
    gain = 1.0 / c1
    read_var = max(c0 - QUANTISATION_VAR_DN2, 0.0)
    read = gain * np.sqrt(read_var)
    gain_err = np.sqrt(cov[1, 1]) / c1**2
    read_err = np.hypot(gain * np.sqrt(cov[0, 0]) / (2 * np.sqrt(read_var) + 1e-30),
                        np.sqrt(read_var) * gain_err)
    return PhotonTransfer(mean_dn=mean, var_dn2=var, used=used, gain_e_per_dn=float(gain),
                          read_noise_e=float(read), gain_error_e_per_dn=float(gain_err),
                          read_noise_error_e=float(read_err))

