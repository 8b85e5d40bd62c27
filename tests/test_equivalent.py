"""Statistical linearisation of damper laws and friction (truckride.physics.equivalent) and
its use in the problem and the NLP."""
import math

import numpy as np
import pytest

from truckride.errors import ConvergenceError, ParameterError
from truckride.physics.equivalent import damper_damping, damping_change, equivalent_mean_squares, friction_damping
from truckride.physics.nonlinear import DamperLaw, simulate_nonlinear
from truckride.physics.profiles import synthesised_input
from truckride.physics.vehicle import Vehicle
from truckride.problem.design import DesignProblem, Scenario

F, VS = 60.0, 0.01            # the reference seat's friction (reference_vehicle.toml)


def test_small_sigma_is_the_viscous_slope_with_its_series():
    # sech^2 x = 1 - x^2 + (2/3) x^4 - ..., E z^2 = 1, E z^4 = 3: E = 1 - s^2 + 2 s^4 + O(s^6).
    s = 1e-2
    c, _ = friction_damping(s * VS, F, VS)
    assert c / (F / VS) == pytest.approx(1 - s**2 + 2 * s**4, rel=1e-10)


def test_large_sigma_is_ideal_coulomb_friction_with_its_correction():
    # E = (1 / (s sqrt(2 pi))) int sech^2(u) (1 - u^2 / (2 s^2)) du + O(s^-5), with
    # int sech^2 = 2 and int u^2 sech^2 = pi^2 / 6: the sqrt(2/pi) F / sigma limit and its next
    # term. The one after is 3.5e-9 relative at s = 100 (measured), 3.5e-13 at s = 1000.
    s = 1000.0
    c, _ = friction_damping(s * VS, F, VS)
    expected = F / VS * (2 - math.pi**2 / (12 * s**2)) / (s * math.sqrt(2 * math.pi))
    assert c == pytest.approx(expected, rel=1e-11)


def test_friction_damping_against_sampling_and_stein_identity():
    # Kazakov's E[F'(v)] equals E[F(v) v] / sigma^2 for Gaussian v (Stein's lemma): two
    # sampled estimates. 4e5 samples: standard errors below 0.3 %; 1 % is 3-4 of them.
    rng = np.random.default_rng(0)
    z = rng.standard_normal(400_000)
    for sigma in (0.003, 0.01, 0.05):
        c, _ = friction_damping(sigma, F, VS)
        v = sigma * z
        assert c == pytest.approx(np.mean(F / VS / np.cosh(v / VS) ** 2), rel=1e-2)
        assert c == pytest.approx(np.mean(F * np.tanh(v / VS) * v) / sigma**2, rel=1e-2)


def test_slope_is_the_derivative_and_both_branches_join():
    sigma = np.array([1e-3, 0.7 * VS, 2 * VS, 0.2])
    c, dc = friction_damping(sigma, F, VS)
    h = 1e-6 * sigma
    fd = (friction_damping(sigma + h, F, VS)[0] - friction_damping(sigma - h, F, VS)[0]) / (2 * h)
    np.testing.assert_allclose(dc, fd, rtol=1e-7)
    # The two quadratures meet at sigma = v_s: each is accurate to ~1e-16 there.
    lo, hi = friction_damping(np.array([VS * (1 - 1e-13), VS * (1 + 1e-13)]), F, VS)[0]
    assert lo == pytest.approx(hi, rel=1e-11)


def test_damper_law_expectation_against_sampling_and_its_limits():
    # A bilinear damper (the reference axles': rebound 3 x compression, knee 0.2 m/s, half the
    # slope beyond): E[F'] by sampling (4e5 samples, standard error < 0.2 %), the mean
    # coefficient c for sigma << knee, and the high-speed mean c / 2 for sigma >> knee.
    law = DamperLaw("bilinear", ratio=3.0, knee_velocity=0.2, high_speed_factor=0.5)
    c = 10_000.0
    cc, cr = 2 * c / 4, 6 * c / 4
    z = np.random.default_rng(1).standard_normal(400_000)
    for sigma in (0.05, 0.2, 0.5):
        v = sigma * z
        slope = np.where(v > 0, cc, cr) * np.where(np.abs(v) > 0.2, 0.5, 1.0)
        assert damper_damping(law, sigma, c)[0] == pytest.approx(slope.mean(), rel=5e-3)
    assert damper_damping(law, 1e-4, c)[0] == pytest.approx(c, rel=1e-12)
    assert damper_damping(law, 1e4, c)[0] == pytest.approx(c / 2, rel=1e-4)
    sigma = np.array([0.05, 0.2, 0.5])
    h = 1e-6 * sigma
    fd = (damper_damping(law, sigma + h, c)[0] - damper_damping(law, sigma - h, c)[0]) / (2 * h)
    np.testing.assert_allclose(damper_damping(law, sigma, c)[1], fd, rtol=1e-6)
    # A table law does not scale with c: it replaces it.
    table = DamperLaw("table", ((0.0, 1.0), (0.0, 3000.0)), ((0.0, 1.0), (0.0, 5000.0)))
    assert damper_damping(table, 0.3, 123.0)[0] == pytest.approx(4000.0, rel=1e-12)


