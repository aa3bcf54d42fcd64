"""The two-part layout of exposed.exr: an uncompressed dense part (memory-mapped) and a
ZIP part of sparse channels (sunstrip.exr_write, sunstrip.exr_read, sunstrip.exr_format)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenEXR
import pytest
from hypothesis import given
from hypothesis import strategies as st

from sunstrip.dataset import DatasetError
from sunstrip.exr_format import ZIP_LINES, zip_decode, zip_encode
from sunstrip.exr_read import ExrRows
from sunstrip.exr_write import ExrRowWriter

WIDTH, HEIGHT = 150, 16 * 7 + 5  # a partial last ZIP chunk
ATTRIBUTES = {"sunstrip_config_hash": "0123abcd"}


def _data(seed: int = 0):
    rng = np.random.default_rng(seed)
    dn = rng.integers(0, 4096, (HEIGHT, WIDTH)).astype(np.uint32)
    dn_y = rng.integers(0, 4096, (HEIGHT, WIDTH)).astype(np.uint32)
    flags = np.zeros((HEIGHT, WIDTH), np.float16)
    flags[20, 3], flags[21, 140], flags[HEIGHT - 1, 0] = 1, 6, 4  # chunk 1 and the last
    flags_y = np.zeros((HEIGHT, WIDTH), np.float16)
    flags_y[50:52] = rng.integers(0, 8, (2, WIDTH))
    return {"dn": dn, "dn_y": dn_y}, {"flags": flags, "flags_y": flags_y}


def _write(path: Path, dense, sparse, blocks=((64, HEIGHT), (0, 64)), durable=True) -> None:
    """Dense rows in the given (any) block order, sparse chunks in row order."""
    writer = ExrRowWriter(path, WIDTH, HEIGHT, {k: v.dtype for k, v in dense.items()},
                          ATTRIBUTES, sparse={k: v.dtype for k, v in sparse.items()},
                          part_names=("dn", "flags"), durable=durable)
    with writer:
        target, encoder = writer.allocate(), writer.sparse_target()
        for lo, hi in blocks:
            rows = target.empty_rows(lo, hi - lo)
            for name, array in dense.items():
                rows[name] = array[lo:hi]
            target.write(rows)
        for lo, hi in sorted(blocks):
            writer.append_sparse(lo, encoder.encode(lo, {k: v[lo:hi] for k, v in sparse.items()}))


def test_the_library_reads_both_parts_and_the_dense_part_maps(tmp_path: Path) -> None:
    dense, sparse = _data()
    path = tmp_path / "exposed.exr"
    _write(path, dense, sparse)
    exr = OpenEXR.File(str(path), separate_channels=True)
    assert [p.name() for p in exr.parts] == ["dn", "flags"]
    assert exr.parts[0].header["compression"] == OpenEXR.NO_COMPRESSION
    assert exr.parts[1].header["compression"] == OpenEXR.ZIP_COMPRESSION
    assert exr.parts[0].header["sunstrip_config_hash"] == "0123abcd"
    for name, array in {**dense, **sparse}.items():
        part = exr.parts[0] if name.startswith("dn") else exr.parts[1]
        got = part.channels[name].pixels
        assert got.dtype == array.dtype and np.array_equal(got, array), name
    rows = ExrRows(path)
    assert rows.parts == ["dn", "flags"] and rows.attributes == ATTRIBUTES
    assert isinstance(rows["dn"], np.memmap)
    assert np.array_equal(rows["dn"], dense["dn"]) and np.array_equal(rows["dn_y"], dense["dn_y"])
    decoded = rows.read_part("flags")
    for name, array in sparse.items():
        assert decoded[name].dtype == np.float16 and np.array_equal(decoded[name], array)


def test_all_zero_chunks_are_small_and_the_file_is_deterministic(tmp_path: Path) -> None:
    dense, sparse = _data()
    a, b = tmp_path / "a.exr", tmp_path / "b.exr"
    _write(a, dense, sparse)
    _write(b, dense, sparse, blocks=((0, 32), (32, HEIGHT)), durable=False)
    assert a.read_bytes() == b.read_bytes()
    dense_bytes = HEIGHT * (12 + WIDTH * 8)
    sparse_raw = HEIGHT * WIDTH * 4
    assert a.stat().st_size - dense_bytes < sparse_raw / 8


def test_incompressible_chunk_is_stored_raw_and_still_read(tmp_path: Path) -> None:
    dense, sparse = _data()
    noisy = np.random.default_rng(3).integers(1, 2**15, (HEIGHT, WIDTH), dtype=np.uint16)
    sparse["flags"][:ZIP_LINES] = noisy[:ZIP_LINES].view(np.float16)
    writer = ExrRowWriter(tmp_path / "x.exr", WIDTH, HEIGHT, {"dn": np.uint32}, {},
                          sparse={"flags": np.float16})
    chunks = writer.sparse_target().encode(0, {"flags": sparse["flags"]})
    writer.abort()
    assert len(chunks[0]) == ZIP_LINES * WIDTH * 2  # raw: deflate did not shrink it
    assert chunks[2] is None and isinstance(chunks[1], bytes)
    path = tmp_path / "exposed.exr"
    _write(path, {"dn": dense["dn"]}, {"flags": sparse["flags"]})
    got = OpenEXR.File(str(path), separate_channels=True).parts[1].channels["flags"].pixels
    assert np.array_equal(got.view(np.uint16), sparse["flags"].view(np.uint16))
    assert np.array_equal(ExrRows(path).read_part("flags")["flags"].view(np.uint16),
                          sparse["flags"].view(np.uint16))


def test_sparse_chunks_out_of_order_or_missing_are_refused(tmp_path: Path) -> None:
    dense, sparse = _data()
    path = tmp_path / "exposed.exr"
    path.write_bytes(b"old")
    writer = ExrRowWriter(path, WIDTH, HEIGHT, {"dn": np.uint32}, {},
                          sparse={"flags": np.float16})
    target, encoder = writer.allocate(), writer.sparse_target()
    with pytest.raises(ValueError, match="sparse rows from 32, expected 0"):
        writer.append_sparse(32, encoder.encode(32, {"flags": sparse["flags"][32:48]}))
    with pytest.raises(ValueError, match="not whole chunks"):
        encoder.encode(8, {"flags": sparse["flags"][8:24]})
    with pytest.raises(ValueError, match="not whole chunks"):
        encoder.encode(0, {"flags": sparse["flags"][:20]})
    rows = target.empty_rows(0, HEIGHT)
    rows["dn"] = dense["dn"]
    target.write(rows)
    writer.append_sparse(0, encoder.encode(0, {"flags": sparse["flags"][:64]}))
    with pytest.raises(ValueError, match="64 of 117 sparse rows"):
        writer.close()
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exposed.exr"]


def test_write_rows_is_for_single_part_files(tmp_path: Path) -> None:
    with ExrRowWriter(tmp_path / "x.exr", WIDTH, 1, {"dn": np.uint32}, {},
                      sparse={"flags": np.float16}) as writer:
        with pytest.raises(ValueError, match="through allocate"):
            writer.write_rows({"dn": np.zeros((1, WIDTH), np.uint32)})
        writer.abort()


def test_corrupt_sparse_chunk_and_unknown_part_give_one_line_errors(tmp_path: Path) -> None:
    dense, sparse = _data()
    path = tmp_path / "exposed.exr"
    _write(path, {"dn": dense["dn"]}, {"flags": sparse["flags"]})
    rows = ExrRows(path)
    with pytest.raises(DatasetError, match="no part 'nope'"):
        rows.read_part("nope")
    data = bytearray(path.read_bytes())
    data[-3] ^= 0xFF  # inside the last (deflated) chunk
    path.write_bytes(bytes(data))
    with pytest.raises(DatasetError) as excinfo:
        ExrRows(path).read_part("flags")
    message = str(excinfo.value)
    assert message.startswith(f"{path}: ") and "corrupt" in message and "\n" not in message


@given(st.binary(min_size=1, max_size=4000))
def test_zip_codec_round_trips(raw: bytes) -> None:
    assert zip_decode(zip_encode(raw), len(raw)) == raw


def test_a_full_disk_fails_at_allocate_in_one_line(tmp_path: Path, monkeypatch) -> None:
    def full(fd, offset, length):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("os.posix_fallocate", full)
    path = tmp_path / "exposed.exr"
    writer = ExrRowWriter(path, WIDTH, HEIGHT, {"dn": np.uint32}, {},
                          sparse={"flags": np.float16})
    with pytest.raises(DatasetError) as excinfo:
        writer.allocate()
    writer.abort()
    assert str(excinfo.value) == (f"{path}: cannot allocate {writer._start + HEIGHT * 612} "
                                  "bytes (No space left on device)")
    assert list(tmp_path.iterdir()) == []


def test_offset_tables_written_in_pieces_are_whole(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr("sunstrip.exr_write._TABLE_ROWS", 7)
    dense, sparse = _data()
    path = tmp_path / "exposed.exr"
    _write(path, dense, sparse)
    exr = OpenEXR.File(str(path), separate_channels=True)
    assert np.array_equal(exr.parts[0].channels["dn"].pixels, dense["dn"])
    assert np.array_equal(ExrRows(path).read_part("flags")["flags"], sparse["flags"])


@pytest.mark.parametrize("height", [1, 5, 16, 17])
def test_short_images_round_trip(tmp_path: Path, height: int) -> None:
    rng = np.random.default_rng(height)
    dn = rng.integers(0, 4096, (height, 3)).astype(np.uint32)
    flags = np.zeros((height, 3), np.float16)
    flags[-1, 1] = 2
    path = tmp_path / "short.exr"
    with ExrRowWriter(path, 3, height, {"dn": np.uint32}, {}, sparse={"flags": np.float16},
                      part_names=("dn", "flags")) as writer:
        target = writer.allocate()
        rows = target.empty_rows(0, height)
        rows["dn"] = dn
        target.write(rows)
        writer.append_sparse(0, writer.sparse_target().encode(0, {"flags": flags}))
    exr = OpenEXR.File(str(path), separate_channels=True)
    assert np.array_equal(exr.parts[0].channels["dn"].pixels, dn)
    assert np.array_equal(exr.parts[1].channels["flags"].pixels, flags)
    assert np.array_equal(ExrRows(path).read_part("flags")["flags"], flags)


def test_read_part_reads_any_row_range(tmp_path: Path) -> None:
    dense, sparse = _data()
    path = tmp_path / "exposed.exr"
    _write(path, dense, sparse)
    rows = ExrRows(path)
    for first, last in ((0, HEIGHT), (20, 22), (15, 33), (HEIGHT - 1, HEIGHT), (7, 7)):
        got = rows.read_part("flags", (first, last))
        for name, array in sparse.items():
            assert np.array_equal(got[name], array[first:last]), (first, last)
    with pytest.raises(ValueError, match="outside"):
        rows.read_part("flags", (5, HEIGHT + 1))


def _rows_file(path: Path, dense, blocks, monkeypatch=None, files=None) -> bytes:
    """Write ``dense["dn"]`` in ``blocks`` through RowTarget.write; the file's bytes."""
    writer = ExrRowWriter(path, WIDTH, HEIGHT, {"dn": np.uint32}, {})
    target = writer.allocate()
    handles = target.open() if files is None else files(target)
    for lo, hi in blocks:
        rows = target.empty_rows(lo, hi - lo, target.scratch(HEIGHT))
        rows["dn"] = dense["dn"][lo:hi]
        target.write(rows, handles)
    handles.close()
    writer.close()
    return path.read_bytes()


