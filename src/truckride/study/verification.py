"""Verification of a study's designs in the time domain, with the vehicle's nonlinear elements.

After the searches, which optimise the linear model on stationary random roads, the baseline
and the chosen design are simulated with their end stops, damper laws, seat friction and tyre
lift-off (:mod:`truckride.physics.nonlinear`) over

- every scenario's road, a synthesised profile of ``length_m`` (one period, after a run-in);
- a standard set of events (:data:`DEFAULT_EVENTS`), each at its stated speed, for every load
  case of the scenarios.

It reports a_w linear (frequency domain) against nonlinear, VDV, MTVV and the ISO 2631-1
clause 6.3.3 rule, end-stop impacts per km and per event with the peak stop force and the
largest seat jerk, and the tyres' loss-of-contact time fraction; a chosen design that hits an
end stop where the baseline does not is flagged.

``[verification]`` study section (defaults in :data:`DEFAULTS`): ``enabled``, ``length_m``
(road length per scenario, m; 1000 m, and 400 m in quick mode unless given), ``seed`` (of the
profiles' phases), ``events`` (a list of tables: ``name``, ``kind``, ``height`` or ``depth``,
``length``, ``ramp``, ``speed_kmh``; see :class:`truckride.physics.profiles.Event`), ``settle_s``
(record after the last axle leaves an event, s), ``location`` (where a_w, VDV, MTVV and jerk
are taken; ``"seat"``).

Files written to the ``verification/`` folder of the results: ``roads.csv``, ``events.csv``,
``impacts.csv`` (per design, case and element), ``worst_event.csv`` (time history of the event
with the largest peak acceleration) and ``verification.json`` (configuration, flags, timing).
"""
from __future__ import annotations

import copy
import math
import time
from pathlib import Path

import pandas as pd

from truckride.errors import ParameterError, unknown_name_error
from truckride.physics.nonlinear import simulate_nonlinear
from truckride.physics.profiles import Event, EventRoad, synthesised_input
from truckride.provenance import write_json
from truckride.runlock import to_csv_atomic
from truckride.physics.response import ride
#: TRRL Laboratory Report LR 597, 1973), as a half-sine, at a 30 km/h traffic-calmed speed; the
#: pothole is 50 mm deep, where ASTM D6433's deepest pothole class (depth over 50 mm) begins,
#: and 1 m long, at 60 km/h.
DEFAULT_EVENTS = (
    {"name": "speed hump", "kind": "half_sine", "height": 0.1, "length": 3.7, "speed_kmh": 30.0},
    {"name": "pothole", "kind": "pothole", "depth": 0.05, "length": 1.0, "ramp": 0.05, "speed_kmh": 60.0},
)
#: Defaults of the ``[verification]`` section. 1 km per scenario keeps the demo's verification
#: to tens of seconds (studies/benchmark_timedomain.py: ~1 s per simulated minute per design).
DEFAULTS = {"enabled": True, "length_m": 1000.0, "seed": 0, "events": list(DEFAULT_EVENTS), "settle_s": 3.0,
            "location": "seat"}
QUICK_LENGTH_M = 400.0
#: Where an event begins on its record (m): the vehicle rolls on level road first.
EVENT_START_M = 5.0
#: Bound of the time-domain discretisation on a_w (the linear model on the same record agrees
#: with the frequency domain within it: tests/test_nonlinear.py::test_linear_check_full_period).
DISCRETISATION_TOL = 0.01


