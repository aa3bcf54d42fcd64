"""sunstrip.exr_write and sunstrip.exr_read: streamed single-part EXR writes and
memory-mapped reads (the two-part layout of exposed.exr: test_exr_parts.py)."""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
import OpenEXR
import pytest

from sunstrip.dataset import DatasetError
from sunstrip.exr_read import ExrRows, read_channel
from sunstrip.exr_write import ExrRowWriter, write_exr

ATTRIBUTES = {"sunstrip_config_hash": "0123abcd", "sunstrip_units": "W m^-2 nm^-1 µ°"}
WIDTH, HEIGHT = 150, 37


def _strips(n_rows: int = HEIGHT, n_columns: int = WIDTH, seed: int = 0) -> np.ndarray:
    """Random float32 strips with NaN payloads, ±inf, ±0, denormals and extremes."""
    strips = np.random.default_rng(seed).normal(size=(n_rows, n_columns)).astype(np.float32)
    special = np.array(
        [0x7FC00000, 0x7FC00001, 0xFFC12345, 0x7F800001, 0x7F800000, 0xFF800000,
         0x00000000, 0x80000000, 0x00000001, 0x7F7FFFFF, 0xFF7FFFFF],
        dtype=np.uint32,
    ).view(np.float32)
    strips[0, : special.size] = special
    strips[-1, -special.size :] = special
    return strips


def _dn(n_rows: int = HEIGHT, n_columns: int = WIDTH, seed: int = 3) -> np.ndarray:
    dn = np.random.default_rng(seed).integers(0, 2**32, size=(n_rows, n_columns), dtype=np.uint32)
    dn[0, :2] = [0, 2**32 - 1]
    dn[-1, -2:] = [2**32 - 1, 0]
    return dn


def _half(n_rows: int = HEIGHT, n_columns: int = WIDTH, seed: int = 4) -> np.ndarray:
    """Random HALF bit patterns (NaNs, infinities and denormals among them)."""
    bits = np.random.default_rng(seed).integers(0, 2**16, size=(n_rows, n_columns),
                                                dtype=np.uint16)
    return bits.view(np.float16)


def _channels() -> dict[str, np.ndarray]:
    # "R"/"G"/"B" would be merged by the library reader without separate_channels=True.
    return {"irradiance": _strips(seed=0), "dark": _strips(seed=1), "R": _strips(seed=2),
            "dn": _dn(), "flags": _half()}


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    bits = f"u{a.dtype.itemsize}"
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(
        a.view(bits), b.view(bits)
    )


