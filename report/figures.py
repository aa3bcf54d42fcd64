"""The paper's experiment in figures: Fig. 4 and Fig. 5, the error against angle.

Each function takes result objects (:mod:`validation.cases`, :mod:`validation.experiment`)
or plain arrays and returns a :class:`matplotlib.figure.Figure` built directly (never
``pyplot``); save it with :func:`report.plots.save_figure`. Positions inside the results
are in pixels; ``pixel_angle_arcsec`` (pitch / focal length, 57.75" in the paper) converts
them to arcsec.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

from report.plots import style_axes as _style

if TYPE_CHECKING:
    from validation.experiment import Experiment

__all__ = ["error_vs_angle", "error_vs_angle_estimators", "fig4_output_vs_angle",
           "fig5_fine_output", "monte_carlo_histogram"]

#: The paper's accuracy claim after calibration, arcsec (Feng: below 2" everywhere).
PAPER_MAX_ERROR_ARCSEC = 2.0
#: The paper's random error, 1 sigma, arcsec (3 sigma = 1.2").
PAPER_SIGMA_ARCSEC = 0.4
#: The paper's pixel fluctuation (delta = 1/100 of full output).
PAPER_DELTA = 1 / 100


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) index of each run of True in a 1-D boolean mask."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]]).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1, strict=True))


def _shade_truncated(ax, angle_deg: np.ndarray, truncated_rows: np.ndarray) -> None:
    """Shade the angle ranges whose image touches the array's end (half a step around)."""
    step = float(np.median(np.diff(angle_deg))) if angle_deg.size > 1 else 0.0
    for k, (lo, hi) in enumerate(_runs(truncated_rows)):
        ax.axvspan(angle_deg[lo] - step / 2, angle_deg[hi] + step / 2, color="0.85", zorder=0,
                   label="truncated image" if k == 0 else None)


def _scatter_realizations(ax, x: np.ndarray, y: np.ndarray, markersize: float = 2.5,
                          **kwargs) -> None:
    """Plot (n, K) values against (n,) x as small points, all realizations."""
    y = np.asarray(y, np.float64)
    y = y[:, None] if y.ndim == 1 else y
    xx = np.broadcast_to(np.asarray(x, np.float64)[:, None], y.shape)
    ok = np.isfinite(y)
    ax.plot(xx[ok], y[ok], ".", markersize=markersize, alpha=0.5, **kwargs)


def _row_mean(y: np.ndarray) -> np.ndarray:
    """Mean over the realizations (axis 1), NaN where a row has no finite value."""
    y = np.asarray(y, np.float64)
    y = y[:, None] if y.ndim == 1 else y
    n = np.isfinite(y).sum(axis=1)
    return np.where(n > 0, np.nansum(y, axis=1) / np.maximum(n, 1), np.nan)


def fig4_output_vs_angle(exp: Experiment, window_arcmin: float = 5, centre_deg: float = 0.0
                         ) -> Figure:
    """The paper's Fig. 4: the calibrated output against the truth over a 5' window.

    Parameters
    ----------
    exp : Experiment
        The test sweep; output = truth + calibrated error, every realization a point.
    window_arcmin : float
        Width of the window, arcmin.
    centre_deg : float
        Centre of the window, deg; both axes are drawn relative to it, in arcmin.

    Returns
    -------
    matplotlib.figure.Figure
        One axes: the output points and the ideal line y = x.

    Raises
    ------
    ValueError
        If no test angle falls inside the window.
    """
    truth = (np.asarray(exp.test_angle_deg, np.float64) - centre_deg) * 60.0
    inside = np.abs(truth) <= window_arcmin / 2
    if not inside.any():
        raise ValueError(f"no test angle within {window_arcmin}' of {centre_deg} deg")
    out = truth[inside, None] + np.asarray(exp.calibrated_arcsec)[inside] / 60.0
    fig = Figure(figsize=(6.5, 5.5), layout="constrained")
    ax = fig.subplots()
    _scatter_realizations(ax, truth[inside], out, markersize=6, color="C0",
                          label="measured output")
    line = np.array([-window_arcmin / 2, window_arcmin / 2])
    ax.plot(line, line, "-", color="k", linewidth=0.8, label="ideal (output = angle)")
    ax.set_aspect("equal", adjustable="datalim")
    _style(ax, f"angle − {centre_deg:g}° [arcmin]", f"output − {centre_deg:g}° [arcmin]",
           f"Fig. 4: output over a {window_arcmin:g}′ window "
           f"({exp.segment_arcmin:g}′ calibration segments)", legend=True)
    return fig


