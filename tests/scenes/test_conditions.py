"""The operating point: the lab's air, the sensor's temperature, the source section."""

import numpy as np
import pytest

from render.lens import lens_geometry
from scenes import air, optics, thermal
from scenes.load import SceneError, load_scene, replace


def test_ciddor_matches_the_published_standard_air_refractivity():
    # Ciddor (1996) eq. (1): standard dry air (15 C, 101325 Pa, 450 ppm CO2) at 632.8 nm,
    # (n - 1) = 2.76534e-4 as tabulated (refractiveindex.info, "Ciddor 1996"); the full
    # model must reduce to it through the BIPM density at the standard conditions
    n = air.ciddor_index(632.8, temperature_c=15.0, pressure_pa=101325.0,
                         humidity_percent=0.0, co2_ppm=450.0)
    assert abs((n - 1) - 2.76534e-4) < 1e-7


@pytest.mark.parametrize("t_c, p_pa, rh", [(20.0, 101325.0, 50.0), (25.0, 95000.0, 30.0),
                                           (10.0, 101325.0, 80.0)])
def test_ciddor_and_the_modified_edlen_equation_agree_in_a_lab(t_c, p_pa, rh):
    # two independent formulas: NIST quotes agreement to a few parts in 1e8 near 20 C
    for lam in (500.0, 633.0, 700.875, 900.0):
        assert abs(air.ciddor_index(lam, t_c, p_pa, rh) - air.edlen_index(lam, t_c, p_pa, rh)) \
            < 3e-8


def test_saturation_vapour_pressure_at_20_c():
    assert air.saturation_vapour_pressure_pa(20.0) == pytest.approx(2339.3, abs=0.5)


def _traced_defocus_mm(scene):
    """CCD distance minus the exact-trace best focus of the lens the renderer builds."""
    g = lens_geometry(scene)
    n = scene.operating_index_at(scene.sun.wavelength_nm)
    return g.flat_z_mm - optics.best_focus_distance_mm(g.radius_mm, g.thickness_mm,
                                                       g.aperture_mm, n)


def test_a_20_k_step_moves_the_focus_by_the_expansion_of_housing_and_lens(monkeypatch):
    # the glass's index held: what moves is the housing (CCD) and the scaled lens
    monkeypatch.setitem(thermal.DN_DT, "N-BK7", (0.0,) * 5 + (0.17,))
    preset = load_scene("feng1987_mono")
    warm = replace(preset, {"thermal.temperature_c": 40.0})
    moved_um = (_traced_defocus_mm(warm) - _traced_defocus_mm(preset)) * 1e3
    d = preset.ccd_distance_mm
    bfd = optics.best_focus_distance_mm(preset.lens.radius_mm, preset.lens.center_thickness_mm,
                                        preset.lens.aperture_mm,
                                        preset.lens.index_at(preset.sun.wavelength_nm))
    predicted_um = 20.0 * (thermal.HOUSING_CTE_PER_K["aluminium_6061"] * d
                           - thermal.GLASS_CTE_PER_K["N-BK7"] * bfd) * 1e3
    assert moved_um == pytest.approx(predicted_um, rel=0.05)
    # the housing alone: CTE x length
    monkeypatch.setitem(thermal.GLASS_CTE_PER_K, "N-BK7", 0.0)
    warm = replace(preset, {"thermal.temperature_c": 40.0})
    housing_um = (_traced_defocus_mm(warm) - _traced_defocus_mm(preset)) * 1e3
    assert housing_um == pytest.approx(20.0 * 23.6e-6 * d * 1e3, rel=0.05)


def test_dn_dt_moves_the_focus_by_f_dn_over_n_minus_1(monkeypatch):
    monkeypatch.setitem(thermal.GLASS_CTE_PER_K, "N-BK7", 0.0)
    monkeypatch.setitem(thermal.HOUSING_CTE_PER_K, "aluminium_6061", 0.0)
    preset = load_scene("feng1987_mono")
    warm = replace(preset, {"thermal.temperature_c": 40.0})
    lam = preset.sun.wavelength_nm
    n0 = preset.operating_index_at(lam)
    dn = warm.operating_index_at(lam) - n0
    assert dn > 0     # N-BK7's index rises with temperature
    focus_um = (_traced_defocus_mm(preset) - _traced_defocus_mm(warm)) * 1e3
    predicted_um = -preset.lens.focal_length_mm * dn / (n0 - 1) * 1e3
    assert focus_um == pytest.approx(predicted_um, rel=0.05)


