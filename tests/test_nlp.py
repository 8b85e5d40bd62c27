"""The CasADi/IPOPT search (truckride.search.nlp) against the NumPy evaluator and grids.

References and their provenance:

* Objective and margins: ``DesignProblem.evaluate_batch``, the NumPy evaluator, itself checked
  against vehicles rebuilt from scratch in tests/test_design.py. Both paths use the same
  frequency grid and element table, so they must agree to rounding; 1e-8 relative (objective)
  and 1e-8 absolute (margins, which are already relative to their limits) leave four orders
  of magnitude above the ~1e-12 differences seen, and far below any physical effect.
* Gradients: central differences of the NumPy evaluator in the unit-cube coordinates the
  NLP uses. Step h = 1e-5 gives truncation error ~h^2 f''' ~ 1e-10 and rounding error
  ~1e-16 / h ~ 1e-11 on O(1) quantities, so 1e-6 absolute + 1e-5 relative is a strict bound.
* Optima: full-factorial grids evaluated by ``evaluate_batch``. A grid's feasible points are
  feasible designs, so a correct NLP optimum can be no worse than the grid's best feasible
  point (up to IPOPT's tolerance, 1e-7 relative here).
"""
import itertools
import json
import math
import time

import numpy as np
import pandas as pd
import pytest

from truckride.problem.design import DesignLimits, DesignProblem, Scenario, Variable, default_variables
from truckride.errors import ParameterError
from truckride.problem.margins import FEASIBILITY_TOL
from truckride.search.nlp import CONVERGED, NLPResult, RideNLP, optimise
from truckride.physics.vehicle import Vehicle
SUBSET6 = ("seat.stiffness", "seat.damping", "cab.front_mount.stiffness", "cab.rear_mount.stiffness",
           "fifth_wheel.stiffness", "fifth_wheel.damping")


@pytest.fixture(scope="module")
def problem():
    # The formulations against each other and NumPy need the linear model (the symbolic ones
    # have no equivalent damping); the NLP with it: tests/test_equivalent.py.
    return DesignProblem(rate_laws="linear")


@pytest.fixture(scope="module")
def nlp(problem):
    return RideNLP(problem)


@pytest.fixture(scope="module")
def seat_problem():
    """Seat stiffness and damping on one scenario, an ISO 8608 class C road at 60 km/h, where
    the seat's travel to its stops limits the optimum: small enough for a fine grid."""
    return DesignProblem(default_variables(names=("seat.stiffness", "seat.damping")),
                         scenarios=[Scenario("iso8608-C", 60.0)])


def _unit_points(problem, n, seed, lo=0.05, hi=0.95):
    rng = np.random.default_rng(seed)
    return rng.uniform(lo, hi, (n, len(problem.variables)))


def _from_unit(problem, U):
    U = np.atleast_2d(U)
    return np.column_stack([v.from_unit(U[:, j]) for j, v in enumerate(problem.variables)])


def _grid(problem, levels):
    """Full-factorial grid in unit coordinates (``levels``: per-variable level lists)."""
    U = np.array(list(itertools.product(*levels)), dtype=float)
    return U, problem.evaluate_batch(_from_unit(problem, U))


# --------------------------------------------------------------------------- equality with NumPy
@pytest.mark.parametrize("formulation", ["evaluator", "woodbury", "direct"])
def test_objective_and_margins_equal_numpy(problem, formulation):
    model = RideNLP(problem, formulation)
    X = np.vstack([problem.baseline(), _from_unit(problem, _unit_points(problem, 3, seed=1, lo=0.0, hi=1.0))])
    ref = problem.evaluate_batch(X)
    margin_cols = sorted(c for c in ref.columns if c.startswith("margin."))
    for i, x in enumerate(X):
        got = model.casadi_values(x)
        assert got["objective"] == pytest.approx(ref.loc[i, "objective"], rel=1e-8)
        assert sorted(f"margin.{n}" for n in got["margins"].index) == margin_cols
        for col in margin_cols:
            assert got["margins"][col[len("margin."):]] == pytest.approx(ref.loc[i, col], rel=1e-8, abs=1e-8), col
        # Per-scenario constraints, not only their minimum: every g entry against its NumPy column.
        for name in got["g"].index:
            col = f"scenario_margin.{name}" if "@" in name else f"margin.{name}"
            assert got["g"][name] == pytest.approx(ref.loc[i, col], rel=1e-8, abs=1e-8), name


