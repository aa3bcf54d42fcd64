"""The reproduce report: ``summary.json``, the comparison table, the figures, the text.

Every simulated or analytic number in the report comes from the results passed in; the
only numbers typed here are the paper's own (:data:`PAPER`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from centroid.calibration import ARCMIN, fit_calibration
from centroid.estimators import NO_SUN, SATURATED
from centroid.registry import EstimatorSpec, estimate
from detector.model import conversion, signal_dn
from scenes.schema import Scene
from validation import budget_figures, figures
from validation.budget import EDGE_MAX_ERROR_PX, eq4_sigma_px, profile_stats
from validation.cases import Asymmetry, FixedError, Invariance, MethodError, RandomErrorPoint
from validation.experiment import Experiment
from validation.plots import coupling_figure, save_figure
from validation.report import Heading, Table, to_html, to_markdown

ARCSEC = ARCMIN / 60
EDGE_SPEC = EstimatorSpec(name="edge")
PRESET_THRESHOLD = 0.1
#: Half-width (deg) of the central field, clear of the kink where truncation begins.
CENTRAL_DEG = 0.8

#: The paper's numbers (paper-notes.md), and only those.
PAPER = {"pixel_angle_arcsec": 58.0, "fov_deg": 2.4, "pixels_covered": 30,
         "normalized_area": 0.5, "edge_error_arcsec": 58.0, "predicted_delta_arcsec": 1.9,
         "sigma_arcsec": 0.4, "three_sigma_arcsec": 1.2, "calibrated_max_arcsec": 2.0,
         "subdivision": 30, "delta": 0.01}


@dataclass(frozen=True)
class Results:
    """Everything the report shows."""

    scene: Scene
    plan_name: str
    random: tuple[RandomErrorPoint, ...]
    random_deltas: tuple[RandomErrorPoint, ...]
    method: MethodError
    fixed: FixedError
    invariance: Invariance
    asymmetry: Asymmetry
    experiment: Experiment
    edge: Experiment
    fine: tuple[np.ndarray, np.ndarray]
    variants: tuple[tuple[str, Experiment], ...]
    tolerances: tuple
    solar: object
    spectral: object
    ghost: object
    sunspot_rendered: np.ndarray
    coupling: object
    fixed_profile: np.ndarray
    wall_s: float


@dataclass(frozen=True)
class Document:
    markdown: str
    html: str
    summary: dict


def fine_output(cal_dn, cal_flags, cal_angle_rad, fine_dn, fine_flags, fine_angle_rad,
                spec: EstimatorSpec | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Fig. 5's data: truth (arcsec, (n,)) and calibrated output (arcsec, (n, K))."""
    spec = spec or EstimatorSpec()

    def pos(dn, flags):
        est = estimate(spec, np.asarray(dn, np.float64), saturated=flags)
        return np.where((est.flag & (NO_SUN | SATURATED)) > 0, np.nan, est.position_px)

    p = pos(cal_dn, cal_flags)
    with np.errstate(invalid="ignore"):
        cal = fit_calibration(np.nanmean(p, axis=1), cal_angle_rad)
    return np.asarray(fine_angle_rad) / ARCSEC, cal(pos(fine_dn, fine_flags)) / ARCSEC


def _mean(points, model, delta=None, attr="sigma_px"):
    sel = [getattr(p, attr) for p in points if p.model == model
           and (delta is None or math.isclose(p.delta, delta, rel_tol=0.2))]
    return float(np.mean(sel)) if sel else float("nan")


