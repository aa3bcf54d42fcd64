"""The detector model: fixed pattern, noise statistics, clipping, reproducibility, PTC."""

import numpy as np
import pytest

from detector.model import (
    ADC_HIGH,
    ADC_LOW,
    FULL_WELL,
    conversion,
    delta_sigma,
    electrons_per_irradiance,
    exposure_for_snr_ms,
    fixed_pattern,
    peak_snr,
    prnu_sigma,
    prnu_structure,
    signal_dn,
    signal_for_snr_e,
)
from detector.noise import FRAME_BLOCK, expose_block
from detector.ptc import flat_field_pairs, photon_transfer
from scenes.load import load_scene, replace


@pytest.fixture(scope="module")
def preset():
    return load_scene("feng1987_mono")


def _flat(scene, electrons):
    """Irradiance giving ``electrons`` mean photo-electrons per pixel (PRNU off)."""
    k = electrons_per_irradiance(scene.detector, scene.ccd, scene.sun.wavelength_nm)
    return np.full((1, scene.ccd.n_pixels), electrons / k, np.float32)


def test_prnu_map_has_unit_mean_and_the_asked_sigma(preset):
    det = replace(preset, {"detector.prnu_fraction": 0.1,
                             "detector.prnu_reading": "sigma"})
    prnu = fixed_pattern(det.detector, 20000).prnu
    n = prnu.size
    assert abs(prnu.mean() - 1.0) < 3 * 0.1 / np.sqrt(n)
    assert prnu.std(ddof=1) == pytest.approx(0.1, abs=3 * 0.1 / np.sqrt(2 * n))
    again = fixed_pattern(det.detector, 20000).prnu
    assert np.array_equal(prnu, again)  # one sensor instance per seed
    other = fixed_pattern(replace(det, {"detector.sensor_seed": 7}).detector, 20000).prnu
    assert abs(np.corrcoef(prnu, other)[0, 1]) < 0.05


def test_the_preset_puts_the_papers_delta_reading_in_its_peak_pixel(preset):
    """delta = 1/100 as a 3-sigma maximum: an rms of 1/300, an SNR of 300 at the peak."""
    scene = replace(preset, {"detector.prnu_fraction": 0.0, "detector.dark_current_e_per_s": 0.0})
    det = scene.detector
    # the preset's render peak on the axis, ~19.8 W m^-2 nm^-1 (tests/render checks the
    # exposure against a render)
    peak_e = electrons_per_irradiance(det, scene.ccd, scene.sun.wavelength_nm) * 19.8
    assert delta_sigma(det) == pytest.approx(1 / 300)
    assert peak_snr(det, peak_e) == pytest.approx(300, rel=0.01)
    assert signal_for_snr_e(det, 300) == pytest.approx(peak_e, rel=0.02)
    assert peak_e < 0.25 * det.full_well_e          # far from the well
    ms = exposure_for_snr_ms(det, scene.ccd, scene.sun.wavelength_nm, 19.8, 100)
    short = replace(scene, {"detector.exposure_time_ms": ms}).detector
    k = electrons_per_irradiance(short, scene.ccd, scene.sun.wavelength_nm)
    assert peak_snr(short, k * 19.8) == pytest.approx(100, rel=1e-9)


@pytest.mark.parametrize(("reading", "statistic"), [
    ("max_deviation", lambda m: np.abs(m - m.mean(1, keepdims=True)).max(1) / m.mean(1)),
    ("peak_to_peak", lambda m: np.ptp(m, axis=1) / m.mean(1))])
def test_a_datasheet_prnu_is_the_median_sensors_figure(preset, reading, statistic):
    """Over many sensors of 150 pixels, the median max deviation (or range) is the figure."""
    det = replace(preset, {"detector.prnu_reading": reading}).detector
    sigma = prnu_sigma(det, 150)
    assert sigma == pytest.approx(0.1 / {"max_deviation": 2.833, "peak_to_peak": 5.25}[reading],
                                  rel=0.01)
    maps = np.stack([fixed_pattern(replace(preset, {"detector.prnu_reading": reading,
                                                    "detector.sensor_seed": s}).detector,
                                   150).prnu for s in range(400)])
    # the median of 400 sensors' figure: within ~3 % (its spread is ~10 %, / sqrt(400) x 1.25)
    assert np.median(statistic(maps)) == pytest.approx(0.10, rel=0.03)
    assert prnu_sigma(replace(preset, {"detector.prnu_reading": "sigma"}).detector, 150) == 0.1


