"""Study files: one TOML file runs baseline, grid, NLP, Pareto fronts and the report.

Every section and key is defined once in :mod:`truckride.study.schema`, which validates a file
and generates its reference page, ``docs/study-file.md``. ``[quick]`` holds overrides merged
over the other sections (tables key by key) in quick mode.

:func:`run_study` writes the results folder described in :mod:`truckride.report`. It holds an
exclusive lock on the folder (:class:`truckride.runlock.RunLock`), writes every file
atomically, records the hash of its configuration (:func:`config_hash`) in ``study.json`` and
the grid's chunk manifest, and updates ``study.json`` after every stage, so an interrupted run
leaves a readable partial report; a rerun of the same configuration resumes the grid from its
chunks, and a different configuration is refused unless ``restart`` is given.

``[verification]`` simulates the baseline and the chosen design in the time domain with the
vehicle's nonlinear elements, over every scenario road and a standard set of events: see
:mod:`truckride.study.verification`.

``[mission]``, ``[uncertainty]``, ``[search.robust]``, ``[sensitivity]`` describe a driver's day
(daily exposure; optionally the objective), uncertain parameters, the robust NLP over their
sample and global sensitivity: see :mod:`truckride.study.uq`.
"""
from __future__ import annotations

import copy
import hashlib
import json
import os
import shutil
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from truckride.study import schema
from truckride.search.candidate import Candidate, best_candidate
from truckride.problem.design import DesignProblem
from truckride.errors import ParameterError, unknown_name_error
from truckride.search.pareto import FRONT_QUANTITIES
from truckride.provenance import write_json, write_provenance
from truckride.runlock import LOCK_NAME, RunLock, to_csv_atomic

PROBLEM_KEYS = ("load_cases", "variables", "design", "scenarios", "objective", "constraints", "frequencies",
                "model")
STAGES = ("grid", "nlp", "pareto")
#: Defaults of the search stages, from the study-file schema (truckride.study.schema).
SEARCH_DEFAULTS: dict[str, dict[str, Any]] = {s: schema.defaults(f"search.{s}") for s in STAGES}
#: The robust search's defaults (truckride.search.robust; the section is declared by truckride.study.uq).
SEARCH_DEFAULTS["robust"] = {"enabled": True, "statistic": "mean", "k": 1.0, "fraction": 1.0, "max_iter": 200,
                             "n_starts": 2, "seed": 0}
FRONTS = tuple(FRONT_QUANTITIES)
#: Files and folders a study writes into its results folder (what ``restart`` removes).
RESULT_ENTRIES = ("study.json", "provenance.json", "report.html", "report.md", "bands.csv", "modes.csv",
                  "figures", "grid", "nlp", "pareto", "report_inputs.json", "constraints.csv",
                  "limit_sensitivity.csv", "changes.csv")


# --------------------------------------------------------------------------- configuration
def _merge(base: dict, over: dict) -> dict:
    """``over`` merged into a copy of ``base``, tables key by key, everything else replaced."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else copy.deepcopy(v)
    return out


def read_toml_file(path: str | Path, what: str) -> dict:
    """Parse a TOML file, with one clear ParameterError for every way it can be unreadable.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file is ("study file", "vehicle file"), for the message.
    """
    path = Path(path)
    if path.is_dir():
        raise ParameterError(what, str(path), "is a folder, not a file")
    if not path.is_file():
        raise ParameterError(what, str(path), "no such file")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ParameterError(what, str(path), f"cannot be read: {exc.strerror}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ParameterError(what, str(path), f"is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset "
                             f"{exc.start}); save it as UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(what, str(path), f"is not valid TOML: {exc}") from None


def load_study(path_or_dict, quick: bool = False) -> tuple[dict, Path]:
    """The study configuration (quick overrides applied) and the folder paths are relative to.

    The file is checked against :mod:`truckride.study.schema` (``docs/study-file.md``).

    Raises
    ------
    ParameterError
        For an unreadable or empty file, an unknown section or key (with the closest valid
        one), or a value of the wrong type or outside its allowed values.
    """
    if isinstance(path_or_dict, dict):
        raw, base_dir, label = copy.deepcopy(path_or_dict), Path.cwd(), "study"
    else:
        path = Path(path_or_dict)
        raw = read_toml_file(path, "study file")
        base_dir, label = path.resolve().parent, str(path)
    schema.validate(raw)
    if not {k: v for k, v in raw.items() if k != "quick"}:
        raise ParameterError("study file", label, "is empty: give at least [study] name and the sections "
                             "to change (`truckride study init` writes an annotated example)")
    quick_over = raw.pop("quick", {})
    cfg = _merge(raw, quick_over) if quick else raw
    return cfg, base_dir


def _search(cfg: dict, stage: str) -> dict:
    return {**SEARCH_DEFAULTS[stage], **(cfg.get("search", {}).get(stage) or {})}


def build_problem(cfg: dict, base_dir: Path) -> DesignProblem:
    """The design problem of a loaded study configuration (implausible vehicles warned about)."""
    from truckride.study.plausible import warn_vehicle
    problem = DesignProblem.from_config({k: cfg[k] for k in PROBLEM_KEYS if k in cfg}, base_dir)
    for name, vehicle in problem.load_cases.items():
        warn_vehicle(vehicle, f"load case {name!r}")
    return problem


def packaged_study(name: str) -> Path:
    """The study file ``name`` shipped with truckride (``studies/<name>.toml`` of the source tree)."""
    from importlib import resources
    root = resources.files("truckride") / "studies"
    names = sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))
    if name not in names:
        raise unknown_name_error("packaged study", name, names)
    return Path(str(root / f"{name}.toml"))


def config_hash(problem: DesignProblem, cfg: dict) -> str:
    """SHA-256 of everything that decides a study's results: the problem (vehicles included,
    as TOML text), every search stage's settings and the name."""
    payload = {"name": cfg.get("study", {}).get("name", "study"), "problem": problem.to_config(),
               "search": {s: _search(cfg, s) for s in STAGES}}
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()


