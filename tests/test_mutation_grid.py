"""Grid building blocks by hand: level counts, design tables, chunk sizes, worker counts,
the pick of the best row and the non-dominated filter.

Written against the mutants of ``python studies/mutation.py grid``; each test says which
kind of bug it guards against. None of these evaluates a design, so they run in seconds.
"""
import json
import os

import numpy as np
import pandas as pd
import pytest

from truckride.search import grid as G
from truckride.search.candidate import best_row
from truckride.search.nondominated import non_dominated
from truckride.problem.design import DesignProblem, Scenario, Variable
from truckride.errors import ParameterError


@pytest.fixture(scope="module")
def problem():
    return DesignProblem([Variable("seat.stiffness", 4e3, 16e3, "log", 3),
                          Variable("seat.damping", 400.0, 1600.0, "linear", 2)],
                         [Scenario("smooth-highway", 60.0)])


def _error(fn, *args, **kwargs) -> ParameterError:
    with pytest.raises(ParameterError) as err:
        fn(*args, **kwargs)
    return err.value


def test_level_counts(problem):
    """Guards the overrides: one count for all, some by name, integer types, the checks."""
    assert G.level_counts(problem) == {"seat.stiffness": 3, "seat.damping": 2}
    assert G.level_counts(problem, 4) == {"seat.stiffness": 4, "seat.damping": 4}
    assert G.level_counts(problem, {"seat.damping": np.int64(5)}) == {"seat.stiffness": 3, "seat.damping": 5}
    assert type(G.level_counts(problem, np.int32(2))["seat.damping"]) is int
    err = _error(G.level_counts, problem, {"seat.dampng": 2})
    assert err.field == "levels" and err.value == "seat.dampng" and "seat.damping" in err.allowed
    for bad in (True, 2.0, "3"):
        err = _error(G.level_counts, problem, {"seat.damping": bad})
        assert err.field == "levels['seat.damping']" and err.value == bad and "integer number of levels" in err.allowed
    err = _error(G.level_counts, problem, 0)
    assert err.field == "levels['seat.stiffness']" and err.value == 0 and "0 levels make an empty grid" in err.allowed
    assert G.level_counts(problem, {"seat.damping": 1}) == {"seat.stiffness": 3, "seat.damping": 1}


def test_full_and_oat_designs_by_hand(problem):
    """Guards the design tables: the full product in itertools order (last variable fastest),
    one-at-a-time rows (the base first, then each variable over its levels), their checks."""
    full = G.grid_designs(problem)
    assert list(full.columns) == ["seat.stiffness", "seat.damping"]
    np.testing.assert_array_equal(full.to_numpy(), [[4e3, 400.0], [4e3, 1600.0], [8e3, 400.0], [8e3, 1600.0],
                                                    [16e3, 400.0], [16e3, 1600.0]])
    one = G.grid_designs(problem, levels=1)
    np.testing.assert_array_equal(one.to_numpy(), [[8e3, 1000.0]])
    oat = G.grid_designs(problem, "oat", base=[5e3, 500.0])
    assert list(oat.columns) == ["varied", "seat.stiffness", "seat.damping"]
    assert list(oat["varied"]) == ["base", "seat.stiffness", "seat.stiffness", "seat.stiffness",
                                   "seat.damping", "seat.damping"]
    np.testing.assert_array_equal(oat[["seat.stiffness", "seat.damping"]].to_numpy(),
                                  [[5e3, 500.0], [4e3, 500.0], [8e3, 500.0], [16e3, 500.0], [5e3, 400.0],
                                   [5e3, 1600.0]])
    base = G.grid_designs(problem, "oat")
    np.testing.assert_array_equal(base.iloc[0, 1:].to_numpy(dtype=float), problem.baseline())
    err = _error(G.grid_designs, problem, "random")
    assert err.field == "method" and err.value == "random" and "oat" in err.allowed
    err = _error(G.grid_designs, problem, "oat", base=np.ones((2, 2)) * 5e3)
    assert err.field == "base" and err.value == "shape (2, 2)" and err.allowed == "must be one design"
    assert _error(G.grid_designs, problem, "oat", base=[1e5, 500.0]).field == "seat.stiffness"
    err = _error(G.grid_designs, problem, levels={"seat.stiffness": 2500, "seat.damping": 2001})
    assert err.field == "levels" and err.value == {"seat.stiffness": 2500, "seat.damping": 2001}
    assert "give 5002500 designs; at most 5000000" in err.allowed


