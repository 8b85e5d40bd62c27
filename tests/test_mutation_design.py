"""Design-problem building blocks: each validation error's field, value and rule, and the
variable scalings by hand arithmetic.

Written against the mutants that survive ``python studies/mutation.py design``; each test
says which kind of bug it guards against.
"""
import math

import numpy as np
import pytest

from conftest import assert_error_names
from truckride.problem.design import DesignLimits, Objective, Scenario, Variable, default_variables
from truckride.errors import ParameterError
from truckride.physics.vehicle import Vehicle


def _error(fn, *args, **kwargs) -> ParameterError:
    with pytest.raises(ParameterError) as err:
        fn(*args, **kwargs)
    return err.value


@pytest.mark.parametrize("args, field, value, words", [
    (("v", True, 2.0), "v.lower", True, "finite number"),
    (("v", "1", 2.0), "v.lower", "1", "finite number"),
    (("v", 1.0, math.inf), "v.upper", math.inf, "finite number"),
    (("v", 2.0, 2.0), "v.upper", 2.0, "must exceed lower = 2.0"),
    (("v", 3.0, 2.0), "v.upper", 2.0, "reversed or empty"),
    (("v", 1.0, 2.0, "cubic"), "v.scale", "cubic", "linear"),
    (("v", 0.0, 2.0, "log"), "v.lower", 0.0, "must be > 0 on a log scale"),
    (("v", 1.0, 2.0, "log", 0), "v.levels", 0, "integer >= 1"),
    (("v", 1.0, 2.0, "log", 2.0), "v.levels", 2.0, "integer >= 1"),
    (("v", 1.0, 2.0, "log", True), "v.levels", True, "integer >= 1"),
])
def test_variable_errors(args, field, value, words):
    """Guards every check of a Variable (field, value, rule)."""
    err = _error(Variable, *args)
    assert err.field == field and err.value == value and type(err.value) is type(value) and words in err.allowed


def test_variable_scalings_by_hand():
    """Guards the unit maps and grids: log scale u = ln(x / lo) / ln(hi / lo), so 2e3..32e3
    has 8e3 at u = 1/2 and levels 2e3, 8e3, 32e3; linear u = (x - lo) / (hi - lo); one level
    is the midpoint; a linear variable may start at 0 or below."""
    v = Variable("k", 2e3, 32e3, "log", 3)
    assert v.lower == 2e3 and type(v.lower) is float and v.scale == "log"
    np.testing.assert_array_equal(v.level_values(), [2e3, 8e3, 32e3])
    assert v.to_unit(8e3) == pytest.approx(0.5, abs=1e-15) and v.to_unit(2e3) == 0.0
    assert v.to_unit(32e3) == pytest.approx(1.0, abs=1e-15)
    assert v.from_unit(0.5) == pytest.approx(8e3, rel=1e-15) and v.from_unit(0.25) == pytest.approx(4e3, rel=1e-15)
    lin = Variable("c", -1.0, 3.0, "linear", 5)
    np.testing.assert_array_equal(lin.level_values(), [-1.0, 0.0, 1.0, 2.0, 3.0])
    assert lin.to_unit(0.0) == 0.25 and lin.from_unit(0.75) == 2.0
    np.testing.assert_array_equal(Variable("k", 2e3, 32e3, "log", 1).level_values(), [8e3])
    np.testing.assert_array_equal(Variable("c", 1.0, 3.0, "linear", 1).level_values(), [2.0])
    # Round-trip through the unit cube.
    x = np.array([2.5e3, 1.1e4, 3e4])
    np.testing.assert_allclose(v.from_unit(v.to_unit(x)), x, rtol=1e-14)
    # 12 significant digits: the geometric middle of 1 and 9 is 3 exactly.
    assert Variable("k", 1.0, 9.0, "log", 3).level_values()[1] == 3.0


