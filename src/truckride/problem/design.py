"""Design space, scenarios, objective and constraints: ``DesignProblem.evaluate``.

A design is a vector of named vehicle parameters (dotted names of ``Vehicle.replace``). The
problem evaluates it on every scenario (road x speed x load case) and returns, by name, the
objective (scenario-weighted RMS of a_w), every a_w, and every constraint margin, with
margin >= 0 meaning satisfied. Grid, NLP and reports all call this one evaluation.

DesignLimits are declared once, as data, in :mod:`truckride.problem.margins` (axle loads, ride
heights and attitudes, travel to the end stops, tyre contact); this module fills the views they
read. Statics include levelling (``truckride.physics.model.solve_statics``), and offsets and heights are
measured from the reference state, the first load case at the baseline design (docs/constraints.md,
"Ride heights"). Margins are relative to their limits, >= 0 when satisfied.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
import pandas as pd

from truckride.errors import ParameterError, unknown_name_error
from truckride.problem.limits import LimitSet, limit_set
from truckride.problem.margins import (Margin, StaticView, Views, build_catalogue, check_upper_bounds,
                                       is_feasible)
from truckride.physics.equivalent import (RATE_LAW_MODELS, RateTerms, equivalent_mean_squares, rate_laws, rate_terms,
                                          velocity_outputs)
from truckride.physics.model import (GRAVITY, RideModel, StaticsUpdate, attitude, height_points, heights_at,
                                     point_heights, solve_statics, static_offset)
from truckride.physics.response import (ACCELERATION, STROKE, TYRE_FORCE, FrequencyGrid, RideEvaluator,
                                        output_locations, output_specs)
from truckride.physics.road import RoadPSD, custom_road, get_road
from truckride.physics.vehicle import Vehicle

SCALES = ("log", "linear")


@dataclass(frozen=True)
class Variable:
    """One design variable.

    Parameters
    ----------
    name : str
        Dotted vehicle parameter name, e.g. ``"seat.stiffness"``.
    lower, upper : float
        Bounds in the parameter's SI unit.
    scale : {"log", "linear"}
        Spacing of grid levels and the NLP's scaling.
    levels : int
        Number of grid levels (>= 1; 1 means the midpoint).
    """

    name: str
    lower: float
    upper: float
    scale: str = "log"
    levels: int = 3

    def __post_init__(self):
        for attr in ("lower", "upper"):
            value = getattr(self, attr)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ParameterError(f"{self.name}.{attr}", value, "must be a finite number")
            object.__setattr__(self, attr, float(value))
        if self.upper <= self.lower:
            raise ParameterError(f"{self.name}.upper", self.upper,
                                 f"must exceed lower = {self.lower!r} (the bounds are reversed or empty)")
        if self.scale not in SCALES:
            raise unknown_name_error(f"{self.name}.scale", self.scale, SCALES)
        if self.scale == "log" and self.lower <= 0:
            raise ParameterError(f"{self.name}.lower", self.lower, "must be > 0 on a log scale")
        if isinstance(self.levels, bool) or not isinstance(self.levels, int) or self.levels < 1:
            raise ParameterError(f"{self.name}.levels", self.levels, "must be an integer >= 1 (an empty grid)")

    def level_values(self) -> np.ndarray:
        """Grid levels from lower to upper (geometric on a log scale).

        Levels are rounded to 12 significant digits so that, e.g., the geometric middle of
        2e3 and 32e3 is 8000 exactly rather than 8000.000000000003.
        """
        if self.levels == 1:
            values = np.array([self.from_unit(0.5)])
        elif self.scale == "log":
            values = np.geomspace(self.lower, self.upper, self.levels)
        else:
            values = np.linspace(self.lower, self.upper, self.levels)
        return np.array([float(f"{v:.12g}") for v in values])

    def to_unit(self, value):
        """Map a value to [0, 1] (in log space on a log scale)."""
        value = np.asarray(value, dtype=float)
        if self.scale == "log":
            return np.log(value / self.lower) / math.log(self.upper / self.lower)
        return (value - self.lower) / (self.upper - self.lower)

    def from_unit(self, u):
        """Inverse of :meth:`to_unit`."""
        u = np.asarray(u, dtype=float)
        if self.scale == "log":
            return self.lower * (self.upper / self.lower) ** u
        return self.lower + u * (self.upper - self.lower)


#: Parameters the default design space tunes on the paper's layout, with bounds as factors of the
#: reference value (``default_variable_names`` gives them for any layout).
DEFAULT_VARIABLE_NAMES = (
    "seat.stiffness", "seat.damping",
    "cab.front_mount.stiffness", "cab.front_mount.damping",
    "cab.rear_mount.stiffness", "cab.rear_mount.damping",
    "fifth_wheel.stiffness", "fifth_wheel.damping",
    "component-1.stiffness", "component-1.damping",
    "component-2.stiffness", "component-2.damping",
)
DEFAULT_FACTORS = (0.25, 4.0)


def default_variable_names(vehicle: Vehicle | None = None) -> tuple[str, ...]:
    """The default design space of a vehicle: seat, cab mounts, fifth wheel and the mount of each
    of its components (stiffness and damping); ``DEFAULT_VARIABLE_NAMES`` on the paper's layout."""
    vehicle = Vehicle.reference() if vehicle is None else vehicle
    fixed = tuple(n for n in DEFAULT_VARIABLE_NAMES if not n.startswith("component-"))
    return fixed + tuple(f"{c.name}.{p}" for c in vehicle.components for p in ("stiffness", "damping"))


def default_variables(vehicle: Vehicle | None = None, names=None,
                      factors=DEFAULT_FACTORS, levels: int = 3) -> list[Variable]:
    """Variables for ``names`` (default :func:`default_variable_names`) with log bounds at
    ``factors`` times the vehicle's values."""
    vehicle = Vehicle.reference() if vehicle is None else vehicle
    names = default_variable_names(vehicle) if names is None else names
    return [Variable(n, vehicle.get(n) * factors[0], vehicle.get(n) * factors[1], "log", levels)
            for n in names]


