"""Spivey-style parameter variation: full-factorial and one-at-a-time grids through joblib.

``run_grid`` enumerates designs over the levels of a :class:`~truckride.problem.design.DesignProblem`'s
variables, evaluates them in chunks with ``joblib.Parallel`` (local processes) or on a
dask.distributed cluster when a ``Client`` is given, and checkpoints every finished chunk to
``<out_dir>/chunks/`` (binary ``.npz`` files, exact, written as each chunk ends), so an
interrupted study resumes where it stopped; ``docs/cluster.md`` covers cluster runs. The result holds the
whole table, the best design, the non-dominated set and the baseline, and saves them with
their provenance.

C. R. Spivey, "Analysis of Ride Quality of Tractor Semi-Trailers", MS thesis, Clemson
University, 2007, varies suspension parameters level by level in this way.

Examples
--------
>>> from truckride.search.candidate import Candidate, best_row
from truckride.problem.design import DesignProblem
>>> from truckride.search.grid import run_grid
>>> result = run_grid(DesignProblem(), "results/my_grid", levels=2, n_jobs=2)  # doctest: +SKIP
>>> result.best["objective"], result.best["binding"]                            # doctest: +SKIP
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import pickle
import secrets
import shutil
import time
import warnings
import zipfile
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import joblib
import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from truckride.search.candidate import Candidate, best_row
from truckride.problem.design import DesignProblem
from truckride.errors import ParameterError, TruckrideError, unknown_name_error
from truckride.search.nondominated import as_min_matrix, non_dominated_mask
# read_table is part of this module's interface: a grid's table is read back with it.
from truckride.search.tablefile import (FloatBlockSlot, NpzTableFile, TableAssembler, arrays_bytes,  # noqa: F401
                                        chunk_arrays, chunk_text, csv_text, frame_arrays, place_floats,
                                        TABLE_NAMES, read_table, write_frame_npz, write_table_csv)
from truckride.search.workerheap import settle_heap_thresholds
from truckride.provenance import git_revision, write_json, write_provenance
from truckride.runlock import loky_config, write_text_atomic

METHODS = ("full", "oat")
#: Quantities the non-dominated set is taken over (all minimised).
NON_DOMINATED_COLUMNS = ("objective", "fifth_wheel_stroke_rms", "coupling_height_change", "aw.components", "dlc_max")
#: Designs x scenarios one core evaluates per second, about the compiled kernel's rate on a
#: quiet core (results/benchmarks/grid.md); only sizes the default chunks, so it need not be exact.
NOMINAL_RATE = 20000.0
#: Work per default chunk: long enough that dispatch costs little, short enough to checkpoint often.
CHUNK_SECONDS = 1.5
#: Small grids are still split into this many chunks so that every worker gets some.
MIN_CHUNKS = 16
#: Chunks of at least this many designs end the grid in smaller ones (:func:`chunk_starts`);
#: below it a chunk's fixed cost (about 3.5 ms of evaluation set-up) would outweigh the gain.
TAIL_MIN_CHUNK = 64
#: Refuse grids that would not fit comfortably in memory.
MAX_DESIGNS = 5_000_000
#: Larger tables are saved as ``table.npz`` (exact, about 2 kB per design) instead of
#: ``table.csv``: a CSV of a million designs x 240 columns is 4 GB and an hour of formatting.
CSV_MAX_DESIGNS = 200_000
#: ``run_grid(table_format=...)``: "auto" is CSV up to ``CSV_MAX_DESIGNS`` designs.
TABLE_FORMATS = ("auto", "csv", "npz")
#: 3: chunks as .npz, the last two chunks' designs split in four (:func:`chunk_starts`). Format
#: 2 had equal chunks, format 1 CSV chunks; such folders need restart=True.
MANIFEST_FORMAT = 3


class ChunkMismatchError(TruckrideError):
    """The chunk folder holds results of a different study (problem, grid or chunking)."""


# ---------------------------------------------------------------------- designs
def level_counts(problem: DesignProblem, levels=None) -> dict[str, int]:
    """Number of levels of each variable: its own, or overridden by ``levels``.

    Parameters
    ----------
    problem : DesignProblem
    levels : int or dict of str to int, optional
        One count for every variable, or counts for some variables by name.
    """
    counts = {v.name: v.levels for v in problem.variables}
    if levels is None:
        return counts
    if isinstance(levels, dict):
        items = levels.items()
        for name, _ in items:
            if name not in counts:
                raise unknown_name_error("levels", name, counts)
    else:
        items = [(name, levels) for name in counts]
    for name, n in items:
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
            raise ParameterError(f"levels[{name!r}]", n, "must be an integer number of levels >= 1")
        if n < 1:
            raise ParameterError(f"levels[{name!r}]", n, "must be >= 1 (0 levels make an empty grid)")
        counts[name] = int(n)
    return counts


def grid_levels(problem: DesignProblem, levels=None) -> dict[str, np.ndarray]:
    """The level values of each variable (``Variable.level_values`` with the counts of ``level_counts``)."""
    counts = level_counts(problem, levels)
    return {v.name: dataclasses.replace(v, levels=counts[v.name]).level_values() for v in problem.variables}


def grid_designs(problem: DesignProblem, method: str = "full", levels=None, base=None) -> pd.DataFrame:
    """The designs of a grid, one row each, in evaluation order.

    Parameters
    ----------
    problem : DesignProblem
    method : {"full", "oat"}
        ``"full"``: every combination of levels, in ``itertools.product`` order (the last
        variable varies fastest). ``"oat"``: one at a time: the base design first, then each
        variable over its levels with the others at base.
    levels : int or dict of str to int, optional
        Override the variables' level counts (see :func:`level_counts`).
    base : dict or sequence, optional
        Base design of ``"oat"`` (default ``problem.baseline()``); ignored by ``"full"``.

    Returns
    -------
    DataFrame
        One column per variable; for ``"oat"`` also ``varied`` (the variable a row sweeps, or
        ``"base"``).
    """
    if method not in METHODS:
        raise unknown_name_error("method", method, METHODS)
    values = grid_levels(problem, levels)
    names = problem.names
    if method == "full":
        n = math.prod(len(v) for v in values.values())
        if n > MAX_DESIGNS:
            raise ParameterError("levels", {k: len(v) for k, v in values.items()},
                                 f"give {n} designs; at most {MAX_DESIGNS} are allowed (use fewer levels)")
        # meshgrid "ij" raveled in C order is itertools.product's order; 0.2 s less for 15,625.
        mesh = np.meshgrid(*[np.asarray(v, dtype=float) for v in values.values()], indexing="ij")
        X = np.stack([m.ravel() for m in mesh], axis=1).reshape(n, len(names))
        out = pd.DataFrame(X, columns=names)
    else:
        x0 = problem.baseline() if base is None else problem.as_array(base)
        if x0.ndim != 1:
            raise ParameterError("base", f"shape {x0.shape}", "must be one design")
        problem.check_bounds(x0)
        rows, varied = [x0], ["base"]
        for j, name in enumerate(names):
            for level in values[name]:
                x = x0.copy()
                x[j] = level
                rows.append(x)
                varied.append(name)
        out = pd.DataFrame(np.array(rows), columns=names)
        out.insert(0, "varied", varied)
    if len(out) == 0:
        raise ParameterError("grid", 0, "is empty: no design to evaluate")
    return out


def default_chunk_size(n_designs: int, n_scenarios: int) -> int:
    """Designs per chunk: about ``CHUNK_SECONDS`` of work, but at least ``MIN_CHUNKS`` chunks.

    It depends on the grid only (not on n_jobs), so a study resumes with any number of workers.
    """
    per_time = max(1, int(CHUNK_SECONDS * NOMINAL_RATE / max(n_scenarios, 1)))
    return max(1, min(per_time, math.ceil(n_designs / MIN_CHUNKS)))


def chunk_starts(n_designs: int, chunk_size: int) -> np.ndarray:
    """The first design of every chunk, then ``n_designs``: chunk ``i`` holds designs
    ``starts[i]`` to ``starts[i + 1] - 1``.

    Chunks hold ``chunk_size`` designs, but the last two chunks' designs (from ``chunk_size``
    + 1 to ``2 * chunk_size``) go in four, of about 1/2, 1/4, 1/8 and 1/8 of them, when
    ``chunk_size >= TAIL_MIN_CHUNK``. Workers take chunks in order as they finish, so with
    equal chunks one can wait up to a chunk's time for another's last one: measured 0.04-0.10 s
    on two workers and the 46,656-design benchmark grid (chunks of about 0.18 s), 2-6 % of its
    run. Small last chunks bound the wait at an eighth of that, for two more evaluations'
    set-up. The layout depends on the grid only, never on the workers.
    """
    starts = list(range(0, n_designs, chunk_size))
    if chunk_size >= TAIL_MIN_CHUNK and len(starts) >= 2:
        lo = starts[-2]
        tail = n_designs - lo
        starts[-2:] = [lo, lo + tail // 2, lo + tail // 2 + tail // 4, lo + tail // 2 + tail // 4 + tail // 8]
    return np.array(starts + [n_designs], dtype=np.int64)


# ---------------------------------------------------------------------- workers
_WORKER_PROBLEMS: dict[str, DesignProblem] = {}


class SharedProblem:
    """A problem pickled once, unpickled once per process and kept there with its caches.

    Sending these bytes with every chunk costs a memory copy, not a pickling of the problem,
    and a worker rebuilds the problem's models and evaluators only for its first chunk.
    """

    __slots__ = ("key", "payload")

    def __init__(self, problem: DesignProblem):
        self.payload = pickle.dumps(problem, protocol=pickle.HIGHEST_PROTOCOL)
        self.key = hashlib.sha256(self.payload).hexdigest()

    def __getstate__(self):
        return self.key, self.payload

    def __setstate__(self, state):
        self.key, self.payload = state

    def get(self) -> DesignProblem:
        problem = _WORKER_PROBLEMS.get(self.key)
        if problem is None:
            # A dask worker starts with glibc's heap thresholds fixed, which makes every large
            # temporary array cost page faults (truckride.search.workerheap).
            settle_heap_thresholds()
            _WORKER_PROBLEMS.clear()  # one study per process at a time; drop the previous one
            problem = _WORKER_PROBLEMS[self.key] = pickle.loads(self.payload)
        return problem


def evaluate_chunk(problem, start: int, X: np.ndarray) -> pd.DataFrame:
    """Metrics of the designs ``X`` (rows), numbered from ``start`` in a ``design`` column.

    Parameters
    ----------
    problem : DesignProblem or SharedProblem
    start : int
        Index of the first design of the chunk in the grid.
    X : ndarray, shape (n, n_variables)
    """
    if isinstance(problem, SharedProblem):
        problem = problem.get()
    return _labelled(problem.evaluate_batch(X), start)


def chunk_frame(problem, start: int, X: np.ndarray, varied=None) -> pd.DataFrame:
    """A chunk's rows: :func:`evaluate_chunk`, with the ``varied`` column of a one-at-a-time grid."""
    return _labelled(evaluate_chunk(problem, start, X), None, varied)


