"""Time-domain acceptance of a study's chosen design: end-stop contacts and event VDV against
the baseline.

The travel constraints keep each element's static offset + k sigma of its stroke within its
end stops (``constraints.sigma_factor``, docs/constraints.md): for a Gaussian stroke a proxy
for how often the stops are touched. A soft seat with friction is not Gaussian (stick-slip),
and the statistical linearisation's sigma runs a few per cent low on rough roads
(:mod:`truckride.physics.equivalent`, tests/test_equivalent.py), so an optimum that uses a seat's
whole travel can strike its stops far more often in the nonlinear model than the rule implies.
And the searches optimise RMS on stationary roads, where a soft, lightly damped seat is best;
over a shock (a speed hump) the same seat runs onto its stops, and the vibration dose value
(ISO 2631-1:1997 clause 6.3.2, the measure for shocks the RMS underrates, clause 6.3.3) rises.

Acceptance simulates the baseline and the chosen design with every nonlinear element over each
scenario's road and over the verification's events (same profiles, ``[verification]`` length,
seed and events). Two criteria, both "no worse than the current vehicle":

- each element the chosen design strikes more often than the baseline on some scenario road
  gets its own k raised by ``sigma_step`` (``constraints.travel_sigma_factors``);
- each event (and load case) on which the chosen design's VDV at the verification's location
  exceeds the baseline's by more than ``verification.EVENT_WORSE_TOL`` gets a limit: VDV at most
  the baseline's, as a first-order model of the design variables about the chosen design
  (forward differences of the time-domain VDV, ``constraints.linearised_limits``). The limits
  of earlier rounds stay: each is a cutting plane (Kelley 1960) fitted where it was measured.

The NLP then solves again from the chosen design and its own starts. This repeats up to
``rounds`` times, or until both criteria hold.

``[acceptance]`` study section: ``enabled``, ``rounds`` (default 4), ``sigma_step`` (0.5),
``events`` (true: the VDV criterion). The rounds are written to ``acceptance/rounds.csv`` and
the report.
"""
from __future__ import annotations

import copy
import dataclasses
import time
from pathlib import Path

import pandas as pd

from truckride.errors import ParameterError, unknown_name_error
from truckride.physics.nonlinear import simulate_nonlinear
from truckride.physics.profiles import synthesised_input
from truckride.runlock import to_csv_atomic

#: Defaults of the ``[acceptance]`` section. Four rounds of half a sigma take k from 3 to at
#: most 5: a Gaussian stroke passes 5 sigma on one side once in about 3.5e6 cycles (Rice), so a
#: design still struck then is struck for reasons a travel factor does not describe (say so, do
#: not go on). The default study's seat needs four on the class C road (results/default_study).
DEFAULTS = {"enabled": True, "rounds": 4, "sigma_step": 0.5, "events": True}
#: Relative step of each design variable in the forward differences of an event's VDV. The VDV
#: of a run onto an end stop changes in steps as impacts come and go; 5 % spans such steps, so
#: the slope is a secant over the range a round moves, not a tangent to one impact's ramp.
VDV_STEP = 0.05


def register_sections() -> None:
    """Declare ``[acceptance]`` in the study-file schema (:mod:`truckride.study.schema`). Idempotent."""
    from truckride.study import schema as ss
    Key, Section = ss.Key, ss.Section
    ss.register_section(Section("acceptance", "Time-domain acceptance of the chosen design before the Pareto "
                                "fronts: each element the nonlinear model strikes against its end stops more "
                                "often than in the baseline, over the scenario roads, gets a larger travel "
                                "factor k (constraints.travel_sigma_factors) and the NLP solves again.", keys=(
        Key("enabled", "boolean", DEFAULTS["enabled"], "Run this stage (it needs the NLP)."),
        Key("rounds", "integer", DEFAULTS["rounds"], "Most rounds of raising k and solving again.",
            check=ss.at_least(0)),
        Key("sigma_step", "number", DEFAULTS["sigma_step"], "What each round adds to a struck element's k.",
            allowed="> 0"),
        Key("events", "boolean", DEFAULTS["events"], "Also hold the seat VDV over each verification event "
            "at most the baseline's (a linearised limit, constraints.linearised_limits, each round)."),
    ), in_template=False), replace=True)


