"""Shadow prices of active limits (truckride.search.nlp.limit_sensitivity), checked by re-solving.

The prediction is first order (envelope theorem): moving a limit by a small step changes the
optimal objective by the shadow price times the step, plus a second-order term. With steps of
2-4 % of the limit the second-order term was under 2 % of the change here, so the 5 % tolerance
leaves room for it and for IPOPT's tolerance (1e-10 on an objective change of ~1e-3 m/s^2).
"""
import dataclasses

import pytest

from truckride.problem.design import DesignProblem, Scenario, default_variables
from truckride.search.nlp import optimise

NAMES = ("seat.stiffness", "seat.damping", "cab.front_mount.stiffness", "fifth_wheel.stiffness",
         "fifth_wheel.damping")
SCENARIOS = [Scenario("smooth-highway", 60.0, "laden", 1.0), Scenario("iso8608-C", 60.0, "laden", 0.5),
             Scenario("smooth-highway", 60.0, "unladen", 0.5)]
SETTINGS = dict(max_iter=300, tol=1e-10)


def _problem(load_cases=None, constraints=None):
    from truckride.physics.vehicle import Vehicle
    lc = load_cases or {"laden": Vehicle.reference(), "unladen": Vehicle.unladen()}
    return DesignProblem(default_variables(lc["laden"], names=NAMES), SCENARIOS, constraints=constraints,
                         load_cases=lc)


@pytest.fixture(scope="module")
def solved():
    p = _problem()
    res = optimise(p, n_starts=1, **SETTINGS)
    assert res.success, res.message
    return p, res


def test_active_limits_are_reported_in_engineering_units(solved):
    _, res = solved
    s = res.limit_sensitivity
    assert len(s) and set(s["kind"]) <= {"limit", "bound"}
    travel = s[s["setting"].str.endswith("_travel")]
    assert len(travel) and (travel["step_label"] == "mm").all()
    # Relaxing an active limit or bound can only help (to solver precision); for an upper limit
    # relaxing is raising it, for a lower limit or bound lowering it.
    assert (s["relaxed"] <= 1e-9).all()
    upper = ~s["setting"].str.contains("lower")
    assert (s.loc[upper, "relaxed"] == s.loc[upper, "d_objective"]).all()


def test_moving_the_seat_travel_changes_the_optimum_as_predicted(solved):
    """Both seat stops bind (a levelled seat has no offset, so bump and rebound are one limit):
    giving the seat 1 mm more travel each way changes the optimum by the sum of the two prices."""
    p, res = solved
    s = res.limit_sensitivity.set_index("setting")
    keys = [k for k in ("seat.bump_travel", "seat.rebound_travel") if k in s.index]
    assert keys, s.index.tolist()
    predicted = sum(s.loc[k, "d_objective"] for k in keys)          # per mm
    step = 1e-3
    lc = {name: v.replace({"seat.bump_travel": v.seat.bump_travel + step,
                           "seat.rebound_travel": v.seat.rebound_travel + step})
          for name, v in p.load_cases.items()}
    moved = optimise(_problem(lc), starts=[p.as_array(res.best.x)], **SETTINGS)
    assert moved.success
    assert moved.best.objective - res.best.objective == pytest.approx(predicted, rel=0.05)


def test_moving_a_study_limit_changes_the_optimum_as_predicted(solved):
    """The tightest active limit of the DesignLimits (a ride-height or tyre limit), moved by a
    small step, against its shadow price."""
    p, res = solved
    s = res.limit_sensitivity
    rows = s[s["setting"].str.startswith("constraints.") & (s["d_objective"].abs() > 1e-6)]
    assert len(rows), s["setting"].tolist()
    r = rows.iloc[0]
    field = r["setting"][len("constraints."):]
    step = 0.02 * r["value"]
    c = dataclasses.replace(p.constraints, **{field: r["value"] + step})
    moved = optimise(_problem(constraints=c), starts=[p.as_array(res.best.x)], **SETTINGS)
    assert moved.success
    assert moved.best.objective - res.best.objective == pytest.approx(r["d_objective"] * step / r["step"], rel=0.05)


@pytest.mark.parametrize("workers", ["threads", "processes"])
def test_every_start_driver_keeps_the_shadow_prices(solved, workers):
    """Guards against a start driver that drops IPOPT's multipliers: studies run their starts
    on two threads, and an empty table there once left the report without shadow prices."""
    p, res = solved
    two = optimise(p, starts=[p.as_array(res.best.x)] * 2, n_jobs=2, workers=workers, **SETTINGS)
    assert len(two.limit_sensitivity) == len(res.limit_sensitivity) > 0
    # The same active settings with the same total effect. Not the same order: the seat's
    # bump and rebound travel are equal, so their two constraints are one, and IPOPT splits
    # its multiplier between them as its path decides (restarted at the optimum, the split
    # differs from the run from the baseline in the 5th digit).
    assert sorted(two.limit_sensitivity["setting"]) == sorted(res.limit_sensitivity["setting"])
    assert two.limit_sensitivity["d_objective"].sum() == pytest.approx(res.limit_sensitivity["d_objective"].sum(),
                                                                       rel=1e-4)
