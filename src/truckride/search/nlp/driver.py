"""The multi-start driver: IPOPT from several starts, on threads or processes, and its result.

Each start solves the NLP of :class:`truckride.search.nlp.problem.RideNLP` on the unit cube; the end
points are re-evaluated by the NumPy evaluator (``DesignProblem.evaluate_batch``), the best is
picked by ``candidate.best_index`` and the shadow prices of its active limits come from IPOPT's
multipliers (:func:`limit_sensitivity`).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pandas as pd

from truckride.search.candidate import Candidate, best_index
from truckride.problem.design import DesignProblem
from truckride.errors import ParameterError, unknown_name_error
from truckride.problem.margins import check_upper_bounds, is_binding, is_feasible
from truckride.search.nlp.problem import BOUND_IPOPT_OPTIONS, CONSTRAINT_BACKOFF, RideNLP, _resolve_options
from truckride.provenance import write_json, write_provenance
from truckride.physics.vehicle import Vehicle

#: How ``optimise`` runs starts in parallel.
WORKERS = ("threads", "processes")
#: The source every NLP candidate carries.
SOURCE = "nlp"
#: IPOPT return statuses that mean convergence.
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: IPOPT return statuses that mean it could not run at all (bad options, internal errors).
FAILED = ("Invalid_Option", "Invalid_Problem_Definition", "Not_Enough_Degrees_Of_Freedom",
          "Unrecoverable_Exception", "NonIpopt_Exception_Thrown", "Insufficient_Memory", "Internal_Error")


# --------------------------------------------------------------------------- solving
_WORKER_CACHE: dict[str, tuple[RideNLP, Any]] = {}
#: Solvers kept per process; sweeps that change a limit build a new one each time.
_CACHE_SIZE = 8


def _problem_key(problem: DesignProblem, settings: dict) -> str:
    text = json.dumps([problem.to_config(), settings], sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _solver_for(problem: DesignProblem, settings: dict):
    """The RideNLP and its nlpsol for a problem, built once per process; and the build time
    (0 when cached)."""
    key = _problem_key(problem, settings)
    if key in _WORKER_CACHE:
        return _WORKER_CACHE[key] + (0.0,)
    t0 = time.perf_counter()
    nlp = RideNLP(problem, settings["formulation"], settings["linear_solver"], settings["derivatives"],
                  settings.get("upper_bounds"))
    solver = nlp.solver(settings["max_iter"], settings["tol"], settings["ipopt_options"])
    while len(_WORKER_CACHE) >= _CACHE_SIZE:
        _WORKER_CACHE.pop(next(iter(_WORKER_CACHE)))
    _WORKER_CACHE[key] = (nlp, solver)
    return nlp, solver, time.perf_counter() - t0


_THREAD_SOLVERS: dict[tuple[str, int], Any] = {}


def _thread_solvers(problem: DesignProblem, settings: dict, n: int) -> tuple[list, float]:
    """``n`` nlpsol instances of one RideNLP, one per thread, built (once per process) in the
    calling thread; and the build time (0 when all were cached).

    An nlpsol keeps its work arrays with it, so threads never share one; the symbolic RideNLP
    they are built from is shared.
    """
    t0 = time.perf_counter()
    key = _problem_key(problem, settings)
    nlp, first, _ = _solver_for(problem, settings)
    solvers = [first]
    for slot in range(1, n):
        if (key, slot) not in _THREAD_SOLVERS:
            if len(_THREAD_SOLVERS) >= _CACHE_SIZE * 4:
                _THREAD_SOLVERS.clear()
            _THREAD_SOLVERS[(key, slot)] = nlp.solver(settings["max_iter"], settings["tol"],
                                                      settings["ipopt_options"])
        solvers.append(_THREAD_SOLVERS[(key, slot)])
    return solvers, time.perf_counter() - t0


def _solve_starts_threaded(problem: DesignProblem, U0: np.ndarray, settings: dict, n_threads: int) -> list:
    """Every start on ``n_threads`` threads of this process, each pulling the next start.

    CasADi releases the GIL while an nlpsol runs (measured: ``studies/optimise_casadi.py``),
    so the threads solve in parallel without worker processes to start or problems to pickle.
    """
    import threading

    n_threads = max(1, min(n_threads, len(U0)))
    t0 = time.perf_counter()
    try:
        solvers, build = _thread_solvers(problem, settings, n_threads)
    except RuntimeError as exc:
        return [_failed_start(u0, exc, time.perf_counter() - t0) for u0 in U0]
    runs: list = [None] * len(U0)
    lock = threading.Lock()
    todo = iter(range(len(U0)))

    def worker(solver):
        while True:
            with lock:
                i = next(todo, None)
            if i is None:
                return
            runs[i] = _run_solver(solver, U0[i], time.perf_counter())
            runs[i]["build_time_s"] = 0.0

    threads = [threading.Thread(target=worker, args=(sv,), daemon=True) for sv in solvers]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    first = min(range(len(runs)), key=lambda i: (runs[i]["thread_start_s"], i))
    runs[first]["build_time_s"] = build
    return runs


def _failed_start(u0, exc, elapsed) -> dict:
    out = _empty_run(u0)
    out.update(status="solver failed", error=f"solver failed: {_casadi_error(exc)}", time_s=elapsed)
    return out


def _empty_run(u0) -> dict:
    return {"u": np.asarray(u0, dtype=float), "status": "", "iterations": 0, "nlp_objective": math.nan,
            "error": None, "pid": os.getpid(), "build_time_s": math.nan,
            "n_f": 0, "n_g": 0, "n_grad_f": 0, "n_jac_g": 0}


def _solve_into(out: dict, solver, u0) -> None:
    """Run IPOPT from ``u0`` and record its solution, multipliers (the shadow prices of
    :func:`limit_sensitivity`), status and call counts in ``out``."""
    t1 = time.perf_counter()
    sol = solver(x0=u0, lbx=0.0, ubx=1.0, lbg=CONSTRAINT_BACKOFF, ubg=math.inf)
    stats = solver.stats()
    out.update(lam_g=np.asarray(sol["lam_g"]).ravel(), lam_x=np.asarray(sol["lam_x"]).ravel())
    out.update(u=np.asarray(sol["x"]).ravel(), status=str(stats.get("return_status", "unknown")),
               iterations=int(stats.get("iter_count", 0)), nlp_objective=float(sol["f"]),
               solve_time_s=time.perf_counter() - t1,
               **{f"n_{k}": int(stats.get(f"n_call_nlp_{k}", 0)) for k in ("f", "g", "grad_f", "jac_g")})


def _run_solver(solver, u0, t0: float) -> dict:
    """One IPOPT run from ``u0``; CasADi errors become a "solver failed: ..." status."""
    out = _empty_run(u0)
    out["thread_start_s"] = t0
    try:
        _solve_into(out, solver, u0)
    except RuntimeError as exc:
        out.update(status="solver failed", error=f"solver failed: {_casadi_error(exc)}")
    out["time_s"] = time.perf_counter() - t0
    return out


def _solve_start(problem: DesignProblem, u0: np.ndarray, settings: dict) -> dict:
    """Solve from one start (unit-cube coordinates); picklable entry point for worker processes.

    CasADi errors become a "solver failed: ..." status instead of an exception.
    """
    t0 = time.perf_counter()
    out = _empty_run(u0)
    try:
        nlp, solver, out["build_time_s"] = _solver_for(problem, settings)
        _solve_into(out, solver, u0)
    except RuntimeError as exc:
        out.update(status="solver failed", error=f"solver failed: {_casadi_error(exc)}")
    out["time_s"] = time.perf_counter() - t0
    return out


def _casadi_error(exc: Exception) -> str:
    """The informative line of a CasADi error, without the C++ source locations."""
    lines = [re.sub(r"^.*?\.[ch]pp:\d+:\s*", "", ln).strip() for ln in str(exc).splitlines()]
    useful = [ln for ln in lines if ln and not ln.startswith(("Error in Function", "Error calling"))]
    return useful[0] if useful else next((ln for ln in lines if ln), type(exc).__name__)


@dataclass
class NLPResult:
    """Outcome of :func:`optimise`.

    Attributes
    ----------
    best : Candidate
        The best start's end point (``candidate.best_index``: feasible ends first, converged
        ones preferred, least objective), NumPy-evaluated (``DesignProblem.evaluate``), source
        ``"nlp"``.
    candidates : list of Candidate
        Every start's end point, in start order.
    vehicle : Vehicle
        ``problem.vehicle(best.x)`` (first load case).
    status : str
        IPOPT return status of the best start (e.g. "Solve_Succeeded",
        "Infeasible_Problem_Detected", "Maximum_Iterations_Exceeded"), or
        "solver failed: <reason>" when CasADi raised an error.
    iterations : int
        IPOPT iterations of the best start.
    wall_time_s : float
        Total wall time, build included.
    success : bool
        The best start converged and its design is feasible when re-evaluated.
    message : str
        What happened, in words.
    history : pandas.DataFrame
        One row per start: start and end design (``start.<name>``, ``end.<name>``), NumPy
        objective and min margin of both, ``feasible`` and ``start_feasible`` (NumPy
        re-evaluation, within ``FEASIBILITY_TOL``), IPOPT ``status``, ``iterations``, calls of
        the objective, constraints, gradient and Jacobian (``n_f``, ``n_g``, ``n_grad_f``,
        ``n_jac_g``), ``time_s``, ``build_time_s`` (0 when the process had the solver cached)
        and the worker ``pid``.
    baseline_objective : float
        Objective of ``problem.baseline()``.
    info : dict
        Settings, build time, load average and other run metadata.
    limit_sensitivity : pandas.DataFrame
        Shadow prices of the active limits and bounds at the best design
        (:func:`limit_sensitivity`).
    """

    best: Candidate
    candidates: list
    vehicle: Vehicle
    status: str
    iterations: int
    wall_time_s: float
    success: bool
    message: str
    history: pd.DataFrame
    baseline_objective: float
    info: dict = field(default_factory=dict)
    problem_config: dict = field(default_factory=dict, repr=False)
    limit_sensitivity: pd.DataFrame = field(default_factory=pd.DataFrame, repr=False)

    @property
    def binding(self) -> list[str]:
        """Margins active at the best design (``truckride.problem.margins.is_binding``)."""
        return sorted(n for n, m in self.best.margins.items() if is_binding(m))

    def to_pandas(self) -> pd.DataFrame:
        """The history: one row per start."""
        return self.history

    def to_dict(self) -> dict:
        """JSON-ready summary (no history)."""
        return {"x": self.best.x, "objective": self.best.objective, "baseline_objective": self.baseline_objective,
                "status": self.status, "iterations": self.iterations, "wall_time_s": self.wall_time_s,
                "success": self.success, "message": self.message, "binding": self.binding,
                "margins": self.best.margins, "metrics": self.best.metrics, "info": self.info}

    def save(self, out_dir: str | Path) -> Path:
        """Write best.toml, best.json, history.csv and provenance.json into ``out_dir``."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        self.vehicle.to_toml(out / "best.toml", header=(
            f"Best design of the CasADi/IPOPT search (truckride.search.nlp): objective {self.best.objective:.6g} m/s^2 "
            f"(baseline {self.baseline_objective:.6g}), status {self.status}."))
        write_json(out / "best.json", self.to_dict())
        from truckride.runlock import to_csv_atomic
        to_csv_atomic(self.history, out / "history.csv", index=False)
        if len(self.limit_sensitivity):
            to_csv_atomic(self.limit_sensitivity, out / "limit_sensitivity.csv", index=False)
        write_provenance(out, config=self.problem_config, wall_time_s=self.wall_time_s, nlp=self.info)
        return out


