"""Tests for report.figures: the paper's experiment figures from small synthetic
results, and saving one."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from report.figures import (
    error_vs_angle,
    error_vs_angle_estimators,
    fig4_output_vs_angle,
    fig5_fine_output,
    monte_carlo_histogram,
)
from report.plots import save_figure
from validation.experiment import Experiment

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


def test_error_vs_angle_shades_truncation_and_keeps_arcsec_scale(checks) -> None:
    fig = error_vs_angle(_experiment())
    assert len(fig.axes) == 2
    before, after = fig.axes
    checks.labelled(fig)
    for ax in (before, after):
        assert len(ax.patches) == 2                         # two truncated runs, shaded
        assert ax.get_lines()
    lo, hi = after.get_ylim()
    assert 2.0 < hi < 5.0 and lo == -hi                     # truncated 30" errors clipped
    assert any("2″" in t for t in checks.legend_texts(fig))


def test_every_figure_has_data_and_saves_png(tmp_path, checks) -> None:
    exp = _experiment()
    truth = np.linspace(0.0, 60.0, 11)
    figures = [fig4_output_vs_angle(exp), fig5_fine_output(truth, truth[:, None] + 0.1),
               error_vs_angle(exp)]
    for fig in figures:
        assert isinstance(fig, Figure) and checks.has_data(fig)
    path = tmp_path / "error.png"
    save_figure(figures[2], path)
    assert path.read_bytes()[:8] == PNG_MAGIC
    assert [p.name for p in tmp_path.iterdir()] == ["error.png"]


def test_error_by_estimator_shares_one_scale(checks) -> None:
    a, b = _experiment(), _experiment()
    fig = error_vs_angle_estimators({"centroid": a, "template": b})
    assert len(fig.axes) == 2 and checks.has_data(fig)
    checks.labelled(fig)
    assert fig.axes[0].get_ylim() == fig.axes[1].get_ylim()
    assert "centroid" in fig.axes[0].get_title() and "template" in fig.axes[1].get_title()
    with pytest.raises(ValueError):
        error_vs_angle_estimators({})


def test_monte_carlo_histogram_has_every_estimator() -> None:
    from validation.sensors import SensorMonteCarlo

    rng = np.random.default_rng(2)
    mcs = [SensorMonteCarlo(name, tuple(range(20)), 2 + rng.random(20), 2 + rng.random(20),
                            1 + 0.1 * rng.random(20)) for name in ("centroid", "template")]
    fig = monte_carlo_histogram(mcs)
    assert len(fig.axes) == 2
    for ax in fig.axes:
        assert len(ax.patches) == 2                      # one step histogram each
        labels = [t.get_text() for t in ax.get_legend().texts]
        assert any("centroid (20 sensors)" in t for t in labels)
