"""Non-dominated filtering, knee picks, baseline position and epsilon sweeps (truckride.search.pareto)."""
import numpy as np
import pandas as pd
import pytest

from truckride.search.candidate import SearchResult
from truckride.problem.design import DesignProblem, Scenario, Variable
from truckride.errors import ParameterError
from truckride.search.nondominated import non_dominated, non_dominated_mask
from truckride.search.pareto import (baseline_position, epsilon_sweep, grid_front, knee, minimise_quantity,
                                     sweep_bounds)


def brute_force_mask(F):
    """Textbook O(n^2) definition: i is kept unless some j is <= everywhere and < somewhere."""
    n = len(F)
    keep = np.ones(n, dtype=bool)
    for i in range(n):
        for j in range(n):
            if np.all(F[j] <= F[i]) and np.any(F[j] < F[i]):
                keep[i] = False
                break
    return keep


@pytest.mark.parametrize("seed", range(12))
def test_mask_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    n, m = int(rng.integers(1, 250)), int(rng.integers(1, 5))
    # Odd seeds: few distinct integer values, so ties and duplicate points are common.
    F = rng.integers(0, 5, (n, m)).astype(float) if seed % 2 else rng.random((n, m))
    expected = brute_force_mask(F)
    for block in (1, 7, 512):
        np.testing.assert_array_equal(non_dominated_mask(F, block=block), expected)


def test_duplicates_kept_all_or_first():
    F = np.array([[1.0, 2.0], [1.0, 2.0], [2.0, 1.0], [3.0, 3.0], [2.0, 1.0]])
    np.testing.assert_array_equal(non_dominated_mask(F, keep="all"), [True, True, True, False, True])
    np.testing.assert_array_equal(non_dominated_mask(F, keep="first"), [True, False, True, False, False])


def test_nan_rows_dropped_and_max_sense():
    df = pd.DataFrame({"a": [1.0, 2.0, np.nan, 0.5], "b": [1.0, 3.0, 9.0, 0.0]})
    # Maximising b and minimising a: row 1 (a=2, b=3) and row 0 (a=1, b=1), row 3 (a=0.5, b=0).
    out = non_dominated(df, {"a": "min", "b": "max"})
    assert list(out.index) == [0, 1, 3]
    # Maximising both: only row 1 survives (row 2 has a NaN).
    assert list(non_dominated(df, {"a": "max", "b": "max"}).index) == [1]


def test_bad_inputs_name_the_field():
    df = pd.DataFrame({"aw.seat": [1.0], "dlc_max": [0.1]})
    with pytest.raises(ParameterError, match="did you mean 'aw.seat'"):
        non_dominated(df, {"aw.set": "min"})
    with pytest.raises(ParameterError, match="sense"):
        non_dominated(df, {"aw.seat": "minimise"})


def _convex_front(n=41, sx=1.0, sy=1.0):
    # sqrt(x) + sqrt(y) = 1: convex, symmetric about y = x, extremes (0, 1) and (1, 0). Its
    # tangent is parallel to the chord x + y = 1 where dy/dx = -sqrt(y/x) = -1, i.e. at
    # x = y = 1/4 (derived by hand), the point farthest from the chord.
    x = np.linspace(0.0, 1.0, n)
    y = (1.0 - np.sqrt(x)) ** 2
    return pd.DataFrame({"f": x * sx, "g": y * sy})


def test_knee_of_a_convex_front_is_known():
    front = _convex_front()
    k = knee(front, "f", "g")
    assert (k["f"], k["g"]) == pytest.approx((0.25, 0.25))


def test_knee_is_scale_invariant_and_respects_senses():
    front = _convex_front(sx=1e3, sy=1e-3)
    k = knee(front, "f", "g")
    assert (k["f"], k["g"]) == pytest.approx((250.0, 0.25e-3))
    flipped = front.assign(g=-front["g"])           # maximise -g: the same front
    assert knee(flipped, "f", "g", senses=("min", "max"))["f"] == pytest.approx(250.0)


