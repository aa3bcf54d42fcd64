"""Misalignment sensitivity: how far the centroid moves per unit of each assembly error.

The renders are passed in (the caller renders :func:`perturbed`'s scenes), so this module
stays free of Mitsuba.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from centroid.estimators import DEFAULT_THRESHOLD_FRACTION, threshold_centroid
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


def perturbed(perturbations=PERTURBATIONS) -> tuple[tuple[str, dict], ...]:
    """The renders the sensitivities need: (label, scene updates), the nominal first."""
    out = [("nominal", {})]
    for key, step, _unit in perturbations:
        name = key.split(".")[-1]
        out += [(f"{name}+", {key: step}), (f"{name}-", {key: -step})]
    return tuple(out)


def sensitivities(scene: Scene, strips: dict[str, np.ndarray], angles_deg, *,
                  threshold_fraction: float = DEFAULT_THRESHOLD_FRACTION,
                  perturbations=PERTURBATIONS) -> tuple[Sensitivity, ...]:
    """Difference the centroids of each misalignment rendered at -step and +step.

    ``strips`` maps each label of :func:`perturbed` to noise-free strips at ``angles_deg``,
    all rendered with the same seed, so that the render noise cancels in the differences.
    """
    angles = np.deg2rad(np.asarray(angles_deg, dtype=float))
    px = scene.pixel_angle_arcsec

    def centroid(label):
        return threshold_centroid(strips[label], threshold_fraction=threshold_fraction) \
            .position_px

    nominal = centroid("nominal")
    t = np.tan(angles)
    out = []
    for key, step, unit in perturbations:
        name = key.split(".")[-1]
        plus, minus = centroid(f"{name}+"), centroid(f"{name}-")
        per_unit = (plus - minus) / (2 * step) * px
        shift = (plus - nominal) * px
        fit = np.polyval(np.polyfit(t, shift, 1), t) if len(t) > 2 else shift
        out.append(Sensitivity(key, unit, step, np.rad2deg(angles), per_unit, shift,
                               float(np.abs(shift - fit).max())))
    return tuple(out)