BLOCKS = ((0, 7), (7, 40), (40, 41), (41, HEIGHT))  # ends inside and across 4 KiB pages


def test_direct_and_plain_writes_give_the_same_file(tmp_path: Path) -> None:
    from sunstrip.row_io import RowFiles

    dense, _ = _data()
    direct = _rows_file(tmp_path / "a.exr", dense, BLOCKS)
    plain = _rows_file(tmp_path / "b.exr", dense, BLOCKS,
                       files=lambda t: RowFiles(t.open().fd, None))
    assert direct == plain
    assert np.array_equal(ExrRows(tmp_path / "a.exr")["dn"], dense["dn"])


def test_a_file_system_refusing_direct_writes_falls_back(tmp_path: Path, monkeypatch) -> None:
    import errno

    import sunstrip.row_io as row_io

    dense, _ = _data()
    probe = ExrRowWriter(tmp_path / "p.exr", WIDTH, HEIGHT, {"dn": np.uint32}, {})
    files = probe.allocate().open()
    has_direct = files.direct_fd is not None
    files.close()
    probe.abort()
    if not has_direct:
        pytest.skip("this file system refuses O_DIRECT already at open()")
    want = _rows_file(tmp_path / "a.exr", dense, BLOCKS)
    real = row_io._pwrite_all
    calls = {"direct": 0}

    def refuse_direct(fd, data, pos):
        if fd == handles.direct_fd:
            calls["direct"] += 1
            raise OSError(errno.EINVAL, "Invalid argument")
        real(fd, data, pos)

    def opened(target):
        nonlocal handles
        handles = target.open()
        return handles

    handles = None
    monkeypatch.setattr(row_io, "_pwrite_all", refuse_direct)
    assert _rows_file(tmp_path / "b.exr", dense, BLOCKS, files=opened) == want
    assert calls["direct"] == 1  # tried once, then plain writes only


