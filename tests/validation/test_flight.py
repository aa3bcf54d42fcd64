"""validation.flight on closed-form strips: calibration transfer and the thermal sweep."""

import numpy as np
import pytest

from centroid.registry import EstimatorSpec
from detector.model import conversion
from detector.noise import expose_frames
from scenes.load import load_scene, replace
from validation import flight
from validation.experiment import reference_from_frames
from validation.trade import analytic_strips

SPEC = EstimatorSpec(name="truncation_aware")


#: Closed-form strips behind an ideal lens, of the scene's source (the Sun or a collimator).
_strips = analytic_strips


def _sweep(scene, angle, seed):
    irr = _strips(scene, angle)
    conv = conversion(scene.operating_detector, scene.ccd, scene.sun.wavelength_nm)
    return flight.Sweep(*expose_frames(irr, conv, noise_seed=seed, realizations=2), angle,
                        scene), reference_from_frames(irr)


@pytest.fixture(scope="module")
def angles():
    cal = np.deg2rad(np.linspace(-1.2, 1.2, 241))
    return cal, 0.5 * (cal[1:] + cal[:-1])


def test_a_lab_identical_to_flight_transfers_without_loss(angles):
    sun = load_scene("feng1987_mono")
    cal, ref = _sweep(sun, angles[0], 1)
    test, _ = _sweep(sun, angles[1], 2)
    t = flight.transfer("same", cal, ref, cal, ref, {"1 AU": test}, SPEC)
    assert t.max_error_arcsec == t.self_max_error_arcsec
    assert np.isfinite(t.max_error_arcsec[0]) and t.max_error_arcsec[0] < 10


def test_a_uniform_collimator_transfers_worse_than_the_sun_calibrates_itself(angles):
    sun = load_scene("feng1987_mono")
    lab_scene = replace(sun, {"source.kind": "collimator", "source.profile": "uniform"})
    lab, lab_ref = _sweep(lab_scene, angles[0], 1)
    own, own_ref = _sweep(sun, angles[0], 1)
    test, _ = _sweep(sun, angles[1], 2)
    t = flight.transfer("uniform", lab, lab_ref, own, own_ref, {"1 AU": test}, SPEC)
    assert t.max_error_arcsec[0] > t.self_max_error_arcsec[0]


def test_the_compensated_table_interpolates_linearly_in_temperature(angles):
    sun = load_scene("feng1987_mono")
    a, _ = _sweep(sun, angles[0], 1)
    cal = flight.calibrate(a, SPEC, reference_from_frames(_strips(sun, angles[0])))
    test, _ = _sweep(sun, angles[1], 2)
    e = flight.apply(cal, sun, test)
    shifted = type(e)(e.test_angle_deg, e.uncalibrated_arcsec + 2.0, e.calibrated_arcsec + 2.0,
                      e.truncated, e.segment_arcmin, e.n_calibration, e.estimator)
    mid = flight.interpolated({-20.0: e, 20.0: shifted}, 0.0)
    np.testing.assert_allclose(mid.calibrated_arcsec, e.calibrated_arcsec + 1.0)
    at_node = flight.interpolated({-20.0: e, 20.0: shifted}, 20.0)
    np.testing.assert_array_equal(at_node.calibrated_arcsec, shifted.calibrated_arcsec)
    outside = flight.interpolated({-20.0: e, 20.0: shifted}, 60.0)    # clamped to the end
    np.testing.assert_array_equal(outside.calibrated_arcsec, shifted.calibrated_arcsec)


def test_thermal_sweep_with_one_temperature_everywhere_is_the_experiment(angles):
    sun = load_scene("feng1987_mono")
    cal, ref = _sweep(sun, angles[0], 1)
    test, _ = _sweep(sun, angles[1], 2)
    th = flight.thermal_sweep({t: (cal, ref) for t in (-20.0, 20.0, 60.0)},
                              {t: test for t in (-20.0, 0.0, 20.0)}, SPEC, build_c=20.0)
    assert th.temperatures_c == (-20.0, 0.0, 20.0)
    np.testing.assert_allclose(th.max_error_arcsec, th.compensated_max_error_arcsec)
    assert th.error_arcsec.shape == (3, len(angles[1]))
