"""Issue 22: holes and swaps in exposed.zarr, a null checksum. Every exposure chunk and
coordinate is checked when read (its CRC-32C against the one recorded for its index), the
metadata against what was written, and a null checksum is refused, never skipped: each
damage is one line naming the file (exit 2), never an answer."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import zarr
from typer.testing import CliRunner

from sunstrip import open_dataset
from sunstrip.cli import app
from sunstrip.datasets import Dataset, DatasetError
from sunstrip.datasets.exposure import CHECKSUMS
from sunstrip.expose_job import run_expose

runner = CliRunner()
N_FRAMES = 600  # three chunks of 256 frames (the last 88): two alike in shape


@pytest.fixture
def made(runs, tmp_path):
    """Two exposures of the same frames (noise seeds 0 and 1), three chunks each."""
    made = {}
    for seed in (0, 1):
        out = runs.make_run(tmp_path / f"seed{seed}", runs.small_scene(N_FRAMES))
        run_expose(out, realizations=2, noise_seed=seed, workers=1, chunk_blocks=1)
        made[seed] = out
    return made


@pytest.fixture
def run(made):
    """The seed-0 dataset, to damage."""
    return made[0]


def _store(run: Path) -> Path:
    return run / "exposed.zarr"


def _refused(run: Path, tmp_path: Path, needle: str, readers=("reduce",)) -> None:
    """Every reader named gives one line naming ``needle`` (exit 2); so does
    open_dataset, or the read of its arrays."""
    commands = {"reduce": ["reduce", str(run), "--out", str(tmp_path / "out" / "a.csv")],
                "calibrate": ["calibrate", str(run), "--out", str(tmp_path / "out" / "c.json")],
                "inspect": ["inspect", str(run), "--out", str(tmp_path / "out" / "figs")]}
    (tmp_path / "out").mkdir(exist_ok=True)
    for reader in readers:
        result = runner.invoke(app, commands[reader])
        text = result.output.strip()
        assert result.exit_code == 2, (reader, text)
        assert len(text.splitlines()) == 1 and "Traceback" not in text, text
        assert needle in text, (reader, text)
    with pytest.raises(DatasetError) as err:
        with open_dataset(run) as ds:
            ds["dn"].values  # noqa: B018 - the read is the test
            ds["flags"].values  # noqa: B018
    assert needle in str(err.value) and "\n" not in str(err.value)


def _edit_root(run: Path, edit) -> None:
    """Change exposed.zarr/zarr.json's JSON in place (metadata and attributes; the
    checksums, stored as JSON text, edited as JSON)."""
    root = _store(run) / "zarr.json"
    data = json.loads(root.read_text())
    attrs = data["attributes"]
    attrs[CHECKSUMS] = json.loads(attrs[CHECKSUMS])
    edit(data)
    if CHECKSUMS in attrs:
        attrs[CHECKSUMS] = json.dumps(attrs[CHECKSUMS])
    root.write_text(json.dumps(data))


def test_an_undamaged_store_reads_in_every_reader(run, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    for args in (["reduce", str(run), "--out", str(out / "a.csv")],
                 ["calibrate", str(run), "--out", str(out / "c.json")],
                 ["inspect", str(run), "--out", str(out / "figs")]):
        result = runner.invoke(app, args)
        assert result.exit_code == 0, result.output
    with open_dataset(run) as ds:
        assert ds["dn"].shape == (N_FRAMES, 2, 150) and ds["dn"].values.any()
        assert CHECKSUMS not in ds.attrs
        with Dataset.open(run) as d:
            assert ds["stage_angle"].values.tolist() == d.manifest.stage_angle_deg


@pytest.mark.parametrize("name", ["dn", "flags"])
def test_a_chunk_replaced_by_an_empty_directory_is_refused(run, tmp_path, name):
    """It once read as the fill value: "0 valid", exit 0."""
    chunk = _store(run) / name / "c.1.0.0"
    chunk.unlink()
    chunk.mkdir()
    _refused(run, tmp_path, str(chunk), readers=("reduce", "calibrate", "inspect"))


def test_a_chunk_copied_from_another_exposure_is_refused(made, run, tmp_path):
    """Same shape, another noise seed: once accepted (164 of 165 angles differed)."""
    chunk = _store(run) / "dn" / "c.1.0.0"
    shutil.copyfile(_store(made[1]) / "dn" / "c.1.0.0", chunk)
    _refused(run, tmp_path, f"{chunk}: not this exposure's chunk 1",
             readers=("reduce", "calibrate", "inspect"))


def test_two_chunks_of_one_exposure_swapped_are_refused(run, tmp_path):
    store = _store(run) / "dn"
    first, second = store / "c.0.0.0", store / "c.1.0.0"
    a, b = first.read_bytes(), second.read_bytes()
    first.write_bytes(b)
    second.write_bytes(a)
    _refused(run, tmp_path, "not this exposure's chunk")  # 0 or 1: whichever is read first


def test_flipped_endianness_in_the_consolidated_metadata_is_refused(run, tmp_path):
    def flip(data):
        for codec in data["consolidated_metadata"]["metadata"]["dn"]["codecs"]:
            if codec["name"] == "bytes":
                codec["configuration"]["endian"] = "big"

    _edit_root(run, flip)
    _refused(run, tmp_path, "consolidated, dn): not the metadata written (codecs is")


def test_flipped_endianness_in_an_arrays_own_metadata_is_refused(run, tmp_path):
    """A reader without the consolidated metadata (plain Zarr) reads this one."""
    meta = _store(run) / "dn" / "zarr.json"
    data = json.loads(meta.read_text())
    data["codecs"][0]["configuration"]["endian"] = "big"
    meta.write_text(json.dumps(data))
    _refused(run, tmp_path, f"{meta}: not the metadata written")


def test_another_type_in_the_consolidated_metadata_is_refused(run, tmp_path):
    _edit_root(run, lambda d: d["consolidated_metadata"]["metadata"]["dn"].update(
        data_type="int16"))
    _refused(run, tmp_path, "exposed.zarr/dn: not uint16")


@pytest.mark.parametrize("name", ["stage_angle", "cross_angle", "pixel_position_mm",
                                  "realization"])
def test_a_deleted_coordinate_chunk_is_refused(run, tmp_path, name):
    """It once read as NaN angles."""
    (_store(run) / name / "c" / "0").unlink()
    _refused(run, tmp_path, f"{_store(run) / name}/c/0: missing")


def test_a_rewritten_coordinate_chunk_is_refused(run, tmp_path):
    """Rewritten through Zarr (a valid chunk): once gave wrong angles."""
    array = zarr.open_array(_store(run) / "stage_angle", mode="r+")
    array[:] = array[:] + 0.25
    _refused(run, tmp_path, "stage_angle/c/0: not this exposure's chunk 0")


def test_a_chunk_removed_after_open_is_refused_when_read(run):
    """open_dataset's arrays are lazy: each block is checked as it is read."""
    chunk = _store(run) / "dn" / "c.2.0.0"
    with open_dataset(run) as ds:
        ds["dn"][:256].values  # noqa: B018 - a chunk still there reads
        chunk.unlink()
        chunk.mkdir()
        ds["dn"][:256].values  # noqa: B018 - so does one not touched
        with pytest.raises(DatasetError, match=r"c\.2\.0\.0: not a chunk file"):
            ds["dn"][500:].values  # noqa: B018


