"""Temperature: the housing's and the lens's expansion, N-BK7's dn/dT, the dark current.

Pure numpy. The sensor is built (focused, its lens radius cut) at a reference
temperature, 20 C; at another temperature:

* the aluminium housing between the lens's flat face and the CCD grows by
  alpha_housing x d x dT, moving the CCD away from the lens;
* the lens grows uniformly (radius, thickness, aperture) by alpha_glass x dT;
* the CCD's silicon die grows by alpha_Si x dT, and its pixel pitch with it (the die
  taken free on a compliant die attach), which shrinks the image in pixels by about
  alpha_Si / alpha_housing (11 % for aluminium) of what the housing does to it;
* the glass's absolute index changes by Schott's dn/dT formula;
* the dark current follows Janesick's law (it doubles every ~8 K near 20 C) and its
  non-uniformity with it (the relative DSNU is a property of the sensor); PRNU does not
  change.

References: SCHOTT, "TIE-19: Temperature coefficient of the refractive index" (2016) and
the N-BK7 data sheet (D0 ... lambda_TK, CTE -30/+70 C = 7.1e-6/K); ASM Handbook vol. 2,
6061-T6 (23.6e-6/K, 20-100 C); Y. Okada and Y. Tokumaru, "Precise determination of
lattice parameter and thermal expansion coefficient of silicon between 300 and 1500 K",
J. Appl. Phys. 56, 314 (1984) (2.6e-6/K near room temperature); J. R. Janesick,
"Scientific Charge-Coupled Devices" (SPIE 2001), the dark-current formula and the
silicon band gap of Varshni's form.
"""

from __future__ import annotations

import numpy as np

#: Reference temperature of the build and of Schott's dn/dT (C).
REFERENCE_C = 20.0
#: Mean linear expansion (1/K) of the housing materials and the lens glass.
HOUSING_CTE_PER_K = {"aluminium_6061": 23.6e-6, "titanium_ti6al4v": 8.6e-6,
                     "invar_36": 1.3e-6}
GLASS_CTE_PER_K = {"N-BK7": 7.1e-6}
#: Linear expansion of silicon near room temperature (1/K), Okada & Tokumaru (1984): the
#: CCD die's, so the pixel pitch's.
SILICON_CTE_PER_K = 2.6e-6
#: Schott's dn/dT constants: D0 (1/K), D1 (1/K^2), D2 (1/K^3), E0 (um^2/K), E1 (um^2/K^2),
#: lambda_TK (um).
DN_DT = {"N-BK7": (1.86e-6, 1.31e-8, -1.37e-11, 4.34e-7, 6.27e-10, 0.17)}
BOLTZMANN_EV_K = 8.617333262e-5


def delta_index_abs(glass: str, wavelength_nm, index_20c, temperature_c: float):
    """Change of the glass's absolute index from 20 C to ``temperature_c`` (Schott).

    Notes
    -----
    With dT = T - 20 C and lambda in um (TIE-19, eq. 3):
    Delta n_abs = (n^2 - 1) / (2 n) [D0 dT + D1 dT^2 + D2 dT^3
    + (E0 dT + E1 dT^2) / (lambda^2 - lambda_TK^2)], n the index at 20 C.
    """
    d0, d1, d2, e0, e1, l_tk = DN_DT[glass]
    dt = temperature_c - REFERENCE_C
    lam2 = (np.asarray(wavelength_nm, dtype=float) * 1e-3) ** 2
    n = np.asarray(index_20c, dtype=float)
    return (n**2 - 1) / (2 * n) * (d0 * dt + d1 * dt**2 + d2 * dt**3
                                   + (e0 * dt + e1 * dt**2) / (lam2 - l_tk**2))


def silicon_band_gap_ev(temperature_k):
    """Silicon's band gap (eV), Varshni's form: 1.1557 - 7.021e-4 T^2 / (1108 + T)."""
    t = np.asarray(temperature_k, dtype=float)
    return 1.1557 - 7.021e-4 * t**2 / (1108.0 + t)


def dark_current_ratio(temperature_c, reference_c: float = REFERENCE_C):
    """Dark current at ``temperature_c`` relative to ``reference_c`` (Janesick).

    Notes
    -----
    D(T) proportional to T^1.5 exp(-E_g(T) / (2 k T)) (the generation current of the
    depleted silicon); near 20 C it doubles every ~8 K
    (:func:`dark_doubling_k`).
    """
    t = np.asarray(temperature_c, dtype=float) + 273.15
    t0 = reference_c + 273.15
    k = BOLTZMANN_EV_K
    return (t / t0) ** 1.5 * np.exp(silicon_band_gap_ev(t0) / (2 * k * t0)
                                    - silicon_band_gap_ev(t) / (2 * k * t))


def dark_doubling_k(temperature_c: float = REFERENCE_C) -> float:
    """The temperature rise (K) that doubles the dark current from ``temperature_c``.

    Solved by bisection of ``dark_current_ratio(T + x, T) = 2`` on 0.5 < x < 50 K.
    """
    lo, hi = 0.5, 50.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if dark_current_ratio(temperature_c + mid, temperature_c) < 2.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