def test_default_variables_are_factors_of_the_vehicle():
    """Guards the default bounds: 1/4 and 4 times the vehicle's value, log scale, the levels
    asked for."""
    v = Vehicle.reference()
    seat = default_variables(v, names=("seat.stiffness",), levels=5)[0]
    assert (seat.lower, seat.upper) == (v.seat.stiffness * 0.25, v.seat.stiffness * 4.0)
    assert seat.scale == "log" and seat.levels == 5
    other = default_variables(None, names=("seat.damping",), factors=(0.5, 2.0))[0]
    assert (other.lower, other.upper, other.levels) == (v.seat.damping * 0.5, v.seat.damping * 2.0, 3)
    assert len(default_variables()) == 12


@pytest.mark.parametrize("kwargs, field, value, words", [
    (dict(road={"csp": 1e-6, "waviness": 2.0, "nme": "x"}), "scenario.road key", "nme", "waviness"),
    (dict(road={"csp": 1e-6}), "scenario.road", {"csp": 1e-6}, "needs csp and waviness"),
    (dict(road={"waviness": 2.0}), "scenario.road", {"waviness": 2.0}, "needs csp and waviness"),
    (dict(speed_kmh=0.0), "scenario.speed_kmh", 0.0, "finite speed > 0 km/h"),
    (dict(speed_kmh=True), "scenario.speed_kmh", True, "finite speed > 0 km/h"),
    (dict(speed_kmh="60"), "scenario.speed_kmh", "60", "finite speed > 0 km/h"),
    (dict(speed_kmh=math.inf), "scenario.speed_kmh", math.inf, "finite speed > 0 km/h"),
    (dict(weight=-0.1), "scenario.weight", -0.1, "finite number >= 0"),
    (dict(weight=True), "scenario.weight", True, "finite number >= 0"),
    (dict(weight=math.nan), "scenario.weight", "nan", "finite number >= 0"),
    (dict(weight="1"), "scenario.weight", "1", "finite number >= 0"),
    (dict(tyre_sigma_factor=0.0), "scenario.tyre_sigma_factor", 0.0, "finite number > 0"),
    (dict(tyre_sigma_factor=True), "scenario.tyre_sigma_factor", True, "finite number > 0"),
    (dict(tyre_sigma_factor=math.inf), "scenario.tyre_sigma_factor", math.inf, "finite number > 0"),
    (dict(tyre_sigma_factor="3"), "scenario.tyre_sigma_factor", "3", "finite number > 0"),
    (dict(dlc_limit=1.0), "scenario.dlc_limit", 1.0, "dynamic load coefficient in (0, 1)"),
    (dict(dlc_limit=0.0), "scenario.dlc_limit", 0.0, "in (0, 1)"),
    (dict(dlc_limit=True), "scenario.dlc_limit", True, "in (0, 1)"),
    (dict(dlc_limit=math.nan), "scenario.dlc_limit", "nan", "in (0, 1)"),
])
def test_scenario_errors(kwargs, field, value, words):
    """Guards every check of a Scenario (field, value, rule)."""
    err = _error(Scenario, **{"road": "smooth-highway", "speed_kmh": 60.0, **kwargs})
    assert_error_names(err, field, value, words)


def test_scenario_accepts_its_edges():
    """Guards the boundaries: weight 0, integer speed, a custom surface named or not, the label."""
    s = Scenario({"csp": 2e-6, "waviness": 2.5}, 80, weight=0)
    assert s.road.name == "custom" and s.road.csp == 2e-6 and s.road.waviness == 2.5
    assert s.label == "laden:custom@80"
    named = Scenario({"csp": 2e-6, "waviness": 2.5, "name": "farm"}, 45.5, "unladen", tyre_sigma_factor=2.0,
                     dlc_limit=0.2)
    assert named.label == "unladen:farm@45.5" and named.tyre_sigma_factor == 2.0 and named.dlc_limit == 0.2


