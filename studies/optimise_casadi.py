"""Suspension optimum by CasADi/IPOPT, compared with differential evolution and a grid.

Question: how much does gradient-based search (truckride.search.nlp: exact derivatives, IPOPT)
lower the scenario-weighted seat a_w of the default design problem, and how does it compare,
on the same problem and the same NumPy evaluator, with SciPy's differential evolution
(Storn and Price, J. Global Optim. 11, 1997) and with a full-factorial grid?

Every method's result is re-evaluated by ``DesignProblem.evaluate``, so objectives and
margins are comparable. Differential evolution works on the same unit cube as the NLP,
evaluates whole populations through ``evaluate_batch`` (``vectorized=True``) and handles the
margins as ``NonlinearConstraint``s (Lampinen's feasibility rules, SciPy's implementation).

Usage::

    python studies/optimise_casadi.py            # default problem: 12 variables, 3 scenarios
    python studies/optimise_casadi.py --quick    # 3 variables, small DE and grid (seconds)

The multi-start NLP is timed with each way of running its starts in parallel, cold (caches
and worker processes gone, so start-up counts) and warm: sequential in this process, threads
of this process (CasADi releases the GIL while IPOPT runs; measured here by a pure-Python
thread that keeps running during an nlpsol call) and loky worker processes (persistent: a
second call reuses them and their built solvers). BLAS is pinned to one thread, as in the
benchmarks: every method then runs one thread per start or worker, and none pays for BLAS
threads spinning on the tiny matrices of one design.

Writes ``comparison.md``, ``comparison.csv``, ``parameters.csv``, ``aw.csv``, ``margins.csv``,
``designs.csv`` (the best design of every method, variable by variable, so each can be
re-checked), ``multistart.csv``, ``provenance.json`` and the NLP result (``nlp/``) into
``--out`` (default ``results/optimise_casadi``; ``--quick``: ``results/_scratch/optimise_casadi``).
"""
from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import itertools  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from truckride.problem.design import DesignProblem, default_variables  # noqa: E402
from truckride.problem.margins import BINDING_TOL, is_binding, is_feasible  # noqa: E402
from truckride.search.nlp import optimise  # noqa: E402
from truckride.provenance import write_provenance  # noqa: E402
from truckride.report import markdown_table  # noqa: E402
from truckride.report.contract import comfort_at  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
QUICK_VARIABLES = ("seat.stiffness", "seat.damping", "fifth_wheel.damping")


def _loadavg():
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def build_problem(quick: bool) -> DesignProblem:
    """The default DesignProblem, or for ``--quick`` three of its variables on its scenarios.

    On the paper's linear model (``rate_laws="linear"``): the symbolic "woodbury" formulation
    run side by side has no equivalent damping of damper laws and friction, and the drivers' speeds compare on
    one model (tests/test_equivalent.py covers the NLP with them).
    """
    if quick:
        return DesignProblem(default_variables(names=QUICK_VARIABLES), rate_laws="linear")
    return DesignProblem(rate_laws="linear")


# --------------------------------------------------------------------------- differential evolution
class _PopulationEvaluator:
    """Objective and margins of DE populations through one ``evaluate_batch`` per population.

    SciPy asks for the constraints of a population and then for the objective of its feasible
    members; designs are looked up in the last population's results, so each is evaluated once.
    """

    def __init__(self, problem: DesignProblem):
        self.problem = problem
        self.margin_cols = [f"margin.{n}" for n in problem.margin_names()]
        self.n_designs = 0
        self._last: dict[bytes, tuple[float, np.ndarray]] = {}

    def _rows(self, u):
        U = np.asarray(u, dtype=float)
        return U.T if U.ndim == 2 else U[None]                 # (S, n_var)

    def _lookup(self, U):
        keys = [u.tobytes() for u in U]
        known = {k: self._last[k] for k in keys if k in self._last}
        missing = {k: u for k, u in zip(keys, U) if k not in known}
        if missing:
            M = np.array(list(missing.values()))
            X = np.column_stack([v.from_unit(np.clip(M[:, j], 0, 1)) for j, v in enumerate(self.problem.variables)])
            ev = self.problem.evaluate_batch(X)
            self.n_designs += len(M)
            obj, mar = ev["objective"].to_numpy(), ev[self.margin_cols].to_numpy()
            known.update({k: (obj[i], mar[i]) for i, k in enumerate(missing)})
        self._last = known
        return [known[k] for k in keys]

    def objective(self, u):
        return np.array([o for o, _ in self._lookup(self._rows(u))])

    def margins(self, u):
        return np.array([m for _, m in self._lookup(self._rows(u))]).T       # (n_margin, S)