def options(section) -> dict:
    """The ``[acceptance]`` options with defaults filled in; unknown keys are refused."""
    section = {} if section is None else section
    if not isinstance(section, dict):
        raise ParameterError("acceptance", section, "must be a table")
    for key in section:
        if key not in DEFAULTS:
            raise unknown_name_error("acceptance key", key, DEFAULTS)
    out = {**DEFAULTS, **copy.deepcopy(section)}
    step = out["sigma_step"]
    if isinstance(step, bool) or not isinstance(step, (int, float)) or not step > 0:
        raise ParameterError("acceptance.sigma_step", step, "must be a number > 0")
    rounds = out["rounds"]
    if isinstance(rounds, bool) or not isinstance(rounds, int) or rounds < 0:
        raise ParameterError("acceptance.rounds", rounds, "must be an integer >= 0")
    if not isinstance(out["events"], bool):
        raise ParameterError("acceptance.events", out["events"], "must be true or false")
    return out


def end_stop_contacts(problem, designs: dict, length_m: float, seed: int) -> pd.DataFrame:
    """End-stop contacts of each design on each scenario road in the nonlinear model.

    Returns
    -------
    DataFrame
        One row per design, scenario and element with stops: ``design``, ``scenario``,
        ``element``, ``impacts``, ``bump``, ``rebound``.
    """
    names = list(designs)
    rows = []
    for sc in problem.scenarios:
        vehicles = [problem.vehicle(designs[n], sc.load_case) for n in names]
        road = synthesised_input(sc.road, length_m, sc.speed_kmh, seed=int(seed))
        for n, r in zip(names, simulate_nonlinear(vehicles, road, sc.speed_kmh)):
            for element, row in r.impacts().iterrows():
                rows.append({"design": n, "scenario": sc.label, "element": element, "impacts": int(row["impacts"]),
                             "bump": int(row["bump"]), "rebound": int(row["rebound"])})
    return pd.DataFrame(rows, columns=["design", "scenario", "element", "impacts", "bump", "rebound"])


def struck_more(contacts: pd.DataFrame) -> dict:
    """Elements the chosen design strikes more often than the baseline: element -> the worst
    (scenario, chosen impacts, baseline impacts)."""
    wide = contacts.pivot_table(index=["element", "scenario"], columns="design", values="impacts",
                                aggfunc="sum", fill_value=0)
    out = {}
    for (element, scenario), row in wide.iterrows():
        excess = row.get("chosen", 0) - row.get("baseline", 0)
        if excess > 0 and (element not in out or excess > out[element][1] - out[element][2]):
            out[element] = (scenario, int(row.get("chosen", 0)), int(row.get("baseline", 0)))
    return out


def tightened(constraints, elements, step: float):
    """``constraints`` with the travel factor k of each of ``elements`` raised by ``step``."""
    factors = dict(constraints.travel_sigma_factors)
    for e in elements:
        factors[e] = factors.get(e, constraints.sigma_factor) + step
    return dataclasses.replace(constraints, travel_sigma_factors=factors)


def with_constraints(problem, constraints):
    """A copy of ``problem`` with other limits; its evaluators (which the limits do not touch)
    are shared, its margin catalogue is rebuilt."""
    new = copy.copy(problem)
    new.constraints = constraints
    new._cache = {k: v for k, v in problem._cache.items() if not (isinstance(k, tuple) and k[0] == "catalogue")}
    return new


def event_vdv(problem, designs: dict, verification: dict) -> pd.DataFrame:
    """VDV at the verification's location of each design over each event, in the nonlinear model.

    Returns
    -------
    DataFrame
        One row per design and case: ``design``, ``event``, ``load_case``, ``case``, ``vdv``
        (m/s^1.75, ISO 2631-1 clause 6.3.2).
    """
    from truckride.study.verification import event_runs
    loc = verification["location"]
    rows = [{"design": n, "event": spec["name"], "load_case": lc, "case": case, "vdv": r.summary(loc)["vdv"]}
            for spec, lc, case, results in event_runs(problem, designs, verification)
            for n, r in zip(designs, results)]
    return pd.DataFrame(rows, columns=["design", "event", "load_case", "case", "vdv"])


def vdv_worse(vdv: pd.DataFrame, tol: float) -> dict:
    """Cases on which the chosen design's VDV exceeds the baseline's by more than ``tol``:
    case -> (event, load case, chosen VDV, baseline VDV)."""
    wide = vdv.pivot_table(index=["case", "event", "load_case"], columns="design", values="vdv", aggfunc="first")
    return {case: (event, lc, float(row["chosen"]), float(row["baseline"]))
            for (case, event, lc), row in wide.iterrows() if row["chosen"] > (1.0 + tol) * row["baseline"]}