def test_default_chunk_size_by_hand():
    """Guards the chunk size: 1.5 s at 20,000 designs x scenarios per second is 30,000 /
    n_scenarios designs, but small grids still make 16 chunks (ceil(n / 16)); at least 1."""
    assert (G.CHUNK_SECONDS, G.NOMINAL_RATE, G.MIN_CHUNKS) == (1.5, 20000.0, 16)
    assert G.default_chunk_size(10**6, 4) == 7500
    assert G.default_chunk_size(10**6, 1) == 30000
    assert G.default_chunk_size(10**6, 0) == 30000
    assert G.default_chunk_size(10**6, 7) == 4285        # int(30000 / 7), rounded down
    assert G.default_chunk_size(160, 4) == 10
    assert G.default_chunk_size(161, 4) == 11
    assert G.default_chunk_size(5, 4) == 1
    assert G.default_chunk_size(10**6, 10**5) == 1
    assert G.default_chunk_size(0, 4) == 1


def test_n_jobs_by_hand():
    """Guards the worker count: positive as given, negative counted from all cores as joblib
    does (-1 all, -2 all but one), 0 and below -cores refused, non-integers refused."""
    cpus = os.cpu_count() or 1
    assert G._check_n_jobs(1) == 1 and G._check_n_jobs(np.int64(3)) == 3
    assert G._check_n_jobs(-1) == cpus
    assert G._check_n_jobs(-cpus) == 1
    for bad in (0, -cpus - 1):
        err = _error(G._check_n_jobs, bad)
        assert err.field == "n_jobs" and err.value == bad and f"down to -{cpus}" in err.allowed
    for bad in (True, 2.0, "2"):
        err = _error(G._check_n_jobs, bad)
        assert err.field == "n_jobs" and err.value == bad and "must be an integer" in err.allowed


def test_pick_best_and_non_dominated():
    """Guards the best row (least objective among feasible rows, else the largest margin) and
    the grid's non-dominated wrapper (all minimised, duplicates kept, unknown columns refused)."""
    t = pd.DataFrame({"objective": [3.0, 1.0, 2.0, 0.5], "min_margin": [0.1, -0.2, 0.0, -0.01],
                      "feasible": [True, False, True, False]}, index=[10, 11, 12, 13])
    assert best_row(t).name == 12
    assert best_row(t.assign(feasible=False)).name == 10
    assert best_row(t.assign(feasible=[0, 0, 0, 1])).name == 13
    err = _error(best_row, t.iloc[:0])
    assert err.field == "table" and err.value == 0 and "no rows" in err.allowed
    d = pd.DataFrame({"a": [1.0, 1.0, 2.0, 0.5], "b": [2.0, 2.0, 1.0, 3.0], "c": [9.0, 0.0, 0.0, 0.0]})
    assert list(non_dominated(d, ["a", "b"]).index) == [0, 1, 2, 3]
    assert list(non_dominated(d, ("a", "b", "c")).index) == [1, 2, 3]
    assert list(non_dominated(d, ["c"]).index) == [1, 2, 3]
    err = _error(non_dominated, d, ["a", "z"])
    assert err.field == "objective column" and err.value == "z" and "b" in err.allowed


def test_chunk_paths_and_atomic_write(tmp_path):
    """Guards the chunk file names (sorted by name in index order) and the atomic write (no
    temporary file left, the bytes in place)."""
    assert G._chunk_path(tmp_path, 7).name == "chunk-00007.npz"
    assert sorted(G._chunk_path(tmp_path, i).name for i in (10, 9, 100)) == \
        [G._chunk_path(tmp_path, i).name for i in (9, 10, 100)]
    target = tmp_path / "x.npz"
    G._write_bytes_atomic(b"a,b\n1,2\n", target)
    assert target.read_bytes() == b"a,b\n1,2\n" and [p.name for p in tmp_path.iterdir()] == ["x.npz"]
    G._write_bytes_atomic(b"c\n", target)
    assert target.read_bytes() == b"c\n"

