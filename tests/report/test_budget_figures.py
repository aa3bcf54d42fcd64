"""Tests for report.budget_figures: every error-budget figure from small synthetic
results."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from report.budget_figures import (
    asymmetry_figure,
    efficiency,
    fixed_error_figure,
    invariance_figure,
    s_curve,
    sigma_vs_delta,
)
from validation.cases import Asymmetry, FixedError, Invariance, MethodError, RandomErrorPoint

ALPHA = 57.75


def _points() -> tuple[RandomErrorPoint, ...]:
    out = []
    for model, delta, scale in (("paper", 0.0111, 1.0), ("paper", 0.000444, 1.0),
                                ("physical", 0.002, 1.0)):
        for angle in (-1.0, 0.0, 1.0):
            eq4 = np.sqrt(33) * delta / (np.sqrt(12) * 0.55)
            sigma = 1.05 * eq4 * scale
            crlb = 0.8 * eq4
            out.append(RandomErrorPoint(model, delta + 1e-6 * angle, angle, 500, 33, 0.55,
                                        sigma, sigma / np.sqrt(998), 0.99 * eq4, eq4, eq4,
                                        crlb, (crlb / sigma) ** 2))
    return tuple(out)



def _method() -> MethodError:
    pos = np.linspace(70.0, 72.0, 81)
    thresholds = (0.0, 0.1, 0.5)
    err = np.stack([f * 0.01 * np.sin(2 * np.pi * pos) for f in thresholds])
    return MethodError(thresholds, pos, err, np.ptp(err, axis=1))



def _fixed() -> FixedError:
    return FixedError((0.0, 0.05, 0.1), np.array([30.0, 31, 33]), np.array([10.0, 11, 12]),
                      np.array([0.1, 0.5, 1.0]), np.array([0.05, 0.2, 0.4]))



def _invariance() -> Invariance:
    s = np.array([0.25, 1.0, 4.0])
    return Invariance((s, 1e-4 * np.log(s), np.array([-2.0, 0, 1])),
                      (np.array([2.5, 5, 10]), np.zeros(3), np.array([1.0, 0, -1])),
                      (np.array([0.05, 0.1, 0.5]), np.array([0.001, 0, -0.01]),
                       np.array([-1.0, 0, 3])), 1e-12)



def _asymmetry() -> Asymmetry:
    angle = np.linspace(-1.0, 1.0, 21)
    return Asymmetry((np.array([-1.2, -1.19, 1.19, 1.2]), np.array([0.1, 0.05, -0.05, -0.1])),
                     (np.array([0.001, 0.01, 0.05]), np.array([0.001, 0.01, 0.05])),
                     (np.array([0.001, 0.003, 0.01]), np.array([0.002, 0.006, 0.02])),
                     (angle, 0.01 * angle))



def test_s_curve_lines_per_threshold_with_peak_to_peak(checks) -> None:
    method = _method()
    fig = s_curve(method, ALPHA)
    ax = fig.axes[0]
    assert len([ln for ln in ax.get_lines() if len(ln.get_xdata()) > 2]) == 3
    x = np.asarray(ax.get_lines()[0].get_xdata())
    assert x.min() >= 0.0 and x.max() < 1.0 and np.all(np.diff(x) >= 0)
    texts = checks.legend_texts(fig)
    assert len(texts) == 3
    assert f"{method.peak_to_peak_px[2] * ALPHA:.3g}″" in texts[2]
    unwrapped = s_curve(method, ALPHA, wrap=False).axes[0].get_lines()[0].get_xdata()
    assert np.max(unwrapped) == pytest.approx(72.0)


def test_sigma_vs_delta_lines_and_physical_marked(checks) -> None:
    fig = sigma_vs_delta(_points(), ALPHA)
    assert len(fig.axes) == 1
    ax = fig.axes[0]
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    lines, collections = checks.n_lines_and_collections(fig)
    assert lines >= 6 and collections >= 2  # error bars: paper, physical
    texts = checks.legend_texts(fig)
    for needle in ("eq. 4", "A6", "Cramér-Rao", "physical", "paper"):
        assert any(needle in t for t in texts), needle
    eq4 = next(ln for ln in ax.get_lines() if ln.get_label().startswith("eq. 4"))
    x, y = np.asarray(eq4.get_xdata()), np.asarray(eq4.get_ydata())
    np.testing.assert_allclose(y / x, np.sqrt(33) / (np.sqrt(12) * 0.55) * ALPHA)
    with pytest.raises(ValueError):
        sigma_vs_delta((), ALPHA)


def test_efficiency_series_and_bound(checks) -> None:
    points = _points()
    fig = efficiency(points)
    ax = fig.axes[0]
    assert len(fig.axes) == 1 and ax.get_xlabel() == "angle [deg]"
    bound = [ln for ln in ax.get_lines() if "bound" in ln.get_label()]
    assert len(bound) == 1 and set(bound[0].get_ydata()) == {1.0}
    texts = checks.legend_texts(fig)
    assert texts[1:] == ["paper noise, δ ≈ 0.011", "paper noise, δ ≈ 0.00044", "physical noise"]
    series = [ln for ln in ax.get_lines() if ln.get_linestyle() == "-"]
    assert [len(ln.get_xdata()) for ln in series] == [3, 3, 3]
    np.testing.assert_allclose(series[0].get_xdata(), [-1.0, 0.0, 1.0])
    np.testing.assert_allclose(series[0].get_ydata(), points[0].efficiency)
    assert efficiency(points, against="delta").axes[0].get_xscale() == "log"
    with pytest.raises(ValueError):
        efficiency(points, against="n")


def test_fixed_error_two_scales(checks) -> None:
    fig = fixed_error_figure(_fixed())
    assert len(fig.axes) == 2 and all(len(ax.get_lines()) >= 2 for ax in fig.axes)
    np.testing.assert_allclose(fig.axes[0].get_lines()[0].get_xdata(), [0, 5, 10])
    np.testing.assert_allclose(fig.axes[1].get_lines()[0].get_ydata(), [0.1, 0.5, 1.0])
    checks.labelled(fig)


def test_invariance_panels_in_arcsec(checks) -> None:
    fig = invariance_figure(_invariance(), ALPHA)
    assert len(fig.axes) == 3 and all(len(ax.get_lines()) >= 2 for ax in fig.axes)
    edge = fig.axes[2].get_lines()[1].get_ydata()
    np.testing.assert_allclose(edge, np.array([-1.0, 0, 3]) * ALPHA)
    assert fig.axes[0].get_xscale() == "log" and fig.axes[0].get_yscale() == "symlog"
    checks.labelled(fig)


def test_asymmetry_four_panels(checks) -> None:
    fig = asymmetry_figure(_asymmetry(), ALPHA)
    assert len(fig.axes) == 4 and all(checks.has_data(ax) for ax in fig.axes)
    np.testing.assert_allclose(fig.axes[1].get_lines()[0].get_xdata(), [0.1, 1.0, 5.0])  # %
    np.testing.assert_allclose(fig.axes[3].get_lines()[0].get_ydata(),
                               0.01 * np.linspace(-1.0, 1.0, 21) * ALPHA)
    checks.labelled(fig)


def test_every_figure_has_data(checks) -> None:
    figures = [s_curve(_method(), ALPHA), sigma_vs_delta(_points(), ALPHA),
               efficiency(_points()), fixed_error_figure(_fixed()),
               invariance_figure(_invariance(), ALPHA), asymmetry_figure(_asymmetry(), ALPHA)]
    for fig in figures:
        assert isinstance(fig, Figure) and checks.has_data(fig)
