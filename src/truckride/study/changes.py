"""What each change of the chosen design buys, and whether the design rests on the search range.

A recommended design changes many parts at once. Each row of ``changes.csv`` puts one variable
back at its baseline value, keeps the others at the chosen design and evaluates the problem
with its final limits: the rise of the objective is what that change buys, where the others
are, and a limit the reset breaks is named. The changes interact, so the rows do not add up,
and a reset may break a limit the other changes hold: a row says which changes matter, it is
not a design.

A variable that ends at a bound of the design space gets the bound's shadow price
(``limit_sensitivity.csv``, relaxing the bound by 1 %). Design bounds are the study's search
range (``[design] factors``, or a variable's own ``lower`` and ``upper``), not hardware limits.
Where the objective's elasticity to a bound (its change in % per 1 % of the bound) exceeds
:data:`BOUND_ELASTICITY`, the report says that the recommendation rests on the range.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from truckride.runlock import to_csv_atomic

#: Elasticity of the objective to a design bound (% per 1 % of the bound) above which the report
#: says the chosen design rests on the search range. At 0.1 a range 10 % wider buys under 1 % of
#: the objective, about the agreement of the frequency-domain prediction with the time-domain
#: check in the committed studies (results/*/verification/roads.csv): less is not a finding.
BOUND_ELASTICITY = 0.1
#: A variable within this share of its range from a bound is at that bound (IPOPT ends within
#: its bound tolerance of it, about 1e-8 of the range).
AT_BOUND = 1e-6
COLUMNS = ["variable", "baseline", "chosen", "ratio", "at_bound", "objective_chosen", "objective_reset",
           "change_pct", "feasible_reset", "binding_reset", "min_margin_reset"]


def at_bound(value: float, lower: float, upper: float) -> str:
    """``"lower"``, ``"upper"`` or ``""``: where ``value`` sits in ``[lower, upper]``."""
    tol = AT_BOUND * (upper - lower)
    return "lower" if value <= lower + tol else "upper" if value >= upper - tol else ""


def change_contributions(problem, baseline: dict, chosen: dict) -> pd.DataFrame:
    """One row per variable: the chosen design with that variable back at its baseline value.

    Parameters
    ----------
    problem : DesignProblem
        With the study's final limits.
    baseline, chosen : dict
        Variable name -> value.

    Returns
    -------
    DataFrame
        :data:`COLUMNS`; ``change_pct`` is 100 (objective_reset / objective_chosen - 1).
    """
    x = problem.as_array(chosen)
    resets = np.repeat(x[None], len(problem.names) + 1, axis=0)
    for i, name in enumerate(problem.names):
        resets[i + 1, i] = baseline[name]
    table = problem.evaluate_batch(resets)
    ref = float(table["objective"].iloc[0])
    rows = []
    for i, v in enumerate(problem.variables):
        r = table.iloc[i + 1]
        rows.append({"variable": v.name, "baseline": baseline[v.name], "chosen": chosen[v.name],
                     "ratio": chosen[v.name] / baseline[v.name] if baseline[v.name] else math.nan,
                     "at_bound": at_bound(chosen[v.name], v.lower, v.upper), "objective_chosen": ref,
                     "objective_reset": float(r["objective"]), "change_pct": 100.0 * (float(r["objective"]) / ref - 1.0),
                     "feasible_reset": bool(r["feasible"]), "binding_reset": r["binding"],
                     "min_margin_reset": float(r["min_margin"])})
    return pd.DataFrame(rows, columns=COLUMNS)


def write(problem, designs: dict, out_dir: Path) -> None:
    """``changes.csv`` for ``designs["chosen"]`` against ``designs["baseline"]``."""
    to_csv_atomic(change_contributions(problem, designs["baseline"], designs["chosen"]),
                  Path(out_dir) / "changes.csv", index=False)


def bound_elasticities(data) -> dict:
    """Variable -> (bound side, elasticity in % per 1 %) of the variables at a design bound that
    have a shadow price, from the results' ``changes.csv`` and ``limit_sensitivity.csv``."""
    changes, sens = data.get("changes"), data.get("sensitivity")
    if changes is None or sens is None or "setting" not in sens:
        return {}
    price = dict(zip(sens["setting"], sens["relaxed"]))
    out = {}
    for _, r in changes.iterrows():
        side = r["at_bound"] if isinstance(r["at_bound"], str) else ""
        relaxed = price.get(f"{r['variable']} ({side} bound)") if side else None
        if relaxed is not None and math.isfinite(relaxed) and r["objective_chosen"] > 0:
            out[r["variable"]] = (side, -100.0 * relaxed / r["objective_chosen"])
    return out


def report_summary(data) -> list[str]:
    """A sentence for the conclusion: the variables at a design bound and what the bounds are worth."""
    worth = bound_elasticities(data)
    if not worth:
        return []
    names = "; ".join(f"{n} ({side}, {e:.2g} % per 1 %)" for n, (side, e) in worth.items())
    rests = [n for n, (_, e) in worth.items() if e > BOUND_ELASTICITY]
    if rests:
        verdict = (f"the recommendation rests on the search range at {', '.join(rests)}: a wider range would buy "
                   "more; check whether such hardware exists before widening it")
    else:
        verdict = (f"every elasticity is below {BOUND_ELASTICITY:g}, so the recommendation does not rest on the "
                   "range, which is the study's search choice rather than a hardware limit")
    return [f"{len(worth)} variable(s) end at a bound of the design space, with the objective's change per 1 % "
            f"of the bound: {names}; {verdict}."]


def report_section(data):
    """The report's section "What each change buys"."""
    from truckride.report import Section
    changes = data.get("changes")
    if changes is None:
        return None
    s = Section("What each change buys")
    s.text("Each row puts one variable back at its baseline value and keeps the others at the chosen design, "
           "under the study's final limits. The objective's rise is what that change buys; a reset that breaks "
           "a limit names it. The changes interact, so the rows do not add up. A variable at a bound of the "
           "design space (the study's search range, not a hardware limit) carries the bound's shadow price: "
           "the objective's change in % if the bound were relaxed by 1 %.")
    worth = bound_elasticities(data)
    rows = []
    for _, r in changes.sort_values("change_pct", ascending=False).iterrows():
        side = r["at_bound"] if isinstance(r["at_bound"], str) else ""
        e = worth.get(r["variable"])
        rows.append([r["variable"], r["baseline"], r["chosen"], r["ratio"], side or "–",
                     f"{r['change_pct']:+.2f} %", "yes" if r["feasible_reset"] else f"no: {r['binding_reset']}",
                     f"{-e[1]:+.3f} %" if e else "–"])
    s.table(["variable", "baseline", "chosen", "chosen / baseline", "at bound", "objective with it reset",
             "reset feasible", "bound relaxed 1 %"], rows,
            "One variable at a time back at its baseline value, the others at the chosen design; largest rise first.")
    return s
