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
    with pytest.raises(ParameterError, match="acceptance.events"):
        acceptance.options({"events": "yes"})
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
        hits = {"baseline": 0, "chosen": 2 if k < 4.0 else 0}
        return _contacts([(n, "s", "seat", hits[n], hits[n], 0) for n in designs])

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


# ------------------------------------------------------------------ event VDV
def _vdv(rows):
    return pd.DataFrame(rows, columns=["design", "event", "load_case", "case", "vdv"])


def test_vdv_worse_counts_only_cases_beyond_the_tolerance():
    v = _vdv([("baseline", "hump", "laden", "laden:hump@30", 10.0), ("chosen", "hump", "laden", "laden:hump@30", 10.4),
              ("baseline", "hump", "unladen", "unladen:hump@30", 10.0),
              ("chosen", "hump", "unladen", "unladen:hump@30", 10.6),
              ("baseline", "pothole", "laden", "laden:pothole@60", 2.0),
              ("chosen", "pothole", "laden", "laden:pothole@60", 1.0)])
    # 4 % worse is within a 5 % tolerance, 6 % is not; better is never flagged.
    assert acceptance.vdv_worse(v, 0.05) == {"unladen:hump@30": ("hump", "unladen", 10.6, 10.0)}
    assert set(acceptance.vdv_worse(v, 0.0)) == {"laden:hump@30", "unladen:hump@30"}


def _seat_problem():
    return DesignProblem(default_variables(names=("seat.stiffness", "seat.damping")),
                         [Scenario("smooth-highway", 60.0)], rate_laws="linear")


def test_vdv_limit_is_the_forward_difference_of_the_simulated_vdv():
    # Against the simulations by hand: the value is the chosen design's VDV over the hump, each
    # slope a difference quotient over VDV_STEP of its variable, backward for the damping at its
    # upper bound. A soft seat runs onto its stops over the hump, and damping is what controls
    # that: its slope must be negative (more damping, less VDV), else the limit points the
    # NLP the wrong way.
    from truckride.study import verification
    p = _seat_problem()
    opts = verification.options({"events": [verification.DEFAULT_EVENTS[0]]})
    soft = {"seat.stiffness": 2000.0, "seat.damping": 637.0}
    stiff_top = {"seat.stiffness": 2000.0, "seat.damping": p.upper[1]}
    base = dict(zip(p.names, p.baseline()))
    for x, backward in ((soft, False), (stiff_top, True)):
        v = acceptance.event_vdv(p, {"baseline": base, "chosen": x}, opts)
        worse = acceptance.vdv_worse(v, -1.0)             # every case, to fit a limit at any design
        (lim,) = acceptance.vdv_limits(p, x, worse, opts, 0)
        # The simulations run in batches of designs, which round differently (measured 3e-12);
        # a difference quotient over a 5 % step magnifies that to about 1e-10.
        chosen_vdv = float(v.set_index("design").loc["chosen", "vdv"])
        assert lim["value"] == pytest.approx(chosen_vdv, rel=1e-9)
        assert lim["limit"] == pytest.approx(float(v.set_index("design").loc["baseline", "vdv"]), rel=1e-9)
        h = acceptance.VDV_STEP * x["seat.damping"] * (-1 if backward else 1)
        moved = acceptance.event_vdv(p, {"chosen": {**x, "seat.damping": x["seat.damping"] + h}}, opts)
        assert lim["slope"]["seat.damping"] == pytest.approx((moved["vdv"].iloc[0] - chosen_vdv) / h, rel=1e-6)
    v = acceptance.event_vdv(p, {"baseline": base, "chosen": soft}, opts)
    (lim,) = acceptance.vdv_limits(p, soft, acceptance.vdv_worse(v, 0.05), opts, 0)
    assert lim["slope"]["seat.damping"] < 0
    assert lim["name"] == "vdv.seat.laden.speed-hump.30kmh"


