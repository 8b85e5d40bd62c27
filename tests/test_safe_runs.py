"""Safe runs: the results-folder lock, atomic writes, configuration hashes, signals and killed parents."""
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from truckride.errors import ParameterError
from truckride.runlock import LOCK_NAME, LockedError, RunLock, write_text_atomic
from truckride.study.runner import run_study

SRC = str(Path(__file__).resolve().parents[1] / "src")


def _env():
    return {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _tiny(name="tiny", weight=1.0, levels=2):
    """A grid-only study of a few seconds."""
    return {"study": {"name": name},
            "load_cases": {"laden": "reference"},
            "design": {"names": ["seat.stiffness", "seat.damping"], "levels": levels},
            "scenarios": [{"road": "smooth-highway", "speed_kmh": 60.0, "load_case": "laden", "weight": weight}],
            "search": {"nlp": {"enabled": False}, "pareto": {"enabled": False}}}


# --------------------------------------------------------------------------- lock
HOLDER = textwrap.dedent("""
    import sys, time
    from truckride.runlock import RunLock
    lock = RunLock(sys.argv[1]).acquire()
    print("locked", flush=True)
    time.sleep(120)
""")


def _holder(out: Path) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(out)], stdout=subprocess.PIPE, text=True,
                            env=_env())
    assert proc.stdout.readline().strip() == "locked"
    return proc


def test_second_run_is_refused_while_the_first_holds_the_folder(tmp_path):
    proc = _holder(tmp_path)
    try:
        with pytest.raises(LockedError, match=f"pid {proc.pid} on .*, started 20"):
            RunLock(tmp_path).acquire()
        # The command line: one line, exit 2, naming the running one.
        cli = subprocess.run([sys.executable, "-m", "truckride.cli", "study", "run", "--yes", "--out",
                              str(tmp_path), str(Path(SRC).parent / "studies" / "default_study.toml")],
                             capture_output=True, text=True, env=_env(), timeout=300)
        assert cli.returncode == 2, cli.stderr
        assert f"pid {proc.pid}" in cli.stderr and cli.stderr.count("\n") == 1
        assert not (tmp_path / "study.json").exists()
    finally:
        proc.kill()
        proc.wait()
    # The holder was SIGKILLed: its lock file stays, and the next run takes it over.
    assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == proc.pid
    with RunLock(tmp_path) as lock:
        assert lock.took_over["pid"] == proc.pid and lock.took_over["alive"] is False
    assert not (tmp_path / LOCK_NAME).exists()           # a finished run leaves no lock file


def test_atomic_write_keeps_the_old_file_when_interrupted(tmp_path, monkeypatch):
    target = tmp_path / "study.json"
    write_text_atomic(target, "old\n")

    def boom(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(KeyboardInterrupt):
        write_text_atomic(target, "new\n" * 1000)
    monkeypatch.undo()
    assert target.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["study.json"]   # no temporary file left

def test_atomic_write_fsyncs_unless_told_not_to(tmp_path, monkeypatch):
    synced = []
    real_fsync = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: synced.append(fd) or real_fsync(fd))
    write_text_atomic(tmp_path / "kept.json", "{}\n")
    assert len(synced) == 1
    write_text_atomic(tmp_path / "derived.md", "text\n", fsync=False)
    assert len(synced) == 1 and (tmp_path / "derived.md").read_text() == "text\n"



# --------------------------------------------------------------------------- configuration hash
def test_rerun_resumes_only_the_same_configuration(tmp_path):
    first = run_study(_tiny(), tmp_path, progress=False)
    study = json.loads((tmp_path / "study.json").read_text())
    manifest = json.loads((tmp_path / "grid" / "chunks" / "manifest.json").read_text())
    assert study["config_sha256"] == manifest["study_config_sha256"]
    again = run_study(_tiny(), tmp_path, progress=False)
    assert again.grid.chunks_evaluated == 0 and again.grid.chunks_skipped > 0      # resumed
    assert again.grid.table.equals(first.grid.table)
    with pytest.raises(ParameterError, match="different study configuration .* --restart"):
        run_study(_tiny(weight=2.0), tmp_path, progress=False)
    assert json.loads((tmp_path / "study.json").read_text())["config_sha256"] == study["config_sha256"]
    fresh = run_study(_tiny(weight=2.0), tmp_path, progress=False, restart=True)
    assert fresh.grid.chunks_evaluated > 0
    assert json.loads((tmp_path / "study.json").read_text())["config_sha256"] != study["config_sha256"]


@pytest.mark.parametrize("make,fragment", [
    (lambda d: (d / "out").write_text("x"), "is a file"),
    (lambda d: (d / "file").write_text("x"), "lies under"),
    (lambda d: ((d / "out").mkdir(), (d / "out" / "notes.txt").write_text("mine")), "not a truckride results"),
])
def test_out_dir_problems_are_one_clear_error(tmp_path, make, fragment):
    make(tmp_path)
    out = tmp_path / ("file/sub" if fragment == "lies under" else "out")
    with pytest.raises(ParameterError, match=fragment):
        run_study(_tiny(), out, progress=False)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_out_dir(tmp_path):
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o500)
    with pytest.raises(ParameterError, match="not writable"):
        run_study(_tiny(), out, progress=False)


