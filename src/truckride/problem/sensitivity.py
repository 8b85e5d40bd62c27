"""Global sensitivity of the ride: Sobol' indices and Morris screening (SALib).

Variance-based indices (Sobol', Math. Comput. Simul. 55, 2001): the first-order index
S_i = V[E(Y | X_i)] / V(Y) is the share of the output's variance that X_i explains alone,
the total index ST_i = E[V(Y | X_~i)] / V(Y) its share with every interaction. They are
estimated by SALib (Herman and Usher, JOSS 2(9), 2017) from a Saltelli sample of
N (d + 2) points (Saltelli et al., Comput. Phys. Commun. 181, 2010: the estimators of
S_i and ST_i, Jansen's for ST_i), with bootstrap confidence intervals. The Morris method
(Morris, Technometrics 33, 1991; mu* of Campolongo, Cariboni and Saltelli, Environ. Model.
Softw. 22, 2007) screens with r (d + 1) evaluations.

Inputs are sampled on the unit cube and mapped through each parameter's distribution
(:class:`truckride.problem.uncertainty.Distribution`, its truncated inverse CDF), so a uniform
range and a stated distribution go through the same path; the indices are those of the
stated distributions.

Which parameters explain 90 % of the variance: the variance the set A explains, its closed
index S_A^c = V[E(Y | X_A)] / V(Y), equals 1 - ST_~A, and ST_~A <= sum_{i not in A} ST_i (a
total index counts each interaction term it takes part in; the sum counts shared ones
repeatedly). So A explains at least 1 - sum_{i not in A} ST_i: the list named is the
shortest head of the ST ranking whose remaining totals add up to <= 10 %.
"""
from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd

from truckride.runlock import to_csv_atomic
from truckride.problem.design import DesignProblem, Variable
from truckride.errors import ParameterError, unknown_name_error
from truckride.problem.uncertainty import Distribution, Uncertainty

SENSITIVITY_KEYS = ("enabled", "parameters", "all_factor", "n_base", "n_jobs", "seed", "morris_trajectories", "morris_levels",
                    "num_resamples", "conf_level", "active_tol", "outputs")
SENSITIVITY_DEFAULTS = {"enabled": True, "parameters": None, "all_factor": 0.2, "n_base": 1024, "n_jobs": 1,
                        "seed": 0, "morris_trajectories": 20, "morris_levels": 4, "num_resamples": 100, "conf_level": 0.95, "active_tol": 0.05,
                        "outputs": None}
#: Units of the parameters ``parameters = "all"`` takes (masses, inertias, rates): each
#: gets a uniform spread of +-``all_factor`` about the vehicle's value. Positions and the
#: beaming frequency are left out: a relative spread of a position measured from the steer
#: axle has no physical meaning, and shifting one can break the vehicle's geometry checks.
ALL_UNITS = ("kg", "kg m^2", "N/m", "N s/m")
#: Share of the variance the named parameters must explain at least.
EXPLAINED_SHARE = 0.9


def _salib_problem(d: int, names) -> dict:
    return {"num_vars": d, "names": list(names), "bounds": [[0.0, 1.0]] * d}


def saltelli_unit(d: int, n_base: int, seed: int = 0) -> np.ndarray:
    """The Saltelli sample, N (d + 2) unit-cube points (first order and total, no second order)."""
    from SALib.sample import sobol as sobol_sample
    _check_int("n_base", n_base, 2)
    if n_base & (n_base - 1):
        raise ParameterError("sensitivity.n_base", n_base, "a power of 2 (Sobol' sequences are balanced there)")
    return sobol_sample.sample(_salib_problem(d, [f"x{i}" for i in range(d)]), n_base, calc_second_order=False,
                               scramble=True, seed=seed)


def _check_int(name, value, lo):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ParameterError(f"sensitivity.{name}", value, f"an integer >= {lo}")


