"""Template fits: the known image profile fitted to a strip, the whole image or what of it
the array still sees. Pure numpy (scipy for the B-spline).

A :class:`Template` is the noise-free, pixel-integrated profile T(s) of the Sun's image as
a function of the offset s = i - x (pixels) of pixel i from the image centre x, a cubic
B-spline with unit peak. :func:`template_fit` fits v_i ~ a T(i - x) + c by least squares,
weighted by the detector's noise variance when a :class:`NoiseModel` is given: then it is
the maximum-likelihood estimate for Gaussian pixel noise and reaches the Cramer-Rao bound.
:func:`truncation_aware` keeps the paper's centroid for whole images and fits the visible
part of the disc where the image runs off the array.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from centroid.estimators import NO_SUN, TRUNCATED, Estimate, threshold_centroid

#: Knot spacing (pixels) of a template fitted to rendered strips. The finest structure of
#: the pixel-integrated profile is the limb smeared over one pixel; 0.2 px resolves it
#: (a closed-form profile is reproduced within 1e-3 of its peak, a test) while ~450
#: samples of a 901-frame sweep fall between two knots and average the render noise.
TEMPLATE_KNOT_PX = 0.2
#: The template spans the offsets where a strip is above this fraction of its peak (plus
#: two pixels): a diffracted image's wings, 1/x^2 over the whole array, fall below it
#: within about four pixels of the limb; a spline out to the array's ends would have too
#: few samples between its far knots.
TEMPLATE_FLOOR = 1e-3
#: Step (pixels) of the lookup table a template is evaluated on.
LOOKUP_STEP_PX = 0.005
#: Gauss-Newton iterations of a fit, and the largest step one may take (pixels).
FIT_ITERATIONS = 10
MAX_STEP_PX = 2.0


@dataclass(frozen=True)
class NoiseModel:
    """Pixel noise variance in the strips' unit (DN): var_i = max(mu_i, 0) / g + floor^2.

    Attributes
    ----------
    gain_e_per_dn : g, electrons per DN (shot noise: mu / g DN^2 for mu DN of signal)
    floor_dn : rms of the signal-independent noise (read, quantisation), DN
    """

    gain_e_per_dn: float
    floor_dn: float

    def variance(self, mean: np.ndarray) -> np.ndarray:
        return np.maximum(mean, 0.0) / self.gain_e_per_dn + self.floor_dn**2


@dataclass(frozen=True)
class Template:
    """A noise-free strip profile T(s) against the offset s = i - x from the image centre.

    Attributes
    ----------
    knots_px : full (clamped) knot vector of the cubic B-spline, pixels of offset
    coefficients : its coefficients; the profile has unit peak
    scale : the offsets are stretched by this factor: ``scale`` = R / R_0 puts the
        template built for a disc of radius R_0 onto a disc of radius R (solar distance)
    """

    knots_px: np.ndarray
    coefficients: np.ndarray
    scale: float = 1.0
    _table: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        from scipy.interpolate import BSpline

        spline = BSpline(self.knots_px, self.coefficients, 3, extrapolate=False)
        s = np.arange(self.knots_px[0], self.knots_px[-1] + LOOKUP_STEP_PX / 2, LOOKUP_STEP_PX)
        value = np.nan_to_num(spline(s))
        slope = np.nan_to_num(spline.derivative()(s))
        object.__setattr__(self, "_table", (s * self.scale, value, slope / self.scale))

    def __call__(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """T(s) and dT/ds (linear interpolation in a 0.005 px table), 0 outside it."""
        grid, value, slope = self._table
        return (np.interp(s, grid, value, left=0.0, right=0.0),
                np.interp(s, grid, slope, left=0.0, right=0.0))

    def scaled(self, factor: float) -> Template:
        """The same profile on a disc ``factor`` times larger (offsets x factor)."""
        return Template(self.knots_px, self.coefficients, self.scale * factor)

    def half_width_px(self, level: float) -> float:
        """The outer offset at which the profile falls to ``level`` (of its unit peak)."""
        grid, value, _ = self._table
        above = np.flatnonzero(value >= level)
        return float(grid[above[-1]]) if above.size else 0.0

    def to_dict(self) -> dict:
        return {"knots_px": self.knots_px.tolist(), "coefficients": self.coefficients.tolist(),
                "scale": self.scale}

    @classmethod
    def from_dict(cls, data: dict) -> Template:
        """Inverse of :meth:`to_dict`; ValueError naming the key on a malformed dict."""
        try:
            knots = np.asarray(data["knots_px"], np.float64)
            coef = np.asarray(data["coefficients"], np.float64)
            scale = float(data.get("scale", 1.0))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"template: {exc}") from exc
        if knots.ndim != 1 or coef.shape != (len(knots) - 4,) or np.any(np.diff(knots) < 0) \
                or not (np.all(np.isfinite(knots)) and np.all(np.isfinite(coef))) \
                or not scale > 0:
            raise ValueError("template: knots_px / coefficients are not a cubic B-spline")
        return cls(knots, coef, scale)


def template_from_strips(strips: np.ndarray, centre_px: np.ndarray, *,
                         knot_px: float = TEMPLATE_KNOT_PX) -> Template:
    """Fit a :class:`Template` to noise-free strips whose image centres are known.

    Parameters
    ----------
    strips : (m, n) noise-free strips with the whole image on the array
    centre_px : (m,) their image centres (pixel index)
    knot_px : knot spacing of the least-squares cubic spline (pixels)

    Notes
    -----
    Every pixel of every strip is a sample (i - x_k, v_ki / sum_i v_ki) of the profile;
    frames at many sub-pixel phases fill the curve. Normalising by each strip's sum
    removes the slow change of the flux with angle; the least-squares spline averages the
    render noise of the samples between two knots. The spline spans the offsets where
    any strip has signal above :data:`TEMPLATE_FLOOR` of the peak, plus two pixels, and
    is scaled to unit peak. Where the frames'
    sub-pixel phases leave a gap wider than the knot spacing (a coarse sweep, or a
    two-axis grid whose other axis does not move the image), the knots are spread to 1.5
    times the gap; past a pixel there is no template (ValueError).
    """
    from scipy.interpolate import make_lsq_spline

    strips = np.asarray(strips, dtype=np.float64)
    n = strips.shape[-1]
    centre_px = np.asarray(centre_px, np.float64)
    knot_px = max(knot_px, 1.5 * _largest_phase_gap(centre_px))
    if knot_px > 1.0:
        raise ValueError(f"template: the frames' images sit at too few sub-pixel phases "
                         f"(a gap of {_largest_phase_gap(centre_px):.2f} px) to draw the "
                         "profile; render a finer or a denser sweep")
    s = (np.arange(n)[None, :] - centre_px[:, None]).ravel()
    v = (strips / strips.sum(axis=-1, keepdims=True)).ravel()
    lit = np.abs(s[v > TEMPLATE_FLOOR * v.max()])
    half = min(np.ceil(lit.max()) + 2.0, np.floor(np.abs(s).max()))
    keep = np.abs(s) <= half
    order = np.argsort(s[keep], kind="stable")
    s, v = s[keep][order], v[keep][order]
    inner = np.arange(-half + knot_px, half - knot_px / 2, knot_px)
    knots = np.concatenate([[-half] * 4, inner, [half] * 4])
    spline = make_lsq_spline(s, v, knots, k=3)
    peak = spline(np.arange(-half, half, 0.01)).max()
    if not (np.all(np.isfinite(spline.c)) and peak > 0):
        raise ValueError("template: the least-squares spline is undetermined (too few "
                         "frames between two knots)")
    return Template(knots, spline.c / peak)


def _largest_phase_gap(centre_px: np.ndarray) -> float:
    """The largest gap (pixels) between the frames' sub-pixel phases, around the circle:
    a template's knots must be farther apart than it, or an interval has no sample."""
    phases = np.unique(np.mod(-np.asarray(centre_px, np.float64), 1.0))
    if phases.size == 0:
        return 1.0
    return float(np.max(np.diff(np.concatenate([phases, phases[:1] + 1.0]))))