def register_sections() -> None:
    """Declare ``[verification]`` in the study-file schema (:mod:`truckride.study.schema`).

    The schema checks the keys and their types; :func:`options` checks the events in full and
    names the field. Idempotent.
    """
    from truckride.study import schema as ss
    Key, Section = ss.Key, ss.Section
    ss.register_section(Section("verification", "Time-domain check of the baseline and the chosen design with "
                                "the vehicle's nonlinear elements (end stops, damper laws, seat friction, tyre "
                                "lift-off) over every scenario road and a standard set of events.", keys=(
        Key("enabled", "boolean", DEFAULTS["enabled"], "Run this stage."),
        Key("length_m", "number", DEFAULTS["length_m"], "Synthesised road length per scenario (400 m in "
            "quick mode unless given).", unit="m", allowed="> 0"),
        Key("seed", "integer", DEFAULTS["seed"], "Seed of the road profiles' phases.", check=ss.at_least(0)),
        Key("events", "any", ss.COMPUTED, "[[verification.events]]: name, kind (half_sine, trapezoid, pothole, "
            "step), height or depth, length, ramp, speed_kmh (truckride.physics.profiles.Event).",
            default_doc="a 0.1 m x 3.7 m speed hump at 30 km/h and a 50 mm x 1 m pothole at 60 km/h"),
        Key("settle_s", "number", DEFAULTS["settle_s"], "Record kept after the last axle leaves an event.",
            unit="s", check=ss.at_least(0)),
        Key("location", "string", DEFAULTS["location"], "Where a_w, VDV, MTVV and the jerk are taken."),
    ), in_template=False), replace=True)


def options(section, quick: bool = False) -> dict:
    """The ``[verification]`` options with defaults filled in; unknown keys are refused."""
    section = {} if section is None else section
    if not isinstance(section, dict):
        raise ParameterError("verification", section, "must be a table")
    for key in section:
        if key not in DEFAULTS:
            raise unknown_name_error("verification key", key, DEFAULTS)
    out = {**copy.deepcopy(DEFAULTS), **copy.deepcopy(section)}
    if quick and "length_m" not in section:
        out["length_m"] = QUICK_LENGTH_M
    if isinstance(out["length_m"], bool) or not isinstance(out["length_m"], (int, float)) or out["length_m"] <= 0:
        raise ParameterError("verification.length_m", out["length_m"], "a road length > 0 m")
    events = []
    for i, e in enumerate(out["events"] or []):
        if not isinstance(e, dict):
            raise ParameterError(f"verification.events[{i}]", e, "a table")
        e = dict(e)
        name = e.pop("name", f"event {i + 1}")
        if "speed_kmh" not in e:
            raise ParameterError(f"verification.events[{i}].speed_kmh", None, "is missing")
        speed = e.pop("speed_kmh")
        events.append({"name": name, "speed_kmh": speed,
                       "event": Event.from_dict({"position": EVENT_START_M, **e}, f"verification.events[{i}]")})
    out["events"] = events
    return out


