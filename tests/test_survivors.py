"""Tests that each fail for one planted single-line bug that the rest of the suite let through.

Each docstring names the bug it guards against. The grid's crash-safety survivors (chunks
written in place, resume by counting chunk files, the last partial chunk dropped) are guarded
in tests/test_crash_safety.py.
"""
import math

import numpy as np
import pandas as pd
import pytest
import scipy.integrate

import independent
from truckride.physics import iso2631
from truckride.problem.design import DesignLimits, DesignProblem, Scenario, default_variables
from truckride.physics.model import GRAVITY, RideModel
from truckride.search.pareto import baseline_position
from truckride.physics.response import ride
from truckride.physics.road import get_road, synthesize_profile
from truckride.physics.vehicle import Vehicle


@pytest.fixture(scope="module")
def model():
    return RideModel(Vehicle.reference())


def test_gravity_is_standard_gravity():
    """Pins g itself: every static load, kg figure and axle limit check is scaled by it.
    9.80665 m/s^2 exactly, the standard acceleration of gravity (3rd CGPM, 1901; ISO 80000-3)."""
    assert GRAVITY == 9.80665


def test_needs_vdv_only_above_a_crest_factor_of_nine():
    """Guards against ``c > 9`` turned into ``c >= 9``: ISO 2631-1 clause 6.2.1 asks for the
    additional methods where the crest factor *exceeds* 9, so exactly 9 does not."""
    assert iso2631.needs_vdv(9.0) is False
    assert iso2631.needs_vdv(math.nextafter(9.0, 10.0)) is True
    assert iso2631.needs_vdv(math.nextafter(9.0, 0.0)) is False


def test_ride_result_reports_its_speed_in_kmh(model):
    """Guards against ``RideResult.speed_kmh`` returning m/s (16.67 for 60 km/h), in the
    attribute and in the JSON summary that ``truckride evaluate --json`` prints."""
    r = ride(model, "smooth-highway", 60.0)
    assert r.speed == pytest.approx(60.0 / 3.6, rel=1e-15)
    assert r.speed_kmh == pytest.approx(60.0, rel=1e-14)
    assert r.summary()["speed_kmh"] == pytest.approx(60.0, rel=1e-14)


@pytest.mark.parametrize("location, dof", [("seat", "z_s"), ("tractor", "z_T")])
def test_top_band_is_clipped_to_f_max(model, location, dof):
    """Guards against ``band_rms`` integrating the top band past ``f_max``: the 50 Hz band
    (44.7-56.2 Hz) must hold the mean square of 44.7-50 Hz only, and an interior band its own.
    Reference: adaptive quadrature of the directly solved acceleration PSD over the clipped
    band (tests/independent.py). Tolerance 1e-5: the band quadrature resolves the axle-delay
    ripple (measured 3e-6 at worst here); the unclipped band is 15 % (seat) and 69 %
    (tractor) off."""
    r = ride(model, "rough-runway", 60.0)
    bands = r.band_rms()
    table = iso2631.third_octave_bands(r.frequencies.f_min, r.frequencies.f_max)
    lower, upper = table["lower"].iloc[-1], table["upper"].iloc[-1]
    assert upper > r.frequencies.f_max > lower                   # the top band does stick out
    road = r.road
    row = independent.unit_row(dof)
    for lo, hi, got in [(lower, r.frequencies.f_max, bands[location].iloc[-1]),
                        (table["lower"].iloc[-5], table["upper"].iloc[-5], bands[location].iloc[-5])]:
        ms = independent.mean_square(model, road.csp, road.waviness, r.speed, row, poly=(0.0, 0.0, 1.0),
                                     f_min=lo, f_max=hi)
        assert got**2 == pytest.approx(ms, rel=1e-5)


def test_nyquist_harmonic_carries_its_bin_power():
    """Guards against the Nyquist line of ``synthesize_profile`` being halved (or doubled):
    with an even number of samples the line at n = 1/(2 spacing) is real, and its mean
    square must be the integral of S(n) over its half bin [n_nyq - 1/(2L), n_nyq]. The DFT of
    the profile gives each line's mean square (|Z_k|/M)^2 x (2, or 1 at Nyquist); the bin
    integrals come from scipy quadrature of S(n) = Csp n^-N (rtol 1e-9: rounding only)."""
    road = get_road("pasture")
    p = synthesize_profile(road, 100.0, 0.1, seed=4, band=(0.05, 5.0))
    m, dn = p.z.size, 1.0 / p.length
    assert m % 2 == 0
    Z = np.fft.rfft(p.z)

    def bin_power(a, b):
        return scipy.integrate.quad(lambda n: road.csp * n ** -road.waviness, a, b, epsrel=1e-13)[0]

    nyq = 0.5 / p.spacing
    assert (abs(Z[-1]) / m) ** 2 == pytest.approx(bin_power(nyq - 0.5 * dn, nyq), rel=1e-9)
    k = 200                                                 # an interior line, for comparison
    assert 2 * (abs(Z[k]) / m) ** 2 == pytest.approx(bin_power((k - 0.5) * dn, (k + 0.5) * dn), rel=1e-9)


