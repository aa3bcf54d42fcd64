"""The acquire-and-track loop on synthetic limb-darkened Sun profiles."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from centroid.estimators import NO_SUN, SATURATED, TRUNCATED, threshold_centroid
from centroid.tracker import WINDOW_EDGE, State, TrackerConfig, TrackResult, track

N = 150          # pixels
WIDTH = 34.0     # Sun's image, pixels
PEAK = 3000.0    # DN
BACKGROUND = 100.0
NOISE = 2.0      # DN rms
THRESHOLD = 500.0


def sun_profile(centre: float, n: int = N, width: float = WIDTH) -> np.ndarray:
    """Pixel-averaged projection of a limb-darkened disc, peak ~1, centred on ``centre``."""
    sub = 16
    x = np.arange(n)[:, None] + (np.arange(sub) + 0.5) / sub - 0.5
    u = np.clip((x - centre) / (width / 2), -1.0, 1.0)
    mu = np.sqrt(1.0 - u**2)
    return (mu * (0.4 + 0.6 * mu)).mean(axis=1)


def frames(centres, seed: int = 0, noise: float = NOISE) -> np.ndarray:
    """(n_frames, N) DN strips: the Sun at ``centres`` (NaN: absent) on a noisy background."""
    rng = np.random.default_rng(seed)
    out = np.full((len(centres), N), BACKGROUND) + noise * rng.standard_normal((len(centres), N))
    for k, c in enumerate(centres):
        if np.isfinite(c):
            out[k] += PEAK * sun_profile(c)
    return out


def config(**kw) -> TrackerConfig:
    kw.setdefault("threshold", THRESHOLD)
    return TrackerConfig(**kw)


class Recorder:
    """Wraps a 2-D array and records every (frame, column) it is indexed at."""

    def __init__(self, a: np.ndarray):
        self.a, self.shape, self.read = a, a.shape, np.zeros(a.shape, np.int64)

    def __getitem__(self, key):
        self.read[key] += 1
        return self.a[key]


def states(r: TrackResult) -> list[State]:
    return [State(s) for s in r.state]


# -- configuration ---------------------------------------------------------------------------

@pytest.mark.parametrize(("kw", "field"), [
    ({"window_px": 30}, "window_px"),
    ({"window_px": 34}, "window_px"),
    ({"window_px": 48.0}, "window_px"),
    ({"threshold": None}, "threshold"),
    ({"threshold_fraction": 0.2}, "threshold"),
    ({"threshold": None, "threshold_fraction": 1.0}, "threshold_fraction"),
    ({"min_signal": -1.0}, "min_signal"),
    ({"filter_alpha": 0.0}, "filter_alpha"),
    ({"filter_alpha": 1.5}, "filter_alpha"),
    ({"edge_margin_px": -1}, "edge_margin_px"),
    ({"edge_margin_px": 24}, "edge_margin_px"),
    ({"image_width_px": 0.0}, "image_width_px"),
])
def test_config_rejects_bad_fields_by_name(kw, field):
    with pytest.raises(ValueError, match=field):
        config(**kw)


def test_config_is_frozen_and_has_the_documented_defaults():
    c = config()
    assert (c.window_px, c.min_signal, c.filter_alpha) == (48, 0.0, 1.0)
    with pytest.raises(AttributeError):
        c.window_px = 60


def test_track_checks_its_inputs():
    with pytest.raises(ValueError, match="n_frames"):
        track(np.zeros(N), config())
    with pytest.raises(ValueError, match="window_px"):
        track(np.zeros((3, 40)), config())
    with pytest.raises(ValueError, match="saturated"):
        track(np.zeros((3, N)), config(), saturated=np.zeros((2, N)))


# -- acquisition and loss --------------------------------------------------------------------

def test_no_sun_searches_every_frame_with_no_position():
    r = track(frames([np.nan] * 20), config(filter_alpha=0.3))
    assert states(r) == [State.SEARCH] * 20
    assert np.isnan(r.position_px).all() and np.isnan(r.filtered_px).all()
    assert (r.flag == NO_SUN).all()
    assert (r.pixels_read == N).all() and (r.window_start == 0).all()
    assert not r.found.any()


def test_sun_entering_from_the_low_end_is_truncated_then_tracked():
    true = np.arange(-25.0, 45.0, 1.5)
    r = track(frames(true), config())
    s = r.state
    first = int(np.argmax(s != State.SEARCH))
    assert (s[:first] == State.SEARCH).all() and first > 0
    assert s[first] == State.ACQUIRED and (s[first + 1:] == State.TRACK).all()
    assert true[first] < -WIDTH / 2 + 6          # acquired while only a sliver is in view
    trunc = (r.flag & TRUNCATED) > 0
    partial = true - WIDTH / 2 < 0
    # Truncated exactly while the image above threshold reaches pixel 0 ...
    assert trunc[first] and not trunc[partial == 0].any()
    # ... which the full-strip estimator agrees with, frame by frame.
    ref = threshold_centroid(frames(true), threshold=THRESHOLD)
    found = r.found
    np.testing.assert_array_equal(trunc[found], (ref.flag[found] & TRUNCATED) > 0)
    # A truncated centroid is biased inwards; once whole, the position is right.
    whole = found & ~trunc
    cut = found & (true < WIDTH / 2 - 3)                    # > 3 px of the image outside
    assert cut.sum() >= 5 and trunc[cut].all()
    assert np.all(r.position_px[cut] > true[cut] + 0.5)
    np.testing.assert_allclose(r.position_px[whole], true[whole], atol=0.15)
    assert (r.window_start[found][1:] >= 0).all()


def test_sun_entering_from_the_high_end_is_truncated_then_tracked():
    true = np.arange(N + 24.0, N - 45.0, -1.5)
    r = track(frames(true, seed=1), config())
    s = r.state
    first = int(np.argmax(s != State.SEARCH))
    assert first > 0 and s[first] == State.ACQUIRED and (s[first + 1:] == State.TRACK).all()
    trunc = (r.flag & TRUNCATED) > 0
    assert trunc[first] and trunc[first + 1]
    assert not trunc[true + WIDTH / 2 < N - 1].any()
    cut = r.found & (true > N - 1 - WIDTH / 2 + 3)
    assert cut.sum() >= 5 and trunc[cut].all()
    assert np.all(r.position_px[cut] < true[cut] - 0.5)
    whole = r.found & ~trunc
    assert whole.sum() > 10
    np.testing.assert_allclose(r.position_px[whole], true[whole], atol=0.15)
    # The window stays clipped to the array.
    assert (r.window_start + r.pixels_read <= N).all()


def test_sun_leaving_the_field_is_lost_once_then_searched_for():
    true = np.arange(100.0, N + 30.0, 2.0)
    r = track(frames(true, seed=2), config(filter_alpha=0.5))
    s = states(r)
    lost = s.index(State.LOST)
    assert s[0] == State.ACQUIRED and set(s[1:lost]) == {State.TRACK}
    assert s[lost + 1:] == [State.SEARCH] * (len(s) - lost - 1) and len(s) - lost > 3
    assert (r.flag[lost - 3:lost] & TRUNCATED).all()       # it was leaving through the end
    assert np.isnan(r.position_px[lost:]).all() and np.isnan(r.filtered_px[lost:]).all()
    assert r.pixels_read[lost] == 48 and (r.pixels_read[lost + 1:] == N).all()
    assert true[lost] - WIDTH / 2 > N - 6      # held on to the last sliver


def test_jump_larger_than_the_window_is_lost_then_reacquired_next_frame():
    true = np.r_[np.linspace(40.0, 45.0, 10), np.linspace(110.0, 112.0, 10)]
    r = track(frames(true, seed=3), config(filter_alpha=0.4))
    s = states(r)
    assert s[:10] == [State.ACQUIRED] + [State.TRACK] * 9
    assert s[10] == State.LOST and np.isnan(r.position_px[10])
    assert s[11] == State.ACQUIRED and s[12:] == [State.TRACK] * 8
    np.testing.assert_allclose(r.position_px[11:], true[11:], atol=0.1)
    # The filter restarts at the raw value on re-acquisition: no lag from the old place.
    assert r.filtered_px[11] == r.position_px[11]
    assert abs(r.filtered_px[12] - true[12]) < 0.3


def test_jump_inside_the_window_is_followed_with_a_window_edge_flag():
    true = np.r_[np.full(5, 70.0), np.full(6, 80.0)]         # 10 px: image runs off the window
    r = track(frames(true, seed=4, noise=0.0), config())
    assert states(r) == [State.ACQUIRED] + [State.TRACK] * 10
    assert r.flag[5] & WINDOW_EDGE and not (r.flag[[4, 6, 7]] & WINDOW_EDGE).any()
    assert 70 < r.position_px[5] < 80                          # cut by the window: biased
    np.testing.assert_allclose(r.position_px[6:], 80.0, atol=0.1)


def test_min_signal_rejects_a_faint_glint():
    strips = frames([np.nan] * 5, seed=5)
    strips[:, 60:62] += 600.0                     # 2 px just above threshold: ~400 DN px
    assert states(track(strips, config())) == [State.ACQUIRED] + [State.TRACK] * 4
    r = track(strips, config(min_signal=5000.0))
    assert states(r) == [State.SEARCH] * 5 and np.isnan(r.position_px).all()
    sun = frames([75.0] * 5, seed=5)              # the Sun's signal is ~50 000 DN px
    assert states(track(sun, config(min_signal=5000.0)))[-1] == State.TRACK


def test_fractional_threshold_with_min_signal_detects_absence():
    true = np.r_[np.full(4, np.nan), np.full(6, 75.0), np.full(4, np.nan)]
    r = track(frames(true, seed=6), config(threshold=None, threshold_fraction=0.2,
                                           min_signal=20000.0))
    assert states(r) == ([State.SEARCH] * 4 + [State.ACQUIRED] + [State.TRACK] * 5
                         + [State.LOST] + [State.SEARCH] * 3)


# -- flags -----------------------------------------------------------------------------------

def test_saturated_pixels_in_the_image_set_the_flag():
    true = np.full(8, 75.0)
    strips = frames(true, seed=7)
    sat = np.zeros(strips.shape, bool)
    sat[3, 74:77] = True          # in the image, while tracking
    sat[0, 70] = True             # in the image, on the acquisition (full read)
    sat[5, 5] = True              # outside the image (and the window): no flag
    sat[6, 140] = True
    r = track(strips, config(), saturated=sat)
    assert np.flatnonzero(r.flag & SATURATED).tolist() == [0, 3]
    assert r.found.all()
    ref = threshold_centroid(strips, threshold=THRESHOLD, saturated=sat)
    assert np.flatnonzero(ref.flag & SATURATED).tolist() == [0, 3]


# -- windowed reading ------------------------------------------------------------------------

def test_tracking_reads_only_the_window():
    true = 40.0 + 1.2 * np.arange(60)
    rec = Recorder(frames(true, seed=8))
    sat = Recorder(np.zeros(rec.shape, bool))
    r = track(rec, config(), saturated=sat)
    assert r.state[0] == State.ACQUIRED and (r.state[1:] == State.TRACK).all()
    per_frame = rec.read.sum(axis=1)
    assert per_frame[0] == N and (per_frame[1:] == 48).all()
    np.testing.assert_array_equal(per_frame, r.pixels_read)
    np.testing.assert_array_equal(sat.read, rec.read)
    assert rec.read.max() == 1                              # no pixel read twice
    for k in range(1, len(true)):                           # the window read is the reported one
        cols = np.flatnonzero(rec.read[k])
        assert cols[0] == r.window_start[k] and cols[-1] == r.window_start[k] + 47
        assert cols[0] <= true[k] - WIDTH / 2 and true[k] + WIDTH / 2 <= cols[-1]


def test_window_is_centred_on_the_last_centroid():
    true = 60.0 + 0.7 * np.arange(30)
    r = track(frames(true, seed=9), config(window_px=60))
    centre = r.window_start[1:] + (60 - 1) / 2
    assert np.all(np.abs(centre - r.position_px[:-1]) <= 0.5)


@pytest.mark.parametrize("rule", [{"threshold": THRESHOLD},
                                  {"threshold": None, "threshold_fraction": 0.25}])
def test_tracked_positions_match_the_full_strip_estimator(rule):
    true = 50.0 + 25.0 * np.sin(np.arange(80) / 9.0)
    strips = frames(true, seed=10)
    r = track(strips, config(**rule))
    ref = threshold_centroid(strips, **rule)
    assert r.found.all() and (r.state[1:] == State.TRACK).all()
    np.testing.assert_allclose(r.position_px, ref.position_px, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(r.flag, ref.flag)
    assert (r.pixels_read[1:] == 48).all()


# -- filter ----------------------------------------------------------------------------------

def test_alpha_one_gives_the_raw_centroid():
    r = track(frames(40.0 + 0.9 * np.arange(50), seed=11), config(filter_alpha=1.0))
    np.testing.assert_array_equal(r.filtered_px, r.position_px)


@pytest.mark.parametrize("alpha", [0.2, 0.5])
def test_filter_is_the_documented_first_order_recursion(alpha):
    r = track(frames(40.0 + 0.9 * np.arange(50), seed=12), config(filter_alpha=alpha))
    x, y = r.position_px, r.filtered_px
    assert y[0] == x[0]
    np.testing.assert_allclose(y[1:], y[:-1] + alpha * (x[1:] - y[:-1]), rtol=0, atol=1e-12)


@pytest.mark.parametrize("alpha", [0.1, 0.3, 0.6])
def test_ramp_lag_matches_the_first_order_prediction(alpha):
    v = 0.8
    k = np.arange(70)
    true = 35.0 + v * k
    r = track(frames(true, noise=0.0), config(filter_alpha=alpha))
    assert r.found.all()
    lag = v * (1 - alpha) / alpha * (1 - (1 - alpha) ** k)
    np.testing.assert_allclose(true - r.filtered_px, lag, atol=0.08)
    assert true[-1] - r.filtered_px[-1] == pytest.approx(v * (1 - alpha) / alpha, abs=0.08)


def test_step_response_decays_geometrically():
    alpha, step = 0.35, 4.0
    true = np.r_[np.full(3, 70.0), np.full(25, 70.0 + step)]
    r = track(frames(true, noise=0.0), config(filter_alpha=alpha))
    err = (70.0 + step) - r.filtered_px[3:]
    pred = step * (1 - alpha) ** np.arange(1, 26)
    np.testing.assert_allclose(err, pred, atol=0.05)


# -- property --------------------------------------------------------------------------------

@settings(max_examples=25, deadline=None)
@given(c0=st.floats(40.0, 110.0), v=st.floats(-2.5, 2.5), amp=st.floats(0.0, 6.0),
       period=st.floats(20.0, 60.0), seed=st.integers(0, 2**31 - 1))
def test_slow_trajectories_inside_the_field_are_never_lost(c0, v, amp, period, seed):
    # Speed <= 2.5 + 2 pi 6 / 20 < 4.5 px/frame: less than the window's spare room
    # ((48 - 33) / 2 - edge margin 1 = 6.5 px) either side of the image above threshold.
    k = np.arange(40)
    true = np.clip(c0 + v * k + amp * np.sin(2 * np.pi * k / period), 20.0, N - 21.0)
    r = track(frames(true, seed=seed), config(filter_alpha=0.5))
    assert r.state[0] == State.ACQUIRED and (r.state[1:] == State.TRACK).all()
    assert not (r.flag & (TRUNCATED | WINDOW_EDGE)).any()
    np.testing.assert_allclose(r.position_px, true, atol=0.15)