@pytest.mark.parametrize("electrons", [200.0, 3000.0, 15000.0])
def test_mean_and_variance_match_shot_read_and_quantisation(preset, electrons):
    scene = replace(preset, {"detector.prnu_fraction": 0.0, "detector.dark_current_e_per_s": 0.0})
    det = scene.detector
    conv = conversion(det, scene.ccd, scene.sun.wavelength_nm)
    dn, flags = expose_block(_flat(scene, electrons), conv, noise_seed=5, block=0,
                             realizations=400)
    x = dn.astype(float).ravel()
    n = x.size
    g = det.gain_e_per_dn
    mean = det.bias_dn + electrons / g
    var = (electrons + det.read_noise_e**2) / g**2 + 1 / 12
    assert not flags.any()
    assert abs(x.mean() - mean) < 4 * np.sqrt(var / n)
    assert x.var(ddof=1) == pytest.approx(var, abs=4 * var * np.sqrt(2 / n))


def test_poisson_mode_has_the_same_moments(preset):
    scene = replace(preset, {"detector.prnu_fraction": 0.0, "detector.dark_current_e_per_s": 0.0,
                             "detector.shot_noise": "poisson"})
    det = scene.detector
    conv = conversion(det, scene.ccd, scene.sun.wavelength_nm)
    dn, _ = expose_block(_flat(scene, 500.0), conv, noise_seed=1, block=0, realizations=400)
    x = dn.astype(float).ravel()
    var = (500.0 + det.read_noise_e**2) / det.gain_e_per_dn**2 + 1 / 12
    assert abs(x.mean() - det.bias_dn - 500.0 / det.gain_e_per_dn) < 4 * np.sqrt(var / x.size)
    assert x.var(ddof=1) == pytest.approx(var, abs=4 * var * np.sqrt(2 / x.size))


def test_paper_noise_is_white_with_sigma_delta_of_the_peak(preset):
    for reading, factor in (("sigma", 1.0), ("three_sigma", 1 / 3)):
        scene = replace(preset, {"detector.noise_model": "paper",
                                 "detector.paper_delta_reading": reading})
        conv = conversion(scene.detector, scene.ccd, scene.sun.wavelength_nm)
        profile = np.linspace(0, 19.8, scene.ccd.n_pixels, dtype=np.float32)[None]
        dn, _ = expose_block(profile, conv, noise_seed=2, block=0, realizations=2000)
        peak = signal_dn(profile, conv).max()
        sigma = dn.astype(float)[0].std(axis=0, ddof=1)
        expected = 0.01 * factor * peak
        assert np.median(sigma) == pytest.approx(np.hypot(expected, np.sqrt(1 / 12)), rel=0.05)
        assert sigma[5] == pytest.approx(sigma[-5], rel=0.15)  # the same in dark and bright


def test_full_well_and_adc_clip_and_flag_without_wrapping(preset):
    scene = replace(preset, {"detector.prnu_fraction": 0.0})
    conv = conversion(scene.detector, scene.ccd, scene.sun.wavelength_nm)
    dn, flags = expose_block(_flat(scene, 1e6), conv, noise_seed=0, block=0, realizations=3)
    assert (flags & FULL_WELL).all()
    assert dn.max() <= 2**12 - 1 and dn.min() > 4000  # stuck at full well, no wrap to 0

    # an ADC that saturates before the well (gain 1 e-/DN, 12 bits)
    small = replace(scene, {"detector.gain_e_per_dn": 1.0})
    conv = conversion(small.detector, small.ccd, small.sun.wavelength_nm)
    dn, flags = expose_block(_flat(small, 15000.0), conv, noise_seed=0, block=0, realizations=3)
    assert (dn == 4095).all() and (flags & ADC_HIGH).all() and not (flags & FULL_WELL).any()

    # a level below zero DN (no bias, strong read noise) clips at 0 and is flagged
    low = replace(scene, {"detector.bias_dn": 0.0, "detector.read_noise_e": 50.0})
    conv = conversion(low.detector, low.ccd, low.sun.wavelength_nm)
    dn, flags = expose_block(_flat(low, 0.0), conv, noise_seed=0, block=0, realizations=20)
    assert dn.min() == 0 and ((flags & ADC_LOW) > 0).sum() > 0
    assert (dn[(flags & ADC_LOW) > 0] == 0).all()