def is_results_dir(path: Path) -> bool:
    """True when ``path`` holds what a study writes (study.json, a lock or grid chunks)."""
    return any((path / n).exists() for n in ("study.json", LOCK_NAME, "grid/chunks/manifest.json"))


def resolve_out_dir(cfg: dict, base_dir: Path, out_dir=None) -> Path:
    """The results folder of a study, checked to be a place a study may write into.

    ``out_dir`` (e.g. ``--out``) is taken relative to the working folder; ``[study] out_dir``
    relative to the study file's folder; the default is ``results/<name>`` there. The folder
    must be absent, empty, or an earlier study's results folder: a study never writes into a
    folder of other files (a source tree, a home folder). Study names are plain folder names
    (the schema refuses ``/`` and ``..``).

    Raises
    ------
    ParameterError
        When the folder is a file, lies under a file, holds other files, or cannot be written.
    """
    meta = cfg.get("study", {})
    if out_dir is None:
        out_dir = Path(meta["out_dir"]) if "out_dir" in meta else Path("results") / meta.get("name", "study")
        if not out_dir.is_absolute():
            out_dir = base_dir / out_dir
    out = Path(out_dir).expanduser().resolve()
    for parent in [out, *out.parents]:
        if parent.exists() and not parent.is_dir():
            where = "is a file" if parent == out else f"lies under {parent}, which is a file"
            raise ParameterError("out_dir", str(out), f"{where}; give a folder")
    if out.exists():
        if any(out.iterdir()) and not is_results_dir(out):
            raise ParameterError("out_dir", str(out), "holds files that are not a truckride results folder; "
                                 "choose an empty or new folder")
    else:
        try:
            out.mkdir(parents=True)
        except OSError as exc:
            raise ParameterError("out_dir", str(out), f"cannot be created: {exc.strerror}") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise ParameterError("out_dir", str(out), "is not writable")
    return out


def _prepare_out_dir(out: Path, digest: str, restart: bool) -> None:
    """Refuse a folder of another configuration, or (``restart``) clear it."""
    if restart:
        for name in RESULT_ENTRIES:
            p = out / name
            if p.is_dir():
                shutil.rmtree(p)
            elif p.exists():
                p.unlink()
        return
    old = None
    if (out / "study.json").exists():
        try:
            old = json.loads((out / "study.json").read_text()).get("config_sha256", "none")
        except (OSError, ValueError, AttributeError):
            old = "unreadable"
    elif (out / "grid" / "chunks" / "manifest.json").exists():
        try:
            old = json.loads((out / "grid" / "chunks" / "manifest.json").read_text()).get(
                "study_config_sha256", "none")
        except (OSError, ValueError, AttributeError):
            old = "unreadable"
    if old is not None and old != digest:
        raise ParameterError("out_dir", str(out), f"holds results of a different study configuration "
                             f"(config {old[:12]}, this run {digest[:12]}); rerun with --restart to "
                             "discard them, or choose another --out")


def _subproblem(problem: DesignProblem, names) -> DesignProblem:
    """The problem restricted to some variables (the others keep the vehicles' values)."""
    for n in names:
        if n not in problem.names:
            raise unknown_name_error("search.grid.variables", n, problem.names)
    variables = [v for v in problem.variables if v.name in names]
    return DesignProblem(variables, problem.scenarios, problem.objective, problem.constraints,
                         problem.load_cases, problem.frequencies, rate_laws=problem.rate_laws)


# --------------------------------------------------------------------------- result
@dataclass
class StudyResult:
    """What :func:`run_study` produced.

    Attributes
    ----------
    out_dir : Path
    report_html, report_md : Path
    baseline, chosen : Candidate
        The baseline and the chosen design (the best of every search: ``candidate.best_candidate``).
    fronts : dict of str to DataFrame
        The Pareto front points per quantity (``pareto/<quantity>.csv``).
    grid, nlp : GridResult or NLPResult or None
    wall_time_s : float
    stages : dict
    """

    out_dir: Path
    report_html: Path
    report_md: Path
    baseline: Candidate
    chosen: Candidate
    fronts: dict = field(default_factory=dict)
    grid: Any = None
    nlp: Any = None
    wall_time_s: float = float("nan")
    stages: dict = field(default_factory=dict)

    @property
    def feasible(self) -> bool:
        """Whether the chosen design meets every limit (else it is the least-infeasible one)."""
        return bool(self.chosen and self.chosen.feasible)


def _say(progress: bool, text: str) -> None:
    if progress:
        print(text, flush=True)


# --------------------------------------------------------------------------- stages
def _stage_grid(problem, opts, out: Path, progress: bool, verbose: bool, tag: str, restart: bool):
    from truckride.search.grid import ChunkMismatchError, run_grid
    names = opts["variables"] or problem.names
    gp = _subproblem(problem, names)
    kwargs = dict(method=opts["method"], levels=opts["levels"], n_jobs=opts["n_jobs"], progress=progress,
                  tag=tag)
    try:
        g = run_grid(gp, out / "grid", restart=restart, **kwargs)
    except ChunkMismatchError as exc:
        # Chunks of another configuration are never mixed in: the user decides.
        raise ParameterError("out_dir", str(out), f"{exc}; rerun with --restart to discard them") from None
    table = g.table.copy()
    # Grid-fixed variables at their baseline values, so every row is a full design.
    for j, n in enumerate(problem.names):
        if n not in table.columns:
            table[n] = problem.baseline()[j]
    info = {"status": "done", "method": opts["method"], "variables": list(names),
            "levels": g.levels, "n_designs": int(len(table)), "n_feasible": int(table["feasible"].sum()),
            "best_objective": g.best.objective, "best_feasible": g.best.feasible,
            "wall_time_s": g.wall_time_s}
    return g, table, info


