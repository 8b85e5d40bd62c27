"""Safe runs: an exclusive lock on a results folder, atomic file writes, and workers that die with their parent.

* :class:`RunLock` holds ``fcntl.flock`` on ``<out>/.truckride.lock``. The kernel drops the lock
  when its process dies, however it dies, so a lock file left by a killed run is stale by
  construction and the next run takes it over; the file's content (pid, start time, command)
  only names the holder in the message a second run prints. A finished run removes the file.
* :func:`write_text_atomic` and friends write a temporary file in the same folder and
  ``os.replace`` it over the target: a reader, or a run killed mid-write, sees the old file or
  the new one, never a truncated one (POSIX rename(2) is atomic within a file system).
* :func:`watch_parent` is the initializer of every loky worker truckride starts: a small watcher
  process that kills the worker within about :data:`WATCH_INTERVAL_S` of its parent's death.
  Without it a worker whose parent was SIGKILLed waits for loky's idle timeout (300 s) before
  it exits, and its resource tracker with it.
"""
from __future__ import annotations

import datetime as _dt
import fcntl
import json
import os
import signal
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

from truckride.errors import TruckrideError

LOCK_NAME = ".truckride.lock"
#: How often a worker checks that its parent is alive, s: a worker outlives a killed parent by
#: at most about this long (the requirement is 5 s).
WATCH_INTERVAL_S = 0.5


class LockedError(TruckrideError):
    """The results folder is in use by another run."""


# --------------------------------------------------------------------------- atomic writes
def write_bytes_atomic(path: str | Path, data: bytes, fsync: bool = True) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename (never a partial file).

    ``fsync``: flush the file to the disk before the rename, so that it survives a power cut
    too. A file derived from larger unsynced ones gains nothing by it and can wait long: on
    ext4 (data=ordered) an fsync commits the journal, which first writes back every dirty
    page of the file system (measured after a 30 MB grid table: 10-37 ms for a 1 kB file).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            if fsync:
                os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


def write_text_atomic(path: str | Path, text: str, fsync: bool = True) -> Path:
    """Write UTF-8 ``text`` atomically (see :func:`write_bytes_atomic`)."""
    return write_bytes_atomic(path, text.encode("utf-8"), fsync)


def to_csv_atomic(df, path: str | Path, **kwargs) -> Path:
    """``df.to_csv(path, **kwargs)``, atomically."""
    return write_text_atomic(path, df.to_csv(**kwargs))


# --------------------------------------------------------------------------- the lock
def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


class RunLock:
    """Exclusive lock of a results folder for the life of a run (a context manager).

    Parameters
    ----------
    out_dir : str or Path
        The results folder (must exist).
    hint : str
        Appended to "wait for it to finish" in the message of a refused lock.

    Attributes
    ----------
    took_over : dict or None
        The record of a dead run whose lock file this run took over.
    """

    def __init__(self, out_dir: str | Path, hint: str = ", or choose another --out"):
        self.path = Path(out_dir) / LOCK_NAME
        self.hint = hint
        self._fd: int | None = None
        self.took_over: dict | None = None

    def acquire(self) -> RunLock:
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read_record(fd)
                os.close(fd)
                who = (f"pid {holder.get('pid')} on {holder.get('host')}, started {holder.get('started_utc')}"
                       if holder else "another process (no record yet)")
                raise LockedError(f"{self.path.parent} is in use by another truckride run ({who}); "
                                  f"wait for it to finish{self.hint}") from None
            # A releasing run unlinks the file before unlocking it: if ours is no longer the
            # file at the path, lock the new one instead.
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        old = _read_record(fd)
        if old and old.get("pid") != os.getpid():
            # flock is released by the kernel when its holder dies: a record we can lock over
            # is that of a finished or killed run.
            self.took_over = {**old, "alive": _pid_alive(int(old.get("pid", -1)))}
        record = {"pid": os.getpid(), "host": socket.gethostname(),
                  "started_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                  "command": sys.argv}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(record) + "\n").encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            try:
                self.path.unlink(missing_ok=True)
            finally:
                fcntl.flock(self._fd, fcntl.LOCK_UN)
                os.close(self._fd)
                self._fd = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _read_record(fd: int) -> dict:
    try:
        data = os.pread(fd, 4096, 0)
        return json.loads(data) if data.strip() else {}
    except (OSError, ValueError):
        return {}


# --------------------------------------------------------------------------- worker watchdog
def _ppid_of(pid: int) -> int | None:
    """Parent pid of a live process (None once it has exited), from /proc where there is one."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except FileNotFoundError:
        return None
    except OSError:  # no /proc: alive or not is all we can tell
        return -1 if _pid_alive(pid) else None
    return None if fields[0] in ("Z", "X") else int(fields[1])


def _watch(worker: int, parent_pid: int, interval: float) -> None:
    """The watcher process: kill ``worker`` once its parent is no longer ``parent_pid``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # Ctrl-C is the run's to handle
    while True:
        time.sleep(interval)
        ppid = _ppid_of(worker)
        if ppid is None:
            return
        if ppid != parent_pid and (ppid != -1 or not _pid_alive(parent_pid)):
            os.kill(worker, signal.SIGKILL)
            return


def watch_parent(parent_pid: int | None = None, interval: float = WATCH_INTERVAL_S) -> None:
    """End this process within ``interval`` seconds of the death of ``parent_pid``.

    Meant as a loky worker's ``initializer`` (see :func:`loky_config`). An orphan is
    re-parented to init or a subreaper, so its parent pid changes the moment the parent dies.
    A forked watcher process polls that and SIGKILLs the worker: unlike a thread in the worker
    it needs no GIL, so it acts while the worker is busy in an extension module (loading
    casadi or scipy can hold the GIL for seconds). The watcher closes the worker's file
    descriptors (so no pipe stays open through it) and ends with the worker. Where ``fork``
    fails, a daemon thread in the worker does the same check.
    """
    parent_pid = os.getppid() if parent_pid is None else int(parent_pid)
    if os.getppid() != parent_pid:  # the parent died before the worker started
        os._exit(1)
    worker = os.getpid()
    try:
        child = os.fork()
    except OSError:
        child = None
    if child == 0:
        try:
            os.closerange(3, os.sysconf("SC_OPEN_MAX") if hasattr(os, "sysconf") else 1024)
            _watch(worker, parent_pid, interval)
        finally:
            os._exit(0)
    if child is None:
        def watch():
            while True:
                time.sleep(interval)
                if os.getppid() != parent_pid:
                    os._exit(1)

        threading.Thread(target=watch, name="truckride-parent-watch", daemon=True).start()


def loky_config() -> dict:
    """Keyword arguments for ``joblib.parallel_config(backend="loky", ...)``: the watchdog above."""
    return {"initializer": watch_parent, "initargs": (os.getpid(),)}
