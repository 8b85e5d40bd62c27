"""The constraint catalogue (truckride.problem.margins): every margin declared once, every limit evaluated.

Independent paths: travel and tyre-contact margins are recomputed here from ``ride()`` (the
response module's own RMS) and ``RideModel.statics()``, not from the catalogue's formulas. NumPy
against CasADi covers every catalogue entry by enumeration, so an entry added later is checked
without a new test. Tolerances: 1e-9 relative where both sides are the same linear algebra in a
different order; 1e-8 for NumPy against CasADi (as tests/test_nlp.py).
"""
import math
from dataclasses import fields

import numpy as np
import pytest

from truckride.errors import ParameterError
from truckride.problem.design import DesignLimits, DesignProblem, Scenario, default_variables
from truckride.problem.margins import UPPER_BOUNDS, build_catalogue
from truckride.physics.model import RideModel
from truckride.physics.response import ride


@pytest.fixture(scope="module")
def problem():
    # The linear model's paths (the paper's model); the equivalent damping of the vehicles'
    # damper laws and friction is tested in tests/test_equivalent.py.
    return DesignProblem(rate_laws="linear")


@pytest.fixture(scope="module")
def row(problem):
    return problem.evaluate(problem.baseline())


def test_every_catalogue_entry_is_a_margin_column_and_back(problem, row):
    names = {m.name for m in problem.catalogue()}
    cols = {c[len("margin."):] for c in row if c.startswith("margin.")}
    assert names == cols
    labels = {m.label for m in problem.catalogue() if m.scenario is not None}
    assert labels == {c[len("scenario_margin."):] for c in row if c.startswith("scenario_margin.")}


def test_every_defined_limit_is_evaluated(problem, row):
    """Each finite limit of DesignLimits, each element's travel in each direction and each axle-load
    check has at least one catalogue entry, and that entry's margin is in the evaluation."""
    settings = {m.setting for m in problem.catalogue()}
    c = problem.constraints
    for f in fields(DesignLimits):
        value = getattr(c, f.name)
        if f.name in ("axle_limits", "tyre_contact", "dlc_limit", "linearised_limits"):
            continue                       # a limit set, a switch, an alternative, a list (tested below)
        if f.name == "coupling_height_m":
            assert {"constraints.coupling_height_m (lower)", "constraints.coupling_height_m (upper)"} <= settings
        elif f.name in ("sigma_factor", "travel_sigma_factors"):      # k of the travel entries
            assert any(m.name.startswith("travel.") for m in problem.catalogue())
        elif math.isfinite(value):
            assert f"constraints.{f.name}" in settings, f.name
    for lc in problem.load_cases:
        for e in problem.base_model(lc).elements:
            if math.isfinite(e.bump_travel):
                for direction in ("bump", "rebound"):
                    assert f"margin.travel.{e.name}.{direction}" in row, (e.name, direction)
    assert any(s.startswith("axle_limits") for s in settings)


def test_an_infinite_limit_switches_its_check_off(problem):
    off = DesignProblem(problem.variables, problem.scenarios,
                        constraints=DesignLimits(trailer_pitch_deg=math.inf, coupling_height_m=(-math.inf, 1.3)))
    names = {m.name for m in off.catalogue()}
    assert not any(n.startswith("ride_height.trailer_pitch") for n in names)
    assert not any(n.startswith("ride_height.coupling.low") for n in names)
    assert any(n.startswith("ride_height.coupling.high") for n in names)


@pytest.mark.parametrize("k", [2.0, 3.0])
def test_travel_margin_from_an_independent_path(problem, k):
    """travel = (travel - offset - k sigma) / travel with sigma from ride() and the offset from
    RideModel.statics(): checks the sigma factor is really used (k = 2 and 3)."""
    p = DesignProblem(problem.variables, problem.scenarios, constraints=DesignLimits(sigma_factor=k),
                      rate_laws="linear")
    x = problem.baseline() * np.linspace(0.6, 1.6, len(problem.names))
    r = p.evaluate(x)
    sc = p.scenarios[3]                                       # unladen: offsets are not zero
    v = p.vehicle(x, sc.load_case)
    res = ride(v, sc.road, sc.speed_kmh, p.frequencies)
    st = RideModel(v).statics(reference=p.base_model(p.first_load_case))
    for name, e in (("fifth_wheel", v.fifth_wheel), ("component-1.mount", v.components[0])):
        off, sig = st.elements.loc[name, "offset_m"], res.stroke_rms(name)
        assert r[f"scenario_margin.travel.{name}.bump@{sc.label}"] == pytest.approx(
            (e.bump_travel - off - k * sig) / e.bump_travel, rel=1e-9)
        assert r[f"scenario_margin.travel.{name}.rebound@{sc.label}"] == pytest.approx(
            (e.rebound_travel + off - k * sig) / e.rebound_travel, rel=1e-9)