def sobol_indices(Y: pd.DataFrame, names, num_resamples: int = 100, conf_level: float = 0.95,
                  seed: int = 0) -> pd.DataFrame:
    """First-order and total Sobol' indices of every column of Y (rows: the Saltelli sample).

    Returns
    -------
    DataFrame
        One row per (output, parameter): ``S1``, ``S1_conf``, ``ST``, ``ST_conf`` (half-widths
        of the bootstrap interval at ``conf_level``), ``rank`` (by ST), ``explains_90``.
        An output with zero variance gets NaN indices (nothing to apportion).
    """
    from SALib.analyze import sobol as sobol_analyze
    names = list(names)
    prob = _salib_problem(len(names), names)
    out = []
    for col in Y.columns:
        y = Y[col].to_numpy(float)
        if not np.all(np.isfinite(y)):
            raise ParameterError(f"sensitivity output {col}", "non-finite values", "finite outputs")
        if np.ptp(y) <= 1e-14 * max(1.0, np.abs(y).max()):
            res = {k: np.full(len(names), np.nan) for k in ("S1", "S1_conf", "ST", "ST_conf")}
        else:
            # SALib seeds its bootstrap only for a truthy seed ("if seed:"), so seed 0 resampled
            # from NumPy's global state and the intervals changed from run to run: seed the
            # global generator for the call and put it back.
            state = np.random.get_state()
            np.random.seed(seed)
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    res = sobol_analyze.analyze(prob, y, calc_second_order=False, num_resamples=num_resamples,
                                                conf_level=conf_level, seed=seed)
            finally:
                np.random.set_state(state)
        t = pd.DataFrame({"output": col, "parameter": names, "S1": res["S1"], "S1_conf": res["S1_conf"],
                          "ST": res["ST"], "ST_conf": res["ST_conf"]})
        t = t.sort_values("ST", ascending=False, kind="stable").reset_index(drop=True)
        t["rank"] = np.arange(1, len(t) + 1)
        t["explains_90"] = explaining_set_mask(t["ST"].to_numpy(float))
        out.append(t)
    return pd.concat(out, ignore_index=True)


def explaining_set_mask(st_sorted: np.ndarray, share: float = EXPLAINED_SHARE) -> np.ndarray:
    """Mask of the shortest head of a descending ST ranking whose tail totals add up to <= 1 - share.

    Negative estimates (sampling noise about 0) count as 0.
    """
    st = np.clip(np.nan_to_num(np.asarray(st_sorted, dtype=float)), 0.0, None)
    tail = np.concatenate([np.cumsum(st[::-1])[::-1][1:], [0.0]])     # sum of the totals after each
    mask = np.zeros(st.size, dtype=bool)
    if st.size and np.all(np.isfinite(st_sorted)):
        k = int(np.argmax(tail <= 1.0 - share + 1e-12))
        mask[:k + 1] = True
    return mask


def morris_indices(func, distributions, trajectories: int = 20, levels: int = 4, seed: int = 0,
                   conf_level: float = 0.95) -> pd.DataFrame:
    """Morris elementary effects of every output of ``func`` (unit points -> DataFrame).

    Returns one row per (output, parameter): ``mu_star`` (mean |elementary effect|, in the
    output's unit per unit-cube step, i.e. per the parameter's whole probability range),
    ``mu_star_conf``, ``sigma`` (spread: non-linearity or interaction), ``rank``.
    """
    from SALib.analyze import morris as morris_analyze
    from SALib.sample import morris as morris_sample
    _check_int("morris_trajectories", trajectories, 2)
    _check_int("morris_levels", levels, 2)
    names = [d.name for d in distributions]
    prob = _salib_problem(len(names), names)
    U = morris_sample.sample(prob, trajectories, num_levels=levels, seed=seed)
    Y = func(U)
    out = []
    for col in Y.columns:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = morris_analyze.analyze(prob, U, Y[col].to_numpy(float), num_levels=levels,
                                         conf_level=conf_level, seed=seed)
        t = pd.DataFrame({"output": col, "parameter": names, "mu_star": res["mu_star"],
                          "mu_star_conf": res["mu_star_conf"], "sigma": res["sigma"]})
        t = t.sort_values("mu_star", ascending=False, kind="stable").reset_index(drop=True)
        t["rank"] = np.arange(1, len(t) + 1)
        out.append(t)
    return pd.concat(out, ignore_index=True)


