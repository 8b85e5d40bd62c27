"""The vertical ride model: element table, matrices, statics and modes.

Equations of motion (Walhekar and Burande, eq. 3)::

    M X'' + C X' + K X = A U' + B U

with X the DOFs (for the paper's layout, its 17 in the order of eq. 4) and U the road elevation
under each axle (eq. 5). Any layout of :mod:`truckride.physics.vehicle` is built by one generic path,
:class:`Assembly` (bodies, modal beams, spring/damper elements, road inputs at tyres).
The model is assembled from a table of spring/damper elements. Each element joins
two points whose vertical motion is a fixed linear combination of DOFs, so its extension is
``d @ X - u_road`` (``u_road`` only for tyres) with a constant connection vector ``d``.
Its potential energy ``k (d X - u)^2 / 2`` and Rayleigh dissipation ``c (d X' - u')^2 / 2``
give (Lagrange's equations, as in the paper's section II)::

    K = sum_e k_e d_e d_e^T      B[:, i] = sum_{tyres on road i} k_e d_e
    C = sum_e c_e d_e d_e^T      A[:, i] = sum_{tyres on road i} c_e d_e

A point at ``x`` on a frame moves ``z - (x - x_cg) theta + phi(xi) q`` with ``xi`` the
position along the frame: rigid heave and pitch (pitch nose-up positive, x rearward) plus
the first free-free bending mode ``phi`` of a uniform Euler-Bernoulli beam (paper eq. 1;
docs/physics.md#frame-beaming), normalised so that phi^2 integrates to the length. That mode is
orthogonal to rigid heave and pitch, so M is diagonal with the modal mass on q.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pandas as pd

from truckride.errors import ParameterError, unknown_name_error
from truckride.physics.vehicle import Vehicle
GRAVITY = 9.80665

#: The 17 DOFs of the paper's layout in its eq. 4 order (a vehicle's own: ``RideModel.dofs``).
DOFS: tuple[str, ...] = (
    "z_s", "z_c", "theta_c", "z_E", "z_T", "theta_T", "q_T", "z_Tlr", "theta_Tlr", "q_Tlr",
    "z_1", "z_2", "z_3", "z_4", "z_5", "z_c1", "z_c2",
)
N_DOF = len(DOFS)
#: Road inputs of the paper's layout, one under each axle (paper eq. 5).
INPUTS: tuple[str, ...] = ("z_R1", "z_R2", "z_R3", "z_R4", "z_R5")
#: DOFs of the paper's layout that are vertical translations (carry weight); the rest are pitch
#: or beaming.
HEAVE_DOFS = tuple(d for d in DOFS if d.startswith("z_"))

#: First free-free bending mode of a uniform beam: beta L and sigma (Blevins, Formulas for
#: Natural Frequency and Mode Shape, table 8-1; docs/physics.md#frame-beaming).
BETA_L = 4.730040744862704
SIGMA = (np.cosh(BETA_L) - np.cos(BETA_L)) / (np.sinh(BETA_L) - np.sin(BETA_L))


def beam_mode_shape(xi: np.ndarray | float) -> np.ndarray | float:
    """First free-free bending mode phi(xi) at relative position xi = x / L in [0, 1].

    phi = cosh(bx) + cos(bx) - sigma (sinh(bx) + sin(bx)) with bx = beta L xi; 2 at both
    ends, about -1.216 at mid-length, nodes at xi = 0.2242 and 0.7758.
    """
    bx = BETA_L * np.asarray(xi, dtype=float)
    return np.cosh(bx) + np.cos(bx) - SIGMA * (np.sinh(bx) + np.sin(bx))


@dataclass(frozen=True)
class Element:
    """One spring/damper element of the model.

    Attributes
    ----------
    name : str
        E.g. ``"seat"``, ``"cab.front_mount"``, ``"steer.tire"``, ``"trailer_frame.beaming"``.
    kind : str
        One of ``ELEMENT_KINDS``.
    x : float
        Longitudinal position (m).
    d : ndarray, shape (17,)
        Connection vector: extension of the element is ``d @ X - u`` (m).
    road : int or None
        Index of the road input under a tyre, else None.
    stiffness, damping : float
        k (N/m) and c (N s/m).
    stiffness_name, damping_name : str or None
        Dotted vehicle parameter names for k and c (None where derived, e.g. beaming).
    levelled : bool
        Held at its design length in statics by a levelling valve (see :func:`solve_statics`).
    valve : str or None
        Levelling valve the element belongs to; the levelled elements of one valve keep their
        mean length and share the load equally (the axles of one frame share one valve).
    bump_travel, rebound_travel : float
        Travel from the design position to the bump and rebound stops (m); inf for tyres and
        beaming.
    travel_names : tuple of str or None
        Dotted vehicle names of the bump and rebound travel.
    """

    name: str
    kind: str
    x: float
    d: np.ndarray
    road: int | None
    stiffness: float
    damping: float
    stiffness_name: str | None
    damping_name: str | None
    levelled: bool = False
    valve: str | None = None
    bump_travel: float = math.inf
    rebound_travel: float = math.inf
    travel_names: tuple = (None, None)


ELEMENT_KINDS = ("seat", "cab_mount", "engine_mount", "fifth_wheel", "suspension", "tire",
                 "component_mount", "beaming", "spring")


# ---------------------------------------------------------------------- generic assembly
@dataclass(frozen=True)
class Body:
    """A body of an :class:`Assembly`: its DOF names and where its points are.

    A point at ``x`` moves ``z - (x - x_cg) theta + phi((x - x_front) / length) q``: heave, pitch
    (nose-up positive, x rearward) if ``theta`` is set, and the first free-free bending mode
    ``phi`` (:func:`beam_mode_shape`) if ``q`` is set. A point mass has neither.
    """

    name: str
    z: str
    x_cg: float
    theta: str | None = None
    q: str | None = None
    x_front: float = 0.0
    length: float = 1.0

    def point(self, x: float) -> dict[str, float]:
        """Vertical motion of the point at ``x`` as DOF coefficients."""
        terms = {self.z: 1.0}
        if self.theta is not None:
            terms[self.theta] = -(x - self.x_cg)
        if self.q is not None:
            terms[self.q] = beam_mode_shape((x - self.x_front) / self.length)
        return terms


class Assembly:
    """Rigid bodies, modal beams and spring/damper elements, with road inputs at tyres.

    The one assembly path of the toolkit: the truck builder (:func:`build_assembly`) and the
    validation cases (a quarter car, a half car) are all made with it. DOFs are numbered in the
    order their bodies are added; an element joins two points (``terms`` minus ``other``, DOF
    coefficients from :meth:`Body.point`) and, for a tyre, the road input under it.

    Examples
    --------
    A quarter car (sprung mass on a suspension on an unsprung mass on a tyre):

    >>> a = Assembly()
    >>> body = a.add_body("body", "z_s", 400.0, x_cg=0.0)
    >>> wheel = a.add_body("wheel", "z_u", 40.0, x_cg=0.0)
    >>> road = a.add_input("z_R1", x=0.0, axle="wheel")
    >>> a.add_element("suspension", "suspension", 0.0, body.point(0.0), 2e4, 1.5e3, other=wheel.point(0.0))
    >>> a.add_element("wheel.tire", "tire", 0.0, wheel.point(0.0), 2e5, 0.0, road=road)
    >>> model = RideModel.from_assembly(a, accelerations={"body": "z_s"})
    """

    def __init__(self):
        self.dofs: list[str] = []
        self._index: dict[str, int] = {}
        self.masses: list[float] = []
        #: Heave DOFs (carry weight) with the x of their body's CG.
        self.heave: dict[str, float] = {}
        self.bodies: dict[str, Body] = {}
        self.inputs: list[str] = []
        self.input_x: list[float] = []
        self.input_axle: list[str] = []
        self._elements: list[tuple] = []

    def _dof(self, name: str, mass: float) -> None:
        if name in self.dofs:
            raise ParameterError("dof", name, "is already a DOF of the assembly; DOF names must be unique")
        if not (math.isfinite(mass) and mass > 0):
            raise ParameterError(f"{name} mass", mass, "must be a finite mass or inertia > 0")
        self._index[name] = len(self.dofs)
        self.dofs.append(name)
        self.masses.append(float(mass))

    def add_body(self, name: str, z: str, mass: float, x_cg: float, theta: str | None = None,
                 pitch_inertia: float | None = None, q: str | None = None, modal_mass: float | None = None,
                 x_front: float = 0.0, length: float = 1.0) -> Body:
        """Add a body: a point mass (``z``), a rigid body (``theta`` too) or a frame with its first
        bending mode (``q`` too, modal mass normalised so that phi^2 integrates to the length)."""
        self._dof(z, mass)
        self.heave[z] = float(x_cg)
        if theta is not None:
            self._dof(theta, pitch_inertia)
        if q is not None:
            self._dof(q, modal_mass)
        body = Body(name, z, float(x_cg), theta, q, float(x_front), float(length))
        self.bodies[name] = body
        return body

    def add_input(self, name: str, x: float, axle: str) -> int:
        """Add a road input at ``x`` (m) under ``axle``; returns its index."""
        self.inputs.append(name)
        self.input_x.append(float(x))
        self.input_axle.append(axle)
        return len(self.inputs) - 1

    def add_element(self, name: str, kind: str, x: float, terms: dict, stiffness: float, damping: float,
                    stiffness_name: str | None = None, damping_name: str | None = None, other: dict | None = None,
                    road: int | None = None, **extra) -> None:
        """Add a spring/damper whose extension is ``terms X - other X - u_road``.

        ``extra`` takes the travel and levelling fields of :class:`Element`.
        """
        self._elements.append((name, kind, float(x), dict(terms), dict(other or {}), road, float(stiffness),
                               float(damping), stiffness_name, damping_name, extra))

    def add_modal(self, body: Body, frequency_hz: float, damping_ratio: float, modal_mass: float) -> None:
        """The bending mode's own stiffness and damping, as an element on ``q``.

        Modal stiffness and damping of a single-DOF mode: k = m w^2, c = 2 zeta m w.
        """
        omega = 2 * np.pi * frequency_hz
        self.add_element(f"{body.name}.beaming", "beaming", body.x_front + body.length / 2, {body.q: 1.0},
                         modal_mass * omega**2, 2 * damping_ratio * modal_mass * omega)

    def row(self, terms: dict) -> np.ndarray:
        """DOF coefficients as a row over :attr:`dofs`."""
        out = np.zeros(len(self.dofs))
        for dof, coef in terms.items():
            out[self._index[dof]] += coef
        return out

    def elements(self) -> list[Element]:
        """The element table, connection vectors over the final DOF list."""
        out = []
        for name, kind, x, terms, other, road, k, c, kn, cn, extra in self._elements:
            d = self.row(terms)
            for dof, coef in other.items():
                d[self._index[dof]] -= coef
            out.append(Element(name, kind, x, d, road, k, c, kn, cn, **extra))
        return out

    def mass_matrix(self) -> np.ndarray:
        """Diagonal mass matrix (kg, kg m^2 on pitch, modal mass on bending)."""
        return np.diag(np.asarray(self.masses, dtype=float))


def dof_names(vehicle: Vehicle) -> tuple[str, ...]:
    """The DOFs of a vehicle's layout, in the paper's eq. 4 order generalised.

    Seat, cab (heave, pitch), engine, tractor frame (heave, pitch, bending), trailer frame (heave,
    pitch, bending), axles z_1..z_n front to rear, components z_c1..z_cm. A frame whose bending
    mode is off has no q. The paper's layout gives exactly :data:`DOFS`.
    """
    return tuple(build_assembly(vehicle).dofs)


def build_assembly(vehicle: Vehicle) -> Assembly:
    """The truck as an :class:`Assembly`: bodies, road inputs and elements of ``vehicle``."""
    v = vehicle
    a = Assembly()
    seat = a.add_body("seat", "z_s", v.seat.mass, v.seat.x)
    cab = a.add_body("cab", "z_c", v.cab.mass, v.cab.x_cg, "theta_c", v.cab.pitch_inertia)
    engine = a.add_body("engine", "z_E", v.engine.mass, v.engine.x)
    frames = {}
    for frame_name, suffix in (("tractor_frame", "T"), ("trailer_frame", "Tlr")):
        f = getattr(v, frame_name)
        bend = f.bending_mode
        frames[frame_name] = a.add_body(frame_name, f"z_{suffix}", f.mass, f.x_cg, f"theta_{suffix}",
                                        f.pitch_inertia, f"q_{suffix}" if bend else None,
                                        f.beaming_mass if bend else None, f.x_front, f.length)
    tractor, trailer = frames["tractor_frame"], frames["trailer_frame"]
    wheels = [a.add_body(ax.name, f"z_{i + 1}", ax.mass, ax.x) for i, ax in enumerate(v.axles)]
    comps = [a.add_body(c.name, f"z_c{j + 1}", c.mass, c.x) for j, c in enumerate(v.components)]
    for i, ax in enumerate(v.axles):
        a.add_input(f"z_R{i + 1}", ax.x, ax.name)

    def add(name, kind, x, terms, other, k, c, k_name, c_name, road=None, part=None, prefix="", valve=None):
        # ``part`` holds the travel and levelling fields, named ``<prefix>bump_travel`` etc.
        extra = {}
        if part is not None:
            owner = k_name.rsplit(".", 1)[0]
            levelled = bool(getattr(part, f"{prefix}levelled", False))
            extra = dict(levelled=levelled, valve=(valve or name) if levelled else None,
                         bump_travel=float(getattr(part, f"{prefix}bump_travel")),
                         rebound_travel=float(getattr(part, f"{prefix}rebound_travel")),
                         travel_names=(f"{owner}.{prefix}bump_travel", f"{owner}.{prefix}rebound_travel"))
        a.add_element(name, kind, x, terms, k, c, k_name, c_name, other=other, road=road, **extra)

    add("seat", "seat", v.seat.x, seat.point(v.seat.x), cab.point(v.seat.x),
        v.seat.stiffness, v.seat.damping, "seat.stiffness", "seat.damping", part=v.seat)
    for m in ("front_mount", "rear_mount"):
        mount = getattr(v.cab, m)
        add(f"cab.{m}", "cab_mount", mount.x, cab.point(mount.x), tractor.point(mount.x),
            mount.stiffness, mount.damping, f"cab.{m}.stiffness", f"cab.{m}.damping", part=mount)
    e = v.engine
    add("engine.mount", "engine_mount", e.x, engine.point(e.x), tractor.point(e.x),
        e.mount_stiffness, e.mount_damping, "engine.mount_stiffness", "engine.mount_damping",
        part=e, prefix="mount_")
    fw = v.fifth_wheel
    add("fifth_wheel", "fifth_wheel", fw.x, trailer.point(fw.x), tractor.point(fw.x),
        fw.stiffness, fw.damping, "fifth_wheel.stiffness", "fifth_wheel.damping", part=fw)
    for i, (ax, wheel) in enumerate(zip(v.axles, wheels)):
        frame = tractor if ax.unit == "tractor" else trailer
        add(f"{ax.name}.suspension", "suspension", ax.x, frame.point(ax.x), wheel.point(ax.x),
            ax.suspension_stiffness, ax.suspension_damping, f"{ax.name}.suspension_stiffness",
            f"{ax.name}.suspension_damping", part=ax, prefix="suspension_", valve=f"{frame.name}.axles")
        add(f"{ax.name}.tire", "tire", ax.x, wheel.point(ax.x), None, ax.tire_stiffness, ax.tire_damping,
            f"{ax.name}.tire_stiffness", f"{ax.name}.tire_damping", road=i)
    for comp, body in zip(v.components, comps):
        add(f"{comp.name}.mount", "component_mount", comp.x, body.point(comp.x), trailer.point(comp.x),
            comp.stiffness, comp.damping, f"{comp.name}.stiffness", f"{comp.name}.damping", part=comp)
    for frame_name, body in frames.items():
        f = getattr(v, frame_name)
        if body.q is not None:
            a.add_modal(body, f.beaming_frequency, f.beaming_damping_ratio, f.beaming_mass)
    return a


def build_elements(vehicle: Vehicle) -> list[Element]:
    """The element table of ``vehicle``: every spring/damper with its connection vector."""
    return build_assembly(vehicle).elements()


def _point(vehicle: Vehicle, body: str, x: float) -> np.ndarray:
    a = build_assembly(vehicle)
    return a.row(a.bodies[body].point(x))


def tractor_point(vehicle: Vehicle, x: float) -> np.ndarray:
    """Connection row of the point at ``x`` on the tractor frame."""
    return _point(vehicle, "tractor_frame", x)


def trailer_point(vehicle: Vehicle, x: float) -> np.ndarray:
    """Connection row of the point at ``x`` on the trailer frame."""
    return _point(vehicle, "trailer_frame", x)


def cab_point(vehicle: Vehicle, x: float) -> np.ndarray:
    """Connection row of the point at ``x`` on the cab."""
    return _point(vehicle, "cab", x)


def height_points(vehicle: Vehicle) -> dict[str, tuple[np.ndarray, float, float]]:
    """Named points whose static height above the road is tracked.

    Returns
    -------
    dict
        name -> (connection row over the DOFs, x (m), design height (m) in the vehicle's
        reference state). Heights along a body come from its straight reference line through
        the two heights the ``[geometry]`` section states (docs/constraints.md, "Ride heights").
    """
    v, g = vehicle, vehicle.geometry
    tf, tr = v.tractor_frame, v.trailer_frame
    fm, rm = v.cab.front_mount.x, v.cab.rear_mount.x
    asm = build_assembly(v)

    def tractor_point(_, x):
        return asm.row(asm.bodies["tractor_frame"].point(x))

    def trailer_point(_, x):
        return asm.row(asm.bodies["trailer_frame"].point(x))

    def _cab_point(_, x):
        return asm.row(asm.bodies["cab"].point(x))

    def line(x, x0, h0, x1, h1):
        return h0 + (h1 - h0) * (x - x0) / (x1 - x0)

    def frame(x):
        return tractor_point(v, x), float(x), line(x, tf.x_front, g.tractor_frame_front, tf.x_rear, g.tractor_frame_rear)

    def deck(x):
        return trailer_point(v, x), float(x), line(x, tr.x_front, g.trailer_deck_front, tr.x_rear, g.trailer_deck_rear)

    out = {"coupling": (trailer_point(v, v.fifth_wheel.x), v.fifth_wheel.x, g.coupling),
           "trailer_deck_front": deck(tr.x_front), "trailer_deck_rear": deck(tr.x_rear)}
    for a in v.trailer_axles:
        out[f"trailer_deck@{a.name}"] = deck(a.x)
    for a in v.tractor_axles:
        out[f"tractor_frame@{a.name}"] = frame(a.x)
    out["tractor_frame@cab.front_mount"] = frame(fm)
    out["tractor_frame@cab.rear_mount"] = frame(rm)
    out["cab_floor_front"] = (_cab_point(v, fm), fm, g.cab_floor_front)
    out["cab_floor_rear"] = (_cab_point(v, rm), rm, g.cab_floor_rear)
    out["seat_h_point"] = (asm.row({"z_s": 1.0}), v.seat.x, g.seat_h_point)
    return out


#: Attitude angles derived from the heights (rad, nose-up positive): (name, front point, rear
#: point, and the points of the body it is measured against, or None for the road).
ANGLES = (
    ("trailer_pitch", "trailer_deck_front", "trailer_deck_rear", None),
    ("cab_pitch", "cab_floor_front", "cab_floor_rear",
     ("tractor_frame@cab.front_mount", "tractor_frame@cab.rear_mount")),
)


def attitude(heights, x: dict, ops=np) -> dict:
    """Pitch angles (rad, nose-up positive) from point heights: the trailer deck against the
    road, the cab floor against the tractor frame under its mounts.

    ``heights`` maps point names to heights (floats, arrays or CasADi symbols); ``ops`` gives
    ``arctan`` (``numpy`` or a namespace over ``casadi``).
    """
    out = {}
    for name, front, rear, base in ANGLES:
        angle = ops.arctan((heights[front] - heights[rear]) / (x[rear] - x[front]))
        if base is not None:
            angle = angle - ops.arctan((heights[base[0]] - heights[base[1]]) / (x[base[1]] - x[base[0]]))
        out[name] = angle
    return out


def mass_matrix(vehicle: Vehicle) -> np.ndarray:
    """Diagonal mass matrix (kg, kg m^2 on pitch, modal mass on beaming), paper eq. 3."""
    return build_assembly(vehicle).mass_matrix()


def body_x(vehicle: Vehicle) -> np.ndarray:
    """Longitudinal CG position of the body of each heave DOF (m), in the model's heave order
    (``RideModel.heave_dofs``; ``HEAVE_DOFS`` for the paper's layout)."""
    return np.array(list(build_assembly(vehicle).heave.values()))


def static_offset(table: ElementTable, extension, reference_extension):
    """Static offset of every element from its design position (m, compression positive).

    The design position is the element's length in the reference state. A levelling valve keeps
    the mean offset of its elements at zero in every state; one element of a shared valve moves
    off it only as its frame pitches against the reference attitude. Works on arrays (..., ne).
    """
    return np.asarray(reference_extension) - np.asarray(extension)


def point_heights(vehicle: Vehicle, X, reference: Vehicle, X_ref) -> tuple[dict, dict]:
    """Heights of the :func:`height_points` (m) for displacements ``X`` (n_dof,) or
    (n_design, n_dof): the reference's design height plus the point's motion from the
    reference state. Returns (heights by point, x by point)."""
    return heights_at(height_points(vehicle), height_points(reference), X, X_ref)


def heights_at(here: dict, there: dict, X, X_ref) -> tuple[dict, dict]:
    """:func:`point_heights` from the :func:`height_points` of the vehicle (``here``) and of
    the reference (``there``), for a caller that keeps them (they depend on the vehicles only)."""
    X = np.asarray(X)
    heights = {name: there[name][2] + X @ row - there[name][0] @ X_ref for name, (row, _, _) in here.items()}
    return heights, {name: x for name, (_, x, _) in here.items()}


class ElementTable:
    """The element table as arrays, for fast assembly with changed k and c.

    ``K = D^T diag(k) D`` and so on; the NumPy evaluator, the NLP and the statics all
    assemble through this one table.
    """

    def __init__(self, elements: list[Element], n_inputs: int | None = None):
        self.elements = list(elements)
        self.names = [e.name for e in elements]
        self.kinds = np.array([e.kind for e in elements])
        self.D = np.array([e.d for e in elements])                      # (ne, n_dof)
        if n_inputs is None:
            n_inputs = 1 + max((e.road for e in elements if e.road is not None), default=-1)
        self.R = np.zeros((len(elements), n_inputs))                     # tyre -> road input
        for i, e in enumerate(elements):
            if e.road is not None:
                self.R[i, e.road] = 1.0
        self.k = np.array([e.stiffness for e in elements])
        self.c = np.array([e.damping for e in elements])
        self.x = np.array([e.x for e in elements])
        self.levelled = np.array([e.levelled for e in elements], dtype=bool)
        self.bump_travel = np.array([e.bump_travel for e in elements])
        self.rebound_travel = np.array([e.rebound_travel for e in elements])
        valves = list(dict.fromkeys(e.valve for e in elements if e.levelled))
        #: Levelling valves and their element rows, and the constraint matrix of statics: one
        #: row per valve, the mean connection vector of its elements (mean length held).
        self.valves = {v: [i for i, e in enumerate(elements) if e.valve == v] for v in valves}
        self.valve_rows = (np.array([self.D[rows].mean(axis=0) for rows in self.valves.values()])
                           if valves else np.zeros((0, self.D.shape[1])))

    def index(self, name: str) -> int:
        """Row of the element called ``name``."""
        return self.names.index(name)

    def assemble(self, k=None, c=None):
        """K, C, A, B for element stiffnesses ``k`` and dampings ``c`` (defaults: the vehicle's)."""
        k = self.k if k is None else np.asarray(k, dtype=float)
        c = self.c if c is None else np.asarray(c, dtype=float)
        K = self.D.T @ (k[:, None] * self.D)
        C = self.D.T @ (c[:, None] * self.D)
        B = self.D.T @ (k[:, None] * self.R)
        A = self.D.T @ (c[:, None] * self.R)
        return K, C, A, B


def solve_statics(table: ElementTable, f: np.ndarray, k: np.ndarray | None = None):
    """Static equilibrium with levelling, for one or many stiffness vectors.

    Non-levelled elements are springs from their free length (extension ``d X`` at ``X = 0``).
    A levelling valve holds the mean extension of its elements at zero, their design length,
    and shares the load equally among them (common air pressure): with ``C`` the valves' mean
    connection rows, minimise the elastic energy of the other elements minus ``f X`` subject to
    ``C X = 0`` (Lagrange multipliers mu)::

        [[K_free, C^T], [C, 0]] [X; mu] = [f; 0],   K_free = sum over non-levelled k d d^T

    and each element of valve g carries ``-mu_g / n_g``. Without levelling this is ``K X = f``.

    Parameters
    ----------
    table : ElementTable
    f : ndarray (n_dof,)
        Generalised gravity load (N).
    k : ndarray (ne,) or (n_design, ne), optional
        Element stiffnesses (default the table's).

    Returns
    -------
    X : ndarray (n_dof,) or (n_design, n_dof)
        Static displacements from the free state (m, rad).
    force : ndarray like k
        Element forces (N, compression positive).
    """
    k = table.k if k is None else np.asarray(k, dtype=float)
    single = k.ndim == 1
    k = np.atleast_2d(k)
    nd, n = len(k), table.D.shape[1]
    free = np.where(table.levelled, 0.0, 1.0)
    K = np.einsum("ei,de,ej->dij", table.D, k * free, table.D)
    C = table.valve_rows
    ng = len(C)
    # The constraint rows are scaled by the stiffness scale s (N/m): [[K, s C^T], [s C, 0]]
    # [X; mu / s] = [f; 0] is the same system, conditioned like K rather than like K and O(1)
    # rows together.
    scale = np.abs(np.diagonal(K, axis1=1, axis2=2)).mean(axis=1)[:, None, None]
    A = np.zeros((nd, n + ng, n + ng))
    A[:, :n, :n] = K
    A[:, :n, n:] = scale * C.T
    A[:, n:, :n] = scale * C
    rhs = np.concatenate([f, np.zeros(ng)])
    sol = np.linalg.solve(A, np.broadcast_to(rhs, (nd, n + ng))[..., None])[..., 0]
    X, mu = sol[:, :n], sol[:, n:] * scale[:, :, 0]
    force = -(k * free) * (X @ table.D.T)
    for g, rows in enumerate(table.valves.values()):
        force[:, rows] = -mu[:, g:g + 1] / len(rows)
    return (X[0], force[0]) if single else (X, force)


class StaticsUpdate:
    """:func:`solve_statics` for many designs that change the stiffness of a few elements.

    With levelling the statics are the bordered system ``A(k) z = [f; 0]`` of
    :func:`solve_statics`. Changing the stiffness of r elements E by ``dk`` (levelled elements
    carry none, so theirs are zero) adds ``U diag(dk) U^T`` to ``A``, ``U = [D_E^T; 0]``, and
    the Woodbury identity (Golub and Van Loan, Matrix Computations, 4th ed., sec. 2.1.4) gives,
    from the base solution ``z0`` and ``W = A0^-1 U`` (r base solves, once),

        z = z0 - W y,   (I + diag(dk) G) y = diag(dk) p,   G = U^T W,  p = U^T z0,

    one r x r solve per design instead of an (n + n_valves)-square one; the form keeps
    ``dk = 0`` regular. ``z`` is linear in the load, so the valve forces follow the same
    update. Displacements and forces agree with :func:`solve_statics` to rounding (about
    1e-14 of their largest value; tests/test_heights.py).

    Parameters
    ----------
    table : ElementTable
    f : ndarray (n_dof,)
        Generalised gravity load (N).
    elements : sequence of int
        Rows of the elements whose stiffness changes.
    """

    def __init__(self, table: ElementTable, f: np.ndarray, elements):
        self.table = table
        self.elements = np.asarray(elements, dtype=int)
        self.free = np.where(table.levelled, 0.0, 1.0)
        self.X0, self.F0 = solve_statics(table, f)
        DE = table.D[self.elements]                                     # (r, n_dof)
        # Column e of W: the base statics under the unit force pair d_e of element e.
        basis = [solve_statics(table, d) for d in DE]
        self.WX = np.array([b[0] for b in basis]).T                     # (n_dof, r)
        self.WF = np.array([b[1] for b in basis]).T                     # (ne, r)
        self.G = DE @ self.WX
        self.p = DE @ self.X0
        self.valve = np.flatnonzero(table.levelled)

    def solve(self, k: np.ndarray):
        """Displacements (n_design, n_dof) and element forces (n_design, ne) for the
        stiffnesses ``k`` (n_design, r) of the elements, like ``solve_statics``."""
        k = np.atleast_2d(np.asarray(k, dtype=float))
        table, e = self.table, self.elements
        dk = (k - table.k[e]) * self.free[e]
        A = np.eye(len(e)) + dk[:, :, None] * self.G[None]
        y = np.linalg.solve(A, (dk * self.p)[..., None])[..., 0]
        X = self.X0 - y @ self.WX.T
        kk = np.broadcast_to(table.k, (len(k), len(table.k))).copy()
        kk[:, e] = k
        force = -(kk * self.free) * (X @ table.D.T)
        # A levelled element's force is its valve's multiplier, linear in the load like X.
        force[:, self.valve] = self.F0[self.valve] - y @ self.WF[self.valve].T
        return X, force


@dataclass(frozen=True)
class Statics:
    """Static equilibrium under gravity.

    Attributes
    ----------
    displacement : pandas.Series
        Static displacement of every DOF from the unloaded state (m or rad).
    elements : pandas.DataFrame
        Per element: kind, x, stiffness, levelled, force (N, compression positive),
        deflection (m, compression positive, from the free length; 0 for a levelled element at
        its design length), offset_m (static offset from the design position, compression
        positive), bump_travel_m and rebound_travel_m (travel left to the stops statically:
        travel minus or plus the offset).
    axle_loads : pandas.DataFrame
        Per axle: x, load_N, load_kg (tyre force / g).
    kingpin_load_N : float
        Fifth-wheel compression force (N).
    total_mass : float
        Sum of all masses (kg).
    heights : pandas.Series
        Height above the road of every point of :func:`height_points` (m).
    angles : pandas.Series
        ``trailer_pitch`` (deck against the road) and ``cab_pitch`` (cab floor against the
        tractor frame), degrees, nose-up positive.
    """

    displacement: pd.Series
    elements: pd.DataFrame
    axle_loads: pd.DataFrame
    kingpin_load_N: float
    total_mass: float
    heights: pd.Series
    angles: pd.Series

    @property
    def total_weight_N(self) -> float:
        return self.total_mass * GRAVITY

    def to_dict(self) -> dict:
        """Plain-Python summary (for JSON)."""
        return {
            "total_mass_kg": self.total_mass,
            "kingpin_load_N": self.kingpin_load_N,
            "axle_loads": self.axle_loads.reset_index().to_dict(orient="records"),
            "elements": self.elements.reset_index().to_dict(orient="records"),
            "heights_m": self.heights.to_dict(),
            "angles_deg": self.angles.to_dict(),
        }


class RideModel:
    """The ride model of a vehicle: matrices, statics and modes.

    The DOFs follow the vehicle's layout (:func:`dof_names`); the paper's layout has the 17 of
    :data:`DOFS`. :meth:`from_assembly` builds a model of any :class:`Assembly` (statics then
    give forces and tyre loads but no ride heights).

    Parameters
    ----------
    vehicle : Vehicle
        The vehicle; ``Vehicle.reference()`` if omitted.

    Attributes
    ----------
    M, C, K : ndarray, shape (n_dof, n_dof)
        Mass, damping and stiffness matrices (paper eq. 3).
    A, B : ndarray, shape (n_dof, n_axle)
        Road input damping and stiffness matrices (paper eq. 3).
    dofs, inputs : tuple of str
        Labels of X (paper eq. 4) and of U (eq. 5).
    heave_dofs : tuple of str
        The DOFs that are vertical translations of a body (carry weight).
    axle_x : ndarray, shape (n_axle,)
        Axle (road input) positions (m).
    axle_names : tuple of str
        The axle over each road input.
    accelerations : dict of str to str
        Acceleration output locations and their DOF (seat, cab, engine, tractor, trailer and
        each component for a vehicle).
    """

    def __init__(self, vehicle: Vehicle | None = None):
        self.vehicle = Vehicle.reference() if vehicle is None else vehicle
        v = self.vehicle
        acc = {"seat": "z_s", "cab": "z_c", "engine": "z_E", "tractor": "z_T", "trailer": "z_Tlr"}
        acc.update({c.name: f"z_c{j + 1}" for j, c in enumerate(v.components)})
        self._setup(build_assembly(v), acc)

    @classmethod
    def from_assembly(cls, assembly: Assembly, accelerations: dict[str, str] | None = None) -> RideModel:
        """A model of any assembly; ``accelerations`` names its acceleration outputs (location ->
        DOF; default every heave DOF by its own name)."""
        if not assembly.inputs:
            raise ParameterError("assembly inputs", 0, "needs at least one road input (add_input)")
        model = cls.__new__(cls)
        model.vehicle = None
        model._setup(assembly, dict(accelerations) if accelerations else {d: d for d in assembly.heave})
        return model

    def _setup(self, assembly: Assembly, accelerations: dict[str, str]) -> None:
        self.assembly = assembly
        self.dofs = tuple(assembly.dofs)
        self.inputs = tuple(assembly.inputs)
        self.heave_dofs = tuple(assembly.heave)
        self.axle_names = tuple(assembly.input_axle)
        for loc, dof in accelerations.items():
            if dof not in self.dofs:
                raise unknown_name_error(f"acceleration location {loc!r} DOF", dof, self.dofs)
        self.accelerations = accelerations
        self.table = ElementTable(assembly.elements(), len(self.inputs))
        self.M = assembly.mass_matrix()
        self.K, self.C, self.A, self.B = self.table.assemble()
        self.axle_x = np.array(assembly.input_x)

    @property
    def n_dof(self) -> int:
        return len(self.dofs)

    @property
    def elements(self) -> list[Element]:
        return self.table.elements

    def gravity_load(self) -> np.ndarray:
        """Generalised gravity force (N): -m g on every heave DOF, zero on pitch and beaming.

        Beaming gets none because phi integrates to zero over a uniform frame.
        """
        f = np.zeros(self.n_dof)
        for dof in self.heave_dofs:
            i = self.dofs.index(dof)
            f[i] = -self.M[i, i] * GRAVITY
        return f

    @property
    def total_mass(self) -> float:
        """Sum of the masses of every body (kg)."""
        if self.vehicle is not None:
            return self.vehicle.total_mass
        return float(sum(self.M[self.dofs.index(d), self.dofs.index(d)] for d in self.heave_dofs))

    def statics(self, reference: RideModel | Vehicle | None = None) -> Statics:
        """Static equilibrium under gravity on a flat road, with levelling (:func:`solve_statics`).

        Parameters
        ----------
        reference : RideModel or Vehicle, optional
            The reference state: the vehicle whose file states the design heights, at rest with
            every element at its design position (default: this vehicle). Offsets from the design
            position and heights are measured against it; a study's first load case is the
            reference of the others (docs/constraints.md, "Ride heights").
        """
        X, force = solve_statics(self.table, self.gravity_load())
        ref = self if reference is None else (reference if isinstance(reference, RideModel) else RideModel(reference))
        X_ref = X if ref is self else solve_statics(ref.table, ref.gravity_load())[0]
        t = self.table
        extension = t.D @ X
        ref_ext = dict(zip(ref.table.names, ref.table.D @ X_ref))
        if ref is not self and set(t.names) != set(ref_ext):
            raise ParameterError("reference", ref.vehicle.layout if ref.vehicle else "assembly",
                                 "must have the same elements as the vehicle it is the reference of "
                                 f"({self.vehicle.layout if self.vehicle else 'assembly'})")
        offset = static_offset(t, extension, np.array([ref_ext[n] for n in t.names]))
        elements = pd.DataFrame({"kind": t.kinds, "x": t.x, "stiffness": t.k, "levelled": t.levelled,
                                 "force_N": force, "deflection_m": -extension, "offset_m": offset,
                                 "bump_travel_m": t.bump_travel - offset,
                                 "rebound_travel_m": t.rebound_travel + offset},
                                index=pd.Index(t.names, name="element"))
        tyres = elements[elements["kind"] == "tire"]
        axle_loads = pd.DataFrame({"x": tyres["x"].to_numpy(), "load_N": tyres["force_N"].to_numpy(),
                                   "load_kg": tyres["force_N"].to_numpy() / GRAVITY},
                                  index=pd.Index([self.axle_names[e.road] for e in self.elements if e.kind == "tire"],
                                                 name="axle"))
        if self.vehicle is not None and ref.vehicle is not None:
            heights, xs = point_heights(self.vehicle, X, ref.vehicle, X_ref)
            angles = {k: math.degrees(v) for k, v in attitude(heights, xs).items()}
        else:
            heights, angles = {}, {}
        kingpin = float(elements.loc["fifth_wheel", "force_N"]) if "fifth_wheel" in t.names else math.nan
        return Statics(displacement=pd.Series(X, index=list(self.dofs)), elements=elements,
                       axle_loads=axle_loads, kingpin_load_N=kingpin,
                       total_mass=self.total_mass, heights=pd.Series(heights, name="height_m", dtype=float),
                       angles=pd.Series(angles, name="angle_deg", dtype=float))

    @cached_property
    def _eig(self):
        n = self.n_dof
        Minv = np.diag(1.0 / np.diag(self.M))
        Ass = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ self.K, -Minv @ self.C]])
        return np.linalg.eig(Ass)

    def modes(self) -> pd.DataFrame:
        """Natural frequencies, damping ratios and dominant DOF of the 17 modes.

        From the state-space eigenproblem of [[0, I], [-M^-1 K, -M^-1 C]]: for an eigenvalue
        lambda, the undamped natural frequency is |lambda| / 2 pi and the damping ratio
        -Re(lambda) / |lambda|. An overdamped mode gives two real eigenvalues l1, l2, paired
        as w_n = sqrt(l1 l2) and zeta = -(l1 + l2) / (2 w_n). The dominant DOF is the one
        with the largest share of the mode's kinetic energy m_i |phi_i|^2.

        Returns
        -------
        pandas.DataFrame
            One row per mode, sorted by frequency: frequency_hz, damped_frequency_hz,
            damping_ratio, dominant_dof, energy_share and one column per DOF with the
            kinetic-energy share.
        """
        lam, vec = self._eig
        n = self.n_dof
        masses = np.diag(self.M)
        rows = []
        osc = np.where(lam.imag > 1e-9 * np.abs(lam).max())[0]
        for i in osc:
            shape = vec[:n, i]
            rows.append((abs(lam[i]), -lam[i].real / abs(lam[i]), lam[i].imag, shape))
        real_idx = np.where(np.abs(lam.imag) <= 1e-9 * np.abs(lam).max())[0]
        real_idx = real_idx[np.argsort(-lam[real_idx].real)]
        for a, b in zip(real_idx[0::2], real_idx[1::2]):
            wn = np.sqrt(lam[a].real * lam[b].real)
            zeta = -(lam[a].real + lam[b].real) / (2 * wn)
            rows.append((wn, zeta, 0.0, vec[:n, a]))
        records = []
        for wn, zeta, wd, shape in sorted(rows, key=lambda r: r[0]):
            energy = masses * np.abs(shape) ** 2
            energy = energy / energy.sum()
            j = int(np.argmax(energy))
            rec = {"frequency_hz": wn / (2 * np.pi), "damped_frequency_hz": wd / (2 * np.pi),
                   "damping_ratio": zeta, "dominant_dof": self.dofs[j], "energy_share": energy[j]}
            rec.update(dict(zip(self.dofs, energy)))
            records.append(rec)
        df = pd.DataFrame.from_records(records)
        df.index = pd.RangeIndex(1, len(df) + 1, name="mode")
        return df
