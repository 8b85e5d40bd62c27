"""Study files: one TOML file runs baseline, grid, NLP, Pareto fronts and the report.

A study file holds

``[study]``
    ``name``, ``description``, ``out_dir`` (relative to the study file's folder).
Problem sections
    ``load_cases``, ``variables`` or ``design``, ``scenarios``, ``objective``,
    ``constraints``, ``grid`` (the frequency grid): see ``DesignProblem.from_config``.
``[search.grid]``
    ``method`` ("full" or "oat"), ``levels`` (int, or a table by variable), ``variables``
    (names: the grid varies these, the others stay at their baseline values; default all),
    ``n_jobs``, ``enabled``.
``[search.nlp]``
    ``n_starts``, ``from_grid_best`` (how many of the best feasible grid designs start the
    NLP; the baseline and Latin-hypercube points fill the rest), ``max_iter``, ``n_jobs``,
    ``seed``, ``enabled``.
``[search.pareto]``
    ``fronts`` (quantities traded against comfort: ``truckride.pareto.FRONT_QUANTITIES``),
    ``sweep_points`` (epsilon bounds per front),
    ``n_starts`` (starts per bound), ``max_iter``, ``n_jobs``, ``method`` (see
    :func:`truckride.pareto.epsilon_sweep`), ``comfort`` (``aw.seat`` or ``objective``),
    ``enabled``.
``[quick]``
    Any of the above, merged over them in quick mode (tables merged key by key).

:func:`run_study` writes the results folder described in :mod:`truckride.report` and updates
``study.json`` after every stage, so an interrupted run leaves a readable partial report;
the grid resumes from its chunks.
"""
from __future__ import annotations

import copy
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from truckride.design import DesignProblem
from truckride.errors import ParameterError, unknown_name_error
from truckride.margins import is_feasible
from truckride.pareto import FRONT_QUANTITIES
from truckride.provenance import write_json, write_provenance

PROBLEM_KEYS = ("load_cases", "variables", "design", "scenarios", "objective", "constraints", "grid")
STUDY_KEYS = ("name", "description", "out_dir")
SEARCH_DEFAULTS: dict[str, dict[str, Any]] = {
    "grid": {"enabled": True, "method": "full", "levels": None, "variables": None, "n_jobs": 1},
    "nlp": {"enabled": True, "n_starts": 4, "from_grid_best": 3, "max_iter": 200, "n_jobs": 1, "seed": 0},
    "pareto": {"enabled": True, "fronts": ["fifth_wheel_stroke_rms", "coupling_height_change", "aw.components",
                                           "dlc_max"],
               "sweep_points": 5, "n_starts": 2, "max_iter": 200, "n_jobs": 1, "method": "auto",
               "comfort": None},
}
FRONTS = tuple(FRONT_QUANTITIES)


