"""Inputs checked for belonging (issue 22, cases 5 and 7): a calibration records the
design it was made for and is refused, in one line naming the field and both values, by
the data of another design (``--force`` overrides in reduce and calibrate); a calibration
file is validated by its schema before use, a malformed field one line naming it."""

import json
import math

import pytest
from typer.testing import CliRunner

from scenes.presets import PRESET_DIR
from sunstrip.cli import app

runner = CliRunner()
SEGMENT = ["--segment-arcmin", "20"]  # 21 angles over 1 or 2 degrees
#: Designs other than the preset's (feng1987_mono: 150 pixels of 27 um, f = 96.43 mm).
DESIGNS = {"pixels": ("n_pixels = 150", "n_pixels = 100", "n_pixels", "100", "150"),
           "pitch": ("pitch_um = 27.0", "pitch_um = 24.0", "pitch_um", "24", "27"),
           "focal": ("focal_length_mm = 96.43", "focal_length_mm = 60.0",
                     "focal_length_mm", "60", "96.43")}


def _run(*args):
    return runner.invoke(app, [str(a) for a in args])


def _ok(*args):
    result = _run(*args)
    assert result.exit_code == 0, result.output
    return result


def _one_line(result, *needles):
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1, result.output
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """d: the preset, exposed, and its calibration c.json; half: another sweep of the
    same design; irr: d's frames unexposed, and irr.json its calibration; per other
    design a run over +-0.5 deg, exposed, and its calibration."""
    root = tmp_path_factory.mktemp("belong")
    _ok("render", "feng1987_mono", "--out", root / "d", "--spp", 4, "--angles-deg", "-1:1:21")
    _ok("render", "feng1987_mono", "--out", root / "irr", "--spp", 4, "--angles-deg",
        "-1:1:21")
    _ok("render", "feng1987_mono", "--out", root / "half", "--spp", 4, "--angles-deg",
        "-0.5:0.5:21")
    preset = (PRESET_DIR / "feng1987_mono.toml").read_text()
    for name, (old, new, *_) in DESIGNS.items():
        assert preset.count(old) == 1, old
        (root / f"{name}.toml").write_text(preset.replace(old, new))
        _ok("render", root / f"{name}.toml", "--out", root / name, "--spp", 4, "--angles-deg",
            "-0.5:0.5:21")
    for name in ("d", "half", *DESIGNS):
        _ok("expose", root / name, "--realizations", 2)
    for name in ("d", "irr", *DESIGNS):
        _ok("calibrate", root / name, "--out", root / f"{name}.json", *SEGMENT)
    _ok("calibrate", root / "d", "--out", root / "template.json", "--estimator", "template",
        *SEGMENT)
    return root


@pytest.mark.parametrize("design", DESIGNS)
def test_reduce_refuses_a_calibration_of_another_design(made, tmp_path, design):
    _, _, field, theirs, ours = DESIGNS[design]
    cal = made / f"{design}.json"
    out = tmp_path / "a.csv"
    line = _one_line(_run("reduce", made / "d", "--cal", cal, "--out", out),
                     "--cal", str(cal), field, theirs, ours, "--force")
    # the calibration's value, then the data's (matched as phrases: a path may hold digits)
    assert f"calibration's {field} is {theirs}," in line
    assert line.rstrip().split(": another design")[0].endswith(f" {ours}")
    assert not out.exists()
    _ok("reduce", made / "d", "--cal", cal, "--out", out, "--force")
    assert out.exists()


@pytest.mark.parametrize("design", DESIGNS)
def test_calibrate_refuses_a_test_sweep_of_another_design_before_writing(made, tmp_path,
                                                                        design):
    _, _, field, theirs, ours = DESIGNS[design]
    out = tmp_path / "c.json"
    _one_line(_run("calibrate", made / "half", "--out", out, "--test", made / design,
                   *SEGMENT), "--test", str(made / design), field, theirs, ours)
    assert not out.exists()
    result = _ok("calibrate", made / "half", "--out", out, "--test", made / design,
                 *SEGMENT, "--force")
    assert out.exists() and "out of sample" in result.output


@pytest.mark.parametrize("design", DESIGNS)
def test_error_model_refuses_a_calibration_of_another_design(made, tmp_path, design):
    _, _, field, theirs, ours = DESIGNS[design]
    out = tmp_path / "m.json"
    _one_line(_run("error-model", made / "d", "--cal", made / f"{design}.json", "--out", out),
              "--cal", f"{design}.json", field, theirs, ours)
    assert not out.exists()


def test_another_sweep_of_the_same_design_fits(made, tmp_path):
    """A calibration is made for other sweeps of its design: another config hash is
    accepted (the calibration's own record keeps it)."""
    cal = json.loads((made / "d.json").read_text())
    manifest = json.loads((made / "half" / "manifest.json").read_text())
    assert cal["meta"]["config_hash"] != manifest["config_hash"]
    assert (cal["n_pixels"], cal["meta"]["pitch_um"], cal["meta"]["focal_length_mm"]) == (
        150, 27.0, 96.43)
    _ok("reduce", made / "half", "--cal", made / "d.json", "--out", tmp_path / "a.csv")
    _ok("calibrate", made / "d", "--out", tmp_path / "c.json", "--test", made / "half",
        *SEGMENT)


