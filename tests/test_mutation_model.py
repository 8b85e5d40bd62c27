"""Model modes and statics: the fields no other test reads, checked against a second path.

Written against the mutants that survived ``python studies/mutation.py model``; each test
says which kind of bug it guards against.
"""
import json
import math

import numpy as np
import pytest
import scipy.linalg

from truckride.model import DOFS, GRAVITY, RideModel, cab_point, solve_statics
from truckride.vehicle import Vehicle


@pytest.fixture(scope="module")
def model():
    return RideModel(Vehicle.reference())


def _pencil_eig(model):
    """Eigenpairs of det(lambda^2 M + lambda C + K) = 0 by scipy's QZ on the linearisation
    ([[0, I], [-K, -C]], [[I, 0], [0, M]]) (Tisseur and Meerbergen, SIAM Review 43, 2001):
    another eigensolver and another matrix pair than the model's M^-1 state matrix."""
    n = len(DOFS)
    lam, vec = scipy.linalg.eig(np.block([[np.zeros((n, n)), np.eye(n)], [-model.K, -model.C]]),
                                np.block([[np.eye(n), np.zeros((n, n))], [np.zeros((n, n)), model.M]]))
    return lam, vec[:n]


def test_energy_shares_against_a_second_eigensolver(model):
    """Guards the kinetic-energy shares m_i |phi_i|^2 / sum (the exponent, the normalisation,
    the dominant DOF): each mode's shares from the QZ eigenvectors, which are unique up to a
    complex factor that the shares do not see. Two eigensolvers of a well-conditioned 34 x 34
    problem: 1e-6 (shares of nearly equal modes are the least well determined)."""
    modes = model.modes()
    lam, vec = _pencil_eig(model)
    keep = lam.imag > 0
    lam, vec = lam[keep], vec[:, keep]
    order = np.argsort(np.abs(lam))
    masses = np.diag(model.M)
    for row, i in zip(modes.itertuples(), order):
        energy = masses * np.abs(vec[:, i]) ** 2
        share = energy / energy.sum()
        got = np.array([getattr(row, d) for d in DOFS])
        np.testing.assert_allclose(got, share, atol=1e-6)
        assert row.dominant_dof == DOFS[int(np.argmax(share))]
        assert row.energy_share == pytest.approx(share.max(), abs=1e-6)
    assert modes.index.name == "mode" and list(modes.index) == list(range(1, 18))


def test_overdamped_mode_is_paired(model):
    """Guards the pairing of the two real eigenvalues of an overdamped mode: a seat with
    damping ratio 2 on an otherwise 1e4 times stiffer vehicle is a single-DOF oscillator,
    s^2 + 2 zeta w s + w^2 = 0 with w = sqrt(k / m), zeta = c / (2 sqrt(k m)) (any vibration
    text): one mode at w / 2 pi with zeta = 2 and no damped frequency. Coupling to the stiff
    rest moves it by about 1e-4 (test_model's single-DOF test), hence 1e-3."""
    from test_model import stiff_all_but
    v = Vehicle.reference()
    k, m = v.seat.stiffness, v.seat.mass
    c = 2 * 2.0 * math.sqrt(k * m)
    modes = RideModel(stiff_all_but(v.replace({"seat.damping": c}), {"seat.stiffness"}, 1e4)).modes()
    assert len(modes) == 17 and modes["frequency_hz"].is_monotonic_increasing
    seat = modes[modes["dominant_dof"] == "z_s"]
    assert len(seat) == 1
    assert seat["frequency_hz"].iloc[0] == pytest.approx(math.sqrt(k / m) / (2 * math.pi), rel=1e-3)
    assert seat["damping_ratio"].iloc[0] == pytest.approx(2.0, rel=1e-3)
    assert seat["damped_frequency_hz"].iloc[0] == 0.0
    assert seat["z_s"].iloc[0] > 0.99
    # The other 16 modes are still underdamped and keep a damped frequency.
    assert (modes.drop(seat.index)["damped_frequency_hz"] > 0).all()


