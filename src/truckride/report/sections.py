"""The report's sections, each built from the data of :func:`truckride.report.contract.load_results`.

Every section whose inputs are absent says "not run".
"""
from __future__ import annotations

import json

import numpy as np
import pandas as pd

from truckride.physics.iso2631 import comfort_label
from truckride.problem.margins import BINDING_TOL, FEASIBILITY_TOL
from truckride.report.contract import (EVALUATOR_ACCURACY, OCCUPIED_LOCATIONS, binding_names,
                                       describe_constraints, design_of, locations, margins_of, trade_off)
from truckride.report.document import NOT_RUN, QUANTITY_LABELS, Figure, Section, Table, fmt, pct, sci_text
from truckride.report.figures import (fig_bands, fig_front, fig_history, fig_limits, fig_locations,
                                      fig_margins, fig_parallel)


# --------------------------------------------------------------------------- sections
def _comfort_word(a: float | None) -> str:
    return comfort_label(a) if a is not None and np.isfinite(a) and a >= 0 else "–"


def conclusion(data) -> list[str]:
    bx, base = design_of(data, "baseline")
    cx, chosen = design_of(data, "chosen")
    if not base:
        return [f"Baseline evaluation {NOT_RUN}: nothing to conclude."]
    out = []
    a0 = base.get("aw.seat")
    if chosen and a0 is not None:
        a1 = chosen.get("aw.seat")
        lcs = (data["study"].get("problem") or {}).get("load_cases") or ()
        binding = describe_constraints(binding_names(chosen), lcs) or "none"
        if abs(a1 - a0) <= 1e-9 * abs(a0):
            out.append(f"Seat a_w stays at {fmt(a0, 3)} m/s² (“{_comfort_word(a0)}”, ISO 2631-1 Annex C, "
                       f"scenario-weighted): no better feasible design was found; tightest constraint: "
                       f"{binding}.")
        else:
            verb = "falls" if a1 < a0 else "rises"
            out.append(f"Seat a_w {verb} from {fmt(a0, 3)} to {fmt(a1, 3)} m/s² ({pct(a1, a0)}), from "
                       f"“{_comfort_word(a0)}” to “{_comfort_word(a1)}” (ISO 2631-1 Annex C, "
                       f"scenario-weighted); binding constraints: {binding}.")
        if "objective" in base and "objective" in chosen and base.get("objective") != a0:
            out.append(f"Objective {fmt(base['objective'], 3)} → {fmt(chosen['objective'], 3)} m/s² "
                       f"({pct(chosen['objective'], base['objective'])}).")
        meanings = _active_meanings(data, chosen)
        if meanings:
            out.append("What limits it: " + "; ".join(meanings) + ".")
        src = data["study"].get("chosen", {}).get("source")
        if src:
            words = {"nlp": "the NLP refinement (IPOPT)", "slsqp": "SLSQP", "grid": "the grid",
                     "baseline": "the baseline", "robust": "the robust search"}
            out.append(f"The chosen design comes from {words.get(src, src)}; it is "
                       f"{'feasible' if chosen.get('feasible') else 'INFEASIBLE'}.")
    else:
        out.append(f"Baseline seat a_w {fmt(a0, 3)} m/s² (“{_comfort_word(a0)}”); no design was chosen "
                   f"(search {NOT_RUN}).")
    trade = []
    comfort_col = ((data["study"].get("stages") or {}).get("pareto") or {}).get("comfort", "aw.seat")
    comfort_name = "seat a_w" if comfort_col == "aw.seat" else "objective"
    for other, info in (data["study"].get("fronts") or {}).items():
        pos = info.get("baseline_position") or {}
        best = pos.get("best_at_equal_other") or {}
        name = QUANTITY_LABELS.get(other, (other,))[0].split(",")[0]
        front = data["fronts"].get(other)
        if front is not None and comfort_col in front and other in front \
                and not trade_off(front, comfort_col, other)[0]:
            trade.append(f"{name}: no trade-off")
        elif best and pos.get("comfort_gain_pct") is not None:
            trade.append(f"{name} {fmt(best.get(pos.get('x')), 3)} m/s² ({-pos.get('comfort_gain_pct'):+.1f} %)")
        elif pos:
            trade.append(f"{name}: no front point as good as the baseline")
    if trade:
        out.append(f"Best {comfort_name} on each Pareto front without a worse value of the other quantity "
                   "than the baseline's: " + "; ".join(trade) + ".")
    from truckride.study import acceptance, changes
    from truckride.study.verification import report_summary
    return out + changes.report_summary(data) + acceptance.report_summary(data) + report_summary(data)