def _slug(text: str) -> str:
    return "".join(ch if ch.isalnum() or ch in ".-_" else "-" for ch in text)


def admit_baseline(slope: dict, at: dict, value: float, baseline: dict, limit: float) -> dict:
    """Slopes of a linear model ``value + slope . (x - at)`` that admit the baseline.

    The baseline's own VDV is the limit, so a model that puts the baseline above it
    contradicts a measurement. Then the slopes get the smallest change, in relative
    coordinates ``(x - at) / at``, that puts the model through the baseline's measured value
    (the secant condition with least change, as in Broyden's update: Nocedal and Wright,
    *Numerical Optimization*, 2nd ed., sec. 11.1); a model that admits the baseline is kept.
    """
    names = list(slope)
    scale = [abs(at[n]) or 1.0 for n in names]
    d = [(baseline[n] - at[n]) / sc for n, sc in zip(names, scale)]
    g = [slope[n] * sc for n, sc in zip(names, scale)]
    excess = value + sum(gi * di for gi, di in zip(g, d)) - limit
    dd = sum(di * di for di in d)
    if excess <= 0 or dd == 0:
        return dict(slope)
    return {n: (gi - excess * di / dd) / sc for n, gi, di, sc in zip(names, g, d, scale)}


def vdv_limits(problem, chosen: dict, worse: dict, verification: dict, rnd: int,
               baseline: dict | None = None) -> list[dict]:
    """A linearised limit (``constraints.linearised_limits`` entry) for each case of ``worse``:
    VDV at most the baseline's, with the slope of each variable from a forward difference of
    ``VDV_STEP`` of its value (backward where that would leave its bounds), corrected where it
    would exclude ``baseline`` (:func:`admit_baseline`)."""
    steps = {}
    for v in problem.variables:
        x = chosen[v.name]
        h = VDV_STEP * abs(x) if x != 0 else VDV_STEP * (v.upper - v.lower)
        steps[v.name] = h if x + h <= v.upper else -h
    designs = {"chosen": chosen, **{n: {**chosen, n: chosen[n] + h} for n, h in steps.items()}}
    names = {event for event, _, _, _ in worse.values()}
    opts = {**verification, "events": [e for e in verification["events"] if e["name"] in names]}
    table = event_vdv(problem, designs, opts).set_index(["case", "design"])["vdv"]
    loc = verification["location"]
    out = []
    for case, (event, lc, _, base) in worse.items():
        v0 = float(table[(case, "chosen")])
        speed = case.rsplit("@", 1)[1]
        at = {n: float(chosen[n]) for n in steps}
        slope = {n: (float(table[(case, n)]) - v0) / h for n, h in steps.items()}
        if baseline is not None:
            slope = admit_baseline(slope, at, v0, baseline, base)
        out.append({"name": _slug(f"vdv.{loc}.{lc}.{event}.{speed}kmh"), "value": v0, "limit": base,
                    "at": at, "slope": slope,
                    "unit": "m/s^1.75",
                    "meaning": f"{loc} VDV over the {event} at {speed} km/h ({lc}) at most the baseline's "
                               f"{base:.3g} m/s^1.75 (ISO 2631-1 clause 6.3.2), linearised about the design of "
                               f"acceptance round {rnd}"})
    return out


