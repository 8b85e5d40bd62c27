"""Statistical linearisation of friction (truckride.physics.equivalent) and its use in the
problem and the NLP."""
import math

import numpy as np
import pytest

from truckride.errors import ConvergenceError, ParameterError
from truckride.physics.equivalent import equivalent_damping, equivalent_mean_squares
from truckride.physics.nonlinear import simulate_nonlinear
from truckride.physics.profiles import synthesised_input
from truckride.physics.vehicle import Vehicle
from truckride.problem.design import DesignProblem, Scenario

F, VS = 60.0, 0.01            # the reference seat's friction (reference_vehicle.toml)


def test_small_sigma_is_the_viscous_slope_with_its_series():
    # sech^2 x = 1 - x^2 + (2/3) x^4 - ..., E z^2 = 1, E z^4 = 3: E = 1 - s^2 + 2 s^4 + O(s^6).
    s = 1e-2
    c, _ = equivalent_damping(s * VS, F, VS)
    assert c / (F / VS) == pytest.approx(1 - s**2 + 2 * s**4, rel=1e-10)


def test_large_sigma_is_ideal_coulomb_friction_with_its_correction():
    # E = (1 / (s sqrt(2 pi))) int sech^2(u) (1 - u^2 / (2 s^2)) du + O(s^-5), with
    # int sech^2 = 2 and int u^2 sech^2 = pi^2 / 6: the sqrt(2/pi) F / sigma limit and its next
    # term. The one after is 3.5e-9 relative at s = 100 (measured), 3.5e-13 at s = 1000.
    s = 1000.0
    c, _ = equivalent_damping(s * VS, F, VS)
    expected = F / VS * (2 - math.pi**2 / (12 * s**2)) / (s * math.sqrt(2 * math.pi))
    assert c == pytest.approx(expected, rel=1e-11)


def test_equivalent_damping_against_sampling_and_stein_identity():
    # Kazakov's E[F'(v)] equals E[F(v) v] / sigma^2 for Gaussian v (Stein's lemma): two
    # sampled estimates. 4e5 samples: standard errors below 0.3 %; 1 % is 3-4 of them.
    rng = np.random.default_rng(0)
    z = rng.standard_normal(400_000)
    for sigma in (0.003, 0.01, 0.05):
        c, _ = equivalent_damping(sigma, F, VS)
        v = sigma * z
        assert c == pytest.approx(np.mean(F / VS / np.cosh(v / VS) ** 2), rel=1e-2)
        assert c == pytest.approx(np.mean(F * np.tanh(v / VS) * v) / sigma**2, rel=1e-2)


def test_slope_is_the_derivative_and_both_branches_join():
    sigma = np.array([1e-3, 0.7 * VS, 2 * VS, 0.2])
    c, dc = equivalent_damping(sigma, F, VS)
    h = 1e-6 * sigma
    fd = (equivalent_damping(sigma + h, F, VS)[0] - equivalent_damping(sigma - h, F, VS)[0]) / (2 * h)
    np.testing.assert_allclose(dc, fd, rtol=1e-7)
    # The two quadratures meet at sigma = v_s: each is accurate to ~1e-16 there.
    lo, hi = equivalent_damping(np.array([VS * (1 - 1e-13), VS * (1 + 1e-13)]), F, VS)[0]
    assert lo == pytest.approx(hi, rel=1e-11)


def _soft_seat(problem):
    x = problem.baseline()
    x[problem.names.index("seat.stiffness")] = problem.variables[problem.names.index("seat.stiffness")].lower
    return x


def test_fixed_point_is_self_consistent():
    p = DesignProblem()
    X = np.array([p.baseline(), _soft_seat(p)])
    ev, k, c = p._changes("laden", X)
    dk, dc = ev.absolute_to_delta(k, c)
    t = p.friction_terms("laden")
    assert t.names == ("seat",)
    scen = [s for s in p.scenarios if s.load_case == "laden"]
    ms, _, c_eq = equivalent_mean_squares(ev, t, [s.speed_kmh / 3.6 for s in scen], [s.road for s in scen], dk, dc)
    sigma = np.sqrt(ms[..., t.output])
    np.testing.assert_allclose(c_eq, equivalent_damping(sigma, t.force, t.velocity_scale)[0], rtol=1e-10)
    # And the mean squares are the linear model's with that damping added to the seat.
    for j, s in enumerate(scen):
        dcj = dc.copy()
        dcj[:, t.column] += c_eq[:, j]
        direct = ev.mean_squares([s.speed_kmh / 3.6], [s.road], dk, dcj)[0][:, 0, 0]
        np.testing.assert_allclose(ms[:, j], direct, rtol=1e-12)


def test_friction_raises_the_soft_seat_and_leaves_a_frictionless_vehicle_alone():
    eq, lin = DesignProblem(), DesignProblem(friction="linear")
    x = _soft_seat(eq)
    a, b = eq.evaluate(x), lin.evaluate(x)
    # The friction stiffens the soft seat: the linear model's improvement mostly goes.
    assert a["aw.seat"] > 1.3 * b["aw.seat"]
    assert a["friction_c_eq.seat@laden:smooth-highway@60"] > 1000.0
    plain = {"laden": _without_nonlinear(Vehicle.reference()), "unladen": _without_nonlinear(Vehicle.unladen())}
    e2, l2 = DesignProblem(load_cases=plain), DesignProblem(load_cases=plain, friction="linear")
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
    # error in the linear case, tests/test_nonlinear.py). Measured: within 3 % (baseline) and
    # 10 % (soft seat), where the model without friction is 9 % and 47 % off. Statistical
    # linearisation assumes a Gaussian response; stick-slip is not, hence the bound of 15 %.
    p = DesignProblem(scenarios=[Scenario(road="smooth-highway", speed_kmh=60.0, load_case="laden")])
    x = p.baseline() if design == "baseline" else _soft_seat(p)
    predicted = p.evaluate(x)["aw.seat"]
    linear = DesignProblem(scenarios=p.scenarios, friction="linear").evaluate(x)["aw.seat"]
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
    frozen = np.array(RideNLP(DesignProblem(friction="linear")).gradient_function()(u)[2]).ravel()
    assert np.abs(frozen - dJ.ravel()).max() > 0.1 * np.abs(dJ).max()


def test_bad_friction_options_are_named():
    with pytest.raises(ParameterError, match="friction"):
        DesignProblem(friction="ignore")
    from truckride.search.nlp.problem import RideNLP
    with pytest.raises(ParameterError, match="formulation.*friction='linear'"):
        RideNLP(DesignProblem(), formulation="woodbury")


def test_fixed_point_that_does_not_converge_says_so():
    p = DesignProblem()
    ev, k, c = p._changes("laden", _soft_seat(p)[None])
    dk, dc = ev.absolute_to_delta(k, c)
    s = p.scenarios[0]
    with pytest.raises(ConvergenceError, match="did not converge"):
        equivalent_mean_squares(ev, p.friction_terms("laden"), [s.speed_kmh / 3.6], [s.road], dk, dc, max_iter=2)
