"""Evaluator paths that other tests leave at their defaults: errors, non-default arguments,
the Wd weighting, sub-ranges, design-change shapes, chunking.

Written against the mutants that survive ``python studies/mutation.py response``; each test
says which kind of bug it guards against. Reference values come from tests/independent.py
(a dense solve per frequency, adaptive quadrature), exact quadrature rules or hand arithmetic.
"""
import math

import numpy as np
import pytest

import independent
from truckride.errors import ParameterError
from truckride.physics.model import DOFS, RideModel
from truckride.physics.response import (ACCELERATION, STROKE, TYRE_FORCE, FrequencyGrid, RideEvaluator,
                                        as_model, axle_delays, dof_specs, direct_transfer, kmh_to_ms,
                                        output_locations, output_specs, ride)
from truckride.physics.road import WONG_ROADS, get_road
from truckride.physics.vehicle import Vehicle

SMALL = FrequencyGrid(0.5, 20.0, 6, 4)
ELEMENTS = ["seat", "cab.front_mount", "fifth_wheel"]


@pytest.fixture(scope="module")
def model():
    return RideModel(Vehicle.reference())


def _error(fn, *args, **kwargs) -> ParameterError:
    with pytest.raises(ParameterError) as err:
        fn(*args, **kwargs)
    return err.value


def test_speed_conversion_and_errors():
    """Guards km/h -> m/s (36 km/h is 10 m/s exactly) and the two speed errors."""
    assert kmh_to_ms(36) == 10.0 and kmh_to_ms(np.float64(72.0)) == 20.0 and kmh_to_ms(np.int64(18)) == 5.0
    for bad in (True, "60", None):
        err = _error(kmh_to_ms, bad)
        assert err.field == "speed_kmh" and err.value == bad and err.allowed == "must be a number of km/h > 0"
    for bad in (0.0, -1.0, math.inf):
        err = _error(kmh_to_ms, bad)
        assert err.field == "speed_kmh" and err.value == bad and err.allowed == "must be a finite speed > 0 km/h"


@pytest.mark.parametrize("args, field, value, words", [
    ((True, 50.0), "f_min", True, "finite frequency > 0 Hz"),
    (("1", 50.0), "f_min", "1", "finite frequency > 0 Hz"),
    ((0.1, math.inf), "f_max", math.inf, "finite frequency > 0 Hz"),
    ((0.1, -5.0), "f_max", -5.0, "finite frequency > 0 Hz"),
    ((5.0, 5.0), "f_max", 5.0, "must be above f_min = 5.0 Hz"),
    ((0.1, 50.0, 0), "panels", 0, "integer >= 1"),
    ((0.1, 50.0, 2.0), "panels", 2.0, "integer >= 1"),
    ((0.1, 50.0, True), "panels", True, "integer >= 1"),
    ((0.1, 50.0, 4, 0), "order", 0, "integer >= 1"),
])
def test_frequency_grid_errors(args, field, value, words):
    """Guards each check of the grid's validation (field, value and rule)."""
    err = _error(FrequencyGrid, *args)
    assert err.field == field and err.value == value and type(err.value) is type(value) and words in err.allowed


def test_grid_is_gauss_legendre_in_log_frequency():
    """Guards the nodes and weights: with g(f) = (ln f)^k / f, sum w g = integral of u^k du
    over [ln f_min, ln f_max], exact for k <= 2 order - 1 (Abramowitz and Stegun 25.4.29);
    here [0, 2] with 2 panels of 3 nodes, so up to u^5: 2^(k+1) / (k+1). Degree 6 is not
    exact on such panels (the rule's error term), which shows the order is 3."""
    g = FrequencyGrid(1.0, math.exp(2.0), 2, 3)
    assert g.n == 6 and len(g.f) == 6 and np.all(np.diff(g.f) > 0)
    assert g.f_min < g.f[0] and g.f[-1] < g.f_max
    for k in range(6):
        assert g.weights @ (np.log(g.f) ** k / g.f) == pytest.approx(2.0 ** (k + 1) / (k + 1), rel=1e-13)
    assert abs(g.weights @ (np.log(g.f) ** 6 / g.f) - 2.0**7 / 7) > 1e-4
    fine = FrequencyGrid.fine(0.2, 30.0)
    assert (fine.f_min, fine.f_max, fine.panels, fine.order) == (0.2, 30.0, 50, 8)
    assert FrequencyGrid.fine().f_min == 0.1 and FrequencyGrid.fine().f_max == 50.0


