"""The trade study's report: each figure against each varied parameter, the Pareto front
of calibrated error against field of view, and the analytic-against-render comparison.

Rows are plain dicts (one per point and fidelity, as in ``results.csv``); figures are
built with :class:`matplotlib.figure.Figure` and saved with :func:`report.plots.save_figure`.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from report.document import Heading, Image, Paragraph, Table, literal, to_html, to_markdown
from report.plots import save_figure
from validation.summary import PAPER_ROWS
from validation.trade import pareto_front

#: The figures plotted against each varied parameter: (key, label).
PLOTTED = (
    ("centroid_sigma_arcsec", "random sigma, white noise (paper_delta) [\"]"),
    ("crlb_sigma_arcsec", "Cramer-Rao bound, white noise [\"]"),
    ("efficiency", "efficiency (CRLB / sigma)^2, white noise"),
    ("budget_sigma_arcsec", "budget sigma (physical: exact; paper: A6) [\"]"),
    ("calibrated_3sigma_arcsec", "3 sigma after calibration [\"]"),
    ("calibrated_max_error_arcsec", "calibrated max error, whole field [\"]"),
    ("calibrated_max_error_central_arcsec", "calibrated max error, central field [\"]"),
    ("s_curve_pp_arcsec", "S-curve peak to peak [\"]"),
    ("subdivision", "subdivision (pixel / 3 sigma)"),
    ("fov_deg", "field of view [deg]"),
)
COMPARED = ("pixels_covered", "centroid_sigma_arcsec", "crlb_sigma_arcsec",
            "s_curve_pp_arcsec", "calibrated_max_error_arcsec",
            "calibrated_max_error_central_arcsec", "subdivision")
#: The results table's columns that are under the white-noise model whatever the point's
#: detector.noise_model (validation.trade's fixed angles), and the physical noise's own.
WHITE = ("centroid_sigma_arcsec", "crlb_sigma_arcsec")
PHYSICAL = ("physical_sigma_arcsec",)
#: Relative difference under which analytic and render are said to agree.
AGREE = 0.10
STYLE = {"analytic": "--", "render": "-"}


def _num(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _is_numeric(values) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)


def _fmt(v) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def parameter_figure(rows: list[dict], key: str, keys: tuple[str, ...]) -> Figure:
    """Every plotted figure against ``key``: one curve per value of the other parameters."""
    grid = [r for r in rows if r["role"] != "base design"]
    values = sorted({r[key] for r in grid}, key=lambda v: (str(type(v)), v))
    numeric = _is_numeric(values)
    pos = {v: (float(v) if numeric else i) for i, v in enumerate(values)}
    others = [k for k in keys if k != key]
    series: dict[tuple, list[dict]] = defaultdict(list)
    for r in grid:
        series[(r["fidelity"], *(r[k] for k in others))].append(r)
    fig = Figure(figsize=(15.0, 6.4), layout="constrained")
    axes = fig.subplots(2, 5).ravel()
    for ax, (fig_key, label) in zip(axes, PLOTTED, strict=True):
        for (fid, *rest), members in sorted(series.items(), key=lambda kv: str(kv[0])):
            members = sorted(members, key=lambda r: pos[r[key]])
            name = ", ".join(f"{k.split('.')[-1]}={_fmt(v)}" for k, v in
                             zip(others, rest, strict=True))
            ax.plot([pos[r[key]] for r in members], [_num(r[fig_key]) for r in members],
                    STYLE.get(fid, "-"), marker="o", markersize=3,
                    label=f"{fid}{': ' + name if name else ''}")
        _mark_undefined(ax, [pos[r[key]] for r in grid], [_num(r[fig_key]) for r in grid])
        ys = np.array([_num(r[fig_key]) for r in grid])
        ys = ys[np.isfinite(ys)]
        if ys.size and ys.min() > 0 and ys.max() > 100 * ys.min():
            ax.set_yscale("log")
        ax.set_title(label, fontsize="small")
        ax.set_xlabel(key, fontsize="small")
        if not numeric:
            ax.set_xticks(range(len(values)), [str(v) for v in values], fontsize="x-small",
                          rotation=30)
    handles, labels = axes[0].get_legend_handles_labels()
    if len(labels) <= 16:
        fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 4),
                   fontsize="x-small")
    fig.suptitle(f"figures against {key}")
    return fig


def _mark_undefined(ax, x, y) -> None:
    """Points whose figure is NaN or infinite, as crosses along the axes' foot."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    bad = ~np.isfinite(y) & np.isfinite(x)
    if bad.any():
        ax.plot(x[bad], np.full(bad.sum(), 0.03), "x", color="C3", markersize=7,
                transform=ax.get_xaxis_transform(), clip_on=False,
                label="undefined or infinite (see the notes)")