def build_summary(r: Results) -> dict:
    """The numbers of ``summary.json`` (arcsec unless named otherwise) and the table."""
    s = r.scene
    px = s.pixel_angle_arcsec
    fov = math.degrees(2 * math.atan(s.ccd.n_pixels * s.ccd.pitch_um * 1e-3 / 2
                                     / s.lens.focal_length_mm))
    conv = conversion(s.detector, s.ccd, s.sun.wavelength_nm)
    dn0 = signal_dn(r.fixed_profile[None], conv)[0].astype(np.float64)
    stats = profile_stats(dn0, PRESET_THRESHOLD * dn0.max())
    at_1pct = [p for p in r.random if p.model == "paper" and p.delta > 0.005]
    sigma_px = float(np.mean([p.sigma_px for p in at_1pct]))
    a6_px = float(np.mean([p.a6_px for p in at_1pct]))
    crlb_px = float(np.mean([p.crlb_px for p in at_1pct]))
    exact_px = float(np.mean([p.exact_px for p in at_1pct]))
    eq4_px = eq4_sigma_px(stats.n, stats.area, PAPER["delta"])
    k_s = r.method.thresholds.index(PRESET_THRESHOLD)
    exp = r.experiment
    three = 3 * exp.random_sigma(whole_field=True)
    # the first edge sticks at pixel 0 once the image is truncated: its untruncated field
    edge_err = r.edge.calibrated_arcsec[np.isfinite(r.edge.calibrated_arcsec)
                                        & ~r.edge.truncated]
    phys_sigma = _mean(r.random, "physical")
    phys_a6 = _mean(r.random, "physical", attr="exact_px")
    summary = {
        "pixel_angle_arcsec": px, "fov_deg": fov, "n_positions": int(s.sweep.count),
        "pixels_covered": stats.n, "normalized_area": stats.area,
        "edge_max_error_arcsec": float(np.abs(edge_err).max()),
        "edge_peak_to_peak_arcsec": float(np.ptp(edge_err)),
        "centroid_sigma_arcsec": sigma_px * px,
        "a6_sigma_arcsec": a6_px * px,
        "exact_sigma_arcsec": exact_px * px,
        "predicted_delta_arcsec": eq4_px * px,
        "crlb_sigma_arcsec": crlb_px * px,
        "efficiency": (crlb_px / sigma_px) ** 2,
        "s_curve_pp_arcsec": float(r.method.peak_to_peak_px[k_s] * px),
        "uncalibrated_max_error_arcsec": exp.max_error(calibrated=False),
        "calibrated_max_error_arcsec": exp.max_error(),
        "calibrated_max_error_untruncated_arcsec": exp.max_error(whole_field=False),
        "calibrated_max_error_central_arcsec": exp.max_error_within(CENTRAL_DEG),
        "central_field_deg": CENTRAL_DEG,
        "calibrated_3sigma_arcsec": three,
        "calibrated_3sigma_untruncated_arcsec": 3 * exp.random_sigma(whole_field=False),
        "calibrated_3sigma_total_arcsec": exp.three_sigma(),
        "calibrated_3sigma_total_untruncated_arcsec": exp.three_sigma(whole_field=False),
        "physical_sigma_arcsec": phys_sigma * px,
        "physical_predicted_sigma_arcsec": phys_a6 * px,
        "subdivision": px / three,
        "plan": r.plan_name, "wall_time_s": round(r.wall_s, 2),
    }
    summary["table"] = _table(summary, px)
    return summary


def _row(quantity, paper, simulated, analytic, tolerance, ok):
    return {"quantity": quantity, "paper": paper, "simulated": simulated,
            "analytic": analytic, "tolerance": tolerance, "pass": bool(ok)}