def test_dof_specs_units_and_rows(model):
    """Guards the DOF outputs: one unit row per DOF, rad for pitch, /s^2 for accelerations."""
    disp = dof_specs(model)
    acc = dof_specs(model, ACCELERATION)
    assert [o.location for o in disp] == list(DOFS)
    units = {o.location: o.unit for o in disp}
    assert units["z_s"] == "m" and units["theta_T"] == "rad" and units["q_T"] == "m"
    assert {o.location: o.unit for o in acc}["theta_c"] == "rad/s^2"
    assert {o.location: o.unit for o in acc}["z_c"] == "m/s^2"
    assert disp[0].poly == (1.0, 0.0, 0.0) and acc[0].poly == (0.0, 0.0, 1.0)
    np.testing.assert_array_equal(np.array([o.row_x for o in disp]), np.eye(len(DOFS)))
    assert all(not o.row_u.any() and o.row_u.shape == (5,) for o in disp)
    err = _error(dof_specs, model, "velocity")
    assert err.field == "quantity" and err.value == "velocity" and "displacement" in err.allowed


def test_output_specs_and_locations(model):
    """Guards the standard outputs: the five bodies and components (unit acceleration rows),
    a stroke per element except tyres and beaming, a tyre force per axle k_t (z - u) + c_t (z' - u')."""
    specs = output_specs(model)
    acc = output_locations(specs)
    assert acc[:5] == ["seat", "cab", "engine", "tractor", "trailer"]
    assert acc[5:] == [c.name for c in model.vehicle.components]
    strokes = output_locations(specs, STROKE)
    assert strokes == [e.name for e in model.elements if e.kind not in ("tire", "beaming")]
    assert output_locations(specs, TYRE_FORCE) == [a.name for a in model.vehicle.axles]
    tyres = [e for e in model.elements if e.kind == "tire"]
    force = [o for o in specs if o.quantity == TYRE_FORCE]
    for j, (o, e) in enumerate(zip(force, tyres)):
        assert o.poly == (e.stiffness, e.damping, 0.0) and o.unit == "N"
        np.testing.assert_array_equal(o.row_u, -np.eye(5)[j])
    assert {o.unit for o in specs if o.quantity == STROKE} == {"m"}
    assert {o.unit for o in specs if o.quantity == ACCELERATION} == {"m/s^2"}
    err = _error(output_locations, specs, "jerk")
    assert err.field == "quantity" and err.value == "jerk" and "stroke" in err.allowed


def test_as_model_and_axle_delays(model):
    """Guards the model coercion and T_i = (x_i - x_1) / V: reference axles at 0, 3.6, 4.9,
    15.3 and 16.6 m (data/reference_vehicle.toml) at 10 m/s."""
    assert as_model(model) is model
    assert as_model(None).vehicle == Vehicle.reference()
    assert as_model(model.vehicle).vehicle is model.vehicle
    err = _error(as_model, 3, "thing")
    assert err.field == "thing" and err.value == "int" and "RideModel, a Vehicle or None" in err.allowed
    assert _error(as_model, "x").field == "vehicle"
    np.testing.assert_allclose(axle_delays(model, 10.0), [0.0, 0.36, 0.49, 1.53, 1.66], rtol=1e-12, atol=1e-15)


