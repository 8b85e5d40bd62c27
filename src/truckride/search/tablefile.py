"""The grid's table files: ``table.csv`` (text, exact) and ``table.npz``, and its chunks' bytes.

Both formats hold the same table, every float exactly: CSV writes each float as its shortest
round-trip repr; ``.npz`` holds the float64 columns as one array. This module needs only numpy
and pandas, so a report reads a table without the grid's worker machinery.
"""
from __future__ import annotations

import csv
import io
import os
import socket
import struct
import zipfile
import zlib
from dataclasses import dataclass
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
    return arrays_bytes(frame_arrays(df, text))


def arrays_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """The arrays of :func:`frame_arrays` as the bytes of an uncompressed ``.npz``."""
    buf = io.BytesIO()
    _write_npz(buf, arrays)
    return buf.getvalue()


def write_frame_npz(df: pd.DataFrame, path) -> None:
    """Write :func:`frame_bytes` of a table straight to ``path``, through a temporary file.

    Streaming to the file saves the two in-memory copies of ``frame_bytes`` (a table of 10^6
    designs is 2 GB).
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        _write_npz(f, frame_arrays(df))
    os.replace(tmp, path)


def _write_npz(fp, arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` as an uncompressed ``.npz``: a stored ZIP64 member ``<name>.npy`` each,
    NumPy format 1.0 headers (NEP 1), the layout ``np.savez`` writes and ``np.load`` reads.

    ``np.savez`` copies each array into 16 MiB byte strings on its way to the archive;
    here a numeric array's own buffer is written (and its CRC-32 taken) in place: measured,
    a table of 30 MB saved in 0.02-0.03 s against 0.03-0.07 s.
    """
    archive = _StoredZip(fp)
    for name, a in arrays.items():
        archive.add_array(name, a)
    archive.close()


def _npy_header(dtype: np.dtype, shape: tuple) -> bytes:
    """The NumPy format 1.0 header of a C-ordered array (NEP 1), as ``np.save`` writes it."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": np.lib.format.dtype_to_descr(np.dtype(dtype)), "fortran_order": False,
              "shape": tuple(int(k) for k in shape)})
    return buf.getvalue()


# ---------------------------------------------------------------------- the ZIP container
# Stored (uncompressed) ZIP64 members, as np.savez writes them. PKWARE APPNOTE 6.3.x: local
# file header 4.3.7, central directory header 4.3.12, ZIP64 extra field 4.5.3, ZIP64 end of
# central directory record and locator 4.3.14-4.3.15, end of central directory 4.3.16.
# Written here rather than through zipfile so that a member's data can be a region of the
# file that other processes fill through a memory map (NpzTableFile).
_LOCAL = struct.Struct("<IHHHHHIIIHH")
_LOCAL_ZIP64 = struct.Struct("<HHQQ")
_CENTRAL = struct.Struct("<IHHHHHHIIIHHHHHII")
_CENTRAL_ZIP64 = struct.Struct("<HHQQQ")
_ZIP64_END = struct.Struct("<IQHHIIQQQQ")
_ZIP64_LOCATOR = struct.Struct("<IIQI")
_END = struct.Struct("<IHHHHIIH")
_VERSION = 45                 # needed to extract ZIP64 (APPNOTE 4.4.3.2)
_MADE_BY = (3 << 8) | _VERSION  # Unix (APPNOTE 4.4.2.2)
_DOS_DATE = (1 << 5) | 1      # 1980-01-01 00:00: a fixed stamp, so equal tables make equal files
_FULL32 = 0xFFFFFFFF          # "see the ZIP64 extra field"
_CRC_FIELD = 14               # offset of the CRC-32 in a local file header


class _StoredZip:
    """A ZIP archive of stored members written one after another to ``fp``, then closed with
    its central directory. Every member is ZIP64, as ``np.savez`` writes them."""

    def __init__(self, fp):
        self.fp = fp
        self.pos = 0
        self.entries: list[list] = []   # [name, crc, size, header offset]

    def write(self, data) -> None:
        """Bytes of the current member (or of the directory, from ``close``)."""
        self.fp.write(data)
        self.pos += memoryview(data).nbytes

    def _local_header(self, name: bytes, crc: int, size: int) -> bytes:
        return (_LOCAL.pack(0x04034B50, _VERSION, 0, 0, 0, _DOS_DATE, crc, _FULL32, _FULL32, len(name),
                            _LOCAL_ZIP64.size)
                + name + _LOCAL_ZIP64.pack(1, _LOCAL_ZIP64.size - 4, size, size))

    def add_array(self, name: str, a: np.ndarray) -> None:
        """Member ``<name>.npy``: the array's ``.npy`` header and data, its CRC-32 taken first."""
        a = np.ascontiguousarray(a)
        if a.dtype.hasobject:
            raise ParameterError(f"column array {name}", a.dtype, "must not hold Python objects")
        header = _npy_header(a.dtype, a.shape)
        # Numeric buffers go as they are; text (a few names) as a copy, since a memoryview
        # of a unicode array cannot be cast to bytes.
        payload = memoryview(a).cast("B") if a.dtype.kind in "biuf" and a.size else a.tobytes()
        crc = zlib.crc32(payload, zlib.crc32(header))
        self.begin(f"{name}.npy", len(header) + memoryview(payload).nbytes, crc)
        self.write(header)
        self.write(payload)

    def begin(self, name: str, size: int, crc: int = 0) -> int:
        """Write a member's local header for ``size`` bytes of data; returns the data's offset.
        Its data follow (written, or reserved by the caller), and ``set_crc`` may set its CRC."""
        encoded = name.encode()
        self.entries.append([encoded, crc, size, self.pos])
        self.write(self._local_header(encoded, crc, size))
        return self.pos

    def skip(self, nbytes: int) -> None:
        """Leave ``nbytes`` of the current member's data to be filled in place."""
        self.pos += nbytes
        self.fp.seek(self.pos)

    def set_crc(self, index: int, crc: int) -> None:
        """Set member ``index``'s CRC-32 in its local header and, at ``close``, the directory."""
        self.entries[index][1] = crc
        self.fp.seek(self.entries[index][3] + _CRC_FIELD)
        self.fp.write(struct.pack("<I", crc))
        self.fp.seek(self.pos)

    def close(self) -> None:
        """The central directory and the end records (the file object stays open)."""
        start = self.pos
        for name, crc, size, offset in self.entries:
            self.write(_CENTRAL.pack(0x02014B50, _MADE_BY, _VERSION, 0, 0, 0, _DOS_DATE, crc, _FULL32, _FULL32,
                                      len(name), _CENTRAL_ZIP64.size, 0, 0, 0, 0o644 << 16, _FULL32)
                        + name + _CENTRAL_ZIP64.pack(1, _CENTRAL_ZIP64.size - 4, size, size, offset))
        size_cd, n = self.pos - start, len(self.entries)
        end64 = self.pos
        self.write(_ZIP64_END.pack(0x06064B50, _ZIP64_END.size - 12, _MADE_BY, _VERSION, 0, 0, n, n, size_cd,
                                    start))
        self.write(_ZIP64_LOCATOR.pack(0x07064B50, 0, end64, 1))
        self.write(_END.pack(0x06054B50, 0, 0, min(n, 0xFFFF), min(n, 0xFFFF), min(size_cd, _FULL32),
                              min(start, _FULL32), 0))


