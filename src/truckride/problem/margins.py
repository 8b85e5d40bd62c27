"""The constraint catalogue: every margin declared once, as data, for every consumer.

A :class:`Margin` states a limit on one physical quantity: what the quantity is (a function of
the static state, the scenario's RMS responses or the scenario-weighted a_w), the limit, its
unit, whether it is an upper or a lower limit, what it stands for physically, and which
setting (a vehicle parameter or a :class:`~truckride.problem.design.DesignLimits` field) holds it.
Its margin is::

    margin = sense * (limit - value) / scale          (>= 0 when the limit holds)

with ``sense`` +1 for an upper and -1 for a lower limit, and ``scale`` the limit's own size,
so that margins are comparable across constraints (a margin of -0.1 is a violation by a tenth
of the limit). The same entries serve the NumPy evaluator (arrays over designs), the CasADi
NLP (symbols), the grid, the Pareto sweeps and the report: the quantities come from "views"
that each consumer fills with its own numbers, the formulas are written once, here.

Checks, and what each limit stands for (defaults in :class:`truckride.problem.design.DesignLimits`;
docs/constraints.md, "Limits"):

* ``axle_load.<check>.<load case>``: static axle, group and gross loads within a legal limit set
  (23 CFR 658.17 or Directive 96/53/EC, ``truckride.problem.limits``).
* ``ride_height.coupling.{low,high}.<load case>``: the coupling (fifth-wheel plate) height within
  the band the trailer is built for.
* ``ride_height.{coupling,rear_deck}_change.{rise,drop}.<load case>``: the change of coupling and
  rear deck height against the first load case (the reference state) within a limit.
* ``ride_height.{trailer,cab}_pitch.{nose_up,nose_down}.<load case>``: trailer deck pitch against
  the road, cab pitch against the tractor frame.
* ``travel.<element>.{bump,rebound}``: static offset from the design position + k sigma of the
  dynamic stroke within the travel to the bump and rebound stops, per scenario (the travel is
  the vehicle file's; a levelled element has no static offset). A load case without scenarios
  checks the static offset alone.
* ``tyre_contact.<axle>``: k sigma of the dynamic tyre force below the static tyre load
  (DLC <= 1/k), or DLC <= a stated limit, per scenario.
* ``bound.<quantity>...``: upper bounds a Pareto sweep adds (``UPPER_BOUNDS``).
* ``linearised.<name>``: a limit on a quantity only the time domain gives (an event's VDV), as a
  linear model of the design variables about a design (``constraints.linearised_limits``; the
  time-domain acceptance writes them, ``truckride.study.acceptance``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

from truckride.errors import ParameterError, unknown_name_error
#: limits, so this is a billionth of a limit: far below any physical meaning, and below the NLP's
#: constraint backoff (truckride.search.nlp.CONSTRAINT_BACKOFF), so a converged NLP point is feasible.
FEASIBILITY_TOL = 1e-9
#: A constraint is active (binding) at a design when its margin is <= BINDING_TOL: within a
#: ten-thousandth of its limit, below the evaluator's accuracy (a_w to ~4e-4 relative).
BINDING_TOL = 1e-4

#: Response quantities the views provide (as in truckride.physics.response).
STROKE, TYRE_FORCE = "stroke", "tyre_force"

#: Quantities a Pareto sweep or a user may bound from above, and the entries each becomes.
UPPER_BOUNDS = {
    "aw.components": "one per component: scenario-weighted RMS a_w of the component <= bound (m/s^2)",
    "dlc_max": "one per axle and scenario: RMS dynamic tyre force / static tyre load <= bound",
    "fifth_wheel_stroke_rms": "one per scenario: RMS dynamic fifth-wheel stroke <= bound (m)",
    "coupling_height_change": "one per further load case and direction: |coupling height change| <= bound (m)",
}


def is_feasible(min_margin):
    """Whether designs with this smallest margin meet every limit (``FEASIBILITY_TOL``)."""
    return min_margin >= -FEASIBILITY_TOL


def is_binding(margin):
    """Whether a margin is active (``BINDING_TOL``)."""
    return margin <= BINDING_TOL


@dataclass(frozen=True)
class Margin:
    """One constraint of the catalogue.

    Attributes
    ----------
    name : str
        Margin name (``margin.<name>`` in evaluation tables).
    kind : {"static", "dynamic", "aggregate", "design"}
        What ``value`` reads: the static views only, a scenario's RMS responses as well, the
        scenario-weighted a_w, or the design variables themselves.
    value : callable
        ``value(views) -> quantity`` in ``unit``; works on floats, arrays and CasADi symbols.
    limit, sense, scale : float, int, float
        The limit, +1 for an upper / -1 for a lower limit, and the normalising scale (> 0).
    unit : str
    setting : str
        Where the limit is set: a dotted vehicle parameter or ``constraints.<field>``.
    meaning : str
        What the limit stands for physically, in words.
    load_case : str or None
        The load case of a static or dynamic entry.
    scenario : object or None
        The scenario of a dynamic entry (``Scenario``; its ``label`` names the g entry).
    per : tuple of (float, str)
        Step and its label in which shadow prices are quoted (e.g. ``(1e-3, "mm")``).
    part : str or None
        For one of several entries bounding the parts of one quantity (a component, an axle):
        the entry's own name, ``name`` being the quantity's.
    reads : tuple of (str, str)
        The (quantity, location) RMS outputs a dynamic entry's ``value`` reads from ``sigma``.
    """

    name: str
    kind: str
    value: Callable[[Any], Any]
    limit: float
    sense: int
    scale: float
    unit: str
    setting: str
    meaning: str
    load_case: str | None = None
    scenario: Any = None
    per: tuple = (1.0, "unit")
    part: str | None = None
    reads: tuple = ()

    def margin(self, views):
        """The margin at ``views`` (>= 0 when the limit holds)."""
        return self.sense * (self.limit - self.value(views)) / self.scale

    @property
    def label(self) -> str:
        """The entry's unique name: ``name`` (or ``part``) plus ``@<scenario label>`` for dynamic
        entries."""
        stem = self.part or self.name
        return stem if self.scenario is None else f"{stem}@{self.scenario.label}"

    def d_margin_d_limit(self) -> float:
        """d(margin)/d(limit) at an active constraint: sense / scale."""
        return self.sense / self.scale


@dataclass
class Views:
    """What the catalogue's formulas read, filled by each consumer (NumPy or CasADi).

    Attributes
    ----------
    static : dict
        Load case -> :class:`StaticView`.
    sigma : dict or None
        For a dynamic entry: (quantity, location) -> RMS of that output on the scenario.
    aw : dict or None
        Location -> scenario-weighted RMS a_w (aggregate entries).
    design : dict or None
        Variable name -> its value (design entries).
    """

    static: dict
    sigma: dict | None = None
    aw: dict | None = None
    design: dict | None = None


@dataclass
class StaticView:
    """Static state of one load case: offsets (m, compression positive) and forces (N) by
    element name, tyre loads (N) and axle loads (kg) by axle, heights (m) by point, pitch angles
    (degrees) by name."""

    offset: dict
    tyre_N: dict
    load_kg: dict
    heights: dict
    angles_deg: dict


# --------------------------------------------------------------------------- building
def _finite(value) -> bool:
    return value is not None and math.isfinite(value)


def build_catalogue(problem, upper_bounds: dict | None = None) -> list[Margin]:
    """Every margin of a design problem, in a fixed order.

    Parameters
    ----------
    problem : truckride.problem.design.DesignProblem
    upper_bounds : dict of str to float, optional
        Extra upper bounds on ``UPPER_BOUNDS`` quantities (Pareto sweeps).
    """
    from truckride.problem.design import limit_checks            # design imports this module
    c = problem.constraints
    first = problem.first_load_case
    out: list[Margin] = []
    for lc, vehicle in problem.load_cases.items():
        model = problem.base_model(lc)
        limits = c.axle_limits.for_vehicle(vehicle)
        axles = [a.name for a in vehicle.axles]
        for check, rows, limit in limit_checks(limits, axles):
            names = [axles[r] for r in rows]
            out.append(Margin(
                f"axle_load.{check}.{lc}", "static",
                lambda v, lc=lc, names=names: sum(v.static[lc].load_kg[a] for a in names),
                limit, 1, limit, "kg", f"axle_limits ({limits.name}): {check}",
                f"static load on {check.replace('_', ' ')} within the {limits.name} limit of {limit:,.0f} kg",
                load_case=lc, per=(100.0, "100 kg")))
        out += _ride_height_entries(problem, lc, first)
        scen = [s for s in problem.scenarios if s.load_case == lc]
        travel = [e for e in model.elements if math.isfinite(e.bump_travel)]
        for name in c.travel_sigma_factors:
            if name not in [e.name for e in travel]:
                raise unknown_name_error("constraints.travel_sigma_factors element", name, [e.name for e in travel])
        if not scen:                                  # static offsets alone
            for e in travel:
                out += _travel_entries(e, lc, None, 0.0)
        for s in scen:
            for e in travel:
                out += _travel_entries(e, lc, s, c.travel_sigma_factors.get(e.name, c.sigma_factor))
            if c.tyre_contact:
                out += _tyre_entries(problem, vehicle, lc, s)
    out += _bound_entries(problem, upper_bounds or {})
    out += _linearised_entries(problem, c.linearised_limits)
    return out


def _linearised_entries(problem, limits) -> list[Margin]:
    """Entries of ``constraints.linearised_limits``: value + sum slope_i (x_i - at_i) <= limit.

    A first-order Taylor model (a cutting plane, Kelley 1960, "The cutting-plane method for
    solving convex programs") of a quantity the frequency domain cannot give, fitted where the
    time domain measured it; it is trusted near ``at`` only, which is why the acceptance measures
    again at every new optimum.
    """
    out = []
    for i, lim in enumerate(limits):
        unknown = [n for n in lim["slope"] if n not in problem.names]
        if unknown:
            raise unknown_name_error(f"constraints.linearised_limits[{i}].slope variable", unknown[0], problem.names)

        def value(v, lim=lim):
            return lim["value"] + sum(g * (v.design[n] - lim["at"][n]) for n, g in lim["slope"].items())
        out.append(Margin(f"linearised.{lim['name']}", "design", value, lim["limit"], 1, lim["limit"],
                          lim["unit"], "constraints.linearised_limits", lim["meaning"],
                          per=(0.01 * lim["limit"], "1 % of the limit"), part=f"linearised.{lim['name']}#{i}"))
    return out


def _ride_height_entries(problem, lc: str, first: str) -> list[Margin]:
    c = problem.constraints
    out = []
    lo, hi = c.coupling_height_m
    band = hi - lo if _finite(hi) and _finite(lo) else 0.1
    if _finite(lo):
        out.append(Margin(f"ride_height.coupling.low.{lc}", "static",
                          lambda v, lc=lc: v.static[lc].heights["coupling"], lo, -1, band, "m",
                          "constraints.coupling_height_m (lower)",
                          f"coupling (fifth-wheel plate) height at least {lo:.3f} m, the band the trailer is built for",
                          load_case=lc, per=(1e-3, "mm")))
    if _finite(hi):
        out.append(Margin(f"ride_height.coupling.high.{lc}", "static",
                          lambda v, lc=lc: v.static[lc].heights["coupling"], hi, 1, band, "m",
                          "constraints.coupling_height_m (upper)",
                          f"coupling (fifth-wheel plate) height at most {hi:.3f} m, the band the trailer is built for",
                          load_case=lc, per=(1e-3, "mm")))
    if lc != first:
        for point, fld, what in (("coupling", "coupling_height_change_m", "coupling"),
                                 ("trailer_deck_rear", "rear_deck_height_change_m", "rear deck")):
            limit = getattr(c, fld)
            if not _finite(limit):
                continue
            key = "coupling" if point == "coupling" else "rear_deck"
            for direction, sign in (("rise", 1), ("drop", -1)):
                out.append(Margin(
                    f"ride_height.{key}_change.{direction}.{lc}", "static",
                    lambda v, lc=lc, p=point, sign=sign: sign * (v.static[lc].heights[p] - v.static[first].heights[p]),
                    limit, 1, limit, "m", f"constraints.{fld}",
                    f"{what} height {direction} from {first} to {lc} within {limit * 1e3:.0f} mm",
                    load_case=lc, per=(1e-3, "mm")))
    for angle, fld, what in (("trailer_pitch", "trailer_pitch_deg", "trailer deck pitch against the road"),
                             ("cab_pitch", "cab_pitch_deg", "cab pitch against the tractor frame")):
        limit = getattr(c, fld)
        if not _finite(limit):
            continue
        for direction, sign in (("nose_up", 1), ("nose_down", -1)):
            out.append(Margin(
                f"ride_height.{angle}.{direction}.{lc}", "static",
                lambda v, lc=lc, a=angle, sign=sign: sign * v.static[lc].angles_deg[a],
                limit, 1, limit, "deg", f"constraints.{fld}",
                f"{what}, {direction.replace('_', '-')}, within {limit:g}°", load_case=lc,
                per=(0.1, "0.1 deg")))
    return out


def element_words(e) -> str:
    """An element in words: "seat suspension", "cab front mount", "drive-1 axle suspension"."""
    if e.kind == "seat":
        return "seat suspension"
    if e.kind == "fifth_wheel":
        return "fifth-wheel suspension"
    if e.kind == "cab_mount":
        return "cab " + e.name.split(".", 1)[1].replace("_", " ")
    if e.kind == "suspension":
        return f"{e.name.split('.')[0]} axle suspension"
    return e.name.replace(".", " ")                  # engine mount, component-1 mount


def _travel_entries(e, lc: str, scenario, k: float) -> list[Margin]:
    out = []
    what = element_words(e)
    for direction, sign, limit, setting in (("bump", 1, e.bump_travel, e.travel_names[0]),
                                           ("rebound", -1, e.rebound_travel, e.travel_names[1])):
        if scenario is None:
            def value(v, lc=lc, n=e.name, sign=sign):
                return sign * v.static[lc].offset[n]
            text = f"{what}: static offset toward the {direction} stop within its {limit * 1e3:.0f} mm travel ({lc})"
        else:
            def value(v, lc=lc, n=e.name, sign=sign, k=k):
                return sign * v.static[lc].offset[n] + k * v.sigma[(STROKE, n)]
            level = "" if e.levelled else "static offset + "
            text = (f"{what}: {level}{k:g} sigma of its stroke within the {limit * 1e3:.0f} mm travel "
                    f"to the {direction} stop")
        out.append(Margin(f"travel.{e.name}.{direction}", "dynamic" if scenario is not None else "static",
                          value, limit, 1, limit, "m", setting, text, load_case=lc, scenario=scenario,
                          per=(1e-3, "mm"), reads=((STROKE, e.name),) if scenario is not None else ()))
    return out


def _tyre_entries(problem, vehicle, lc: str, s) -> list[Margin]:
    c = problem.constraints
    dlc_limit = s.dlc_limit if s.dlc_limit is not None else c.dlc_limit
    k = s.tyre_sigma_factor if s.tyre_sigma_factor is not None else c.tyre_sigma_factor
    if dlc_limit is not None:
        limit, setting = dlc_limit, "constraints.dlc_limit"
        text = "dynamic load coefficient (RMS dynamic tyre force / static load) within {:g}".format(limit)
    else:
        limit, setting = 1.0 / k, "constraints.tyre_sigma_factor"
        text = f"{k:g} sigma of the dynamic tyre force below the static load: the tyre stays on the road"
    out = []
    for a in vehicle.axles:
        out.append(Margin(f"tyre_contact.{a.name}", "dynamic",
                          lambda v, lc=lc, n=a.name: v.sigma[(TYRE_FORCE, n)] / v.static[lc].tyre_N[n],
                          limit, 1, limit, "-", setting, f"{a.name}: {text}", load_case=lc, scenario=s,
                          per=(0.01, "0.01 of DLC"), reads=((TYRE_FORCE, a.name),)))
    return out


def check_upper_bounds(upper_bounds) -> dict[str, float]:
    """Validated ``{quantity: bound}`` of ``UPPER_BOUNDS`` quantities."""
    if upper_bounds is None:
        return {}
    if not isinstance(upper_bounds, dict):
        raise ParameterError("upper_bounds", upper_bounds, "must map a quantity to its bound")
    out = {}
    for name, bound in upper_bounds.items():
        if name not in UPPER_BOUNDS:
            raise unknown_name_error("upper_bounds quantity", name, UPPER_BOUNDS)
        if isinstance(bound, bool) or not isinstance(bound, (int, float)) or not math.isfinite(bound) or bound <= 0:
            raise ParameterError(f"upper_bounds.{name}", bound, "must be a finite number > 0")
        out[name] = float(bound)
    return out


def _bound_entries(problem, upper_bounds: dict) -> list[Margin]:
    upper_bounds = check_upper_bounds(upper_bounds)
    out = []
    first = problem.first_load_case
    if "aw.components" in upper_bounds:
        b = upper_bounds["aw.components"]
        for comp in problem.load_cases[first].components:
            out.append(Margin("bound.aw.components", "aggregate", lambda v, n=comp.name: v.aw[n], b, 1, b,
                              "m/s^2", "upper_bounds.aw.components",
                              f"{comp.name} scenario-weighted a_w at most {b:.3g} m/s^2", per=(0.01, "0.01 m/s^2"),
                              part=f"bound.aw.{comp.name}"))
    for s in problem.scenarios:
        lc = s.load_case
        if "dlc_max" in upper_bounds:
            b = upper_bounds["dlc_max"]
            for a in problem.load_cases[lc].axles:
                out.append(Margin("bound.dlc_max", "dynamic",
                                  lambda v, lc=lc, n=a.name: v.sigma[(TYRE_FORCE, n)] / v.static[lc].tyre_N[n],
                                  b, 1, b, "-", "upper_bounds.dlc_max", f"{a.name} DLC at most {b:.3g}",
                                  load_case=lc, scenario=s, per=(0.01, "0.01 of DLC"),
                                  part=f"bound.dlc_max.{a.name}", reads=((TYRE_FORCE, a.name),)))
        if "fifth_wheel_stroke_rms" in upper_bounds:
            b = upper_bounds["fifth_wheel_stroke_rms"]
            out.append(Margin("bound.fifth_wheel_stroke_rms", "dynamic", lambda v: v.sigma[(STROKE, "fifth_wheel")],
                              b, 1, b, "m", "upper_bounds.fifth_wheel_stroke_rms",
                              f"RMS fifth-wheel stroke at most {b * 1e3:.3g} mm", load_case=lc, scenario=s,
                              per=(1e-3, "mm"), reads=((STROKE, "fifth_wheel"),)))
    if "coupling_height_change" in upper_bounds:
        b = upper_bounds["coupling_height_change"]
        for lc in problem.load_cases:
            if lc == first:
                continue
            for direction, sign in (("rise", 1), ("drop", -1)):
                out.append(Margin(
                    f"bound.coupling_height_change.{direction}.{lc}", "static",
                    lambda v, lc=lc, sign=sign: sign * (v.static[lc].heights["coupling"] - v.static[first].heights["coupling"]),
                    b, 1, b, "m", "upper_bounds.coupling_height_change",
                    f"coupling height {direction} from {first} to {lc} at most {b * 1e3:.3g} mm",
                    load_case=lc, per=(1e-3, "mm")))
    return out


def outputs_needed(catalogue: list[Margin], load_case: str) -> set:
    """The (quantity, location) RMS outputs the dynamic entries of a load case read."""
    return {key for m in catalogue if m.kind == "dynamic" and m.load_case == load_case for key in m.reads}