# --------------------------------------------------------------------------- signals and killed parents
LONG_STUDY = """
[study]
name = "long"
[load_cases]
laden = "reference"
[design]
names = ["seat.stiffness", "seat.damping", "fifth_wheel.stiffness", "fifth_wheel.damping",
         "cab.front_mount.stiffness"]
levels = 8
[[scenarios]]
road = "smooth-highway"
speed_kmh = 60.0
[search.grid]
n_jobs = 2
[search.nlp]
enabled = false
[search.pareto]
enabled = false
"""


def _children(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (from /proc)."""
    parent = {}
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                stat = (p / "stat").read_text()
            except OSError:
                continue
            parent[int(p.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    out, todo = set(), [pid]
    while todo:
        q = todo.pop()
        kids = [c for c, pp in parent.items() if pp == q]
        out.update(kids)
        todo += kids
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


#: The NLP stage of a study runs its starts on threads of the study's process (nothing to
#: orphan); the loky worker processes of ``workers="processes"`` are the ones that must end
#: with their parent, so this run asks for them, holding the folder's lock like a study.
NLP_SCRIPT = """
import sys
from truckride.problem.design import DesignProblem
from truckride.search.nlp import optimise
from truckride.runlock import RunLock

with RunLock(sys.argv[1]):
    problem = DesignProblem.from_config({
        "load_cases": {"laden": "reference"},
        "scenarios": [{"road": "smooth-highway", "speed_kmh": 60.0, "load_case": "laden"}]})
    optimise(problem, n_starts=4, max_iter=3000, n_jobs=2, workers="processes")
"""


def _loky_workers(pid: int) -> list[int]:
    """The loky workers started by ``pid`` (its children; their watchers are grandchildren)."""
    out = []
    for c in _children(pid):
        try:
            if b"popen_loky" in Path(f"/proc/{c}/cmdline").read_bytes() and \
                    int(Path(f"/proc/{c}/stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                out.append(c)
        except OSError:
            pass
    return out


def _start_nlp_run(tmp_path):
    script = tmp_path / "nlp.py"
    script.write_text(NLP_SCRIPT)
    out = tmp_path / "out"
    out.mkdir()
    proc = subprocess.Popen([sys.executable, str(script), str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=_env())
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:
        # Two workers set up (each with its watcher process) and busy building or solving.
        workers = _loky_workers(proc.pid)
        if len(workers) >= 2 and all(_children(w) for w in workers):
            time.sleep(2.0)
            return proc, out
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.2)
    proc.kill()
    pytest.fail("the NLP workers did not start within 240 s")


def _start_long_run(tmp_path):
    study = tmp_path / "long.toml"
    study.write_text(LONG_STUDY)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "truckride.cli", "study", "run", str(study), "--out", str(out),
                             "--yes", "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_env())
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:     # wait until the workers have finished a chunk
        if list((out / "grid" / "chunks").glob("chunk-*.npz")) and len(_children(proc.pid)) >= 2:
            return proc, out
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.2)
    proc.kill()
    pytest.fail("the grid did not start within 240 s")


def _wait_gone(pids, seconds):
    """Pids still alive after ``seconds`` (those are then killed, so a failing test leaves none)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.1)
    left = [p for p in pids if _alive(p)]
    for p in left:
        try:
            os.kill(p, signal.SIGKILL)
        except OSError:
            pass
    return left


def test_sigterm_ends_the_run_like_ctrl_c(tmp_path):
    proc, out = _start_long_run(tmp_path)
    workers = _children(proc.pid)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143
    assert "terminated (finished work is kept; rerun to resume)" in err and "Traceback" not in err
    assert _wait_gone(workers, 5) == []
    assert not (out / LOCK_NAME).exists()
    assert list((out / "grid" / "chunks").glob("chunk-*.npz"))         # finished chunks are kept


@pytest.mark.parametrize("stage", ["grid", "nlp"])
def test_workers_end_within_5_s_of_a_sigkilled_parent(tmp_path, stage):
    proc, out = (_start_long_run if stage == "grid" else _start_nlp_run)(tmp_path)
    workers = _children(proc.pid)
    assert len(workers) >= 2
    proc.kill()
    proc.wait()
    t0 = time.monotonic()
    left = _wait_gone(workers, 5)
    assert left == [], f"workers {left} outlived their parent by over 5 s"
    print(f"workers gone {time.monotonic() - t0:.2f} s after SIGKILL")
    # The next run takes the dead run's lock over and resumes its chunks.
    with RunLock(out) as lock:
        assert lock.took_over["pid"] == proc.pid


def test_every_file_is_written_through_an_atomic_path():
    """No module writes a file in place: writes go through truckride.runlock (or a temporary
    file that is then renamed), so a killed run never leaves a truncated file."""
    import re
    pattern = re.compile(r"(\w+)\.write_(?:text|bytes)\(|open\((\w+), \"[wa]|\.to_csv\((?!index=)|\.savefig\((?!buf)")
    offenders = []
    for path in sorted((Path(SRC) / "truckride").rglob("*.py")):
        if path.name == "runlock.py":
            continue
        for n, line in enumerate(path.read_text().splitlines(), 1):
            for m in pattern.finditer(line):
                receiver = m.group(1) or m.group(2)
                if receiver != "tmp":
                    offenders.append(f"{path.name}:{n}: {line.strip()}")
    assert offenders == []