def _labelled(df: pd.DataFrame, start: int | None, varied=None) -> pd.DataFrame:
    """``DesignProblem.evaluate_batch`` rows with a chunk's ``design`` numbers from ``start``
    and its ``varied`` column, where given (in place)."""
    if start is not None:
        df.insert(0, "design", np.arange(start, start + len(df), dtype=np.int64))
    if varied is not None:
        df.insert(1, "varied", list(varied))
    return df


def chunk_bytes(problem, start: int, X: np.ndarray, varied=None, csv_rows: bool = False,
                path: str | None = None, disk_token: str | None = None,
                table: FloatBlockSlot | None = None) -> tuple[int, bytes | dict | None]:
    """:func:`evaluate_chunk` as the bytes of its chunk file (``.npz``), with its ``start``.

    Binary columns cost a memory copy to write and read; the bytes also travel to a remote
    dask client unchanged, and every table, fresh or resumed, is parsed from the same bytes.

    Parameters
    ----------
    varied : sequence of str, optional
        The ``varied`` column of a one-at-a-time grid.
    csv_rows : bool
        Also store the chunk's rows as ``table.csv`` text (:func:`csv_text`): formatting
        floats as text costs several times more than evaluating them, so it is done here, in
        parallel, and ``GridResult.save`` only joins the texts.
    path : str, optional
        Write the bytes to this chunk file (atomically) and return None in their place: a local
        worker shares the main process's disk, and the main process then reads the file from
        the page cache instead of receiving the bytes through a pipe and writing them itself.
    disk_token : str, optional
        With ``path``, write the file only if the chunk folder's probe file
        (:data:`DISK_PROBE`) holds this token, that is if this worker sees the main process's
        folder (a LocalCluster, or a cluster on a shared file system); else return the bytes.
    table : FloatBlockSlot, optional
        With ``path``, also write the chunk's float block into the table file being built
        (:class:`~truckride.search.tablefile.NpzTableFile`), if this worker is on its host,
        and return the chunk's other arrays (a dict) in place of None.
    """
    df = chunk_frame(problem, start, X, varied)
    arrays = frame_arrays(df, csv_text(df, header=False) if csv_rows else None)
    data = arrays_bytes(arrays)
    if path is None or (disk_token is not None and not _sees_folder(Path(path).parent, disk_token)):
        return start, data
    _write_bytes_atomic(data, Path(path))
    if table is not None and place_floats(table, start, arrays):
        return start, {k: v for k, v in arrays.items() if k not in ("floats", "csv")}
    return start, None


