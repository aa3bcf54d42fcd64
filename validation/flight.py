"""From the lab bench to orbit: a collimator calibration carried to the Sun, temperature.

Pure functions on exposed sweeps (the caller renders and exposes):

* :func:`transfer` calibrates on a lab sweep (a collimator, in air) and scores flight
  sweeps of the Sun in vacuum, beside the flight's own self-calibration;
* :func:`thermal_sweep` scores test sweeps at several temperatures with the table of the
  build temperature, and with a temperature-compensated table (the temperature as the
  table's second variable, linear between calibration temperatures).

The reduction is :mod:`validation.experiment`'s (the one ``calibrate`` and ``reduce``
use): the fixed threshold and the template come from the calibration sweep, so a lab
calibration carries the lab's image into flight, as firmware loaded from the lab would.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from centroid.registry import EstimatorSpec, Reference
from scenes.schema import Scene
from validation.experiment import Experiment, calibrate_on, score

#: The lab source of the report: a solar simulator's collimator (a uniform disc the size
#: of the Sun at 1 AU behind a 3000 K tungsten-halogen lamp) in the lab's air (20 C,
#: 101325 Pa, 50 % RH, 450 ppm CO2: :class:`scenes.conditions.Source`'s defaults).
LAB_SOURCE = {"source.kind": "collimator", "source.profile": "uniform",
              "source.lamp": "blackbody", "source.lamp_temperature_k": 3000.0,
              "source.medium": "air"}
#: The transfer cases: (key, label, source updates): the lab, and its two parts alone
#: (to split the transfer error by cause).
TRANSFER_CASES = (
    ("lab", "the lab: the collimator, in air", LAB_SOURCE),
    ("medium", "the medium alone: the Sun, in air", {"source.medium": "air"}),
    ("source", "the source alone: the collimator, in vacuum",
     {k: v for k, v in LAB_SOURCE.items() if k != "source.medium"}),
    ("solar", "the remedy: a collimator with the Sun's limb darkening, in air",
     LAB_SOURCE | {"source.profile": "solar"}),
)
#: Temperatures of the thermal sweep, and the calibration temperatures of the
#: compensated table (C).
THERMAL_C = (-20.0, 0.0, 20.0, 40.0, 60.0)
COMPENSATION_C = (-20.0, 20.0, 60.0)


@dataclass(frozen=True)
class Sweep:
    """An exposed sweep: DN (n, K, n_pixels), its flags, truth angles, the scene."""

    dn: np.ndarray
    flags: np.ndarray
    angle_rad: np.ndarray
    scene: Scene


def calibrate(cal: Sweep, spec: EstimatorSpec, reference: Reference | None):
    """The calibration a sweep defines: its threshold, its template, its tables."""
    return calibrate_on(cal.dn, cal.flags, cal.angle_rad, cal.scene, spec=spec,
                        reference=reference)


def apply(cal, cal_scene: Scene, test: Sweep) -> Experiment:
    """Score ``test`` with a calibration made on ``cal_scene``'s source.

    The template is stretched to the test's disc, R_test / R_cal (the firmware knows the
    date, hence the Sun's size).
    """
    scale = test.scene.source_semidiameter_arcsec / cal_scene.source_semidiameter_arcsec
    return score(cal, test.dn, test.flags, test.angle_rad, test.scene, disc_scale=scale)


@dataclass(frozen=True)
class Transfer:
    """A lab calibration applied in flight.

    Attributes
    ----------
    label : the lab source
    tests : labels of the flight sweeps (solar distances)
    max_error_arcsec : the lab calibration's max error over the whole field, per test
    self_max_error_arcsec : the flight's own (self) calibration on the same tests
    untruncated_arcsec, self_untruncated_arcsec : the same over whole images
    """

    label: str
    tests: tuple[str, ...]
    max_error_arcsec: tuple[float, ...]
    self_max_error_arcsec: tuple[float, ...]
    untruncated_arcsec: tuple[float, ...]
    self_untruncated_arcsec: tuple[float, ...]


def transfer(label: str, lab: Sweep, lab_reference: Reference | None, flight: Sweep,
             flight_reference: Reference | None, tests: dict[str, Sweep],
             spec: EstimatorSpec) -> Transfer:
    """Calibrate on ``lab`` and on ``flight``; score every flight test with both."""
    lab_cal = calibrate(lab, spec, lab_reference)
    self_cal = calibrate(flight, spec, flight_reference)
    by_lab = [apply(lab_cal, lab.scene, t) for t in tests.values()]
    by_self = [apply(self_cal, flight.scene, t) for t in tests.values()]
    return Transfer(label, tuple(tests), tuple(e.max_error() for e in by_lab),
                    tuple(e.max_error() for e in by_self),
                    tuple(e.max_error(whole_field=False) for e in by_lab),
                    tuple(e.max_error(whole_field=False) for e in by_self))


@dataclass(frozen=True)
class ThermalSweep:
    """Errors at each temperature after a build-temperature and a compensated table.

    Attributes
    ----------
    temperatures_c : the test temperatures
    max_error_arcsec : whole-field max error with the build temperature's table
    compensated_max_error_arcsec : the same with the compensated table
    untruncated_arcsec, compensated_untruncated_arcsec : over whole images
    calibration_c : the compensated table's calibration temperatures
    error_arcsec : (T, n) mean error over realizations per test angle, uncompensated
    angle_deg : (n,) the test angles
    """

    temperatures_c: tuple[float, ...]
    max_error_arcsec: tuple[float, ...]
    compensated_max_error_arcsec: tuple[float, ...]
    untruncated_arcsec: tuple[float, ...]
    compensated_untruncated_arcsec: tuple[float, ...]
    calibration_c: tuple[float, ...]
    error_arcsec: np.ndarray
    angle_deg: np.ndarray


def interpolated(experiments: dict[float, Experiment], temperature_c: float) -> Experiment:
    """The compensated table's errors at ``temperature_c``.

    Notes
    -----
    The table is angle(strip, T): each calibration temperature T_i has its own table
    (threshold, template, knots); between the two that bracket T the angle is linear in
    T, theta = (1 - w) theta_i + w theta_{i+1}, w = (T - T_i) / (T_{i+1} - T_i) (clamped
    to the end tables outside). The truth is the same, so the errors interpolate alike.
    """
    nodes = np.array(sorted(experiments))
    hi = int(np.clip(np.searchsorted(nodes, temperature_c), 1, len(nodes) - 1))
    t0, t1 = nodes[hi - 1], nodes[hi]
    w = float(np.clip((temperature_c - t0) / (t1 - t0), 0.0, 1.0))
    a, b = experiments[t0], experiments[t1]
    return Experiment(a.test_angle_deg, (1 - w) * a.uncalibrated_arcsec
                      + w * b.uncalibrated_arcsec,
                      (1 - w) * a.calibrated_arcsec + w * b.calibrated_arcsec,
                      a.truncated | b.truncated, a.segment_arcmin, a.n_calibration,
                      a.estimator)


def thermal_sweep(calibrations: dict[float, tuple[Sweep, Reference | None]],
                  tests: dict[float, Sweep], spec: EstimatorSpec, *,
                  build_c: float) -> ThermalSweep:
    """Score each temperature's test with the ``build_c`` table and the compensated one."""
    cals = {t: calibrate(sweep, spec, ref) for t, (sweep, ref) in calibrations.items()}
    plain, comp = [], []
    for t, test in sorted(tests.items()):
        plain.append(apply(cals[build_c], calibrations[build_c][0].scene, test))
        comp.append(interpolated({c: apply(cal, calibrations[c][0].scene, test)
                                  for c, cal in cals.items()}, t))
    with np.errstate(invalid="ignore"):
        mean = np.array([np.nanmean(e.calibrated_arcsec, axis=1) for e in plain])
    return ThermalSweep(tuple(sorted(tests)), tuple(e.max_error() for e in plain),
                        tuple(e.max_error() for e in comp),
                        tuple(e.max_error(whole_field=False) for e in plain),
                        tuple(e.max_error(whole_field=False) for e in comp),
                        tuple(sorted(calibrations)), mean, plain[0].test_angle_deg)


