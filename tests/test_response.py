"""Frequency-domain evaluator (truckride.physics.response): accuracy, cross-checks and errors."""
import math

import numpy as np
import pytest

import independent
from truckride.physics import kernel
from truckride.errors import ParameterError
from truckride.physics.model import DOFS, HEAVE_DOFS, RideModel
from truckride.physics.response import (ACCELERATION, FrequencyGrid, OutputSpec, RideEvaluator, RideResult,
                                        direct_transfer, naive_transfer, output_specs, ride)
from truckride.physics.road import WONG_ROADS, get_road
from truckride.physics.vehicle import Vehicle

SPEED = 60 / 3.6
DESIGN_ELEMENTS = ["seat", "cab.front_mount", "cab.rear_mount", "fifth_wheel",
                   "component-1.mount", "component-2.mount"]


@pytest.fixture(scope="module")
def model():
    return RideModel(Vehicle.reference())


def result_on(model, road, grid):
    return RideResult(model=model, road=road, speed=SPEED, frequencies=grid,
                      H=direct_transfer(model, grid.f, SPEED), specs=output_specs(model))


def test_default_grid_accuracy(model):
    """Default grid a_w within 0.1 % of a 20,000-point reference on every Wong road, at every
    acceleration output, at 60 and 90 km/h (issue requirement; measured 4e-4 at worst)."""
    fine = FrequencyGrid(panels=2500, order=8)          # 20,000 nodes
    roads = list(WONG_ROADS.values())

    def aw(grid):
        return np.sqrt(RideEvaluator(model, grid).mean_squares([60 / 3.6, 90 / 3.6], roads)[1])

    error = np.abs(aw(FrequencyGrid()) / aw(fine) - 1)
    assert error.max() < 1e-3
    # and the same check through RideResult for the paper's locations
    H = {g: direct_transfer(model, g.f, SPEED) for g in (fine, FrequencyGrid())}
    for road in roads:
        a = [RideResult(model=model, road=road, speed=SPEED, frequencies=g, H=H[g],
                        specs=output_specs(model)).weighted_rms("trailer") for g in H]
        assert abs(a[1] / a[0] - 1) < 1e-3


def test_coarse_grid_would_fail(model):
    # The same check can fail: 20 frequencies miss the resonances by far more than 0.1 %.
    road = WONG_ROADS["rough-runway"]
    fine, coarse = FrequencyGrid(panels=2500, order=8), FrequencyGrid(panels=5, order=4)
    aw = [result_on(model, road, g).weighted_rms("seat") for g in (fine, coarse)]
    assert abs(aw[1] / aw[0] - 1) > 1e-3


def test_quadrature_integrates_power_laws():
    g = FrequencyGrid()
    exact = (g.f_max**-1 - g.f_min**-1) / -1.0          # integral of f^-2
    assert g.weights @ g.f**-2.0 == pytest.approx(exact, rel=1e-12)
    assert g.weights.sum() == pytest.approx(g.f_max - g.f_min, rel=1e-12)


def test_naive_loop_equals_batched_solve(model):
    f = np.geomspace(0.1, 50, 37)
    np.testing.assert_allclose(naive_transfer(model, f, SPEED), direct_transfer(model, f, SPEED),
                               rtol=1e-10, atol=1e-12)


def test_evaluator_equals_python_control_state_space(model):
    """The evaluator's transfer functions against python-control's frequency response of the
    same vehicle in first-order state-space form (``studies/benchmark_evaluator.py``'s
    ``control_transfer_factory``: x' = v + M^-1 A u, v' = M^-1 (-K x - C v + (B - C M^-1 A) u)),
    an independent path through M^-1 and a 34-state system. Measured agreement 7e-15 of the
    largest entry; tolerance 1e-11, room for the two paths' rounding through M^-1 (cond(M)
    about 4e3) on other BLAS builds."""
    pytest.importorskip("control")
    from conftest import load_study
    bench = load_study("benchmark_evaluator")
    specs = output_specs(model)
    transfer, _ = bench.control_transfer_factory(model, specs)
    ev = RideEvaluator(model, design_elements=DESIGN_ELEMENTS)
    for speed in (SPEED, 90 / 3.6):
        ours = ev.transfer([speed])[0, 0]
        ref = transfer(ev.frequencies.f, speed)
        assert ours.shape == ref.shape
        assert np.abs(ours - ref).max() <= 1e-11 * np.abs(ref).max()