class NpzTableFile:
    """A ``table.npz`` (the layout of :func:`write_frame_npz`) whose float block is filled in
    place, in the file, while the table's chunks are evaluated.

    The float member comes first and its size follows from the table's shape, so its region
    is reserved at once; the processes that evaluate the chunks write their rows into it
    through a shared memory map (:class:`FloatBlockSlot`), and the main process reads the
    table from the same pages. Measured on a 15,625-design grid on two workers, this saves
    the main process receiving, copying and then writing 30 MB. :meth:`finish` adds the other
    columns, the CRC-32 and the central directory and renames the file into place.

    Parameters
    ----------
    path : str or Path
        The table file; ``<path>.tmp`` until :meth:`finish`.
    columns, float_columns : sequence of str
        All the table's columns in order, and its float64 ones.
    n_rows : int
    """

    def __init__(self, path, columns, float_columns, n_rows: int):
        self.path = Path(path)
        self.tmp = self.path.with_name(self.path.name + ".tmp")
        self.columns, self.float_columns = list(columns), list(float_columns)
        shape = (len(self.float_columns), int(n_rows))
        if shape[0] * shape[1] == 0:
            raise ParameterError("table shape", shape, "must have float columns and rows to be filled in place")
        self._header = _npy_header(np.float64, shape)
        self._finishing = False
        self._fp = open(self.tmp, "w+b")
        self._zip = _StoredZip(self._fp)
        offset = self._zip.begin("floats.npy", len(self._header) + 8 * shape[0] * shape[1])
        self._zip.write(self._header)
        self._zip.skip(8 * shape[0] * shape[1])
        self._fp.truncate(self._zip.pos)           # a sparse file: nothing is written twice
        self.slot = FloatBlockSlot(str(self.tmp), offset + len(self._header), shape, tuple(self.float_columns),
                                   socket.gethostname())
        #: The float block, (float columns, rows), as a plain array on the shared pages.
        self.block = np.memmap(self.tmp, dtype="<f8", mode="r+", offset=self.slot.offset,
                               shape=shape).view(np.ndarray)

    def finish(self, table: pd.DataFrame) -> None:
        """Complete the file from ``table``, whose float columns must be :attr:`block`, and
        rename it into place."""
        self._finishing = True
        try:
            self._finish(table)
        except BaseException:
            self._fp.close()
            self.tmp.unlink(missing_ok=True)
            raise

    def _finish(self, table: pd.DataFrame) -> None:
        arrays = frame_arrays(table, floats=False)
        if list(table.columns) != self.columns or arrays["float_columns"].tolist() != self.float_columns \
                or not np.shares_memory(table[self.float_columns[0]].to_numpy(), self.block):
            raise ParameterError("table", f"{len(table.columns)} columns", f"must be the {len(self.columns)} "
                                 "columns the file was opened for, its floats on the file's block")
        # Over the page cache: one pass at memory speed, the GIL released (about 10 ms for 30 MB).
        self._zip.set_crc(0, zlib.crc32(self.block, zlib.crc32(self._header)))
        for name, a in arrays.items():
            self._zip.add_array(name, a)
        self._zip.close()
        self._fp.close()
        os.replace(self.tmp, self.path)

    def discard(self) -> None:
        """Close and delete the unfinished file (nothing once :meth:`finish` has begun: it
        completes the file or deletes it itself)."""
        if self._finishing:
            return
        self._fp.close()
        self.tmp.unlink(missing_ok=True)