@pytest.mark.parametrize("state", ["null", "missing"])
def test_a_null_frames_crc32_in_the_manifest_is_refused(run, tmp_path, state):
    """It once turned the check of frames.exr off: a damaged pixel went through (into
    the angles of an unexposed dataset, and into a new exposure)."""
    shutil.rmtree(_store(run))
    manifest = run / "manifest.json"
    data = json.loads(manifest.read_text())
    if state == "null":
        data["frames_crc32"] = None
    else:
        del data["frames_crc32"]
    manifest.write_text(json.dumps(data))
    frames = run / "frames.exr"
    raw = bytearray(frames.read_bytes())
    raw[-10] ^= 0x40  # a pixel
    frames.write_bytes(bytes(raw))
    _refused(run, tmp_path, f"{manifest}: frames_crc32: {state}",
             readers=("reduce", "calibrate", "inspect"))
    result = runner.invoke(app, ["expose", str(run)])
    assert result.exit_code == 2 and "frames_crc32" in result.output
    assert not _store(run).exists()


def test_a_null_frames_crc32_in_the_exposure_record_is_refused(run, tmp_path):
    _edit_root(run, lambda d: d["attributes"].update(frames_crc32=None))
    _refused(run, tmp_path, "frames_crc32: Input should be a valid integer")


def test_a_null_chunk_checksum_is_refused_not_skipped(run, tmp_path):
    _edit_root(run, lambda d: d["attributes"][CHECKSUMS]["arrays"]["dn"]["chunk_crc32c"]
               .__setitem__(1, None))
    _refused(run, tmp_path, f"{CHECKSUMS}.arrays.dn.chunk_crc32c.1: Input should be a valid")


def test_a_store_without_checksums_says_to_expose_again(run, tmp_path):
    _edit_root(run, lambda d: d["attributes"].pop(CHECKSUMS))
    _refused(run, tmp_path, f"run `sunstrip expose {run}` again")


def test_too_few_chunk_checksums_are_refused(run, tmp_path):
    _edit_root(run, lambda d: d["attributes"][CHECKSUMS]["arrays"]["flags"]["chunk_crc32c"]
               .pop())
    _refused(run, tmp_path, "flags has 2 chunk checksums for 3 chunks")


def test_expose_records_a_checksum_per_chunk_and_the_metadata(run):
    root = json.loads((_store(run) / "zarr.json").read_text())
    arrays = json.loads(root["attributes"][CHECKSUMS])["arrays"]
    assert sorted(arrays) == ["cross_angle", "dn", "flags", "frame", "pixel", "pixel_position_mm",
                              "realization", "stage_angle"]
    assert [len(arrays[n]["chunk_crc32c"]) for n in sorted(arrays)] == [1, 3, 3, 1, 1, 1, 1, 1]
    for name, checks in arrays.items():
        own = json.loads((_store(run) / name / "zarr.json").read_text())
        assert checks["metadata"] == {k: v for k, v in own.items() if k != "attributes"}
        assert checks["metadata"]["codecs"][-1] == {"name": "crc32c"}
    chunk = (_store(run) / "dn" / "c.2.0.0").read_bytes()
    assert int.from_bytes(chunk[-4:], "little") == arrays["dn"]["chunk_crc32c"][2]
    assert len(set(arrays["dn"]["chunk_crc32c"])) == 3
    np.testing.assert_array_equal(zarr.open_array(_store(run) / "stage_angle")[:],
                                  json.loads((run / "manifest.json").read_text())
                                  ["stage_angle_deg"])