def section_problem(data) -> Section:
    s = Section("Scenarios and constraints")
    prob = data["study"].get("problem") or {}
    if not prob:
        s.not_run("study configuration")
        return s
    sc = prob.get("scenarios") or []
    if sc:
        s.table(["scenario", "road", "speed (km/h)", "load case", "weight"],
                [[x.get("label", ""), x.get("road", ""), x.get("speed_kmh"), x.get("load_case", ""),
                  x.get("weight")] for x in sc],
                "Each scenario is a random road at a constant speed; the objective weights the mean "
                "squares of a_w by the scenario weights.")
    obj = prob.get("objective") or {}
    if obj:
        s.text("Objective: " + " + ".join(f"{fmt(w, 3)} × a_w({loc})" for loc, w in
                                          (obj.get("locations") or {}).items())
               + f", ISO 2631-1 weighting {obj.get('weighting', 'Wk')}, scenario-weighted RMS.")
    con = prob.get("constraints") or {}
    if con:
        rows = []
        for k, v in con.items():
            if isinstance(v, dict):
                rows += [[f"{k}.{kk}", vv] for kk, vv in v.items()]
            elif k == "linearised_limits":
                # One row per limit, its bound in words; the fitted slopes are in constraints.csv.
                rows += [[f"{k}[{i}]", f"{lim.get('name', '')} ≤ {fmt(lim.get('limit'), 4)} {lim.get('unit', '')}".strip()]
                         for i, lim in enumerate(v)] or [[k, "none"]]
            else:
                rows.append([k, v])
        s.table(["constraint setting", "value"], rows,
                "Limits in SI units (m); margins are (limit − value) / limit, ≥ 0 satisfied; dynamic "
                "quantities as static + k·σ with k = sigma_factor.", by="row")
    var = prob.get("variables") or []
    if var:
        levels, note = _grid_levels(data, [v["name"] for v in var])
        s.table(["variable", "unit", "lower", "upper", "scale", "grid levels"],
                [[v["name"], v.get("unit", ""), v["lower"], v["upper"], v.get("scale", ""), levels[v["name"]]]
                 for v in var], note)
    return s


def _grid_levels(data, names: list[str]) -> tuple[dict, str]:
    """The levels the grid stage used per variable (``[search.grid]``, as run), and a caption."""
    gs = (data["study"].get("stages") or {}).get("grid") or {}
    if gs.get("status") != "done":
        return {n: "–" for n in names}, "Grid levels: grid " + (gs.get("reason") or NOT_RUN) + "."
    varied = gs.get("variables") or names
    used = gs.get("levels")
    if not isinstance(used, dict):
        # Results written before the stage recorded its levels: count them in the table.
        g = data["grid"]
        used = {n: int(g[n].nunique()) for n in varied if g is not None and n in g}
    out = {n: (used.get(n, "–") if n in varied else "fixed") for n in names}
    return out, ("Grid levels: as the grid stage ran them ([search.grid]); “fixed”: held at the baseline "
                 "value in the grid, varied by the NLP.")


