"""Parameter-variation grid (truckride.search.grid): enumeration, backends, resumption, selection."""
import itertools
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from truckride.problem.design import DesignProblem, Scenario, Variable
from truckride.errors import ParameterError
from truckride.search import grid
from truckride.search.candidate import best_row
from truckride.search.grid import (ChunkMismatchError, GridResult, chunk_text, csv_text, grid_designs, grid_levels,
                                   read_table, run_grid)
from truckride.search.nondominated import non_dominated, non_dominated_mask
from truckride.physics.vehicle import Vehicle
CONFIG = {
    "load_cases": {"laden": "reference"},
    "variables": [
        {"name": "seat.stiffness", "lower": 2000.0, "upper": 32000.0, "scale": "log", "levels": 3},
        {"name": "seat.damping", "lower": 137.5, "upper": 2200.0, "scale": "log", "levels": 2},
        {"name": "fifth_wheel.stiffness", "lower": 1.0e6, "upper": 1.6e7, "scale": "log", "levels": 3},
    ],
    "scenarios": [{"road": "smooth-highway", "speed_kmh": 60.0, "load_case": "laden", "weight": 1.0}],
}


@pytest.fixture(scope="module")
def problem():
    return DesignProblem.from_config(CONFIG)


@pytest.fixture(scope="module")
def full(problem, tmp_path_factory):
    return run_grid(problem, tmp_path_factory.mktemp("full"), progress=False)