def verify(problem, designs: dict, opts: dict, progress: bool = False):
    """Simulate ``designs`` ({name: design}) over the scenario roads and the events.

    Returns
    -------
    roads, events, impacts, worst : pandas.DataFrame
        See the module docstring's files; ``worst`` is the time history of the worst event.

    Notes
    -----
    Long because roads and events share the per-load-case batches of designs.
    """
    names = list(designs)
    loc = opts["location"]
    roads, ev_rows, imp_rows = [], [], []
    worst = (None, -1.0)

    def impacts(r, case):
        for el, row in r.impacts().iterrows():
            imp_rows.append({"case": case, "element": el, **row.to_dict()})

    # The problem's own prediction (with the equivalent damping of its rate laws, problem.rate_laws),
    # which the searches optimised; "aw_linear" is the paper's linear model without friction.
    predicted = {n: problem.evaluate(designs[n]) for n in names}
    for sc in problem.scenarios:
        vehicles = [problem.vehicle(designs[n], sc.load_case) for n in names]
        inp = synthesised_input(sc.road, opts["length_m"], sc.speed_kmh, seed=int(opts["seed"]))
        t0 = time.perf_counter()
        results = simulate_nonlinear(vehicles, inp, sc.speed_kmh)
        for n, v, r in zip(names, vehicles, results):
            lin = ride(v, sc.road, sc.speed_kmh, problem.frequencies).weighted_rms(loc)
            s = r.summary(loc)
            roads.append({"design": n, "scenario": sc.label, "load_case": sc.load_case, "road": sc.road.name,
                          "speed_kmh": sc.speed_kmh, "aw_linear": lin,
                          "aw_predicted": predicted[n].get(f"aw.{loc}@{sc.label}", lin), "aw_nonlinear": s["a_w"],
                          "aw_change": s["a_w"] / lin - 1.0, **{k: s[k] for k in s if k != "a_w"},
                          "basic_method_not_enough_at": _rule_locations(r)})
            start = len(imp_rows)
            impacts(r, sc.label)
            for row in imp_rows[start:]:
                row["design"] = n
        if progress:
            print(f"  verification {sc.label}: {len(names)} design(s), {opts['length_m']:g} m "
                  f"({time.perf_counter() - t0:.1f} s)", flush=True)

    for spec, lc, case, results in event_runs(problem, designs, opts):
        for n, r in zip(names, results):
            s = r.summary(loc)
            ev_rows.append({"design": n, "event": spec["name"], "load_case": lc, "case": case,
                            "speed_kmh": spec["speed_kmh"], "peak_acc": s["peak_acc"],
                            "peak_aw": float(r.weighted[loc].abs().max()), "vdv": s["vdv"], "mtvv": s["mtvv"],
                            "crest_factor": s["crest_factor"], "impacts": s["impacts"],
                            "peak_stop_force_N": s["peak_stop_force_N"], "max_jerk": s["max_jerk"],
                            "loss_of_contact_max": s["loss_of_contact_max"], "duration_s": s["duration_s"],
                            "basic_method_not_enough_at": _rule_locations(r)})
            start = len(imp_rows)
            impacts(r, case)
            for row in imp_rows[start:]:
                row["design"] = n
        peak = max(r.peak(loc) for r in results)
        if peak > worst[1]:
            worst = ((case, results), peak)

    hist = None
    if worst[0] is not None:
        case, results = worst[0]
        frames = []
        for n, r in zip(names, results):
            cols = {"t": r.signals.index.to_numpy(), "acceleration": r.signals[f"acceleration:{loc}"].to_numpy(),
                    "a_w": r.weighted[loc].to_numpy()}
            if f"deflection:{loc}" in r.signals:
                law = r.laws[loc]
                cols.update(deflection=r.signals[f"deflection:{loc}"].to_numpy(),
                            bump_clearance=law.bump_clearance, rebound_clearance=law.rebound_clearance)
            frames.append(pd.DataFrame(cols).assign(design=n, case=case, location=loc))
        hist = pd.concat(frames, ignore_index=True)
    imp = pd.DataFrame(imp_rows)
    if len(imp):
        imp = imp[["design", "case", "element"] + [c for c in imp.columns if c not in ("design", "case", "element")]]
    return pd.DataFrame(roads), pd.DataFrame(ev_rows), imp, hist


def event_runs(problem, designs: dict, opts: dict):
    """Simulate ``designs`` ({name: design}) over each event, in every load case of the scenarios.

    Yields
    ------
    spec, load_case, case, results
        The event's options (``options(...)["events"]`` entry), the load case, the case label
        ``<load case>:<event>@<speed>`` and one :func:`simulate_nonlinear` result per design, in
        the order of ``designs``.
    """
    names = list(designs)
    load_cases = list(dict.fromkeys(sc.load_case for sc in problem.scenarios))
    for spec in opts["events"]:
        ev: Event = spec["event"]
        for lc in load_cases:
            vehicles = [problem.vehicle(designs[n], lc) for n in names]
            length = event_record_m(ev, spec["speed_kmh"], vehicles[0], opts["settle_s"])
            results = simulate_nonlinear(vehicles, EventRoad([ev], length), spec["speed_kmh"])
            yield spec, lc, f"{lc}:{spec['name']}@{spec['speed_kmh']:g}", results


def event_record_m(event: Event, speed_kmh: float, vehicle, settle_s: float) -> float:
    """Length of an event's record, m: until the last axle has left the event and the body has
    settled for ``settle_s``."""
    wheelbase = vehicle.axles[-1].x - vehicle.axles[0].x
    return event.end + wheelbase + speed_kmh / 3.6 * settle_s


def _rule_locations(r) -> str:
    """Acceleration locations where ISO 2631-1 clause 6.3.3 asks for more than the basic method."""
    return " ".join(loc for loc in r.weighted.columns if not r.shock(loc).basic_method_sufficient) or "none"


