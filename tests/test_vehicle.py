"""Vehicle parameters: reference data, TOML round trip, dotted names and validation."""
import math

import pytest

from truckride.errors import ParameterError
from truckride.physics.vehicle import Vehicle


@pytest.fixture(scope="module")
def ref():
    return Vehicle.reference()


def test_reference_matches_shared_file(ref):
    # Values from reference_vehicle.toml (the package-data copy of the shared reference).
    assert ref.seat.stiffness == 8.0e3
    assert ref.cab.front_mount.damping == 6.0e3
    assert [a.name for a in ref.axles] == ["steer", "drive-1", "drive-2", "trailer-1", "trailer-2"]
    assert ref.components[1].x == 13.0
    assert ref.total_mass == pytest.approx(35200.0)   # revision 1 of the reference file


def test_toml_round_trip_is_exact(ref, tmp_path):
    path = ref.to_toml(tmp_path / "v.toml", header="round trip")
    back = Vehicle.from_toml(path)
    assert back == ref
    odd = ref.replace({"seat.stiffness": 1 / 3, "trailer-2.x": 16.600000000000001 + 1e-12})
    assert Vehicle.from_toml(odd.to_toml(tmp_path / "odd.toml")) == odd


def test_replace_by_dotted_names(ref):
    v = ref.replace({"seat.stiffness": 6e3, "cab.front_mount.damping": 5e3, "component-1.x": 7.0,
                     "steer.tire_stiffness": 1.8e6})
    assert (v.seat.stiffness, v.cab.front_mount.damping, v.components[0].x) == (6e3, 5e3, 7.0)
    assert v.axles[0].tire_stiffness == 1.8e6
    assert ref.seat.stiffness == 8e3                      # the original is untouched
    names = ref.parameter_names()
    assert "cab.rear_mount.stiffness" in names and "trailer-2.suspension_damping" in names
    assert len(names) == len(set(names))
    for n in names:
        assert ref.get(n) == ref.replace({n: ref.get(n)}).get(n)


def test_units_documented(ref):
    units = ref.units()
    assert set(units) == set(ref.parameter_names())
    assert units["cab.rear_mount.damping"] == "N s/m" and units["component-2.x"] == "m"
    assert units["trailer-1.tire_stiffness"] == "N/m"
    assert units["seat.stiffness"] == "N/m"
    assert units["cab.pitch_inertia"] == "kg m^2"
    assert units["tractor_frame.beaming_frequency"] == "Hz"


@pytest.mark.parametrize("name,value,fragment", [
    ("seat.mass", 0.0, "> 0"),
    ("cab.pitch_inertia", -5.0, "> 0"),
    ("fifth_wheel.stiffness", 0.0, "> 0"),
    ("seat.damping", -1.0, ">= 0"),
    ("steer.tire_stiffness", math.nan, "finite"),
    ("component-2.damping", math.inf, "finite"),
    ("trailer_frame.beaming_damping_ratio", 1.5, "[0, 1)"),
    ("drive-2.x", 3.0, "in order"),
    ("trailer-2.x", 30.0, "trailer frame"),
    ("steer.x", -5.0, "tractor frame"),
    ("component-1.x", 1.0, "trailer frame"),
    ("seat.x", 3.0, "cab"),
    ("cab.rear_mount.x", 9.0, "tractor frame"),
    ("engine.x", 7.0, "tractor frame"),
])
def test_bad_values_name_field_value_and_rule(ref, name, value, fragment):
    with pytest.raises(ParameterError) as err:
        ref.replace({name: value})
    msg = str(err.value)
    assert name in msg and fragment in msg and repr(value) in msg


def test_unknown_parameter_suggests_closest(ref):
    with pytest.raises(ParameterError, match="did you mean 'seat.stiffness'"):
        ref.replace({"seat.stifness": 1e4})
    with pytest.raises(ParameterError, match="must be a number"):
        ref.replace({"seat.stiffness": "soft"})


def test_toml_errors(ref, tmp_path):
    with pytest.raises(ParameterError, match="no such file"):
        Vehicle.from_toml(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[seat\nmass = 1")
    with pytest.raises(ParameterError, match="not valid TOML"):
        Vehicle.from_toml(bad)
    text = ref.to_toml_string().replace("stiffness = 8000.0", "stifness = 8000.0", 1)
    with pytest.raises(ParameterError, match="seat.stifness.*did you mean 'stiffness'"):
        Vehicle.from_toml_string(text)
    text = ref.to_toml_string().replace("[engine]", "[engin]")
    with pytest.raises(ParameterError, match="did you mean 'engine'"):
        Vehicle.from_toml_string(text)
    text = ref.to_toml_string().replace("mass = 100.0\n", "", 1)
    with pytest.raises(ParameterError, match="seat.mass.*missing"):
        Vehicle.from_toml_string(text)
    data = ref.to_dict()
    data["axle"] = data["axle"][:3]          # the trailer's axles gone: a unit without an axle
    with pytest.raises(ParameterError, match="number of trailer axles = 0: a trailer takes 1 to 4"):
        Vehicle.from_dict(data)


def test_values_reads_many_parameters_as_get_reads_one():
    """``values`` (one pass) gives what ``get`` gives name by name, in the order asked, and
    names an unknown parameter like ``get``."""
    ref = Vehicle.reference()
    names = ref.parameter_names()[::-7]
    assert ref.values(names) == [ref.get(n) for n in names]
    with pytest.raises(ParameterError, match="seat.stifness"):
        ref.values(["seat.stiffness", "seat.stifness"])
