"""`sunstrip render` / `inspect`: files, atomic resume after an interrupt, one-line errors."""

import json
import tomllib

import numpy as np
import OpenEXR
import pytest
from typer.testing import CliRunner

import sunstrip.render_job as job
from scenes.load import PRESET_DIR, config_hash, load_scene
from sunstrip.cli import app

runner = CliRunner()


def _small_scene(tmp_path, **render):
    data = tomllib.loads((PRESET_DIR / "feng1987_mono.toml").read_text())
    data["sweep"] = {"start_deg": -1.2, "stop_deg": 1.2, "count": 13}
    data["render"] = {"spp": 8, "seed": 3, "batch_frames": 4} | render
    path = tmp_path / "small.toml"
    lines = []
    for table, values in data.items():
        if isinstance(values, dict):
            lines.append(f"[{table}]")
            lines += [f"{k} = {json.dumps(v)}" for k, v in values.items()]
        else:
            lines.insert(0, f"{table} = {json.dumps(values)}")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_render_writes_frames_and_manifest(tmp_path):
    cfg = _small_scene(tmp_path)
    out = tmp_path / "run"
    result = runner.invoke(app, ["render", str(cfg), "--out", str(out)])
    assert result.exit_code == 0, result.output
    exr = OpenEXR.File(str(out / "frames.exr"), separate_channels=True)  # the library alone
    attrs = exr.header()
    frames = exr.channels()["irradiance"].pixels
    assert frames.shape == (13, 150) and frames.dtype == np.float32
    manifest = json.loads((out / "manifest.json").read_text())
    assert attrs["sunstrip_config_hash"] == manifest["config_hash"] == config_hash(load_scene(cfg))
    assert "W m^-2 nm^-1" in attrs["sunstrip_units"]
    assert manifest["stage_angle_deg"][0] == -1.2 and len(manifest["stage_angle_deg"]) == 13
    assert manifest["samples_per_pixel"] == 8 and manifest["seed"] == 3
    assert set(manifest["versions"]) >= {"sunstrip", "mitsuba", "drjit"}
    assert manifest["scene"]["lens"]["radius_mm"] > 0 and manifest["wall_time_s"] > 0
    assert manifest["schema_version"] == 2 and manifest["frames_crc32"] >= 0
    assert not list(out.glob(".partial-*")) and not list(out.glob(".*.tmp"))

    again = runner.invoke(app, ["render", str(cfg), "--out", str(out)])
    assert again.exit_code == 0 and "nothing to do" in again.output

    result = runner.invoke(app, ["inspect", str(out), "--figures"])
    assert result.exit_code == 0, result.output
    assert (out / "strips.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "13 x 150" in result.output


def test_interrupted_render_resumes_to_the_same_file(tmp_path, monkeypatch):
    cfg = _small_scene(tmp_path)
    whole = tmp_path / "whole"
    assert runner.invoke(app, ["render", str(cfg), "--out", str(whole)]).exit_code == 0

    calls = {"n": 0}
    real = job.render_batches

    def interrupted(*args, **kwargs):
        for item in real(*args, **kwargs):
            if calls["n"] == 2:
                raise KeyboardInterrupt
            calls["n"] += 1
            yield item

    monkeypatch.setattr(job, "render_batches", interrupted)
    cut = tmp_path / "cut"
    result = runner.invoke(app, ["render", str(cfg), "--out", str(cut)])
    assert result.exit_code == 130 and "resume" in result.output
    assert not (cut / "frames.exr").exists()
    assert len(list(cut.glob(".partial-*/batch_*.npy"))) == 2

    monkeypatch.setattr(job, "render_batches", real)
    rendered = []
    monkeypatch.setattr(job, "render_batches",
                        lambda *a, **k: (rendered.append(b) or (b, s) for b, s in real(*a, **k)))
    result = runner.invoke(app, ["render", str(cfg), "--out", str(cut)])
    assert result.exit_code == 0, result.output
    assert sorted(rendered) == [2, 3]  # only the two unfinished batches
    assert (cut / "frames.exr").read_bytes() == (whole / "frames.exr").read_bytes()


def test_spp_and_angle_options(tmp_path):
    cfg = _small_scene(tmp_path)
    out = tmp_path / "opt"
    result = runner.invoke(app, ["render", str(cfg), "--out", str(out), "--spp", "4",
                                 "--angles-deg", "0:0.5:3"])
    assert result.exit_code == 0, result.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["samples_per_pixel"] == 4
    assert manifest["stage_angle_deg"] == pytest.approx([0.0, 0.25, 0.5])


@pytest.mark.parametrize(("args", "needle"), [
    (["render", "no/such.toml", "--out", "x"], "no such scene file"),
    (["render", "feng1987_mono", "--out", "x", "--angles-deg", "1:2"], "--angles-deg"),
    (["render", "feng1987_mono", "--out", "x", "--angles-deg", "-95:0:5"], "sweep.start_deg"),
    (["render", "feng1987_mono", "--out", "x", "--spp", "0"], "render.spp"),
    (["inspect", "does-not-exist"], "manifest.json: missing"),
])
def test_bad_input_is_one_line_and_nonzero(tmp_path, monkeypatch, args, needle):
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    text = result.output.strip()
    assert needle in text and "Traceback" not in text
    assert len(text.splitlines()) == 1


def test_other_configuration_is_not_overwritten(tmp_path):
    out = tmp_path / "run"
    cfg = _small_scene(tmp_path)
    assert runner.invoke(app, ["render", str(cfg), "--out", str(out)]).exit_code == 0
    before = (out / "frames.exr").read_bytes()
    result = runner.invoke(app, ["render", str(cfg), "--out", str(out), "--spp", "5"])
    assert result.exit_code == 2 and "--force" in result.output
    assert (out / "frames.exr").read_bytes() == before
    result = runner.invoke(app, ["render", str(cfg), "--out", str(out), "--spp", "5", "--force"])
    assert result.exit_code == 0
    assert json.loads((out / "manifest.json").read_text())["samples_per_pixel"] == 5


def test_corrupt_frames_file_is_reported(tmp_path):
    out = tmp_path / "run"
    cfg = _small_scene(tmp_path)
    assert runner.invoke(app, ["render", str(cfg), "--out", str(out)]).exit_code == 0
    data = (out / "frames.exr").read_bytes()
    (out / "frames.exr").write_bytes(data[: len(data) // 2])
    result = runner.invoke(app, ["inspect", str(out)])
    assert result.exit_code == 2 and "frames.exr" in result.output


def test_version_debug_and_no_markup_in_echoed_values(tmp_path):
    from sunstrip import __version__

    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and result.output.strip() == f"sunstrip {__version__}"
    bad = runner.invoke(app, ["render", "feng1987_mono", "--out", str(tmp_path / "r"),
                              "--angles-deg", "a:b:c"])
    assert bad.exit_code == 2 and "'a:b:c'" in bad.output          # no emoji for :b:
    assert len(bad.output.strip().splitlines()) == 1
    deep = runner.invoke(app, ["--debug", "render", "feng1987_mono", "--out", str(tmp_path / "r"),
                               "--angles-deg", "a:b:c"])
    assert deep.exit_code == 2 and "Traceback" in deep.output and "ValueError" in deep.output
    for command, word in (("expose", "[detector]"), ("trade", "[vary]")):
        text = runner.invoke(app, [command, "--help"]).output
        assert word in text, (command, text)


@pytest.mark.parametrize(("command", "target", "left"), [
    (["expose", "{run}"], "sunstrip.expose_job.run_expose", "previous exposure"),
    (["render", "feng1987_mono", "--out", "{tmp}/r", "--spp", "4"],
     "sunstrip.render_job.run_render", "resumes"),
    (["trade", "{study}", "--out", "{tmp}/t"], "sunstrip.trade_job.run_trade", "cached"),
])
def test_an_interrupt_says_what_it_left(tmp_path, monkeypatch, command, target, left):
    import importlib

    module, name = target.rsplit(".", 1)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(importlib.import_module(module), name, interrupted)
    study = tmp_path / "s.toml"
    study.write_text('[vary]\n"ccd.pitch_um" = [27.0]\n')
    args = [a.format(run=tmp_path, tmp=tmp_path, study=study) for a in command]
    result = runner.invoke(app, args)
    assert result.exit_code == 130 and left in result.output
    assert "finished batches" not in result.output or command[0] == "render"


def test_a_damaged_resume_batch_is_rendered_again(tmp_path, monkeypatch):
    """Issue 22: a flipped byte in a finished batch after kill -9 once went into
    frames.exr (and the manifest's CRC was taken over it); now its CRC-32 fails and the
    batch is rendered again."""
    cfg = _small_scene(tmp_path)
    whole = tmp_path / "whole"
    assert runner.invoke(app, ["render", str(cfg), "--out", str(whole)]).exit_code == 0
    real = job.render_batches

    def interrupted(*args, **kwargs):
        for n, item in enumerate(real(*args, **kwargs)):
            if n == 2:
                raise KeyboardInterrupt
            yield item

    monkeypatch.setattr(job, "render_batches", interrupted)
    cut = tmp_path / "cut"
    assert runner.invoke(app, ["render", str(cfg), "--out", str(cut)]).exit_code == 130
    first = sorted(cut.glob(".partial-*/batch_*.npy"))[0]
    data = bytearray(first.read_bytes())
    data[-5] ^= 0x40                                   # one bit of a strip's last value
    first.write_bytes(bytes(data))
    rendered = []
    monkeypatch.setattr(job, "render_batches",
                        lambda *a, **k: (rendered.append(b) or (b, s) for b, s in real(*a, **k)))
    result = runner.invoke(app, ["render", str(cfg), "--out", str(cut)])
    assert result.exit_code == 0, result.output
    assert sorted(rendered) == [0, 2, 3]             # the damaged batch and the unfinished
    assert (cut / "frames.exr").read_bytes() == (whole / "frames.exr").read_bytes()
