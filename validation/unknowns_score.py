"""The paper's table at each point of the unknowns' space, and its statistics.

:func:`score_point` exposes a level's renders with a point's detector and runs the paper's
experiment (the preset's reduction, the paper's centroid, the edge method, the same without
temporal noise) at the point's threshold: :data:`ROWS`, one value each.
:func:`row_statistics`, :func:`first_order_shares` and :func:`conditional_holds` summarise
the points; :func:`threshold_population` is the max error against the threshold over a
population of sensors. No Mitsuba and no I/O: :mod:`sunstrip.reproduce_unknowns` runs it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from centroid.registry import EstimatorSpec, Reference
from detector.model import FixedPattern, conversion, signal_dn
from detector.noise import expose_frames
from scenes.load import replace
from scenes.schema import Scene
from validation.budget import a6_sigma_px, profile_stats
from validation.experiment import Experiment, build_reduction, paper_experiment, peaks_above
from validation.sensors import NOISE_FREE, NOISE_KEY, SENSOR_KEY, derived_seed
from validation.tolerance_mc import default_bins, given_data_share
from validation.unknowns import UNKNOWNS, Point, level_index, point_scene

#: The preset's reduction and the paper's (``sunstrip.reproduce_job``'s PRESET / PAPER).
PRESET_ESTIMATOR, PAPER_ESTIMATOR = "truncation_aware", "centroid"
#: Thresholds (fractions of the median peak) of the sensor population's figure.
POPULATION_THRESHOLDS = (0.02, 0.03, 0.05, 0.07, 0.10, 0.14, 0.20)


@dataclass(frozen=True)
class Row:
    """A row of the report's table computed at every point.

    Attributes
    ----------
    name : the row's key in ``summary.json``'s ``unknowns.rows``
    table_key : the table row it sits beside (the key of the preset point's figure)
    paper_key : the paper's figure it is judged by (``validation.summary.paper_interval``),
        or None
    what : how it is computed at a point
    """

    name: str
    table_key: str
    paper_key: str | None
    what: str


ROWS = (
    Row("pixels_covered", "pixels_covered", "pixels",
        "n above the point's v_g, uniform pixels, on-axis noise-free frame"),
    Row("normalized_area", "normalized_area", "area", "A of the same profile"),
    Row("edge_max_error_arcsec", "edge_max_error_arcsec", "edge",
        "the edge method's max error after calibration, whole images"),
    Row("a6_sigma_arcsec", "centroid_sigma_arcsec", "delta",
        "A6 with the point's n and A, delta = the paper's 1/100 as 1 sigma"),
    Row("random_sigma_arcsec", "physical_sigma_arcsec", "sigma",
        "random sigma over realizations, whole images, the point's noise"),
    Row("three_sigma_arcsec", "calibrated_3sigma_arcsec", "three_sigma",
        "3 x random sigma, whole field"),
    Row("three_sigma_untruncated_arcsec", "calibrated_3sigma_untruncated_arcsec",
        "three_sigma", "3 x random sigma, whole images"),
    Row("max_error_arcsec", "calibrated_max_error_arcsec", "max_error",
        "max calibrated error, whole field"),
    Row("p99_error_arcsec", "calibrated_p99_error_arcsec", None,
        "99th percentile of the calibrated |error|, whole field"),
    Row("systematic_rms_arcsec", "systematic_rms_arcsec", None,
        "rms over angles of the mean calibrated error"),
    Row("max_error_untruncated_arcsec", "calibrated_max_error_untruncated_arcsec",
        "max_error", "max calibrated error, whole images"),
    Row("max_error_central_arcsec", "calibrated_max_error_central_arcsec", "max_error",
        "max calibrated error in the central field"),
    Row("noise_free_max_error_arcsec", "noise_free_max_error_arcsec", "max_error",
        "max calibrated error without temporal noise (the fixed pattern kept)"),
    Row("paper_max_error_arcsec", "paper_algorithm.calibrated_max_error_arcsec", "max_error",
        "the paper's centroid alone: max calibrated error, whole field"),
    Row("subdivision_max_error", "subdivision_max_error", "subdivision",
        "the point's pixel angle over its max error"),
)
ROW_NAMES = tuple(r.name for r in ROWS)
HEADLINE = "max_error_arcsec"


def _expose(cal_irr, test_irr, scene: Scene, seeds: tuple[int, int], realizations: int):
    conv = conversion(scene.operating_detector, scene.ccd, scene.sun.wavelength_nm)
    return (expose_frames(cal_irr, conv, noise_seed=seeds[0], realizations=realizations),
            expose_frames(test_irr, conv, noise_seed=seeds[1], realizations=realizations))


def _edge_max(exp: Experiment) -> float:
    e = exp.calibrated_arcsec[np.isfinite(exp.calibrated_arcsec) & ~exp.truncated]
    return float(np.abs(e).max()) if e.size else float("nan")


def _profile(cal_irr, cal_rad, scene: Scene, cal_dn, threshold_fraction: float):
    """n, A, A_m of the on-axis noise-free frame through uniform pixels, at the v_g the
    calibration sweep's peaks fix (the report's ``pixels_covered`` reading)."""
    n_px = scene.ccd.n_pixels
    flat = FixedPattern(np.ones(n_px), np.zeros(n_px))
    conv = conversion(scene.detector, scene.ccd, scene.sun.wavelength_nm, pattern=flat)
    dn0 = signal_dn(cal_irr[int(np.argmin(np.abs(cal_rad)))][None], conv)[0]
    bias = scene.detector.bias_dn
    red = build_reduction(EstimatorSpec(PAPER_ESTIMATOR, threshold_fraction=threshold_fraction),
                          peaks_above(cal_dn, bias), scene, bias_dn=bias)
    return profile_stats(dn0.astype(np.float64), red.spec.threshold)


def score_point(cal_irr: np.ndarray, cal_rad: np.ndarray, test_irr: np.ndarray,
                test_rad: np.ndarray, level_scene: Scene, point: Point, *,
                peak_irradiance: float, realizations: int, reference: Reference,
                central_deg: float) -> dict[str, float]:
    """The rows of :data:`ROWS` at one point (arcsec, pixels, ratios).

    Parameters
    ----------
    cal_irr, test_irr : (n, n_pixels) the point's level's noise-free calibration and test
        sweeps; cal_rad, test_rad their stage angles
    level_scene : the level's scene (its focal length, distance, source)
    point : the point (its detector values, threshold, seeds)
    peak_irradiance : the irradiance the exposure rule puts SNR 1 / sigma_delta in
    realizations : noisy exposures of each sweep
    reference : the level's noise-free template (``truncation_aware``'s disc fit)
    central_deg : half-width of the central field

    Notes
    -----
    The experiment is ``validation.experiment.paper_experiment``: a fixed v_g = t x the
    median calibration peak above bias (t the point's threshold fraction), a 5' table,
    scored on the test sweep. A6: sigma_c = sqrt((n^2 - 1) / (12 n)) delta / A pixels, the
    pixel angle p = pitch / f of the point's lens.
    """
    sc = point_scene(level_scene, point, peak_irradiance)
    t = point.values["threshold_fraction"]
    cal, test = _expose(cal_irr, test_irr, sc, point.noise_seeds, realizations)

    def run(name, scene=sc, dn=(cal, test), **kw):
        return paper_experiment(*dn[0], cal_rad, *dn[1], test_rad, scene, reference=reference,
                                spec=EstimatorSpec(name, threshold_fraction=t), **kw)

    pre, pap, edge = run(PRESET_ESTIMATOR), run(PAPER_ESTIMATOR), run("edge", field="untruncated")
    quiet = replace(sc, NOISE_FREE, source="unknowns point, no temporal noise")
    nf = run(PRESET_ESTIMATOR, quiet, _expose(cal_irr, test_irr, quiet, point.noise_seeds,
                                              realizations))
    prof = _profile(cal_irr, cal_rad, sc, cal[0], t)
    px = sc.pixel_angle_arcsec
    delta = sc.detector.paper_delta
    max_err = pre.max_error()
    return {"pixels_covered": float(prof.n), "normalized_area": prof.area,
            "edge_max_error_arcsec": _edge_max(edge),
            "a6_sigma_arcsec": a6_sigma_px(prof.n, prof.area, prof.peak, delta * prof.peak) * px,
            "random_sigma_arcsec": pre.random_sigma(whole_field=False),
            "three_sigma_arcsec": 3 * pre.random_sigma(whole_field=True),
            "three_sigma_untruncated_arcsec": 3 * pre.random_sigma(whole_field=False),
            "max_error_arcsec": max_err, "p99_error_arcsec": pre.error_percentile(99.0),
            "systematic_rms_arcsec": pre.systematic_rms(),
            "max_error_untruncated_arcsec": pre.max_error(whole_field=False),
            "max_error_central_arcsec": pre.max_error_within(central_deg),
            "noise_free_max_error_arcsec": nf.max_error(),
            "paper_max_error_arcsec": pap.max_error(),
            "subdivision_max_error": px / max_err if max_err > 0 else float("inf")}


def row_statistics(values, lo=None, hi=None) -> dict:
    """Median, 5th and 95th percentiles and the fraction of points inside [lo, hi].

    ``lo`` and ``hi`` (scalars or one per point; None: the row states nothing) are the
    paper's interval; a non-finite value does not hold. The percentiles are over the
    finite values (numpy's linear interpolation).
    """
    v = np.asarray(values, np.float64)
    ok = np.isfinite(v)
    q = np.percentile(v[ok], (50, 5, 95)) if ok.any() else (np.nan,) * 3
    out = {"median": float(q[0]), "p5": float(q[1]), "p95": float(q[2]),
           "holds_fraction": None, "points": int(ok.sum())}
    if lo is not None:
        holds = ok & (np.asarray(lo) <= v) & (v <= np.asarray(hi))
        out["holds_fraction"] = float(holds.mean())
    return out


def varied(levels: dict[str, tuple]) -> tuple[int, ...]:
    """Indices of the unknowns the plan varies (a levelled one needs two levels)."""
    return tuple(k for k, unk in enumerate(UNKNOWNS)
                 if len(levels.get(unk.name, unk.levels)) != 1)


def _bins(k: int, levels: dict, n: int, continuous: int) -> int:
    unk = UNKNOWNS[k]
    return len(levels.get(unk.name, unk.levels)) if unk.levels else continuous


def first_order_shares(u: np.ndarray, y: np.ndarray, levels: dict[str, tuple]) -> dict:
    """Each varied unknown's first-order share of Var(y), and the remainder.

    Notes
    -----
    ``validation.tolerance_mc.given_data_share`` of each coordinate u_k: the bias-corrected
    between-bin share of y over B quantile bins of u_k (omega^2), S_k ~ Var(E[y | u_k]) /
    Var(y). A levelled unknown's bins are its L levels (:func:`validation.unknowns.
    level_index` assigns them by the same quantiles); a continuous one has
    ``default_bins(n)``. The remainder, 1 - sum S_k, holds the
    interactions, each point's own sensor draw and the estimator's noise.
    """
    u, y = np.asarray(u, np.float64), np.asarray(y, np.float64)
    n = len(y)
    shares = {UNKNOWNS[k].name: given_data_share(u[:, k], y, _bins(k, levels, n,
                                                                   default_bins(n)))
              for k in varied(levels)}
    finite = [s for s in shares.values() if np.isfinite(s)]
    shares["remainder"] = 1.0 - sum(finite) if finite else float("nan")
    return shares


def part_labels(u: np.ndarray, levels: dict[str, tuple], continuous_bins: int
                ) -> dict[str, np.ndarray]:
    """Per varied unknown, each point's part: its level (:func:`validation.unknowns.
    level_index`) or which of ``continuous_bins`` equal parts of the range it is in."""
    out = {}
    for k in varied(levels):
        unk = UNKNOWNS[k]
        b = _bins(k, levels, len(u), continuous_bins)
        out[unk.name] = level_index(u[:, k], b) if unk.levels else \
            np.minimum((u[:, k] * b).astype(np.int64), b - 1)
    return out


def aliases(u: np.ndarray, levels: dict[str, tuple], continuous_bins: int
            ) -> dict[str, list[str]]:
    """The unknowns whose parts split the points exactly as another's do.

    A design of 2^m points gives each coordinate's halves by one linear form of the
    index's m bits, so with more unknowns than forms some halves coincide: their
    conditional fractions are then the same numbers, and the points cannot tell which of
    the two moved the result.
    """
    labels = part_labels(u, levels, continuous_bins)
    return {a: [b for b, y in labels.items() if b != a and y.max() == x.max()
                and len(set(zip(x, y, strict=True))) == x.max() + 1]
            for a, x in labels.items()}


def conditional_holds(u: np.ndarray, values: np.ndarray, holds: np.ndarray,
                      levels: dict[str, tuple], continuous_bins: int) -> dict[str, list]:
    """Per varied unknown, per level or per equal part of its range: the points, the
    fraction where the statement holds and the median value.

    Each entry: ``{"level"}`` or ``{"range": [low, high]}``, ``"points"``,
    ``"holds_fraction"`` and ``"median"``.
    """
    out = {}
    for name, label in part_labels(u, levels, continuous_bins).items():
        unk = UNKNOWNS[[x.name for x in UNKNOWNS].index(name)]
        chosen = levels.get(unk.name, unk.levels)
        b = len(chosen) if unk.levels else continuous_bins
        rows = []
        for j in range(b):
            sel = label == j
            where = {"level": chosen[j]} if unk.levels else \
                {"range": [unk.low + (unk.high - unk.low) * j / b,
                           unk.low + (unk.high - unk.low) * (j + 1) / b]}
            fin = values[sel][np.isfinite(values[sel])]
            rows.append(where | {"points": int(sel.sum()),
                                 "holds_fraction": float(holds[sel].mean()) if sel.any()
                                 else float("nan"),
                                 "median": float(np.median(fin)) if fin.size else float("nan")})
        out[unk.name] = rows
    return out


@dataclass(frozen=True)
class ThresholdPopulation:
    """The max error against the threshold over a population of sensors (arcsec).

    Attributes
    ----------
    thresholds : the fixed thresholds (fractions of the median calibration peak)
    estimators : the reductions
    max_error_arcsec : (estimators, sensors, thresholds) whole-field max calibrated error
    """

    thresholds: tuple[float, ...]
    estimators: tuple[str, ...]
    max_error_arcsec: np.ndarray

    def percentile(self, estimator: str, q: float) -> np.ndarray:
        """The q-th percentile over sensors at each threshold."""
        k = self.estimators.index(estimator)
        return np.percentile(self.max_error_arcsec[k], q, axis=0)


def threshold_population(cal_irr, cal_rad, test_irr, test_rad, scene: Scene, *, sensors: int,
                         realizations: int, reference: Reference | None = None,
                         thresholds: tuple[float, ...] = POPULATION_THRESHOLDS,
                         estimators: tuple[str, ...] = (PRESET_ESTIMATOR, PAPER_ESTIMATOR)
                         ) -> ThresholdPopulation:
    """Re-reduce the preset's renders with ``sensors`` sensors at each threshold.

    Sensor j is the sensor Monte Carlo's (``validation.sensors.sensor_monte_carlo``: sensor
    seed ``derived_seed(sensor_seed, 7, j)``, noise seeds ``derived_seed(.., 8, j, 1 / 2)``),
    exposed once and reduced at every threshold: at the preset's threshold its max error is
    the sensor Monte Carlo's.
    """
    base = scene.detector.sensor_seed
    out = np.empty((len(estimators), sensors, len(thresholds)))
    for j in range(sensors):
        sc = replace(scene, {"detector.sensor_seed": derived_seed(base, SENSOR_KEY, j)},
                     source="threshold population")
        cal, test = _expose(cal_irr, test_irr, sc, (derived_seed(base, NOISE_KEY, j, 1),
                                                    derived_seed(base, NOISE_KEY, j, 2)),
                            realizations)
        for a, name in enumerate(estimators):
            for b, t in enumerate(thresholds):
                out[a, j, b] = paper_experiment(
                    *cal, cal_rad, *test, test_rad, sc, reference=reference,
                    spec=EstimatorSpec(name, threshold_fraction=t)).max_error()
    return ThresholdPopulation(tuple(thresholds), tuple(estimators), out)


@dataclass(frozen=True)
class UnknownsResult:
    """The experiment over the unknowns' space.

    Attributes
    ----------
    plan : the plan's name (``full``, ``quick``)
    levels : the levels each render unknown took (one level: not varied)
    points : the design's points
    u : (n, len(UNKNOWNS)) their coordinates
    rows : :data:`ROWS` name -> (n,) values
    pixel_arcsec : (n,) each point's pixel angle (its lens's)
    cal_count, test_count, realizations : each level's sweeps and exposures
    renders : the level renders (calibration and test per level used)
    population : the sensor population's max error against the threshold
    compute_s : the level renders' own wall times, the points' and the population's
    """

    plan: str
    levels: dict[str, tuple]
    points: tuple[Point, ...]
    u: np.ndarray
    rows: dict[str, np.ndarray]
    pixel_arcsec: np.ndarray
    cal_count: int
    test_count: int
    realizations: int
    renders: int
    population: ThresholdPopulation
    compute_s: float = 0.0
    estimator: str = PRESET_ESTIMATOR
