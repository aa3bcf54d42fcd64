"""sunstrip.datasets: frames.exr, the typed manifest and exposure record, output checks."""

from __future__ import annotations

import json
import shutil
import warnings

import numpy as np
import OpenEXR
import pytest
import zarr

from sunstrip.datasets import Dataset, DatasetError, open_dataset
from sunstrip.expose_job import run_expose
from sunstrip.reduce_job import load_calibration


def _one_line(exc: pytest.ExceptionInfo, start: str, needle: str) -> None:
    text = str(exc.value)
    assert text.startswith(start) and needle in text and "\n" not in text, text


def test_frames_round_trip_bit_exact_through_the_library(tmp_path, runs):
    scene = runs.small_scene(37)
    frames = runs.synthetic_frames(scene)
    special = np.array([0x7FC00001, 0xFFC12345, 0x7F800000, 0xFF800000, 0x80000000, 1,
                        0x7F7FFFFF], np.uint32).view(np.float32)
    frames["irradiance"][3, :special.size] = special  # NaN payloads, infinities, -0, extremes
    run = runs.make_run(tmp_path / "run", scene, frames)
    with Dataset.open(run) as ds:
        got = ds.frames()["irradiance"]
        assert ds.manifest.non_finite_pixels == 4
    assert np.array_equal(got.view(np.uint32), frames["irradiance"].view(np.uint32))
    exr = OpenEXR.File(str(run / "frames.exr"), separate_channels=True)  # any EXR reader
    assert exr.header()["sunstrip_config_hash"] == json.loads(
        (run / "manifest.json").read_text())["config_hash"]
    assert "W m^-2 nm^-1" in exr.header()["sunstrip_units"]
    assert np.array_equal(exr.channels()["irradiance"].pixels.view(np.uint32),
                          frames["irradiance"].view(np.uint32))


def test_a_byte_flipped_anywhere_in_the_header_is_one_line(tmp_path, runs):
    run = runs.make_run(tmp_path / "run", runs.small_scene(20))
    data = (run / "frames.exr").read_bytes()
    n_chunks = 20  # uncompressed: one scan line a chunk
    end = next(p for p in range(8, 2000) if int.from_bytes(data[p:p + 8], "little")
               == p + 8 * n_chunks) + 8 * n_chunks  # header and offset table
    assert 300 < end < 2000
    for offset in range(end):
        bad = bytearray(data)
        bad[offset] ^= 0x5A
        (run / "frames.exr").write_bytes(bytes(bad))
        with pytest.raises(DatasetError) as exc, Dataset.open(run) as ds:
            ds.frames()
        _one_line(exc, str(run / "frames.exr"), "")
    (run / "frames.exr").write_bytes(data)
    with Dataset.open(run) as ds:
        assert ds.frames()["irradiance"].shape == (20, 150)


def test_frames_of_another_render_are_refused(tmp_path, runs):
    a = runs.make_run(tmp_path / "a", runs.small_scene(20))
    b = runs.make_run(tmp_path / "b", runs.small_scene(20, **{"render.seed": 9}))
    shutil.copy(b / "frames.exr", a / "frames.exr")
    with pytest.raises(DatasetError) as exc, Dataset.open(a) as ds:
        ds.frames()
    _one_line(exc, str(a / "frames.exr"), "not this manifest's frames")


def _manifest(run):
    return json.loads((run / "manifest.json").read_text())


MANIFEST_DAMAGE = [
    (lambda m: [m], "not a JSON object (a list)"),
    (lambda m: None, "not a JSON object (a null)"),
    (lambda m: {k: v for k, v in m.items() if k != "n_frames"}, "n_frames: required key"),
    (lambda m: m | {"n_frames": "13"}, "n_frames: Input should be a valid integer"),
    (lambda m: m | {"stage_angle_deg": m["stage_angle_deg"][:-1]}, "stage_angle_deg: 19 angles "
     "for 20 frames"),
    (lambda m: m | {"n_frames": 21}, "n_frames: 21 frames"),
    (lambda m: m | {"config_hash": "0" * 64}, "config_hash: does not match"),
    (lambda m: m | {"scene": {**m["scene"], "lens": {**m["scene"]["lens"],
                                                     "length_mm": 1e999}}}, "scene: lens"),
    (lambda m: m | {"versions": {"sunstrip": 1}}, "versions.sunstrip"),
    (lambda m: m | {"schema_version": 7}, "schema_version: 7 is not 2"),
    (lambda m: m | {"extra": 1}, "extra: unknown key"),
]


@pytest.mark.parametrize(("damage", "needle"), MANIFEST_DAMAGE)
def test_a_malformed_manifest_is_one_line_naming_the_field(tmp_path, runs, damage, needle):
    run = runs.make_run(tmp_path / "run", runs.small_scene(20))
    text = json.dumps(damage(_manifest(run))).replace("Infinity", "1e999")
    (run / "manifest.json").write_text(text)
    with pytest.raises(DatasetError) as exc:
        Dataset.open(run)
    _one_line(exc, f"{run / 'manifest.json'}: ", needle)


def _exposed(tmp_path, runs):
    run = runs.make_run(tmp_path / "run", runs.small_scene(300))
    run_expose(run, realizations=2, workers=1)
    return run


