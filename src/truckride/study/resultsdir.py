"""Checks of a results folder before a report is built from it.

:func:`check_results` refuses a folder that is not a study's results folder, or whose inputs
are corrupt or truncated, naming the file. :func:`write_report_checked` builds the report only
from inputs at least as complete as those of the report it replaces: each report records what
it was built from in ``report_inputs.json`` (stages done and the row count of every table).
"""
from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from truckride.errors import ParameterError
from truckride.runlock import RunLock, write_text_atomic
from truckride.search.tablefile import npz_table_rows, table_path

INPUTS_FILE = "report_inputs.json"


def _json(path: Path, required: bool = True):
    if not path.exists():
        if required:
            raise ParameterError("results file", str(path), "is missing")
        return None
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ParameterError("results file", str(path), f"is corrupt (not readable JSON: {exc})") from None


def _rows(path: Path, expected: int | None = None) -> int:
    """Rows of a CSV table, refusing an unreadable or truncated one."""
    if not path.is_file():
        raise ParameterError("results file", str(path), "is missing (its stage is recorded as done)")
    try:
        data = path.read_bytes()
        df = pd.read_csv(path)
    except (OSError, ValueError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise ParameterError("results file", str(path), f"is corrupt ({str(exc).splitlines()[0]})") from None
    # Every table ends with a newline: a file cut mid-write (or mid-copy) does not.
    if not data.endswith(b"\n"):
        raise ParameterError("results file", str(path), "is truncated (its last line is incomplete)")
    return _counted(path, len(df), expected)


def _counted(path: Path, n: int, expected: int | None) -> int:
    """``n``, the rows of a table, if study.json records that many (or nothing)."""
    if expected is not None and n != expected:
        raise ParameterError("results file", str(path),
                             f"is truncated or stale: {n} rows where study.json records {expected}")
    return int(n)


def check_results(results_dir: str | Path) -> dict:
    """Check a results folder; return what a report of it would be built from.

    Returns
    -------
    dict
        ``config_sha256``, ``stages_done`` (sorted) and ``rows`` (table path -> row count).

    Raises
    ------
    ParameterError
        Naming the folder or file: not a folder, no ``study.json``, or a corrupt, truncated
        or missing input of a stage recorded as done.
    """
    d = Path(results_dir)
    if not d.is_dir():
        raise ParameterError("results folder", str(d), "no such folder")
    if not (d / "study.json").is_file():
        raise ParameterError("results folder", str(d), "is not a truckride results folder (no study.json)")
    study = _json(d / "study.json")
    if not isinstance(study, dict) or not isinstance(study.get("stages"), dict) or "problem" not in study:
        raise ParameterError("results file", str(d / "study.json"),
                             "is corrupt (no 'stages' and 'problem' entries of a study)")
    stages = study["stages"]
    done = sorted(k for k, v in stages.items() if isinstance(v, dict) and v.get("status") == "done")
    rows: dict[str, int] = {}
    if "grid" in done:
        # A grid of over CSV_MAX_DESIGNS designs saves its table as table.npz.
        table = table_path(d / "grid") or d / "grid" / "table.csv"
        expected = stages["grid"].get("n_designs")
        rows[f"grid/{table.name}"] = (_counted(table, npz_table_rows(table), expected) if table.suffix == ".npz"
                                      else _rows(table, expected))
    if "nlp" in done:
        rows["nlp/history.csv"] = _rows(d / "nlp" / "history.csv", stages["nlp"].get("n_starts"))
        _json(d / "nlp" / "best.json")
    if "pareto" in done:
        fronts = study.get("fronts") or {}
        for name in stages["pareto"].get("fronts", []):
            n = (fronts.get(name) or {}).get("n_points")
            rows[f"pareto/{name}.csv"] = _rows(d / "pareto" / f"{name}.csv", n)
    if "details" in done:
        rows["bands.csv"] = _rows(d / "bands.csv")
        rows["modes.csv"] = _rows(d / "modes.csv")
        if (d / "changes.csv").exists():          # folders written before it existed have none
            rows["changes.csv"] = _rows(d / "changes.csv")
    _json(d / "provenance.json", required=False)
    return {"config_sha256": study.get("config_sha256"), "stages_done": done, "rows": rows}


def _less(new: dict, old: dict) -> str | None:
    """How ``new`` inputs are less than ``old`` ones (None when they are not)."""
    if old.get("config_sha256") != new.get("config_sha256"):
        return None  # another configuration's report: nothing to compare
    lost = sorted(set(old.get("stages_done", [])) - set(new["stages_done"]))
    if lost:
        return f"stage(s) {', '.join(lost)} done for the present report are not done now"
    for path, n in (old.get("rows") or {}).items():
        if new["rows"].get(path, 0) < n:
            return f"{path} has {new['rows'].get(path, 0)} rows where the present report used {n}"
    return None


def write_report_checked(results_dir: str | Path, lock: bool = True) -> tuple[Path, Path]:
    """:func:`truckride.report.write_report` after :func:`check_results`, never from less.

    Parameters
    ----------
    results_dir : str or Path
    lock : bool
        Hold the folder's run lock meanwhile (False when the caller, a study run, holds it).

    Raises
    ------
    ParameterError
        From :func:`check_results`, or when the inputs are less complete than those of the
        report already in the folder.
    truckride.runlock.LockedError
        When a study is running in the folder.
    """
    from truckride.report import write_report
    d = Path(results_dir)
    inputs = check_results(d)
    if lock:
        with RunLock(d, hint=" before rebuilding its report"):
            return _write(d, inputs, write_report)
    return _write(d, inputs, write_report)


def _write(d: Path, inputs: dict, write_report) -> tuple[Path, Path]:
    old_path = d / INPUTS_FILE
    if old_path.exists() and (d / "report.html").exists():
        old = _json(old_path)
        why = _less(inputs, old if isinstance(old, dict) else {})
        if why:
            raise ParameterError("results folder", str(d), f"the report would be built from less than the "
                                 f"present one ({why}); it is kept")
    html, md = write_report(d)
    write_text_atomic(old_path, json.dumps(inputs, indent=2, sort_keys=True) + "\n")
    return html, md
