"""glibc's heap thresholds in a grid worker started with them fixed (as dask's nanny does).

dask.distributed's nanny starts every worker with ``MALLOC_TRIM_THRESHOLD_=65536`` (its
``distributed.nanny.pre-spawn-environ`` setting, so that freed memory goes back to the system)
and leaves the variable in the environment of the process that started the cluster, whence
loky workers started later inherit it. Setting any of glibc's malloc thresholds switches off
its dynamic mmap threshold (mallopt(3), M_MMAP_THRESHOLD: "Dynamic adjustment of the mmap
threshold is disabled if any of the M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD, or
M_MMAP_MAX parameters is set"). Every array above 128 KiB is then mapped anew for each use
and zero-filled page by page: one evaluation of a 977-design chunk of the default problem
takes about 2,450 page faults (10 MB), and up to 27 % longer (docs/cluster.md).

:func:`settle_heap_thresholds` sets what glibc's dynamic rule would have reached by itself for
such arrays (same man page): the mmap threshold at its upper limit DEFAULT_MMAP_THRESHOLD_MAX
(32 MiB on 64-bit systems) and the trim threshold at twice that. Freed heap at the top is
still returned to the system, once it exceeds 64 MiB. A process whose environment sets
``MALLOC_MMAP_THRESHOLD_`` is left as it is: its owner chose.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import sys

#: Environment variables by which glibc fixes its thresholds at start-up (mallopt(3), ENVIRONMENT).
FIXING_VARIABLES = ("MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_", "MALLOC_MMAP_THRESHOLD_", "MALLOC_MMAP_MAX_")
#: mallopt parameter numbers (glibc malloc.h).
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
#: DEFAULT_MMAP_THRESHOLD_MAX on a 64-bit system: 4 * 1024 * 1024 * sizeof(long) (mallopt(3)).
MMAP_THRESHOLD = 32 * 2**20
#: Twice the mmap threshold, as glibc's dynamic rule sets it (mallopt(3), M_MMAP_THRESHOLD).
TRIM_THRESHOLD = 2 * MMAP_THRESHOLD

_settled: bool | None = None


def start_environment() -> dict[str, str] | None:
    """The environment this process started with (``/proc/self/environ``), which glibc read;
    None where there is no such file. ``os.environ`` may have changed since."""
    try:
        with open("/proc/self/environ", "rb") as f:
            raw = f.read()
    except OSError:
        return None
    pairs = (item.split(b"=", 1) for item in raw.split(b"\0") if b"=" in item)
    return {k.decode(errors="replace"): v.decode(errors="replace") for k, v in pairs}


def needs_settling(environment: dict[str, str] | None) -> bool:
    """True if glibc's thresholds were fixed at start-up, but not the mmap threshold itself."""
    if environment is None or not sys.platform.startswith("linux"):
        return False
    fixed = any(name in environment for name in FIXING_VARIABLES)
    return fixed and "MALLOC_MMAP_THRESHOLD_" not in environment


def settle_heap_thresholds() -> bool:
    """Set glibc's mmap and trim thresholds to :data:`MMAP_THRESHOLD` and :data:`TRIM_THRESHOLD`
    if this process started with them fixed (:func:`needs_settling`); once per process.

    Returns
    -------
    bool
        Whether the thresholds are set (now or by an earlier call).
    """
    global _settled
    if _settled is None:
        _settled = False
        if needs_settling(start_environment()):
            try:
                libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
                # mallopt returns 1 on success, 0 on error (mallopt(3)); another C library may lack it.
                _settled = (libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
                            and libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1)
            except (OSError, AttributeError):
                _settled = False
    return _settled