#: The noise of an error figure, where the point records one (the front allows for it).
SPREADS = {"calibrated_max_error_arcsec": "calibrated_max_error_spread_arcsec"}


def pareto_figure(rows: list[dict], error_key: str = "calibrated_max_error_arcsec",
                  base_label: str = "the base scene") -> Figure:
    """Calibrated error against field of view, the Pareto front, the base design marked
    (``base_label``: what it is, see :func:`base_label`)."""
    fig = Figure(figsize=(7.5, 5.4), layout="constrained")
    ax = fig.subplots()
    for fid in sorted({r["fidelity"] for r in rows}):
        sel = [r for r in rows if r["fidelity"] == fid]
        fov = np.array([_num(r["fov_deg"]) for r in sel])
        err = np.array([_num(r[error_key]) for r in sel])
        spread = np.array([_num(r.get(SPREADS.get(error_key, ""), math.nan)) for r in sel])
        if np.isfinite(spread).any():  # the max error's scatter over the realizations
            ax.errorbar(fov, err, yerr=np.nan_to_num(spread), fmt="o", alpha=0.5,
                        label=f"{fid}: points (bars: the max error's spread)")
        else:
            ax.plot(fov, err, "o", alpha=0.5, label=f"{fid}: points")
        _mark_undefined(ax, fov, err)
        front = pareto_front(fov, err, spread)
        if front.size:
            ax.plot(fov[front], err[front], STYLE.get(fid, "-"), label=f"{fid}: Pareto front")
        base = [i for i, r in enumerate(sel) if "base design" in r["role"]]
        if base:
            ax.plot(fov[base], err[base], "*", markersize=16, mec="k",
                    label=f"{fid}: {base_label}")
    ax.plot([float(PAPER_ROWS["fov"][0])], [PAPER_ROWS["max_error"][2]], "kx", markersize=10,
            label="the paper's claim (2.4 deg, < 2\")")
    ax.set_xlabel("field of view [deg]")
    ax.set_ylabel(f"{error_key} [arcsec]")
    ax.set_yscale("log")
    ax.legend(fontsize="x-small")
    ax.set_title("accuracy against field of view")
    return fig


def _pairs(rows: list[dict], keys: tuple[str, ...]) -> list[tuple[dict, dict]]:
    by = defaultdict(dict)
    for r in rows:
        by[(r["role"] == "base design", *(str(r[k]) for k in keys))][r["fidelity"]] = r
    return [(d["analytic"], d["render"]) for d in by.values() if len(d) == 2]


def _rel(a: float, b: float) -> float:
    a, b = _num(a), _num(b)
    return abs(b - a) / max(abs(a), abs(b), 1e-12)