def test_evaluator_errors_and_design_shapes(model):
    """Guards the evaluator's checks (unknown and tyre elements, design shapes) and the
    defaults of dk and dc (an omitted one is zero)."""
    err = _error(RideEvaluator, model, SMALL, ["seat", "nope"])
    assert err.field == "design element" and err.value == "nope" and "seat" in err.allowed
    err = _error(RideEvaluator, model, SMALL, ["drive-1.tire"])
    assert err.field == "design element" and err.value == "drive-1.tire" and "tyres feed the road" in err.allowed
    ev = RideEvaluator(model, SMALL, ELEMENTS)
    assert ev.frequencies is SMALL and ev.n_outputs == len(output_specs(model))
    assert ev.design_elements == tuple(ELEMENTS)
    # The output columns' names, "quantity:location" as RideResult reads them.
    assert ev.labels == [f"{o.quantity}:{o.location}" for o in output_specs(model)]
    table = model.table
    np.testing.assert_array_equal(ev.k0, [table.k[table.index(n)] for n in ELEMENTS])
    np.testing.assert_array_equal(ev.c0, [table.c[table.index(n)] for n in ELEMENTS])
    err = _error(ev.transfer, 10.0, np.zeros((2, 3)), np.zeros((2, 2)))
    assert err.field == "dk, dc" and err.value == ((2, 3), (2, 2)) and "(n_design, 3)" in err.allowed
    assert "seat" in err.allowed
    err = _error(ev.transfer, 10.0, np.zeros((1, 2)), np.zeros((1, 2)))
    assert err.value == ((1, 2), (1, 2))
    dc = np.array([[300.0, -100.0, 2000.0]])
    dk = np.array([[-1000.0, 5e4, 0.0]])
    np.testing.assert_allclose(ev.transfer([10.0], dc=dc), ev.transfer([10.0], np.zeros((1, 3)), dc), rtol=0, atol=0)
    np.testing.assert_allclose(ev.transfer([10.0], dk), ev.transfer([10.0], dk, np.zeros((1, 3))), rtol=0, atol=0)
    base = ev.transfer([10.0, 20.0])
    assert base.shape == (1, 2, SMALL.n, ev.n_outputs)
    for i, v in enumerate((10.0, 20.0)):
        np.testing.assert_allclose(base[0, i], direct_transfer(model, SMALL.f, v), rtol=1e-10, atol=1e-14)
    # No design elements: the base response, repeated for each design row given.
    plain = RideEvaluator(model, SMALL)
    assert plain.transfer([10.0], np.zeros((3, 0)), np.zeros((3, 0))).shape == (3, 1, SMALL.n, ev.n_outputs)


def test_mean_squares_layout_chunks_and_wd(model):
    """Guards the design blocks (chunk), the (design, speed, road, output) layout and the Wd
    weighting: 5 designs in blocks of 2 equal one block; each (speed, road) equals a single
    ride() of the rebuilt vehicle; Wd equals the result's Wd-weighted RMS."""
    ev = RideEvaluator(model, SMALL, ELEMENTS)
    rng = np.random.default_rng(3)
    k = ev.k0 * np.exp(rng.uniform(-0.7, 0.7, (5, 3)))
    c = ev.c0 * np.exp(rng.uniform(-0.7, 0.7, (5, 3)))
    dk, dc = ev.absolute_to_delta(k, c)
    roads = [get_road("smooth-highway"), get_road("rough-runway")]
    speeds = [12.0, 25.0]
    ms, msw = ev.mean_squares(speeds, roads, dk, dc, chunk=16)
    ms2, msw2 = ev.mean_squares(speeds, roads, dk, dc, chunk=2)
    np.testing.assert_allclose(ms2, ms, rtol=1e-13)
    np.testing.assert_allclose(msw2, msw, rtol=1e-13)
    _, mswd = ev.mean_squares(speeds, roads, dk, dc, weighting="Wd", chunk=3)
    assert ms.shape == (5, 2, 2, ev.n_outputs) and msw.shape == (5, 2, 2, len(ev.acceleration_labels))
    d = 3
    changes = {}
    for j, name in enumerate(ELEMENTS):
        e = model.table.elements[model.table.index(name)]
        changes[e.stiffness_name], changes[e.damping_name] = k[d, j], c[d, j]
    rebuilt = RideModel(model.vehicle.replace(changes))
    for si, v in enumerate(speeds):
        for ri, road in enumerate(roads):
            r = ride(rebuilt, road, v * 3.6, frequencies=SMALL)
            for j, loc in enumerate(ev.acceleration_labels):
                assert math.sqrt(msw[d, si, ri, j]) == pytest.approx(r.weighted_rms(loc), rel=1e-9)
                assert math.sqrt(mswd[d, si, ri, j]) == pytest.approx(r.weighted_rms(loc, "Wd"), rel=1e-9)
            for j, o in enumerate(ev.specs):
                assert math.sqrt(ms[d, si, ri, j]) == pytest.approx(r.rms(o.location, o.quantity), rel=1e-9)
    # The caches give the same answers after they have been cleared (more than 64 speed sets).
    first = ev.mean_squares([12.0], roads[:1])[1]
    for v in np.linspace(5.0, 30.0, 70):
        ev.mean_squares([v], roads[:1])
    np.testing.assert_array_equal(ev.mean_squares([12.0], roads[:1])[1], first)
    assert ev.road_weights(roads, 12.0).shape == (1, SMALL.n, 2)


