"""Frequency response, output PSDs and RMS values of the ride model on a random road.

The road under the steer axle z_R1 reaches axle i after T_i = (x_i - x_1) / V, so
U(s) = b(s) z_R1(s) with b_i = exp(-s T_i) (paper eq. 7; docs/physics.md#axle-delays), and

    X(jw) = (K - w^2 M + jw C)^-1 (B + jw A) b(jw) z_R1         (paper eq. 9)

Every output is ``y = p(s) (r_x X + r_u U)`` with a polynomial p: s^2 for an acceleration,
1 for a relative displacement (stroke), k + c s for a tyre force. Its PSD is
``|H_y|^2 G_road`` (paper eq. 11) with the one-sided road PSD G in m^2/Hz.

Speed comes from a Woodbury update. The design search varies the stiffness and damping of
a few elements e (seat, cab mounts, fifth wheel, component mounts), each adding
``(dk_e + s dc_e) d_e d_e^T`` to the dynamic stiffness Z0 of a base vehicle. With
D = [d_e] (17 x r) and Delta = diag(dk + s dc), the Woodbury identity (Golub and Van Loan,
Matrix Computations, sec. 2.1.4) gives exactly

    X = X0 - Z0^-1 D (I + Delta D^T Z0^-1 D)^-1 Delta D^T X0,

so after one factorisation of Z0 per frequency each design costs an r x r solve per
frequency (r <= 12) instead of a 17 x 17 one, and the speed enters only through b. That
per-design work runs in a compiled kernel: :mod:`truckride.physics.kernel_unrolled` for up to 6
design elements and 2 speeds, :mod:`truckride.physics.kernel` otherwise (its cost model is
there); ``RideEvaluator.mean_squares(..., kernel="numpy")`` keeps the NumPy reference.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import pandas as pd

from truckride.physics import iso2631, kernel
from truckride.errors import ParameterError, unknown_name_error
from truckride.physics.model import RideModel
from truckride.physics.road import RoadPSD, get_road
from truckride.physics.vehicle import Vehicle
F_MIN, F_MAX = 0.1, 50.0
#: Default quadrature: Gauss-Legendre panels in u = ln f. 25 panels of 8 nodes (200
#: frequencies) keep a_w at every acceleration output (seat, cab, engine, tractor, trailer,
#: components) within 0.04 % of a 20,000-point reference for the reference vehicle on every
#: Wong road at 60 and 90 km/h; 20 panels would leave the tractor and engine at 0.3 %
#: (tests/test_response.py::test_default_grid_accuracy). Lightly damped designs need more:
#: over the default design space (mount damping ratios down to about 0.015) the seat's a_w
#: stays within 0.04 % but the components' errs by up to 0.4 %, where ``FrequencyGrid.fine()``
#: (50 panels, 400 nodes) stays within 0.02 % (test_grid_accuracy_across_design_space).
N_PANELS, PANEL_ORDER = 25, 8
#: Gauss-Legendre panels per period of the axle-delay ripple in ``RideResult.band_rms``.
BAND_PANELS_PER_RIPPLE = 4
#: ... and at least this many per band, for resonance peaks inside a band.
BAND_MIN_PANELS = 4

ACCELERATION, STROKE, TYRE_FORCE = "acceleration", "stroke", "tyre_force"
#: Implementations of ``RideEvaluator.mean_squares``: "compiled" (numba, the default when numba is
#: installed: ``truckride.physics.kernel_unrolled`` where it applies, else ``truckride.physics.kernel``),
#: "loop" (always ``truckride.physics.kernel``; a cross-check) and "numpy" (stacked LAPACK solves;
#: the reference).
KERNELS = ("compiled", "loop", "numpy")
QUANTITIES = (ACCELERATION, STROKE, TYRE_FORCE)


def kmh_to_ms(speed_kmh: float) -> float:
    """Convert a speed in km/h (finite, > 0) to m/s, with a clear error otherwise."""
    if isinstance(speed_kmh, bool) or not isinstance(speed_kmh, (int, float, np.floating, np.integer)):
        raise ParameterError("speed_kmh", speed_kmh, "must be a number of km/h > 0")
    if not math.isfinite(speed_kmh) or speed_kmh <= 0:
        raise ParameterError("speed_kmh", speed_kmh, "must be a finite speed > 0 km/h")
    return float(speed_kmh) / 3.6


@dataclass(frozen=True)
class FrequencyGrid:
    """Frequencies and weights with sum(w g(f)) ~ integral of g over [f_min, f_max] df.

    Gauss-Legendre quadrature on equal panels in u = ln f (Abramowitz and Stegun 25.4.29),
    with df = f du: resonance peaks and power-law road spectra are smooth in ln f.

    Parameters
    ----------
    f_min, f_max : float
        Range in Hz, 0 < f_min < f_max.
    panels : int
        Number of equal panels in ln f.
    order : int
        Gauss-Legendre nodes per panel.
    """

    f_min: float = F_MIN
    f_max: float = F_MAX
    panels: int = N_PANELS
    order: int = PANEL_ORDER

    def __post_init__(self):
        for name in ("f_min", "f_max"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value <= 0:
                raise ParameterError(name, value, "must be a finite frequency > 0 Hz")
        if self.f_max <= self.f_min:
            raise ParameterError("f_max", self.f_max,
                                 f"must be above f_min = {self.f_min!r} Hz (the range is reversed or empty)")
        for name in ("panels", "order"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ParameterError(name, value, "must be an integer >= 1")

    @classmethod
    def fine(cls, f_min: float = F_MIN, f_max: float = F_MAX) -> FrequencyGrid:
        """Twice the default panels: for lightly damped designs and final checks."""
        return cls(f_min, f_max, 2 * N_PANELS, PANEL_ORDER)

    @property
    def n(self) -> int:
        return self.panels * self.order

    @cached_property
    def _nodes(self) -> tuple[np.ndarray, np.ndarray]:
        x, wx = np.polynomial.legendre.leggauss(self.order)
        edges = np.linspace(math.log(self.f_min), math.log(self.f_max), self.panels + 1)
        half = np.diff(edges)[:, None] / 2
        u = ((edges[:-1, None] + edges[1:, None]) / 2 + half * x[None]).ravel()
        w = (half * wx[None]).ravel()
        f = np.exp(u)
        return f, w * f

    @property
    def f(self) -> np.ndarray:
        """Frequencies (Hz), ascending."""
        return self._nodes[0]

    @property
    def weights(self) -> np.ndarray:
        """Quadrature weights (Hz)."""
        return self._nodes[1]


@dataclass(frozen=True)
class OutputSpec:
    """One response output ``y = p(s) (row_x X + row_u U)``, p(s) = p0 + p1 s + p2 s^2."""

    quantity: str
    location: str
    row_x: np.ndarray
    row_u: np.ndarray
    poly: tuple[float, float, float]
    unit: str

    @property
    def label(self) -> str:
        return f"{self.quantity}:{self.location}"


def output_specs(model: RideModel) -> list[OutputSpec]:
    """The standard outputs of a model.

    Accelerations at the seat, the cab, engine, tractor and trailer CGs (rigid-body heave
    DOFs) and each component; the stroke (relative displacement) of every element but
    the tyres and the beaming modes; the dynamic force of each axle's tyres.
    """
    zero_u = np.zeros(len(model.inputs))
    out = []
    for loc, dof in model.accelerations.items():
        row = np.zeros(len(model.dofs))
        row[model.dofs.index(dof)] = 1.0
        out.append(OutputSpec(ACCELERATION, loc, row, zero_u, (0.0, 0.0, 1.0), "m/s^2"))
    for e in model.elements:
        if e.kind in ("tire", "beaming"):
            continue
        out.append(OutputSpec(STROKE, e.name, e.d, zero_u, (1.0, 0.0, 0.0), "m"))
    for e in model.elements:
        if e.kind != "tire":
            continue
        out.append(OutputSpec(TYRE_FORCE, model.axle_names[e.road], e.d, -np.eye(len(model.inputs))[e.road],
                              (e.stiffness, e.damping, 0.0), "N"))
    return out


def dof_specs(model: RideModel, quantity: str = "displacement") -> list[OutputSpec]:
    """Outputs for every DOF itself: displacement (m or rad per m of road) or acceleration."""
    poly = {"displacement": (1.0, 0.0, 0.0), ACCELERATION: (0.0, 0.0, 1.0)}
    if quantity not in poly:
        raise unknown_name_error("quantity", quantity, poly)
    out = []
    for i, dof in enumerate(model.dofs):
        row = np.zeros(len(model.dofs))
        row[i] = 1.0
        unit = ("rad" if dof.startswith("theta") else "m") + ("/s^2" if quantity == ACCELERATION else "")
        out.append(OutputSpec(quantity, dof, row, np.zeros(len(model.inputs)), poly[quantity], unit))
    return out


def frequency_response(vehicle_or_model: Vehicle | RideModel | None = None, speed_kmh: float = 60.0,
                       frequencies: FrequencyGrid | None = None, quantity: str = "displacement") -> pd.DataFrame:
    """Frequency response of every DOF to the road under the steer axle, with axle delays.

    Paper eq. 9: X(jw) / z_R1(jw). Returns a complex DataFrame indexed by frequency (Hz) with
    one column per DOF (``abs()`` gives the transmissibility, ``np.angle`` the phase).
    """
    model = as_model(vehicle_or_model)
    frequencies = FrequencyGrid() if frequencies is None else frequencies
    H = direct_transfer(model, frequencies.f, kmh_to_ms(speed_kmh), dof_specs(model, quantity))
    return pd.DataFrame(H, index=pd.Index(frequencies.f, name="frequency_hz"), columns=list(model.dofs))


def as_model(vehicle_or_model, field: str = "vehicle") -> RideModel:
    """A RideModel from a RideModel, a Vehicle or None (the reference vehicle)."""
    if isinstance(vehicle_or_model, RideModel):
        return vehicle_or_model
    if vehicle_or_model is None or isinstance(vehicle_or_model, Vehicle):
        return RideModel(vehicle_or_model)
    raise ParameterError(field, type(vehicle_or_model).__name__, "must be a RideModel, a Vehicle or None")


def output_locations(specs: list[OutputSpec], quantity: str = ACCELERATION) -> list[str]:
    """Location names of the outputs of one quantity, with a clear error for an unknown one."""
    if quantity not in QUANTITIES:
        raise unknown_name_error("quantity", quantity, QUANTITIES)
    return [o.location for o in specs if o.quantity == quantity]


def axle_delays(model: RideModel, speed: float) -> np.ndarray:
    """Delay of each axle's road input behind the steer axle, T_i = (x_i - x_1) / V (s)."""
    return (model.axle_x - model.axle_x[0]) / speed