# --------------------------------------------------------------------------- the vehicle
@dataclass
class VehicleFunction:
    """Outputs of the design problem as functions of uncertain parameters, at one design.

    Parameters
    ----------
    problem : DesignProblem
    design : array_like
        The design the other parameters sit at.
    distributions : list of Distribution
    mission : truckride.problem.exposure.Mission, optional
        Adds the output ``aw_mission`` (the seat's energy-equivalent a_w over the mission).
    margins : list of str, optional
        Margin names to report (``margin.<name>``); default the active ones, those within
        ``active_tol`` of their limit at the design (at least the smallest).
    active_tol : float
    n_jobs : int
        Worker processes (joblib, loky) the sample is split over; 1 evaluates in this process.

    Notes
    -----
    Two paths. *Batched*: every parameter is a non-tyre element's stiffness or damping with
    the same value in every load case, and none is restricted to some load cases; the
    parameters then become the design variables of one problem and ``evaluate_batch``
    takes the whole sample through the Woodbury evaluator. *Per vehicle*: otherwise (masses,
    positions, tyre stiffness, load-case-specific spreads); each sample's vehicles are built
    and evaluated one by one (about 0.1-0.2 s a sample on one core, against ~0.3 ms batched).
    """

    problem: DesignProblem
    design: np.ndarray
    distributions: list
    mission: object = None
    margins: list | None = None
    active_tol: float = 0.05
    force_per_vehicle: bool = False
    n_jobs: int = 1

    def __post_init__(self):
        if isinstance(self.n_jobs, bool) or not isinstance(self.n_jobs, int) or self.n_jobs < 1:
            raise ParameterError("sensitivity.n_jobs", self.n_jobs, "an integer >= 1")
        self.design = self.problem.as_array(self.design)
        self.unc = Uncertainty(tuple(self.distributions), n_samples=1, n_holdout=1)
        base = self.problem.base_vehicle
        self.unc.check(base, self.problem.load_cases)
        self.cases = {lc: self.problem.vehicle(self.design, lc) for lc in self.problem.load_cases}
        scen = list(self.problem.scenarios)
        labels = {s.label for s in scen}
        if self.mission is not None:
            for s in self.mission.scenarios():
                if s.label not in labels:
                    scen.append(type(s)(s.road, s.speed_kmh, s.load_case, 0.0))
                    labels.add(s.label)
        self.scenarios = scen
        self.batched = self._batchable() and not self.force_per_vehicle
        if self.batched:
            variables = []
            for d in self.distributions:
                lo, hi = d.support()
                ref = base.get(d.name) if d.relative else 1.0
                lo, hi = lo * ref, hi * ref
                pad = 1e-9 * max(abs(lo), abs(hi))
                variables.append(Variable(d.name, lo - pad, hi + pad, "linear", 1))
            self.eval_problem = DesignProblem(variables, scen, self.problem.objective, self.problem.constraints,
                                              self.cases, self.problem.frequencies,
                                              rate_laws=self.problem.rate_laws)
        # Per vehicle, a parameter that is also a design variable is set through the design
        # (the design applies to every load case); its bounds widened to the parameter's range.
        self._design_vars = []
        for v in self.problem.variables:
            d = next((d for d in self.distributions if d.name == v.name), None)
            if d is not None:
                ref = max(abs(c.get(v.name)) for c in self.cases.values()) if d.relative else 1.0
                lo, hi = (x * ref for x in d.support())
                v = Variable(v.name, min(v.lower, lo * (1 - 1e-9)), max(v.upper, hi * (1 + 1e-9)), "linear", 1)
            self._design_vars.append(v)
        ref_row = self._evaluate_rows(None)
        if self.margins is None:
            m = {c[len("margin."):]: float(ref_row[c].iloc[0]) for c in ref_row.columns if c.startswith("margin.")}
            smallest = min(m, key=m.get)
            self.margins = sorted(n for n, v in m.items() if v <= self.active_tol or n == smallest)
        self.reference = self._outputs(ref_row).iloc[0]

    def _batchable(self) -> bool:
        model = self.problem.base_model(self.problem.first_load_case)
        by_name = {}
        for e in model.elements:
            if e.kind in ("tire", "beaming"):
                continue
            by_name[e.stiffness_name] = by_name[e.damping_name] = True
        for d in self.distributions:
            if d.name not in by_name or d.load_cases is not None:
                return False
            if len({v.get(d.name) for v in self.cases.values()}) > 1:
                return False
        return True

    def _evaluate_rows(self, values: pd.DataFrame | None) -> pd.DataFrame:
        """evaluate_batch rows with the problem's scenario set (mission legs included)."""
        if values is None:      # the design itself
            p = DesignProblem(self.problem.variables, self.scenarios, self.problem.objective,
                              self.problem.constraints, self.problem.load_cases, self.problem.frequencies,
                              rate_laws=self.problem.rate_laws)
            return p.evaluate_batch(self.design[None])
        if self.batched:        # one value for every load case (checked): scale by the first
            base = next(iter(self.cases.values()))
            X = np.column_stack([values[d.name].to_numpy(float) * (base.get(d.name) if d.relative else 1.0)
                                 for d in self.distributions])
            return self.eval_problem.evaluate_batch(X)
        rows = []
        first = next(iter(self.cases.values()))
        for _, row in values.iterrows():
            cases = {lc: self._apply(v, row, lc) for lc, v in self.cases.items()}
            p = DesignProblem(self._design_vars, self.scenarios, self.problem.objective,
                              self.problem.constraints, cases, self.problem.frequencies,
                              rate_laws=self.problem.rate_laws)
            x = np.array([self._apply(first, row, None).get(n) for n in self.problem.names])
            rows.append(p.evaluate_batch(x[None]))
        return pd.concat(rows, ignore_index=True)

    def _apply(self, vehicle, row, lc):
        changes = {}
        for d in self.distributions:
            if d.load_cases is not None and lc not in d.load_cases:
                continue
            v = float(row[d.name])
            changes[d.name] = v * vehicle.get(d.name) if d.relative else v
        return vehicle.replace(changes)

    def values(self, U: np.ndarray) -> pd.DataFrame:
        """Parameter values (factors for relative ones) at unit points U."""
        U = np.atleast_2d(U)
        return pd.DataFrame({d.name: d.ppf(U[:, j]) for j, d in enumerate(self.distributions)})

    def _outputs(self, ev: pd.DataFrame) -> pd.DataFrame:
        scen = self.problem.scenarios
        w = np.array([s.weight for s in scen])
        aw = np.column_stack([ev[f"aw.seat@{s.label}"] for s in scen])
        out = {"aw.seat": np.sqrt(aw**2 @ w / w.sum())}
        if self.mission is not None:
            from truckride.problem.exposure import energy_equivalent
            legs = self.mission.scenarios()
            out["aw_mission"] = energy_equivalent(np.column_stack([ev[f"aw.seat@{s.label}"] for s in legs]),
                                                  [s.weight for s in legs])
        labels = [s.label for s in scen]
        for name in self.margins:
            per = [f"scenario_margin.{name}@{lab}" for lab in labels if f"scenario_margin.{name}@{lab}" in ev]
            out[f"margin.{name}"] = ev[per].min(axis=1).to_numpy() if per else ev[f"margin.{name}"].to_numpy()
        return pd.DataFrame(out)

    def __call__(self, U: np.ndarray) -> pd.DataFrame:
        """Outputs at unit-cube points U (rows), split over ``n_jobs`` workers."""
        U = np.atleast_2d(U)
        if self.n_jobs == 1 or len(U) < 2 * self.n_jobs:
            return self._outputs(self._evaluate_rows(self.values(U)))
        from joblib import Parallel, delayed
        parts = np.array_split(U, self.n_jobs)
        single = type(self).__new__(type(self))
        single.__dict__.update({**self.__dict__, "n_jobs": 1})
        out = Parallel(n_jobs=self.n_jobs, backend="loky")(delayed(single)(part) for part in parts)
        return pd.concat(out, ignore_index=True)


