"""Scene files: the preset resolves to the paper's sensor; bad values get one clear line."""

import math

import pytest

from scenes import optics, sun
from scenes.load import (
    PRESET_DIR,
    SceneError,
    config_hash,
    load_scene,
    presets,
    replace,
    scene_from_dict,
    scene_inputs,
)


@pytest.fixture(scope="module")
def preset():
    return load_scene("feng1987_mono")


def test_preset_is_the_papers_sensor(preset):
    assert "feng1987_mono" in presets()
    assert preset.ccd.n_pixels == 150 and preset.ccd.pitch_um == 27.0
    assert preset.lens.focal_length_mm == 96.43
    assert preset.pixel_angle_arcsec == pytest.approx(57.75, abs=0.01)
    field_deg = math.degrees(preset.ccd.n_pixels * preset.pixel_angle_arcsec * sun.ARCSEC)
    assert field_deg == pytest.approx(2.4, abs=0.01)
    assert preset.sun.semidiameter_arcsec == pytest.approx(959.63)
    assert preset.sweep.count >= 900
    assert preset.sweep.start_deg == -1.2 and preset.sweep.stop_deg == 1.2


def test_lens_radius_follows_from_focal_length_and_sellmeier(preset):
    n = optics.sellmeier_index(preset.lens.design_wavelength_nm)
    assert preset.lens.radius_mm == pytest.approx(96.43 * (n - 1), rel=1e-12)
    assert optics.sellmeier_index(587.5618) == pytest.approx(1.5168, abs=1e-4)  # n_d


def test_best_focus_is_inside_paraxial_focus(preset):
    n = preset.lens.index_at(preset.sun.wavelength_nm)
    paraxial = optics.paraxial_back_focal_distance_mm(96.43, preset.lens.center_thickness_mm, n)
    assert 0 < paraxial - preset.ccd_distance_mm < 0.5
    small = replace(preset, {"lens.aperture_mm": 0.2})
    assert small.ccd_distance_mm == pytest.approx(paraxial, abs=1e-3)


def test_spherical_aberration_grows_as_aperture_squared():
    r, t, n = 50.0, 4.0, 1.5
    paraxial = optics.paraxial_back_focal_distance_mm(r / (n - 1), t, n)
    shift = [paraxial - optics.best_focus_distance_mm(r, t, d, n) for d in (4.0, 8.0)]
    assert shift[1] / shift[0] == pytest.approx(4.0, rel=0.05)


def test_dump_is_resolved_and_round_trips(preset):
    again = scene_from_dict(scene_inputs(preset))
    assert again == preset
    assert config_hash(again) == config_hash(preset)
    dumped = preset.model_dump()
    assert "radius_mm" in dumped["lens"] and "ccd_distance_mm" in dumped


def test_hash_ignores_name_but_not_physics(preset):
    assert config_hash(replace(preset, {"name": "other"})) == config_hash(preset)
    assert config_hash(replace(preset, {"ccd.pitch_um": 26.0})) != config_hash(preset)


@pytest.mark.parametrize(("update", "names"), [
    ({"ccd.pitch_um": -27.0}, "ccd.pitch_um"),
    ({"lens.center_thickness_mm": 0.2}, "lens.center_thickness_mm"),
    ({"lens.aperture_mm": 120.0}, "lens.aperture_mm"),
    ({"sweep.stop_deg": 95.0}, "sweep.stop_deg"),
    ({"sweep.start_deg": -90.0}, "sweep.start_deg"),
    ({"ccd.n_pixels": "150"}, "ccd.n_pixels"),
    ({"ccd.n_pixels": 150.5}, "ccd.n_pixels"),
    ({"lens.segments": 16}, "lens.segments"),
    ({"sun.limb_darkening": "quadratic"}, "sun.limb_darkening"),
    ({"sun.wavelength_nm": 300.0}, "sun.wavelength_nm"),
    ({"render.spp": 0}, "render.spp"),
])
def test_impossible_values_are_refused_in_one_line(preset, update, names):
    with pytest.raises(SceneError) as err:
        replace(preset, update)
    message = str(err.value)
    assert names in message and "\n" not in message