def _output_operator(specs: list[OutputSpec], s: np.ndarray):
    """Per-frequency output rows p(s) r_x (nf, n_out, 17) and p(s) r_u (nf, n_out, 5)."""
    poly = np.array([o.poly for o in specs])                               # (n_out, 3)
    p = poly[None, :, 0] + s[:, None] * poly[None, :, 1] + s[:, None] ** 2 * poly[None, :, 2]
    rx = np.array([o.row_x for o in specs])
    ru = np.array([o.row_u for o in specs])
    return p[:, :, None] * rx[None], p[:, :, None] * ru[None]


def direct_transfer(model: RideModel, f: np.ndarray, speed: float,
                    specs: list[OutputSpec] | None = None) -> np.ndarray:
    """Output transfer functions H_y(f) = y / z_R1 by a batched 17 x 17 solve (paper eq. 9).

    Returns
    -------
    ndarray, complex, shape (nf, n_out)
    """
    specs = output_specs(model) if specs is None else specs
    f = np.asarray(f, dtype=float)
    s = 2j * np.pi * f
    Z = model.K[None] + s[:, None, None] * model.C[None] + (s**2)[:, None, None] * model.M[None]
    b = np.exp(-s[:, None] * axle_delays(model, speed)[None])                      # (nf, 5)
    F = np.einsum("ij,fj->fi", model.B, b) + s[:, None] * np.einsum("ij,fj->fi", model.A, b)
    X = np.linalg.solve(Z, F[..., None])[..., 0]                                    # (nf, 17)
    ox, ou = _output_operator(specs, s)
    return np.einsum("foi,fi->fo", ox, X) + np.einsum("foi,fi->fo", ou, b)