def test_prepare_chunk_dir_cases(tmp_path):
    """Guards the chunk folder's checks: a fresh folder gets the manifest; the same manifest
    resumes and keeps the chunks; a changed key, an unreadable manifest, chunks without a
    manifest are refused, naming what is wrong; leftover .tmp files go; restart clears (the
    files moved aside at once, deleted by the writer thread)."""
    from concurrent.futures import ThreadPoolExecutor
    d = tmp_path / "chunks"
    man = {"a": 1, "b": [1, 2]}
    writer = ThreadPoolExecutor(max_workers=1)
    G._prepare_chunk_dir(d, man, restart=False, writer=writer)
    assert json.loads((d / "manifest.json").read_text()) == man
    (d / "chunk-000000.csv").write_text("x\n")
    (d / "chunk-000001.csv.tmp").write_text("half")
    G._prepare_chunk_dir(d, man, restart=False, writer=writer)
    assert sorted(p.name for p in d.iterdir()) == ["chunk-000000.csv", "manifest.json"]
    with pytest.raises(G.ChunkMismatchError, match=r"different study \(b changed\)"):
        G._prepare_chunk_dir(d, {"a": 1, "b": [1, 3]}, restart=False, writer=writer)
    with pytest.raises(G.ChunkMismatchError, match=r"\(a, c changed\)"):
        G._prepare_chunk_dir(d, {"a": 2, "b": [1, 2], "c": 0}, restart=False, writer=writer)
    (d / "manifest.json").write_text("[1, 2]")          # valid JSON, not a manifest
    with pytest.raises(G.ChunkMismatchError, match="a, b changed"):
        G._prepare_chunk_dir(d, man, restart=False, writer=writer)
    (d / "manifest.json").write_text('{"a": 1, "b"')
    with pytest.raises(G.ChunkMismatchError, match="not a readable manifest"):
        G._prepare_chunk_dir(d, man, restart=False, writer=writer)
    (d / "manifest.json").unlink()
    with pytest.raises(G.ChunkMismatchError, match="no manifest.json"):
        G._prepare_chunk_dir(d, man, restart=False, writer=writer)
    (d / "chunk-000002.csv.tmp").write_text("half")
    G._prepare_chunk_dir(d, {"new": True}, restart=True, writer=writer)
    assert [p.name for p in d.iterdir()] == ["manifest.json"]
    writer.shutdown(wait=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["chunks"]      # the discarded files are gone
    writer = ThreadPoolExecutor(max_workers=1)
    assert json.loads((d / "manifest.json").read_text()) == {"new": True}
    # Only .tmp files and no manifest: nothing to check, the folder is taken.
    (d / "manifest.json").unlink()
    (d / "chunk-000003.csv.tmp").write_text("half")
    G._prepare_chunk_dir(d, man, restart=False, writer=writer)
    assert [p.name for p in d.iterdir()] == ["manifest.json"]
    writer.shutdown(wait=True)


def test_design_limit_is_inclusive(problem, monkeypatch):
    """Guards the grid size limit: MAX_DESIGNS designs are still allowed, one more is refused
    (the 3 x 2 grid of the fixture against a limit of 6, then 5; the module's limit is lowered
    so that the edge needs no five-million-row table)."""
    monkeypatch.setattr(G, "MAX_DESIGNS", 6)
    assert len(G.grid_designs(problem)) == 6
    monkeypatch.setattr(G, "MAX_DESIGNS", 5)
    err = _error(G.grid_designs, problem)
    assert err.field == "levels" and "give 6 designs; at most 5" in err.allowed


def test_n_jobs_when_the_core_count_is_unknown(monkeypatch):
    """Guards the fallback core count: os.cpu_count() may return None (the count cannot be
    determined), and then the machine is taken to have one core, so -1 gives one worker and
    -2 is refused."""
    monkeypatch.setattr(os, "cpu_count", lambda: None)
    assert G._check_n_jobs(-1) == 1 and G._check_n_jobs(3) == 3
    err = _error(G._check_n_jobs, -2)
    assert err.field == "n_jobs" and err.value == -2 and "down to -1" in err.allowed
