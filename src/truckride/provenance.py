"""Run metadata written beside every result: configuration, package versions, git revision.

Every results folder gets a ``provenance.json`` so that a figure can be traced to the code
and the settings that produced it.
"""
from __future__ import annotations

import datetime as _dt
import functools
import json
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

#: Distributions whose versions are recorded.
PACKAGES = ("truckride", "numpy", "scipy", "pandas", "joblib", "cvxpy", "casadi", "matplotlib",
            "tqdm", "dask", "distributed")


def package_versions() -> dict[str, str | None]:
    """Installed version of each package in ``PACKAGES`` (None where absent)."""
    return dict(_package_versions())


@functools.cache
def _package_versions() -> tuple[tuple[str, str | None], ...]:
    # Read once per process: parsing the distributions' metadata takes about 70 ms, which every
    # saved grid, NLP and report would pay, and a process does not change its installed packages.
    out = []
    for name in PACKAGES:
        try:
            out.append((name, metadata.version(name)))
        except metadata.PackageNotFoundError:
            out.append((name, None))
    return tuple(out)


#: Folders of the checkout whose changes do not make a revision "dirty": the results a run
#: writes. A regeneration rewrites committed results before it records its provenance, so
#: counting them would mark every regenerated folder dirty, whatever the code.
OUTPUT_FOLDERS = ("results/",)


def git_revision(path: str | Path | None = None) -> dict[str, Any]:
    """Commit hash of the checkout holding ``path`` (default: this package) and whether its
    tracked files outside ``OUTPUT_FOLDERS`` differ from that commit (``dirty``)."""
    cwd = Path(path) if path is not None else Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True,
                             timeout=10, check=True).stdout.strip()
        # Porcelain paths are relative to the top of the checkout, whatever cwd is.
        changed = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=cwd,
                                 capture_output=True, text=True, timeout=10).stdout.splitlines()
        paths = [line[3:].split(" -> ")[-1].strip('"') for line in changed if line.strip()]
        dirty = any(not p.startswith(OUTPUT_FOLDERS) for p in paths)
        return {"commit": rev, "dirty": dirty}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def _plain(obj):
    """JSON fallback for numpy scalars and arrays, paths and dataclasses."""
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "__dataclass_fields__"):
        return {k: getattr(obj, k) for k in obj.__dataclass_fields__}
    return str(obj)


def write_json(path: str | Path, data: Any, fsync: bool = True) -> Path:
    """Write ``data`` as indented JSON (numpy values converted), atomically (``fsync``: see
    :func:`truckride.runlock.write_bytes_atomic`)."""
    from truckride.runlock import write_text_atomic
    return write_text_atomic(path, json.dumps(data, indent=2, default=_plain) + "\n", fsync)


def provenance(config: Any = None, wall_time_s: float | None = None, git: dict | None = None,
               **extra) -> dict[str, Any]:
    """The provenance record: time, command line, platform, versions, git revision, config.

    ``git``: a :func:`git_revision` taken beforehand (a long run takes it as it starts, when
    it imports its code), else it is taken now.
    """
    return {
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "command": sys.argv,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "packages": package_versions(),
        "git": git if git is not None else git_revision(),
        "wall_time_s": wall_time_s,
        "config": config,
        **extra,
    }


def write_provenance(out_dir: str | Path, config: Any = None, wall_time_s: float | None = None,
                     git: dict | None = None, *, fsync: bool = True, **extra) -> Path:
    """Write ``provenance.json`` into ``out_dir`` (created if needed); returns its path.
    ``fsync``: see :func:`truckride.runlock.write_bytes_atomic`."""
    return write_json(Path(out_dir) / "provenance.json", provenance(config, wall_time_s, git, **extra), fsync)