def flags(impacts: pd.DataFrame | None) -> list[str]:
    """Cases where the chosen design hits an end stop and the baseline does not."""
    if impacts is None or not len(impacts) or not {"baseline", "chosen"} <= set(impacts["design"]):
        return []
    wide = impacts.pivot_table(index=["case", "element"], columns="design", values="impacts", aggfunc="sum")
    hit = wide[(wide["chosen"] > 0) & (wide["baseline"] == 0)]
    return [f"{el} on {case} ({int(n)} impact{'s' if n != 1 else ''})" for (case, el), n in hit["chosen"].items()]


def run_stage(problem, designs: dict, section, out_dir: Path, quick: bool = False, progress: bool = True) -> dict:
    """The study's verification stage: simulate, write the files, return the stage's facts."""
    opts = options(section, quick)
    if not opts["enabled"]:
        return {"status": "skipped", "reason": "disabled in the study file"}
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    roads, events, impacts, hist = verify(problem, designs, opts, progress)
    to_csv_atomic(roads, out_dir / "roads.csv", index=False)
    to_csv_atomic(events, out_dir / "events.csv", index=False)
    to_csv_atomic(impacts, out_dir / "impacts.csv", index=False)
    if hist is not None:
        to_csv_atomic(hist, out_dir / "worst_event.csv", index=False)
    fl = flags(impacts)
    cfg = {k: v for k, v in opts.items() if k != "events"}
    cfg["events"] = [{"name": e["name"], "speed_kmh": e["speed_kmh"], "kind": e["event"].kind,
                      "height": e["event"].height, "length": e["event"].length, "ramp": e["event"].ramp}
                     for e in opts["events"]]
    info = {"status": "done", "config": cfg, "flags": fl, "wall_time_s": time.perf_counter() - t0}
    write_json(out_dir / "verification.json", info)
    return info


# --------------------------------------------------------------------------- report
def _read(d: Path, name: str) -> pd.DataFrame | None:
    try:
        df = pd.read_csv(d / name)
    except (OSError, ValueError, pd.errors.EmptyDataError):
        return None
    return df if len(df) else None


#: A chosen design whose time-domain VDV or peak acceleration over an event exceeds the
#: baseline's by more than this share is flagged: the 1 % discretisation bound
#: (:data:`DISCRETISATION_TOL`) and a margin for the events' sensitivity to phase.
EVENT_WORSE_TOL = 0.05
#: The linear model's predicted a_w improvement is flagged as not holding when the nonlinear
#: simulation keeps less than this share of it on a scenario road.
KEPT_SHARE_FLAG = 0.5


def _pairs(df: pd.DataFrame | None, key: str) -> pd.DataFrame | None:
    """Baseline and chosen rows side by side (columns suffixed ``_b`` and ``_c``), by ``key``."""
    if df is None or not {"baseline", "chosen"} <= set(df["design"]):
        return None
    b = df[df["design"] == "baseline"].set_index(key)
    c = df[df["design"] == "chosen"].set_index(key)
    return b.merge(c, left_index=True, right_index=True, suffixes=("_b", "_c"))