@pytest.mark.parametrize("kwargs, field, value, words", [
    (dict(coupling_height_change_m=0.0), "constraints.coupling_height_change_m", 0.0, "number > 0"),
    (dict(rear_deck_height_change_m=-1.0), "constraints.rear_deck_height_change_m", -1.0, "inf switches it off"),
    (dict(trailer_pitch_deg=True), "constraints.trailer_pitch_deg", True, "number > 0"),
    (dict(cab_pitch_deg="1"), "constraints.cab_pitch_deg", "1", "number > 0"),
    (dict(sigma_factor=math.nan), "constraints.sigma_factor", "nan", "number > 0"),
    (dict(tyre_sigma_factor=0), "constraints.tyre_sigma_factor", 0, "number > 0"),
    (dict(coupling_height_m="ab"), "constraints.coupling_height_m", "ab", "[lower, upper] in m"),
    (dict(coupling_height_m=1.2), "constraints.coupling_height_m", 1.2, "lower < upper"),
    (dict(coupling_height_m=(1.0, 2.0, 3.0)), "constraints.coupling_height_m", (1.0, 2.0, 3.0), "lower < upper"),
    (dict(coupling_height_m=(1.3, 1.2)), "constraints.coupling_height_m", (1.3, 1.2), "lower < upper"),
    (dict(coupling_height_m=(1.2, 1.2)), "constraints.coupling_height_m", (1.2, 1.2), "lower < upper"),
    (dict(coupling_height_m=(True, 1.2)), "constraints.coupling_height_m", (True, 1.2), "-inf/inf for no limit"),
    (dict(coupling_height_m=(1.0, "2")), "constraints.coupling_height_m", (1.0, "2"), "lower < upper"),
    (dict(tyre_contact=1), "constraints.tyre_contact", 1, "true or false"),
    (dict(dlc_limit=1.5), "constraints.dlc_limit", 1.5, "in (0, 1)"),
])
def test_constraints_errors(kwargs, field, value, words):
    """Guards every check of DesignLimits (field, value, rule)."""
    err = _error(DesignLimits, **kwargs)
    assert_error_names(err, field, value, words)


def test_constraints_normalise_and_accept_inf():
    """Guards the conversions (floats, a tuple band, a limit set) and inf switching a check off."""
    c = DesignLimits(coupling_height_m=[-math.inf, math.inf], trailer_pitch_deg=math.inf, sigma_factor=2,
                    dlc_limit=0.25, axle_limits="eu-96-53")
    assert c.coupling_height_m == (-math.inf, math.inf)
    assert c.trailer_pitch_deg == math.inf and c.sigma_factor == 2.0 and type(c.sigma_factor) is float
    assert c.dlc_limit == 0.25 and c.axle_limits.name == "eu-96-53"
    d = DesignLimits(coupling_height_m=(1, 2))
    assert d.coupling_height_m == (1.0, 2.0) and type(d.coupling_height_m[0]) is float
    assert d.dlc_limit is None and d.tyre_contact is True and d.axle_limits.name == "us-federal"
    assert (d.coupling_height_change_m, d.rear_deck_height_change_m, d.cab_pitch_deg, d.tyre_sigma_factor) == \
        (0.05, 0.10, 1.0, 3.0)
    e = DesignLimits()
    assert e.coupling_height_m == (1.15, 1.30)


def test_objective_errors():
    """Guards the objective's checks: at least one location, weights >= 0, Wk or Wd."""
    err = _error(Objective, {})
    assert err.field == "objective.locations" and err.value == {} and "at least one" in err.allowed
    for w in (-1.0, math.inf, "1"):
        err = _error(Objective, {"seat": 1.0, "cab": w})
        assert err.field == "objective.locations.cab" and err.value == w and "weight >= 0" in err.allowed
    err = _error(Objective, {"seat": 1.0}, "Wb")
    assert err.field == "objective.weighting" and err.value == "Wb" and "Wd" in err.allowed
    assert Objective({"seat": 0}, "Wd").weighting == "Wd"
    assert Objective().locations == {"seat": 1.0} and Objective().weighting == "Wk"


