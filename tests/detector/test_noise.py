"""detector.noise: the Box-Muller normal deviates and the per-block noise streams."""

import numpy as np
import pytest
from scipy import stats

from detector.noise import FRAME_BLOCK, block_generator, standard_normal

N = 2_000_000


@pytest.fixture(scope="module")
def deviates():
    return standard_normal(np.random.Generator(np.random.SFC64(12345)), N).astype(np.float64)


def test_moments_match_a_standard_normal(deviates):
    z = deviates
    assert z.dtype == np.float64 and z.shape == (N,)
    assert abs(z.mean()) < 4 / np.sqrt(N)
    assert abs(z.var() - 1) < 4 * np.sqrt(2 / N)
    assert abs(stats.skew(z)) < 4 * np.sqrt(6 / N)
    assert abs(stats.kurtosis(z)) < 4 * np.sqrt(24 / N)


def test_distribution_passes_kolmogorov_smirnov_and_tail_counts(deviates):
    assert stats.kstest(deviates, "norm").pvalue > 1e-3
    for k in (2.0, 3.0, 4.0):
        expected = N * 2 * stats.norm.sf(k)
        got = np.count_nonzero(np.abs(deviates) > k)
        assert abs(got - expected) < 5 * np.sqrt(expected), k
    assert np.abs(deviates).max() <= np.sqrt(66 * np.log(2)) + 1e-5


def test_box_muller_partners_and_neighbours_are_uncorrelated(deviates):
    h = N // 2
    a, b = deviates[:h], deviates[h:]
    bound = 4 / np.sqrt(h)
    assert abs(np.corrcoef(a, b)[0, 1]) < bound          # cos / sin partners
    assert abs(np.corrcoef(a**2, b**2)[0, 1]) < bound    # independent, not only uncorrelated
    assert abs(np.corrcoef(deviates[:-1], deviates[1:])[0, 1]) < 4 / np.sqrt(N)


def test_same_state_same_deviates_and_odd_lengths():
    a = standard_normal(block_generator(3, 1, 0), 7)
    b = standard_normal(block_generator(3, 1, 0), 7)
    assert a.dtype == np.float32 and a.shape == (7,) and np.array_equal(a, b)
    c = standard_normal(block_generator(3, 1, 1), 7)
    assert not np.array_equal(a, c)
    assert np.isfinite(standard_normal(block_generator(3, 2, 0), FRAME_BLOCK * 150)).all()


@pytest.mark.parametrize("n", [6, 7])
def test_out_receives_the_same_deviates(n):
    want = standard_normal(block_generator(5, 0), n)
    out = np.full(n, np.nan, np.float32)
    got = standard_normal(block_generator(5, 0), n, out=out)
    assert np.array_equal(out, want) and np.array_equal(got, want)