def comparison_blocks(rows: list[dict], keys: tuple[str, ...]) -> list:
    """Where the analytic (ideal lens) and the rendered (real lens) figures agree."""
    pairs = _pairs(rows, keys)
    if not pairs:
        return [Paragraph("No point has both fidelities yet: run the study again with "
                          "`--fidelity both` (or the other fidelity into the same directory) "
                          "to compare the ideal lens with the rendered one.")]
    table_rows, verdicts = [], []
    for k in COMPARED:
        rel = np.array([_rel(a[k], r[k]) for a, r in pairs])
        ok = np.isfinite(rel)
        worst = int(np.nanargmax(np.where(ok, rel, -1))) if ok.any() else 0
        where = ", ".join(f"{p.split('.')[-1]}={_fmt(pairs[worst][0][p])}" for p in keys)
        verdict = "agree" if ok.any() and np.nanmax(rel) <= AGREE else "differ"
        verdicts.append((k, verdict))
        table_rows.append((f"`{k}`", _fmt(float(np.nanmedian(rel)) * 100) if ok.any() else "-",
                           _fmt(float(np.nanmax(rel)) * 100) if ok.any() else "-", where,
                           verdict))
    detail = [(*(_fmt(a[p]) for p in keys), *(f"{_fmt(a[k])} / {_fmt(r[k])}"
                                               for k in COMPARED)) for a, r in pairs]
    agree = [k for k, v in verdicts if v == "agree"]
    differ = [k for k, v in verdicts if v == "differ"]
    return [
        Paragraph(f"{len(pairs)} points have both fidelities. The analytic model is the "
                  "closed-form projection of the limb-darkened disc through an ideal lens "
                  "(x = f tan angle, no aberration, no defocus, monochrome); the render traces "
                  "the real plano-convex lens. Within "
                  f"{AGREE:.0%} everywhere: {', '.join(f'`{k}`' for k in agree) or 'none'}. "
                  f"Differing somewhere: {', '.join(f'`{k}`' for k in differ) or 'none'}: "
                  "there the lens (spherical aberration and coma blur and skew the image, "
                  "more off axis and at short focal ratios) or the render's Monte Carlo noise "
                  "makes the difference."),
        Table(("figure", "median difference (%)", "largest difference (%)",
               "at the point", "verdict"), tuple(table_rows),
              caption="Analytic against render, relative difference |r - a| / max(|a|, |r|)."),
        Table((*keys, *COMPARED), tuple(detail),
              caption="Each point: analytic / render."),
    ]


def _problems(rows: list[dict], keys: tuple[str, ...]) -> list:
    """The points that failed, and those with undefined or infinite figures, with why."""
    bad = [r for r in rows if r.get("error") or r.get("note")]
    if not bad:
        return []
    return [Heading("Points that failed or have undefined figures", 2),
            Paragraph(f"{sum(bool(r.get('error')) for r in bad)} failed (their exception's "
                      "first line; a rerun retries them), "
                      f"{sum(bool(r.get('note')) for r in bad)} computed with undefined or "
                      "infinite figures (crosses on the plots' foot). The same text is in "
                      "results.csv's `error` and `note` columns."),
            Table(("point", "fidelity", *keys, "what"),
                  tuple((str(r["point"]), r["fidelity"], *(_fmt(r[k]) for k in keys),
                         literal(r.get("error") or r.get("note"))) for r in bad))]


def base_label(plan) -> str:
    """What the base design is: "the paper's design (preset feng1987)" only when the
    study's base is a shipped preset of the paper's sensor, else "the base scene (NAME)"."""
    from scenes.load import PRESET_DIR, SceneError, resolve_base

    base = plan.study.base
    try:
        path = resolve_base(base, plan.source)
    except SceneError:
        return f"the base scene ({base})"
    if path.resolve().parent == PRESET_DIR and path.stem.startswith("feng1987"):
        return f"the paper's design (preset {path.stem})"
    return f"the base scene ({base})"


def noise_note(plan, physical_shown: bool) -> str:
    """Which noise model each of the results table's figures is under."""
    models = sorted({p.scene.detector.noise_model for p in (*plan.points, plan.base_design)})
    own = " and ".join(f"`{m}`" for m in models)
    where = ("its `physical_sigma_arcsec` column here and in results.csv"
             if physical_shown else "results.csv's `physical_sigma_arcsec`")
    return ("Noise models: `centroid_sigma_arcsec` and `crlb_sigma_arcsec` (and the "
            "efficiency) are the thresholded centroid at five fixed angles under the "
            "white-noise model, Gaussian with sigma = `detector.paper_delta` x the "
            "noise-free peak (delta read as 1 sigma), whatever the point's "
            "`detector.noise_model`; the physical noise's sigma (shot + read + "
            f"quantisation, points with `noise_model = \"physical\"`) is {where}, its "
            "first-order prediction `physical_predicted_sigma_arcsec`. The calibrated "
            "figures (max errors, 3 sigma, subdivision) use each point's own "
            f"`detector.noise_model` (here {own}); the S-curve is noise-free.")


