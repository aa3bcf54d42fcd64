"""Assembly tolerances as distributions: a Monte Carlo of instruments.

:mod:`validation.tolerances` gives sensitivities (centroid shift per unit of each
assembly error). Here each instrument draws its lens decentre and tilt, CCD tilt and
rotation and defocus, its lens's radius, glass melt and centre thickness (the focal
length follows from the radius and the melt) from the scene's 1-sigma ``[tolerances]``,
and (``sensor_draw``) its own CCD (PRNU / dark-signal map); the caller renders each
instrument's calibration and test sweeps, and :func:`score_instrument` calibrates and
scores it like the paper's experiment. :func:`variance_shares` splits the variance of the
max error among the tolerances. No Mitsuba and no I/O here: the runner is
:mod:`sunstrip.tolerance_job`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from centroid.registry import EstimatorSpec
from detector.model import conversion
from detector.noise import expose_frames
from scenes import optics
from scenes.load import replace
from scenes.schema import Scene
from validation.experiment import paper_experiment, reference_from_frames
from validation.sensors import derived_seed

#: The geometric tolerances, in the fixed order of each instrument's draws:
#: (name in ``[tolerances]``, the scene key the draw is added to). New ones go at the
#: end, so an instrument's earlier draws stay what they were. The radius's draw is not
#: added: it scales R, and sets ``lens.focal_length_mm`` with the melt's index
#: (:func:`drawn_focal_length_mm`).
GEOMETRIC = (
    ("lens_decentre_um", "misalignment.lens_decentre_um"),
    ("lens_tilt_deg", "misalignment.lens_tilt_deg"),
    ("ccd_tilt_deg", "misalignment.ccd_tilt_deg"),
    ("ccd_rotation_deg", "misalignment.ccd_rotation_deg"),
    ("defocus_um", "ccd.defocus_um"),
    ("lens_radius_fraction", "lens.focal_length_mm"),
    ("melt_index_offset", "lens.melt_index_offset"),
    ("center_thickness_mm", "lens.center_thickness_mm"),
)
#: The tolerance that scales the lens's radius (relative) instead of adding to a key.
RADIUS = "lens_radius_fraction"
GEOMETRIC_NAMES = tuple(name for name, _ in GEOMETRIC)
#: The share of the sensor draw (its fixed pattern and its temporal noise).
SENSOR = "sensor"
#: SeedSequence spawn keys: the geometric draws, the sensor seeds, the noise seeds
#: (distinct from :mod:`validation.sensors`' 7 and 8).
DRAW_KEY, SENSOR_KEY, NOISE_KEY = 9, 10, 11
#: The preset's reduction (``sunstrip.reproduce_job.PRESET_SPEC``).
DEFAULT_SPEC = EstimatorSpec(name="truncation_aware")


@dataclass(frozen=True)
class Instrument:
    """One drawn instrument.

    Attributes
    ----------
    index : j, the instrument's number; nothing about it depends on the others or on n
    updates : dotted scene keys (``misalignment.*``, ``ccd.defocus_um``,
        ``lens.melt_index_offset``, ``lens.center_thickness_mm``: nominal + sigma x z;
        ``lens.focal_length_mm``: :func:`drawn_focal_length_mm`; ``detector.sensor_seed``)
        and their values
    z : the standard-normal draws, one per entry of :data:`GEOMETRIC`, in its order
    noise_seeds : temporal-noise seeds of its calibration and test exposures
    """

    index: int
    updates: dict[str, float | int]
    z: tuple[float, ...]
    noise_seeds: tuple[int, int]

    def scene(self, base: Scene) -> Scene:
        """``base`` with this instrument's assembly errors and sensor."""
        return replace(base, self.updates, source=f"instrument {self.index}")

    @property
    def sensor_seed(self) -> int:
        return int(self.updates["detector.sensor_seed"])


