"""The table and chunk files: the in-place ``.npz`` reader against ``np.load``, exactly."""
import io

import numpy as np
import pandas as pd
import pytest

from truckride.errors import ParameterError
from truckride.search.tablefile import (TableAssembler, chunk_arrays, frame_bytes, frame_from_arrays,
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
    from truckride.search.tablefile import _frame_arrays, write_frame_npz
    part = table.iloc[:rows]
    write_frame_npz(part, tmp_path / "t.npz")
    buf = io.BytesIO()
    np.savez(buf, **_frame_arrays(part))
    buf.seek(0)
    with np.load(tmp_path / "t.npz", allow_pickle=False) as ours, np.load(buf, allow_pickle=False) as ref:
        assert ours.files == ref.files
        for k in ref.files:
            assert ours[k].dtype == ref[k].dtype and ours[k].shape == ref[k].shape
            np.testing.assert_array_equal(ours[k], ref[k])
