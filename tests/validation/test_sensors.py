"""validation.sensors on closed-form strips: the Monte Carlo over sensors and the readings."""

import numpy as np
import pytest

from centroid.registry import EstimatorSpec
from detector.model import delta_sigma, electrons_per_irradiance, peak_snr
from render.sun import disc_model
from scenes.load import load_scene
from validation import sensors
from validation.profile import ideal_lens_strip


@pytest.fixture(scope="module")
def scene():
    return load_scene("feng1987_mono")


def _strips(scene, angle):
    d = disc_model(scene)
    f_mm = scene.lens.focal_length_mm
    return np.stack([ideal_lens_strip(
        n_pixels=scene.ccd.n_pixels, pitch_mm=scene.ccd.pitch_um * 1e-3, focal_length_mm=f_mm,
        aperture_mm=scene.lens.aperture_mm, transmittance=0.918,
        central_radiance=d.central_radiance, semidiameter_rad=d.semidiameter_rad,
        coeffs=d.limb_coefficients, image_centre_mm=f_mm * np.tan(a))
        for a in angle]).astype(np.float32)


@pytest.fixture(scope="module")
def sweeps(scene):
    cal = np.deg2rad(np.linspace(-1.2, 1.2, 241))
    test = 0.5 * (cal[1:] + cal[:-1])
    return _strips(scene, cal), cal, _strips(scene, test), test


def test_monte_carlo_is_reproducible_and_its_sensors_differ(scene, sweeps):
    args = dict(sensors=3, realizations=2, specs=(EstimatorSpec(),))
    a, = sensors.sensor_monte_carlo(*sweeps, scene, **args)
    b, = sensors.sensor_monte_carlo(*sweeps, scene, **args)
    assert np.array_equal(a.max_error_arcsec, b.max_error_arcsec) and a.sensor_seeds == \
        b.sensor_seeds
    assert len(set(a.sensor_seeds)) == 3 and scene.detector.sensor_seed not in a.sensor_seeds
    assert len(set(a.max_error_arcsec.tolist())) == 3          # three different sensors
    assert np.all(a.max_error_untruncated_arcsec <= a.max_error_arcsec)
    assert a.percentile("max_error_arcsec", 50) == pytest.approx(np.median(a.max_error_arcsec))
    # the first sensor's draws do not depend on how many sensors are asked
    one, = sensors.sensor_monte_carlo(*sweeps, scene, **(args | {"sensors": 1}))
    assert one.max_error_arcsec[0] == a.max_error_arcsec[0]


def test_a_delta_reading_moves_the_exposure_to_its_snr(scene):
    peak = 19.8
    for updates, snr in (({"detector.paper_delta_reading": "sigma"}, 100),
                         ({"detector.paper_delta_reading": "peak_to_peak"}, 500)):
        sc = sensors.reading_scene(scene, updates, peak)
        k = electrons_per_irradiance(sc.detector, sc.ccd, sc.sun.wavelength_nm)
        assert 1 / delta_sigma(sc.detector) == pytest.approx(snr)
        assert peak_snr(sc.detector, k * peak) == pytest.approx(snr, rel=1e-9)
    same = sensors.reading_scene(scene, {"detector.prnu_reading": "sigma"}, peak)
    assert same.detector.exposure_time_ms == scene.detector.exposure_time_ms


def test_readings_study_runs_each_reading_with_its_threshold(scene, sweeps):
    readings = sensors.READINGS[:1] + tuple(r for r in sensors.READINGS
                                            if r[1] is sensors.NOISE_FREE or r[2] != 0.1)
    out = sensors.readings_study(*sweeps, scene, peak_irradiance=19.8, realizations=2,
                                 specs=(EstimatorSpec(),), readings=readings)
    assert [r.label for r in out] == [r[0] for r in readings]
    by = {r.label: r for r in out}
    noise_free = next(r for label, r in by.items() if label.startswith("no temporal noise ("))
    assert noise_free.experiments[0].random_sigma(True) < 1e-3     # no temporal noise left
    assert next(r for r in out if r.threshold_fraction == 0.05).experiments[0].max_error() > 0