def test_problem_construction_errors():
    """Guards the problem's checks: no load case, no variable, an unknown or repeated
    variable, bounds the vehicle refuses, no scenario, an unknown load case, a repeated
    scenario, all-zero weights."""
    from truckride.problem.design import DesignProblem
    seat = [Variable("seat.stiffness", 4e3, 16e3)]
    one = [Scenario("smooth-highway", 60.0)]
    err = _error(DesignProblem, seat, one, load_cases={})
    assert err.field == "load_cases" and err.value == {} and "at least one vehicle" in err.allowed
    err = _error(DesignProblem, [], one)
    assert err.field == "variables" and err.value == [] and "at least one design variable" in err.allowed
    err = _error(DesignProblem, [Variable("seat.stifness", 1.0, 2.0)], one)
    assert err.field == "variable" and err.value == "seat.stifness" and "seat.stiffness" in err.allowed
    err = _error(DesignProblem, seat * 2, one)
    assert err.field == "variable" and err.value == "seat.stiffness" and "twice" in err.allowed
    err = _error(DesignProblem, [Variable("seat.damping", -5.0, 10.0, "linear")], one)
    assert err.field == "seat.damping bounds" and err.value == (-5.0, 10.0)
    assert err.allowed.startswith("the vehicle does not allow -5.0: ")
    err = _error(DesignProblem, seat, [])
    assert err.field == "scenarios" and err.value == [] and "at least one scenario" in err.allowed
    err = _error(DesignProblem, seat, [Scenario("smooth-highway", 60.0, "empty")])
    assert err.field == "scenario.load_case" and err.value == "empty" and "unladen" in err.allowed
    err = _error(DesignProblem, seat, one * 2)
    assert err.field == "scenario" and err.value == "laden:smooth-highway@60" and "twice" in err.allowed
    err = _error(DesignProblem, seat, [Scenario("smooth-highway", 60.0, weight=0.0),
                                       Scenario("smooth-highway", 90.0, weight=0.0)])
    assert err.field == "scenario.weight" and err.value == [0.0, 0.0] and "not all be zero" in err.allowed
    p = DesignProblem(seat, [Scenario("smooth-highway", 60.0, weight=0.0), Scenario("smooth-highway", 90.0)])
    assert p.names == ["seat.stiffness"] and p.first_load_case == "laden"


def test_problem_designs_bounds_and_vehicles():
    """Guards the design readers: a dict fills the rest from the baseline, a wrong length or
    name is refused, bounds hold to a relative 1e-9, the design goes into the load case asked."""
    from truckride.problem.design import DesignProblem
    v = Vehicle.reference()
    p = DesignProblem([Variable("seat.stiffness", 4e3, 16e3), Variable("seat.damping", 400.0, 3200.0)],
                      [Scenario("smooth-highway", 60.0), Scenario("smooth-highway", 60.0, "unladen")])
    np.testing.assert_array_equal(p.lower, [4e3, 400.0])
    np.testing.assert_array_equal(p.upper, [16e3, 3200.0])
    np.testing.assert_array_equal(p.baseline(), [v.seat.stiffness, v.seat.damping])
    np.testing.assert_array_equal(p.as_array({"seat.damping": 1000.0}), [v.seat.stiffness, 1000.0])
    err = _error(p.as_array, {"seat.dampng": 1.0})
    assert err.field == "design variable" and err.value == "seat.dampng" and "seat.damping" in err.allowed
    err = _error(p.as_array, [1.0, 2.0, 3.0])
    assert err.field == "design" and err.value == "3 values" and "one value per variable (2)" in err.allowed
    p.check_bounds(np.array([4e3 * (1 - 5e-10), 3200.0 * (1 + 5e-10)]))
    for X, j, value in (([4e3 * (1 - 1e-8), 1000.0], 0, 4e3 * (1 - 1e-8)),
                        ([8e3, 3200.0 * (1 + 1e-8)], 1, 3200.0 * (1 + 1e-8)),
                        ([8e3, math.nan], 1, "nan")):
        err = _error(p.check_bounds, np.array(X))
        assert err.field == p.names[j]
        assert math.isnan(err.value) if value == "nan" else err.value == value
    assert _error(p.check_bounds, np.array([8e3, 5000.0])).allowed == "must lie within [400, 3200]"
    un = p.vehicle([5e3, 900.0], "unladen")
    assert un.seat.stiffness == 5e3 and un.seat.damping == 900.0
    assert un.total_mass == Vehicle.unladen().total_mass < v.total_mass
    assert p.vehicle({"seat.stiffness": 6e3}).seat.stiffness == 6e3
    err = _error(p.vehicle, [5e3, 900.0], "half")
    assert err.field == "load_case" and err.value == "half"


