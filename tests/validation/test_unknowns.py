"""The paper's unknowns as a space: the design, a point's settings, the statistics."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest
from scipy.stats import qmc

from detector.model import delta_sigma, electrons_per_irradiance, peak_snr
from scenes.load import load_scene, replace
from validation import unknowns as un
from validation.unknowns_score import (
    aliases,
    conditional_holds,
    first_order_shares,
    row_statistics,
)

K = {name: k for k, name in enumerate(un.NAMES)}


@pytest.fixture(scope="module")
def scene():
    return load_scene("feng1987_mono")


def test_the_design_is_space_filling_and_the_same_every_time() -> None:
    u = un.design(64)
    assert u.shape == (64, len(un.UNKNOWNS)) and np.all((u >= 0) & (u < 1))
    assert np.array_equal(u, un.design(64))                     # bit for bit
    for col in u.T:                                             # one point per 1/64
        assert np.array_equal(np.sort((col * 64).astype(int)), np.arange(64))
    rng = np.random.default_rng(0)
    randoms = [qmc.discrepancy(rng.random(u.shape)) for _ in range(8)]
    assert qmc.discrepancy(u) < min(randoms)
    with pytest.raises(ValueError, match="power of 2"):
        un.design(48)


@pytest.mark.parametrize("levels", [2, 3, 4])
def test_levels_are_taken_equally_often(levels: int) -> None:
    for n in (16, 64):
        for col in un.design(n).T:
            label = un.level_index(col, levels)
            counts = np.bincount(label, minlength=levels)
            assert counts.max() - counts.min() <= (0 if n % levels == 0 else 1)
            # in the order of the coordinate: a level is a quantile bin
            order = label[np.argsort(col)]
            assert np.all(np.diff(order) >= 0)


def test_every_level_of_a_plan_gets_its_share_of_points(scene) -> None:
    levels = {"focal_length_fraction": (-0.005, 0.0, 0.005),
              "solar_distance_au": (0.983, 1.017), "source_spectrum": ("sun",)}
    points = un.make_points(scene, 64, levels)
    for name, chosen in levels.items():
        counts = Counter(p.values[name] for p in points)
        assert set(counts) == set(chosen)
        assert max(counts.values()) - min(counts.values()) <= 1
    # each point its own sensor and noise
    assert len({p.sensor_seed for p in points}) == 64
    assert len({p.noise_seeds for p in points}) == 64
    assert un.make_points(scene, 64, levels) == points
    with pytest.raises(ValueError, match="solar_distance_au"):
        un.make_points(scene, 4, {"solar_distance_au": (0.99,)})


def test_categorical_and_continuous_mapping() -> None:
    reading = un.unknown("prnu_reading")
    col = np.array([0.9, 0.05, 0.5, 0.7, 0.2, 0.35])
    assert un.column_values(reading, col) == ["peak_to_peak", "sigma", "max_deviation",
                                              "peak_to_peak", "sigma", "max_deviation"]
    pattern = un.unknown("prnu_pattern")
    assert un.column_values(pattern, np.array([0.8, 0.1, 0.6, 0.3])) == \
        ["odd_even+low_frequency", "white", "low_frequency", "odd_even"]
    th = un.unknown("threshold_fraction")
    assert un.column_values(th, np.array([0.0, 0.5])) == pytest.approx([0.02, 0.11])
    focal = un.unknown("focal_length_fraction")
    assert un.column_values(focal, np.array([0.6, 0.4]), (-0.005, 0.005)) == [0.005, -0.005]
    assert un.column_values(focal, np.array([0.1, 0.5, 0.9])) == [-0.005, 0.0, 0.005]


def _point(values: dict) -> un.Point:
    base = {u.name: (u.levels[0] if u.levels else u.low) for u in un.UNKNOWNS}
    return un.Point(0, (0.5,) * len(un.UNKNOWNS), base | values, 4242, (1, 2))


def test_a_render_level_lands_in_the_scene(scene) -> None:
    sc = replace(scene, un.render_updates(scene, (0.005, 0.983, "sun")))
    assert sc.lens.focal_length_mm == pytest.approx(scene.lens.focal_length_mm * 1.005)
    assert sc.lens.radius_mm == pytest.approx(scene.lens.radius_mm * 1.005)
    assert sc.sun.au == 0.983 and sc.source.kind == "sun"
    assert sc.sun.semidiameter_arcsec > scene.sun.semidiameter_arcsec
    lamp = replace(scene, un.render_updates(scene, (0.0, 1.017, "lamp_2856k")))
    sun = replace(scene, un.render_updates(scene, (0.0, 1.017, "sun")))
    assert lamp.source.kind == "collimator" and lamp.source_temperature_k == un.LAMP_K
    assert sun.source_temperature_k != un.LAMP_K
    # the lamp changes the spectrum alone: the same disc, profile and irradiance
    (r_lamp, a_lamp, e_lamp), (r_sun, a_sun, e_sun) = lamp.source_disc, sun.source_disc
    assert r_lamp == pytest.approx(r_sun, rel=1e-12) and a_lamp == a_sun
    assert e_lamp == pytest.approx(e_sun, rel=1e-12)


def test_a_point_lands_in_the_detector(scene) -> None:
    values = {"prnu_reading": "peak_to_peak", "prnu_pattern": "odd_even+low_frequency",
              "prnu_odd_even_fraction": 0.012, "prnu_gradient_fraction": 0.03,
              "full_well_e": 8e5, "read_noise_e": 180.0, "threshold_fraction": 0.05}
    peak = 0.05
    d = un.point_scene(scene, _point(values), peak).detector
    assert (d.prnu_reading, d.prnu_pattern) == ("peak_to_peak", "odd_even+low_frequency")
    assert (d.prnu_odd_even_fraction, d.prnu_gradient_fraction) == (0.012, 0.03)
    assert (d.full_well_e, d.read_noise_e, d.sensor_seed) == (8e5, 180.0, 4242)
    # the ADC's range follows the well as the preset's does
    p = scene.detector
    assert d.gain_e_per_dn / d.full_well_e == pytest.approx(p.gain_e_per_dn / p.full_well_e)
    # the exposure puts the preset's SNR rule in the peak pixel
    s_e = electrons_per_irradiance(d, scene.ccd, scene.sun.wavelength_nm) * peak
    assert peak_snr(d, s_e) == pytest.approx(1 / delta_sigma(d), rel=1e-9)
    # a pattern takes only the fractions it names
    one = un.point_scene(scene, _point(values | {"prnu_pattern": "odd_even"}), peak).detector
    assert one.prnu_pattern == "odd_even" and one.prnu_gradient_fraction == 0.0
    white = un.point_scene(scene, _point(values | {"prnu_pattern": "white"}), peak).detector
    assert white.prnu_odd_even_fraction == white.prnu_gradient_fraction == 0.0


def test_shares_find_the_one_input_a_function_depends_on() -> None:
    u = un.design(64)
    levels = {"source_spectrum": ("sun",)}
    y = 2.0 + 5.0 * u[:, K["threshold_fraction"]]
    s = first_order_shares(u, y, levels)
    assert "source_spectrum" not in s                        # one level: not varied
    # B equal-count bins of a uniform input keep 1 - 1 / B^2 of a linear effect's variance
    assert s["threshold_fraction"] > 0.9
    assert all(v < 0.1 for k, v in s.items() if k not in ("threshold_fraction", "remainder"))
    # a levelled input's bins are its levels
    y = un.level_index(u[:, K["prnu_reading"]], 3).astype(float)
    s = first_order_shares(u, y, levels)
    assert s["prnu_reading"] > 0.95 and s["remainder"] < 0.1


def test_row_statistics_and_the_holds_fraction() -> None:
    v = np.arange(1, 101) / 10
    s = row_statistics(v, -math.inf, 2.0)
    assert (s["median"], s["p5"], s["p95"]) == pytest.approx(tuple(np.percentile(v, (50, 5,
                                                                                      95))))
    assert s["holds_fraction"] == pytest.approx(0.20) and s["points"] == 100
    assert row_statistics(v)["holds_fraction"] is None      # the paper states nothing
    w = v.copy()
    w[0] = np.nan                                            # does not hold, not counted
    s = row_statistics(w, -math.inf, 2.0)
    assert s["holds_fraction"] == pytest.approx(0.19) and s["points"] == 99
    # one interval per point (the subdivision's pixel angle)
    lo = np.where(np.arange(100) < 50, 0.0, 100.0)
    assert row_statistics(v, lo, np.full(100, np.inf))["holds_fraction"] == 0.5


def test_conditional_holds_says_which_part_of_a_range() -> None:
    u = un.design(64)
    x = u[:, K["threshold_fraction"]]
    y = np.where(x < 0.5, 1.0, 3.0)
    parts = conditional_holds(u, y, y < 2, {"source_spectrum": ("sun",)}, 2)
    low, high = parts["threshold_fraction"]
    assert low["range"] == pytest.approx([0.02, 0.11]) and low["holds_fraction"] == 1.0
    assert high["range"] == pytest.approx([0.11, 0.20]) and high["holds_fraction"] == 0.0
    assert low["points"] == high["points"] == 32 and low["median"] == 1.0
    reading = parts["prnu_reading"]
    assert [p["level"] for p in reading] == list(un.unknown("prnu_reading").levels)
    assert sum(p["points"] for p in reading) == 64


def test_aliased_parts_are_named() -> None:
    u = un.design(16).copy()
    levels = {"source_spectrum": ("sun",)}
    k_th, k_rn, k_fw = K["threshold_fraction"], K["read_noise_e"], K["full_well_e"]
    u[:, k_rn] = 1 - u[:, k_th]                  # the same halves, the other way round
    found = aliases(u, levels, 2)
    assert "read_noise_e" in found["threshold_fraction"]
    assert "threshold_fraction" in found["read_noise_e"]
    halves = [tuple(u[:, k] < 0.5) for k in range(u.shape[1])]
    for a, twins in found.items():
        for b in twins:
            ha, hb = halves[K[a]], halves[K[b]]
            if a in un.NAMES and not un.unknown(a).levels and not un.unknown(b).levels:
                assert ha == hb or ha == tuple(not x for x in hb)
    u[:, k_fw] = np.roll(u[:, k_th], 1)          # another split: not an alias
    assert "full_well_e" not in aliases(u, levels, 2)["threshold_fraction"]


def test_every_unknown_has_a_range_a_reason_and_its_line_in_the_docs() -> None:
    from pathlib import Path

    docs = (Path(__file__).resolve().parents[2] / "docs" / "paper.md").read_text()
    for u in un.UNKNOWNS:
        assert u.reason and u.effect and u.key, u.name
        assert len(u.levels) >= 2 or (u.low is not None and u.low < u.high), u.name
        if u.levels and u.low is not None:
            assert (u.low, u.high) == (min(u.levels), max(u.levels)), u.name
        assert f"| `{u.name}` |" in docs, u.name
    assert un.RENDER_NAMES == ("focal_length_fraction", "solar_distance_au", "source_spectrum")