def latin_hypercube_starts(problem: DesignProblem, n: int, seed: int = 0) -> np.ndarray:
    """``n`` designs from a Latin hypercube on the unit cube (scipy.stats.qmc), in variable units."""
    from scipy.stats import qmc
    if n <= 0:
        return np.empty((0, len(problem.variables)))
    u = qmc.LatinHypercube(d=len(problem.variables), seed=seed).random(n)
    return np.column_stack([v.from_unit(u[:, j]) for j, v in enumerate(problem.variables)])


def optimise(problem: DesignProblem, n_starts: int = 8, starts=None, seed: int = 0, n_jobs: int = 1,
             max_iter: int = 200, tol: float = 1e-8, ipopt_options: dict | None = None,
             formulation: str = "evaluator", linear_solver: str | None = None,
             derivatives: str | None = None, upper_bounds: dict | None = None,
             workers: str = "threads") -> NLPResult:
    """Minimise the problem's objective subject to its constraints with IPOPT, multi-start.

    Parameters
    ----------
    problem : DesignProblem
        Variables must be non-tyre elements' k or c (``problem.element_rates_only``).
    n_starts : int
        Number of starts when ``starts`` is None: the baseline plus ``n_starts - 1`` Latin
        hypercube points.
    starts : array_like (n, n_var), optional
        Start designs in variable units (e.g. the best grid points), used instead.
    seed : int
        Seed of the Latin hypercube.
    n_jobs : int
        Starts run at once (-1: one per core).
    workers : {"threads", "processes"}
        With ``n_jobs > 1``: "threads" (default) runs the starts on threads of this process,
        one nlpsol each from one symbolic build (CasADi releases the GIL while IPOPT runs);
        "processes" on joblib's loky worker processes, each building its own solver once and
        keeping it for later calls. Threads start in no time and pickle nothing: measured in
        ``studies/optimise_casadi.py``.
    max_iter, tol : int, float
        IPOPT iteration limit and tolerance.
    ipopt_options : dict, optional
        Extra nlpsol/IPOPT options (override the defaults of :func:`solver_options` and,
        with ``upper_bounds``, of ``BOUND_IPOPT_OPTIONS``).
    formulation, linear_solver, derivatives : str, optional
        Passed to :class:`RideNLP`.
    upper_bounds : dict of str to float, optional
        Extra constraints ``quantity <= bound`` (``UPPER_BOUNDS``, e.g.
        ``{"aw.components": 0.7}``), passed to :class:`RideNLP`. A design is then feasible
        only if it also meets them when re-evaluated: their NumPy margins
        (``bound.<quantity>``, ``truckride.problem.margins``) join ``margins`` and the history's
        ``min_margin``, ``binding`` and ``feasible``.

    Returns
    -------
    NLPResult
        The best start's design re-evaluated by the NumPy evaluator, with one history row per
        start. Infeasible starts, an empty feasible set and solver failures end with a status
        and a message, not an exception.

    Raises
    ------
    ParameterError
        For a problem the NLP cannot express, bad options, or starts outside the bounds.
    """
    t0 = time.perf_counter()
    _check_run_options(n_starts, n_jobs, max_iter, tol)
    _resolve_options(formulation, linear_solver, derivatives)
    upper_bounds = check_upper_bounds(upper_bounds)
    if workers not in WORKERS:
        raise unknown_name_error("workers", workers, WORKERS)
    if n_jobs == -1:
        n_jobs = os.cpu_count() or 1
    if not problem.element_rates_only:
        RideNLP(problem, formulation, linear_solver, derivatives)     # raises the clear ParameterError
    X0, origin = _start_designs(problem, n_starts, starts, seed)
    U0 = np.clip(np.column_stack([v.to_unit(X0[:, j]) for j, v in enumerate(problem.variables)]), 0.0, 1.0)
    settings = {"formulation": formulation, "linear_solver": linear_solver, "derivatives": derivatives,
                "max_iter": max_iter, "tol": float(tol),
                "ipopt_options": {**(BOUND_IPOPT_OPTIONS if upper_bounds else {}), **(ipopt_options or {})},
                "upper_bounds": upper_bounds}

    t_solve = time.perf_counter()
    runs = _run_starts(problem, U0, settings, n_jobs, workers)
    solve_wall = time.perf_counter() - t_solve
    builds = [r["build_time_s"] for r in runs if r["build_time_s"] > 0]
    build_time = max(builds) if builds else 0.0

    # Re-evaluate every start and end point with the NumPy evaluator.
    X1 = np.column_stack([v.from_unit(np.clip(np.array([r["u"][j] for r in runs]), 0.0, 1.0))
                          for j, v in enumerate(problem.variables)])
    # One batch for the end points, the start points and the baseline: each batch pays a
    # fixed cost (statics, frames) of the order of a whole IPOPT start's post-processing.
    n = len(runs)
    ev = problem.evaluate_batch(np.vstack([X1, X0, problem.baseline()[None]]), upper_bounds=upper_bounds)
    ev1, ev0 = ev.iloc[:n].reset_index(drop=True), ev.iloc[n:2 * n].reset_index(drop=True)
    history = _history(problem, runs, origin, X0, X1, ev0, ev1)
    best = best_index(history["objective"], history["min_margin"], history["feasible"],
                      eligible=~history["failed"], preferred=history["converged"])
    br = history.loc[best]
    candidates = [Candidate(dict(zip(problem.names, X1[i])), ev1.iloc[i].to_dict(), SOURCE)
                  for i in range(len(runs))]
    sensitivity = limit_sensitivity(problem, runs[best], X1[best], upper_bounds, metrics=ev1.iloc[best]) \
        if runs[best].get("lam_g") is not None else pd.DataFrame()
    baseline_obj = float(ev["objective"].iloc[-1])
    success = bool(br["feasible"] and br["converged"] and not br["failed"])
    message = _message(history, best, baseline_obj, max_iter)
    vehicle = problem.vehicle(candidates[best].x)
    try:
        load = os.getloadavg()
    except OSError:
        load = None
    info = {"n_starts": len(history), "n_jobs": n_jobs, "workers": workers if n_jobs > 1 else "none", "seed": seed, "max_iter": max_iter, "tol": tol,
            "formulation": formulation, "linear_solver": linear_solver, "derivatives": derivatives,
            "ipopt_options": settings["ipopt_options"], "upper_bounds": upper_bounds,
            "build_time_s": build_time, "solve_wall_time_s": solve_wall, "best_start": best,
            "loadavg": load, "casadi": ca.__version__}
    return NLPResult(best=candidates[best], candidates=candidates, vehicle=vehicle,
                     status=str(br["status"]), iterations=int(br["iterations"]),
                     wall_time_s=time.perf_counter() - t0, success=success, message=message, history=history,
                     baseline_objective=baseline_obj, info=info, problem_config=problem.to_config(),
                     limit_sensitivity=sensitivity)