# --------------------------------------------------------------------------- the metric block
# Each test evaluates its own designs (not a shared fixture), so that mutation testing ties it
# to the metric functions it reaches. References come from separate evaluations: one problem
# per scenario, rebuilt vehicles through ``ride``, or the table's own per-scenario columns where
# the combination rule is what is guarded.
from truckride.problem.design import DesignProblem  # noqa: E402
from truckride.physics.response import ride  # noqa: E402

_TWO = ("seat.stiffness", "fifth_wheel.damping")


def _two_variable_problem(scenarios=None, load_cases=None):
    # The linear model: the references are ``ride`` on rebuilt vehicles (the equivalent damping
    # of damper laws and friction against them: tests/test_equivalent.py).
    return DesignProblem(default_variables(names=_TWO), scenarios, load_cases=load_cases, rate_laws="linear")


def test_scenario_weighted_aw_equals_single_scenario_problems():
    """Guards the weighting of the scenario-weighted a_w, aw = sqrt(sum w_s aw_s^2 / sum w_s)
    (ISO 2631-1 clause 6.5 energy-equivalent combination by exposure share): each scenario's
    a_w comes from a problem of that scenario alone; weights 1, 1, 0.5, 0.5 (sum 3) make a
    product in place of the quotient, or a plain mean, wrong by far more than 1e-12."""
    p = _two_variable_problem()
    x = p.baseline() * np.array([0.7, 1.6])
    row = p.evaluate(x)
    num = 0.0
    for s in p.scenarios:
        single = DesignProblem(default_variables(names=_TWO), [s], load_cases={s.load_case: p.load_cases[s.load_case]},
                               rate_laws="linear")
        aw_s = single.evaluate(x)["aw.seat"]
        assert row[f"aw.seat@{s.label}"] == pytest.approx(aw_s, rel=1e-12)
        num += s.weight * aw_s**2
    assert sum(s.weight for s in p.scenarios) != 1.0
    assert row["aw.seat"] == pytest.approx(math.sqrt(num / sum(s.weight for s in p.scenarios)), rel=1e-12)
    assert row["objective"] == pytest.approx(row["aw.seat"], rel=1e-12)


def test_dynamic_load_coefficients_equal_rebuilt_vehicles():
    """Guards dlc_max@scenario = max over axles of RMS dynamic tyre force / static tyre load
    (Cebon 1999, ch. 8) and dlc_max = its worst scenario: against ``ride`` on the vehicle
    rebuilt at the design, whose DLC divides by its own static loads."""
    p = _two_variable_problem()
    x = p.baseline() * np.array([1.3, 0.6])
    row = p.evaluate(x)
    worst = 0.0
    for s in p.scenarios:
        res = ride(p.vehicle(x, s.load_case), s.road, s.speed_kmh, frequencies=p.frequencies)
        want = max(res.dynamic_load_coefficient(a.name) for a in p.load_cases[s.load_case].axles)
        assert row[f"dlc_max@{s.label}"] == pytest.approx(want, rel=1e-9)
        worst = max(worst, want)
    assert row["dlc_max"] == pytest.approx(worst, rel=1e-9)


