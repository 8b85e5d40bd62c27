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
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def chunk_text(data: bytes) -> str | None:
    """The CSV rows stored in a chunk's bytes by :func:`chunk_bytes`, or None."""
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        return z["csv"].tobytes().decode() if "csv" in z.files else None


def frame_from_bytes(data: bytes) -> pd.DataFrame:
    """Inverse of :func:`frame_bytes`."""
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        columns = z["columns"].tolist()
        floats = z["float_columns"].tolist()
        df = pd.DataFrame(z["floats"].T, columns=floats)
        for j, col in enumerate(columns):
            if col not in df.columns:
                values = z[f"c{j}"]
                df[col] = values.astype(object) if values.dtype.kind == "U" else values
    return df[columns] if list(df.columns) != columns else df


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