def _check_run_options(n_starts, n_jobs, max_iter, tol) -> None:
    """ParameterError for a bad count, iteration limit or tolerance of :func:`optimise`."""
    for name, value, ok in (("n_starts", n_starts, isinstance(n_starts, int) and n_starts >= 1),
                            ("n_jobs", n_jobs, isinstance(n_jobs, int) and (n_jobs >= 1 or n_jobs == -1)),
                            ("max_iter", max_iter, isinstance(max_iter, int) and max_iter >= 0),
                            ("tol", tol, isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0)):
        if isinstance(value, bool) or not ok:
            raise ParameterError(name, value, {"n_starts": "must be an integer >= 1",
                                               "n_jobs": "must be an integer >= 1 (or -1: all cores)",
                                               "max_iter": "must be an integer >= 0",
                                               "tol": "must be a finite number > 0"}[name])


def _start_designs(problem: DesignProblem, n_starts: int, starts, seed: int) -> tuple[np.ndarray, list[str]]:
    """Start designs (variable units) and their origins: the given ones, or the baseline and
    ``n_starts - 1`` Latin hypercube points."""
    if starts is None:
        X0 = np.vstack([problem.baseline()[None], latin_hypercube_starts(problem, n_starts - 1, seed)])
        return X0, ["baseline"] + [f"lhs-{i}" for i in range(n_starts - 1)]
    X0 = np.atleast_2d(problem.as_array(np.asarray(starts, dtype=float)))
    if X0.shape[0] == 0:
        raise ParameterError("starts", "an empty array", "must hold at least one design")
    problem.check_bounds(X0)
    return X0, [f"given-{i}" for i in range(len(X0))]