def findings(d: Path) -> tuple[list[str], list[str]]:
    """What the time-domain check says about the chosen design against the baseline.

    Parameters
    ----------
    d : Path
        The results' ``verification/`` folder.

    Returns
    -------
    summary : list of str
        Sentences for the report's conclusion: the seat a_w change on the scenario roads,
        linear against nonlinear, and the events.
    warnings : list of str
        Lines for the top of the report: new end-stop contacts, events where the chosen design
        is worse than the baseline, roads where less than :data:`KEPT_SHARE_FLAG` of the linear
        improvement survives.
    """
    import json
    summary, warnings = [], []
    try:
        info = json.loads((d / "verification.json").read_text())
    except (OSError, ValueError):
        return summary, warnings
    fl = info.get("flags") or []
    if fl:
        warnings.append("End stops: the chosen design hits an end stop where the baseline does not: "
                        + "; ".join(fl) + ".")
    roads = _pairs(_read(d, "roads.csv"), "scenario")
    if roads is not None and len(roads):
        # The prediction the searches optimised (files written before it existed: the linear one).
        col = "aw_predicted" if "aw_predicted_c" in roads.columns else "aw_linear"
        lin = roads[f"{col}_c"] / roads[f"{col}_b"] - 1.0
        non = roads["aw_nonlinear_c"] / roads["aw_nonlinear_b"] - 1.0

        def span(x):
            lo, hi = 100 * x.min(), 100 * x.max()
            return f"{lo:+.0f} %" if abs(hi - lo) < 0.5 else f"{lo:+.0f} % to {hi:+.0f} %"
        summary.append(f"In the time domain with the nonlinear elements the chosen design changes seat a_w by "
                       f"{span(non)} against the baseline on the scenario roads, where the frequency-domain model "
                       f"the searches used predicts {span(lin)}.")
        lost = [(sc, l, n) for sc, l, n in zip(roads.index, lin, non) if l < 0 and n > KEPT_SHARE_FLAG * l]
        if lost:
            warnings.append("Nonlinear hardware: less than half of the predicted seat a_w improvement survives "
                            "the time-domain check on " + "; ".join(
                                f"{sc} ({100 * n:+.0f} % against {100 * l:+.0f} % predicted)" for sc, l, n in lost)
                            + ". Check the end stops, damper laws and seat friction of the vehicle file.")
    events = _pairs(_read(d, "events.csv"), "case")
    if events is not None and len(events):
        worse = [(case, r) for case, r in events.iterrows()
                 if r["vdv_c"] > (1 + EVENT_WORSE_TOL) * r["vdv_b"]
                 or r["peak_acc_c"] > (1 + EVENT_WORSE_TOL) * r["peak_acc_b"]]
        better = len(events) - len(worse)
        summary.append(f"Over the standard events it is better than or within {EVENT_WORSE_TOL:.0%} of the "
                       f"baseline on {better} of {len(events)}" + (" (VDV and peak seat acceleration)." if not worse
                                                                  else ", worse on " + "; ".join(case for case, _ in worse) + "."))
        if worse:
            warnings.append("Events: the chosen design is worse than the baseline on " + "; ".join(
                f"{case} (VDV {r['vdv_c']:.3g} against {r['vdv_b']:.3g} m/s^1.75, peak seat acceleration "
                f"{r['peak_acc_c']:.3g} against {r['peak_acc_b']:.3g} m/s²)" for case, r in worse) + ".")
    return summary, warnings


def report_flags(data) -> list[str]:
    """Warning lines for the top of the report (from the ``verification/`` files)."""
    return findings(Path(data["dir"]) / "verification")[1]


def report_summary(data) -> list[str]:
    """Sentences for the report's conclusion (from the ``verification/`` files)."""
    return findings(Path(data["dir"]) / "verification")[0]


