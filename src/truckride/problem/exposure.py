"""Mission profiles and daily whole-body vibration exposure (Directive 2002/44/EC).

A *mission* is a driver's day: the share of driving time on each road at each speed and
load case (a *leg*), and the hours driven. From the legs' frequency-weighted RMS
accelerations a_w,i it gives

* the energy-equivalent (mission-weighted) a_w over the driving time, ISO 2631-1:1997
  clause 6.1 and Annex B (B.3, exposures of different magnitude and duration)::

      a_w,eq = sqrt(sum_i f_i a_w,i^2 / sum_i f_i),       f_i = T_i / T;

* the daily exposure A(8), the 8-hour energy-equivalent of Directive 2002/44/EC,
  Annex part B point 1 (ISO 2631-1 Annex B.3.1)::

      A(8) = sqrt(sum_i a_w,i^2 T_i / T0) = a_w,eq sqrt(T / T0),   T0 = 8 h;

  with k = 1.0 for the vertical axis (the Directive's 1.4 applies to x and y only; the
  17-DOF model is vertical);
* the driving time after which the exposure action value (0.5 m/s^2) and the exposure
  limit value (1.15 m/s^2, Directive 2002/44/EC Article 3(2)) are reached at the
  mission's mix: A(8) grows as sqrt(T), so ``T_X = 8 h (X / a_w,eq)^2``;
* the vibration dose value VDV (ISO 2631-1 clause 6.3.2), which ISO 2631-1 clause 6.3
  asks for where the crest factor exceeds 9 (clause 6.2.1) and which the Directive
  bounds at 9.1 m/s^1.75 (action) and 21 m/s^1.75 (limit). Doses of the legs add as
  fourth powers, VDV = (sum_i VDV_i^4)^(1/4) (clause 6.3.2); a stationary leg's dose
  grows as T_i^(1/4). The frequency-domain model gives a_w only: for a Gaussian
  stationary response E[a^4] = 3 sigma^4 (the fourth moment of a normal variable), so
  VDV_i = (3 a_w,i^4 T_i)^(1/4) = 3^(1/4) a_w,i T_i^(1/4) (the "estimated VDV" of BS
  6841:1987 uses 1.4 instead of 3^(1/4) = 1.316 to allow for crest factors above a
  Gaussian's). A measured or simulated record's own VDV rate can be given instead.

Times are in hours where the Directive states them in hours (T, the hours to a value), in
seconds inside the VDV (m/s^1.75 = (m/s^2) s^(1/4)).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from truckride.errors import ParameterError, unknown_name_error
EXPOSURE_ACTION_VALUE = 0.5
EXPOSURE_LIMIT_VALUE = 1.15
#: Directive 2002/44/EC Article 3(2), VDV alternative: action and limit values in m/s^1.75.
VDV_ACTION_VALUE = 9.1
VDV_LIMIT_VALUE = 21.0
#: Reference duration of A(8), T0 = 8 h (Directive 2002/44/EC Annex part B point 1).
REFERENCE_HOURS = 8.0
#: ISO 2631-1 clause 6.3 (with 6.2.1): above this crest factor the basic a_w may
#: underestimate, and VDV is reported too.
CREST_FACTOR_LIMIT = 9.0
#: E[a^4] / E[a^2]^2 of a Gaussian signal (its kurtosis).
GAUSSIAN_KURTOSIS = 3.0
#: Fractions must add up to 1 within this (shares such as 1/3 are written with few digits).
FRACTION_TOL = 1e-3
MISSION_KEYS = ("hours", "legs", "objective")
LEG_KEYS = ("road", "speed_kmh", "load_case", "fraction")
#: What a mission makes the design objective: nothing ("none": the mission is reported
#: only), the seat's energy-equivalent a_w ("aw") or its A(8) ("a8").
MISSION_OBJECTIVES = ("none", "aw", "a8")


def _number(field_name: str, value, allowed: str, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not math.isfinite(value) or value < 0 or (positive and value == 0):
        raise ParameterError(field_name, value, allowed)
    return float(value)


@dataclass(frozen=True)
class Leg:
    """One part of a mission: a road at a speed with a load case, for a share of the time.

    Parameters
    ----------
    road : str, RoadPSD or dict
        As :class:`truckride.problem.design.Scenario` accepts it.
    speed_kmh : float
        > 0.
    load_case : str
        A load case of the design problem.
    fraction : float
        Share of the driving time, 0-1.
    """

    road: object
    speed_kmh: float
    load_case: str = "laden"
    fraction: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "fraction", _number("mission.legs.fraction", self.fraction,
                                                      "a share of the driving time in [0, 1]"))
        if self.fraction > 1.0:
            raise ParameterError("mission.legs.fraction", self.fraction, "a share of the driving time in [0, 1]")
        object.__setattr__(self, "speed_kmh", _number("mission.legs.speed_kmh", self.speed_kmh,
                                                       "a finite speed > 0 km/h", positive=True))


@dataclass(frozen=True)
class Mission:
    """A driver's day: legs whose fractions add up to 1, and the hours driven.

    Parameters
    ----------
    legs : sequence of Leg (or dicts of Leg fields)
    hours : float
        Daily driving time T, 0 < T <= 24 h.
    objective : {"none", "aw", "a8"}
        What the mission makes the design objective in a study: nothing (``"none"``, the
        default: the exposure is reported for the study's own scenarios' designs), the
        seat's energy-equivalent a_w (``"aw"``) or its A(8) (``"a8"``, a_w,eq sqrt(T/8 h));
        with ``"aw"`` or ``"a8"`` the legs replace the study's scenarios.
    """

    legs: tuple
    hours: float = 8.0
    objective: str = "none"

    def __post_init__(self):
        legs = []
        for leg in self.legs:
            if isinstance(leg, dict):
                for key in leg:
                    if key not in LEG_KEYS:
                        raise unknown_name_error("mission.legs key", key, LEG_KEYS)
                leg = Leg(**leg)
            if not isinstance(leg, Leg):
                raise ParameterError("mission.legs", leg, "a table of road, speed_kmh, load_case, fraction")
            legs.append(leg)
        if not legs:
            raise ParameterError("mission.legs", [], "must hold at least one leg")
        total = sum(leg.fraction for leg in legs)
        if abs(total - 1.0) > FRACTION_TOL:
            raise ParameterError("mission.legs.fraction", [leg.fraction for leg in legs],
                                 f"must add up to 1 (they add up to {total:.6g})")
        object.__setattr__(self, "legs", tuple(legs))
        hours = _number("mission.hours", self.hours, "driving hours in (0, 24]", positive=True)
        if hours > 24.0:
            raise ParameterError("mission.hours", self.hours, "driving hours in (0, 24]")
        object.__setattr__(self, "hours", hours)
        if self.objective not in MISSION_OBJECTIVES:
            raise unknown_name_error("mission.objective", self.objective, MISSION_OBJECTIVES)

    @classmethod
    def from_config(cls, config: dict) -> Mission:
        """A mission from a study's ``[mission]`` table (``hours``, ``objective``, ``[[mission.legs]]``)."""
        if not isinstance(config, dict):
            raise ParameterError("mission", config, "must be a table")
        for key in config:
            if key not in MISSION_KEYS:
                raise unknown_name_error("mission key", key, MISSION_KEYS)
        if "legs" not in config:
            raise ParameterError("mission.legs", None, "a mission needs [[mission.legs]] tables")
        return cls(tuple(config["legs"]), config.get("hours", 8.0), config.get("objective", "none"))

    @property
    def fractions(self) -> np.ndarray:
        return np.array([leg.fraction for leg in self.legs])

    def scenarios(self):
        """The legs as design scenarios weighted by their fractions (zero-share legs dropped).

        With these scenarios and ``Objective(locations={"seat": 1})`` the design problem's
        ``aw.seat`` is the mission's a_w,eq; with the weight sqrt(T / 8 h) its objective is A(8).
        """
        from truckride.problem.design import Scenario
        return [Scenario(leg.road, leg.speed_kmh, leg.load_case, leg.fraction) for leg in self.legs
                if leg.fraction > 0]

    def objective_weight(self) -> float:
        """Factor on the seat's a_w,eq that gives the mission objective (1, or sqrt(T / 8 h))."""
        return math.sqrt(self.hours / REFERENCE_HOURS) if self.objective == "a8" else 1.0

    def apply(self, problem):
        """The design problem with the legs as scenarios and the mission objective (``objective``
        "aw" or "a8"); unchanged with "none"."""
        if self.objective == "none":
            return problem
        from truckride.problem.design import DesignProblem, Objective
        for leg in self.legs:
            if leg.load_case not in problem.load_cases:
                raise unknown_name_error("mission.legs.load_case", leg.load_case, problem.load_cases)
        objective = Objective({"seat": self.objective_weight()}, problem.objective.weighting)
        return DesignProblem(problem.variables, self.scenarios(), objective, problem.constraints,
                             problem.load_cases, problem.frequencies, rate_laws=problem.rate_laws)