def _run_starts(problem: DesignProblem, U0: np.ndarray, settings: dict, n_jobs: int, workers: str) -> list:
    """One IPOPT run per start (unit cube): in this thread, on threads, or on loky processes."""
    if n_jobs == 1:
        return [_solve_start(problem, u0, settings) for u0 in U0]
    if workers == "threads":
        return _solve_starts_threaded(problem, U0, settings, n_jobs)
    from joblib import Parallel, delayed, parallel_config

    from truckride.runlock import loky_config  # workers end when this process dies
    with parallel_config(backend="loky", n_jobs=n_jobs, **loky_config()):
        return Parallel()(delayed(_solve_start)(problem, u0, settings) for u0 in U0)


def _history(problem: DesignProblem, runs: list, origin: list, X0, X1, ev0: pd.DataFrame,
             ev1: pd.DataFrame) -> pd.DataFrame:
    """One row per start: start and end design, their NumPy metrics, IPOPT's status and counts."""
    rows = []
    for i, r in enumerate(runs):
        row = {"start": i, "origin": origin[i]}
        row.update({f"start.{n}": X0[i, j] for j, n in enumerate(problem.names)})
        row.update({f"end.{n}": X1[i, j] for j, n in enumerate(problem.names)})
        row.update(start_objective=ev0.loc[i, "objective"], start_min_margin=ev0.loc[i, "min_margin"],
                   start_feasible=bool(is_feasible(ev0.loc[i, "min_margin"])),
                   objective=ev1.loc[i, "objective"], nlp_objective=r["nlp_objective"],
                   min_margin=ev1.loc[i, "min_margin"], binding=ev1.loc[i, "binding"],
                   feasible=bool(is_feasible(ev1.loc[i, "min_margin"])),
                   status=r["error"] or r["status"], converged=r["status"] in CONVERGED,
                   failed=bool(r["error"]) or r["status"] in FAILED,
                   iterations=r["iterations"], time_s=r["time_s"], build_time_s=r["build_time_s"],
                   n_f=r["n_f"], n_g=r["n_g"], n_grad_f=r["n_grad_f"], n_jac_g=r["n_jac_g"], pid=r["pid"])
        rows.append(row)
    return pd.DataFrame(rows)


