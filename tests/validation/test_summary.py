"""Tests for validation.summary's comparison table: one interval rule for the paper's
figures and their derived figures, and the "fitted" status."""

from __future__ import annotations

import math

import numpy as np
import pytest

from report.reproduce import _fmt
from validation.summary import (
    EXPOSURE_FITTED,
    FITTED,
    PAPER_DERIVED,
    PAPER_ROWS,
    _row,
    paper_agreement,
    paper_interval,
)

PIXEL_ARCSEC = 57.75


def _passes(key: str, value: float) -> bool:
    _, lo, hi = paper_interval(key, PIXEL_ARCSEC)
    return paper_agreement(value, lo, hi) is True


def test_stated_figures_keep_their_statement_interval() -> None:
    for key, stated in PAPER_ROWS.items():
        assert paper_interval(key, PIXEL_ARCSEC) == stated
    assert set(PAPER_DERIVED).isdisjoint(PAPER_ROWS)


def test_three_sigma_is_judged_by_three_times_the_sigma_interval() -> None:
    _, lo, hi = paper_interval("sigma", PIXEL_ARCSEC)
    stated, lo3, hi3 = paper_interval("three_sigma", PIXEL_ARCSEC)
    assert stated == PAPER_DERIVED["three_sigma"][0]
    assert (lo3, hi3) == pytest.approx((3 * lo, 3 * hi))
    # one measurement, one rule: a sigma s passes iff 3 s passes, on and off the edges
    grid = np.concatenate([np.linspace(0.2, 0.6, 401),
                           [lo, hi, lo * (1 - 1e-9), hi * (1 + 1e-9), lo * (1 + 1e-9)]])
    verdicts = [(_passes("sigma", s), _passes("three_sigma", 3 * s)) for s in grid]
    assert all(a == b for a, b in verdicts)
    assert any(a for a, _ in verdicts) and not all(a for a, _ in verdicts)


def test_subdivision_passes_iff_the_max_error_does() -> None:
    stated, lo, hi = paper_interval("subdivision", PIXEL_ARCSEC)
    assert stated == "30" and hi == math.inf
    assert lo == pytest.approx(PIXEL_ARCSEC / PAPER_ROWS["max_error"][2])
    for err in np.linspace(0.5, 4.0, 351):
        assert _passes("max_error", err) == _passes("subdivision", PIXEL_ARCSEC / err), err
    assert _passes("subdivision", PIXEL_ARCSEC / 1.9)
    assert not _passes("subdivision", PIXEL_ARCSEC / 2.86)


def test_fitted_status_inside_and_outside() -> None:
    assert paper_agreement(0.4, 0.35, 0.45, fitted=True) == FITTED
    assert paper_agreement(0.4, 0.35, 0.45) is True
    # a fitted row that misses is a miss, not "fitted"
    assert paper_agreement(0.5, 0.35, 0.45, fitted=True) is False
    assert paper_agreement(float("nan"), 0.35, 0.45) is False


def test_row_carries_the_fitted_reason_and_prints_it() -> None:
    fitted = _row("sigma", "sigma", 0.375, fitted=EXPOSURE_FITTED)
    predicted = _row("max", "max_error", 1.5)
    missed = _row("3 sigma", "three_sigma", 1.5, fitted=EXPOSURE_FITTED)
    assert fitted["vs_paper"] == FITTED and fitted["fitted"] == EXPOSURE_FITTED
    assert _fmt(fitted["vs_paper"]) == "fitted"
    assert predicted["vs_paper"] is True and predicted["fitted"] is None
    assert _fmt(predicted["vs_paper"]) == "yes"
    assert missed["vs_paper"] is False and _fmt(missed["vs_paper"]) == "**no**"
    assert missed["paper_tolerance"] == "1.05-1.35"
    sub = _row("subdivision", "subdivision", PIXEL_ARCSEC / 2.5, pixel_arcsec=PIXEL_ARCSEC)
    assert sub["vs_paper"] is False and sub["paper_tolerance"] == f">= {PIXEL_ARCSEC / 2:.4g}"
    plain = _row("p99", None, 1.7)
    assert plain["vs_paper"] is None and plain["paper"] is None
