"""The head as assembled: its misalignments, and the tolerances they are drawn from.

:class:`Misalignment` is one instrument's assembly errors (rendered);
:class:`Tolerances` their 1-sigma spread over a production run (the tolerance Monte
Carlo of :mod:`validation.tolerance_mc` draws instruments from it).
"""

from __future__ import annotations

from pydantic import Field

from scenes.frozen import Frozen as _Frozen


class Misalignment(_Frozen):
    """Assembly errors of the head (all zero: the nominal sensor).

    The CCD turns about its row's centre, the lens about the centre of its flat face.
    """

    ccd_tilt_deg: float = Field(0.0, ge=-10, le=10, description="CCD about y (along the row)")
    ccd_rotation_deg: float = Field(0.0, ge=-10, le=10, description="CCD about the optical axis")
    lens_decentre_um: float = Field(0.0, ge=-2000, le=2000, description="lens along x")
    lens_tilt_deg: float = Field(0.0, ge=-10, le=10, description="lens about y")


class Tolerances(_Frozen):
    """1-sigma assembly tolerances of the head, for a Monte Carlo of instruments.

    Each instrument adds a normal draw of these to the scene's own (nominal) values of
    ``misalignment.*``, ``ccd.defocus_um``, ``lens.melt_index_offset`` and
    ``lens.center_thickness_mm``, and scales the lens's radius by 1 + sigma z
    (:mod:`validation.tolerance_mc`). The
    defaults are for a precision-machined head; each is a physical reading, never a
    value tuned to a result:

    * ``lens_decentre_um`` = 10: the lens sits in a lathe-turned seat, which (bore
      position plus the lens's edge-diameter clearance) holds it to about +-25 um, read
      as a 2.5-sigma bound.
    * ``lens_tilt_deg`` = 0.05 (3 arcmin): the seat's shoulder is square to the bore to
      about 0.01 mm across the 10 mm lens (1 mrad, 3.4'), taken as 1 sigma together
      with the lens's own wedge.
    * ``ccd_tilt_deg`` = 0.1 and ``ccd_rotation_deg`` = 0.1: the die's placement in
      the CCD package (die attach), about +-0.25 deg read as a 2.5-sigma bound; the
      package registered on its edges in the head adds little to it.
    * ``defocus_um`` = 10: the CCD's focus is set by shims after a focus measurement,
      to about 10 um (1 sigma) in the shim steps and the measurement.
    * ``lens_radius_fraction`` = 8e-4: a precision spherical face holds its radius to
      +-0.1 %; a cylinder, generated and tested against a cylindrical test plate without
      a sphere's self-centring lap, to about twice that, +-0.2 %, read as 2.5 sigma.
    * ``melt_index_offset`` = 2e-4: SCHOTT's standard tolerance on a melt's n_d, +-5e-4
      (step 3), read as 2.5 sigma: a small production buys the standard step (step 1,
      +-2e-4, would be sigma = 8e-5), and the lens is cut to the catalogue's index.
    * ``center_thickness_mm`` = 0.02: a precision lens's centre thickness, +-0.05 mm,
      read as 2.5 sigma.

    The radius and the index set the focal length, f = R / (n - 1); it is not drawn on
    its own (that would count them twice). The CCD is placed at each instrument's own
    best focus (the shims after the focus measurement) and ``defocus_um`` is what that
    leaves, so the three lens draws change the image's scale, not its focus.

    ``sensor_draw``: each instrument also gets its own CCD (PRNU / dark-signal map);
    ``seed`` keys every draw. The upper bounds keep a 6-sigma draw inside the scene's own
    bounds for the misalignment, the defocus and the melt.
    """

    lens_decentre_um: float = Field(10.0, ge=0, le=300, description="1 sigma, lens along x")
    lens_tilt_deg: float = Field(0.05, ge=0, le=1, description="1 sigma, lens about y")
    ccd_tilt_deg: float = Field(0.1, ge=0, le=1, description="1 sigma, CCD about y")
    ccd_rotation_deg: float = Field(0.1, ge=0, le=1, description="1 sigma, CCD about the "
                                    "optical axis")
    defocus_um: float = Field(10.0, ge=0, le=500, description="1 sigma, CCD along the axis")
    lens_radius_fraction: float = Field(8e-4, ge=0, le=0.01, description="1 sigma, the "
                                        "curved face's radius, relative")
    melt_index_offset: float = Field(2e-4, ge=0, le=1.5e-3, description="1 sigma, the "
                                     "glass melt's n_d against the catalogue's")
    center_thickness_mm: float = Field(0.02, ge=0, le=0.2, description="1 sigma, the "
                                       "lens's centre thickness")
    sensor_draw: bool = Field(True, description="each instrument its own PRNU / dark map")
    seed: int = Field(0, ge=0, lt=2**63, description="seed of the instruments' draws")
