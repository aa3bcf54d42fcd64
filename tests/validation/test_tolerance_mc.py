"""The tolerance Monte Carlo's pure parts: the draws, the scoring, the variance shares."""

import numpy as np
import pytest

from scenes.load import load_scene, replace
from validation import tolerance_mc as tmc
from validation.trade import analytic_strips

ZERO = {f"tolerances.{name}": 0.0 for name in tmc.GEOMETRIC_NAMES}
K = len(tmc.GEOMETRIC_NAMES)


@pytest.fixture(scope="module")
def preset():
    return load_scene("feng1987_mono")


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
    assert np.abs(np.corrcoef(z.T) - np.eye(K)).max() < 0.2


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
    z = rng.standard_normal((2000, K))
    y = 3 * z[:, 0] + z[:, 1] + 0.1 * rng.standard_normal(2000)
    s = tmc.variance_shares(z, y)
    assert s["lens_decentre_um"] == pytest.approx(0.9, abs=0.03)
    assert s["lens_tilt_deg"] == pytest.approx(0.1, abs=0.02)
    assert max(s[k] for k in tmc.GEOMETRIC_NAMES[2:]) < 0.01
    assert "sensor" not in s and s["remainder"] == pytest.approx(0.0, abs=0.04)


def test_given_data_shares_see_an_even_effect_and_not_noise():
    rng = np.random.default_rng(np.random.SeedSequence(2027))
    z = rng.standard_normal((2000, K))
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
    z = np.column_stack([g, rng.standard_normal((n, K - 1))])
    y = 2 * s + g + 0.5 * e
    # render j (geometry g_j) scored with the sensor of instrument j + 1
    partner = 2 * np.roll(s, -1) + g + 0.5 * e2
    shares = tmc.variance_shares(z, y, partner)
    assert shares["sensor"] == pytest.approx(4 / 5.25, abs=0.04)
    assert shares["lens_decentre_um"] == pytest.approx(1 / 5.25, abs=0.04)
    assert shares["remainder"] == pytest.approx(0.25 / 5.25, abs=0.06)


def test_too_few_instruments_give_nan_shares_not_numbers():
    z = np.zeros((3, K)) + np.arange(3)[:, None]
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


def test_a_radius_tolerance_alone_spreads_the_focal_length_as_asked(preset):
    sigma, n = 1e-3, 400
    only = replace(preset, ZERO | {"tolerances.lens_radius_fraction": sigma,
                                   "tolerances.sensor_draw": False})
    f0, r0 = preset.lens.focal_length_mm, preset.lens.radius_mm
    insts = tmc.draw_instruments(only, n)
    k = tmc.GEOMETRIC_NAMES.index("lens_radius_fraction")
    rel = np.array([i.updates["lens.focal_length_mm"] / f0 - 1 for i in insts])
    z = np.array([i.z[k] for i in insts])
    assert rel == pytest.approx(sigma * z, abs=1e-12)     # f' = f (1 + sigma z) at one melt
    # the spread asked: the sample's mean and rms within 4 of their standard errors
    assert abs(rel.mean()) < 4 * sigma / np.sqrt(n)
    assert abs(rel.std(ddof=1) / sigma - 1) < 4 / np.sqrt(2 * n)
    # what the render sees: the radius cut, and the CCD at that lens's own best focus
    sc = insts[0].scene(only)
    assert sc.lens.radius_mm / r0 - 1 == pytest.approx(sigma * z[0], rel=1e-9)
    assert sc.lens.melt_index_offset == 0 and sc.lens.center_thickness_mm == 4.0
    moved = sc.ccd_distance_mm - preset.ccd_distance_mm
    assert moved == pytest.approx(sigma * z[0] * f0, rel=0.01)


def test_a_melt_changes_the_focal_length_at_the_radius_cut(preset):
    sigma = 5e-4
    only = replace(preset, ZERO | {"tolerances.melt_index_offset": sigma,
                                   "tolerances.sensor_draw": False})
    n = preset.lens.design_index
    k = tmc.GEOMETRIC_NAMES.index("melt_index_offset")
    for inst in tmc.draw_instruments(only, 4):
        sc = inst.scene(only)
        dn = sigma * inst.z[k]
        assert sc.lens.melt_index_offset == pytest.approx(dn, rel=1e-12)
        assert sc.lens.radius_mm == pytest.approx(preset.lens.radius_mm, rel=1e-12)
        assert sc.lens.focal_length_mm == pytest.approx(
            preset.lens.focal_length_mm * (n - 1) / (n + dn - 1), rel=1e-12)
        lam = sc.sun.wavelength_nm
        assert sc.operating_index_at(lam) - preset.operating_index_at(lam) == pytest.approx(
            dn, rel=1e-9)


def test_the_lens_draws_repeat_and_leave_the_first_five_as_they_were(preset):
    a, b = tmc.draw_instruments(preset, 6), tmc.draw_instruments(preset, 6)
    assert a == b and [i.scene(preset) for i in a] == [i.scene(preset) for i in b]
    for inst in a:
        rng = np.random.default_rng(np.random.SeedSequence(0, spawn_key=(tmc.DRAW_KEY,
                                                                          inst.index)))
        assert inst.z[:5] == tuple(rng.standard_normal(5))
        sc = inst.scene(preset)
        k = tmc.GEOMETRIC_NAMES.index("center_thickness_mm")
        assert sc.lens.center_thickness_mm == pytest.approx(4.0 + 0.02 * inst.z[k])
    assert len({i.updates["lens.focal_length_mm"] for i in a}) == 6


def test_the_shares_and_the_report_list_the_lens_tolerances(preset):
    from types import SimpleNamespace

    from report import flight as flight_report

    insts = tmc.draw_instruments(preset, 60)
    k = tmc.GEOMETRIC_NAMES.index("lens_radius_fraction")
    y = 2.0 + 0.3 * np.array([i.z[k] for i in insts])   # the max error follows the radius
    scores = tuple(tmc.InstrumentScore(v, 1.0, v) for v in y)
    mc = tmc.tolerance_monte_carlo(insts, scores, scores)
    assert {"lens_radius_fraction", "melt_index_offset", "center_thickness_mm"} <= set(mc.shares)
    assert mc.dominant == "lens_radius_fraction"
    fr = SimpleNamespace(tolerance_monte_carlo=mc,
                         tolerance_sigma=preset.tolerances.model_dump())
    m = {"tolerance_monte_carlo": {"instruments": 60, "max_error_p50_arcsec": 2.0,
                                   "max_error_p95_arcsec": 2.5, "three_sigma_p50_arcsec": 1.0,
                                   "three_sigma_p95_arcsec": 1.0, "dominant": mc.dominant}}
    table = next(b for b in flight_report._tolerances(fr, m) if hasattr(b, "rows"))
    rows = {r[0]: r[1] for r in table.rows}
    assert rows["lens_radius_fraction"] == "0.0008" and rows["melt_index_offset"] == "0.0002"
    assert rows["center_thickness_mm"] == "0.02"
