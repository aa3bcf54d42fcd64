"""What the paper does not give, as a space: its unknowns, a design over them, the statistics.

Every quantity the paper leaves open is one :class:`Unknown` of :data:`UNKNOWNS`, with its
range (or its levels) and the reason for it. The unknowns that change the frames (the
as-built focal length, the solar distance, the source's spectrum) take a few levels, each
rendered once; the ones that act after the render (the threshold, the PRNU's reading and
structure, the full well, the read noise) are continuous or categorical and filled by a
scrambled Sobol' design (:func:`design`), each point with its own sensor draw
(:func:`make_points`); :func:`render_updates` and :func:`point_scene` put a point into the
scene. :mod:`validation.unknowns_score` runs the paper's experiment at each point and
summarises them. No Mitsuba and no I/O here: the runner is
:mod:`sunstrip.reproduce_unknowns`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import qmc

from detector.model import delta_sigma, exposure_for_snr_ms
from scenes.load import replace
from scenes.schema import Scene
from validation.sensors import derived_seed

#: SeedSequence spawn keys: the design's scrambling, each point's sensor and noise seeds
#: (distinct from validation.sensors' 7, 8 and validation.tolerance_mc's 9-11).
DESIGN_KEY, SENSOR_KEY, NOISE_KEY = 12, 13, 14
#: The design's base seed (the design is the same for every preset).
DESIGN_SEED = 1987
#: The tungsten lamp of a lab collimator: CIE illuminant A's colour temperature (K).
LAMP_K = 2856.0


@dataclass(frozen=True)
class Unknown:
    """One quantity the paper does not give.

    Attributes
    ----------
    name : its name (a unit suffix where it has one)
    low, high : its range (continuous) or the span of its levels (numeric levels); None
        for categorical levels
    levels : the discrete levels (render unknowns and categorical ones); () if continuous
    reason : why this range
    key : the scene key (or ``estimator.threshold_fraction``) it sets
    render : it changes the frames, so it is rendered at its levels
    effect : how it moves the calibrated error (the report's "why")
    """

    name: str
    low: float | None
    high: float | None
    levels: tuple = ()
    reason: str = ""
    key: str = ""
    render: bool = False
    effect: str = ""


UNKNOWNS = (
    Unknown("focal_length_fraction", -0.005, 0.005, (-0.005, 0.0, 0.005),
            "the as-built lens against the paper's f = 96.43 mm, a design value: a radius or "
            "melt-index error enters at best focus only through f = R / (n - 1); a shop's "
            "usual radius tolerance is +-0.5 % (+-0.1 % is precision work) and N-BK7's melt "
            "(n_d +-5e-4) adds +-0.1 %", "lens.focal_length_mm", True,
            "it scales the image on the pixels: the S-curve's period along the field and "
            "the pixel angle"),
    Unknown("solar_distance_au", 0.983, 1.017, (0.983, 1.0, 1.017),
            "the paper does not date its test: 0.983 AU at perihelion (January) to 1.017 AU "
            "at aphelion (July), the disc +-1.7 % in size and +-3.4 % in irradiance",
            "sun.distance_au", True,
            "it changes the disc's size (the pixels covered) and the irradiance the "
            "exposure was set for"),
    Unknown("source_spectrum", None, None, ("sun", "lamp_2856k"),
            "the paper's test used 'a collimator for the Sun' and names no lamp: the Sun "
            "(a 5772 K blackbody) or a tungsten lamp (CIE illuminant A, 2856 K) weights the "
            "band's samples; the disc keeps the Sun's size and limb darkening (a "
            "collimator's own profile is the lab-to-flight transfer's question)",
            "source", True,
            "it moves the band's weight to the red, where N-BK7's dispersion and the "
            "diffraction shape the image's edge differently"),
    Unknown("threshold_fraction", 0.02, 0.20, (),
            "eq. 2's fixed v_g is not given: above the image's wings and the noise floor "
            "(a few per cent of the peak), well below the limb's half height",
            "estimator.threshold_fraction", False,
            "the threshold sets the S-curve that a 5' table cannot follow (its amplitude "
            "grows with the threshold) and how many noisy skirt pixels the centroid takes"),
    Unknown("prnu_reading", None, None, ("sigma", "max_deviation", "peak_to_peak"),
            "'typically 10 %' names no statistic: an rms, a datasheet's max |x - mean| / "
            "mean, or peak to peak over the array", "detector.prnu_reading", False,
            "the reading sets the fixed pattern's rms, a pixel-to-pixel structure that a 5' "
            "table cannot follow"),
    Unknown("prnu_pattern", None, None,
            ("white", "odd_even", "low_frequency", "odd_even+low_frequency"),
            "the paper gives one figure and no structure: a linear CCD's two shift "
            "registers make odd and even pixels differ, its die's shading a gradient "
            "(scenes/ccd_pattern.py)", "detector.prnu_pattern", False,
            "odd/even gains move the centroid with the image's phase on the pixels; a "
            "gradient tilts the image"),
    Unknown("prnu_odd_even_fraction", 0.0, 0.02, (),
            "(odd - even gain) / mean where the pattern has it: linear arrays of the period "
            "specify a few per cent at most", "detector.prnu_odd_even_fraction", False,
            "the odd/even imbalance's size"),
    Unknown("prnu_gradient_fraction", 0.0, 0.05, (),
            "first to last pixel over the mean where the pattern has it: a per cent or two "
            "from the die, more with a window's or lens's falloff left in",
            "detector.prnu_gradient_fraction", False, "the gradient's size"),
    Unknown("full_well_e", 3e5, 1e6, (),
            "not given: a 27 um pixel of the period holds 0.3-1 Me-; the ADC's range follows "
            "the well (the preset's gain per electron of well)", "detector.full_well_e",
            False, "with the exposure set by the SNR, the well sets only the gain (the "
            "quantisation step)"),
    Unknown("read_noise_e", 50.0, 200.0, (),
            "not given: 50-200 e- spans the period's linear arrays around the preset's "
            "100 e-; the exposure follows it (the SNR rule)", "detector.read_noise_e", False,
            "it raises the noise of the image's skirts; the exposure rises to keep the "
            "peak's SNR"),
)
NAMES = tuple(u.name for u in UNKNOWNS)
RENDER_NAMES = tuple(u.name for u in UNKNOWNS if u.render)


def unknown(name: str) -> Unknown:
    return UNKNOWNS[NAMES.index(name)]


def design(n_points: int, dimensions: int = len(UNKNOWNS), seed: int = DESIGN_SEED
           ) -> np.ndarray:
    """A scrambled Sobol' design: (n_points, dimensions) in [0, 1).

    Notes
    -----
    ``qmc.Sobol(d, scramble=True)`` (Owen's scrambling with a random digital shift),
    seeded by ``SeedSequence(seed, spawn_key=(12,))``, its first 2^m points: every
    one-dimensional projection then has exactly one point in each of the 2^m intervals
    [k / 2^m, (k + 1) / 2^m). The same seed gives the same points, bit for bit.
    """
    m = int(np.log2(n_points)) if n_points >= 1 else -1
    if m < 0 or 2**m != n_points:
        raise ValueError(f"points: {n_points} is not a power of 2 (Sobol' balance)")
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(DESIGN_KEY,)))
    return qmc.Sobol(dimensions, scramble=True, rng=rng).random_base2(m)


def level_index(column: np.ndarray, count: int) -> np.ndarray:
    """Levels of a design column: equal bins of its points in the order of the coordinate.

    Notes
    -----
    The point of rank r (0 for the smallest of the n coordinates) takes level
    floor(r count / n): each of the ``count`` levels has n / count points (within one), the
    lowest coordinates the first level. These are the quantile bins the given-data shares
    use (``validation.tolerance_mc.given_data_share``), so a level is a bin. (Equal bins of
    the value, floor(u count), are balanced only for a count dividing 2^m.)
    """
    col = np.asarray(column, np.float64)
    rank = np.empty(len(col), np.int64)
    rank[np.argsort(col, kind="stable")] = np.arange(len(col))
    return rank * count // len(col)


def column_values(unk: Unknown, column: np.ndarray, levels: tuple | None = None) -> list:
    """The unknown's value at each point of a design column: a level (of ``levels``,
    default its own: :func:`level_index`) or low + u (high - low)."""
    levels = unk.levels if levels is None else levels
    if levels:
        return [levels[k] for k in level_index(column, len(levels))]
    return [float(unk.low + x * (unk.high - unk.low)) for x in column]


@dataclass(frozen=True)
class Point:
    """One point of the design: its coordinates, its values and its sensor.

    Attributes
    ----------
    index : i, its row in the design
    u : its coordinates, one per unknown of :data:`UNKNOWNS`
    values : each unknown's value at u
    sensor_seed : its own PRNU / dark-signal map
    noise_seeds : the temporal noise of its calibration and test exposures
    """

    index: int
    u: tuple[float, ...]
    values: dict
    sensor_seed: int
    noise_seeds: tuple[int, int]

    @property
    def level(self) -> tuple:
        """The render unknowns' values: which renders it uses."""
        return tuple(self.values[n] for n in RENDER_NAMES)


def make_points(scene: Scene, n_points: int, levels: dict[str, tuple] | None = None
                ) -> tuple[Point, ...]:
    """The design's points; ``levels`` restricts a levelled unknown to some of its levels.

    Point i's sensor seed is ``derived_seed(detector.sensor_seed, 13, i)`` and its noise
    seeds ``derived_seed(detector.sensor_seed, 14, i, 1 / 2)``.
    """
    levels = levels or {}
    for name, chosen in levels.items():
        if not chosen or not set(chosen) <= set(unknown(name).levels):
            raise ValueError(f"levels of {name}: {chosen} not among {unknown(name).levels}")
    u = design(n_points)
    base = scene.detector.sensor_seed
    values = [column_values(unk, u[:, k], levels.get(unk.name))
              for k, unk in enumerate(UNKNOWNS)]
    return tuple(Point(i, tuple(float(x) for x in u[i]),
                       {unk.name: values[k][i] for k, unk in enumerate(UNKNOWNS)},
                       derived_seed(base, SENSOR_KEY, i),
                       (derived_seed(base, NOISE_KEY, i, 1), derived_seed(base, NOISE_KEY, i, 2)))
                 for i in range(n_points))


def render_updates(scene: Scene, level: tuple) -> dict:
    """The scene keys of a render level (focal length fraction, distance, spectrum).

    A lamp is a collimator that shows the Sun's disc at that distance (its size, its limb
    darkening, its irradiance at the render wavelength) with a 2856 K blackbody's spectrum.
    """
    values = dict(zip(RENDER_NAMES, level, strict=True))
    out = {"lens.focal_length_mm": scene.lens.focal_length_mm
           * (1.0 + values["focal_length_fraction"]),
           "sun.distance_au": float(values["solar_distance_au"]), "sun.date": None}
    if values["source_spectrum"] == "lamp_2856k":
        sun = replace(scene, out, source="unknowns").sun
        out |= {"source.kind": "collimator", "source.profile": "solar",
                "source.lamp": "blackbody", "source.lamp_temperature_k": LAMP_K,
                "source.diameter_arcsec": 2 * sun.semidiameter_arcsec,
                "source.spectral_irradiance_w_m2_nm": sun.spectral_irradiance_w_m2_nm}
    return out


def detector_updates(scene: Scene, point: Point) -> dict:
    """The detector keys of a point (its exposure apart: :func:`point_scene`)."""
    v, d = point.values, scene.detector
    parts = [p for p, key in (("odd_even", "prnu_odd_even_fraction"),
                              ("low_frequency", "prnu_gradient_fraction"))
             if p in v["prnu_pattern"] and v[key] != 0]
    return {"detector.prnu_reading": v["prnu_reading"],
            "detector.prnu_pattern": "+".join(parts) or "white",
            "detector.prnu_odd_even_fraction":
                v["prnu_odd_even_fraction"] if "odd_even" in parts else 0.0,
            "detector.prnu_gradient_fraction":
                v["prnu_gradient_fraction"] if "low_frequency" in parts else 0.0,
            "detector.full_well_e": v["full_well_e"],
            "detector.gain_e_per_dn": v["full_well_e"] * d.gain_e_per_dn / d.full_well_e,
            "detector.read_noise_e": v["read_noise_e"],
            "detector.sensor_seed": point.sensor_seed}


def point_scene(level_scene: Scene, point: Point, peak_irradiance: float) -> Scene:
    """A level's scene with the point's detector, exposed by the preset's rule.

    Notes
    -----
    The gain keeps the preset's ADC range on the well, g = FW g_0 / FW_0. The exposure
    puts SNR = 1 / sigma_delta (the paper's delta read as the preset reads it) in a pixel
    of ``peak_irradiance`` (the preset's on-axis peak) with this point's read noise and
    gain (:func:`detector.model.exposure_for_snr_ms`): every level is exposed alike, so a
    brighter Sun gives more signal, as in flight.
    """
    sc = replace(level_scene, detector_updates(level_scene, point), source="unknowns point")
    det = sc.detector
    if det.noise_model != "physical":
        return sc
    ms = exposure_for_snr_ms(det, sc.ccd, sc.sun.wavelength_nm, peak_irradiance,
                             1.0 / delta_sigma(det))
    return replace(sc, {"detector.exposure_time_ms": ms}, source="unknowns point")
