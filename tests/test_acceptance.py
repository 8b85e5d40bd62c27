"""Time-domain acceptance of a study's chosen design (truckride.study.acceptance)."""
import pandas as pd
import pytest

from truckride.errors import ParameterError
from truckride.problem.design import DesignLimits, DesignProblem, Scenario, default_variables
from truckride.search.candidate import Candidate
from truckride.study import acceptance


def _contacts(rows):
    return pd.DataFrame(rows, columns=["design", "scenario", "element", "impacts", "bump", "rebound"])


def test_struck_more_keeps_each_elements_worst_scenario():
    c = _contacts([("baseline", "A", "seat", 1, 1, 0), ("chosen", "A", "seat", 3, 2, 1),
                   ("baseline", "B", "seat", 0, 0, 0), ("chosen", "B", "seat", 4, 4, 0),
                   ("baseline", "A", "cab.front_mount", 2, 2, 0), ("chosen", "A", "cab.front_mount", 2, 1, 1),
                   ("baseline", "A", "steer.suspension", 3, 3, 0), ("chosen", "A", "steer.suspension", 1, 1, 0)])
    # seat: +2 on A, +4 on B (the worst); the cab mount as often as the baseline; the axle less.
    assert acceptance.struck_more(c) == {"seat": ("B", 4, 0)}


def test_tightened_raises_only_the_struck_elements_from_their_own_k():
    c = DesignLimits(sigma_factor=3.0, travel_sigma_factors={"seat": 3.5})
    t = acceptance.tightened(c, ["seat", "cab.front_mount"], 0.5)
    assert t.travel_sigma_factors == {"seat": 4.0, "cab.front_mount": 3.5}
    assert t.sigma_factor == 3.0 and c.travel_sigma_factors == {"seat": 3.5}


def test_options_name_the_bad_field():
    assert acceptance.options(None) == acceptance.DEFAULTS
    with pytest.raises(ParameterError, match="acceptance key"):
        acceptance.options({"round": 2})
    with pytest.raises(ParameterError, match="acceptance.sigma_step"):
        acceptance.options({"sigma_step": 0})
    with pytest.raises(ParameterError, match="acceptance.rounds"):
        acceptance.options({"rounds": -1})


def test_rounds_raise_k_until_the_chosen_design_holds(tmp_path, monkeypatch):
    # The loop itself, with the simulation replaced: the chosen design strikes the seat's stops
    # twice as long as its k is below 4, then as often as the baseline. Two rounds of +0.5 from
    # k = 3, each solving again (the solve records the problem it got).
    p = DesignProblem(default_variables(names=("seat.stiffness",)), [Scenario("smooth-highway", 60.0)],
                      rate_laws="linear")
    x = dict(zip(p.names, p.baseline()))
    base = Candidate(x, p.evaluate(p.baseline()), "baseline")
    solved = []

    def fake_contacts(problem, designs, length_m, seed):
        k = problem.constraints.travel_sigma_factors.get("seat", problem.constraints.sigma_factor)
        chosen = 2 if k < 4.0 else 0
        return _contacts([("baseline", "s", "seat", 0, 0, 0), ("chosen", "s", "seat", chosen, chosen, 0)])

    def solve(problem, start):
        solved.append(problem.constraints.travel_sigma_factors["seat"])
        return Candidate(start.x, problem.evaluate(p.as_array(start.x)), "nlp")

    monkeypatch.setattr(acceptance, "end_stop_contacts", fake_contacts)
    final, chosen, info = acceptance.run_stage(p, base, base, solve, None, {"length_m": 100.0, "seed": 0},
                                               tmp_path, say=lambda text: None)
    assert solved == [3.5, 4.0]
    assert info["accepted"] and info["rounds"] == 2
    assert final.constraints.travel_sigma_factors == {"seat": 4.0}
    # The final problem's seat travel margins use k = 4: the catalogue was rebuilt.
    assert any(m.name == "travel.seat.bump" and "4 sigma" in m.meaning for m in final.catalogue())
    rounds = pd.read_csv(tmp_path / "rounds.csv")
    assert list(rounds["round"]) == [0, 1, 2] and rounds["struck_more"].iloc[-1] == "none"


def test_end_stop_contacts_count_the_simulated_impacts():
    # A soft seat on a short class D record, against the same simulation by hand; it does
    # strike (asserted, so the comparison bites).
    from truckride.physics.nonlinear import simulate_nonlinear
    from truckride.physics.profiles import synthesised_input
    p = DesignProblem(default_variables(names=("seat.stiffness",)), [Scenario("iso8608-D", 60.0)],
                      rate_laws="linear")
    soft = {"seat.stiffness": p.lower[0]}
    c = acceptance.end_stop_contacts(p, {"chosen": soft}, 200.0, 0)
    r = simulate_nonlinear(p.vehicle(soft), synthesised_input(p.scenarios[0].road, 200.0, 60.0, seed=0), 60.0)
    want = r.impacts()["impacts"]
    got = c.set_index("element")["impacts"]
    assert (got.reindex(want.index) == want).all()
    assert want.sum() > 0