@dataclass
class SensitivityResult:
    """Sobol' and Morris tables, with run metadata."""

    sobol: pd.DataFrame
    morris: pd.DataFrame | None
    info: dict

    def explaining(self, output: str) -> list[str]:
        """Parameters that together explain >= 90 % of ``output``'s variance (see module docstring)."""
        t = self.sobol[self.sobol["output"] == output]
        return t.loc[t["explains_90"], "parameter"].tolist()

    def save(self, out_dir):
        from pathlib import Path

        from truckride.provenance import write_json
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        to_csv_atomic(self.sobol, out / "sobol.csv", index=False)
        if self.morris is not None:
            to_csv_atomic(self.morris, out / "morris.csv", index=False)
        write_json(out / "sensitivity.json", self.info)
        return out


def analyse(func, distributions, n_base: int = 1024, seed: int = 0, num_resamples: int = 100,
            conf_level: float = 0.95, morris_trajectories: int | None = 20, morris_levels: int = 4) -> SensitivityResult:
    """Sobol' indices (and Morris screening) of ``func``: unit points (n, d) -> DataFrame of outputs.

    The same path serves the vehicle (:class:`VehicleFunction`) and test functions.
    """
    distributions = list(distributions)
    names = [d.name for d in distributions]
    t0 = time.perf_counter()
    U = saltelli_unit(len(names), n_base, seed)
    Y = func(U)
    t_eval = time.perf_counter() - t0
    sob = sobol_indices(Y, names, num_resamples, conf_level, seed)
    t1 = time.perf_counter()
    mor = None
    if morris_trajectories:
        mor = morris_indices(func, distributions, morris_trajectories, morris_levels, seed, conf_level)
    info = {"n_base": n_base, "n_evaluations": int(len(U)), "seed": seed, "parameters": names,
            "outputs": list(Y.columns), "sobol_eval_time_s": t_eval, "sobol_time_s": t1 - t0,
            "morris_time_s": time.perf_counter() - t1, "num_resamples": num_resamples, "conf_level": conf_level,
            "morris_trajectories": morris_trajectories, "morris_levels": morris_levels,
            "explains_90": {o: sob.loc[(sob["output"] == o) & sob["explains_90"], "parameter"].tolist()
                            for o in Y.columns}}
    return SensitivityResult(sob, mor, info)