def test_knee_falls_back_to_nearest_ideal_on_a_straight_front():
    front = pd.DataFrame({"f": [0.0, 0.3, 1.0], "g": [1.0, 0.7, 0.0]})
    assert knee(front, "f", "g").name == 1


def test_baseline_position():
    front = pd.DataFrame({"aw": [0.30, 0.35, 0.40, 0.50], "s": [0.05, 0.04, 0.03, 0.02]})
    pos = baseline_position(front, {"aw": 0.45, "s": 0.035}, "aw", "s")
    assert pos.dominated
    assert list(pos.dominated_by.index) == [2]           # (0.40, 0.03) beats (0.45, 0.035) in both
    assert pos.best_at_equal_other["aw"] == 0.40
    assert pos.comfort_gain == pytest.approx(0.05)
    assert pos.comfort_gain_pct == pytest.approx(100 * 0.05 / 0.45)
    pos = baseline_position(front, {"aw": 0.25, "s": 0.01}, "aw", "s")
    assert not pos.dominated and pos.best_at_equal_other is None
    assert pos.to_dict()["n_dominating"] == 0


def test_grid_front_keeps_feasible_rows_only():
    table = pd.DataFrame({"aw.seat": [0.1, 0.3, 0.2, 0.4], "dlc_max": [0.1, 0.1, 0.05, 0.01],
                          "feasible": [False, True, True, True]})
    assert list(grid_front(table, "dlc_max").index) == [3, 2]


def test_sweep_bounds():
    np.testing.assert_allclose(sweep_bounds([3.0, 1.0, 2.0], 3), [1.0, 2.0, 3.0])
    np.testing.assert_allclose(sweep_bounds([1.0], 4), [1.0])


# --------------------------------------------------------------------------- epsilon sweeps
@pytest.fixture(scope="module")
def small_problem():
    """Two variables, one laden scenario: small enough for a dense brute-force grid."""
    from truckride.physics.vehicle import Vehicle
    v = Vehicle.reference()
    variables = [Variable("seat.damping", 200.0, 2000.0, "log", 3),
                 Variable("fifth_wheel.stiffness", 2.0e6, 1.6e7, "log", 3)]
    return DesignProblem(variables, [Scenario("smooth-highway", 80.0, "laden", 1.0)],
                         load_cases={"laden": v}, rate_laws="linear")


@pytest.fixture(scope="module")
def dense_grid(small_problem):
    p = small_problem
    a, b = np.meshgrid(np.geomspace(200.0, 2000.0, 41),
                       np.geomspace(2.0e6, 1.6e7, 41))
    return p.evaluate_batch(np.column_stack([a.ravel(), b.ravel()]))


@pytest.mark.parametrize("other, method", [("aw.components", "slsqp"), ("aw.components", "nlp"),
                                           ("fifth_wheel_stroke_rms", "nlp")])
def test_epsilon_sweep_beats_a_dense_grid(small_problem, dense_grid, other, method):
    """Each sweep point meets its bound and is at least as good as the best dense-grid design
    that meets it (the grid is a brute-force reference, not a tolerance target)."""
    feas = dense_grid[dense_grid["feasible"]]
    front = grid_front(dense_grid, other, "objective")
    lo, hi = front[other].min(), front[other].max()
    bounds = [lo + 0.25 * (hi - lo), lo + 0.75 * (hi - lo)]
    result = epsilon_sweep(small_problem, other, bounds, starts=dense_grid, n_starts=1, method=method,
                           max_iter=100)
    assert isinstance(result, SearchResult) and result.success and result.best.source == method
    sweep = result.to_pandas()
    assert list(sweep["method"]) == [method] * 2
    for _, row in sweep.iterrows():
        assert row["feasible"] and row["bound_met"], row["status"]
        ref = feas[feas[other] <= row["bound"]]["objective"].min()
        assert row["objective"] <= ref * (1 + 1e-6)
    # Tightening the bound cannot improve comfort; the tight one is what binds there.
    s = sweep.sort_values("bound")
    assert s[other].iloc[0] == pytest.approx(s["bound"].iloc[0], rel=1e-4)
    assert s["objective"].iloc[0] >= s["objective"].iloc[1] * (1 - 1e-6)