def test_analytic_derivatives_equal_casadi_ad(problem, nlp):
    """The closed-form sensitivities IPOPT gets against CasADi's own forward AD through the
    symbolic Woodbury frequency solves: the evaluator's (NumPy/numba, the default), the
    symbolic Woodbury ones and the direct 34 x 34 AD, the same derivatives to rounding."""
    ad = RideNLP(problem, "woodbury", derivatives="ad").gradient_function()
    direct = RideNLP(problem, "direct").gradient_function()
    woodbury = RideNLP(problem, "woodbury").gradient_function()
    evaluator = nlp.gradient_function()
    assert nlp.formulation == "evaluator"
    # Same update and the same numbers to rounding (1e-9): the evaluator's complex arithmetic
    # and CasADi's real form differ by ~1e-13 (seen). The direct 34 x 34 solve rounds
    # differently: a stiff element's stroke (the engine mount's) is a small difference of
    # large displacements and keeps ~8 digits there, hence 1e-8 for it.
    for u in _unit_points(problem, 2, seed=5, lo=0.0, hi=1.0):
        ref = [np.asarray(v) for v in ad(u)]
        for fn, rtol in ((evaluator, 1e-9), (woodbury, 1e-9), (direct, 1e-8)):
            for got, want in zip(fn(u), ref):
                np.testing.assert_allclose(np.asarray(got), want, rtol=rtol, atol=1e-10 * np.abs(want).max())


def test_evaluator_callback_keeps_one_result_per_thread(problem, nlp):
    """The evaluator's Callback keeps its last x per thread: two threads alternating between
    two designs must each get their own design's values (a shared cache would hand one
    thread the other's), equal to a fresh single-threaded evaluation."""
    import threading

    U = _unit_points(problem, 2, seed=11)
    fn, grad = nlp.function_unit, nlp.gradient_function()
    want = [[float(fn(u)[0]), float(grad(u)[0])] for u in U]
    got = [[], []]

    def run(i):
        for _ in range(20):
            got[i].append([float(fn(U[i])[0]), float(grad(U[i])[0])])

    threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i in range(2):
        assert got[i] == [want[i]] * 20


def test_constraints_are_per_scenario(problem, nlp):
    n_scen = len(problem.scenarios)
    assert sum(n.startswith("travel.seat.bump@") for n in nlp.constraint_names) == n_scen
    assert sum(n.startswith("tyre_contact.steer@") for n in nlp.constraint_names) == n_scen
    assert len(set(nlp.constraint_names)) == nlp.n_constraints


def test_objective_gradient_matches_numpy_differences(problem, nlp):
    grad = nlp.gradient_function()
    h = 1e-5
    n = len(problem.variables)
    for u in _unit_points(problem, 2, seed=7):
        _, _, g_ad, _ = grad(u)
        U = np.vstack([u + h * np.eye(n), u - h * np.eye(n)])
        obj = problem.evaluate_batch(_from_unit(problem, U))["objective"].to_numpy()
        g_fd = (obj[:n] - obj[n:]) / (2 * h)
        np.testing.assert_allclose(np.asarray(g_ad).ravel(), g_fd, rtol=1e-5, atol=1e-6)