def report_section(data):
    """The report's section "Verification in the time domain" and its figure."""
    from truckride.report import Figure, Section, fmt, pct
    s = Section("Verification in the time domain (nonlinear elements)")
    d = Path(data["dir"]) / "verification"
    roads, events, impacts = _read(d, "roads.csv"), _read(d, "events.csv"), _read(d, "impacts.csv")
    if roads is None and events is None:
        stage = (data["study"].get("stages") or {}).get("verification") or {}
        s.not_run("time-domain verification" + (f" ({stage['reason']})" if stage.get("reason") else ""))
        return s, []
    s.text("The baseline and the chosen design simulated with their end stops, damper laws, seat friction and "
           "tyre lift-off (truckride.physics.nonlinear: exponential integrator, first-order hold, one corrector step) "
           "over each scenario's road and over standard events. a_w linear is the frequency-domain value of "
           "the linear model without friction; the linear model on the same records agrees with it within "
           f"{DISCRETISATION_TOL:.0%}, so larger changes are the nonlinear elements' doing. a_w predicted is the "
           "value the searches optimised: the frequency-domain model with the equivalent damping of the damper "
           "laws and friction (statistical linearisation, truckride.physics.equivalent) when the problem has "
           "rate_laws='equivalent'. ISO 2631-1 clause 6.3.3: the basic RMS method may "
           "underestimate when MTVV/a_w > 1.5, VDV/(a_w T^1/4) > 1.75 or the crest factor > 9.")
    if roads is not None:
        if "aw_predicted" not in roads.columns:
            roads = roads.assign(aw_predicted=roads["aw_linear"])
        s.table(["design", "scenario", "a_w linear", "a_w predicted", "a_w nonlinear", "change from predicted",
                 "VDV (m/s^1.75)", "MTVV",
                 "MTVV/a_w", "VDV ratio", "basic method enough", "stop impacts /km", "peak stop force (N)",
                 "max seat jerk (m/s³)", "tyre off road (max share)"],
                [[r.design, r.scenario, r.aw_linear, r.aw_predicted, r.aw_nonlinear,
                  pct(r.aw_nonlinear, r.aw_predicted), r.vdv, r.mtvv,
                  r.mtvv_ratio, r.vdv_ratio, "yes" if bool(r.basic_method_sufficient) else "no", r.impacts_per_km,
                  r.peak_stop_force_N, r.max_jerk, r.loss_of_contact_max] for r in roads.itertuples()],
                "Scenario roads: synthesised profiles of the scenario's PSD, one period each; measures at the seat "
                "(accelerations in m/s²).")
        if "basic_method_not_enough_at" in roads.columns:
            s.table(["design", "scenario", "locations where the basic method is not enough (clause 6.3.3)"],
                    [[r.design, r.scenario, r.basic_method_not_enough_at] for r in roads.itertuples()])
    if events is not None:
        s.table(["design", "event", "peak acceleration (m/s²)", "peak a_w (m/s²)", "VDV (m/s^1.75)", "MTVV",
                 "stop impacts", "peak stop force (N)", "max seat jerk (m/s³)", "tyre off road (max share)"],
                [[r.design, r.case, r.peak_acc, r.peak_aw, r.vdv, r.mtvv, r.impacts, r.peak_stop_force_N, r.max_jerk,
                  r.loss_of_contact_max] for r in events.itertuples()],
                "Events on level road, each at its stated speed, for every load case.")
    if impacts is not None:
        hit = impacts[impacts["impacts"] > 0]
        if len(hit):
            s.table(["design", "case", "element", "impacts", "bump", "rebound", "per km", "peak stop force (N)"],
                    [[r.design, r.case, r.element, r.impacts, r.bump, r.rebound, r.impacts_per_km,
                      r.peak_stop_force_N] for r in hit.itertuples()], "Every end stop that was hit.")
        else:
            s.text("No end stop was hit on any road or event.")
    figs = []
    hist = _read(d, "worst_event.csv")
    if hist is not None:
        fig = fig_worst(hist, Figure, fmt)
        if fig is not None:
            s.figure(fig)
            figs.append(fig)
    return s, figs


def fig_worst(hist: pd.DataFrame, Figure, fmt):
    from truckride.report.figures import new_figure, to_png
    has_defl = "deflection" in hist.columns
    fig = new_figure(7.0, 5.0 if has_defl else 3.0)
    axes = fig.subplots(2 if has_defl else 1, 1, sharex=True, squeeze=False)[:, 0]
    colours = {"baseline": "#777777", "chosen": "#1565c0"}
    for design, g in hist.groupby("design", sort=False):
        c = colours.get(design, None)
        axes[0].plot(g["t"], g["acceleration"], lw=0.9, color=c, label=design)
        if has_defl:
            axes[1].plot(g["t"], 1000 * g["deflection"], lw=0.9, color=c, label=design)
    loc = str(hist["location"].iloc[0])
    axes[0].set_ylabel(f"{loc} acceleration (m/s$^2$)")
    axes[0].grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    if has_defl:
        for col, sign in (("bump_clearance", 1), ("rebound_clearance", -1)):
            v = float(hist[col].iloc[0])
            if math.isfinite(v):
                axes[1].axhline(sign * 1000 * v, color="#c62828", ls="--", lw=0.8)
        axes[1].set_ylabel(f"{loc} stroke from design (mm)\ncompression +, stops dashed")
        axes[1].grid(alpha=0.3)
    axes[-1].set_xlabel("t (s)")
    case = str(hist["case"].iloc[0])
    return Figure("verification_worst_event", to_png(fig),
                  f"The event with the largest peak {loc} acceleration ({case}): acceleration and stroke against "
                  "the end stops, baseline and chosen design.")