def _nlp_starts(problem, table: pd.DataFrame | None, opts) -> tuple[np.ndarray, list[str]]:
    """Start designs and their labels: the best feasible grid designs, the baseline, then Latin
    hypercube points up to ``n_starts``."""
    from truckride.search.nlp import latin_hypercube_starts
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


def _stage_nlp(problem, table, opts, out: Path, verbose: bool):
    from truckride.search.nlp import optimise
    X0, labels = _nlp_starts(problem, table, opts)
    _say(verbose, f"NLP: {len(X0)} start(s), max_iter {opts['max_iter']}, n_jobs {opts['n_jobs']}")
    r = optimise(problem, n_starts=len(X0), starts=X0, seed=opts["seed"], n_jobs=opts["n_jobs"],
                 max_iter=opts["max_iter"])
    r.history.insert(2, "start_label", labels)
    r.save(out / "nlp")
    _say(verbose, f"  {r.message}")
    info = {"status": "done", "n_starts": int(len(X0)), "objective": r.best.objective, "solver_status": r.status,
            "iterations": r.iterations, "success": r.success, "message": r.message,
            "wall_time_s": r.wall_time_s}
    return r, info


def _stage_pareto(problem, table, chosen: Candidate, baseline: Candidate, opts, out: Path, progress: bool,
                  verbose: bool):
    """Each front: the grid's non-dominated designs, the design of least ``other`` (the front's
    far end), epsilon-constraint points between it and the comfort optimum, and the optimum."""
    from truckride.search.nondominated import non_dominated
    from truckride.search.pareto import baseline_position, grid_front, knee
    comfort = opts["comfort"] or ("aw.seat" if set(problem.objective.locations) == {"seat"} else "objective")
    fronts, info = {}, {}
    (out / "pareto" / "sweeps").mkdir(parents=True, exist_ok=True)
    for other in opts["fronts"] or []:
        t0 = time.perf_counter()
        parts = [grid_front(table, other, comfort).assign(source="grid")] if table is not None else []
        sweep = None
        if chosen.source == "nlp":
            searched, sweep = _searched_points(problem, other, chosen, table, opts, out, progress, verbose)
            parts += searched
        if not parts:
            continue
        # concat of wide metric tables leaves a fragmented frame: copy once before adding a column
        front = pd.concat(parts, ignore_index=True).copy()
        front["on_front"] = False
        nd = non_dominated(front, {comfort: "min", other: "min"}, keep="first")
        front.loc[nd.index, "on_front"] = True
        to_csv_atomic(front, out / "pareto" / f"{other}.csv", index=False)
        fronts[other] = front
        entry = {"n_points": int(len(front)), "n_on_front": int(len(nd)),
                 "sweep_method": None if sweep is None else sweep.method,
                 "n_sweep_failed": 0 if sweep is None else sum(not c.feasible for c in sweep.candidates)}
        if len(nd):
            k = knee(nd, other, comfort)
            entry["knee"] = {comfort: float(k[comfort]), other: float(k[other]), "source": k.get("source"),
                             **{n: float(k[n]) for n in problem.names}}
            entry["baseline_position"] = baseline_position(nd, baseline.metrics, comfort, other).to_dict()
        entry["wall_time_s"] = time.perf_counter() - t0
        info[other] = entry
    return fronts, info, comfort


def _searched_points(problem, other: str, chosen: Candidate, table, opts, out: Path, progress: bool,
                     verbose: bool) -> tuple[list[pd.DataFrame], Any]:
    """A front's points from the searches: the comfort optimum, the far end (least ``other``,
    SLSQP) and the epsilon-constraint sweep between them; the sweep's result (or None)."""
    from truckride.search.pareto import epsilon_sweep, minimise_quantity
    cm = chosen.metrics
    hi = float(cm[other])
    parts = [pd.DataFrame([{**chosen.x, **cm, "bound": np.nan, "source": chosen.source, "method": "optimum"}])]
    starts = [chosen.array(problem.names), problem.baseline()]
    feasible_grid = table[table["feasible"].astype(bool)] if table is not None else None
    if feasible_grid is not None and len(feasible_grid):
        starts.insert(0, feasible_grid.loc[feasible_grid[other].idxmin(), problem.names].to_numpy(float))
    ext = minimise_quantity(problem, other, np.array(starts), max_iter=min(opts["max_iter"], 100))
    end = ext.best
    lo = float(end.metrics[other])
    _say(verbose, f"Pareto {other}: least {lo:.4g} ({ext.status}, seat a_w {end.metrics['aw.seat']:.4g}), "
         f"at the comfort optimum {hi:.4g}")
    candidates = table
    if end.feasible:
        row = {**end.x, **end.metrics, "status": ext.status, "iterations": ext.iterations,
               "bound": np.nan, "source": end.source, "method": "least " + other}
        parts.append(pd.DataFrame([row]))
        # The far end meets every bound: a start no bound can make infeasible.
        candidates = pd.concat([c for c in (table, pd.DataFrame([row])) if c is not None], ignore_index=True)
    sweep = None
    if opts["sweep_points"] > 0 and end.feasible and hi > lo * (1 + 1e-6):
        bounds = np.linspace(lo, hi, int(opts["sweep_points"]) + 2)[1:-1]
        sweep = epsilon_sweep(problem, other, bounds, starts=candidates, n_starts=opts["n_starts"],
                              method=opts["method"], warm_start=chosen.x, progress=progress,
                              max_iter=opts["max_iter"],
                              **({"n_jobs": opts["n_jobs"]} if opts["method"] != "slsqp" else {}))
        sweep.save(out / "pareto" / "sweeps")
        table_s = sweep.to_pandas()
        parts.append(table_s[table_s["feasible"] & table_s["bound_met"]])
    return parts, sweep


