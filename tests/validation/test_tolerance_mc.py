"""The tolerance Monte Carlo's pure parts: the draws, the scoring, the variance shares."""

import numpy as np
import pytest

from scenes.load import load_scene, replace
from validation import tolerance_mc as tmc
from validation.trade import analytic_strips

ZERO = {f"tolerances.{name}": 0.0 for name in tmc.GEOMETRIC_NAMES}


@pytest.fixture(scope="module")
def preset():
    return load_scene("feng1987")


def test_draws_are_reproducible_and_independent_of_n(preset):
    five = tmc.draw_instruments(preset, 5)
    assert tmc.draw_instruments(preset, 3) == five[:3]
    assert tmc.draw_instruments(preset, 5) == five
    assert [i.index for i in five] == list(range(5))
    other = tmc.draw_instruments(replace(preset, {"tolerances.seed": 1}), 3)
    assert all(a.z != b.z and a.noise_seeds != b.noise_seeds
               for a, b in zip(five, other, strict=False))
    assert len({i.sensor_seed for i in five}) == 5  # sensor_draw: a CCD each


def test_each_error_is_the_nominal_plus_sigma_times_its_draw(preset):
    tilted = replace(preset, {"misalignment.lens_tilt_deg": 0.2, "ccd.defocus_um": 30.0})
    tol = tilted.tolerances
    for inst in tmc.draw_instruments(tilted, 4):
        z = dict(zip(tmc.GEOMETRIC_NAMES, inst.z, strict=True))
        assert inst.updates["misalignment.lens_decentre_um"] == tol.lens_decentre_um * z[
            "lens_decentre_um"]
        assert inst.updates["misalignment.lens_tilt_deg"] == 0.2 + tol.lens_tilt_deg * z[
            "lens_tilt_deg"]
        assert inst.updates["ccd.defocus_um"] == 30.0 + tol.defocus_um * z["defocus_um"]
        sc = inst.scene(tilted)
        assert sc.misalignment.ccd_rotation_deg == tol.ccd_rotation_deg * z["ccd_rotation_deg"]
        assert sc.detector.sensor_seed == inst.sensor_seed != tilted.detector.sensor_seed


def test_the_draws_are_standard_normal(preset):
    z = np.array([i.z for i in tmc.draw_instruments(preset, 400)])
    assert np.abs(z.mean(axis=0)).max() < 4 / np.sqrt(400)  # 4 sigma of the mean
    assert np.abs(z.std(axis=0) - 1).max() < 0.15
    assert np.abs(np.corrcoef(z.T) - np.eye(5)).max() < 0.2


def test_zero_tolerances_without_sensor_draw_give_identical_instruments(preset):
    nominal = replace(preset, ZERO | {"tolerances.sensor_draw": False})
    scenes = [i.scene(nominal) for i in tmc.draw_instruments(nominal, 4)]
    assert all(sc == nominal for sc in scenes)


def test_score_is_fixed_by_its_seeds_and_the_partner_sensor_changes_it(preset):
    sc = replace(preset, {"sweep.count": 41})
    cal_rad = sc.sweep.angles_rad()
    test_rad = (cal_rad[1:] + cal_rad[:-1]) / 2
    cal, test = analytic_strips(sc, cal_rad), analytic_strips(sc, test_rad)
    a, b = tmc.draw_instruments(sc, 2)
    kw = {"realizations": 2, "noise_seeds": a.noise_seeds}
    one = tmc.score_instrument(cal, cal_rad, test, test_rad, a.scene(sc), **kw)
    assert one == tmc.score_instrument(cal, cal_rad, test, test_rad, a.scene(sc), **kw)
    assert 0 < one.max_error_untruncated_arcsec <= one.max_error_arcsec < 60
    assert 0 < one.three_sigma_arcsec < one.max_error_arcsec * 3
    swapped = tmc.score_instrument(cal, cal_rad, test, test_rad,
                                   tmc.partner_scene(a.scene(sc), b), **kw)
    assert swapped.max_error_arcsec != one.max_error_arcsec


