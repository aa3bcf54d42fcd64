"""``reproduce``'s space of unknowns: render its levels (through the cache), score its points.

The points of :func:`validation.unknowns.make_points` share the renders of their level
(focal length, solar distance, source spectrum): each level used gets one calibration and
one test sweep, rendered once per config hash by :func:`sunstrip.reproduce_plan.execute`
(``CACHE/unknowns-<level>-calibration-<hash12>``), and every point of that level re-exposes
them with its own detector (:func:`validation.unknowns_score.score_point`, in this process:
a point costs a fraction of a second beside its level's renders). The sensor population
of the threshold figure re-reduces the preset's own sweeps.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scenes.schema import Scene
from sunstrip.reproduce_plan import RenderRequest, Sizes, calibration_request, execute
from validation.experiment import reference_from_frames
from validation.unknowns import RENDER_NAMES, make_points, render_updates
from validation.unknowns_score import (
    ROW_NAMES,
    UnknownsResult,
    score_point,
    threshold_population,
)


@dataclass(frozen=True)
class UnknownsPlan:
    """How much of the space a run samples.

    Attributes
    ----------
    name : the plan (``full``, ``quick``)
    points : design points (a power of 2)
    cal_count, test_count : each level's calibration sweep (the preset's start to stop)
        and its test sweep (between the calibration's first and last midpoints)
    levels : the levels each render unknown takes (a subset of its own)
    """

    name: str
    points: int
    cal_count: int
    test_count: int
    levels: tuple[tuple[str, tuple], ...]


#: The full run: every focal length, distance and spectrum level (3 x 3 x 2 band levels,
#: 752 frames each, about 7 minutes of band rendering on two cores, cached).
FULL = UnknownsPlan("full", 64, 301, 451, (("focal_length_fraction", (-0.005, 0.0, 0.005)),
                                           ("solar_distance_au", (0.983, 1.0, 1.017)),
                                           ("source_spectrum", ("sun", "lamp_2856k"))))
#: The quick run: the ends of the focal length and distance ranges (2 x 2 levels).
QUICK = UnknownsPlan("quick", 16, 91, 121, (("focal_length_fraction", (-0.005, 0.005)),
                                            ("solar_distance_au", (0.983, 1.017)),
                                            ("source_spectrum", ("sun",))))
PLANS = {"full": FULL, "quick": QUICK}


def plan_levels(plan: UnknownsPlan, scene: Scene) -> dict[str, tuple]:
    """The plan's levels for ``scene``: a one-wavelength render has no band for a lamp's
    spectrum to weigh, so it keeps the Sun alone."""
    levels = dict(plan.levels)
    if scene.spectrum.kind == "mono":
        levels["source_spectrum"] = ("sun",)
    return levels


def level_label(level: tuple) -> str:
    """The cache label of a render level, e.g. ``unknowns-f-0.5pc-au0.983-sun``."""
    v = dict(zip(RENDER_NAMES, level, strict=True))
    return (f"unknowns-f{100 * v['focal_length_fraction']:+g}pc-au{v['solar_distance_au']:g}"
            f"-{v['source_spectrum']}")


def level_requests(scene: Scene, plan: UnknownsPlan, level: tuple
                   ) -> tuple[RenderRequest, RenderRequest]:
    """A level's calibration and test sweeps (the test with render seed + 1)."""
    sw = scene.sweep
    updates = tuple(render_updates(scene, level).items())
    half = (sw.stop_deg - sw.start_deg) / (plan.cal_count - 1) / 2
    label = level_label(level)
    return (calibration_request(f"{label}-calibration", sw, plan.cal_count, updates),
            RenderRequest(f"{label}-test", sw.start_deg + half, sw.stop_deg - half,
                          plan.test_count, seed_offset=1, updates=updates))


def run_unknowns(scene: Scene, sizes: Sizes, cache: Path, *, plan: UnknownsPlan,
                 preset_sweeps: tuple, peak_irradiance: float, reference, central_deg: float,
                 progress: Callable[[str], None] | None = None) -> UnknownsResult:
    """Render the plan's levels, score every point, re-reduce the sensor population.

    Parameters
    ----------
    scene : the preset (every level and point is a change of it)
    sizes : the reproduce run's sizes (render samples, realizations, sensors)
    cache : the render cache (``reproduce``'s ``OUT/cache``)
    plan : :data:`FULL`, :data:`QUICK` or another
    preset_sweeps : (cal irradiance, cal angles, test irradiance, test angles) of the
        preset's own experiment, for the threshold figure's population
    peak_irradiance : the preset's on-axis peak (the exposure rule's)
    reference : the preset's noise-free template (the population's)
    central_deg : the central field's half-width
    progress : called with a message after each render and each point
    """
    t0 = time.perf_counter()
    say = progress or (lambda message: None)
    levels = plan_levels(plan, scene)
    points = make_points(scene, plan.points, levels)
    used = list(dict.fromkeys(p.level for p in points))
    requests = [req for level in used for req in level_requests(scene, plan, level)]
    renders = execute(requests, scene, sizes, Path(cache), say)
    rows = {name: np.empty(len(points)) for name in ROW_NAMES}
    pixel = np.empty(len(points))
    for level in used:
        cal, test = (renders[r.label] for r in level_requests(scene, plan, level))
        ref = reference_from_frames(cal.x)
        for p in (p for p in points if p.level == level):
            got = score_point(cal.x, cal.stage_rad, test.x, test.stage_rad, cal.scene, p,
                              peak_irradiance=peak_irradiance,
                              realizations=sizes.sweep_realizations, reference=ref,
                              central_deg=central_deg)
            for name in ROW_NAMES:
                rows[name][p.index] = got[name]
            pixel[p.index] = cal.scene.pixel_angle_arcsec
            say(f"unknowns: point {p.index + 1} of {len(points)}")
    population = threshold_population(*preset_sweeps, scene, sensors=sizes.sensors,
                                      realizations=sizes.sweep_realizations,
                                      reference=reference)
    this_run = time.perf_counter() - t0
    render_now = sum(v.wall_s for v in renders.values() if not v.cached)
    own = sum(v.wall_s for v in renders.values()) + this_run - render_now
    return UnknownsResult(plan.name, levels, points, np.array([p.u for p in points]), rows,
                          pixel, plan.cal_count, plan.test_count, sizes.sweep_realizations,
                          len(renders), population, compute_s=float(own))
