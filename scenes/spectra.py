"""Spectral weights of a band render: solar spectrum x silicon quantum efficiency.

Pure numpy. The solar spectrum is a 5772 K blackbody (the Sun's effective temperature,
IAU 2015 B3), the documented fallback: no package available here ships a tabulated
extraterrestrial spectrum. The CCD's response is a front-illuminated silicon model.
"""

from __future__ import annotations

import numpy as np

PLANCK_J_S = 6.62607015e-34
LIGHT_M_S = 299792458.0
BOLTZMANN_J_K = 1.380649e-23
SUN_TEFF_K = 5772.0

#: Absorption coefficient of crystalline silicon at 300 K (1/cm), rounded from
#: M. A. Green, Sol. Energy Mater. Sol. Cells 92, 1305 (2008), Table 1.
SILICON_ALPHA_PER_CM = {400: 9.52e4, 450: 2.55e4, 500: 1.11e4, 550: 6.39e3, 600: 4.14e3,
                        650: 2.81e3, 700: 1.90e3, 750: 1.30e3, 800: 8.50e2, 850: 5.35e2,
                        900: 3.06e2, 950: 1.57e2, 1000: 6.4e1, 1050: 1.63e1}


def blackbody_relative(wavelength_nm, temperature_k: float = SUN_TEFF_K) -> np.ndarray:
    """Planck's spectral radiance per unit wavelength, up to a constant factor."""
    lam = np.asarray(wavelength_nm, dtype=float) * 1e-9
    x = PLANCK_J_S * LIGHT_M_S / (lam * BOLTZMANN_J_K * temperature_k)
    return 1.0 / (lam**5 * np.expm1(x))


def silicon_qe(wavelength_nm, depth_um: float = 10.0, reflectance: float = 0.3) -> np.ndarray:
    """Quantum efficiency of a front-illuminated silicon CCD (electrons per photon).

    Notes
    -----
    QE = (1 - R) (1 - exp(-alpha(lambda) d)): the photons absorbed in a collecting depth
    d, alpha interpolated in log from :data:`SILICON_ALPHA_PER_CM`. A model, not a
    datasheet: it gives the red fall-off that matters for the band's centroid.
    """
    lam = np.asarray(wavelength_nm, dtype=float)
    nodes = np.array(sorted(SILICON_ALPHA_PER_CM), dtype=float)
    log_alpha = np.log([SILICON_ALPHA_PER_CM[int(k)] for k in nodes])
    alpha = np.exp(np.interp(lam, nodes, log_alpha))
    return (1 - reflectance) * (1 - np.exp(-alpha * depth_um * 1e-4))


def band_samples(start_nm: float, stop_nm: float, samples: int, reference_nm: float,
                 band_width_nm: float, temperature_k: float = SUN_TEFF_K
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Wavelengths, solar-irradiance scales and detector weights of a band render.

    Returns
    -------
    wavelength_nm : (m,) bin centres
    irradiance_scale : (m,) the source's spectral irradiance there relative to the
        reference wavelength (a blackbody at ``temperature_k``: the Sun's 5772 K, or a
        lamp's colour temperature)
    weight : (m,) w_k = QE_k / QE_ref x lambda_k / lambda_ref x dlambda / band_width, so
        that E_eff = sum_k w_k E_k is the irradiance that, through the detector's
        reference QE and band width, gives the band's photo-electrons

    Notes
    -----
    Electrons = (A t 10^-OD / h c) sum_k E_k QE_k lambda_k dlambda; the detector computes
    (A t 10^-OD / h c) E QE_ref lambda_ref band_width, hence w_k.
    """
    edges = np.linspace(start_nm, stop_nm, samples + 1)
    lam = 0.5 * (edges[:-1] + edges[1:])
    scale = blackbody_relative(lam, temperature_k) / blackbody_relative(reference_nm,
                                                                       temperature_k)
    qe_rel = silicon_qe(lam) / silicon_qe(reference_nm)
    weight = qe_rel * lam / reference_nm * np.diff(edges) / band_width_nm
    return lam, scale, weight