def test_given_data_shares_recover_a_linear_model():
    """Y = 3 z1 + z2 + 0.1 e: shares 9 / 10.01 and 1 / 10.01; with B = 22 bins (n = 2000)
    a linear effect keeps 0.985 of its share, so 0.886 and 0.098 are expected."""
    rng = np.random.default_rng(np.random.SeedSequence(2026))
    z = rng.standard_normal((2000, 5))
    y = 3 * z[:, 0] + z[:, 1] + 0.1 * rng.standard_normal(2000)
    s = tmc.variance_shares(z, y)
    assert s["lens_decentre_um"] == pytest.approx(0.9, abs=0.03)
    assert s["lens_tilt_deg"] == pytest.approx(0.1, abs=0.02)
    assert max(s[k] for k in tmc.GEOMETRIC_NAMES[2:]) < 0.01
    assert "sensor" not in s and s["remainder"] == pytest.approx(0.0, abs=0.04)


def test_given_data_shares_see_an_even_effect_and_not_noise():
    rng = np.random.default_rng(np.random.SeedSequence(2027))
    z = rng.standard_normal((2000, 5))
    assert np.corrcoef(z[:, 4], z[:, 4] ** 2)[0, 1] == pytest.approx(0.0, abs=0.1)
    # a defocus acts evenly; z^2 spreads within the outermost bins (0.87 of it is seen)
    assert tmc.variance_shares(z, z[:, 4] ** 2)["defocus_um"] > 0.8
    noise = tmc.variance_shares(z, rng.standard_normal(2000))
    assert max(noise[k] for k in tmc.GEOMETRIC_NAMES) < 0.02  # bias-corrected


def test_pick_freeze_recovers_the_sensor_share():
    """Y_j = 2 s_j + g_j + e_j: the sensor's share is 4 / 5.25 = 0.762."""
    rng = np.random.default_rng(np.random.SeedSequence(2028))
    n = 2000
    s, g, e, e2 = rng.standard_normal((4, n))
    z = np.column_stack([g, rng.standard_normal((n, 4))])
    y = 2 * s + g + 0.5 * e
    # render j (geometry g_j) scored with the sensor of instrument j + 1
    partner = 2 * np.roll(s, -1) + g + 0.5 * e2
    shares = tmc.variance_shares(z, y, partner)
    assert shares["sensor"] == pytest.approx(4 / 5.25, abs=0.04)
    assert shares["lens_decentre_um"] == pytest.approx(1 / 5.25, abs=0.04)
    assert shares["remainder"] == pytest.approx(0.25 / 5.25, abs=0.06)


def test_too_few_instruments_give_nan_shares_not_numbers():
    z = np.zeros((3, 5)) + np.arange(3)[:, None]
    s = tmc.variance_shares(z, np.array([1.0, 2.0, 4.0]))
    assert all(np.isnan(s[k]) for k in tmc.GEOMETRIC_NAMES)
    assert np.isnan(tmc.pick_freeze_share([1.0, 2.0], [1.0, 2.0]))


def test_the_result_names_the_dominant_share_and_gives_percentiles(preset):
    insts = tmc.draw_instruments(preset, 40)
    z = np.array([i.z for i in insts])
    y = 2.0 + 0.5 * np.abs(z[:, 4])  # the max error grows with |defocus|
    scores = tuple(tmc.InstrumentScore(v, 1.0, v - 0.1) for v in y)
    mc = tmc.tolerance_monte_carlo(insts, scores, scores)  # the sensor changes nothing
    assert mc.dominant == "defocus_um"
    assert mc.percentile("max_error_arcsec", 50) == pytest.approx(np.median(y))
    assert mc.percentile("max_error_untruncated_arcsec", 95) == pytest.approx(
        np.percentile(y, 95) - 0.1)
    assert np.array_equal(mc.z, z) and mc.estimator == "truncation_aware"
