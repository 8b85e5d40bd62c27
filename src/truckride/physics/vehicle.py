"""Vehicle parameters of a tractor semi-trailer, in SI units.

The layout is data: 1-4 tractor axles and 1-4 trailer axles (``[[axle]]`` tables, front to
rear, each with ``unit = "tractor"`` or ``"trailer"``), 0-6 payload components on the trailer
frame (``[[component]]``), and a first bending mode per frame that ``bending_mode = false``
switches off. The paper's layout (Walhekar and Burande: 6x4 tractor, two-axle trailer, two
components, both bending modes) is the embedded reference and gives the 17-DOF model.

The vehicle is a tree of frozen dataclasses. Every numeric field carries its unit in the
field metadata (``vehicle.units()`` lists them) and can be reached by a dotted name, e.g.
``"seat.stiffness"``, ``"cab.front_mount.damping"``, ``"steer.tire_stiffness"`` or
``"component-1.x"``; the search layers vary parameters through those names.

Coordinates (see ``data/reference_vehicle.toml``): ``x`` in metres rearward of the steer axle,
pitch positive nose-up, suspension values per axle with left and right lumped.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from truckride.errors import ParameterError, closest, unknown_name_error
_POSITIVE, _NONNEGATIVE, _POSITION, _RATIO = "positive", "nonnegative", "position", "ratio"
#: A true/false field (not a numeric parameter: not in ``parameter_names``).
_FLAG = "flag"


def _f(unit: str, kind: str, doc: str):
    """A numeric dataclass field with its unit, validation kind and meaning."""
    return field(metadata={"unit": unit, "kind": kind, "doc": doc})


def _levelled(doc: str = "height-levelled (air spring with a levelling valve): holds its design "
                          "length in every load case and for every stiffness"):
    """A levelling flag, false unless the file says otherwise."""
    return field(default=False, metadata={"unit": "", "kind": _FLAG, "doc": doc})


def _travel(which: str, element: str):
    """Travel from the design position to an end stop (m)."""
    direction = "the bump stop (compression)" if which == "bump" else "the rebound stop (extension)"
    return _f("m", _POSITIVE, f"{element} travel from its design position to {direction}")


@dataclass(frozen=True)
class Seat:
    """Driver seat suspension, between the seat mass and the cab floor."""

    mass: float = _f("kg", _POSITIVE, "seat frame plus the driver's share carried by it")
    stiffness: float = _f("N/m", _POSITIVE, "seat suspension stiffness")
    damping: float = _f("N s/m", _NONNEGATIVE, "seat suspension damping")
    x: float = _f("m", _POSITION, "seat position")
    bump_travel: float = _travel("bump", "seat suspension")
    rebound_travel: float = _travel("rebound", "seat suspension")
    levelled: bool = _levelled()


@dataclass(frozen=True)
class Mount:
    """A spring/damper mount between two bodies at one longitudinal position."""

    x: float = _f("m", _POSITION, "mount position")
    stiffness: float = _f("N/m", _POSITIVE, "mount stiffness")
    damping: float = _f("N s/m", _NONNEGATIVE, "mount damping")
    bump_travel: float = _travel("bump", "mount")
    rebound_travel: float = _travel("rebound", "mount")
    levelled: bool = _levelled()


@dataclass(frozen=True)
class Cab:
    """Cab body on a front and a rear mount on the tractor frame."""

    mass: float = _f("kg", _POSITIVE, "cab mass")
    pitch_inertia: float = _f("kg m^2", _POSITIVE, "cab pitch inertia about its CG")
    x_cg: float = _f("m", _POSITION, "cab centre of gravity")
    front_mount: Mount = field(metadata={"kind": "table"})
    rear_mount: Mount = field(metadata={"kind": "table"})


@dataclass(frozen=True)
class Engine:
    """Engine and gearbox as one lumped mass on the tractor frame."""

    mass: float = _f("kg", _POSITIVE, "engine and gearbox mass")
    x: float = _f("m", _POSITION, "engine position")
    mount_stiffness: float = _f("N/m", _POSITIVE, "engine mount stiffness")
    mount_damping: float = _f("N s/m", _NONNEGATIVE, "engine mount damping")
    mount_bump_travel: float = _travel("bump", "engine mount")
    mount_rebound_travel: float = _travel("rebound", "engine mount")


@dataclass(frozen=True)
class Frame:
    """A frame with rigid heave and pitch and its first free-free bending (beaming) mode."""

    mass: float = _f("kg", _POSITIVE, "sprung mass carried as the rigid frame")
    pitch_inertia: float = _f("kg m^2", _POSITIVE, "pitch inertia about the CG")
    x_cg: float = _f("m", _POSITION, "centre of gravity")
    x_front: float = _f("m", _POSITION, "front end of the frame")
    length: float = _f("m", _POSITIVE, "frame length")
    beaming_mass: float = _f("kg", _POSITIVE, "modal mass of the first bending mode (phi^2 integrates to L)")
    beaming_frequency: float = _f("Hz", _POSITIVE, "first free-free bending frequency")
    beaming_damping_ratio: float = _f("1", _RATIO, "modal damping ratio of the bending mode")
    bending_mode: bool = field(default=True, metadata={
        "unit": "", "kind": _FLAG, "doc": "model the first free-free bending mode (a DOF q); false "
                                          "treats the frame as rigid and ignores the beaming_* values"})

    @property
    def x_rear(self) -> float:
        """Rear end of the frame (m)."""
        return self.x_front + self.length


@dataclass(frozen=True)
class FifthWheel:
    """Fifth-wheel suspension between the tractor frame and the trailer kingpin."""

    x: float = _f("m", _POSITION, "fifth-wheel (kingpin) position")
    stiffness: float = _f("N/m", _POSITIVE, "fifth-wheel suspension stiffness")
    damping: float = _f("N s/m", _NONNEGATIVE, "fifth-wheel suspension damping")
    bump_travel: float = _travel("bump", "fifth-wheel suspension")
    rebound_travel: float = _travel("rebound", "fifth-wheel suspension")
    levelled: bool = _levelled()


@dataclass(frozen=True)
class Axle:
    """An axle: unsprung mass on its suspension, on the road through its tyres."""

    name: str = field(metadata={"kind": "name"})
    x: float = _f("m", _POSITION, "axle position")
    mass: float = _f("kg", _POSITIVE, "unsprung mass: axle, wheels and tyres")
    suspension_stiffness: float = _f("N/m", _POSITIVE, "suspension stiffness, both sides")
    suspension_damping: float = _f("N s/m", _NONNEGATIVE, "suspension damping, both sides")
    tire_stiffness: float = _f("N/m", _POSITIVE, "tyre vertical stiffness, all tyres of the axle")
    tire_damping: float = _f("N s/m", _NONNEGATIVE, "tyre damping, all tyres of the axle")
    suspension_bump_travel: float = _travel("bump", "axle suspension")
    suspension_rebound_travel: float = _travel("rebound", "axle suspension")
    suspension_levelled: bool = _levelled(
        "air suspension with a levelling valve: the levelled axles of one frame share one valve, so "
        "their mean length stays at the design length and they carry equal loads")
    unit: str | None = field(default=None, metadata={
        "kind": "unit", "doc": "the frame the axle hangs from, 'tractor' or 'trailer'; if omitted, "
                               "'tractor' for an axle on the tractor frame (x up to its rear end), "
                               "else 'trailer'"})
    driven: bool | None = field(default=None, metadata={
        "kind": "driven", "doc": "a driving axle (the legal limits differ: Directive 96/53/EC Annex I "
                                 "3.1 and 3.4); if omitted, every tractor axle but the first"})


@dataclass(frozen=True)
class Component:
    """A payload component on its own spring/damper mount on the trailer frame."""

    name: str = field(metadata={"kind": "name"})
    mass: float = _f("kg", _POSITIVE, "component mass")
    x: float = _f("m", _POSITION, "component (and mount) position")
    stiffness: float = _f("N/m", _POSITIVE, "mount stiffness")
    damping: float = _f("N s/m", _NONNEGATIVE, "mount damping")
    bump_travel: float = _travel("bump", "component mount")
    rebound_travel: float = _travel("rebound", "component mount")
    levelled: bool = _levelled()


@dataclass(frozen=True)
class Geometry:
    """Design heights above a flat road (m) in the vehicle's reference state.

    The reference state is the vehicle as its file describes it, at rest on a flat road: every
    element at its design position. Heights in any other load case or design follow from the
    static displacements relative to that state (``RideModel.statics``; docs/constraints.md, "Ride
    heights"). Body reference lines are straight between the two stated points.
    """

    coupling: float = _f("m", _POSITIVE, "fifth-wheel plate top (kingpin bearing face), at fifth_wheel.x")
    trailer_deck_front: float = _f("m", _POSITIVE, "trailer deck top at trailer_frame.x_front")
    trailer_deck_rear: float = _f("m", _POSITIVE, "trailer deck top at the trailer frame's rear end")
    tractor_frame_front: float = _f("m", _POSITIVE, "tractor frame rail top at tractor_frame.x_front")
    tractor_frame_rear: float = _f("m", _POSITIVE, "tractor frame rail top at the tractor frame's rear end")
    cab_floor_front: float = _f("m", _POSITIVE, "cab floor at cab.front_mount.x")
    cab_floor_rear: float = _f("m", _POSITIVE, "cab floor at cab.rear_mount.x")
    seat_h_point: float = _f("m", _POSITIVE, "driver H-point (ISO 6549) on the suspended seat")


#: The embedded vehicles: name -> (package data file, what it is). ``Vehicle.load`` takes a name
#: or a file; each file's header documents and cites its values.
EMBEDDED: dict[str, tuple[str, str]] = {
    "reference": ("reference_vehicle.toml",
                  "laden 6x4 tractor, tandem semi-trailer, US 80,000 lb class (the paper's layout)"),
    "unladen": ("unladen_vehicle.toml", "the reference without payload"),
    "eu-4x2-tri": ("eu_4x2_tri_vehicle.toml", "laden EU 4x2 tractor, tri-axle semi-trailer, 40 t class"),
    "eu-4x2-tri-unladen": ("eu_4x2_tri_unladen.toml", "eu-4x2-tri without payload"),
    "eu-6x2-tri": ("eu_6x2_tri_vehicle.toml", "laden EU 6x2 tractor (tag axle), tri-axle semi-trailer"),
    "eu-6x2-tri-unladen": ("eu_6x2_tri_unladen.toml", "eu-6x2-tri without payload"),
}
#: The unladen variant of each laden embedded vehicle.
UNLADEN_VARIANT = {"reference": "unladen", "eu-4x2-tri": "eu-4x2-tri-unladen", "eu-6x2-tri": "eu-6x2-tri-unladen"}


def vehicle_names() -> list[str]:
    """Names of the embedded vehicles (``truckride vehicles`` lists them)."""
    return list(EMBEDDED)


#: Top-level sections of the vehicle in TOML order, with their dataclass.
_SECTIONS: dict[str, type] = {
    "seat": Seat,
    "cab": Cab,
    "engine": Engine,
    "tractor_frame": Frame,
    "fifth_wheel": FifthWheel,
    "trailer_frame": Frame,
    "geometry": Geometry,
}
#: The paper's layout (Walhekar and Burande): a 6x4 tractor, a tandem trailer, two components.
N_TRACTOR_AXLES, N_TRAILER_AXLES, N_COMPONENTS = 3, 2, 2
N_AXLES = N_TRACTOR_AXLES + N_TRAILER_AXLES
#: What a layout may hold: axles per unit (tractor, trailer) and payload components. Four axles
#: cover every tractor and semi-trailer of Directive 96/53/EC Annex I and 23 CFR 658; six
#: components keep a placement MILP small.
MAX_AXLES_PER_UNIT, MAX_COMPONENTS = 4, 6
UNITS = ("tractor", "trailer")


@dataclass(frozen=True)
class Vehicle:
    """A tractor semi-trailer: seat, cab, engine, tractor and trailer frames, axles, components.

    Construct with ``Vehicle.reference()``, ``Vehicle.from_toml(path)`` or
    ``Vehicle.from_dict(data)``; derive variants with ``replace``. Construction validates
    every value and the geometry and raises ``ParameterError`` naming the field.
    """

    seat: Seat
    cab: Cab
    engine: Engine
    tractor_frame: Frame
    fifth_wheel: FifthWheel
    trailer_frame: Frame
    geometry: Geometry
    axles: tuple[Axle, ...]
    components: tuple[Component, ...]
    #: Optional ``[nonlinear]`` table: end stops, damper laws and friction keyed by element name
    #: (parsed and validated by :func:`truckride.physics.nonlinear.parse_nonlinear`); None: all linear.
    nonlinear: dict | None = field(default=None, hash=False)

    def __post_init__(self):
        axles = tuple(self.axles)
        tf = self.tractor_frame
        if isinstance(tf, Frame):          # an axle without a unit: the tractor's if on its frame
            axles = tuple(a if not isinstance(a, Axle) or a.unit is not None else dataclasses.replace(
                a, unit="tractor" if _num(a.x) <= tf.x_rear else "trailer") for a in axles)
        axles = tuple(a if not isinstance(a, Axle) or a.driven is not None
                      else dataclasses.replace(a, driven=_default_driven(axles, i)) for i, a in enumerate(axles))
        object.__setattr__(self, "axles", axles)
        object.__setattr__(self, "components", tuple(self.components))
        _validate(self)
        if self.nonlinear is not None:
            from truckride.physics.nonlinear import validate_table  # the element laws live there
            validate_table(self)

    # ------------------------------------------------------------------ construction
    @classmethod
    def reference(cls) -> Vehicle:
        """The embedded reference vehicle: laden 6x4 tractor and two-axle semi-trailer."""
        text = resources.files("truckride").joinpath("data/reference_vehicle.toml").read_text()
        return cls.from_toml_string(text, source="reference_vehicle.toml")

    @classmethod
    def unladen(cls) -> Vehicle:
        """The reference vehicle without payload (``data/unladen_vehicle.toml`` documents it)."""
        text = resources.files("truckride").joinpath("data/unladen_vehicle.toml").read_text()
        return cls.from_toml_string(text, source="unladen_vehicle.toml")

    @classmethod
    def embedded(cls, name: str) -> Vehicle:
        """An embedded vehicle by name (:data:`EMBEDDED`)."""
        if name not in EMBEDDED:
            raise unknown_name_error("vehicle", name, EMBEDDED)
        text = resources.files("truckride").joinpath(f"data/{EMBEDDED[name][0]}").read_text()
        return cls.from_toml_string(text, source=EMBEDDED[name][0])

    @classmethod
    def load(cls, spec: str | Path, base_dir: str | Path | None = None) -> Vehicle:
        """An embedded vehicle by name, or a vehicle TOML file (relative to ``base_dir``)."""
        if isinstance(spec, str) and spec in EMBEDDED:
            return cls.embedded(spec)
        path = Path(spec)
        if base_dir is not None and not path.is_absolute():
            path = Path(base_dir) / path
        if not path.exists() and isinstance(spec, str) and path.suffix == "" and "/" not in spec:
            raise ParameterError("vehicle", spec, f"is neither an embedded vehicle ({', '.join(EMBEDDED)}) "
                                 f"nor a file{closest(spec, EMBEDDED)}")
        return cls.from_toml(path)

    @classmethod
    def from_toml(cls, path: str | Path) -> Vehicle:
        """Read a vehicle from a TOML file laid out like ``data/reference_vehicle.toml``."""
        path = Path(path)
        if path.is_dir():
            raise ParameterError("vehicle file", str(path), "is a folder, not a file")
        if not path.is_file():
            raise ParameterError("vehicle file", str(path), "no such file")
        data = path.read_bytes()
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ParameterError("vehicle file", str(path), f"is not UTF-8 text (byte 0x{data[exc.start]:02x} "
                                 f"at offset {exc.start}); save it as UTF-8") from None
        return cls.from_toml_string(text, source=str(path))

    @classmethod
    def from_toml_string(cls, text: str, source: str = "<string>") -> Vehicle:
        """Parse a vehicle from TOML text; ``source`` names it in error messages."""
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ParameterError("vehicle file", source, f"is not valid TOML ({exc})") from None
        return cls.from_dict(data)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Vehicle:
        """Build a vehicle from nested dicts (the parsed TOML layout)."""
        if not isinstance(data, dict):
            raise ParameterError("vehicle", type(data).__name__, "must be a table of sections")
        allowed = list(_SECTIONS) + ["axle", "component"]
        for key in data:
            if key not in allowed + ["nonlinear"]:
                raise unknown_name_error("vehicle section", key, allowed + ["nonlinear"])
        for key in allowed:
            if key not in data and key != "component":
                raise ParameterError(key, None, "section is missing")
        data = {**data, "component": data.get("component", [])}
        kwargs = {name: _build(kind, data[name], name) for name, kind in _SECTIONS.items()}
        axles = _build_list(Axle, data["axle"], "axle", 2 * MAX_AXLES_PER_UNIT, minimum=2)
        components = _build_list(Component, data["component"], "component", MAX_COMPONENTS)
        return cls(**kwargs, axles=axles, components=components, nonlinear=data.get("nonlinear"))

    # ------------------------------------------------------------------ output
    def to_dict(self) -> dict[str, Any]:
        """Nested dicts in the TOML layout; ``from_dict(v.to_dict()) == v``."""
        out: dict[str, Any] = {name: dataclasses.asdict(getattr(self, name)) for name in _SECTIONS}
        out["axle"] = [dataclasses.asdict(a) for a in self.axles]
        out["component"] = [dataclasses.asdict(c) for c in self.components]
        if self.nonlinear is not None:
            out["nonlinear"] = copy.deepcopy(self.nonlinear)
        return out

    def to_toml_string(self, header: str = "") -> str:
        """TOML text that reads back to an identical vehicle (floats written by ``repr``)."""
        lines = [f"# {line}".rstrip() for line in header.splitlines()]
        if lines:
            lines.append("")
        for name in _SECTIONS:
            lines.append(f"[{name}]")
            lines += _toml_body(getattr(self, name))
            lines.append("")
        for table, items in (("axle", self.axles), ("component", self.components)):
            for item in items:
                lines.append(f"[[{table}]]")
                if table == "axle":
                    i = self.axles.index(item)
                    lines += _toml_body(item, self._default_unit(item), _default_driven(self.axles, i))
                else:
                    lines += _toml_body(item)
                lines.append("")
        for name, spec in (self.nonlinear or {}).items():
            lines.append(f'[nonlinear."{name}"]')
            lines += [f"{k} = {_toml_value(v)}" for k, v in spec.items()]
            lines.append("")
        return "\n".join(lines)

    def to_toml(self, path: str | Path, header: str = "") -> Path:
        """Write the vehicle to ``path`` as TOML (see ``to_toml_string``); returns the path."""
        path = Path(path)
        from truckride.runlock import write_text_atomic  # never a half-written vehicle file
        write_text_atomic(path, self.to_toml_string(header))
        return path

    # ------------------------------------------------------------------ dotted names
    def parameter_names(self) -> list[str]:
        """Every dotted name of a numeric parameter, in file order."""
        return [name for name, _ in _iter_params(self)]

    def get(self, name: str) -> float:
        """Value of the parameter with dotted ``name``."""
        return self.values([name])[0]

    def values(self, names) -> list[float]:
        """Values of the parameters with dotted ``names``, in that order, from one pass over
        the parameters."""
        params = dict(_iter_params(self))
        for name in names:
            if name not in params:
                raise unknown_name_error("parameter", name, params)
        return [params[name] for name in names]

    def replace(self, changes: dict[str, float]) -> Vehicle:
        """A copy with parameters changed by dotted name, validated like any vehicle.

        Examples
        --------
        >>> v = Vehicle.reference().replace({"seat.stiffness": 6e3, "component-1.x": 7.0})
        """
        names = set(self.parameter_names())
        flags = set(self.flag_names()) | {f"{f}.bending_mode" for f in ("tractor_frame", "trailer_frame")}
        data = self.to_dict()
        for name, value in changes.items():
            if name not in names | flags:
                raise unknown_name_error("parameter", name, names | flags)
            target, key = _locate(data, name)
            if name in flags:
                if not isinstance(value, bool):
                    raise ParameterError(name, value, "must be true or false")
                target[key] = value
            else:
                target[key] = _as_float(name, value)
        return Vehicle.from_dict(data)

    def flag_names(self) -> list[str]:
        """Every dotted name of a levelling flag, in file order (``replace`` also takes the frames'
        ``bending_mode`` switches)."""
        def walk(obj, prefix):
            for f in fields(obj):
                kind = f.metadata.get("kind")
                if kind == "table":
                    yield from walk(getattr(obj, f.name), f"{prefix}.{f.name}")
                elif kind == _FLAG and f.name != "bending_mode":
                    yield f"{prefix}.{f.name}"
        out = []
        for name in _SECTIONS:
            out += walk(getattr(self, name), name)
        for item in self.axles + self.components:
            out += walk(item, item.name)
        return out

    def units(self) -> dict[str, str]:
        """SI unit of every parameter, keyed by its dotted name (``parameter_names()``)."""
        def walk(obj, prefix):
            for f in fields(obj):
                kind = f.metadata.get("kind")
                if kind == "table":
                    yield from walk(getattr(obj, f.name), f"{prefix}.{f.name}")
                elif kind not in ("name", "unit", "driven", _FLAG):
                    yield f"{prefix}.{f.name}", f.metadata["unit"]
        out = {}
        for name in _SECTIONS:
            out.update(walk(getattr(self, name), name))
        for item in self.axles + self.components:
            out.update(walk(item, item.name))
        return out

    # ------------------------------------------------------------------ convenience
    @property
    def tractor_axles(self) -> tuple[Axle, ...]:
        return tuple(a for a in self.axles if a.unit == "tractor")

    @property
    def trailer_axles(self) -> tuple[Axle, ...]:
        return tuple(a for a in self.axles if a.unit == "trailer")

    @property
    def layout(self) -> str:
        """The layout in words, e.g. ``"3+2 axles, 2 components"``."""
        return (f"{len(self.tractor_axles)}+{len(self.trailer_axles)} axles, "
                f"{len(self.components)} component{'s' if len(self.components) != 1 else ''}")

    def _default_unit(self, axle: Axle) -> str:
        return "tractor" if axle.x <= self.tractor_frame.x_rear else "trailer"

    @property
    def total_mass(self) -> float:
        """Sum of every mass of the model (kg); beaming modal masses are not extra mass."""
        return (self.seat.mass + self.cab.mass + self.engine.mass + self.tractor_frame.mass
                + self.trailer_frame.mass + sum(a.mass for a in self.axles)
                + sum(c.mass for c in self.components))


# ---------------------------------------------------------------------- helpers
def _as_float(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name, value, "must be a number")
    return float(value)


def _build(kind: type, table: Any, prefix: str):
    """Build dataclass ``kind`` from a TOML table, rejecting unknown and missing keys."""
    if not isinstance(table, dict):
        raise ParameterError(prefix, table, "must be a table")
    known = [f.name for f in fields(kind)]
    for key in table:
        if key not in known:
            raise ParameterError(f"{prefix}.{key}", table[key],
                                 f"unknown key{closest(key, known)}; valid keys: {', '.join(known)}")
    kwargs = {}
    for f in fields(kind):
        name = f"{prefix}.{f.name}"
        kind_ = f.metadata.get("kind")
        if kind_ == "unit":
            value = table.get(f.name)
            if value is not None and value not in UNITS:
                raise ParameterError(name, value, "must be 'tractor' or 'trailer'")
            kwargs[f.name] = value
            continue
        if kind_ == "driven":
            value = table.get(f.name)
            if value is not None and not isinstance(value, bool):
                raise ParameterError(name, value, "must be true or false")
            kwargs[f.name] = value
            continue
        if kind_ == _FLAG:
            value = table.get(f.name, f.default)
            if not isinstance(value, bool):
                raise ParameterError(name, value, "must be true or false")
            kwargs[f.name] = value
            continue
        if f.name not in table:
            raise ParameterError(name, None, "is missing")
        value = table[f.name]
        if kind_ == "table":
            kwargs[f.name] = _build(Mount, value, name)
        elif kind_ == "name":
            if not isinstance(value, str) or not value.strip():
                raise ParameterError(name, value, "must be a non-empty string")
            kwargs[f.name] = value
        else:
            kwargs[f.name] = _as_float(name, value)
    return kind(**kwargs)


def _build_list(kind: type, items: Any, prefix: str, maximum: int, minimum: int = 0) -> tuple:
    if not isinstance(items, list):
        raise ParameterError(prefix, items, f"must be a list of [[{prefix}]] tables")
    if not minimum <= len(items) <= maximum:
        raise ParameterError(f"number of [[{prefix}]] tables", len(items),
                             f"a vehicle takes {minimum} to {maximum}")
    return tuple(_build(kind, item, f"{prefix}[{i}]") for i, item in enumerate(items))


def _iter_params(v: Vehicle):
    """Yield (dotted name, value) for every numeric parameter."""
    def walk(obj, prefix):
        for f in fields(obj):
            kind = f.metadata.get("kind")
            value = getattr(obj, f.name)
            if kind == "table":
                yield from walk(value, f"{prefix}.{f.name}")
            elif kind not in ("name", "unit", "driven", _FLAG):
                yield f"{prefix}.{f.name}", value
    for name in _SECTIONS:
        yield from walk(getattr(v, name), name)
    for item in v.axles + v.components:
        yield from walk(item, item.name)


def _locate(data: dict, name: str) -> tuple[dict, str]:
    """The dict and key in ``Vehicle.to_dict()`` output that hold dotted ``name``."""
    head, *middle, key = name.split(".")
    if head in data:
        target = data[head]
    else:
        target = next(item for item in data["axle"] + data["component"] if item["name"] == head)
    for part in middle:
        target = target[part]
    return target, key


def _toml_body(obj, default_unit: str | None = None, default_driven: bool | None = None) -> list[str]:
    """TOML lines of one table; settings at their default (an axle's inferred unit, a bending
    mode switched on) are left out, so a file that does not state them reads back the same."""
    lines = []
    for f in fields(obj):
        value = getattr(obj, f.name)
        if f.metadata.get("kind") == "unit" and value in (None, default_unit):
            continue
        if f.metadata.get("kind") == "driven" and (value is None or value == default_driven):
            continue
        if f.name == "bending_mode" and value is True:
            continue
        if f.metadata.get("kind") == "table":
            inner = ", ".join(f"{g.name} = {_toml_value(getattr(value, g.name))}" for g in fields(value))
            lines.append(f"{f.name} = {{ {inner} }}")
        elif isinstance(value, bool):
            lines.append(f"{f.name} = {_toml_value(value)}")
        elif isinstance(value, str):
            lines.append(f'{f.name} = "{value}"')
        else:
            lines.append(f"{f.name} = {value!r}")
    return lines


def _toml_value(v) -> str:
    """A TOML value: numbers by repr, strings quoted, lists and inline tables nested."""
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(float(v)) if isinstance(v, float) else repr(v)


def _check_value(name: str, value: float, kind: str) -> None:
    if not math.isfinite(value):
        raise ParameterError(name, value, "must be a finite number")
    if kind == _POSITIVE and value <= 0:
        raise ParameterError(name, value, "must be > 0")
    if kind == _NONNEGATIVE and value < 0:
        raise ParameterError(name, value, "must be >= 0")
    if kind == _RATIO and not 0 <= value < 1:
        raise ParameterError(name, value, "must be in [0, 1) (an underdamped mode)")


def _default_driven(axles, i: int) -> bool:
    """Every tractor axle but the first (the steer axle) drives, unless the file says otherwise."""
    a = axles[i]
    return a.unit == "tractor" and any(b.unit == "tractor" for b in axles[:i] if isinstance(b, Axle))


def _num(value) -> float:
    """A value for the unit inference, before validation has checked it is a number."""
    return value if isinstance(value, (int, float)) and not isinstance(value, bool) else math.inf


def _check_on(name: str, x: float, lo: float, hi: float, body: str) -> None:
    if not lo <= x <= hi:
        raise ParameterError(name, x, f"must lie on the {body}, between {lo:g} and {hi:g} m")


def _validate(v: Vehicle) -> None:
    """Check every value and the geometry; raise ``ParameterError`` naming the field.

    Long because it is one check per field, in the order the file lists them.
    """
    for section in list(_SECTIONS):
        if not isinstance(getattr(v, section), _SECTIONS[section]):
            raise ParameterError(section, getattr(v, section), f"must be a {_SECTIONS[section].__name__}")
    for i, a in enumerate(v.axles):
        if not isinstance(a, Axle):
            raise ParameterError(f"axle[{i}]", a, "must be an Axle")
        if a.unit not in UNITS:
            raise ParameterError(f"{a.name}.unit", a.unit, "must be 'tractor' or 'trailer'")
    for unit in UNITS:
        n = sum(a.unit == unit for a in v.axles)
        if not 1 <= n <= MAX_AXLES_PER_UNIT:
            raise ParameterError(f"number of {unit} axles", n,
                                 f"a {unit} takes 1 to {MAX_AXLES_PER_UNIT} axles (axle.unit = {unit!r})")
    for a in v.axles:
        if a.driven and a.unit == "trailer":
            raise ParameterError(f"{a.name}.driven", a.driven, "a semi-trailer axle does not drive: must be false")
    if len(v.components) > MAX_COMPONENTS:
        raise ParameterError("number of components", len(v.components), f"a vehicle takes 0 to {MAX_COMPONENTS}")
    for i, c in enumerate(v.components):
        if not isinstance(c, Component):
            raise ParameterError(f"component[{i}]", c, "must be a Component")
    names = [item.name for item in v.axles + v.components]
    for i, name in enumerate(names):
        if name in names[:i] or name in _SECTIONS:
            raise ParameterError("name", name, "axle and component names must be unique "
                                 "and differ from the section names")
        if "." in name:
            raise ParameterError("name", name, "must not contain '.'")

    def walk(obj, prefix):
        for f in fields(obj):
            kind = f.metadata.get("kind")
            if kind == "table":
                walk(getattr(obj, f.name), f"{prefix}.{f.name}")
            elif kind == _FLAG:
                if not isinstance(getattr(obj, f.name), bool):
                    raise ParameterError(f"{prefix}.{f.name}", getattr(obj, f.name), "must be true or false")
            elif kind not in ("name", "unit", "driven"):
                _check_value(f"{prefix}.{f.name}", getattr(obj, f.name), kind)
    for section in _SECTIONS:
        walk(getattr(v, section), section)
    for item in v.axles + v.components:
        walk(item, item.name)

    tf, tr = v.tractor_frame, v.trailer_frame
    xs = [a.x for a in v.axles]
    for i in range(1, len(v.axles)):
        prev, a = v.axles[i - 1], v.axles[i]
        if prev.unit == "trailer" and a.unit == "tractor":
            raise ParameterError(f"{a.name}.unit", a.unit, f"tractor axles come before the trailer's: "
                                 f"{a.name} follows trailer axle {prev.name} in the [[axle]] list")
        if xs[i] == xs[i - 1]:
            raise ParameterError(f"{a.name}.x", xs[i], f"two axles at the same x ({prev.name}.x is "
                                 f"{xs[i - 1]:g} m too): each axle needs its own position")
        if xs[i] < xs[i - 1]:
            raise ParameterError(f"{a.name}.x", xs[i],
                                 f"axles must be in order front to rear: must be > {xs[i - 1]:g} m "
                                 f"({prev.name}.x)")
    for a in v.tractor_axles:
        _check_on(f"{a.name}.x", a.x, tf.x_front, tf.x_rear, "tractor frame")
    for a in v.trailer_axles:
        _check_on(f"{a.name}.x", a.x, tr.x_front, tr.x_rear, "trailer frame")
    for c in v.components:
        _check_on(f"{c.name}.x", c.x, tr.x_front, tr.x_rear, "trailer deck (trailer frame)")
    for m in ("front_mount", "rear_mount"):
        _check_on(f"cab.{m}.x", getattr(v.cab, m).x, tf.x_front, tf.x_rear, "tractor frame")
    if v.cab.rear_mount.x <= v.cab.front_mount.x:
        raise ParameterError("cab.rear_mount.x", v.cab.rear_mount.x,
                             f"must be behind cab.front_mount.x = {v.cab.front_mount.x:g} m")
    _check_on("seat.x", v.seat.x, v.cab.front_mount.x, v.cab.rear_mount.x,
              "cab (between its front and rear mounts)")
    _check_on("cab.x_cg", v.cab.x_cg, v.cab.front_mount.x, v.cab.rear_mount.x,
              "cab (between its front and rear mounts)")
    _check_on("engine.x", v.engine.x, tf.x_front, tf.x_rear, "tractor frame")
    _check_on("fifth_wheel.x", v.fifth_wheel.x, tf.x_front, tf.x_rear, "tractor frame")
    _check_on("fifth_wheel.x", v.fifth_wheel.x, tr.x_front, tr.x_rear, "trailer frame")
    last = v.tractor_axles[-1]
    if v.fifth_wheel.x > last.x:
        raise ParameterError("fifth_wheel.x", v.fifth_wheel.x,
                             f"must not lie behind the last tractor axle ({last.name}.x = {last.x:g} m): "
                             "the kingpin load would lift the steer axle")
    _check_on("tractor_frame.x_cg", tf.x_cg, tf.x_front, tf.x_rear, "tractor frame")
    _check_on("trailer_frame.x_cg", tr.x_cg, tr.x_front, tr.x_rear, "trailer frame")