# ---------------------------------------------------------------------- enumeration
def test_full_factorial_count_and_itertools_order(problem, full):
    # Expected levels written out independently of Variable.level_values: geometric between the bounds.
    levels = [np.geomspace(v["lower"], v["upper"], v["levels"]) for v in CONFIG["variables"]]
    expected = np.array(list(itertools.product(*levels)))
    assert len(full.table) == 3 * 2 * 3
    # Variable.level_values rounds levels to 12 significant digits (exact geometric middles).
    np.testing.assert_allclose(full.table[problem.names].to_numpy(), expected, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(full.table["design"], np.arange(18))


def test_table_equals_direct_evaluation_bit_for_bit(problem, full):
    # The table went through the chunk CSVs; floats must survive that exactly.
    direct = problem.evaluate_batch(full.table[problem.names].to_numpy())
    t = full.table.reset_index(drop=True)
    numeric = [c for c in direct.columns if c not in ("binding", "feasible")]
    pd.testing.assert_frame_equal(t[numeric], direct[numeric], check_exact=True)
    assert t["binding"].tolist() == direct["binding"].tolist()
    assert t["feasible"].tolist() == direct["feasible"].tolist()


def test_full_factorial_rows_are_itertools_product_exactly(problem):
    """The vectorised enumeration gives itertools.product's rows of the level values, bit for
    bit, with unequal level counts (so a transposed or reversed order would show)."""
    levels = {"seat.stiffness": 4, "seat.damping": 2, "fifth_wheel.stiffness": 3}
    values = grid_levels(problem, levels)
    expected = np.array(list(itertools.product(*values.values())))
    got = grid_designs(problem, "full", levels)[problem.names].to_numpy()
    assert got.shape == (24, 3)
    np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("n, size", [(15625, 977), (46656, 2916), (10**6, 7500), (65, 64), (129, 64), (18, 4),
                                     (64, 64), (7, 100)])
def test_chunks_cover_the_grid_once_and_end_in_smaller_ones(n, size):
    """Chunk starts run from 0 to n, strictly increasing. Chunks hold ``size`` designs except
    the last two chunks' worth (size + 1 to 2 size designs), which from TAIL_MIN_CHUNK on are
    four chunks of halving size, the last two about an eighth of those designs each; smaller
    chunks stay as they were (equal, the last one short)."""
    starts = grid.chunk_starts(n, size)
    sizes = np.diff(starts)
    assert starts[0] == 0 and starts[-1] == n and (sizes > 0).all()
    uniform = -(-n // size)
    if size < grid.TAIL_MIN_CHUNK or uniform < 2:
        assert len(sizes) == uniform and (sizes[:-1] == size).all()
        return
    assert len(sizes) == uniform + 2 and (sizes[:-4] == size).all()
    tail = sizes[-4:].sum()
    assert size < tail <= 2 * size
    np.testing.assert_allclose(sizes[-4:] / tail, [1 / 2, 1 / 4, 1 / 8, 1 / 8], atol=2 / tail)


def test_levels_override_by_int_and_by_name(problem):
    assert len(grid_designs(problem, levels=2)) == 8
    d = grid_designs(problem, levels={"seat.damping": 4})
    assert len(d) == 3 * 4 * 3
    assert sorted(d["seat.damping"].unique()) == pytest.approx(np.geomspace(137.5, 2200.0, 4))


def test_oat_rows_differ_from_base_in_at_most_one_variable(problem, tmp_path):
    base = {"seat.stiffness": 8000.0, "seat.damping": 550.0, "fifth_wheel.stiffness": 4.0e6}
    res = run_grid(problem, tmp_path, method="oat", base=base, levels={"seat.damping": 4}, progress=False)
    t = res.table
    x0 = np.array([base[n] for n in problem.names])
    X = t[problem.names].to_numpy()
    differs = X != x0
    assert (differs.sum(axis=1) <= 1).all()
    assert len(t) == 1 + 3 + 4 + 3                      # base row, then each variable's sweep
    assert t["varied"].iloc[0] == "base" and not differs[0].any()
    for j, name in enumerate(problem.names):
        sweep = t[t["varied"] == name]
        np.testing.assert_array_equal(sweep[name], grid_designs(problem, levels={"seat.damping": 4})[name]
                                      .drop_duplicates().sort_values())
        assert (np.delete(sweep[problem.names].to_numpy(), j, axis=1) == np.delete(x0, j)).all()


# ---------------------------------------------------------------------- selection
def test_best_is_feasible_and_minimal_among_feasible(full):
    t = full.table
    assert t["feasible"].any() and not t["feasible"].all()   # the grid has both, so the check bites
    assert full.best.feasible and full.best_row["feasible"] and full.best.source == "grid"
    assert full.best.objective == t.loc[t["feasible"], "objective"].min()
    vehicle = full.problem.vehicle(full.best.x)
    assert vehicle.get("seat.stiffness") == full.best_row["seat.stiffness"]
    assert Vehicle.from_toml_string(full.best_toml()) == vehicle


def test_best_without_feasible_rows_takes_largest_min_margin(full):
    t = full.table.copy()
    t["feasible"] = False
    row = best_row(t)
    assert row["min_margin"] == t["min_margin"].max()


def _brute_force_non_dominated(Y):
    # Definition: j dominates i if Y[j] <= Y[i] everywhere and Y[j] < Y[i] somewhere.
    n = len(Y)
    keep = np.ones(n, dtype=bool)
    for i in range(n):
        for j in range(n):
            if np.all(Y[j] <= Y[i]) and np.any(Y[j] < Y[i]):
                keep[i] = False
                break
    return keep


@pytest.mark.parametrize("seed", range(4))
def test_non_dominated_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    Y = rng.integers(0, 6, size=(150, 3)).astype(float)      # small integers: many ties and duplicates
    Y = np.vstack([Y, rng.random((150, 3))])
    np.testing.assert_array_equal(non_dominated_mask(Y), _brute_force_non_dominated(Y))
    df = pd.DataFrame(Y, columns=list("abc"))
    nd = non_dominated(df, ["a", "b", "c"])
    np.testing.assert_array_equal(nd.index, np.flatnonzero(_brute_force_non_dominated(Y)))


def test_non_dominated_set_of_result_is_feasible_and_mutually_non_dominated(full):
    nd = full.non_dominated
    assert len(nd) > 0 and nd["feasible"].all()
    cols = ["objective", "fifth_wheel_stroke_rms", "coupling_height_change", "aw.components", "dlc_max"]
    assert _brute_force_non_dominated(nd[cols].to_numpy()).all()
    assert full.best_row["design"] in nd["design"].to_numpy()       # least objective cannot be dominated


# ---------------------------------------------------------------------- files
def test_saved_files_round_trip_exactly(full, tmp_path):
    full.save(tmp_path)
    for name in ("table.csv", "best.toml", "best.json", "non_dominated.csv", "summary.md", "provenance.json"):
        assert (tmp_path / name).is_file(), name
    back = read_table(tmp_path / "table.csv")
    pd.testing.assert_frame_equal(back, full.table.reset_index(drop=True), check_exact=True)
    best = json.loads((tmp_path / "best.json").read_text())
    assert best["feasible"] and best["metrics"]["objective"] == full.best.objective
    summary = (tmp_path / "summary.md").read_text()
    for name in full.problem.names + ["objective", "aw.seat", "min_margin", full.best_row["binding"]]:
        assert name in summary
    prov = json.loads((tmp_path / "provenance.json").read_text())
    assert prov["backend"] == "sequential" and prov["grid"]["n_designs"] == 18


def test_changed_study_refuses_stale_chunks(problem, tmp_path):
    run_grid(problem, tmp_path, levels=2, progress=False)
    with pytest.raises(ChunkMismatchError, match="designs_sha256"):
        run_grid(problem, tmp_path, levels=3, progress=False)
    other = DesignProblem.from_config({**CONFIG, "scenarios": [
        {"road": "smooth-highway", "speed_kmh": 90.0, "load_case": "laden", "weight": 1.0}]})
    with pytest.raises(ChunkMismatchError, match="problem_sha256"):
        run_grid(other, tmp_path, levels=2, progress=False)
    res = run_grid(other, tmp_path, levels=2, progress=False, restart=True)
    assert res.chunks_skipped == 0 and res.chunks_evaluated > 0
    again = run_grid(other, tmp_path, levels=2, progress=False)
    assert again.chunks_evaluated == 0
    pd.testing.assert_frame_equal(again.table, res.table, check_exact=True)


def test_restart_moves_the_earlier_run_aside_and_deletes_it_before_returning(problem, tmp_path):
    """A restart renames the earlier run's chunks, manifest and table into a hidden folder that
    the grid's file thread deletes while it runs: when run_grid returns no such folder is left,
    only this run's chunks are there, and its table is this run's. A folder a killed run left
    behind goes with the next run, restarted or not."""
    first = run_grid(problem, tmp_path, levels=2, chunk_size=3, progress=False, table_format="npz")
    assert len(list((tmp_path / "chunks").glob("chunk-*.npz"))) == 3
    res = run_grid(problem, tmp_path, levels=3, chunk_size=5, progress=False, restart=True, table_format="npz")
    assert not list(tmp_path.glob(grid.DISCARDED_PREFIX + "*"))
    names = sorted(p.name for p in (tmp_path / "chunks").iterdir())
    assert names == [f"chunk-{i:05d}.npz" for i in range(6)] + ["manifest.json"]   # 27 designs in 5s
    pd.testing.assert_frame_equal(read_table(tmp_path / "table.npz"), res.table.reset_index(drop=True),
                                  check_exact=True)
    assert len(res.table) == 27 and len(first.table) == 8
    left = tmp_path / f"{grid.DISCARDED_PREFIX}killed"
    (left / "sub").mkdir(parents=True)
    (left / "sub" / "chunk-00000.npz").write_bytes(b"x" * 100)
    again = run_grid(problem, tmp_path, levels=3, chunk_size=5, progress=False, table_format="npz")
    # Every chunk file there is this run's: all six resume against its manifest.
    assert again.chunks_skipped == 6 and again.chunks_evaluated == 0 and not left.exists()


def test_clear_errors(problem, tmp_path):
    with pytest.raises(ParameterError, match="empty grid"):
        run_grid(problem, tmp_path, levels=0, progress=False)
    with pytest.raises(ParameterError, match="did you mean 'seat.damping'"):
        run_grid(problem, tmp_path, levels={"seat.dampng": 2}, progress=False)
    for bad in (0, 1.5, True, -99):
        with pytest.raises(ParameterError, match="n_jobs"):
            run_grid(problem, tmp_path, n_jobs=bad, progress=False)
    with pytest.raises(ParameterError, match="method"):
        run_grid(problem, tmp_path, method="latin", progress=False)
    with pytest.raises(ParameterError, match="client"):
        run_grid(problem, tmp_path, client="tcp://127.0.0.1:8786", progress=False)
    with pytest.raises(ParameterError, match="chunk_size"):
        run_grid(problem, tmp_path, chunk_size=0, progress=False)


# ---------------------------------------------------------------------- backends
def test_dask_cluster_loky_and_sequential_give_identical_tables(problem, full, tmp_path):
    distributed = pytest.importorskip("distributed")
    loky = run_grid(problem, tmp_path / "loky", n_jobs=2, chunk_size=2, progress=False)
    seq = run_grid(problem, tmp_path / "seq", n_jobs=1, chunk_size=2, progress=False)
    # A binary table, twice on the same workers: each run's rows go into its own file (a
    # worker's map of the first run's file must not receive the second run's rows). Chunks of 4
    # leave a short last one; even sizes, since the evaluator rounds the odd design of a batch
    # differently in the last bit (a batch of one against a pair).
    binary = [run_grid(problem, tmp_path / f"npz{k}", n_jobs=2, chunk_size=k, progress=False, table_format="npz")
              for k in (4, 2)]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        dask = run_grid(problem, tmp_path / "dask", client=client, chunk_size=2, progress=False)
        dask_npz = run_grid(problem, tmp_path / "dask_npz", client=client, chunk_size=2, progress=False,
                            table_format="npz")
        assert dask.backend == "dask" and dask.workers == 2
    # The LocalCluster's workers share this disk, so they wrote every chunk file themselves
    # (and the probe that told them so is gone); this process wrote the sequential run's.
    assert dask.chunks_written_by_workers == dask.chunks_evaluated > 0
    assert loky.chunks_written_by_workers == loky.chunks_evaluated and seq.chunks_written_by_workers == 0
    assert not (tmp_path / "dask" / "chunks" / grid.DISK_PROBE).exists()
    assert loky.backend == "loky" and seq.backend == "sequential"
    # Workers on this host wrote the binary tables' rows into the files themselves.
    for res in (*binary, dask_npz):
        assert res.chunks_placed_by_workers == res.chunks_evaluated > 0
    assert loky.chunks_placed_by_workers == seq.chunks_placed_by_workers == 0
    for res in (loky, dask, full, *binary, dask_npz):   # full: other chunking (default size), same numbers
        pd.testing.assert_frame_equal(res.table, seq.table, check_exact=True)
    for folder in ("npz4", "npz2", "dask_npz"):
        pd.testing.assert_frame_equal(read_table(tmp_path / folder / "table.npz"), seq.table.reset_index(drop=True),
                                      check_exact=True)


def test_local_workers_write_chunk_files_that_resume_exactly(problem, tmp_path):
    """Loky workers write their own chunk files: every chunk is there afterwards, whole (no
    temporary file left), byte for byte what this process writes for the same chunk, and a
    second run reads them all back to the same table."""
    loky = run_grid(problem, tmp_path / "loky", n_jobs=2, chunk_size=4, progress=False)
    seq = run_grid(problem, tmp_path / "seq", n_jobs=1, chunk_size=4, progress=False)
    names = sorted(p.name for p in (tmp_path / "loky" / "chunks").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "seq" / "chunks").iterdir())
    assert len([n for n in names if n.endswith(".npz")]) == 5 and not any(n.endswith(".tmp") for n in names)
    for name in names:
        if name.endswith(".npz"):
            assert (tmp_path / "loky" / "chunks" / name).read_bytes() == (tmp_path / "seq" / "chunks" / name).read_bytes()
    again = run_grid(problem, tmp_path / "loky", n_jobs=2, chunk_size=4, progress=False)
    assert again.chunks_evaluated == 0 and again.chunks_skipped == 5
    pd.testing.assert_frame_equal(again.table, loky.table, check_exact=True)
    pd.testing.assert_frame_equal(loky.table, seq.table, check_exact=True)


def test_a_worker_without_the_folders_token_sends_the_bytes(problem, tmp_path):
    """``chunk_bytes`` writes the chunk file only where the probe holds the run's token: a dask
    worker on another disk (no probe there, or another run's) returns the bytes instead, and
    they are those of the file a worker on this disk writes."""
    X = problem.baseline()[None].repeat(2, axis=0)
    path = tmp_path / "chunk-00000.npz"
    (tmp_path / grid.DISK_PROBE).write_text("token-of-this-run")
    for token in ("token-of-another-run", None):
        if token is None:
            (tmp_path / grid.DISK_PROBE).unlink()
            token = "token-of-this-run"
        start, data = grid.chunk_bytes(problem, 0, X, path=str(path), disk_token=token)
        assert start == 0 and isinstance(data, bytes) and not path.exists()
    (tmp_path / grid.DISK_PROBE).write_text("token-of-this-run")
    assert grid.chunk_bytes(problem, 0, X, path=str(path), disk_token="token-of-this-run") == (0, None)
    assert path.read_bytes() == data


KILL_SCRIPT = """
import json, sys, time
from truckride.problem.design import DesignProblem
from truckride.search.grid import run_grid

class SlowProblem(DesignProblem):
    # Same numbers, slower chunks: the run lasts long enough to be killed part-way.
    def evaluate_batch(self, X, chunk=256):
        time.sleep(0.1)
        return super().evaluate_batch(X, chunk)

problem = SlowProblem.from_config(json.loads(sys.argv[2]))
run_grid(problem, sys.argv[1], levels={"seat.damping": 4}, chunk_size=1, progress=False)
print("finished")
"""


def test_killed_run_resumes_to_the_uninterrupted_table(problem, tmp_path):
    script = tmp_path / "grid_run.py"
    script.write_text(KILL_SCRIPT)
    out = tmp_path / "killed"
    chunks = out / "chunks"
    proc = subprocess.Popen([sys.executable, str(script), str(out), json.dumps(CONFIG)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        # A guard against a hung run, not a timing: start-up (imports, the kernel's cache) can
        # take a minute on a loaded machine.
        deadline = time.monotonic() + 300
        while len(list(chunks.glob("chunk-*.npz"))) < 4:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no chunks written within 300 s"
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    done = len(list(chunks.glob("chunk-*.npz")))
    n = 3 * 4 * 3                                    # one design per chunk
    assert 4 <= done < n

    resumed = run_grid(problem, out, levels={"seat.damping": 4}, chunk_size=1, progress=False)
    assert resumed.chunks_skipped == done and resumed.chunks_evaluated == n - done
    clean = run_grid(problem, tmp_path / "clean", levels={"seat.damping": 4}, chunk_size=1, progress=False)
    assert clean.chunks_evaluated == n
    pd.testing.assert_frame_equal(resumed.table, clean.table, check_exact=True)
    assert not list(chunks.glob("*.tmp"))


def test_grid_result_is_a_grid_result(full):
    assert isinstance(full, GridResult)
    assert full.chunks_evaluated + full.chunks_skipped == -(-18 // full.chunk_size)


def test_variable_levels_one_is_the_midpoint(tmp_path):
    p = DesignProblem(variables=[Variable("seat.stiffness", 2000.0, 32000.0, "log", 1)],
                      scenarios=[Scenario("smooth-highway", 60.0)])
    res = run_grid(p, tmp_path, progress=False)
    assert res.table["seat.stiffness"].tolist() == pytest.approx([8000.0])


def test_table_csv_round_trips_exactly_with_text_columns(problem, tmp_path):
    """table.csv (shortest round-trip repr) reads back bit for bit, text columns included, and
    holds the table as it is when saved, not as the chunks were."""
    res = run_grid(problem, tmp_path / "run", method="oat", chunk_size=3, progress=False)
    # Joined from the rows the workers formatted into the chunks: the same text as formatting
    # the assembled table afresh.
    assert all(chunk_text(p.read_bytes()) for p in (tmp_path / "run" / "chunks").glob("chunk-*.npz"))
    assert (tmp_path / "run" / "table.csv").read_text() == csv_text(res.table)
    back = read_table(tmp_path / "run" / "table.csv")
    pd.testing.assert_frame_equal(back, res.table.reset_index(drop=True), check_exact=True)
    assert list(back["varied"][:2]) == ["base", problem.names[0]]
    res.table.loc[0, "objective"] = -1.0
    res.save(tmp_path / "changed")
    assert read_table(tmp_path / "changed" / "table.csv")["objective"].iloc[0] == -1.0


def test_large_tables_are_saved_as_npz(full, tmp_path, monkeypatch):
    import truckride.search.grid as grid_mod
    monkeypatch.setattr(grid_mod, "CSV_MAX_DESIGNS", 10)
    full.save(tmp_path)
    assert not (tmp_path / "table.csv").exists()
    back = read_table(tmp_path / "table.npz")
    pd.testing.assert_frame_equal(back, full.table.reset_index(drop=True), check_exact=True)


def test_old_csv_chunks_need_restart(problem, tmp_path):
    """A chunk folder of the earlier CSV format is not mixed with binary chunks."""
    chunks = tmp_path / "chunks"
    chunks.mkdir()
    (chunks / "chunk-00000.csv").write_text("design\n0\n")
    with pytest.raises(ChunkMismatchError, match="restart=True"):
        run_grid(problem, tmp_path, progress=False)
    res = run_grid(problem, tmp_path, progress=False, restart=True)
    assert res.chunks_evaluated > 0 and not list(chunks.glob("*.csv"))


def test_dask_worker_killed_mid_grid_gives_the_uninterrupted_table(problem, tmp_path):
    """SIGKILL one of two dask workers while the grid runs: the scheduler reruns its tasks
    elsewhere (the nanny restarts it), finished chunks stay on disk, and the table equals an
    uninterrupted sequential run bit for bit."""
    distributed = pytest.importorskip("distributed")
    import threading

    levels = {"seat.damping": 6}                    # 54 designs, one per chunk
    clean = run_grid(problem, tmp_path / "clean", levels=levels, chunk_size=1, progress=False)
    out = tmp_path / "dask"
    chunks = out / "chunks"
    killed = {}
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        client.run(lambda: problem.evaluate_batch(problem.baseline()[None]))  # warm: compile, import
        pids = client.run(os.getpid)

        def kill_one():
            deadline = time.monotonic() + 300
            while len(list(chunks.glob("chunk-*.npz"))) < 3 and time.monotonic() < deadline:
                time.sleep(0.005)
            address, pid = sorted(pids.items())[0]
            killed["done_before"] = len(list(chunks.glob("chunk-*.npz")))
            os.kill(pid, signal.SIGKILL)
            killed["pid"] = pid

        watcher = threading.Thread(target=kill_one)
        watcher.start()
        res = run_grid(problem, out, levels=levels, client=client, chunk_size=1, progress=False)
        watcher.join()
        new_pids = set(client.run(os.getpid).values())
    n = len(clean.table)
    assert "pid" in killed and killed["pid"] not in new_pids           # the worker did die
    assert 3 <= killed["done_before"] < n, killed                       # mid-grid
    assert res.chunks_evaluated == n
    pd.testing.assert_frame_equal(res.table, clean.table, check_exact=True)


def test_dask_keeps_a_few_chunks_queued_and_cancels_the_rest_on_an_error(problem, tmp_path):
    """On a cluster the chunks go out as earlier ones end, DASK_TASKS_PER_THREAD per worker
    thread; a chunk that fails on its worker raises here, and the chunks not yet run are
    cancelled, leaving the scheduler with no task of the grid."""
    distributed = pytest.importorskip("distributed")

    def grid_tasks(dask_scheduler):
        return sum(1 for key in dask_scheduler.tasks if str(key).startswith("truckride-chunk"))

    levels = {"seat.damping": 6}                    # 54 designs, one per chunk
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        queued = []
        original = grid._execute_on_dask

        def watched(client, shared, todo, on_done, *args):
            def counting(i, data):
                queued.append(client.run_on_scheduler(grid_tasks))
                on_done(i, data)
            return original(client, shared, todo, counting, *args)

        grid._execute_on_dask = watched
        try:
            res = run_grid(problem, tmp_path / "ok", levels=levels, client=client, chunk_size=1, progress=False)
        finally:
            grid._execute_on_dask = original
        assert res.chunks_evaluated == len(queued) == 54
        assert 1 <= max(queued) <= grid.DASK_TASKS_PER_THREAD * 2, queued

        # A problem that cannot be unpickled on the workers: every chunk fails there.
        broken = grid.SharedProblem(problem)
        broken.payload, broken.key = b"not a pickle", "broken"
        X = problem.baseline()[None]
        todo = [(i, i, X, None) for i in range(20)]
        with pytest.raises(Exception, match="pickle|load"):
            grid._execute(broken, todo, 1, client, lambda i, data: None)
        deadline = time.monotonic() + 30
        while client.run_on_scheduler(grid_tasks) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert client.run_on_scheduler(grid_tasks) == 0


def test_table_format_npz_holds_the_same_table(problem, full, tmp_path):
    """table_format="npz" saves table.npz and no table.csv; it reads back as the CSV run's
    table bit for bit (both paths are exact), and an unknown format is refused by name."""
    res = run_grid(problem, tmp_path / "npz", progress=False, table_format="npz")
    assert (tmp_path / "npz" / "table.npz").exists() and not (tmp_path / "npz" / "table.csv").exists()
    assert not any(chunk_text(p.read_bytes()) for p in (tmp_path / "npz" / "chunks").glob("chunk-*.npz"))
    pd.testing.assert_frame_equal(read_table(tmp_path / "npz" / "table.npz"), full.table.reset_index(drop=True),
                                  check_exact=True)
    pd.testing.assert_frame_equal(res.table, full.table, check_exact=True)
    with pytest.raises(ParameterError, match="table_format"):
        run_grid(problem, tmp_path / "bad", progress=False, table_format="xlsx")


def test_a_failed_table_write_in_the_thread_is_raised(problem, tmp_path, monkeypatch):
    """The binary table is written in a thread beside the text files: its error reaches the
    caller, never a folder that looks complete without its table."""
    from truckride.search.tablefile import NpzTableFile

    def full_disk(self, table):
        raise OSError(f"No space left on device: {self.path}")
    monkeypatch.setattr(NpzTableFile, "_finish", full_disk)
    with pytest.raises(OSError, match="No space left"):
        run_grid(problem, tmp_path, progress=False, table_format="npz")
    assert not (tmp_path / "table.npz").exists() and not (tmp_path / "table.npz.tmp").exists()