@dataclass(frozen=True)
class Scenario:
    """A road at a speed with a load case, weighted in the objective.

    Parameters
    ----------
    road : str, RoadPSD or dict
        A road name (``truckride.physics.road.road_names()``), a RoadPSD, or ``{csp, waviness, name}``.
    speed_kmh : float
    load_case : str
        Key of the problem's load cases (``"laden"``, ``"unladen"`` by default).
    weight : float
        Share in the scenario-weighted RMS (>= 0).
    tyre_sigma_factor, dlc_limit : float, optional
        This scenario's own tyre-contact criterion (see :class:`DesignLimits`).
    """

    road: str | RoadPSD
    speed_kmh: float
    load_case: str = "laden"
    weight: float = 1.0
    tyre_sigma_factor: float | None = None
    dlc_limit: float | None = None

    def __post_init__(self):
        road = self.road
        if isinstance(road, dict):  # a user's own surface: {csp, waviness[, name]}
            known = ("csp", "waviness", "name")
            for key in road:
                if key not in known:
                    raise unknown_name_error("scenario.road key", key, known)
            if "csp" not in road or "waviness" not in road:
                raise ParameterError("scenario.road", road, "a table needs csp and waviness")
            road = custom_road(road["csp"], road["waviness"], road.get("name", "custom"))
        object.__setattr__(self, "road", get_road(road))
        if isinstance(self.speed_kmh, bool) or not isinstance(self.speed_kmh, (int, float)) \
                or not math.isfinite(self.speed_kmh) or self.speed_kmh <= 0:
            raise ParameterError("scenario.speed_kmh", self.speed_kmh, "must be a finite speed > 0 km/h")
        if isinstance(self.weight, bool) or not isinstance(self.weight, (int, float)) \
                or not math.isfinite(self.weight) or self.weight < 0:
            raise ParameterError("scenario.weight", self.weight, "must be a finite number >= 0")
        if self.tyre_sigma_factor is not None:
            k = self.tyre_sigma_factor
            if isinstance(k, bool) or not isinstance(k, (int, float)) or not math.isfinite(k) or k <= 0:
                raise ParameterError("scenario.tyre_sigma_factor", k, "must be a finite number > 0")
        if self.dlc_limit is not None:
            _check_dlc("scenario.dlc_limit", self.dlc_limit)

    @property
    def label(self) -> str:
        return f"{self.load_case}:{self.road.name}@{self.speed_kmh:g}"


#: Default scenarios: the laden truck at two highway speeds on smooth highway (near the ISO
#: 8608 class B mean), on a class C road (an average secondary road, clearly rougher) at 60 km/h,
#: and the unladen truck at 60 km/h on smooth highway. The rough road and the unladen case
#: carry half weight in the objective: a share of the driving, not most of it.
DEFAULT_SCENARIOS = (
    Scenario("smooth-highway", 60.0, "laden", 1.0),
    Scenario("smooth-highway", 90.0, "laden", 1.0),
    Scenario("iso8608-C", 60.0, "laden", 0.5),
    Scenario("smooth-highway", 60.0, "unladen", 0.5),
)


def _limit(default, unit: str, doc: str):
    """A DesignLimits field with its unit and meaning (read by the study-file schema)."""
    if isinstance(default, (list, tuple, dict)):
        return field(default_factory=lambda: type(default)(default), metadata={"unit": unit, "doc": doc})
    return field(default=default, metadata={"unit": unit, "doc": doc})


_LINEARISED_KEYS = ("name", "value", "limit", "at", "slope", "unit", "meaning")


