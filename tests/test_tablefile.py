"""The table and chunk files: the in-place ``.npz`` reader against ``np.load``, exactly."""
import io

import numpy as np
import pandas as pd
import pytest

from truckride.errors import ParameterError
from truckride.search.tablefile import (TableAssembler, chunk_arrays, frame_arrays, frame_bytes, frame_from_arrays,
                                        frame_from_bytes)


@pytest.fixture
def table():
    rng = np.random.default_rng(7)
    n = 37
    return pd.DataFrame({
        "design": np.arange(n, dtype=np.int64),
        "x": rng.lognormal(size=n),
        "binding": np.where(rng.random(n) < 0.5, "seat travel", "fifth-wheel stroke"),
        "feasible": rng.random(n) < 0.5,
        "a_w": rng.normal(size=n) * 1e-300,  # subnormal-scale floats pass unchanged too
    })


def test_in_place_reader_equals_np_load(table):
    """Every member, its dtype and its shape equal np.load's (the reference reader)."""
    data = frame_bytes(table, "1,2\n")
    fast = chunk_arrays(data)
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        slow = {k: z[k] for k in z.files if k != "csv"}
    assert fast.keys() == slow.keys()
    for k in slow:
        assert fast[k].dtype == slow[k].dtype and fast[k].shape == slow[k].shape
        np.testing.assert_array_equal(fast[k], slow[k])


def test_compressed_npz_is_read_too(table):
    """A member stored compressed (a table re-saved by another tool) takes zipfile's path."""
    buf = io.BytesIO()
    with np.load(io.BytesIO(frame_bytes(table)), allow_pickle=False) as z:
        np.savez_compressed(buf, **{k: z[k] for k in z.files})
    pd.testing.assert_frame_equal(frame_from_bytes(buf.getvalue()), table, check_exact=True)


def test_round_trip_is_exact_and_writable(table):
    """The table comes back bit for bit, in column order, and can be edited (the reader's
    views of the file's bytes are read-only; the table must not be)."""
    back = frame_from_bytes(frame_bytes(table))
    pd.testing.assert_frame_equal(back, table, check_exact=True, check_dtype=False)
    assert list(back.columns) == list(table.columns)
    back.loc[0, "x"] = -1.0
    assert back.loc[0, "x"] == -1.0


def test_parts_join_in_row_order(table):
    parts = [chunk_arrays(frame_bytes(table.iloc[lo:lo + 10])) for lo in range(0, len(table), 10)]
    joined = frame_from_arrays(parts)
    pd.testing.assert_frame_equal(joined, table, check_exact=True, check_dtype=False)


def test_parts_with_other_columns_are_refused(table):
    parts = [chunk_arrays(frame_bytes(table)), chunk_arrays(frame_bytes(table.drop(columns="x")))]
    with pytest.raises(ParameterError, match="chunk = 37: holds other columns"):
        frame_from_arrays(parts)
    with pytest.raises(ParameterError, match="at least one chunk"):
        frame_from_arrays([])


def test_assembler_takes_chunks_in_any_order_and_refuses_gaps_and_overlaps(table):
    """Chunks placed out of order give the table in row order; a missing chunk, one given
    twice or one reaching past the end is refused by name, never a table with stale rows."""
    parts = {lo: chunk_arrays(frame_bytes(table.iloc[lo:lo + 10])) for lo in range(0, len(table), 10)}
    assembler = TableAssembler(len(table))
    for lo in (30, 0, 20, 10):
        assembler.add(lo, parts[lo])
    pd.testing.assert_frame_equal(assembler.frame(), table, check_exact=True, check_dtype=False)
    gap = TableAssembler(len(table))
    for lo in (0, 10, 30):
        gap.add(lo, parts[lo])
    with pytest.raises(ParameterError, match="27 rows.*all 37 rows"):
        gap.frame()
    with pytest.raises(ParameterError, match="chunk = 10: gives rows 10..19.*already"):
        gap.add(10, parts[10])
    with pytest.raises(ParameterError, match="chunk = 30: gives rows 30..39 of a table of 37"):
        TableAssembler(37).add(30, parts[0])