def test_constraint_jacobian_matches_differences(problem, nlp):
    """Every row against central differences of the CasADi g; every margin whose minimum over
    scenarios is attained by one scenario with a clear gap (so it is smooth there) against
    central differences of the NumPy margin."""
    grad = nlp.gradient_function()
    h = 1e-5
    n = len(problem.variables)
    u = _unit_points(problem, 1, seed=11)[0]
    _, g0, _, jac = grad(u)
    jac, g0 = np.asarray(jac), np.asarray(g0).ravel()
    plus = np.column_stack([np.asarray(nlp.function_unit(u + h * e)[1]).ravel() for e in np.eye(n)])
    minus = np.column_stack([np.asarray(nlp.function_unit(u - h * e)[1]).ravel() for e in np.eye(n)])
    np.testing.assert_allclose(jac, (plus - minus) / (2 * h), rtol=1e-5, atol=1e-6)

    ev = problem.evaluate_batch(_from_unit(problem, np.vstack([u + h * np.eye(n), u - h * np.eye(n)])))
    names = np.array(nlp.constraint_names)
    margin_of = np.array(nlp.margin_of)
    checked = 0
    for margin in sorted(set(margin_of)):
        rows = np.where(margin_of == margin)[0]
        vals = np.sort(g0[rows])
        if len(rows) > 1 and vals[1] - vals[0] < 1e-2:
            continue
        row = rows[np.argmin(g0[rows])]
        col = ev[f"margin.{margin}"].to_numpy()
        np.testing.assert_allclose(jac[row], (col[:n] - col[n:]) / (2 * h), rtol=1e-5, atol=1e-6,
                                   err_msg=str(names[row]))
        checked += 1
    assert checked >= 20


def test_build_and_evaluation_time(problem, nlp):
    """Build (RideNLP and nlpsol) well under 20 s, and objective, constraints and all their
    derivatives in a fraction of a second (measured on 2 shared cores: about 0.1 s and 0.01 s)."""
    t0 = time.perf_counter()
    RideNLP(problem).solver()
    build = time.perf_counter() - t0
    f = nlp.gradient_function()
    u = nlp.to_unit(problem.baseline())
    f(u)
    t0 = time.perf_counter()
    for _ in range(5):
        f(u)
    evaluation = (time.perf_counter() - t0) / 5
    assert build < 20.0
    assert evaluation < 0.5
    # What was timed is right: the objective IPOPT sees equals the NumPy evaluator's (1e-8,
    # as test_objective_and_margins_equal_numpy).
    assert float(f(u)[0]) == pytest.approx(problem.evaluate(problem.baseline())["objective"], rel=1e-8)


def test_rejects_variables_the_nlp_cannot_express():
    with pytest.raises(ParameterError, match="non-tyre element"):
        RideNLP(DesignProblem([Variable("component-1.x", 5.0, 9.0, "linear", 3)],
                              scenarios=[Scenario("smooth-highway", 60.0)]))
    tyre_k = Vehicle.reference().get("steer.tire_stiffness")
    with pytest.raises(ParameterError, match="non-tyre element"):
        RideNLP(DesignProblem([Variable("steer.tire_stiffness", tyre_k / 2, tyre_k * 2)],
                              scenarios=[Scenario("smooth-highway", 60.0)]))
    with pytest.raises(ParameterError, match="formulation"):
        RideNLP(DesignProblem(), formulation="complex")
    with pytest.raises(ParameterError, match="woodbury"):
        RideNLP(DesignProblem(), formulation="direct", derivatives="analytic")
    with pytest.raises(ParameterError, match="derivatives"):
        RideNLP(DesignProblem(), formulation="evaluator", derivatives="ad")