def _table(m: dict, px: float) -> list[dict]:
    p = PAPER
    delta_as_max = m["a6_sigma_arcsec"] / 3
    return [
        _row("pixel angle (arcsec)", p["pixel_angle_arcsec"], px, px, 0.5,
             abs(px - p["pixel_angle_arcsec"]) <= 0.5),
        _row("field of view (deg)", p["fov_deg"], m["fov_deg"], m["fov_deg"], 0.05,
             abs(m["fov_deg"] - p["fov_deg"]) <= 0.05),
        _row("pixels covered n (10 % threshold)", p["pixels_covered"], m["pixels_covered"],
             None, 5, abs(m["pixels_covered"] - p["pixels_covered"]) <= 5),
        _row("normalised area A", p["normalized_area"], m["normalized_area"], None, 0.15,
             abs(m["normalized_area"] - p["normalized_area"]) <= 0.15),
        _row("edge method: max error after calibration (arcsec)", p["edge_error_arcsec"],
             m["edge_max_error_arcsec"], EDGE_MAX_ERROR_PX * px, "0.4-0.75 px",
             0.4 * px <= m["edge_max_error_arcsec"] <= 0.75 * px),
        _row("eq. 4 Delta at delta = 1/100 (arcsec)", p["predicted_delta_arcsec"],
             m["centroid_sigma_arcsec"], m["predicted_delta_arcsec"], "10 %",
             abs(m["centroid_sigma_arcsec"] / m["predicted_delta_arcsec"] - 1) <= 0.1),
        _row("random sigma, delta = 1/100 read as 1 sigma (arcsec)", p["sigma_arcsec"],
             m["centroid_sigma_arcsec"], m["a6_sigma_arcsec"], "10 % of A6",
             abs(m["centroid_sigma_arcsec"] / m["a6_sigma_arcsec"] - 1) <= 0.1),
        _row("random sigma, delta read as a 3-sigma maximum (arcsec)", p["sigma_arcsec"],
             m["centroid_sigma_arcsec"] / 3, delta_as_max, "10 % of A6",
             abs(m["centroid_sigma_arcsec"] / 3 / delta_as_max - 1) <= 0.1),
        _row("Cramer-Rao bound at delta = 1/100 (arcsec)", None, m["crlb_sigma_arcsec"],
             None, "<= sigma", m["crlb_sigma_arcsec"] <= m["centroid_sigma_arcsec"]),
        _row("3 sigma (random) after calibration, preset noise (arcsec)",
             p["three_sigma_arcsec"],
             m["calibrated_3sigma_arcsec"], 3 * m["physical_predicted_sigma_arcsec"], "< 2",
             m["calibrated_3sigma_arcsec"] < 2.0),
        _row("max error after calibration (arcsec)", p["calibrated_max_arcsec"],
             m["calibrated_max_error_arcsec"], None, "< 2",
             m["calibrated_max_error_arcsec"] < 2.0),
        _row("3 sigma (random) after calibration, untruncated image (arcsec)",
             p["three_sigma_arcsec"],
             m["calibrated_3sigma_untruncated_arcsec"], 3 * m["physical_predicted_sigma_arcsec"],
             "< 2", m["calibrated_3sigma_untruncated_arcsec"] < 2.0),
        _row("max error after calibration, untruncated image (arcsec)",
             p["calibrated_max_arcsec"], m["calibrated_max_error_untruncated_arcsec"], None,
             "< 2", m["calibrated_max_error_untruncated_arcsec"] < 2.0),
        _row(f"max error after calibration, within +-{CENTRAL_DEG} deg (arcsec)",
             p["calibrated_max_arcsec"], m["calibrated_max_error_central_arcsec"], None, "< 2",
             m["calibrated_max_error_central_arcsec"] < 2.0),
        _row("subdivision (pixel / 3 sigma)", p["subdivision"], m["subdivision"],
             px / (3 * m["physical_predicted_sigma_arcsec"]), ">= 29",
             m["subdivision"] >= 29),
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
        "s_curve.png": budget_figures.s_curve(r.method, px),
        "sigma_vs_delta.png": budget_figures.sigma_vs_delta(r.random_deltas + r.random, px),
        "efficiency.png": budget_figures.efficiency(r.random + r.random_deltas),
        "fixed_error.png": budget_figures.fixed_error_figure(r.fixed),
        "invariance.png": budget_figures.invariance_figure(r.invariance, px),
        "asymmetry.png": budget_figures.asymmetry_figure(r.asymmetry, px),
        "coupling.png": coupling_figure(r.coupling, title="cross-axis coupling"),
    }
    for name, fig in figs.items():
        save_figure(fig, out / name)
    blocks = _blocks(r, m)
    title = f"sunstrip reproduce: {r.scene.name}"
    return Document(to_markdown(blocks), to_html(blocks, title), m)


def _blocks(r: Results, m: dict) -> list:
    from validation.narrative import narrative

    t = m["table"]
    table = Table(("quantity", "paper", "simulated", "analytic", "tolerance", "pass"),
                  tuple((row["quantity"], _fmt(row["paper"]), _fmt(row["simulated"]),
                         _fmt(row["analytic"]), _fmt(row["tolerance"]), _fmt(row["pass"]))
                        for row in t),
                  caption="The paper's numbers beside the simulation's. 'analytic' is the "
                          "formula evaluated with the simulated profile.")
    return [Heading(f"sunstrip reproduce: {r.scene.name} ({r.plan_name} run, "
                    f"{m['wall_time_s']:.0f} s)", 1), table, *narrative(r, m)]
