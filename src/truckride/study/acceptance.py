"""Time-domain acceptance of a study's chosen design: end-stop contacts against the baseline.

The travel constraints keep each element's static offset + k sigma of its stroke within its
end stops (``constraints.sigma_factor``, docs/constraints.md): for a Gaussian stroke a proxy
for how often the stops are touched. A soft seat with friction is not Gaussian (stick-slip),
and the statistical linearisation's sigma runs a few per cent low on rough roads
(:mod:`truckride.physics.equivalent`, tests/test_equivalent.py), so an optimum that uses a seat's
whole travel can strike its stops far more often in the nonlinear model than the rule implies.

Acceptance simulates the baseline and the chosen design with every nonlinear element over each
scenario's road, as the verification does (same profiles, ``[verification]`` length and seed).
Each element the chosen design strikes more often than the baseline on some scenario road gets
its own k raised by ``sigma_step`` (``constraints.travel_sigma_factors``), and the NLP solves
again from the chosen design and its own starts. This repeats up to ``rounds`` times, or until
no element is struck more often than in the baseline. The criterion: over the scenario roads
the chosen design touches no end stop more often than the current vehicle does.

``[acceptance]`` study section: ``enabled``, ``rounds`` (default 4), ``sigma_step`` (0.5).
The rounds are written to ``acceptance/rounds.csv`` and the report.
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
DEFAULTS = {"enabled": True, "rounds": 4, "sigma_step": 0.5}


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


def run_stage(problem, baseline, chosen, solve, section, verification: dict, out_dir: Path, say=print):
    """Raise the struck elements' travel factors and solve again until the chosen design holds.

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
        of the roads.
    out_dir : Path
        The ``acceptance/`` folder.

    Returns
    -------
    problem, chosen, info
        The problem with the final travel factors, its chosen design and the stage's facts.
    """
    opts = options(section)
    if not opts["enabled"] or opts["rounds"] == 0:
        return problem, chosen, {"status": "skipped", "reason": "disabled in the study file"}
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    log, frames, accepted = [], [], False
    for rnd in range(opts["rounds"] + 1):
        contacts = end_stop_contacts(problem, {"baseline": baseline.x, "chosen": chosen.x},
                                     verification["length_m"], verification["seed"])
        frames.append(contacts.assign(round=rnd))
        worse = struck_more(contacts)
        entry = {"round": rnd, "objective": chosen.objective, "feasible": chosen.feasible,
                 "travel_sigma_factors": dict(problem.constraints.travel_sigma_factors),
                 "struck_more": {e: {"scenario": s, "chosen": c, "baseline": b} for e, (s, c, b) in worse.items()}}
        log.append(entry)
        say(f"acceptance round {rnd}: objective {chosen.objective:.4g}; " + (
            "no end stop struck more often than in the baseline" if not worse else
            "; ".join(f"{e} {c} against {b} contacts on {s}" for e, (s, c, b) in worse.items())))
        if not worse:
            accepted = True
            break
        if rnd == opts["rounds"]:
            break
        problem = with_constraints(problem, tightened(problem.constraints, worse, opts["sigma_step"]))
        chosen = solve(problem, chosen)
    to_csv_atomic(pd.concat(frames, ignore_index=True), out_dir / "contacts.csv", index=False)
    rounds = pd.DataFrame([{"round": e["round"], "objective": e["objective"], "feasible": e["feasible"],
                            "travel_sigma_factors": "; ".join(f"{k} = {v:g}" for k, v in
                                                              e["travel_sigma_factors"].items()) or "none",
                            "struck_more": "; ".join(f"{k}: {v['chosen']} against {v['baseline']} on {v['scenario']}"
                                                     for k, v in e["struck_more"].items()) or "none"}
                           for e in log])
    to_csv_atomic(rounds, out_dir / "rounds.csv", index=False)
    info = {"status": "done", "accepted": accepted, "rounds": len(log) - 1, "config": opts,
            "travel_sigma_factors": dict(problem.constraints.travel_sigma_factors), "log": log,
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
    if not factors:
        return ["In the time domain the first chosen design strikes no end stop more often than the baseline "
                "over the scenario roads, so the travel factor stayed the same for every element."]
    k = "; ".join(f"{e} {v:g}" for e, v in factors.items())
    done = "no end stop is struck more often than in the baseline" if st.get("accepted") else \
        "the last round still strikes an end stop more often than the baseline (see the warning)"
    return [f"Time-domain acceptance raised the travel factor k to {k} ({st.get('rounds')} round(s) of "
            f"+{st['config'].get('sigma_step', 0):g}), after which {done}."]


def report_flags(data) -> list[str]:
    """A warning line when the acceptance ended with an element still struck more often."""
    st = _stage(data)
    if st.get("status") != "done" or st.get("accepted", True):
        return []
    last = (st.get("log") or [{}])[-1].get("struck_more") or {}
    return ["End stops in acceptance: after the last round the chosen design still strikes "
            + "; ".join(f"{e} {v['chosen']} times against {v['baseline']} on {v['scenario']}" for e, v in last.items())
            + ". A larger travel factor may not be the cure: check the element's travel, damping and friction."]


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
           "the chosen design. The fronts, the sensitivity and the verification use the final limits; the "
           "grid ran before, with the study file's.")
    rows = []
    for e in st.get("log") or []:
        rows.append([e["round"], e["objective"], "yes" if e["feasible"] else "no",
                     "; ".join(f"{k} = {v:g}" for k, v in e["travel_sigma_factors"].items()) or "study file's",
                     "; ".join(f"{k}: {v['chosen']} against {v['baseline']} ({v['scenario']})"
                               for k, v in e["struck_more"].items()) or "none"])
    s.table(["round", "objective (m/s²)", "feasible", "travel factors k", "struck more often than the baseline"],
            rows, "Rounds of the acceptance: the chosen design of each round and the end stops it strikes "
            "(contacts over the scenario road, chosen against baseline).")
    return s
