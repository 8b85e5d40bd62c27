"""Pareto filtering and compromise picks against brute force and hand-worked fronts.

Written against the mutants that survive ``python studies/mutation.py pareto``; each test
says which kind of bug it guards against. The reference for dominance is the definition
checked pair by pair (O(n^2) loops), not the module's blocked sweep.
"""
import math

import numpy as np
import pandas as pd
import pytest

from truckride.errors import ParameterError
from truckride.search.nondominated import non_dominated, non_dominated_mask
from truckride.search.pareto import baseline_position, grid_front, knee, sweep_bounds


def _error(fn, *args, **kwargs) -> ParameterError:
    with pytest.raises(ParameterError) as err:
        fn(*args, **kwargs)
    return err.value


def brute_force(F, keep="all"):
    """Row i is kept when it is finite and no row j has F[j] <= F[i] everywhere and < somewhere;
    with keep='first', only the first of identical kept rows."""
    n = len(F)
    mask = np.zeros(n, dtype=bool)
    for i in range(n):
        if not np.all(np.isfinite(F[i])):
            continue
        mask[i] = not any(np.all(np.isfinite(F[j])) and np.all(F[j] <= F[i]) and np.any(F[j] < F[i])
                          for j in range(n))
    if keep == "first":
        for i in range(n):
            if mask[i] and any(mask[j] and np.array_equal(F[j], F[i]) for j in range(i)):
                mask[i] = False
    return mask


@pytest.mark.parametrize("block", [1, 3, 7, 512])
@pytest.mark.parametrize("keep", ["all", "first"])
def test_mask_equals_brute_force(block, keep):
    """Guards the blocked sweep (the ordering, the checks against the front and within a
    block, the block size) and keep='first': integer points on a small lattice give many
    ties, a few rows carry NaN or inf."""
    rng = np.random.default_rng(11)
    for m in (2, 3):
        F = rng.integers(0, 6, size=(40, m)).astype(float)
        F[3, 0] = math.nan
        F[17, 1] = math.inf
        np.testing.assert_array_equal(non_dominated_mask(F, keep=keep, block=block), brute_force(F, keep))


def test_mask_edge_cases():
    """Guards the empty and all-invalid inputs, identical points (none dominates another) and
    the input checks."""
    assert non_dominated_mask(np.full((3, 2), math.nan)).tolist() == [False] * 3
    assert non_dominated_mask(np.zeros((0, 2))).tolist() == []
    same = np.array([[1.0, 2.0], [1.0, 2.0], [0.5, 3.0]])
    assert non_dominated_mask(same).tolist() == [True, True, True]
    assert non_dominated_mask(same, keep="first").tolist() == [True, False, True]
    err = _error(non_dominated_mask, np.zeros(3))
    assert err.field == "F" and err.value == (3,) and "2-D" in err.allowed
    err = _error(non_dominated_mask, same, keep="last")
    assert err.field == "keep" and err.value == "last" and "first" in err.allowed


def test_non_dominated_senses_and_errors():
    """Guards the senses (a 'max' column is negated), the original order and index kept, and
    the column and sense checks."""
    df = pd.DataFrame({"a": [1.0, 2.0, 3.0, 2.0], "b": [1.0, 3.0, 2.0, 1.0]}, index=list("pqrs"))
    assert list(non_dominated(df, {"a": "min", "b": "max"}).index) == ["p", "q"]
    assert list(non_dominated(df, {"a": "min", "b": "min"}).index) == ["p"]
    assert list(non_dominated(df, {"a": "max", "b": "max"}).index) == ["q", "r"]
    err = _error(non_dominated, df, {})
    assert err.field == "objectives" and err.value == {} and "at least one column" in err.allowed
    err = _error(non_dominated, df, {"c": "min"})
    assert err.field == "objective column" and err.value == "c" and "a" in err.allowed
    err = _error(non_dominated, df, {"a": "lowest"})
    assert err.field == "sense of a" and err.value == "lowest" and "max" in err.allowed
    text = df.assign(a=["1", "x", "3", "2"])
    assert list(non_dominated(text, {"a": "min", "b": "max"}).index) == ["p", "r"]   # 'x' -> NaN


def test_grid_front_feasibility_sort_and_senses():
    """Guards grid_front: infeasible rows dropped (unless asked), duplicates kept once, sorted
    by the other objective, the other objective's sense."""
    t = pd.DataFrame({"aw.seat": [0.5, 0.4, 0.3, 0.4, 0.2], "stroke": [0.01, 0.02, 0.03, 0.02, 0.01],
                      "feasible": [True, True, True, True, False]})
    front = grid_front(t, other="stroke")
    assert list(front.index) == [0, 1, 2]
    assert list(grid_front(t, other="stroke", feasible_only=False).index) == [4]
    assert list(grid_front(t.drop(columns="feasible"), other="stroke").index) == [4]
    up = grid_front(t, other="stroke", other_sense="max")
    assert list(up.index) == [2]
    t2 = t.assign(feasible=[1, 1, 0, 1, 0])
    assert list(grid_front(t2, other="stroke").index) == [0, 1]