def test_a_calibration_of_other_strips_is_refused(made, tmp_path):
    """Fitted to noise-free irradiance, applied to DN: its threshold and bias are in
    other units."""
    _one_line(_run("reduce", made / "d", "--cal", made / "irr.json", "--out",
                   tmp_path / "a.csv"), "--cal", "irradiance", "exposed DN", "--force")
    _one_line(_run("calibrate", made / "irr", "--out", tmp_path / "c.json", "--test",
                   made / "d", *SEGMENT), "--test", "irradiance", "exposed DN")
    assert not list(tmp_path.iterdir())
    _ok("reduce", made / "d", "--cal", made / "irr.json", "--out", tmp_path / "a.csv",
        "--force")


def test_a_calibration_that_records_no_design_is_refused(made, tmp_path):
    data = json.loads((made / "d.json").read_text())
    del data["meta"]["pitch_um"]
    old = tmp_path / "old.json"
    old.write_text(json.dumps(data))
    _one_line(_run("reduce", made / "d", "--cal", old, "--out", tmp_path / "a.csv"),
              "old.json", "pitch_um", "calibrate again", "--force")
    _one_line(_run("error-model", made / "d", "--cal", old, "--out", tmp_path / "m.json"),
              "old.json", "pitch_um")
    _ok("reduce", made / "d", "--cal", old, "--out", tmp_path / "a.csv", "--force")


def test_calibrate_with_a_missing_test_sweep_writes_nothing(made, tmp_path):
    out = tmp_path / "c.json"
    _one_line(_run("calibrate", made / "d", "--out", out, "--test", tmp_path / "nowhere",
                   *SEGMENT), "nowhere")
    assert not list(tmp_path.iterdir())


def _set(data: dict, dotted: str, value) -> None:
    *path, last = dotted.split(".")
    for key in path:
        data = data[int(key)] if isinstance(data, list) else data[key]
    if value is DELETE:
        del data[last]
    elif isinstance(data, list):
        data[int(last)] = value
    else:
        data[last] = value


DELETE = object()
MALFORMED = [
    ("tables.whole.knots_px.1", math.nan, "tables.whole.knots_px.1"),
    ("tables.whole.values_rad.0", "x", "tables.whole.values_rad.0"),
    ("tables.whole.degree", 5, "degree: 5"),
    ("tables.whole.kind", "spline", "degree: 1"),
    ("meta.segment_arcmin", DELETE, "meta.segment_arcmin"),
    ("meta.segment_arcmin", "5", "meta.segment_arcmin"),
    ("meta.regimes", DELETE, "meta.regimes"),
    ("meta.regimes.whole.angles", "19", "meta.regimes.whole.angles"),
    ("meta.regimes.whole", DELETE, "meta.regimes"),
    ("meta.semidiameter_arcsec", 0, "meta.semidiameter_arcsec"),
    ("meta.semidiameter_arcsec", "960", "meta.semidiameter_arcsec"),
    ("meta.channel", "z", "meta.channel"),
    ("meta.pitch_um", -27.0, "meta.pitch_um"),
    ("reduction.bias_dn", "0", "bias_dn"),
    ("reduction.estimator.threshold", "5", "reduction.estimator.threshold"),
    ("reduction.estimator.threshold", math.inf, "reduction.estimator.threshold"),
    ("n_pixels", 150.5, "n_pixels"),
]


def _malformed(made, tmp_path, dotted, value, base="d.json"):
    data = json.loads((made / base).read_text())
    _set(data, dotted, value)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))    # NaN and infinity as JSON's NaN, Infinity
    return path


@pytest.mark.parametrize(("dotted", "value", "needle"), MALFORMED,
                         ids=[f"{d}={v!r}" for d, v, _ in MALFORMED])
def test_a_malformed_calibration_is_one_line_naming_the_file_and_field(made, tmp_path,
                                                                       dotted, value, needle):
    bad = _malformed(made, tmp_path, dotted, value)
    for args in (["reduce", made / "d", "--cal", bad, "--out", tmp_path / "a.csv"],
                 ["error-model", made / "d", "--cal", bad, "--out", tmp_path / "m.json"]):
        line = _one_line(_run(*args), f"{bad}: ", needle)
        if isinstance(value, str) and not dotted.endswith(".kind"):
            assert repr(value) in line    # the value it got where a number goes
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.json"]


def test_a_reference_strip_of_the_wrong_length_is_one_line(made, tmp_path):
    data = json.loads((made / "template.json").read_text())
    data["reduction"]["reference"]["strip"] = data["reduction"]["reference"]["strip"][:10]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    _one_line(_run("reduce", made / "d", "--cal", bad, "--out", tmp_path / "a.csv"),
              f"{bad}: ", "reduction.reference.strip", "10 values", "150")
    _ok("reduce", made / "d", "--cal", made / "template.json", "--out", tmp_path / "a.csv")