# --------------------------------------------------------------------------- optima
def test_two_variable_optimum_matches_fine_grid(seat_problem):
    n = 41
    levels = np.linspace(0.0, 1.0, n)
    U, ev = _grid(seat_problem, [levels, levels])
    feasible = ev[ev["feasible"]]
    assert len(feasible) > 100                       # the grid resolves the feasible region
    i = int(feasible["objective"].idxmin())
    res = optimise(seat_problem, n_starts=4, seed=0)
    assert res.success, res.message
    u_nlp = RideNLP(seat_problem).to_unit(res.best.x)
    # No worse than the grid's best feasible point, and within one grid step of it.
    assert res.best.objective <= feasible.loc[i, "objective"] * (1 + 1e-7)
    np.testing.assert_array_less(np.abs(u_nlp - U[i]), 1.0 / (n - 1) + 1e-9)
    # A finer grid in the cell around the NLP point finds nothing feasible that is better.
    local = [np.clip(np.linspace(c - 1.0 / (n - 1), c + 1.0 / (n - 1), 21), 0, 1) for c in u_nlp]
    _, ev_local = _grid(seat_problem, local)
    assert ev_local[ev_local["feasible"]]["objective"].min() >= res.best.objective * (1 - 1e-7)
    assert res.best.metrics["min_margin"] >= -FEASIBILITY_TOL


def test_augmented_system_solvers_reach_one_optimum(problem, nlp):
    """The default puts the BFGS pairs into IPOPT's augmented system ("extended"); the
    Sherman-Morrison update is the other, independent way to solve the same Newton steps. From
    the baseline, both must reach the same optimum: the same iterates in exact arithmetic, so
    the objective to 1e-9 and the design to 1e-6 of the unit cube (the KKT tolerance, 1e-8,
    and the rounding of two different factorisations)."""
    aug_solver = "sherman-morrison"
    u0 = nlp.to_unit(problem.baseline())
    out = {}
    for name, options in (("extended", None), (aug_solver, {"ipopt.limited_memory_aug_solver": aug_solver})):
        solver = nlp.solver(ipopt_options=options)
        res = solver(x0=u0, lbx=0, ubx=1, lbg=0, ubg=np.inf)
        assert solver.stats()["success"], (name, solver.stats()["return_status"])
        out[name] = (float(res["f"]), np.asarray(res["x"]).ravel())
    assert out["extended"][0] == pytest.approx(out[aug_solver][0], rel=1e-9)
    np.testing.assert_allclose(out["extended"][1], out[aug_solver][1], rtol=0, atol=1e-6)


def test_six_variable_subset_beats_coarse_grid():
    problem = DesignProblem(default_variables(names=SUBSET6))
    _, ev = _grid(problem, [[0.0, 0.5, 1.0]] * len(SUBSET6))        # 729 designs
    grid_best = ev[ev["feasible"]]["objective"].min()
    res = optimise(problem, n_starts=2, seed=0)
    assert res.success, res.message
    assert res.best.objective <= grid_best
    assert min(res.best.margins.values()) >= -FEASIBILITY_TOL


def test_default_problem_beats_coarse_grid(problem):
    """All 12 variables from the baseline; the grid: three levels of the six subset variables,
    the other six at their baseline values (729 designs of the same 12-variable problem)."""
    base_u = RideNLP(problem).to_unit(problem.baseline())
    levels = [[0.0, 0.5, 1.0] if name in SUBSET6 else [base_u[j]] for j, name in enumerate(problem.names)]
    _, ev = _grid(problem, levels)
    grid_best = ev[ev["feasible"]]["objective"].min()
    res = optimise(problem, n_starts=1)
    assert res.success, res.message
    assert res.status in CONVERGED
    assert res.best.objective <= grid_best
    assert res.best.objective < res.baseline_objective
    assert min(res.best.margins.values()) >= -FEASIBILITY_TOL


@pytest.mark.slow
def test_default_problem_multistart_in_processes_beats_grid(problem):
    """Eight starts in two processes against a 46,656-design grid (three levels of the six
    subset variables, two interior levels of the other six)."""
    levels = [[0.0, 0.5, 1.0] if name in SUBSET6 else [1 / 3, 2 / 3] for name in problem.names]
    _, ev = _grid(problem, levels)
    grid_best = ev[ev["feasible"]]["objective"].min()
    res = optimise(problem, n_starts=8, seed=0, n_jobs=2, workers="processes")
    assert res.success, res.message
    assert res.best.objective <= grid_best
    assert min(res.best.margins.values()) >= -FEASIBILITY_TOL
    # Each worker process builds its solver once and reuses it for its later starts.
    assert (res.history["build_time_s"] > 0).sum() == res.history["pid"].nunique()
    # The starts end in one or two local optima (0.15 % apart on the default problem: the seat's
    # travel and the coupling-height change bind in two ways); none is far from the best.
    conv = res.history[res.history["converged"] & res.history["feasible"]]
    assert ((conv["objective"] - res.best.objective) / res.best.objective).max() < 5e-3