def _check_linearised(limits) -> list[dict]:
    """``constraints.linearised_limits`` checked and copied (numbers as floats)."""
    fld = "constraints.linearised_limits"
    if not isinstance(limits, (list, tuple)):
        raise ParameterError(fld, limits, "must be a list of tables (name, value, limit, at, slope, unit, meaning)")
    out = []
    for i, lim in enumerate(limits):
        here = f"{fld}[{i}]"
        if not isinstance(lim, dict):
            raise ParameterError(here, lim, "must be a table with keys " + ", ".join(_LINEARISED_KEYS))
        for key in lim:
            if key not in _LINEARISED_KEYS:
                raise unknown_name_error(f"{here} key", key, _LINEARISED_KEYS)
        for key in _LINEARISED_KEYS:
            if key not in lim:
                raise ParameterError(f"{here}.{key}", None, "is missing")
        name = lim["name"]
        if not isinstance(name, str) or not name or not all(ch.isalnum() or ch in ".-_" for ch in name):
            raise ParameterError(f"{here}.name", name, "must be a non-empty name of letters, digits and .-_")
        for key, positive in (("value", False), ("limit", True)):
            v = lim[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (positive and v <= 0):
                raise ParameterError(f"{here}.{key}", v, "must be a finite number" + (" > 0" if positive else ""))
        for key in ("at", "slope"):
            table = lim[key]
            if not isinstance(table, dict) or not table:
                raise ParameterError(f"{here}.{key}", table, "must be a table of variable name -> number")
            for n, v in table.items():
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise ParameterError(f"{here}.{key}.{n}", v, "must be a finite number")
        missing = [n for n in lim["slope"] if n not in lim["at"]]
        if missing:
            raise ParameterError(f"{here}.at.{missing[0]}", None, "is missing: every slope variable needs its at value")
        for key in ("unit", "meaning"):
            if not isinstance(lim[key], str):
                raise ParameterError(f"{here}.{key}", lim[key], "must be a string")
        out.append({"name": name, "value": float(lim["value"]), "limit": float(lim["limit"]),
                    "at": {str(n): float(v) for n, v in lim["at"].items()},
                    "slope": {str(n): float(v) for n, v in lim["slope"].items()},
                    "unit": lim["unit"], "meaning": lim["meaning"]})
    return out


@dataclass(frozen=True)
class DesignLimits:
    """Limits of the design problem, each with what it stands for (the margins themselves are
    declared once in :mod:`truckride.problem.margins`; docs/constraints.md, "Limits").

    Travel to the end stops is the vehicle file's (``bump_travel``, ``rebound_travel`` of each
    suspension element); the limits here are the vehicle-independent ones. A limit of ``inf``
    switches its check off.

    Parameters
    ----------
    axle_limits : str, dict or LimitSet
        Legal static axle loads: ``"us-federal"`` (23 CFR 658.17), ``"eu-96-53"``,
        ``"eu-96-53-air"`` (Directive 96/53/EC Annex I) or user values.
    coupling_height_m : (float, float)
        Band for the coupling (fifth-wheel plate) height in every load case, m. Default
        1.15-1.30 m: the heights general-cargo van semi-trailers are built for (North American
        dry vans 47-49 in, 1.19-1.25 m, reefers up to 51 in, 1.30 m; the ISO 1726-1
        interchangeability standard fixes the coupling interface). Set your trailer's band.
    coupling_height_change_m : float
        Largest change of coupling height between the first load case and another, m. Default
        0.05 m, the spread of one trailer type's height range above: beyond it the trailer's
        pitch and the landing-gear height for (un)coupling change noticeably.
    rear_deck_height_change_m : float
        Largest change of the trailer's rear deck height between load cases, m. Default 0.10 m:
        loading-dock compatibility (dock heights are built for trailer beds of 1.2-1.3 m, 48-52
        in; the dock leveller takes up the rest).
    trailer_pitch_deg : float
        Largest trailer deck pitch against the road, degrees. Default 1.0: a semi-trailer is set
        up to run level so that its axles share load and the fifth-wheel plate bears evenly; a
        degree over a 12 m deck is a 0.2 m height difference.
    cab_pitch_deg : float
        Largest cab pitch against the tractor frame, degrees. Default 1.0: a design judgement
        (no standard); the cab's rear locks, tilt pivots and gear-shift and steering linkages are
        set at the design attitude.
    sigma_factor : float
        k in "static offset + k sigma" of every travel constraint. Default 3: a Gaussian stroke
        exceeds k sigma on one side 0.13 % of the time, about one end-stop contact a minute at
        the seat's 1.5 Hz (Rice's level-crossing rate nu0 exp(-k^2 / 2)).
    travel_sigma_factors : dict of str to float
        k of the travel constraints of single elements (element name -> k > 0), in place of
        ``sigma_factor``. Default none. A study's time-domain acceptance
        (``truckride.study.acceptance``) raises an element's k where the nonlinear model hits
        that element's end stops more often than the baseline does: a Gaussian rule is a proxy
        for the contacts, and friction's stick-slip is not Gaussian.
    tyre_contact : bool
        Check tyre contact (below) on every scenario.
    tyre_sigma_factor : float
        k of tyre contact: k sigma of the dynamic tyre force below the static load (DLC <= 1/k).
        Default 3, as ``sigma_factor``. A scenario may set its own.
    dlc_limit : float, optional
        Instead of ``tyre_sigma_factor``, DLC <= this limit (e.g. a road-friendliness target).
        A scenario may set its own.
    linearised_limits : list of dict
        Limits on quantities only the time domain gives, each as a first-order model of the
        design variables about a design: ``value + sum(slope[v] * (x[v] - at[v])) <= limit``.
        Keys: ``name`` (letters, digits, ``.-_``), ``value``, ``limit`` (> 0), ``at`` and
        ``slope`` (variable name -> number), ``unit``, ``meaning``. Default none. A study's
        time-domain acceptance adds one for each event on which the chosen design's seat VDV
        exceeds the baseline's (``truckride.study.acceptance``; docs/constraints.md).
    """

    axle_limits: Any = _limit("us-federal", "", "legal static axle-load limits: us-federal, eu-96-53, "
                              "eu-96-53-air or a table of limits")
    coupling_height_m: tuple = _limit((1.15, 1.30), "m", "band for the coupling (fifth-wheel plate) height "
                                      "in every load case, [lower, upper]")
    coupling_height_change_m: float = _limit(0.05, "m", "largest coupling height change between the first "
                                             "load case and another")
    rear_deck_height_change_m: float = _limit(0.10, "m", "largest rear deck height change between load cases")
    trailer_pitch_deg: float = _limit(1.0, "deg", "largest trailer deck pitch against the road")
    cab_pitch_deg: float = _limit(1.0, "deg", "largest cab pitch against the tractor frame")
    sigma_factor: float = _limit(3.0, "", "k in static offset + k sigma of every travel constraint")
    travel_sigma_factors: dict = _limit({}, "", "k of single elements' travel constraints (element name -> k), "
                                        "in place of sigma_factor")
    tyre_contact: bool = _limit(True, "", "check that the tyres stay on the road")
    tyre_sigma_factor: float = _limit(3.0, "", "k of tyre contact: k sigma of the dynamic tyre force "
                                      "below the static load")
    dlc_limit: float | None = _limit(None, "", "instead of tyre_sigma_factor: RMS dynamic tyre force / "
                                     "static load at most this")
    linearised_limits: list = _limit([], "", "limits on time-domain quantities (an event's VDV) as a linear "
                                     "model of the design variables: value + slope . (x - at) <= limit")

    def __post_init__(self):
        for name in ("coupling_height_change_m", "rear_deck_height_change_m", "trailer_pitch_deg",
                     "cab_pitch_deg", "sigma_factor", "tyre_sigma_factor"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value) \
                    or value <= 0:
                raise ParameterError(f"constraints.{name}", value, "must be a number > 0 (inf switches it off)")
            object.__setattr__(self, name, float(value))
        factors = self.travel_sigma_factors
        if not isinstance(factors, dict):
            raise ParameterError("constraints.travel_sigma_factors", factors,
                                 "must be a table of element name -> k > 0, e.g. { seat = 3.5 }")
        for name, value in factors.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0 \
                    or math.isnan(value):
                raise ParameterError(f"constraints.travel_sigma_factors.{name}", value,
                                     "must be a number > 0 (inf switches the element's travel check off)")
        object.__setattr__(self, "travel_sigma_factors", {str(n): float(v) for n, v in factors.items()})
        band = self.coupling_height_m
        if isinstance(band, (str, bytes)) or not hasattr(band, "__len__") or len(band) != 2 \
                or any(isinstance(b, bool) or not isinstance(b, (int, float)) or math.isnan(b) for b in band) \
                or not band[0] < band[1]:
            raise ParameterError("constraints.coupling_height_m", band,
                                 "must be [lower, upper] in m with lower < upper (-inf/inf for no limit)")
        object.__setattr__(self, "coupling_height_m", (float(band[0]), float(band[1])))
        if not isinstance(self.tyre_contact, bool):
            raise ParameterError("constraints.tyre_contact", self.tyre_contact, "must be true or false")
        if self.dlc_limit is not None:
            _check_dlc("constraints.dlc_limit", self.dlc_limit)
            object.__setattr__(self, "dlc_limit", float(self.dlc_limit))
        object.__setattr__(self, "axle_limits", limit_set(self.axle_limits))
        object.__setattr__(self, "linearised_limits", _check_linearised(self.linearised_limits))


def _check_dlc(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or not 0 < value < 1:
        raise ParameterError(name, value, "must be a dynamic load coefficient in (0, 1)")


@dataclass(frozen=True)
class Objective:
    """Scenario-weighted RMS of a_w at one or more locations, summed with weights.

    J = sum_loc lambda_loc sqrt(sum_s w_s a_w,loc,s^2 / sum_s w_s), ISO 2631-1 a_w with
    ``weighting`` (Wk: vertical, seated). Default: the seat alone.
    """

    locations: dict = field(default_factory=lambda: {"seat": 1.0})
    weighting: str = "Wk"

    def __post_init__(self):
        if not self.locations:
            raise ParameterError("objective.locations", self.locations, "must name at least one location")
        for loc, w in self.locations.items():
            if not isinstance(w, (int, float)) or not math.isfinite(w) or w < 0:
                raise ParameterError(f"objective.locations.{loc}", w, "must be a weight >= 0")
        if self.weighting not in ("Wk", "Wd"):
            raise unknown_name_error("objective.weighting", self.weighting, ("Wk", "Wd"))


class DesignProblem:
    """The optimisation problem: variables, scenarios, objective and constraints.

    Parameters
    ----------
    variables : list of Variable, optional
        Default: ``default_variables()``, seat, cab-mount, fifth-wheel and component-mount
        stiffness and damping at 0.25-4 times the reference.
    scenarios : list of Scenario, optional
        Default ``DEFAULT_SCENARIOS``.
    objective : Objective, optional
    constraints : DesignLimits, optional
    load_cases : dict of str to Vehicle, optional
        Default: ``{"laden": Vehicle.reference(), "unladen": Vehicle.unladen()}``. The design
        applies to every load case (the same hardware carries either load).
    frequencies : FrequencyGrid, optional
    rate_laws : {"equivalent", "linear"}
        How the load cases' damper laws and Coulomb friction (their ``[nonlinear]`` tables)
        enter the mean squares: ``"equivalent"`` (default) linearises them statistically, per
        design and scenario (:mod:`truckride.physics.equivalent`); ``"linear"`` keeps each
        element's linear damping alone, as the paper's model does. Vehicles without such laws
        give the same numbers either way.

    Notes
    -----
    Picklable: the cached evaluators are rebuilt on first use in each process.
    """

    def __init__(self, variables=None, scenarios=None, objective=None, constraints=None,
                 load_cases=None, frequencies=None, rate_laws: str = "equivalent"):
        if rate_laws not in RATE_LAW_MODELS:
            raise unknown_name_error("rate_laws", rate_laws, RATE_LAW_MODELS)
        self.rate_laws = rate_laws
        self.load_cases = dict(load_cases) if load_cases is not None else {
            "laden": Vehicle.reference(), "unladen": Vehicle.unladen()}
        if not self.load_cases:
            raise ParameterError("load_cases", self.load_cases, "must hold at least one vehicle")
        base = self.base_vehicle
        self.variables = list(variables) if variables is not None else default_variables(base)
        if not self.variables:
            raise ParameterError("variables", [], "must name at least one design variable")
        names = base.parameter_names()
        seen = set()
        for var in self.variables:
            if var.name not in names:
                raise unknown_name_error("variable", var.name, names)
            if var.name in seen:
                raise ParameterError("variable", var.name, "is listed twice")
            seen.add(var.name)
            for bound in (var.lower, var.upper):  # vehicle validation decides what a bound may be
                for vehicle in self.load_cases.values():
                    try:
                        vehicle.replace({var.name: bound})
                    except ParameterError as exc:
                        raise ParameterError(f"{var.name} bounds", (var.lower, var.upper),
                                             f"the vehicle does not allow {bound!r}: {exc.allowed}") from None
        self.scenarios = list(scenarios) if scenarios is not None else list(DEFAULT_SCENARIOS)
        if not self.scenarios:
            raise ParameterError("scenarios", [], "must hold at least one scenario")
        labels = set()
        for sc in self.scenarios:
            if sc.load_case not in self.load_cases:
                raise unknown_name_error("scenario.load_case", sc.load_case, self.load_cases)
            if sc.label in labels:  # metric columns are named by label
                raise ParameterError("scenario", sc.label, "is listed twice (merge the two weights)")
            labels.add(sc.label)
        weights = np.array([sc.weight for sc in self.scenarios])
        if weights.sum() <= 0:
            raise ParameterError("scenario.weight", weights.tolist(), "must not all be zero")
        self.objective = objective or Objective()
        self.constraints = constraints or DesignLimits()
        self.frequencies = frequencies or FrequencyGrid()
        self._cache: dict = {}
        self._check_locations()

    # ------------------------------------------------------------------ configuration
    @classmethod
    def from_config(cls, config: dict, base_dir: str | None = None) -> DesignProblem:
        """Build a problem from a study configuration (the parsed study TOML).

        Keys (all optional): ``load_cases`` (name -> an embedded vehicle's name,
        ``truckride.physics.vehicle.EMBEDDED``, or a TOML path relative to ``base_dir``), ``variables``
        (list of Variable fields; or ``design`` with ``names``, ``factors``, ``levels``), ``scenarios`` (list of Scenario fields),
        ``objective`` (Objective fields), ``constraints`` (DesignLimits fields) and ``model``
        (``rate_laws``).
        """
        allowed = ("load_cases", "variables", "design", "scenarios", "objective", "constraints", "frequencies",
                   "model")
        for key in config:
            if key not in allowed:
                raise unknown_name_error("problem key", key, allowed)
        load_cases = None
        if "load_cases" in config:
            load_cases = {}
            for name, spec in config["load_cases"].items():
                load_cases[name] = Vehicle.load(spec, base_dir)
        base = next(iter(load_cases.values())) if load_cases else Vehicle.reference()
        variables = None
        if "variables" in config:
            variables = [_construct(Variable, v, "variable") for v in config["variables"]]
        elif "design" in config:
            d = dict(config["design"])
            names = d.pop("names", None)
            variables = default_variables(base, None if names is None else tuple(names),
                                          tuple(d.pop("factors", DEFAULT_FACTORS)), d.pop("levels", 3))
            if d:
                raise unknown_name_error("design key", next(iter(d)), ("names", "factors", "levels"))
        scenarios = ([_construct(Scenario, sc, "scenario") for sc in config["scenarios"]]
                     if "scenarios" in config else None)
        objective = _construct(Objective, config["objective"], "objective") if "objective" in config else None
        constraints = (_construct(DesignLimits, config["constraints"], "constraints")
                       if "constraints" in config else None)
        frequencies = _construct(FrequencyGrid, config["frequencies"], "frequencies") if "frequencies" in config else None
        model = config.get("model") or {}
        for key in model:
            if key != "rate_laws":
                raise unknown_name_error("model key", key, ("rate_laws",))
        return cls(variables, scenarios, objective, constraints, load_cases, frequencies,
                   rate_laws=model.get("rate_laws", "equivalent"))

    def to_config(self) -> dict:
        """A plain-data description of the problem (for provenance; vehicles as TOML text)."""
        lim = self.constraints.axle_limits
        return {
            "variables": [dict(name=v.name, lower=v.lower, upper=v.upper, scale=v.scale, levels=v.levels)
                          for v in self.variables],
            "scenarios": [dict(road=s.road.name, csp=s.road.csp, waviness=s.road.waviness,
                               speed_kmh=s.speed_kmh, load_case=s.load_case, weight=s.weight,
                               tyre_sigma_factor=s.tyre_sigma_factor, dlc_limit=s.dlc_limit)
                          for s in self.scenarios],
            "objective": {"locations": dict(self.objective.locations), "weighting": self.objective.weighting},
            "constraints": {f.name: (lim.name if f.name == "axle_limits" else
                                     list(getattr(self.constraints, f.name)) if f.name == "coupling_height_m"
                                     else getattr(self.constraints, f.name))
                            for f in fields(DesignLimits)},
            "frequencies": {"f_min": self.frequencies.f_min, "f_max": self.frequencies.f_max,
                     "panels": self.frequencies.panels, "order": self.frequencies.order},
            "load_cases": {name: v.to_toml_string() for name, v in self.load_cases.items()},
            "model": {"rate_laws": self.rate_laws},
        }

    # ------------------------------------------------------------------ pickling
    def __getstate__(self):
        state = self.__dict__.copy()
        state["_cache"] = {}
        return state

    # ------------------------------------------------------------------ load cases
    @property
    def first_load_case(self) -> str:
        """The first load case: the reference state whose design heights the vehicle file states."""
        return next(iter(self.load_cases))

    @property
    def base_vehicle(self) -> Vehicle:
        """The first load case's vehicle without the design applied."""
        return self.load_cases[self.first_load_case]

    # ------------------------------------------------------------------ variables
    @property
    def names(self) -> list[str]:
        return [v.name for v in self.variables]

    @property
    def lower(self) -> np.ndarray:
        return np.array([v.lower for v in self.variables])

    @property
    def upper(self) -> np.ndarray:
        return np.array([v.upper for v in self.variables])

    def baseline(self) -> np.ndarray:
        """The first load case's current values of the variables."""
        return np.array(self.base_vehicle.values(self.names), dtype=float)

    def as_array(self, design) -> np.ndarray:
        """A design (dict by name, or sequence in variable order) as a float array."""
        if isinstance(design, dict):
            for key in design:
                if key not in self.names:
                    raise unknown_name_error("design variable", key, self.names)
            base = dict(zip(self.names, self.baseline()))
            base.update(design)
            design = [base[n] for n in self.names]
        x = np.asarray(design, dtype=float)
        if x.shape[-1] != len(self.variables):
            raise ParameterError("design", f"{x.shape[-1]} values",
                                 f"must give one value per variable ({len(self.variables)})")
        return x

    def vehicle(self, design, load_case: str | None = None) -> Vehicle:
        """The vehicle of a load case (default: the first) with the design applied."""
        load_case = load_case or self.first_load_case
        if load_case not in self.load_cases:
            raise unknown_name_error("load_case", load_case, self.load_cases)
        x = self.as_array(design)
        return self.load_cases[load_case].replace(dict(zip(self.names, map(float, x))))

    def check_bounds(self, X: np.ndarray) -> None:
        """Raise ParameterError for a design outside the bounds (with a relative tolerance)."""
        X = np.atleast_2d(X)
        tol = 1e-9 * np.maximum(np.abs(self.lower), np.abs(self.upper))
        bad = (X < self.lower - tol) | (X > self.upper + tol) | ~np.isfinite(X)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            v = self.variables[j]
            raise ParameterError(v.name, float(X[i, j]), f"must lie within [{v.lower:g}, {v.upper:g}]")

    # ------------------------------------------------------------------ structure
    def element_map(self, model: RideModel):
        """For each variable: (element name, "k" or "c"), or None if it is not an element k/c."""
        by_name = {}
        for e in model.elements:
            if e.kind == "tire":
                continue
            if e.stiffness_name:
                by_name[e.stiffness_name] = (e.name, "k")
            if e.damping_name:
                by_name[e.damping_name] = (e.name, "c")
        return [by_name.get(n) for n in self.names]

    @property
    def element_rates_only(self) -> bool:
        """True when every variable is a non-tyre element's stiffness or damping: the problems
        the Woodbury evaluator, the NLP and the robust search can express."""
        if "element_rates_only" not in self._cache:
            model = self.base_model(self.first_load_case)
            self._cache["element_rates_only"] = all(m is not None for m in self.element_map(model))
        return self._cache["element_rates_only"]

    def base_model(self, load_case: str) -> RideModel:
        """The RideModel of a load case without the design applied (cached)."""
        key = ("model", load_case)
        if key not in self._cache:
            self._cache[key] = RideModel(self.load_cases[load_case])
        return self._cache[key]

    def _evaluator(self, load_case: str) -> tuple[RideEvaluator, list, list]:
        key = ("evaluator", load_case)
        if key not in self._cache:
            model = self.base_model(load_case)
            mapping = self.element_map(model)
            laws = self._rate_laws(load_case)
            # The law elements vary too: their equivalent damping is a change of their c.
            elements = sorted({m[0] for m in mapping if m is not None} | set(laws), key=model.table.names.index)
            ev = RideEvaluator(model, self.frequencies, elements, extra_outputs=velocity_outputs(model, laws))
            kcol = [elements.index(m[0]) if m[1] == "k" else -1 for m in mapping]
            ccol = [elements.index(m[0]) if m[1] == "c" else -1 for m in mapping]
            self._cache[key] = (ev, kcol, ccol)
            self._cache[("rate_terms", load_case)] = rate_terms(ev, laws)
            # The fixed point's iterations need the stroke velocities alone.
            self._cache[("iterate", load_case)] = RideEvaluator(model, self.frequencies, elements,
                                                                extra_outputs=velocity_outputs(model, laws),
                                                                standard_outputs=False) if laws else None
        return self._cache[key]

    def _sigma_start(self, load_case: str, scen) -> np.ndarray:
        """The baseline design's RMS stroke velocities at the fixed point, (n_scenario, n_law):
        the first guess for every design (``equivalent_mean_squares``), cached per scenario."""
        ev, _, _ = self._evaluator(load_case)
        terms = self.rate_terms(load_case)
        out = []
        for _, s in scen:
            key = ("sigma_start", load_case, s.label)
            if key not in self._cache:
                _, k, c = self._changes(load_case, self.baseline()[None])
                dk, dc = ev.absolute_to_delta(k, c)
                ms = equivalent_mean_squares(ev, terms, [s.speed_kmh / 3.6], [s.road], dk, dc,
                                             self.objective.weighting,
                                             iterate_with=self._cache[("iterate", load_case)])[0]
                self._cache[key] = np.sqrt(ms[0, 0, terms.output])
            out.append(self._cache[key])
        return np.array(out)

    def rate_iteration(self, load_case: str, scen) -> dict:
        """Keyword arguments of ``equivalent_mean_squares`` for a load case's scenarios (given
        as (index, Scenario) pairs): the velocity-only evaluator and the first guess."""
        self._evaluator(load_case)
        return {"iterate_with": self._cache[("iterate", load_case)], "sigma_start": self._sigma_start(load_case, scen)}

    def _rate_laws(self, load_case: str) -> dict:
        """Element -> ElementLaw that the mean squares linearise (none with ``rate_laws="linear"``)."""
        if self.rate_laws == "linear":
            return {}
        key = ("rate_laws", load_case)
        if key not in self._cache:
            self._cache[key] = rate_laws(self.base_model(load_case))
        return self._cache[key]

    def rate_terms(self, load_case: str) -> RateTerms:
        """The damper-law and friction elements of a load case's evaluator
        (:mod:`truckride.physics.equivalent`)."""
        self._evaluator(load_case)
        return self._cache[("rate_terms", load_case)]

    def _check_locations(self):
        ev_labels = output_locations(output_specs(self.base_model(self.first_load_case)))
        for loc in self.objective.locations:
            if loc not in ev_labels:
                raise unknown_name_error("objective location", loc, ev_labels)

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, design, upper_bounds: dict | None = None) -> dict[str, float]:
        """Metrics of one design by name: objective, a_w, strokes, heights, margins, feasibility.

        Keys: the variables; ``objective``; ``aw.<location>`` (scenario-weighted) and
        ``aw.<location>@<scenario>``; ``fifth_wheel_stroke_rms``, ``dlc_max`` (also per
        scenario); ``height.<point>.<load case>`` (m), ``pitch.<trailer|cab>.<load case>``
        (degrees), ``coupling_height_change`` (m, largest over load cases); ``margin.<name>``
        for every entry of :mod:`truckride.problem.margins` (the worst over scenarios) and, for the
        dynamic ones, ``scenario_margin.<name>@<scenario>``; ``min_margin``, ``binding``,
        ``feasible``. ``upper_bounds`` adds ``bound.*`` margins (``margins.UPPER_BOUNDS``).
        """
        return self.evaluate_batch(self.as_array(design)[None], upper_bounds=upper_bounds).iloc[0].to_dict()

    def evaluate_batch(self, X, chunk: int = 4096, upper_bounds: dict | None = None) -> pd.DataFrame:
        """Metrics of many designs (rows of ``X``, variable order), one row per design.

        Blocks of ``chunk`` designs fill one preallocated float array (a column per metric);
        the table is built from it once, with the ``binding`` and ``feasible`` columns last.
        """
        X = np.atleast_2d(np.asarray(X, dtype=float))
        self.check_bounds(X)
        nd = len(X)
        names = values = None
        binding = np.empty(nd, dtype=object)
        for lo in range(0, nd, chunk):
            cols = self._evaluate_block(X[lo:lo + chunk], upper_bounds)
            binding[lo:lo + chunk] = cols.pop("binding")
            cols.pop("feasible")
            if values is None:
                names = list(cols)
                values = np.empty((len(names), nd))
            for j, v in enumerate(cols.values()):
                values[j, lo:lo + chunk] = v
        table = pd.DataFrame(values.T, columns=names, copy=False)
        table["binding"] = binding
        table["feasible"] = is_feasible(table["min_margin"].to_numpy())
        return table

    def catalogue(self, upper_bounds: dict | None = None) -> list[Margin]:
        """The problem's constraints (:func:`truckride.problem.margins.build_catalogue`), cached."""
        ub = check_upper_bounds(upper_bounds)
        key = ("catalogue", tuple(sorted(ub.items())))
        if key not in self._cache:
            self._cache[key] = build_catalogue(self, ub)
        return self._cache[key]

    def _evaluate_block(self, X: np.ndarray, upper_bounds=None) -> dict[str, np.ndarray]:
        """Metrics of a block of designs by column (the order of ``evaluate_batch``): statics and
        mean squares per load case, then every catalogue entry on the views they fill."""
        nd = len(X)
        cols: dict[str, np.ndarray] = {n: X[:, j] for j, n in enumerate(self.names)}
        catalogue = self.catalogue(upper_bounds)
        static = {lc: self._static_view(lc, X) for lc in self.load_cases}
        sigma: dict[str, dict] = {}                      # scenario label -> (quantity, location) -> RMS
        aw2: dict[str, np.ndarray] = {}
        for lc in self.load_cases:
            scen = [s for s in self.scenarios if s.load_case == lc]
            if not scen:
                continue
            ms, msw, c_eq = self._mean_squares(lc, X, [(i, s) for i, s in enumerate(self.scenarios)
                                                       if s.load_case == lc])
            specs = output_specs(self.base_model(lc))
            acc = [o.location for o in specs if o.quantity == ACCELERATION]
            law_elements = list(self._rate_laws(lc))
            for j, s in enumerate(scen):
                for e, name in enumerate(law_elements):
                    cols[f"c_eq.{name}@{s.label}"] = c_eq[:, j, e]
                for a, loc in enumerate(acc):
                    cols[f"aw.{loc}@{s.label}"] = np.sqrt(msw[:, j, a])
                    aw2[loc] = aw2.get(loc, 0.0) + s.weight * msw[:, j, a]
                sig = {(o.quantity, o.location): np.sqrt(ms[:, j, q]) for q, o in enumerate(specs)}
                sigma[s.label] = sig
                cols[f"fifth_wheel_stroke_rms@{s.label}"] = sig[(STROKE, "fifth_wheel")]
                axles = self.load_cases[lc].axles
                cols[f"dlc_max@{s.label}"] = np.max([sig[(TYRE_FORCE, a.name)] / static[lc].tyre_N[a.name]
                                                     for a in axles], axis=0)
        total_w = sum(s.weight for s in self.scenarios)
        aw = {loc: np.sqrt(v / total_w) for loc, v in aw2.items()}
        for loc, v in aw.items():
            cols[f"aw.{loc}"] = v
        cols["objective"] = sum(w * aw[loc] for loc, w in self.objective.locations.items())
        labels = [s.label for s in self.scenarios]
        cols["fifth_wheel_stroke_rms"] = np.max([cols[f"fifth_wheel_stroke_rms@{lab}"] for lab in labels], axis=0)
        cols["dlc_max"] = np.max([cols[f"dlc_max@{lab}"] for lab in labels], axis=0)
        cols["aw.components"] = np.max([aw[c.name] for c in self.base_vehicle.components], axis=0) \
            if self.base_vehicle.components else np.zeros(nd)
        first = self.first_load_case
        change = np.zeros(nd)
        for lc, view in static.items():
            for point in ("coupling", "trailer_deck_rear"):
                cols[f"height.{point}.{lc}"] = view.heights[point]
            for angle in ("trailer_pitch", "cab_pitch"):
                cols[f"pitch.{angle.split('_')[0]}.{lc}"] = view.angles_deg[angle]
            change = np.maximum(change, np.abs(view.heights["coupling"] - static[first].heights["coupling"]))
        cols["coupling_height_change"] = change
        margins: dict[str, np.ndarray] = {}
        design = {n: X[:, j] for j, n in enumerate(self.names)}
        for m in catalogue:
            value = m.margin(Views(static, sigma.get(m.scenario.label) if m.scenario is not None else None, aw,
                                   design))
            value = np.asarray(value, dtype=float)
            if value.shape != (nd,):  # a constant margin; broadcast_to costs 15 us, most need none
                value = np.broadcast_to(value, (nd,))
            margins[m.name] = np.minimum(margins[m.name], value) if m.name in margins else value
            if m.scenario is not None:
                cols[f"scenario_margin.{m.label}"] = value
        names = list(margins)
        M = np.column_stack([margins[n] for n in names])
        for j, n in enumerate(names):
            cols[f"margin.{n}"] = M[:, j]
        cols["min_margin"] = M.min(axis=1)
        cols["binding"] = np.array(names, dtype=object)[M.argmin(axis=1)]
        cols["feasible"] = is_feasible(cols["min_margin"])
        return cols

    def margin_names(self, upper_bounds: dict | None = None) -> list[str]:
        """Names of the margin columns of ``evaluate_batch`` (without the ``margin.`` prefix)."""
        return list(dict.fromkeys(m.name for m in self.catalogue(upper_bounds)))

    # ------------------------------------------------------------------ internals
    def _changes(self, load_case: str, X: np.ndarray):
        """Absolute k and c of the evaluator's design elements for each design."""
        ev, kcol, ccol = self._evaluator(load_case)
        k = np.broadcast_to(ev.k0, (len(X), len(ev.k0))).copy()
        cc = np.broadcast_to(ev.c0, (len(X), len(ev.c0))).copy()
        for j in range(len(self.names)):
            if kcol[j] >= 0:
                k[:, kcol[j]] = X[:, j]
            if ccol[j] >= 0:
                cc[:, ccol[j]] = X[:, j]
        return ev, k, cc

    @property
    def reference_state(self) -> tuple[RideModel, np.ndarray]:
        """The reference state: the first load case's base model and its static displacements.

        The vehicle file's design heights hold there, and every element is at its design
        position; offsets and heights of every load case and design are measured from it.
        """
        if "reference" not in self._cache:
            model = self.base_model(self.first_load_case)
            self._cache["reference"] = (model, solve_statics(model.table, model.gravity_load())[0])
        return self._cache["reference"]

    def _reference_extension(self, load_case: str) -> np.ndarray:
        """The reference state's extension of each element of a load case's table (by name)."""
        key = ("reference_extension", load_case)
        if key not in self._cache:
            ref, X_ref = self.reference_state
            ext = dict(zip(ref.table.names, ref.table.D @ X_ref))
            self._cache[key] = np.array([ext[n] for n in self.base_model(load_case).table.names])
        return self._cache[key]

    def _static_view(self, load_case: str, X: np.ndarray) -> StaticView:
        """Static state of a load case for each design (levelling included; model.solve_statics)."""
        model = self.base_model(load_case)
        table = model.table
        f = model.gravity_load()
        if self.element_rates_only:
            ev, k, _ = self._changes(load_case, X)
            key = ("statics", load_case)
            if key not in self._cache:     # a low-rank update of the base statics per design
                self._cache[key] = StaticsUpdate(table, f, ev.design_index)
            disp, force = self._cache[key].solve(k)
            vehicles = [model.vehicle]
        else:
            models = [RideModel(self.vehicle(x, load_case)) for x in X]
            parts = [solve_statics(m.table, m.gravity_load()) for m in models]
            disp, force = np.array([p[0] for p in parts]), np.array([p[1] for p in parts])
            vehicles = [m.vehicle for m in models]
        offset = static_offset(table, disp @ table.D.T, self._reference_extension(load_case))
        ref, X_ref = self.reference_state
        if self.element_rates_only:
            # The base vehicle's points, the same for every design: kept (building them is 5 ms,
            # a third of a one-design evaluate_batch, measured).
            pkey = ("height_points", load_case)
            if pkey not in self._cache:
                self._cache[pkey] = (height_points(vehicles[0]), height_points(ref.vehicle))
            heights, xs = heights_at(*self._cache[pkey], disp, X_ref)
        elif len(vehicles) == 1:
            heights, xs = point_heights(vehicles[0], disp, ref.vehicle, X_ref)
        else:                                   # positions may move with the design
            per = [point_heights(v, d, ref.vehicle, X_ref) for v, d in zip(vehicles, disp)]
            heights = {p: np.array([h[0][p] for h in per]) for p in per[0][0]}
            # Each design's own point positions (a mount's x may be a variable), as arrays:
            # attitude() takes them elementwise.
            xs = {p: np.array([h[1][p] for h in per]) for p in per[0][1]}
        angles = {name: np.degrees(a) for name, a in attitude(heights, xs).items()}
        names = table.names
        tyre_N = {a.name: force[:, names.index(f"{a.name}.tire")] for a in model.vehicle.axles}
        return StaticView(offset={n: offset[:, i] for i, n in enumerate(names)}, tyre_N=tyre_N,
                          load_kg={a: v / GRAVITY for a, v in tyre_N.items()}, heights=heights,
                          angles_deg=angles)

    def _mean_squares(self, load_case: str, X: np.ndarray, scen):
        """Mean squares (nd, n_scenario, n_out), weighted ones and the law elements' equivalent
        damping (nd, n_scenario, n_law) of the scenarios ``scen``."""
        if self._rate_laws(load_case):
            return self._equivalent_mean_squares(load_case, X, scen)
        speeds = sorted({s.speed_kmh for _, s in scen})
        roads = list({s.road.name: s.road for _, s in scen}.values())
        v = np.array(speeds) / 3.6
        if self.element_rates_only:
            ev, k, c = self._changes(load_case, X)
            dk, dc = ev.absolute_to_delta(k, c)
            ms, msw = ev.mean_squares(v, roads, dk, dc, self.objective.weighting)
        else:
            parts = [RideEvaluator(RideModel(self.vehicle(x, load_case)), self.frequencies).mean_squares(
                v, roads, weighting=self.objective.weighting) for x in X]
            ms, msw = np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
        si = [speeds.index(s.speed_kmh) for _, s in scen]
        ri = [[r.name for r in roads].index(s.road.name) for _, s in scen]
        return ms[:, si, ri, :], msw[:, si, ri, :], np.zeros((len(X), len(scen), 0))

    def _equivalent_mean_squares(self, load_case: str, X: np.ndarray, scen):
        """``_mean_squares`` with the damper laws and friction linearised per design and scenario
        (``equivalent_mean_squares``)."""
        v = np.array([s.speed_kmh / 3.6 for _, s in scen])
        roads = [s.road for _, s in scen]
        w = self.objective.weighting
        if self.element_rates_only:
            ev, k, c = self._changes(load_case, X)
            dk, dc = ev.absolute_to_delta(k, c)
            ms, msw, c_eq = equivalent_mean_squares(ev, self.rate_terms(load_case), v, roads, dk, dc, w,
                                                    **self.rate_iteration(load_case, scen))
        else:
            laws = self._rate_laws(load_case)
            parts = []
            for x in X:
                model = RideModel(self.vehicle(x, load_case))
                ev = RideEvaluator(model, self.frequencies, list(laws), extra_outputs=velocity_outputs(model, laws))
                zero = np.zeros((1, len(laws)))
                parts.append(equivalent_mean_squares(ev, rate_terms(ev, laws), v, roads, zero, zero, w))
            ms, msw, c_eq = (np.concatenate([p[i] for p in parts]) for i in range(3))
        return ms, msw, c_eq


def _construct(kind, data, field_name: str):
    """Build dataclass ``kind`` from a dict, naming unknown keys clearly."""
    if not isinstance(data, dict):
        raise ParameterError(field_name, data, "must be a table")
    known = list(kind.__dataclass_fields__)
    for key in data:
        if key not in known:
            raise unknown_name_error(f"{field_name} key", key, known)
    try:
        return kind(**data)
    except TypeError as exc:
        raise ParameterError(field_name, data, f"is incomplete: {exc}") from None


def limit_checks(limits: LimitSet, axle_names: list[str]):
    """(check name, axle indices, limit kg) for every axle, group and the gross check."""
    out = [(a, [axle_names.index(a)], lim) for a, lim in limits.axle_limits_kg.items()]
    for gname, group, lim in zip(limits.group_names, limits.groups, limits.group_limits_kg):
        out.append((gname.replace(" ", "_"), [axle_names.index(a) for a in group], lim))
    out.append(("gross", list(range(len(axle_names))), limits.gross_limit_kg))
    return out
