"""Tests for validation.figures: every figure from small synthetic results, and saving one."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from validation.cases import Asymmetry, FixedError, Invariance, MethodError, RandomErrorPoint
from validation.experiment import Experiment
from validation.figures import (
    asymmetry_figure,
    efficiency,
    error_vs_angle,
    fig4_output_vs_angle,
    fig5_fine_output,
    fixed_error_figure,
    invariance_figure,
    s_curve,
    sigma_vs_delta,
)
from validation.plots import save_figure

ALPHA = 57.75
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _experiment(n: int = 121, k: int = 4) -> Experiment:
    rng = np.random.default_rng(0)
    angle = np.linspace(-1.2, 1.2, n)
    cal = 0.4 * rng.standard_normal((n, k)) + 0.5 * np.sin(angle * 40)[:, None]
    truncated = np.zeros((n, k), bool)
    truncated[:6] = truncated[-6:] = True
    cal[truncated] += 30.0                     # far outside the arcsec scale
    uncal = 200.0 * angle[:, None] ** 3 + cal
    cal[0, 0] = uncal[0, 0] = np.nan
    return Experiment(angle, uncal, cal, truncated, 5.0, n)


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


def _n_lines_and_collections(fig: Figure) -> tuple[int, int]:
    return (sum(len(ax.get_lines()) for ax in fig.axes),
            sum(len(ax.collections) for ax in fig.axes))


def _has_data(fig_or_ax) -> bool:
    axes = fig_or_ax.axes if isinstance(fig_or_ax, Figure) else [fig_or_ax]
    return any(len(line.get_xdata()) > 0 for ax in axes for line in ax.get_lines())


def _labelled(fig: Figure) -> None:
    """Every axes with data has x and y labels, its own or a shared sibling's."""
    for ax in fig.axes:
        if ax.get_lines() or ax.collections:
            xs = ax.get_shared_x_axes().get_siblings(ax)
            ys = ax.get_shared_y_axes().get_siblings(ax)
            assert any(a.get_xlabel() for a in xs), ax.get_title()
            assert any(a.get_ylabel() for a in ys), ax.get_title()


def _legend_texts(fig: Figure) -> list[str]:
    return [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().texts]


def test_fig4_window_and_ideal_line() -> None:
    exp = _experiment()
    fig = fig4_output_vs_angle(exp, window_arcmin=5, centre_deg=0.0)
    assert isinstance(fig, Figure) and len(fig.axes) == 1
    (ax,) = fig.axes
    points, ideal = ax.get_lines()
    x = np.asarray(points.get_xdata())
    assert x.size > 0 and np.all(np.abs(x) <= 2.5)         # arcmin about the centre
    assert np.allclose(ideal.get_xdata(), ideal.get_ydata())
    assert "arcmin" in ax.get_xlabel() and "arcmin" in ax.get_ylabel()
    with pytest.raises(ValueError, match="no test angle"):
        fig4_output_vs_angle(exp, centre_deg=10.0)


def test_fig5_points_mean_and_residual() -> None:
    rng = np.random.default_rng(1)
    truth = np.linspace(0.0, 60.0, 31)
    measured = truth[:, None] + 0.4 * rng.standard_normal((31, 20))
    fig = fig5_fine_output(truth, measured)
    assert len(fig.axes) == 2
    top = fig.axes[0]
    labels = [line.get_label() for line in top.get_lines()]
    assert labels == ["realizations", "mean", "ideal (output = angle)"]
    assert len(top.get_lines()[0].get_xdata()) == measured.size
    np.testing.assert_allclose(top.get_lines()[1].get_ydata(), measured.mean(axis=1))
    assert fig.axes[1].get_ylabel() == "output − angle [arcsec]"
    assert len(fig5_fine_output(truth, measured[:, 0]).axes) == 2  # one realization
    with pytest.raises(ValueError):
        fig5_fine_output(truth[:-1], measured)


def test_error_vs_angle_shades_truncation_and_keeps_arcsec_scale() -> None:
    fig = error_vs_angle(_experiment())
    assert len(fig.axes) == 2
    before, after = fig.axes
    _labelled(fig)
    for ax in (before, after):
        assert len(ax.patches) == 2                         # two truncated runs, shaded
        assert ax.get_lines()
    lo, hi = after.get_ylim()
    assert 2.0 < hi < 5.0 and lo == -hi                     # truncated 30" errors clipped
    assert any("2″" in t for t in _legend_texts(fig))


def test_s_curve_lines_per_threshold_with_peak_to_peak() -> None:
    method = _method()
    fig = s_curve(method, ALPHA)
    ax = fig.axes[0]
    assert len([ln for ln in ax.get_lines() if len(ln.get_xdata()) > 2]) == 3
    x = np.asarray(ax.get_lines()[0].get_xdata())
    assert x.min() >= 0.0 and x.max() < 1.0 and np.all(np.diff(x) >= 0)
    texts = _legend_texts(fig)
    assert len(texts) == 3
    assert f"{method.peak_to_peak_px[2] * ALPHA:.3g}″" in texts[2]
    unwrapped = s_curve(method, ALPHA, wrap=False).axes[0].get_lines()[0].get_xdata()
    assert np.max(unwrapped) == pytest.approx(72.0)