@pytest.mark.parametrize("workers", ["threads", "processes"])
def test_parallel_starts_equal_serial(seat_problem, workers):
    """Threads share one symbolic NLP (an nlpsol each), processes build their own: both give
    the serial run's iterates, start by start."""
    serial = optimise(seat_problem, n_starts=3, seed=2)
    parallel = optimise(seat_problem, n_starts=3, seed=2, n_jobs=2, workers=workers)
    np.testing.assert_allclose(parallel.history["objective"], serial.history["objective"], rtol=1e-10)
    assert list(parallel.history["status"]) == list(serial.history["status"])
    assert list(parallel.history["iterations"]) == list(serial.history["iterations"])
    assert parallel.info["workers"] == workers
    if workers == "threads":
        assert parallel.history["pid"].nunique() == 1


def test_given_starts_are_used(seat_problem):
    starts = _from_unit(seat_problem, [[0.2, 0.3], [0.8, 0.6]])
    res = optimise(seat_problem, starts=starts)
    assert list(res.history["origin"]) == ["given-0", "given-1"]
    np.testing.assert_allclose(res.history[[f"start.{n}" for n in seat_problem.names]].to_numpy(), starts)
    with pytest.raises(ParameterError):
        optimise(seat_problem, starts=[[1.0, 1.0]])          # outside the bounds


# --------------------------------------------------------------------------- failures
def test_infeasible_start_reaches_a_feasible_design(seat_problem):
    # The softest, least damped seat strokes beyond its travel to the stops on a class C road.
    start = seat_problem.lower.copy()
    assert not seat_problem.evaluate(start)["feasible"]
    res = optimise(seat_problem, starts=[start])
    row = res.history.iloc[0]
    assert not row["start_feasible"] and row["feasible"]
    assert res.success and res.status in CONVERGED
    assert "1 of 1 start points broke a limit before IPOPT began" in res.message


def test_empty_feasible_set_is_reported(seat_problem):
    # A seat with 0.1 mm of travel: 3 sigma of the seat stroke exceeds it for every design on a
    # fine grid, so the feasible set is empty.
    tight = {v: Vehicle.reference().replace({"seat.bump_travel": 1e-4, "seat.rebound_travel": 1e-4})
             for v in ("laden",)}
    problem = DesignProblem(seat_problem.variables, seat_problem.scenarios, load_cases=tight)
    _, ev = _grid(problem, [np.linspace(0, 1, 21)] * 2)
    assert not ev["feasible"].any()
    res = optimise(problem, n_starts=2)
    assert not res.success
    assert "no feasible design" in res.message
    assert res.best.metrics["min_margin"] < 0
    assert "travel.seat" in res.message


def test_iteration_limit_is_reported(seat_problem):
    res = optimise(seat_problem, n_starts=2, max_iter=1)
    assert not res.success
    assert res.status == "Maximum_Iterations_Exceeded"
    assert "max_iter=1" in res.message and "not an optimum" in res.message
    assert (res.history["iterations"] <= 1).all()


@pytest.mark.parametrize("n_jobs", [1, 2])
def test_casadi_errors_become_a_status(seat_problem, n_jobs):
    res = optimise(seat_problem, n_starts=2, n_jobs=n_jobs, ipopt_options={"ipopt.no_such_option": 1})
    assert not res.success
    assert res.status.startswith("solver failed")
    assert "solver failed" in res.message and "no_such_option" in res.message


