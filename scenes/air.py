"""The refractive index of air: Ciddor (1996), with the modified Edlen equation beside it.

Pure numpy. A collimator calibration runs in the lab's air; the sensor flies in vacuum.
The lens's power depends on the glass's index relative to the medium around it, so the
lab's air (n - 1 ~ 2.7e-4) lengthens the focal length by f (n_air - 1) n / (n - 1), about
80 um for the preset's lens. Wavelengths are vacuum wavelengths in nm.

References: P. E. Ciddor, "Refractive index of air: new equations for the visible and
near infrared", Appl. Opt. 35, 1566 (1996); J. A. Stone and J. H. Zimmerman, "Index of
refraction of air", NIST Engineering Metrology Toolbox (the computation of Appendix A,
which also gives the saturation vapour pressure and the modified Edlen equation of
Birch and Downs, Metrologia 30, 155 (1993), 31, 315 (1994)).
"""

from __future__ import annotations

import numpy as np

#: IAPWS saturation vapour pressure over water, K1 ... K10.
_IAPWS = (1.16705214528e3, -7.24213167032e5, -1.70738469401e1, 1.20208247025e4,
          -3.23255503223e6, 1.49151086135e1, -4.82326573616e3, 4.05113405421e5,
          -2.38555575678e-1, 6.50175348448e2)
GAS_CONSTANT_J_MOL_K = 8.314472
WATER_MOLAR_MASS_KG_MOL = 0.018015


def saturation_vapour_pressure_pa(temperature_c):
    """Saturation vapour pressure of water (Pa), IAPWS (valid over water, 0-100 C)."""
    k = _IAPWS
    t = np.asarray(temperature_c, dtype=float) + 273.15
    omega = t + k[8] / (t - k[9])
    a = omega**2 + k[0] * omega + k[1]
    b = k[2] * omega**2 + k[3] * omega + k[4]
    c = k[5] * omega**2 + k[6] * omega + k[7]
    x = -b + np.sqrt(b**2 - 4 * a * c)
    return 1e6 * (2 * c / x) ** 4


def water_mole_fraction(temperature_c, pressure_pa, humidity_percent):
    """Mole fraction of water vapour x_v from the relative humidity (NIST A-II).

    Notes
    -----
    x_v = (RH / 100) f p_sv / p with the enhancement factor
    f = 1.00062 + 3.14e-8 p + 5.6e-7 t^2 (p in Pa, t in C).
    """
    t = np.asarray(temperature_c, dtype=float)
    f = 1.00062 + 3.14e-8 * pressure_pa + 5.6e-7 * t**2
    return humidity_percent / 100 * f * saturation_vapour_pressure_pa(t) / pressure_pa


def ciddor_index(wavelength_nm, temperature_c: float = 20.0, pressure_pa: float = 101325.0,
                 humidity_percent: float = 50.0, co2_ppm: float = 450.0):
    """Phase index of moist air, Ciddor (1996).

    Notes
    -----
    With sigma = 1 / lambda (um^-1), S = sigma^2: the standard dry air (15 C, 101325 Pa,
    450 ppm CO2) refractivity r_as = 1e-8 [5792105 / (238.0185 - S) + 167917 /
    (57.362 - S)], scaled to the CO2 content, r_axs = r_as [1 + 5.34e-7 (x_c - 450)];
    the standard water vapour refractivity r_vs = 1.022e-8 (295.235 + 2.6422 S -
    0.032380 S^2 + 0.004028 S^3). The densities of the dry-air and vapour components
    follow the BIPM-1981/91 equation with the compressibility Z; then
    n - 1 = (rho_a / rho_axs) r_axs + (rho_v / rho_vs) r_vs.
    """
    s = (1e3 / np.asarray(wavelength_nm, dtype=float)) ** 2
    t, p = temperature_c, pressure_pa
    big_t = t + 273.15
    r_as = 1e-8 * (5792105.0 / (238.0185 - s) + 167917.0 / (57.362 - s))
    r_vs = 1.022e-8 * (295.235 + 2.6422 * s - 0.032380 * s**2 + 0.004028 * s**3)
    m_a = 0.0289635 + 1.2011e-8 * (co2_ppm - 400.0)
    r_axs = r_as * (1 + 5.34e-7 * (co2_ppm - 450.0))
    x_v = water_mole_fraction(t, p, humidity_percent)
    z = (1 - p / big_t * (1.58123e-6 - 2.9331e-8 * t + 1.1043e-10 * t**2
                          + (5.707e-6 - 2.051e-8 * t) * x_v + (1.9898e-4 - 2.376e-6 * t) * x_v**2)
         + (p / big_t) ** 2 * (1.83e-11 - 0.765e-8 * x_v**2))
    rho_axs = 101325.0 * m_a / (0.9995922115 * GAS_CONSTANT_J_MOL_K * 288.15)
    rho_vs = 0.00985938
    rho_v = x_v * p * WATER_MOLAR_MASS_KG_MOL / (z * GAS_CONSTANT_J_MOL_K * big_t)
    rho_a = (1 - x_v) * p * m_a / (z * GAS_CONSTANT_J_MOL_K * big_t)
    return 1 + rho_a / rho_axs * r_axs + rho_v / rho_vs * r_vs


def edlen_index(wavelength_nm, temperature_c: float = 20.0, pressure_pa: float = 101325.0,
                humidity_percent: float = 50.0):
    """Phase index of moist air, the modified Edlen equation (Birch and Downs, NIST A-IV).

    An independent formula for the same quantity: near laboratory conditions the two
    agree to a few parts in 1e8 (NIST). Kept as the cross-check of :func:`ciddor_index`.

    Notes
    -----
    n_s - 1 = 1e-8 (8342.54 + 2406147 / (130 - S) + 15998 / (38.9 - S));
    X = (1 + 1e-8 (0.601 - 0.00972 t) p) / (1 + 0.003661 t);
    n_tp - 1 = p (n_s - 1) X / 96095.43;
    n = n_tp - 292.75 / T (3.7345 - 0.0401 S) 1e-10 p_v.
    """
    s = (1e3 / np.asarray(wavelength_nm, dtype=float)) ** 2
    t, p = temperature_c, pressure_pa
    ns1 = 1e-8 * (8342.54 + 2406147.0 / (130.0 - s) + 15998.0 / (38.9 - s))
    x = (1 + 1e-8 * (0.601 - 0.00972 * t) * p) / (1 + 0.003661 * t)
    ntp = 1 + p * ns1 * x / 96095.43
    p_v = humidity_percent / 100 * saturation_vapour_pressure_pa(t)
    return ntp - 292.75 / (t + 273.15) * (3.7345 - 0.0401 * s) * 1e-10 * p_v