def _edge_start(strips: np.ndarray, template: Template, threshold: np.ndarray) -> np.ndarray:
    """A start (..., 1) for truncated images: the inner threshold crossing +- the template's
    half width at that level (the centre may lie beyond the array's end)."""
    n = strips.shape[-1]
    above = strips > threshold
    peak = strips.max(axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        level = np.clip(threshold / peak, 0.0, 0.999)
    levels, inverse = np.unique(np.round(level, 3), return_inverse=True)
    width = np.array([template.half_width_px(lv) for lv in levels])[inverse].reshape(level.shape)
    first = np.argmax(above, axis=-1)[..., None] - 0.5
    last = (n - 1 - np.argmax(above[..., ::-1], axis=-1))[..., None] + 0.5
    high_end = above[..., -1:] & ~above[..., :1]       # runs off the high end
    return np.where(high_end, first + width, last - width)


def template_fit(strips: np.ndarray, template: Template, start_px: np.ndarray, *,
                 noise: NoiseModel | None = None,
                 iterations: int = FIT_ITERATIONS) -> np.ndarray:
    """Fit v_i ~ a T(i - x) + c to each strip; the centres x (pixels).

    Parameters
    ----------
    strips : (..., n) pixel values (DN above bias, or irradiance)
    template : the profile T
    start_px : (...) starting centres (a centroid; for a truncated image its edge)
    noise : pixel noise model; None weights every pixel alike

    Notes
    -----
    Weighted least squares, sum_i w_i (v_i - a T(i - x) - c)^2 with w_i = 1 / var_i: for
    each x the amplitude a and offset c follow by linear least squares, then x moves by a
    Gauss-Newton step dx = sum w r J / sum w J^2, J = -a T'(i - x), at most 2 px. The
    weights come from the data on the first pass and from the fitted model after it
    (iteratively reweighted least squares): for Gaussian noise whose variance follows the
    mean this is the maximum-likelihood estimate up to the variance's own information,
    which is negligible at the shot noise of thousands of electrons. The image's pixels
    beyond the array's ends are simply not in the sums, so a truncated image is fitted by
    what is left of it. Only what is in the strip matters: the fit stays valid where the
    centroid is biased by truncation.
    """
    strips = np.asarray(strips, dtype=np.float64)
    n = strips.shape[-1]
    i = np.arange(n, dtype=np.float64)
    x = np.asarray(start_px, np.float64)[..., None]
    w = 1.0 / noise.variance(strips) if noise is not None else np.ones_like(strips)
    with np.errstate(invalid="ignore", divide="ignore"):
        for _ in range(iterations):
            t, d = template(i - x)
            sw, st, stt = w.sum(-1, keepdims=True), (w * t).sum(-1, keepdims=True), \
                (w * t * t).sum(-1, keepdims=True)
            sv, stv = (w * strips).sum(-1, keepdims=True), (w * t * strips).sum(-1, keepdims=True)
            det = stt * sw - st * st
            a = (stv * sw - st * sv) / det
            c = (stt * sv - st * stv) / det
            jac = -a * d
            step = (w * (strips - a * t - c) * jac).sum(-1, keepdims=True) \
                / (w * jac * jac).sum(-1, keepdims=True)
            x = x + np.clip(np.nan_to_num(step), -MAX_STEP_PX, MAX_STEP_PX)
            if noise is not None:
                w = 1.0 / noise.variance(a * template(i - x)[0] + c)
    return x[..., 0]


def truncation_aware(strips: np.ndarray, template: Template, *, threshold=None,
                     threshold_fraction=None, noise: NoiseModel | None = None,
                     saturated: np.ndarray | None = None, whole: str = "centroid") -> Estimate:
    """The paper's centroid where the image is whole, a template fit where it is truncated.

    Parameters
    ----------
    threshold, threshold_fraction : the centroid's threshold (eq. 2), as for
        :func:`centroid.estimators.threshold_centroid`
    whole : "centroid" keeps the thresholded centroid for whole images; "template" fits
        the template everywhere (the near-bound estimator)

    Notes
    -----
    The flag decides: strips flagged TRUNCATED (the image above the threshold touches an
    end of the array) are fitted from their inner edge. Flags are the centroid's, so a
    calibration can treat the two kinds of strip apart.
    """
    strips = np.asarray(strips, dtype=np.float64)
    est = threshold_centroid(strips, threshold=threshold, threshold_fraction=threshold_fraction,
                             saturated=saturated)
    pos = est.position_px.copy()
    sun = (est.flag & NO_SUN) == 0
    cut = sun & ((est.flag & TRUNCATED) > 0)
    fit = cut if whole == "centroid" else sun
    if fit.any():
        sub = strips[fit]
        if threshold is not None:
            vg = np.full((len(sub), 1), float(threshold))
        else:
            vg = threshold_fraction * sub.max(axis=-1, keepdims=True)
        start = np.where(cut[fit], _edge_start(sub, template, vg)[:, 0], pos[fit])
        pos[fit] = template_fit(sub, template, start, noise=noise)
    return Estimate(pos, est.flag)