def test_bad_arguments_raise(seat_problem):
    for kwargs in ({"n_starts": 0}, {"n_jobs": 0}, {"max_iter": -1}, {"tol": 0.0}, {"n_starts": True},
                   {"formulation": "exact"}, {"linear_solver": "no_such_solver"}, {"derivatives": "fd"},
                   {"workers": "gpus"}):
        with pytest.raises(ParameterError):
            optimise(seat_problem, **kwargs)


# --------------------------------------------------------------------------- result
def test_result_fields_and_save(seat_problem, tmp_path):
    res = optimise(seat_problem, n_starts=2)
    assert isinstance(res, NLPResult)
    assert set(res.best.x) == set(seat_problem.names)
    assert res.vehicle == seat_problem.vehicle(res.best.x)
    assert Vehicle.from_toml_string(res.vehicle.to_toml_string()) == res.vehicle
    again = seat_problem.evaluate(list(res.best.x.values()))
    assert res.best.objective == pytest.approx(again["objective"], rel=1e-12)
    assert res.best.margins == pytest.approx({k[7:]: v for k, v in again.items() if k.startswith("margin.")})
    assert res.iterations > 0 and res.wall_time_s > 0
    h = res.history
    assert len(h) == 2
    for col in ("start", "objective", "status", "iterations", "time_s", "feasible", "start_feasible"):
        assert col in h.columns
    out = res.save(tmp_path / "nlp")
    assert Vehicle.from_toml(out / "best.toml") == res.vehicle
    best = json.loads((out / "best.json").read_text())
    assert best["objective"] == pytest.approx(res.best.objective) and best["status"] == res.status
    assert len(pd.read_csv(out / "history.csv")) == 2
    prov = json.loads((out / "provenance.json").read_text())
    assert prov["packages"]["casadi"] and prov["config"]["variables"][0]["name"] == "seat.stiffness"
    assert math.isfinite(prov["nlp"]["build_time_s"])


# --------------------------------------------------------------------------- upper bounds
# Bounds on quantities that have no DesignLimits limit, entered as (bound - value) / bound >= 0.
# The brief's tolerance, 1e-6 relative, is far above the rounding-level agreement of the two
# paths (same grid, same element table: ~1e-14 seen) and far below any effect of the bound.
# IPOPT stops CONSTRAINT_BACKOFF = 1e-7 (relative) inside the bound, so an active bound is
# met and reached within 1e-6 relative.
BOUND_RTOL = 1e-6


@pytest.fixture(scope="module")
def unconstrained(problem):
    """The default problem's optimum from the baseline, with no upper bound."""
    res = optimise(problem, n_starts=1)
    assert res.success, res.message
    return res


def test_upper_bound_constraints_equal_numpy(problem, nlp):
    """Each extra g entry is (bound - value) / bound with value the NumPy aw.<component>
    (one entry per component) or the dynamic load coefficient (one per axle and scenario,
    whose largest is dlc_max@<scenario>); the other entries are those of the unbounded NLP."""
    bounds = {"aw.components": 0.7, "dlc_max": 0.3}
    bounded = RideNLP(problem, upper_bounds=bounds)
    vehicle = problem.base_vehicle
    components = [c.name for c in vehicle.components]
    n_axles = len(vehicle.axles)
    assert bounded.n_constraints == nlp.n_constraints + len(components) + n_axles * len(problem.scenarios)
    X = np.vstack([problem.baseline(), _from_unit(problem, _unit_points(problem, 3, seed=21, lo=0.0, hi=1.0))])
    ref = problem.evaluate_batch(X)
    for i, x in enumerate(X):
        g = bounded.casadi_values(x)["g"]
        b = bounds["aw.components"]
        for comp in components:
            assert b * (1 - g[f"bound.aw.{comp}"]) == pytest.approx(ref.loc[i, f"aw.{comp}"], rel=BOUND_RTOL)
        b = bounds["dlc_max"]
        for sc in problem.scenarios:
            rows = [n for n in g.index if n.startswith("bound.dlc_max.") and n.endswith(f"@{sc.label}")]
            assert len(rows) == n_axles
            assert b * (1 - g[rows].min()) == pytest.approx(ref.loc[i, f"dlc_max@{sc.label}"], rel=BOUND_RTOL)
        margins = bounded.casadi_values(x)["margins"]
        assert margins["bound.aw.components"] == pytest.approx((0.7 - ref.loc[i, "aw.components"]) / 0.7,
                                                               rel=BOUND_RTOL, abs=1e-12)
        np.testing.assert_allclose(g[nlp.constraint_names].to_numpy(), nlp.casadi_values(x)["g"].to_numpy(),
                                   rtol=1e-12, atol=1e-12)