#: File in the chunk folder whose token a dask worker reads to learn whether it shares the
#: main process's disk (truckride.search.grid.chunk_bytes).
DISK_PROBE = "disk-probe.txt"


def _sees_folder(folder: Path, token: str) -> bool:
    try:
        return (folder / DISK_PROBE).read_text() == token
    except (OSError, UnicodeDecodeError):   # another machine's disk, or no such folder there
        return False


def saved_table_format(fmt: str, n_designs: int) -> str:
    """The format, ``"csv"`` or ``"npz"``, a table of ``n_designs`` is saved in under
    ``run_grid(table_format=fmt)``."""
    if fmt == "auto":
        return "csv" if n_designs <= CSV_MAX_DESIGNS else "npz"
    return fmt


# ---------------------------------------------------------------------- chunk files
def _chunk_path(chunk_dir: Path, i: int) -> Path:
    return chunk_dir / f"chunk-{i:05d}.npz"


def _write_bytes_atomic(data: bytes, path: Path) -> None:
    # A kill mid-write leaves only the temporary file, never a truncated chunk.
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _read_chunk(path: Path) -> dict[str, np.ndarray] | None:
    """A finished chunk's arrays, or None (with a warning) if its file is damaged.

    Chunk files are written atomically, so damage means the disk or a user changed one: it
    is evaluated again rather than failing the resumed run.
    """
    try:
        part = chunk_arrays(path.read_bytes())
        missing = {"columns", "float_columns", "floats"} - part.keys()
        if missing:
            raise KeyError(f"no {', '.join(sorted(missing))}")
        return part
    except (TruckrideError, zipfile.BadZipFile, ValueError, KeyError, EOFError, OSError) as exc:
        warnings.warn(f"{path} is damaged ({exc}); its designs are evaluated again", stacklevel=3)
        return None


def _table_fingerprint(table: pd.DataFrame) -> tuple:
    return tuple(table.columns), int(pd.util.hash_pandas_object(table, index=True).sum())


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _manifest(problem: DesignProblem, designs: pd.DataFrame, method: str, chunk_size: int,
              tag: str | None = None) -> dict:
    config = json.dumps(problem.to_config(), sort_keys=True, default=str).encode()
    X = np.ascontiguousarray(designs[problem.names].to_numpy(dtype="<f8"))
    return {
        "format": MANIFEST_FORMAT,
        "method": method,
        "variables": problem.names,
        "n_designs": len(designs),
        "chunk_size": chunk_size,
        "n_chunks": len(chunk_starts(len(designs), chunk_size)) - 1,
        "problem_sha256": _sha256(config),
        "designs_sha256": _sha256(X.tobytes()),
        **({} if tag is None else {"study_config_sha256": tag}),
    }


#: Prefix of the hidden folder in ``out_dir`` that a restarted grid moves the earlier run's
#: files into, to be deleted in the background (:func:`_discard_in_background`).
DISCARDED_PREFIX = ".discarded-"