def ishigami(X: np.ndarray, a: float = 7.0, b: float = 0.1) -> pd.DataFrame:
    """The Ishigami function (Ishigami and Homma, 1990) at points X (n, 3), each in [-pi, pi]."""
    x = np.asarray(X, dtype=float)
    y = np.sin(x[:, 0]) + a * np.sin(x[:, 1]) ** 2 + b * x[:, 2] ** 4 * np.sin(x[:, 0])
    return pd.DataFrame({"y": y})


def ishigami_indices(a: float = 7.0, b: float = 0.1) -> pd.DataFrame:
    """Analytic first-order and total indices of the Ishigami function on [-pi, pi]^3
    (Sobol' and Levitan, Comput. Phys. Commun. 117, 1999; Saltelli et al., *Global
    Sensitivity Analysis: The Primer*, 2008, sec. 4.6)."""
    p4, p8 = math.pi**4, math.pi**8
    v1 = 0.5 * (1 + b * p4 / 5) ** 2
    v2 = a**2 / 8
    v13 = b**2 * p8 * (1 / 18 - 1 / 50)          # = 8 b^2 pi^8 / 225
    v = v1 + v2 + v13
    return pd.DataFrame({"S1": [v1 / v, v2 / v, 0.0], "ST": [(v1 + v13) / v, v2 / v, v13 / v]},
                        index=["x1", "x2", "x3"])


# --------------------------------------------------------------------------- configuration
def all_parameters(vehicle, factor: float = 0.2) -> list[Distribution]:
    """Uniform +-``factor`` relative spreads of every mass, inertia, stiffness and damping
    of ``vehicle`` (``ALL_UNITS``; zero values left out)."""
    if isinstance(factor, bool) or not isinstance(factor, (int, float)) or not 0 < factor < 1:
        raise ParameterError("sensitivity.all_factor", factor, "a relative spread in (0, 1)")
    units = vehicle.units()
    return [Distribution(n, "uniform", {"lower": 1 - factor, "upper": 1 + factor}, relative=True)
            for n in vehicle.parameter_names() if units[n] in ALL_UNITS and vehicle.get(n) != 0]