def test_unknown_and_missing_keys(tmp_path, preset):
    text = (tmp_path / "x.toml")
    data = scene_inputs(preset)
    data["ccd"]["pich_um"] = 27.0
    with pytest.raises(SceneError, match=r"ccd\.pich_um: unknown key"):
        scene_from_dict(data, source=str(text))
    data = scene_inputs(preset)
    del data["lens"]["focal_length_mm"]
    with pytest.raises(SceneError, match=r"lens\.focal_length_mm: required key is missing"):
        scene_from_dict(data)


def test_file_errors_name_the_file(tmp_path):
    with pytest.raises(SceneError, match="no such scene file"):
        load_scene(tmp_path / "absent.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[lens\nfocal_length_mm = 1")
    with pytest.raises(SceneError, match=r"bad\.toml: not valid TOML"):
        load_scene(bad)


def test_neckel_labs_interpolates_between_nodes():
    a = sun.neckel_labs_coefficients(559.95)
    b = sun.neckel_labs_coefficients(700.875)
    mid = sun.neckel_labs_coefficients((559.95 + 700.875) / 2)
    assert mid == pytest.approx([(x + y) / 2 for x, y in zip(a, b, strict=True)])
    assert sum(a) == pytest.approx(1.0, abs=1e-4)  # I(mu=1)/I(1) = 1


def test_central_radiance_integrates_to_the_irradiance():
    import numpy as np

    r = sun.semidiameter_rad(1.0)
    coeffs = sun.neckel_labs_coefficients(700.875)
    l0 = sun.central_radiance(1.0, r, coeffs)
    rho = np.linspace(0, r, 200001)
    integrand = l0 * sun.limb_intensity(sun.mu_of_angle(rho, r), coeffs) * np.cos(rho) \
        * np.sin(rho) * 2 * np.pi
    assert np.trapezoid(integrand, rho) == pytest.approx(1.0, rel=1e-6)


def test_solar_distance_from_the_date(preset):
    peri = replace(preset, {"sun.date": "2026-01-03"})
    aph = replace(preset, {"sun.date": "2026-07-04"})
    assert peri.sun.au == pytest.approx(0.98329, abs=2e-4)
    assert aph.sun.au == pytest.approx(1.01671, abs=2e-4)
    assert peri.sun.semidiameter_arcsec == pytest.approx(959.63 / peri.sun.au, rel=1e-6)
    assert peri.sun.spectral_irradiance_w_m2_nm == pytest.approx(1.42 / peri.sun.au**2)
    with pytest.raises(SceneError, match="not both"):
        replace(preset, {"sun.date": "2026-01-03", "sun.distance_au": 1.0})
    with pytest.raises(SceneError, match=r"sun\.date"):
        replace(preset, {"sun.date": "2026-13-03"})


FLOATS = ["lens.length_mm", "lens.focal_length_mm", "lens.center_thickness_mm",
          "lens.aperture_mm", "sun.spectral_irradiance_1au_w_m2_nm", "detector.read_noise_e",
          "stray.ccd_reflectance", "sweep.stop_deg"]


@pytest.mark.parametrize("key", FLOATS)
@pytest.mark.parametrize("value", [math.inf, -math.inf, math.nan])
def test_no_float_of_a_scene_is_infinite_or_nan(preset, key, value):
    with pytest.raises(SceneError) as err:
        replace(preset, {key: value})
    assert key in str(err.value) and "\n" not in str(err.value)


def test_an_inf_in_a_toml_file_is_refused_before_any_render(tmp_path):
    text = (PRESET_DIR / "feng1987_mono.toml").read_text()
    path = tmp_path / "bad.toml"
    path.write_text(text.replace("[lens]\n", "[lens]\nlength_mm = inf\n", 1).replace(
        "\nlength_mm = 20.0", "\n# length_mm", 1))
    with pytest.raises(SceneError, match=r"lens\.length_mm: "):
        load_scene(path)