def _details(problem, designs: dict, out: Path) -> None:
    """Band RMS and mode tables of the baseline and chosen designs (``bands.csv``, ``modes.csv``)."""
    from truckride.physics.model import RideModel
    from truckride.physics.response import ride
    bands, modes = [], []
    for name, x in designs.items():
        for lc in problem.load_cases:
            m = RideModel(problem.vehicle(x, lc))
            md = m.modes()[["frequency_hz", "damping_ratio", "dominant_dof", "energy_share"]].reset_index()
            modes.append(md.assign(design=name, load_case=lc))
        for sc in problem.scenarios:
            r = ride(problem.vehicle(x, sc.load_case), sc.road, sc.speed_kmh, problem.frequencies)
            for wt in (None, problem.objective.weighting):
                b = r.band_rms(weighting=wt)
                long = b.reset_index().melt(id_vars="centre_hz", var_name="location", value_name="rms")
                bands.append(long.assign(design=name, scenario=sc.label, weighting=wt or "none"))
    cols = ["design", "scenario", "weighting", "centre_hz", "location", "rms"]
    to_csv_atomic(pd.concat(bands, ignore_index=True)[cols], out / "bands.csv", index=False)
    mcols = ["design", "load_case", "mode", "frequency_hz", "damping_ratio", "dominant_dof", "energy_share"]
    to_csv_atomic(pd.concat(modes, ignore_index=True)[mcols], out / "modes.csv", index=False)


def _write_catalogue(problem: DesignProblem, out: Path) -> None:
    """Every constraint the study evaluates, with its limit, setting and meaning (``constraints.csv``)."""
    rows = [{"name": m.name, "label": m.label, "kind": m.kind, "load_case": m.load_case,
             "scenario": m.scenario.label if m.scenario is not None else "", "limit": m.limit, "unit": m.unit,
             "sense": "upper" if m.sense > 0 else "lower", "setting": m.setting, "meaning": m.meaning}
            for m in problem.catalogue()]
    to_csv_atomic(pd.DataFrame(rows), out / "constraints.csv", index=False)


def _problem_summary(problem: DesignProblem) -> dict:
    cfg = problem.to_config()
    units = problem.base_vehicle.units()
    cfg["variables"] = [{**v, "unit": units[v["name"]]} for v in cfg["variables"]]
    cfg["scenarios"] = [{"label": s.label, **c} for s, c in zip(problem.scenarios, cfg["scenarios"])]
    cfg["load_cases"] = list(problem.load_cases)
    return cfg


# --------------------------------------------------------------------------- runner
def run_study(path_or_dict, out_dir=None, quick: bool = False, progress: bool = True,
              restart: bool = False, verbose: bool | None = None) -> StudyResult:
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
        Show progress bars.
    restart : bool
        Discard the results of an earlier run in ``out_dir`` first. Without it a rerun of the
        same configuration resumes (the grid from its chunks), and a folder holding another
        configuration's results is refused.
    verbose : bool, optional
        Print a line as each stage ends (default: as ``progress``).

    Returns
    -------
    StudyResult
        With ``report_html`` and ``report_md``.

    Raises
    ------
    ParameterError
        For a bad study file or results folder.
    truckride.runlock.LockedError
        When another run holds ``out_dir``.

    Notes
    -----
    The run holds an exclusive lock on ``out_dir`` (:class:`truckride.runlock.RunLock`), writes
    every file atomically and records ``config_sha256`` (:func:`config_hash`) in ``study.json``
    and in the grid's chunk manifest.
    """
    t_start = time.perf_counter()
    cfg, base_dir = load_study(path_or_dict, quick)
    problem = build_problem(cfg, base_dir)
    out = resolve_out_dir(cfg, base_dir, out_dir)
    with RunLock(out) as lock:
        if lock.took_over and (progress if verbose is None else verbose):
            print(f"took over the lock of an earlier run that ended without releasing it "
                  f"(pid {lock.took_over.get('pid')}, started {lock.took_over.get('started_utc')})", flush=True)
        return _run(cfg, problem, out, quick, progress, progress if verbose is None else verbose, restart,
                    t_start)


@dataclass
class _Run:
    """One study run: its settings, its stages so far, and ``study.json`` rewritten as it goes."""

    cfg: dict
    problem: DesignProblem
    out: Path
    quick: bool
    progress: bool
    verbose: bool
    restart: bool
    t_start: float
    digest: str = ""
    stages: dict = field(default_factory=dict)
    study: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.cfg.get("study", {}).get("name", "study")

    def save(self, **extra) -> None:
        """Rewrite ``study.json`` with what is known so far (a killed run leaves its last state)."""
        self.study.update(extra)
        self.study["wall_time_s"] = time.perf_counter() - self.t_start
        write_json(self.out / "study.json", self.study)


def _run(cfg, problem, out: Path, quick: bool, progress: bool, verbose: bool, restart: bool,
         t_start: float) -> StudyResult:
    """The stages in order: baseline, grid, NLP, the choice, Pareto fronts, the robust, exposure
    and sensitivity stages, details, verification, provenance and the report."""
    from truckride.study import uq
    run = _Run(cfg, problem, out, quick, progress, verbose, restart, t_start, digest=config_hash(problem, cfg))
    _prepare_out_dir(out, run.digest, restart)
    uq.check_sections(cfg, _search(cfg, "robust"))
    if "mission" in cfg:      # the legs may become the scenarios and the objective a_w,eq or A(8)
        run.problem = problem = uq.mission_of(cfg).apply(problem)
    meta = cfg.get("study", {})
    run.study.update(name=run.name, description=meta.get("description", ""), quick=quick,
                     config_sha256=run.digest, problem=_problem_summary(problem), stages=run.stages, fronts={})

    baseline = _stage_baseline(run)
    grid_result, table, nlp_result, candidates = _stage_searches(run, baseline)
    chosen = best_candidate(candidates)
    if not chosen.feasible:             # every search's least-infeasible design; the best of them
        _say(verbose, f"no feasible design: the least infeasible ({chosen.source}) has min margin "
             f"{chosen.min_margin:.3g} ({chosen.metrics['binding']})")
    run.save(chosen=chosen.to_dict(), feasible=chosen.feasible)
    chosen, baseline = _stage_acceptance(run, table, chosen, baseline)
    problem = run.problem
    fronts = _stage_fronts(run, table, chosen, baseline)
    # Robust search, daily exposure and sensitivity (when the study file asks for them).
    uq.run_stages(cfg, problem, _search(cfg, "robust"), baseline, chosen, out, run.stages, progress)
    run.save()
    html, md = _finish(run, {"baseline": baseline.x, "chosen": chosen.x})
    return StudyResult(out_dir=out, report_html=html, report_md=md, baseline=baseline, chosen=chosen,
                       fronts=fronts, grid=grid_result, nlp=nlp_result,
                       wall_time_s=time.perf_counter() - t_start, stages=run.stages)


def _baseline_candidate(problem: DesignProblem) -> Candidate:
    """The problem's baseline design, evaluated on the problem's limits."""
    x0 = problem.baseline()
    return Candidate(dict(zip(problem.names, x0)), problem.evaluate(x0), "baseline")


def _stage_baseline(run: _Run) -> Candidate:
    """The baseline's evaluation and the constraint catalogue."""
    t0 = time.perf_counter()
    baseline = _baseline_candidate(run.problem)
    run.stages["baseline"] = {"status": "done", "wall_time_s": time.perf_counter() - t0}
    _say(run.verbose, f"{run.name}: baseline objective {baseline.objective:.4g} m/s^2, "
         f"min margin {baseline.min_margin:.3g} ({baseline.metrics['binding']})")
    _write_catalogue(run.problem, run.out)
    run.save(baseline=baseline.to_dict(), chosen=None)
    return baseline