# --------------------------------------------------------------------------- configuration
def _merge(base: dict, over: dict) -> dict:
    """``over`` merged into a copy of ``base``, tables key by key, everything else replaced."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else copy.deepcopy(v)
    return out


def load_study(path_or_dict, quick: bool = False) -> tuple[dict, Path]:
    """The study configuration (quick overrides applied) and the folder paths are relative to.

    Raises
    ------
    ParameterError
        For an unknown key (with the closest valid one) or a malformed section.
    """
    if isinstance(path_or_dict, dict):
        raw, base_dir = copy.deepcopy(path_or_dict), Path.cwd()
    else:
        path = Path(path_or_dict)
        if not path.is_file():
            raise ParameterError("study", str(path), "no such study file")
        try:
            raw = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ParameterError("study", str(path), f"is not valid TOML: {exc}") from None
        base_dir = path.resolve().parent
    quick_over = raw.pop("quick", {})
    if not isinstance(quick_over, dict):
        raise ParameterError("quick", quick_over, "must be a table of overrides")
    _check(raw, "study file")
    _check(quick_over, "quick")
    cfg = _merge(raw, quick_over) if quick else raw
    return cfg, base_dir


def _check(cfg: dict, where: str) -> None:
    top = ("study", "search", *PROBLEM_KEYS)
    for key in cfg:
        if key not in top:
            raise unknown_name_error(f"{where} section", key, top)
    for key in cfg.get("study", {}):
        if key not in STUDY_KEYS:
            raise unknown_name_error(f"{where} [study] key", key, STUDY_KEYS)
    search = cfg.get("search", {})
    if not isinstance(search, dict):
        raise ParameterError(f"{where} [search]", search, "must be a table")
    for stage, opts in search.items():
        if stage not in SEARCH_DEFAULTS:
            raise unknown_name_error(f"{where} [search] stage", stage, SEARCH_DEFAULTS)
        if not isinstance(opts, dict):
            raise ParameterError(f"search.{stage}", opts, "must be a table")
        for key in opts:
            if key not in SEARCH_DEFAULTS[stage]:
                raise unknown_name_error(f"search.{stage} key", key, SEARCH_DEFAULTS[stage])
    for other in search.get("pareto", {}).get("fronts", []) or []:
        if other not in FRONTS:
            raise unknown_name_error("search.pareto.fronts", other, FRONTS)


def _search(cfg: dict, stage: str) -> dict:
    return {**SEARCH_DEFAULTS[stage], **(cfg.get("search", {}).get(stage) or {})}


def _subproblem(problem: DesignProblem, names) -> DesignProblem:
    """The problem restricted to some variables (the others keep the vehicles' values)."""
    for n in names:
        if n not in problem.names:
            raise unknown_name_error("search.grid.variables", n, problem.names)
    variables = [v for v in problem.variables if v.name in names]
    return DesignProblem(variables, problem.scenarios, problem.objective, problem.constraints,
                         problem.load_cases, problem.grid)


# --------------------------------------------------------------------------- result
@dataclass
class StudyResult:
    """What :func:`run_study` produced.

    Attributes
    ----------
    out_dir : Path
    report_html, report_md : Path
    baseline, chosen : dict
        ``{"x": ..., "metrics": ..., "source": ...}`` of the baseline and chosen design.
    fronts : dict of str to DataFrame
        The Pareto front points per quantity (``pareto/<quantity>.csv``).
    grid, nlp : GridResult or NLPResult or None
    wall_time_s : float
    stages : dict
    """

    out_dir: Path
    report_html: Path
    report_md: Path
    baseline: dict
    chosen: dict
    fronts: dict = field(default_factory=dict)
    grid: Any = None
    nlp: Any = None
    wall_time_s: float = float("nan")
    stages: dict = field(default_factory=dict)

    @property
    def feasible(self) -> bool:
        """Whether the chosen design meets every limit (else it is the least-infeasible one)."""
        return bool(self.chosen and self.chosen["metrics"]["feasible"])


def _plain(metrics) -> dict:
    out = {k: (v.item() if hasattr(v, "item") else v) for k, v in dict(metrics).items()}
    if "min_margin" in out:
        out["feasible"] = bool(is_feasible(out["min_margin"]))
    return out


def _say(progress: bool, text: str) -> None:
    if progress:
        print(text, flush=True)


# --------------------------------------------------------------------------- stages
def _stage_grid(problem, opts, out: Path, progress: bool):
    from truckride.grid import ChunkMismatchError, run_grid
    names = opts["variables"] or problem.names
    gp = _subproblem(problem, names)
    kwargs = dict(method=opts["method"], levels=opts["levels"], n_jobs=opts["n_jobs"], progress=progress)
    try:
        g = run_grid(gp, out / "grid", **kwargs)
    except ChunkMismatchError:
        # The study file is the reference: chunks of an earlier, different grid are stale.
        _say(progress, "grid: the saved chunks belong to a different grid; recomputing")
        g = run_grid(gp, out / "grid", restart=True, **kwargs)
    table = g.table.copy()
    # Grid-fixed variables at their baseline values, so every row is a full design.
    for j, n in enumerate(problem.names):
        if n not in table.columns:
            table[n] = problem.baseline()[j]
    info = {"status": "done", "method": opts["method"], "variables": list(names),
            "levels": g.levels, "n_designs": int(len(table)), "n_feasible": int(table["feasible"].sum()),
            "best_objective": float(g.best["objective"]), "best_feasible": bool(g.best_feasible),
            "wall_time_s": g.wall_time_s}
    return g, table, info


def _nlp_starts(problem, table: pd.DataFrame | None, opts) -> tuple[np.ndarray, list[str]]:
    """Start designs and their labels: the best feasible grid designs, the baseline, then Latin
    hypercube points up to ``n_starts``."""
    from truckride.nlp import latin_hypercube_starts
    starts: list[np.ndarray] = []
    labels: list[str] = []
    k = int(opts["from_grid_best"] or 0)
    if table is not None and k > 0:
        feas = table[table["feasible"].astype(bool)].nsmallest(k, "objective")
        starts += list(feas[problem.names].to_numpy(dtype=float))
        labels += [f"grid #{int(d)}" for d in feas["design"]] if "design" in feas else ["grid"] * len(feas)
    base = problem.baseline()
    if len(starts) < opts["n_starts"] and not any(np.allclose(base, s) for s in starts):
        starts.append(base)
        labels.append("baseline")
    need = opts["n_starts"] - len(starts)
    if need > 0:
        starts += list(latin_hypercube_starts(problem, need, opts["seed"]))
        labels += [f"LHS {i}" for i in range(need)]
    n = max(opts["n_starts"], 1)
    return np.array(starts[:n]), labels[:n]


def _stage_nlp(problem, table, opts, out: Path, progress: bool):
    from truckride.nlp import optimise
    X0, labels = _nlp_starts(problem, table, opts)
    _say(progress, f"NLP: {len(X0)} start(s), max_iter {opts['max_iter']}, n_jobs {opts['n_jobs']}")
    r = optimise(problem, n_starts=len(X0), starts=X0, seed=opts["seed"], n_jobs=opts["n_jobs"],
                 max_iter=opts["max_iter"])
    r.history.insert(2, "start_label", labels)
    r.save(out / "nlp")
    _say(progress, f"  {r.message}")
    info = {"status": "done", "n_starts": int(len(X0)), "objective": r.objective, "solver_status": r.status,
            "iterations": r.iterations, "success": r.success, "message": r.message,
            "wall_time_s": r.wall_time_s}
    return r, info


def _stage_pareto(problem, table, chosen: dict, baseline: dict, opts, out: Path, progress: bool):
    """Each front: the grid's non-dominated designs, the design of least ``other`` (the front's
    far end), epsilon-constraint points between it and the comfort optimum, and the optimum."""
    from truckride.pareto import (baseline_position, epsilon_sweep, grid_front, knee, minimise_quantity,
                                  non_dominated)
    comfort = opts["comfort"] or ("aw.seat" if set(problem.objective.locations) == {"seat"} else "objective")
    fronts, info = {}, {}
    (out / "pareto" / "sweeps").mkdir(parents=True, exist_ok=True)
    feasible_grid = table[table["feasible"].astype(bool)] if table is not None else None
    for other in opts["fronts"] or []:
        t0 = time.perf_counter()
        parts = []
        if table is not None:
            parts.append(grid_front(table, other, comfort).assign(source="grid"))
        sweep = None
        if chosen.get("source") == "nlp":
            cm = chosen["metrics"]
            hi = float(cm[other])
            parts.append(pd.DataFrame([{**chosen["x"], **cm, "bound": np.nan, "source": "nlp",
                                        "method": "optimum"}]))
            starts = [problem.as_array(chosen["x"]), problem.baseline()]
            if feasible_grid is not None and len(feasible_grid):
                starts.insert(0, feasible_grid.loc[feasible_grid[other].idxmin(), problem.names].to_numpy(float))
            ext = minimise_quantity(problem, other, np.array(starts), max_iter=min(opts["max_iter"], 100))
            lo = float(ext[other])
            _say(progress, f"Pareto {other}: least {lo:.4g} ({ext['status']}, seat a_w {ext['aw.seat']:.4g}), "
                 f"at the comfort optimum {hi:.4g}")
            candidates = table
            if ext["feasible"]:
                row = {**{n: ext[n] for n in problem.names}, **ext, "bound": np.nan, "source": "nlp",
                       "method": "least " + other}
                parts.append(pd.DataFrame([row]))
                # The far end meets every bound: a start no bound can make infeasible.
                candidates = pd.concat([c for c in (table, pd.DataFrame([row])) if c is not None],
                                       ignore_index=True)
            if opts["sweep_points"] > 0 and ext["feasible"] and hi > lo * (1 + 1e-6):
                bounds = np.linspace(lo, hi, int(opts["sweep_points"]) + 2)[1:-1]
                sweep = epsilon_sweep(problem, other, bounds, starts=candidates, n_starts=opts["n_starts"],
                                      method=opts["method"], warm_start=chosen["x"], progress=progress,
                                      max_iter=opts["max_iter"],
                                      **({"n_jobs": opts["n_jobs"]} if opts["method"] != "slsqp" else {}))
                sweep.to_csv(out / "pareto" / "sweeps" / f"{other}.csv", index=False)
                parts.append(sweep[sweep["feasible"] & sweep["bound_met"]])
        if not parts:
            continue
        # concat of wide metric tables leaves a fragmented frame: copy once before adding a column
        front = pd.concat(parts, ignore_index=True).copy()
        front["on_front"] = False
        nd = non_dominated(front, {comfort: "min", other: "min"}, keep="first")
        front.loc[nd.index, "on_front"] = True
        front.to_csv(out / "pareto" / f"{other}.csv", index=False)
        fronts[other] = front
        entry = {"n_points": int(len(front)), "n_on_front": int(len(nd)),
                 "sweep_method": None if sweep is None else str(sweep["method"].iloc[0]),
                 "n_sweep_failed": 0 if sweep is None else int((~(sweep["feasible"] & sweep["bound_met"])).sum())}
        if len(nd):
            k = knee(nd, other, comfort)
            entry["knee"] = {comfort: float(k[comfort]), other: float(k[other]), "source": k.get("source"),
                             **{n: float(k[n]) for n in problem.names}}
            entry["baseline_position"] = baseline_position(nd, baseline["metrics"], comfort, other).to_dict()
        entry["wall_time_s"] = time.perf_counter() - t0
        info[other] = entry
    return fronts, info, comfort


def _details(problem, designs: dict, out: Path) -> None:
    """Band RMS and mode tables of the baseline and chosen designs (``bands.csv``, ``modes.csv``)."""
    from truckride.model import RideModel
    from truckride.response import ride
    bands, modes = [], []
    for name, x in designs.items():
        for lc in problem.load_cases:
            m = RideModel(problem.vehicle(x, lc))
            md = m.modes()[["frequency_hz", "damping_ratio", "dominant_dof", "energy_share"]].reset_index()
            modes.append(md.assign(design=name, load_case=lc))
        for sc in problem.scenarios:
            r = ride(problem.vehicle(x, sc.load_case), sc.road, sc.speed_kmh, problem.grid)
            for wt in (None, problem.objective.weighting):
                b = r.band_rms(weighting=wt)
                long = b.reset_index().melt(id_vars="centre_hz", var_name="location", value_name="rms")
                bands.append(long.assign(design=name, scenario=sc.label, weighting=wt or "none"))
    cols = ["design", "scenario", "weighting", "centre_hz", "location", "rms"]
    pd.concat(bands, ignore_index=True)[cols].to_csv(out / "bands.csv", index=False)
    mcols = ["design", "load_case", "mode", "frequency_hz", "damping_ratio", "dominant_dof", "energy_share"]
    pd.concat(modes, ignore_index=True)[mcols].to_csv(out / "modes.csv", index=False)


def _write_catalogue(problem: DesignProblem, out: Path) -> None:
    """Every constraint the study evaluates, with its limit, setting and meaning (``constraints.csv``)."""
    rows = [{"name": m.name, "label": m.label, "kind": m.kind, "load_case": m.load_case,
             "scenario": m.scenario.label if m.scenario is not None else "", "limit": m.limit, "unit": m.unit,
             "sense": "upper" if m.sense > 0 else "lower", "setting": m.setting, "meaning": m.meaning}
            for m in problem.catalogue()]
    pd.DataFrame(rows).to_csv(out / "constraints.csv", index=False)


def _problem_summary(problem: DesignProblem) -> dict:
    cfg = problem.to_config()
    units = problem.base_vehicle.units()
    cfg["variables"] = [{**v, "unit": units[v["name"]]} for v in cfg["variables"]]
    cfg["scenarios"] = [{"label": s.label, **c} for s, c in zip(problem.scenarios, cfg["scenarios"])]
    cfg["load_cases"] = list(problem.load_cases)
    return cfg


# --------------------------------------------------------------------------- runner
def run_study(path_or_dict, out_dir=None, quick: bool = False, progress: bool = True) -> StudyResult:
    """Run a study: baseline, grid, NLP refinement, Pareto fronts, report.

    Parameters
    ----------
    path_or_dict : str, Path or dict
        A study TOML file or its parsed content (paths then relative to the working folder).
    out_dir : str or Path, optional
        Results folder; default ``[study] out_dir`` (relative to the study file), else
        ``results/<name>``.
    quick : bool
        Apply the ``[quick]`` overrides (a fast run for tests and smoke checks).
    progress : bool
        Print what each stage is doing.

    Returns
    -------
    StudyResult
        With ``report_html`` and ``report_md``.
    """
    from truckride.report import write_report
    t_start = time.perf_counter()
    cfg, base_dir = load_study(path_or_dict, quick)
    meta = cfg.get("study", {})
    name = meta.get("name", "study")
    if out_dir is None:
        out_dir = Path(meta["out_dir"]) if "out_dir" in meta else Path("results") / name
        if not out_dir.is_absolute():
            out_dir = base_dir / out_dir
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    problem = DesignProblem.from_config({k: cfg[k] for k in PROBLEM_KEYS if k in cfg}, base_dir)
    g_opts, n_opts, p_opts = (_search(cfg, s) for s in ("grid", "nlp", "pareto"))

    stages: dict[str, dict] = {}
    study = {"name": name, "description": meta.get("description", ""), "quick": quick,
             "problem": _problem_summary(problem), "stages": stages, "fronts": {}}

    def save(**extra):
        study.update(extra)
        study["wall_time_s"] = time.perf_counter() - t_start
        write_json(out / "study.json", study)

    # Baseline.
    t0 = time.perf_counter()
    x0 = problem.baseline()
    baseline = {"x": dict(zip(problem.names, map(float, x0))), "metrics": _plain(problem.evaluate(x0)),
                "source": "baseline"}
    stages["baseline"] = {"status": "done", "wall_time_s": time.perf_counter() - t0}
    _say(progress, f"{name}: baseline objective {baseline['metrics']['objective']:.4g} m/s^2, "
         f"min margin {baseline['metrics']['min_margin']:.3g} ({baseline['metrics']['binding']})")
    candidates = [baseline]
    _write_catalogue(problem, out)
    save(baseline=baseline, chosen=None)

    # Grid.
    grid_result, table = None, None
    if g_opts["enabled"]:
        grid_result, table, stages["grid"] = _stage_grid(problem, g_opts, out, progress)
        _say(progress, f"grid: {stages['grid']['n_designs']} designs, {stages['grid']['n_feasible']} feasible, "
             f"best objective {stages['grid']['best_objective']:.4g} ({stages['grid']['wall_time_s']:.1f} s)")
        best = table.loc[int(grid_result.best.name)] if grid_result.best.name in table.index else None
        if best is not None:            # the best feasible design, or the least infeasible one
            candidates.append({"x": {n: float(best[n]) for n in problem.names},
                               "metrics": _plain(problem.evaluate(best[problem.names].to_numpy(float))),
                               "source": "grid"})
    else:
        stages["grid"] = {"status": "skipped", "reason": "disabled in the study file"}
    save()

    # NLP refinement.
    nlp_result = None
    if n_opts["enabled"] and problem.fast:
        nlp_result, stages["nlp"] = _stage_nlp(problem, table, n_opts, out, progress)
        candidates.append({"x": dict(nlp_result.x), "metrics": _plain(nlp_result.metrics), "source": "nlp"})
        if len(nlp_result.limit_sensitivity):
            nlp_result.limit_sensitivity.to_csv(out / "limit_sensitivity.csv", index=False)
    else:
        stages["nlp"] = {"status": "skipped", "reason": "disabled in the study file" if not n_opts["enabled"]
                         else "a variable is not an element stiffness or damping"}
    feasible = [c for c in candidates if c["metrics"]["feasible"]]
    if feasible:
        chosen = min(feasible, key=lambda c: c["metrics"]["objective"])
    else:                               # every search's least-infeasible design; the best of them
        chosen = max(candidates, key=lambda c: c["metrics"]["min_margin"])
        _say(progress, f"no feasible design: the least infeasible ({chosen['source']}) has min margin "
             f"{chosen['metrics']['min_margin']:.3g} ({chosen['metrics']['binding']})")
    save(chosen=chosen, feasible=bool(feasible))

    # Pareto fronts.
    fronts = {}
    if p_opts["enabled"] and feasible:
        t0 = time.perf_counter()
        fronts, info, comfort = _stage_pareto(problem, table, chosen, baseline, p_opts, out, progress)
        stages["pareto"] = {"status": "done", "comfort": comfort, "fronts": list(fronts),
                            "wall_time_s": time.perf_counter() - t0}
        save(fronts=info)
    else:
        stages["pareto"] = {"status": "skipped", "reason": "disabled in the study file" if not p_opts["enabled"]
                            else "no feasible design"}

    # Details of the two designs and the report.
    t0 = time.perf_counter()
    designs = {"baseline": baseline["x"], "chosen": chosen["x"]}
    _details(problem, designs, out)
    stages["details"] = {"status": "done", "wall_time_s": time.perf_counter() - t0}
    wall = time.perf_counter() - t_start
    save()
    write_provenance(out, config=cfg, wall_time_s=wall, study=name, quick=quick,
                     stages={k: v.get("wall_time_s") for k, v in stages.items()})
    t0 = time.perf_counter()
    html, md = write_report(out)
    stages["report"] = {"status": "done", "wall_time_s": time.perf_counter() - t0}
    wall = time.perf_counter() - t_start
    save()
    _say(progress, f"report: {html} ({wall:.1f} s in all)")
    return StudyResult(out_dir=out, report_html=html, report_md=md, baseline=baseline, chosen=chosen,
                       fronts=fronts, grid=grid_result, nlp=nlp_result, wall_time_s=wall, stages=stages)
