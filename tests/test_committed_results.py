"""Committed results are what the current code writes.

Every folder under ``results/`` (but ``_scratch/``) has a producer that ``make results`` runs, and
its files, table columns and JSON keys match, structurally, a quick run of that producer into a
temporary folder. Numbers are not compared: quick runs search less. A failure here means the
committed results are stale: regenerate them with ``make results``.
"""
import json
import re
import tomllib
from pathlib import Path

import pandas as pd
import pytest

from conftest import load_study
from truckride.study.runner import load_study as load_study_file
from truckride.study.runner import run_study

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
COMMITTED = sorted(p.name for p in RESULTS.iterdir() if p.is_dir() and not p.name.startswith("_"))
#: Producers of each committed folder: study files (run by ``truckride study run``) and scripts.
STUDY_FILES = {"default_study": "studies/default_study.toml", "payload_eu_study": "studies/payload_eu_study.toml",
               "robust_study": "studies/robust_study.toml", "eu_4x2_tri_study": "studies/eu_4x2_tri_study.toml"}
SCRIPTS = {"reproduce_paper": ["reproduce_paper"], "spivey_grid": ["spivey_grid"],
           "placement_then_ride": ["placement_then_ride"], "optimise_casadi": ["optimise_casadi"],
           "benchmarks": ["benchmark_evaluator", "benchmark_scaling", "benchmark_grid", "benchmark_layouts"]}
#: Written by a run but not compared: figures follow the content (a front with no trade-off is
#: not drawn), grid chunks are working files; in benchmarks/, the mutation report (`make
#: mutation`, an hour), the UQ benchmark (`studies/benchmark_uq.py`, minutes) and the time-domain
#: benchmark (`studies/benchmark_timedomain.py`, minutes) have producers too slow to rerun in a test.
SKIP = re.compile(r"(^|/)(figures|chunks)/|^(mutation|uq|timedomain)\.")


def _make_results_recipe() -> str:
    text = (ROOT / "Makefile").read_text()
    return re.search(r"^results:.*?\n((?:\t.*\n)+)", text, re.M).group(1) + text


def test_every_committed_folder_is_made_by_make_results():
    recipe = _make_results_recipe()
    assert set(COMMITTED) <= set(STUDY_FILES) | set(SCRIPTS), "a committed folder without a producer"
    for name, path in STUDY_FILES.items():
        assert path in recipe, path
        cfg = tomllib.loads((ROOT / path).read_text())
        assert (ROOT / path).parent.joinpath(cfg["study"]["out_dir"]).resolve() == RESULTS / name
        # The quick mode writes under results/_scratch, never over the committed folder.
        quick = (ROOT / path).parent.joinpath(cfg["quick"]["study"]["out_dir"]).resolve()
        assert quick.is_relative_to(RESULTS / "_scratch"), path
    for name, scripts in SCRIPTS.items():
        for script in scripts:
            assert f"studies/{script}.py" in recipe, script
            module = load_study(script)
            assert module.default_out(False) == RESULTS / name
            assert module.default_out(True) == RESULTS / "_scratch" / name


def _keys(value, depth: int):
    if not isinstance(value, dict) or depth == 0:
        return type(value).__name__ if isinstance(value, (dict, list)) else "value"
    return {k: _keys(v, depth - 1) for k, v in value.items()}


#: Columns named after what a run found: the acceptance's VDV limits are named after the events on
#: which the chosen design was worse than the baseline (truckride.study.acceptance), as a front's
#: sweep columns follow whether it has a trade-off. A short run may find other events or none.
CONTENT_COLUMNS = ("margin.linearised.",)


def _fixed(columns) -> list[str]:
    return sorted(c for c in columns if not c.startswith(CONTENT_COLUMNS))


def _study_json_structure(d: dict) -> dict:
    """Keys of study.json: top level, the problem, each design's metric columns, stage facts and
    the per-front entries (not the values)."""
    out = {"top": sorted(d), "problem": sorted(d.get("problem") or {})}
    for which in ("baseline", "chosen"):
        entry = d.get(which) or {}
        out[which] = {"keys": sorted(entry), "x": sorted(entry.get("x") or {}),
                      "metrics": _fixed(entry.get("metrics") or {})}
    out["stages"] = {k: sorted(v) for k, v in (d.get("stages") or {}).items()}
    out["fronts"] = {k: sorted(v) for k, v in (d.get("fronts") or {}).items()}
    return out


def structure(folder: Path) -> dict[str, object]:
    """Each file's structure: CSV columns, JSON keys, else just its presence."""
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder).as_posix()
        if p.is_dir() or SKIP.search(rel):
            continue
        if p.suffix == ".csv":
            out[rel] = _fixed(pd.read_csv(p, nrows=0).columns)
        elif p.name == "study.json":
            out[rel] = _study_json_structure(json.loads(p.read_text()))
        elif p.suffix == ".json":
            out[rel] = _keys(json.loads(p.read_text()), 1)
        else:
            out[rel] = "file"
    return out


def _differences(committed: dict, current: dict, omitted: set[str] = frozenset()) -> list[str]:
    """What differs; columns of ``committed`` that name one of ``omitted`` (variables, or their
    elements, that the quick mode does not vary) may be absent from ``current``."""
    def explained(col: str) -> bool:
        return any(name in col for name in omitted)

    diffs = [f"{f}: not written by the current code" for f in committed.keys() - current.keys()]
    diffs += [f"{f}: written by the current code, not committed" for f in current.keys() - committed.keys()]
    for f in committed.keys() & current.keys():
        a, b = committed[f], current[f]
        if isinstance(a, list) and isinstance(b, list):
            gone = sorted(c for c in set(a) - set(b) if not explained(c))
            new = sorted(set(b) - set(a))
            if gone or new:
                diffs.append(f"{f}: columns {gone} no longer written, {new} new ({len(a)} committed, {len(b)} now)")
        elif a != b:
            diffs.append(f"{f}: keys differ: committed {a}, now {b}")
    return sorted(diffs)