def run_de(problem: DesignProblem, seed: int, popsize: int, maxiter: int) -> dict:
    """SciPy differential evolution on the unit cube with the margins as constraints."""
    from scipy.optimize import NonlinearConstraint, differential_evolution
    ev = _PopulationEvaluator(problem)
    t0 = time.perf_counter()
    res = differential_evolution(ev.objective, [(0.0, 1.0)] * len(problem.variables),
                                 constraints=[NonlinearConstraint(ev.margins, 0.0, np.inf)],
                                 seed=seed, popsize=popsize, maxiter=maxiter, polish=False,
                                 vectorized=True, updating="deferred")
    wall = time.perf_counter() - t0
    x = np.array([v.from_unit(np.clip(res.x[j], 0, 1)) for j, v in enumerate(problem.variables)])
    return {"x": x, "wall_time_s": wall, "evaluations": ev.n_designs, "generations": int(res.nit),
            "message": str(res.message), "metrics": problem.evaluate(x)}


# --------------------------------------------------------------------------- grid
def _grid_chunk(problem: DesignProblem, X: np.ndarray):
    ev = problem.evaluate_batch(X)
    return ev["objective"].to_numpy(), ev["min_margin"].to_numpy()


def run_grid(problem: DesignProblem, levels: int | None, n_jobs: int, chunk: int = 16384) -> dict:
    """Full-factorial grid (each variable's own ``levels`` unless given) through evaluate_batch."""
    axes = [v.level_values() if levels is None else
            np.array([v.from_unit(u) for u in np.linspace(0, 1, levels)]) for v in problem.variables]
    X = np.array(list(itertools.product(*axes)), dtype=float)
    t0 = time.perf_counter()
    parts = [X[i:i + chunk] for i in range(0, len(X), chunk)]
    if n_jobs == 1 or len(parts) == 1:
        out = [_grid_chunk(problem, P) for P in parts]
    else:
        from joblib import Parallel, delayed
        out = Parallel(n_jobs=n_jobs, backend="loky")(delayed(_grid_chunk)(problem, P) for P in parts)
    wall = time.perf_counter() - t0
    obj = np.concatenate([o for o, _ in out])
    mm = np.concatenate([m for _, m in out])
    feasible = mm >= 0
    i = int(np.argmin(np.where(feasible, obj, np.inf))) if feasible.any() else int(np.argmax(mm))
    return {"x": X[i], "wall_time_s": wall, "evaluations": len(X), "n_feasible": int(feasible.sum()),
            "levels": [len(a) for a in axes], "metrics": problem.evaluate(X[i])}


# --------------------------------------------------------------------------- multi-start drivers
def gil_released_fraction(problem: DesignProblem, formulation: str, seconds: float = 1.0) -> float:
    """How fast a pure-Python thread runs while an nlpsol call runs, relative to alone.

    Near 0: the call holds the GIL throughout (threads could not overlap starts); near 1 on
    an idle second core: the GIL is released. Other load on the machine lowers both rates.
    """
    import threading

    from truckride.search.nlp import driver as nlp_mod
    settings = {"formulation": formulation, "linear_solver": "qr", "derivatives": "analytic",
                "max_iter": 200, "tol": 1e-8, "ipopt_options": {}, "upper_bounds": {}}
    _, solver, _ = nlp_mod._solver_for(problem, settings)
    u0 = np.array([v.to_unit(x) for v, x in zip(problem.variables, problem.baseline())])

    def rate(during):
        stop, count = threading.Event(), [0]

        def spin():
            n = 0
            while not stop.is_set():
                n += 1
            count[0] = n
        th = threading.Thread(target=spin)
        t0 = time.perf_counter()
        th.start()
        during()
        stop.set()
        th.join()
        return count[0] / (time.perf_counter() - t0)

    alone = rate(lambda: time.sleep(seconds))
    beside = rate(lambda: solver(x0=u0, lbx=0.0, ubx=1.0, lbg=nlp_mod.CONSTRAINT_BACKOFF, ubg=np.inf))
    return beside / alone