def test_rounds_add_vdv_limits_until_the_event_holds(tmp_path, monkeypatch):
    # The loop with the simulations replaced: the chosen design's hump VDV is above the
    # baseline's until the problem carries two limits; each round adds the fitted ones and
    # solves again; the contacts criterion holds throughout.
    p = _seat_problem()
    x = dict(zip(p.names, p.baseline()))
    base = Candidate(x, p.evaluate(p.baseline()), "baseline")
    solved = []
    limit = {"name": "vdv.seat.laden.hump", "value": 12.0, "limit": 10.0, "at": x,
             "slope": {"seat.damping": -1e-3}, "unit": "m/s^1.75", "meaning": "seat VDV over the hump"}

    def fake_vdv(problem, designs, verification):
        n = len(problem.constraints.linearised_limits)
        vdv = {"baseline": 10.0, "chosen": 12.0 if n < 2 else 10.2}
        return _vdv([(d, "hump", "laden", "laden:hump@30", vdv[d]) for d in designs])

    def solve(problem, start):
        solved.append(len(problem.constraints.linearised_limits))
        return Candidate(start.x, problem.evaluate(p.as_array(start.x)), "nlp")

    monkeypatch.setattr(acceptance, "end_stop_contacts",
                        lambda problem, designs, length_m, seed: _contacts([(n, "s", "seat", 0, 0, 0) for n in designs]))
    monkeypatch.setattr(acceptance, "event_vdv", fake_vdv)
    monkeypatch.setattr(acceptance, "vdv_limits", lambda problem, chosen, worse, verification, rnd, base: [limit])
    final, _, info = acceptance.run_stage(p, base, base, solve, None, {"length_m": 100.0, "seed": 0, "events": ["hump"]},
                                          tmp_path, say=lambda text: None)
    assert solved == [1, 2]
    assert info["accepted"] and info["rounds"] == 2 and len(info["linearised_limits"]) == 2
    assert [m.part for m in final.catalogue() if m.kind == "design"] == ["linearised.vdv.seat.laden.hump#0",
                                                                          "linearised.vdv.seat.laden.hump#1"]
    rounds = pd.read_csv(tmp_path / "rounds.csv")
    assert list(rounds["vdv_limits"]) == [0, 1, 2]
    assert rounds["vdv_worse"].iloc[0] == "laden:hump@30: 12 against 10" and rounds["vdv_worse"].iloc[-1] == "none"
    # Switched off, the same loop never looks at the events.
    _, _, off = acceptance.run_stage(p, base, base, solve, {"events": False},
                                     {"length_m": 100.0, "seed": 0, "events": ["hump"]}, tmp_path,
                                     say=lambda text: None)
    assert off["accepted"] and off["rounds"] == 0


def test_admit_baseline_puts_an_excluding_model_through_the_baseline():
    # value 12 at (k, c) = (2000, 600); the baseline (8000, 800) has the limit's VDV 10. The
    # fitted slopes predict 12 - 0.001 * 200 - 1e-5 * 6000 = 11.74 there: it would be excluded.
    at, base = {"k": 2000.0, "c": 600.0}, {"k": 8000.0, "c": 800.0}
    slope = {"k": -1e-5, "c": -1e-3}
    new = acceptance.admit_baseline(slope, at, 12.0, base, 10.0)
    assert 12.0 + sum(new[n] * (base[n] - at[n]) for n in at) == pytest.approx(10.0, rel=1e-12)
    # The change is along the relative step to the baseline (d = (3, 1/3)), the smallest that
    # does it: the corrected relative gradient minus the fitted one is parallel to d.
    d = [(base[n] - at[n]) / at[n] for n in at]
    change = [(new[n] - slope[n]) * at[n] for n in at]
    assert change[0] * d[1] == pytest.approx(change[1] * d[0], rel=1e-12)
    # A model that already admits the baseline is kept.
    assert acceptance.admit_baseline({"k": -1e-3, "c": -1e-2}, at, 12.0, base, 10.0) == {"k": -1e-3, "c": -1e-2}