def test_woodbury_update_equals_rebuilt_model(model):
    """The fast design path equals a direct solve of the vehicle with the new k and c."""
    ev = RideEvaluator(model, design_elements=DESIGN_ELEMENTS)
    rng = np.random.default_rng(7)
    k = ev.k0 * np.exp(rng.uniform(-1.5, 1.5, (3, len(DESIGN_ELEMENTS))))
    c = ev.c0 * np.exp(rng.uniform(-1.5, 1.5, (3, len(DESIGN_ELEMENTS))))
    H = ev.transfer([10.0, 25.0], *ev.absolute_to_delta(k, c))
    table = model.table
    for d in range(3):
        changes = {}
        for j, name in enumerate(DESIGN_ELEMENTS):
            e = table.elements[table.index(name)]
            changes[e.stiffness_name], changes[e.damping_name] = k[d, j], c[d, j]
        rebuilt = RideModel(model.vehicle.replace(changes))
        for si, speed in enumerate((10.0, 25.0)):
            ref = direct_transfer(rebuilt, ev.frequencies.f, speed)
            assert np.abs(H[d, si] - ref).max() <= 1e-10 * np.abs(ref).max()


def test_evaluator_mean_squares_match_ride_result(model):
    ev = RideEvaluator(model, design_elements=DESIGN_ELEMENTS)
    road = get_road("highway-gravel")
    ms, msw = ev.mean_squares([SPEED], [road])
    r = ride(model, road, 60)
    for j, loc in enumerate(ev.acceleration_labels):
        assert math.sqrt(msw[0, 0, 0, j]) == pytest.approx(r.weighted_rms(loc), rel=1e-12)
    for j, o in enumerate(ev.specs):
        assert math.sqrt(ms[0, 0, 0, j]) == pytest.approx(r.rms(o.location, o.quantity), rel=1e-12)


def test_rms_scales_with_sqrt_csp(model):
    # Linear model: same N -> every RMS scales as sqrt(Csp) (docs/physics.md#checks-that-hold-for-any-linear-model).
    # That holds for any linear model, so one end is anchored to an independent computation
    # (tests/independent.py; default-grid accuracy 4e-4, test_default_grid_accuracy).
    a, b = ride(model, "rough-runway", 60), ride(model, "smooth-highway", 60)
    road = WONG_ROADS["rough-runway"]
    assert a.weighted_rms("seat") == pytest.approx(independent.seat_aw(model, road.csp, road.waviness, SPEED),
                                                   rel=1e-3)
    ratio = math.sqrt(WONG_ROADS["rough-runway"].csp / WONG_ROADS["smooth-highway"].csp)
    assert a.weighted_rms("seat") / b.weighted_rms("seat") == pytest.approx(ratio, rel=1e-12)
    assert a.stroke_rms("fifth_wheel") / b.stroke_rms("fifth_wheel") == pytest.approx(ratio, rel=1e-12)


def test_low_frequency_limit_everything_follows_the_road(model):
    # At f -> 0 the delays vanish and the vehicle heaves with the road: X -> h (K h = B 1).
    f = np.array([1e-4])
    specs = []
    for dof in DOFS:
        row = np.zeros(17)
        row[DOFS.index(dof)] = 1.0
        specs.append(OutputSpec("displacement", dof, row, np.zeros(5), (1.0, 0.0, 0.0), "m"))
    X = direct_transfer(model, f, SPEED, specs)[0]
    h = np.array([1.0 if d in HEAVE_DOFS else 0.0 for d in DOFS])
    np.testing.assert_allclose(X.real, h, atol=1e-3)


def test_tyre_forces_balance_momentum(model):
    """Newton: the dynamic tyre forces sum to sum(m a) over every body at every frequency.

    Internal forces cancel and the beaming mode carries no net momentum (phi integrates to
    zero), so this checks tyre force, acceleration and delay outputs against each other.
    """
    f = np.geomspace(0.1, 50, 61)
    specs = output_specs(model)
    heave_specs = []
    for dof in HEAVE_DOFS:
        row = np.zeros(17)
        row[DOFS.index(dof)] = 1.0
        heave_specs.append(OutputSpec(ACCELERATION, dof, row, np.zeros(5), (0.0, 0.0, 1.0), "m/s^2"))
    Hh = direct_transfer(model, f, SPEED, heave_specs)
    masses = np.array([model.M[DOFS.index(d), DOFS.index(d)] for d in HEAVE_DOFS])
    momentum = Hh @ masses
    tyre = [i for i, o in enumerate(specs) if o.quantity == "tyre_force"]
    forces = -direct_transfer(model, f, SPEED, specs)[:, tyre].sum(axis=1)   # force on the axles
    np.testing.assert_allclose(forces, momentum, rtol=1e-8, atol=1e-8 * np.abs(momentum).max())