def _stage_searches(run: _Run, baseline: Candidate):
    """The grid, then the NLP from its best designs; returns both results (None where a stage
    is off), the grid table and every search's best candidate, the baseline first."""
    problem, candidates = run.problem, [baseline]
    g_opts, n_opts = _search(run.cfg, "grid"), _search(run.cfg, "nlp")
    grid_result, table = None, None
    if g_opts["enabled"]:
        grid_result, table, run.stages["grid"] = _stage_grid(problem, g_opts, run.out, run.progress, run.verbose,
                                                             run.digest, run.restart)
        g = run.stages["grid"]
        _say(run.verbose, f"grid: {g['n_designs']} designs, {g['n_feasible']} feasible, "
             f"best objective {g['best_objective']:.4g} ({g['wall_time_s']:.1f} s)")
        # The best feasible design, or the least infeasible one; the variables the grid does
        # not vary keep their baseline values.
        candidates.append(Candidate.from_row(grid_result.best_row, grid_result.problem.names, "grid",
                                             base=baseline.x))
    else:
        run.stages["grid"] = {"status": "skipped", "reason": "disabled in the study file"}
    run.save()
    nlp_result = None
    if n_opts["enabled"] and problem.element_rates_only:
        nlp_result, run.stages["nlp"] = _stage_nlp(problem, table, n_opts, run.out, run.verbose)
        candidates.append(nlp_result.best)
        if len(nlp_result.limit_sensitivity):
            to_csv_atomic(nlp_result.limit_sensitivity, run.out / "limit_sensitivity.csv", index=False)
    else:
        run.stages["nlp"] = {"status": "skipped", "reason": "disabled in the study file" if not n_opts["enabled"]
                             else "a variable is not an element stiffness or damping"}
    return grid_result, table, nlp_result, candidates


def _stage_acceptance(run: _Run, table, chosen: Candidate, baseline: Candidate) -> tuple[Candidate, Candidate]:
    """Raise the travel factors of the elements the nonlinear model strikes more often than the
    baseline and solve again (:mod:`truckride.study.acceptance`); the problem, the chosen design
    and the baseline (evaluated on the final problem) afterwards."""
    from truckride.study import acceptance, verification
    n_opts = _search(run.cfg, "nlp")
    v_opts = verification.options(run.cfg.get("verification"), run.quick)
    a_opts = acceptance.options(run.cfg.get("acceptance"))
    reason = ("disabled in the study file" if not a_opts["enabled"] or a_opts["rounds"] == 0 else
              "the verification is off" if not v_opts["enabled"] else
              "it solves again with the NLP, which does not run" if run.stages.get("nlp", {}).get("status") != "done"
              else None)
    if reason is not None:
        run.stages["acceptance"] = {"status": "skipped", "reason": reason}
        return chosen, baseline

    def solve(problem, start: Candidate) -> Candidate:
        X0, labels = _nlp_starts(problem, table, n_opts)
        X0 = np.vstack([problem.as_array(start.x)[None], X0])[:max(n_opts["n_starts"], 1)]
        r = optimise(problem, n_starts=len(X0), starts=X0, seed=n_opts["seed"], n_jobs=n_opts["n_jobs"],
                     max_iter=n_opts["max_iter"])
        r.history.insert(2, "start_label", (["previous chosen"] + labels)[:len(X0)])
        r.save(run.out / "nlp")                 # the NLP folder holds the final problem's solve
        if len(r.limit_sensitivity):
            to_csv_atomic(r.limit_sensitivity, run.out / "limit_sensitivity.csv", index=False)
        run.stages["nlp"].update(objective=r.best.objective, solver_status=r.status, iterations=r.iterations,
                                 success=r.success, message=r.message, after_acceptance_round=True)
        return best_candidate([_baseline_candidate(problem), r.best])

    from truckride.search.nlp import optimise
    problem, new, info = acceptance.run_stage(run.problem, baseline, chosen, solve, run.cfg.get("acceptance"),
                                              v_opts, run.out / "acceptance",
                                              say=lambda text: _say(run.verbose, text))
    run.stages["acceptance"] = info
    if problem is not run.problem:
        run.problem = problem
        baseline = _baseline_candidate(problem)
        _write_catalogue(problem, run.out)
        run.study.update(problem=_problem_summary(problem))
    run.save(chosen=new.to_dict(), feasible=new.feasible, baseline=baseline.to_dict())
    return new, baseline


