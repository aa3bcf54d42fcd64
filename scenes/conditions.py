"""Where and how the sensor is operated: its source and medium, and its temperature.

The flight default is the Sun in vacuum at the build temperature; a lab calibration is a
collimator in air, a thermal case another temperature. The scene's optics at the
operating point are resolved by :class:`scenes.schema.Scene` (``operating_*``).
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from scenes import air, sun, thermal
from scenes.frozen import Frozen as _Frozen

#: One coefficient of a radial profile polynomial.
Coefficient = Annotated[float, Field(ge=-10, le=10)]

#: The fields of :class:`Source` that describe a collimator (refused with ``kind = "sun"``).
COLLIMATOR_FIELDS = frozenset({"diameter_arcsec", "profile", "profile_coefficients",
                               "lamp", "lamp_temperature_k", "spectral_irradiance_w_m2_nm"})


class Source(_Frozen):
    """What the sensor looks at: the Sun (flight, the default) or a lab collimator.

    ``kind = "sun"`` renders the :class:`Sun` section. ``kind = "collimator"`` renders a
    disc of ``diameter_arcsec`` with a radial ``profile``: ``"uniform"`` (a field stop
    behind a diffuser), ``"solar"`` (the Sun's own limb darkening at the render
    wavelength) or ``"polynomial"`` (``profile_coefficients``: a_k of I(mu)/I(1) =
    sum_k a_k mu^k, summing to 1). Its spectrum is a tungsten-halogen lamp, a blackbody at
    ``lamp_temperature_k`` (``lamp = "blackbody"``), or the Sun's (``"solar"``); it weighs
    the samples of a band render. ``spectral_irradiance_w_m2_nm`` is its irradiance at
    ``sun.wavelength_nm`` (the render wavelength of both kinds): by default the Sun's at
    1 AU, as a lab sets its lamp or its exposure to put the image where flight puts it.

    ``medium`` surrounds the sensor: ``"vacuum"`` (flight) or the lab's ``"air"``, its
    index from Ciddor (1996) at ``air_temperature_c``, ``air_pressure_pa``,
    ``air_humidity_percent`` and ``air_co2_ppm`` (:func:`scenes.air.ciddor_index`). The
    lens keeps the shape and the CCD the place they were given for ``lens.ext_index``
    (the design medium); only the glass's index relative to the medium changes.
    """

    kind: Literal["sun", "collimator"] = "sun"
    diameter_arcsec: float = Field(2 * 959.63, gt=0, le=36_000, description="the disc's "
                                   "full angular diameter (default: the Sun's at 1 AU)")
    profile: Literal["uniform", "solar", "polynomial"] = "uniform"
    profile_coefficients: tuple[Coefficient, ...] = Field((1.0,), strict=False, min_length=1,
                                                          max_length=8)
    lamp: Literal["blackbody", "solar"] = "blackbody"
    lamp_temperature_k: float = Field(3000.0, ge=1000, le=10_000, description="colour "
                                      "temperature of a tungsten-halogen lamp: 2800-3300 K")
    spectral_irradiance_w_m2_nm: float = Field(1.42, gt=0, le=1000)
    medium: Literal["vacuum", "air"] = "vacuum"
    air_temperature_c: float = Field(20.0, ge=0, le=50)
    air_pressure_pa: float = Field(101_325.0, ge=50_000, le=110_000)
    air_humidity_percent: float = Field(50.0, ge=0, le=100)
    air_co2_ppm: float = Field(450.0, ge=0, le=2000)

    @model_validator(mode="after")
    def _consistent(self) -> Source:
        changed = sorted(f for f in COLLIMATOR_FIELDS
                         if getattr(self, f) != type(self).model_fields[f].default)
        if self.kind == "sun" and changed:
            raise ValueError(f"source.{changed[0]}: applies to kind = 'collimator' only")
        a = np.asarray(self.profile_coefficients, dtype=float)
        if self.profile == "polynomial":
            mu = np.linspace(0.0, 1.0, 101)
            if abs(a.sum() - 1.0) > 1e-6 or (sun.limb_intensity(mu, a) < 0).any():
                raise ValueError("source.profile_coefficients: I(mu)/I(1) must sum to 1 at "
                                 "mu = 1 and stay >= 0 on 0 <= mu <= 1")
        elif self.profile_coefficients != (1.0,):
            raise ValueError("source.profile_coefficients: needs source.profile = "
                             "'polynomial'")
        return self

    def medium_index(self, wavelength_nm):
        """Index of the medium around the sensor (1 in vacuum)."""
        if self.medium == "vacuum":
            return np.ones_like(np.asarray(wavelength_nm, dtype=float))
        return air.ciddor_index(wavelength_nm, self.air_temperature_c, self.air_pressure_pa,
                                self.air_humidity_percent, self.air_co2_ppm)


class Thermal(_Frozen):
    """The sensor's temperature, against the reference temperature of its build.

    At ``temperature_c`` the housing (``housing_material``) between the lens's flat face
    and the CCD, the lens itself and the CCD's die (its pitch) have expanded, the
    glass's index has moved by Schott's dn/dT and the dark current by Janesick's law
    (:mod:`scenes.thermal`). The sensor was focused and its lens cut at
    ``reference_temperature_c``; the detector's ``dark_current_e_per_s`` is its value
    there.
    """

    temperature_c: float = Field(thermal.REFERENCE_C, ge=-60, le=100)
    reference_temperature_c: float = Field(thermal.REFERENCE_C, ge=-60, le=100)
    housing_material: Literal["aluminium_6061", "titanium_ti6al4v", "invar_36"] = \
        "aluminium_6061"

    @property
    def delta_k(self) -> float:
        return self.temperature_c - self.reference_temperature_c

    @property
    def housing_scale(self) -> float:
        """Length of the housing relative to its build: 1 + alpha_housing dT."""
        return 1.0 + thermal.HOUSING_CTE_PER_K[self.housing_material] * self.delta_k

    @property
    def die_scale(self) -> float:
        """Length of the CCD's silicon die (its pixel pitch) relative to its build:
        1 + alpha_Si dT (:data:`scenes.thermal.SILICON_CTE_PER_K`)."""
        return 1.0 + thermal.SILICON_CTE_PER_K * self.delta_k

