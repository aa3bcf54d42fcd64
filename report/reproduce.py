"""The reproduce report: its figures, ``report.md``, ``report.html`` and the summary.

The numbers are :mod:`validation.summary`'s (``summary.json``); this module draws them
and writes them as text (:mod:`report.narrative`, :mod:`report.flight`,
:mod:`report.unknowns`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from report import budget_figures, figures, flight, unknowns
from report.document import Heading, Paragraph, Table, literal, to_html, to_markdown
from report.plots import coupling_figure, save_figure
from validation.summary import Results, build_summary


@dataclass(frozen=True)
class Document:
    """The report as written: its Markdown, its self-contained HTML page, the summary."""

    markdown: str
    html: str
    summary: dict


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
    """Save the figures in ``out`` and build the report (Markdown linking them, HTML
    embedding them) and the summary."""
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
        figs |= flight.figures(r.flight)
    figs |= unknowns.figures(m)
    for name, fig in figs.items():
        save_figure(fig, out / name)
    blocks = _blocks(r, m)
    title = f"sunstrip reproduce: {r.scene.name}"   # plain text: the page's <title>
    return Document(to_markdown(blocks), to_html(blocks, title, out), m)


def _blocks(r: Results, m: dict) -> list:
    from report.narrative import narrative, verdict

    t = m["table"]
    table = Table(("quantity", "paper", "simulated: the preset point",
                   "over the unknowns: median (5-95 %)", "holds over the unknowns",
                   "tolerance (paper)", "vs paper",
                   "analytic", "tolerance (analytic)", "vs analytic"),
                  tuple((row["quantity"], _fmt(row["paper"]), _fmt(row["simulated"]),
                         *unknowns.cells(row),
                         _fmt(row["paper_tolerance"]), _fmt(row["vs_paper"]),
                         _fmt(row["analytic"]), _fmt(row["analytic_tolerance"]),
                         _fmt(row["vs_analytic"])) for row in t),
                  caption="The paper's numbers as it states them, beside the simulation's. "
                          "'tolerance (paper)' is the interval the paper's statement allows "
                          "(half a unit of its last digit, or its own inequality); a figure "
                          "the paper derives from another (3 sigma from sigma, the "
                          "subdivision from the 2\" bound) takes that figure's interval "
                          "through the same derivation. 'fitted': inside the interval, but "
                          "an input of the row was chosen from the paper's own figure. "
                          "'analytic' is the formula evaluated with the simulated profile. "
                          "The preset is one point of what the paper leaves open; 'over the "
                          "unknowns' is the row over the points of that space (its section "
                          "below; the white-noise sigma there is A6 with each point's n and "
                          "A), and the fraction of them inside the paper's interval.")
    fitted = {row["fitted"]: [] for row in t if row["fitted"]}
    for row in t:
        if row["fitted"]:
            fitted[row["fitted"]].append(row["quantity"])
    why = Paragraph(" ".join(f"Marked fitted: {'; '.join(rows)}. Why: {reason}."
                             for reason, rows in fitted.items()))
    tm = r.timing
    return [Heading(f"sunstrip reproduce: {literal(r.scene.name)} ({r.plan_name} run; its numbers "
                    f"took {tm.compute_s:.0f} s to compute: {tm.renders} renders "
                    f"{tm.render_s:.0f} s, tolerance Monte Carlo {tm.monte_carlo_s:.0f} s, "
                    f"the unknowns' space {tm.unknowns_s:.0f} s, "
                    f"analysis {tm.analysis_s:.0f} s)", 1),
            Paragraph(verdict(m)),   # the report opens with its verdict
            table, *([why] if fitted else []), *narrative(r, m),
            *(flight.blocks(r.flight, m) if r.flight is not None else [])]