EXPOSURE_DAMAGE = [
    (lambda a: {k: v for k, v in a.items() if k != "noise_seed"}, "noise_seed: required"),
    (lambda a: a | {"realizations": 3}, "dn: not uint16 (300, 3, 150)"),
    (lambda a: a | {"realizations": "2"}, "realizations: Input should be a valid integer"),
    (lambda a: a | {"detector_hash": "0" * 64}, "detector_hash: does not match"),
    (lambda a: a | {"detector": json.dumps({**json.loads(a["detector"]), "adc_bits": 40})},
     "detector.adc_bits"),
    (lambda a: a | {"config_hash": "1" * 64}, "exposes other frames"),
    (lambda a: a | {"chunk_frames": 100}, "chunk_frames: 100 is not a multiple"),
    (lambda a: a | {"n_frames": 299}, "dn: not uint16 (299, 2, 150)"),
]


@pytest.mark.parametrize(("damage", "needle"), EXPOSURE_DAMAGE)
def test_a_malformed_exposure_record_is_one_line(tmp_path, runs, damage, needle):
    run = _exposed(tmp_path, runs)
    store = run / "exposed.zarr"
    group = zarr.open_group(store, mode="r+")
    attrs = damage(dict(group.attrs))
    group.attrs.clear()
    group.attrs.update(attrs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # consolidated metadata is not in Zarr v3 (yet)
        zarr.consolidate_metadata(store)
    with pytest.raises(DatasetError) as exc, Dataset.open(run) as ds:
        ds.exposure()
    _one_line(exc, str(store), needle)


@pytest.mark.parametrize("damage", ["flip", "truncate", "remove", "metadata"])
def test_a_damaged_store_is_one_line_never_wrong_values(tmp_path, runs, damage):
    run = _exposed(tmp_path, runs)
    chunk = run / "exposed.zarr" / "dn" / "c.0.0.0"
    if damage == "flip":
        data = bytearray(chunk.read_bytes())
        data[len(data) // 2] ^= 1
        chunk.write_bytes(bytes(data))
    elif damage == "truncate":
        chunk.write_bytes(chunk.read_bytes()[:100])
    elif damage == "remove":
        chunk.unlink()
    else:
        (run / "exposed.zarr" / "zarr.json").write_text("{not json")
    with pytest.raises(DatasetError) as exc, Dataset.open(run) as ds:
        ds.exposure().read("dn", 0, 300)
    _one_line(exc, str(run / "exposed.zarr"), "")


def _calibration() -> dict:
    """A small valid calibration (format 2) to damage."""
    from centroid.estimators import Estimate
    from centroid.reduction import Reduction, RegimeSums, fit_stage_calibration
    from centroid.registry import EstimatorSpec

    angle = np.deg2rad(np.linspace(-0.5, 0.5, 61))
    sums = RegimeSums(61)
    sums.add(0, Estimate(74.5 + angle[:, None] / 2.8e-4, np.zeros((61, 1), np.uint8)), 150)
    return fit_stage_calibration(sums, angle, Reduction(EstimatorSpec(threshold=10.0)),
                                 150).to_dict()


def _damaged(**changes) -> str:
    data = _calibration()
    for dotted, value in changes.items():
        node, *path = dotted.split("__")
        target = data
        for key in [node, *path][:-1]:
            target = target[key]
        target[[node, *path][-1]] = value
    return json.dumps(data)


CAL_DAMAGE = [
    ("[]", "a JSON list"), ("null", "a JSON null"), ("{", "not valid JSON"),
    ('{"format": "x"}', "format"),
    ('{"format": "sunstrip.calibration/1", "kind": "spline"}', "format"),
    (_damaged(tables={}), "tables: need 'whole'"),
    (_damaged(tables__whole__values_rad=[0.1]), "tables.whole: values_rad: expected"),
    (_damaged(tables__whole__knots_px="ab"), "tables.whole.knots_px"),
    (_damaged(reduction__estimator={"name": "magic"}), "estimator: 'magic'"),
    (_damaged(reduction={}), "reduction.estimator: required key is missing"),
    (_damaged(n_pixels="150"), "n_pixels"),
]


@pytest.mark.parametrize(("text", "needle"), CAL_DAMAGE)
def test_a_malformed_calibration_is_one_line(tmp_path, text, needle):
    path = tmp_path / "cal.json"
    path.write_text(text)
    with pytest.raises(DatasetError) as exc:
        load_calibration(path)
    _one_line(exc, f"{path}: ", needle)


@pytest.mark.parametrize("name", ["manifest.json", "frames.exr", "exposed.zarr",
                                  "exposed.zarr/dn/c.0.0.0", ".lock", ".commit.json",
                                  ".partial-0123/batch_00000.npy", "."])
def test_outputs_into_the_dataset_are_refused(tmp_path, runs, name):
    run = runs.make_run(tmp_path / "run", runs.small_scene(20))
    (tmp_path / "link").symlink_to(run)
    with Dataset.open(run) as ds:
        for path in (run / name, tmp_path / "link" / name):
            with pytest.raises(DatasetError) as exc:
                ds.check_output(path, "--out")
            _one_line(exc, "--out: ", "elsewhere" if name not in (".", ".partial-0123/"
                                                                  "batch_00000.npy") else "")
        ds.check_output(run / "angles.csv", "--out")  # a derived output is fine


def test_open_dataset_is_lazy_and_holds_the_reader_lock(tmp_path, runs):
    run = _exposed(tmp_path, runs)
    with open_dataset(run) as ds:
        assert ds["dn"].chunks is not None and ds["dn"].dtype == np.uint16
        assert ds["flags"].dtype == np.uint8 and ds["irradiance"].dims == ("frame", "pixel")
        assert ds.attrs["realizations"] == 2 and ds.attrs["render_seed"] == 0
        assert ds["stage_angle"].shape == (300,)
        with pytest.raises(DatasetError, match="in use by a reader"):
            run_expose(run, realizations=1, workers=1)
    run_expose(run, realizations=1, workers=1)  # closed: free again
