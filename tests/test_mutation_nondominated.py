"""Non-dominated filtering against the definition, on the inputs its first mutation run missed.

Written against the survivors of ``python studies/mutation.py nondominated``; each test says
which bug it guards against. The reference is the definition of dominance checked pair by
pair (Deb, Multi-Objective Optimization Using Evolutionary Algorithms, 2001, def. 2.5), not
the module's sorted, blocked sweep.
"""
import math

import numpy as np
import pandas as pd

from truckride.search.nondominated import as_min_matrix, non_dominated, non_dominated_mask


def dominated_by_definition(F) -> np.ndarray:
    """Row i is kept when all its values are finite and no finite row j has F[j] <= F[i]
    everywhere and F[j] < F[i] somewhere (O(n^2) loops over Python floats)."""
    rows = [[float(v) for v in r] for r in F]
    ok = [all(math.isfinite(v) for v in r) for r in rows]
    keep = []
    for i, ri in enumerate(rows):
        keep.append(ok[i] and not any(
            ok[j] and all(a <= b for a, b in zip(rj, ri)) and any(a < b for a, b in zip(rj, ri))
            for j, rj in enumerate(rows)))
    return np.array(keep, dtype=bool)


def test_boolean_and_integer_objectives_are_read_as_numbers():
    """Guards against the objective columns losing their float conversion in as_min_matrix:
    NumPy refuses to negate a boolean array, so a True/False column to maximise (a "feasible"
    flag, say) would raise, and integer columns would stay integers. The reference is the
    same table with the columns cast to float by hand."""
    df = pd.DataFrame({"aw": [0.40, 0.30, 0.35, 0.30], "ok": [True, False, True, True],
                       "n": [3, 2, 1, 2]}, index=list("pqrs"))
    as_float = df.astype({"ok": float, "n": float})
    for objectives in ({"aw": "min", "ok": "max"}, {"aw": "min", "ok": "max", "n": "min"},
                       {"ok": "max", "n": "max"}):
        expected = as_float[dominated_by_definition(np.column_stack(
            [as_float[c] if s == "min" else -as_float[c] for c, s in objectives.items()]))]
        got = non_dominated(df, objectives)
        assert list(got.index) == list(expected.index), objectives
    # By hand: minimising aw and maximising ok, s (0.30, True) beats q (0.30, False), r and p.
    assert list(non_dominated(df, {"aw": "min", "ok": "max"}).index) == ["s"]
    F = as_min_matrix(df, {"ok": "max", "n": "min"})
    assert F.dtype == np.float64
    np.testing.assert_array_equal(F, [[-1.0, 3.0], [0.0, 2.0], [-1.0, 1.0], [-1.0, 2.0]])


def test_mask_of_nested_lists_with_missing_values_and_text():
    """Guards against the input losing its float conversion in non_dominated_mask: a list of
    rows with None for a missing value (as read from JSON) must drop that row like a NaN, and
    numbers given as text must be compared as numbers, not fail in np.isfinite."""
    rows = [[1.0, None], [2.0, 1.0], [3.0, 2.0], [0.5, 4.0], [None, None]]
    expected = dominated_by_definition([[math.nan if v is None else v for v in r] for r in rows])
    np.testing.assert_array_equal(non_dominated_mask(rows), expected)
    assert expected.tolist() == [False, True, False, True, False]      # by hand
    text = [["2", "1"], ["3", "2"], ["0.5", "4"], ["10", "0.25"]]
    np.testing.assert_array_equal(non_dominated_mask(text), [True, False, True, True])
    np.testing.assert_array_equal(non_dominated_mask(text, keep="first"), [True, False, True, True])


def test_dominator_with_the_same_rounded_sum_in_a_later_block():
    """Guards the sort that lets each block be checked only against the front found before
    it: ties in the coordinate sum must be broken by every coordinate. At 1e17 the spacing of
    floats is 16, so (1, 1e17) and (0, 1e17) have the same rounded sum although the second
    dominates the first; put first in the input and in its own block (block=1), the first
    must still be dropped. Three columns: the pair differs in the middle one only."""
    cases = [np.array([[1.0, 1e17], [0.0, 1e17], [2e17, 0.0]]),
             np.array([[5.0, 1.0, 1e17], [5.0, 0.0, 1e17], [0.0, 9.0, 2e17]])]
    for F in cases:
        assert F[0].sum() == F[1].sum()                   # the tie the sort must break
        expected = dominated_by_definition(F)
        assert expected.tolist() == [False, True, True]
        for block in (1, 2, 512):
            for keep in ("all", "first"):
                np.testing.assert_array_equal(non_dominated_mask(F, keep=keep, block=block), expected)