def drawn_focal_length_mm(scene: Scene, radius_scale: float, melt_index_offset: float) -> float:
    """The focal length (mm) of ``scene``'s lens with its radius scaled and another melt.

    Notes
    -----
    The scene's lens has R = f (n - 1), n its glass's relative index at the design
    wavelength (its own melt's). An instrument's lens is cut to R' = R s (s = 1 +
    sigma_R z_R) in a melt of index n' (``melt_index_offset``), so
    f' = R' / (n' - 1) = f s (n - 1) / (n' - 1): exactly f when neither is drawn. Its
    scene then has R = f' (n' - 1) = R'. The focal length is never drawn on its own.
    """
    lens = scene.lens
    n = lens.design_index
    n_drawn = float(optics.glass_index(lens.glass, lens.design_wavelength_nm, lens.ext_index,
                                       melt_index_offset))
    return float(lens.focal_length_mm * radius_scale * ((n - 1.0) / (n_drawn - 1.0)))


def draw_instrument(scene: Scene, j: int) -> Instrument:
    """Instrument j of ``scene``'s tolerances (see :func:`draw_instruments`)."""
    tol = scene.tolerances
    rng = np.random.default_rng(np.random.SeedSequence(tol.seed, spawn_key=(DRAW_KEY, j)))
    z = rng.standard_normal(len(GEOMETRIC))
    inputs = scene.model_dump(exclude_computed_fields=True)
    updates: dict[str, float | int] = {}
    for (name, key), zk in zip(GEOMETRIC, z, strict=True):
        section, leaf = key.split(".")
        if name != RADIUS:
            updates[key] = float(inputs[section][leaf] + getattr(tol, name) * zk)
    z_radius = z[GEOMETRIC_NAMES.index(RADIUS)]
    updates["lens.focal_length_mm"] = drawn_focal_length_mm(
        scene, 1.0 + tol.lens_radius_fraction * z_radius, updates["lens.melt_index_offset"])
    base = scene.detector.sensor_seed
    updates["detector.sensor_seed"] = derived_seed(base, SENSOR_KEY, j) if tol.sensor_draw \
        else base
    noise = (derived_seed(tol.seed, NOISE_KEY, j, 1), derived_seed(tol.seed, NOISE_KEY, j, 2))
    return Instrument(j, updates, tuple(float(v) for v in z), noise)


def draw_instruments(scene: Scene, n: int) -> tuple[Instrument, ...]:
    """``n`` instruments drawn from ``scene.tolerances``.

    Notes
    -----
    Instrument j draws z = (z_1 .. z_K) ~ N(0, I) from
    ``default_rng(SeedSequence(tolerances.seed, spawn_key=(9, j)))`` in the order of
    :data:`GEOMETRIC` (K = 8; the first five are those of the five-tolerance draw
    before the lens's joined), and has x_k = x_k,nominal + sigma_k z_k, except the
    radius, R' = R (1 + sigma_R z_R), which with the melt's index sets the focal length
    (:func:`drawn_focal_length_mm`). Its sensor seed is
    ``derived_seed(detector.sensor_seed, 10, j)`` when ``sensor_draw`` (else the scene's),
    its noise seeds ``derived_seed(tolerances.seed, 11, j, 1 / 2)`` (calibration / test).
    Every stream is keyed by j alone: instrument j is the same whatever n.
    """
    return tuple(draw_instrument(scene, j) for j in range(n))


def partner_scene(scene: Scene, partner: Instrument) -> Scene:
    """An instrument's scene with ``partner``'s sensor (the pick-freeze re-scoring)."""
    return replace(scene, {"detector.sensor_seed": partner.sensor_seed},
                   source=f"sensor of instrument {partner.index}")


@dataclass(frozen=True)
class InstrumentScore:
    """The paper's figures for one instrument (arcsec)."""

    max_error_arcsec: float
    three_sigma_arcsec: float
    max_error_untruncated_arcsec: float