def _split(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Contiguous real and imaginary parts of a complex array."""
    return np.ascontiguousarray(z.real), np.ascontiguousarray(z.imag)


def naive_transfer(model: RideModel, f: np.ndarray, speed: float,
                   specs: list[OutputSpec] | None = None) -> np.ndarray:
    """The same as :func:`direct_transfer`, one 17 x 17 solve per frequency: the benchmark baseline.

    Only the solve is looped; the output rows are applied as one matrix product per frequency.
    """
    specs = output_specs(model) if specs is None else specs
    f = np.asarray(f, dtype=float)
    T = axle_delays(model, speed)
    ox, ou = _output_operator(specs, 2j * np.pi * f)
    out = np.empty((len(f), len(specs)), dtype=complex)
    for i, fi in enumerate(f):
        s = 2j * np.pi * fi
        b = np.exp(-s * T)
        X = np.linalg.solve(model.K + s * model.C + s**2 * model.M, (model.B + s * model.A) @ b)
        out[i] = ox[i] @ X + ou[i] @ b
    return out


_FLOAT = np.dtype(np.float64)


def _call_key(speeds, roads, weighting, kernel):
    """Key of a call's arguments but the design in ``RideEvaluator._calls`` (None where they are
    not a list, tuple, numeric array or number; it may be unhashable). A hit needs arguments equal to a
    checked call's, and equal speeds convert to the same floats."""
    t = type(speeds)
    if t is list or t is tuple:
        speeds = tuple(speeds)
    elif t is np.ndarray and speeds.dtype.kind in "biuf":  # an object array's bytes are addresses
        speeds = (speeds.dtype.str, speeds.shape, speeds.tobytes())
    elif t is not float and t is not int:
        return None
    if type(roads) is not list and type(roads) is not tuple:
        return None
    return speeds, tuple(roads), weighting, kernel