def _soft_seat(problem):
    x = problem.baseline()
    x[problem.names.index("seat.stiffness")] = problem.variables[problem.names.index("seat.stiffness")].lower
    return x


def test_fixed_point_is_self_consistent():
    p = DesignProblem()
    X = np.array([p.baseline(), _soft_seat(p)])
    ev, k, c = p._changes("laden", X)
    dk, dc = ev.absolute_to_delta(k, c)
    t = p.rate_terms("laden")
    # The seat's friction and the five axles' bilinear dampers (reference_vehicle.toml).
    assert t.names == ("seat", "steer.suspension", "drive-1.suspension", "drive-2.suspension",
                       "trailer-1.suspension", "trailer-2.suspension")
    scen = [s for s in p.scenarios if s.load_case == "laden"]
    ms, _, c_eq = equivalent_mean_squares(ev, t, [s.speed_kmh / 3.6 for s in scen], [s.road for s in scen], dk, dc)
    sigma = np.sqrt(ms[..., t.output])
    c_lin = t.c0 + dc[:, t.column]
    delta = damping_change(t, sigma, c_lin[:, None, :])[0]
    np.testing.assert_allclose(c_eq, c_lin[:, None, :] + delta, rtol=1e-10)
    # And the mean squares are the linear model's with that damping on the law elements.
    for j, s in enumerate(scen):
        dcj = dc.copy()
        dcj[:, t.column] = c_eq[:, j] - t.c0
        direct = ev.mean_squares([s.speed_kmh / 3.6], [s.road], dk, dcj)[0][:, 0, 0]
        np.testing.assert_allclose(ms[:, j], direct, rtol=1e-12)


def test_friction_raises_the_soft_seat_and_leaves_a_frictionless_vehicle_alone():
    eq, lin = DesignProblem(), DesignProblem(rate_laws="linear")
    x = _soft_seat(eq)
    a, b = eq.evaluate(x), lin.evaluate(x)
    # The friction stiffens the soft seat: the linear model's improvement mostly goes.
    assert a["aw.seat"] > 1.3 * b["aw.seat"]
    assert a["c_eq.seat@laden:smooth-highway@60"] > 1000.0
    plain = {"laden": _without_nonlinear(Vehicle.reference()), "unladen": _without_nonlinear(Vehicle.unladen())}
    e2, l2 = DesignProblem(load_cases=plain), DesignProblem(load_cases=plain, rate_laws="linear")
    X = np.array([e2.baseline(), _soft_seat(e2)])
    t1, t2 = e2.evaluate_batch(X), l2.evaluate_batch(X)
    assert list(t1.columns) == list(t2.columns)
    np.testing.assert_array_equal(t1["objective"].to_numpy(), t2["objective"].to_numpy())


def _without_nonlinear(vehicle):
    import dataclasses
    return dataclasses.replace(vehicle, nonlinear=None)


@pytest.mark.parametrize("design", ["baseline", "soft"])
def test_equivalent_seat_ride_follows_the_time_domain_with_friction(design):
    # Two independent paths: the frequency-domain model with the equivalent damping, and the
    # time-domain model integrating the friction law itself (seat friction only, no stops or
    # damper laws), over the same exact-PSD road (a periodic synthesised profile: no sampling
    # error in the linear case, tests/test_nonlinear.py). Measured: 2.4 % (baseline) and 1.1 %
    # (soft seat) below the time domain, where the model without friction is 5.4 % and 36 %
    # below. Statistical linearisation assumes a Gaussian response; stick-slip is not, hence the
    # bound of 15 % (the rough-road test below measures up to 11 %).
    p = DesignProblem(scenarios=[Scenario(road="smooth-highway", speed_kmh=60.0, load_case="laden")])
    x = p.baseline() if design == "baseline" else _soft_seat(p)
    predicted = p.evaluate(x)["aw.seat"]
    linear = DesignProblem(scenarios=p.scenarios, rate_laws="linear").evaluate(x)["aw.seat"]
    vehicle = p.vehicle(x, "laden")
    road = synthesised_input(p.scenarios[0].road, 400.0, 60.0, seed=0)
    laws = {"seat": {"friction": vehicle.nonlinear["seat"]["friction"]}}
    simulated = simulate_nonlinear(vehicle, road, 60.0, laws=laws).summary("seat")["a_w"]
    assert abs(predicted / simulated - 1) < 0.15
    assert abs(predicted - simulated) < 0.5 * abs(linear - simulated)