def score_instrument(cal_frames: np.ndarray, cal_angle_rad: np.ndarray,
                     test_frames: np.ndarray, test_angle_rad: np.ndarray, scene: Scene, *,
                     realizations: int, noise_seeds: tuple[int, int],
                     spec: EstimatorSpec = DEFAULT_SPEC) -> InstrumentScore:
    """Expose an instrument's noise-free sweeps, calibrate on one, score the other.

    Parameters
    ----------
    cal_frames, test_frames : (n, n_pixels) irradiance of the instrument's sweeps
    cal_angle_rad, test_angle_rad : their stage angles
    scene : the instrument's scene (its detector is the sensor exposed)
    realizations : noisy exposures of each sweep
    noise_seeds : (calibration, test) temporal-noise seeds
    spec : the reduction's estimator (default: the preset's ``truncation_aware``)

    Returns
    -------
    InstrumentScore
        The largest calibrated error over the whole field, 3 x the random sigma (over
        realizations, whole field) and the largest error over untruncated images.

    Notes
    -----
    The template estimators' reference is built from the instrument's own noise-free
    calibration frames (:func:`validation.experiment.reference_from_frames`): each
    instrument is calibrated as built, as a flight unit would be.
    """
    conv = conversion(scene.detector, scene.ccd, scene.sun.wavelength_nm)
    cal = expose_frames(cal_frames, conv, noise_seed=noise_seeds[0], realizations=realizations)
    test = expose_frames(test_frames, conv, noise_seed=noise_seeds[1],
                         realizations=realizations)
    exp = paper_experiment(*cal, cal_angle_rad, *test, test_angle_rad, scene, spec=spec,
                           reference=reference_from_frames(cal_frames))
    return InstrumentScore(exp.max_error(), 3 * exp.random_sigma(whole_field=True),
                           exp.max_error(whole_field=False))


def default_bins(n: int) -> int:
    """Quantile bins of the given-data estimator: round(sqrt(n) / 2), within 3 .. 25."""
    return int(np.clip(round(np.sqrt(n) / 2), 3, 25))


