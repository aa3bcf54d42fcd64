"""The sensor firmware's acquire-and-track loop over a time sequence of strips: pure numpy.

The paper's loop: search the whole field until the Sun is acquired; then read only a window
of ``window_px`` pixels that holds the Sun; threshold (eq. 2); centroid (eq. 1); move the
window to follow the Sun; filter the output; when the Sun leaves the window, search the whole
field again and re-acquire it.

Positions are pixel indices in the whole array (pixel i's centre is at i), as in
:mod:`centroid.estimators`, whose :func:`~centroid.estimators.threshold_centroid` and
:func:`~centroid.estimators.resolve_threshold` do the per-frame measurement.

Per frame the tracker reports a :class:`State` and flag bits: the estimators' ``NO_SUN``,
``TRUNCATED`` and ``SATURATED``, plus :data:`WINDOW_EDGE` (the image reaches an end of the
window that lies inside the array, so part of it may be outside the pixels read).

Timing (one exposure per frame; a CCD frame cannot be read twice):

* searching: frame k reads all pixels. Sun found -> ``ACQUIRED``, the window is centred on
  the centroid for frame k + 1 and the filter restarts at the raw value. Not found ->
  ``SEARCH``.
* tracking: frame k reads ``strips[k, start:start + window_px]``. Sun found -> ``TRACK``, the
  window is re-centred on the new centroid (clipped to the array) for frame k + 1. Not found
  (the Sun left the field, or jumped farther than the window) -> ``LOST``, no position, and
  frame k + 1 searches the whole field, so a Sun still in the field is re-acquired one frame
  after it was lost.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from centroid.estimators import (
    NO_SUN,
    SATURATED,
    TRUNCATED,
    resolve_threshold,
    threshold_centroid,
)

__all__ = [
    "NO_SUN",
    "SATURATED",
    "TRUNCATED",
    "WINDOW_EDGE",
    "State",
    "TrackResult",
    "TrackerConfig",
    "track",
]

#: Flag bit of a tracked frame: the image above the threshold comes within ``edge_margin_px``
#: of an end of the window that is not an end of the array (it may be cut by the window).
WINDOW_EDGE = 8


class State(IntEnum):
    """What the tracker did on a frame.

    Attributes
    ----------
    SEARCH : 0
        Full-field read, no Sun found (nothing above the threshold, or less than
        ``min_signal``). No position.
    ACQUIRED : 1
        Full-field read, Sun found on this frame; the filter restarts here and the next frame
        reads only the window.
    TRACK : 2
        Window read, Sun found in the window.
    LOST : 3
        Was tracking, Sun not found in the window on this frame. No position; the next frame
        searches the full field.
    """

    SEARCH = 0
    ACQUIRED = 1
    TRACK = 2
    LOST = 3


@dataclass(frozen=True)
class TrackerConfig:
    """Parameters of the acquire-and-track loop.

    Parameters
    ----------
    window_px : int
        Pixels read per frame while tracking. Must exceed ``image_width_px`` (and the array
        must be at least this long; :func:`track` checks that).
    threshold : float, optional
        Fixed threshold v_g, in the strips' unit (DN or irradiance).
    threshold_fraction : float, optional
        Threshold as a fraction, in [0, 1), of the peak of the pixels read on the frame.
        Exactly one of ``threshold`` and ``threshold_fraction`` must be given. A background
        always crosses a fractional threshold, so with it set ``min_signal`` to detect the
        Sun's absence.
    min_signal : float
        Minimum sum of v' (eq. 2, strips' unit x pixels) over the pixels read to accept the
        Sun as present. 0 (the default) means anything above the threshold.
    filter_alpha : float
        Gain a of the first-order output filter, 0 < a <= 1; 1 means no filtering.
    edge_margin_px : int
        An image above threshold within this many pixels (>= 0) of a window end that is inside
        the array sets :data:`WINDOW_EDGE`. The window is re-centred on every centroid;
        touching an end of the array sets ``TRUNCATED``.
    image_width_px : float
        Expected width of the Sun's image, in pixels (34 for the reference sensor); only
        used to validate ``window_px``.

    Raises
    ------
    ValueError
        Naming the offending field.
    """

    window_px: int = 48
    threshold: float | None = None
    threshold_fraction: float | None = None
    min_signal: float = 0.0
    filter_alpha: float = 1.0
    edge_margin_px: int = 1
    image_width_px: float = 34.0

    def __post_init__(self) -> None:
        if not isinstance(self.window_px, int | np.integer) or isinstance(self.window_px, bool):
            raise ValueError(f"window_px {self.window_px!r}: must be an int")
        if not np.isfinite(self.image_width_px) or self.image_width_px <= 0:
            raise ValueError(f"image_width_px {self.image_width_px!r}: must be > 0")
        if self.window_px <= self.image_width_px:
            raise ValueError(f"window_px {self.window_px}: must exceed the image width "
                             f"image_width_px = {self.image_width_px}")
        if (self.threshold is None) == (self.threshold_fraction is None):
            raise ValueError("threshold / threshold_fraction: give exactly one")
        if self.threshold is not None and not np.isfinite(self.threshold):
            raise ValueError(f"threshold {self.threshold!r}: must be finite")
        if self.threshold_fraction is not None and not 0.0 <= self.threshold_fraction < 1.0:
            raise ValueError(f"threshold_fraction {self.threshold_fraction!r}: must be in [0, 1)")
        if not np.isfinite(self.min_signal) or self.min_signal < 0:
            raise ValueError(f"min_signal {self.min_signal!r}: must be >= 0")
        if not 0.0 < self.filter_alpha <= 1.0:
            raise ValueError(f"filter_alpha {self.filter_alpha!r}: must be in (0, 1]")
        if (not isinstance(self.edge_margin_px, int | np.integer)
                or isinstance(self.edge_margin_px, bool) or self.edge_margin_px < 0):
            raise ValueError(f"edge_margin_px {self.edge_margin_px!r}: must be an int >= 0")
        if 2 * self.edge_margin_px >= self.window_px:
            raise ValueError(f"edge_margin_px {self.edge_margin_px}: must be < window_px / 2")


@dataclass(frozen=True)
class TrackResult:
    """Per-frame output of :func:`track`, each array shaped (n_frames,).

    Attributes
    ----------
    state : int8 array
        :class:`State` codes.
    flag : uint8 array
        Flag bits: ``NO_SUN`` (SEARCH / LOST frames), ``TRUNCATED`` (the image touches an end
        of the array), ``SATURATED`` (a saturated pixel in the image), :data:`WINDOW_EDGE`.
    position_px : float64 array
        Raw centroid, pixel index in the whole array; NaN where no Sun was found.
    filtered_px : float64 array
        Filter output, pixels; NaN where no Sun was found.
    window_start : int64 array
        First pixel read on the frame (0 for a full-field read).
    pixels_read : int64 array
        Pixels read on the frame (n_pixels for a full-field read, else ``window_px``).
    """

    state: np.ndarray
    flag: np.ndarray
    position_px: np.ndarray
    filtered_px: np.ndarray
    window_start: np.ndarray
    pixels_read: np.ndarray

    @property
    def found(self) -> np.ndarray:
        """True on frames with a position (ACQUIRED or TRACK)."""
        return (self.state == State.ACQUIRED) | (self.state == State.TRACK)


def _window_start(position: float, window: int, n: int) -> int:
    """First pixel of the ``window``-pixel window centred on ``position``, inside [0, n)."""
    start = int(np.floor(position - (window - 1) / 2 + 0.5))
    return min(max(start, 0), n - window)


def _measure(values: np.ndarray, sat: np.ndarray | None, start: int, n: int,
             config: TrackerConfig, windowed: bool) -> tuple[bool, float, int]:
    """Centroid (array index), flag and presence of the pixels ``values`` read from ``start``."""
    est = threshold_centroid(values, threshold=config.threshold,
                             threshold_fraction=config.threshold_fraction, saturated=sat)
    flag = int(est.flag)
    if flag & NO_SUN:
        return False, np.nan, NO_SUN
    excess = values - resolve_threshold(values, config.threshold, config.threshold_fraction)[0]
    if config.min_signal > 0 and float(np.maximum(excess, 0).sum()) < config.min_signal:
        return False, np.nan, NO_SUN
    # The estimator's TRUNCATED means "touches an end of the pixels read"; only an end of
    # the array truncates the image, an end of the window inside the array is WINDOW_EDGE.
    idx = np.flatnonzero(excess > 0)
    lo, hi = int(idx[0]), int(idx[-1])
    stop = start + len(values)
    flag &= ~TRUNCATED
    if (start == 0 and lo == 0) or (stop == n and hi == len(values) - 1):
        flag |= TRUNCATED
    if windowed and ((start > 0 and lo <= config.edge_margin_px)
                     or (stop < n and len(values) - 1 - hi <= config.edge_margin_px)):
        flag |= WINDOW_EDGE
    return True, float(est.position_px) + start, flag


def track(strips, config: TrackerConfig, saturated=None) -> TrackResult:
    """Run the acquire-and-track loop over a time sequence of strips.

    Parameters
    ----------
    strips : (n_frames, n_pixels) array-like
        Pixel values per frame (DN or irradiance), in time order. Anything with ``.shape``
        and 2-D basic slicing ``strips[k, a:b]`` (numpy array, memmap, HDF5 dataset): only
        the pixels the firmware reads are ever indexed, so the work per tracked frame is
        proportional to ``config.window_px``, not to n_pixels.
    config : TrackerConfig
        Loop parameters.
    saturated : (n_frames, n_pixels) array-like, optional
        Non-zero where a pixel is saturated / clipped; read over the same pixels as
        ``strips``.

    Returns
    -------
    TrackResult

    Raises
    ------
    ValueError
        If ``strips`` is not 2-D, is shorter than the window, or ``saturated``'s shape differs.

    Notes
    -----
    Measurement on the n_r pixels read from ``start`` (eq. 2, then eq. 1)::

        v'_i = max(v_i - v_g, 0),   x_k = start + sum_i i v'_i / sum_i v'_i   (pixels)

    with v_g fixed or a fraction of the peak of the pixels read. The Sun is present when
    some v'_i > 0 and sum_i v'_i >= min_signal.

    Output filter, first-order IIR (exponential smoothing) with gain a::

        y_k = y_{k-1} + a (x_k - y_{k-1}),   y_k = x_k on an ACQUIRED frame

    i.e. H(z) = a / (1 - (1 - a) z^-1), unit DC gain, time constant ~ -1 / ln(1 - a) frames.
    For a step of height s at acquisition + 1 the error decays as s (1 - a)^k; for a
    constant velocity v (pixels / frame) starting at acquisition the lag x_k - y_k is
    v (1 - a) / a * (1 - (1 - a)^k), tending to v (1 - a) / a. a = 1 gives y_k = x_k.
    """
    shape = tuple(strips.shape)
    if len(shape) != 2:
        raise ValueError(f"strips of shape {shape}: must be (n_frames, n_pixels)")
    n_frames, n = shape
    if saturated is not None and tuple(saturated.shape) != shape:
        raise ValueError(f"saturated of shape {tuple(saturated.shape)}: must be {shape}")
    w = int(config.window_px)
    if w > n:
        raise ValueError(f"window_px {w}: longer than the array ({n} pixels)")

    state = np.zeros(n_frames, np.int8)
    flag = np.zeros(n_frames, np.uint8)
    position = np.full(n_frames, np.nan)
    filtered = np.full(n_frames, np.nan)
    window_start = np.zeros(n_frames, np.int64)
    pixels_read = np.zeros(n_frames, np.int64)

    tracking, start, y = False, 0, np.nan
    for k in range(n_frames):
        lo, hi = (start, start + w) if tracking else (0, n)
        values = np.asarray(strips[k, lo:hi])
        sat = None if saturated is None else np.asarray(saturated[k, lo:hi])
        window_start[k], pixels_read[k] = lo, hi - lo
        found, x, flag[k] = _measure(values, sat, lo, n, config, tracking)
        if not found:
            state[k] = State.LOST if tracking else State.SEARCH
            tracking, y = False, np.nan
            continue
        if tracking:
            state[k] = State.TRACK
            y = y + config.filter_alpha * (x - y)
        else:
            state[k] = State.ACQUIRED
            y = x
        position[k], filtered[k] = x, y
        tracking, start = True, _window_start(x, w, n)
    return TrackResult(state, flag, position, filtered, window_start, pixels_read)
