"""The results-folder contract: what a report reads, and the facts it derives from it.

``write_report(results_dir)`` reads only files; it runs no physics, so a report can be
rebuilt from a copied results folder. Every section whose inputs are absent says "not run".

Results-folder contract
-----------------------
All paths relative to the results folder; every file is optional.

``study.json``
    ``name``, ``description``; ``problem`` with ``variables`` (list of ``name``, ``lower``,
    ``upper``, ``scale``, ``levels``, ``unit``), ``scenarios`` (list of ``label``, ``road``,
    ``speed_kmh``, ``load_case``, ``weight``), ``objective`` and ``constraints`` (as
    ``DesignProblem.to_config()``); ``baseline`` and ``chosen``, each ``{"x": {variable:
    value}, "metrics": {column: value}}`` with the columns of ``DesignProblem.evaluate``
    (``chosen`` also has ``source``, e.g. ``"nlp"``); ``stages``: one entry per stage
    (``grid``, ``nlp``, ``pareto``) with ``status`` (``"done"`` or ``"skipped"``),
    ``wall_time_s`` and stage facts; ``fronts``: per other quantity, ``knee`` and
    ``baseline_position`` (``BaselinePosition.to_dict()``); ``wall_time_s``.
``grid/table.csv`` or ``grid/table.npz``
    One row per grid design: variables and metric columns (``.npz`` for grids of over
    ``truckride.search.grid.CSV_MAX_DESIGNS`` designs; ``truckride.search.tablefile``).
``nlp/history.csv``
    One row per NLP start (``NLPResult.history``): ``start``, ``origin``,
    ``start_objective``, ``objective``, ``feasible``, ``status``, ``iterations``, ...
``nlp/best.json``
    ``NLPResult.to_dict()``: ``status``, ``iterations``, ``wall_time_s``, ``objective``,
    ``message``, ``info`` (``n_starts``, ...).
``constraints.csv``
    The study's constraint catalogue (``truckride.problem.margins``): ``name``, ``label``, ``kind``,
    ``load_case``, ``scenario``, ``limit``, ``unit``, ``setting``, ``meaning``.
``limit_sensitivity.csv``
    Shadow prices of the active limits at the NLP's best design (``truckride.search.nlp.limit_sensitivity``).
``pareto/<quantity>.csv``
    Front of comfort against ``<quantity>`` (``truckride.search.pareto.FRONT_QUANTITIES``): variables, metrics and ``source``, the method that found the point
    (``"grid"``, ``"nlp"`` for IPOPT, ``"slsqp"``); epsilon-constraint points also carry
    ``bound``, the bound they were solved under.
``bands.csv``
    Third-octave band RMS, long format: ``design`` (``baseline``/``chosen``), ``scenario``,
    ``weighting`` (``"none"`` or ``"Wk"``), ``centre_hz``, ``location``, ``rms`` (m/s^2).
``modes.csv``
    ``design``, ``load_case``, ``mode``, ``frequency_hz``, ``damping_ratio``,
    ``dominant_dof``, ``energy_share``.
``changes.csv``
    One row per variable, the chosen design with that variable back at its baseline value
    (:mod:`truckride.study.changes`): ``variable``, ``baseline``, ``chosen``, ``ratio``,
    ``at_bound``, ``objective_chosen``, ``objective_reset``, ``change_pct``, ``feasible_reset``,
    ``binding_reset``, ``min_margin_reset``.
``provenance.json``
    ``truckride.provenance.provenance()``.
``verification/``
    ``roads.csv``, ``events.csv``, ``impacts.csv``, ``worst_event.csv`` and
    ``verification.json`` of :mod:`truckride.study.verification` (its section and the end-stop
    warning at the top).

Output: ``report.html``, ``report.md`` and ``figures/*.png`` in the results folder.
"""
from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from truckride.physics.iso2631 import comfort_label
from truckride.problem.margins import BINDING_TOL
from truckride.search.tablefile import read_table, table_path
def read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def read_csv(path: Path) -> pd.DataFrame | None:
    try:
        df = pd.read_csv(path)
    except (OSError, ValueError, pd.errors.EmptyDataError):
        return None
    return df if len(df) else None


def read_grid_table(grid_dir: Path) -> pd.DataFrame | None:
    """The grid's table, from ``table.csv`` or ``table.npz``; None if absent or unreadable."""
    path = table_path(grid_dir)
    if path is None or path.suffix != ".npz":
        return read_csv(grid_dir / "table.csv")
    try:
        df = read_table(path)
    except (OSError, ValueError, KeyError, zipfile.BadZipFile):
        return None
    return df if len(df) else None


def load_results(results_dir: str | Path) -> dict[str, Any]:
    """Everything the report reads from a results folder (None for absent parts)."""
    d = Path(results_dir)
    fronts = {}
    if (d / "pareto").is_dir():
        for p in sorted((d / "pareto").glob("*.csv")):
            df = read_csv(p)
            if df is not None:
                fronts[p.stem] = df
    return {
        "dir": d,
        "study": read_json(d / "study.json") or {},
        "grid": read_grid_table(d / "grid"),
        "nlp_history": read_csv(d / "nlp" / "history.csv"),
        "nlp_result": read_json(d / "nlp" / "best.json"),
        "fronts": fronts,
        "bands": read_csv(d / "bands.csv"),
        "constraints": read_csv(d / "constraints.csv"),
        "sensitivity": read_csv(d / "limit_sensitivity.csv"),
        "modes": read_csv(d / "modes.csv"),
        "changes": read_csv(d / "changes.csv"),
        "provenance": read_json(d / "provenance.json"),
    }


