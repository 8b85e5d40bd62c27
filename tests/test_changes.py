"""What each change of the chosen design buys (truckride.study.changes)."""
import pandas as pd
import pytest

from truckride.problem.design import DesignProblem, Scenario, default_variables
from truckride.study import changes


@pytest.fixture(scope="module")
def problem():
    return DesignProblem(default_variables(names=("seat.stiffness", "seat.damping", "fifth_wheel.stiffness")),
                         [Scenario("iso8608-C", 60.0)], rate_laws="linear")


def test_resetting_the_only_change_gives_the_baseline(problem):
    # Only the seat stiffness differs from the baseline (and sits at its lower bound): its
    # reset is the baseline itself, evaluated on its own; resetting an unchanged variable
    # changes nothing, to the last bit.
    base = dict(zip(problem.names, problem.baseline()))
    chosen = {**base, "seat.stiffness": problem.lower[0]}
    t = changes.change_contributions(problem, base, chosen).set_index("variable")
    want = problem.evaluate(problem.baseline())["objective"] / problem.evaluate(problem.as_array(chosen))["objective"]
    assert t.loc["seat.stiffness", "change_pct"] == pytest.approx(100 * (want - 1), rel=1e-12)
    assert t.loc["seat.stiffness", "change_pct"] > 0            # the soft seat does buy comfort here
    assert t.loc["seat.damping", "change_pct"] == 0.0 and t.loc["fifth_wheel.stiffness", "change_pct"] == 0.0
    assert t.loc["seat.stiffness", "at_bound"] == "lower" and t.loc["seat.damping", "at_bound"] == ""
    assert t.loc["seat.stiffness", "ratio"] == pytest.approx(0.25, rel=1e-12)
    assert list(t.reset_index().columns) == changes.COLUMNS


def test_at_bound_tolerance():
    assert changes.at_bound(1.0, 1.0, 2.0) == "lower"
    assert changes.at_bound(2.0 - 1e-9, 1.0, 2.0) == "upper"
    assert changes.at_bound(1.0 + 1e-3, 1.0, 2.0) == ""


def _data(elasticity_pct):
    # Objective 0.4; the seat stiffness at its lower bound with a shadow price giving the
    # elasticity asked for; the damping inside its range (no price).
    ch = pd.DataFrame([["seat.stiffness", 8000.0, 2000.0, 0.25, "lower", 0.4, 0.43, 7.5, True, "x", 0.1],
                       ["seat.damping", 800.0, 900.0, 1.125, float("nan"), 0.4, 0.401, 0.25, True, "x", 0.1]],
                      columns=changes.COLUMNS)
    sens = pd.DataFrame({"setting": ["seat.stiffness (lower bound)", "seat.travel"],
                         "relaxed": [-elasticity_pct / 100 * 0.4, -0.01]})
    return {"changes": ch, "sensitivity": sens}


def test_the_conclusion_says_whether_the_design_rests_on_the_range():
    assert changes.bound_elasticities(_data(0.05)) == {"seat.stiffness": ("lower", pytest.approx(0.05))}
    (low,) = changes.report_summary(_data(0.05))
    assert "1 variable(s) end at a bound" in low and "does not rest on the range" in low
    (high,) = changes.report_summary(_data(0.5))
    assert "rests on the search range at seat.stiffness" in high
    assert changes.report_summary({"changes": None, "sensitivity": None}) == []


def test_section_lists_every_variable_largest_rise_first():
    s = changes.report_section(_data(0.05))
    (table,) = [b for b in s.blocks if hasattr(b, "rows")]
    assert [r[0] for r in table.rows] == ["seat.stiffness", "seat.damping"]
    assert table.rows[0][-1] == "-0.050 %" and table.rows[1][-1] == "–"
    assert changes.report_section({"changes": None}) is None
