"""The truckride command: tables, JSON and one-line errors (truckride.cli)."""
import json
import subprocess
import sys

import pytest

from truckride.cli import main
from truckride.physics.model import RideModel
from truckride.physics.vehicle import Vehicle


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_statics_json_matches_model(capsys):
    code, out, _ = run(capsys, "statics", "--json")
    assert code == 0
    data = json.loads(out)
    loads = {r["axle"]: r["load_N"] for r in data["axle_loads"]}
    expected = RideModel(Vehicle.reference()).statics().axle_loads["load_N"]
    for axle, value in expected.items():
        assert loads[axle] == pytest.approx(value, rel=1e-12)
    assert all(r["satisfied"] for r in data["axle_load_margins"])
    # Both embedded load cases, with heights and pitch; laden is the reference state.
    assert data["reference_state"] == "laden" and set(data["load_cases"]) == {"laden", "unladen"}
    unladen = RideModel(Vehicle.unladen()).statics(reference=Vehicle.reference())
    got = data["load_cases"]["unladen"]
    assert got["heights_m"]["coupling"] == pytest.approx(unladen.heights["coupling"], rel=1e-12)
    assert got["angles_deg"]["trailer_pitch"] == pytest.approx(unladen.angles["trailer_pitch"], rel=1e-12)


def test_statics_and_modes_tables(capsys):
    code, out, _ = run(capsys, "statics")
    assert code == 0 and "drive tandem" in out and "offset_m" in out and "Ride heights" in out
    assert out.count("=== Load case") == 2
    code, out, _ = run(capsys, "modes")
    assert code == 0 and "z_s" in out and out.count("\n") >= 19
    code, out, _ = run(capsys, "modes", "--json")
    assert len(json.loads(out)) == 17


def test_evaluate_json_keys_are_stable(capsys):
    code, out, _ = run(capsys, "evaluate", "--road", "rough-runway", "--speed", "60", "--json")
    assert code == 0
    data = json.loads(out)
    assert set(data) == {"road", "speed_kmh", "frequency_range_hz", "acceleration", "stroke_rms_m", "tyre_force"}
    seat = data["acceleration"]["seat"]
    assert seat["weighted_rms_g"] == pytest.approx(seat["weighted_rms_ms2"] / 9.80665)
    code, out, _ = run(capsys, "evaluate", "--iso8608", "C", "--json")
    assert json.loads(out)["road"]["csp"] == pytest.approx(256e-6 * 0.01)
    code, out, _ = run(capsys, "evaluate", "--csp", "1e-6", "--waviness", "2", "--vehicle", "unladen")
    assert code == 0 and "comfort" in out


@pytest.mark.parametrize("argv,fragment", [
    (["evaluate", "--road", "smoth-highway"], "did you mean 'smooth-highway'"),
    (["evaluate", "--speed", "0"], "speed_kmh"),
    (["evaluate", "--speed", "nan"], "speed_kmh"),
    (["evaluate", "--csp", "1e-6"], "give both"),
    (["statics", "--vehicle", "/no/such/file.toml"], "no such file"),
    (["statics", "--limits", "mars"], "valid names: eu-96-53"),
    (["statics", "--limits", "us-fedral"], "did you mean 'us-federal'"),
])
def test_bad_input_is_one_line(capsys, argv, fragment):
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert fragment in err and err.count("\n") == 1 and "Traceback" not in err


def test_console_script_bad_vehicle_file(tmp_path):
    bad = tmp_path / "v.toml"
    bad.write_text("[seat]\nmass = -1")
    proc = subprocess.run([sys.executable, "-m", "truckride.cli", "statics", "--vehicle", str(bad)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and proc.stderr.startswith("truckride: error:")


def test_parameters_lists_every_dotted_name(capsys):
    code, out, _ = run(capsys, "parameters", "--json")
    rows = json.loads(out)
    v = Vehicle.reference()
    assert [r["name"] for r in rows] == v.parameter_names()
    assert {r["name"]: r["unit"] for r in rows}["cab.rear_mount.damping"] == "N s/m"
    code, out, _ = run(capsys, "parameters", "--vehicle", "unladen")
    assert code == 0 and "component-1.mass" in out


def test_first_use_compile_is_announced(capsys, tmp_path, monkeypatch):
    """A command whose evaluator kernel is not yet compiled on this machine says so on stderr
    before the wait (the solve for r = 1 and one speed, compiled into an empty cache folder),
    and says nothing once numba has cached it there."""
    import numpy as np

    from truckride import cli
    from truckride.physics import kernel_unrolled

    def solve_once(args):
        w, G, P0, d = np.ones(4), np.zeros((2, 1, 1, 4)), np.ones((2, 1, 1, 4)), np.ones((1, 1))
        y = np.empty((2, 1, 1, 1, 4))
        return kernel_unrolled.compiled_module(1, 1).solve(w, *G, *P0, d, d, *y) + 1

    monkeypatch.setenv("TRUCKRIDE_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(cli, "cmd_vehicles", solve_once)
    for first in (True, False):
        monkeypatch.setattr(kernel_unrolled, "_KERNELS", {})
        code, _, err = run(capsys, "vehicles")
        assert code == 0
        announced = "truckride: compiling the evaluator kernel for 1 design elements and 1 speed(s)" in err
        assert announced == first, err
        assert (f"cached in {tmp_path}" in err) == first
