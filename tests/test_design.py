"""Design space, scenarios, constraints and the one evaluate() (truckride.problem.design)."""
import math
import pickle

import numpy as np
import pytest

from truckride.problem.design import (DesignLimits, DesignProblem, Objective, Scenario, Variable,
                                      default_variables)
from truckride.errors import ParameterError
from truckride.problem.limits import axle_load_margins
from truckride.physics.model import RideModel
from truckride.physics.response import ride
from truckride.physics.vehicle import Vehicle


@pytest.fixture(scope="module")
def problem():
    # The linear model's paths (the paper's model); the equivalent damping of the vehicles'
    # damper laws and friction is tested in tests/test_equivalent.py.
    return DesignProblem(rate_laws="linear")


@pytest.fixture(scope="module")
def baseline(problem):
    return problem.evaluate(problem.baseline())


def test_reference_is_feasible_under_defaults(baseline):
    assert baseline["feasible"]
    assert baseline["min_margin"] >= 0


def test_objective_is_scenario_weighted_rms_of_seat_aw(problem, baseline):
    # Independent path: ride() on each scenario's vehicle, then the weighted RMS by hand.
    total, wsum = 0.0, 0.0
    for sc in problem.scenarios:
        aw = ride(problem.load_cases[sc.load_case], sc.road, sc.speed_kmh, problem.frequencies).weighted_rms("seat")
        assert baseline[f"aw.seat@{sc.label}"] == pytest.approx(aw, rel=1e-10)
        total += sc.weight * aw**2
        wsum += sc.weight
    assert baseline["objective"] == pytest.approx(math.sqrt(total / wsum), rel=1e-10)


def test_fast_path_equals_rebuilt_vehicles(problem):
    """The Woodbury batch path gives what a rebuilt vehicle gives, statics included."""
    rng = np.random.default_rng(3)
    X = np.exp(rng.uniform(np.log(problem.lower), np.log(problem.upper), (3, len(problem.names))))
    fast = problem.evaluate_batch(X)
    for i, x in enumerate(X):
        v = problem.vehicle(x)
        model = RideModel(v)
        sc = problem.scenarios[1]
        r = ride(model, sc.road, sc.speed_kmh, problem.frequencies)
        assert fast.loc[i, f"aw.seat@{sc.label}"] == pytest.approx(r.weighted_rms("seat"), rel=1e-9)
        statics = model.statics(reference=problem.base_model("laden"))
        assert fast.loc[i, f"fifth_wheel_stroke_rms@{sc.label}"] == pytest.approx(r.stroke_rms("fifth_wheel"),
                                                                                   rel=1e-9)
        # Travel to the bump stop: static offset + 3 sigma within the vehicle's travel.
        used = statics.elements.loc["fifth_wheel", "offset_m"] + 3 * r.stroke_rms("fifth_wheel")
        travel = v.fifth_wheel.bump_travel
        assert fast.loc[i, f"scenario_margin.travel.fifth_wheel.bump@{sc.label}"] == pytest.approx(
            (travel - used) / travel, rel=1e-9, abs=1e-12)
        assert fast.loc[i, "height.coupling.laden"] == pytest.approx(statics.heights["coupling"], abs=1e-12)
        margins = axle_load_margins(statics.axle_loads, problem.constraints.axle_limits.for_vehicle(v))
        assert fast.loc[i, "margin.axle_load.gross.laden"] == pytest.approx(
            margins.loc["gross", "relative_margin"], rel=1e-9)
        assert fast.loc[i, "margin.axle_load.steer.laden"] == pytest.approx(
            margins.loc["steer", "relative_margin"], rel=1e-9)


def test_slow_path_for_non_element_variables():
    # A component position is not an element k or c: the problem rebuilds vehicles.
    p = DesignProblem([Variable("component-1.x", 5.0, 9.0, "linear", 3)],
                      scenarios=[Scenario("smooth-highway", 60.0)], rate_laws="linear")
    assert not p.element_rates_only
    row = p.evaluate([7.0])
    r = ride(Vehicle.reference().replace({"component-1.x": 7.0}), "smooth-highway", 60.0)
    assert row["aw.component-1"] == pytest.approx(r.weighted_rms("component-1"), rel=1e-10)
    # Moving the component moves the axle loads: the slow path recomputes statics per design.
    statics = RideModel(Vehicle.reference().replace({"component-1.x": 7.0})).statics()
    assert row["margin.axle_load.gross.laden"] == pytest.approx(
        1 - statics.axle_loads["load_kg"].sum() / p.constraints.axle_limits.gross_limit_kg, rel=1e-9)
    assert row["margin.travel.component-1.mount.bump"] < 1


