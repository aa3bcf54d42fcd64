"""Position estimators for batches of strips shaped (..., n_pixels): pure numpy.

Positions are in pixel indices: pixel i's centre is at i, the array's centre at
(n - 1) / 2. Every estimator returns an :class:`Estimate` with a validity flag per strip.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np


class StripFlag(enum.IntFlag):
    """Flag bits of an estimate (one per strip)."""

    NO_SUN = 1        # nothing above the threshold
    TRUNCATED = 2     # the image above the threshold touches an end of the array
    SATURATED = 4     # a saturated / clipped pixel lies in the image
    NON_FINITE = 8    # a pixel's irradiance was not a finite number: no position


NO_SUN, TRUNCATED, SATURATED, NON_FINITE = StripFlag

#: What counts as the image: the pixels above this fraction of its peak. A diffracted
#: image's wings (5e-3 of the peak a pixel beyond the limb, falling as 1/x^2 over the
#: whole array) never reach it, so a noise-free image touches an end of the array only
#: where its body does, and its centroid above it is the body's.
IMAGE_FRACTION = 0.01
#: The default threshold v_g: 10 % of the peak above bias (the paper gives no value; at
#: 10 % the image covers the paper's "thirty-odd" pixels).
DEFAULT_THRESHOLD_FRACTION = 0.1


@dataclass(frozen=True)
class Estimate:
    """Positions (pixel index, float64) and flags (uint8 bits) of a batch of strips."""

    position_px: np.ndarray
    flag: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        """True where no flag is set."""
        return self.flag == 0


def resolve_threshold(strips: np.ndarray, threshold: float | None,
                      threshold_fraction: float | None) -> np.ndarray:
    """The threshold v_g per strip, shape (..., 1): fixed (DN) or a fraction of the peak.

    Exactly one of ``threshold`` (same unit as the strips) and ``threshold_fraction``
    (of each strip's maximum) must be given.
    """
    if (threshold is None) == (threshold_fraction is None):
        raise ValueError("give exactly one of threshold and threshold_fraction")
    if threshold is not None:
        return np.full((*strips.shape[:-1], 1), threshold, dtype=np.float64)
    if not 0.0 <= threshold_fraction < 1.0:
        raise ValueError(f"threshold_fraction {threshold_fraction}: must be in [0, 1)")
    return threshold_fraction * strips.max(axis=-1, keepdims=True).astype(np.float64)


def _flags(above: np.ndarray, saturated: np.ndarray | None) -> np.ndarray:
    """Flag bits from the above-threshold mask (..., n) and an optional saturation mask."""
    flag = np.where(above.any(axis=-1), 0, NO_SUN).astype(np.uint8)
    flag |= np.where(above[..., 0] | above[..., -1], TRUNCATED, 0).astype(np.uint8)
    if saturated is not None:
        flag |= np.where((np.asarray(saturated) != 0) & above, True, False).any(axis=-1) \
            .astype(np.uint8) * np.uint8(SATURATED)
    return flag


def threshold_centroid(strips: np.ndarray, *, threshold: float | None = None,
                       threshold_fraction: float | None = None,
                       saturated: np.ndarray | None = None, chunk: int = 2048,
                       threads: int = 2) -> Estimate:
    """The paper's thresholded centroid (eq. 2, then eq. 1).

    Parameters
    ----------
    strips : (..., n) array
        Pixel values (DN or irradiance).
    threshold : float, optional
        Fixed threshold v_g, in the strips' unit.
    threshold_fraction : float, optional
        Threshold as a fraction of each strip's maximum.
    saturated : (..., n) array, optional
        Non-zero where a pixel is saturated or clipped (the detector's flags).
    chunk : int
        Strips per step: the temporaries stay in the core's cache.
    threads : int
        Chunks run on this many threads (numpy releases the GIL in its loops).

    Notes
    -----
    v'_i = v_i - v_g where positive, else 0   (eq. 2)
    x_c = sum_i i v'_i / sum_i v'_i           (eq. 1, in pixels; times the pitch b in mm)
    The centroid of the area under the profile and above the threshold line (Fig. 2).
    Both sums come from one matrix product of v' with [1, i].
    """
    strips = np.asarray(strips)
    shape, n = strips.shape[:-1], strips.shape[-1]
    flat = strips.reshape(-1, n)
    dtype = np.float32 if flat.dtype == np.float32 else np.float64
    moments = np.stack([np.ones(n), np.arange(n)], axis=1).astype(dtype)
    resolve_threshold(flat[:0], threshold, threshold_fraction)     # check the arguments
    top = np.finfo(dtype).max                  # a two-sided clip has numpy's fast SIMD loop
    pos = np.empty(len(flat))
    flag = np.empty(len(flat), np.uint8)
    sat = None if saturated is None else np.asarray(saturated).reshape(-1, n)

    def run(lo: int, hi: int, tmp: np.ndarray) -> None:
        t = tmp[: hi - lo]
        if threshold is not None:
            np.subtract(flat[lo:hi], dtype(threshold), out=t, casting="unsafe")
        else:
            vg = (threshold_fraction * flat[lo:hi].max(axis=-1, keepdims=True)).astype(dtype)
            np.subtract(flat[lo:hi], vg, out=t, casting="unsafe")
        np.clip(t, dtype(0), top, out=t)
        m = t @ moments                                   # (k, 2): sum v', sum i v'
        with np.errstate(invalid="ignore", divide="ignore"):
            pos[lo:hi] = m[:, 1].astype(np.float64) / m[:, 0]
        f = np.where(m[:, 0] > 0, 0, NO_SUN).astype(np.uint8)
        f |= ((t[:, 0] > 0) | (t[:, -1] > 0)).view(np.uint8) * np.uint8(TRUNCATED)
        if sat is not None:
            f |= ((sat[lo:hi] != 0) & (t > 0)).any(axis=-1).view(np.uint8) * np.uint8(SATURATED)
        flag[lo:hi] = f

    starts = range(0, len(flat), chunk)
    workers = max(1, min(threads, len(starts)))
    bufs = [np.empty((min(chunk, max(len(flat), 1)), n), dtype) for _ in range(workers)]
    if workers == 1:
        for lo in starts:
            run(lo, min(lo + chunk, len(flat)), bufs[0])
    else:
        from concurrent.futures import ThreadPoolExecutor

        def lane(w: int) -> None:
            for lo in starts[w::workers]:
                run(lo, min(lo + chunk, len(flat)), bufs[w])

        with ThreadPoolExecutor(workers) as pool:
            list(pool.map(lane, range(workers)))
    pos[flag & NO_SUN > 0] = np.nan
    return Estimate(pos.reshape(shape), flag.reshape(shape))


def _starting_point(strips: np.ndarray, threshold_fraction: float, saturated):
    """The thresholded centroid (its flags) and a start x (..., 1): the array's centre
    where there is no Sun, for the iterative estimators."""
    start = threshold_centroid(strips, threshold_fraction=threshold_fraction,
                               saturated=saturated)
    n = strips.shape[-1]
    x = np.where(np.isnan(start.position_px), (n - 1) / 2, start.position_px)[..., None]
    return start, x


def edge_position(strips: np.ndarray, *, threshold: float | None = None,
                  threshold_fraction: float | None = None, midpoint: bool = False,
                  saturated: np.ndarray | None = None) -> Estimate:
    """The traditional edge detection the centroid replaces.

    ``midpoint=False``: the index x_1 of the first pixel above the threshold (the paper's
    baseline; it sits a solar radius before the centre, a constant that calibration
    removes). ``midpoint=True``: (first + last) / 2 of the pixels above the threshold.

    Notes
    -----
    The answer is an integer (or half-integer) pixel index: its error against the true
    edge is uniform over +-0.5 px (the quantisation this method cannot get below) and it
    moves with intensity, gain and threshold.
    """
    strips = np.asarray(strips)
    vg = resolve_threshold(strips, threshold, threshold_fraction)
    above = strips > vg
    n = strips.shape[-1]
    first = np.argmax(above, axis=-1).astype(np.float64)
    last = (n - 1 - np.argmax(above[..., ::-1], axis=-1)).astype(np.float64)
    pos = 0.5 * (first + last) if midpoint else first
    flag = _flags(above, saturated)
    return Estimate(np.where(flag & NO_SUN, np.nan, pos), flag)


def windowed_centroid(strips: np.ndarray, *, half_width_px: float, iterations: int = 4,
                      threshold_fraction: float = DEFAULT_THRESHOLD_FRACTION,
                      background: float | None = None,
                      saturated: np.ndarray | None = None) -> Estimate:
    """Iteratively re-centred windowed centroid of the background-subtracted profile.

    Starts at the thresholded centroid; then, ``iterations`` times, takes the centroid of
    v - b inside [x - h, x + h], the two boundary pixels weighted by the fraction of
    them inside the window (so the answer moves continuously with x).

    Parameters
    ----------
    half_width_px : float
        h, pixels; a little more than the image's half width uses all its signal.
    background : float, optional
        b, in the strips' unit; default the median of each strip's pixels outside the
        window of the first estimate.

    Notes
    -----
    Unlike the thresholded centroid it keeps the image's skirts (more signal, the same
    symmetric weighting) and stops the noise of the far pixels at the window.
    """
    strips = np.asarray(strips, dtype=np.float64)
    n = strips.shape[-1]
    start, x = _starting_point(strips, threshold_fraction, saturated)
    i = np.arange(n, dtype=np.float64)
    if background is None:
        outside = np.abs(i - x) > half_width_px + 1
        masked = np.where(outside, strips, np.nan)
        b = np.nan_to_num(np.nanmedian(masked, axis=-1, keepdims=True)) \
            if outside.any() else np.zeros_like(x)
    else:
        b = np.full_like(x, background)
    v = strips - b
    for _ in range(iterations):
        w = np.clip(half_width_px + 0.5 - np.abs(i - x), 0.0, 1.0)
        s0 = (w * v).sum(-1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            x = (w * v * i).sum(-1, keepdims=True) / s0
    pos = x[..., 0]
    return Estimate(np.where(start.flag & NO_SUN, np.nan, pos), start.flag)


def profile_fit(strips: np.ndarray, *, model: str = "parabola", fraction: float = 0.5,
                saturated: np.ndarray | None = None) -> Estimate:
    """Least-squares fit of a parabola (or a Gaussian) to the pixels above a peak fraction.

    Parameters
    ----------
    model : "parabola" or "gaussian"
        Parabola fitted to v (the paper's "near-parabolic profile"), or a parabola
        fitted to ln v (a Gaussian profile, Caruana's method).
    fraction : float
        Pixels above ``fraction`` x the peak are fitted.

    Notes
    -----
    With u = i - i_peak and v ~ c0 + c1 u + c2 u^2, the vertex is i_peak - c1 / (2 c2);
    the normal equations are solved per strip, batched.
    """
    strips = np.asarray(strips, dtype=np.float64)
    n = strips.shape[-1]
    peak_at = np.argmax(strips, axis=-1)[..., None]
    peak = np.take_along_axis(strips, peak_at, -1)
    mask = strips > fraction * peak
    y = strips
    if model == "gaussian":
        mask &= strips > 0
        y = np.log(np.where(mask, strips, 1.0))
    elif model != "parabola":
        raise ValueError(f"model {model!r}: parabola or gaussian")
    u = np.arange(n) - peak_at
    m = mask.astype(np.float64)
    pw = [(m * u**k).sum(-1) for k in range(5)]
    rhs = np.stack([(m * y * u**k).sum(-1) for k in range(3)], -1)
    a = np.stack([np.stack([pw[r + c] for c in range(3)], -1) for r in range(3)], -2)
    ok = mask.sum(-1) >= 3
    a = np.where(ok[..., None, None], a, np.eye(3))
    coef = np.linalg.solve(a, rhs[..., None])[..., 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        pos = peak_at[..., 0] - coef[..., 1] / (2 * coef[..., 2])
    flag = _flags(mask, saturated)
    flag |= np.where(ok & (coef[..., 2] < 0), 0, NO_SUN).astype(np.uint8)
    return Estimate(np.where(flag & NO_SUN, np.nan, pos), flag)


def phase_correlation(strips: np.ndarray, reference: np.ndarray, reference_centre_px: float,
                      *, upsample: int = 100,
                      threshold_fraction: float = DEFAULT_THRESHOLD_FRACTION,
                      saturated: np.ndarray | None = None) -> Estimate:
    """scikit-image's ``phase_cross_correlation`` against a reference strip (an outside peer).

    The position is the reference's centre minus the registering shift; sub-pixel by
    upsampled cross-correlation (Guizar-Sicairos et al. 2008). One call per strip.
    """
    from skimage.registration import phase_cross_correlation

    strips = np.asarray(strips, dtype=np.float64)
    shape, n = strips.shape[:-1], strips.shape[-1]
    flat = strips.reshape(-1, n)
    ref = np.asarray(reference, dtype=np.float64)
    pos = np.empty(len(flat))
    for k, row in enumerate(flat):
        shift, _, _ = phase_cross_correlation(ref, row, upsample_factor=upsample,
                                              normalization=None)
        pos[k] = reference_centre_px - shift[0]
    vg = resolve_threshold(strips, None, threshold_fraction)
    flag = _flags(strips > vg, saturated)
    pos = pos.reshape(shape)
    return Estimate(np.where(flag & NO_SUN, np.nan, pos), flag)