def _clear_nlp_caches():
    from joblib.externals.loky import get_reusable_executor

    from truckride.search.nlp import driver as nlp_mod
    nlp_mod._WORKER_CACHE.clear()
    nlp_mod._THREAD_SOLVERS.clear()
    get_reusable_executor().shutdown(wait=True)


def time_multistart(problem: DesignProblem, n_starts: int, n_jobs: int, seed: int) -> tuple[pd.DataFrame, dict]:
    """Wall time of ``optimise`` with each driver, cold then warm; and the results by driver.

    Every driver runs the default formulation ("evaluator"); the fastest driver also runs
    "woodbury" (the symbolic formulation, the default before), side by side.
    """
    rows, results = [], {}
    drivers = [("sequential", "threads", 1, "evaluator")]
    if n_jobs > 1:
        drivers += [("threads", "threads", n_jobs, "evaluator"), ("processes", "processes", n_jobs, "evaluator")]
    drivers.append(drivers[1 if n_jobs > 1 else 0][:3] + ("woodbury",))
    for driver, workers, jobs, formulation in drivers:
        for state in ("cold", "warm"):
            if state == "cold":
                _clear_nlp_caches()
            res = optimise(problem, n_starts=n_starts, seed=seed, n_jobs=jobs, workers=workers,
                           formulation=formulation)
            results[(driver, state, formulation)] = res
            rows.append({"driver": driver, "formulation": formulation, "state": state, "n_jobs": jobs,
                         "wall_time_s": res.wall_time_s,
                         "solve_wall_time_s": res.info["solve_wall_time_s"],
                         "build_time_s": float(res.history["build_time_s"].max()),
                         "sum_start_time_s": float(res.history["time_s"].sum()),
                         "objective": res.best.objective, "feasible": bool(res.history.loc[res.info["best_start"], "feasible"]),
                         "status": res.status, "loadavg": _loadavg()[0] if _loadavg() else None})
    return pd.DataFrame(rows), results


# --------------------------------------------------------------------------- report
def _locations(metrics: dict) -> list[str]:
    return [k[3:] for k in metrics if k.startswith("aw.") and "@" not in k and k != "aw.components"]


def default_out(quick: bool) -> Path:
    """The results folder: ``results/<name>``, or under ``results/_scratch/`` for ``--quick``, so
    that a quick run never overwrites the committed results."""
    return ROOT / "results" / ("_scratch" if quick else "") / "optimise_casadi"


