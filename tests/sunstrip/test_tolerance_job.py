"""The tolerance Monte Carlo's runner: rendered once, cached, the same on any worker count."""

import json

import numpy as np
import pytest

from scenes.load import load_scene
from sunstrip import tolerance_job
from sunstrip.tolerance_job import RESULTS, run_tolerance_monte_carlo

TINY = {"instruments": 3, "cal_count": 41, "test_count": 40, "realizations": 2}
ARRAYS = ("max_error_arcsec", "three_sigma_arcsec", "max_error_untruncated_arcsec",
          "partner_max_error_arcsec", "z")


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    cache = tmp_path_factory.mktemp("tolerance-serial")
    seen = []
    mc = run_tolerance_monte_carlo(load_scene("feng1987_mono"), cache, **TINY,
                                   progress=lambda done, total: seen.append((done, total)))
    return cache, mc, seen


def test_every_instrument_is_rendered_scored_and_cached(serial):
    cache, mc, seen = serial
    assert seen == [(1, 3), (2, 3), (3, 3)]
    records = [json.loads(p.read_text()) for p in sorted((cache / RESULTS).glob("*.json"))]
    assert sorted(r["index"] for r in records) == [0, 1, 2]
    assert all(r["meta"]["rendered"] for r in records)
    assert len(list(cache.glob("tol*-calibration-*"))) == len(list(cache.glob("tol*-test-*"))) == 3
    assert np.all(np.isfinite(mc.max_error_arcsec)) and np.all(mc.three_sigma_arcsec > 0)
    assert np.all(mc.max_error_untruncated_arcsec <= mc.max_error_arcsec)
    # instruments differ (geometry and sensor): no two score alike
    assert len(set(mc.max_error_arcsec)) == 3 and mc.estimator == "truncation_aware"


def test_two_workers_give_the_same_result_bit_for_bit(serial, tmp_path):
    _, mc, _ = serial
    two = run_tolerance_monte_carlo(load_scene("feng1987_mono"), tmp_path, **TINY, workers=2)
    for name in ARRAYS:
        assert np.array_equal(getattr(two, name), getattr(mc, name)), name
    assert two.instruments == mc.instruments
    assert two.shares.keys() == mc.shares.keys()


def test_a_rerun_renders_and_computes_nothing(serial, monkeypatch):
    import sunstrip.reproduce_plan as plan

    cache, mc, _ = serial

    def fail(*args, **kwargs):
        raise AssertionError("rendered or scored again on a warm cache")

    monkeypatch.setattr(plan, "run_render", fail)
    monkeypatch.setattr(tolerance_job, "compute_instrument", fail)
    again = run_tolerance_monte_carlo(load_scene("feng1987_mono"), cache, **TINY)
    for name in ARRAYS:
        assert np.array_equal(getattr(again, name), getattr(mc, name)), name


def test_more_realizations_rescore_the_cached_renders(serial, monkeypatch):
    import sunstrip.reproduce_plan as plan

    cache, mc, _ = serial

    def no_render(*args, **kwargs):
        raise AssertionError("rendered again")

    monkeypatch.setattr(plan, "run_render", no_render)
    more = run_tolerance_monte_carlo(load_scene("feng1987_mono"), cache,
                                     **(TINY | {"realizations": 3}))
    assert not np.array_equal(more.three_sigma_arcsec, mc.three_sigma_arcsec)
    assert len(list((cache / RESULTS).glob("*.json"))) == 6


def test_impossible_sizes_are_refused_before_any_render(tmp_path):
    for bad in ({"instruments": 0}, {"realizations": 1}, {"cal_count": 2}):
        with pytest.raises(ValueError):
            run_tolerance_monte_carlo(load_scene("feng1987_mono"), tmp_path, **(TINY | bad))
    assert not list(tmp_path.glob("tol*"))
