"""Estimators by name, with their settings, for the CLI and the validation cases."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from centroid.estimators import (
    DEFAULT_THRESHOLD_FRACTION,
    Estimate,
    edge_position,
    phase_correlation,
    profile_fit,
    threshold_centroid,
    windowed_centroid,
)
from centroid.template import NoiseModel, Template, truncation_aware

NAMES = ("centroid", "truncation_aware", "template", "edge", "edge_midpoint", "windowed",
         "parabola", "gaussian", "phase")
#: What each estimator is, for help texts and reports.
DESCRIPTIONS = {
    "centroid": "the paper's thresholded centroid (eq. 1, 2)",
    "truncation_aware": "the centroid where the image is whole, a fit of the visible disc "
                        "where it runs off the array",
    "template": "a fit of the known profile everywhere, weighted by the noise model "
                "(maximum likelihood)",
    "edge": "the first pixel above the threshold (the method the paper replaces)",
    "edge_midpoint": "the midpoint of the first and last pixels above the threshold",
    "windowed": "an iterated, windowed centroid of the background-subtracted profile",
    "parabola": "a parabola fitted to the pixels above half the peak",
    "gaussian": "a parabola fitted to the logarithm (a Gaussian profile)",
    "phase": "scikit-image's phase cross-correlation against a reference strip",
}
#: Estimators that need a noise-free reference (a template or a reference strip).
NEEDS_REFERENCE = ("truncation_aware", "template", "phase")


@dataclass(frozen=True)
class EstimatorSpec:
    """An estimator and its settings.

    Attributes
    ----------
    name : one of :data:`NAMES`
    threshold_fraction : threshold as a fraction of each strip's peak (centroid, edge, and
        the starting point of the iterative estimators)
    threshold : fixed threshold v_g in the strips' unit (DN above bias), replacing the
        fraction
    half_width_px : window half width of ``windowed`` (pixels)
    fit_fraction : pixels above this fraction of the peak enter parabola / gaussian
    gain_e_per_dn, noise_floor_dn : the noise model that weights the template fits
        (shot noise mu / g plus floor^2, DN^2); without a gain every pixel weighs alike
    """

    name: str = "centroid"
    threshold_fraction: float | None = DEFAULT_THRESHOLD_FRACTION
    threshold: float | None = None
    half_width_px: float = 20.0
    fit_fraction: float = 0.5
    gain_e_per_dn: float | None = None
    noise_floor_dn: float = 0.0

    def __post_init__(self):
        if self.name not in NAMES:
            raise ValueError(f"estimator: {self.name!r} is not one of {', '.join(NAMES)}")
        if self.threshold is not None:
            if not np.isfinite(self.threshold):
                raise ValueError(f"threshold: {self.threshold} is not a finite number")
            object.__setattr__(self, "threshold_fraction", None)
        elif self.threshold_fraction is None or not 0 <= self.threshold_fraction < 1:
            raise ValueError(f"threshold_fraction: {self.threshold_fraction} not in [0, 1)")
        if not self.half_width_px > 0:
            raise ValueError(f"half_width_px: {self.half_width_px} must be > 0")
        if not 0 < self.fit_fraction < 1:
            raise ValueError(f"fit_fraction: {self.fit_fraction} not in (0, 1)")
        if self.gain_e_per_dn is not None and not 0 < self.gain_e_per_dn < np.inf:
            raise ValueError(f"gain_e_per_dn: {self.gain_e_per_dn} must be > 0")
        if not 0 <= self.noise_floor_dn < np.inf:
            raise ValueError(f"noise_floor_dn: {self.noise_floor_dn} must be >= 0")

    @property
    def noise(self) -> NoiseModel | None:
        """The template fits' noise model, or None (unweighted)."""
        if self.gain_e_per_dn is None:
            return None
        return NoiseModel(self.gain_e_per_dn, self.noise_floor_dn)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Reference:
    """Noise-free material some estimators need: a template, or a strip and its centre."""

    template: Template
    strip: np.ndarray
    centre_px: float


def estimate(spec: EstimatorSpec, strips: np.ndarray, *, saturated: np.ndarray | None = None,
             reference: Reference | None = None) -> Estimate:
    """Run the named estimator on strips (..., n)."""
    th = {"threshold": spec.threshold, "threshold_fraction": spec.threshold_fraction}
    if spec.name in NEEDS_REFERENCE and reference is None:
        raise ValueError(f"estimator {spec.name!r} needs a noise-free reference")
    if spec.name == "centroid":
        return threshold_centroid(strips, saturated=saturated, **th)
    if spec.name in ("truncation_aware", "template"):
        return truncation_aware(strips, reference.template, noise=spec.noise,
                                saturated=saturated, **th,
                                whole="centroid" if spec.name == "truncation_aware"
                                else "template")
    if spec.name in ("edge", "edge_midpoint"):
        return edge_position(strips, midpoint=spec.name == "edge_midpoint",
                             saturated=saturated, **th)
    frac = spec.threshold_fraction if spec.threshold_fraction is not None \
        else DEFAULT_THRESHOLD_FRACTION
    if spec.name == "windowed":
        return windowed_centroid(strips, half_width_px=spec.half_width_px,
                                 threshold_fraction=frac, saturated=saturated)
    if spec.name in ("parabola", "gaussian"):
        return profile_fit(strips, model=spec.name, fraction=spec.fit_fraction,
                           saturated=saturated)
    return phase_correlation(strips, reference.strip, reference.centre_px,
                             threshold_fraction=frac, saturated=saturated)