def test_band_rms_sum_and_paper_method(model):
    r = ride(model, "rough-runway", 60)
    exact = r.band_rms()
    # Standard bands tile the range: band mean squares add up to the overall mean square.
    total = float((exact["seat"] ** 2).sum())
    # Both integrate the same PSD by Gauss-Legendre over the same range; they differ by
    # quadrature error only (the default grid is accurate to ~1e-4, test_default_grid_accuracy).
    assert total == pytest.approx(r.rms("seat") ** 2, rel=1e-3)
    paper = r.band_rms(method="paper")
    # The paper's edges (0.89 fc to 1.26 fc) overlap the next band: it overestimates.
    assert (paper["seat"] ** 2).sum() > 1.2 * total
    peak = exact["seat"].idxmax()
    assert 0.5 < peak < 20


def _independent_static_tyre_loads(model):
    """Static tyre loads of the model's statics (levelled elements hold their design length, so
    the loads are not K^-1 f alone); checked here to carry the whole weight."""
    loads = model.statics().axle_loads["load_N"].to_dict()
    assert sum(loads.values()) == pytest.approx(model.vehicle.total_mass * 9.80665, rel=1e-9)
    return loads


def _independent_tyre_force_rms(model, road, speed_kmh, j):
    """RMS dynamic force k_t (z_j - u_j) + c_t (z_j' - u_j') of axle j's tyres, by quadrature."""
    e = [e for e in model.elements if e.kind == "tire"][j]
    ms = independent.mean_square(model, road.csp, road.waviness, speed_kmh / 3.6, independent.unit_row(f"z_{j + 1}"),
                                 -np.eye(5)[j], (e.stiffness, e.damping, 0.0))
    return math.sqrt(ms)


def test_dynamic_load_coefficient(model):
    """DLC = RMS dynamic tyre force / static tyre load (Cebon 1999, ch. 8), the force from the
    independent path above; it agrees to the default grid's accuracy (seen: 6e-5), hence 1e-3."""
    r = ride(model, "smooth-highway", 80)
    road = WONG_ROADS["smooth-highway"]
    static = _independent_static_tyre_loads(model)
    for j, axle in enumerate(static):
        expected = _independent_tyre_force_rms(model, road, 80.0, j) / static[axle]
        assert r.dynamic_load_coefficient(axle) == pytest.approx(expected, rel=1e-3), axle


def test_summary_keys(model):
    """Keys and values of the JSON summary: inputs echoed (Wong's smooth highway, Csp 4.8e-7,
    N 2.1), outputs against the independent paths (default-grid accuracy, 1e-3), the comfort
    label read off ISO 2631-1 Annex C by hand."""
    s = ride(model, "smooth-highway", 60).summary()
    assert set(s) == {"road", "speed_kmh", "frequency_range_hz", "acceleration", "stroke_rms_m", "tyre_force"}
    assert set(s["acceleration"]["seat"]) == {"weighted_rms_ms2", "weighted_rms_g", "rms_ms2", "rms_g", "comfort"}
    assert s["road"] == {"name": "smooth-highway", "csp": 4.8e-7, "waviness": 2.1}
    assert s["speed_kmh"] == pytest.approx(60.0, rel=1e-14) and s["frequency_range_hz"] == [0.1, 50.0]
    road = WONG_ROADS["smooth-highway"]
    seat = s["acceleration"]["seat"]
    aw = independent.seat_aw(model, road.csp, road.waviness, SPEED)
    assert seat["weighted_rms_ms2"] == pytest.approx(aw, rel=1e-3)
    assert seat["weighted_rms_g"] == pytest.approx(aw / 9.80665, rel=1e-3)
    rms = math.sqrt(independent.mean_square(model, road.csp, road.waviness, SPEED, independent.unit_row("z_s"),
                                            poly=(0.0, 0.0, 1.0)))
    assert seat["rms_ms2"] == pytest.approx(rms, rel=1e-3) and seat["rms_g"] == pytest.approx(rms / 9.80665, rel=1e-3)
    assert 0.315 <= aw < 0.5 and seat["comfort"] == "a little uncomfortable"     # Annex C.2.3
    fw = model.table.elements[model.table.index("fifth_wheel")]
    stroke = math.sqrt(independent.mean_square(model, road.csp, road.waviness, SPEED, fw.d))
    assert s["stroke_rms_m"]["fifth_wheel"] == pytest.approx(stroke, rel=1e-3)
    static = _independent_static_tyre_loads(model)
    force = _independent_tyre_force_rms(model, road, 60.0, 0)
    assert s["tyre_force"]["steer"]["rms_N"] == pytest.approx(force, rel=1e-3)
    assert s["tyre_force"]["steer"]["dlc"] == pytest.approx(force / static["steer"], rel=1e-3)