def run_stage(problem, baseline, chosen, solve, section, verification: dict, out_dir: Path, say=print):
    """Tighten the limits the nonlinear model finds broken and solve again until the chosen
    design holds (the module docstring's two criteria).

    Parameters
    ----------
    problem : DesignProblem
    baseline, chosen : Candidate
    solve : callable
        ``solve(problem, chosen) -> Candidate``: the study's NLP on a problem, from the given
        design among its starts.
    section : dict or None
        The ``[acceptance]`` section.
    verification : dict
        The ``[verification]`` options (``truckride.study.verification.options``): length and seed
        of the roads, the events and the location.
    out_dir : Path
        The ``acceptance/`` folder.

    Returns
    -------
    problem, chosen, info
        The problem with the final limits, its chosen design and the stage's facts.

    Notes
    -----
    Long because each round's checks, log entry and new limits share its simulations.
    """
    from truckride.study.verification import EVENT_WORSE_TOL
    opts = options(section)
    if not opts["enabled"] or opts["rounds"] == 0:
        return problem, chosen, {"status": "skipped", "reason": "disabled in the study file"}
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    events = opts["events"] and bool(verification.get("events"))
    # The baseline does not change between rounds: simulated once.
    base_contacts = end_stop_contacts(problem, {"baseline": baseline.x}, verification["length_m"],
                                      verification["seed"])
    base_vdv = event_vdv(problem, {"baseline": baseline.x}, verification) if events else None
    log, frames, accepted = [], [], False
    for rnd in range(opts["rounds"] + 1):
        contacts = pd.concat([base_contacts, end_stop_contacts(problem, {"chosen": chosen.x}, verification["length_m"],
                                                               verification["seed"])], ignore_index=True)
        frames.append(contacts.assign(round=rnd))
        worse = struck_more(contacts)
        shocks = vdv_worse(pd.concat([base_vdv, event_vdv(problem, {"chosen": chosen.x}, verification)]),
                           EVENT_WORSE_TOL) if events else {}
        entry = {"round": rnd, "objective": chosen.objective, "feasible": chosen.feasible,
                 "travel_sigma_factors": dict(problem.constraints.travel_sigma_factors),
                 "vdv_limits": len(problem.constraints.linearised_limits),
                 "struck_more": {e: {"scenario": s, "chosen": c, "baseline": b} for e, (s, c, b) in worse.items()},
                 "vdv_worse": {c: {"chosen": v, "baseline": b} for c, (_, _, v, b) in shocks.items()}}
        log.append(entry)
        say(f"acceptance round {rnd}: objective {chosen.objective:.4g}; " + (
            "no end stop struck more often than in the baseline" if not worse else
            "; ".join(f"{e} {c} against {b} contacts on {s}" for e, (s, c, b) in worse.items())) + (
            "" if not events else "; no event VDV worse than the baseline's" if not shocks else
            "; " + "; ".join(f"VDV {v:.3g} against {b:.3g} on {c}" for c, (_, _, v, b) in shocks.items())))
        if not worse and not shocks:
            accepted = True
            break
        if rnd == opts["rounds"]:
            break
        limits = tightened(problem.constraints, worse, opts["sigma_step"])
        if shocks:
            limits = dataclasses.replace(limits, linearised_limits=list(limits.linearised_limits)
                                         + vdv_limits(problem, chosen.x, shocks, verification, rnd, baseline.x))
        problem = with_constraints(problem, limits)
        chosen = solve(problem, chosen)
    to_csv_atomic(pd.concat(frames, ignore_index=True), out_dir / "contacts.csv", index=False)
    rounds = pd.DataFrame([{"round": e["round"], "objective": e["objective"], "feasible": e["feasible"],
                            "travel_sigma_factors": "; ".join(f"{k} = {v:g}" for k, v in
                                                              e["travel_sigma_factors"].items()) or "none",
                            "vdv_limits": e["vdv_limits"],
                            "struck_more": "; ".join(f"{k}: {v['chosen']} against {v['baseline']} on {v['scenario']}"
                                                     for k, v in e["struck_more"].items()) or "none",
                            "vdv_worse": "; ".join(f"{k}: {v['chosen']:.4g} against {v['baseline']:.4g}"
                                                   for k, v in e["vdv_worse"].items()) or "none"}
                           for e in log])
    to_csv_atomic(rounds, out_dir / "rounds.csv", index=False)
    info = {"status": "done", "accepted": accepted, "rounds": len(log) - 1, "config": opts,
            "travel_sigma_factors": dict(problem.constraints.travel_sigma_factors),
            "linearised_limits": list(problem.constraints.linearised_limits), "log": log,
            "wall_time_s": time.perf_counter() - t0}
    return problem, chosen, info


def _stage(data) -> dict:
    return ((data.get("study") or {}).get("stages") or {}).get("acceptance") or {}