def test_background_rows_write_every_block_and_report_the_first_error(tmp_path: Path,
                                                                      monkeypatch) -> None:
    from sunstrip.row_io import BackgroundRows, RowTarget

    dense, _ = _data()
    path = tmp_path / "x.exr"
    writer = ExrRowWriter(path, WIDTH, HEIGHT, {"dn": np.uint32}, {})
    background = BackgroundRows(writer.allocate(), 10, depth=2)
    for lo in range(0, HEIGHT, 10):  # more blocks than buffers: they take turns
        rows = background.rows(lo, min(10, HEIGHT - lo))
        rows["dn"] = dense["dn"][lo:lo + len(rows)]
        background.submit(rows)
    background.close()
    writer.close()
    assert np.array_equal(ExrRows(path)["dn"], dense["dn"])

    writer = ExrRowWriter(tmp_path / "y.exr", WIDTH, HEIGHT, {"dn": np.uint32}, {})
    background = BackgroundRows(writer.allocate(), 10, depth=2)
    real = RowTarget.write

    def fails_on_row_10(self, rows, files=None):
        if rows["y"][0] == 10:
            raise OSError(28, "No space left on device")
        real(self, rows, files)

    monkeypatch.setattr(RowTarget, "write", fails_on_row_10)
    for lo in (0, 10):
        background.submit(background.rows(lo, 10))
    with pytest.raises(OSError, match="No space"):
        background.flush()
    with pytest.raises(OSError, match="No space"):
        background.submit(background.rows(20, 10))
    with pytest.raises(OSError):
        background.close()
    writer.abort()
