"""Angle units, one definition each: radians inside, arcsec, arcmin and degrees at the edges.

Multiply a value in the unit by the constant to get radians (``5 * ARCMIN``); divide
radians by it to get the unit back.
"""

import math

#: Radians per arcsecond.
ARCSEC = math.pi / (180.0 * 3600.0)
#: Radians per arcminute.
ARCMIN = 60.0 * ARCSEC
#: Radians per degree.
DEG = math.pi / 180.0