def parse_config(config: dict | None, uncertainty_cfg: dict | None = None,
                 vehicle=None) -> tuple[dict, list[Distribution]]:
    """Options and distributions of a study's ``[sensitivity]`` table.

    ``parameters`` is a list of ``[[sensitivity.parameters]]`` tables like the uncertainty
    ones (name, distribution, its parameters, relative, bounds), or ``"all"`` (every mass,
    inertia, stiffness and damping of ``vehicle`` at +-``all_factor``, :func:`all_parameters`);
    default the ``[uncertainty]`` parameters.
    """
    config = {} if config is None else config
    if not isinstance(config, dict):
        raise ParameterError("sensitivity", config, "must be a table")
    for key in config:
        if key not in SENSITIVITY_KEYS:
            raise unknown_name_error("sensitivity key", key, SENSITIVITY_KEYS)
    opts = {**SENSITIVITY_DEFAULTS, **config}
    params = opts.pop("parameters")
    if params is None:
        params = (uncertainty_cfg or {}).get("parameters")
    if params == "all":
        from truckride.physics.vehicle import Vehicle
        params = [{"name": d.name, "distribution": "uniform", "lower": d.params["lower"], "upper": d.params["upper"],
                   "relative": True} for d in all_parameters(vehicle or Vehicle.reference(), opts["all_factor"])]
    elif isinstance(params, str):
        raise ParameterError("sensitivity.parameters", params, "a list of tables, or \"all\"")
    opts.pop("all_factor")
    if not params:
        raise ParameterError("sensitivity.parameters", params, "list the parameters and their ranges "
                             "([[sensitivity.parameters]] or [[uncertainty.parameters]])")
    dists = [Distribution.from_config(p) for p in params]
    names = [d.name for d in dists]
    for n in names:
        if names.count(n) > 1:
            raise ParameterError("sensitivity.parameters", n, "is declared twice")
    _check_int("n_base", opts["n_base"], 2)
    if opts["n_base"] & (opts["n_base"] - 1):
        raise ParameterError("sensitivity.n_base", opts["n_base"], "a power of 2 (Sobol' sequences are balanced there)")
    for key in ("seed", "num_resamples", "morris_trajectories", "morris_levels"):
        _check_int(key, opts[key], 0)
    _check_int("n_jobs", opts["n_jobs"], 1)
    if isinstance(opts["conf_level"], bool) or not 0 < opts["conf_level"] < 1:
        raise ParameterError("sensitivity.conf_level", opts["conf_level"], "a probability in (0, 1)")
    return opts, dists


def run_sensitivity(problem: DesignProblem, design, opts: dict, distributions, mission=None, out_dir=None,
                    progress: bool = False) -> SensitivityResult:
    """Sobol' and Morris indices of seat a_w, the mission a_w and the active margins at ``design``."""
    f = VehicleFunction(problem, design, distributions, mission, opts.get("outputs"), opts["active_tol"],
                        n_jobs=opts.get("n_jobs", 1))
    if progress:
        n = opts["n_base"] * (len(distributions) + 2)
        print(f"sensitivity: {len(distributions)} parameters, {n} Sobol' evaluations "
              f"({'batched' if f.batched else 'one vehicle at a time'})", flush=True)
    res = analyse(f, distributions, opts["n_base"], opts["seed"], opts["num_resamples"], opts["conf_level"],
                  opts["morris_trajectories"] or None, opts["morris_levels"])
    base = next(iter(f.cases.values()))
    res.info.update(path="batched" if f.batched else "per vehicle", margins=list(f.margins),
                    reference={k: float(v) for k, v in f.reference.items()},
                    ranges={d.name: {"support": list(d.support()), "relative": d.relative,
                                     "reference": base.get(d.name), "distribution": d.kind, **d.params}
                            for d in distributions})
    if out_dir is not None:
        res.save(out_dir)
    return res