def report_summary(data) -> list[str]:
    """A sentence for the report's conclusion: what the acceptance changed."""
    st = _stage(data)
    if st.get("status") != "done":
        return []
    factors = st.get("travel_sigma_factors") or {}
    limits = st.get("linearised_limits") or []
    if not factors and not limits:
        return ["In the time domain the first chosen design strikes no end stop more often than the baseline "
                "over the scenario roads" + (", and no event's VDV exceeds the baseline's," if
                                             st["config"].get("events") else ",")
                + " so its limits stayed those of the study file."]
    changes = []
    if factors:
        changes.append("raised the travel factor k to " + "; ".join(f"{e} {v:g}" for e, v in factors.items()))
    if limits:
        log = st.get("log") or []
        cases = sorted({c for e in log[:-1] for c in e.get("vdv_worse") or {}})    # the last round adds none
        changes.append(f"added {len(limits)} linearised VDV limit(s) ({'; '.join(cases)}: at most the baseline's)")
    if st.get("accepted"):
        done = "no end stop is struck more often than in the baseline and no event's VDV exceeds the baseline's"
    else:
        done = "the last round still fails a criterion (see the warning)"
    return [f"Time-domain acceptance {' and '.join(changes)} in {st.get('rounds')} round(s), after which {done}."]


def report_flags(data) -> list[str]:
    """A warning line when the acceptance ended with a criterion still failed."""
    st = _stage(data)
    if st.get("status") != "done" or st.get("accepted", True):
        return []
    last = (st.get("log") or [{}])[-1]
    out = []
    if last.get("struck_more"):
        out.append("End stops in acceptance: after the last round the chosen design still strikes "
                   + "; ".join(f"{e} {v['chosen']} times against {v['baseline']} on {v['scenario']}"
                               for e, v in last["struck_more"].items())
                   + ". A larger travel factor may not be the cure: check the element's travel, damping and friction.")
    if last.get("vdv_worse"):
        out.append("Events in acceptance: after the last round the chosen design's VDV still exceeds the "
                   "baseline's on " + "; ".join(f"{c} ({v['chosen']:.3g} against {v['baseline']:.3g} m/s^1.75)"
                                                for c, v in last["vdv_worse"].items())
                   + ". More rounds ([acceptance] rounds) refit the linearised limits closer to the optimum.")
    return out


def report_section(data):
    """The report's section "Time-domain acceptance of the chosen design"."""
    from truckride.report import Section
    st = _stage(data)
    if not st:
        return None
    s = Section("Time-domain acceptance of the chosen design")
    if st.get("status") != "done":
        s.not_run("time-domain acceptance" + (f" ({st['reason']})" if st.get("reason") else ""))
        return s
    s.text("The travel limits hold static offset + k σ of each stroke within its end stops, a Gaussian proxy "
           "for how often the stops are touched; seat friction makes the stroke non-Gaussian. Before the "
           "Pareto fronts, the baseline and the chosen design are simulated with every nonlinear element "
           "over each scenario road (the verification's roads). Each element the chosen design strikes more "
           "often than the baseline gets its own k raised by "
           f"{st['config']['sigma_step']:g} (constraints.travel_sigma_factors), and the NLP solves again from "
           "the chosen design.")
    if st["config"].get("events"):
        s.text("The searches minimise RMS on stationary roads; over a shock the vibration dose value is the "
               "measure (ISO 2631-1:1997 clauses 6.3.2-6.3.3). Both designs also run over the verification's "
               "events, and on each event where the chosen design's VDV exceeds the baseline's by more than "
               "the verification's tolerance, the NLP gets a limit: VDV at most the baseline's, as a "
               "first-order model of the design variables about the chosen design (forward differences of "
               "the time-domain VDV; constraints.linearised_limits). Limits of earlier rounds stay.")
    s.text("The fronts, the sensitivity and the verification use the final limits; the grid ran before, with "
           "the study file's.")
    rows = []
    for e in st.get("log") or []:
        rows.append([e["round"], e["objective"], "yes" if e["feasible"] else "no",
                     "; ".join(f"{k} = {v:g}" for k, v in e["travel_sigma_factors"].items()) or "study file's",
                     e.get("vdv_limits", 0),
                     "; ".join(f"{k}: {v['chosen']} against {v['baseline']} ({v['scenario']})"
                               for k, v in e["struck_more"].items()) or "none",
                     "; ".join(f"{k}: {v['chosen']:.3g} against {v['baseline']:.3g}"
                               for k, v in (e.get("vdv_worse") or {}).items()) or "none"])
    s.table(["round", "objective (m/s²)", "feasible", "travel factors k", "VDV limits",
             "struck more often than the baseline", "event VDV above the baseline's (m/s^1.75)"],
            rows, "Rounds of the acceptance: the chosen design of each round, the end stops it strikes "
            "(contacts over the scenario road, chosen against baseline) and the events on which its VDV "
            "exceeds the baseline's.")
    return s