def section_designs(data) -> tuple[Section, list[Figure]]:
    s = Section("Baseline and chosen design")
    bx, base = design_of(data, "baseline")
    cx, chosen = design_of(data, "chosen")
    if not base:
        s.not_run("baseline evaluation")
        return s, []
    var = {v["name"]: v for v in (data["study"].get("problem") or {}).get("variables") or []}
    names = list(dict.fromkeys([*bx, *cx]))
    if names:
        s.table(["parameter", "unit", "bounds", "baseline", "chosen", "chosen / baseline"],
                [[n, var.get(n, {}).get("unit", ""),
                  f"{sci_text(var[n]['lower'], 2)} – {sci_text(var[n]['upper'], 2)}" if n in var else "–",
                  bx.get(n), cx.get(n) if cx else None,
                  cx[n] / bx[n] if cx and bx.get(n) else "–"] for n in names])
    if not chosen:
        s.text(f"Design search {NOT_RUN}: baseline only.")
    locs = locations(base)
    rows = []
    for loc in (x for x in locs if x in OCCUPIED_LOCATIONS):
        a0, a1 = base.get(f"aw.{loc}"), chosen.get(f"aw.{loc}") if chosen else None
        rows.append([loc, a0, _comfort_word(a0), a1, _comfort_word(a1) if a1 is not None else "–",
                     pct(a1, a0) if a1 is not None else "–"])
    if rows:
        s.table(["occupied location", "baseline a_w (m/s²)", "baseline comfort", "chosen a_w (m/s²)",
                 "chosen comfort", "change"], rows,
                "Scenario-weighted ISO 2631-1 a_w (Wk) where the driver sits; comfort reactions from "
                "Annex C.2.3 (its ranges overlap, so a value may carry two labels).")
    rows = [[loc, base.get(f"aw.{loc}"), chosen.get(f"aw.{loc}") if chosen else None,
             pct(chosen.get(f"aw.{loc}"), base.get(f"aw.{loc}")) if chosen else "–"]
            for loc in locs if loc not in OCCUPIED_LOCATIONS]
    if rows:
        s.table(["other location", "baseline a_w (m/s²)", "chosen a_w (m/s²)", "change"], rows,
                "Scenario-weighted ISO 2631-1 Wk-weighted a_w elsewhere, to compare designs by. No comfort "
                "label: engine, frames and components carry nobody, and the driver's comfort is rated at "
                "the seat surface, not at the cab floor the seat stands on.")
    sc_rows = []
    for k in base:
        if k.startswith("aw.seat@"):
            a0, a1 = base[k], chosen.get(k) if chosen else None
            sc_rows.append([k.split("@", 1)[1], a0, a1, pct(a1, a0) if a1 is not None else "–"])
    if sc_rows:
        s.table(["scenario", "baseline seat a_w (m/s²)", "chosen seat a_w (m/s²)", "change"], sc_rows)
    other = [("fifth_wheel_stroke_rms", "fifth-wheel stroke, RMS (m)"),
             ("coupling_height_change", "coupling height change between load cases (m)"),
             ("dlc_max", "dynamic load coefficient, worst tyre (–)"),
             ("aw.components", "component a_w, worst (m/s²)"), ("min_margin", "smallest margin (–)"),
             ("binding", "tightest constraint"), ("feasible", "feasible")]
    s.table(["quantity", "baseline", "chosen"],
            [[label, base.get(k), chosen.get(k) if chosen else None] for k, label in other if k in base],
            by="row")
    fig = fig_locations(base, chosen)
    s.figure(fig)
    return s, [fig] if fig else []