@pytest.mark.parametrize("speed", [0.0, -10.0, math.nan, math.inf])
def test_bad_speed(model, speed):
    with pytest.raises(ParameterError, match="speed_kmh"):
        ride(model, "smooth-highway", speed)


def test_bad_inputs(model):
    with pytest.raises(ParameterError, match="road.*smooth-highway"):
        ride(model, "smooth-higway", 60)
    with pytest.raises(ParameterError, match="f_max.*reversed"):
        FrequencyGrid(50.0, 0.1)
    with pytest.raises(ParameterError, match="f_min"):
        FrequencyGrid(0.0, 50.0)
    r = ride(model, "smooth-highway", 60)
    with pytest.raises(ParameterError, match="acceleration location.*did you mean 'seat'"):
        r.weighted_rms("seet")
    with pytest.raises(ParameterError, match="design element"):
        RideEvaluator(model, design_elements=["seat", "nope"])
    with pytest.raises(ParameterError, match="tyres"):
        RideEvaluator(model, design_elements=["steer.tire"])


def test_grid_accuracy_across_design_space(model):
    """Designs at 1/4-4x the reference k and c (damping ratios down to ~0.015), against an
    8,000-node reference: the default grid keeps the seat within 0.1 % and every location
    within 1 % (measured 0.034 % and 0.40 %); the fine grid every location within 0.1 %
    (measured 0.016 %)."""
    rng = np.random.default_rng(5)
    roads = list(WONG_ROADS.values())
    base = RideEvaluator(model, FrequencyGrid(), DESIGN_ELEMENTS)
    k = base.k0 * np.exp(rng.uniform(np.log(0.25), np.log(4), (20, 6)))
    c = base.c0 * np.exp(rng.uniform(np.log(0.25), np.log(4), (20, 6)))
    dk, dc = base.absolute_to_delta(k, c)

    def aw(grid):
        ev = RideEvaluator(model, grid, DESIGN_ELEMENTS)
        return np.sqrt(ev.mean_squares([60 / 3.6, 90 / 3.6], roads, dk, dc)[1])

    ref = aw(FrequencyGrid(panels=1000, order=8))
    default_error = np.abs(aw(FrequencyGrid()) / ref - 1)
    assert default_error[..., 0].max() < 1e-3          # seat, the default objective
    assert default_error.max() < 1e-2
    assert np.abs(aw(FrequencyGrid.fine()) / ref - 1).max() < 1e-3


def test_frequency_response_of_all_dofs(model):
    from truckride.physics.response import frequency_response
    fr = frequency_response(model, 60.0, FrequencyGrid(0.1, 50.0, 10, 4))
    assert list(fr.columns) == list(DOFS) and fr.index.name == "frequency_hz"
    # Cross-check with the seat acceleration output: acceleration = (j w)^2 x displacement.
    w = 2 * np.pi * fr.index.to_numpy()
    acc = direct_transfer(model, fr.index.to_numpy(), SPEED)[:, 0]
    np.testing.assert_allclose(-(w**2) * fr["z_s"].to_numpy(), acc, rtol=1e-10)
    # Quasi-static end (0.1 Hz): the trailer follows the road in magnitude; its phase lags by
    # about the delay to the trailer axles, w (x_trailer - x_steer) / V ~ 0.4 rad.
    h = fr["z_Tlr"].iloc[0]
    assert abs(abs(h) - 1) < 0.05
    assert -0.6 < np.angle(h) < -0.2
    with pytest.raises(ParameterError, match="quantity"):
        frequency_response(model, 60.0, quantity="jerk")


