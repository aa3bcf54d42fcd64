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
    ``misalignment.*`` and ``ccd.defocus_um`` (:mod:`validation.tolerance_mc`). The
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

    ``sensor_draw``: each instrument also gets its own CCD (PRNU / dark-signal map);
    ``seed`` keys every draw. The upper bounds keep a 6-sigma draw inside the scene's own
    bounds for the misalignment and the defocus.
    """

    lens_decentre_um: float = Field(10.0, ge=0, le=300, description="1 sigma, lens along x")
    lens_tilt_deg: float = Field(0.05, ge=0, le=1, description="1 sigma, lens about y")
    ccd_tilt_deg: float = Field(0.1, ge=0, le=1, description="1 sigma, CCD about y")
    ccd_rotation_deg: float = Field(0.1, ge=0, le=1, description="1 sigma, CCD about the "
                                    "optical axis")
    defocus_um: float = Field(10.0, ge=0, le=500, description="1 sigma, CCD along the axis")
    sensor_draw: bool = Field(True, description="each instrument its own PRNU / dark map")
    seed: int = Field(0, ge=0, lt=2**63, description="seed of the instruments' draws")
