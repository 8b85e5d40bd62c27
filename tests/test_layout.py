"""The vehicle layout as data: the paper's layout unchanged, other layouts, bad layouts.

Reference values: ``tests/data/reference_model.npz`` holds the matrices, modes, a_w and default
design metrics of the embedded laden and unladen vehicles, written by
``tests/data/record_reference_model.py`` at the revision stored in it, before the layout
became data. The generic assembly must reproduce them to 1e-12 relative: the same floating-
point operations in the same order give them bit for bit; 1e-12 leaves room only for a
summation order that differs in the last bits.
"""
from pathlib import Path

import numpy as np
import pytest

from truckride.cli import main
from truckride.errors import ParameterError
from truckride.physics.model import DOFS, RideModel, dof_names
from truckride.physics.response import ride
from truckride.physics.vehicle import Vehicle

DATA = np.load(Path(__file__).resolve().parent / "data" / "reference_model.npz")
VEHICLES = {"laden": Vehicle.reference, "unladen": Vehicle.unladen}


@pytest.mark.parametrize("name", list(VEHICLES))
def test_paper_layout_matrices_and_modes_unchanged(name):
    model = RideModel(VEHICLES[name]())
    assert model.dofs == DOFS and list(model.dofs) == list(DATA[f"{name}.dofs"])
    assert model.table.names == list(DATA[f"{name}.elements"])
    for key in ("M", "K", "C", "A", "B", "D"):
        ref = DATA[f"{name}.{key}"]
        now = model.table.D if key == "D" else getattr(model, key)
        assert now.shape == ref.shape, key
        np.testing.assert_allclose(now, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max(), err_msg=key)
    modes = model.modes()
    np.testing.assert_allclose(modes["frequency_hz"], DATA[f"{name}.frequency_hz"], rtol=1e-12)
    np.testing.assert_allclose(modes["damping_ratio"], DATA[f"{name}.damping_ratio"], rtol=1e-12)


@pytest.mark.parametrize("name", list(VEHICLES))
def test_paper_layout_weighted_rms_unchanged(name):
    model = RideModel(VEHICLES[name]())
    for road, speed in (("smooth-highway", 60.0), ("iso8608-C", 90.0)):
        r = ride(model, road, speed)
        assert r.locations() == list(DATA[f"{name}.aw_locations"])
        np.testing.assert_allclose([r.weighted_rms(loc) for loc in r.locations()],
                                   DATA[f"{name}.aw@{road}@{speed:g}"], rtol=1e-12)