# ---------------------------------------------------------------- compiled kernel
needs_numba = pytest.mark.skipif(not kernel.available(), reason="numba is not installed")


@needs_numba
@pytest.mark.parametrize("factor", [4.0, 20.0])
@pytest.mark.parametrize("weighting", ["Wk", "Wd"])
@pytest.mark.parametrize("speeds_kmh", [(40, 60, 90), (60, 90)])
def test_compiled_kernel_equals_numpy_path(model, factor, weighting, speeds_kmh):
    """The compiled kernel and the stacked LAPACK solves (the reference) agree to 1e-12 over
    the default design space (k, c at 1/4-4x the reference) and a wider one (1/20-20x); two
    roads in one call, with three speeds (the scratch-array kernel) and two (the unrolled one,
    ``kernel_unrolled.MAX_SPEEDS``). Both are exact to rounding, so any formula slip (a
    missing pivot, a wrong sign of s, a mixed-up road or speed axis) shows far above 1e-12."""
    rng = np.random.default_rng(11)
    ev = RideEvaluator(model, design_elements=DESIGN_ELEMENTS)
    k = ev.k0 * np.exp(rng.uniform(-np.log(factor), np.log(factor), (40, 6)))
    c = ev.c0 * np.exp(rng.uniform(-np.log(factor), np.log(factor), (40, 6)))
    dk, dc = ev.absolute_to_delta(k, c)
    roads = [get_road("smooth-highway"), get_road("rough-runway")]
    speeds = [v / 3.6 for v in speeds_kmh]
    fast = ev.mean_squares(speeds, roads, dk, dc, weighting, kernel="compiled")
    ref = ev.mean_squares(speeds, roads, dk, dc, weighting, kernel="numpy")
    for a, b in zip(fast, ref):
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=0)


@needs_numba
@pytest.mark.parametrize("elements", [["seat"], ["fifth_wheel", "seat"], "all"])
def test_compiled_kernel_any_number_of_elements(model, elements):
    """r = 1, 2 and every non-tyre element (14: suspensions and frame beaming too), in any
    order: the same numbers as the reference path."""
    names = elements if elements != "all" else [
        n for n, kind in zip(model.table.names, model.table.kinds) if kind != "tire"]
    ev = RideEvaluator(model, design_elements=names)
    rng = np.random.default_rng(len(names))
    dk = ev.k0 * (np.exp(rng.uniform(-1.4, 1.4, (7, len(names)))) - 1)
    dc = ev.c0 * (np.exp(rng.uniform(-1.4, 1.4, (7, len(names)))) - 1)
    road = [get_road("highway-gravel")]
    for a, b in zip(ev.mean_squares([25.0], road, dk, dc, kernel="compiled"),
                    ev.mean_squares([25.0], road, dk, dc, kernel="numpy")):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=0)
    # The gradient kernel takes r at run time: the same derivatives as the NumPy path for
    # every r (a derivative's own scale: some elements barely move some outputs).
    roads, speeds = road * 2, [25.0, 15.0]
    for a, b in zip(ev.mean_squares_gradient(speeds, roads, dk[0], dc[0], kernel="compiled"),
                    ev.mean_squares_gradient(speeds, roads, dk[0], dc[0], kernel="numpy")):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12 * np.abs(b).max())


@needs_numba
@pytest.mark.parametrize("path", ["compiled", "loop"])
def test_compiled_kernel_pivots(model, path):
    """A design that zeroes the first diagonal entry of I + Delta G at one grid frequency:
    elimination without row exchanges would divide by (rounding-level) zero there, so only a
    pivoting kernel matches the LAPACK reference. Both compiled kernels: "compiled" is the
    unrolled one here (r = 6, one speed), "loop" the scratch-array one."""
    ev = RideEvaluator(model, design_elements=DESIGN_ELEMENTS)
    f0 = 57
    delta = -1.0 / ev._G[f0, 0, 0]                         # 1 + delta G_00 = 0 at grid node f0
    w0 = 2 * np.pi * ev.frequencies.f[f0]
    dk = np.full((1, 6), 0.0)
    dc = np.full((1, 6), 0.0)
    dk[0, 0], dc[0, 0] = delta.real, delta.imag / w0
    dk[0, 1:] = 0.3 * ev.k0[1:]                           # the other rows non-trivial too
    lhs = np.eye(6) + (dk[0] + 1j * w0 * dc[0])[:, None] * ev._G[f0]
    assert abs(lhs[0, 0]) < 1e-12 * np.abs(lhs).max()
    road = [get_road("smooth-highway")]
    for a, b in zip(ev.mean_squares([SPEED], road, dk, dc, kernel=path),
                    ev.mean_squares([SPEED], road, dk, dc, kernel="numpy")):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=0)
    # The gradient kernel factorises the same matrix and applies the exchanges to W = E A^-1
    # too (in reverse order), so a wrong exchange there shows in the derivatives.
    for a, b in zip(ev.mean_squares_gradient([SPEED], road, dk[0], dc[0], kernel="compiled"),
                    ev.mean_squares_gradient([SPEED], road, dk[0], dc[0], kernel="numpy")):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10 * np.abs(b).max())


