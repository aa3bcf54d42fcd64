"""The reproduce report: ``summary.json``, the comparison table, the figures, the text.

Every simulated or analytic number in the report comes from the results passed in; the
only numbers typed here are the paper's own (:data:`PAPER_ROWS`), as the paper states
them, with the precision they are stated to.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from centroid.estimators import DEFAULT_THRESHOLD_FRACTION
from centroid.reduction import Reduction
from centroid.registry import EstimatorSpec
from detector.model import (
    FixedPattern,
    conversion,
    delta_sigma,
    electrons_per_irradiance,
    peak_snr,
    prnu_sigma,
    signal_dn,
)
from scenes.schema import Scene
from scenes.units import ARCSEC
from validation import budget_figures, figures, flight_report
from validation.budget import EDGE_MAX_ERROR_PX, profile_stats
from validation.cases import (
    Asymmetry,
    EstimatorPoint,
    FixedError,
    Invariance,
    MethodError,
    RandomErrorPoint,
)
from validation.experiment import Experiment, calibrate_sweep, score
from validation.plots import coupling_figure, save_figure
from validation.report import Heading, Table, to_html, to_markdown

EDGE_SPEC = EstimatorSpec(name="edge")
#: Half-width (deg) of the central field, clear of the kink where truncation begins.
CENTRAL_DEG = 0.8
INF = math.inf

#: The paper's figures as it states them, and the interval its statement allows: half a
#: unit of its last digit, or its own inequality. key: (as stated, low, high).
PAPER_ROWS = {
    "pixel_angle": ("58", 57.5, 58.5),
    "fov": ("2.4", 2.35, 2.45),
    "pixels": ("thirty-odd", 30, 39),
    "area": ("1/2", 0.45, 0.55),
    "edge": ("58 (+-0.5 px ideal)", 0.5 * 57.75, 57.75 + 0.5),
    "delta": ("1.9", 1.85, 1.95),
    "sigma": ("0.4", 0.35, 0.45),
    "three_sigma": ("1.2", 1.15, 1.25),
    "max_error": ("< 2", -INF, 2.0),
    "subdivision": ("30", 29.5, INF),
}


@dataclass(frozen=True)
class Timing:
    """What the report's numbers cost.

    Attributes
    ----------
    render_s : the renders' own wall times (from their manifests, cached or not)
    renders, cached : how many renders the plan has, how many were read from the cache
    this_run_render_s : what rendering (or reading) took in this run
    analysis_s : exposing, reducing, the cases and the report in this run (the tolerance
        Monte Carlo apart)
    monte_carlo_s : the tolerance Monte Carlo's instruments, their own render and score
        times (whenever they were computed)
    """

    render_s: float
    renders: int
    cached: int
    this_run_render_s: float
    analysis_s: float
    monte_carlo_s: float = 0.0

    @property
    def compute_s(self) -> float:
        """The compute time of the report's numbers: its renders, the tolerance Monte
        Carlo's instruments and this analysis."""
        return self.render_s + self.monte_carlo_s + self.analysis_s


@dataclass(frozen=True)
class Results:
    """Everything the report shows."""

    scene: Scene
    plan_name: str
    random: tuple[RandomErrorPoint, ...]
    random_deltas: tuple[RandomErrorPoint, ...]
    efficiency: tuple[EstimatorPoint, ...]
    method: MethodError
    fixed: FixedError
    invariance: Invariance
    asymmetry: Asymmetry
    experiments: dict[str, Experiment]
    preset_estimator: str
    best_estimator: str
    edge: Experiment
    fine: tuple[np.ndarray, np.ndarray]
    readings: tuple
    monte_carlo: tuple
    tolerances: tuple
    solar: tuple
    spectral: object
    ghost: object
    sunspot_rendered: np.ndarray
    coupling: object
    fixed_profile: np.ndarray
    threshold_dn: float
    timing: Timing
    flight: object = None   # sunstrip.reproduce_flight.FlightResults (lab to flight)

    @property
    def experiment(self) -> Experiment:
        """The preset reduction's experiment (the headline)."""
        return self.experiments[self.preset_estimator]


@dataclass(frozen=True)
class Document:
    markdown: str
    html: str
    summary: dict