def test_schott_dn_dt_of_n_bk7_is_about_1e_6_per_kelvin():
    # SCHOTT's data sheet: dn_abs/dT of N-BK7 at 20-40 C is 1.1e-6 (1060 nm) ... 2.4e-6
    # (436 nm) per K
    n = optics.sellmeier_index(700.0)
    rate = thermal.delta_index_abs("N-BK7", 700.0, n, 30.0) / 10.0
    assert 1.0e-6 < rate < 2.4e-6


def test_dark_current_doubles_every_six_to_nine_kelvin_near_room_temperature():
    assert 6.0 < thermal.dark_doubling_k(20.0) < 9.0
    assert thermal.dark_current_ratio(20.0) == pytest.approx(1.0)
    preset = load_scene("feng1987_mono")
    warm = replace(preset, {"thermal.temperature_c": 20.0 + thermal.dark_doubling_k(20.0)})
    ratio = warm.operating_detector.dark_current_e_per_s / preset.detector.dark_current_e_per_s
    assert ratio == pytest.approx(2.0, rel=1e-3)
    assert warm.operating_detector.prnu_fraction == preset.detector.prnu_fraction


def test_the_build_temperature_changes_nothing():
    preset = load_scene("feng1987_mono")
    assert preset.operating_detector is preset.detector
    assert preset.operating_ccd_distance_mm == preset.ccd_distance_mm
    assert preset.operating_index_at(600.0) == preset.lens.index_at(600.0)


def test_air_lengthens_the_focal_length_as_its_index_predicts():
    preset = load_scene("feng1987_mono")
    lab = replace(preset, {"source.medium": "air"})
    lam = preset.sun.wavelength_nm
    n_air = air.ciddor_index(lam)
    assert lab.operating_index_at(lam) == pytest.approx(preset.operating_index_at(lam) / n_air,
                                                        rel=1e-12)
    f_lab = lens_geometry(lab).radius_mm / (lab.operating_index_at(lam) - 1)
    assert (f_lab - preset.lens.focal_length_mm) * 1e3 == pytest.approx(
        preset.lens.focal_length_mm * (n_air - 1) * lab.operating_index_at(lam)
        / (preset.operating_index_at(lam) - 1) * 1e3, rel=0.01)


@pytest.mark.parametrize("updates, field", [
    ({"source.diameter_arcsec": 1000.0}, "source.diameter_arcsec"),
    ({"source.lamp_temperature_k": 2800.0}, "source.lamp_temperature_k"),
    ({"source.kind": "collimator", "source.profile_coefficients": [0.4, 0.6]},
     "source.profile_coefficients"),
    ({"source.kind": "collimator", "source.profile": "polynomial",
      "source.profile_coefficients": [1.5, -1.0]}, "source.profile_coefficients"),
    ({"source.medium": "water"}, "source.medium"),
    ({"source.air_pressure_pa": 1e9}, "source.air_pressure_pa"),
    ({"thermal.temperature_c": float("nan")}, "thermal.temperature_c"),
    ({"thermal.housing_material": "wood"}, "thermal.housing_material"),
])
def test_bad_conditions_are_one_line_naming_the_field(updates, field):
    with pytest.raises(SceneError, match=field.replace(".", r"\.")) as err:
        replace(load_scene("feng1987_mono"), updates)
    assert "\n" not in str(err.value)


def test_a_polynomial_profile_is_kept():
    sc = replace(load_scene("feng1987_mono"), {"source.kind": "collimator",
                                          "source.profile": "polynomial",
                                          "source.profile_coefficients": [0.4, 0.6]})
    assert sc.source.profile_coefficients == (0.4, 0.6)
    assert sc.source_semidiameter_arcsec == pytest.approx(959.63)
    assert np.isclose(sc.source_temperature_k, 3000.0)