def _library_read(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    exr = OpenEXR.File(str(path), separate_channels=True)
    assert len(exr.parts) == 1
    return {k: v.pixels for k, v in exr.channels().items()}, exr.header()


def _library_write(path: Path, channels, attributes, compression=OpenEXR.NO_COMPRESSION,
                   **header) -> None:
    head = {"compression": compression, "type": OpenEXR.scanlineimage, **header, **attributes}
    OpenEXR.File(head, {k: np.ascontiguousarray(v) for k, v in channels.items()}).write(str(path))


def _assert_one_line_error(excinfo: pytest.ExceptionInfo[DatasetError], path: Path, reason: str):
    message = str(excinfo.value)
    assert message.startswith(f"{path}: ")
    assert reason in message
    assert "\n" not in message


def _listing(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


def _header_length(data: bytes, height: int, row_size: int) -> int:
    """Bytes before the offset table of an uncompressed file."""
    return len(data) - height * (8 + 8 + row_size)  # offset table + row headers + pixels


# --- round trips ------------------------------------------------------------------------


def test_round_trip_bit_exact_through_library_and_map(tmp_path: Path) -> None:
    channels = _channels()
    path = tmp_path / "frames.exr"
    write_exr(path, channels, ATTRIBUTES)
    read, header = _library_read(path)
    assert sorted(read) == sorted(channels)
    assert header["compression"] == OpenEXR.NO_COMPRESSION
    assert header["type"] == OpenEXR.scanlineimage
    assert header["lineOrder"] == OpenEXR.INCREASING_Y
    low, high = header["dataWindow"]
    assert (high - low + 1).tolist() == [WIDTH, HEIGHT]
    library = OpenEXR.File(str(path), separate_channels=True).channels()
    assert library["dn"].type() == OpenEXR.UINT and library["flags"].type() == OpenEXR.HALF
    rows = ExrRows(path)
    assert (rows.width, rows.height) == (WIDTH, HEIGHT)
    assert rows.channels == {k: channels[k].dtype for k in sorted(channels)}
    assert rows.attributes == ATTRIBUTES
    for name, array in channels.items():
        assert _same_bits(read[name], array), name
        assert _same_bits(np.asarray(rows[name]), array), name
        mapped, attributes = read_channel(path, name)
        assert _same_bits(np.asarray(mapped), array) and attributes == ATTRIBUTES
    assert not rows["irradiance"].flags.writeable
    assert read["dn"][0, 0] == 0 and read["dn"][0, 1] == 2**32 - 1


def test_library_written_uncompressed_file_maps_identically(tmp_path: Path) -> None:
    channels = _channels()
    path = tmp_path / "library.exr"
    _library_write(path, channels, ATTRIBUTES)
    rows = ExrRows(path)
    assert rows.attributes == ATTRIBUTES
    assert (rows.width, rows.height) == (WIDTH, HEIGHT)
    for name, array in channels.items():
        assert _same_bits(np.asarray(rows[name]), array), name


def test_several_row_blocks_equal_one_write(tmp_path: Path) -> None:
    channels = _channels()
    whole, blocks = tmp_path / "whole.exr", tmp_path / "blocks.exr"
    write_exr(whole, channels, ATTRIBUTES)
    dtypes = {k: v.dtype for k, v in channels.items()}
    with ExrRowWriter(blocks, WIDTH, HEIGHT, dtypes, ATTRIBUTES) as writer:
        for start, stop in [(0, 1), (1, 1), (1, 10), (10, 36), (36, HEIGHT)]:
            writer.write_rows({k: v[start:stop] for k, v in channels.items()})
            assert writer.rows_written == stop
    assert blocks.read_bytes() == whole.read_bytes()
    assert _listing(tmp_path) == ["blocks.exr", "whole.exr"]


def test_rewrite_is_byte_identical(tmp_path: Path) -> None:
    first, second = tmp_path / "a.exr", tmp_path / "b.exr"
    write_exr(first, _channels(), ATTRIBUTES)
    write_exr(second, _channels(), ATTRIBUTES)
    assert first.read_bytes() == second.read_bytes()
    write_exr(first, _channels(), ATTRIBUTES)  # overwrite in place
    assert first.read_bytes() == second.read_bytes()
    assert _listing(tmp_path) == ["a.exr", "b.exr"]


def test_attributes_round_trip(tmp_path: Path) -> None:
    attributes = {**ATTRIBUTES, "empty": "", "x" * 31: "long name", "nul": "a\0b"}
    path = tmp_path / "frames.exr"
    write_exr(path, {"irradiance": _strips()}, attributes)
    assert ExrRows(path).attributes == attributes
    _, header = _library_read(path)
    assert {k: header[k] for k in attributes if k != "nul"} == {
        k: v for k, v in attributes.items() if k != "nul"
    }


def test_non_contiguous_input_keeps_row_order(tmp_path: Path) -> None:
    base = np.arange(24, dtype=np.float32).reshape(4, 6)
    view = base.T[::-1]  # (6, 4), neither C- nor F-contiguous
    path = tmp_path / "frames.exr"
    write_exr(path, {"irradiance": view}, {})
    assert _same_bits(np.asarray(ExrRows(path)["irradiance"]), np.ascontiguousarray(view))
    assert _same_bits(_library_read(path)[0]["irradiance"], np.ascontiguousarray(view))


def test_one_pixel_image(tmp_path: Path) -> None:
    path = tmp_path / "frames.exr"
    write_exr(path, {"dn": np.full((1, 1), 2**32 - 1, np.uint32)}, {})
    assert ExrRows(path)["dn"].tolist() == [[2**32 - 1]]
    assert _library_read(path)[0]["dn"].tolist() == [[2**32 - 1]]


def test_header_longer_than_one_mebibyte(tmp_path: Path) -> None:
    path = tmp_path / "frames.exr"
    attributes = {"sunstrip_notes": "n" * (3 << 20)}
    strips = _strips()
    write_exr(path, {"irradiance": strips}, attributes)
    rows = ExrRows(path)
    assert rows.attributes == attributes
    assert _same_bits(np.asarray(rows["irradiance"]), strips)
    assert _same_bits(_library_read(path)[0]["irradiance"], strips)


def test_library_file_with_long_header_maps(tmp_path: Path) -> None:
    path = tmp_path / "library.exr"
    strips = _strips()
    _library_write(path, {"irradiance": strips}, {"sunstrip_notes": "n" * (3 << 20)})
    assert _same_bits(np.asarray(ExrRows(path)["irradiance"]), strips)


# --- writer errors and atomicity ----------------------------------------------------------


@pytest.mark.parametrize(
    ("rows", "match"),
    [
        ({"irradiance": np.zeros((2, WIDTH))}, "expected"),
        ({"irradiance": np.zeros((2, WIDTH), ">f4")}, "expected"),
        ({"irradiance": np.zeros((2, WIDTH), np.uint32)}, "expected"),
        ({"irradiance": np.zeros((2, WIDTH + 1), np.float32)}, "expected"),
        ({"irradiance": np.zeros(WIDTH, np.float32)}, "expected"),
        ({"irradiance": np.zeros((1, 2, WIDTH), np.float32)}, "expected"),
        ({"irradiance": [[0.0] * WIDTH]}, "got list"),
        ({}, "channels"),
        ({"irradiance": np.zeros((2, WIDTH), np.float32), "x": np.zeros((2, WIDTH))}, "channels"),
        ({"irradiance": np.zeros((HEIGHT + 1, WIDTH), np.float32)}, "more than"),
    ],
)
def test_write_rows_rejects_bad_rows(tmp_path: Path, rows, match: str) -> None:
    path = tmp_path / "frames.exr"
    with pytest.raises(ValueError, match=match) as excinfo:
        with ExrRowWriter(path, WIDTH, HEIGHT, {"irradiance": np.float32}, {}) as writer:
            writer.write_rows(rows)
    assert "\n" not in str(excinfo.value)
    assert _listing(tmp_path) == []


def test_rows_differ_in_count(tmp_path: Path) -> None:
    dtypes = {"a": np.float32, "b": np.uint32}
    with pytest.raises(ValueError, match="row count"):
        with ExrRowWriter(tmp_path / "f.exr", WIDTH, HEIGHT, dtypes, {}) as writer:
            writer.write_rows({"a": np.zeros((2, WIDTH), np.float32),
                               "b": np.zeros((3, WIDTH), np.uint32)})
    assert _listing(tmp_path) == []


def test_too_many_rows_over_several_blocks(tmp_path: Path) -> None:
    with ExrRowWriter(tmp_path / "f.exr", WIDTH, 3, {"a": np.float32}, {}) as writer:
        writer.write_rows({"a": np.zeros((2, WIDTH), np.float32)})
        with pytest.raises(ValueError, match="more than 3 rows"):
            writer.write_rows({"a": np.zeros((2, WIDTH), np.float32)})
        writer.write_rows({"a": np.ones((1, WIDTH), np.float32)})
    assert ExrRows(tmp_path / "f.exr")["a"][:, 0].tolist() == [0.0, 0.0, 1.0]


@pytest.mark.parametrize(
    ("width", "height", "channels", "attributes", "match"),
    [
        (0, 3, {"a": np.float32}, {}, "image size"),
        (3, 0, {"a": np.float32}, {}, "image size"),
        (3, 3, {}, {}, "at least one channel"),
        (3, 3, {"a": np.float64}, {}, "not float32, float16 or uint32"),
        (3, 3, {"a": np.int32}, {}, "not float32, float16 or uint32"),
        (3, 3, {"": np.float32}, {}, "non-empty string"),
        (3, 3, {"a\0b": np.float32}, {}, "without NUL"),
        (3, 3, {"c" * 32: np.float32}, {}, "longer than 31 bytes"),
        (3, 3, {"a": np.float32}, {"sunstrip_n": 3}, "-> str"),
        (3, 3, {"a": np.float32}, {"compression": "none"}, "custom name"),
        (3, 3, {"a": np.float32}, {"": "x"}, "non-empty string"),
        (3, 3, {"a": np.float32}, {"µ" * 16: "x"}, "longer than 31 bytes"),
    ],
)
def test_writer_rejects_bad_layout(tmp_path: Path, width, height, channels, attributes,
                                   match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ExrRowWriter(tmp_path / "f.exr", width, height, channels, attributes)
    assert _listing(tmp_path) == []


@pytest.mark.parametrize(
    "channels",
    [{}, {"a": np.zeros(3, np.float32)}, {"a": np.zeros((2, 3), np.float32),
                                          "b": np.zeros((3, 2), np.float32)},
     {"a": np.zeros((0, 3), np.float32)}, {"a": [[1.0]]}],
)
def test_write_exr_rejects_bad_channels(tmp_path: Path, channels) -> None:
    with pytest.raises(ValueError):
        write_exr(tmp_path / "f.exr", channels, {})
    assert _listing(tmp_path) == []


def test_close_with_missing_rows_leaves_nothing(tmp_path: Path) -> None:
    path = tmp_path / "frames.exr"
    writer = ExrRowWriter(path, WIDTH, HEIGHT, {"a": np.float32}, {})
    writer.write_rows({"a": np.zeros((HEIGHT - 1, WIDTH), np.float32)})
    assert len(_listing(tmp_path)) == 1  # the hidden temp file
    with pytest.raises(ValueError, match=f"{HEIGHT - 1} of {HEIGHT} rows"):
        writer.close()
    assert _listing(tmp_path) == []


def test_context_with_missing_rows_leaves_existing_target(tmp_path: Path) -> None:
    path = tmp_path / "frames.exr"
    path.write_bytes(b"old content")
    with pytest.raises(ValueError, match="0 of 3 rows"):
        with ExrRowWriter(path, WIDTH, 3, {"a": np.float32}, {}):
            pass
    assert path.read_bytes() == b"old content"
    assert _listing(tmp_path) == ["frames.exr"]


def test_exception_in_block_leaves_target_untouched(tmp_path: Path) -> None:
    path = tmp_path / "frames.exr"
    path.write_bytes(b"old content")
    with pytest.raises(RuntimeError, match="boom"):
        with ExrRowWriter(path, WIDTH, 3, {"a": np.float32}, {}) as writer:
            writer.write_rows({"a": np.zeros((3, WIDTH), np.float32)})
            raise RuntimeError("boom")
    assert path.read_bytes() == b"old content"
    assert _listing(tmp_path) == ["frames.exr"]


def test_rename_failure_leaves_target_untouched(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / "frames.exr"
    path.write_bytes(b"old content")

    def failing_replace(src, dst):
        raise OSError("simulated rename failure")

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(OSError, match="simulated"):
        write_exr(path, _channels(), ATTRIBUTES)
    assert path.read_bytes() == b"old content"
    assert _listing(tmp_path) == ["frames.exr"]


def test_temp_file_is_hidden_beside_target(tmp_path: Path) -> None:
    writer = ExrRowWriter(tmp_path / "frames.exr", WIDTH, 1, {"a": np.float32}, {})
    (tmp,) = _listing(tmp_path)
    assert tmp.startswith(".frames.exr.") and tmp.endswith(".tmp.exr")
    writer.write_rows({"a": np.zeros((1, WIDTH), np.float32)})
    writer.close()
    writer.close()  # idempotent
    assert _listing(tmp_path) == ["frames.exr"]
    with pytest.raises(ValueError, match="closed"):
        writer.write_rows({"a": np.zeros((1, WIDTH), np.float32)})


# --- read errors ------------------------------------------------------------------------

READERS = [ExrRows, lambda path: read_channel(path, "irradiance")]
READER_IDS = ["ExrRows", "read_channel"]


@pytest.mark.parametrize("reader", READERS, ids=READER_IDS)
def test_missing_file(tmp_path: Path, reader) -> None:
    path = tmp_path / "frames.exr"
    with pytest.raises(DatasetError) as excinfo:
        reader(path)
    _assert_one_line_error(excinfo, path, "missing")


@pytest.mark.parametrize("reader", READERS, ids=READER_IDS)
@pytest.mark.parametrize("content", [b"", b"v/", b"PNG\r\n not an exr at all\n"])
def test_not_an_exr(tmp_path: Path, reader, content: bytes) -> None:
    path = tmp_path / "frames.exr"
    path.write_bytes(content)
    with pytest.raises(DatasetError) as excinfo:
        reader(path)
    _assert_one_line_error(excinfo, path, "not an OpenEXR file")


@pytest.mark.parametrize("reader", READERS, ids=READER_IDS)
def test_directory_is_not_readable(tmp_path: Path, reader) -> None:
    with pytest.raises(DatasetError) as excinfo:
        reader(tmp_path)
    _assert_one_line_error(excinfo, tmp_path, "cannot read")


@pytest.mark.parametrize("reader", READERS, ids=READER_IDS)
@pytest.mark.parametrize(
    "where",
    ["magic", "version", "header 1/4", "header 1/2", "header end", "offset table",
     "first row header", "rows 2%", "rows 50%", "rows 99%", "last byte"],
)
def test_truncated_file(tmp_path: Path, reader, where: str) -> None:
    path = tmp_path / "frames.exr"
    write_exr(path, {"irradiance": _strips()}, ATTRIBUTES)
    data = path.read_bytes()
    header = _header_length(data, HEIGHT, 4 * WIDTH)
    assert data[header - 1] == 0 and data[header : header + 8] == struct.pack(
        "<Q", header + 8 * HEIGHT
    )
    table_end = header + 8 * HEIGHT
    cut = {
        "magic": 2, "version": 6, "header 1/4": header // 4, "header 1/2": header // 2,
        "header end": header - 1, "offset table": header + 12,
        "first row header": table_end + 5,
        "rows 2%": table_end + (len(data) - table_end) // 50,
        "rows 50%": (table_end + len(data)) // 2, "rows 99%": int(len(data) * 0.99),
        "last byte": len(data) - 1,
    }[where]
    path.write_bytes(data[:cut])
    with pytest.raises(DatasetError) as excinfo:
        reader(path)
    _assert_one_line_error(excinfo, path, "not an OpenEXR file" if cut < 4 else "truncated")


def test_truncated_long_header(tmp_path: Path) -> None:
    path = tmp_path / "frames.exr"
    write_exr(path, {"irradiance": _strips()}, {"sunstrip_notes": "n" * (3 << 20)})
    path.write_bytes(path.read_bytes()[: 2 << 20])
    with pytest.raises(DatasetError) as excinfo:
        ExrRows(path)
    _assert_one_line_error(excinfo, path, "truncated or corrupt header")


@pytest.mark.parametrize("reader", READERS, ids=READER_IDS)
def test_missing_channel(tmp_path: Path, reader) -> None:
    path = tmp_path / "frames.exr"
    write_exr(path, {"dark": _strips()}, ATTRIBUTES)
    with pytest.raises(DatasetError) as excinfo:
        reader(path)["irradiance"] if reader is ExrRows else reader(path)
    _assert_one_line_error(excinfo, path, "no channel 'irradiance'")


def test_missing_channel_in_compressed_file(tmp_path: Path) -> None:
    path = tmp_path / "frames.exr"
    _library_write(path, {"dark": _strips()}, {}, compression=OpenEXR.ZIP_COMPRESSION)
    with pytest.raises(DatasetError) as excinfo:
        read_channel(path, "irradiance")
    _assert_one_line_error(excinfo, path, "no channel 'irradiance'")


@pytest.mark.parametrize(
    "compression", [OpenEXR.ZIP_COMPRESSION, OpenEXR.ZIPS_COMPRESSION, OpenEXR.PIZ_COMPRESSION]
)
def test_compressed_file_read_channel_falls_back(tmp_path: Path, compression) -> None:
    channels = _channels()
    path = tmp_path / "frames.exr"
    _library_write(path, channels, ATTRIBUTES, compression=compression)
    with pytest.raises(DatasetError) as excinfo:
        ExrRows(path)
    _assert_one_line_error(excinfo, path, "compressed EXR")
    for name, array in channels.items():
        pixels, attributes = read_channel(path, name)
        assert _same_bits(pixels, array), name
        assert attributes == ATTRIBUTES


def test_decreasing_line_order_falls_back(tmp_path: Path) -> None:
    strips = _strips()
    path = tmp_path / "frames.exr"
    _library_write(path, {"irradiance": strips}, {}, lineOrder=OpenEXR.DECREASING_Y)
    with pytest.raises(DatasetError) as excinfo:
        ExrRows(path)
    _assert_one_line_error(excinfo, path, "line order")
    assert _same_bits(read_channel(path, "irradiance")[0], strips)


def test_tiled_uncompressed_file_falls_back(tmp_path: Path) -> None:
    strips = _strips()
    path = tmp_path / "frames.exr"
    tiles = OpenEXR.TileDescription()
    tiles.xSize, tiles.ySize = 16, 16
    header = {"compression": OpenEXR.NO_COMPRESSION, "type": OpenEXR.tiledimage, "tiles": tiles}
    OpenEXR.File(header, {"irradiance": strips}).write(str(path))
    with pytest.raises(DatasetError) as excinfo:
        ExrRows(path)
    _assert_one_line_error(excinfo, path, "tiled")
    assert _same_bits(read_channel(path, "irradiance")[0], strips)


def test_library_written_half_channel_maps(tmp_path: Path) -> None:
    strips, half = _strips(), _half()
    path = tmp_path / "frames.exr"
    _library_write(path, {"irradiance": strips, "preview": half}, {})
    rows = ExrRows(path)
    assert _same_bits(np.asarray(rows["irradiance"]), strips)
    assert _same_bits(np.asarray(rows["preview"]), half)


def _patch(path: Path, offset: int, data: bytes) -> None:
    content = bytearray(path.read_bytes())
    content[offset : offset + len(data)] = data
    path.write_bytes(bytes(content))


def test_bad_offset_table(tmp_path: Path) -> None:
    path = tmp_path / "frames.exr"
    write_exr(path, {"irradiance": _strips()}, {})
    header = _header_length(path.read_bytes(), HEIGHT, 4 * WIDTH)
    _patch(path, header + 8 * 20, struct.pack("<Q", 12345))  # one entry in the middle
    with pytest.raises(DatasetError) as excinfo:
        ExrRows(path)
    _assert_one_line_error(excinfo, path, "offset table")


def test_bad_scan_line_header(tmp_path: Path) -> None:
    path = tmp_path / "frames.exr"
    write_exr(path, {"irradiance": _strips()}, {})
    header = _header_length(path.read_bytes(), HEIGHT, 4 * WIDTH)
    _patch(path, header + 8 * HEIGHT, struct.pack("<i", 7))  # y of the first row
    with pytest.raises(DatasetError) as excinfo:
        ExrRows(path)
    _assert_one_line_error(excinfo, path, "scan line headers")


@pytest.mark.parametrize(
    ("old", "new"),
    [
        (b"channels\0chlist\0", b"channels\0chlist\xff"),  # type name runs on
        (b"dataWindow\0box2i\0\x10\0\0\0", b"dataWindow\0box2i\0\x0c\0\0\0"),  # short box
        (b"dataWindow\0box2i\0\x10\0\0\0", b"dataWindow\0box2i\0\xf0\xff\xff\xff"),  # n < 0
        (b"irradiance\0\x02\0\0\0", b"irradiance\0\x07\0\0\0"),  # unknown pixel type
        (b"\0\0\0\0\x01\0\0\0\x01\0\0\0\0", b"\0\0\0\0\x02\0\0\0\x01\0\0\0\0"),  # subsampled
        (b"dataWindow\0box2i\0", b"dataWindoX\0box2i\0"),  # no dataWindow
        (b"sunstrip_units\0string\0", b"sunstrip_units\0string\0\xff\xff\xff\x7f"),  # huge n
    ],
)
def test_corrupt_header(tmp_path: Path, old: bytes, new: bytes) -> None:
    path = tmp_path / "frames.exr"
    write_exr(path, {"irradiance": _strips()}, ATTRIBUTES)
    data = path.read_bytes()
    assert data.count(old) == 1
    path.write_bytes(data.replace(old, new, 1)[: len(data)])
    with pytest.raises(DatasetError) as excinfo:
        ExrRows(path)
    _assert_one_line_error(excinfo, path, "corrupt")


def test_empty_data_window(tmp_path: Path) -> None:
    path = tmp_path / "frames.exr"
    write_exr(path, {"irradiance": _strips()}, {})
    data = path.read_bytes()
    window = struct.pack("<iiii", 0, 0, WIDTH - 1, HEIGHT - 1)
    path.write_bytes(data.replace(window, struct.pack("<iiii", 5, 0, 0, HEIGHT - 1), 1))
    with pytest.raises(DatasetError) as excinfo:
        ExrRows(path)
    _assert_one_line_error(excinfo, path, "empty data window")