@dataclass(frozen=True)
class FloatBlockSlot:
    """Where a :class:`NpzTableFile`'s float block lies, for another process on the same host
    to write rows into (:func:`place_floats`)."""

    path: str
    offset: int
    shape: tuple[int, int]
    float_columns: tuple[str, ...]
    host: str


def place_floats(slot: FloatBlockSlot, start: int, arrays: dict[str, np.ndarray]) -> bool:
    """Write a chunk's float block (:func:`frame_arrays`) at rows ``start`` onward of the
    slot's file; False (nothing written) from another host, whose disk is not this one.

    Raises
    ------
    ParameterError
        If the chunk's float columns are not the file's, or its rows fall outside it.
    """
    if slot.host != socket.gethostname():
        return False
    floats = arrays["float_columns"].tolist()
    block = arrays["floats"]
    if tuple(floats) != slot.float_columns:
        raise ParameterError("chunk", start, f"holds other float columns than the table file ({len(floats)} "
                             f"against {len(slot.float_columns)})")
    if start < 0 or start + block.shape[1] > slot.shape[1]:
        raise ParameterError("chunk", start, f"gives rows {start}..{start + block.shape[1] - 1} of a table of "
                             f"{slot.shape[1]} rows")
    # Mapped for this chunk only: a map kept between chunks would count the pages written so
    # far in the worker's resident memory, which loky takes for a leak (it restarts a worker
    # that grows by 300 MB) and which would pin a deleted file's pages. Mapping costs tens of us.
    target = np.memmap(slot.path, dtype="<f8", mode="r+", offset=slot.offset, shape=slot.shape)
    target[:, start:start + block.shape[1]] = block
    del target  # unmapped here; the pages stay in the file's page cache
    return True


def frame_arrays(df: pd.DataFrame, text: str | None = None, floats: bool = True) -> dict[str, np.ndarray]:
    """The arrays :func:`frame_bytes` stores: ``columns``, ``float_columns``, ``floats`` (the
    float64 columns as one (columns, rows) block; left out if not ``floats``), ``csv`` (the
    rows ``text``, if given) and ``c<j>`` for each other column j."""
    columns = list(df.columns)
    # One look at the dtypes: df[c] per column builds a Series each, 60 % of this function.
    is_float = (df.dtypes == np.float64).to_numpy()
    float_columns = [c for c, f in zip(columns, is_float) if f]
    # The float block first, where NpzTableFile reserves it: both write the same file.
    arrays = {"floats": np.ascontiguousarray(df[float_columns].to_numpy(dtype=np.float64).T)} if floats else {}
    arrays.update(columns=np.array(columns, dtype=str), float_columns=np.array(float_columns, dtype=str))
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
    table_file : NpzTableFile, optional
        Build the table on this file's float block (its columns then bind every chunk).
    """

    def __init__(self, n_rows: int, table_file: NpzTableFile | None = None):
        self.n_rows = int(n_rows)
        self._columns: list[str] | None = None
        self._floats: list[str] | None = None
        self._block: np.ndarray | None = None
        if table_file is not None:
            self._columns, self._floats = table_file.columns, table_file.float_columns
            self._block = table_file.block
        self._others: dict[int, dict[str, np.ndarray]] = {}
        self._rows = 0

    def add(self, start: int, part: dict[str, np.ndarray], rows: int | None = None) -> None:
        """Place a chunk's arrays at rows ``start`` onward.

        A part without ``floats`` is a chunk whose float block a worker wrote into the table
        file (:func:`place_floats`); ``rows`` then gives its number of rows.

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
        block = part.get("floats")
        if block is None and rows is None:
            raise ParameterError("chunk", start, "holds no float block and no row count")
        stop = start + (block.shape[1] if block is not None else int(rows))
        if start < 0 or stop > self.n_rows or start in self._others:
            raise ParameterError("chunk", start, f"gives rows {start}..{stop - 1} of a table of {self.n_rows} "
                                 "rows, or rows already given")
        if block is not None:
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
