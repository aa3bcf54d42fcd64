"""Estimators by name, with their settings, for the CLI and the validation cases."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from centroid.estimators import (
    Estimate,
    Template,
    edge_position,
    phase_correlation,
    profile_fit,
    template_fit,
    threshold_centroid,
    windowed_centroid,
)

NAMES = ("centroid", "edge", "edge_midpoint", "windowed", "parabola", "gaussian", "template",
         "phase")
#: Estimators that need a noise-free reference (a template or a reference strip).
NEEDS_REFERENCE = ("template", "phase")


@dataclass(frozen=True)
class EstimatorSpec:
    """An estimator and its settings.

    Attributes
    ----------
    name : one of :data:`NAMES`
    threshold_fraction : threshold as a fraction of each strip's peak (centroid, edge, and
        the starting point of windowed and template)
    threshold : fixed threshold in the strips' unit (DN), replacing the fraction
    half_width_px : window half width of ``windowed`` (pixels)
    fit_fraction : pixels above this fraction of the peak enter parabola / gaussian
    """

    name: str = "centroid"
    threshold_fraction: float | None = 0.1
    threshold: float | None = None
    half_width_px: float = 20.0
    fit_fraction: float = 0.5

    def __post_init__(self):
        if self.name not in NAMES:
            raise ValueError(f"estimator: {self.name!r} is not one of {', '.join(NAMES)}")
        if self.threshold is not None:
            object.__setattr__(self, "threshold_fraction", None)
        elif self.threshold_fraction is None or not 0 <= self.threshold_fraction < 1:
            raise ValueError(f"threshold_fraction: {self.threshold_fraction} not in [0, 1)")
        if self.half_width_px <= 0:
            raise ValueError(f"half_width_px: {self.half_width_px} must be > 0")
        if not 0 < self.fit_fraction < 1:
            raise ValueError(f"fit_fraction: {self.fit_fraction} not in (0, 1)")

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
    if spec.name in ("edge", "edge_midpoint"):
        return edge_position(strips, midpoint=spec.name == "edge_midpoint",
                             saturated=saturated, **th)
    frac = spec.threshold_fraction if spec.threshold_fraction is not None else 0.1
    if spec.name == "windowed":
        return windowed_centroid(strips, half_width_px=spec.half_width_px,
                                 threshold_fraction=frac, saturated=saturated)
    if spec.name in ("parabola", "gaussian"):
        return profile_fit(strips, model=spec.name, fraction=spec.fit_fraction,
                           saturated=saturated)
    if spec.name == "template":
        return template_fit(strips, reference.template, threshold_fraction=frac,
                            saturated=saturated)
    return phase_correlation(strips, reference.strip, reference.centre_px,
                             threshold_fraction=frac, saturated=saturated)