def test_sigma_vs_delta_lines_and_physical_marked() -> None:
    fig = sigma_vs_delta(_points(), ALPHA)
    assert len(fig.axes) == 1
    ax = fig.axes[0]
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    lines, collections = _n_lines_and_collections(fig)
    assert lines >= 6 and collections >= 2  # error bars: paper, physical
    texts = _legend_texts(fig)
    for needle in ("eq. 4", "A6", "Cramér-Rao", "physical", "paper"):
        assert any(needle in t for t in texts), needle
    eq4 = next(ln for ln in ax.get_lines() if ln.get_label().startswith("eq. 4"))
    x, y = np.asarray(eq4.get_xdata()), np.asarray(eq4.get_ydata())
    np.testing.assert_allclose(y / x, np.sqrt(33) / (np.sqrt(12) * 0.55) * ALPHA)
    with pytest.raises(ValueError):
        sigma_vs_delta((), ALPHA)


def test_efficiency_series_and_bound() -> None:
    points = _points()
    fig = efficiency(points)
    ax = fig.axes[0]
    assert len(fig.axes) == 1 and ax.get_xlabel() == "angle [deg]"
    bound = [ln for ln in ax.get_lines() if "bound" in ln.get_label()]
    assert len(bound) == 1 and set(bound[0].get_ydata()) == {1.0}
    texts = _legend_texts(fig)
    assert texts[1:] == ["paper noise, δ ≈ 0.011", "paper noise, δ ≈ 0.00044", "physical noise"]
    series = [ln for ln in ax.get_lines() if ln.get_linestyle() == "-"]
    assert [len(ln.get_xdata()) for ln in series] == [3, 3, 3]
    np.testing.assert_allclose(series[0].get_xdata(), [-1.0, 0.0, 1.0])
    np.testing.assert_allclose(series[0].get_ydata(), points[0].efficiency)
    assert efficiency(points, against="delta").axes[0].get_xscale() == "log"
    with pytest.raises(ValueError):
        efficiency(points, against="n")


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


def test_fixed_error_two_scales() -> None:
    fig = fixed_error_figure(_fixed())
    assert len(fig.axes) == 2 and all(len(ax.get_lines()) >= 2 for ax in fig.axes)
    np.testing.assert_allclose(fig.axes[0].get_lines()[0].get_xdata(), [0, 5, 10])
    np.testing.assert_allclose(fig.axes[1].get_lines()[0].get_ydata(), [0.1, 0.5, 1.0])
    _labelled(fig)


def test_invariance_panels_in_arcsec() -> None:
    fig = invariance_figure(_invariance(), ALPHA)
    assert len(fig.axes) == 3 and all(len(ax.get_lines()) >= 2 for ax in fig.axes)
    edge = fig.axes[2].get_lines()[1].get_ydata()
    np.testing.assert_allclose(edge, np.array([-1.0, 0, 3]) * ALPHA)
    assert fig.axes[0].get_xscale() == "log" and fig.axes[0].get_yscale() == "symlog"
    _labelled(fig)


def test_asymmetry_four_panels() -> None:
    fig = asymmetry_figure(_asymmetry(), ALPHA)
    assert len(fig.axes) == 4 and all(_has_data(ax) for ax in fig.axes)
    np.testing.assert_allclose(fig.axes[1].get_lines()[0].get_xdata(), [0.1, 1.0, 5.0])  # %
    np.testing.assert_allclose(fig.axes[3].get_lines()[0].get_ydata(),
                               0.01 * np.linspace(-1.0, 1.0, 21) * ALPHA)
    _labelled(fig)


def test_every_figure_has_data_and_saves_png(tmp_path) -> None:
    exp = _experiment()
    truth = np.linspace(0.0, 60.0, 11)
    figures = [fig4_output_vs_angle(exp), fig5_fine_output(truth, truth[:, None] + 0.1),
               error_vs_angle(exp), s_curve(_method(), ALPHA),
               sigma_vs_delta(_points(), ALPHA), efficiency(_points()),
               fixed_error_figure(_fixed()), invariance_figure(_invariance(), ALPHA),
               asymmetry_figure(_asymmetry(), ALPHA)]
    for fig in figures:
        assert isinstance(fig, Figure) and _has_data(fig)
    path = tmp_path / "sigma.png"
    save_figure(figures[4], path)
    assert path.read_bytes()[:8] == PNG_MAGIC
    assert [p.name for p in tmp_path.iterdir()] == ["sigma.png"]
