"""What ``sunstrip reproduce`` renders, as data: a list of named render requests.

Every render goes through one cache (``OUT/cache/<label>-<hash12>``, by config hash), so a
second run reads them all and builds no tracer. The progress bar's total is the plan's
length plus the analysis steps.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scenes.load import config_hash, replace
from scenes.schema import Scene
from sunstrip.datasets import Dataset, rendered_hash
from sunstrip.render_job import run_render
from validation import flight, tolerances


@dataclass(frozen=True)
class Sizes:
    """Sizes of a reproduce run (``FULL`` or ``QUICK``)."""

    name: str
    sweep_spp: int
    fixed_spp: int
    s_curve_spp: int
    realizations: int
    sweep_realizations: int
    fine_realizations: int
    coupling_grid: int
    sensors: int
    band_transfer: bool
    flight_count: int | None
    instruments: int
    tolerance_counts: tuple[int, int]
    sweep_count: int | None = None   # the experiment's calibration angles (None: the preset's)


FULL = Sizes("full", sweep_spp=256, fixed_spp=4096, s_curve_spp=4096, realizations=1000,
             sweep_realizations=4, fine_realizations=50, coupling_grid=31, sensors=20,
             band_transfer=True, flight_count=None, instruments=100,
             tolerance_counts=(901, 450))
QUICK = Sizes("quick", sweep_spp=64, fixed_spp=1024, s_curve_spp=1024, realizations=500,
              sweep_realizations=2, fine_realizations=20, coupling_grid=21, sensors=8,
              band_transfer=False, flight_count=181, instruments=20,
              tolerance_counts=(181, 180), sweep_count=301)

#: Stage angles (deg) of the random-error case, the stray light and the tolerances.
FIXED_ANGLES_DEG = (-0.8, -0.4, 0.0, 0.4, 0.8)
#: Image shift (pixels) of the finite difference that gives d(profile)/d(position).
DERIVATIVE_STEP_PX = 0.05
#: Where the S-curve (one pixel in 1/100 px steps) and the 60" window of Fig. 5 start.
S_CURVE_START_DEG = 0.3
FINE_START_DEG = 0.2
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
#: The fast one-wavelength variant of the preset: the studies of an effect that the
#: verdict does not rest on (stray light, sunspots, misalignment, the two-axis coupling,
#: lab to flight, the tolerance Monte Carlo) and the band's monochrome comparison. The
#: paper's experiment (calibration, test, fixed angles, S-curve, Fig. 5's window, the
#: solar distance) renders the preset itself, the band the sensor sees.
MONO = (("spectrum.kind", "mono"),)


@dataclass(frozen=True)
class RenderRequest:
    """One render: a sweep of the preset, its samples, its seed offset and its changes.

    ``quality`` names the :class:`Sizes` field that gives the samples per pixel.
    """

    label: str
    start_deg: float
    stop_deg: float
    count: int
    quality: str = "sweep"
    seed_offset: int = 0
    updates: tuple[tuple[str, object], ...] = ()

    def scene(self, base: Scene, sizes: Sizes) -> Scene:
        return replace(base, {"sweep.start_deg": self.start_deg, "sweep.stop_deg": self.stop_deg,
                              "sweep.count": self.count,
                              "render.spp": getattr(sizes, f"{self.quality}_spp"),
                              "render.seed": base.render.seed + self.seed_offset,
                              **dict(self.updates)}, source=f"reproduce {self.label}")


def calibration_request(label: str, sw, count: int, updates=()) -> RenderRequest:
    """A calibration sweep: ``count`` angles over the preset's sweep ``sw``."""
    return RenderRequest(label, sw.start_deg, sw.stop_deg, count, updates=tuple(updates))


def test_request(label: str, sw, count: int, updates=()) -> RenderRequest:
    """The test sweep of a ``count``-angle calibration: its ``count - 1`` midpoints,
    render seed + 1."""
    half = (sw.stop_deg - sw.start_deg) / (count - 1) / 2
    return RenderRequest(label, sw.start_deg + half, sw.stop_deg - half, count - 1,
                         seed_offset=1, updates=tuple(updates))