def test_knee_on_hand_fronts():
    """Guards the knee: on (0, 1), (0.2, 0.3), (0.6, 0.1), (1, 0) the point farthest inside the
    chord from (0, 1) to (1, 0) is (0.2, 0.3) (distance (1 - 0.5) / sqrt 2 against 0.3 / sqrt 2
    for (0.6, 0.1)); scaling an axis does not move it; maximised senses mirror it; a straight
    front falls back to the point nearest the ideal one."""
    f = pd.DataFrame({"x": [0.0, 0.2, 0.6, 1.0], "y": [1.0, 0.3, 0.1, 0.0]}, index=list("abcd"))
    assert knee(f, "x", "y").name == "b"
    assert knee(f.assign(x=f["x"] * 100 + 5), "x", "y").name == "b"
    assert knee(f.iloc[::-1], "x", "y").name == "b"
    mirrored = pd.DataFrame({"x": -f["x"], "y": -f["y"]}, index=f.index)
    assert knee(mirrored, "x", "y", senses=("max", "max")).name == "b"
    half = pd.DataFrame({"x": -f["x"], "y": f["y"]}, index=f.index)
    assert knee(half, "x", "y", senses=("max", "min")).name == "b"
    # Points on the chord: no bulge; nearest to the ideal (0, 0) after scaling is the middle one.
    line = pd.DataFrame({"x": [0.0, 0.5, 1.0], "y": [2.0, 1.0, 0.0]}, index=list("pqr"))
    assert knee(line, "x", "y").name == "q"
    # A concave front: every point lies beyond the chord, the fallback picks the nearest.
    concave = pd.DataFrame({"x": [0.0, 0.8, 1.0], "y": [1.0, 0.8, 0.0]}, index=list("uvw"))
    assert knee(concave, "x", "y").name == "u"          # u and w tie at 1; the first is taken
    assert knee(f.iloc[[1]], "x", "y").name == "b"
    assert knee(pd.DataFrame({"x": [1.0, 1.0], "y": [2.0, 2.0]}, index=["m", "n"]), "x", "y").name == "m"
    with_nan = pd.concat([f, pd.DataFrame({"x": [math.nan], "y": [-5.0]}, index=["z"])])
    assert knee(with_nan, "x", "y").name == "b"
    err = _error(knee, f.iloc[:0], "x", "y")
    assert err.field == "front" and err.value == "empty" and "at least one point" in err.allowed
    err = _error(knee, pd.DataFrame({"x": [math.nan], "y": [1.0]}), "x", "y")
    assert err.field == "front" and err.value == "all NaN" and "'x' and 'y'" in err.allowed


