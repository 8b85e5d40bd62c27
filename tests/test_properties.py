"""Property-based invariants (Hypothesis) over random valid vehicles and designs.

Vehicles: every mass, inertia, stiffness and damping of the reference vehicle scaled by a
log-uniform factor in [1/3, 3], the frames' beaming frequencies likewise and their damping
ratios in [0.01, 0.2], the components anywhere on the trailer deck and the seat anywhere
between the cab mounts: all inside the ranges ``Vehicle`` validates (positive values, points
on their bodies), and wide enough to move every mode and load. Designs: points of the
problem's own bounds (0.25 to 4 times the reference).

The number of examples is kept small so that the default run stays quick (about a minute on
two shared cores); ``HYPOTHESIS_PROFILE=explore`` runs 50 times as many, with fresh random
draws. The default profile is derandomised: every run tries the same examples.
"""
import math
import os

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from truckride.problem.design import DesignProblem, Scenario, default_variables
from truckride.search.grid import run_grid
from truckride.physics.model import DOFS, GRAVITY, HEAVE_DOFS, RideModel, body_x
from truckride.physics.response import RideEvaluator, direct_transfer, ride
from truckride.physics.road import custom_road
from truckride.physics.vehicle import Vehicle
# vehicle can take minutes); the explore profile shrinks.
settings.register_profile("default", deadline=None, derandomize=True, database=None,
                          phases=[Phase.explicit, Phase.generate],
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
settings.register_profile("explore", deadline=None, database=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))
#: Examples per property in the default profile (cheap ones, expensive ones).
SCALE = 50 if os.environ.get("HYPOTHESIS_PROFILE") == "explore" else 1
CHEAP, DEAR = 12 * SCALE, 3 * SCALE

REFERENCE_VEHICLE = Vehicle.reference()
SCALED = [n for n in REFERENCE_VEHICLE.parameter_names()
          if n.rsplit(".", 1)[-1] in ("mass", "pitch_inertia", "beaming_mass", "beaming_frequency")
          or n.endswith(("stiffness", "damping"))]
DESIGN_ELEMENTS = ["seat", "cab.front_mount", "cab.rear_mount", "fifth_wheel",
                   "component-1.mount", "component-2.mount"]

factor = st.floats(math.log(1 / 3), math.log(3)).map(math.exp)
unit = st.floats(0.0, 1.0)


@st.composite
def vehicles(draw):
    v = REFERENCE_VEHICLE
    changes = {n: v.get(n) * draw(factor) for n in SCALED}
    for frame in ("tractor_frame", "trailer_frame"):
        changes[f"{frame}.beaming_damping_ratio"] = draw(st.floats(0.01, 0.2))
    deck = v.trailer_frame
    for c in v.components:
        changes[f"{c.name}.x"] = deck.x_front + draw(st.floats(0.05, 0.95)) * deck.length
    front, rear = v.cab.front_mount.x, v.cab.rear_mount.x
    changes["seat.x"] = front + draw(unit) * (rear - front)
    return v.replace(changes)


def _heave_vector():
    return np.array([1.0 if d in HEAVE_DOFS else 0.0 for d in DOFS])


# --------------------------------------------------------------------------- matrices and statics
@settings(max_examples=CHEAP)
@given(vehicles())
def test_mass_spd_stiffness_and_damping_symmetric_psd(vehicle):
    """M symmetric positive definite; K and C symmetric positive semi-definite (Lagrange's
    equations with energy k (d X)^2 / 2 and dissipation c (d X')^2 / 2 give sums of
    k d d^T, c d d^T with k, c >= 0). Tolerance on eigenvalues: 1e-12 of the largest,
    rounding of a 17 x 17 symmetric eigensolver."""
    m = RideModel(vehicle)
    np.testing.assert_array_equal(m.M, m.M.T)
    np.linalg.cholesky(m.M)                                      # raises unless SPD
    for name, A in (("K", m.K), ("C", m.C)):
        np.testing.assert_allclose(A, A.T, rtol=0, atol=1e-12 * np.abs(A).max(), err_msg=name)
        eig = np.linalg.eigvalsh(A)
        assert eig.min() >= -1e-12 * eig.max(), name
    # With tyres on the ground the vehicle is held: K is definite (statics are solvable).
    assert np.linalg.eigvalsh(m.K).min() > 0