def _discard_in_background(out_dir: Path, paths: list[Path], writer: ThreadPoolExecutor) -> None:
    """Move ``paths`` (the earlier run's chunks and table) into a hidden folder of ``out_dir`` and
    delete it, and any such folder a killed run left, in ``writer``'s thread.

    A rename costs no more on a large file than on a small one, where deleting the files in
    line took 22 ms at the start of a restarted 15,625-design grid (a run of 0.6 s on two
    workers) and seconds for the 2 GB of chunks and table of a 10^6-design one. ``run_grid``
    returns only once the thread is done, so the folder is gone by then."""
    leftovers = sorted(out_dir.glob(DISCARDED_PREFIX + "*"))
    if paths:
        trash = out_dir / f"{DISCARDED_PREFIX}{secrets.token_hex(6)}"
        trash.mkdir()
        for i, p in enumerate(paths):
            p.rename(trash / f"{i:06d}-{p.name}")   # numbered: chunks and table share no name
        leftovers.append(trash)
    if leftovers:
        # A folder that cannot be deleted now is harmless, and the next run tries again.
        writer.submit(lambda: [shutil.rmtree(p, ignore_errors=True) for p in leftovers])


def _prepare_chunk_dir(chunk_dir: Path, manifest: dict, restart: bool, writer: ThreadPoolExecutor) -> None:
    """Check (or, with ``restart``, clear) the chunk folder and write the manifest; ``writer``
    deletes what a restart discards."""
    path = chunk_dir / "manifest.json"
    chunk_dir.mkdir(parents=True, exist_ok=True)
    ours = sorted(chunk_dir.glob("chunk-*.npz")) + sorted(chunk_dir.glob("chunk-*.tmp")) \
        + sorted(chunk_dir.glob("chunk-*.csv"))
    discarded = []
    if restart:
        # The earlier run's tables go too: they describe the chunks discarded here.
        tables = [chunk_dir.parent / name for name in TABLE_NAMES if (chunk_dir.parent / name).exists()]
        discarded = ours + ([path] if path.exists() else []) + tables
    elif path.exists():
        try:
            old = json.loads(path.read_text())
        except ValueError:  # cut short or not JSON: nothing in the folder can be checked
            raise ChunkMismatchError(
                f"{path} is not a readable manifest, so the chunks beside it cannot be checked; "
                "pass restart=True to discard them, or use another out_dir") from None
        if not isinstance(old, dict):
            old = {}
        changed = [k for k in manifest if old.get(k) != manifest[k]]
        if changed:
            raise ChunkMismatchError(
                f"{chunk_dir} holds chunks of a different study ({', '.join(changed)} changed); "
                "pass restart=True to discard them, or use another out_dir")
    elif any(p.suffix in (".npz", ".csv") for p in ours):
        raise ChunkMismatchError(
            f"{chunk_dir} holds chunk files but no manifest.json, so they cannot be checked; "
            "pass restart=True to discard them, or use another out_dir")
    _discard_in_background(chunk_dir.parent, discarded, writer)
    for p in chunk_dir.glob("chunk-*.tmp"):  # left by a killed run
        p.unlink()
    if not path.exists():
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(manifest, indent=2) + "\n")
        os.replace(tmp, path)


# ---------------------------------------------------------------------- execution
def _check_n_jobs(n_jobs) -> int:
    cpus = os.cpu_count() or 1
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, (int, np.integer)):
        raise ParameterError("n_jobs", n_jobs, "must be an integer: >= 1 workers, or -1 for all cores")
    n_jobs = int(n_jobs)
    if n_jobs == 0 or n_jobs < -cpus:
        raise ParameterError("n_jobs", n_jobs,
                             f"must be >= 1, or negative down to -{cpus} (-1: all {cpus} cores, "
                             "-2: all but one, as in joblib)")
    return n_jobs if n_jobs > 0 else max(1, cpus + 1 + n_jobs)


def _dask_client(client):
    try:
        import distributed
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError("client= runs the grid on dask.distributed, which is not installed; "
                          "install it with: pip install 'truckride[dask]'") from exc
    if not isinstance(client, distributed.Client):
        raise ParameterError("client", type(client).__name__, "must be a dask.distributed.Client")
    if client.status != "running":
        raise ParameterError("client", f"status {client.status!r}", "must be a live (running) Client")
    return client


def _execute(shared: SharedProblem, todo: list, n_jobs: int, client, on_done, csv_rows: bool = False,
             paths: list[Path] | None = None, disk_token: str | None = None,
             table: FloatBlockSlot | None = None) -> tuple[str, int]:
    """Evaluate chunks ``(index, start, X, varied)``, calling ``on_done(index, data)`` as each ends.

    Local worker processes write their chunk files themselves (``paths``, by index) and pass
    None as ``data``; so do dask workers that find ``disk_token`` in the chunk folder (they see
    this process's disk). Those on ``table``'s host also write their float blocks into it and
    pass the chunk's other arrays (a dict). This process, and dask workers on other disks,
    pass the bytes."""
    if client is not None:
        workers = sum(client.ncores().values())
        if todo:
            _execute_on_dask(client, shared, todo, on_done, csv_rows, paths, disk_token, table)
        return "dask", workers
    if n_jobs == 1:
        backend, config, workers = "sequential", {}, 1
    else:
        # Many small matrices: BLAS threads inside a worker would only compete with the others.
        # The initializer ends a worker whose parent died (truckride.runlock.watch_parent).
        backend, config, workers = "loky", {"inner_max_num_threads": 1, **loky_config()}, n_jobs
    if not todo:
        return backend, workers
    index = {start: i for i, start, _, _ in todo}
    local = paths is not None and backend == "loky"  # loky's workers share this disk and host
    with joblib.parallel_config(backend=backend, n_jobs=n_jobs, **config):
        parallel = joblib.Parallel(return_as="generator_unordered", batch_size=1)
        tasks = (joblib.delayed(chunk_bytes)(shared, start, X, varied, csv_rows, str(paths[i]) if local else None,
                                             None, table if local else None)
                 for i, start, X, varied in todo)
        for start, data in parallel(tasks):
            on_done(index[start], data)
    return backend, workers


