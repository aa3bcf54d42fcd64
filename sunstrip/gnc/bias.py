"""The bias between the nodes: a pixel-phase harmonic part and a piecewise-cubic rest.

A calibrated centroid's residual has the pixel's period (the S-curve: the image's edges
cross pixel boundaries), slowly modulated along the field, plus the sensor's own pattern
(PRNU, dark signal). A table of it at nodes coarser than a fraction of a pixel aliases
(linear interpolation between 36" nodes of a 57.75" period is worse than no bias). Here
the bias of one line of nodes (one axis's angle, the other indices fixed) is

    b(a) = sum_j B_j(a) [c_j0 + sum_h (c_jh cos 2 pi h phi(a) + s_jh sin 2 pi h phi(a))]
           + r(a)

with phi(a) = P tan a the image's position on the array in pixels (P = f / pitch: the
phase is fitted, so the origin does not matter), B_j hat functions on knots along the
field (the slow modulation), and r the rest at the nodes (bias minus the harmonic part)
through a natural cubic spline over each run of nodes of one class (whole images,
truncated images: a spline never crosses a class change or an invalid node). Without
harmonics, the table itself is interpolated, linearly or by the spline.

Which variant describes a sensor is chosen by its score on held-out angles
(:mod:`sunstrip.gnc.holdout`), never by the fit: a fit to the nodes always improves with
more terms. A harmonic set the nodes cannot resolve (node spacing commensurate with the
pixel, too few nodes per knot) is refused here by the conditioning of its design.

Pure numpy and SciPy; no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

#: A harmonic design whose condition number exceeds this is not resolved by the nodes:
#: its coefficients would be the noise's (aliasing), not the sensor's.
MAX_CONDITION = 1e3
#: Node classes (as :func:`sunstrip.gnc.build.node_classes`): invalid, whole, truncated.
INVALID, WHOLE = 0, 1


class Unresolved(ValueError):
    """The nodes do not resolve a variant's harmonics (too few, or commensurate with the
    pixel): the variant is not offered."""


@dataclass(frozen=True)
class BiasVariant:
    """How one axis's bias is carried between nodes.

    Attributes
    ----------
    interpolation : "linear" or "cubic" (the rest, along the axis's own angle)
    harmonics : number of pixel-phase harmonics (0: the table alone)
    knot_spacing_deg : spacing of the hat functions modulating them (None: one span
        over the field, i.e. two knots)
    """

    interpolation: str = "linear"
    harmonics: int = 0
    knot_spacing_deg: float | None = None

    @property
    def name(self) -> str:
        if not self.harmonics:
            return f"{self.interpolation} table"
        span = "field" if self.knot_spacing_deg is None else f"{self.knot_spacing_deg:g} deg"
        return f"{self.interpolation} rest + {self.harmonics} pixel harmonics ({span} knots)"


#: The plain table, linearly interpolated (no harmonics).
TABLE = BiasVariant()
#: The variants tried, simplest first (a tie goes to the simpler).
VARIANTS = (TABLE, BiasVariant("cubic"),
            *(BiasVariant("cubic", h, k) for h in (1, 2, 3) for k in (None, 0.6, 0.3)))


def pixel_phase(angle_rad: np.ndarray, pixels_per_tan: float) -> np.ndarray:
    """phi = P tan a: the image's position on the array (pixels from the boresight)."""
    return pixels_per_tan * np.tan(angle_rad)


def knots_deg(lo_deg: float, hi_deg: float, spacing_deg: float | None) -> np.ndarray:
    """Evenly spaced knots covering lo..hi (at least two)."""
    if spacing_deg is None or hi_deg - lo_deg <= spacing_deg:
        return np.array([lo_deg, hi_deg])
    n = int(np.ceil((hi_deg - lo_deg) / spacing_deg - 1e-9))
    return np.linspace(lo_deg, hi_deg, n + 1)


def harmonic_design(angle_deg: np.ndarray, pixels_per_tan: float, harmonics: int,
                    knots: np.ndarray) -> np.ndarray:
    """(n, len(knots) (1 + 2 H)) columns: hat_j(a) x (1, cos 2 pi h phi, sin 2 pi h phi).

    Outside the knots the hats are clamped (the end knots' hats are 1 beyond them).
    """
    a = np.asarray(angle_deg, np.float64)
    phi = pixel_phase(np.deg2rad(a), pixels_per_tan)
    terms = [np.ones_like(phi)]
    for h in range(1, harmonics + 1):
        terms += [np.cos(2 * np.pi * h * phi), np.sin(2 * np.pi * h * phi)]
    t = np.stack(terms, axis=-1)
    x = np.clip(a, knots[0], knots[-1])
    i = np.clip(np.searchsorted(knots, x, side="right") - 1, 0, len(knots) - 2)
    w = (x - knots[i]) / (knots[i + 1] - knots[i])
    hats = np.zeros((len(a), len(knots)))
    rows = np.arange(len(a))
    hats[rows, i] = 1 - w
    hats[rows, i + 1] += w
    return (hats[:, :, None] * t[:, None, :]).reshape(len(a), -1)


def fit_harmonics(angle_deg: np.ndarray, bias_arcsec: np.ndarray, classes: np.ndarray,
                  pixels_per_tan: float, variant: BiasVariant,
                  knots: np.ndarray) -> np.ndarray | None:
    """Least-squares coefficients (len(knots), 1 + 2 H) of one line's whole-image nodes,
    or None where the nodes do not resolve the variant (too few, or condition number
    above :data:`MAX_CONDITION`)."""
    use = (classes == WHOLE) & np.isfinite(bias_arcsec)
    b = harmonic_design(angle_deg[use], pixels_per_tan, variant.harmonics, knots)
    if use.sum() < 2 * b.shape[1]:
        return None
    scale = np.linalg.norm(b, axis=0)
    if np.any(scale == 0) or np.linalg.cond(b / scale) > MAX_CONDITION:
        return None
    coef, *_ = np.linalg.lstsq(b, bias_arcsec[use], rcond=None)
    return coef.reshape(len(knots), 1 + 2 * variant.harmonics)


def harmonic_part(angle_deg: np.ndarray, pixels_per_tan: float, knots: np.ndarray,
                  coef: np.ndarray) -> np.ndarray:
    """The harmonic part at ``angle_deg`` of one line's coefficients (len(knots), 1 + 2H)."""
    harmonics = (coef.shape[-1] - 1) // 2
    return harmonic_design(angle_deg, pixels_per_tan, harmonics, knots) @ coef.ravel()


def segments(classes: np.ndarray) -> np.ndarray:
    """A segment id per node: runs of valid nodes of one class (-1: invalid)."""
    c = np.asarray(classes)
    start = np.r_[True, c[1:] != c[:-1]]
    seg = np.cumsum(start) - 1
    return np.where(c == INVALID, -1, seg)


def cubic_coefficients(angle_deg: np.ndarray, values: np.ndarray, classes: np.ndarray,
                       interpolation: str) -> np.ndarray:
    """Per interval between nodes, (n - 1, 4) polynomial coefficients in the interval's
    local coordinate u = a - a_i (deg), highest power first; NaN across a class change or
    an invalid node. "linear" gives the chord, "cubic" a natural spline over each run."""
    a = np.asarray(angle_deg, np.float64)
    out = np.full((len(a) - 1, 4), np.nan)
    seg = segments(classes)
    for s in np.unique(seg[seg >= 0]):
        idx = np.flatnonzero(seg == s)
        if len(idx) < 2:
            continue
        x, y = a[idx], np.asarray(values, np.float64)[idx]
        if interpolation == "cubic" and len(idx) >= 3:
            c = CubicSpline(x, y, bc_type="natural").c.T
        else:
            slope = np.diff(y) / np.diff(x)
            c = np.stack([np.zeros_like(slope), np.zeros_like(slope), slope, y[:-1]], 1)
        out[idx[:-1]] = c
    return out


def evaluate_piecewise(coef: np.ndarray, nodes_deg: np.ndarray, i: np.ndarray,
                       angle_deg: np.ndarray) -> np.ndarray:
    """Per-interval cubics at ``angle_deg``: ``coef`` (N, 4) the rows of the intervals
    ``i`` (N,) of ``nodes_deg`` the points fall in."""
    u = angle_deg - nodes_deg[i]
    return ((coef[:, 0] * u + coef[:, 1]) * u + coef[:, 2]) * u + coef[:, 3]
