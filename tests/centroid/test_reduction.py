"""The reduction's calibration: knots in stage angle, a table per regime, exact on a
piecewise-linear truth across the onset of truncation, refusals, and its JSON form."""

import json

import numpy as np
import pytest

from centroid.calibration import stage_knot_indices
from centroid.estimators import NO_SUN, SATURATED, TRUNCATED, Estimate
from centroid.reduction import (
    TRUNCATED_SEGMENT_FACTOR,
    Reduction,
    RegimeSums,
    StageCalibration,
    fit_stage_calibration,
    fixed_threshold,
    regime_of,
)
from centroid.registry import EstimatorSpec
from scenes.units import ARCMIN

N = 150
STEP = np.deg2rad(2.4 / 900)
ANGLES = np.deg2rad(-1.2) + STEP * np.arange(901)
ONSET = np.deg2rad(0.935)
SEG = 5 * ARCMIN


def _pl(angle, breaks, rng, scale_px_per_rad):
    """A continuous piecewise-linear position (px) of the angle with the given breaks."""
    slopes = scale_px_per_rad * (1 + 0.2 * rng.uniform(-1, 1, len(breaks) - 1))
    values = np.concatenate([[74.5 + scale_px_per_rad * breaks[0]],
                             74.5 + scale_px_per_rad * breaks[0]
                             + np.cumsum(slopes * np.diff(breaks))])
    return np.interp(angle, breaks, values)


def _truth():
    """Positions over the field: one PL function per regime, breaks at the rule's knots."""
    rng = np.random.default_rng(3)
    scale = 1 / np.deg2rad(57.75 / 3600)
    regimes = [np.abs(ANGLES) <= ONSET, ANGLES < -ONSET, ANGLES > ONSET]
    pos = np.empty_like(ANGLES)
    knots = []
    for r, sel in enumerate(regimes):
        a = ANGLES[sel]
        seg = SEG * (TRUNCATED_SEGMENT_FACTOR if r else 1.0)
        breaks = a[stage_knot_indices(a, seg)]
        knots.append(breaks)
        pos[sel] = _pl(a, breaks, rng, scale * (0.55 if r else 1.0))
    flag = np.where(np.abs(ANGLES) > ONSET, TRUNCATED, 0).astype(np.uint8)
    return pos, flag, knots


def test_knots_sit_on_calibration_angles_no_segment_longer_than_asked():
    idx = stage_knot_indices(ANGLES, SEG)
    assert idx[0] == 0 and idx[-1] == len(ANGLES) - 1
    assert np.all(np.diff(ANGLES[idx]) <= SEG + STEP + 1e-12)   # each end within half a step
    assert np.all(np.diff(idx) >= 1)


def test_a_piecewise_linear_truth_is_reproduced_exactly_across_the_onset():
    pos, flag, _ = _truth()
    sums = RegimeSums(len(ANGLES))
    est = Estimate(pos[:, None], flag[:, None])
    sums.add(0, est, N)
    cal = fit_stage_calibration(sums, ANGLES, Reduction(EstimatorSpec()), N, segment_rad=SEG)
    assert set(cal.tables) == {"whole", "truncated_low", "truncated_high"}
    np.testing.assert_allclose(cal(est), ANGLES[:, None], rtol=0, atol=1e-12)
    # the onset is a knot of both tables that meet there
    inner = cal.tables["whole"].knots_px
    assert inner[0] == pytest.approx(pos[np.abs(ANGLES) <= ONSET][0])
    assert inner[-1] == pytest.approx(pos[np.abs(ANGLES) <= ONSET][-1])
    # between the calibration angles too: the truth is linear between its breaks
    mid = 0.5 * (ANGLES[1:] + ANGLES[:-1])
    same = (np.abs(ANGLES[1:]) <= ONSET) == (np.abs(ANGLES[:-1]) <= ONSET)
    p_mid = 0.5 * (pos[1:] + pos[:-1])
    got = cal(Estimate(p_mid[same], np.where(np.abs(mid[same]) > ONSET, TRUNCATED, 0)
                       .astype(np.uint8)))
    np.testing.assert_allclose(got, mid[same], rtol=0, atol=1e-12)