def test_baseline_position_by_hand():
    """Guards the baseline's position: which front points dominate it, the best comfort at an
    equal or better other value (with the relative tolerance), the gain and its percentage,
    the senses, an empty front, a zero baseline (no percentage) and the JSON summary."""
    front = pd.DataFrame({"aw": [0.30, 0.35, 0.45, 0.60], "st": [0.040, 0.030, 0.020, 0.010]},
                         index=["a", "b", "c", "d"])
    pos = baseline_position(front, {"aw": 0.5, "st": 0.03}, "aw", "st")
    assert pos.dominated and list(pos.dominated_by.index) == ["b", "c"]
    assert pos.best_at_equal_other.name == "b"
    assert pos.comfort_gain == pytest.approx(0.15, abs=1e-15) and pos.comfort_gain_pct == pytest.approx(30.0)
    # The tolerance: a point 1e-7 above the baseline's other value still counts as equal.
    near = baseline_position(front, {"aw": 0.5, "st": 0.04 - 1e-8}, "aw", "st")
    assert near.best_at_equal_other.name == "a"
    far = baseline_position(front, {"aw": 0.5, "st": 0.04 - 1e-4}, "aw", "st")
    assert far.best_at_equal_other.name == "b"
    assert baseline_position(front, {"aw": 0.5, "st": 0.04 - 1e-8}, "aw", "st", rtol=0.0).best_at_equal_other.name == "b"
    worse = baseline_position(front, {"aw": 0.2, "st": 0.005}, "aw", "st")
    assert not worse.dominated and worse.best_at_equal_other is None and math.isnan(worse.comfort_gain)
    assert math.isnan(worse.comfort_gain_pct)
    # Only one coordinate better, the other equal: still dominated.
    edge = baseline_position(front, {"aw": 0.45, "st": 0.025}, "aw", "st")
    assert list(edge.dominated_by.index) == ["c"] and edge.comfort_gain == 0.0
    assert not baseline_position(front, {"aw": 0.45, "st": 0.020}, "aw", "st").dominated
    up = baseline_position(front.assign(st=-front["st"]), {"aw": 0.5, "st": -0.03}, "aw", "st", senses=("min", "max"))
    assert list(up.dominated_by.index) == ["b", "c"] and up.comfort_gain == pytest.approx(0.15, abs=1e-15)
    zero = baseline_position(front, {"aw": 0.0, "st": 0.05}, "aw", "st")
    assert zero.comfort_gain == pytest.approx(-0.30) and math.isnan(zero.comfort_gain_pct)
    neg = baseline_position(front, {"aw": -1.0, "st": 0.05}, "aw", "st")
    assert neg.comfort_gain_pct == pytest.approx(100.0 * (-1.0 - 0.30) / 1.0)
    empty = baseline_position(front.iloc[:0], {"aw": 0.5, "st": 0.03}, "aw", "st")
    assert not empty.dominated and empty.best_at_equal_other is None and math.isnan(empty.comfort_gain)
    d = pos.to_dict()
    assert d == {"x": "aw", "y": "st", "dominated": True, "n_dominating": 2, "dominated_by": ["b", "c"],
                 "best_at_equal_other": {"index": "b", "aw": 0.35, "st": 0.03},
                 "comfort_gain": pos.comfort_gain, "comfort_gain_pct": pos.comfort_gain_pct}
    assert worse.to_dict()["best_at_equal_other"] is None and worse.to_dict()["n_dominating"] == 0