def _stage_fronts(run: _Run, table, chosen: Candidate, baseline: Candidate) -> dict:
    """The Pareto fronts, when the study asks for them and a feasible design exists."""
    p_opts = _search(run.cfg, "pareto")
    if not (p_opts["enabled"] and chosen.feasible):
        run.stages["pareto"] = {"status": "skipped", "reason": "disabled in the study file"
                                if not p_opts["enabled"] else "no feasible design"}
        return {}
    t0 = time.perf_counter()
    fronts, info, comfort = _stage_pareto(run.problem, table, chosen, baseline, p_opts, run.out, run.progress,
                                          run.verbose)
    run.stages["pareto"] = {"status": "done", "comfort": comfort, "fronts": list(fronts),
                            "wall_time_s": time.perf_counter() - t0}
    run.save(fronts=info)
    return fronts


def _finish(run: _Run, designs: dict) -> tuple[Path, Path]:
    """Details of the two designs, the time-domain verification, provenance and the report."""
    from truckride.study import changes
    from truckride.study.resultsdir import write_report_checked
    from truckride.study.verification import run_stage
    t0 = time.perf_counter()
    _details(run.problem, designs, run.out)
    changes.write(run.problem, designs, run.out)
    run.stages["details"] = {"status": "done", "wall_time_s": time.perf_counter() - t0}
    run.save()
    # Verification in the time domain with the nonlinear elements (truckride.study.verification).
    run.stages["verification"] = run_stage(run.problem, designs, run.cfg.get("verification"),
                                           run.out / "verification", quick=run.quick, progress=run.progress)
    run.save()
    write_provenance(run.out, config=run.cfg, wall_time_s=time.perf_counter() - run.t_start, study=run.name,
                     quick=run.quick, stages={k: v.get("wall_time_s") for k, v in run.stages.items()})
    t0 = time.perf_counter()
    html, md = write_report_checked(run.out, lock=False)
    run.stages["report"] = {"status": "done", "wall_time_s": time.perf_counter() - t0}
    run.save()
    _say(run.verbose, f"report: {html} ({time.perf_counter() - run.t_start:.1f} s in all)")
    return html, md


# --------------------------------------------------------------------------- planning
#: IPOPT iterations a start typically takes on these problems: the committed default and EU
#: studies' starts and sweep points converged in 15-30 (results/*/nlp/history.csv,
#: pareto/sweeps/*.csv). Estimates assume min(max_iter, this).
TYPICAL_IPOPT_ITERATIONS = 30
#: Acceptance rounds an estimate counts: the committed studies needed 1 or 2
#: (results/*/acceptance/rounds.csv); a study may take up to ``[acceptance] rounds``.
TYPICAL_ACCEPTANCE_ROUNDS = 2
#: Seconds the report takes (figures, HTML, Markdown): 12-14 s in the committed studies
#: (study.json, stages.report.wall_time_s).
REPORT_S = 15.0
#: Starts of the far-end solve of each front (the chosen design, the baseline, the grid's best).
FAR_END_STARTS = 3
#: SLSQP iterations of a front's far end, over its starts, an estimate counts: the committed
#: studies' eight far ends took 9-183, median 115 (results/*/pareto/*.csv, the slsqp rows).
TYPICAL_FAR_END_ITERATIONS = 120
#: The far end's SLSQP (truckride.search.slsqp) evaluates per iteration one batch of n + 1
#: designs (its forward-difference Jacobian) and, in its line search, about this many single
#: designs.
FAR_END_LINE_SEARCH = 1
#: ``truckride study run`` asks for ``--yes`` above this estimated run time, s: a quarter of an
#: hour is longer than any committed study takes (2-6 min, study.json wall_time_s), so a run
#: that long is one the user should have planned (``truckride study check`` says how long).
CONFIRM_ABOVE_S = 900.0
#: ... or above this much written to disk (grid chunks and table), bytes: the committed studies
#: write under 10 MB; the default 12-variable grid at 3 levels (531441 designs) writes over
#: 2 GB, which is a full disk on many laptops and CI machines, and is not a thing to do unasked.
CONFIRM_ABOVE_BYTES = 1e9
#: Batch sizes ``measure_rates`` times to separate a batch's fixed cost from its per-design
#: cost: the grid evaluates chunks of thousands of designs, where the fixed cost (about 20 ms
#: here: building the batch, the frame) is spread thin, so timing a small batch alone would
#: overstate a grid's time about tenfold.
RATE_BATCHES = (8, 256)
#: ``max_iter`` of the two IPOPT solves (from the baseline) that ``measure_rates`` times, to
#: separate a solve's set-up from its iterations in the same way.
SOLVE_ITERATIONS = (2, 12)


def _workers(n_jobs: int) -> int:
    cpus = os.cpu_count() or 1
    return max(1, min(cpus, n_jobs if n_jobs > 0 else cpus + 1 + n_jobs))