def test_same_seed_is_bit_identical_and_realizations_are_independent(preset):
    conv = conversion(preset.detector, preset.ccd, preset.sun.wavelength_nm)
    irr = np.tile(np.linspace(0, 20, preset.ccd.n_pixels, dtype=np.float32), (10, 1))
    a, fa = expose_block(irr, conv, noise_seed=11, block=3, realizations=4)
    b, fb = expose_block(irr, conv, noise_seed=11, block=3, realizations=4)
    assert np.array_equal(a, b) and np.array_equal(fa, fb)
    mean = signal_dn(irr, conv) + preset.detector.bias_dn
    resid = a.astype(float) - mean[:, None]
    r01 = np.corrcoef(resid[:, 0].ravel(), resid[:, 1].ravel())[0, 1]
    f01 = np.corrcoef(resid[0].ravel(), resid[1].ravel())[0, 1]
    assert abs(r01) < 4 / np.sqrt(resid[:, 0].size) and abs(f01) < 4 / np.sqrt(resid[0].size)
    assert not np.array_equal(a[:, 0], a[:, 1])
    other, _ = expose_block(irr, conv, noise_seed=12, block=3, realizations=1)
    assert not np.array_equal(other[:, 0], a[:, 0])


def test_a_frame_does_not_depend_on_the_block_length(preset):
    conv = conversion(preset.detector, preset.ccd, preset.sun.wavelength_nm)
    irr = np.tile(np.linspace(0, 20, preset.ccd.n_pixels, dtype=np.float32), (FRAME_BLOCK, 1))
    full, _ = expose_block(irr, conv, noise_seed=1, block=0, realizations=2)
    part, _ = expose_block(irr[:7], conv, noise_seed=1, block=0, realizations=2)
    assert np.array_equal(full[:7], part)


def test_photon_transfer_recovers_gain_and_read_noise(preset):
    for updates in ({}, {"detector.gain_e_per_dn": 2.0, "detector.read_noise_e": 25.0}):
        scene = replace(preset, updates)
        det = scene.detector
        conv = conversion(det, scene.ccd, scene.sun.wavelength_nm)
        dn, flags = flat_field_pairs(det, scene.ccd, scene.sun.wavelength_nm, conv, pairs=64)
        ptc = photon_transfer(dn, flags, det.bias_dn)
        assert ptc.gain_e_per_dn == pytest.approx(det.gain_e_per_dn, rel=0.03)
        assert ptc.read_noise_e == pytest.approx(det.read_noise_e, rel=0.03)
        assert (~ptc.used).any()  # the top levels clip and are left out


def _patterned(scene, pattern, odd_even=0.0, gradient=0.0, **more):
    return replace(scene, {"detector.prnu_pattern": pattern,
                           "detector.prnu_odd_even_fraction": odd_even,
                           "detector.prnu_gradient_fraction": gradient, **more}).detector


