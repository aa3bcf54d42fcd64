"""Tests for validation.experiment.Experiment's figures beside the max error: the
percentile of |error|, the total rms and the systematic residual."""

from __future__ import annotations

import numpy as np
import pytest

from validation.experiment import Experiment


def _experiment(systematic: np.ndarray, sigma: float, k: int, seed: int = 0) -> Experiment:
    rng = np.random.default_rng(seed)
    n = systematic.size
    cal = systematic[:, None] + sigma * rng.standard_normal((n, k))
    truncated = np.zeros((n, k), bool)
    truncated[:5] = True
    return Experiment(np.linspace(-1.2, 1.2, n), cal.copy(), cal, truncated, 5.0, n)


def test_percentile_below_the_max_and_the_max_at_100() -> None:
    exp = _experiment(0.5 * np.sin(np.linspace(0, 20, 300)), 0.4, 4)
    p99 = exp.error_percentile(99.0)
    assert 0 < exp.error_percentile(50.0) < p99 < exp.max_error()
    assert exp.error_percentile(100.0) == exp.max_error()
    assert exp.error_percentile(99.0, whole_field=False) <= exp.max_error(whole_field=False)
    e = np.abs(exp.calibrated_arcsec.ravel())
    assert (e > p99).sum() == pytest.approx(0.01 * e.size, abs=1)


def test_systematic_rms_of_a_noise_free_sweep_is_its_rms() -> None:
    bias = 0.7 * np.cos(np.linspace(0, 9, 200))
    exp = _experiment(bias, 0.0, 3)
    assert exp.systematic_rms() == pytest.approx(np.sqrt(np.mean(bias**2)), rel=1e-12)
    assert exp.systematic_rms() == pytest.approx(exp.rms_error(), rel=1e-12)


def test_systematic_rms_decomposes_the_total() -> None:
    bias = 0.6 * np.sin(np.linspace(0, 30, 900))
    exp = _experiment(bias, 0.4, 4, seed=3)
    exp.calibrated_arcsec[10, 1] = np.nan                 # a missing strip: counts differ
    sys_rms, total = exp.systematic_rms(), exp.rms_error()
    assert sys_rms <= total
    # sum e^2 = sum_a n_a m_a^2 + the squared deviations about each angle's mean
    ok = np.isfinite(exp.calibrated_arcsec)
    n_a = ok.sum(axis=1)
    e = np.where(ok, exp.calibrated_arcsec, 0.0)
    m_a = e.sum(axis=1) / n_a
    within = (np.where(ok, e - m_a[:, None], 0.0) ** 2).sum()
    assert total**2 * n_a.sum() == pytest.approx(sys_rms**2 * n_a.sum() + within, rel=1e-12)
    # the mean of K realizations keeps sigma^2 / K of the noise
    expected = np.sqrt(np.mean(bias**2) + 0.4**2 / 4)
    assert sys_rms == pytest.approx(expected, rel=0.05)
    assert exp.systematic_rms(whole_field=False) <= exp.rms_error(whole_field=False)


def test_pure_noise_leaves_sigma_over_root_k() -> None:
    exp = _experiment(np.zeros(2000), 0.4, 16, seed=5)
    assert exp.systematic_rms() == pytest.approx(0.4 / 4, rel=0.05)
    assert exp.rms_error() == pytest.approx(0.4, rel=0.02)


def test_no_valid_strip_is_nan() -> None:
    exp = _experiment(np.zeros(10), 0.1, 2)
    exp.calibrated_arcsec[:] = np.nan
    assert np.isnan(exp.systematic_rms()) and np.isnan(exp.rms_error())
    assert np.isnan(exp.error_percentile(99.0))