# --------------------------------------------------------------------------- formulas
def energy_equivalent(aw, fractions) -> np.ndarray:
    """a_w,eq = sqrt(sum_i f_i a_w,i^2 / sum_i f_i) (ISO 2631-1 Annex B.3).

    ``aw``: (..., n_legs) in m/s^2; ``fractions``: (n_legs,) time shares (normalised here).
    """
    aw = np.asarray(aw, dtype=float)
    f = np.asarray(fractions, dtype=float)
    if f.ndim != 1 or aw.shape[-1] != f.size:
        raise ParameterError("fractions", f.tolist(), f"one share per leg ({aw.shape[-1]})")
    if np.any(f < 0) or f.sum() <= 0:
        raise ParameterError("fractions", f.tolist(), "shares >= 0, not all zero")
    return np.sqrt(aw**2 @ f / f.sum())


def a8(aw_eq, hours: float) -> np.ndarray:
    """Daily exposure A(8) = a_w,eq sqrt(T / 8 h) (Directive 2002/44/EC Annex part B, k = 1)."""
    hours = _number("hours", hours, "driving hours > 0", positive=True)
    return np.asarray(aw_eq, dtype=float) * math.sqrt(hours / REFERENCE_HOURS)


def hours_to_value(aw_eq, value: float) -> np.ndarray:
    """Driving hours after which A(8) reaches ``value`` at a constant a_w,eq: 8 h (value / a_w,eq)^2.

    Infinite where a_w,eq = 0.
    """
    aw_eq = np.asarray(aw_eq, dtype=float)
    value = _number("value", value, "an exposure value > 0 m/s^2", positive=True)
    with np.errstate(divide="ignore"):
        return REFERENCE_HOURS * (value / aw_eq) ** 2


