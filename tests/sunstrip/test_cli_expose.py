"""`sunstrip expose` and `inspect --ptc`: files, reproducibility, one-line errors."""

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from detector.model import FULL_WELL, conversion
from detector.noise import FRAME_BLOCK, expose_frames
from scenes.load import replace
from sunstrip import open_dataset
from sunstrip.cli import app
from sunstrip.datasets import Dataset
from sunstrip.datasets.conventions import decode_record
from sunstrip.datasets.exposure import RECORD_JSON
from sunstrip.expose_job import run_expose

runner = CliRunner()


def load_exposed(out, channel=""):
    """Exposure record (its JSON text decoded), DN and flags (numpy) of a run directory."""
    with open_dataset(out) as ds:
        return (decode_record(ds.attrs, RECORD_JSON, str(out)), ds[f"dn{channel}"].values,
                ds[f"flags{channel}"].values)


def load_frames(out):
    with Dataset.open(out) as ds:
        return ds.manifest, ds.frames()["irradiance"]


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    out = tmp_path_factory.mktemp("exp") / "run"
    args = ["render", "feng1987_mono", "--out", str(out), "--spp", "4",
            "--angles-deg", f"-1.2:1.2:{FRAME_BLOCK + 45}"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    return out


def _expose(out, *args):
    return runner.invoke(app, ["expose", str(out), *args])


def test_expose_writes_dn_frames_and_updates_the_manifest(rendered):
    result = _expose(rendered, "--realizations", "3", "--seed", "9")
    assert result.exit_code == 0, result.output
    info, dn, flags = load_exposed(rendered)
    n = FRAME_BLOCK + 45
    assert dn.shape == (n, 3, 150) and flags.shape == (n, 3, 150)
    assert dn.dtype == np.uint16 and flags.dtype == np.uint8  # 12-bit ADC: 2 bytes
    assert info["realizations"] == 3 and info["noise_seed"] == 9
    assert info["detector"]["prnu_fraction"] == 0.1 and info["detector"]["sensor_seed"] == 1987
    assert dn.max() <= 4095 and dn.min() >= 0
    # the band is where the irradiance is: DN well above bias there
    frames_mid = np.asarray(dn[n // 2, 0])
    assert frames_mid.max() > 500 and np.median(frames_mid) < 100   # peak ~800 DN above bias


def test_expose_is_bit_identical_for_any_workers_and_chunking(rendered):
    assert _expose(rendered, "--seed", "4", "--realizations", "2").exit_code == 0
    first = load_exposed(rendered)
    for workers, blocks in ((1, None), (2, 1), (1, 1), (2, 3)):
        run_expose(rendered, realizations=2, noise_seed=4, workers=workers,
                   chunk_blocks=blocks)
        info, dn, flags = load_exposed(rendered)
        if blocks:
            assert info["chunk_frames"] == blocks * FRAME_BLOCK
        assert np.array_equal(dn, first[1]) and np.array_equal(flags, first[2])
    assert _expose(rendered, "--seed", "5", "--realizations", "2").exit_code == 0
    assert not np.array_equal(load_exposed(rendered)[1], first[1])


def test_the_store_opens_with_plain_xarray(rendered):
    assert _expose(rendered, "--seed", "4", "--realizations", "2").exit_code == 0
    ds = xr.open_zarr(rendered / "exposed.zarr")
    assert ds["dn"].dims == ("frame", "realization", "pixel") and ds["dn"].dtype == np.uint16
    assert ds["flags"].dtype == np.uint8 and ds["stage_angle"].attrs["units"] == "degree"
    assert ds.attrs["detector_hash"] and ds.attrs["noise_seed"] == 4
    assert np.array_equal(ds["dn"].values, load_exposed(rendered)[1])


def test_streamed_frames_equal_the_in_memory_detector_and_flags_survive(rendered, tmp_path):
    det = tmp_path / "det.toml"
    det.write_text("[detector]\nfull_well_e = 9000.0\n")  # the band's peak (~1e5 e-) saturates
    assert _expose(rendered, "--detector", str(det), "--seed", "6",
                   "--realizations", "3").exit_code == 0
    _, dn, flags = load_exposed(rendered)
    manifest, frames = load_frames(rendered)
    scene = replace(manifest.resolved_scene, {"detector.full_well_e": 9000.0})
    conv = conversion(scene.detector, scene.ccd, scene.sun.wavelength_nm)
    want_dn, want_flags = expose_frames(np.asarray(frames), conv, noise_seed=6, realizations=3)
    assert np.array_equal(dn, want_dn) and np.array_equal(flags, want_flags)
    assert (flags & FULL_WELL).any() and not (flags & FULL_WELL).all()
    # the first realizations do not depend on how many are asked
    assert _expose(rendered, "--detector", str(det), "--seed", "6",
                   "--realizations", "2").exit_code == 0
    _, dn2, flags2 = load_exposed(rendered)
    assert np.array_equal(dn2, want_dn[:, :2]) and np.array_equal(flags2, want_flags[:, :2])


def test_detector_file_replaces_the_scenes_detector(rendered, tmp_path):
    det = tmp_path / "det.toml"
    det.write_text("[detector]\ngain_e_per_dn = 2.5\n")
    result = _expose(rendered, "--detector", str(det))
    assert result.exit_code == 0, result.output
    info, _, _ = load_exposed(rendered)
    assert info["detector"]["gain_e_per_dn"] == 2.5


@pytest.mark.parametrize(("content", "needle"), [
    ("[detector]\ngain_e_per_dn = -1.0\n", "detector.gain_e_per_dn"),
    ("[detector]\nadc_bits = 40\n", "detector.adc_bits"),
    ("[lens]\nfocal_length_mm = 1.0\n", "no [detector] table"),
    ("[detector\n", "unreadable"),
])
def test_bad_detector_is_one_line_and_leaves_the_dataset(rendered, tmp_path, content, needle):
    assert _expose(rendered).exit_code == 0
    before = {p.name: p.read_bytes() for p in rendered.iterdir() if p.is_file()}
    det = tmp_path / "bad.toml"
    det.write_text(content)
    result = _expose(rendered, "--detector", str(det))
    assert result.exit_code == 2
    text = result.output.strip()
    assert needle in text and len(text.splitlines()) == 1 and "Traceback" not in text
    assert {p.name: p.read_bytes() for p in rendered.iterdir() if p.is_file()} == before


@pytest.mark.parametrize("damage", ["missing", "truncated", "not_exr", "pixel"])
def test_bad_frames_file_is_one_line(rendered, tmp_path, damage):
    import shutil

    run = tmp_path / damage
    shutil.copytree(rendered, run)
    frames = run / "frames.exr"
    if damage == "missing":
        frames.unlink()
    elif damage == "truncated":
        frames.write_bytes(frames.read_bytes()[: frames.stat().st_size // 2])
    elif damage == "pixel":  # the workers read it: the checksum speaks
        data = bytearray(frames.read_bytes())
        data[-100] ^= 0x40
        frames.write_bytes(bytes(data))
    else:
        frames.write_bytes(b"P6\n1 1\n255\n\0\0\0")
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    result = _expose(run)
    assert result.exit_code == 2
    text = result.output.strip()
    assert "frames.exr" in text and len(text.splitlines()) == 1
    if damage == "pixel":
        assert "damaged or not this manifest's frames" in text
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()} == before
    assert not list(run.glob(".*.tmp"))


def test_bad_options(rendered):
    for args, needle in ((["--realizations", "0"], "--realizations"),
                         (["--seed", "-3"], "--seed")):
        result = _expose(rendered, *args)
        assert result.exit_code == 2 and needle in result.output


def test_inspect_shows_exposure_and_draws_the_ptc(rendered):
    assert _expose(rendered, "--realizations", "2").exit_code == 0
    result = runner.invoke(app, ["inspect", str(rendered), "--ptc", "--figures"])
    assert result.exit_code == 0, result.output
    assert "realizations" in result.output and "photon transfer" in result.output
    for name in ("strips.png", "exposed.png", "ptc.png"):
        assert (rendered / name).read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("damage", ["flags_chunk", "missing_chunk", "not_zarr"])
def test_damaged_exposure_is_one_line_for_its_readers(rendered, tmp_path, damage):
    import shutil

    assert _expose(rendered, "--realizations", "2").exit_code == 0
    run = tmp_path / damage
    shutil.copytree(rendered, run)
    store = run / "exposed.zarr"
    if damage == "flags_chunk":
        chunk = store / "flags" / "c.0.0.0"
        data = bytearray(chunk.read_bytes())
        data[-5] ^= 0xFF  # inside the checksum or the compressed flags
        chunk.write_bytes(bytes(data))
    elif damage == "missing_chunk":
        (store / "dn" / "c.0.0.0").unlink()
    else:
        shutil.rmtree(store)
        store.write_text("not a store")
    for args in (["inspect", str(run)], ["calibrate", str(run), "--out", str(tmp_path / "c.json")],
                 ["reduce", str(run), "--out", str(tmp_path / "a.csv")]):
        result = runner.invoke(app, args)
        assert result.exit_code == 2, result.output
        text = result.output.strip()
        assert "exposed.zarr" in text and len(text.splitlines()) == 1 and "Traceback" not in text


def test_inspect_a_read_only_dataset_into_another_directory(rendered, tmp_path):
    import os
    import stat

    assert _expose(rendered, "--realizations", "2").exit_code == 0
    before = {p.name: p.stat().st_mtime_ns for p in rendered.iterdir()}
    mode = rendered.stat().st_mode
    os.chmod(rendered, stat.S_IRUSR | stat.S_IXUSR)
    try:
        figures = tmp_path / "figs"
        result = runner.invoke(app, ["inspect", str(rendered), "--out", str(figures)])
    finally:
        os.chmod(rendered, mode)
    # (as root the mode does not stop writes: what is checked is that none was made)
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in figures.iterdir()) == ["exposed.png", "strips.png"]
    assert {p.name: p.stat().st_mtime_ns for p in rendered.iterdir()} == before
