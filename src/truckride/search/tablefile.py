"""The grid's table files: ``table.csv`` (text, exact) and ``table.npz``, and its chunks' bytes.

Both formats hold the same table, every float exactly: CSV writes each float as its shortest
round-trip repr; ``.npz`` holds the float64 columns as one array. This module needs only numpy
and pandas, so a report reads a table without the grid's worker machinery.
"""
from __future__ import annotations

import csv
import io
import os
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pandas as pd

from truckride.errors import ParameterError

#: The table's file names in a grid folder, in the order they are looked for.
TABLE_NAMES = ("table.csv", "table.npz")


def csv_text(table: pd.DataFrame, header: bool = True) -> str:
    """A table as CSV text, every float as its shortest round-trip repr (exact on reading).

    The csv module formats Python floats with repr in C, several times faster than pandas'
    per-value ``float_format``.
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    if header:
        w.writerow(table.columns)
    w.writerows(zip(*[table[c].tolist() for c in table.columns]))
    return buf.getvalue()


def frame_bytes(df: pd.DataFrame, text: str | None = None) -> bytes:
    """A table as an uncompressed ``.npz`` (no pickles), with its CSV rows ``text`` if given
    (see :func:`chunk_text`).

    The float64 columns go into one 2-D array (``floats``, a row per column): a file of a few
    arrays reads and writes in a memory copy, where an array per column costs a header each
    (about 0.5 ms per array to parse). Other columns are stored one by one, text as unicode.
    """
    buf = io.BytesIO()
    _write_npz(buf, _frame_arrays(df, text))
    return buf.getvalue()


def write_frame_npz(df: pd.DataFrame, path) -> None:
    """Write :func:`frame_bytes` of a table straight to ``path``, through a temporary file.

    Streaming to the file saves the two in-memory copies of ``frame_bytes`` (a table of 10^6
    designs is 2 GB).
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        _write_npz(f, _frame_arrays(df))
    os.replace(tmp, path)