@settings(max_examples=CHEAP)
@given(vehicles())
def test_rigid_heave_with_the_road(vehicle):
    """K h = B 1 and C h = A 1 with h = 1 on every vertical DOF: lifting the road and every
    body by the same amount stretches no element, so it costs no force (paper eq. 3)."""
    m = RideModel(vehicle)
    h, one = _heave_vector(), np.ones(len(m.inputs))
    np.testing.assert_allclose(m.K @ h, m.B @ one, rtol=0, atol=1e-10 * np.abs(m.K).max())
    np.testing.assert_allclose(m.C @ h, m.A @ one, rtol=0, atol=1e-10 * np.abs(m.C).max())


@settings(max_examples=CHEAP)
@given(vehicles())
def test_tyre_loads_balance_weight_and_moments(vehicle):
    """Static equilibrium of the whole vehicle: the tyre loads carry the weight, and their
    moment about the steer axle equals the moment of the weights of all bodies (each at its
    CG; beaming carries no net force or moment, phi being orthogonal to heave and pitch).
    Relative tolerance 1e-9: one 17 x 17 solve."""
    m = RideModel(vehicle)
    s = m.statics()
    loads = s.axle_loads["load_N"].to_numpy()
    weight = vehicle.total_mass * GRAVITY
    assert loads.sum() == pytest.approx(weight, rel=1e-9)
    masses = np.array([m.M[DOFS.index(d), DOFS.index(d)] for d in HEAVE_DOFS])
    assert (masses.sum()) == pytest.approx(vehicle.total_mass, rel=1e-12)
    moment = (masses * GRAVITY * body_x(vehicle)).sum()
    assert (loads * s.axle_loads["x"].to_numpy()).sum() == pytest.approx(moment, rel=1e-9)


# --------------------------------------------------------------------------- evaluators
@settings(max_examples=DEAR)
@given(vehicles(), st.lists(st.lists(factor, min_size=12, max_size=12), min_size=1, max_size=3),
       st.floats(5.0, 35.0))
def test_fast_evaluator_equals_direct_solve(vehicle, factors, speed):
    """The Woodbury design path (RideEvaluator.transfer) equals a direct 17 x 17 solve of the
    vehicle rebuilt with the new k and c, at every output and frequency, to 1e-10 of the
    largest |H| (the update is exact; rounding of two solves)."""
    model = RideModel(vehicle)
    ev = RideEvaluator(model, design_elements=DESIGN_ELEMENTS)
    f = np.asarray(factors)
    k, c = ev.k0 * f[:, :6], ev.c0 * f[:, 6:]
    H = ev.transfer([speed], *ev.absolute_to_delta(k, c))
    table = model.table
    for d in range(len(f)):
        changes = {}
        for j, name in enumerate(DESIGN_ELEMENTS):
            e = table.elements[table.index(name)]
            changes[e.stiffness_name], changes[e.damping_name] = k[d, j], c[d, j]
        ref = direct_transfer(RideModel(vehicle.replace(changes)), ev.frequencies.f, speed)
        assert np.abs(H[d, 0] - ref).max() <= 1e-10 * np.abs(ref).max()


@settings(max_examples=CHEAP)
@given(vehicles(), st.floats(-7.0, -2.0), st.floats(1.5, 3.0), st.floats(0.01, 100.0))
def test_every_rms_scales_as_sqrt_csp(vehicle, log_csp, waviness, ratio):
    """Linear model, same waviness N: every RMS (a_w, strokes, tyre forces) scales as
    sqrt(Csp) (docs/physics.md#checks-that-hold-for-any-linear-model). Rounding only: 1e-12."""
    model = RideModel(vehicle)
    a = ride(model, custom_road(10**log_csp, waviness), 60.0)
    b = ride(model, custom_road(ratio * 10**log_csp, waviness), 60.0)
    for o in a.specs:
        assert b.rms(o.location, o.quantity) == pytest.approx(math.sqrt(ratio) * a.rms(o.location, o.quantity),
                                                              rel=1e-12)
    assert b.weighted_rms("seat") == pytest.approx(math.sqrt(ratio) * a.weighted_rms("seat"), rel=1e-12)