def main(argv=None) -> dict:
    """Run the study; returns a summary dict (also written to ``--out``)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="3 variables, 2 starts, small DE and grid")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default results/optimise_casadi; "
                    "--quick: results/_scratch/optimise_casadi)")
    ap.add_argument("--n-starts", type=int, default=None, help="NLP starts (default 8, quick 2)")
    ap.add_argument("--n-jobs", type=int, default=None, help="processes for NLP starts and grid (default 2, quick 1)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the Latin hypercube and of DE")
    ap.add_argument("--de-popsize", type=int, default=None, help="DE population per variable (default 15, quick 8)")
    ap.add_argument("--de-maxiter", type=int, default=None, help="DE generation limit (default 1000, quick 15)")
    ap.add_argument("--grid-levels", type=int, default=None,
                    help="grid levels per variable (default: each variable's own, 3; quick 5)")
    args = ap.parse_args(argv)
    quick = args.quick
    n_starts = args.n_starts or (2 if quick else 8)
    n_jobs = args.n_jobs or (1 if quick else 2)
    popsize = args.de_popsize or (8 if quick else 15)
    maxiter = args.de_maxiter or (15 if quick else 1000)
    grid_levels = args.grid_levels or (5 if quick else None)
    out = Path(args.out) if args.out else default_out(quick)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    load_start = _loadavg()

    problem = build_problem(quick)
    base_x = problem.baseline()
    base = problem.evaluate(base_x)

    gil = {f: gil_released_fraction(problem, f) for f in ("evaluator", "woodbury")}
    _clear_nlp_caches()
    nlp1 = optimise(problem, n_starts=1, seed=args.seed)                     # from the baseline, in-process
    drivers, by_driver = time_multistart(problem, n_starts, n_jobs, args.seed)
    drivers.to_csv(out / "multistart.csv", index=False)
    nlp = by_driver[("threads" if n_jobs > 1 else "sequential", "cold", "evaluator")]
    nlp.save(out / "nlp")
    de = run_de(problem, args.seed, popsize, maxiter)
    grid = run_grid(problem, grid_levels, n_jobs)

    def row(method, metrics, evaluations, wall, note):
        return {"method": method, "objective_ms2": metrics["objective"],
                "change_vs_baseline_pct": 100 * (metrics["objective"] / base["objective"] - 1),
                "feasible": bool(is_feasible(metrics["min_margin"])), "min_margin": metrics["min_margin"],
                "evaluations": evaluations, "wall_time_s": wall, "note": note}

    h1, h = nlp1.history, nlp.history
    comparison = pd.DataFrame([
        row("baseline", base, 1, 0.0, "reference vehicle"),
        row("NLP (IPOPT), 1 start", nlp1.best.metrics, int(h1["n_f"].sum()), nlp1.wall_time_s,
            f"from the baseline, 1 process; {int(h1['iterations'].sum())} iterations, "
            f"{int(h1['n_jac_g'].sum())} gradients+Jacobians; {nlp1.status}"),
        row(f"NLP (IPOPT), {n_starts} starts", nlp.best.metrics, int(h["n_f"].sum()), nlp.wall_time_s,
            f"baseline + Latin hypercube, {n_jobs} thread(s), cold; {int(h['iterations'].sum())} iterations, "
            f"{int(h['n_jac_g'].sum())} gradients+Jacobians; {nlp.status}"),
        row("differential evolution", de["metrics"], de["evaluations"], de["wall_time_s"],
            f"scipy, popsize {popsize}, seed {args.seed}, {de['generations']} generations, 1 process "
            f"(vectorised): {de['message']}"),
        row("grid", grid["metrics"], grid["evaluations"], grid["wall_time_s"],
            f"full factorial {' x '.join(map(str, grid['levels']))}, {grid['n_feasible']} feasible, "
            f"{n_jobs} process(es)"),
    ])
    comparison.to_csv(out / "comparison.csv", index=False)
    designs = pd.DataFrame([{"method": m, **dict(zip(problem.names, map(float, x)))} for m, x in (
        ("baseline", base_x), ("NLP (IPOPT), 1 start", [nlp1.best.x[n] for n in problem.names]),
        (f"NLP (IPOPT), {n_starts} starts", [nlp.best.x[n] for n in problem.names]),
        ("differential evolution", de["x"]), ("grid", grid["x"]))])
    designs.to_csv(out / "designs.csv", index=False, float_format="%.17g")

    opt = nlp.best.metrics
    params = pd.DataFrame({"parameter": problem.names, "lower": problem.lower, "upper": problem.upper,
                           "baseline": base_x, "optimum": [nlp.best.x[n] for n in problem.names]})
    params["ratio"] = params["optimum"] / params["baseline"]
    params.to_csv(out / "parameters.csv", index=False)
    locs = _locations(base)
    aw = pd.DataFrame({"location": locs, "baseline_aw_ms2": [base[f"aw.{c}"] for c in locs],
                       "optimum_aw_ms2": [opt[f"aw.{c}"] for c in locs]})
    aw["change_pct"] = 100 * (aw["optimum_aw_ms2"] / aw["baseline_aw_ms2"] - 1)
    # Comfort labels only where someone sits (ISO 2631-1 clause 5.3, Annex C.2.3).
    aw["baseline_comfort"] = [comfort_at(loc, a) for loc, a in zip(locs, aw["baseline_aw_ms2"])]
    aw["optimum_comfort"] = [comfort_at(loc, a) for loc, a in zip(locs, aw["optimum_aw_ms2"])]
    aw.to_csv(out / "aw.csv", index=False)
    mnames = sorted(k[7:] for k in base if k.startswith("margin."))
    margins = pd.DataFrame({"constraint": mnames, "baseline": [base[f"margin.{n}"] for n in mnames],
                            "optimum": [opt[f"margin.{n}"] for n in mnames]})
    margins["binding"] = is_binding(margins["optimum"])
    margins.to_csv(out / "margins.csv", index=False)

    nlp_best = comparison.iloc[1:3]["objective_ms2"].min()
    de_obj, de_t = de["metrics"]["objective"], de["wall_time_s"]
    speed1, speedn = de_t / nlp1.wall_time_s, de_t / nlp.wall_time_s
    best_driver = drivers[(drivers["state"] == "cold") & (drivers["formulation"] == "evaluator")
                          ].sort_values("wall_time_s").iloc[0]
    driver_lines = [f"| {r.driver} | {r.formulation} | {r.state} | {r.n_jobs} | {r.wall_time_s:.2f} | {r.build_time_s:.2f} | "
                    f"{r.sum_start_time_s:.2f} | {de_t / r.wall_time_s:.1f}x | {r.objective:.6g} | "
                    f"{r.objective - de['metrics']['objective']:+.2e} |" for r in drivers.itertuples()]
    target = (f"Target (NLP objective <= DE's in >= 10x less wall time): single start "
              f"{'met' if nlp1.best.objective <= de_obj * (1 + 1e-9) and speed1 >= 10 else 'not met'} "
              f"({speed1:.1f}x faster, objective {nlp1.best.objective - de_obj:+.2e} m/s^2 vs DE); "
              f"{n_starts} starts {'met' if nlp.best.objective <= de_obj * (1 + 1e-9) and speedn >= 10 else 'not met'} "
              f"({speedn:.1f}x, {nlp.best.objective - de_obj:+.2e} m/s^2).")
    wall = time.perf_counter() - t_start
    load_end = _loadavg()
    command = "python studies/optimise_casadi.py" + (" " + " ".join(argv) if argv else "")
    md = [
        "# CasADi/IPOPT optimum versus differential evolution and a grid",
        "",
        f"Command: `{command}` ({'quick' if quick else 'full'} mode). Load average (1, 5, 15 min) "
        f"at start {load_start}, at end {load_end}: the 2 cores were shared, so wall times are upper bounds.",
        "",
        f"Problem: {len(problem.variables)} variables ({', '.join(problem.names)}), scenarios "
        f"{', '.join(s.label + f' (w={s.weight:g})' for s in problem.scenarios)}; objective "
        f"{' + '.join(f'{w:g} x a_w({loc})' for loc, w in problem.objective.locations.items())} "
        f"(scenario-weighted RMS, ISO 2631-1 {problem.objective.weighting}); "
        f"{len(mnames)} constraint margins. All results re-evaluated by `DesignProblem.evaluate`.",
        "",
        "## Methods",
        "",
        markdown_table(comparison),
        "",
        "Evaluations: objective evaluations for the NLP (each IPOPT gradient and Jacobian call comes "
        "on top, counted in the note), designs evaluated for DE and the grid.",
        "",
        target,
        "",
        f"## Multi-start drivers ({n_starts} starts)",
        "",
        "Wall time of the whole `optimise` call (build, starts, NumPy re-evaluation); cold: solver "
        "caches cleared and loky workers shut down first, so process start-up and the symbolic build "
        "count; warm: the same call again. `multistart.csv` has every column.",
        "",
        "Formulations (`truckride.search.nlp.problem.FORMULATIONS`): `evaluator` (the default) "
        "computes the mean squares and their closed-form derivatives in the compiled "
        "`RideEvaluator` kernels and hands them to CasADi as a Callback; `woodbury` builds the same "
        "update as CasADi expressions (the default before), run here with the fastest driver.",
        "",
        "| driver | formulation | state | parallel | wall (s) | build (s) | sum of start times (s) | "
        "DE wall / this | objective | vs DE |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|",
        *driver_lines,
        "",
        f"Fastest cold driver: {best_driver.driver} ({best_driver.formulation}), {best_driver.wall_time_s:.2f} s = 1/{de_t / best_driver.wall_time_s:.1f} "
        f"of differential evolution's {de_t:.2f} s (goal 1/10 at an equal or better objective: "
        f"{'met' if de_t / best_driver.wall_time_s >= 10 and best_driver.objective <= de_obj * (1 + 1e-9) else 'not met'}). "
        "GIL: a pure-Python thread ran at " + ", ".join(
            f"{g:.2f} ({f}; {'released' if g > 0.2 else 'held'})" for f, g in gil.items())
        + " of its solo rate during an nlpsol call (near 0 would mean held throughout; the "
        "evaluator's Callback takes the GIL for its Python part, its kernels release it).",
        "",
        f"NLP: {nlp.message}",
        "",
        f"Best NLP objective {nlp_best:.6g} m/s^2 against baseline {base['objective']:.6g} "
        f"({100 * (nlp_best / base['objective'] - 1):+.1f} %).",
        "",
        "## Parameters",
        "",
        markdown_table(params),
        "",
        "## Weighted RMS acceleration a_w (scenario-weighted) and ISO 2631-1 Annex C comfort",
        "",
        "Comfort labels apply where a person sits, the seat (ISO 2631-1 clause 5.3); elsewhere "
        "a_w is a figure to compare designs by.",
        "",
        markdown_table(aw),
        "",
        f"## Constraint margins (relative; >= 0 satisfied; binding: margin <= {BINDING_TOL:g})",
        "",
        markdown_table(margins),
        "",
        f"Binding at the optimum: {', '.join(margins.loc[margins['binding'], 'constraint']) or 'none'}.",
        "",
        f"NLP starts (`nlp/history.csv`): statuses {h['status'].value_counts().to_dict()}, objectives "
        f"{h['objective'].min():.6g}-{h['objective'].max():.6g} m/s^2, {int(h['iterations'].sum())} iterations.",
        "",
        f"Total wall time {wall:.1f} s.",
        "",
    ]
    (out / "comparison.md").write_text("\n".join(md))
    summary = {"quick": quick, "baseline_objective": base["objective"], "nlp_objective": nlp.best.objective,
               "nlp_single_start_objective": nlp1.best.objective, "de_objective": de_obj,
               "grid_objective": grid["metrics"]["objective"], "nlp_wall_time_s": nlp.wall_time_s,
               "nlp_single_start_wall_time_s": nlp1.wall_time_s, "de_wall_time_s": de_t,
               "grid_wall_time_s": grid["wall_time_s"], "de_evaluations": de["evaluations"],
               "grid_evaluations": grid["evaluations"], "nlp_build_time_s": nlp1.info["build_time_s"],
               "binding": list(margins.loc[margins["binding"], "constraint"]), "target": target,
               "de_x": dict(zip(problem.names, map(float, de["x"]))),
               "grid_x": dict(zip(problem.names, map(float, grid["x"]))), "nlp_x": nlp.best.x,
               "gil_free_fraction": gil, "multistart": drivers.to_dict(orient="records")}
    write_provenance(out, config=problem.to_config(), wall_time_s=wall, study="optimise_casadi",
                     arguments=vars(args) | {"out": str(out)}, loadavg_start=load_start, loadavg_end=load_end,
                     summary=summary)
    return summary


if __name__ == "__main__":
    summary = main(sys.argv[1:])
    print(summary["target"])