#: Chunks kept queued on a dask cluster per worker thread: enough that no worker waits for its
#: next task, few enough that the scheduler holds only a few chunks' designs at a time.
DASK_TASKS_PER_THREAD = 2


def _execute_on_dask(client, shared: SharedProblem, todo: list, on_done, csv_rows: bool,
                     paths: list[Path] | None, disk_token: str | None, table: FloatBlockSlot | None) -> None:
    """:func:`_execute` on a dask cluster, through the client's futures.

    The problem is scattered once to every worker. Chunks are submitted as the earlier ones
    end, :data:`DASK_TASKS_PER_THREAD` per worker thread of the cluster as it is then (a
    cluster that grows gets more). joblib's dask backend did the same, with two costs per
    chunk on a LocalCluster (docs/cluster.md): it scatters every argument above 1 kB (a
    chunk's designs) as data of its own before the task (joblib/_dask.py, ``_to_func_args``),
    and it polls for results every 10 ms."""
    import distributed
    problem_future = client.scatter(shared, broadcast=True, hash=False)
    index = {start: i for i, start, _, _ in todo}
    pending = iter(todo)
    running = distributed.as_completed()
    threads, asked = 1, -math.inf

    def submit_more():
        nonlocal threads, asked
        # The cluster's size is asked for at most once a second: each asking is a round trip
        # to the scheduler, which on a LocalCluster shares the cores with the workers.
        if time.monotonic() - asked > 1.0:
            threads, asked = max(1, sum(client.nthreads().values())), time.monotonic()
        while running.count() < DASK_TASKS_PER_THREAD * threads:
            chunk = next(pending, None)
            if chunk is None:
                return
            i, start, X, varied = chunk
            path = None if paths is None else str(paths[i])
            running.add(client.submit(chunk_bytes, problem_future, start, X, varied, csv_rows, path, disk_token,
                                      table, key=f"truckride-chunk-{i}-{disk_token or secrets.token_hex(8)}",
                                      pure=False))

    try:
        submit_more()
        for future in running:
            start, data = future.result()
            future.release()
            on_done(index[start], data)
            submit_more()
    finally:
        # An error, or an interrupt: the cluster stops the chunks not yet done.
        client.cancel(list(running.futures), force=True)
        client.cancel(problem_future, force=True)


def run_grid(problem: DesignProblem, out_dir, method: str = "full", levels=None, base=None,
             n_jobs: int = 1, client=None, chunk_size: int | None = None, progress: bool = True,
             restart: bool = False, tag: str | None = None, table_format: str = "auto") -> GridResult:
    """Evaluate a grid of designs, checkpointing chunks, and save the results in ``out_dir``.

    Parameters
    ----------
    problem : DesignProblem
    out_dir : str or Path
        Receives ``chunks/`` (one ``.npz`` per finished chunk and ``manifest.json``) and, at the
        end, the files of :meth:`GridResult.save`.
    method : {"full", "oat"}
        Full factorial or one at a time (see :func:`grid_designs`).
    levels : int or dict of str to int, optional
        Override the variables' level counts.
    base : dict or sequence, optional
        Base design of ``"oat"`` (default ``problem.baseline()``).
    n_jobs : int
        Local worker processes (joblib's loky backend; 1 runs in this process; -1 all cores).
        With ``client`` the cluster's worker threads set the parallelism instead.
    client : dask.distributed.Client, optional
        Run the chunks on this cluster (through its futures; the problem is scattered once).
    chunk_size : int, optional
        Designs per chunk; default :func:`default_chunk_size`.
    progress : bool
        Show a progress bar over chunks.
    restart : bool
        Discard chunks of an earlier run instead of resuming. Without it, chunks of a different
        problem, grid or chunk size raise :class:`ChunkMismatchError`.
    tag : str, optional
        Recorded in the chunk manifest and compared like the rest of it (a study passes the
        hash of its whole configuration, so chunks of another configuration are never reused).
    table_format : {"auto", "csv", "npz"}
        How the table is saved: ``table.csv`` (text, shortest round-trip repr, exact) or
        ``table.npz`` (binary, exact; :func:`read_table` reads both). Formatting a float as text
        costs about 3 us, several times its share of the evaluation (243 columns of the
        default problem: 0.7 ms per design against 0.1 ms to evaluate it on three scenarios),
        so large tables are binary; "auto": CSV up to ``CSV_MAX_DESIGNS`` designs.

    Returns
    -------
    GridResult
        The table is the same for every backend and n_jobs, and for a resumed run.

    Notes
    -----
    Long because set-up, resume, execution and assembly share the chunk list and its timings.
    """
    t0 = time.perf_counter()
    # One thread beside this one: it takes the git revision while the grid runs, and writes a
    # binary table while this thread builds the result and formats the text files (GridResult._save).
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="truckride-grid") as writer:
        return _run_grid(problem, out_dir, method, levels, base, n_jobs, client, chunk_size, progress,
                         restart, tag, table_format, t0, writer, writer.submit(git_revision))