def test_sigma_factor_multiplies_the_dynamic_stroke():
    """Guards against ``DesignLimits.sigma_factor`` being ignored (k fixed at 3). A travel
    margin is (travel - (static offset + k sigma)) / travel toward each stop, so changing k
    from 3 to 2 must raise the fifth wheel's bump and rebound margins by exactly sigma /
    travel, sigma being the RMS fifth-wheel stroke of the design on the scenario's road (from
    ``ride``, a direct solve on the same frequency grid: rounding only, 1e-9)."""
    variables = default_variables(names=("seat.stiffness", "fifth_wheel.stiffness"))
    scen = [Scenario("rough-runway", 60.0)]
    laden = {"laden": Vehicle.reference()}
    k3 = DesignProblem(variables, scen, load_cases=laden, rate_laws="linear")      # against ride()
    k2 = DesignProblem(variables, scen, load_cases=laden, constraints=DesignLimits(sigma_factor=2.0),
                       rate_laws="linear")
    x = {"seat.stiffness": 1.3 * k3.baseline()[0], "fifth_wheel.stiffness": 0.7 * k3.baseline()[1]}
    sigma = ride(k3.vehicle(x), "rough-runway", 60.0).stroke_rms("fifth_wheel")
    model = RideModel(k3.vehicle(x))
    fw = model.table.elements[model.table.index("fifth_wheel")]
    a, b = k3.evaluate(x), k2.evaluate(x)
    assert a["fifth_wheel_stroke_rms"] == pytest.approx(sigma, rel=1e-9)
    for direction, travel in (("bump", fw.bump_travel), ("rebound", fw.rebound_travel)):
        key = f"margin.travel.fifth_wheel.{direction}"
        assert b[key] - a[key] == pytest.approx(sigma / travel, rel=1e-9), key


def test_nlp_optimum_meets_every_margin_exactly():
    """Guards against the sign of the NLP's constraint backoff: IPOPT gets g >= +1e-7 so that
    the NumPy-evaluated margins at its optimum are >= 0 with no tolerance at all. With the
    sign flipped the binding margin lands near -1e-7, which ``FEASIBILITY_TOL`` (1e-6) would
    still call feasible. A seat with 10 mm of travel to each stop makes the seat-travel
    constraint bind at the optimum (asserted, so the check bites)."""
    from truckride.search.nlp import CONSTRAINT_BACKOFF, optimise
    vehicle = Vehicle.reference().replace({"seat.bump_travel": 0.01, "seat.rebound_travel": 0.01})
    problem = DesignProblem(default_variables(names=("seat.stiffness", "seat.damping")),
                            scenarios=[Scenario("smooth-highway", 60.0)], load_cases={"laden": vehicle})
    res = optimise(problem, n_starts=1, seed=0)
    assert res.success, res.message
    worst = min(res.best.margins, key=res.best.margins.get)
    assert worst.startswith("travel.seat.")
    assert 0.0 <= res.best.margins[worst] <= 10 * CONSTRAINT_BACKOFF                 # binding, and met
    assert res.best.metrics["min_margin"] >= 0.0


def test_baseline_equal_to_a_front_point_is_not_dominated():
    """Guards against ``baseline_position`` counting the baseline as dominated by a point
    equal to it: domination needs strictly better in at least one objective (Deb,
    Multi-Objective Optimization using Evolutionary Algorithms, 2001, def. 2.5)."""
    front = pd.DataFrame({"aw": [0.30, 0.40, 0.50], "s": [0.05, 0.03, 0.02]})
    pos = baseline_position(front, {"aw": 0.40, "s": 0.03}, "aw", "s")
    assert not pos.dominated and len(pos.dominated_by) == 0
    assert pos.best_at_equal_other["aw"] == 0.40 and pos.comfort_gain == 0.0
    # Better in one objective, equal in the other: dominated.
    pos = baseline_position(front, {"aw": 0.41, "s": 0.03}, "aw", "s")
    assert pos.dominated and list(pos.dominated_by.index) == [1]