def test_nlp_values_and_derivatives_with_friction():
    from truckride.search.nlp.problem import RideNLP

    p = DesignProblem()
    nlp = RideNLP(p)
    rng = np.random.default_rng(3)
    x = p.lower + (p.upper - p.lower) * rng.random(len(p.lower))
    J, _ = nlp.function(x)
    assert float(J) == pytest.approx(p.evaluate(x)["objective"], rel=1e-10)
    u = nlp.to_unit(x)
    _, _, dJ, dG = (np.array(a) for a in nlp.gradient_function()(u))
    # Central differences of the values: truncation ~h^2, rounding ~1e-16 / h; h = 1e-6.
    h = 1e-6
    fd, fdg = [], []
    for i in range(len(u)):
        e = np.zeros_like(u)
        e[i] = h
        (Jp, Gp), (Jm, Gm) = nlp.function_unit(u + e), nlp.function_unit(u - e)
        fd.append((float(Jp) - float(Jm)) / (2 * h))
        fdg.append((np.array(Gp) - np.array(Gm)).ravel() / (2 * h))
    np.testing.assert_allclose(dJ.ravel(), fd, atol=1e-7 * np.abs(fd).max())
    np.testing.assert_allclose(dG, np.array(fdg).T, atol=1e-6 * np.abs(dG).max())
    # The implicit part matters: without it the gradient would be the frozen-damping one.
    frozen = np.array(RideNLP(DesignProblem(rate_laws="linear")).gradient_function()(u)[2]).ravel()
    assert np.abs(frozen - dJ.ravel()).max() > 0.1 * np.abs(dJ).max()


def test_bad_friction_options_are_named():
    with pytest.raises(ParameterError, match="rate_laws"):
        DesignProblem(rate_laws="ignore")
    from truckride.search.nlp.problem import RideNLP
    with pytest.raises(ParameterError, match="formulation.*rate_laws='linear'"):
        RideNLP(DesignProblem(), formulation="woodbury")


def test_fixed_point_that_does_not_converge_says_so():
    p = DesignProblem()
    ev, k, c = p._changes("laden", _soft_seat(p)[None])
    dk, dc = ev.absolute_to_delta(k, c)
    s = p.scenarios[0]
    with pytest.raises(ConvergenceError, match="did not converge"):
        equivalent_mean_squares(ev, p.rate_terms("laden"), [s.speed_kmh / 3.6], [s.road], dk, dc, max_iter=2)


def test_rough_road_prediction_follows_the_time_domain_with_damper_laws_and_friction():
    # On the class C road the axle dampers run beyond their 0.2 m/s knee. Linearised with the
    # seat friction, the seat's a_w and stroke follow the time-domain model with the same laws
    # (no end stops) on the same exact-PSD record. Measured (baseline, soft seat, soft seat with
    # the least seat damping): a_w 5.5, 5.4, 11.1 % below the time domain, the linear model
    # 6.5, 26, 30 % below; stroke 7.5, 7.5, 5.3 % below, the linear model 22-29 % above.
    # Statistical linearisation assumes a Gaussian response, which stick-slip is not: bounds
    # 15 % (a_w) and 10 % (stroke), and closer than the linear model in every case.
    p = DesignProblem(scenarios=[Scenario(road="iso8608-C", speed_kmh=60.0, load_case="laden")])
    lin = DesignProblem(scenarios=p.scenarios, rate_laws="linear")
    ev, _, _ = p._evaluator("laden")
    stroke = [o.label for o in ev.specs].index("stroke:seat")
    road = synthesised_input(p.scenarios[0].road, 400.0, 60.0, seed=0)
    soft = _soft_seat(p)
    softest = soft.copy()
    softest[p.names.index("seat.damping")] = p.variables[p.names.index("seat.damping")].lower
    for x in (p.baseline(), soft, softest):
        vehicle = p.vehicle(x, "laden")
        laws = {n: {k: v for k, v in spec.items() if k in ("damper", "friction")}
                for n, spec in vehicle.nonlinear.items()}
        sim = simulate_nonlinear(vehicle, road, 60.0, laws=laws)
        simulated = sim.summary("seat")["a_w"]
        predicted, linear = p.evaluate(x)["aw.seat"], lin.evaluate(x)["aw.seat"]
        assert abs(predicted / simulated - 1) < 0.15
        assert abs(predicted - simulated) < abs(linear - simulated)
        sigma = {q: math.sqrt(q._mean_squares("laden", x[None], [(0, p.scenarios[0])])[0][0, 0, stroke])
                 for q in (p, lin)}
        measured = sim.signals["stroke:seat"].std()
        assert sigma[p] == pytest.approx(measured, rel=0.10)
        assert abs(sigma[lin] / measured - 1) > 0.2