def design_of(data, which: str) -> tuple[dict, dict]:
    entry = data["study"].get(which) or {}
    return entry.get("x") or {}, entry.get("metrics") or {}


#: Locations that carry a person: the driver sits on the seat. Only there do the comfort
#: reactions of ISO 2631-1:1997 Annex C.2.3 apply (comfort, clause 8, is judged from the
#: vibration at the body's supporting surfaces, for a seated person the seat surface, clause
#: 5.3). Engine, frames and payload components carry nobody: they get their Wk-weighted a_w as
#: a figure to compare designs by, with no comfort label.
OCCUPIED_LOCATIONS = ("seat",)
#: What a comfort column holds for a location nobody occupies.
NO_OCCUPANT = "– (no occupant)"


def comfort_at(location: str, a_w: float) -> str:
    """ISO 2631-1 Annex C.2.3 comfort label(s) of ``a_w`` at an occupied location
    (``OCCUPIED_LOCATIONS``), ``NO_OCCUPANT`` elsewhere."""
    return comfort_label(a_w) if location in OCCUPIED_LOCATIONS else NO_OCCUPANT


def locations(metrics: dict) -> list[str]:
    """Locations with a scenario-weighted a_w (``aw.<loc>``), seat first."""
    locs = [k[3:] for k in metrics if k.startswith("aw.") and "@" not in k and k != "aw.components"]
    return sorted(locs, key=lambda s: (s != "seat", s != "cab", locs.index(s)))


def margins_of(metrics: dict) -> dict[str, float]:
    return {k[len("margin."):]: float(v) for k, v in metrics.items() if k.startswith("margin.")}


#: Relative accuracy of the evaluator's front quantities: the bounds the tests hold the default
#: frequency grid (truckride.physics.response) to against a fine reference. a_w of the seat (and an
#: objective of a_w): 0.1 %, measured 0.04 % at worst (tests/test_response.py,
#: test_default_grid_accuracy and test_grid_accuracy_across_design_space); components' a_w over
#: the design space: 1 %, measured 0.4 % (test_grid_accuracy_across_design_space); RMS
#: fifth-wheel stroke and dynamic load coefficient: 0.2 % and 0.3 %, measured 0.11 % and 0.15 %
#: with the equivalent damping of the damper laws (which lowers the axles' damping on rough
#: roads, sharpening their resonances; 0.05 % without) (tests/test_report.py,
#: test_front_quantities_within_evaluator_accuracy). The coupling height change is static, a
#: direct linear solve: round-off only, 1e-6 is generous. A front whose points differ by less
#: than this in either quantity shows no trade-off the evaluator can resolve
#: (docs/physics.md#frequency-grid).
EVALUATOR_ACCURACY = {"aw.seat": 1e-3, "objective": 1e-3, "aw.components": 1e-2,
                      "fifth_wheel_stroke_rms": 2e-3, "dlc_max": 3e-3, "coupling_height_change": 1e-6}


def relative_spread(values) -> float:
    """(max - min) / max |value| of the finite values; 0 for fewer than two."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if len(v) < 2 or not np.abs(v).max():
        return 0.0
    return float((v.max() - v.min()) / np.abs(v).max())


def trade_off(front: pd.DataFrame, comfort: str, other: str) -> tuple[bool, float, float]:
    """Whether the front's non-dominated points trade ``comfort`` against ``other`` by more than
    the evaluator resolves (:data:`EVALUATOR_ACCURACY`); and the two relative spreads."""
    on = front[front["on_front"].astype(bool)] if "on_front" in front else front
    sc, so = relative_spread(on[comfort]), relative_spread(on[other])
    resolved = sc > EVALUATOR_ACCURACY.get(comfort, 1e-3) and so > EVALUATOR_ACCURACY.get(other, 1e-3)
    return resolved, sc, so


def binding_names(metrics: dict, tol: float = BINDING_TOL) -> list[str]:
    """DesignLimits within ``tol`` (relative) of their limit, tightest first; else the tightest."""
    m = margins_of(metrics)
    if not m:
        return []
    tight = sorted((v, k) for k, v in m.items() if v <= tol)
    return [k for _, k in tight] or [min(m, key=m.get)]


def describe_constraints(names: list[str], load_cases=()) -> str:
    """Margin names in words, grouped by kind: "static deflection (seat, cab.front_mount); ..."."""
    groups: dict[str, list[str]] = {}
    for n in names:
        kind, _, item = n.partition(".")
        head, _, tail = item.rpartition(".")
        if tail in load_cases:          # one entry per element, whichever load case binds
            item = head
        words = kind.replace("_", " ").replace("fifth wheel", "fifth-wheel")
        lst = groups.setdefault(words, [])
        if item and item not in lst:
            lst.append(item)
    return "; ".join(f"{k} ({', '.join(v)})" if v else k for k, v in groups.items())