def _slug(key: str) -> str:
    return key.replace(".", "_")


def build_report(out: Path, plan, rows, *, computed: int, cached: int, failed: int,
                 wall_s: float) -> tuple[str, str]:
    """Save the figures in ``out``; return the report as (Markdown, HTML).

    ``plan`` is a :class:`validation.trade_schema.Plan`; ``rows`` the results' rows, of
    one or both fidelities.
    """
    rows = list(rows)
    keys = plan.keys
    study = plan.study
    fids = sorted({r["fidelity"] for r in rows})
    blocks: list = [
        Heading(f"sunstrip trade: {literal(plan.source.name)}", 1),
        Paragraph(f"Base scene `{study.base}`, {len(plan.points)} points "
                  f"({study.combine} of {', '.join(f'`{k}`' for k in keys)}), fidelity "
                  f"{' and '.join(fids)}; {computed} computed, {cached} read from the cache"
                  f"{f', **{failed} failed**' if failed else ''}, {wall_s:.1f} s. "
                  f"{literal(study.description)}".strip()),
        Paragraph("Each point: a calibration sweep of "
                  f"{study.settings.sweep_count} angles over the point's field and a test "
                  "sweep between them (the paper's experiment, piecewise-linear calibration "
                  f"every {study.settings.segment_arcmin:g}'), five fixed angles with "
                  f"{study.settings.realizations} noisy realizations (random sigma, A6, "
                  "Cramer-Rao bound, efficiency), and one pixel in 1/100 px steps (S-curve). "
                  "The fixed-angle figures are those of the thresholded centroid at the "
                  "point's threshold; the calibrated figures use the point's estimator. "
                  "Seeds are fixed, so points differ only by their parameters."),
    ]
    physical = any(math.isfinite(_num(r.get(k))) for r in rows for k in PHYSICAL)
    shown = ("calibrated_max_error_arcsec", "calibrated_max_error_central_arcsec",
             "calibrated_3sigma_arcsec", "subdivision", *WHITE,
             *(PHYSICAL if physical else ()), "s_curve_pp_arcsec", "fov_deg")
    names = tuple(f"{k} (white noise)" if k in WHITE else f"{k} (physical noise)"
                  if k in PHYSICAL else k for k in shown)
    blocks.append(Table(("fidelity", "role", *keys, *names),
                        tuple((r["fidelity"], r["role"], *(_fmt(r[k]) for k in keys),
                               *(_fmt(r[k]) for k in shown)) for r in rows),
                        caption="Results (every figure of every point is in results.csv). "
                                + noise_note(plan, physical)))
    blocks += _problems(rows, keys)
    blocks.append(Heading("Accuracy against field of view", 2))
    label = base_label(plan)
    save_figure(pareto_figure(rows, base_label=label), out / "pareto.png")
    blocks.append(Image("pareto.png", "Calibrated maximum error (whole field) against the "
                        "field of view; the bars are each point's spread (half the range of "
                        "the max error over the realizations taken one at a time); the "
                        "Pareto front joins the points no other beats on both counts by "
                        f"more than the two spreads; the star is {label}, the cross the "
                        "paper's claim.",
                        "Log-scale scatter of the calibrated maximum error against the field "
                        "of view, per fidelity, with the Pareto front as a line."))
    blocks.append(Heading("Figures against each parameter", 2))
    for key in keys:
        name = f"vs_{_slug(key)}.png"
        save_figure(parameter_figure(rows, key, keys), out / name)
        blocks.append(Image(name, f"Every figure against {key} (dashed: analytic, solid: "
                            "render; one curve per value of the other parameters).",
                            f"Ten small plots, one per figure of merit, each against {key}."))
    blocks.append(Heading("Analytic against render", 2))
    blocks += comparison_blocks(rows, keys)
    return to_markdown(blocks), to_html(blocks, f"sunstrip trade: {plan.source.name}", out)
