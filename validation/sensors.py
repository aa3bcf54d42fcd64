"""Distributions over sensors and over readings of the paper's detector figures.

:func:`sensor_monte_carlo` repeats the paper's experiment on independent sensors (PRNU and
dark-signal maps from independent sensor seeds, fresh temporal noise) over the same
rendered sweeps: one sensor is an anecdote, twenty a distribution.
:func:`reading_scene` builds the detector a reading of the paper's delta and PRNU
implies (the exposure set so the peak SNR matches the delta reading), for the bracketing
table of the report. No Mitsuba here: the caller renders.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from centroid.estimators import DEFAULT_THRESHOLD_FRACTION as DEFAULT
from centroid.registry import EstimatorSpec, Reference
from detector.model import conversion, delta_sigma, exposure_for_snr_ms
from detector.noise import expose_frames
from scenes.load import replace
from scenes.schema import Scene
from validation.experiment import Experiment, paper_experiment

#: SeedSequence spawn keys of the Monte Carlo's sensor seeds and noise seeds.
SENSOR_KEY, NOISE_KEY = 7, 8


def derived_seed(base: int, *key: int) -> int:
    """A 63-bit seed from ``SeedSequence(base, spawn_key=key)`` (independent streams)."""
    state = np.random.SeedSequence(base, spawn_key=key).generate_state(1, np.uint64)[0]
    return int(state >> np.uint64(1))


@dataclass(frozen=True)
class SensorMonteCarlo:
    """The experiment over independent sensors, one row per sensor (arcsec).

    Attributes
    ----------
    estimator : the reduction's estimator
    sensor_seeds : the seeds of the PRNU / dark-signal maps
    max_error_arcsec : largest calibrated error over the whole field
    max_error_untruncated_arcsec : the same over whole images
    three_sigma_arcsec : 3 x the random (over realizations) sigma, whole field
    """

    estimator: str
    sensor_seeds: tuple[int, ...]
    max_error_arcsec: np.ndarray
    max_error_untruncated_arcsec: np.ndarray
    three_sigma_arcsec: np.ndarray

    def percentile(self, name: str, q: float) -> float:
        return float(np.percentile(getattr(self, name), q))


def sensor_monte_carlo(cal_irr: np.ndarray, cal_angle_rad: np.ndarray, test_irr: np.ndarray,
                       test_angle_rad: np.ndarray, scene: Scene, *, sensors: int,
                       realizations: int, specs: tuple[EstimatorSpec, ...],
                       reference: Reference | None = None,
                       progress: Callable[[int], None] | None = None
                       ) -> tuple[SensorMonteCarlo, ...]:
    """Re-expose the cached sweeps with ``sensors`` independent sensors; score each.

    Sensor j has the map of sensor seed ``derived_seed(scene sensor_seed, 7, j)`` and the
    temporal noise of noise seeds ``derived_seed(.., 8, j, 1 / 2)`` (calibration / test):
    every sensor, and every estimator on it, sees the same DN whatever else runs.
    """
    base = scene.detector.sensor_seed
    seeds = tuple(derived_seed(base, SENSOR_KEY, j) for j in range(sensors))
    rows = {s.name: [] for s in specs}
    for j, seed in enumerate(seeds):
        sc = replace(scene, {"detector.sensor_seed": seed}, source="sensor Monte Carlo")
        conv = conversion(sc.operating_detector, sc.ccd, sc.sun.wavelength_nm)
        cal = expose_frames(cal_irr, conv, noise_seed=derived_seed(base, NOISE_KEY, j, 1),
                            realizations=realizations)
        test = expose_frames(test_irr, conv, noise_seed=derived_seed(base, NOISE_KEY, j, 2),
                             realizations=realizations)
        for spec in specs:
            exp = paper_experiment(*cal, cal_angle_rad, *test, test_angle_rad, sc, spec=spec,
                                   reference=reference)
            rows[spec.name].append((exp.max_error(), exp.max_error(whole_field=False),
                                    3 * exp.random_sigma(whole_field=True)))
        if progress:
            progress(j + 1)
    out = []
    for spec in specs:
        r = np.asarray(rows[spec.name])
        out.append(SensorMonteCarlo(spec.name, seeds, r[:, 0], r[:, 1], r[:, 2]))
    return tuple(out)


#: Readings of the paper's detector figures: the preset's, and the bracketing ones.
#: Each is (label, scene updates, threshold fraction). "No temporal noise" keeps the fixed
#: pattern and the ADC. The paper gives no threshold; it says its method error is "far below
#: 1 % of a pixel" with thirty-odd pixels covered, which a 10 % threshold's S-curve is not
#: (4 % peak to peak) and a 5 % one nearly is: that row shows what the choice is worth.
NOISE_FREE = {"detector.noise_model": "paper", "detector.paper_delta": 1e-9,
              "detector.paper_delta_reading": "sigma"}
READINGS = (
    ("preset: delta = 1/100 as a 3-sigma maximum (SNR 300), PRNU 10 % as max deviation",
     {}, DEFAULT),
    ("delta as 1 sigma (SNR 100)", {"detector.paper_delta_reading": "sigma"}, DEFAULT),
    ("delta as peak to peak (SNR 500)", {"detector.paper_delta_reading": "peak_to_peak"},
     DEFAULT),
    ("PRNU 10 % as rms", {"detector.prnu_reading": "sigma"}, DEFAULT),
    ("PRNU 10 % as peak to peak", {"detector.prnu_reading": "peak_to_peak"}, DEFAULT),
    ("threshold 5 % of the median peak (the paper gives none)", {}, 0.05),
    ("no temporal noise (PRNU, S-curve)", NOISE_FREE, DEFAULT),
    ("no temporal noise, uniform pixels (S-curve)",
     NOISE_FREE | {"detector.prnu_fraction": 0.0, "detector.dark_nonuniformity_sigma": 0.0},
     DEFAULT),
)


def reading_scene(scene: Scene, updates: dict, peak_irradiance: float) -> Scene:
    """The scene with a reading's updates; a new delta reading sets the exposure.

    For the physical model the exposure is what puts SNR = 1 / (delta's sigma) in a pixel
    of ``peak_irradiance`` (the on-axis image's brightest), everything else kept
    (:func:`detector.model.exposure_for_snr_ms`).
    """
    sc = replace(scene, updates, source="reading")
    if sc.detector.noise_model == "physical" and \
            sc.detector.paper_delta_reading != scene.detector.paper_delta_reading:
        ms = exposure_for_snr_ms(sc.detector, sc.ccd, sc.sun.wavelength_nm, peak_irradiance,
                                 1.0 / delta_sigma(sc.detector))
        sc = replace(sc, {"detector.exposure_time_ms": ms}, source="reading")
    return sc


@dataclass(frozen=True)
class ReadingResult:
    """The experiment under one reading, for each estimator."""

    label: str
    scene: Scene
    threshold_fraction: float
    experiments: tuple[Experiment, ...]


def readings_study(cal_irr, cal_angle_rad, test_irr, test_angle_rad, scene: Scene, *,
                   peak_irradiance: float, realizations: int,
                   specs: tuple[EstimatorSpec, ...], reference: Reference | None = None,
                   readings=READINGS) -> tuple[ReadingResult, ...]:
    """The experiment (same noise seeds as the preset's) under each reading."""
    out = []
    for label, updates, fraction in readings:
        sc = reading_scene(scene, updates, peak_irradiance)
        conv = conversion(sc.operating_detector, sc.ccd, sc.sun.wavelength_nm)
        cal = expose_frames(cal_irr, conv, noise_seed=1, realizations=realizations)
        test = expose_frames(test_irr, conv, noise_seed=2, realizations=realizations)
        out.append(ReadingResult(label, sc, fraction, tuple(
            paper_experiment(*cal, cal_angle_rad, *test, test_angle_rad, sc,
                             spec=dataclasses.replace(s, threshold_fraction=fraction),
                             reference=reference) for s in specs)))
    return tuple(out)