class RideEvaluator:
    """Fast repeated evaluation of one vehicle and variations of some elements' k and c.

    Parameters
    ----------
    model : RideModel
        The base vehicle's model.
    frequencies : FrequencyGrid, optional
        Frequencies and integration weights (default ``FrequencyGrid()``).
    design_elements : sequence of str
        Names of elements (``model.table.names``) whose stiffness and damping will vary.
        Tyres are excluded: they also drive the road input.
    extra_outputs : sequence of OutputSpec, optional
        Outputs after the standard ones (``output_specs``), in this order (e.g. the stroke
        velocities that :mod:`truckride.physics.equivalent` linearises the damper laws on).
    standard_outputs : bool
        Include the standard outputs (default). Without them the evaluator computes
        ``extra_outputs`` alone, which costs less per design (the output stage is about 40 %
        of the kernel with the standard outputs, ``kernel.py``).
    """

    def __init__(self, model: RideModel, frequencies: FrequencyGrid | None = None,
                 design_elements: tuple[str, ...] | list[str] = (), extra_outputs=(), standard_outputs: bool = True):
        self.model = model
        self.frequencies = FrequencyGrid() if frequencies is None else frequencies
        self.specs = (output_specs(model) if standard_outputs else []) + list(extra_outputs)
        self.labels = [o.label for o in self.specs]
        table = model.table
        idx = []
        for name in design_elements:
            if name not in table.names:
                raise unknown_name_error("design element", name, table.names)
            if table.kinds[table.index(name)] == "tire":
                raise ParameterError("design element", name,
                                     "tyres feed the road input; vary them by rebuilding the model")
            idx.append(table.index(name))
        self.design_elements = tuple(design_elements)
        self.design_index = np.array(idx, dtype=int)
        self.k0 = table.k[self.design_index]
        self.c0 = table.c[self.design_index]

        f = self.frequencies.f
        s = 2j * np.pi * f
        self._s = s
        M, K, C, A, B = model.M, model.K, model.C, model.A, model.B
        Z0 = K[None] + s[:, None, None] * C[None] + (s**2)[:, None, None] * M[None]
        D = table.D[self.design_index]                                               # (r, 17)
        F = B[None] + s[:, None, None] * A[None]                                     # (nf, 17, 5)
        sol = np.linalg.solve(Z0, np.concatenate([F, np.broadcast_to(D.T, (len(f),) + D.T.shape)], axis=2))
        n_in = B.shape[1]
        Xu, ZD = sol[..., :n_in], sol[..., n_in:]
        ox, ou = _output_operator(self.specs, s)
        self._HU = ox @ Xu + ou                                                      # (nf, n_out, 5)
        self._E = ox @ ZD                                                            # (nf, n_out, r)
        self._PU = D[None] @ Xu                                                      # (nf, r, 5)
        self._G = D[None] @ ZD                                                       # (nf, r, r)
        self._acc = np.array([o.quantity == ACCELERATION for o in self.specs])
        self._w2 = {kind: np.abs(iso2631.weighting(f, kind)) ** 2 for kind in ("Wk", "Wd")}
        self._memo: dict = {}     # base responses by speed set; small
        self._q_memo: dict = {}   # road weights by speeds and roads; small
        self._eye = np.eye(len(self.design_index))
        # The compiled kernel's layout: frequency last (contiguous), real and imaginary apart.
        self._w = np.ascontiguousarray(s.imag)
        self._Gri = _split(np.moveaxis(self._G, 0, -1))                              # (r, r, nf)
        self._Eri = _split(np.moveaxis(self._E, 0, -1))                              # (n_out, r, nf)
        self._acc_col = np.where(self._acc, np.cumsum(self._acc) - 1, -1).astype(np.int64)
        self._n_acc = int(self._acc.sum())
        self._r = len(self.design_index)
        self._calls: dict = {}    # compiled calls by speeds, roads, weighting and kernel; small

    @property
    def n_outputs(self) -> int:
        return len(self.specs)

    def _base_response(self, speeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Base-vehicle outputs Y0 (nf, n_out, ns) and design-element extensions P0 (nf, r, ns).

        Cached per speed set: they do not depend on the design.
        """
        key = speeds.tobytes()
        if key not in self._memo:
            if len(self._memo) > 64:
                self._memo.clear()
            T = (self.model.axle_x - self.model.axle_x[0])[None, :] / speeds[:, None]     # (ns, 5)
            b = np.exp(-self._s[:, None, None] * T.T[None])                                # (nf, 5, ns)
            Y0, P0 = self._HU @ b, self._PU @ b
            # The same in the compiled kernel's layout, (ns, n_out or r, nf).
            self._memo[key] = (Y0, P0, _split(np.transpose(Y0, (2, 1, 0))), _split(np.transpose(P0, (2, 1, 0))))
        return self._memo[key][:2]

    def _transfer(self, speeds: np.ndarray, dk: np.ndarray | None, dc: np.ndarray | None) -> np.ndarray:
        """Transfer functions laid out (n_design, nf, n_out, n_speed) for fast reductions."""
        Y0, P0 = self._base_response(speeds)
        r = self._r
        if r == 0 or dk is None:
            n_design = 1 if dk is None else dk.shape[0]
            return np.broadcast_to(Y0, (n_design,) + Y0.shape)
        delta = dk[:, None, :] + self._s[None, :, None] * dc[:, None, :]            # (nd, nf, r)
        lhs = delta[..., None] * self._G[None]
        lhs += self._eye
        y = np.linalg.solve(lhs, delta[..., None] * P0[None])                        # (nd, nf, r, ns)
        return Y0[None] - self._E[None] @ y

    def _check_design(self, dk, dc):
        r = self._r
        if dk is None and dc is None:
            return None, None
        # The usual call, checked without copies. ``dtype is`` (measured 0.15 us a test against
        # 0.42 for the chained ``==``) sends a non-native float64 to the general path below.
        if (type(dk) is np.ndarray and type(dc) is np.ndarray and dk.dtype is _FLOAT and dc.dtype is _FLOAT
                and dk.ndim == 2 and dk.shape == dc.shape and dk.shape[1] == r):
            return dk, dc
        dk = np.atleast_2d(np.zeros((1, r)) if dk is None else np.asarray(dk, dtype=float))
        dc = np.atleast_2d(np.zeros_like(dk) if dc is None else np.asarray(dc, dtype=float))
        if dk.shape != dc.shape or dk.shape[1] != r:
            raise ParameterError("dk, dc", (dk.shape, dc.shape),
                                 f"must both have shape (n_design, {r}) for {self.design_elements}")
        return dk, dc

    def transfer(self, speeds, dk=None, dc=None) -> np.ndarray:
        """Output transfer functions for designs and speeds.

        Parameters
        ----------
        speeds : array_like, shape (n_speed,)
            Speeds in m/s.
        dk, dc : array_like, shape (n_design, r), optional
            Stiffness and damping of the design elements, as changes from the base
            (``absolute_to_delta`` converts). Omitted: the base vehicle only.

        Returns
        -------
        ndarray, complex, shape (n_design, n_speed, nf, n_out)
        """
        speeds = np.atleast_1d(np.asarray(speeds, dtype=float))
        dk, dc = self._check_design(dk, dc)
        return np.moveaxis(self._transfer(speeds, dk, dc), -1, 1)

    def absolute_to_delta(self, k, c):
        """Changes from the base for absolute design-element stiffness ``k`` and damping ``c``."""
        return np.asarray(k, dtype=float) - self.k0, np.asarray(c, dtype=float) - self.c0

    def road_weights(self, roads: list[RoadPSD], speeds) -> np.ndarray:
        """Integration weights times road PSD, w_f G_road(f; V): (n_speed, nf, n_road), cached."""
        speeds = np.atleast_1d(np.asarray(speeds, dtype=float))
        key = (speeds.tobytes(), tuple(roads))
        if key not in self._q_memo:
            if len(self._q_memo) > 64:
                self._q_memo.clear()
            self._q_memo[key] = self._road_weights(roads, speeds)
        return self._q_memo[key]

    def _road_weights(self, roads, speeds):
        return np.stack([np.stack([self.frequencies.weights * np.asarray(r.temporal_psd(self.frequencies.f, v))
                                   for r in roads], axis=-1) for v in speeds])

    def mean_squares(self, speeds, roads: list[RoadPSD], dk=None, dc=None,
                     weighting: str = "Wk", chunk: int = 16, kernel: str | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Mean squares of every output for designs x speeds x roads.

        Parameters
        ----------
        speeds : array_like (n_speed,)
            m/s.
        roads : list of RoadPSD
        dk, dc : array_like (n_design, r), optional
            Design-element changes from the base.
        weighting : {"Wk", "Wd"}
            ISO 2631-1 weighting for the weighted acceleration mean squares.
        chunk : int
            Designs per internal block of the "numpy" kernel: small blocks stay in cache
            (16 measured fastest).
        kernel : {"compiled", "loop", "numpy"}, optional
            Implementation (``KERNELS``); default "compiled" if numba is installed. All give
            the same numbers to rounding.

        Returns
        -------
        ms : ndarray (n_design, n_speed, n_road, n_out)
            Unweighted mean squares (unit^2), paper eqs. 11 and 14 with exact band edges.
        msw : ndarray (n_design, n_speed, n_road, n_acc)
            |W|^2-weighted mean squares of the acceleration outputs ((m/s^2)^2), ISO 2631-1
            clause 6.4.2; ``acceleration_labels`` names their columns.

        Notes
        -----
        A compiled call keeps its kernel and arguments (all but the designs) by speeds, roads,
        weighting and kernel: a repeated call with equal ones checks only the designs.
        """
        key = None
        if dk is not None:
            # A compiled call already made with these speeds, roads, weighting and kernel: its
            # kernel and checked arguments are kept (``_calls``), only the design is checked. Measured
            # on one design (r = 6, 200 frequencies), the general path below costs 10-14 us of
            # Python before the kernel's 60-65 us.
            key = _call_key(speeds, roads, weighting, kernel)
            try:
                call = self._calls.get(key)
            except TypeError:  # an unhashable argument (e.g. an array among the speeds)
                call = key = None
            if call is not None:
                dk, dc = self._check_design(dk, dc)
                return self._run_compiled(call, dk, dc)
        speeds = np.atleast_1d(np.asarray(speeds, dtype=float))
        dk, dc = self._check_design(dk, dc)
        if weighting not in self._w2:
            raise unknown_name_error("weighting", weighting, tuple(self._w2))
        compiled = self._use_compiled(kernel, self._r, len(speeds))
        if compiled is not None and dk is not None and self._r:
            call = self._compiled_call(compiled, speeds, roads, weighting)
            if key is not None:
                if len(self._calls) > 64:
                    self._calls.clear()
                self._calls[key] = call
            return self._run_compiled(call, dk, dc)
        q = self.road_weights(roads, speeds)                                          # (ns, nf, nr)
        qw = q * self._w2[weighting][None, :, None]
        n_design = 1 if dk is None else dk.shape[0]
        ms = np.empty((n_design, len(speeds), len(roads), self.n_outputs))
        msw = np.empty((n_design, len(speeds), len(roads), int(self._acc.sum())))
        for lo in range(0, n_design, chunk):
            hi = min(lo + chunk, n_design)
            H = self._transfer(speeds, None if dk is None else dk[lo:hi], None if dc is None else dc[lo:hi])
            power = H.real**2 + H.imag**2                                             # (nd, nf, no, ns)
            power = np.moveaxis(power, -1, 1)                                         # (nd, ns, nf, no)
            ms[lo:hi] = np.swapaxes(np.swapaxes(power, 2, 3) @ q[None], 2, 3)
            msw[lo:hi] = np.swapaxes(np.swapaxes(power[..., self._acc], 2, 3) @ qw[None], 2, 3)
        return ms, msw

    @staticmethod
    def _use_compiled(name, r, n_speed=None):
        """The compiled kernel for r design elements (and n_speed speeds), None for the NumPy path
        (or r = 0)."""
        if name is None:
            return kernel.get(r, n_speed) if r else None
        if name not in KERNELS:
            raise unknown_name_error("kernel", name, KERNELS)
        if name == "numpy":
            return None
        if not kernel.available():
            raise ParameterError("kernel", name, "needs numba, which is not installed (pip install numba); "
                                 "use kernel='numpy'")
        return kernel.get(r, None if name == "loop" else n_speed) if r else None

    def _road_weights_split(self, roads, speeds, weighting):
        """Road weights in the kernel's layout (ns, nr, nf), unweighted and |W|^2-weighted; cached."""
        key = (speeds.tobytes(), tuple(roads), weighting)
        if key not in self._q_memo:
            if len(self._q_memo) > 64:
                self._q_memo.clear()
            q = self.road_weights(roads, speeds)
            qw = q * self._w2[weighting][None, :, None]
            self._q_memo[key] = (np.ascontiguousarray(np.swapaxes(q, 1, 2)),
                                 np.ascontiguousarray(np.swapaxes(qw, 1, 2)))
        return self._q_memo[key]

    def _compiled_call(self, compiled, speeds, roads, weighting):
        """The kernel and its arguments but the designs and outputs, for ``_run_compiled``."""
        self._base_response(speeds)
        _, _, (Y0r, Y0i), (P0r, P0i) = self._memo[speeds.tobytes()]
        q, qw = self._road_weights_split(roads, speeds, weighting)
        fixed = (self._w, *self._Gri, *self._Eri, Y0r, Y0i, P0r, P0i, q, qw, self._acc_col)
        n_speed, n_road = len(speeds), len(roads)
        return compiled, fixed, (n_speed, n_road, len(self.specs)), (n_speed, n_road, self._n_acc)

    def _run_compiled(self, call, dk, dc):
        """Mean squares of the checked designs (dk, dc) by a call of ``_compiled_call``."""
        compiled, fixed, ms_shape, msw_shape = call
        nd = dk.shape[0]
        ms = np.empty((nd, *ms_shape))
        msw = np.empty((nd, *msw_shape))
        i = compiled(*fixed, np.ascontiguousarray(dk), np.ascontiguousarray(dc), ms, msw)
        if i >= 0:
            raise ParameterError("dk, dc", f"design {i}: dk={dk[i].tolist()}, dc={dc[i].tolist()}",
                                 "make the dynamic stiffness singular at a grid frequency")
        return ms, msw

    def mean_squares_gradient(self, speeds, roads: list[RoadPSD], dk, dc, weighting: str = "Wk",
                              kernel: str | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Mean squares of one design on speed-road pairs, with their derivatives in closed form.

        With L = I + Delta G and L y = Delta P0 (the Woodbury update, module docstring), a change
        dDelta of the design elements gives L dy = dDelta (P0 - G y), so the output changes by
        dH = -E L^-1 dDelta (P0 - G y): for element e, dH/dDelta_e = -W[:, e] (D X)_e with
        W = E L^-1 and D X = P0 - G y the elements' extensions. With Delta_e = dk_e + s dc_e,
        d|H|^2/d dk_e = 2 Re(conj(H) dH/dDelta_e) and d|H|^2/d dc_e = 2 Re(conj(H) s dH/dDelta_e);
        the mean squares sum them with the quadrature weights times the road PSD (paper eq. 11).
        The values equal ``mean_squares`` to rounding; the derivatives are exact (no finite
        differences), and W does not depend on speed, so it is formed once per frequency.

        Parameters
        ----------
        speeds : array_like (n_pair,)
            m/s, one per pair.
        roads : list of RoadPSD (n_pair,)
            The road of each pair.
        dk, dc : array_like (r,)
            One design's changes from the base (``absolute_to_delta``).
        weighting : {"Wk", "Wd"}
            ISO 2631-1 weighting of the weighted acceleration mean squares.
        kernel : {"compiled", "numpy"}, optional
            Implementation (``KERNELS``); default "compiled" if numba is installed.

        Returns
        -------
        ms : ndarray (n_pair, n_out)
            Unweighted mean squares, as ``mean_squares`` gives them.
        msw : ndarray (n_pair, n_acc)
            |W|^2-weighted mean squares of the acceleration outputs.
        dms : ndarray (n_pair, n_out, 2 r)
            d ms / d(dk, dc): the first r columns by dk, the last r by dc.
        dmsw : ndarray (n_pair, n_acc, 2 r)
            The same for ``msw``.
        """
        speeds = np.atleast_1d(np.asarray(speeds, dtype=float))
        if len(roads) != len(speeds):
            raise ParameterError("roads", len(roads), f"must name one road per speed ({len(speeds)} speeds)")
        if weighting not in self._w2:
            raise unknown_name_error("weighting", weighting, tuple(self._w2))
        dk, dc = self._check_design(np.reshape(np.asarray(dk, dtype=float), (1, -1)),
                                    np.reshape(np.asarray(dc, dtype=float), (1, -1)))
        # The pairs' speeds and road weights are cached: an NLP asks for the same pairs at
        # every iteration.
        key = (speeds.tobytes(), tuple(roads), weighting, "pairs")
        if key not in self._q_memo:
            if len(self._q_memo) > 64:
                self._q_memo.clear()
            unique, pair_speed = np.unique(speeds, return_inverse=True)
            pair = np.arange(len(speeds))
            q = np.ascontiguousarray(self.road_weights(roads, speeds)[pair, :, pair])   # (n_pair, nf)
            self._q_memo[key] = (q, q * self._w2[weighting][None, :], unique, pair_speed.astype(np.int64))
        q, qw, unique, pair_speed = self._q_memo[key]
        Y0, P0 = self._base_response(unique)                          # (nf, no, nu), (nf, r, nu)
        compiled = self._gradient_kernel(kernel)
        if compiled is None:
            return self._gradient_numpy(Y0, P0, q, qw, pair_speed, dk[0], dc[0])
        r, n_pair = len(self.design_index), len(speeds)
        ms, msw = np.empty((n_pair, self.n_outputs)), np.empty((n_pair, self._n_acc))
        dms, dmsw = np.empty((n_pair, self.n_outputs, 2 * r)), np.empty((n_pair, self._n_acc, 2 * r))
        _, _, (Y0r, Y0i), (P0r, P0i) = self._memo[unique.tobytes()]     # the kernel's layout
        i = compiled(self._w, *self._Gri, *self._Eri, Y0r, Y0i, P0r, P0i, q, qw, pair_speed,
                     self._acc_col, dk[0], dc[0], ms, msw, dms, dmsw)
        if i >= 0:
            raise ParameterError("dk, dc", f"dk={dk[0].tolist()}, dc={dc[0].tolist()}",
                                 f"make the dynamic stiffness singular at {self.frequencies.f[i]:.4g} Hz")
        return ms, msw, dms, dmsw

    @classmethod
    def _gradient_kernel(cls, name):
        """The compiled gradient kernel, None for the NumPy path."""
        return kernel.gradient() if cls._use_compiled(name, 1) is not None else None

    def _gradient_numpy(self, Y0, P0, q, qw, pair_speed, dk, dc):
        """``mean_squares_gradient`` with stacked NumPy operations: the reference path."""
        s = self._s
        delta = dk[None, :] + s[:, None] * dc[None, :]                # (nf, r)
        lhs = delta[:, :, None] * self._G
        lhs += self._eye
        try:
            Linv = np.linalg.inv(lhs)                                 # (nf, r, r)
        except np.linalg.LinAlgError:
            raise ParameterError("dk, dc", f"dk={dk.tolist()}, dc={dc.tolist()}",
                                 "make the dynamic stiffness singular at a grid frequency") from None
        y = Linv @ (delta[:, :, None] * P0)                           # (nf, r, nu)
        H = Y0 - self._E @ y                                          # (nf, no, nu)
        DX = P0 - self._G @ y                                         # (nf, r, nu)
        W = self._E @ Linv                                            # (nf, no, r)
        # g[f, o, e, u] = conj(H) dH/dDelta_e; its real part gives d/dk, that of s g d/dc.
        g = -np.conj(H)[:, :, None, :] * W[:, :, :, None] * DX[:, None, :, :]
        dpow = 2.0 * np.concatenate([g.real, (s[:, None, None, None] * g).real], axis=2)   # (nf, no, 2r, nu)
        power = H.real**2 + H.imag**2                                 # (nf, no, nu)
        acc = self._acc
        ms = np.einsum("pf,fop->po", q, power[:, :, pair_speed])
        msw = np.einsum("pf,fop->po", qw, power[:, acc][:, :, pair_speed])
        dms = np.einsum("pf,foep->poe", q, dpow[..., pair_speed])
        dmsw = np.einsum("pf,foep->poe", qw, dpow[:, acc][..., pair_speed])
        return ms, msw, dms, dmsw

    @property
    def acceleration_labels(self) -> list[str]:
        return [o.location for o in self.specs if o.quantity == ACCELERATION]


@dataclass
class RideResult:
    """Response of a vehicle to a random road at one speed.

    Attributes
    ----------
    model : RideModel
    road : RoadPSD
    speed : float
        m/s.
    frequencies : FrequencyGrid
    H : ndarray, complex, (nf, n_out)
        Output transfer functions per metre of road under the steer axle.
    specs : list of OutputSpec
    """

    model: RideModel
    road: RoadPSD
    speed: float
    frequencies: FrequencyGrid
    H: np.ndarray
    specs: list[OutputSpec]
    _index: dict = field(init=False, repr=False)

    def __post_init__(self):
        self._index = {o.label: i for i, o in enumerate(self.specs)}

    # --------------------------------------------------------------- lookups
    @property
    def f(self) -> np.ndarray:
        return self.frequencies.f

    @property
    def speed_kmh(self) -> float:
        return self.speed * 3.6

    def locations(self, quantity: str = ACCELERATION) -> list[str]:
        """Location names available for ``quantity``."""
        return output_locations(self.specs, quantity)

    def _col(self, quantity: str, location: str) -> int:
        label = f"{quantity}:{location}"
        if label not in self._index:
            raise unknown_name_error(f"{quantity} location", location, self.locations(quantity))
        return self._index[label]

    @cached_property
    def road_psd(self) -> np.ndarray:
        """Road elevation PSD under the steer axle on the grid (m^2/Hz)."""
        return np.asarray(self.road.temporal_psd(self.f, self.speed))

    def psd(self, location: str, quantity: str = ACCELERATION) -> np.ndarray:
        """One-sided PSD of an output on the grid (unit^2/Hz), paper eq. 11."""
        h = self.H[:, self._col(quantity, location)]
        return (h.real**2 + h.imag**2) * self.road_psd

    # --------------------------------------------------------------- RMS values
    def rms(self, location: str, quantity: str = ACCELERATION) -> float:
        """Unweighted RMS over the grid's range (m/s^2, m or N)."""
        return math.sqrt(float(self.frequencies.weights @ self.psd(location, quantity)))

    def weighted_rms(self, location: str = "seat", weighting: str = "Wk") -> float:
        """ISO 2631-1 frequency-weighted RMS acceleration a_w (m/s^2), clause 6.4.2."""
        w2 = np.abs(iso2631.weighting(self.f, weighting)) ** 2
        return math.sqrt(float(self.frequencies.weights @ (w2 * self.psd(location))))

    def comfort(self, location: str = "seat") -> str:
        """ISO 2631-1 Annex C comfort label of a_w at ``location``."""
        return iso2631.comfort_label(self.weighted_rms(location))

    def stroke_rms(self, element: str) -> float:
        """RMS relative displacement across an element (m)."""
        return self.rms(element, STROKE)

    def tyre_force_rms(self, axle: str) -> float:
        """RMS dynamic tyre force of an axle (N)."""
        return self.rms(axle, TYRE_FORCE)

    def dynamic_load_coefficient(self, axle: str) -> float:
        """DLC = RMS dynamic tyre force / static tyre load (Cebon, Handbook of Vehicle-Road
        Interaction, 1999, ch. 8)."""
        return self.tyre_force_rms(axle) / self._static_loads[axle]

    @cached_property
    def _static_loads(self) -> dict[str, float]:
        return self.model.statics().axle_loads["load_N"].to_dict()

    # --------------------------------------------------------------- bands
    def band_rms(self, weighting: str | None = None, method: str = "exact",
                 f_min: float | None = None, f_max: float | None = None) -> pd.DataFrame:
        """Third-octave band RMS acceleration (m/s^2): band centre x location.

        Parameters
        ----------
        weighting : {None, "Wk", "Wd"}
            None for unweighted band RMS a_i; else W_i a_i with W_i at the exact centre.
        method : {"exact", "paper", "paper-standard-edges"}
            "exact": the PSD integrated (Gauss-Legendre in ln f, evaluated afresh) over the
            standard edges fc 10^(-+1/20), clipped to the range. "paper": the
            paper's three-point trapezoid (eq. 13) over its edges 0.89 fc - 1.26 fc
            (eq. 12), which overlap; "paper-standard-edges": eq. 13 on the standard edges.
        """
        methods = ("exact", "paper", "paper-standard-edges")
        if method not in methods:
            raise unknown_name_error("method", method, methods)
        f_lo, f_hi = f_min or self.frequencies.f_min, f_max or self.frequencies.f_max
        bands = iso2631.third_octave_bands(f_lo, f_hi)
        if method == "exact":
            # Each band, clipped to the range, is split into equal Gauss-Legendre panels in ln f,
            # so the bands tile [f_lo, f_hi] and their mean squares add up to the overall one.
            # The axle delays put a ripple of period 1/T Hz on the PSD (T: delay to the last
            # axle); one 8-node panel per band misses it above ~15 Hz by up to 5 % in a band's
            # mean square, and a lightly damped mode inside a narrow band by 5e-5. The panels
            # below keep the bands checked in tests/test_survivors.py within 1e-5 of adaptive
            # quadrature.
            lo = np.maximum(bands["lower"].to_numpy(), f_lo)
            hi = np.minimum(bands["upper"].to_numpy(), f_hi)
            delay = float(axle_delays(self.model, self.speed).max())
            panels = np.maximum(BAND_MIN_PANELS,
                                np.ceil(BAND_PANELS_PER_RIPPLE * (hi - lo) * delay)).astype(int)
            x, wx = np.polynomial.legendre.leggauss(PANEL_ORDER)
            edges = [np.linspace(np.log(a), np.log(b), n + 1) for a, b, n in zip(lo, hi, panels)]
            left = np.concatenate([e[:-1] for e in edges])[:, None]
            half = np.concatenate([np.diff(e) for e in edges])[:, None] / 2
            f_nodes = np.exp(left + half * (1 + x[None])).ravel()
            w_nodes = (half * wx[None]).ravel() * f_nodes
            band_of = np.repeat(np.repeat(np.arange(len(lo)), panels), PANEL_ORDER)
            H = direct_transfer(self.model, f_nodes, self.speed, self.specs)
            G = np.asarray(self.road.temporal_psd(f_nodes, self.speed))
        cols = {}
        for loc in self.locations(ACCELERATION):
            if method == "exact":
                h = H[:, self._col(ACCELERATION, loc)]
                ms = np.bincount(band_of, (h.real**2 + h.imag**2) * G * w_nodes, minlength=len(lo))
            else:
                ms = iso2631.paper_band_mean_square(
                    lambda f, loc=loc: self.psd_function(loc)(f), bands,
                    edges="paper" if method == "paper" else "standard")
            a = np.sqrt(ms)
            if weighting is not None:
                a = a * iso2631.weighting_magnitude(bands["centre"].to_numpy(), weighting)
            cols[loc] = a
        return pd.DataFrame(cols, index=pd.Index(bands["centre"].to_numpy(), name="centre_hz"))

    def psd_function(self, location: str, quantity: str = ACCELERATION):
        """A callable f (Hz) -> PSD of an output at arbitrary frequencies (direct solve)."""
        col = self._col(quantity, location)

        def psd(f):
            f = np.atleast_1d(np.asarray(f, dtype=float))
            h = direct_transfer(self.model, f, self.speed, self.specs)[:, col]
            return (h.real**2 + h.imag**2) * np.asarray(self.road.temporal_psd(f, self.speed))
        return psd

    # --------------------------------------------------------------- summaries
    def to_pandas(self) -> pd.DataFrame:
        """One row per output: quantity, location, unit, rms, and for accelerations a_w (Wk),
        a_w in g and the comfort label; for tyres the dynamic load coefficient."""
        rows = []
        for o in self.specs:
            row = {"quantity": o.quantity, "location": o.location, "unit": o.unit,
                   "rms": self.rms(o.location, o.quantity)}
            if o.quantity == ACCELERATION:
                aw = self.weighted_rms(o.location)
                row.update(weighted_rms=aw, weighted_rms_g=aw / 9.80665,
                           rms_g=row["rms"] / 9.80665, comfort=iso2631.comfort_label(aw))
            if o.quantity == TYRE_FORCE:
                row["dlc"] = self.dynamic_load_coefficient(o.location)
            rows.append(row)
        return pd.DataFrame(rows)

    def summary(self) -> dict:
        """JSON-ready summary with stable keys (documented in README, 'evaluate --json')."""
        df = self.to_pandas()
        acc = df[df["quantity"] == ACCELERATION]
        out = {
            "road": {"name": self.road.name, "csp": self.road.csp, "waviness": self.road.waviness},
            "speed_kmh": self.speed_kmh,
            "frequency_range_hz": [self.frequencies.f_min, self.frequencies.f_max],
            "acceleration": {r.location: {"weighted_rms_ms2": r.weighted_rms, "weighted_rms_g": r.weighted_rms_g,
                                          "rms_ms2": r.rms, "rms_g": r.rms_g, "comfort": r.comfort}
                             for r in acc.itertuples()},
            "stroke_rms_m": {r.location: r.rms for r in df[df["quantity"] == STROKE].itertuples()},
            "tyre_force": {r.location: {"rms_N": r.rms, "dlc": r.dlc}
                           for r in df[df["quantity"] == TYRE_FORCE].itertuples()},
        }
        return out


def ride(vehicle_or_model: Vehicle | RideModel | None = None, road: str | RoadPSD = "smooth-highway",
         speed_kmh: float = 60.0, frequencies: FrequencyGrid | None = None) -> RideResult:
    """Response of a vehicle on a random road: the evaluator's top-level entry point.

    Parameters
    ----------
    vehicle_or_model : Vehicle or RideModel, optional
        Default: the reference vehicle.
    road : str or RoadPSD
        A Wong surface name, ``"iso8608-C"`` and so on, or a ``RoadPSD``.
    speed_kmh : float
        Speed in km/h (> 0).
    frequencies : FrequencyGrid, optional
        Default 0.1-50 Hz, ``N_PANELS * PANEL_ORDER`` points.

    Examples
    --------
    >>> r = ride(Vehicle.reference(), "rough-runway", 60)
    >>> r.weighted_rms("seat"), r.comfort("seat")
    """
    model = as_model(vehicle_or_model)
    road_psd = get_road(road)
    speed = kmh_to_ms(speed_kmh)
    frequencies = FrequencyGrid() if frequencies is None else frequencies
    specs = output_specs(model)
    H = direct_transfer(model, frequencies.f, speed, specs)
    return RideResult(model=model, road=road_psd, speed=speed, frequencies=frequencies, H=H, specs=specs)
