"""``sunstrip reproduce``: the paper's experiment and the validation cases on a preset.

Renders (cached by config hash under ``OUT/cache/``, so a second run only reads them),
exposes in memory, runs the cases of :mod:`validation.cases` and the experiment of
:mod:`validation.experiment`, and writes ``report.md``, ``report.html``, the figures and
``summary.json`` through :mod:`validation.summary`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from centroid.estimators import threshold_centroid
from detector.model import conversion
from detector.noise import expose_frames
from render.sun import disc_model
from render.tracer import StripTracer
from scenes.load import config_hash, load_scene, replace
from scenes.schema import Scene
from sunstrip.datasets import Dataset, atomic_write_bytes, atomic_write_json, rendered_hash
from sunstrip.render_job import run_render
from validation import cases, effects, experiment, summary, tolerances
from validation.two_axis import coupling_study


@dataclass(frozen=True)
class Plan:
    """Sizes of a reproduce run (``FULL`` or ``QUICK``)."""

    sweep_spp: int
    fixed_spp: int
    s_curve_spp: int
    realizations: int
    sweep_realizations: int
    fine_realizations: int
    coupling_grid: int


FULL = Plan(sweep_spp=256, fixed_spp=4096, s_curve_spp=4096, realizations=1000,
            sweep_realizations=4, fine_realizations=50, coupling_grid=31)
QUICK = Plan(sweep_spp=64, fixed_spp=1024, s_curve_spp=1024, realizations=500,
             sweep_realizations=2, fine_realizations=20, coupling_grid=21)

#: Stage angles (deg) of the random-error case.
FIXED_ANGLES_DEG = (-0.8, -0.4, 0.0, 0.4, 0.8)
#: Image shift (pixels) of the finite difference that gives d(profile)/d(position).
DERIVATIVE_STEP_PX = 0.05
#: Where the S-curve (one pixel in 1/100 px steps) and the 60" window of Fig. 5 start.
S_CURVE_START_DEG = 0.3
FINE_START_DEG = 0.2
#: The experiment again with other detectors, to show what limits the preset's accuracy.
EXPERIMENT_VARIANTS = (
    ("paper noise, delta = 1/100 as 3 sigma, PRNU 10 %",
     {"detector.noise_model": "paper", "detector.paper_delta_reading": "three_sigma"}),
    ("paper noise, delta = 1/100 as 3 sigma, PRNU 1 %",
     {"detector.noise_model": "paper", "detector.paper_delta_reading": "three_sigma",
      "detector.prnu_sigma": 0.01}),
    ("preset noise, PRNU 0", {"detector.prnu_sigma": 0.0}),
    ("no temporal noise, PRNU 0 (S-curve and render noise only)",
     {"detector.noise_model": "paper", "detector.paper_delta": 1e-9,
      "detector.prnu_sigma": 0.0}),
)
#: Sunspot areas (fractions of the disc), drawn analytically and rendered.
SUNSPOT_FRACTIONS = (0.001, 0.003, 0.01)
#: Stray light rendered: (label, the scene it is compared with, what it adds).
STRAY_CASES = (
    ("lens ghost (two reflections inside the lens)", {}, {"stray.lens_ghosts": True}),
    ("CCD-lens ghost (CCD, then the lens's flat face)", {}, {"stray.ccd_lens_ghost": True}),
    ("window ghosts (0.7 mm cover plate)", {"stray.ccd_window": True},
     {"stray.window_ghosts": True}),
    ("housing walls (albedo 0.05; CCD 2 % diffuse)", {},
     {"stray.housing": True, "stray.ccd_scatter": 0.02}),
    ("Earth (albedo 0.3), its limb 0.5 deg into the field", {},
     {"stray.earth_albedo": 0.3, "stray.earth_angle_deg": 64.3 - 0.5}),
)
#: Dates of the solar-distance case (near perihelion and aphelion).
SOLAR_DATES = (("perihelion", "2026-01-03"), ("aphelion", "2026-07-04"))
#: The paper-noise levels of the sigma-against-delta figure.
DELTAS = (1 / 2500, 1 / 1000, 1 / 300, 1 / 100, 1 / 50)


def _sweep(scene: Scene, start_deg: float, stop_deg: float, count: int, spp: int,
           seed: int) -> Scene:
    return replace(scene, {"sweep.start_deg": start_deg, "sweep.stop_deg": stop_deg,
                           "sweep.count": count, "render.spp": spp, "render.seed": seed},
                   source="reproduce")


def cached_run(scene: Scene, cache: Path, label: str) -> Path:
    """The run directory of ``scene`` under ``cache``, rendered once per config hash."""
    out = cache / f"{label}-{config_hash(scene)[:12]}"
    if rendered_hash(out) != config_hash(scene):
        run_render(scene, out, force=True)
    return out


def cached_frames(scene: Scene, cache: Path, label: str) -> dict[str, np.ndarray]:
    """Every channel of ``scene``'s frames (``irradiance``, ``irradiance_y`` for a two-axis
    head), each (n, n_pixels), rendered once per hash."""
    with Dataset.open(cached_run(scene, cache, label)) as ds:
        return ds.frames()


def cached_render(scene: Scene, cache: Path, label: str) -> tuple[np.ndarray, np.ndarray]:
    """Frames (n, n_pixels) and truth angles (rad) of ``scene``, rendered once per hash."""
    with Dataset.open(cached_run(scene, cache, label)) as ds:
        return ds.frames()["irradiance"], np.deg2rad(np.asarray(ds.manifest.stage_angle_deg))


def run_reproduce(preset: str, out: Path, *, quick: bool = False,
                  step: Callable[[str], None] | None = None) -> dict:
    """Run everything; return the summary (also written to ``out/summary.json``)."""

    t0 = time.perf_counter()
    plan = QUICK if quick else FULL
    say = step or (lambda _msg: None)
    scene = load_scene(preset)
    out.mkdir(parents=True, exist_ok=True)
    cache = out / "cache"
    cache.mkdir(exist_ok=True)
    sw = scene.sweep
    seed = scene.render.seed
    pixel_deg = scene.pixel_angle_arcsec / 3600

    say("render: calibration sweep")
    cal_scene = _sweep(scene, sw.start_deg, sw.stop_deg, sw.count, plan.sweep_spp, seed)
    cal_irr, cal_angle = cached_render(cal_scene, cache, "calibration")
    say("render: test sweep (other angles, other seed)")
    half = (sw.stop_deg - sw.start_deg) / (sw.count - 1) / 2
    test_scene = _sweep(scene, sw.start_deg + half, sw.stop_deg - half, sw.count - 1,
                        plan.sweep_spp, seed + 1)
    test_irr, test_angle = cached_render(test_scene, cache, "test")
    say("render: fixed angles and their derivative")
    lo, hi, k = FIXED_ANGLES_DEG[0], FIXED_ANGLES_DEG[-1], len(FIXED_ANGLES_DEG)
    h = DERIVATIVE_STEP_PX * pixel_deg
    fixed_irr, fixed_angle = cached_render(
        _sweep(scene, lo, hi, k, plan.fixed_spp, seed + 2), cache, "fixed")
    minus, _ = cached_render(_sweep(scene, lo - h, hi - h, k, plan.fixed_spp, seed + 3),
                             cache, "fixed-minus")
    plus, _ = cached_render(_sweep(scene, lo + h, hi + h, k, plan.fixed_spp, seed + 3),
                            cache, "fixed-plus")
    derivative = (plus.astype(np.float64) - minus) / (2 * DERIVATIVE_STEP_PX)
    say("render: one pixel in 1/100 px steps (S-curve)")
    s_irr, s_angle = cached_render(
        _sweep(scene, S_CURVE_START_DEG, S_CURVE_START_DEG + pixel_deg, 101, plan.s_curve_spp,
               seed + 4), cache, "s-curve")
    say("render: the band (450-1000 nm) at the fixed angles and over one pixel")
    band = {"spectrum.kind": "band"}
    band_fixed, _ = cached_render(replace(_sweep(scene, lo, hi, k, plan.fixed_spp, seed + 2),
                                          band), cache, "band-fixed")
    band_s, _ = cached_render(replace(_sweep(scene, S_CURVE_START_DEG,
                                             S_CURVE_START_DEG + pixel_deg, 101,
                                             plan.s_curve_spp, seed + 4), band),
                              cache, "band-s-curve")
    stray_fixed = {}
    for label, base_updates, updates in STRAY_CASES:
        def fixed_with(u, tag):
            sc = replace(_sweep(scene, lo, hi, k, plan.fixed_spp, seed + 2), u) if u else None
            return cached_render(sc, cache, tag)[0] if sc is not None else fixed_irr
        base_irr = fixed_with(base_updates, "stray-base-" + "-".join(sorted(base_updates)))
        with_irr = fixed_with(base_updates | updates, "stray-" + "-".join(sorted(updates)))
        stray_fixed[label] = (base_irr, with_irr)
    spots = []
    for frac in SUNSPOT_FRACTIONS:
        spotted, _ = cached_render(replace(_sweep(scene, lo, hi, k, plan.fixed_spp, seed + 2),
                                           {"sun.sunspot_area_fraction": frac}), cache,
                                   f"sunspot-{frac:g}")
        spots.append(spotted[3])
    say("render: both channels over a 2-D stage grid (cross-axis coupling)")
    m2 = plan.coupling_grid
    two = replace(_sweep(scene, sw.start_deg, sw.stop_deg, m2, plan.sweep_spp, seed + 7), {
        "ccd.channels": "xy", "sweep.cross_start_deg": sw.start_deg,
        "sweep.cross_stop_deg": sw.stop_deg, "sweep.cross_count": m2})
    two_frames = cached_frames(two, cache, "two-axis")
    two_x, two_y = two_frames["irradiance"], two_frames["irradiance_y"]
    stage2, cross2 = two.sweep.grid_rad()
    coupling = coupling_study(np.stack([np.asarray(two_x), np.asarray(two_y)], axis=1), stage2,
                              cross2, count=m2, cross_count=m2,
                              pixel_angle_arcsec=scene.pixel_angle_arcsec)
    say("render: a 60 arcsec window in 1 arcsec steps (Fig. 5)")
    fine_irr, fine_angle = cached_render(
        _sweep(scene, FINE_START_DEG, FINE_START_DEG + 60 / 3600, 61, plan.sweep_spp, seed + 5),
        cache, "fine")

    say("render: the test sweep at perihelion and aphelion")
    distances = []
    for label, day in SOLAR_DATES:
        sc = replace(test_scene, {"sun.date": day}, source="reproduce")
        irr, ang = cached_render(sc, cache, f"test-{label}")
        distances.append((f"{label} ({day})", sc.sun.au, irr, ang))
    distances.append(("1 AU (the test sweep)", 1.0, test_irr, test_angle))

    say("expose: calibration, test and fine sweeps")
    conv = conversion(scene.detector, scene.ccd, scene.sun.wavelength_nm)
    cal_dn, cal_flags = expose_frames(cal_irr, conv, noise_seed=1,
                                      realizations=plan.sweep_realizations)
    test_dn, test_flags = expose_frames(test_irr, conv, noise_seed=2,
                                        realizations=plan.sweep_realizations)
    fine_dn, fine_flags = expose_frames(fine_irr, conv, noise_seed=3,
                                        realizations=plan.fine_realizations)

    say("cases: random error (eq. 4, A6, Cramer-Rao)")
    random_main = cases.random_error(fixed_irr, derivative, np.rad2deg(fixed_angle), scene,
                                     realizations=plan.realizations)
    random_deltas = cases.random_error(fixed_irr[2:3], derivative[2:3],
                                       np.rad2deg(fixed_angle[2:3]), scene, deltas=DELTAS,
                                       realizations=plan.realizations, include_physical=False)
    say("cases: method, fixed, invariance, asymmetry")
    method = cases.method_error(s_irr, s_angle)
    ghost = tuple((label, *(effects.band_effect(b, w, np.rad2deg(fixed_angle), method, method,
                                              threshold_fraction=f) for f in (0.1, 0.0)))
                  for label, (b, w) in stray_fixed.items())
    spectral = effects.band_effect(fixed_irr, band_fixed, np.rad2deg(fixed_angle),
                                 method, cases.method_error(band_s, s_angle))
    fixed = cases.fixed_error(cal_irr, cal_angle, scene)
    uniform = replace(scene, {"detector.prnu_sigma": 0.0,
                              "detector.dark_nonuniformity_sigma": 0.0})
    inv = cases.invariance(fixed_irr[3], uniform)
    disc = disc_model(scene)
    n_glass = scene.lens.index_at(scene.sun.wavelength_nm)
    asym = cases.asymmetry(cal_irr, cal_angle, fixed_irr[3], scene,
                           central_radiance=disc.central_radiance,
                           transmittance=(1 - ((n_glass - 1) / (n_glass + 1)) ** 2) ** 2,
                           spot_fractions=SUNSPOT_FRACTIONS)
    c0 = threshold_centroid(fixed_irr[3:4], threshold_fraction=0.1).position_px[0]
    sunspot_rendered = np.array([threshold_centroid(sp[None], threshold_fraction=0.1)
                                 .position_px[0] - c0 for sp in spots])
    solar = effects.solar_distance(cal_irr, cal_angle, distances)
    say("misalignment sensitivity (lens decentre and tilt, CCD tilt and rotation, defocus)")
    def render_strips(sc: Scene, angles_rad: np.ndarray) -> np.ndarray:
        return StripTracer(sc, spp=plan.sweep_spp, seed=seed + 6).render(
            angles_rad, np.arange(len(angles_rad)))

    tol = tolerances.sensitivities(scene, render_strips)
    say("experiment: calibrate on one sweep, test on the other")
    exp = experiment.paper_experiment(cal_dn, cal_flags, cal_angle, test_dn, test_flags,
                                      test_angle, scene)
    edge = experiment.paper_experiment(
        cal_dn, cal_flags, cal_angle, test_dn, test_flags, test_angle, scene,
        spec=summary.EDGE_SPEC, keep_truncated=False)
    fine = summary.fine_output(cal_dn, cal_flags, cal_angle, fine_dn, fine_flags, fine_angle)
    say("experiment: detector variants (what limits the accuracy)")
    variants = []
    for label, updates in EXPERIMENT_VARIANTS:
        sc = replace(scene, updates, source="reproduce variant")
        c = conversion(sc.detector, sc.ccd, sc.sun.wavelength_nm)
        a = expose_frames(cal_irr, c, noise_seed=1, realizations=plan.sweep_realizations)
        b = expose_frames(test_irr, c, noise_seed=2, realizations=plan.sweep_realizations)
        variants.append((label, experiment.paper_experiment(*a, cal_angle, *b, test_angle, sc)))

    say("report")
    result = summary.Results(
        scene=scene, plan_name="quick" if quick else "full", random=random_main,
        random_deltas=random_deltas, method=method, fixed=fixed, invariance=inv,
        asymmetry=asym, experiment=exp, edge=edge, fine=fine, variants=tuple(variants),
        tolerances=tol, solar=solar, spectral=spectral, ghost=ghost,
        sunspot_rendered=sunspot_rendered, coupling=coupling,
        fixed_profile=fixed_irr[2], wall_s=time.perf_counter() - t0)
    doc = summary.write_report(result, out)
    atomic_write_bytes(out / "report.md", doc.markdown.encode())
    atomic_write_bytes(out / "report.html", doc.html.encode())
    atomic_write_json(out / "summary.json", doc.summary)
    return doc.summary