def test_default_design_metrics_unchanged():
    """Every metric column of the default problem keeps its name, and its value at the baseline
    (the linear model, as recorded; the equivalent damping adds c_eq columns and moves the
    dynamic values: tests/test_equivalent.py)."""
    from truckride.problem.design import DesignProblem
    p = DesignProblem(rate_laws="linear")
    metrics = p.evaluate(p.baseline())
    assert list(metrics) == list(DATA["design.names"])
    names = list(DATA["design.numeric_names"])
    now = np.array([float(metrics[n]) for n in names])
    ref = DATA["design.numeric_values"]
    # Margins and RMS values: 1e-12 relative, or 1e-12 absolute for those at zero.
    np.testing.assert_allclose(now, ref, rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------- other layouts
def _axle(name, x, unit=None, mass=800.0):
    out = {"name": name, "x": x, "mass": mass, "suspension_stiffness": 6e5, "suspension_damping": 1.5e4,
           "tire_stiffness": 3.5e6, "tire_damping": 2e3, "suspension_bump_travel": 0.075,
           "suspension_rebound_travel": 0.075}
    return out | ({"unit": unit} if unit else {})


def with_axles(tractor, trailer, components=None, **frames):
    """The reference's dict with other axles (lists of x) and components (list of (mass, x))."""
    data = Vehicle.reference().to_dict()
    data.pop("nonlinear", None)             # its laws name the reference's axles
    data["axle"] = ([_axle(f"t{i + 1}", x, "tractor") for i, x in enumerate(tractor)]
                    + [_axle(f"s{i + 1}", x, "trailer") for i, x in enumerate(trailer)])
    if components is not None:
        base = data["component"][0]
        data["component"] = [base | {"name": f"c{j + 1}", "mass": m, "x": x} for j, (m, x) in enumerate(components)]
    for section, changes in frames.items():
        data[section] = data[section] | changes
    return data


@pytest.mark.parametrize("tractor, trailer, n_comp", [
    ((0.0, 4.2), (14.0, 15.3, 16.6), 2),         # 4x2 + tri-axle
    ((0.0, 3.6, 4.9), (14.0, 15.3, 16.6), 0),    # 6x4 + tri-axle, no components
    ((0.0, 4.2), (16.0,), 1),                    # a single-axle trailer
    ((0.0, 1.4, 3.6, 4.9), (12.0, 13.3, 14.6, 15.9), 6),   # the largest
])
def test_dofs_follow_the_layout(tractor, trailer, n_comp):
    comps = [(500.0, 4.0 + 2.0 * j) for j in range(n_comp)]
    v = Vehicle.from_dict(with_axles(tractor, trailer, comps))
    n_axle = len(tractor) + len(trailer)
    model = RideModel(v)
    assert len(model.dofs) == 10 + n_axle + n_comp
    assert model.dofs[:10] == DOFS[:10]
    assert model.dofs[10:] == tuple(f"z_{i + 1}" for i in range(n_axle)) + tuple(f"z_c{j + 1}" for j in range(n_comp))
    assert model.inputs == tuple(f"z_R{i + 1}" for i in range(n_axle))
    assert model.K.shape == (model.n_dof, model.n_dof) and model.B.shape == (model.n_dof, n_axle)
    # Every tyre rests on its own road input, and the axles hang from the frame of their unit.
    assert [a.unit for a in v.axles] == ["tractor"] * len(tractor) + ["trailer"] * len(trailer)
    s = model.statics()
    np.testing.assert_allclose(s.axle_loads["load_N"].sum(), v.total_mass * 9.80665, rtol=1e-9)


def test_bending_modes_switch_off():
    data = Vehicle.reference().to_dict()
    data["tractor_frame"]["bending_mode"] = False
    v = Vehicle.from_dict(data)
    assert "q_T" not in dof_names(v) and "q_Tlr" in dof_names(v) and len(dof_names(v)) == 16
    assert "tractor_frame.beaming" not in RideModel(v).table.names
    # The setting is a dotted name too, and reads back from the file it writes.
    both = v.replace({"trailer_frame.bending_mode": False})
    assert len(RideModel(both).dofs) == 15
    assert Vehicle.from_toml_string(both.to_toml_string()) == both
    assert "bending_mode" not in Vehicle.reference().to_toml_string()


def test_rigid_trailer_shares_load_like_a_beam_on_supports():
    """With the trailer's bending off and no levelling, a rigid trailer on kingpin and one axle is
    statically determinate: the axle carries the trailer weight's moment about the kingpin."""
    v = Vehicle.from_dict(with_axles((0.0, 4.2), (15.0,), []))
    v = v.replace({"trailer_frame.bending_mode": False, **{n: False for n in v.flag_names()}})
    s = RideModel(v).statics()
    tr, fw = v.trailer_frame, v.fifth_wheel
    # Trailer, its axle's suspension force: lever rule about the kingpin, W (x_cg - x_fw) / (x_a - x_fw).
    expected = tr.mass * 9.80665 * (tr.x_cg - fw.x) / (15.0 - fw.x)
    np.testing.assert_allclose(s.elements.loc["s1.suspension", "force_N"], expected, rtol=1e-6)


# --------------------------------------------------------------------------- bad layouts
def _bad(data):
    with pytest.raises(ParameterError) as info:
        Vehicle.from_dict(data)
    assert "\n" not in str(info.value)
    return str(info.value)


def test_bad_layouts_name_the_field_and_what_is_allowed():
    ref = Vehicle.reference().to_dict()
    assert "number of trailer axles = 0: a trailer takes 1 to 4 axles" in _bad(with_axles((0.0, 3.6), (), []) | {
        "axle": with_axles((0.0, 3.6, 4.9), ())["axle"]})
    assert "number of trailer axles = 0: a trailer takes 1 to 4 axles" in _bad(ref | {"axle": ref["axle"][:3]})
    msg = _bad(with_axles((0.0, 4.2, 6.0), (15.3, 16.6)))
    assert msg.startswith("t3.x = 6.0: must lie on the tractor frame, between -1 and 5.5 m"), msg
    msg = _bad(with_axles((0.0, 4.2), (15.3, 18.0)))
    assert msg.startswith("s2.x = 18.0: must lie on the trailer frame, between 3 and 17.6 m"), msg
    msg = _bad(with_axles((0.0, 4.2, 4.2), (15.3, 16.6)))
    assert msg.startswith("t3.x = 4.2: two axles at the same x"), msg
    msg = _bad(with_axles((0.0, 4.2), (15.3, 16.6), [(500.0, 18.5)]))
    assert msg.startswith("c1.x = 18.5: must lie on the trailer deck"), msg
    msg = _bad(with_axles((0.0, 3.6), (15.3, 16.6), fifth_wheel={"x": 4.2}))
    assert msg.startswith("fifth_wheel.x = 4.2: must not lie behind the last tractor axle (t2.x = 3.6 m)"), msg
    msg = _bad(with_axles((0.0, 1.0, 2.0, 3.0, 4.2), (15.3, 16.6)))
    assert msg.startswith("number of tractor axles = 5: a tractor takes 1 to 4 axles"), msg
    msg = _bad(with_axles((0.0, 4.2), (15.3, 16.6), [(100.0, 4.0 + j) for j in range(7)]))
    assert msg.startswith("number of [[component]] tables = 7: a vehicle takes 0 to 6"), msg
    msg = _bad(with_axles((0.0, 4.2), (15.3, 16.6)) | {"axle": [_axle("a", 0.0, "lorry")] * 2})
    assert "a" in msg and "'tractor' or 'trailer'" in msg


@pytest.mark.parametrize("change, fragment", [
    ({"axle": "trailer-only"}, "number of tractor axles = 0"),
    ({"drive-2.x": 3.6}, "drive-2.x = 3.6: two axles at the same x"),
    ({"trailer-2.x": 18.0}, "trailer-2.x = 18.0: must lie on the trailer frame"),
    ({"component-1.x": 2.0}, "component-1.x = 2.0: must lie on the trailer deck"),
    ({"fifth_wheel.x": 5.0}, "fifth_wheel.x = 5.0: must not lie behind the last tractor axle"),
    ({"axle": "five-tractor"}, "number of tractor axles = 5: a tractor takes 1 to 4 axles"),
])
def test_cli_exits_2_on_a_bad_layout(tmp_path, capsys, change, fragment):
    data = Vehicle.reference().to_dict()
    if change.get("axle") == "trailer-only":
        data["axle"] = [a | {"unit": "trailer", "x": 5.0 + i} for i, a in enumerate(data["axle"])]
    elif change.get("axle") == "five-tractor":
        data["axle"] = [_axle(f"t{i}", 0.9 * i, "tractor") for i in range(5)] + data["axle"][3:]
    else:
        for name, value in change.items():
            head, key = name.split(".")
            target = data[head] if head in data else next(a for a in data["axle"] + data["component"]
                                                          if a["name"] == head)
            target[key] = value
    text = _toml(data)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    code = main(["modes", "--vehicle", str(path)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("truckride: error:") and err.count("\n") == 1 and fragment in err, err


def _toml(data: dict) -> str:
    """TOML text of a vehicle dict that need not be a valid vehicle."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        return repr(v)
    lines = []
    for key, table in data.items():
        if isinstance(table, list):
            for item in table:
                lines.append(f"[[{key}]]")
                lines += [f"{k} = {value(x)}" for k, x in item.items() if x is not None]
        else:
            lines.append(f"[{key}]")
            lines += [f"{k} = {value(x)}" for k, x in table.items()]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- embedded vehicles
from truckride.physics.model import GRAVITY, body_x  # noqa: E402
from truckride.physics.vehicle import EMBEDDED, UNLADEN_VARIANT, vehicle_names  # noqa: E402


@pytest.mark.parametrize("name", vehicle_names())
def test_invariants_on_every_embedded_layout(name):
    """K h = B 1, C h = A 1 (uniform heave with the road), a rigid pitch with the road deflects
    nothing, tyre loads sum to the weight and balance its moment (tests/test_model.py checks the
    same on the paper's layout). Tolerances: round-off relative to the largest matrix entry."""
    model = RideModel(Vehicle.embedded(name))
    h = np.array([1.0 if d in model.heave_dofs else 0.0 for d in model.dofs])
    one = np.ones(len(model.inputs))
    np.testing.assert_allclose(model.K @ h, model.B @ one, rtol=0, atol=1e-12 * np.abs(model.K).max())
    np.testing.assert_allclose(model.C @ h, model.A @ one, rtol=0, atol=1e-12 * np.abs(model.C).max())
    alpha = 0.01
    xcg = dict(zip(model.heave_dofs, body_x(model.vehicle)))
    X = np.array([-xcg[d] * alpha if d in xcg else alpha if d.startswith("theta") else 0.0 for d in model.dofs])
    u = -model.axle_x * alpha
    np.testing.assert_allclose(model.table.D @ X - model.table.R @ u, 0.0, atol=1e-14)
    s = model.statics()
    weight = model.vehicle.total_mass * GRAVITY
    assert abs(s.axle_loads["load_N"].sum() - weight) / weight < 1e-9
    masses = np.array([model.M[model.dofs.index(d), model.dofs.index(d)] for d in model.heave_dofs])
    moment = (masses * GRAVITY * body_x(model.vehicle)).sum()
    assert abs((s.axle_loads["load_N"] * s.axle_loads["x"]).sum() - moment) / abs(moment) < 1e-9
    assert np.linalg.eigvalsh(model.K).min() > 0


def test_embedded_vehicles_documented_and_paired():
    for name, (file, what) in EMBEDDED.items():
        v = Vehicle.embedded(name)
        text = (Path(__file__).resolve().parents[1] / "src" / "truckride" / "data" / file).read_text()
        assert text.startswith("#") and what
        if name.startswith("eu-"):
            assert "96/53/EC" in text          # dimensions and limits cite the Directive
    for laden, unladen in UNLADEN_VARIANT.items():
        a, b = Vehicle.embedded(laden), Vehicle.embedded(unladen)
        assert [x.name for x in a.axles] == [x.name for x in b.axles] and b.total_mass < a.total_mass
        # The unladen file states the laden design heights, so statics take the laden as reference.
        RideModel(b).statics(reference=RideModel(a))
    assert Vehicle.embedded("reference") == Vehicle.reference()
    assert Vehicle.embedded("unladen") == Vehicle.unladen()
    assert [a.name for a in Vehicle.embedded("eu-4x2-tri").axles] == ["steer", "drive-1", "trailer-1",
                                                                      "trailer-2", "trailer-3"]
    assert [a.driven for a in Vehicle.embedded("eu-6x2-tri").axles] == [False, True, False, False, False, False]


def test_vehicle_names_on_the_command_line(capsys):
    assert main(["vehicles"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in vehicle_names())
    assert main(["modes", "--vehicle", "eu-6x2-tri", "--json"]) == 0
    assert "z_6" in capsys.readouterr().out
    assert main(["modes", "--vehicle", "eu-4x2"]) == 2
    err = capsys.readouterr().err
    assert "did you mean 'eu-4x2-tri'" in err and err.count("\n") == 1


@pytest.mark.parametrize("name", ["eu-4x2-tri", "eu-6x2-tri"])
def test_nonlinear_simulation_on_other_layouts(name):
    """The time-domain nonlinear model follows the layout: rest stays at rest, every axle has its
    tyre load, and inactive laws reproduce the linear model through the same integrator."""
    from truckride.physics import nonlinear as nl
    from truckride.physics import profiles as pr
    v = Vehicle.embedded(name)
    flat = pr.EventRoad([pr.Event("half_sine", 50.0, 1e-9, 1.0)], 60.0)
    r = nl.simulate_nonlinear(v, flat, 30.0)
    assert r.signals.filter(like="acceleration:").abs().to_numpy().max() < 1e-5
    assert [c.split(":")[1] for c in r.signals.filter(like="tyre_load:").columns] == [a.name for a in v.axles]
    bump = pr.EventRoad([pr.Event("half_sine", 5.0, 0.05, 3.7)], 60.0)
    laws = {"seat": {"bump_clearance": 5.0, "rebound_clearance": 5.0,
                     "bump_stop": {"kind": "progressive", "stiffness": 1e5}}}
    a = nl.simulate_nonlinear(v, bump, 30.0, laws=laws, tyre_lift_off=False, fs=800.0)
    b = nl.simulate_nonlinear(v, bump, 30.0, linear=True, fs=800.0)
    np.testing.assert_allclose(a.signals["acceleration:seat"], b.signals["acceleration:seat"], rtol=0, atol=1e-9)
    assert np.abs(b.signals["acceleration:seat"]).max() > 0.01     # the bump does move the seat


def test_placement_on_other_layouts():
    """Placement (cvxpy) on a tri-axle layout with four components: every EU check met, the
    reported margins are the exact statics of the placed vehicle, and at least as good as the
    starting positions."""
    from truckride.problem.limits import axle_load_margins, limit_set
    from truckride.search.placement import place_components
    data = Vehicle.embedded("eu-4x2-tri").to_dict()
    base = data["component"][0]
    data["component"] = [base | {"name": f"pallet-{j + 1}", "mass": 1000.0, "x": 2.0 + 3.0 * j} for j in range(4)]
    v = Vehicle.from_dict(data)
    ranges = {f"pallet-{j + 1}": (v.trailer_frame.x_front, v.trailer_frame.x_rear) for j in range(4)}
    res = place_components(v, ranges=ranges, limits="eu-96-53")
    assert res.status == "optimal", res.message
    exact = axle_load_margins(RideModel(res.vehicle).statics().axle_loads, limit_set("eu-96-53").for_vehicle(v))
    np.testing.assert_allclose(res.margins["margin_kg"], exact["margin_kg"], rtol=1e-12)
    before = axle_load_margins(RideModel(v).statics().axle_loads, limit_set("eu-96-53").for_vehicle(v))
    moved = [c for c in res.margins.index if c not in res.fixed_checks]
    assert res.margins.loc[moved, "relative_margin"].min() >= before.loc[moved, "relative_margin"].min() - 1e-9
    assert "trailer tri-axle" in res.margins.index


@pytest.mark.parametrize("name", ["eu-4x2-tri", "eu-6x2-tri"])
def test_searches_on_other_layouts(name):
    """The default design space, the NumPy evaluator (fast Woodbury path against a model rebuilt
    per design), a small grid and a short NLP on each embedded layout."""
    from truckride.problem.design import DesignLimits, DesignProblem, default_variable_names
    from truckride.physics.vehicle import UNLADEN_VARIANT
    lc = {"laden": Vehicle.embedded(name), "unladen": Vehicle.embedded(UNLADEN_VARIANT[name])}
    p = DesignProblem(load_cases=lc, constraints=DesignLimits(axle_limits="eu-96-53"))
    assert [v.name for v in p.variables] == list(default_variable_names(lc["laden"]))
    base = p.evaluate(p.baseline())
    assert base["feasible"], base["binding"]
    X = np.array([p.baseline(), p.baseline() * 1.3])
    assert p.element_rates_only
    fast = p.evaluate_batch(X)
    p._cache["fast"] = False                 # the slow path: a RideModel rebuilt per design
    slow = p.evaluate_batch(X)
    num = [c for c in fast.columns if fast[c].dtype.kind == "f"]
    # The Woodbury update is exact algebra: 1e-9 relative (round-off of the r x r solves).
    np.testing.assert_allclose(fast[num].to_numpy(), slow[num].to_numpy(), rtol=1e-9, atol=1e-12)