NLP_NAMES = ("seat.stiffness", "seat.damping", "cab.rear_mount.stiffness", "fifth_wheel.stiffness")


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@settings(max_examples=DEAR)
@given(vehicles(), st.lists(st.lists(unit, min_size=4, max_size=4), min_size=2, max_size=2))
def test_numpy_margins_equal_casadi_margins(vehicle, units):
    """Every margin and the objective of the CasADi NLP (``RideNLP.evaluate``) equal the
    NumPy evaluator's (``DesignProblem.evaluate``) at random designs of a random vehicle,
    to 1e-8 (margins are relative to their limits; the two paths share grid and element
    table and agree to ~1e-12 in practice)."""
    from truckride.search.nlp import RideNLP
    problem = DesignProblem(default_variables(vehicle, NLP_NAMES), [Scenario("rough-runway", 70.0)],
                            load_cases={"laden": vehicle})
    nlp = RideNLP(problem)
    for u in units:
        x = np.array([v.from_unit(ui) for v, ui in zip(problem.variables, u)])
        ref = problem.evaluate(x)
        got = nlp.casadi_values(x)
        assert got["objective"] == pytest.approx(ref["objective"], rel=1e-8)
        names = sorted(k[len("margin."):] for k in ref if k.startswith("margin."))
        assert sorted(got["margins"].index) == names
        for n in names:
            assert got["margins"][n] == pytest.approx(ref[f"margin.{n}"], rel=1e-8, abs=1e-8), n


# --------------------------------------------------------------------------- grid
GRID_CONFIG = {
    "load_cases": {"laden": "reference"},
    "variables": [
        {"name": "seat.stiffness", "lower": 2000.0, "upper": 32000.0, "scale": "log", "levels": 3},
        {"name": "fifth_wheel.damping", "lower": 4000.0, "upper": 64000.0, "scale": "log", "levels": 4},
    ],
    "scenarios": [{"road": "highway-gravel", "speed_kmh": 80.0, "load_case": "laden", "weight": 1.0}],
}


@pytest.fixture(scope="module")
def grid_reference(tmp_path_factory):
    problem = DesignProblem.from_config(GRID_CONFIG)
    return problem, run_grid(problem, tmp_path_factory.mktemp("ref"), chunk_size=1, progress=False).table


@settings(max_examples=DEAR)
@given(st.integers(1, 12), st.sampled_from([1, 2]))
def test_grid_table_independent_of_chunk_size_and_workers(grid_reference, tmp_path_factory, chunk_size, n_jobs):
    """The 12-design table is the same whatever the chunk size and however many worker
    processes compute it: bit for bit for the workers (each chunk is the same computation
    wherever it runs); to 1e-12 across chunk sizes (a chunk of one design sums in another
    order in the statics, one ulp), or 1e-14 absolute: margins are O(1) fractions of their
    limits, and a margin near zero is the difference of two O(1) numbers, whose ulps 1e-12
    relative to it would not admit."""
    problem, ref = grid_reference
    out = tmp_path_factory.mktemp("grid")
    res = run_grid(problem, out, chunk_size=chunk_size, n_jobs=n_jobs, progress=False)
    assert res.chunks_evaluated == -(-12 // chunk_size)
    pd.testing.assert_frame_equal(res.table, ref, check_exact=False, rtol=1e-12, atol=1e-14)
    if n_jobs == 2:
        seq = run_grid(problem, tmp_path_factory.mktemp("seq"), chunk_size=chunk_size, progress=False)
        pd.testing.assert_frame_equal(res.table, seq.table, check_exact=True)
