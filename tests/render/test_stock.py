"""The stock ``path`` integrator and :class:`render.tracer.StripTracer` render the same strip.

Both see the preset's Sun at a stage angle of 0.3 deg. The stock baseline's noise is
estimated from independent seeds; the tracer's image is the deterministic grid's (no
render noise).
"""

from __future__ import annotations

import numpy as np

from render.stock import stock_path_strips
from render.tracer import StripTracer
from scenes.load import load_scene

ANGLE_RAD = np.deg2rad(0.3)
STOCK_SEEDS, STOCK_SPP = 16, 2048


def _power_and_centroid(strips: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame sum over pixels (W m^-2 nm^-1) and centroid sum(i v) / sum(v) (pixels)."""
    v = strips.astype(np.float64)
    power = v.sum(axis=1)
    return power, (v * np.arange(v.shape[1])).sum(axis=1) / power


def test_stock_path_agrees_with_strip_tracer():
    scene = load_scene("feng1987_mono")
    stock = stock_path_strips(scene, np.full(STOCK_SEEDS, ANGLE_RAD), spp=STOCK_SPP, seed=0)
    ours = StripTracer(scene).render(np.array([ANGLE_RAD]), np.arange(1))
    p_stock, c_stock = _power_and_centroid(stock)
    p_ours, c_ours = _power_and_centroid(ours)

    assert np.all(np.isfinite(stock)) and np.all(stock >= 0)
    assert abs(p_stock.mean() / p_ours[0] - 1.0) < 0.02

    se_stock = c_stock.std(ddof=1) / np.sqrt(STOCK_SEEDS)
    assert 0 < se_stock < 0.02, "the stock estimate is too noisy for the test to mean much"
    diff = c_stock.mean() - c_ours[0]
    assert abs(diff) < 4.0 * se_stock, (
        f"centroids differ by {diff:.4f} px (stock {c_stock.mean():.4f} +- {se_stock:.4f}, "
        f"ours {c_ours[0]:.4f})")

    # the profiles agree pixel by pixel within the stock estimate's noise
    mean, se = stock.mean(axis=0), stock.std(axis=0, ddof=1) / np.sqrt(STOCK_SEEDS)
    lit = mean > 0.05 * mean.max()
    chi2 = np.mean(((mean[lit] - ours[0][lit]) / se[lit]) ** 2)
    assert lit.sum() > 20 and chi2 < 2.5, f"profile chi^2 per pixel {chi2:.2f} over {lit.sum()}"