def test_upper_bound_derivatives_equal_casadi_ad(problem):
    """The extra rows go through the closed-form mean-square sensitivities like the others:
    against CasADi's forward AD to rounding (the tolerance of the unbounded check)."""
    bounds = {"aw.components": 0.7, "dlc_max": 0.3}
    analytic = RideNLP(problem, upper_bounds=bounds).gradient_function()
    ad = RideNLP(problem, "woodbury", derivatives="ad", upper_bounds=bounds).gradient_function()
    u = _unit_points(problem, 1, seed=23, lo=0.0, hi=1.0)[0]
    for got, want in zip(analytic(u), ad(u)):
        want = np.asarray(want)
        np.testing.assert_allclose(np.asarray(got), want, rtol=1e-9, atol=1e-10 * np.abs(want).max())


@pytest.mark.parametrize("quantity, factor", [("aw.components", 0.95), ("dlc_max", 0.97)])
def test_upper_bound_is_met_and_active_at_the_optimum(problem, unconstrained, quantity, factor):
    """A bound tighter than the unconstrained optimum's value binds: the NumPy re-evaluation
    meets it and sits on it (within BOUND_RTOL), and comfort can only get worse."""
    hi = unconstrained.best.metrics[quantity]
    bound = factor * hi
    res = optimise(problem, starts=[problem.as_array(unconstrained.best.x), problem.baseline()],
                   upper_bounds={quantity: bound})
    assert res.success, res.message
    value = problem.evaluate(res.best.x)[quantity]
    assert value <= bound * (1 + BOUND_RTOL)
    assert value >= bound * (1 - BOUND_RTOL)
    assert res.best.objective >= unconstrained.best.objective * (1 - 1e-7)
    assert res.best.margins[f"bound.{quantity}"] == pytest.approx((bound - value) / bound, abs=1e-12)
    assert f"bound.{quantity}" in res.binding
    assert res.info["upper_bounds"] == {quantity: bound}
    assert min(res.best.margins.values()) >= -FEASIBILITY_TOL


def test_upper_bound_counts_in_feasibility(seat_problem):
    """An unreachable bound leaves no feasible design, and the report names the bound."""
    res = optimise(seat_problem, n_starts=1, upper_bounds={"aw.components": 1e-3})
    assert not res.success
    assert not res.history["feasible"].any()
    assert res.history["binding"].iloc[0] == "bound.aw.components"
    assert "no feasible design" in res.message and "bound.aw.components" in res.message


def test_bad_upper_bounds_raise(seat_problem):
    with pytest.raises(ParameterError, match="upper_bounds quantity"):
        optimise(seat_problem, upper_bounds={"aw.component": 0.7})
    with pytest.raises(ParameterError, match="upper_bounds quantity"):
        RideNLP(seat_problem, upper_bounds={"fifth_wheel_stroke": 0.05})
    for bad in (0.0, -1.0, math.nan, math.inf, True, "0.7"):
        with pytest.raises(ParameterError, match="upper_bounds"):
            optimise(seat_problem, upper_bounds={"dlc_max": bad})
    with pytest.raises(ParameterError, match="upper_bounds"):
        RideNLP(seat_problem, upper_bounds=[("dlc_max", 0.3)])