def test_tyre_contact_sigma_factor_and_dlc_limit_per_scenario(problem):
    """A scenario's own tyre criterion replaces the study's: DLC <= its limit, or its own k."""
    sc = [Scenario("smooth-highway", 60.0, weight=1.0, dlc_limit=0.2),
          Scenario("iso8608-C", 60.0, weight=1.0, tyre_sigma_factor=2.0)]
    p = DesignProblem(problem.variables, sc, load_cases={"laden": problem.base_vehicle}, rate_laws="linear")
    r = p.evaluate(p.baseline())
    for s, expect in ((sc[0], lambda dlc: (0.2 - dlc) / 0.2), (sc[1], lambda dlc: 1 - 2.0 * dlc)):
        res = ride(p.base_vehicle, s.road, s.speed_kmh, p.frequencies)
        F = RideModel(p.base_vehicle).statics().axle_loads.loc["drive-2", "load_N"]
        dlc = res.tyre_force_rms("drive-2") / F
        assert r[f"scenario_margin.tyre_contact.drive-2@{s.label}"] == pytest.approx(expect(dlc), rel=1e-9)


def test_numpy_and_casadi_agree_on_every_entry():
    """Every entry of the catalogue, upper bounds included, NumPy against CasADi (1e-8)."""
    from truckride.search.nlp import RideNLP
    names = ("seat.stiffness", "seat.damping", "cab.front_mount.stiffness", "fifth_wheel.stiffness",
             "fifth_wheel.damping", "component-2.stiffness")
    p = DesignProblem(default_variables(names=names), constraints=DesignLimits(linearised_limits=[_LIMIT]))
    bounds = {q: 1.0 for q in UPPER_BOUNDS}
    nlp = RideNLP(p, upper_bounds=bounds)
    assert [m.label for m in nlp.entries] == nlp.constraint_names
    rng = np.random.default_rng(4)
    for x in (p.baseline(), p.lower * (p.upper / p.lower) ** rng.uniform(size=len(names))):
        ref = p.evaluate(x, upper_bounds=bounds)
        g = nlp.casadi_values(x)["g"]
        for m in nlp.entries:
            if m.kind == "aggregate":   # one component's bound: from its own a_w column
                want = (m.limit - ref[f"aw.{m.part[len('bound.aw.'):]}"]) / m.scale
            else:
                want = ref[f"scenario_margin.{m.label}" if m.scenario is not None else f"margin.{m.name}"]
            assert g[m.label] == pytest.approx(want, rel=1e-8, abs=1e-8), m.label


#: A linearised limit on the seat: 12 - 0.004 (c - 600) - 1e-4 (k - 2000) <= 10, that is
#: 0.004 c + 1e-4 k >= 4.6 (a made-up VDV model, with the shape the acceptance fits).
_LIMIT = {"name": "vdv.seat.laden.hump", "value": 12.0, "limit": 10.0,
          "at": {"seat.damping": 600.0, "seat.stiffness": 2000.0},
          "slope": {"seat.damping": -4e-3, "seat.stiffness": -1e-4}, "unit": "m/s^1.75", "meaning": "seat VDV"}