def fig5_fine_output(truth_arcsec: np.ndarray, measured_arcsec: np.ndarray) -> Figure:
    """The paper's Fig. 5: output against truth over a 60" window (sub-pixel linearity).

    Parameters
    ----------
    truth_arcsec : (n,) array
        Truth angles, arcsec (any origin: drawn relative to their first value's window).
    measured_arcsec : (n,) or (n, K) array
        Measured angles, arcsec, same origin; NaN for a missing estimate.

    Returns
    -------
    matplotlib.figure.Figure
        Two axes sharing x: output against truth (realizations as points, their mean and
        the ideal as lines) and the residual output − truth.
    """
    truth = np.asarray(truth_arcsec, np.float64)
    measured = np.asarray(measured_arcsec, np.float64)
    measured = measured[:, None] if measured.ndim == 1 else measured
    if measured.shape[0] != truth.shape[0]:
        raise ValueError(f"measured_arcsec: {measured.shape[0]} rows, {truth.size} angles")
    mean = _row_mean(measured)
    fig = Figure(figsize=(6.5, 6.5), layout="constrained")
    ax, res = fig.subplots(2, 1, sharex=True, height_ratios=(2.5, 1.0))
    _scatter_realizations(ax, truth, measured, color="C0", label="realizations")
    ax.plot(truth, mean, "-", color="C1", label="mean")
    ends = np.array([truth.min(), truth.max()])
    ax.plot(ends, ends, "--", color="k", linewidth=0.8, label="ideal (output = angle)")
    _style(ax, None, "output [arcsec]", f"Fig. 5: sub-pixel linearity over {np.ptp(truth):.0f}″",
           legend=True)
    _scatter_realizations(res, truth, measured - truth[:, None], color="C0")
    res.plot(truth, mean - truth, "-", color="C1")
    res.axhline(0.0, color="k", linewidth=0.8)
    _style(res, "angle [arcsec]", "output − angle [arcsec]")
    return fig


def error_vs_angle(exp: Experiment) -> Figure:
    """Error against angle over the field, through the lens model and after calibration.

    Parameters
    ----------
    exp : Experiment
        The test sweep.

    Returns
    -------
    matplotlib.figure.Figure
        Two axes sharing x, own y scales; the calibrated one limited by the untruncated
        field so the arcsec level and the paper's ±2" stay readable. Truncation shaded.
    """
    angle = np.asarray(exp.test_angle_deg, np.float64)
    truncated_rows = np.asarray(exp.truncated, bool).any(axis=1)
    fig = Figure(figsize=(10.0, 7.0), layout="constrained")
    before, after = fig.subplots(2, 1, sharex=True)
    for ax, err, title in ((before, exp.uncalibrated_arcsec, "lens model (uncalibrated)"),
                           (after, exp.calibrated_arcsec,
                            f"after calibration ({exp.segment_arcmin:g}′ segments, "
                            f"{exp.n_calibration} angles)")):
        _shade_truncated(ax, angle, truncated_rows)
        _scatter_realizations(ax, angle, err, color="C0", label="realizations")
        ax.plot(angle, _row_mean(err), "-", color="C1", linewidth=0.8, label="mean")
        ax.axhline(0.0, color="k", linewidth=0.5)
        _style(ax, None, "error [arcsec]", title)
    for sign in (1, -1):
        after.axhline(sign * PAPER_MAX_ERROR_ARCSEC, color="C3", linestyle="--", linewidth=0.8,
                      label="paper: ±2″" if sign > 0 else None)
    cal = np.asarray(exp.calibrated_arcsec, np.float64)
    good = cal[~np.asarray(exp.truncated, bool) & np.isfinite(cal)]
    if good.size:
        lim = max(1.15 * float(np.abs(good).max()), 1.2 * PAPER_MAX_ERROR_ARCSEC)
        after.set_ylim(-lim, lim)
    _style(before, legend=True)
    _style(after, "angle [deg]", legend=True)
    return fig