def _quick_omits(script: str) -> set[str]:
    """Variables the script's full mode varies and its quick mode does not, and the elements
    (for their per-element margins) that only those variables belong to."""
    from truckride.problem.design import DEFAULT_VARIABLE_NAMES
    module = load_study(script)
    if hasattr(module, "build_problem"):
        full, quick = module.build_problem(False).names, module.build_problem(True).names
    elif hasattr(module, "QUICK_VARIABLES"):
        full, quick = DEFAULT_VARIABLE_NAMES, module.QUICK_VARIABLES
    else:
        return set()
    gone = set(full) - set(quick)
    elements = {n.rsplit(".", 1)[0] for n in gone} - {n.rsplit(".", 1)[0] for n in quick}
    return gone | {f"static_deflection.{e}." for e in elements}


def _quick_study(path: str, out: Path) -> None:
    """The study's own problem and grid variables (its tables' columns follow them), with the
    quick mode's short searches and a 2-level grid: every stage runs and writes its files."""
    full, _ = load_study_file(ROOT / path)
    quick, _ = load_study_file(ROOT / path, quick=True)
    cfg = {**full, "search": quick.get("search", {})}
    grid = cfg["search"].setdefault("grid", {})
    grid["levels"] = 2
    variables = (full.get("search", {}).get("grid") or {}).get("variables")
    if variables is not None:
        grid["variables"] = variables
    else:
        grid.pop("variables", None)
    cfg["search"].setdefault("pareto", {})["sweep_points"] = 1
    fronts = (full.get("search", {}).get("pareto") or {}).get("fronts")
    if fronts is not None:   # every front the full run writes (a quick mode may draw fewer)
        cfg["search"]["pareto"]["fronts"] = fronts
    else:
        cfg["search"]["pareto"].pop("fronts", None)
    cfg["study"] = {"name": full["study"]["name"], "description": full["study"].get("description", "")}
    run_study(cfg, out, quick=False, progress=False)


@pytest.mark.slow
@pytest.mark.parametrize("name", COMMITTED)
def test_committed_folder_matches_what_the_code_writes(name, tmp_path):
    omitted = set()
    if name in STUDY_FILES:
        _quick_study(STUDY_FILES[name], tmp_path)
    else:
        for script in SCRIPTS[name]:
            args = ["--quick", "--out", str(tmp_path)]
            if script == "spivey_grid":
                args.append("--no-progress")
            load_study(script).main(args)
            omitted |= _quick_omits(script)
    committed, current = structure(RESULTS / name), structure(tmp_path)
    _drop_sweeps_the_content_skips(committed, current)
    diffs = _differences(committed, current, omitted)
    assert not diffs, f"results/{name} is stale (make results):\n  " + "\n  ".join(diffs)


#: Columns of a front's table that only its sweep points carry (truckride.search.pareto).
SWEEP_COLUMNS = {"bound", "bound_met", "iterations", "method", "status", "wall_time_s"}


def _drop_sweeps_the_content_skips(committed: dict, current: dict) -> None:
    """A front the short run finds without a trade-off between its ends gets no sweep points,
    so no ``pareto/sweeps/<front>.csv`` and none of the sweep rows' columns in its table: like a
    front's figure, these follow the content. Drop them from the committed structure where the
    short run wrote no sweep of that front."""
    for f in [f for f in committed if f.startswith("pareto/sweeps/") and f not in current]:
        del committed[f]
        table = "pareto/" + f[len("pareto/sweeps/"):]
        if isinstance(committed.get(table), list) and isinstance(current.get(table), list):
            committed[table] = [c for c in committed[table] if c not in SWEEP_COLUMNS or c in current[table]]


#: The mutation report's files (results/benchmarks/mutation.*), written by `make mutation`.
MUTATION = "mutation."


def _git_records(value):
    """Every ``git`` entry ({"commit", "dirty"}) in a provenance record, at any depth."""
    if isinstance(value, dict):
        if isinstance(value.get("git"), dict):
            yield value["git"]
        for v in value.values():
            yield from _git_records(v)
    elif isinstance(value, list):
        for v in value:
            yield from _git_records(v)


def test_committed_results_record_a_clean_revision():
    """Committed results come from committed code: each folder's provenance names a commit and
    no change to the code beside it (``truckride.provenance.git_revision``: results rewritten by
    the run do not count). The mutation report is left out: ``make mutation`` writes it, in an
    hour, not ``make results``."""
    files = [p for p in RESULTS.rglob("*.json") if "_scratch" not in p.parts and not p.name.startswith(MUTATION)
             and ("provenance" in p.name or p.parent.name == "benchmarks")]
    assert len(files) >= 20, files
    unclean = []
    for path in files:
        records = list(_git_records(json.loads(path.read_text())))
        if path.name.endswith("provenance.json"):
            assert records, f"{path.relative_to(ROOT)}: no git record"
        unclean += [f"{path.relative_to(ROOT)}: {r}" for r in records
                    if not re.fullmatch(r"[0-9a-f]{40}", str(r.get("commit"))) or r.get("dirty") is not False]
    assert not unclean, "regenerate with `make results` from committed code:\n" + "\n".join(unclean)
