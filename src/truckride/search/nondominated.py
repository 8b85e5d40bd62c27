"""Non-dominated filtering: the rows of a table no other row beats in every objective.

Used by the grid (its non-dominated designs), the Pareto fronts and the report. Row j dominates
row i when it is no worse in every objective and better in one (Deb, Multi-Objective
Optimization Using Evolutionary Algorithms, 2001, def. 2.5).
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from truckride.errors import ParameterError, unknown_name_error

SENSES = ("min", "max")


def as_min_matrix(df: pd.DataFrame, objectives) -> np.ndarray:
    """Objective columns as an (n, m) float array, every one to be minimised."""
    if not isinstance(objectives, dict):
        objectives = {col: "min" for col in objectives}
    if not objectives:
        raise ParameterError("objectives", objectives, "must name at least one column")
    cols = []
    for name, sense in objectives.items():
        if name not in df.columns:
            raise unknown_name_error("objective column", name, [str(c) for c in df.columns])
        if sense not in SENSES:
            raise unknown_name_error(f"sense of {name}", sense, SENSES)
        v = pd.to_numeric(df[name], errors="coerce").to_numpy(dtype=float)
        cols.append(v if sense == "min" else -v)
    return np.column_stack(cols)


#: Rows compared at once. A block is checked against the front so far and against itself, so
#: the work is about n (front + block) m: measured on the benchmark grid's 1,385 feasible
#: designs in 5 objectives, 128 took 11 ms against 26 ms for 512 (16: 15 ms); on 20,000
#: random points in 3, 100 ms against 114 ms.
BLOCK = 128


def non_dominated_mask(F: np.ndarray, keep: str = "all", block: int = BLOCK) -> np.ndarray:
    """Boolean mask of the non-dominated rows of ``F`` (all columns minimised).

    Row j dominates row i when F[j] <= F[i] everywhere and F[j] < F[i] somewhere. Rows with a
    NaN are never kept.

    Parameters
    ----------
    F : ndarray, (n, m)
    keep : {"all", "first"}
        Identical non-dominated rows: keep every copy (``"all"``; none of them dominates
        another) or only the first in row order (``"first"``).
    block : int
        Rows compared at once; bounds the memory to ``block * front size * m`` booleans.
    """
    F = np.asarray(F, dtype=float)
    if F.ndim != 2:
        raise ParameterError("F", F.shape, "must be a 2-D array (points x objectives)")
    if keep not in ("all", "first"):
        raise unknown_name_error("keep", keep, ("all", "first"))
    n = len(F)
    mask = np.zeros(n, dtype=bool)
    valid = np.flatnonzero(np.all(np.isfinite(F), axis=1))
    if len(valid) == 0:
        return mask
    G = F[valid]
    # A dominator has a smaller or (after rounding) equal coordinate sum and is lexicographically
    # smaller, so in this order every dominator precedes the point it dominates: each block need
    # only be checked against the front found so far and against itself.
    order = np.lexsort(tuple(G[:, ::-1].T) + (G.sum(axis=1),))
    G = G[order]
    front = np.empty((0, G.shape[1]))
    kept: list[np.ndarray] = []
    for lo in range(0, len(G), block):
        B = G[lo:lo + block]
        ok = np.ones(len(B), dtype=bool)
        if len(front):
            le = np.all(front[None, :, :] <= B[:, None, :], axis=2)
            lt = np.any(front[None, :, :] < B[:, None, :], axis=2)
            ok &= ~np.any(le & lt, axis=1)
        # Survivors only: a block point dominated by a dropped one is dominated by the front too.
        s = np.flatnonzero(ok)
        S = B[s]
        le = np.all(S[None, :, :] <= S[:, None, :], axis=2)     # [i, j]: S[j] <= S[i]
        lt = np.any(S[None, :, :] < S[:, None, :], axis=2)
        ok[s[np.any(le & lt, axis=1)]] = False
        front = np.vstack([front, B[ok]])
        kept.append(lo + np.flatnonzero(ok))
    idx = valid[order[np.concatenate(kept)]]
    if keep == "first":
        # Among identical rows keep the one that comes first in the input.
        idx = np.sort(idx)
        _, first = np.unique(F[idx], axis=0, return_index=True)
        idx = idx[first]
    mask[idx] = True
    return mask


def non_dominated(df: pd.DataFrame, objectives, keep: str = "all") -> pd.DataFrame:
    """Rows of ``df`` that no other row dominates.

    Parameters
    ----------
    df : DataFrame
    objectives : dict of str to {"min", "max"}, or sequence of str
        Column name -> sense; a sequence of names minimises each.
    keep : {"all", "first"}
        Identical points: all copies kept (default) or only the first.

    Returns
    -------
    DataFrame
        The non-dominated rows, in their original order and with their original index.
        Rows with a NaN objective are dropped.
    """
    return df[non_dominated_mask(as_min_matrix(df, objectives), keep=keep)]
