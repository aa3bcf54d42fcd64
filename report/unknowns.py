"""The report on the unknowns' space: the first table's interval and holds columns, the
section and its two figures.

Built from ``summary.json``'s ``unknowns`` (:func:`validation.unknowns_summary.summary`);
no number is typed here.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from report.document import Heading, Image, Paragraph, Table
from report.plots import style_axes
from validation.unknowns import unknown
from validation.unknowns_score import HEADLINE

PERCENT = {"threshold_fraction", "focal_length_fraction", "prnu_odd_even_fraction",
           "prnu_gradient_fraction"}


def cells(row: dict) -> tuple[str, str]:
    """The first table's two cells: the median (5-95 %) over the unknowns, the holds
    fraction."""
    u = row.get("unknowns")
    if not u or u["median"] is None:
        return "-", "-"
    spread = f"{u['median']:.3g} ({u['p5']:.3g}-{u['p95']:.3g})"
    return spread, "-" if u["holds_fraction"] is None else f"{100 * u['holds_fraction']:.0f} %"


def value_text(name: str, v) -> str:
    """An unknown's value as the report writes it."""
    if isinstance(v, str):
        return v
    if name in PERCENT:
        signed = name == "focal_length_fraction" and v != 0
        return f"{100 * v:+.2g} %" if signed else f"{100 * v:.3g} %"
    if name == "full_well_e":
        return f"{v / 1e6:.2g} Me-"
    return f"{v:.4g}" + (" AU" if name.endswith("_au") else " e-" if name.endswith("_e")
                         else "")


def part_text(name: str, part: dict) -> str:
    """A level, or a part of a range, of an unknown."""
    if "level" in part:
        return f"{name} = {value_text(name, part['level'])}"
    lo, hi = part["range"]
    return f"{name} {value_text(name, lo)} to {value_text(name, hi)}"


def _pct(x) -> str:
    return f"{100 * x:.0f} %"


def _g(x) -> str:
    return f"{x:.3g}"


def _where(u: dict) -> str:
    """Which part of the space the paper's < 2" holds in, and why (computed)."""
    h = u["rows"][HEADLINE]["holds_fraction"]
    cond = {k: [p for p in v if p["points"]] for k, v in u["conditional"].items()}
    spread = {k: max(p["holds_fraction"] for p in v) - min(p["holds_fraction"] for p in v)
              for k, v in cond.items() if v}
    if h == 0 or h == 1:
        best = {k: min(v, key=lambda p: p["median"]) for k, v in cond.items() if v}
        name = min(best, key=lambda k: best[k]["median"]) if best else None
        text = ("It holds nowhere in it." if h == 0 else "It holds everywhere in it.")
        if name:
            text += (f" The lowest median max error of a part is "
                     f"{_g(best[name]['median'])}\", where {part_text(name, best[name])}: "
                     f"{unknown(name).effect}.")
        return text
    parts = []
    shares = {k: u["shares"].get(k) or 0.0 for k in spread}
    # by share first (bias-corrected for the noise of few points a part), then by spread
    ranked = sorted(spread, key=lambda k: (shares[k], spread[k]), reverse=True)
    chosen = [k for k in ranked if shares[k] > 0][:2] or ranked[:1]
    for name in chosen:
        hi = max(cond[name], key=lambda p: p["holds_fraction"])
        lo = min(cond[name], key=lambda p: p["holds_fraction"])
        twin = u["aliased"].get(name)
        parts.append(f"where {part_text(name, hi)} it holds at {_pct(hi['holds_fraction'])} "
                     f"of the points, where {part_text(name, lo)} at "
                     f"{_pct(lo['holds_fraction'])} ({unknown(name).effect}"
                     + (f"; its parts split the {u['n_points']} points as "
                        f"{' and '.join(twin)} {'does' if len(twin) == 1 else 'do'}, so "
                        "the points cannot tell them apart"
                        if twin else "") + ")")
    return "It holds over only part of the space: " + "; ".join(parts) + "."