def test_component_aw_and_heights_combine_their_columns():
    """Guards the aggregate columns: aw.components is the largest component a_w, and
    coupling_height_change the largest |coupling height - first load case's|; pitch columns
    are named by body (trailer, cab) per load case and differ between the load cases."""
    p = _two_variable_problem()
    X = np.vstack([p.baseline(), p.baseline() * np.array([0.5, 2.0])])
    t = p.evaluate_batch(X)
    comps = [c.name for c in p.base_vehicle.components]
    assert len(comps) == 2
    np.testing.assert_array_equal(t["aw.components"], t[[f"aw.{c}" for c in comps]].max(axis=1))
    first = p.first_load_case
    change = np.max([np.abs(t[f"height.coupling.{lc}"] - t[f"height.coupling.{first}"]) for lc in p.load_cases], axis=0)
    assert np.all(change > 0)
    np.testing.assert_array_equal(t["coupling_height_change"], change)
    for lc in p.load_cases:
        for body in ("trailer", "cab"):
            assert np.isfinite(t[f"pitch.{body}.{lc}"]).all()
    assert not np.allclose(t["pitch.trailer.laden"], t["pitch.trailer.unladen"])


def test_component_aw_is_zero_without_components():
    """Guards the no-component case: aw.components is 0 for a vehicle without components."""
    import dataclasses
    bare = dataclasses.replace(Vehicle.reference(), components=())
    p = DesignProblem(default_variables(bare, names=_TWO), [Scenario("smooth-highway", 60.0)],
                      load_cases={"laden": bare})
    t = p.evaluate_batch(np.vstack([p.baseline(), p.baseline() * 1.2]))
    np.testing.assert_array_equal(t["aw.components"], np.zeros(2))


def test_upper_bounds_reach_the_margins():
    """Guards the upper bounds' path into the block: a bound on the components' a_w adds the
    margin (bound - value) / bound, with value from the same table."""
    p = _two_variable_problem()
    x = p.baseline()
    plain = p.evaluate(x)
    bounded = p.evaluate(x, upper_bounds={"aw.components": 0.7})
    assert "margin.bound.aw.components" not in plain
    assert bounded["margin.bound.aw.components"] == pytest.approx((0.7 - plain["aw.components"]) / 0.7, rel=1e-12)


def test_load_case_without_scenarios_before_one_with():
    """Guards the loop over load cases: a first load case without scenarios (its statics
    still checked) must not stop the next one's dynamics. The unladen scenario's a_w equals a
    problem of the unladen load case alone."""
    lc = {"laden": Vehicle.reference(), "unladen": Vehicle.unladen()}
    s = Scenario("smooth-highway", 60.0, load_case="unladen")
    p = DesignProblem(default_variables(lc["laden"], names=_TWO), [s], load_cases=lc)
    alone = DesignProblem(default_variables(lc["laden"], names=_TWO), [s], load_cases={"unladen": lc["unladen"]})
    x = p.baseline()
    assert p.evaluate(x)["aw.seat"] == pytest.approx(alone.evaluate(x)["aw.seat"], rel=1e-12)


def test_damping_only_variable_keeps_the_base_stiffness():
    """Guards the design changes: a variable set with an element's damping but not its
    stiffness keeps the stiffness at the base value (the result equals ``ride`` on the vehicle
    rebuilt with that damping)."""
    s = Scenario("smooth-highway", 60.0)
    p = DesignProblem(default_variables(names=("seat.damping",)), [s],
                      load_cases={"laden": Vehicle.reference()}, rate_laws="linear")
    c = 1.7 * p.baseline()[0]
    res = ride(p.vehicle([c]), s.road, s.speed_kmh, frequencies=p.frequencies)
    assert p.evaluate([c])["aw.seat"] == pytest.approx(res.weighted_rms("seat"), rel=1e-9)