def _write_npz(fp, arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` as an uncompressed ``.npz``, the layout ``np.savez`` writes (a ZIP64
    member ``<name>.npy`` each, NumPy format 1.0 headers: NEP 1), which ``np.load`` reads.

    ``np.savez`` copies each array into 16 MiB byte strings on its way to the archive;
    here a numeric array's own buffer is written (and its CRC-32 taken) in place: measured,
    a table of 30 MB saved in 0.02-0.03 s against 0.03-0.07 s.
    """
    with zipfile.ZipFile(fp, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for name, a in arrays.items():
            a = np.ascontiguousarray(a)
            if a.dtype.hasobject:
                raise ParameterError(f"column array {name}", a.dtype, "must not hold Python objects")
            with zf.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array_header_1_0(member, np.lib.format.header_data_from_array_1_0(a))
                # Numeric buffers go as they are; text (a few names) as a copy, since a
                # memoryview of a unicode array cannot be cast to bytes.
                member.write(memoryview(a).cast("B") if a.dtype.kind in "biuf" and a.size else a.tobytes())


def _frame_arrays(df: pd.DataFrame, text: str | None = None) -> dict[str, np.ndarray]:
    columns = list(df.columns)
    # One look at the dtypes: df[c] per column builds a Series each, 60 % of this function.
    is_float = (df.dtypes == np.float64).to_numpy()
    floats = [c for c, f in zip(columns, is_float) if f]
    arrays = {"columns": np.array(columns, dtype=str), "float_columns": np.array(floats, dtype=str),
              "floats": np.ascontiguousarray(df[floats].to_numpy(dtype=np.float64).T)}
    if text is not None:
        arrays["csv"] = np.frombuffer(text.encode(), dtype=np.uint8)
    for j, (col, f) in enumerate(zip(columns, is_float)):
        if f:
            continue
        values = df[col].to_numpy()
        if values.dtype.kind not in "fiub":
            values = values.astype(str)
        arrays[f"c{j}"] = values
    return arrays


def chunk_text(data: bytes) -> str | None:
    """The CSV rows stored in a chunk's bytes by :func:`chunk_bytes`, or None."""
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        return z["csv"].tobytes().decode() if "csv" in z.files else None


def chunk_arrays(data: bytes) -> dict[str, np.ndarray]:
    """The arrays of :func:`frame_bytes`' bytes, by name, without building a DataFrame.

    A grid places each chunk's arrays into one table (:class:`TableAssembler`) and builds one
    DataFrame at the end: building one per chunk cost three times the reading (9 of 13 ms for
    a chunk of 977 designs x 243 columns, measured). The arrays are read-only views of
    ``data`` (see :func:`_stored_npz_arrays`).
    """
    return {name: a for name, a in _stored_npz_arrays(data).items() if name != "csv"}


def _stored_npz_arrays(data: bytes) -> dict[str, np.ndarray]:
    """The arrays of an uncompressed ``.npz`` as views of its bytes, each member's CRC checked.

    ``np.load`` copies every member through ``zipfile``'s buffered reader; a member stored
    without compression (as ``np.savez`` writes) is a ``.npy`` image at a known offset of the
    archive (PKWARE APPNOTE 4.3.7: a 30-byte local header, the name, the extra field, then the
    data), so it is read in place. Compressed members take the ``zipfile`` path.
    """
    view = memoryview(data)
    out = {}
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        for info in zf.infolist():
            name = info.filename.removesuffix(".npy")
            if info.compress_type != zipfile.ZIP_STORED:
                out[name] = np.load(io.BytesIO(zf.read(info)), allow_pickle=False)
                continue
            head = info.header_offset
            start = head + 30 + int.from_bytes(view[head + 26:head + 28], "little") \
                + int.from_bytes(view[head + 28:head + 30], "little")
            member = view[start:start + info.file_size]
            if zlib.crc32(member) != info.CRC:
                raise ParameterError("chunk", info.filename, "fails its CRC check: the file is damaged")
            f = io.BytesIO(member[:min(len(member), 65546)])  # the .npy header is at most 64 KiB
            version = np.lib.format.read_magic(f)
            read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) \
                else np.lib.format.read_array_header_2_0
            shape, fortran_order, dtype = read_header(f)
            if dtype.hasobject:
                raise ParameterError("chunk", info.filename, "holds Python objects; only plain arrays are read")
            count = int(np.prod(shape, dtype=np.int64))
            a = np.frombuffer(member, dtype=dtype, count=count, offset=f.tell())
            out[name] = a.reshape(shape, order="F" if fortran_order else "C")
    return out


class TableAssembler:
    """A table of ``n_rows`` rows built from chunks (:func:`chunk_arrays`) that arrive in any order.

    The float columns of each chunk are copied into one preallocated (columns, rows) array as
    the chunk arrives, so the chunk's bytes can go at once: a grid's main process holds its
    table once, not its chunks and the table besides (a table of 10^6 designs is 2 GB).

    Parameters
    ----------
    n_rows : int
    """

    def __init__(self, n_rows: int):
        self.n_rows = int(n_rows)
        self._columns: list[str] | None = None
        self._floats: list[str] | None = None
        self._block: np.ndarray | None = None
        self._others: dict[int, dict[str, np.ndarray]] = {}
        self._rows = 0

    def add(self, start: int, part: dict[str, np.ndarray]) -> None:
        """Place a chunk's arrays at rows ``start`` onward.

        Raises
        ------
        ParameterError
            If the chunk holds other columns than the first one added, or rows outside the table.
        """
        columns, floats = part["columns"].tolist(), part["float_columns"].tolist()
        if self._columns is None:
            self._columns, self._floats = columns, floats
            self._block = np.empty((len(floats), self.n_rows))
        elif columns != self._columns or floats != self._floats:
            raise ParameterError("chunk", start, f"holds other columns than the first chunk ({len(self._columns)} columns)")
        block = part["floats"]
        stop = start + block.shape[1]
        if start < 0 or stop > self.n_rows or start in self._others:
            raise ParameterError("chunk", start, f"gives rows {start}..{stop - 1} of a table of {self.n_rows} "
                                 "rows, or rows already given")
        self._block[:, start:stop] = block
        self._others[start] = {k: v for k, v in part.items() if k.startswith("c") and k[1:].isdigit()}
        self._rows += stop - start

    def frame(self) -> pd.DataFrame:
        """The table, its float columns one block (no copy), the others at their places.

        Raises
        ------
        ParameterError
            If chunks are missing.
        """
        if self._columns is None or self._rows != self.n_rows:
            raise ParameterError("chunks", f"{self._rows} rows", f"must give all {self.n_rows} rows of the table")
        # block is (columns, rows): its transpose is the (rows, columns) view pandas keeps as is.
        df = pd.DataFrame(self._block.T, columns=self._floats, copy=False)
        float_set = set(self._floats)
        parts = [self._others[k] for k in sorted(self._others)]
        for j, col in enumerate(self._columns):  # ascending, so each lands at its final position
            if col in float_set:
                continue
            values = np.concatenate([p[f"c{j}"] for p in parts])
            df.insert(j, col, values.astype(object) if values.dtype.kind == "U" else values)
        return df


def frame_from_arrays(parts: list[dict[str, np.ndarray]]) -> pd.DataFrame:
    """One table from the :func:`chunk_arrays` of consecutive chunks, rows in order.

    Raises
    ------
    ParameterError
        If the parts do not hold the same columns, or there are none.
    """
    if not parts:
        raise ParameterError("parts", 0, "must hold at least one chunk")
    assembler = TableAssembler(sum(p["floats"].shape[1] for p in parts))
    start = 0
    for part in parts:
        assembler.add(start, part)
        start += part["floats"].shape[1]
    return assembler.frame()


def frame_from_bytes(data: bytes) -> pd.DataFrame:
    """Inverse of :func:`frame_bytes`."""
    return frame_from_arrays([chunk_arrays(data)])


def read_table(path) -> pd.DataFrame:
    """Read a table written by this module (``table.csv`` or ``table.npz``), metrics and
    variables as float64."""
    path = Path(path)
    if path.suffix == ".npz":
        return frame_from_bytes(path.read_bytes())
    return _canonical(pd.read_csv(path))


def write_table_csv(table: pd.DataFrame, path) -> None:
    """Write :func:`csv_text` of a table through a temporary file, so never truncated."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(csv_text(table))
    os.replace(tmp, path)


def _canonical(df: pd.DataFrame) -> pd.DataFrame:
    # %.17g writes an integral float such as 8000.0 as "8000"; converting integer columns
    # (other than design) back keeps the dtypes independent of the values.
    for col in df.columns:
        if col != "design" and pd.api.types.is_integer_dtype(df[col]):
            df[col] = df[col].astype(float)
    return df


def table_path(grid_dir) -> Path | None:
    """The table file of a grid folder (``table.csv`` or ``table.npz``), or None if it has none."""
    for name in TABLE_NAMES:
        path = Path(grid_dir) / name
        if path.is_file():
            return path
    return None


def npz_table_rows(path) -> int:
    """Rows of a ``table.npz``, read from its array header alone (a large table is gigabytes).

    Raises
    ------
    ParameterError
        Naming the file, if it is not a complete table written by :func:`frame_bytes`.
    """
    try:
        with zipfile.ZipFile(path) as zf, zf.open("floats.npy") as f:
            version = np.lib.format.read_magic(f)
            read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            shape, _, _ = read(f)
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        raise ParameterError("results file", str(path), f"is corrupt or truncated (not a table .npz: {exc})") from None
    if len(shape) != 2:
        raise ParameterError("results file", str(path), f"is corrupt (its float array has shape {shape})")
    return int(shape[1])