def test_every_float_field_has_a_finite_upper_and_lower_bound():
    import typing

    import annotated_types
    from pydantic import BaseModel

    from scenes import schema

    for model in vars(schema).values():
        if not (isinstance(model, type) and issubclass(model, BaseModel)):
            continue
        for name, field in model.model_fields.items():
            args = getattr(field.annotation, "__args__", ())
            metadata = field.metadata
            if args and typing.get_origin(field.annotation) is tuple:   # bounded items
                metadata = getattr(args[0], "__metadata__", ())
                metadata = [m for f in metadata for m in getattr(f, "metadata", [f])]
                args = typing.get_args(args[0])[:1]
            if float not in (field.annotation, *args):
                continue
            kinds = {type(m) for m in metadata}
            assert kinds & {annotated_types.Gt, annotated_types.Ge}, f"{model.__name__}.{name}"
            assert kinds & {annotated_types.Lt, annotated_types.Le}, f"{model.__name__}.{name}"


def test_tolerances_default_to_a_precision_head_and_leave_the_render_hash(preset):
    from scenes.schema import Tolerances

    assert preset.tolerances == Tolerances()
    assert preset.tolerances.lens_decentre_um > 0 and preset.tolerances.sensor_draw
    wide = replace(preset, {"tolerances.lens_decentre_um": 50.0, "tolerances.seed": 3})
    assert wide.tolerances.lens_decentre_um == 50.0
    assert config_hash(wide) == config_hash(preset)  # a population, not this render


@pytest.mark.parametrize("key, value", [
    ("tolerances.lens_decentre_um", -1.0), ("tolerances.lens_tilt_deg", 2.0),
    ("tolerances.ccd_tilt_deg", math.inf), ("tolerances.ccd_rotation_deg", math.nan),
    ("tolerances.defocus_um", 1e4), ("tolerances.seed", -1), ("tolerances.sensor_draw", 1)])
def test_bad_tolerances_name_the_key(preset, key, value):
    with pytest.raises(SceneError) as err:
        replace(preset, {key: value})
    assert key in str(err.value) and "\n" not in str(err.value)


def test_the_preset_file_documents_every_tolerance():
    from scenes.schema import Tolerances

    text = (PRESET_DIR / "feng1987_mono.toml").read_text()
    assert "# [tolerances]" in text
    for name, field in Tolerances.model_fields.items():
        assert f"# {name} = " in text, name
        assert str(field.default).lower() in text.split(f"# {name} = ")[1].split()[0]


@pytest.mark.parametrize("updates, key", [
    ({"detector.prnu_pattern": "odd_even"}, "detector.prnu_odd_even_fraction"),
    ({"detector.prnu_pattern": "odd_even+low_frequency",
      "detector.prnu_odd_even_fraction": 0.01}, "detector.prnu_gradient_fraction"),
    ({"detector.prnu_gradient_fraction": 0.02}, "detector.prnu_gradient_fraction"),
    ({"detector.prnu_pattern": "odd_even", "detector.prnu_odd_even_fraction": 0.3},
     "detector.prnu_odd_even_fraction"),
    ({"detector.prnu_pattern": "stripes"}, "detector.prnu_pattern"),
    ({"lens.melt_index_offset": 0.02}, "lens.melt_index_offset")])
def test_bad_prnu_patterns_and_melts_name_the_key(preset, updates, key):
    with pytest.raises(SceneError) as err:
        replace(preset, updates)
    assert key in str(err.value) and "\n" not in str(err.value)
    assert preset.detector.prnu_pattern == "white" and preset.lens.melt_index_offset == 0


def test_a_melts_index_sets_the_radius_cut_for_the_focal_length(preset):
    melt = replace(preset, {"lens.melt_index_offset": 5e-4})
    n = optics.sellmeier_index(preset.lens.design_wavelength_nm) + 5e-4
    assert melt.lens.radius_mm == pytest.approx(96.43 * (n - 1), rel=1e-12)
    lam = preset.sun.wavelength_nm
    assert melt.operating_index_at(lam) - preset.operating_index_at(lam) == pytest.approx(
        5e-4, rel=1e-9)