def test_statics_fields(model):
    """Guards the Statics fields no other model test reads: the displacement series, the
    kingpin load, the index names, load_kg = load_N / g (their sum is the total mass: the
    tyres carry all the weight), and the plain-Python summary."""
    s = model.statics()
    X, _ = solve_statics(model.table, model.gravity_load())
    assert list(s.displacement.index) == list(DOFS)
    np.testing.assert_allclose(s.displacement.to_numpy(), X, rtol=1e-12, atol=1e-15)
    assert s.elements.index.name == "element" and s.axle_loads.index.name == "axle"
    assert s.axle_loads["load_kg"].sum() == pytest.approx(model.vehicle.total_mass, rel=1e-9)
    assert isinstance(s.kingpin_load_N, float)
    assert s.kingpin_load_N == s.elements.loc["fifth_wheel", "force_N"] > 0
    assert s.total_weight_N == pytest.approx(model.vehicle.total_mass * 9.80665, rel=1e-15)
    d = s.to_dict()
    json.dumps(d)
    assert d["axle_loads"][0]["axle"] == "steer"
    assert d["axle_loads"][0]["load_kg"] == pytest.approx(s.axle_loads.loc["steer", "load_kg"], rel=1e-15)
    assert d["elements"][0]["element"] == s.elements.index[0]
    assert len(d["elements"]) == len(s.elements) and d["kingpin_load_N"] == s.kingpin_load_N
    assert d["total_mass_kg"] == model.vehicle.total_mass
    assert d["heights_m"] == s.heights.to_dict() and d["angles_deg"] == s.angles.to_dict()
    assert s.heights.name == "height_m" and s.angles.name == "angle_deg"
    assert GRAVITY == 9.80665


def test_statics_against_a_reference_model(model):
    """Guards the reference argument of statics (a Vehicle or a RideModel, the same answer; the
    offsets measured from the reference's design positions): the unladen vehicle against the
    laden reference. Its non-levelled elements (seat, cab mounts, tyres...) extend as the load
    comes off, so the offsets differ from those against itself (all zero), and the bump travel
    left is the travel minus the offset, the rebound travel the travel plus it."""
    unladen = RideModel(Vehicle.unladen())
    own = unladen.statics()
    a = unladen.statics(reference=model.vehicle)
    b = unladen.statics(reference=model)
    np.testing.assert_allclose(own.elements["offset_m"], 0.0, atol=1e-12)
    np.testing.assert_allclose(a.elements["offset_m"], b.elements["offset_m"], rtol=0, atol=1e-15)
    np.testing.assert_allclose(a.heights, b.heights, rtol=0, atol=1e-15)
    off = a.elements["offset_m"]
    assert (off.abs() > 1e-4).any()
    t = unladen.table
    finite = np.isfinite(t.bump_travel)
    np.testing.assert_allclose(a.elements["bump_travel_m"][finite], (t.bump_travel - off)[finite], atol=1e-15)
    np.testing.assert_allclose(a.elements["rebound_travel_m"][finite], (t.rebound_travel + off)[finite], atol=1e-15)
    # Offsets against the reference are the extension differences of the two static states
    # (compression positive), for the elements without levelling.
    X_ref, _ = solve_statics(model.table, model.gravity_load())
    X, _ = solve_statics(t, unladen.gravity_load())
    free = ~np.asarray(t.levelled)
    np.testing.assert_allclose(off[free], -(t.D @ X - model.table.D @ X_ref)[free], atol=1e-12)


def test_cab_point_is_the_cab_rigid_body_motion(model):
    """Guards cab_point: a point x of the cab moves z_c - (x - x_cg) theta_c (small rotations,
    nose-up theta positive, x rearward)."""
    v = model.vehicle
    x = v.cab.x_cg + 0.7
    row = cab_point(v, x)
    assert row[DOFS.index("z_c")] == 1.0
    assert row[DOFS.index("theta_c")] == pytest.approx(-0.7, rel=1e-12)
    assert np.count_nonzero(row) == 2