def fine_output(reduction: Reduction, cal_dn, cal_angle_rad, fine_dn, fine_angle_rad,
                scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Fig. 5's data: truth (arcsec, (n,)) and calibrated output (arcsec, (n, K)), through
    the experiment's reduction and calibration."""
    cal = calibrate_sweep(reduction, *cal_dn, cal_angle_rad, scene.ccd.n_pixels)
    exp = score(cal, *fine_dn, fine_angle_rad, scene)
    truth = np.asarray(fine_angle_rad) / ARCSEC
    return truth, truth[:, None] + exp.calibrated_arcsec


def _mean(points, model, attr="sigma_px"):
    sel = [getattr(p, attr) for p in points if p.model == model]
    return float(np.mean(sel)) if sel else float("nan")


def _mean_of(points, name, attr):
    return float(np.mean([getattr(p, attr) for p in points if p.name == name]))


def _profile(r: Results, uniform: bool):
    """n and A of the fixed angle's noise-free DN at the experiment's threshold."""
    s = r.scene
    pattern = FixedPattern(np.ones(s.ccd.n_pixels), np.zeros(s.ccd.n_pixels)) if uniform \
        else None
    conv = conversion(s.detector, s.ccd, s.sun.wavelength_nm, pattern=pattern)
    dn0 = signal_dn(r.fixed_profile[None], conv)[0].astype(np.float64)
    return profile_stats(dn0, r.threshold_dn)


def _monte_carlo(mc) -> dict:
    return {"estimator": mc.estimator, "sensors": len(mc.sensor_seeds),
            "max_error_p50_arcsec": mc.percentile("max_error_arcsec", 50),
            "max_error_p95_arcsec": mc.percentile("max_error_arcsec", 95),
            "max_error_untruncated_p50_arcsec":
                mc.percentile("max_error_untruncated_arcsec", 50),
            "three_sigma_p50_arcsec": mc.percentile("three_sigma_arcsec", 50),
            "three_sigma_p95_arcsec": mc.percentile("three_sigma_arcsec", 95)}


def _experiment_figures(exp: Experiment) -> dict:
    return {"calibrated_max_error_arcsec": exp.max_error(),
            "calibrated_max_error_untruncated_arcsec": exp.max_error(whole_field=False),
            "calibrated_max_error_central_arcsec": exp.max_error_within(CENTRAL_DEG),
            "calibrated_3sigma_arcsec": 3 * exp.random_sigma(whole_field=True),
            "calibrated_3sigma_untruncated_arcsec": 3 * exp.random_sigma(whole_field=False),
            "calibrated_3sigma_total_arcsec": exp.three_sigma()}


def build_summary(r: Results) -> dict:
    """The numbers of ``summary.json`` (arcsec unless named otherwise) and the table."""
    s = r.scene
    px = s.pixel_angle_arcsec
    fov = 2 * s.half_field_deg
    flat, with_prnu = _profile(r, True), _profile(r, False)
    white = [p for p in r.random if p.model == "paper" and p.delta > 0.005]
    sigma_px = float(np.mean([p.sigma_px for p in white]))
    a6_px = float(np.mean([p.a6_px for p in white]))
    k_s = r.method.thresholds.index(DEFAULT_THRESHOLD_FRACTION)
    exp = r.experiment
    lo, hi = exp.field_deg(True)
    # the first edge sticks at pixel 0 once the image is truncated: its untruncated field
    edge_err = r.edge.calibrated_arcsec[np.isfinite(r.edge.calibrated_arcsec)
                                        & ~r.edge.truncated]
    best = r.experiments[r.best_estimator]
    by_label = {res.label: res for res in r.readings}
    noise_free = next(res for label, res in by_label.items() if label.startswith("no temporal"))
    peak_e = electrons_per_irradiance(s.detector, s.ccd, s.sun.wavelength_nm) \
        * float(r.fixed_profile.max())
    summary = {
        "pixel_angle_arcsec": px, "fov_deg": fov, "n_positions": int(s.sweep.count),
        "pixels_covered": flat.n, "normalized_area": flat.area,
        "pixels_covered_prnu": with_prnu.n, "normalized_area_prnu": with_prnu.area,
        "threshold_dn": r.threshold_dn,
        "edge_max_error_arcsec": float(np.abs(edge_err).max()),
        "edge_peak_to_peak_arcsec": float(np.ptp(edge_err)),
        "centroid_sigma_arcsec": sigma_px * px, "a6_sigma_arcsec": a6_px * px,
        "exact_sigma_arcsec": float(np.mean([p.exact_px for p in white])) * px,
        "predicted_delta_arcsec": float(np.mean([p.eq4_px for p in white])) * px,
        "crlb_sigma_arcsec": float(np.mean([p.crlb_px for p in white])) * px,
        "efficiency": float(np.mean([p.efficiency for p in white])),
        "physical_sigma_arcsec": _mean(r.random, "physical") * px,
        "physical_predicted_sigma_arcsec": _mean(r.random, "physical", "exact_px") * px,
        "physical_crlb_arcsec": _mean(r.random, "physical", "crlb_px") * px,
        "s_curve_pp_arcsec": float(r.method.peak_to_peak_px[k_s] * px),
        "uncalibrated_max_error_arcsec": exp.max_error(calibrated=False),
        "field_half_deg": round(max(abs(lo), abs(hi)), 3),
        "estimator": r.preset_estimator,
        **_experiment_figures(exp),
        "central_field_deg": CENTRAL_DEG,
        "noise_free_max_error_arcsec": noise_free.experiments[0].max_error(),
        "subdivision": px / (3 * exp.random_sigma(whole_field=True)),
        "paper_algorithm": {"estimator": "centroid",
                            **_experiment_figures(r.experiments["centroid"])},
        "sensor_monte_carlo": _monte_carlo(r.monte_carlo[0]),
        "best_estimator": {
            "name": r.best_estimator,
            "sigma_arcsec": _mean_of(r.efficiency, r.best_estimator, "sigma_px") * px,
            "crlb_arcsec": _mean_of(r.efficiency, r.best_estimator, "crlb_px") * px,
            "efficiency": _mean_of(r.efficiency, r.best_estimator, "efficiency"),
            **_experiment_figures(best),
            "noise_free_max_error_arcsec": noise_free.experiments[1].max_error(),
            "sensor_monte_carlo": _monte_carlo(r.monte_carlo[1])},
        "readings": {"delta": s.detector.paper_delta_reading,
                     "delta_sigma": delta_sigma(s.detector),
                     "prnu": s.detector.prnu_reading,
                     "prnu_sigma": prnu_sigma(s.detector, s.ccd.n_pixels),
                     "full_well_e": s.detector.full_well_e,
                     "read_noise_e": s.detector.read_noise_e,
                     "exposure_time_ms": s.detector.exposure_time_ms,
                     "peak_signal_e": peak_e, "peak_snr": peak_snr(s.detector, peak_e)},
        "plan": r.plan_name, "wall_time_s": round(r.timing.compute_s, 2),
        "timing": {"renders": r.timing.renders, "cached": r.timing.cached,
                   "render_s": round(r.timing.render_s, 2),
                   "this_run_render_s": round(r.timing.this_run_render_s, 2),
                   "monte_carlo_s": round(r.timing.monte_carlo_s, 2),
                   "analysis_s": round(r.timing.analysis_s, 2)},
    }
    if r.flight is not None:
        summary |= flight_report.summary(r.flight)
    summary["table"] = _table(summary, px, r)
    return summary


def _row(quantity, paper_key, simulated, analytic=None, analytic_tolerance=None,
         analytic_ok=None):
    """A table row: against the paper (its statement's interval) and the analytic value."""
    row = {"quantity": quantity, "paper": None, "simulated": simulated,
           "paper_tolerance": None, "vs_paper": None, "analytic": analytic,
           "analytic_tolerance": analytic_tolerance,
           "vs_analytic": None if analytic_ok is None else bool(analytic_ok)}
    if paper_key:
        stated, lo, hi = PAPER_ROWS[paper_key]
        row["paper"] = stated
        row["paper_tolerance"] = (f"< {hi:g}" if lo == -INF else f">= {lo:g}" if hi == INF
                                  else f"{lo:.4g}-{hi:.4g}")
        row["vs_paper"] = bool(lo <= simulated <= hi)
    return row


def _rel(a: float, b: float, tol: float = 0.1) -> bool:
    return abs(a / b - 1) <= tol


def _table(m: dict, px: float, r: Results) -> list[dict]:
    th = f"{DEFAULT_THRESHOLD_FRACTION * 100:g} % of the median peak"
    return [
        _row("pixel angle (arcsec)", "pixel_angle", px, px, "exact", True),
        _row("field of view (deg)", "fov", m["fov_deg"]),
        _row(f"pixels covered n (uniform pixels, threshold {th})", "pixels",
             m["pixels_covered"]),
        _row("normalised area A (uniform pixels)", "area", m["normalized_area"]),
        _row("edge method: max error after calibration (arcsec)", "edge",
             m["edge_max_error_arcsec"], EDGE_MAX_ERROR_PX * px, ">= ideal",
             m["edge_max_error_arcsec"] >= EDGE_MAX_ERROR_PX * px),
        _row("random sigma, white noise delta = 1/100 as 1 sigma (arcsec; A6)", "delta",
             m["centroid_sigma_arcsec"], m["a6_sigma_arcsec"], "10 %",
             _rel(m["centroid_sigma_arcsec"], m["a6_sigma_arcsec"])),
        _row("random sigma, preset noise (arcsec; first-order propagation)", "sigma",
             m["physical_sigma_arcsec"], m["physical_predicted_sigma_arcsec"], "10 %",
             _rel(m["physical_sigma_arcsec"], m["physical_predicted_sigma_arcsec"])),
        _row("Cramer-Rao bound, preset noise (arcsec)", None, m["physical_crlb_arcsec"],
             m["physical_sigma_arcsec"], "<= sigma",
             m["physical_crlb_arcsec"] <= m["physical_sigma_arcsec"]),
        _row("3 sigma (random) after calibration, whole field (arcsec)", "three_sigma",
             m["calibrated_3sigma_arcsec"]),
        _row("3 sigma (random) after calibration, whole images (arcsec)", "three_sigma",
             m["calibrated_3sigma_untruncated_arcsec"],
             3 * m["physical_predicted_sigma_arcsec"], "10 %",
             _rel(m["calibrated_3sigma_untruncated_arcsec"],
                  3 * m["physical_predicted_sigma_arcsec"])),
        _row(f"max error after calibration, whole field +-{m['field_half_deg']:g} deg "
             "(arcsec)", "max_error", m["calibrated_max_error_arcsec"]),
        _row("max error after calibration, whole images (arcsec)", "max_error",
             m["calibrated_max_error_untruncated_arcsec"]),
        _row(f"max error after calibration, within +-{CENTRAL_DEG} deg (arcsec)",
             "max_error", m["calibrated_max_error_central_arcsec"]),
        _row("max error without temporal noise, whole field (arcsec: S-curve, PRNU)",
             "max_error", m["noise_free_max_error_arcsec"]),
        _row("max error after calibration, whole field, the paper's centroid alone (arcsec)",
             "max_error", m["paper_algorithm"]["calibrated_max_error_arcsec"]),
        _row("subdivision (pixel / random 3 sigma, whole field)", "subdivision",
             m["subdivision"]),
    ]


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "**no**"
    if isinstance(v, int | np.integer):
        return str(v)
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def write_report(r: Results, out: Path) -> Document:
    """Save the figures in ``out`` and build the report (markdown, HTML) and summary."""
    m = build_summary(r)
    px = m["pixel_angle_arcsec"]
    figs = {
        "fig4_output_5arcmin.png": figures.fig4_output_vs_angle(r.experiment),
        "fig5_output_60arcsec.png": figures.fig5_fine_output(*r.fine),
        "error_vs_angle.png": figures.error_vs_angle(r.experiment),
        "error_by_estimator.png": figures.error_vs_angle_estimators(r.experiments),
        "sensor_monte_carlo.png": figures.monte_carlo_histogram(r.monte_carlo),
        "s_curve.png": budget_figures.s_curve(r.method, px),
        "sigma_vs_delta.png": budget_figures.sigma_vs_delta(r.random_deltas + r.random, px),
        "efficiency.png": budget_figures.efficiency(r.random + r.random_deltas),
        "fixed_error.png": budget_figures.fixed_error_figure(r.fixed),
        "invariance.png": budget_figures.invariance_figure(r.invariance, px),
        "asymmetry.png": budget_figures.asymmetry_figure(r.asymmetry, px),
        "coupling.png": coupling_figure(r.coupling, title="cross-axis coupling"),
    }
    if r.flight is not None:
        figs |= flight_report.figures(r.flight)
    for name, fig in figs.items():
        save_figure(fig, out / name)
    blocks = _blocks(r, m)
    title = f"sunstrip reproduce: {r.scene.name}"
    return Document(to_markdown(blocks), to_html(blocks, title), m)


def _blocks(r: Results, m: dict) -> list:
    from validation.narrative import narrative

    t = m["table"]
    table = Table(("quantity", "paper", "simulated", "tolerance (paper)", "vs paper",
                   "analytic", "tolerance (analytic)", "vs analytic"),
                  tuple((row["quantity"], _fmt(row["paper"]), _fmt(row["simulated"]),
                         _fmt(row["paper_tolerance"]), _fmt(row["vs_paper"]),
                         _fmt(row["analytic"]), _fmt(row["analytic_tolerance"]),
                         _fmt(row["vs_analytic"])) for row in t),
                  caption="The paper's numbers as it states them, beside the simulation's. "
                          "'tolerance (paper)' is the interval the paper's statement allows "
                          "(half a unit of its last digit, or its own inequality); "
                          "'analytic' is the formula evaluated with the simulated profile.")
    tm = r.timing
    return [Heading(f"sunstrip reproduce: {r.scene.name} ({r.plan_name} run; its numbers "
                    f"took {tm.compute_s:.0f} s to compute: {tm.renders} renders "
                    f"{tm.render_s:.0f} s, tolerance Monte Carlo {tm.monte_carlo_s:.0f} s, "
                    f"analysis {tm.analysis_s:.0f} s)", 1),
            table, *narrative(r, m),
            *(flight_report.blocks(r.flight, m) if r.flight is not None else [])]
