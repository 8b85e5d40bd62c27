"""Robust design: the ride NLP over a fixed sample of uncertain vehicles.

Sample-average approximation (SAA; Shapiro, Dentcheva and Ruszczynski, *Lectures on
Stochastic Programming*, 2009, ch. 5): the expectation of the objective J(x, xi) over the
uncertain parameters xi is replaced by its average over a fixed sample xi_1..xi_N, so the
robust problem is a deterministic NLP

    minimise   R(x) = mean_i J_i(x)  [+ k std_i J_i(x)]
    subject to g_i(x) >= 0 for every sample i   (or for a stated fraction, see below),

with J_i, g_i the nominal objective and margins of sample i's vehicles. Each sample is
one :class:`truckride.search.nlp.RideNLP` (its own vehicles, the same variables, scenarios and
constraints), composed through its public CasADi functions: ``function_unit`` for the
values and ``gradient_function()`` for the derivatives, so the robust problem has the
nominal one's analytic derivatives, chained by

    dR/du = sum_i (dR/dJ_i) dJ_i/du,   dR/dJ_i = 1/N + k (J_i - mean) / ((N - 1) std)

(std with N - 1 degrees of freedom, as ``numpy.std(ddof=1)``).

A fraction p < 1 of the samples: the sample chance constraint "g_i >= 0 for at least
p N samples" counts samples, which is discontinuous in x. It is replaced by its tightest
convex conservative approximation, the conditional value at risk (Nemirovski and Shapiro,
SIAM J. Optim. 17(4), 2006; Rockafellar and Uryasev, J. Risk 2, 2000): with alpha = 1 - p,

    CVaR_alpha(-g) <= 0   <=>   exists t:  t + 1/(alpha N) sum_i max(0, -g_i - t) <= 0,

smooth with slacks s_i >= 0, s_i >= -g_i - t, one t per constraint (the set is the same).
CVaR <= 0 implies that at most alpha N samples violate the constraint, and, since it
bounds the mean of the worst alpha share of the violations, how far they break it. So the
design meets the constraint on at least the stated fraction of the sample (usually more:
the approximation is conservative); with p = 1 it is the every-sample constraint.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np
import pandas as pd

from truckride.search.candidate import Candidate, best_index
from truckride.problem.design import DesignProblem
from truckride.errors import ParameterError, unknown_name_error
from truckride.problem.margins import FEASIBILITY_TOL
from truckride.search.nlp import CONSTRAINT_BACKOFF, CONVERGED, RideNLP, solver_options
from truckride.provenance import write_json
from truckride.runlock import to_csv_atomic
from truckride.problem.uncertainty import Uncertainty

#: The source every robust candidate carries.
SOURCE = "robust"
STATISTICS = ("mean", "mean_std")
ROBUST_KEYS = ("enabled", "statistic", "k", "fraction", "max_iter", "n_starts", "seed")
ROBUST_DEFAULTS = {"enabled": True, "statistic": "mean", "k": 1.0, "fraction": 1.0, "max_iter": 200,
                   "n_starts": 2, "seed": 0}
#: Box of the CVaR auxiliaries t and s (relative margins: a violation of 10 limits is far
#: outside any design of interest, and a bounded box keeps IPOPT's scaling sane).
AUX_BOUND = 10.0


def sample_problems(problem: DesignProblem, uncertainty: Uncertainty, samples: pd.DataFrame) -> list[DesignProblem]:
    """One design problem per sample row: the same variables, scenarios, objective and
    constraints on the sample's vehicles (each load case with the distributions that apply to it).

    Raises
    ------
    ParameterError
        If an uncertain parameter is a design variable (the design sets it, so it cannot
        also be uncertain; express wear of a tuned damper as a constraint margin instead)
        or a sample breaks the vehicle's validation.
    """
    for name in uncertainty.names:
        if name in problem.names:
            raise ParameterError("uncertainty parameter", name, "must not be a design variable (the design "
                                 "sets it); uncertain parameters are the vehicle's others, e.g. "
                                 "'steer.tire_stiffness' or 'trailer_frame.mass'")
    uncertainty.check(problem.base_vehicle, problem.load_cases)
    out = []
    for _, row in samples.iterrows():
        cases = {lc: uncertainty.apply(v, row, lc) for lc, v in problem.load_cases.items()}
        out.append(DesignProblem(problem.variables, problem.scenarios, problem.objective, problem.constraints,
                                 cases, problem.frequencies, rate_laws=problem.rate_laws))
    return out


def evaluate_samples(problems: list[DesignProblem], designs: dict, samples: pd.DataFrame | None = None,
                     extra=None) -> pd.DataFrame:
    """NumPy metrics of every design on every sample problem, one row per (sample, design).

    ``designs``: label -> design (dict or array). ``extra(problem, table)`` may add columns.
    """
    labels = list(designs)
    rows = []
    for i, p in enumerate(problems):
        X = np.vstack([p.as_array(designs[d]) for d in labels])
        ev = p.evaluate_batch(X)
        ev.insert(0, "design", labels)
        ev.insert(0, "sample", i)
        if extra is not None:
            ev = extra(p, ev)
        if samples is not None:
            for name in samples.columns:
                ev[f"param.{name}"] = float(samples.iloc[i][name])
        rows.append(ev)
    return pd.concat(rows, ignore_index=True)


class RobustNLP:
    """The robust NLP: one :class:`RideNLP` block per sample in one CasADi problem.

    Parameters
    ----------
    problems : list of DesignProblem
        The sample problems (:func:`sample_problems`); the same variables in each.
    statistic : {"mean", "mean_std"}
        Minimise the sample mean of the objective, or mean + k std.
    k : float
        Weight of the standard deviation (>= 0).
    fraction : float
        Share of the samples on which every constraint must hold, in (0, 1]; 1 is every
        sample, below 1 the CVaR approximation of the module docstring.
    **nlp_options
        Passed to each :class:`RideNLP` (formulation, derivatives, linear_solver, upper_bounds).

    Attributes
    ----------
    nlps : list of RideNLP
    n_samples : int
    n_aux : int
        Auxiliary variables (t and s of the CVaR constraints; 0 with fraction 1).
    constraint_names : list of str
        ``<g name>#<sample>`` per sample block, or ``cvar.<g name>`` and the slack rows.
    function : casadi.Function
        ``[statistic, J (N), G (N * m)] = function(x)`` with x in the variables' units: the
        per-sample objectives and g stacked sample-major.
    unit_gradient : casadi.Function
        ``[statistic, d statistic/dz, G, dG/du] = unit_gradient(z)`` on the solver's variables
        z = [u; t; s] (u the unit-cube design): what IPOPT gets, for checks.
    build_time_s : float
    """

    def __init__(self, problems: list[DesignProblem], statistic: str = "mean", k: float = 1.0,
                 fraction: float = 1.0, **nlp_options):
        """Builds one RideNLP per sample and the SAA statistic and (with ``fraction < 1``) the CVaR
        rows over them; long because the auxiliary variables and their bounds are built together."""
        t0 = time.perf_counter()
        if not problems:
            raise ParameterError("samples", 0, "the robust NLP needs at least one sample")
        if statistic not in STATISTICS:
            raise unknown_name_error("search.robust.statistic", statistic, STATISTICS)
        if isinstance(k, bool) or not isinstance(k, (int, float)) or not math.isfinite(k) or k < 0:
            raise ParameterError("search.robust.k", k, "a finite number >= 0")
        if isinstance(fraction, bool) or not isinstance(fraction, (int, float)) or not 0 < fraction <= 1:
            raise ParameterError("search.robust.fraction", fraction, "a share of the samples in (0, 1]")
        if statistic == "mean_std" and len(problems) < 2:
            raise ParameterError("samples", len(problems), "mean + k std needs at least 2 samples")
        self.problems = problems
        self.problem = problems[0]
        self.statistic, self.k, self.fraction = statistic, float(k), float(fraction)
        self.nlps = [RideNLP(p, **nlp_options) for p in problems]
        names0 = self.nlps[0].constraint_names
        for i, nlp in enumerate(self.nlps):
            if nlp.constraint_names != names0:
                raise ParameterError(f"sample {i}", "constraints", "every sample must have the same constraints")
        N, n, m = len(problems), len(problems[0].variables), len(names0)
        self.n_samples, self.m = N, m
        self.n_aux = 0 if fraction >= 1 else m + N * m
        self._n = n
        z = ca.MX.sym("z", n + self.n_aux)          # [u; t; s]: unit design, CVaR auxiliaries
        u = z[:n]
        grads = [nlp.gradient_function() for nlp in self.nlps]
        parts = [gf(u) for gf in grads]                                  # [J, g, dJ/du, dg/du]
        Jv = ca.vertcat(*[p[0] for p in parts])
        Gv = ca.vertcat(*[p[1] for p in parts])
        dJ = ca.horzcat(*[p[2] for p in parts]).T                         # (N, n)
        dG = ca.vertcat(*[p[3] for p in parts])                           # (N m, n)
        Js = ca.MX.sym("J", N)
        stat = self._statistic(Js)
        R, dR_dJ = ca.Function("dstat", [Js], [stat, ca.jacobian(stat, Js)])(Jv)
        grad = ca.mtimes(dR_dJ, dJ).T
        if self.n_aux:
            alpha = 1.0 - fraction
            t, s = z[n:n + m], z[n + m:]
            S = ca.reshape(s, m, N)                                       # column i: sample i
            Gm = ca.reshape(Gv, m, N)
            rows = Gm + S + ca.repmat(t, 1, N)                            # s_i + g_i + t >= 0
            cvar = -t - ca.sum2(S) / (alpha * N)                          # t + tail mean of s <= 0
            g_expr = ca.vertcat(ca.reshape(rows, N * m, 1), cvar)
            # Jacobian: d rows/du = dG, d rows/dt = I (tiled), d rows/ds = I; d cvar/dt = -I, /ds = -1/(alpha N).
            Jt = ca.DM(np.vstack([np.tile(np.eye(m), (N, 1)), -np.eye(m)]))
            Jsl = ca.DM(np.vstack([np.eye(N * m), -np.tile(np.eye(m), (1, N)) / (alpha * N)]))
            jac = ca.horzcat(ca.vertcat(dG, ca.DM.zeros(m, n)), Jt, Jsl)
            grad = ca.vertcat(grad, ca.DM.zeros(self.n_aux, 1))
            self.constraint_names = [f"{nm}#{i}" for i in range(N) for nm in names0] + \
                                    [f"cvar.{nm}" for nm in names0]
        else:
            g_expr, jac = Gv, dG
            self.constraint_names = [f"{nm}#{i}" for i in range(N) for nm in names0]
        # IPOPT evaluates f and g from the per-sample function_unit calls, derivatives from
        # the per-sample analytic gradient functions.
        calls = [nlp.function_unit(u) for nlp in self.nlps]
        Jf = ca.vertcat(*[c[0] for c in calls])
        Gf = ca.vertcat(*[c[1] for c in calls])
        if self.n_aux:
            rows_f = ca.reshape(Gf, m, N) + S + ca.repmat(t, 1, N)
            g_plain = ca.vertcat(ca.reshape(rows_f, N * m, 1), cvar)
        else:
            g_plain = Gf
        zp = ca.MX.sym("p", 0, 1)
        self._z, self._f, self._g = z, self._statistic(Jf), g_plain
        self._grad_f = ca.Function("grad_f", [z, zp], [R, grad], ["x", "p"], ["f", "grad_f_x"])
        self._jac_g = ca.Function("jac_g", [z, zp], [g_expr, jac], ["x", "p"], ["g", "jac_g_x"])
        self.unit_gradient = ca.Function("robust_grad", [z], [R, grad, Gv, dG])
        x = ca.MX.sym("x", n)
        vals = [nlp.function(x) for nlp in self.nlps]
        Jx = ca.vertcat(*[v[0] for v in vals])
        self.function = ca.Function("robust", [x], [self._statistic(Jx), Jx, ca.vertcat(*[v[1] for v in vals])],
                                    ["x"], ["statistic", "J", "g"])
        self.build_time_s = time.perf_counter() - t0

    def _statistic(self, J):
        N = J.shape[0]
        mean = ca.sum1(J) / N
        if self.statistic == "mean":
            return mean
        return mean + self.k * ca.sqrt(ca.sumsqr(J - mean) / (N - 1))

    def statistic_of(self, J) -> float:
        """The statistic of per-sample objectives (NumPy): mean or mean + k std (ddof 1)."""
        J = np.asarray(J, dtype=float)
        return float(J.mean() + (self.k * J.std(ddof=1) if self.statistic == "mean_std" else 0.0))

    def casadi_values(self, design) -> dict:
        """The CasADi problem's values at a design: ``statistic``, per-sample ``J`` (array) and ``g`` (DataFrame, samples x g names)."""
        R, J, G = self.function(self.problem.as_array(design))
        g = pd.DataFrame(np.asarray(G).reshape(self.n_samples, self.m), columns=self.nlps[0].constraint_names)
        return {"statistic": float(R), "J": np.asarray(J).ravel(), "g": g}

    def solver(self, max_iter: int = 200, tol: float = 1e-8, ipopt_options: dict | None = None):
        """IPOPT on z = [u; t; s] with the composed analytic gradient and Jacobian."""
        opts = solver_options(max_iter, tol, ipopt_options)
        opts.setdefault("grad_f", self._grad_f)
        opts.setdefault("jac_g", self._jac_g)
        return ca.nlpsol("truckride_robust", "ipopt", {"x": self._z, "f": self._f, "g": self._g}, opts)

    def start(self, u0: np.ndarray) -> np.ndarray:
        """A start z0 for unit design u0: t and s where the CVaR rows hold at u0."""
        if not self.n_aux:
            return np.asarray(u0, dtype=float)
        z0 = np.concatenate([u0, np.zeros(self.n_aux)])
        G = np.asarray(self.unit_gradient(z0)[2]).reshape(self.n_samples, self.m)
        t = np.clip(-np.min(G, axis=0), -AUX_BOUND, AUX_BOUND)      # s = 0 satisfies s + g + t >= 0
        s = np.clip(-(G + t[None]), 0.0, AUX_BOUND).ravel()
        return np.concatenate([u0, t, s])

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.concatenate([np.zeros(self._n), -AUX_BOUND * np.ones(self.m) if self.n_aux else [],
                             np.zeros(self.n_aux - self.m) if self.n_aux else []])
        hi = np.concatenate([np.ones(self._n), AUX_BOUND * np.ones(self.n_aux)])
        return lo, hi