def test_constraints_react(problem):
    # A very soft (non-levelled) fifth wheel sags: under the laden kingpin load it runs out of
    # bump travel and the coupling drops; its travel margin is (travel - used) / travel.
    x = dict(zip(problem.names, problem.baseline()))
    soft_fw = problem.evaluate({**x, "fifth_wheel.stiffness": problem.lower[6]})
    assert soft_fw["margin.travel.fifth_wheel.bump"] < 0 and not soft_fw["feasible"]
    k0, k1 = problem.baseline()[6], problem.lower[6]
    kingpin = RideModel(Vehicle.reference()).statics().kingpin_load_N
    # Statics are determinate at the kingpin to within the tractor's compliance: the extra sag is
    # about F (1/k1 - 1/k0); the coupling (the trailer's point over the fifth wheel) drops by it.
    sag = kingpin * (1 / k1 - 1 / k0)
    assert 1.22 - soft_fw["height.coupling.laden"] == pytest.approx(sag, rel=0.05)
    # A very soft seat is levelled, so it never sags; it runs out of dynamic travel instead.
    soft_seat = problem.evaluate({**x, "seat.stiffness": problem.lower[0], "seat.damping": problem.lower[1]})
    assert soft_seat["margin.travel.seat.bump"] < 0
    assert soft_seat["margin.travel.seat.bump"] == pytest.approx(soft_seat["margin.travel.seat.rebound"], rel=1e-12)


def test_weighted_sum_objective():
    p = DesignProblem(objective=Objective({"seat": 1.0, "component-1": 0.5}))
    row = p.evaluate(p.baseline())
    assert row["objective"] == pytest.approx(row["aw.seat"] + 0.5 * row["aw.component-1"])


def test_grid_levels_and_scaling():
    v = Variable("seat.stiffness", 2e3, 32e3, "log", 5)
    np.testing.assert_allclose(v.level_values(), [2e3, 4e3, 8e3, 16e3, 32e3])
    assert Variable("seat.stiffness", 2e3, 32e3, "log", 3).level_values()[1] == 8000.0   # exactly the middle
    np.testing.assert_allclose(v.from_unit(v.to_unit(v.level_values())), v.level_values())
    lin = Variable("component-1.x", 4.0, 8.0, "linear", 3)
    np.testing.assert_allclose(lin.level_values(), [4.0, 6.0, 8.0])


def test_problem_pickles_and_config_round_trip(problem, baseline):
    clone = pickle.loads(pickle.dumps(problem))
    assert clone.evaluate(clone.baseline())["objective"] == baseline["objective"]
    cfg = problem.to_config()
    again = DesignProblem.from_config({"variables": cfg["variables"],
                                       "scenarios": [{k: s[k] for k in ("road", "speed_kmh", "load_case", "weight")}
                                                     for s in cfg["scenarios"]], "model": cfg["model"]})
    assert again.rate_laws == problem.rate_laws == "linear"
    assert again.evaluate(again.baseline())["objective"] == pytest.approx(baseline["objective"], rel=1e-12)