def test_epsilon_sweep_rejects_bad_requests(small_problem):
    with pytest.raises(ParameterError, match="no constraint limit"):
        epsilon_sweep(small_problem, "aw.cab", [0.2], method="nlp")
    with pytest.raises(ParameterError, match="bounds"):
        epsilon_sweep(small_problem, "dlc_max", [])
    with pytest.raises(ParameterError, match="front quantity"):
        epsilon_sweep(small_problem, "dlc_maxx", [0.2])


@pytest.mark.parametrize("other", ["fifth_wheel_stroke_rms", "aw.components"])
def test_least_value_is_no_worse_than_the_dense_grid(small_problem, dense_grid, other):
    feas = dense_grid[dense_grid["feasible"]]
    start = feas.loc[feas["objective"].idxmin(), small_problem.names].to_numpy(float)
    res = minimise_quantity(small_problem, other, start[None], max_iter=200)
    assert isinstance(res, SearchResult) and res.best.source == "slsqp"
    assert res.best.feasible and res.success
    assert res.best.metrics[other] <= feas[other].min() * (1 + 1e-6)


@pytest.fixture(scope="module")
def default_optimum():
    """The default 12-variable problem and its optimum with no bound on another quantity."""
    from truckride.search.nlp import optimise
    problem = DesignProblem(rate_laws="linear")     # the NLP and SLSQP on one model, fast
    res = optimise(problem, n_starts=1)
    assert res.success, res.message
    return problem, res


def test_auto_sweep_uses_ipopt_and_agrees_with_slsqp(default_optimum):
    """One sweep point on the default problem, its bound 5 % below the comfort optimum's value:
    ``method="auto"`` solves it with IPOPT (exact derivatives, the NLP's upper bounds). The
    default problem has several local optima under such a bound (from the same two starts IPOPT
    and SLSQP stopped 1.7 % apart), so the check is local: IPOPT started at SLSQP's end point
    must stay there or improve it. 1e-4 relative covers both solvers' stopping tolerances (IPOPT
    also stays 1e-7 relative inside the bound) and is far below the front's span."""
    problem, opt = default_optimum
    other = "aw.components"
    bound = 0.95 * opt.best.metrics[other]
    runs = {m: epsilon_sweep(problem, other, [bound], n_starts=2, method=m, warm_start=opt.best.x, max_iter=200)
            for m in ("auto", "slsqp")}
    runs = {m: r.to_pandas() for m, r in runs.items()}
    ipopt, slsqp = runs["auto"].iloc[0], runs["slsqp"].iloc[0]
    assert ipopt["method"] == "nlp" and slsqp["method"] == "slsqp"
    assert ipopt["source"] == "nlp" and slsqp["source"] == "slsqp"
    assert list(runs["auto"].columns) == list(runs["slsqp"].columns)
    for row in (ipopt, slsqp):
        assert row["feasible"] and row["bound_met"], row["status"]
        assert row[other] <= bound * (1 + 1e-6)
        # The bound binds: comfort is worse than at the unbounded optimum.
        assert row["aw.seat"] > opt.best.metrics["aw.seat"] * (1 + 1e-4)
    from_slsqp = epsilon_sweep(problem, other, [bound], n_starts=1, method="nlp",
                               warm_start=slsqp[problem.names].to_numpy(float), max_iter=200).to_pandas().iloc[0]
    assert from_slsqp["feasible"] and from_slsqp["bound_met"]
    assert from_slsqp["aw.seat"] <= slsqp["aw.seat"] * (1 + 1e-4)


def test_every_front_quantity_is_an_nlp_bound():
    """Every quantity a front is drawn against can be bounded by the NLP (one catalogue of
    upper bounds, truckride.problem.margins.UPPER_BOUNDS), so every sweep can use IPOPT."""
    from truckride.problem.margins import UPPER_BOUNDS
    from truckride.search.pareto import FRONT_QUANTITIES
    assert set(FRONT_QUANTITIES) == set(UPPER_BOUNDS)