@pytest.mark.parametrize("path", ["compiled", "numpy"])
def test_mean_squares_gradient_values_and_central_differences(model, path):
    """``mean_squares_gradient``: its values equal ``mean_squares`` (the same update, 1e-12),
    and its closed-form derivatives equal central differences of ``mean_squares`` itself, an
    independent path. Step h = 1e-5 relative to the reference k or c: truncation error
    ~h^2 ~ 1e-10 and rounding ~1e-16/h ~ 1e-11 relative to the largest derivative of an
    output, so 1e-6 of it is a strict bound that a wrong sign, a missing factor w for the
    damping or a mixed-up element would exceed by orders of magnitude."""
    if path == "compiled" and not kernel.available():
        pytest.skip("numba is not installed")
    ev = RideEvaluator(model, design_elements=DESIGN_ELEMENTS)
    rng = np.random.default_rng(3)
    dk = ev.k0 * (np.exp(rng.uniform(-1.4, 1.4, 6)) - 1)
    dc = ev.c0 * (np.exp(rng.uniform(-1.4, 1.4, 6)) - 1)
    roads = [get_road("smooth-highway"), get_road("smooth-highway"), get_road("iso8608-C")]
    speeds = np.array([60, 90, 60]) / 3.6
    ms, msw, dms, dmsw = ev.mean_squares_gradient(speeds, roads, dk, dc, "Wd", kernel=path)

    def values(dk_, dc_):
        parts = [ev.mean_squares([v], [road], dk_[None], dc_[None], "Wd", kernel="numpy") for v, road in zip(speeds, roads)]
        return np.stack([p[0][0, 0, 0] for p in parts]), np.stack([p[1][0, 0, 0] for p in parts])

    ref_ms, ref_msw = values(dk, dc)
    np.testing.assert_allclose(ms, ref_ms, rtol=1e-12, atol=0)
    np.testing.assert_allclose(msw, ref_msw, rtol=1e-12, atol=0)
    base = np.concatenate([ev.k0, ev.c0])
    for j in range(12):
        step = np.zeros(12)
        step[j] = 1e-5 * base[j]
        up, down = values(dk + step[:6], dc + step[6:]), values(dk - step[:6], dc - step[6:])
        for got, hi, lo in ((dms, up[0], down[0]), (dmsw, up[1], down[1])):
            fd = (hi - lo) / (2 * step[j])
            scale = np.abs(got).max(axis=2)                       # per pair and output
            assert np.all(np.abs(got[:, :, j] - fd) <= 1e-6 * scale), j


def test_mean_squares_gradient_needs_a_road_per_speed(model):
    ev = RideEvaluator(model, design_elements=DESIGN_ELEMENTS)
    with pytest.raises(ParameterError, match="one road per speed") as err:
        ev.mean_squares_gradient([SPEED, 2 * SPEED], [get_road("smooth-highway")], np.zeros(6), np.zeros(6))
    assert err.value.field == "roads" and err.value.value == 1