def test_dlc_limit_is_checked_for_type_and_range():
    """Guards the DLC limit check: text, booleans, infinities and values outside (0, 1) are
    refused with the field named (not a TypeError from math.isfinite)."""
    from truckride.problem.design import _check_dlc
    for bad in ("0.3", True, math.inf, 0.0, 1.0, -0.1):
        err = _error(_check_dlc, "constraints.dlc_max", bad)
        assert err.field == "constraints.dlc_max" and "(0, 1)" in err.allowed
    _check_dlc("constraints.dlc_max", 0.3)


def test_element_map_reaches_elements_after_the_tyres():
    """Guards the element map over the whole element list: the tyres sit between the
    suspensions and the component mounts, so skipping past a tyre must not end the scan.
    Every default variable maps to its element's k or c; a tyre's never does."""
    p = DesignProblem()
    model = p.base_model(p.first_load_case)
    kinds = [e.kind for e in model.elements]
    assert kinds.index("tire") < kinds.index("component_mount")
    mapping = dict(zip(p.names, p.element_map(model)))
    assert mapping["component-2.damping"] == ("component-2.mount", "c")
    assert mapping["seat.stiffness"] == ("seat", "k")
    assert all(m is not None for m in mapping.values())
    tyre = DesignProblem([Variable("steer.tire_stiffness", 5e5, 2e6)], [Scenario("smooth-highway", 60.0)])
    assert tyre.element_map(model) == [None]


def test_weighting_of_the_objective_reaches_the_evaluator():
    """Guards the objective's weighting: with Wd (ISO 2631-1 Table 3, horizontal, here a
    check of the path only) the seat a_w equals ``ride``'s weighted RMS with Wd, not Wk."""
    from truckride.problem.design import Objective
    s = Scenario("smooth-highway", 60.0)
    lc = {"laden": Vehicle.reference()}
    p = DesignProblem(default_variables(names=_TWO), [s], objective=Objective(weighting="Wd"), load_cases=lc,
                      rate_laws="linear")
    x = p.baseline() * np.array([1.4, 0.8])
    res = ride(p.vehicle(x), s.road, s.speed_kmh, frequencies=p.frequencies)
    assert p.evaluate(x)["aw.seat"] == pytest.approx(res.weighted_rms("seat", "Wd"), rel=1e-9)
    assert abs(res.weighted_rms("seat", "Wd") / res.weighted_rms("seat", "Wk") - 1) > 0.01


def test_position_variable_path_equals_the_element_rate_path():
    """Guards the path for variables that are not element rates (a component's position): the
    vehicles are rebuilt per design and load case and their statics solved one by one. At the
    position's baseline value the designs are those of an element-rate problem, whose statics
    are a low-rank update of the base (the other path): every height, pitch, margin and a_w
    must agree, in both load cases (1e-9: two solves of the same systems)."""
    lc = {"laden": Vehicle.reference(), "unladen": Vehicle.unladen()}
    scen = [Scenario("smooth-highway", 60.0), Scenario("smooth-highway", 60.0, load_case="unladen")]
    rates = DesignProblem(default_variables(lc["laden"], names=_TWO), scen, load_cases=lc)
    x0 = lc["laden"].get("component-1.x")
    both = DesignProblem(default_variables(lc["laden"], names=_TWO) + [Variable("component-1.x", x0 - 1.0, x0 + 1.0)],
                         scen, load_cases=lc)
    assert rates.element_rates_only and not both.element_rates_only
    X = np.vstack([rates.baseline(), rates.baseline() * np.array([0.6, 1.8])])
    a = rates.evaluate_batch(X)
    b = both.evaluate_batch(np.column_stack([X, np.full(len(X), x0)]))
    cols = [c for c in a.columns if c.startswith(("height.", "pitch.", "margin.", "aw."))]
    assert any(c.endswith(".unladen") for c in cols) and any("axle_load" in c for c in cols)
    for c in cols:
        np.testing.assert_allclose(b[c], a[c], rtol=1e-9, atol=1e-12, err_msg=c)