def section_fronts(data) -> tuple[Section, list[Figure]]:
    """One figure and table per front, with the trade-off stated in words; long because each
    front's text depends on what the figure shows (a trade-off, none, or a point left off)."""
    s = Section("Pareto fronts")
    figs: list[Figure] = []
    fronts = data["fronts"]
    stage = (data["study"].get("stages") or {}).get("pareto") or {}
    if not fronts:
        s.not_run("Pareto fronts" + (f" ({stage['reason']})" if stage.get("reason") else ""))
        return s, figs
    _, base = design_of(data, "baseline")
    _, chosen = design_of(data, "chosen")
    comfort = stage.get("comfort", "aw.seat")
    info = data["study"].get("fronts") or {}
    s.text(f"Each front is {'seat comfort' if comfort == 'aw.seat' else 'the objective'} against one other "
           "quantity, both minimised: the feasible grid "
           "designs no other grid design beats in both, and the NLP's epsilon-constraint points "
           "(best comfort with the other quantity bounded, all constraints kept).")
    order = [f for f in stage.get("fronts") or [] if f in fronts] + [f for f in fronts if f not in
                                                                      (stage.get("fronts") or [])]
    for other in order:
        front = fronts[other]
        if comfort not in front or other not in front:
            s.text(f"Front {other}: columns missing, skipped.")
            continue
        name = QUANTITY_LABELS.get(other, (other,))[0]
        s.blocks.append(("h3", f"{'Seat comfort' if comfort == 'aw.seat' else 'Objective'} against {name}"))
        knee_pt = (info.get(other) or {}).get("knee")
        unit = QUANTITY_LABELS.get(other, ("", ""))[1]
        header = ["point", f"bound ({unit})", f"{comfort} (m/s²)", f"{other} ({unit})", "min margin",
                  "tightest constraint"]

        def rows(df):
            return [[_point_kind(r), r.get("bound"), r[comfort], r[other], _margin_text(r.get("min_margin")),
                     r.get("binding", "–")] for _, r in df.sort_values(other).iterrows()]

        on = front[front["on_front"].astype(bool)] if "on_front" in front else front
        resolved, sc, so = trade_off(front, comfort, other)
        if not resolved:
            s.text(_no_trade_off_text(on, comfort, other, unit, sc, so))
            s.details(f"The {len(on)} non-dominated points of {len(front)} candidates",
                      [Table(header, rows(on))])
            continue
        fig = fig_front(other, comfort, front, data["grid"], base, chosen, knee_pt)
        s.figure(fig)
        figs.append(fig)
        s.table(header, rows(on), f"The {len(on)} non-dominated points of {len(front)} candidates, by {other}.")
        if "on_front" in front and "bound" in front:
            missed = front[(front["source"] != "grid") & front["bound"].notna() & ~front["on_front"].astype(bool)]
            if len(missed):
                s.text(f"{len(missed)} ε-constraint point(s) are dominated by another point: local optima "
                       "the solver did not leave from its starts; they are left off the front.")
        if len(on) < len(front):
            s.details(f"All {len(front)} candidates (grid front and NLP points)", [Table(header, rows(front))])
        pos = (info.get(other) or {}).get("baseline_position")
        if pos:
            best = pos.get("best_at_equal_other") or {}
            text = ("The baseline is " + (f"dominated by {pos.get('n_dominating')} front point(s)"
                                          if pos.get("dominated") else "not dominated by the front") + ". ")
            if best:
                text += (f"At no more {other} than the baseline's, the best {comfort} on the front is "
                         f"{fmt(best.get(comfort), 4)} m/s² ({fmt(-pos.get('comfort_gain_pct', float('nan')), 3)} %). ")
            if knee_pt:
                text += (f"Knee (largest bulge of the front between its ends, both axes scaled): {comfort} = "
                         f"{fmt(knee_pt.get(comfort), 4)} m/s² at {other} = {fmt(knee_pt.get(other), 4)} {unit}.")
            s.text(text)
    return s, figs


def _no_trade_off_text(on: pd.DataFrame, comfort: str, other: str, unit: str, sc: float, so: float) -> str:
    acc_c, acc_o = EVALUATOR_ACCURACY.get(comfort, 1e-3), EVALUATOR_ACCURACY.get(other, 1e-3)
    unit = "" if unit in ("", "–") else f" {unit}"
    span = (f"{other} spans {fmt(on[other].min(), 4)}–{fmt(on[other].max(), 4)}{unit} "
            f"({100 * so:.2g} %) and {comfort} {fmt(on[comfort].min(), 4)}–{fmt(on[comfort].max(), 4)} m/s² "
            f"({100 * sc:.2g} %) over the {len(on)} non-dominated point(s)")
    why = (f"the study's variables do not change {other} by more than the evaluator resolves "
           f"({100 * acc_o:g} %)" if so <= acc_o else
           f"{comfort} changes by less than the evaluator resolves ({100 * acc_c:g} %)")
    return f"No trade-off: {span}; {why}, so no front is drawn."


def _point_kind(row) -> str:
    """What a front point is, in words."""
    if row.get("source") == "grid":
        return "grid"
    method = row.get("method")
    if method == "optimum":
        return "comfort optimum (IPOPT)"
    if isinstance(method, str) and method.startswith("least "):
        return f"least {method[len('least '):]} (SLSQP)"
    solver = {"nlp": "IPOPT", "slsqp": "SLSQP"}.get(method, str(method))
    return f"ε-constraint ({solver})"