def test_result_values_against_the_independent_path(model):
    """Guards the RideResult readers: the PSD at the grid nodes, |H|^2 G from a dense solve per
    frequency and the road's definition (tests/independent.py, 1e-10: two solvers), the speed
    in km/h, stroke and tyre-force RMS on a sub-range against adaptive quadrature (the small
    grid's error there: 1e-3), the psd_function at arbitrary frequencies."""
    road = WONG_ROADS["rough-runway"]
    r = ride(model, road, 72, frequencies=SMALL)
    assert r.frequencies is SMALL and r.speed == 20.0 and r.speed_kmh == pytest.approx(72.0, rel=1e-15)
    np.testing.assert_array_equal(r.f, SMALL.f)
    seat = independent.unit_row("z_s")
    for i in (0, 7, 23):
        f = SMALL.f[i]
        h = independent.transfer(model, f, 20.0, seat, poly=(0.0, 0.0, 1.0))
        expected = abs(h) ** 2 * independent.road_psd_hz(road.csp, road.waviness, f, 20.0)
        assert r.psd("seat")[i] == pytest.approx(expected, rel=1e-10)
        assert r.psd_function("seat")(f)[0] == pytest.approx(expected, rel=1e-10)
    f = np.array([0.3, 33.0])
    h = np.array([independent.transfer(model, x, 20.0, seat, poly=(0.0, 0.0, 1.0)) for x in f])
    np.testing.assert_allclose(r.psd_function("seat")(f), np.abs(h) ** 2 * independent.road_psd_hz(
        road.csp, road.waviness, f, 20.0), rtol=1e-10)
    fine = ride(model, road, 72, frequencies=FrequencyGrid(0.5, 20.0, 40, 8))
    fw = model.table.elements[model.table.index("fifth_wheel")]
    stroke = math.sqrt(independent.mean_square(model, road.csp, road.waviness, 20.0, fw.d, f_min=0.5, f_max=20.0))
    assert fine.stroke_rms("fifth_wheel") == pytest.approx(stroke, rel=1e-5)
    e = [e for e in model.elements if e.kind == "tire"][3]
    force = math.sqrt(independent.mean_square(model, road.csp, road.waviness, 20.0, independent.unit_row("z_4"),
                                              -np.eye(5)[3], (e.stiffness, e.damping, 0.0), f_min=0.5, f_max=20.0))
    assert fine.tyre_force_rms("trailer-1") == pytest.approx(force, rel=1e-5)
    load = model.statics().axle_loads.loc["trailer-1", "load_N"]
    assert fine.dynamic_load_coefficient("trailer-1") == pytest.approx(force / load, rel=1e-5)
    err = _error(r.stroke_rms, "seet")
    assert err.field == "stroke location" and "seat" in err.allowed
    assert r.locations(TYRE_FORCE) == [a.name for a in model.vehicle.axles]


def test_to_pandas_rows(model):
    """Guards the per-output table: one row per output, g = 9.80665 m/s^2 (ISO 80000-3), the
    comfort label from a_w (ISO 2631-1 Annex C), DLC on tyre rows only."""
    r = ride(model, "rough-runway", 60, frequencies=SMALL)
    df = r.to_pandas()
    assert len(df) == len(r.specs)
    assert list(df["quantity"]) == [o.quantity for o in r.specs]
    assert list(df["unit"]) == [o.unit for o in r.specs]
    cab = df[(df["quantity"] == ACCELERATION) & (df["location"] == "cab")].iloc[0]
    aw = r.weighted_rms("cab")
    assert cab["weighted_rms"] == aw and cab["weighted_rms_g"] == pytest.approx(aw / 9.80665, rel=1e-15)
    assert cab["rms"] == r.rms("cab") and cab["rms_g"] == pytest.approx(r.rms("cab") / 9.80665, rel=1e-15)
    from truckride.physics.iso2631 import comfort_label
    assert cab["comfort"] == r.comfort("cab") == comfort_label(aw)
    seat = df[(df["quantity"] == ACCELERATION) & (df["location"] == "seat")].iloc[0]
    assert seat["comfort"] == comfort_label(r.weighted_rms("seat")) and seat["weighted_rms"] != aw
    stroke = df[df["quantity"] == STROKE]
    assert stroke["dlc"].isna().all() and stroke["comfort"].isna().all()
    tyre = df[df["quantity"] == TYRE_FORCE].set_index("location")
    assert tyre.loc["drive-2", "dlc"] == pytest.approx(r.dynamic_load_coefficient("drive-2"), rel=1e-15)
    assert tyre.loc["drive-2", "rms"] == pytest.approx(r.tyre_force_rms("drive-2"), rel=1e-15)


