"""``sunstrip reproduce``: the paper's experiment and the validation cases on a preset.

Renders the plan of :mod:`sunstrip.reproduce_plan` (through its cache), exposes in memory,
runs the cases of :mod:`validation.cases`, the experiment of :mod:`validation.experiment`
(the reduction ``calibrate`` and ``reduce`` use), the readings and the sensor Monte Carlo
of :mod:`validation.sensors`, and writes ``report.md``, ``report.html``, the figures and
``summary.json`` through :mod:`validation.summary` (the numbers) and
:mod:`report.reproduce` (the report).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from centroid.estimators import DEFAULT_THRESHOLD_FRACTION as TH
from centroid.estimators import threshold_centroid
from centroid.registry import EstimatorSpec
from detector.model import conversion
from detector.noise import expose_frames
from render.sun import disc_model
from report.reproduce import write_report
from scenes.load import load_scene, replace
from sunstrip.datasets import atomic_write_bytes, atomic_write_json, guard_output_dir
from sunstrip.reproduce_flight import flight_results, with_tolerances
from sunstrip.reproduce_plan import (
    DERIVATIVE_STEP_PX,
    FULL,
    MONO,
    QUICK,
    SOLAR_DATES,
    STRAY_CASES,
    SUNSPOT_FRACTIONS,
    execute,
    render_requests,
    stray_labels,
)
from sunstrip.reproduce_unknowns import PLANS as UNKNOWNS_PLANS
from sunstrip.reproduce_unknowns import run_unknowns
from sunstrip.reproduce_wave import cached_diffraction_summary
from validation import cases, effects, experiment, sensors, summary, tolerances
from validation.experiment import build_reduction, peaks_above, reference_from_frames
from validation.two_axis import coupling_study

#: The estimators of the report: the paper's, the preset's reduction, the near-bound one.
PAPER_SPEC = EstimatorSpec(name="centroid")
PRESET_SPEC = EstimatorSpec(name="truncation_aware")
BEST_SPEC = EstimatorSpec(name="template")
EFFICIENCY_SPECS = (PAPER_SPEC, EstimatorSpec(name="windowed"), BEST_SPEC)
#: The paper-noise levels of the sigma-against-delta figure.
DELTAS = (1 / 2500, 1 / 1000, 1 / 300, 1 / 100, 1 / 50)
#: The analysis after the renders, one progress step each.
ANALYSIS = ("expose", "random error (eq. 4, A6, Cramer-Rao)", "estimators against the bound",
            "method, fixed, invariance, asymmetry, stray light", "solar distance",
            "the paper's experiment", "readings of the paper's figures",
            "sensor Monte Carlo", "what the paper leaves open: its unknowns as a space",
            "lab to flight: transfer, thermal sweep",
            "tolerance Monte Carlo", "report")


def run_reproduce(preset: str, out: Path, *, quick: bool = False, workers: int = 1,
                  scheduler: str | None = None,
                  progress: Callable[[str, int, int], None] | None = None) -> dict:
    """Run everything; return the summary (also written to ``out/summary.json``).

    ``progress(message, done, total)`` is called after each render and analysis step.
    The tolerance Monte Carlo runs its instruments in this process (``workers = 1``, no
    ``scheduler``) or one Dask task each on ``workers`` local processes or on
    ``scheduler``; its numbers are the same either way.
    """
    t0 = time.perf_counter()
    sizes = QUICK if quick else FULL
    scene = load_scene(preset)
    guard_output_dir(out, "reproduce")
    out.mkdir(parents=True, exist_ok=True)
    requests = render_requests(scene, sizes)
    total = len(requests) + len(ANALYSIS)
    done = [0]

    def step(message: str) -> None:
        done[0] += 1
        if progress:
            progress(message, done[0], total)

    r = execute(requests, scene, sizes, out / "cache", step)
    render_s = time.perf_counter() - t0
    cal, test, fixed = r["calibration"], r["test"], r["fixed"]
    fixed_deg = np.rad2deg(fixed.stage_rad)
    derivative = (r["fixed-plus"].x.astype(np.float64) - r["fixed-minus"].x) \
        / (2 * DERIVATIVE_STEP_PX)
    reference = reference_from_frames(cal.x)
    bias = scene.detector.bias_dn

    conv = conversion(scene.operating_detector, scene.ccd, scene.sun.wavelength_nm)
    cal_dn = expose_frames(cal.x, conv, noise_seed=1, realizations=sizes.sweep_realizations)
    test_dn = expose_frames(test.x, conv, noise_seed=2, realizations=sizes.sweep_realizations)
    fine_dn = expose_frames(r["fine"].x, conv, noise_seed=3,
                            realizations=sizes.fine_realizations)
    step("expose: calibration, test and fine sweeps")

    random_main = cases.random_error(fixed.x, derivative, fixed_deg, scene,
                                     realizations=sizes.realizations)
    random_deltas = cases.random_error(fixed.x[2:3], derivative[2:3], fixed_deg[2:3], scene,
                                       deltas=DELTAS, realizations=sizes.realizations,
                                       include_physical=False)
    step("cases: random error (eq. 4, A6, Cramer-Rao)")

    cal_peaks = peaks_above(cal_dn[0], bias)
    reductions = {s.name: build_reduction(s, cal_peaks, scene, bias_dn=bias,
                                          reference=reference) for s in EFFICIENCY_SPECS}
    efficiency = cases.estimator_efficiency(fixed.x, derivative, fixed_deg, scene, reductions,
                                            realizations=sizes.realizations)
    step("estimators against the Cramer-Rao bound")

    preset_threshold = reductions["centroid"].spec.threshold
    method_peak = float(np.median(cal.x.max(axis=1)))
    method = cases.method_error(r["s-curve"].x, r["s-curve"].stage_rad,
                                reference_peak=method_peak)
    mono_method = cases.method_error(r["mono-s-curve"].x, r["s-curve"].stage_rad,
                                     reference_peak=float(np.median(r["mono-fixed"].x.max(1))))
    ghost = []
    for label, base_updates, updates in STRAY_CASES:
        base, with_ = (r[k].x for k in stray_labels(base_updates, updates))
        ghost.append((label, *(effects.band_effect(base, with_, fixed_deg, mono_method,
                                                   mono_method, threshold_fraction=f)
                               for f in (TH, 0.0))))
    spectral = effects.band_effect(r["mono-fixed"].x, fixed.x, fixed_deg, mono_method, method)
    fixed_err = cases.fixed_error(cal.x, cal.stage_rad, scene)
    uniform = replace(scene, {"detector.prnu_fraction": 0.0,
                              "detector.dark_nonuniformity_sigma": 0.0})
    inv = cases.invariance(fixed.x[3], uniform)
    disc = disc_model(scene)
    asym = cases.asymmetry(cal.x, cal.stage_rad, fixed.x[3], scene,
                           central_radiance=disc.central_radiance,
                           transmittance=scene.lens_transmittance,
                           spot_fractions=SUNSPOT_FRACTIONS)
    c0 = threshold_centroid(r["mono-fixed"].x[3:4], threshold_fraction=TH).position_px[0]
    sunspot_rendered = np.array([threshold_centroid(r[f"sunspot-{f:g}"].x[3:4],
                                                    threshold_fraction=TH).position_px[0] - c0
                                 for f in SUNSPOT_FRACTIONS])
    two = r["two-axis"]
    m2 = sizes.coupling_grid
    stage2, cross2 = two.scene.sweep.grid_rad()
    coupling = coupling_study(np.stack([two.frames["x"], two.frames["y"]], axis=1), stage2,
                              cross2, count=m2, cross_count=m2,
                              pixel_angle_arcsec=scene.pixel_angle_arcsec)
    tol = tolerances.sensitivities(scene, {label: r[f"misalign-{label}"].x
                                           for label, _ in tolerances.perturbed()}, fixed_deg)
    step("cases: method, fixed, invariance, asymmetry, stray light")

    distances = [(f"{name} ({day})", r[f"test-{name}"].scene.sun.au, r[f"test-{name}"].x,
                  test.stage_rad) for name, day in SOLAR_DATES]
    distances.append(("1 AU (the test sweep)", 1.0, test.x, test.stage_rad))
    solar = tuple(effects.solar_distance(
        cal.x, cal.stage_rad, distances, scene,
        build_reduction(s, peaks_above(cal.x, 0.0), scene, bias_dn=0.0, reference=reference,
                        weighted=False)) for s in (PAPER_SPEC, PRESET_SPEC, BEST_SPEC))
    step("solar distance")

    def run(spec, **kw):
        return experiment.paper_experiment(*cal_dn, cal.stage_rad, *test_dn, test.stage_rad,
                                           scene, spec=spec, reference=reference, **kw)

    exps = {s.name: run(s) for s in (PAPER_SPEC, PRESET_SPEC, BEST_SPEC)}
    edge = run(summary.EDGE_SPEC, field="untruncated")
    fine = summary.fine_output(build_reduction(PRESET_SPEC, cal_peaks, scene, bias_dn=bias,
                                               reference=reference),
                               cal_dn, cal.stage_rad, fine_dn, r["fine"].stage_rad, scene)
    step("experiment: calibrate on one sweep, test on the other")

    peak = float(fixed.x[2].max())
    readings = sensors.readings_study(cal.x, cal.stage_rad, test.x, test.stage_rad, scene,
                                      peak_irradiance=peak,
                                      realizations=sizes.sweep_realizations,
                                      specs=(PRESET_SPEC, BEST_SPEC), reference=reference)
    step("readings of the paper's detector figures")
    monte_carlo = sensors.sensor_monte_carlo(cal.x, cal.stage_rad, test.x, test.stage_rad,
                                             scene, sensors=sizes.sensors,
                                             realizations=sizes.sweep_realizations,
                                             specs=(PRESET_SPEC, BEST_SPEC),
                                             reference=reference)
    step(f"sensor Monte Carlo ({sizes.sensors} sensors)")
    unknowns_t0 = time.perf_counter()
    unknowns = run_unknowns(scene, sizes, out / "cache", plan=UNKNOWNS_PLANS[sizes.name],
                            preset_sweeps=(cal.x, cal.stage_rad, test.x, test.stage_rad),
                            peak_irradiance=peak, reference=reference,
                            central_deg=summary.CENTRAL_DEG,
                            progress=lambda m: progress and progress(m, done[0], total))
    unknowns_this_run_s = time.perf_counter() - unknowns_t0
    step(f"the paper's unknowns ({len(unknowns.points)} points)")
    flight = flight_results(r, sizes, PRESET_SPEC)
    step("lab to flight: transfer, thermal sweep")

    def instrument_done(k: int, n: int) -> None:
        if progress:
            progress(f"tolerance Monte Carlo: {k} of {n} instruments", done[0], total)

    mc_t0 = time.perf_counter()
    flight = with_tolerances(flight, replace(scene, dict(MONO), source="the fast variant"),
                             sizes, out / "cache", PRESET_SPEC,
                             workers=workers, scheduler=scheduler, progress=instrument_done)
    mc_this_run_s = time.perf_counter() - mc_t0
    mc = flight.tolerance_monte_carlo
    step(f"tolerance Monte Carlo ({sizes.instruments} instruments)")

    result = summary.Results(
        scene=scene, plan_name=sizes.name, random=random_main, random_deltas=random_deltas,
        efficiency=efficiency, method=method, fixed=fixed_err, invariance=inv,
        asymmetry=asym, experiments=exps, preset_estimator=PRESET_SPEC.name,
        best_estimator=BEST_SPEC.name, edge=edge, fine=fine, readings=readings,
        monte_carlo=monte_carlo, tolerances=tol, solar=solar, spectral=spectral,
        ghost=tuple(ghost), sunspot_rendered=sunspot_rendered, coupling=coupling,
        flight=flight, diffraction=cached_diffraction_summary(scene, out / "cache"),
        unknowns=unknowns,
        fixed_profile=fixed.x[2], threshold_dn=preset_threshold,
        timing=summary.Timing(render_s=sum(v.wall_s for v in r.values()),
                              renders=len(r), cached=sum(v.cached for v in r.values()),
                              this_run_render_s=render_s, monte_carlo_s=mc.compute_s,
                              unknowns_s=unknowns.compute_s,
                              analysis_s=time.perf_counter() - t0 - render_s - mc_this_run_s
                              - unknowns_this_run_s))
    doc = write_report(result, out)
    atomic_write_bytes(out / "report.md", doc.markdown.encode())
    atomic_write_bytes(out / "report.html", doc.html.encode())
    atomic_write_json(out / "summary.json", doc.summary)
    step("report")
    return doc.summary