def limit_sensitivity(problem: DesignProblem, run: dict, x: np.ndarray, upper_bounds=None,
                      metrics: pd.Series | None = None) -> pd.DataFrame:
    """Shadow prices of the active limits: the change of the optimal objective per unit change
    of each limit, from IPOPT's multipliers (the envelope theorem; Nocedal and Wright, Numerical
    Optimization, 2nd ed., sec. 12.8).

    CasADi's Lagrangian is f + lam_g' g + lam_x' u, so relaxing constraint i by d (g_i + d >= 0)
    changes the optimum by lam_g_i d. Moving limit L of catalogue entry i changes g_i by
    (sense / scale) dL at an active constraint, so dJ*/dL = sum over the entries that share
    the setting of lam_g_i sense_i / scale_i. For an active variable bound b of x = x(u) (u on
    [0, 1]), dJ*/db = -lam_x / (dx/du). Quoted per the entry's step (mm, 100 kg, 0.1 degree;
    1 % of a variable bound).

    Parameters
    ----------
    metrics : pandas.Series, optional
        ``problem.evaluate_batch``'s row of ``x`` (with ``upper_bounds``), if already at hand;
        evaluated here otherwise.

    Returns
    -------
    pandas.DataFrame
        One row per active setting: setting, kind ("limit" or "bound"), value, unit, step,
        step_label, d_objective (objective change per step increase of the value, m/s^2 for
        the a_w objective), relaxed (objective change when the limit is relaxed by one step:
        raised for an upper limit, lowered for a lower one; <= 0), entries (catalogue entries
        summed), min_margin, meaning.
    """
    catalogue = problem.catalogue(upper_bounds)
    lam_g = np.asarray(run["lam_g"], dtype=float)
    u = np.asarray(run["u"], dtype=float)
    margins = problem.evaluate_batch(x[None], upper_bounds=upper_bounds).iloc[0] if metrics is None else metrics
    rows: dict[str, dict] = {}
    for i, entry in enumerate(catalogue):
        margin = float(margins[f"scenario_margin.{entry.label}"] if entry.scenario is not None
                       else margins[f"margin.{entry.name}"])
        if not is_binding(margin):
            continue
        step, step_label = entry.per
        row = rows.setdefault(entry.setting, dict(setting=entry.setting, kind="limit", value=entry.limit,
                                                  unit=entry.unit, step=step, step_label=step_label,
                                                  d_objective=0.0, direction=entry.sense, entries=0,
                                                  min_margin=margin, meaning=entry.meaning))
        row["d_objective"] += lam_g[i] * entry.d_margin_d_limit() * step
        row["entries"] += 1
        row["min_margin"] = min(row["min_margin"], margin)
    lam_x = np.asarray(run["lam_x"], dtype=float)
    for j, v in enumerate(problem.variables):
        at = "upper" if u[j] >= 1 - 1e-6 else "lower" if u[j] <= 1e-6 else None
        if at is None:
            continue
        bound = v.upper if at == "upper" else v.lower
        dx_du = bound * math.log(v.upper / v.lower) if v.scale == "log" else v.upper - v.lower
        step = 0.01 * abs(bound)
        rows[f"{v.name} ({at} bound)"] = dict(
            setting=f"{v.name} ({at} bound)", kind="bound", value=bound, unit=problem.base_vehicle.units()[v.name],
            step=step, step_label="1 % of the bound", d_objective=-lam_x[j] / dx_du * step,
            direction=1 if at == "upper" else -1, entries=1, min_margin=0.0,
            meaning=f"design space: {v.name} at its {at} bound {bound:.4g}")
    for row in rows.values():
        row["relaxed"] = row.pop("direction") * row["d_objective"]
    cols = ["setting", "kind", "value", "unit", "step", "step_label", "d_objective", "relaxed", "entries",
            "min_margin", "meaning"]
    out = pd.DataFrame(list(rows.values()), columns=cols)
    return out.reindex(out["d_objective"].abs().sort_values(ascending=False).index).reset_index(drop=True)


