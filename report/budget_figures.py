"""The error budget in figures: the S-curve, random error against delta, estimator
efficiency, the fixed error of PRNU, symmetric changes, asymmetric images.

As :mod:`report.figures`: each function takes result objects
(:mod:`validation.cases`) and returns a :class:`matplotlib.figure.Figure` built directly
(never ``pyplot``); ``pixel_angle_arcsec`` converts the results' pixels to arcsec.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

from report.figures import PAPER_DELTA, PAPER_MAX_ERROR_ARCSEC, PAPER_SIGMA_ARCSEC
from report.plots import style_axes as _style
from validation.budget import to_arcsec

if TYPE_CHECKING:
    from validation.cases import Asymmetry, FixedError, Invariance, MethodError, RandomErrorPoint

__all__ = ["asymmetry_figure", "efficiency", "fixed_error_figure", "invariance_figure",
           "s_curve", "sigma_vs_delta"]


def s_curve(method: MethodError, pixel_angle_arcsec: float, *, wrap: bool = True) -> Figure:
    """The S-curve: the thresholded centroid's error against the true position.

    Parameters
    ----------
    method : MethodError
        Errors per threshold over a noise-free sweep.
    pixel_angle_arcsec : float
        One pixel's angle, arcsec.
    wrap : bool
        Plot against the position modulo one pixel (else against the position itself).

    Returns
    -------
    matplotlib.figure.Figure
        One axes (a secondary y axis in px), a line per threshold, p-p in the legend.
    """
    pos = np.asarray(method.position_px, np.float64)
    x = np.mod(pos, 1.0) if wrap else pos
    order = np.argsort(x, kind="stable")
    fig = Figure(figsize=(8.0, 5.0), layout="constrained")
    ax = fig.subplots()
    for k, thr in enumerate(method.thresholds):
        err = to_arcsec(np.asarray(method.error_px[k], np.float64), pixel_angle_arcsec)
        ptp = float(to_arcsec(method.peak_to_peak_px[k], pixel_angle_arcsec))
        ax.plot(x[order], err[order], ".-" if wrap else "-", markersize=2, linewidth=0.8,
                label=f"threshold {thr:.0%}: p-p {ptp:.3g}″")
    ax.axhline(0.0, color="k", linewidth=0.5)
    ax.secondary_yaxis("right", functions=(lambda a: a / pixel_angle_arcsec,
                                           lambda p: p * pixel_angle_arcsec)
                       ).set_ylabel("error [px]")
    _style(ax, "true position modulo 1 pixel [px]" if wrap else "true position [px]",
           "centroid − truth [arcsec]",
           "method error (S-curve) per threshold, fraction of the peak", legend=True)
    return fig


def _groups(points: Sequence[RandomErrorPoint]) -> list[tuple[str, float | None, list]]:
    """(model, delta, points): ``paper`` points clustered by delta (within 10 %), largest
    first; each other model one group with delta None (it varies with the angle)."""
    out: list[tuple[str, float | None, list]] = []
    for p in sorted(points, key=lambda p: (p.model, -p.delta)):
        last = out[-1] if out else None
        if last and last[0] == p.model and (p.model != "paper" or p.delta > 0.9 * last[1]):
            last[2].append(p)
        else:
            out.append((p.model, p.delta if p.model == "paper" else None, [p]))
    return [(m, None if d is None else float(np.mean([q.delta for q in ps])), ps)
            for m, d, ps in out]


def sigma_vs_delta(points: Sequence[RandomErrorPoint], pixel_angle_arcsec: float) -> Figure:
    """Measured sigma against delta (log-log), with eq. 4, A6 and the Cramér-Rao bound.

    Parameters
    ----------
    points : sequence of RandomErrorPoint
        ``paper`` model points (white noise) are the series; ``physical`` points (shot +
        read noise) are marked separately at their equivalent delta.
    pixel_angle_arcsec : float
        One pixel's angle, arcsec.

    Returns
    -------
    matplotlib.figure.Figure
        One axes: eq. 4 and A6 as lines for the paper points' mean n and A, the CRLB
        through the per-delta mean bounds, Feng's 0.4" at delta = 1/100 read as 1 sigma
        and as 3 sigma.
    """
    paper = [p for p in points if p.model == "paper"]
    other = [p for p in points if p.model != "paper"]
    if not points:
        raise ValueError("sigma_vs_delta: no points")

    def arr(ps, name):
        return np.array([getattr(p, name) for p in ps], np.float64)

    fig = Figure(figsize=(7.5, 5.5), layout="constrained")
    ax = fig.subplots()
    a = pixel_angle_arcsec
    deltas = arr(points, "delta")
    grid = np.geomspace(min(deltas.min(), PAPER_DELTA / 3) / 2,
                        max(deltas.max(), PAPER_DELTA) * 2, 50)
    if paper:
        d = arr(paper, "delta")
        ax.errorbar(d, arr(paper, "sigma_px") * a, yerr=arr(paper, "sigma_error_px") * a,
                    fmt="o", color="C0", capsize=3, label="measured (paper noise)")
        n, area = arr(paper, "n").mean(), arr(paper, "area").mean()
        ax.plot(grid, np.sqrt(n) * grid / (np.sqrt(12) * area) * a, "-", color="C1",
                label=f"eq. 4 (n = {n:.0f}, A = {area:.2f})")
        ax.plot(grid, np.sqrt((n * n - 1) / (12 * n)) * grid / area * a, "--", color="C2",
                label="A6")
        groups = [ps for _, _, ps in _groups(paper)]
        ax.plot([arr(ps, "delta").mean() for ps in groups],
                [arr(ps, "crlb_px").mean() * a for ps in groups], ":s", color="C3",
                markersize=4, label="Cramér-Rao bound")
    if other:
        ax.errorbar(arr(other, "delta"), arr(other, "sigma_px") * a,
                    yerr=arr(other, "sigma_error_px") * a, fmt="D", color="C4", mfc="none",
                    capsize=3, label="measured (physical noise)")
        ax.plot(arr(other, "delta"), arr(other, "crlb_px") * a, "x", color="C3",
                label="CRLB (physical)")
    ax.plot([PAPER_DELTA], [PAPER_SIGMA_ARCSEC], "*", color="k", markersize=10,
            label="Feng: 0.4″ at δ = 1/100 (1σ)")
    ax.plot([PAPER_DELTA / 3], [PAPER_SIGMA_ARCSEC], "*", color="k", mfc="none",
            markersize=10, label="Feng: δ = 1/100 read as 3σ")
    ax.set_xscale("log")
    ax.set_yscale("log")
    _style(ax, "δ: pixel noise / peak above threshold", "centroid σ [arcsec]",
           "random error against pixel noise", legend=True)
    return fig


def efficiency(points: Sequence[RandomErrorPoint], *, against: str = "angle") -> Figure:
    """Statistical efficiency CRLB² / σ² of the centroid per point, with the bound at 1.

    Parameters
    ----------
    points : sequence of RandomErrorPoint
        One series per (model, delta).
    against : {"angle", "delta"}
        The x axis: the field angle (deg) or delta (log).

    Returns
    -------
    matplotlib.figure.Figure
        One axes; error bars from the relative error of sigma (2 x sigma_error / sigma).
    """
    if against not in ("angle", "delta"):
        raise ValueError(f"against={against!r}: 'angle' or 'delta'")
    fig = Figure(figsize=(7.5, 5.0), layout="constrained")
    ax = fig.subplots()
    for k, (model, delta, ps) in enumerate(_groups(points)):
        ps = sorted(ps, key=lambda p: p.angle_deg if against == "angle" else p.delta)
        x = np.array([p.angle_deg if against == "angle" else p.delta for p in ps])
        eff = np.array([p.efficiency for p in ps])
        rel = np.array([2 * p.sigma_error_px / p.sigma_px for p in ps])
        ax.errorbar(x, eff, yerr=eff * rel, fmt="o-", color=f"C{k}", capsize=3,
                    label=f"{model} noise" + ("" if delta is None else f", δ ≈ {delta:.2g}"))
    ax.axhline(1.0, color="k", linestyle="--", linewidth=0.8, label="Cramér-Rao bound (1)")
    if against == "delta":
        ax.set_xscale("log")
    ax.set_ylim(0.0, max(1.1, ax.get_ylim()[1]))
    _style(ax, "δ: pixel noise / peak above threshold" if against == "delta" else "angle [deg]",
           "efficiency CRLB² / σ² [1]", "efficiency of the thresholded centroid", legend=True)
    return fig


def fixed_error_figure(fixed: FixedError) -> Figure:
    """PRNU's fixed error over a noise-free sweep, before and after calibration.

    Parameters
    ----------
    fixed : FixedError
        Max and RMS errors (arcsec) per PRNU level.

    Returns
    -------
    matplotlib.figure.Figure
        Two axes sharing x, own y scales: lens model; calibrated, with the paper's 2".
    """
    prnu = 100 * np.asarray(fixed.prnu_sigma, np.float64)
    fig = Figure(figsize=(10.0, 4.5), layout="constrained")
    before, after = fig.subplots(1, 2, sharex=True)
    for ax, mx, rms, title in ((before, fixed.before_max_arcsec, fixed.before_rms_arcsec,
                                "lens model (uncalibrated)"),
                               (after, fixed.after_max_arcsec, fixed.after_rms_arcsec,
                                "after calibration (fitted on the same sweep)")):
        ax.plot(prnu, mx, "o-", label="max |error|")
        ax.plot(prnu, rms, "s--", label="RMS error")
        ax.set_ylim(bottom=0.0)
        _style(ax, "PRNU σ [%]", "error [arcsec]", title)
    after.axhline(PAPER_MAX_ERROR_ARCSEC, color="C3", linestyle=":", label="paper: 2″")
    _style(before, legend=True)
    _style(after, legend=True)
    return fig


def invariance_figure(inv: Invariance, pixel_angle_arcsec: float) -> Figure:
    """Centroid and edge shifts under symmetric changes: intensity, gain, threshold.

    Parameters
    ----------
    inv : Invariance
        Shifts (pixels) against the nominal for each series.
    pixel_angle_arcsec : float
        One pixel's angle, arcsec.

    Returns
    -------
    matplotlib.figure.Figure
        Three axes, symmetric-log y in arcsec (the edge jumps whole pixels, the centroid
        far less).
    """
    fig = Figure(figsize=(13.0, 4.5), layout="constrained")
    axes = fig.subplots(1, 3, sharey=True)
    series = ((inv.intensity, "intensity factor [1]", True),
              (inv.gain, "gain [e⁻/DN]", False),
              (inv.threshold, "threshold [fraction of the peak]", False))
    for ax, ((x, centroid, edge), label, logx) in zip(axes, series, strict=True):
        ax.plot(x, to_arcsec(centroid, pixel_angle_arcsec), "o-", label="centroid")
        ax.plot(x, to_arcsec(edge, pixel_angle_arcsec), "s--", label="edge (first pixel)")
        ax.axhline(0.0, color="k", linewidth=0.5)
        if logx:
            ax.set_xscale("log")
            ax.set_xticks(x, labels=[f"{v:g}" for v in x], minor=False)
            ax.set_xticks([], minor=True)
        ax.set_yscale("symlog", linthresh=0.01)
        _style(ax, label)
    _style(axes[0], None, "shift from nominal [arcsec]", "intensity (fixed DN threshold)",
           legend=True)
    axes[1].set_title("gain (fixed DN threshold)")
    axes[2].set_title("threshold")
    rel = float(to_arcsec(inv.relative_threshold_intensity_shift_px, pixel_angle_arcsec))
    fig.suptitle(f"symmetric changes; relative threshold over intensity: p-p {rel:.2g}″")
    return fig


def asymmetry_figure(asym: Asymmetry, pixel_angle_arcsec: float) -> Figure:
    """Centroid shifts from asymmetric light and the lens's own asymmetry.

    Parameters
    ----------
    asym : Asymmetry
        Truncation, gradient, sunspot and lens series (pixels).
    pixel_angle_arcsec : float
        One pixel's angle, arcsec.

    Returns
    -------
    matplotlib.figure.Figure
        Four axes (2 x 2): truncation, gradient, sunspot, lens asymmetry.
    """
    fig = Figure(figsize=(11.0, 8.0), layout="constrained")
    (trunc, grad), (spot, lens) = fig.subplots(2, 2)
    a = pixel_angle_arcsec
    x, y = asym.truncation
    trunc.plot(x, to_arcsec(y, a), ".", markersize=3)
    _style(trunc, "angle [deg]", None, "truncated image (vs the central-field line)")
    x, y = asym.gradient
    grad.plot(100 * np.asarray(x), to_arcsec(y, a), "o-")
    _style(grad, "gradient [% of the peak per 150 px]", None, "brightness gradient")
    x, y = asym.sunspot
    spot.plot(100 * np.asarray(x), to_arcsec(y, a), "o-")
    spot.set_xscale("log")
    _style(spot, "dark spot area [% of the disc]", None, "sunspot at half the radius")
    x, y = asym.lens
    lens.plot(x, to_arcsec(y, a), "-")
    _style(lens, "angle [deg]", None, "lens asymmetry: centroid(0 %) − centroid(50 %)")
    for ax in (trunc, grad, spot, lens):
        ax.axhline(0.0, color="k", linewidth=0.5)
        ax.set_ylabel("centroid shift [arcsec]")
    return fig
