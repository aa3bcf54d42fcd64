"""Misalignment sensitivity: how far the centroid moves per unit of each assembly error.

The renderer is passed in as a function, so this module stays free of Mitsuba.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from centroid.estimators import threshold_centroid
from scenes.load import replace
from scenes.schema import Scene

#: Each misalignment key, the step used for the symmetric difference, and its unit.
PERTURBATIONS = (
    ("misalignment.lens_decentre_um", 20.0, "um"),
    ("misalignment.lens_tilt_deg", 0.5, "deg"),
    ("misalignment.ccd_tilt_deg", 1.0, "deg"),
    ("misalignment.ccd_rotation_deg", 2.0, "deg"),
    ("ccd.defocus_um", 50.0, "um"),
)


@dataclass(frozen=True)
class Sensitivity:
    """Centroid shift per unit of one misalignment, at each stage angle.

    Attributes
    ----------
    key, unit, step : the scene key, its unit and the +-step rendered
    angle_deg : stage angles
    per_unit_arcsec : d(centroid)/d(misalignment), arcsec per unit, symmetric difference
        (zero for an error whose effect is even, like a rotation about the axis)
    shift_arcsec : centroid at +step minus the nominal one (odd and even parts)
    nonlinear_arcsec : what is left of ``shift_arcsec`` after a straight line in the
        stage angle's tangent (offset and scale) is removed: the part a recalibration of
        offset and scale would not absorb
    """

    key: str
    unit: str
    step: float
    angle_deg: np.ndarray
    per_unit_arcsec: np.ndarray
    shift_arcsec: np.ndarray
    nonlinear_arcsec: float


def sensitivities(scene: Scene, render: Callable[[Scene, np.ndarray], np.ndarray],
                  angles_deg=(-0.8, -0.4, 0.0, 0.4, 0.8), *, threshold_fraction: float = 0.1,
                  perturbations=PERTURBATIONS) -> tuple[Sensitivity, ...]:
    """Render each misalignment at -step and +step and difference the centroids.

    ``render(scene, angles_rad)`` returns noise-free strips; it should use the same seed
    for every scene, so that the render noise cancels in the differences.
    """
    angles = np.deg2rad(np.asarray(angles_deg, dtype=float))
    px = scene.pixel_angle_arcsec

    def centroid(sc):
        return threshold_centroid(render(sc, angles), threshold_fraction=threshold_fraction) \
            .position_px

    nominal = centroid(scene)
    t = np.tan(angles)
    out = []
    for key, step, unit in perturbations:
        plus = centroid(replace(scene, {key: step}))
        minus = centroid(replace(scene, {key: -step}))
        per_unit = (plus - minus) / (2 * step) * px
        shift = (plus - nominal) * px
        fit = np.polyval(np.polyfit(t, shift, 1), t) if len(t) > 2 else shift
        out.append(Sensitivity(key, unit, step, np.rad2deg(angles), per_unit, shift,
                               float(np.abs(shift - fit).max())))
    return tuple(out)