def plan(cfg: dict, problem: DesignProblem, quick: bool = False) -> dict:
    """What a study will compute: designs per stage, the number of IPOPT solves and the
    seconds of vehicle motion the time-domain stages simulate.

    Returns
    -------
    dict
        ``scenarios``, ``grid_designs`` (0 when disabled), ``nlp_starts``, ``pareto_solves``
        (IPOPT solves of the sweep points, all fronts), ``far_end_iterations`` (SLSQP
        iterations of the fronts' far ends), ``variables``, ``sim_s`` (simulated design-seconds:
        ``verification``, ``acceptance_once`` for the baseline, ``acceptance_round`` per
        round), ``acceptance_rounds`` (``TYPICAL_ACCEPTANCE_ROUNDS`` at most), ``uq_stages``
        (robust, exposure and sensitivity stages the estimate leaves out) and the stage options.
    """
    from truckride.search.grid import grid_designs, level_counts
    g, n, p = (_search(cfg, s) for s in STAGES)
    grid_n = 0
    if g["enabled"]:
        gp = _subproblem(problem, g["variables"] or problem.names)
        counts = level_counts(gp, g["levels"])
        grid_n = int(np.prod(list(counts.values()))) if g["method"] == "full" else len(grid_designs(gp, "oat", g["levels"]))
    nlp_on = bool(n["enabled"] and problem.element_rates_only)
    fronts = list(p["fronts"] or []) if p["enabled"] else []
    per_front = int(p["sweep_points"]) * int(p["n_starts"])
    # The far end: SLSQP from FAR_END_STARTS starts, at most min(max_iter, 100) iterations each
    # (truckride.search.pareto.minimise_quantity, as _stage_fronts calls it).
    far_end = min(TYPICAL_FAR_END_ITERATIONS, FAR_END_STARTS * min(int(p["max_iter"]), 100))
    return {"scenarios": len(problem.scenarios), "grid_designs": grid_n, "nlp_starts": int(n["n_starts"]) if nlp_on else 0,
            "pareto_fronts": len(fronts) if nlp_on else 0, "pareto_solves": per_front * len(fronts) if nlp_on else 0,
            "far_end_iterations": far_end * len(fronts) if nlp_on else 0, "variables": len(problem.names),
            **_time_domain_plan(cfg, problem, quick, nlp_on),
            "uq_stages": _uq_stages(cfg),
            "grid": g, "nlp": n, "pareto": p}


def _uq_stages(cfg: dict) -> list[str]:
    """The robust, exposure and sensitivity stages a study runs (truckride.study.uq)."""
    robust = (cfg.get("search") or {}).get("robust")
    sens = cfg.get("sensitivity")
    return ([name for name, on in (("robust", robust is not None and robust.get("enabled", True)),
                                   ("exposure", "mission" in cfg),
                                   ("sensitivity", sens is not None and sens.get("enabled", True))) if on])


def _time_domain_plan(cfg: dict, problem: DesignProblem, quick: bool, nlp_on: bool) -> dict:
    """Simulated design-seconds of the verification and the acceptance (:func:`plan`)."""
    from truckride.study import acceptance, verification
    v = verification.options(cfg.get("verification"), quick)
    a = acceptance.options(cfg.get("acceptance"))
    if not v["enabled"]:
        return {"sim_s": {"verification": 0.0, "acceptance_once": 0.0, "acceptance_round": 0.0},
                "acceptance_rounds": 0}
    roads = sum(v["length_m"] / (sc.speed_kmh / 3.6) for sc in problem.scenarios)
    load_cases = len({sc.load_case for sc in problem.scenarios})
    events = load_cases * sum(verification.event_record_m(e["event"], e["speed_kmh"], problem.base_vehicle,
                                                          v["settle_s"]) / (e["speed_kmh"] / 3.6)
                              for e in v["events"])
    on = a["enabled"] and nlp_on
    # Each round simulates the chosen design, and for the VDV limits the forward differences
    # of every variable over the events (truckride.study.acceptance.vdv_limits).
    per_round = roads + events + (len(problem.names) + 1) * events * a["events"]
    return {"sim_s": {"verification": 2 * (roads + events), "acceptance_once": (roads + events) if on else 0.0,
                      "acceptance_round": per_round if on else 0.0},
            "acceptance_rounds": min(a["rounds"], TYPICAL_ACCEPTANCE_ROUNDS) if on else 0}