def error_vs_angle_estimators(experiments: dict[str, Experiment]) -> Figure:
    """The calibrated error over the whole field, one estimator per panel.

    Parameters
    ----------
    experiments : estimator name -> its experiment on the same test sweep

    Returns
    -------
    matplotlib.figure.Figure
        One axes per estimator, sharing both axes: every realization as a point, the
        truncated zones shaded, the paper's ±2″ dashed; the y range covers the worst
        error of all, so the panels compare at one scale.
    """
    if not experiments:
        raise ValueError("experiments: nothing to draw")
    fig = Figure(figsize=(10.0, 2.6 * len(experiments) + 0.8), layout="constrained")
    axes = np.atleast_1d(fig.subplots(len(experiments), 1, sharex=True, sharey=True))
    worst = 0.0
    for ax, (name, exp) in zip(axes, experiments.items(), strict=True):
        angle = np.asarray(exp.test_angle_deg, np.float64)
        cal = np.asarray(exp.calibrated_arcsec, np.float64)
        _shade_truncated(ax, angle, np.asarray(exp.truncated, bool).any(axis=1))
        _scatter_realizations(ax, angle, cal, color="C0", label="realizations")
        for sign in (1, -1):
            ax.axhline(sign * PAPER_MAX_ERROR_ARCSEC, color="C3", linestyle="--",
                       linewidth=0.8, label="paper: ±2″" if sign > 0 else None)
        worst = max(worst, float(np.nanmax(np.abs(cal))))
        _style(ax, None, "error [arcsec]", f"{name}: max {exp.max_error():.2f}″ over the "
               f"field, {exp.max_error(whole_field=False):.2f}″ on whole images", legend=True)
    axes[0].set_ylim(-1.1 * worst, 1.1 * worst)
    _style(axes[-1], "stage angle [deg]")
    return fig


def monte_carlo_histogram(monte_carlo, population: str = "sensors") -> Figure:
    """Histograms over sensors of the calibrated max error and of the random 3 sigma.

    Parameters
    ----------
    monte_carlo : sequence of :class:`validation.sensors.SensorMonteCarlo` (or
        :class:`validation.tolerance_mc.ToleranceMonteCarlo`), one per estimator
    population : what one draw is, for the labels ("sensors", "instruments")

    Returns
    -------
    matplotlib.figure.Figure
        Two axes: the whole-field max error (the paper's 2″ marked) and the random 3 sigma
        (the paper's 1.2″ marked), each estimator's sensors as one step histogram.
    """
    fig = Figure(figsize=(10.0, 4.0), layout="constrained")
    ax_max, ax_3s = fig.subplots(1, 2)
    for ax, name in ((ax_max, "max_error_arcsec"), (ax_3s, "three_sigma_arcsec")):
        every = np.concatenate([getattr(mc, name) for mc in monte_carlo])
        n = max(len(getattr(mc, name)) for mc in monte_carlo)
        bins = np.linspace(every.min(), every.max(), max(6, n) + 1)   # shared by all
        for k, mc in enumerate(monte_carlo):
            ax.hist(getattr(mc, name), bins=bins, histtype="step", color=f"C{k}",
                    linewidth=1.5, label=f"{mc.estimator} ({len(getattr(mc, name))} {population})")
    ax_max.axvline(PAPER_MAX_ERROR_ARCSEC, color="C3", linestyle="--", label="paper: 2″")
    ax_3s.axvline(3 * PAPER_SIGMA_ARCSEC, color="C3", linestyle="--", label="paper: 1.2″")
    _style(ax_max, "max error after calibration, whole field [arcsec]", population,
           f"calibrated max error over {population}", legend=True)
    _style(ax_3s, "3 sigma, random part [arcsec]", population,
           f"random 3 sigma over {population}", legend=True)
    return fig