def _run_grid(problem, out_dir, method, levels, base, n_jobs, client, chunk_size, progress, restart, tag,
              table_format, t0, writer, revision) -> GridResult:
    """:func:`run_grid`'s body; ``writer`` is its file thread, ``revision`` a future git revision."""
    if table_format not in TABLE_FORMATS:
        raise ParameterError("table_format", table_format, f"must be one of {', '.join(TABLE_FORMATS)}")
    if not isinstance(problem, DesignProblem):
        raise ParameterError("problem", type(problem).__name__, "must be a DesignProblem")
    _check_n_jobs(n_jobs)  # before any work: a bad n_jobs fails at once
    if client is not None:
        client = _dask_client(client)
    designs = grid_designs(problem, method, levels, base)
    n = len(designs)
    if chunk_size is None:
        chunk_size = default_chunk_size(n, len(problem.scenarios))
    elif isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1:
        raise ParameterError("chunk_size", chunk_size, "must be an integer >= 1 (designs per chunk)")
    chunk_size = int(chunk_size)
    out_dir = Path(out_dir)
    chunk_dir = out_dir / "chunks"
    manifest = _manifest(problem, designs, method, chunk_size, tag)
    _prepare_chunk_dir(chunk_dir, manifest, restart, writer)

    X = designs[problem.names].to_numpy(dtype=float)
    varied = designs["varied"].to_numpy() if method == "oat" else None
    n_chunks = manifest["n_chunks"]
    paths = [_chunk_path(chunk_dir, i) for i in range(n_chunks)]
    fmt = saved_table_format(table_format, n)
    # Evaluated here, before the workers start, so that a kernel not yet compiled on this
    # machine is compiled once, announced, and cached for the workers to load.
    try:
        rows = problem.evaluate_batch(problem.baseline()[None])
        baseline = rows.iloc[0]
    except ParameterError:  # a baseline outside the bounds has no row to compare with
        rows, baseline = problem.evaluate_batch(X[:1]), None
    table_file = None
    if fmt == "npz":
        # A binary table is built where it will lie: workers on this host write their chunks'
        # rows into the file (tablefile.NpzTableFile); a row labelled as a chunk's gives its columns.
        probe = frame_arrays(_labelled(rows, 0, None if varied is None else varied[:1]), floats=False)
        table_file = NpzTableFile(out_dir / "table.npz", probe["columns"].tolist(), probe["float_columns"].tolist(), n)
    try:
        return _evaluate_and_save(problem, out_dir, method, levels, n_jobs, client, chunk_size, progress,
                                  table_format, t0, writer, revision, designs, X, varied, paths, chunk_dir,
                                  baseline, table_file)
    except BaseException:
        if table_file is not None:
            table_file.discard()
        raise


def _evaluate_and_save(problem, out_dir, method, levels, n_jobs, client, chunk_size, progress, table_format, t0,
                       writer, revision, designs, X, varied, paths, chunk_dir, baseline, table_file) -> GridResult:
    """:func:`_run_grid` from the resumed chunks on: evaluation, assembly and saving."""
    n, n_chunks, n_workers = len(designs), len(paths), _check_n_jobs(n_jobs)
    starts = chunk_starts(n, chunk_size).tolist()
    csv_table = table_file is None  # a binary table has its file from the start (_run_grid)
    assembler = TableAssembler(n, table_file)
    todo = []
    for i, path in enumerate(paths):
        part = _read_chunk(path) if path.exists() else None
        if part is not None:
            try:
                assembler.add(starts[i], part)
            except ParameterError as exc:
                raise ChunkMismatchError(f"{path} does not fit this grid ({exc}); "
                                         "pass restart=True to recompute the chunks") from exc
        else:
            lo, hi = starts[i], starts[i + 1]
            todo.append((i, lo, X[lo:hi], None if varied is None else varied[lo:hi]))
    skipped = n_chunks - len(todo)
    bar = tqdm(total=n_chunks, initial=skipped, unit="chunk", desc=f"grid ({method}, {n} designs)",
               disable=not progress)

    written_by_workers = placed_by_workers = 0

    def on_done(i, data):
        nonlocal written_by_workers, placed_by_workers
        lo = starts[i]
        if isinstance(data, dict):  # a worker on this host wrote the file and the chunk's table rows
            assembler.add(lo, data, rows=starts[i + 1] - lo)
            written_by_workers += 1
            placed_by_workers += 1
        else:
            if data is None:  # a worker on this disk wrote the file
                data = paths[i].read_bytes()
                written_by_workers += 1
            else:
                _write_bytes_atomic(data, paths[i])
            # Parsed from the same bytes as a resumed run reads from disk: identical tables either way.
            assembler.add(lo, chunk_arrays(data))
        bar.update(1)

    # A dask worker that reads this run's token in the chunk folder shares this disk and writes
    # its chunk files itself: on a LocalCluster, or a cluster on a shared file system, the
    # chunks' bytes then never cross the network to this process (docs/cluster.md).
    disk_token = None
    if client is not None:
        disk_token = secrets.token_hex(16)
        write_text_atomic(chunk_dir / DISK_PROBE, disk_token)
    t1 = time.perf_counter()
    try:
        backend, workers = _execute(SharedProblem(problem), todo, n_workers, client, on_done,
                                    csv_rows=csv_table, paths=paths,
                                    disk_token=disk_token, table=None if table_file is None else table_file.slot)
    finally:
        bar.close()
        if disk_token is not None:
            (chunk_dir / DISK_PROBE).unlink(missing_ok=True)
    t2 = time.perf_counter()

    try:
        table = assembler.frame()
    except ParameterError as exc:
        raise ChunkMismatchError(f"the chunks in {chunk_dir} do not make the table ({exc}); "
                                 "pass restart=True to recompute them") from exc
    del assembler
    if not np.array_equal(table["design"].to_numpy(), np.arange(n)):
        raise ChunkMismatchError(f"the chunks in {chunk_dir} do not number designs 0..{n - 1}; "
                                 "pass restart=True to recompute them")
    # The table is final here: the thread completes its file while the result is built.
    table_written = None if table_file is None else writer.submit(table_file.finish, table)
    result = GridResult(problem=problem, table=table, baseline=baseline, method=method,
                        levels=level_counts(problem, levels), backend=backend, n_jobs=n_jobs,
                        workers=workers, chunk_size=chunk_size, chunks_evaluated=len(todo),
                        chunks_skipped=skipped, table_format=table_format)
    if csv_table:
        # Only a CSV table is joined from the chunks' rows, and only if unchanged since.
        result._chunk_files = (_table_fingerprint(result.table), paths)
    result.chunks_written_by_workers = written_by_workers
    result.chunks_placed_by_workers = placed_by_workers
    t4 = time.perf_counter()
    result.timings.update(setup_s=t1 - t0, evaluate_s=t2 - t1, assemble_s=t4 - t2)
    result.wall_time_s = t4 - t0
    result._save(out_dir, writer, table_written, revision)
    result.timings["save_s"] = time.perf_counter() - t4
    return result