def given_data_share(x: np.ndarray, y: np.ndarray, bins: int) -> float:
    """First-order share of x in Var(y) from (x, y) samples alone (see :func:`variance_shares`).

    NaN when there are fewer than 2 samples a bin or y is constant.
    """
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    n = len(y)
    b = min(bins, n // 2)
    if b < 2 or not np.ptp(y) > 0:
        return float("nan")
    label = np.empty(n, np.int64)
    label[np.argsort(x, kind="stable")] = np.arange(n) * b // n
    count = np.bincount(label, minlength=b)
    mean_b = np.bincount(label, weights=y, minlength=b) / count
    ss_total = float(((y - y.mean()) ** 2).sum())
    ss_within = float(((y - mean_b[label]) ** 2).sum())
    ms_within = ss_within / (n - b)
    omega2 = (ss_total - ss_within - (b - 1) * ms_within) / (ss_total + ms_within)
    return max(0.0, float(omega2))


def pick_freeze_share(y: np.ndarray, y_prime: np.ndarray) -> float:
    """First-order share of what a pair (y_i, y'_i) shares, Janon et al.'s estimator.

    NaN for fewer than 3 pairs or no variance.
    """
    y, yp = np.asarray(y, np.float64), np.asarray(y_prime, np.float64)
    if len(y) < 3:
        return float("nan")
    m = ((y + yp) / 2).mean()
    var = ((y**2 + yp**2) / 2).mean() - m**2
    if not var > 0:
        return float("nan")
    return max(0.0, float(((y * yp).mean() - m**2) / var))


def variance_shares(z: np.ndarray, y: np.ndarray, y_partner: np.ndarray | None = None, *,
                    bins: int | None = None,
                    names: tuple[str, ...] = GEOMETRIC_NAMES) -> dict[str, float]:
    """Each tolerance's first-order (Sobol') share of Var(y), and the remainder.

    Parameters
    ----------
    z : (n, k) each instrument's standard-normal draws (columns named by ``names``)
    y : (n,) the figure, e.g. the max error of each instrument
    y_partner : (n,) instrument j's render scored with the sensor and noise seeds of
        instrument (j + 1) mod n (no render: a re-exposure), or None (no sensor share)
    bins : quantile bins B of the given-data estimator (default :func:`default_bins`)

    Returns
    -------
    dict
        ``names`` -> S_k, ``"sensor"`` -> S_sensor (with ``y_partner``), ``"remainder"``
        -> 1 - sum of the shares (interactions, and the estimators' own noise).

    Notes
    -----
    The first-order index of an input X is S_X = Var(E[Y | X]) / Var(Y).

    *Geometric tolerances (given data).* The n draws of z_k are cut into B equal-count
    quantile bins; with bin means ybar_b, counts n_b and grand mean ybar,
    SS_between = sum_b n_b (ybar_b - ybar)^2, SS_within = sum_i (y_i - ybar_b(i))^2,
    SS_total = SS_between + SS_within and MS_within = SS_within / (n - B). The
    bias-corrected between-bin share (the analysis of variance's omega^2),

        S_k ~ (SS_between - (B - 1) MS_within) / (SS_total + MS_within),

    clipped at 0, removes the between-bin variance that noise alone gives (B - 1 degrees
    of freedom). The bins resolve E[Y | z_k] only to their width: for a linear effect
    B quantile bins of a normal draw recover 0.79 of its share at B = 3, 0.90 at 5 and
    0.98 at 20, so the default B grows with n (and the estimate is biased low for small
    n, beside its noise of order 1 / sqrt(n)).

    *Sensor (pick-freeze).* Y_j = f(g_{j+1}, s_{j+1}) is instrument j + 1 and
    Y'_j = f(g_j, s_{j+1}) the render of instrument j re-exposed with the sensor and
    noise seeds of j + 1: the pair shares only s (geometry g independent), so
    Cov(Y, Y') = Var(E[Y | s]). With m = mean((Y + Y') / 2),

        S_sensor ~ (mean(Y Y') - m^2) / (mean((Y^2 + Y'^2) / 2) - m^2)

    (Janon, Klein, Lagnoux, Nodet & Prieur 2014), clipped at 0. The sensor here is its
    fixed pattern and the temporal-noise realisation of the experiment together. It costs
    no render: each instrument is scored twice.
    """
    z, y = np.asarray(z, np.float64), np.asarray(y, np.float64)
    b = default_bins(len(y)) if bins is None else bins
    shares = {name: given_data_share(z[:, k], y, b) for k, name in enumerate(names)}
    if y_partner is not None:
        shares[SENSOR] = pick_freeze_share(np.roll(y, -1), y_partner)
    shares["remainder"] = 1.0 - sum(shares.values())
    return shares


@dataclass(frozen=True)
class ToleranceMonteCarlo:
    """The experiment over drawn instruments, one row each (arcsec).

    Attributes
    ----------
    instruments : the draws
    estimator : the reduction's estimator
    max_error_arcsec, three_sigma_arcsec, max_error_untruncated_arcsec : (n,) per
        instrument (:class:`InstrumentScore`)
    partner_max_error_arcsec : (n,) instrument j's render with instrument (j + 1) mod n's
        sensor and noise seeds (the pick-freeze sample)
    z : (n, K) the standard-normal draws (columns: :data:`GEOMETRIC_NAMES`)
    shares : :func:`variance_shares` of the max error
    compute_s : the instruments' own render and score times (whenever computed; 0 when
        not recorded)
    """

    instruments: tuple[Instrument, ...]
    estimator: str
    max_error_arcsec: np.ndarray
    three_sigma_arcsec: np.ndarray
    max_error_untruncated_arcsec: np.ndarray
    partner_max_error_arcsec: np.ndarray
    z: np.ndarray
    shares: dict[str, float]
    compute_s: float = 0.0

    @property
    def dominant(self) -> str | None:
        """The tolerance (or ``"sensor"``) with the largest finite share; None if none."""
        finite = {k: v for k, v in self.shares.items() if k != "remainder" and np.isfinite(v)}
        return max(finite, key=finite.get) if finite else None

    def percentile(self, name: str, q: float) -> float:
        """The q-th percentile of a per-instrument array, e.g. ``("max_error_arcsec", 95)``."""
        return float(np.percentile(getattr(self, name), q))


def tolerance_monte_carlo(instruments: tuple[Instrument, ...],
                          scores: tuple[InstrumentScore, ...],
                          partner_scores: tuple[InstrumentScore, ...], *,
                          estimator: str = DEFAULT_SPEC.name,
                          bins: int | None = None) -> ToleranceMonteCarlo:
    """Assemble the result: ``scores[j]`` of instrument j, ``partner_scores[j]`` of its
    render with instrument (j + 1) mod n's sensor."""
    def column(rows, name):
        return np.array([getattr(r, name) for r in rows], np.float64)

    z = np.array([inst.z for inst in instruments], np.float64).reshape(len(instruments), -1)
    y = column(scores, "max_error_arcsec")
    partner = column(partner_scores, "max_error_arcsec")
    return ToleranceMonteCarlo(
        instruments, estimator, y, column(scores, "three_sigma_arcsec"),
        column(scores, "max_error_untruncated_arcsec"), partner, z,
        variance_shares(z, y, partner, bins=bins))
