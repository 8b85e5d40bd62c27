"""The 17-DOF vertical ride model: element table, matrices, statics and modes.

Equations of motion (Walhekar and Burande, eq. 3)::

    M X'' + C X' + K X = A U' + B U

with X the 17 DOFs in the paper's order (eq. 4) and U the road elevation under axles 1-5
(eq. 5). The model is assembled from a table of spring/damper elements. Each element joins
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

from truckride.vehicle import Frame, Vehicle

#: Standard acceleration of gravity (m/s^2), CGPM 1901 / ISO 80000-3.
GRAVITY = 9.80665

#: The 17 DOFs in the paper's eq. 4 order.
DOFS: tuple[str, ...] = (
    "z_s", "z_c", "theta_c", "z_E", "z_T", "theta_T", "q_T", "z_Tlr", "theta_Tlr", "q_Tlr",
    "z_1", "z_2", "z_3", "z_4", "z_5", "z_c1", "z_c2",
)
N_DOF = len(DOFS)
_I = {name: i for i, name in enumerate(DOFS)}
#: Road inputs, one under each axle (paper eq. 5).
INPUTS: tuple[str, ...] = ("z_R1", "z_R2", "z_R3", "z_R4", "z_R5")
#: DOFs that are vertical translations (carry weight); the rest are pitch or beaming.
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
                 "component_mount", "beaming")


def _unit(dof: str) -> np.ndarray:
    v = np.zeros(N_DOF)
    v[_I[dof]] = 1.0
    return v


def _frame_point(frame: Frame, x: float, z: str, theta: str, q: str) -> np.ndarray:
    """Vertical motion of the point at ``x`` on a frame, as a row over the DOFs."""
    v = _unit(z) - (x - frame.x_cg) * _unit(theta)
    return v + beam_mode_shape((x - frame.x_front) / frame.length) * _unit(q)


def _cab_point(vehicle: Vehicle, x: float) -> np.ndarray:
    return _unit("z_c") - (x - vehicle.cab.x_cg) * _unit("theta_c")


def tractor_point(vehicle: Vehicle, x: float) -> np.ndarray:
    """Connection row of the point at ``x`` on the tractor frame."""
    return _frame_point(vehicle.tractor_frame, x, "z_T", "theta_T", "q_T")


def trailer_point(vehicle: Vehicle, x: float) -> np.ndarray:
    """Connection row of the point at ``x`` on the trailer frame."""
    return _frame_point(vehicle.trailer_frame, x, "z_Tlr", "theta_Tlr", "q_Tlr")


def cab_point(vehicle: Vehicle, x: float) -> np.ndarray:
    """Connection row of the point at ``x`` on the cab."""
    return _cab_point(vehicle, x)


def build_elements(vehicle: Vehicle) -> list[Element]:
    """The element table of ``vehicle``: every spring/damper with its connection vector."""
    v = vehicle
    out: list[Element] = []

    def add(name, kind, x, d, k, c, k_name, c_name, road=None, part=None, prefix="", valve=None):
        # ``part`` holds the travel and levelling fields, named ``<prefix>bump_travel`` etc.
        extra = {}
        if part is not None:
            owner = k_name.rsplit(".", 1)[0]
            levelled = bool(getattr(part, f"{prefix}levelled", False))
            extra = dict(levelled=levelled, valve=(valve or name) if levelled else None,
                         bump_travel=float(getattr(part, f"{prefix}bump_travel")),
                         rebound_travel=float(getattr(part, f"{prefix}rebound_travel")),
                         travel_names=(f"{owner}.{prefix}bump_travel", f"{owner}.{prefix}rebound_travel"))
        out.append(Element(name, kind, float(x), d, road, float(k), float(c), k_name, c_name, **extra))

    add("seat", "seat", v.seat.x, _unit("z_s") - _cab_point(v, v.seat.x),
        v.seat.stiffness, v.seat.damping, "seat.stiffness", "seat.damping", part=v.seat)
    for m in ("front_mount", "rear_mount"):
        mount = getattr(v.cab, m)
        add(f"cab.{m}", "cab_mount", mount.x, _cab_point(v, mount.x) - tractor_point(v, mount.x),
            mount.stiffness, mount.damping, f"cab.{m}.stiffness", f"cab.{m}.damping", part=mount)
    e = v.engine
    add("engine.mount", "engine_mount", e.x, _unit("z_E") - tractor_point(v, e.x),
        e.mount_stiffness, e.mount_damping, "engine.mount_stiffness", "engine.mount_damping",
        part=e, prefix="mount_")
    fw = v.fifth_wheel
    add("fifth_wheel", "fifth_wheel", fw.x, trailer_point(v, fw.x) - tractor_point(v, fw.x),
        fw.stiffness, fw.damping, "fifth_wheel.stiffness", "fifth_wheel.damping", part=fw)
    for i, a in enumerate(v.axles):
        on_tractor = i < len(v.tractor_axles)
        frame_row = tractor_point(v, a.x) if on_tractor else trailer_point(v, a.x)
        z = _unit(f"z_{i + 1}")
        add(f"{a.name}.suspension", "suspension", a.x, frame_row - z, a.suspension_stiffness,
            a.suspension_damping, f"{a.name}.suspension_stiffness", f"{a.name}.suspension_damping",
            part=a, prefix="suspension_",
            valve="tractor_frame.axles" if on_tractor else "trailer_frame.axles")
        add(f"{a.name}.tire", "tire", a.x, z, a.tire_stiffness, a.tire_damping,
            f"{a.name}.tire_stiffness", f"{a.name}.tire_damping", road=i)
    for j, comp in enumerate(v.components):
        add(f"{comp.name}.mount", "component_mount", comp.x,
            _unit(f"z_c{j + 1}") - trailer_point(v, comp.x), comp.stiffness, comp.damping,
            f"{comp.name}.stiffness", f"{comp.name}.damping", part=comp)
    for frame_name, q in (("tractor_frame", "q_T"), ("trailer_frame", "q_Tlr")):
        f = getattr(v, frame_name)
        omega = 2 * np.pi * f.beaming_frequency
        # Modal stiffness and damping of a single-DOF mode: k = m w^2, c = 2 zeta m w.
        add(f"{frame_name}.beaming", "beaming", f.x_front + f.length / 2, _unit(q),
            f.beaming_mass * omega**2, 2 * f.beaming_damping_ratio * f.beaming_mass * omega,
            None, None)
    return out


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
    out["seat_h_point"] = (_unit("z_s"), v.seat.x, g.seat_h_point)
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
    v = vehicle
    diag = [v.seat.mass, v.cab.mass, v.cab.pitch_inertia, v.engine.mass,
            v.tractor_frame.mass, v.tractor_frame.pitch_inertia, v.tractor_frame.beaming_mass,
            v.trailer_frame.mass, v.trailer_frame.pitch_inertia, v.trailer_frame.beaming_mass,
            *(a.mass for a in v.axles), *(c.mass for c in v.components)]
    return np.diag(np.asarray(diag, dtype=float))


def body_x(vehicle: Vehicle) -> np.ndarray:
    """Longitudinal CG position of the body of each heave DOF (m), in ``HEAVE_DOFS`` order."""
    v = vehicle
    return np.array([v.seat.x, v.cab.x_cg, v.engine.x, v.tractor_frame.x_cg, v.trailer_frame.x_cg,
                     *(a.x for a in v.axles), *(c.x for c in v.components)])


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
    here, there = height_points(vehicle), height_points(reference)
    X = np.asarray(X)
    heights = {name: there[name][2] + X @ row - there[name][0] @ X_ref for name, (row, _, _) in here.items()}
    return heights, {name: x for name, (_, x, _) in here.items()}


class ElementTable:
    """The element table as arrays, for fast assembly with changed k and c.

    ``K = D^T diag(k) D`` and so on; the NumPy evaluator, the NLP and the statics all
    assemble through this one table.
    """

    def __init__(self, elements: list[Element]):
        self.elements = list(elements)
        self.names = [e.name for e in elements]
        self.kinds = np.array([e.kind for e in elements])
        self.D = np.array([e.d for e in elements])                      # (ne, 17)
        self.R = np.zeros((len(elements), len(INPUTS)))                  # tyre -> road input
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
    """The 17-DOF ride model of a vehicle: matrices, statics and modes.

    Parameters
    ----------
    vehicle : Vehicle
        The vehicle; ``Vehicle.reference()`` if omitted.

    Attributes
    ----------
    M, C, K : ndarray, shape (17, 17)
        Mass, damping and stiffness matrices (paper eq. 3).
    A, B : ndarray, shape (17, 5)
        Road input damping and stiffness matrices (paper eq. 3).
    dofs, inputs : tuple of str
        Labels of X (paper eq. 4) and of U (eq. 5).
    axle_x : ndarray, shape (5,)
        Axle positions (m).
    """

    dofs = DOFS
    inputs = INPUTS

    def __init__(self, vehicle: Vehicle | None = None):
        self.vehicle = Vehicle.reference() if vehicle is None else vehicle
        self.table = ElementTable(build_elements(self.vehicle))
        self.M = mass_matrix(self.vehicle)
        self.K, self.C, self.A, self.B = self.table.assemble()
        self.axle_x = np.array([a.x for a in self.vehicle.axles])

    @property
    def elements(self) -> list[Element]:
        return self.table.elements

    def gravity_load(self) -> np.ndarray:
        """Generalised gravity force (N): -m g on every heave DOF, zero on pitch and beaming.

        Beaming gets none because phi integrates to zero over a uniform frame.
        """
        f = np.zeros(N_DOF)
        for dof in HEAVE_DOFS:
            i = _I[dof]
            f[i] = -self.M[i, i] * GRAVITY
        return f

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
        offset = static_offset(t, extension, ref.table.D @ X_ref)
        elements = pd.DataFrame({"kind": t.kinds, "x": t.x, "stiffness": t.k, "levelled": t.levelled,
                                 "force_N": force, "deflection_m": -extension, "offset_m": offset,
                                 "bump_travel_m": t.bump_travel - offset,
                                 "rebound_travel_m": t.rebound_travel + offset},
                                index=pd.Index(t.names, name="element"))
        tyres = elements[elements["kind"] == "tire"]
        axle_loads = pd.DataFrame({"x": tyres["x"].to_numpy(), "load_N": tyres["force_N"].to_numpy(),
                                   "load_kg": tyres["force_N"].to_numpy() / GRAVITY},
                                  index=pd.Index([a.name for a in self.vehicle.axles], name="axle"))
        heights, xs = point_heights(self.vehicle, X, ref.vehicle, X_ref)
        angles = {k: math.degrees(v) for k, v in attitude(heights, xs).items()}
        return Statics(displacement=pd.Series(X, index=list(DOFS)), elements=elements,
                       axle_loads=axle_loads, kingpin_load_N=float(elements.loc["fifth_wheel", "force_N"]),
                       total_mass=self.vehicle.total_mass, heights=pd.Series(heights, name="height_m"),
                       angles=pd.Series(angles, name="angle_deg"))

    @cached_property
    def _eig(self):
        n = N_DOF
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
        n = N_DOF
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
                   "damping_ratio": zeta, "dominant_dof": DOFS[j], "energy_share": energy[j]}
            rec.update(dict(zip(DOFS, energy)))
            records.append(rec)
        df = pd.DataFrame.from_records(records)
        df.index = pd.RangeIndex(1, len(df) + 1, name="mode")
        return df