def gaussian_vdv(aw, seconds) -> np.ndarray:
    """VDV of a stationary Gaussian weighted acceleration of RMS ``aw`` over ``seconds``:
    (3 a_w^4 T)^(1/4), m/s^1.75 (ISO 2631-1 clause 6.3.2 with E[a^4] = 3 a_w^4)."""
    return (GAUSSIAN_KURTOSIS * np.asarray(aw, dtype=float) ** 4 * np.asarray(seconds, dtype=float)) ** 0.25


def daily_vdv(aw, fractions, hours: float, vdv_rate=None) -> np.ndarray:
    """Daily VDV (sum_i VDV_i^4)^(1/4) of the legs over ``hours`` of driving (ISO 2631-1 6.3.2).

    Parameters
    ----------
    aw : array_like (..., n_legs)
        The legs' a_w, m/s^2.
    fractions : array_like (n_legs,)
    hours : float
    vdv_rate : array_like (..., n_legs), optional
        Each leg's VDV^4 per second of driving, (m/s^1.75)^4 / s, e.g. VDV^4 / T of a
        simulated record; default the Gaussian 3 a_w^4.
    """
    hours = _number("hours", hours, "driving hours > 0", positive=True)
    f = np.asarray(fractions, dtype=float)
    rate = GAUSSIAN_KURTOSIS * np.asarray(aw, dtype=float) ** 4 if vdv_rate is None else np.asarray(vdv_rate)
    return (rate @ (f / f.sum()) * hours * 3600.0) ** 0.25


def hours_to_vdv(vdv_day, hours: float, value: float) -> np.ndarray:
    """Driving hours after which the daily VDV reaches ``value``: T (value / VDV_T)^4 (VDV ~ T^(1/4))."""
    hours = _number("hours", hours, "driving hours > 0", positive=True)
    value = _number("value", value, "a VDV > 0 m/s^1.75", positive=True)
    with np.errstate(divide="ignore"):
        return hours * (value / np.asarray(vdv_day, dtype=float)) ** 4


def exposure_table(aw_legs, mission: Mission, crest_factors=None, designs=None) -> pd.DataFrame:
    """Daily exposure of one or more designs on a mission, one row per design.

    Parameters
    ----------
    aw_legs : array_like (n_designs, n_legs) or (n_legs,)
        The seat's a_w on each leg (m/s^2), in the mission's leg order.
    mission : Mission
    crest_factors : array_like like ``aw_legs``, optional
        Crest factors of the legs (e.g. from a time-domain record); where one exceeds 9, the
        row's ``vdv_required`` is True (ISO 2631-1 clause 6.3).
    designs : list of str, optional
        Row labels.

    Returns
    -------
    pandas.DataFrame
        ``aw_eq``, ``a8``, ``hours_to_eav``, ``hours_to_elv``, ``vdv``, ``hours_to_vdv_eav``,
        ``hours_to_vdv_elv``, ``above_eav``, ``above_elv`` and, with crest factors,
        ``crest_factor_max`` and ``vdv_required``.
    """
    aw = np.atleast_2d(np.asarray(aw_legs, dtype=float))
    f = mission.fractions
    aw_eq = energy_equivalent(aw, f)
    day = a8(aw_eq, mission.hours)
    vdv = daily_vdv(aw, f, mission.hours)
    out = pd.DataFrame({
        "aw_eq": aw_eq, "a8": day,
        "hours_to_eav": hours_to_value(aw_eq, EXPOSURE_ACTION_VALUE),
        "hours_to_elv": hours_to_value(aw_eq, EXPOSURE_LIMIT_VALUE),
        "vdv": vdv,
        "hours_to_vdv_eav": hours_to_vdv(vdv, mission.hours, VDV_ACTION_VALUE),
        "hours_to_vdv_elv": hours_to_vdv(vdv, mission.hours, VDV_LIMIT_VALUE),
        "above_eav": day >= EXPOSURE_ACTION_VALUE, "above_elv": day >= EXPOSURE_LIMIT_VALUE,
    }, index=designs)
    if crest_factors is not None:
        cf = np.atleast_2d(np.asarray(crest_factors, dtype=float))
        out["crest_factor_max"] = cf.max(axis=1)
        out["vdv_required"] = out["crest_factor_max"] > CREST_FACTOR_LIMIT
    return out