def test_untruncated_field_has_no_truncated_tables():
    pos, flag, _ = _truth()
    sums = RegimeSums(len(ANGLES))
    est = Estimate(pos[:, None], flag[:, None])
    sums.add(0, est, N)
    cal = fit_stage_calibration(sums, ANGLES, Reduction(EstimatorSpec()), N, segment_rad=SEG,
                                field="untruncated")
    out = cal(est)[:, 0]
    assert set(cal.tables) == {"whole"}
    assert np.all(np.isnan(out[np.abs(ANGLES) > ONSET]))
    assert np.all(np.isfinite(out[np.abs(ANGLES) <= ONSET]))


def test_unusable_strips_get_no_angle_and_regimes_follow_the_flags():
    est = Estimate(np.array([3.0, 140.0, 70.0, 70.0, np.nan]),
                   np.array([TRUNCATED, TRUNCATED, 0, SATURATED, NO_SUN], np.uint8))
    assert regime_of(est, N).tolist() == [1, 2, 0, -1, -1]


def test_a_sweep_coarser_than_the_segments_is_refused_with_its_step():
    coarse = np.deg2rad(np.linspace(-1.2, 1.2, 11))
    with pytest.raises(ValueError, match=r"step \(14.4'\) is coarser than a segment"):
        stage_knot_indices(coarse, SEG)
    sums = RegimeSums(len(coarse))
    sums.add(0, Estimate((74.5 + coarse / np.deg2rad(57.75 / 3600))[:, None],
                         np.zeros((11, 1), np.uint8)), N)
    with pytest.raises(ValueError, match="whole images: calibration: the sweep's step"):
        fit_stage_calibration(sums, coarse, Reduction(EstimatorSpec()), N, segment_rad=SEG)


def test_positions_that_do_not_grow_with_the_angle_are_refused():
    sums = RegimeSums(len(ANGLES))
    pos = 74.5 + np.sin(ANGLES * 400) * 30
    sums.add(0, Estimate(pos[:, None], np.zeros((len(ANGLES), 1), np.uint8)), N)
    with pytest.raises(ValueError, match="does not grow with the stage angle"):
        fit_stage_calibration(sums, ANGLES, Reduction(EstimatorSpec()), N, segment_rad=SEG)


def test_calibration_json_round_trip_and_malformed_files():
    pos, flag, _ = _truth()
    sums = RegimeSums(len(ANGLES))
    est = Estimate(pos[:, None], flag[:, None])
    sums.add(0, est, N)
    red = Reduction(EstimatorSpec(threshold=12.5), bias_dn=64.0)
    cal = fit_stage_calibration(sums, ANGLES, red, N, segment_rad=SEG)
    again = StageCalibration.from_dict(json.loads(json.dumps(cal.to_dict())))
    assert again.reduction == red
    np.testing.assert_array_equal(again(est), cal(est))
    good = cal.to_dict()
    for bad, key in ((["a list"], "not a calibration table"), (None, "not a calibration"),
                     (good | {"format": "sunstrip.calibration/1"}, "format"),
                     (good | {"field": "most"}, "field"),
                     (good | {"tables": {}}, "tables"),
                     (good | {"tables": {"whole": {"format": 3}}}, "tables.whole"),
                     (good | {"reduction": {"estimator": {"name": "magic"}}}, "estimator"),
                     (good | {"reduction": {"estimator": {"nme": 1}}}, "estimator"),
                     (good | {"n_pixels": "150"}, "n_pixels")):
        with pytest.raises(ValueError, match=key):
            StageCalibration.from_dict(bad)


def test_fixed_threshold_is_a_fraction_of_the_median_peak():
    strips = np.outer(np.array([10.0, 20.0, 30.0, 0.0]), np.hanning(N))
    assert fixed_threshold(strips.max(axis=1), 0.1) == pytest.approx(0.1 * 20.0, rel=1e-3)
    with pytest.raises(ValueError, match="no strip"):
        fixed_threshold(np.zeros(3), 0.1)
