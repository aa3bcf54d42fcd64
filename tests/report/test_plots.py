"""Tests for report.plots: the strip-stack figure and atomic PNG saving."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from report.plots import save_figure, strips_figure

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _sweep(n_rows: int = 61, n_pixels: int = 150) -> tuple[np.ndarray, np.ndarray]:
    """A synthetic sweep: a Gaussian band whose centre moves linearly with the stage angle."""
    angle_deg = np.linspace(-30.0, 30.0, n_rows)
    centre = 75.0 + 2.0 * angle_deg
    pixel = np.arange(n_pixels)
    irradiance = np.exp(-0.5 * ((pixel[None, :] - centre[:, None]) / 3.0) ** 2)
    return irradiance.astype(np.float32), angle_deg


def _legend_labels(fig: Figure) -> list[str]:
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    return [text.get_text() for legend in legends for text in legend.get_texts()]


def test_strips_figure_layout() -> None:
    irradiance, angle_deg = _sweep()
    fig = strips_figure(irradiance, angle_deg, title="sweep")
    assert isinstance(fig, Figure)
    assert len(fig.axes) >= 3  # image, colorbar, profiles
    image_ax = fig.axes[0]
    (image,) = image_ax.get_images()
    assert image.get_extent() == pytest.approx([-0.5, 149.5, -30.5, 30.5])  # 1 deg rows
    assert image_ax.get_ylabel() == "stage angle [deg]"
    assert any(ax.get_ylabel() == "W m^-2 nm^-1" for ax in fig.axes)  # colorbar label
    assert _legend_labels(fig) == ["-30.00 deg", "-15.00 deg", "0.00 deg", "15.00 deg",
                                   "30.00 deg"]
    assert fig.get_suptitle() == "sweep"


def test_strips_figure_custom_rows_and_units() -> None:
    irradiance, angle_deg = _sweep()
    fig = strips_figure(irradiance, angle_deg, profile_rows=[10], units="counts")
    assert _legend_labels(fig) == ["-20.00 deg"]
    assert any(ax.get_ylabel() == "irradiance [counts]" for ax in fig.axes)


def test_strips_figure_few_rows() -> None:
    irradiance, angle_deg = _sweep(n_rows=2)
    fig = strips_figure(irradiance, angle_deg)
    assert _legend_labels(fig) == ["-30.00 deg", "30.00 deg"]


@pytest.mark.parametrize(
    ("irradiance", "angle_deg", "rows", "match"),
    [
        (np.zeros(5), np.zeros(5), None, "2-D"),
        (np.zeros((4, 5)), np.zeros(5), None, "stage_angle_deg"),
        (np.zeros((4, 5)), np.zeros(4), [4], "profile_rows"),
        (np.zeros((4, 5)), np.zeros(4), [-1], "profile_rows"),
    ],
)
def test_strips_figure_bad_inputs(irradiance, angle_deg, rows, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        strips_figure(irradiance, angle_deg, profile_rows=rows)


def test_save_figure_writes_png(tmp_path: Path) -> None:
    path = tmp_path / "strips.png"
    save_figure(strips_figure(*_sweep()), path)
    assert path.read_bytes().startswith(PNG_MAGIC)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["strips.png"]


def test_failed_save_leaves_target_untouched(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / "strips.png"
    path.write_bytes(b"old figure")

    def failing_replace(src, dst):
        raise OSError("simulated rename failure")

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(OSError, match="simulated"):
        save_figure(strips_figure(*_sweep()), path)
    assert path.read_bytes() == b"old figure"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["strips.png"]