def test_position_path_single_design_own_grid_and_weighting():
    """Guards the rebuild path's options: one design (a batch of one), the problem's own
    frequency grid (not the default) and its weighting (Wd) must reach every rebuilt
    evaluator. Against the element-rate path on the same problem settings (1e-9)."""
    from truckride.physics.response import FrequencyGrid
    from truckride.problem.design import Objective
    grid = FrequencyGrid(panels=12, order=6)
    lc = {"laden": Vehicle.reference()}
    s = [Scenario("iso8608-C", 70.0)]
    kw = dict(objective=Objective(weighting="Wd"), load_cases=lc, frequencies=grid)
    rates = DesignProblem(default_variables(lc["laden"], names=_TWO), s, **kw)
    x0 = lc["laden"].get("component-2.x")
    both = DesignProblem(default_variables(lc["laden"], names=_TWO) + [Variable("component-2.x", x0 - 1.0, x0 + 1.0)],
                         s, **kw)
    x = rates.baseline() * np.array([1.5, 0.7])
    a, b = rates.evaluate(x), both.evaluate(np.append(x, x0))
    for key in ("aw.seat", "aw.component-1", "dlc_max", "height.coupling.laden", "pitch.cab.laden"):
        assert b[key] == pytest.approx(a[key], rel=1e-9, abs=1e-12), key
    default_grid = DesignProblem(default_variables(lc["laden"], names=_TWO), s, objective=Objective(weighting="Wd"),
                                 load_cases=lc)
    assert abs(default_grid.evaluate(x)["aw.seat"] / a["aw.seat"] - 1) > 1e-6


def test_scenario_accepts_slow_speeds_and_small_sigma_factors():
    """Guards the scenario limits at their real edges: any speed > 0 km/h (0.5 km/h, a
    manoeuvring yard) and any tyre sigma factor > 0 (0.5) are valid."""
    assert Scenario("smooth-highway", 0.5).speed_kmh == 0.5
    assert Scenario("smooth-highway", 60.0, tyre_sigma_factor=0.5).tyre_sigma_factor == 0.5


def test_check_bounds_tolerance_edges():
    """Guards the bounds check: a value one part in 1e10 outside a bound is inside the
    tolerance (1e-9 of the larger bound), one part in 1e8 is not."""
    p = _two_variable_problem()
    lo, hi = p.lower, p.upper
    p.check_bounds(np.vstack([lo, hi]))
    p.check_bounds(np.vstack([lo - 1e-10 * hi, hi + 1e-10 * hi]))
    for X in (np.vstack([lo - 1e-8 * hi]), np.vstack([hi + 1e-8 * hi])):
        with pytest.raises(ParameterError, match="must lie within"):
            p.check_bounds(X)


def test_rebuild_path_batch_equals_designs_one_by_one():
    """Guards the batched rebuild path: when a variable moves a height point (the cab's front
    mount position moves the points the cab pitch is taken between), each design's pitch uses
    its own points. A batch of two designs must give each design's heights and pitches as
    evaluated alone (where the single-design branch is taken)."""
    lc = {"laden": Vehicle.reference()}
    x0 = lc["laden"].get("cab.front_mount.x")
    p = DesignProblem([Variable("cab.front_mount.x", x0 - 0.09, x0 + 0.3, "linear")], [Scenario("smooth-highway", 60.0)],
                      load_cases=lc)
    X = np.array([[x0 - 0.08], [x0 + 0.25]])
    batch = p.evaluate_batch(X)
    cols = [c for c in batch.columns if c.startswith(("height.", "pitch."))]
    assert not np.allclose(batch["pitch.cab.laden"][0], batch["pitch.cab.laden"][1])
    for i in range(2):
        alone = p.evaluate_batch(X[i:i + 1])
        for c in cols:
            assert batch[c][i] == pytest.approx(alone[c][0], rel=1e-12, abs=1e-15), (i, c)