def test_band_rms_options(model):
    """Guards band_rms's arguments: a sub-range [1, 10] Hz (its bands, clipped, add up to the
    mean square over the sub-range by adaptive quadrature, 1e-5 as tests/test_survivors.py),
    the Wk weighting at the exact centres (|Wk| from ISO 2631-1 Annex A written out again,
    tests/independent.py), the paper's method on the standard edges (the standard edges do
    not overlap, so its band sum is below the paper edges' one), an unknown method."""
    road = WONG_ROADS["rough-runway"]
    r = ride(model, road, 60)
    sub = r.band_rms(f_min=1.0, f_max=10.0)
    assert sub.index.name == "centre_hz"
    centres = sub.index.to_numpy()
    assert centres[0] == pytest.approx(1.0, rel=1e-12) and centres[-1] == pytest.approx(10.0, rel=1e-12)
    assert len(centres) == 11
    expected = independent.mean_square(model, road.csp, road.waviness, 60 / 3.6, independent.unit_row("z_s"),
                                       poly=(0.0, 0.0, 1.0), f_min=1.0, f_max=10.0)
    assert float((sub["seat"] ** 2).sum()) == pytest.approx(expected, rel=1e-5)
    w = r.band_rms("Wk", f_min=1.0, f_max=10.0)
    wk = np.sqrt([independent.wk_magnitude_squared(fc) for fc in centres])
    np.testing.assert_allclose(w["seat"].to_numpy(), sub["seat"].to_numpy() * wk, rtol=1e-12)
    paper = r.band_rms(method="paper")
    standard = r.band_rms(method="paper-standard-edges")
    assert (standard["seat"] ** 2).sum() < 0.9 * (paper["seat"] ** 2).sum()
    exact = r.band_rms()
    assert (standard["seat"] ** 2).sum() == pytest.approx((exact["seat"] ** 2).sum(), rel=0.1)
    err = _error(r.band_rms, method="trapezoid")
    assert err.field == "method" and err.value == "trapezoid" and "paper-standard-edges" in err.allowed


def test_smallest_frequency_grid():
    """Guards the lower limit of panels and order (>= 1, not > 1): one panel of one
    Gauss-Legendre node is a valid grid, its node at the panel's log-midpoint sqrt(f_min f_max)
    and its weight the integral of df / f over the range, ln(f_max / f_min)."""
    g = FrequencyGrid(0.1, 50.0, 1, 1)
    assert g.n == 1
    assert g.f[0] == pytest.approx(math.sqrt(0.1 * 50.0), rel=1e-13)
    assert g.weights[0] / g.f[0] == pytest.approx(math.log(500.0), rel=1e-13)


def test_delays_depend_on_wheelbases_only(model):
    """Guards T_i = (x_i - x_1) / V against a sum or a lost offset (the reference vehicle's steer
    axle sits at x = 0, so only a shifted origin shows it): moving every axle by 0.7 m leaves
    the delays, the direct solve and the evaluator's base response as they were."""
    shifted = RideModel(Vehicle.reference())
    shifted.axle_x = shifted.axle_x + 0.7
    np.testing.assert_allclose(axle_delays(shifted, 20.0), axle_delays(model, 20.0), rtol=0, atol=1e-15)
    np.testing.assert_allclose(axle_delays(model, 20.0), (model.axle_x - model.axle_x[0]) / 20.0, rtol=1e-15)
    np.testing.assert_allclose(direct_transfer(shifted, SMALL.f, 20.0), direct_transfer(model, SMALL.f, 20.0),
                               rtol=1e-12, atol=0)
    # Complex transfer functions, not mean squares: a wrong delay common to every axle only
    # turns their phase, which a PSD does not see.
    np.testing.assert_allclose(RideEvaluator(shifted, SMALL, ELEMENTS).transfer([20.0]),
                               RideEvaluator(model, SMALL, ELEMENTS).transfer([20.0]), rtol=1e-12, atol=0)


@pytest.fixture()
def kernel_calls(monkeypatch):
    """The compiled kernels' factories, spied on: the list of (factory, r) calls made."""
    from truckride.physics import kernel

    calls = []
    real_get, real_gradient = kernel.get, kernel.gradient
    monkeypatch.setattr(kernel, "get", lambda r, n_speed=None: calls.append(("get", r)) or real_get(r, n_speed))
    monkeypatch.setattr(kernel, "gradient", lambda: calls.append(("gradient", None)) or real_gradient())
    return calls


def _design(ev):
    return 0.2 * ev.k0[None], -0.3 * ev.c0[None]