def test_nlp_derivatives_through_a_damper_law_on_a_design_element():
    # A bilinear law on the seat, whose damping is a variable: its equivalent damping then
    # moves with c directly too (damping_change's d_c), which the implicit derivative carries.
    from truckride.search.nlp.problem import RideNLP
    import dataclasses

    def with_seat_damper(v):
        table = dict(v.nonlinear)
        table["seat"] = {**table["seat"], "damper": {"kind": "bilinear", "ratio": 2.0, "knee_velocity": 0.05,
                                                     "high_speed_factor": 0.4}}
        return dataclasses.replace(v, nonlinear=table)

    p = DesignProblem(load_cases={"laden": with_seat_damper(Vehicle.reference())},
                      scenarios=[Scenario(road="iso8608-C", speed_kmh=60.0, load_case="laden")])
    nlp = RideNLP(p)
    u = np.full(len(p.names), 0.4)
    _, _, dJ, _ = (np.array(a) for a in nlp.gradient_function()(u))
    h = 1e-6
    fd = [(float(nlp.function_unit(u + h * e)[0]) - float(nlp.function_unit(u - h * e)[0])) / (2 * h)
          for e in np.eye(len(u))]
    np.testing.assert_allclose(dJ.ravel(), fd, atol=1e-7 * np.abs(fd).max())


def test_equivalent_path_equals_ride_on_the_vehicle_with_its_equivalent_damping():
    # An independent path: each scenario's ride() on the design vehicle rebuilt with every law
    # element's damping set to the c_eq the problem reports for that scenario. Rounding only
    # (two solves of the same system): 1e-9.
    from truckride.physics.model import RideModel
    from truckride.physics.response import ride
    p = DesignProblem()
    x = _soft_seat(p)
    row = p.evaluate(x)
    for s in p.scenarios:
        vehicle = p.vehicle(x, s.load_case)
        names = {e.name: e.damping_name for e in RideModel(vehicle).elements}
        law = p.rate_terms(s.load_case).names
        rebuilt = vehicle.replace({names[e]: row[f"c_eq.{e}@{s.label}"] for e in law})
        r = ride(rebuilt, s.road, s.speed_kmh, p.frequencies)
        assert row[f"aw.seat@{s.label}"] == pytest.approx(r.weighted_rms("seat"), rel=1e-9)
        assert row[f"fifth_wheel_stroke_rms@{s.label}"] == pytest.approx(r.stroke_rms("fifth_wheel"), rel=1e-9)


def test_damping_change_equals_the_laws_one_by_one():
    # damping_change evaluates every element's law in one pass over padded tables; against
    # damper_damping and friction_damping per element (rounding: 1e-12).
    p = DesignProblem()
    t = p.rate_terms("laden")
    sigma = np.array([[0.004, 0.05, 0.3, 0.21, 0.6, 0.12], [0.05, 0.2, 0.2, 0.2, 0.2, 0.2]])
    c = t.c0 * np.array([[1.0], [1.7]])
    delta, d_sigma, d_c = damping_change(t, sigma, c)
    for e, law in enumerate(t.laws):
        want, slope, dc = np.zeros(2), np.zeros(2), np.zeros(2)
        if law.damper is not None:
            for i in range(2):
                unit, unit_slope = damper_damping(law.damper, sigma[i, e], 1.0)
                want[i] += c[i, e] * unit - c[i, e]
                slope[i] += c[i, e] * unit_slope
                dc[i] += unit - 1.0
        if law.friction is not None:
            cf, sf = friction_damping(sigma[:, e], law.friction.force, law.friction.velocity_scale)
            want, slope = want + cf, slope + sf
        np.testing.assert_allclose(delta[:, e], want, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(d_sigma[:, e], slope, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(d_c[:, e], dc, rtol=1e-12, atol=1e-12)