@dataclass
class RobustResult:
    """Outcome of :func:`optimise_robust`.

    Attributes
    ----------
    best : Candidate
        The robust design (``candidate.best_index``: ends meeting the constraints on
        ``fraction`` of the samples first, converged ones preferred, least statistic; else the
        largest satisfied fraction), source ``"robust"``; its metrics are the ``objective``
        (the statistic) and ``satisfied_fraction``.
    candidates : list of Candidate
        Every start's end point.
    statistic : float
        NumPy-evaluated SAA statistic at ``x`` over the optimisation sample.
    samples : pandas.DataFrame
        Per-sample NumPy metrics of the robust design (``evaluate_samples``).
    satisfied_fraction : float
        Share of the samples on which every margin is >= -FEASIBILITY_TOL.
    status, iterations, wall_time_s, build_time_s, success, message
    history : pandas.DataFrame
        One row per start.
    info : dict
    """

    best: Candidate
    candidates: list
    statistic: float
    samples: pd.DataFrame
    satisfied_fraction: float
    status: str
    iterations: int
    wall_time_s: float
    build_time_s: float
    success: bool
    message: str
    history: pd.DataFrame
    info: dict = field(default_factory=dict)

    def to_pandas(self) -> pd.DataFrame:
        """The history: one row per start."""
        return self.history

    def save(self, out_dir, per_sample: pd.DataFrame | None = None, summary: pd.DataFrame | None = None) -> Path:
        """Write ``robust.json``, ``samples.csv``, ``history.csv`` and the held-out tables
        (``holdout.csv``, ``holdout_summary.csv``: :func:`compare_on_holdout`)."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "robust.json", self.to_dict())
        to_csv_atomic(self.samples, out / "samples.csv", index=False)
        to_csv_atomic(self.history, out / "history.csv", index=False)
        if per_sample is not None:
            to_csv_atomic(per_sample, out / "holdout.csv", index=False)
        if summary is not None:
            to_csv_atomic(summary, out / "holdout_summary.csv", index=False)
        return out

    def to_dict(self) -> dict:
        return {"x": self.best.x, "statistic": self.statistic, "satisfied_fraction": self.satisfied_fraction,
                "status": self.status, "iterations": self.iterations, "wall_time_s": self.wall_time_s,
                "build_time_s": self.build_time_s, "success": self.success, "message": self.message,
                "info": self.info}


def optimise_robust(problem: DesignProblem, uncertainty: Uncertainty, statistic: str = "mean", k: float = 1.0,
                    fraction: float = 1.0, starts=None, max_iter: int = 200, tol: float = 1e-8,
                    ipopt_options: dict | None = None, samples: pd.DataFrame | None = None,
                    **nlp_options) -> RobustResult:
    """Minimise the SAA statistic over ``uncertainty``'s sample (``n_samples``, ``seed``).

    Parameters
    ----------
    problem : DesignProblem
        The nominal problem (variables non-tyre elements' k or c).
    uncertainty : Uncertainty
    statistic, k, fraction : see :class:`RobustNLP`
    starts : array_like (n, n_var), optional
        Start designs (variable units); default the baseline. The nominal optimum is a good one.
    max_iter, tol, ipopt_options : IPOPT settings (:func:`truckride.search.nlp.solver_options`).
    samples : DataFrame, optional
        A given sample (as from ``uncertainty.sample()``) instead of drawing one.

    Returns
    -------
    RobustResult
        The best start's design, NumPy re-evaluated on every sample. Feasible means every
        constraint holds on at least ``fraction`` of the samples.
    """
    t0 = time.perf_counter()
    samples = uncertainty.sample() if samples is None else samples
    problems = sample_problems(problem, uncertainty, samples)
    rnlp = RobustNLP(problems, statistic, k, fraction, **nlp_options)
    solver = rnlp.solver(max_iter, tol, ipopt_options)
    X0 = np.atleast_2d(problem.baseline() if starts is None else np.asarray(starts, dtype=float))
    problem.check_bounds(X0)
    lo, hi = rnlp.bounds()
    n_g = len(rnlp.constraint_names)
    lbg = np.full(n_g, CONSTRAINT_BACKOFF)
    if rnlp.n_aux:
        lbg[:] = 0.0           # slack rows and the CVaR row: the backoff sits in the per-sample margin only
        lbg[:rnlp.n_samples * rnlp.m] = CONSTRAINT_BACKOFF
    runs = []
    for i, x0 in enumerate(X0):
        u0 = np.array([v.to_unit(x0[j]) for j, v in enumerate(problem.variables)], dtype=float)
        ts = time.perf_counter()
        sol = solver(x0=rnlp.start(np.clip(u0, 0, 1)), lbx=lo, ubx=hi, lbg=lbg, ubg=math.inf)
        st = solver.stats()
        uz = np.clip(np.asarray(sol["x"]).ravel()[:len(problem.variables)], 0.0, 1.0)
        x = np.array([v.from_unit(uz[j]) for j, v in enumerate(problem.variables)], dtype=float)
        runs.append({"start": i, **{f"start.{n}": x0[j] for j, n in enumerate(problem.names)},
                     **{f"end.{n}": x[j] for j, n in enumerate(problem.names)},
                     "nlp_statistic": float(sol["f"]), "status": str(st.get("return_status", "unknown")),
                     "iterations": int(st.get("iter_count", 0)), "time_s": time.perf_counter() - ts,
                     "x": x})
    # NumPy re-evaluation of every end point on every sample.
    for r in runs:
        ev = evaluate_samples(problems, {"robust": r["x"]})
        J = ev["objective"].to_numpy(float)
        r["statistic"] = rnlp.statistic_of(J)
        r["satisfied_fraction"] = float((ev["min_margin"] >= -FEASIBILITY_TOL).mean())
        r["feasible"] = _meets_fraction(ev, fraction)
        r["converged"] = r["status"] in CONVERGED
        r["_ev"] = ev
    candidates = [Candidate(dict(zip(problem.names, r["x"])),
                            {"objective": r["statistic"], "satisfied_fraction": r["satisfied_fraction"]},
                            SOURCE, feasible=r["feasible"]) for r in runs]
    i_best = best_index([r["statistic"] for r in runs], [r["satisfied_fraction"] for r in runs],
                        [r["feasible"] for r in runs], preferred=[r["converged"] for r in runs])
    best = runs[i_best]
    history = pd.DataFrame([{k_: v for k_, v in r.items() if k_ not in ("x", "_ev")} for r in runs])
    success = bool(best["feasible"] and best["converged"])
    what = "mean" if statistic == "mean" else f"mean + {k:g} std"
    message = (f"robust NLP over {rnlp.n_samples} samples ({what} of the objective, constraints on "
               f"{'every sample' if fraction >= 1 else f'{100 * fraction:g} % of the samples (CVaR)'}): "
               f"statistic {best['statistic']:.6g} m/s^2, status {best['status']}, {best['iterations']} "
               f"iterations, constraints met on {100 * best['satisfied_fraction']:.1f} % of the samples")
    return RobustResult(best=candidates[i_best], candidates=candidates, statistic=float(best["statistic"]), samples=best["_ev"],
                        satisfied_fraction=float(best["satisfied_fraction"]), status=best["status"],
                        iterations=int(best["iterations"]), wall_time_s=time.perf_counter() - t0,
                        build_time_s=rnlp.build_time_s, success=success, message=message, history=history,
                        info={"statistic": statistic, "k": k, "fraction": fraction, "n_samples": rnlp.n_samples,
                              "n_aux": rnlp.n_aux, "max_iter": max_iter, "tol": tol,
                              "uncertainty": {"method": uncertainty.method, "seed": uncertainty.seed,
                                              "parameters": uncertainty.names}})


def _meets_fraction(ev: pd.DataFrame, fraction: float) -> bool:
    """Every margin holds on at least ``fraction`` of the samples (NumPy evaluation)."""
    margins = ev[[c for c in ev.columns if c.startswith("margin.")]].to_numpy(float)
    share = (margins >= -FEASIBILITY_TOL).mean(axis=0)
    return bool(np.all(share >= fraction - 1e-12))


def compare_on_holdout(problem: DesignProblem, uncertainty: Uncertainty, designs: dict,
                       n: int | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The designs on a fresh sample (``uncertainty.holdout``: ``n_holdout`` points, seed + 1).

    Returns
    -------
    per_sample : DataFrame
        One row per (sample, design): ``objective``, ``aw.seat``, ``min_margin``, ``feasible``,
        ``binding`` and the sampled ``param.<name>`` values.
    summary : DataFrame
        Per design: mean, std, 5th/50th/95th percentile and worst (largest) ``aw.seat`` and
        objective, ``violation_rate`` (share of samples with a margin < -FEASIBILITY_TOL)
        and the constraint violated most often.
    """
    held = uncertainty.holdout(n)
    problems = sample_problems(problem, uncertainty, held)
    per = evaluate_samples(problems, designs, held)
    per["feasible"] = per["min_margin"] >= -FEASIBILITY_TOL
    keep = ["sample", "design", "objective", "aw.seat", "min_margin", "feasible", "binding"]
    per = per[keep + [c for c in per.columns if c.startswith(("param.", "margin."))]]
    rows = []
    for d, grp in per.groupby("design", sort=False):
        row = {"design": d, "n_samples": len(grp)}
        for col in ("aw.seat", "objective"):
            v = grp[col].to_numpy(float)
            row.update({f"{col}.mean": v.mean(), f"{col}.std": v.std(ddof=1) if len(v) > 1 else 0.0,
                        f"{col}.p05": np.percentile(v, 5), f"{col}.p50": np.percentile(v, 50),
                        f"{col}.p95": np.percentile(v, 95), f"{col}.worst": v.max()})
        bad = grp[~grp["feasible"]]
        row["violation_rate"] = len(bad) / len(grp)
        row["most_violated"] = bad["binding"].mode().iloc[0] if len(bad) else ""
        row["min_margin.worst"] = float(grp["min_margin"].min())
        rows.append(row)
    return per, pd.DataFrame(rows)