def test_flipped_byte_fails_the_crc_check(table):
    data = bytearray(frame_bytes(table))
    data[data.index(b"floats.npy") + 200] ^= 0x40
    with pytest.raises(ParameterError, match="floats.npy.*CRC"):
        chunk_arrays(bytes(data))


@pytest.mark.parametrize("rows", [37, 0])
def test_writer_gives_what_np_savez_gives(table, tmp_path, rows):
    """The in-place ``.npz`` writer against ``np.savez`` (the reference writer), read back by
    ``np.load``: the same members, dtypes, shapes and values, an empty table included."""
    from truckride.search.tablefile import write_frame_npz
    part = table.iloc[:rows]
    write_frame_npz(part, tmp_path / "t.npz")
    buf = io.BytesIO()
    np.savez(buf, **frame_arrays(part))
    buf.seek(0)
    with np.load(tmp_path / "t.npz", allow_pickle=False) as ours, np.load(buf, allow_pickle=False) as ref:
        assert ours.files == ref.files
        for k in ref.files:
            assert ours[k].dtype == ref[k].dtype and ours[k].shape == ref[k].shape
            np.testing.assert_array_equal(ours[k], ref[k])


def test_table_file_filled_in_place_reads_as_the_written_table(table, tmp_path):
    """A table.npz whose float block is filled through the slot, chunk by chunk in any order
    (as workers do), reads back bit for bit by np.load, zipfile's CRC check and read_table,
    and is the same file as the one written in one go (a fixed time stamp: equal tables give
    equal bytes, whichever way they were written)."""
    import zipfile

    from truckride.search.tablefile import NpzTableFile, place_floats, read_table, write_frame_npz
    path = tmp_path / "table.npz"
    parts = {lo: frame_arrays(table.iloc[lo:lo + 10]) for lo in range(0, len(table), 10)}
    first = parts[0]
    table_file = NpzTableFile(path, first["columns"].tolist(), first["float_columns"].tolist(), len(table))
    assembler = TableAssembler(len(table), table_file)
    for lo in (20, 0, 30, 10):
        if lo == 30:                                   # the main process places one chunk itself
            assembler.add(lo, parts[lo])
        else:
            assert place_floats(table_file.slot, lo, parts[lo])
            assembler.add(lo, {k: v for k, v in parts[lo].items() if k != "floats"}, rows=min(10, len(table) - lo))
    assert not path.exists()                           # not in place before it is complete
    built = assembler.frame()
    table_file.finish(built)
    assert not table_file.tmp.exists()
    with zipfile.ZipFile(path) as zf:
        assert zf.testzip() is None                    # every member's CRC-32 checks
    pd.testing.assert_frame_equal(read_table(path), table, check_exact=True, check_dtype=False)
    with np.load(path, allow_pickle=False) as z:
        np.testing.assert_array_equal(z["floats"], frame_arrays(table)["floats"])
    write_frame_npz(table, tmp_path / "one_go.npz")
    assert (tmp_path / "one_go.npz").read_bytes() == path.read_bytes()


def test_table_file_refuses_other_chunks_and_can_be_discarded(table, tmp_path):
    from truckride.search.tablefile import NpzTableFile, place_floats
    arrays = frame_arrays(table)
    table_file = NpzTableFile(tmp_path / "t.npz", arrays["columns"].tolist(), arrays["float_columns"].tolist(),
                              len(table))
    other = frame_arrays(table.assign(extra=1.0))
    with pytest.raises(ParameterError, match="other float columns"):
        place_floats(table_file.slot, 0, other)
    with pytest.raises(ParameterError, match="rows 30..66 of a table of 37"):
        place_floats(table_file.slot, 30, arrays)
    import dataclasses
    assert not place_floats(dataclasses.replace(table_file.slot, host="elsewhere"), 0, arrays)
    with pytest.raises(ParameterError, match="floats on the file's block"):
        table_file.finish(table)                       # a table that is not on the block
    table_file.discard()
    assert not any(tmp_path.iterdir())
    with pytest.raises(ParameterError, match="table shape"):
        NpzTableFile(tmp_path / "e.npz", ["design"], [], 5)
