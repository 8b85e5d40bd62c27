"""The grid never loses or corrupts finished work: runs that really crash, then resume.

Each test damages a run the way a crash or a user would (a process killed in the middle of
writing a chunk, a chunk file deleted, a stale or broken manifest, a last chunk that is only
partly full) and checks that the resumed table equals an uninterrupted run bit for bit
(floats pass through the binary ``.npz`` chunk files unchanged, so equality is exact).
"""
import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from truckride.problem.design import DesignProblem
from truckride.search.grid import ChunkMismatchError, read_table, run_grid
CONFIG = {
    "load_cases": {"laden": "reference"},
    "variables": [
        {"name": "seat.stiffness", "lower": 2000.0, "upper": 32000.0, "scale": "log", "levels": 3},
        {"name": "seat.damping", "lower": 137.5, "upper": 2200.0, "scale": "log", "levels": 2},
        {"name": "fifth_wheel.stiffness", "lower": 1.0e6, "upper": 1.6e7, "scale": "log", "levels": 3},
    ],
    "scenarios": [{"road": "smooth-highway", "speed_kmh": 60.0, "load_case": "laden", "weight": 1.0}],
}
N_DESIGNS = 18

#: Runs a grid in a child process that SIGKILLs itself half-way through writing one chunk:
#: whatever file the chunk's bytes go to first (a temporary file or the chunk itself) gets
#: the first half of the data, flushed to disk, and the process dies.
HALF_WRITE_SCRIPT = r"""
import builtins, io, json, os, signal, sys
from pathlib import Path
from truckride.problem.design import DesignProblem
from truckride.search.grid import run_grid

out, victim, chunk_size = sys.argv[1], sys.argv[2], int(sys.argv[4])
real_open = io.open

class HalfWriter:
    def __init__(self, f):
        self.f = f
    def write(self, data):
        self.f.write(data[: len(data) // 2])
        self.f.flush()
        os.fsync(self.f.fileno())
        os.kill(os.getpid(), signal.SIGKILL)
    def __enter__(self):
        return self
    def __exit__(self, *exc):
        self.f.close()
    def __getattr__(self, name):
        return getattr(self.f, name)

def crashing_open(file, mode="r", *args, **kwargs):
    f = real_open(file, mode, *args, **kwargs)
    if "w" in mode and Path(str(file)).name.startswith(victim):
        return HalfWriter(f)
    return f

io.open = builtins.open = crashing_open
run_grid(DesignProblem.from_config(json.loads(sys.argv[3])), out, chunk_size=chunk_size, progress=False)
print("finished")
"""


@pytest.fixture(scope="module")
def problem():
    return DesignProblem.from_config(CONFIG)


@pytest.fixture(scope="module")
def clean(problem, tmp_path_factory):
    """The uninterrupted run every damaged one must reproduce (chunks of 2: 9 chunks)."""
    return run_grid(problem, tmp_path_factory.mktemp("clean"), chunk_size=2, progress=False)