@needs_numba
def test_compiled_kernel_is_specialised_on_r(model):
    """Each number of design elements has its own compiled kernel (r is a compile-time constant
    there), and a kernel called with designs of another width refuses instead of reading past
    the rows it was compiled for."""
    ev = RideEvaluator(model, design_elements=DESIGN_ELEMENTS)
    k6, k2 = kernel.get(6), kernel.get(2)
    assert k6 is not k2 and kernel.get(6) is k6
    speeds = np.array([SPEED])
    ev._base_response(speeds)
    _, _, (Y0r, Y0i), (P0r, P0i) = ev._memo[speeds.tobytes()]
    q, qw = ev._road_weights_split([get_road("smooth-highway")], speeds, "Wk")
    dk = np.zeros((1, 6))
    with pytest.raises(ValueError, match="design elements"):
        k2(ev._w, *ev._Gri, *ev._Eri, Y0r, Y0i, P0r, P0i, q, qw, ev._acc_col, dk, dk,
           np.empty((1, 1, 1, ev.n_outputs)), np.empty((1, 1, 1, 7)))


@needs_numba
def test_compiled_kernel_for_run_time_r(model, monkeypatch):
    """The kernel shared by r above ``SPECIALISED_MAX`` (r read at run time) gives the
    reference numbers too: forced here onto r = 6, since the reference vehicle has only 14
    non-tyre elements."""
    monkeypatch.setattr(kernel, "SPECIALISED_MAX", 0)
    assert kernel.get(6) is kernel.get(20)
    rng = np.random.default_rng(3)
    ev = RideEvaluator(model, design_elements=DESIGN_ELEMENTS)
    dk = ev.k0 * (np.exp(rng.uniform(-1.4, 1.4, (5, 6))) - 1)
    dc = ev.c0 * (np.exp(rng.uniform(-1.4, 1.4, (5, 6))) - 1)
    roads = [get_road("smooth-highway"), get_road("rough-runway")]
    for a, b in zip(ev.mean_squares([SPEED, 25.0], roads, dk, dc, kernel="compiled"),
                    ev.mean_squares([SPEED, 25.0], roads, dk, dc, kernel="numpy")):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=0)


def test_design_arrays_and_lists_give_the_same_numbers(model):
    """The evaluator's quick acceptance of float64 arrays of the right shape and the general
    conversion of lists give identical results; a wrongly shaped array is still refused."""
    ev = RideEvaluator(model, design_elements=DESIGN_ELEMENTS)
    rng = np.random.default_rng(5)
    dk, dc = ev.k0 * rng.uniform(-0.5, 1, (3, 6)), ev.c0 * rng.uniform(-0.5, 1, (3, 6))
    road = [get_road("smooth-highway")]
    for a, b in zip(ev.mean_squares([SPEED], road, dk, dc), ev.mean_squares([SPEED], road, dk.tolist(), dc.tolist())):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ParameterError, match="dk, dc"):
        ev.mean_squares([SPEED], road, dk[:, :5], dc[:, :5])
    with pytest.raises(ParameterError, match="dk, dc"):
        ev.mean_squares([SPEED], road, dk, dc[:2])


@needs_numba
def test_kept_compiled_calls_follow_their_arguments(model):
    """The compiled calls kept per speeds, roads, weighting and kernel: each call after the first,
    on the same evaluator, gives the NumPy reference of its own arguments (1e-12), whichever of
    them changed and in whichever form the speeds come (list, tuple, array, number)."""
    ev = RideEvaluator(model, design_elements=DESIGN_ELEMENTS)
    rng = np.random.default_rng(7)
    dk, dc = ev.k0 * rng.uniform(-0.5, 1, (2, 6)), ev.c0 * rng.uniform(-0.5, 1, (2, 6))
    smooth, rough = get_road("smooth-highway"), get_road("rough-runway")
    # (speeds, roads, weighting, kernel, whether the numbers are those of the call before)
    calls = [([SPEED], [smooth], "Wk", None, False), ([SPEED], [smooth], "Wk", None, True),
             ([25.0], [smooth], "Wk", None, False), (np.array([SPEED]), [smooth], "Wk", None, False),
             (np.array([25.0]), [smooth], "Wk", None, False), (np.array([25.0], dtype=object), [smooth], "Wk", None, True),
             ((25.0,), [rough], "Wk", None, False),
             ((25.0,), [rough], "Wd", None, False), (25.0, [rough], "Wd", None, True),
             (25, (rough,), "Wd", "loop", True),
             ([SPEED, 25.0], [smooth, rough], "Wk", "compiled", False), ([SPEED], [smooth], "Wk", None, False)]
    last = None
    for speeds, roads, weighting, name, same in calls:
        for design in (slice(0, 1), slice(0, 2), slice(1, 2)):
            got = ev.mean_squares(speeds, roads, dk[design], dc[design], weighting=weighting, kernel=name)
            ref = ev.mean_squares(speeds, roads, dk[design], dc[design], weighting=weighting, kernel="numpy")
            for a, b in zip(got, ref):
                np.testing.assert_allclose(a, b, rtol=1e-12, atol=0)
        if last is not None:
            agree = all(a.shape == b.shape and np.allclose(a, b, rtol=1e-12, atol=0) for a, b in zip(got, last))
            assert agree is same, (speeds, roads, weighting, name)
        last = got


