"""The Sun as a source: angular size from distance, limb-darkening laws, and the
closed-form radiance normalisation. Pure numpy; the renderer evaluates the same
polynomials in Dr.Jit.

Angles are in radians unless the name says otherwise.
"""

from __future__ import annotations

import math
from datetime import date

import numpy as np

from scenes.units import ARCSEC

#: Solar semidiameter at 1 AU (arcsec), IAU nominal radius / 1 AU (sunpy constants).
SEMIDIAMETER_1AU_ARCSEC = 959.63

#: Neckel & Labs (1994, Sol. Phys. 153, 91) I(mu)/I(1) = sum_k a_k mu^k, a0..a5.
NECKEL_LABS_1994 = {
    401.97: (0.12323, 1.08648, -0.43974, 0.45912, -0.32759, 0.09850),
    559.95: (0.26892, 1.34319, -1.58427, 1.91271, -1.31350, 0.37295),
    700.875: (0.37885, 1.25553, -1.70908, 2.19647, -1.59554, 0.47378),
    869.60: (0.45396, 1.25101, -2.02958, 2.75410, -2.02287, 0.59338),
    1046.6: (0.49870, 1.21429, -2.06976, 2.80703, -2.05247, 0.60221),
}


def semidiameter_rad(distance_au: float) -> float:
    """Angular semidiameter (rad) of the Sun seen from ``distance_au`` AU.

    Notes
    -----
    sin(rho) = R_sun / d; R_sun follows from 959.63" at 1 AU.
    """
    return math.asin(math.sin(SEMIDIAMETER_1AU_ARCSEC * ARCSEC) / distance_au)


def distance_au_on(day: date) -> float:
    """Earth-Sun distance (AU) on a date, to ~1e-4 AU.

    Notes
    -----
    The Astronomical Almanac's low-precision formula: with g = 357.529 + 0.98560028 D deg
    (D days from J2000.0), R = 1.00014 - 0.01671 cos g - 0.00014 cos 2g. It spans
    0.98329 (perihelion, early January) to 1.01671 AU (aphelion, early July).
    """
    days = (day - date(2000, 1, 1)).days - 0.5          # J2000.0 = 2000-01-01 12:00 TT
    g = math.radians(357.529 + 0.98560028 * days)
    return 1.00014 - 0.01671 * math.cos(g) - 0.00014 * math.cos(2 * g)


def neckel_labs_coefficients(wavelength_nm: float) -> tuple[float, ...]:
    """Neckel & Labs polynomial coefficients at a wavelength (nm), linearly interpolated.

    Outside the tabulated range 401.97-1046.6 nm this raises ValueError.
    """
    lams = np.array(sorted(NECKEL_LABS_1994))
    if not lams[0] <= wavelength_nm <= lams[-1]:
        raise ValueError(f"wavelength {wavelength_nm} nm outside Neckel & Labs table "
                         f"{lams[0]}-{lams[-1]} nm")
    table = np.array([NECKEL_LABS_1994[lam] for lam in lams])
    return tuple(float(np.interp(wavelength_nm, lams, table[:, k])) for k in range(6))


def limb_polynomial(law: str, wavelength_nm: float, linear_u: float) -> tuple[float, ...]:
    """Coefficients a_k of I(mu)/I(1) = sum_k a_k mu^k for a named law.

    ``neckel_labs``: the 5th-order fit; ``linear``: 1 - u (1 - mu); ``uniform``: 1.
    """
    if law == "neckel_labs":
        return neckel_labs_coefficients(wavelength_nm)
    if law == "linear":
        return (1.0 - linear_u, linear_u)
    if law == "uniform":
        return (1.0,)
    raise ValueError(f"unknown limb-darkening law {law!r}")


def limb_intensity(mu, coeffs):
    """I(mu)/I(1) = sum_k a_k mu^k (dimensionless), mu the cosine at the solar surface."""
    mu = np.asarray(mu, dtype=float)
    return sum(a * mu**k for k, a in enumerate(coeffs))


def mu_of_angle(rho_rad, semidiameter: float):
    """mu at angular distance rho from the disc centre: sqrt(1 - (sin rho / sin R)^2)."""
    s = np.sin(np.asarray(rho_rad, dtype=float)) / math.sin(semidiameter)
    return np.sqrt(np.clip(1.0 - s * s, 0.0, None))


def central_radiance(irradiance: float, semidiameter: float, coeffs) -> float:
    """Disc-centre radiance L0 (irradiance units per sr) giving ``irradiance`` at normal incidence.

    Notes
    -----
    E = 2 pi L0 sin^2 R int_0^1 I(mu) mu dmu = 2 pi L0 sin^2 R sum_k a_k / (k + 2),
    exact for a limb-darkened sphere (substitute s = sin rho / sin R, mu = sqrt(1 - s^2)).
    """
    moment = sum(a / (k + 2) for k, a in enumerate(coeffs))
    return irradiance / (2.0 * math.pi * math.sin(semidiameter) ** 2 * moment)
