"""Tests for sunstrip.dataset: atomic writes and strip-stack OpenEXR I/O."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import OpenEXR
import pytest

from sunstrip.dataset import (
    DatasetError,
    atomic_write_bytes,
    atomic_write_json,
    read_strips_exr,
    write_strips_exr,
)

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


def _channels() -> dict[str, np.ndarray]:
    return {"irradiance": _strips(seed=0), "dark": _strips(seed=1), "R": _strips(seed=2)}


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(
        a.view(np.uint32), b.view(np.uint32)
    )


def _assert_one_line_error(excinfo: pytest.ExceptionInfo[DatasetError], path: Path, reason: str):
    message = str(excinfo.value)
    assert message.startswith(f"{path}: ")
    assert reason in message
    assert "\n" not in message


def _listing(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


# --- OpenEXR round trip -----------------------------------------------------------------


def test_round_trip_is_bit_exact(tmp_path: Path) -> None:
    channels = _channels()
    path = tmp_path / "frames.exr"
    write_strips_exr(path, channels, ATTRIBUTES)
    read, _ = read_strips_exr(path)
    assert sorted(read) == sorted(channels)
    for name, array in channels.items():
        assert _same_bits(read[name], array), name


def test_attributes_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "frames.exr"
    write_strips_exr(path, _channels(), {**ATTRIBUTES, "empty": ""})
    _, attributes = read_strips_exr(path)
    assert attributes == {**ATTRIBUTES, "empty": ""}


def test_layout_float_zip_scanline(tmp_path: Path) -> None:
    path = tmp_path / "frames.exr"
    write_strips_exr(path, {"irradiance": _strips(n_rows=5)}, {})
    exr = OpenEXR.File(str(path), separate_channels=True)
    header = exr.header()
    assert header["compression"] == OpenEXR.ZIP_COMPRESSION
    assert header["type"] == OpenEXR.scanlineimage
    low, high = header["dataWindow"]
    assert (high - low + 1).tolist() == [150, 5]  # (width, height) = (n_columns, n_rows)
    assert exr.channels()["irradiance"].type() == OpenEXR.FLOAT


def test_read_one_channel(tmp_path: Path) -> None:
    channels = _channels()
    path = tmp_path / "frames.exr"
    write_strips_exr(path, channels, ATTRIBUTES)
    read, attributes = read_strips_exr(path, channel="dark")
    assert list(read) == ["dark"]
    assert _same_bits(read["dark"], channels["dark"])
    assert attributes == ATTRIBUTES


def test_non_contiguous_input_keeps_row_order(tmp_path: Path) -> None:
    base = np.arange(24, dtype=np.float32).reshape(4, 6)
    view = base.T[::-1]  # (6, 4), neither C- nor F-contiguous
    path = tmp_path / "frames.exr"
    write_strips_exr(path, {"irradiance": view}, {})
    read, _ = read_strips_exr(path)
    assert _same_bits(read["irradiance"], np.ascontiguousarray(view))


def test_rewrite_is_byte_identical(tmp_path: Path) -> None:
    first, second = tmp_path / "a.exr", tmp_path / "b.exr"
    write_strips_exr(first, _channels(), ATTRIBUTES)
    write_strips_exr(second, _channels(), ATTRIBUTES)
    assert first.read_bytes() == second.read_bytes()
    write_strips_exr(first, _channels(), ATTRIBUTES)  # overwrite in place
    assert first.read_bytes() == second.read_bytes()


def test_write_leaves_no_temp_file(tmp_path: Path) -> None:
    write_strips_exr(tmp_path / "frames.exr", _channels(), ATTRIBUTES)
    assert _listing(tmp_path) == ["frames.exr"]


# --- atomicity --------------------------------------------------------------------------


def _failing_replace(src, dst):
    raise OSError("simulated rename failure")


def test_exr_write_failure_leaves_target_untouched(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / "frames.exr"
    path.write_bytes(b"old content")
    monkeypatch.setattr(os, "replace", _failing_replace)
    with pytest.raises(OSError, match="simulated"):
        write_strips_exr(path, _channels(), ATTRIBUTES)
    assert path.read_bytes() == b"old content"
    assert _listing(tmp_path) == ["frames.exr"]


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
    obj = {"z": 1, "a": [1.5, "µm"], "m": {"k": None}}
    atomic_write_json(path, obj)
    text = path.read_text(encoding="ascii")
    assert text == json.dumps(obj, indent=2) + "\n"
    assert list(json.loads(text)) == ["z", "a", "m"]  # insertion order kept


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


@pytest.mark.parametrize("fraction", [0.02, 0.5, 0.99])
def test_truncated_file(tmp_path: Path, fraction: float, capsys) -> None:
    path = tmp_path / "frames.exr"
    write_strips_exr(path, _channels(), ATTRIBUTES)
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
    write_strips_exr(path, {"irradiance": smooth}, ATTRIBUTES)
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 256] = b"\xff" * 256
    path.write_bytes(bytes(data))
    with pytest.raises(DatasetError) as excinfo:
        read_strips_exr(path)
    _assert_one_line_error(excinfo, path, "truncated or corrupt (")


def test_missing_channel(tmp_path: Path) -> None:
    path = tmp_path / "frames.exr"
    write_strips_exr(path, _channels(), ATTRIBUTES)
    with pytest.raises(DatasetError) as excinfo:
        read_strips_exr(path, channel="irradiance_typo")
    _assert_one_line_error(excinfo, path, "no channel 'irradiance_typo'")


def test_half_channel_rejected(tmp_path: Path) -> None:
    path = tmp_path / "frames.exr"
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {"irradiance": np.ones((3, 4), np.float16)}).write(str(path))
    with pytest.raises(DatasetError) as excinfo:
        read_strips_exr(path)
    _assert_one_line_error(excinfo, path, "not a 2-D FLOAT channel")


def test_directory_is_not_readable(tmp_path: Path) -> None:
    with pytest.raises(DatasetError) as excinfo:
        read_strips_exr(tmp_path)
    _assert_one_line_error(excinfo, tmp_path, "cannot read")


# --- bad inputs -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("channels", "match"),
    [
        ({}, "at least one channel"),
        ({"irradiance": np.zeros((3, 4))}, "'irradiance': expected a float32 ndarray, got float64"),
        ({"irradiance": np.zeros((3, 4), ">f4")}, "expected a float32 ndarray"),
        ({"irradiance": [[0.0, 1.0]]}, "expected a float32 ndarray, got list"),
        ({"irradiance": np.zeros(4, np.float32)}, "'irradiance': expected a non-empty 2-D"),
        ({"irradiance": np.zeros((2, 3, 4), np.float32)}, "non-empty 2-D"),
        ({"irradiance": np.zeros((0, 4), np.float32)}, "non-empty 2-D"),
        ({"": np.zeros((3, 4), np.float32)}, "non-empty string"),
        (
            {"a": np.zeros((3, 4), np.float32), "b": np.zeros((4, 3), np.float32)},
            "same shape",
        ),
    ],
)
def test_bad_channels_raise(tmp_path: Path, channels, match: str) -> None:
    path = tmp_path / "frames.exr"
    with pytest.raises(ValueError, match=match) as excinfo:
        write_strips_exr(path, channels, {})
    assert "\n" not in str(excinfo.value)
    assert _listing(tmp_path) == []


@pytest.mark.parametrize(
    ("attributes", "match"),
    [
        ({"sunstrip_n": 3}, "'sunstrip_n': value must be str, got int"),
        ({"compression": "none"}, "reserved"),
        ({"": "x"}, "non-empty string"),
    ],
)
def test_bad_attributes_raise(tmp_path: Path, attributes, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        write_strips_exr(tmp_path / "frames.exr", {"a": np.zeros((3, 4), np.float32)}, attributes)
    assert _listing(tmp_path) == []

