"""Light besides the image: the stray-light programs' settings and the CCD's window."""

from __future__ import annotations

from pydantic import Field, model_validator

from scenes.frozen import Frozen as _Frozen


class Stray(_Frozen):
    """Light besides the image, and the CCD's cover window: off, the clean strip.

    ``lens_ghosts``: the lens's two-bounce ghost (reflected at the flat face, then at the
    curved face, then out), Fresnel-weighted like the image. ``ccd_window``: an N-BK7
    cover plate above the CCD (the image goes through it; the CCD moves back by its
    focal shift t (1 - 1/n)). ``window_ghosts``: light reflected by the CCD's surface
    (specular reflectance ``ccd_reflectance``; bare silicon is ~0.33 in the red) and sent
    back down by the window's lower or upper face. ``ccd_lens_ghost``: the CCD's
    specular reflection sent back by the lens's flat face. ``housing``: the box between
    the lens and the CCD, its walls a ``diffuse`` BSDF of albedo ``housing_reflectance``:
    the CCD's reflection (specular, and the diffuse part ``ccd_scatter``) scattered once
    by a wall back onto the array. ``earth_albedo``: the sunlit Earth as an extended
    Lambertian emitter, radiance albedo x E_sun / pi, a disc of ``earth_radius_deg``
    centred ``earth_angle_deg`` from the boresight (fixed in the head's frame).
    """

    lens_ghosts: bool = False
    ccd_window: bool = False
    window_thickness_mm: float = Field(0.7, gt=0, le=5)
    window_gap_mm: float = Field(0.5, gt=0, le=10, description="CCD surface to the plate")
    window_ghosts: bool = False
    ccd_reflectance: float = Field(0.3, ge=0, le=1)
    ccd_lens_ghost: bool = False
    ccd_scatter: float = Field(0.0, ge=0, le=1, description="diffuse (Lambertian) part of "
                               "the CCD's reflectance, which reaches the housing walls")
    housing: bool = False
    housing_reflectance: float = Field(0.05, ge=0, le=1, description="diffuse albedo of "
                                       "the walls (black anodising ~0.05)")
    housing_half_width_mm: float = Field(7.0, gt=0, le=100, description="walls at +-x")
    earth_albedo: float = Field(0.0, ge=0, le=1, description="Earth's Bond-like albedo; "
                                "0: no Earth")
    earth_angle_deg: float = Field(65.0, ge=-180, le=180, description="the Earth's centre "
                                   "from the boresight, along the measuring axis (+: its "
                                   "image towards higher pixels)")
    earth_radius_deg: float = Field(64.3, gt=0, lt=90, description="angular radius (64.3 "
                                    "deg at 700 km altitude)")

    @model_validator(mode="after")
    def _window(self) -> Stray:
        if self.window_ghosts and not self.ccd_window:
            raise ValueError("stray.window_ghosts: needs stray.ccd_window = true")
        return self