@needs_numba
def test_kept_compiled_call_still_checks_the_design(model):
    """After a compiled call is kept, a design of the wrong shape is still refused by name, and
    lists, a transposed copy and integers give the numbers of the float64 array."""
    ev = RideEvaluator(model, design_elements=DESIGN_ELEMENTS)
    road = [get_road("smooth-highway")]
    dk, dc = np.round(ev.k0 * 0.3)[None], np.round(ev.c0 * -0.2)[None]
    want = ev.mean_squares([SPEED], road, dk, dc)
    for k, c in ((dk.tolist(), dc.tolist()), (np.asfortranarray(np.vstack([dk, dk]).T).T[:1], dc),
                 (dk.astype(int), dc.astype(int)), (dk[0], dc[0])):
        for a, b in zip(ev.mean_squares([SPEED], road, k, c), want):
            np.testing.assert_array_equal(a, b)
    for k, c in ((dk[:, :5], dc[:, :5]), (dk, np.vstack([dc, dc])), (dk.T, dc.T)):
        with pytest.raises(ParameterError, match="dk, dc") as err:
            ev.mean_squares([SPEED], road, k, c)
        assert err.value.value == (np.atleast_2d(k).shape, np.atleast_2d(c).shape)


def test_unknown_kernel(model):
    ev = RideEvaluator(model, design_elements=["seat"])
    with pytest.raises(ParameterError, match="kernel.*compiled"):
        ev.mean_squares([SPEED], [get_road("smooth-highway")], [[1.0]], [[0.0]], kernel="fortran")
    with pytest.raises(ParameterError, match="weighting"):
        ev.mean_squares([SPEED], [get_road("smooth-highway")], [[1.0]], [[0.0]], weighting="Wz")


_CACHE_PROBE = """
import json, sys
import numpy as np
from truckride.physics.model import RideModel
from truckride.physics.response import FrequencyGrid, RideEvaluator
from truckride.physics.road import get_road
from truckride.physics.vehicle import Vehicle
from truckride.physics import kernel
ev = RideEvaluator(RideModel(Vehicle.reference()), FrequencyGrid(0.5, 20.0, 2, 2), ["seat"])
road = [get_road("smooth-highway")]
from truckride.physics import kernel_unrolled
for name in ("compiled", "loop"):
    ev.mean_squares([20.0], road, np.full((1, 1), 100.0), np.zeros((1, 1)), kernel=name)
ev.mean_squares_gradient([20.0], road, np.full(1, 100.0), np.zeros(1), kernel="compiled")
unrolled = kernel_unrolled.compiled_module(1, 1)
print(json.dumps({name: [sum(d.stats.cache_hits.values()), sum(d.stats.cache_misses.values())]
                  for name, d in (("values", kernel.get(1)), ("gradient", kernel.gradient()),
                                  ("unrolled solve", unrolled.solve), ("unrolled outputs", unrolled.outputs))}))
"""


@needs_numba
def test_compiled_kernels_load_from_the_cache_in_a_new_process(tmp_path):
    """A second process loads every kernel from numba's on-disk cache instead of compiling them
    (10-30 s each: every worker, test run and CLI call would pay it). Guards the kernels against
    closure variables that differ between processes (numba keys a cached closure on them: a
    dispatcher there made every process compile anew)."""
    import json
    import os
    import subprocess
    import sys

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path), TRUCKRIDE_CACHE_DIR=str(tmp_path))
    runs = [json.loads(subprocess.run([sys.executable, "-c", _CACHE_PROBE], env=env, check=True,
                                      capture_output=True, text=True).stdout.strip().splitlines()[-1])
            for _ in range(2)]
    for name in ("values", "gradient", "unrolled solve", "unrolled outputs"):
        assert runs[0][name][1] >= 1, (name, runs)        # the first process compiled (a miss)
        assert runs[1][name] == [1, 0], (name, runs)      # the second loaded it: a hit, no miss
