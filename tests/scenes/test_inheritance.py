"""Scene files that start from another (``base = "feng1987"`` and the changed keys), and
unknown keys named even where a required key is missing."""

from pathlib import Path

import pytest

from scenes import presets as light_presets
from scenes.load import (
    PRESET_DIR,
    SceneError,
    config_hash,
    load_scene,
    merge,
    presets,
    replace,
    scene_from_dict,
    scene_inputs,
)
from validation.trade_schema import StudyError, plan_study


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_a_scene_is_a_preset_and_only_the_keys_it_changes(tmp_path):
    mine = load_scene(_write(tmp_path / "pitch20.toml",
                             'base = "feng1987"\n[ccd]\npitch_um = 20.0\n'))
    preset = load_scene("feng1987")
    assert mine == replace(preset, {"ccd.pitch_um": 20.0, "name": "pitch20",
                                    "description": mine.description})
    # the table merges key by key: the CCD's other keys, and every other table, are the base's
    assert mine.ccd.n_pixels == preset.ccd.n_pixels == 150
    assert mine.ccd.pixel_height_um == preset.ccd.pixel_height_um
    assert mine.detector == preset.detector and mine.spectrum == preset.spectrum
    assert mine.name == "pitch20" and "feng1987" in mine.description


def test_a_file_of_only_its_base_is_the_base(tmp_path):
    same = load_scene(_write(tmp_path / "same.toml", 'base = "feng1987_mono"\n'))
    assert config_hash(same) == config_hash(load_scene("feng1987_mono"))
    named = load_scene(_write(tmp_path / "n.toml", 'base = "feng1987"\nname = "mine"\n'
                              'description = "my own"\n'))
    assert (named.name, named.description) == ("mine", "my own")


def test_a_chain_of_bases_relative_to_each_file(tmp_path):
    _write(tmp_path / "designs" / "f80.toml",
           'base = "feng1987"\n[lens]\nfocal_length_mm = 80.0\n')
    top = load_scene(_write(tmp_path / "studies" / "f80_p20.toml",
                            'base = "../designs/f80.toml"\n[ccd]\npitch_um = 20.0\n'
                            "[detector]\nread_noise_e = 50.0\n"))
    assert (top.lens.focal_length_mm, top.ccd.pitch_um, top.detector.read_noise_e) == (
        80.0, 20.0, 50.0)
    assert top.lens.aperture_mm == 10.0 and top.detector.full_well_e == 500000.0
    assert top.name == "f80_p20"


def test_a_cycle_of_bases_is_one_line(tmp_path):
    _write(tmp_path / "a.toml", 'base = "b.toml"\n')
    _write(tmp_path / "b.toml", 'base = "a.toml"\n')
    with pytest.raises(SceneError) as err:
        load_scene(tmp_path / "a.toml")
    text = str(err.value)
    assert "base: a cycle of bases (a.toml -> b.toml -> a.toml)" in text and "\n" not in text
    _write(tmp_path / "self.toml", 'base = "self.toml"\n')
    with pytest.raises(SceneError, match=r"cycle of bases \(self\.toml -> self\.toml\)"):
        load_scene(tmp_path / "self.toml")


@pytest.mark.parametrize(("base", "needle"), [
    ('"feng1988"', "'feng1988' is neither a file beside it nor a preset (presets: feng1987"),
    ("42", "base: expected a preset name or a scene file (got 42)"),
    ('"missing.toml"', "'missing.toml' is neither a file beside it"),
])
def test_a_base_that_is_not_there_is_one_line(tmp_path, base, needle):
    with pytest.raises(SceneError) as err:
        load_scene(_write(tmp_path / "x.toml", f"base = {base}\n"))
    text = str(err.value)
    assert text.startswith(str(tmp_path / "x.toml")) and needle in text and "\n" not in text


def test_a_changed_key_is_still_validated(tmp_path):
    with pytest.raises(SceneError, match=r"x\.toml: ccd\.pitch_um: Input should be greater"):
        load_scene(_write(tmp_path / "x.toml", 'base = "feng1987"\n[ccd]\npitch_um = -1.0\n'))
    with pytest.raises(SceneError, match=r"ccd\.pitch_mu: unknown key, did you mean "
                                         r"ccd\.pitch_um\?$"):
        load_scene(_write(tmp_path / "y.toml", 'base = "feng1987"\n[ccd]\npitch_mu = 20.0\n'))


def test_merge_replaces_values_and_merges_tables():
    base = {"a": 1, "t": {"x": 1, "y": 2, "u": {"p": 1, "q": 2}}, "v": [1, 2]}
    got = merge(base, {"t": {"y": 3, "u": {"q": 4}}, "v": [9], "b": 2})
    assert got == {"a": 1, "t": {"x": 1, "y": 3, "u": {"p": 1, "q": 4}}, "v": [9], "b": 2}
    assert base["t"]["y"] == 2 and base["t"]["u"]["q"] == 2          # the base is untouched


def test_a_misspelt_required_key_is_named_as_unknown_first():
    data = scene_inputs(load_scene("feng1987_mono"))
    data["ccd"]["pitch_mu"] = data["ccd"].pop("pitch_um")
    with pytest.raises(SceneError) as err:
        scene_from_dict(data, source="x.toml")
    text = str(err.value)
    assert text.startswith("x.toml: ccd.pitch_mu: unknown key, did you mean ccd.pitch_um?"), text
    assert "(and 1 more problem)" in text and "\n" not in text


def test_unknown_keys_come_before_missing_ones_and_all_are_named():
    data = scene_inputs(load_scene("feng1987_mono"))
    del data["lens"]["focal_length_mm"], data["sweep"]
    data["ccd"]["colour"] = "red"
    data["detector"]["read_nose_e"] = 1.0
    with pytest.raises(SceneError) as err:
        scene_from_dict(data, source="x.toml")
    text = str(err.value)
    assert text.startswith("x.toml: ccd.colour: unknown key (and 3 more problems; unknown "
                           "keys also: detector.read_nose_e)"), text


def test_a_study_may_start_from_a_scene_that_starts_from_a_preset(tmp_path):
    _write(tmp_path / "designs" / "f80.toml",
           'base = "feng1987"\n[lens]\nfocal_length_mm = 80.0\n')
    study = _write(tmp_path / "study.toml", 'base = "designs/f80.toml"\n'
                   '[vary]\n"ccd.pitch_um" = [20.0, 27.0]\n')
    plan = plan_study(study)
    assert [p.scene.ccd.pitch_um for p in plan.points] == [20.0, 27.0]
    assert all(p.scene.lens.focal_length_mm == 80.0 for p in (*plan.points, plan.base_design))
    assert plan.base_design.scene.ccd.pitch_um == 27.0


def test_a_study_whose_base_is_neither_file_nor_preset_is_one_line(tmp_path):
    study = _write(tmp_path / "study.toml", 'base = "nowhere.toml"\n'
                   '[vary]\n"ccd.pitch_um" = [20.0]\n')
    with pytest.raises(StudyError) as err:
        plan_study(study)
    text = str(err.value)
    assert text.startswith(f"{study}: base: 'nowhere.toml' is neither") and "\n" not in text


def test_the_presets_are_listed_without_the_schema():
    assert light_presets.presets() == presets() == sorted(
        p.stem for p in PRESET_DIR.glob("*.toml"))
    assert {"feng1987", "feng1987_mono", "feng1987_2axis"} <= set(presets())