@pytest.mark.parametrize("seed, channel", [(1987, 0), (1987, 1), (0, 0), (2**62 + 5, 0)])
def test_the_white_default_draws_the_maps_of_before(preset, seed, channel):
    """The code path before the patterns existed, written out: the same maps, bit for bit."""
    det = replace(preset, {"detector.sensor_seed": seed}).detector
    assert det.prnu_pattern == "white" and prnu_structure(det, 150) is None
    key = (3, channel) if channel else (3,)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))
    prnu = np.clip(1.0 + prnu_sigma(det, 150) * rng.standard_normal(150), 0.0, None)
    dark = det.dark_current_e_per_s * det.exposure_time_ms * 1e-3 * np.clip(
        1.0 + det.dark_nonuniformity_sigma * rng.standard_normal(150), 0.0, None)
    got = fixed_pattern(det, 150, channel)
    assert np.array_equal(got.prnu, prnu) and np.array_equal(got.dark_e, dark)


def test_an_odd_even_pattern_has_the_asked_gain_difference(preset):
    n = 20000
    flat = _patterned(replace(preset, {"detector.prnu_fraction": 0.0}), "odd_even", 0.03)
    m = fixed_pattern(flat, n).prnu
    assert (m[1::2].mean() - m[::2].mean()) / m.mean() == pytest.approx(0.03, rel=1e-12)
    assert np.ptp(m[::2]) == np.ptp(m[1::2]) == 0          # nothing else without white
    # on the white map (rms 0.1 here): the difference of the two halves' means, within
    # 4 sigma (sigma = 0.1 x 2 / sqrt(n))
    det = _patterned(replace(preset, {"detector.prnu_reading": "sigma"}), "odd_even", 0.03)
    m = fixed_pattern(det, n).prnu
    assert abs((m[1::2].mean() - m[::2].mean()) / m.mean() - 0.03) < 4 * 0.1 * 2 / np.sqrt(n)
    # the structure draws nothing: the dark map and the white part are the seed's own
    white = replace(preset, {"detector.prnu_reading": "sigma"}).detector
    assert np.array_equal(fixed_pattern(det, n).dark_e, fixed_pattern(white, n).dark_e)
    assert np.array_equal(m, fixed_pattern(white, n).prnu * prnu_structure(det, n))


def test_a_low_frequency_pattern_has_the_asked_gradient(preset):
    n = 20000
    u = np.arange(n) / (n - 1)
    flat = _patterned(replace(preset, {"detector.prnu_fraction": 0.0}), "low_frequency",
                      gradient=-0.05)
    m = fixed_pattern(flat, n).prnu
    assert (m[-1] - m[0]) / m.mean() == pytest.approx(-0.05, rel=1e-12)
    assert np.polyfit(u, m, 1)[0] == pytest.approx(-0.05, rel=1e-9)    # linear, no more
    # with white noise of rms 0.1 the fitted slope's error is 0.1 sqrt(12 / n)
    det = _patterned(replace(preset, {"detector.prnu_reading": "sigma"}), "low_frequency",
                     gradient=-0.05)
    slope = np.polyfit(u, fixed_pattern(det, n).prnu, 1)[0]
    assert abs(slope + 0.05) < 4 * 0.1 * np.sqrt(12 / n)
    both = _patterned(preset, "odd_even+low_frequency", 0.02, -0.05)
    g = prnu_structure(both, n)
    assert g.mean() == pytest.approx(1 + 0.02 * -0.05 / (4 * (n - 1)), rel=1e-12)


def test_a_sensor_populations_patterned_maps_repeat_bit_for_bit(preset):
    from validation.sensors import SENSOR_KEY, derived_seed

    det = _patterned(preset, "odd_even+low_frequency", 0.02, 0.03)
    seeds = [derived_seed(det.sensor_seed, SENSOR_KEY, j) for j in range(6)]

    def maps():
        return [fixed_pattern(replace(preset, {
            "detector.sensor_seed": s, "detector.prnu_pattern": det.prnu_pattern,
            "detector.prnu_odd_even_fraction": 0.02,
            "detector.prnu_gradient_fraction": 0.03}).detector, 150).prnu for s in seeds]

    first, again = maps(), maps()
    assert all(np.array_equal(a, b) for a, b in zip(first, again, strict=True))
    # each sensor its own white part over the one structure
    white = np.stack(first) / prnu_structure(det, 150)
    assert np.abs(np.corrcoef(white) - np.eye(6)).max() < 0.35