def measure_rates(problem: DesignProblem, nlp: bool = True) -> dict:
    """Seconds per batch and per design (all scenarios), bytes per design, and seconds per IPOPT
    iteration, measured here.

    A batch of n designs is modelled as ``s_per_batch + n * s_per_design``, fitted to one timed
    batch of each size in ``RATE_BATCHES`` after a warm-up. An IPOPT solve is modelled
    likewise as ``s_per_solve + iterations * s_per_iteration``, fitted
    to two solves from the baseline (``SOLVE_ITERATIONS``), each after a warm-up solve (a
    solver is built once per ``max_iter``).
    """
    from truckride.search.tablefile import csv_text, frame_bytes
    x0 = problem.baseline()
    problem.evaluate_batch(x0[None, :])
    times = {}
    # Designs spread over the bounds, as a grid's are: with damper laws and friction each design
    # solves a fixed point from the baseline's (truckride.physics.equivalent), more iterations
    # the farther it lies; designs near the baseline cost about 0.6 of a grid's (measured on
    # the default study: 4.2 against 6.8 ms).
    rng = np.random.default_rng(0)
    for n in RATE_BATCHES:
        U = rng.random((n, len(x0)))   # uniform in each variable's own scale (log or linear)
        X = np.column_stack([v.from_unit(U[:, j]) for j, v in enumerate(problem.variables)])
        t0 = time.perf_counter()
        table = problem.evaluate_batch(X)
        times[n] = time.perf_counter() - t0
    (n1, t1), (n2, t2) = sorted(times.items())
    per_design = max((t2 - t1) / (n2 - n1), 1e-9)
    out = {"s_per_design": per_design, "s_per_batch": max(t1 - n1 * per_design, 0.0),
           "npz_bytes_per_design": len(frame_bytes(table)) / len(table),
           "csv_bytes_per_design": len(csv_text(table)) / len(table),
           "s_per_iteration": None, "s_per_solve": 0.0, "s_per_sim_s": _sim_rate(problem)}
    if nlp and problem.element_rates_only:
        from truckride.search.nlp import optimise
        for max_iter in SOLVE_ITERATIONS:
            optimise(problem, n_starts=1, max_iter=max_iter)  # builds and caches each solver
        solves = []
        for max_iter in SOLVE_ITERATIONS:
            t0 = time.perf_counter()
            r = optimise(problem, n_starts=1, max_iter=max_iter)
            solves.append((max(int(r.iterations), 1), time.perf_counter() - t0))
        (i1, t1), (i2, t2) = solves
        # A solve that converged before the larger max_iter still gives two points, unless the
        # counts coincide; then the whole first solve is taken as iterations (an upper bound).
        per_it = (t2 - t1) / (i2 - i1) if i2 > i1 else t1 / i1
        out["s_per_iteration"] = max(per_it, 1e-5)
        out["s_per_solve"] = max(t1 - i1 * out["s_per_iteration"], 0.0)
    return out


def _sim_rate(problem: DesignProblem) -> float:
    """Seconds per simulated second per design of the nonlinear time-domain model, timed on two
    copies of the baseline over the verification's first default event (the speed hump, about
    6 s of motion) after a warm-up run."""
    from truckride.physics.nonlinear import simulate_nonlinear
    from truckride.physics.profiles import EventRoad
    from truckride.study import verification
    lc = problem.scenarios[0].load_case if problem.scenarios else problem.first_load_case
    vehicles = [problem.vehicle(problem.baseline(), lc)] * 2
    spec = verification.options({"events": [verification.DEFAULT_EVENTS[0]]})["events"][0]
    length = verification.event_record_m(spec["event"], spec["speed_kmh"], vehicles[0],
                                         verification.DEFAULTS["settle_s"])
    for _ in range(2):                     # the first run builds the simulator
        t0 = time.perf_counter()
        simulate_nonlinear(vehicles, EventRoad([spec["event"]], length), spec["speed_kmh"])
        elapsed = time.perf_counter() - t0
    return elapsed / (len(vehicles) * length / (spec["speed_kmh"] / 3.6))


def estimate(p: dict, rates: dict) -> dict:
    """Estimated seconds per stage and in all, and bytes written, from :func:`plan` and
    :func:`measure_rates`.

    The grid costs its chunks' fixed costs plus its designs' (``run_grid``'s default chunk
    size), shared by its workers. It writes every design twice: once in a chunk (``.npz``, with
    the CSV rows too when the table is saved as CSV) and once in the table. The verification
    and the acceptance cost their simulated design-seconds at the measured rate, each
    acceptance round an NLP solve as well; the report :data:`REPORT_S`. A front's far end costs
    :data:`TYPICAL_FAR_END_ITERATIONS` SLSQP iterations of one (n + 1)-design batch and
    :data:`FAR_END_LINE_SEARCH` single designs each. The robust, exposure
    and sensitivity stages are not estimated (``plan()["uq_stages"]`` names them).
    """
    from truckride.search.grid import chunk_starts, default_chunk_size, saved_table_format
    g, n, par = p["grid"], p["nlp"], p["pareto"]
    n_grid = p["grid_designs"]
    n_chunks = len(chunk_starts(n_grid, default_chunk_size(n_grid, p["scenarios"]))) - 1 if n_grid else 0
    grid_s = (n_chunks * rates["s_per_batch"] + n_grid * rates["s_per_design"]) / _workers(g["n_jobs"])
    it, solve = rates["s_per_iteration"] or 0.0, rates["s_per_solve"]
    nlp_s = p["nlp_starts"] * (solve + min(n["max_iter"], TYPICAL_IPOPT_ITERATIONS) * it) / _workers(
        min(n["n_jobs"], max(p["nlp_starts"], 1)))
    # Far ends run in this process, one SLSQP iteration a Jacobian batch and a line search.
    far_iteration = (rates["s_per_batch"] + (p["variables"] + 1) * rates["s_per_design"]
                     + FAR_END_LINE_SEARCH * (rates["s_per_batch"] + rates["s_per_design"]))
    par_s = p["pareto_solves"] * (solve + min(par["max_iter"], TYPICAL_IPOPT_ITERATIONS) * it) / _workers(
        par["n_jobs"]) + p["far_end_iterations"] * far_iteration
    npz, csv = rates["npz_bytes_per_design"], rates["csv_bytes_per_design"]
    as_csv = n_grid > 0 and saved_table_format("auto", n_grid) == "csv"
    per_design = npz + 2 * csv if as_csv else 2 * npz
    sim, sim_rate, rounds = p["sim_s"], rates["s_per_sim_s"], p["acceptance_rounds"]
    verification_s = sim["verification"] * sim_rate
    # Each round solves the NLP again from as many starts as the NLP stage.
    acceptance_s = (sim["acceptance_once"] + rounds * sim["acceptance_round"]) * sim_rate + rounds * nlp_s
    total = grid_s + nlp_s + par_s + acceptance_s + verification_s + REPORT_S
    return {"grid_s": grid_s, "nlp_s": nlp_s, "pareto_s": par_s, "acceptance_s": acceptance_s,
            "verification_s": verification_s, "report_s": REPORT_S, "total_s": total,
            "grid_bytes": n_grid * per_design}