def _tag(updates: dict) -> str:
    return "-".join(k.split(".")[-1] for k in sorted(updates))


def render_requests(scene: Scene, sizes: Sizes) -> tuple[RenderRequest, ...]:
    """Every render ``reproduce`` needs, in the order it is done."""
    sw = scene.sweep
    px = scene.pixel_angle_arcsec / 3600
    lo, hi, k = FIXED_ANGLES_DEG[0], FIXED_ANGLES_DEG[-1], len(FIXED_ANGLES_DEG)
    h = DERIVATIVE_STEP_PX * px
    s_curve = (S_CURVE_START_DEG, S_CURVE_START_DEG + px, 101, "s_curve", 4)
    m2 = sizes.coupling_grid
    out = [
        calibration_request("calibration", sw, sizes.sweep_count or sw.count),
        test_request("test", sw, sizes.sweep_count or sw.count),
        RenderRequest("fixed", lo, hi, k, "fixed", 2),
        RenderRequest("fixed-minus", lo - h, hi - h, k, "fixed", 3),
        RenderRequest("fixed-plus", lo + h, hi + h, k, "fixed", 3),
        RenderRequest("s-curve", *s_curve),
        RenderRequest("mono-fixed", lo, hi, k, "fixed", 2, MONO),
        RenderRequest("mono-s-curve", *s_curve, MONO),
        RenderRequest("fine", FINE_START_DEG, FINE_START_DEG + 60 / 3600, 61, seed_offset=5),
        RenderRequest("two-axis", sw.start_deg, sw.stop_deg, m2, seed_offset=7, updates=(
            *MONO, ("ccd.channels", "xy"), ("sweep.cross_start_deg", sw.start_deg),
            ("sweep.cross_stop_deg", sw.stop_deg), ("sweep.cross_count", m2))),
    ]
    for _, base_updates, updates in STRAY_CASES:
        base, label = stray_labels(base_updates, updates)
        if base not in {r.label for r in out}:
            out.append(RenderRequest(base, lo, hi, k, "fixed", 2,
                                     MONO + tuple(base_updates.items())))
        out.append(RenderRequest(label, lo, hi, k, "fixed", 2,
                                 MONO + tuple((base_updates | updates).items())))
    out += [RenderRequest(f"sunspot-{f:g}", lo, hi, k, "fixed", 2,
                          (*MONO, ("sun.sunspot_area_fraction", f))) for f in SUNSPOT_FRACTIONS]
    out += [test_request(f"test-{name}", sw, sizes.sweep_count or sw.count, (("sun.date", day),))
            for name, day in SOLAR_DATES]
    out += [RenderRequest(f"misalign-{label}", lo, hi, k, seed_offset=6,
                          updates=MONO + tuple(updates.items()))
            for label, updates in tolerances.perturbed()]
    return tuple(out + flight_requests(scene, sizes))


def thermal_label(kind: str, temperature_c: float) -> str:
    """The request label of a thermal sweep ("calibration" or "test") at a temperature."""
    return f"thermal-{kind}-{temperature_c:+g}C"


def transfer_label(key: str) -> str:
    """The request label of a transfer case's calibration sweep."""
    return f"transfer-{key}-calibration"


def flight_label(label: str, sizes: Sizes) -> str:
    """The label of a flight sweep (calibration, test, test-perihelion, test-aphelion): its
    own (the fast variant's, :data:`MONO`), never the experiment's band sweeps."""
    return f"flight-{label}"