def _crash_half_way(tmp_path, out, victim, chunk_size):
    script = tmp_path / "half_write.py"
    script.write_text(HALF_WRITE_SCRIPT)
    proc = subprocess.run([sys.executable, str(script), str(out), victim, json.dumps(CONFIG), str(chunk_size)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == -9, (proc.returncode, proc.stdout, proc.stderr[-2000:])
    assert "finished" not in proc.stdout


def test_write_interrupted_half_way_leaves_no_truncated_chunk(problem, clean, tmp_path):
    """Guards against chunks written in place instead of to a temporary file renamed over the
    chunk: a kill half-way through chunk 3 must leave chunks 0-2 whole and no chunk 3, so the
    resumed run recomputes it (and the other five) instead of reading half a chunk."""
    out = tmp_path / "run"
    _crash_half_way(tmp_path, out, "chunk-00003", 2)
    chunks = out / "chunks"
    assert sorted(p.name for p in chunks.glob("chunk-*.npz")) == [f"chunk-{i:05d}.npz" for i in range(3)]
    resumed = run_grid(problem, out, chunk_size=2, progress=False)
    assert resumed.chunks_skipped == 3 and resumed.chunks_evaluated == 6
    pd.testing.assert_frame_equal(resumed.table, clean.table, check_exact=True)
    assert not list(chunks.glob("*.tmp"))
    # table.csv, joined from the chunk files, reads back as the same table.
    pd.testing.assert_frame_equal(read_table(out / "table.csv"), clean.table.reset_index(drop=True),
                                  check_exact=True)


def test_manifest_write_interrupted_half_way(problem, clean, tmp_path):
    """A kill while the manifest itself is written, before any chunk exists: the next run
    starts afresh and gives the uninterrupted table."""
    out = tmp_path / "run"
    _crash_half_way(tmp_path, out, "manifest", 2)
    assert not (out / "chunks" / "manifest.json").exists() or \
        json.loads((out / "chunks" / "manifest.json").read_text())
    resumed = run_grid(problem, out, chunk_size=2, progress=False)
    pd.testing.assert_frame_equal(resumed.table, clean.table, check_exact=True)


def test_middle_chunk_deleted_is_recomputed_alone(problem, clean, tmp_path):
    """Guards against resuming by counting chunk files: with chunk 4 of 9 gone, eight files
    remain, but the missing one is chunk 4, not chunk 8. Only it is evaluated again."""
    out = tmp_path / "run"
    run_grid(problem, out, chunk_size=2, progress=False)
    (out / "chunks" / "chunk-00004.npz").unlink()
    resumed = run_grid(problem, out, chunk_size=2, progress=False)
    assert resumed.chunks_evaluated == 1 and resumed.chunks_skipped == 8
    pd.testing.assert_frame_equal(resumed.table, clean.table, check_exact=True)
    # Two gaps, the first and the last chunk.
    for i in (0, 8):
        (out / "chunks" / f"chunk-{i:05d}.npz").unlink()
    resumed = run_grid(problem, out, chunk_size=2, progress=False)
    assert resumed.chunks_evaluated == 2 and resumed.chunks_skipped == 7
    pd.testing.assert_frame_equal(resumed.table, clean.table, check_exact=True)


@pytest.mark.parametrize("damage", ["flipped byte", "truncated", "empty"])
def test_damaged_chunk_is_evaluated_again(problem, clean, tmp_path, damage):
    """A chunk file changed on disk (a bit flip inside its floats, caught by the member's CRC;
    a cut file; an empty one) is evaluated again with a warning naming it, not read as data
    and not a traceback; the others are kept."""
    out = tmp_path / "run"
    run_grid(problem, out, chunk_size=2, progress=False)
    path = out / "chunks" / "chunk-00003.npz"
    data = bytearray(path.read_bytes())
    if damage == "flipped byte":
        at = data.index(b"floats.npy") + 200  # inside the float array, past its .npy header
        data[at] ^= 0x01
    elif damage == "truncated":
        data = data[: len(data) // 2]
    else:
        data = bytearray()
    path.write_bytes(bytes(data))
    with pytest.warns(UserWarning, match="chunk-00003.npz is damaged"):
        resumed = run_grid(problem, out, chunk_size=2, progress=False)
    assert resumed.chunks_evaluated == 1 and resumed.chunks_skipped == 8
    pd.testing.assert_frame_equal(resumed.table, clean.table, check_exact=True)


@pytest.mark.parametrize("chunk_size", [4, 17])
def test_grid_size_not_a_multiple_of_the_chunk_size(problem, clean, tmp_path, chunk_size):
    """Guards against the number of chunks rounded down, which drops the last, partly full
    chunk: 18 designs in chunks of 4 are 5 chunks, the last holding 2 designs. Also after a
    crash half-way through that last chunk."""
    n_chunks = -(-N_DESIGNS // chunk_size)
    out = tmp_path / "run"
    _crash_half_way(tmp_path, out, f"chunk-{n_chunks - 1:05d}", chunk_size)
    manifest = json.loads((out / "chunks" / "manifest.json").read_text())
    assert manifest["n_chunks"] == n_chunks
    resumed = run_grid(problem, out, chunk_size=chunk_size, progress=False)
    assert resumed.chunks_evaluated == 1 and resumed.chunks_skipped == n_chunks - 1
    assert len(resumed.table) == N_DESIGNS
    assert len(read_table(out / "chunks" / f"chunk-{n_chunks - 1:05d}.npz")) == N_DESIGNS - (n_chunks - 1) * chunk_size
    same = run_grid(problem, tmp_path / "same", chunk_size=chunk_size, progress=False)
    pd.testing.assert_frame_equal(resumed.table, same.table, check_exact=True)
    # Other chunkings agree to rounding: a chunk of one design takes another summation order
    # in the statics (one ulp, ~1e-16 relative, seen), so not bit for bit.
    pd.testing.assert_frame_equal(resumed.table, clean.table, check_exact=False, rtol=1e-12, atol=0)


def test_stale_manifest_is_refused_and_restart_recovers(problem, clean, tmp_path):
    """Chunks and manifest of another study in the folder (other levels, so other designs):
    resuming would mix two studies, so it is refused with the changed field named; restart
    discards them and gives the uninterrupted table."""
    out = tmp_path / "run"
    run_grid(problem, out, levels=2, chunk_size=2, progress=False)
    with pytest.raises(ChunkMismatchError, match="n_designs"):
        run_grid(problem, out, chunk_size=2, progress=False)
    with pytest.raises(ChunkMismatchError, match="chunk_size"):
        run_grid(problem, out, levels=2, chunk_size=3, progress=False)
    resumed = run_grid(problem, out, chunk_size=2, progress=False, restart=True)
    assert resumed.chunks_evaluated == 9
    pd.testing.assert_frame_equal(resumed.table, clean.table, check_exact=True)


def test_manifest_from_an_older_format_is_refused(problem, clean, tmp_path):
    """A manifest written by another version of the chunk format is stale even if the rest
    matches: refused, naming ``format``."""
    out = tmp_path / "run"
    run_grid(problem, out, chunk_size=2, progress=False)
    path = out / "chunks" / "manifest.json"
    manifest = json.loads(path.read_text())
    path.write_text(json.dumps({**manifest, "format": manifest["format"] - 1}))
    with pytest.raises(ChunkMismatchError, match="format"):
        run_grid(problem, out, chunk_size=2, progress=False)
    resumed = run_grid(problem, out, chunk_size=2, progress=False, restart=True)
    pd.testing.assert_frame_equal(resumed.table, clean.table, check_exact=True)


def test_unreadable_manifest_is_a_clear_error(problem, clean, tmp_path):
    """A truncated manifest (a crash of a tool that wrote it in place, a full disk) is refused
    with a ChunkMismatchError that names the file, not a JSON traceback; restart recovers."""
    out = tmp_path / "run"
    run_grid(problem, out, chunk_size=2, progress=False)
    path = out / "chunks" / "manifest.json"
    text = path.read_text()
    path.write_text(text[: len(text) // 2])
    with pytest.raises(ChunkMismatchError, match="manifest.json"):
        run_grid(problem, out, chunk_size=2, progress=False)
    resumed = run_grid(problem, out, chunk_size=2, progress=False, restart=True)
    pd.testing.assert_frame_equal(resumed.table, clean.table, check_exact=True)


def test_resumed_table_equals_direct_evaluation(problem, clean):
    """The reference run itself against the evaluator, so that 'equals the clean run' means
    'equals the right numbers'."""
    direct = problem.evaluate_batch(clean.table[problem.names].to_numpy())
    t = clean.table.reset_index(drop=True)
    numeric = [c for c in direct.columns if c not in ("binding", "feasible")]
    pd.testing.assert_frame_equal(t[numeric], direct[numeric], check_exact=True)
    np.testing.assert_array_equal(t["design"], np.arange(N_DESIGNS))