def _margin_text(m) -> str:
    """A relative margin in one fixed format (four decimals, so a column of them lines up)."""
    if m is None or not np.isfinite(m):
        return "–"
    return "0 (at its limit)" if abs(m) <= BINDING_TOL else f"{m:.4f}"


def section_parallel(data) -> tuple[Section, list[Figure]]:
    s = Section("Designs on the fronts")
    prob = data["study"].get("problem") or {}
    stage = (data["study"].get("stages") or {}).get("pareto") or {}
    fig = None
    comfort = stage.get("comfort", "aw.seat")
    fronts = {k: f for k, f in data["fronts"].items()
              if comfort in f and k in f and trade_off(f, comfort, k)[0]}
    if fronts and prob.get("variables"):
        fig = fig_parallel(fronts, prob["variables"], design_of(data, "baseline")[0],
                            design_of(data, "chosen")[0], comfort)
    if fig is None and data["fronts"] and not fronts:
        s.text("No front trades comfort against another quantity (see above): no front designs to compare.")
        return s, []
    if fig is None:
        s.not_run("parallel coordinates of the front designs")
        return s, []
    s.figure(fig)
    return s, [fig]


def section_bands(data) -> tuple[Section, list[Figure]]:
    s = Section("Third-octave band RMS, before and after")
    if data["bands"] is None:
        s.not_run("band RMS")
        return s, []
    fig = fig_bands(data["bands"], "seat")
    if fig is None:
        s.not_run("seat band RMS")
        return s, []
    s.figure(fig)
    b = data["bands"]
    w = b[(b["location"] == "seat") & (b["weighting"] == "Wk")]
    if len(w):
        tot = w.groupby(["scenario", "design"])["rms"].apply(lambda r: float(np.sqrt((r ** 2).sum())))
        rows = [[sc, tot.get((sc, "baseline")), tot.get((sc, "chosen"))] for sc in dict.fromkeys(w["scenario"])]
        s.table(["scenario", "baseline Σ band a_w (m/s²)", "chosen Σ band a_w (m/s²)"], rows,
                "Band method a_w = sqrt(Σ (W_i a_i)²), W_i at the band centre; it differs slightly "
                "from the a_w above, which weights the PSD with |W(f)|² inside each band.")
    return s, [fig]


def section_margins(data) -> tuple[Section, list[Figure]]:
    s = Section("Constraint margins")
    _, base = design_of(data, "baseline")
    _, chosen = design_of(data, "chosen")
    if not margins_of(base) and not margins_of(chosen):
        s.not_run("constraint evaluation")
        return s, []
    fig = fig_margins(base, chosen)
    s.figure(fig)
    mb, mc = margins_of(base), margins_of(chosen)
    # Ties in the order the figure gives them (dict order): a set's order of strings changes
    # from one process to the next with Python's hash seed.
    names = sorted(dict.fromkeys([*mc, *mb]), key=lambda n: min(mc.get(n, np.inf), mb.get(n, np.inf)))
    s.details(f"All {len(names)} margins", [Table(["constraint", "baseline margin", "chosen margin"],
                                                  [[n, mb.get(n), mc.get(n)] for n in names])])
    return s, [fig] if fig else []


def section_modes(data) -> Section:
    s = Section("Modes, before and after")
    m = data["modes"]
    if m is None:
        s.not_run("modal analysis")
        return s
    for lc in dict.fromkeys(m["load_case"]) if "load_case" in m else [None]:
        mm = m[m["load_case"] == lc] if lc is not None else m
        b = mm[mm["design"] == "baseline"].set_index("mode")
        c = mm[mm["design"] == "chosen"].set_index("mode")
        rows = []
        for mode in b.index.union(c.index):
            row = [int(mode)]
            for d in (b, c):
                if mode in d.index:
                    r = d.loc[mode]
                    # One format for both designs' columns, so they compare digit by digit.
                    row += [f"{r['frequency_hz']:.2f}", f"{r['damping_ratio']:.3f}", r["dominant_dof"]]
                else:
                    row += ["–", "–", "–"]
            rows.append(row)
        s.table(["mode", "baseline f (Hz)", "ζ", "dominant DOF", "chosen f (Hz)", "ζ", "dominant DOF"], rows,
                f"Load case {lc}: undamped natural frequency, damping ratio and the DOF with the largest "
                "share of the mode's kinetic energy, sorted by frequency.")
    return s