def _shares_text(u: dict) -> str:
    s = {k: v for k, v in u["shares"].items() if k != "remainder" and v is not None}
    order = sorted(s, key=s.get, reverse=True)
    rem = u["shares"].get("remainder")
    return ("First-order shares of the max error's variance (given-data Sobol' indices): "
            + ", ".join(f"{k} {s[k]:.2f}" for k in order)
            + ("" if rem is None else f"; the remainder (interactions, each point's own "
               f"sensor draw, the estimate's noise) {rem:.2f}") + ".")


def _population_text(u: dict, preset_fraction: float) -> str:
    pop = u["threshold_population"]
    t = pop["thresholds"]
    out = []
    for name, e in pop["estimators"].items():
        k = int(np.argmin(e["median"]))
        under = [f"{100 * x:g} %" for x, q in zip(t, e["p95"], strict=True) if q < 2.0]
        at = (f", {_g(e['median'][t.index(preset_fraction)])}\" at the preset's "
              f"{100 * preset_fraction:g} %" if preset_fraction in t else "")
        out.append(f"`{name}`: the median is lowest at {100 * t[k]:g} % ({_g(e['median'][k])}\")"
                   f"{at}; its 95th percentile is under 2\" at "
                   + (", ".join(under) if under else "no threshold"))
    return (f"The threshold alone, over a population of sensors: the preset's own renders, "
            f"the sensor Monte Carlo's {pop['sensors']} sensors, each reduced at every "
            "threshold (the figure; the points of the space beside them). "
            + "; ".join(out) + ".")


def section(r, m: dict) -> list:
    """The report's first section: the verdict over the space, where it holds, the
    unknowns and the figures (nothing without ``m["unknowns"]``)."""
    from centroid.estimators import DEFAULT_THRESHOLD_FRACTION

    u = m.get("unknowns")
    if not u:
        return []
    row, paper = u["rows"][HEADLINE], u["rows"]["paper_max_error_arcsec"]
    preset = m["calibrated_max_error_arcsec"]
    ys = [p[HEADLINE] for p in u["points"] if p[HEADLINE] is not None]
    below = float(np.mean(np.asarray(ys) <= preset))
    s = r.scene
    h, n = row["holds_fraction"], u["n_points"]
    head = Paragraph(
        f"The paper's < 2\" holds in {_pct(h)} of what the paper leaves open (+-"
        f"{_pct(np.sqrt(h * (1 - h) / n))}, the binomial error of {n} points): over "
        f"{n} points spread across the unknowns it does not give (a "
        f"scrambled Sobol' design; each point its own sensor; the table below), the largest "
        f"calibrated error over the whole field (`{u['estimator']}`) has a median of "
        f"{_g(row['median'])}\" and a 5-95 % interval of {_g(row['p5'])}-{_g(row['p95'])}\" "
        f"(the paper's centroid alone: it holds in {_pct(paper['holds_fraction'])}, median "
        f"{_g(paper['median'])}\"). "
        f"The preset is one point of that space (the readings below, a "
        f"{100 * DEFAULT_THRESHOLD_FRACTION:g} % threshold, f = {s.lens.focal_length_mm:g} mm, "
        f"{s.sun.au:.4g} AU, {'the Sun' if s.source.kind == 'sun' else 'a collimator'}): "
        f"{_g(preset)}\"; {_pct(below)} of the space's points are at or below it.")
    params = Table(("unknown", "range or levels (this run's)", "reason"), tuple(
        (p["name"], _range_text(p), p["reason"]) for p in u["parameters"]),
        caption="What the paper does not give. The render unknowns take the levels in "
                "brackets (one level: not varied in this run); the others are continuous "
                "or equal bins of a coordinate.")
    parts = Table(("unknown", "part", "points", "< 2\" holds", "median max error (\")"), tuple(
        (name, part_text(name, p), str(p["points"]), _pct(p["holds_fraction"]),
         _g(p["median"])) for name, v in u["conditional"].items() for p in v if p["points"]),
        caption="Where in the space the paper's < 2\" holds: per level, or per equal part of "
                "a range.")
    sz = u["sizes"]
    how = Paragraph(
        f"Each level of the render unknowns is rendered once ({sz['renders']} renders: "
        f"calibration {sz['cal_count']} and test {sz['test_count']} angles, the test's "
        "between the calibration's, so every sub-pixel phase across the field is seen); "
        f"every point re-exposes its level's renders ({sz['realizations']} realizations) "
        "with its own detector, its exposure by the preset's rule (SNR 1/sigma_delta in "
        "the on-axis peak pixel for its read noise and gain, the gain following the well), "
        "and runs the paper's experiment at its threshold.")
    return [Heading("The verdict over what the paper leaves open"), head,
            Paragraph(_where(u) + " " + _shares_text(u)), params, parts, how,
            Paragraph(_population_text(u, DEFAULT_THRESHOLD_FRACTION)),
            Image("unknowns_threshold.png", "max error against the threshold: the sensor "
                  "population (median, 5-95 %) and the points of the space",
                  "The calibrated max error against the threshold: per estimator a median "
                  "line in a 5-95 % band over sensors, the space's points as dots, the "
                  "paper's 2 arcsec dashed."),
            Image("unknowns_shares.png", "first-order shares of the max error's variance",
                  "Horizontal bars: each unknown's first-order share of the max error's "
                  "variance, and the remainder.")]