def test_bad_inputs():
    with pytest.raises(ParameterError, match="did you mean 'seat.stiffness'"):
        DesignProblem([Variable("seat.stifness", 1e3, 2e4)])
    with pytest.raises(ParameterError, match="reversed"):
        Variable("seat.stiffness", 2e4, 1e3)
    with pytest.raises(ParameterError, match="seat.stiffness bounds.*> 0"):
        DesignProblem([Variable("seat.stiffness", -1.0, 2e4, "linear")])
    with pytest.raises(ParameterError, match="empty grid"):
        Variable("seat.stiffness", 1e3, 2e4, "log", 0)
    with pytest.raises(ParameterError, match="scenario.weight"):
        Scenario("smooth-highway", 60.0, weight=-1.0)
    with pytest.raises(ParameterError, match="must not all be zero"):
        DesignProblem(scenarios=[Scenario("smooth-highway", 60.0, weight=0.0)])
    with pytest.raises(ParameterError, match="listed twice"):
        DesignProblem(scenarios=[Scenario("smooth-highway", 60.0), Scenario("smooth-highway", 60.0, weight=2.0)])
    with pytest.raises(ParameterError, match="load_case"):
        DesignProblem(scenarios=[Scenario("smooth-highway", 60.0, load_case="half")])
    with pytest.raises(ParameterError, match="objective location"):
        DesignProblem(objective=Objective({"sea": 1.0}))
    with pytest.raises(ParameterError, match="constraints.trailer_pitch_deg"):
        DesignLimits(trailer_pitch_deg=0.0)
    with pytest.raises(ParameterError, match="constraints.coupling_height_m"):
        DesignLimits(coupling_height_m=(1.3, 1.2))
    with pytest.raises(ParameterError, match="constraints.dlc_limit"):
        DesignLimits(dlc_limit=1.5)
    with pytest.raises(ParameterError, match="scenario.tyre_sigma_factor"):
        Scenario("smooth-highway", 60.0, tyre_sigma_factor=-2.0)
    p = DesignProblem(default_variables(names=("seat.stiffness",)), scenarios=[Scenario("smooth-highway", 60.0)])
    with pytest.raises(ParameterError, match="seat.stiffness.*within"):
        p.evaluate([1.0])


def test_dynamic_margins_per_scenario_and_overall(problem, baseline):
    # The overall margin of a dynamic constraint is the worst of its per-scenario margins.
    for name in ("travel.fifth_wheel.bump", "travel.seat.rebound", "tyre_contact.drive-2"):
        per = [baseline[f"scenario_margin.{name}@{sc.label}"] for sc in problem.scenarios]
        assert baseline[f"margin.{name}"] == min(per)
    # Tyre contact on one scenario, from ride() and the model's statics (independent path):
    # margin = 1 - 3 sigma_F / F_static.
    sc = problem.scenarios[2]
    r = ride(problem.load_cases[sc.load_case], sc.road, sc.speed_kmh, problem.frequencies)
    F = RideModel(problem.load_cases[sc.load_case]).statics().axle_loads.loc["drive-2", "load_N"]
    assert baseline[f"scenario_margin.tyre_contact.drive-2@{sc.label}"] == pytest.approx(
        1 - 3 * r.tyre_force_rms("drive-2") / F, rel=1e-9)


def test_scenario_with_a_users_own_road():
    sc = Scenario({"csp": 1e-6, "waviness": 2.0, "name": "test-track"}, 50.0)
    assert sc.road.csp == 1e-6 and sc.label == "laden:test-track@50"
    with pytest.raises(ParameterError, match="csp and waviness"):
        Scenario({"csp": 1e-6}, 50.0)
    with pytest.raises(ParameterError, match="did you mean 'waviness'"):
        Scenario({"csp": 1e-6, "wavines": 2.0}, 50.0)


def test_evaluate_batch_blocks_do_not_change_the_table():
    """Blocks of 7 designs fill the same preallocated table as one block: same columns, same
    dtypes (float metrics, object ``binding``, bool ``feasible``) and the same values as the
    designs evaluated one at a time (to rounding: a single design takes other BLAS paths)."""
    p = DesignProblem()
    rng = np.random.default_rng(2)
    X = p.lower + rng.random((20, len(p.names))) * (p.upper - p.lower)
    one = p.evaluate_batch(X)
    blocks = p.evaluate_batch(X, chunk=7)
    assert list(blocks.columns) == list(one.columns) and (blocks.dtypes == one.dtypes).all()
    assert all(isinstance(b, str) for b in blocks["binding"]) and blocks["feasible"].dtype == bool
    assert (one.drop(columns=["binding", "feasible"]).dtypes == np.float64).all()
    singles = [p.evaluate(x) for x in X[:3]]
    num = [c for c in one.columns if c not in ("binding", "feasible")]
    np.testing.assert_allclose(blocks[num].to_numpy(), one[num].to_numpy(), rtol=1e-12, atol=1e-12)
    for i, row in enumerate(singles):
        np.testing.assert_allclose([row[c] for c in num], one.loc[i, num].to_numpy(dtype=float),
                                   rtol=1e-12, atol=1e-12)
        assert row["feasible"] == one.loc[i, "feasible"]