def section_search(data) -> tuple[Section, list[Figure]]:
    s = Section("Search")
    figs = []
    stages = data["study"].get("stages") or {}
    g = data["grid"]
    gs = stages.get("grid") or {}
    if g is None:
        s.not_run("grid" + (f" ({gs['reason']})" if gs.get("reason") else ""))
    else:
        feas = g["feasible"].astype(bool) if "feasible" in g else pd.Series(True, index=g.index)
        comfort = "aw.seat" if "aw.seat" in g else "objective"
        best = g[feas].nsmallest(1, "objective") if "objective" in g and feas.any() else g.iloc[:0]
        text = (f"Grid ({gs.get('method', 'full')}): {len(g)} designs, {int(feas.sum())} feasible "
                f"({fmt(100 * feas.mean(), 3)} %)")
        if gs.get("wall_time_s") is not None:
            text += f", {fmt(gs['wall_time_s'], 3)} s"
        if len(best):
            text += f"; best feasible objective {fmt(best['objective'].iloc[0], 4)} m/s²"
            if comfort != "objective":
                text += f" (seat a_w {fmt(best[comfort].iloc[0], 4)} m/s²)"
        s.text(text + ".")
        if "binding" in g:
            counts = g.loc[~feas, "binding"].value_counts().head(6)
            if len(counts):
                s.table(["violated constraint (worst)", "infeasible grid designs"],
                        [[k, int(v)] for k, v in counts.items()])
    ns = stages.get("nlp") or {}
    res = data["nlp_result"]
    if res is None and data["nlp_history"] is None:
        s.not_run("NLP refinement" + (f" ({ns['reason']})" if ns.get("reason") else ""))
    else:
        res = res or {}
        if res.get("message") or ns.get("message"):
            s.text(f"NLP (IPOPT): {res.get('message') or ns.get('message')}")
        keys = [("status", "status of the best start"), ("objective", "objective (m/s²)"),
                ("iterations", "iterations of the best start"), ("wall_time_s", "wall time (s)")]
        rows = [[label, res.get(k, ns.get(k))] for k, label in keys if k in res or k in ns]
        hist = data["nlp_history"]
        if hist is not None:
            rows.insert(1, ["starts (converged, feasible)", f"{len(hist)} ("
                            f"{int(hist['converged'].sum()) if 'converged' in hist else '–'}, "
                            f"{int(hist['feasible'].sum()) if 'feasible' in hist else '–'})"])
        if rows:
            s.table(["NLP", "value"], rows, by="row")
        if hist is not None and "feasible" in hist and hist["feasible"].any():
            ends = hist.loc[hist["feasible"].astype(bool), "objective"]
            spread = (ends.max() - ends.min()) / ends.min()
            s.text(f"The {len(ends)} feasible end points lie within {fmt(100 * spread, 2)} % of each other"
                   + (": the starts agree on one optimum." if spread < 1e-3 else
                      ": the problem has several local optima; the best is kept."))
        if hist is not None:
            fig = fig_history(hist)
            s.figure(fig)
            figs += [fig] if fig else []
    return s, figs


def section_provenance(data) -> Section:
    s = Section("Provenance")
    p = data["provenance"]
    if p is None:
        s.not_run("provenance record")
        return s
    git = p.get("git") or {}
    stages = (data["study"].get("stages") or {})
    rows = [["created (UTC)", p.get("created_utc")], ["command", " ".join(map(str, p.get("command") or []))],
            ["python", p.get("python")], ["platform", p.get("platform")],
            ["git revision", f"{git.get('commit')}{' (dirty)' if git.get('dirty') else ''}"]]
    s.table(["item", "value"], rows)
    times = [[k, v.get("wall_time_s")] for k, v in stages.items()
             if isinstance(v, dict) and v.get("wall_time_s") is not None]
    total = p.get("wall_time_s", data["study"].get("wall_time_s"))
    if total is not None:
        times.append(["whole study", total])
    if times:
        s.table(["stage", "wall time (s)"], [[k, f"{float(t):.2f}"] for k, t in times])
    pk = p.get("packages") or {}
    if pk:
        s.table(["package", "version"], [[k, v or "not installed"] for k, v in pk.items()])
    cfg = p.get("config")
    if cfg is not None:
        text = json.dumps(cfg, indent=1, default=str)
        if len(text) > 20000:
            text = text[:20000] + "\n... (truncated; see provenance.json)"
        s.details("Configuration", [("pre", text)])
    return s


