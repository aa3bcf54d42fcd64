"""The structure of a CCD's pixel response beyond white noise: the ``[detector]`` keys.

:class:`PrnuPattern` holds the keys of :class:`scenes.schema.Detector` that shape its
PRNU map (:func:`detector.model.fixed_pattern` draws it). The white map,
``prnu_fraction``, is every sensor's own pixel-to-pixel scatter; ``prnu_pattern`` adds
structure that a linear CCD has on top of it:

* ``"odd_even"``: odd and even pixels differ in gain by ``prnu_odd_even_fraction``
  ((g_odd - g_even) / mean). A linear array transfers its odd pixels into one shift
  register and its even ones into another, on either side of the photosites, and merges
  them at one output or reads them through two; the two registers' transfer and the two
  amplifiers' gains differ. Datasheets quote it as the register imbalance, (mean odd -
  mean even) / mean: NEC's and Toshiba's linear arrays specify a few per cent at most.
* ``"low_frequency"``: a linear gain gradient across the array,
  ``prnu_gradient_fraction`` from the first pixel to the last over the mean: the lowest
  term of the shading from the die's oxide and polysilicon thickness (and so its
  thin-film interference) varying over the wafer, and of a lens's or window's
  illumination falloff left in a flat field. Over a 4 mm array of the period, a per cent
  or two.
* ``"odd_even+low_frequency"``: both.

The structure is this sensor's, fixed (it draws nothing: the white map alone is drawn
from the sensor's seed), so ``prnu_pattern = "white"`` (the default) gives the maps of
before, seed for seed.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from scenes.frozen import Frozen as _Frozen

#: What each pattern adds to the white map: the fraction keys it needs.
PRNU_PATTERN_KEYS = {"white": (), "odd_even": ("prnu_odd_even_fraction",),
                     "low_frequency": ("prnu_gradient_fraction",),
                     "odd_even+low_frequency": ("prnu_odd_even_fraction",
                                                "prnu_gradient_fraction")}


class PrnuPattern(_Frozen):
    """The PRNU map's structure beyond white (the base of :class:`scenes.schema.Detector`)."""

    prnu_pattern: Literal["white", "odd_even", "low_frequency", "odd_even+low_frequency"] = \
        Field("white", description="structure added to the white PRNU map")
    prnu_odd_even_fraction: float = Field(0.0, ge=-0.2, le=0.2, description="(odd - even "
                                          "pixels' gain) / mean: two registers or outputs")
    prnu_gradient_fraction: float = Field(0.0, ge=-0.5, le=0.5, description="(last - first "
                                          "pixel's gain) / mean: a linear shading")

    @model_validator(mode="after")
    def _pattern_and_fractions(self) -> PrnuPattern:
        needed = PRNU_PATTERN_KEYS[self.prnu_pattern]
        for key in ("prnu_odd_even_fraction", "prnu_gradient_fraction"):
            value = getattr(self, key)
            if key in needed and value == 0:
                raise ValueError(f"detector.{key}: prnu_pattern = '{self.prnu_pattern}' "
                                 "needs it non-zero")
            if key not in needed and value != 0:
                raise ValueError(f"detector.{key}: applies only to a prnu_pattern with "
                                 f"{'odd_even' if 'odd' in key else 'low_frequency'}")
        return self
