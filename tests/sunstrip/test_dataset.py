"""Tests for sunstrip.dataset: atomic writes and whole-file strip-stack OpenEXR reads."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import OpenEXR
import pytest

from sunstrip.dataset import (
    DatasetError,
    atomic_text_writer,
    atomic_write_bytes,
    atomic_write_json,
    read_strips_exr,
)
from sunstrip.exr_write import write_exr

ATTRIBUTES = {"sunstrip_config_hash": "0123abcd", "sunstrip_units": "W m^-2 nm^-1 µ°"}


def _strips(n_rows: int = 37, n_columns: int = 150, seed: int = 0) -> np.ndarray:
    """Random strips with special values: NaN payloads, ±inf, ±0, denormals, extremes."""
    strips = np.random.default_rng(seed).normal(size=(n_rows, n_columns)).astype(np.float32)
    special = np.array(
        [0x7FC00000, 0x7FC00001, 0xFFC12345, 0x7F800001, 0x7F800000, 0xFF800000,
         0x00000000, 0x80000000, 0x00000001, 0x7F7FFFFF, 0xFF7FFFFF],
        dtype=np.uint32,
    ).view(np.float32)
    strips[0, : special.size] = special
    strips[-1, -special.size :] = special
    return strips


def _dn(n_rows: int = 37, n_columns: int = 150, seed: int = 3) -> np.ndarray:
    """Random uint32 counts including 0 and 2**32 - 1."""
    dn = np.random.default_rng(seed).integers(0, 2**32, size=(n_rows, n_columns), dtype=np.uint32)
    dn[0, :2] = [0, 2**32 - 1]
    return dn


def _channels() -> dict[str, np.ndarray]:
    return {"irradiance": _strips(seed=0), "dark": _strips(seed=1), "R": _strips(seed=2)}


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(
        a.view(np.uint32), b.view(np.uint32)
    )


def _write_zip(path: Path, channels: dict[str, np.ndarray], attributes: dict[str, str]) -> None:
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    header.update(attributes)
    pixels = {name: np.ascontiguousarray(array) for name, array in channels.items()}
    OpenEXR.File(header, pixels).write(str(path))


def _assert_one_line_error(excinfo: pytest.ExceptionInfo[DatasetError], path: Path, reason: str):
    message = str(excinfo.value)
    assert message.startswith(f"{path}: ")
    assert reason in message
    assert "\n" not in message


def _listing(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


# --- OpenEXR reads ----------------------------------------------------------------------


@pytest.mark.parametrize("writer", [write_exr, _write_zip], ids=["uncompressed", "zip"])
def test_round_trip_is_bit_exact(tmp_path: Path, writer) -> None:
    channels = _channels()
    path = tmp_path / "frames.exr"
    writer(path, channels, ATTRIBUTES)
    read, attributes = read_strips_exr(path)
    assert list(read) == sorted(channels)
    for name, array in channels.items():
        assert _same_bits(read[name], array), name
    assert attributes == ATTRIBUTES


@pytest.mark.parametrize("writer", [write_exr, _write_zip], ids=["uncompressed", "zip"])
def test_uint_channels_are_read_as_uint32(tmp_path: Path, writer) -> None:
    path = tmp_path / "exposed.exr"
    dn, irradiance = _dn(), _strips()
    writer(path, {"dn": dn, "irradiance": irradiance}, {})
    read, _ = read_strips_exr(path)
    assert read["dn"].dtype == np.uint32
    assert np.array_equal(read["dn"], dn)
    assert _same_bits(read["irradiance"], irradiance)
    only, _ = read_strips_exr(path, channel="dn")
    assert list(only) == ["dn"] and np.array_equal(only["dn"], dn)


def test_attributes_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "frames.exr"
    write_exr(path, _channels(), {**ATTRIBUTES, "empty": ""})
    _, attributes = read_strips_exr(path)
    assert attributes == {**ATTRIBUTES, "empty": ""}


def test_read_one_channel(tmp_path: Path) -> None:
    channels = _channels()
    path = tmp_path / "frames.exr"
    write_exr(path, channels, ATTRIBUTES)
    read, attributes = read_strips_exr(path, channel="dark")
    assert list(read) == ["dark"]
    assert _same_bits(read["dark"], channels["dark"])
    assert attributes == ATTRIBUTES


# --- atomicity --------------------------------------------------------------------------


def _failing_replace(src, dst):
    raise OSError("simulated rename failure")


def test_atomic_write_bytes_failure_leaves_target_untouched(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / "blob.bin"
    path.write_bytes(b"old content")
    monkeypatch.setattr(os, "replace", _failing_replace)
    with pytest.raises(OSError, match="simulated"):
        atomic_write_bytes(path, b"new content")
    assert path.read_bytes() == b"old content"
    assert _listing(tmp_path) == ["blob.bin"]


def test_atomic_write_bytes_temp_name(tmp_path: Path, monkeypatch) -> None:
    seen = []

    def spy_replace(src, dst):
        seen.append(Path(src))
        raise OSError("simulated rename failure")

    monkeypatch.setattr(os, "replace", spy_replace)
    with pytest.raises(OSError):
        atomic_write_bytes(tmp_path / "blob.bin", b"x")
    (tmp,) = seen
    assert tmp.parent == tmp_path
    assert tmp.name.startswith(".blob.bin.")
    assert tmp.name.endswith(".tmp")


def test_atomic_write_bytes_replaces(tmp_path: Path) -> None:
    path = tmp_path / "blob.bin"
    atomic_write_bytes(path, b"first")
    atomic_write_bytes(path, b"second")
    assert path.read_bytes() == b"second"
    assert _listing(tmp_path) == ["blob.bin"]


def test_atomic_write_json_format(tmp_path: Path) -> None:
    path = tmp_path / "meta.json"
    obj = {"z": 1, "a": [1.5, "µm"], "m": {"k": None, "e": {}}, "l": [{"x": []}, [2, 3]]}
    atomic_write_json(path, obj)
    text = path.read_text(encoding="ascii")
    assert text == ('{\n  "z": 1,\n  "a": [1.5, "\\u00b5m"],\n  "m": {\n    "k": null,\n'
                    '    "e": {}\n  },\n  "l": [\n    {\n      "x": []\n    },\n'
                    '    [2, 3]\n  ]\n}\n')
    assert json.loads(text) == obj
    assert list(json.loads(text)) == ["z", "a", "m", "l"]  # insertion order kept


def test_atomic_write_json_keeps_a_long_list_on_one_line(tmp_path: Path) -> None:
    path = tmp_path / "meta.json"
    angles = np.linspace(-0.02, 0.02, 200_001).tolist()
    atomic_write_json(path, {"angles_rad": angles})
    text = path.read_text(encoding="ascii")
    assert text.count("\n") == 3  # the list is one line
    assert json.loads(text)["angles_rad"] == angles  # floats round-trip exactly


@pytest.mark.parametrize("bad", [{"x": float("nan")}, {"x": float("inf")}, {"x": object()}])
def test_atomic_write_json_rejects_bad_values(tmp_path: Path, bad) -> None:
    path = tmp_path / "meta.json"
    path.write_text("old\n")
    with pytest.raises((ValueError, TypeError)):
        atomic_write_json(path, bad)
    assert path.read_text() == "old\n"
    assert _listing(tmp_path) == ["meta.json"]


# --- read errors ------------------------------------------------------------------------


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "frames.exr"
    with pytest.raises(DatasetError) as excinfo:
        read_strips_exr(path)
    _assert_one_line_error(excinfo, path, "missing")


@pytest.mark.parametrize("content", [b"", b"v/", b"PNG\r\n not an exr at all\n"])
def test_not_an_exr(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "frames.exr"
    path.write_bytes(content)
    with pytest.raises(DatasetError) as excinfo:
        read_strips_exr(path)
    _assert_one_line_error(excinfo, path, "not an OpenEXR file")


@pytest.mark.parametrize("writer", [write_exr, _write_zip], ids=["uncompressed", "zip"])
@pytest.mark.parametrize("fraction", [0.02, 0.5, 0.99])
def test_truncated_file(tmp_path: Path, writer, fraction: float, capsys) -> None:
    path = tmp_path / "frames.exr"
    writer(path, _channels(), ATTRIBUTES)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(DatasetError) as excinfo:
        read_strips_exr(path)
    _assert_one_line_error(excinfo, path, "truncated or corrupt (")
    assert capsys.readouterr().out == ""  # the library's stdout warning is captured


def test_corrupt_compressed_pixel_data(tmp_path: Path) -> None:
    # EXR has no checksums: damage is only detectable where ZIP actually compressed the
    # chunk (random data is stored raw), so use smooth, compressible strips here.
    smooth = np.tile(np.linspace(0.0, 1.0, 150, dtype=np.float32), (181, 1))
    path = tmp_path / "frames.exr"
    _write_zip(path, {"irradiance": smooth}, ATTRIBUTES)
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 256] = b"\xff" * 256
    path.write_bytes(bytes(data))
    with pytest.raises(DatasetError) as excinfo:
        read_strips_exr(path)
    _assert_one_line_error(excinfo, path, "truncated or corrupt (")


def test_missing_channel(tmp_path: Path) -> None:
    path = tmp_path / "frames.exr"
    write_exr(path, _channels(), ATTRIBUTES)
    with pytest.raises(DatasetError) as excinfo:
        read_strips_exr(path, channel="irradiance_typo")
    _assert_one_line_error(excinfo, path, "no channel 'irradiance_typo'")


def test_half_channel_read_as_float16(tmp_path: Path) -> None:
    path = tmp_path / "frames.exr"
    irradiance = np.arange(12, dtype=np.float32).reshape(3, 4)
    flags = np.array([[0, 1, 2, 4], [3, 5, 6, 7], [0, 0, 0, 1]], np.float16)
    _write_zip(path, {"irradiance": irradiance, "flags": flags}, {})
    read, _ = read_strips_exr(path)
    assert _same_bits(read["irradiance"], irradiance)
    assert read["flags"].dtype == np.float16 and np.array_equal(read["flags"], flags)


def test_directory_is_not_readable(tmp_path: Path) -> None:
    with pytest.raises(DatasetError) as excinfo:
        read_strips_exr(tmp_path)
    _assert_one_line_error(excinfo, tmp_path, "cannot read")


def test_atomic_text_writer_renames_only_a_finished_file(tmp_path: Path) -> None:
    path = tmp_path / "angles.csv"
    path.write_text("old\n")
    with pytest.raises(RuntimeError):
        with atomic_text_writer(path) as f:
            f.write("half a file")
            raise RuntimeError("interrupted")
    assert path.read_text() == "old\n" and _listing(tmp_path) == ["angles.csv"]
    with atomic_text_writer(path) as f:
        f.write("a,b\n1,2\n")
    assert path.read_text() == "a,b\n1,2\n" and _listing(tmp_path) == ["angles.csv"]