# --------------------------------------------------------------------------- entry point
def _meaning_of(data) -> dict[str, str]:
    """Margin name -> what its limit stands for, from ``constraints.csv``."""
    cat = data.get("constraints")
    if cat is None:
        return {}
    return dict(zip(cat["name"].astype(str), cat["meaning"].astype(str)))


def _active_meanings(data, metrics: dict) -> list[str]:
    """The active constraints of a design, each in words."""
    meaning = _meaning_of(data)
    out = []
    for name, m in sorted(margins_of(metrics).items(), key=lambda kv: kv[1]):
        if m <= BINDING_TOL and name in meaning:
            text = meaning[name]
            if text not in out:
                out.append(text)
    return out


def _violations(data, metrics: dict) -> list[str]:
    meaning = _meaning_of(data)
    return [f"{meaning.get(n, n)} (margin {fmt(m, 3)}, {fmt(-100 * m, 3)} % of the limit over)"
            for n, m in sorted(margins_of(metrics).items(), key=lambda kv: kv[1]) if m < -FEASIBILITY_TOL]


def infeasible_warning(data) -> str:
    """The plain statement at the top of a report whose study found no feasible design, or ""."""
    study = data["study"]
    if study.get("feasible", True) or not study.get("chosen"):
        return ""
    _, base = design_of(data, "baseline")
    cx, chosen = design_of(data, "chosen")
    src = (study.get("chosen") or {}).get("source", "the search")
    text = (f"Every search ran and none found a design that meets all the limits. Shown as 'chosen' is the "
            f"least-infeasible design (smallest worst relative violation), from {src}. It breaks: "
            + "; ".join(_violations(data, chosen) or ["–"]) + ".")
    bv = _violations(data, base)
    text += (" The baseline breaks: " + "; ".join(bv) + ".") if bv else " The baseline meets every limit."
    return text + " Relax the limits named here, widen the design space, or choose milder scenarios."


def section_limits(data) -> tuple[Section, list[Figure]]:
    s = Section("What limits the design")
    cat = data.get("constraints")
    _, chosen = design_of(data, "chosen")
    if cat is None:
        s.not_run("constraint catalogue")
        return s, []
    mc = margins_of(chosen)
    # One row per setting: every limit the study applies, how many margins evaluate it, and the
    # tightest of them at the chosen design.
    rows = []
    for setting, grp in cat.groupby("setting", sort=False):
        names = list(dict.fromkeys(grp["name"].astype(str)))
        tight = min((mc[n] for n in names if n in mc), default=None)
        rows.append([setting, fmt(float(grp["limit"].iloc[0]), 4), grp["unit"].iloc[0], len(grp),
                     "–" if tight is None else _margin_text(tight), grp["meaning"].iloc[0]])
    s.details(f"All {len(rows)} limits and the {len(cat)} margins that evaluate them",
              [Table(["limit (setting)", "value", "unit", "margins", "tightest at chosen", "stands for"], rows)])
    sens = data.get("sensitivity")
    fig = None
    if sens is not None and len(sens):
        s.text("Shadow prices from IPOPT's multipliers at the chosen design: how much the objective would "
               "change if each active limit or design bound moved by one step, in engineering units. "
               "The largest bars name the limits most worth revisiting.")
        s.table(["limit or bound", "value", "unit", "step", "objective change if relaxed by a step (m/s²)",
                 "stands for"],
                [[r.setting, fmt(r.value, 4), r.unit, r.step_label, fmt(r.relaxed, 3), r.meaning]
                 for r in sens.itertuples()])
        fig = fig_limits(sens)
        s.figure(fig)
    elif chosen:
        s.text("No shadow prices: the NLP did not run or no limit is active at the chosen design.")
    return s, [fig] if fig else []