def _range_text(p: dict) -> str:
    name = p["name"]
    span = (f"{value_text(name, p['range'][0])} to {value_text(name, p['range'][1])}"
            if p["range"] and not p["levels"] else
            ", ".join(value_text(name, v) for v in p["levels"]))
    if p["levels_used"] is not None:
        span += " (" + ", ".join(value_text(name, v) for v in p["levels_used"]) + ")"
    return span


def threshold_figure(u: dict) -> Figure:
    """Max error against the threshold: the population's median and 5-95 % per estimator,
    the space's points (their own threshold, everything else varied) and the paper's 2"."""
    fig = Figure(figsize=(7.0, 4.2), layout="constrained")
    ax = fig.subplots()
    pop = u["threshold_population"]
    t = 100 * np.asarray(pop["thresholds"])
    for k, (name, e) in enumerate(pop["estimators"].items()):
        ax.fill_between(t, e["p5"], e["p95"], color=f"C{k}", alpha=0.25, linewidth=0)
        ax.plot(t, e["median"], color=f"C{k}", marker="o",
                label=f"{name}: {pop['sensors']} sensors, median and 5-95 %")
    pts = [(100 * p["values"]["threshold_fraction"], p[HEADLINE]) for p in u["points"]
           if p[HEADLINE] is not None]
    if pts:
        x, y = zip(*pts, strict=True)
        ax.scatter(x, y, s=12, color="0.3", zorder=3,
                   label=f"the space's points ({u['estimator']})")
    ax.axhline(2.0, color="C3", linestyle="--", label="paper: < 2″")
    style_axes(ax, "threshold [% of the median peak]",
               "max error after calibration, whole field [arcsec]",
               "max error against the threshold", legend=True)
    return fig


def shares_figure(u: dict) -> Figure:
    """The first-order shares of the max error's variance, one bar per unknown."""
    s = {k: v for k, v in u["shares"].items() if v is not None}
    names = sorted(s, key=lambda k: (k == "remainder", -s[k]))
    fig = Figure(figsize=(7.0, 0.4 * len(names) + 1.2), layout="constrained")
    ax = fig.subplots()
    ax.barh(names[::-1], [s[k] for k in names[::-1]],
            color=["0.6" if k == "remainder" else "C0" for k in names[::-1]])
    style_axes(ax, "share of Var(max error)", None,
               f"first-order shares ({u['n_points']} points)")
    return fig


def figures(m: dict) -> dict:
    """The section's figures, by file name (none without ``m["unknowns"]``)."""
    u = m.get("unknowns")
    if not u:
        return {}
    return {"unknowns_threshold.png": threshold_figure(u),
            "unknowns_shares.png": shares_figure(u)}