def test_sweep_bounds_by_hand():
    """Guards the bounds of an epsilon sweep: n evenly spaced over the finite values' range
    or the range given; one bound, or an empty range, is the upper end."""
    np.testing.assert_array_equal(sweep_bounds([3.0, 1.0, math.nan, 2.0], 3), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(sweep_bounds([3.0, 1.0], 5, lower=0.0), [0.0, 0.75, 1.5, 2.25, 3.0])
    np.testing.assert_array_equal(sweep_bounds([3.0, 1.0], 2, upper=5.0), [1.0, 5.0])
    np.testing.assert_array_equal(sweep_bounds([3.0, 1.0], 1), [3.0])
    np.testing.assert_array_equal(sweep_bounds([2.0, 2.0], 4), [2.0])
    np.testing.assert_array_equal(sweep_bounds([1.0], 3, lower=2.0, upper=1.0), [1.0])
    err = _error(sweep_bounds, [1.0, 2.0], 0)
    assert err.field == "n" and err.value == 0 and err.allowed == "must be >= 1"


def test_sweep_front_keeps_feasible_bound_meeting_points():
    """Guards sweep_front: rows that are infeasible or miss their bound are dropped before
    the dominance filter, duplicates kept once, sorted by the other objective."""
    from truckride.search.pareto import sweep_front
    s = pd.DataFrame({"aw.seat": [0.5, 0.4, 0.1, 0.2, 0.4, 0.3],
                      "st": [0.01, 0.02, 0.005, 0.006, 0.02, 0.025],
                      "feasible": [True, True, False, True, True, True],
                      "bound_met": [True, True, True, False, True, True]})
    assert list(sweep_front(s, "st").index) == [0, 1, 5]
    assert list(sweep_front(s.rename(columns={"aw.seat": "c"}), "st", comfort="c").index) == [0, 1, 5]


def knee_by_cross_products(front, x, y, senses=("min", "min")):
    """The knee by its definition, computed apart from the module: both axes scaled to [0, 1]
    over the finite rows, the extremes a (least x, then least y) and b (least y, then least x),
    each point's distance from the line ab as the 2-D cross product (b - a) x (p - a) / |b - a|,
    counted positive on the side of the ideal point (0, 0); the point farthest on that side,
    else (no point beyond 1e-12) the one nearest the ideal point. Returns the row's label."""
    sign = {"min": 1.0, "max": -1.0}
    pts = [(lab, sign[senses[0]] * float(px), sign[senses[1]] * float(py))
           for lab, px, py in zip(front.index, front[x], front[y])]
    pts = [p for p in pts if math.isfinite(p[1]) and math.isfinite(p[2])]
    xs, ys = [p[1] for p in pts], [p[2] for p in pts]
    sx, sy = (max(xs) - min(xs)) or 1.0, (max(ys) - min(ys)) or 1.0
    scaled = [(lab, (px - min(xs)) / sx, (py - min(ys)) / sy) for lab, px, py in pts]
    a = min(scaled, key=lambda p: (p[1], p[2]))
    b = min(scaled, key=lambda p: (p[2], p[1]))
    ex, ey = b[1] - a[1], b[2] - a[2]
    length = math.hypot(ex, ey)
    best, best_d = None, -math.inf
    if length > 0:
        ideal_side = math.copysign(1.0, ex * (0.0 - a[2]) - ey * (0.0 - a[1]))
        for lab, px, py in scaled:
            d = ideal_side * (ex * (py - a[2]) - ey * (px - a[1])) / length
            if d > best_d:
                best, best_d = lab, d
    if best_d > 1e-12:
        return best
    return min(scaled, key=lambda p: math.hypot(p[1], p[2]))[0]


def test_knee_where_the_bulge_is_not_the_point_nearest_the_ideal():
    """Guards the knee's chord distance itself (its sign, the normal, the scaling, the 1e-12
    threshold and the pick of the largest): on (0, 1), (0.05, 0.6), (0.4, 0.4), (1, 0) the
    farthest point inside the chord x + y = 1 is (0.05, 0.6) (distance 0.35 / sqrt 2 against
    0.2 / sqrt 2), while the nearest to the ideal point is (0.4, 0.4) (0.566 against 0.602),
    so a knee that fell back, or measured the wrong distance, picks another point."""
    f = pd.DataFrame({"x": [0.0, 0.05, 0.4, 1.0], "y": [1.0, 0.6, 0.4, 0.0]}, index=list("abcd"))
    assert knee(f, "x", "y").name == "b" == knee_by_cross_products(f, "x", "y")
    # Different units on each axis: the scaling to [0, 1] makes them irrelevant.
    g = f.assign(x=f["x"] * 2e4 + 3e3, y=f["y"] * 0.01 + 0.02)
    assert knee(g, "x", "y").name == "b"
    assert knee(g.iloc[::-1], "x", "y").name == "b"


def test_knee_fallback_with_offset_axes_and_a_nan_row():
    """Guards the fallback's distance to the ideal point: it is measured from each axis's
    minimum (a shift of the data must not move the pick), and rows with a NaN are never picked
    (their distance is +inf, not a value argmin cannot compare). Points on a straight line:
    after scaling, (0.5, 0.5) is the nearest to (0, 0)."""
    line = pd.DataFrame({"x": [5.0, 5.5, 6.0], "y": [12.0, 11.0, 10.0]}, index=list("pqr"))
    assert knee(line, "x", "y").name == "q" == knee_by_cross_products(line, "x", "y")
    with_nan = pd.concat([line, pd.DataFrame({"x": [math.nan], "y": [0.0]}, index=["z"])])
    assert knee(with_nan, "x", "y").name == "q"
    assert knee(pd.concat([with_nan.iloc[[3]], with_nan.iloc[:3]]), "x", "y").name == "q"


def test_knee_degenerate_fronts_need_no_division_by_zero():
    """Guards the degenerate cases: a single point, identical points or a constant axis have
    no chord (its length is 0) and must go straight to the fallback, without a 0/0 and its
    RuntimeWarning."""
    import warnings
    cases = [pd.DataFrame({"x": [1.0], "y": [2.0]}, index=["only"]),
             pd.DataFrame({"x": [1.0, 1.0], "y": [2.0, 2.0]}, index=["m", "n"]),
             pd.DataFrame({"x": [1.0, 1.0, 1.0], "y": [3.0, 2.0, 4.0]}, index=["u", "v", "w"])]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert [knee(c, "x", "y").name for c in cases] == ["only", "m", "v"]
    assert [knee_by_cross_products(c, "x", "y") for c in cases] == ["only", "m", "v"]


def test_knee_with_dominated_rows_against_the_definition():
    """Guards the chord's end points and its normal when the table holds dominated rows (which
    the docstring allows): they stretch the scaled axes, so the extremes need not be (0, 1) and
    (1, 0), the chord can be shorter than 1 and the ideal point's side must come from the
    extremes themselves. Random clouds, compared with the cross-product definition; and a hand
    case whose chord from (0, 0.6) to (0.6, 0) is shorter than 1."""
    rng = np.random.default_rng(5)
    for trial in range(60):
        n = int(rng.integers(3, 12))
        pts = rng.random((n, 2)) * [rng.choice([1.0, 1e3]), rng.choice([1.0, 1e-2])] + rng.normal(0, 5, 2)
        f = pd.DataFrame(pts, columns=["x", "y"], index=[f"r{i}" for i in range(n)])
        for senses in (("min", "min"), ("max", "min")):
            assert knee(f, "x", "y", senses=senses).name == knee_by_cross_products(f, "x", "y", senses), \
                (trial, senses)
    hand = pd.DataFrame({"x": [0.0, 0.6, 0.25, 0.05, 1.0], "y": [0.6, 0.0, 0.25, 0.4, 1.0]},
                        index=["A", "B", "D1", "D2", "C"])
    # D2 lies farther inside the chord x + y = 0.6 (0.15 / sqrt 2) than D1 (0.1 / sqrt 2),
    # but D1 is nearer the ideal point.
    assert knee(hand, "x", "y").name == "D2" == knee_by_cross_products(hand, "x", "y")
    # A short chord from (0, 1e-3) to (1e-4, 0) and a point 1e-8 inside it: still a bulge.
    tiny = pd.DataFrame({"x": [0.0, 1e-4, 0.5e-4, 1.0], "y": [1e-3, 0.0, 0.5e-3 - 1e-8, 1.0]},
                        index=["A", "B", "D", "C"])
    assert knee(tiny, "x", "y").name == "D" == knee_by_cross_products(tiny, "x", "y")


def test_baseline_position_on_one_point_and_empty_fronts():
    """Guards the empty-front shortcut: it must take only an empty front (a one-point front is
    compared like any other) and return a real bool and an empty table (the JSON summary reads
    its length)."""
    one = pd.DataFrame({"aw": [0.3], "st": [0.02]}, index=["k"])
    pos = baseline_position(one, {"aw": 0.5, "st": 0.03}, "aw", "st")
    assert pos.dominated is True and list(pos.dominated_by.index) == ["k"]
    assert pos.best_at_equal_other.name == "k" and pos.comfort_gain == pytest.approx(0.2, abs=1e-15)
    empty = baseline_position(one.iloc[:0], {"aw": 0.5, "st": 0.03}, "aw", "st")
    assert empty.dominated is False and len(empty.dominated_by) == 0 and empty.best_at_equal_other is None
    assert (empty.x, empty.y) == ("aw", "st")
    assert math.isnan(empty.comfort_gain) and math.isnan(empty.comfort_gain_pct)
    d = empty.to_dict()
    assert d["x"] == "aw" and d["y"] == "st" and d["n_dominating"] == 0 and d["dominated_by"] == []
    assert math.isnan(d["comfort_gain"]) and math.isnan(d["comfort_gain_pct"])


def test_baseline_best_point_at_equal_other_by_hand():
    """Guards the pick of the best comfort among the front points whose other value is equal
    to or better than the baseline's: the least comfort value wherever it stands in the front's
    row order; "equal" including exact equality when rtol = 0; and rtol relative to the
    baseline's value (rtol * |y|, so a 5e-7 relative excess counts at y = 100 as at y = 0.03)."""
    front = pd.DataFrame({"aw": [0.30, 0.35, 0.45, 0.60], "st": [0.040, 0.030, 0.020, 0.010]},
                         index=["a", "b", "c", "d"])
    for order in (front, front.iloc[::-1], front.iloc[[2, 3, 1, 0]]):
        pos = baseline_position(order, {"aw": 0.5, "st": 0.03}, "aw", "st")
        assert pos.best_at_equal_other.name == "b" and pos.comfort_gain == pytest.approx(0.15, abs=1e-15)
    exact = baseline_position(front, {"aw": 0.5, "st": 0.03}, "aw", "st", rtol=0.0)
    assert exact.best_at_equal_other.name == "b"
    big = pd.DataFrame({"aw": [0.30, 0.40], "st": [100.00005, 120.0]}, index=["p", "q"])
    assert baseline_position(big, {"aw": 0.5, "st": 100.0}, "aw", "st").best_at_equal_other.name == "p"
    assert baseline_position(big, {"aw": 0.5, "st": 100.0}, "aw", "st", rtol=1e-7).best_at_equal_other is None
    small = front.assign(st=front["st"] * (1 + 5e-7))
    assert baseline_position(small, {"aw": 0.5, "st": 0.03}, "aw", "st").best_at_equal_other.name == "b"


def test_sweep_bounds_skip_missing_values():
    """Guards the float conversion of the values a sweep's bounds are spread over: None (a
    missing value) is skipped like NaN, and numbers given as text count as numbers."""
    np.testing.assert_array_equal(sweep_bounds([3.0, None, 1.0], 3), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(sweep_bounds(["0.5", "2.5"], 3), [0.5, 1.5, 2.5])
