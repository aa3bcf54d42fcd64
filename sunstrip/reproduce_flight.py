"""The lab-to-flight part of ``sunstrip reproduce``: transfer, thermal sweep, tolerances.

Reads the renders of :func:`sunstrip.reproduce_plan.flight_requests`, exposes them with
the experiment's noise seeds (calibration sweeps seed 1, test sweeps seed 2: the build
temperature's and 1 AU's entries are the experiment itself) and runs
:mod:`validation.flight`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from centroid.registry import EstimatorSpec
from detector.model import conversion
from detector.noise import expose_frames
from scenes import operating
from sunstrip.reproduce_plan import (
    SOLAR_DATES,
    Render,
    Sizes,
    flight_label,
    thermal_label,
    transfer_label,
)
from sunstrip.tolerance_job import run_tolerance_monte_carlo
from validation import flight
from validation.experiment import reference_from_frames

CAL_SEED, TEST_SEED = 1, 2


@dataclass(frozen=True)
class FlightResults:
    """What the report's lab-to-flight section shows."""

    transfer: tuple[flight.Transfer, ...]
    band_transfer: flight.Transfer | None
    thermal: flight.ThermalSweep
    optics: dict
    tolerance_monte_carlo: object = None   # validation.tolerance_mc.ToleranceMonteCarlo
    tolerance_sigma: dict | None = None    # the scene's [tolerances]


def optics_at(scene) -> dict:
    """First-order optics of a scene at its operating point (the report's explanations)."""
    return {"focal_length_change_um": (operating.focal_length_mm(scene)
                                       - scene.lens.focal_length_mm) * 1e3,
            "focus_error_um": operating.focus_error_um(scene),
            "plate_scale_change_ppm": operating.plate_scale_change(scene) * 1e6,
            "pixel_scale_change_ppm": operating.pixel_scale_change(scene) * 1e6}


def exposed(render: Render, seed: int, realizations: int) -> flight.Sweep:
    """A render exposed with its own scene's (operating) detector."""
    sc = render.scene
    conv = conversion(sc.operating_detector, sc.ccd, sc.sun.wavelength_nm)
    dn, flags = expose_frames(render.x, conv, noise_seed=seed, realizations=realizations)
    return flight.Sweep(dn, flags, render.stage_rad, sc)


def flight_results(r: dict[str, Render], sizes: Sizes, spec: EstimatorSpec) -> FlightResults:
    """Transfer (mono, and band in the full run) and the thermal sweep."""
    k = sizes.sweep_realizations

    def cal(label):
        return exposed(r[label], CAL_SEED, k), reference_from_frames(r[label].x)

    def own(label):
        return flight_label(label, sizes)

    flight_cal, flight_ref = cal(own("calibration"))
    tests = {"1 AU": exposed(r[own("test")], TEST_SEED, k)}
    tests |= {f"{name} ({day})": exposed(r[own(f"test-{name}")], TEST_SEED, k)
              for name, day in SOLAR_DATES}
    transfers = []
    for key, label, _ in flight.TRANSFER_CASES:
        lab, lab_ref = cal(transfer_label(key))
        transfers.append(flight.transfer(label, lab, lab_ref, flight_cal, flight_ref, tests,
                                         spec))
    band = None
    if sizes.band_transfer:
        lab, lab_ref = cal("band-lab-calibration")
        sun, sun_ref = cal("band-calibration")
        band = flight.transfer("band 450-1000 nm: the collimator (3000 K lamp), in air", lab,
                               lab_ref, sun, sun_ref,
                               {"1 AU": exposed(r["band-test"], TEST_SEED, k)}, spec)
    build = r[own("calibration")].scene.thermal.temperature_c
    cals = {t: cal(own("calibration") if t == build else thermal_label("calibration", t))
            for t in flight.COMPENSATION_C}
    tests_t = {t: exposed(r[own("test") if t == build else thermal_label("test", t)],
                          TEST_SEED, k) for t in flight.THERMAL_C}
    thermal = flight.thermal_sweep(cals, tests_t, spec, build_c=build)
    optics = {"lab": optics_at(r[transfer_label("lab")].scene),
              "thermal": {t: optics_at(s.scene) for t, s in tests_t.items()}}
    return FlightResults(tuple(transfers), band, thermal, optics)


def with_tolerances(fr: FlightResults, scene, sizes: Sizes, cache, spec: EstimatorSpec, *,
                    workers: int = 1, scheduler: str | None = None,
                    progress=None) -> FlightResults:
    """``fr`` with the tolerance Monte Carlo of ``sizes`` (its instruments cached in
    ``cache``; in process, or on Dask with ``workers`` > 1 or a ``scheduler``)."""
    mc = run_tolerance_monte_carlo(scene, cache, instruments=sizes.instruments,
                                   cal_count=sizes.tolerance_counts[0],
                                   test_count=sizes.tolerance_counts[1],
                                   realizations=sizes.sweep_realizations, workers=workers,
                                   scheduler=scheduler, spec=spec, progress=progress)
    return dataclasses.replace(fr, tolerance_monte_carlo=mc,
                               tolerance_sigma=scene.tolerances.model_dump())