def summary(fr) -> dict:
    """The lab-to-flight entries of ``summary.json`` (arcsec, C): ``transfer``, ``thermal``
    and ``tolerance_monte_carlo``, from a ``sunstrip.reproduce_flight.FlightResults``."""
    lab = fr.transfer[0]
    th = fr.thermal
    out = {
        "transfer": {
            "lab_source": {k.split(".", 1)[1]: v for k, v in LAB_SOURCE.items()},
            "tests": list(lab.tests),
            "max_error_arcsec": max(lab.max_error_arcsec),
            "self_max_error_arcsec": max(lab.self_max_error_arcsec),
            "untruncated_max_error_arcsec": max(lab.untruncated_arcsec),
            "self_untruncated_max_error_arcsec": max(lab.self_untruncated_arcsec),
            "by_test_arcsec": list(lab.max_error_arcsec),
            "cases": {t.label: max(t.max_error_arcsec) for t in fr.transfer[1:]},
            "band": None if fr.band_transfer is None else {
                "max_error_arcsec": max(fr.band_transfer.max_error_arcsec),
                "self_max_error_arcsec": max(fr.band_transfer.self_max_error_arcsec)}},
        "thermal": {
            "temperatures_c": list(th.temperatures_c),
            "max_error_arcsec": list(th.max_error_arcsec),
            "compensated_max_error_arcsec": list(th.compensated_max_error_arcsec),
            "untruncated_max_error_arcsec": list(th.untruncated_arcsec),
            "compensated_untruncated_max_error_arcsec": list(th.compensated_untruncated_arcsec),
            "calibration_temperatures_c": list(th.calibration_c)},
    }
    mc = fr.tolerance_monte_carlo
    if mc is not None:
        out["tolerance_monte_carlo"] = {
            "instruments": len(mc.max_error_arcsec),
            "max_error_p50_arcsec": mc.percentile("max_error_arcsec", 50),
            "max_error_p95_arcsec": mc.percentile("max_error_arcsec", 95),
            "three_sigma_p50_arcsec": mc.percentile("three_sigma_arcsec", 50),
            "three_sigma_p95_arcsec": mc.percentile("three_sigma_arcsec", 95),
            "shares": dict(mc.shares), "dominant": mc.dominant}
    return out