def _message(history: pd.DataFrame, best: int, baseline_obj: float, max_iter: int) -> str:
    """A plain-words account of the multi-start run."""
    n = len(history)
    br = history.loc[best]
    counts = history["status"].value_counts()
    statuses = ", ".join(f"{s} x{c}" for s, c in counts.items())
    n_conv = int(history["converged"].sum())
    n_feas = int(history["feasible"].sum())
    n_bad_start = int((~history["start_feasible"]).sum())
    starts = f"; {n_bad_start} of {n} start points broke a limit before IPOPT began" if n_bad_start else ""
    if br["failed"]:
        status = str(br["status"])
        text = (status if status.startswith("solver failed") else f"solver failed: IPOPT returned {status}")
        text += f" (on {int(history['failed'].sum())} of {n} starts); no design was optimised"
    elif br["feasible"]:
        head = (f"best objective {br['objective']:.6g} m/s^2 (baseline {baseline_obj:.6g}, "
                f"{100 * (br['objective'] / baseline_obj - 1):+.1f} %) from start {best} ({br['origin']}), "
                f"status {br['status']}, closest constraint {br['binding']} (margin {br['min_margin']:.2g})")
        if br["converged"]:
            text = f"IPOPT converged from {n_conv} of {n} starts, {n_feas} feasible; {head}"
        elif str(br["status"]) == "Maximum_Iterations_Exceeded":
            text = (f"IPOPT stopped at max_iter={max_iter} before converging (no start converged); "
                    f"the best feasible end point is reported, not an optimum: {head}")
        else:
            text = f"IPOPT did not converge from any start; the best feasible end point is reported: {head}"
    else:
        text = (f"no feasible design found from {n} starts: the least violated end point has min margin "
                f"{br['min_margin']:.3g} ({br['binding']}); the constraints may be impossible to "
                f"satisfy within the bounds")
    return f"{text}{starts}. Statuses: {statuses}."