def test_kernel_choice(model, kernel_calls):
    """Guards the choice of path: the compiled kernels by default and with kernel="compiled",
    the NumPy path with kernel="numpy", and no kernel at all without design elements. The two
    paths give the same numbers (tests/test_response.py), so only the calls show which ran."""
    from truckride.physics import kernel as kernels

    if not kernels.available():
        pytest.skip("numba is not installed")
    ev = RideEvaluator(model, SMALL, ELEMENTS)
    dk, dc = _design(ev)
    road = [get_road("smooth-highway")]
    for choice, used in ((None, True), ("compiled", True), ("numpy", False)):
        kernel_calls.clear()
        ev.mean_squares([20.0], road, dk, dc, kernel=choice)
        assert (("get", 3) in kernel_calls) is used, (choice, kernel_calls)
        kernel_calls.clear()
        ev.mean_squares_gradient([20.0], road, dk[0], dc[0], kernel=choice)
        assert (("gradient", None) in kernel_calls) is used, (choice, kernel_calls)
    kernel_calls.clear()
    RideEvaluator(model, SMALL).mean_squares([20.0], road)
    assert kernel_calls == []


def test_kernel_errors(model, monkeypatch):
    """Guards the messages of a missing numba, an unknown weighting of the gradient, and a
    singular design on each path: field, value and rule. The singular cases are forced with
    stand-ins (a kernel that reports design 0 or frequency 0, an inverse that raises), since a
    pivot that rounds to exactly zero cannot be set up from outside."""
    from truckride.physics import kernel

    ev = RideEvaluator(model, SMALL, ELEMENTS)
    dk, dc = _design(ev)
    road = [get_road("smooth-highway")]
    err = _error(ev.mean_squares_gradient, [20.0], road, dk[0], dc[0], "Wx")
    assert err.field == "weighting" and err.value == "Wx" and "Wk" in err.allowed and "Wd" in err.allowed
    want = f"dk={dk[0].tolist()}, dc={dc[0].tolist()}"
    monkeypatch.setattr(kernel, "get", lambda r, n_speed=None: (lambda *args: 0))
    monkeypatch.setattr(kernel, "gradient", lambda: (lambda *args: 0))
    monkeypatch.setattr(kernel, "available", lambda: True)
    for _ in range(2):       # the second call takes the kept compiled call
        err = _error(ev.mean_squares, [20.0], road, dk, dc)
        assert err.field == "dk, dc" and err.value == f"design 0: {want}"
        assert err.allowed == "make the dynamic stiffness singular at a grid frequency"
    err = _error(ev.mean_squares_gradient, [20.0], road, dk[0], dc[0])
    assert err.field == "dk, dc" and err.value == want
    assert err.allowed == f"make the dynamic stiffness singular at {SMALL.f[0]:.4g} Hz"

    def singular(a):
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr(np.linalg, "inv", singular)
    err = _error(ev.mean_squares_gradient, [20.0], road, dk[0], dc[0], kernel="numpy")
    assert err.field == "dk, dc" and err.value == want
    assert err.allowed == "make the dynamic stiffness singular at a grid frequency"
    monkeypatch.setattr(kernel, "available", lambda: False)
    for call in (lambda: ev.mean_squares([20.0], road, dk, dc, kernel="compiled"),
                 lambda: ev.mean_squares_gradient([20.0], road, dk[0], dc[0], kernel="compiled")):
        err = _error(call)
        assert err.field == "kernel" and err.value == "compiled"
        assert err.allowed == "needs numba, which is not installed (pip install numba); use kernel='numpy'"


def test_gradient_road_weights_follow_the_roads(model):
    """Guards the gradient's cache of road weights: a second call on other roads gets their
    weights, not the first call's (as a fresh evaluator computes them)."""
    ev = RideEvaluator(model, SMALL, ELEMENTS)
    dk, dc = _design(ev)
    ev.mean_squares_gradient([20.0, 25.0], [get_road("smooth-highway")] * 2, dk[0], dc[0])
    other = [get_road("rough-runway"), get_road("smooth-highway")]
    again = ev.mean_squares_gradient([20.0, 25.0], other, dk[0], dc[0])
    fresh = RideEvaluator(model, SMALL, ELEMENTS).mean_squares_gradient([20.0, 25.0], other, dk[0], dc[0])
    for a, b in zip(again, fresh):
        np.testing.assert_array_equal(a, b)
    # Without designs, mean_squares evaluates the base vehicle once.
    assert ev.mean_squares([20.0], other[:1])[0].shape == (1, 1, 1, ev.n_outputs)