def flight_requests(scene: Scene, sizes: Sizes) -> list[RenderRequest]:
    """The lab-to-flight renders: lab calibrations, thermal sweeps, band transfer.

    Their sweeps have ``sizes.flight_count`` angles (default the preset's), in the fast
    variant (:data:`MONO`) but for the band transfer; the flight's own calibration and
    test sweeps are rendered with them.
    """
    sw = scene.sweep
    n = sizes.flight_count or sw.count
    build = scene.thermal.temperature_c

    def cal(label, updates):
        return calibration_request(label, sw, n, MONO + tuple(updates))

    def test(label, updates):
        return test_request(label, sw, n, MONO + tuple(updates))

    out = [cal(flight_label("calibration", sizes), ()), test(flight_label("test", sizes), ())]
    out += [test(flight_label(f"test-{name}", sizes), (("sun.date", day),))
            for name, day in SOLAR_DATES]
    out += [cal(transfer_label(key), u.items()) for key, _, u in flight.TRANSFER_CASES]
    out += [cal(thermal_label("calibration", t), (("thermal.temperature_c", t),))
            for t in flight.COMPENSATION_C if t != build]
    out += [test(thermal_label("test", t), (("thermal.temperature_c", t),))
            for t in flight.THERMAL_C if t != build]
    if sizes.band_transfer:
        band = (("spectrum.kind", "band"),)
        out += [cal("band-calibration", band), test("band-test", band),
                cal("band-lab-calibration", band + tuple(flight.LAB_SOURCE.items()))]
    return out


def stray_labels(base_updates: dict, updates: dict) -> tuple[str, str]:
    """The request labels of a stray-light case: the scene it is compared with, and it."""
    base = f"stray-base-{_tag(base_updates)}" if base_updates else "mono-fixed"
    return base, f"stray-{_tag(updates)}"


@dataclass(frozen=True)
class Render:
    """A rendered request: its frames per channel, truth angles, and what it cost.

    Attributes
    ----------
    scene : the request's scene
    frames : {"x": (n, n_pixels)} and, for a two-axis head, "y"
    stage_rad : (n,) stage angles
    wall_s : the render's own wall time (from its manifest, whenever it was made)
    cached : read from the cache in this run
    """

    scene: Scene
    frames: dict[str, np.ndarray]
    stage_rad: np.ndarray
    wall_s: float
    cached: bool

    @property
    def x(self) -> np.ndarray:
        return self.frames["x"]


def run_dir(scene: Scene, cache: Path, label: str) -> Path:
    """Where ``scene``'s render lives under ``cache``."""
    return cache / f"{label}-{config_hash(scene)[:12]}"


def cached_run(scene: Scene, cache: Path, label: str) -> Path:
    """The run directory of ``scene`` under ``cache``, rendered once per config hash."""
    out = run_dir(scene, cache, label)
    if rendered_hash(out) != config_hash(scene):
        run_render(scene, out, force=True)
    return out


def execute(requests, scene: Scene, sizes: Sizes, cache: Path,
            step: Callable[[str], None]) -> dict[str, Render]:
    """Render (or read) every request; ``step(message)`` after each."""
    cache.mkdir(parents=True, exist_ok=True)
    done: dict[str, Render] = {}
    by_hash: dict[str, Render] = {}
    for req in requests:
        sc = req.scene(scene, sizes)
        if config_hash(sc) in by_hash:          # the same render under two names (the band
            done[req.label] = dataclasses.replace(by_hash[config_hash(sc)], cached=True,
                                                  wall_s=0.0)
            step(f"render: {req.label} (as another)")   # transfer's on the band preset)
            continue
        hit = rendered_hash(run_dir(sc, cache, req.label)) == config_hash(sc)
        with Dataset.open(cached_run(sc, cache, req.label)) as ds:
            frames, m = ds.frames(), ds.manifest
        channels = {"x": frames["irradiance"]}
        if sc.ccd.channels == "xy":
            channels["y"] = frames["irradiance_y"]
        done[req.label] = by_hash[config_hash(sc)] = Render(
            sc, channels, np.deg2rad(np.asarray(m.stage_angle_deg)), float(m.wall_time_s), hit)
        step(f"render: {req.label}" + (" (cached)" if hit else ""))
    return done