# ---------------------------------------------------------------------- result
@dataclass
class GridResult:
    """Outcome of :func:`run_grid`.

    Attributes
    ----------
    table : DataFrame
        One row per design, ``design`` numbering them (also the index), then (for ``"oat"``)
        ``varied``, the variables and every metric of ``DesignProblem.evaluate_batch``.
    best : Candidate
        The best-comfort design (``candidate.best_index``: the feasible design of least
        objective, else the one of largest ``min_margin``), source ``"grid"``.
    best_row : Series
        Its row of ``table`` (``design`` numbers it).
    baseline : Series or None
        Metrics of ``problem.baseline()`` (None if it lies outside the bounds).
    non_dominated : DataFrame
        Feasible rows not dominated in ``NON_DOMINATED_COLUMNS``.
    timings : dict
        Seconds spent in set-up, evaluation (chunks computed and written), assembly, saving.
    """

    problem: DesignProblem
    table: pd.DataFrame
    baseline: pd.Series | None
    method: str
    levels: dict
    backend: str
    n_jobs: int
    workers: int
    chunk_size: int
    chunks_evaluated: int
    chunks_skipped: int
    timings: dict = field(default_factory=dict)
    wall_time_s: float = float("nan")
    #: "csv", "npz" or "auto" (see :func:`run_grid`).
    table_format: str = "auto"
    best: Candidate = field(init=False)
    best_row: pd.Series = field(init=False)
    non_dominated: pd.DataFrame = field(init=False)
    _chunk_files: tuple | None = field(default=None, init=False, repr=False)
    #: Chunks of this run whose files a worker wrote itself (loky workers, and dask workers on
    #: this process's disk); the rest this process wrote from the bytes it received.
    chunks_written_by_workers: int = field(default=0, init=False)
    #: Chunks of this run whose rows a worker on this host wrote into ``table.npz`` itself
    #: (tablefile.NpzTableFile); this process placed the rest.
    chunks_placed_by_workers: int = field(default=0, init=False)

    def __post_init__(self):
        self.table.index = pd.Index(self.table["design"].to_numpy(), name=None)
        self.best_row = best_row(self.table)
        self.best = Candidate.from_row(self.best_row, self.problem.names, "grid")
        # Infeasible rows get NaN objectives, which are never kept: the mask is taken over
        # five columns, and the table is indexed once, for the non-dominated rows alone
        # (selecting the feasible rows first copied the whole table).
        F = as_min_matrix(self.table, NON_DOMINATED_COLUMNS)
        F[~self.table["feasible"].to_numpy(dtype=bool)] = np.nan
        self.non_dominated = self.table[non_dominated_mask(F)]

    @property
    def n_designs(self) -> int:
        return len(self.table)

    @property
    def candidates(self) -> list[Candidate]:
        """The best design, then the feasible non-dominated ones (``non_dominated``)."""
        rest = [Candidate.from_row(r, self.problem.names, "grid") for _, r in self.non_dominated.iterrows()
                if int(r["design"]) != int(self.best_row["design"])]
        return [self.best] + rest

    @property
    def success(self) -> bool:
        """Some design of the grid is feasible."""
        return self.best.feasible

    @property
    def message(self) -> str:
        b = self.best_row
        if self.best.feasible:
            return (f"best feasible design #{int(b['design'])} of {self.n_designs}: objective "
                    f"{b['objective']:.6g}, min margin {b['min_margin']:.4g} ({b['binding']})")
        return (f"no design of {self.n_designs} is feasible; the least infeasible is #{int(b['design'])}, "
                f"min margin {b['min_margin']:.4g} ({b['binding']})")

    def to_pandas(self) -> pd.DataFrame:
        """The grid table."""
        return self.table

    def best_toml(self) -> str:
        """The best vehicle as TOML, headed by how it was found."""
        status = "feasible" if self.best.feasible else "NOT feasible (no design is; largest min margin)"
        header = (f"Best design #{int(self.best_row['design'])} of a {self.method} grid over "
                  f"{', '.join(self.problem.names)} ({self.n_designs} designs): {status}.\n"
                  f"objective {self.best_row['objective']:.6g}, min margin {self.best_row['min_margin']:.4g} "
                  f"({self.best_row['binding']})")
        return self.best.toml(self.problem, header)

    def summary_markdown(self) -> str:
        """Baseline versus best: every variable, the objective, a_w per location, margins."""
        t, b, base = self.table, self.best_row, self.baseline
        n_feas = int(t["feasible"].astype(bool).sum())
        scen = ", ".join(f"{s.label} (weight {s.weight:g})" for s in self.problem.scenarios)
        lines = [f"# Grid study: {'full factorial' if self.method == 'full' else 'one at a time'}, "
                 f"{self.n_designs} designs x {len(self.problem.scenarios)} scenarios", "",
                 f"Scenarios: {scen}.", "",
                 f"Feasible designs: {n_feas} of {self.n_designs}. Non-dominated feasible designs "
                 f"(minimising {', '.join(NON_DOMINATED_COLUMNS)}): {len(self.non_dominated)}.", ""]
        if self.best.feasible:
            lines.append(f"Best design: #{int(b['design'])}, the feasible design of least objective.")
        else:
            lines.append(f"No design is feasible. Shown: #{int(b['design'])}, the design with the "
                         "largest min margin (least infeasible).")
        if base is None:
            lines.append("The baseline lies outside the variable bounds; it was not evaluated.")
        lines.append("")

        def fmt(v):
            if isinstance(v, (bool, np.bool_)):
                return "yes" if v else "no"
            if isinstance(v, str):
                return v
            return f"{v:.6g}"

        def ratio(key):
            if base is None or not base[key]:
                return ""
            return f"{b[key] / base[key]:.4g}"

        bcol = (lambda key: fmt(base[key])) if base is not None else (lambda key: "")
        lines += ["| variable | baseline | best | best / baseline |", "|---|---:|---:|---:|"]
        lines += [f"| {n} | {bcol(n)} | {fmt(b[n])} | {ratio(n)} |" for n in self.problem.names]
        lines += ["", "| metric | baseline | best | best / baseline |", "|---|---:|---:|---:|"]
        metrics = ["objective"] + [c for c in t.columns if c.startswith("aw.") and "@" not in c] \
            + ["fifth_wheel_stroke_rms", "dlc_max", "min_margin"]
        units = {"fifth_wheel_stroke_rms": " (m)", "dlc_max": "", "min_margin": "", "objective": " (m/s^2)"}
        for key in metrics:
            label = key + units.get(key, " (m/s^2)")
            lines.append(f"| {label} | {bcol(key)} | {fmt(b[key])} | {ratio(key)} |")
        for key in ("binding", "feasible"):
            lines.append(f"| {key} | {bcol(key)} | {fmt(b[key])} | |")
        lines += ["", "a_w: ISO 2631-1 frequency-weighted RMS acceleration, scenario-weighted RMS over the "
                  "scenarios; margins are relative, (limit - value) / limit, >= 0 when satisfied.", ""]
        return "\n".join(lines)

    def save(self, out_dir) -> Path:
        """Write ``table.csv`` (or ``table.npz``: ``table_format``), ``best.toml``,
        ``best.json``, ``non_dominated.csv``, ``summary.md`` and ``provenance.json`` into
        ``out_dir``; returns the folder. :func:`read_table` reads either table."""
        with ThreadPoolExecutor(max_workers=1) as writer:
            return self._save(Path(out_dir), writer)

    def _save(self, out: Path, writer: ThreadPoolExecutor, table_written: Future | None = None,
              revision: Future | None = None) -> Path:
        """:meth:`save` in two lanes: ``writer``'s thread writes a binary table (unless
        ``table_written`` is its write, already under way) and the provenance (``revision``:
        a future git revision, else taken now), while this thread formats the text files. The
        binary write's CRC-32 and file I/O release the GIL, the text formatting holds it:
        measured, the save then takes about the longer lane's time."""
        out.mkdir(parents=True, exist_ok=True)
        config = self.problem.to_config()
        if saved_table_format(self.table_format, self.n_designs) == "csv":
            if not self._table_from_chunks(out / "table.csv"):
                write_table_csv(self.table, out / "table.csv")
        elif table_written is None:
            table_written = writer.submit(write_frame_npz, self.table, out / "table.npz")
        provenance_written = writer.submit(self._save_provenance, out, config, revision)
        # These files are derived from the table, which (like the chunk files) is written
        # atomically but not fsynced: an fsync of theirs would only wait for the table's pages
        # to reach the disk (truckride.runlock.write_bytes_atomic).
        write_text_atomic(out / "non_dominated.csv", csv_text(self.non_dominated), fsync=False)
        write_text_atomic(out / "best.toml", self.best_toml(), fsync=False)
        write_json(out / "best.json", {
            "design_index": int(self.best_row["design"]), "feasible": self.best.feasible,
            "design": self.best.x, "metrics": _plain_row(self.best_row),
            "baseline": None if self.baseline is None else _plain_row(self.baseline)}, fsync=False)
        write_text_atomic(out / "summary.md", self.summary_markdown(), fsync=False)
        for job in (table_written, provenance_written):
            if job is not None:
                job.result()  # re-raises the thread's error, if any
        return out

    def _save_provenance(self, out: Path, config: dict, revision: Future | None) -> None:
        write_provenance(out, config, self.wall_time_s, git=None if revision is None else revision.result(), fsync=False,
                         backend=self.backend, n_jobs=self.n_jobs, workers=self.workers,
                         grid={"method": self.method, "levels": self.levels, "n_designs": self.n_designs,
                               "chunk_size": self.chunk_size, "chunks_evaluated": self.chunks_evaluated,
                               "chunks_skipped": self.chunks_skipped, "timings_s": self.timings})

    def _table_from_chunks(self, path: Path) -> bool:
        """Write ``table.csv`` by joining the rows the workers formatted into the chunk files,
        if every chunk holds them and the table is still what the chunks hold."""
        if self._chunk_files is None:
            return False
        fingerprint, paths = self._chunk_files
        if not all(p.exists() for p in paths) or _table_fingerprint(self.table) != fingerprint:
            return False
        texts = [chunk_text(p.read_bytes()) for p in paths]
        if any(t is None for t in texts):
            return False
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "w") as f:
            f.write(csv_text(self.table.iloc[:0]))
            for t in texts:
                f.write(t)
        os.replace(tmp, path)
        return True


def _plain_row(row: pd.Series) -> dict:
    return {k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()}