def test_linearised_limit_margin_by_hand_and_held_by_the_nlp():
    from truckride.search.nlp import optimise
    names = ("seat.stiffness", "seat.damping")
    free = DesignProblem(default_variables(names=names), [Scenario("iso8608-C", 60.0)], rate_laws="linear")
    p = DesignProblem(free.variables, free.scenarios, rate_laws="linear",
                      constraints=DesignLimits(linearised_limits=[_LIMIT]))
    assert p.to_config()["constraints"]["linearised_limits"] == [_LIMIT]
    x = {"seat.stiffness": 3000.0, "seat.damping": 900.0}
    row = p.evaluate(p.as_array(x))
    vdv = 12.0 - 4e-3 * (900.0 - 600.0) - 1e-4 * (3000.0 - 2000.0)
    assert row["margin.linearised.vdv.seat.laden.hump"] == pytest.approx((10.0 - vdv) / 10.0, rel=1e-12)
    # The free optimum breaks the limit (asserted, so the next check bites); the NLP with the
    # limit ends on it, and pays for it in a_w.
    r0, r1 = optimise(free, n_starts=1), optimise(p, n_starts=1)
    x0 = r0.best.x
    assert 4e-3 * x0["seat.damping"] + 1e-4 * x0["seat.stiffness"] < 4.6 - 0.1
    x1 = r1.best.x
    assert 4e-3 * x1["seat.damping"] + 1e-4 * x1["seat.stiffness"] == pytest.approx(4.6, rel=1e-6)
    assert r1.best.metrics["binding"] == "linearised.vdv.seat.laden.hump" and r1.best.feasible
    assert r1.best.objective > r0.best.objective


@pytest.mark.parametrize("change, field", [
    ({"limit": 0.0}, r"linearised_limits\[0\]\.limit"),
    ({"value": float("nan")}, r"linearised_limits\[0\]\.value"),
    ({"name": "vdv seat"}, r"linearised_limits\[0\]\.name"),
    ({"at": {"seat.damping": 600.0}}, r"linearised_limits\[0\]\.at\.seat\.stiffness"),
    ({"slope": {"seat.damping": "steep"}}, r"linearised_limits\[0\]\.slope\.seat\.damping"),
    ({"units": "m"}, r"linearised_limits\[0\] key"),
])
def test_linearised_limit_errors_name_the_field(change, field):
    with pytest.raises(ParameterError, match=field):
        DesignLimits(linearised_limits=[{**_LIMIT, **change}])
    bad = {k: v for k, v in _LIMIT.items() if k != "meaning"}
    with pytest.raises(ParameterError, match=r"linearised_limits\[0\]\.meaning"):
        DesignLimits(linearised_limits=[bad])
    with pytest.raises(ParameterError, match=r"linearised_limits\[0\]\.slope variable = .seat.stiffness."):
        DesignProblem(default_variables(names=("seat.damping",)),
                      constraints=DesignLimits(linearised_limits=[_LIMIT])).catalogue()


def test_catalogue_order_is_fixed(problem):
    a = [m.label for m in build_catalogue(problem)]
    b = [m.label for m in build_catalogue(DesignProblem())]
    assert a == b and len(set(a)) == len(a)


def test_limits_carry_meaning_and_setting(problem):
    for m in problem.catalogue():
        assert m.meaning and m.setting and m.scale > 0 and m.sense in (1, -1), m.name


def test_travel_sigma_factor_of_one_element(problem):
    """``travel_sigma_factors`` sets k for one element: its travel margins move by
    (k - 3) sigma / travel, sigma its RMS stroke on the scenario, and no other margin moves."""
    x = problem.baseline()
    base = problem.evaluate(x)
    p = DesignProblem(problem.variables, problem.scenarios, rate_laws="linear",
                      constraints=DesignLimits(travel_sigma_factors={"seat": 4.0}))
    row = p.evaluate(x)
    ev, _, _ = problem._evaluator("laden")
    stroke = [o.label for o in ev.specs].index("stroke:seat")
    seat = problem.base_model("laden").table.elements[problem.base_model("laden").table.index("seat")]
    for sc in problem.scenarios:
        sigma = math.sqrt(problem._mean_squares(sc.load_case, x[None], [(0, sc)])[0][0, 0, stroke])
        key = f"scenario_margin.travel.seat.bump@{sc.label}"
        assert base[key] - row[key] == pytest.approx(sigma / seat.bump_travel, rel=1e-9)
    moved = [k for k in base if k.startswith("margin.") and not k.startswith("margin.travel.seat.")
             and base[k] != row[k]]
    assert moved == []
    with pytest.raises(ParameterError, match="travel_sigma_factors element"):
        DesignProblem(problem.variables, problem.scenarios,
                      constraints=DesignLimits(travel_sigma_factors={"saet": 4.0})).catalogue()
    with pytest.raises(ParameterError, match="travel_sigma_factors.seat"):
        DesignLimits(travel_sigma_factors={"seat": 0.0})
