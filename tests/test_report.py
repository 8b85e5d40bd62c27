"""The HTML/Markdown report of a results folder (truckride.report).

The results folders here are synthetic: hand-made numbers in the layout of the results-folder
contract (truckride.report module docstring), not outputs of the model, so the report is
tested apart from the search.
"""
import json
import os
import re
import shutil
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from truckride.errors import ParameterError
from truckride.physics.iso2631 import COMFORT_RANGES
from truckride.report import fmt, write_report
from truckride.report.contract import EVALUATOR_ACCURACY, OCCUPIED_LOCATIONS, describe_constraints, trade_off
from truckride.report.document import NOT_RUN, column_format

SECTIONS = ("Scenarios and constraints", "Baseline and chosen design", "What limits the design", "Pareto fronts",
            "Designs on the fronts", "Third-octave band RMS, before and after",
            "Verification in the time domain (nonlinear elements)", "Constraint margins",
            "Modes, before and after", "Search", "Provenance")
#: Figures of a complete folder: a_w by location, shadow prices, one front, parallel
#: coordinates, bands, worst verification event, margins, NLP starts.
N_FIGURES = 8
IMG = '<img src="data:image/png;base64,'

VARS = [{"name": "seat.stiffness", "lower": 2000.0, "upper": 32000.0, "scale": "log", "levels": 3, "unit": "N/m"},
        {"name": "seat.damping", "lower": 137.5, "upper": 2200.0, "scale": "log", "levels": 3, "unit": "N s/m"}]
SCEN = "laden:smooth-highway@60"


def _metrics(ks, cs, aw_seat, stroke, margin_stroke, feasible=True):
    return {"seat.stiffness": ks, "seat.damping": cs, "objective": aw_seat, "aw.seat": aw_seat,
            f"aw.seat@{SCEN}": aw_seat, "aw.cab": 0.6, "aw.component-1": 0.8, "aw.components": 0.8,
            "fifth_wheel_stroke_rms": stroke, "dlc_max": 0.2, "margin.travel.fifth_wheel.bump": margin_stroke,
            "margin.travel.seat.bump": 0.3, "margin.ride_height.coupling_change.rise.unladen":
                -0.2 if not feasible else 0.0,
            "min_margin": min(margin_stroke, 0.0 if feasible else -0.2), "binding": "travel.fifth_wheel.bump",
            "feasible": feasible}


def make_verification(d, chosen_hits: bool):
    """The ``verification/`` files (truckride.study.verification) with hand-made numbers."""
    v = d / "verification"
    v.mkdir(exist_ok=True)
    common = {"scenario": SCEN, "load_case": "laden", "road": "smooth-highway", "speed_kmh": 60.0, "vdv": 1.2,
              "mtvv": 0.8, "crest_factor": 3.5, "mtvv_ratio": 1.7, "vdv_ratio": 1.2, "basic_method_sufficient": False,
              "peak_acc": 3.0, "max_jerk": 120.0, "impacts": 0, "impacts_per_km": 0.0, "peak_stop_force_N": 0.0,
              "loss_of_contact_max": 0.0, "duration_s": 60.0, "length_m": 1000.0,
              "basic_method_not_enough_at": "seat cab"}
    pd.DataFrame([{"design": "baseline", "aw_linear": 0.46, "aw_nonlinear": 0.45, "aw_change": -0.02, **common},
                  {"design": "chosen", "aw_linear": 0.29, "aw_nonlinear": 0.35, "aw_change": 0.2, **common}]
                 ).to_csv(v / "roads.csv", index=False)
    ev = {"event": "speed hump", "load_case": "laden", "case": "laden:speed hump@30", "speed_kmh": 30.0,
          "peak_aw": 7.0, "vdv": 3.6, "mtvv": 2.9, "crest_factor": 8.0, "max_jerk": 400.0,
          "loss_of_contact_max": 0.0, "duration_s": 6.0}
    pd.DataFrame([{"design": "baseline", "peak_acc": 50.0, "impacts": 2, "peak_stop_force_N": 4400.0, **ev},
                  {"design": "chosen", "peak_acc": 14.0, "impacts": 2, "peak_stop_force_N": 900.0, **ev}]
                 ).to_csv(v / "events.csv", index=False)
    imp = [{"design": "baseline", "case": "laden:speed hump@30", "element": "seat", "impacts": 2, "bump": 1,
            "rebound": 1, "impacts_per_km": 40.0, "peak_stop_force_N": 4400.0},
           {"design": "chosen", "case": "laden:speed hump@30", "element": "seat", "impacts": 2, "bump": 1,
            "rebound": 1, "impacts_per_km": 40.0, "peak_stop_force_N": 900.0},
           {"design": "baseline", "case": "laden:pothole@60", "element": "steer.suspension", "impacts": 0,
            "bump": 0, "rebound": 0, "impacts_per_km": 0.0, "peak_stop_force_N": 0.0},
           {"design": "chosen", "case": "laden:pothole@60", "element": "steer.suspension",
            "impacts": 1 if chosen_hits else 0, "bump": 0, "rebound": 0, "impacts_per_km": 0.0,
            "peak_stop_force_N": 0.0}]
    pd.DataFrame(imp).to_csv(v / "impacts.csv", index=False)
    t = np.linspace(0, 3, 301)
    hist = pd.concat([pd.DataFrame({"t": t, "acceleration": a * np.sin(5 * t), "a_w": a * np.sin(5 * t),
                                    "deflection": 0.06 * np.sin(5 * t), "bump_clearance": 0.05,
                                    "rebound_clearance": 0.05, "design": n, "case": "laden:speed hump@30",
                                    "location": "seat"}) for n, a in (("baseline", 50.0), ("chosen", 14.0))])
    hist.to_csv(v / "worst_event.csv", index=False)
    from truckride.study.verification import flags
    (v / "verification.json").write_text(json.dumps({"status": "done", "flags": flags(pd.DataFrame(imp))}))


def make_results(d):
    """A complete synthetic results folder in ``d``."""
    base = _metrics(8000.0, 550.0, 0.46, 0.033, 0.45)
    chosen = _metrics(4000.0, 1100.0, 0.29, 0.055, 0.0005)
    study = {"name": "synthetic", "description": "Hand-made results for the report tests.",
             "problem": {"variables": VARS,
                         "scenarios": [{"label": SCEN, "road": "smooth-highway", "speed_kmh": 60.0,
                                        "load_case": "laden", "weight": 1.0}],
                         "objective": {"locations": {"seat": 1.0}, "weighting": "Wk"},
                         "constraints": {"coupling_height_change_m": 0.05, "sigma_factor": 3.0},
                         "load_cases": ["laden"]},
             "baseline": {"x": {"seat.stiffness": 8000.0, "seat.damping": 550.0}, "metrics": base},
             "chosen": {"x": {"seat.stiffness": 4000.0, "seat.damping": 1100.0}, "metrics": chosen,
                        "source": "nlp"},
             "stages": {"grid": {"status": "done", "method": "full", "wall_time_s": 0.5,
                                 "variables": ["seat.stiffness", "seat.damping"],
                                 "levels": {"seat.stiffness": 5, "seat.damping": 5}},
                        "nlp": {"status": "done", "wall_time_s": 3.0},
                        "pareto": {"status": "done", "comfort": "aw.seat", "wall_time_s": 2.0}},
             "fronts": {"fifth_wheel_stroke_rms": {
                 "knee": {"aw.seat": 0.30, "fifth_wheel_stroke_rms": 0.04},
                 "baseline_position": {"x": "aw.seat", "y": "fifth_wheel_stroke_rms", "dominated": True,
                                       "n_dominating": 2, "best_at_equal_other": {"aw.seat": 0.31,
                                                                                  "fifth_wheel_stroke_rms": 0.033},
                                       "comfort_gain": 0.15, "comfort_gain_pct": 32.6}}},
             "wall_time_s": 6.0}
    (d / "study.json").write_text(json.dumps(study))
    rng = np.random.default_rng(0)
    ks = np.geomspace(2000, 32000, 5).repeat(5)
    cs = np.tile(np.geomspace(137.5, 2200, 5), 5)
    grid = pd.DataFrame({"design": range(25), "seat.stiffness": ks, "seat.damping": cs,
                         "objective": 0.3 + 0.3 * rng.random(25), "fifth_wheel_stroke_rms": 0.02 + 0.04 * rng.random(25),
                         "aw.components": 0.8, "dlc_max": 0.2, "min_margin": rng.normal(0.05, 0.1, 25),
                         "binding": "travel.seat.bump"})
    grid["aw.seat"] = grid["objective"]
    grid["feasible"] = grid["min_margin"] >= 0
    (d / "grid").mkdir()
    grid.to_csv(d / "grid" / "table.csv", index=False)
    front = pd.DataFrame({"seat.stiffness": [4000.0, 5000.0, 6000.0], "seat.damping": [1100.0, 900.0, 700.0],
                          "aw.seat": [0.29, 0.30, 0.34], "objective": [0.29, 0.30, 0.34],
                          "fifth_wheel_stroke_rms": [0.055, 0.04, 0.03], "min_margin": [0.0, 0.0, 0.1],
                          "binding": ["a", "b", "c"], "source": ["nlp", "nlp", "grid"],
                          "bound": [np.nan, 0.04, np.nan], "on_front": [True, True, True]})
    (d / "pareto").mkdir()
    front.to_csv(d / "pareto" / "fifth_wheel_stroke_rms.csv", index=False)
    pd.DataFrame([
        {"name": "travel.fifth_wheel.bump", "label": f"travel.fifth_wheel.bump@{SCEN}", "kind": "dynamic",
         "load_case": "laden", "scenario": SCEN, "limit": 0.03, "unit": "m", "sense": "upper",
         "setting": "fifth_wheel.bump_travel", "meaning": "fifth-wheel suspension within its 30 mm bump travel"},
        {"name": "travel.seat.bump", "label": f"travel.seat.bump@{SCEN}", "kind": "dynamic", "load_case": "laden",
         "scenario": SCEN, "limit": 0.05, "unit": "m", "sense": "upper", "setting": "seat.bump_travel",
         "meaning": "seat suspension within its 50 mm bump travel"},
        {"name": "ride_height.coupling_change.rise.unladen", "label": "ride_height.coupling_change.rise.unladen",
         "kind": "static", "load_case": "unladen", "scenario": "", "limit": 0.05, "unit": "m", "sense": "upper",
         "setting": "constraints.coupling_height_change_m", "meaning": "coupling height rise within 50 mm"},
    ]).to_csv(d / "constraints.csv", index=False)
    pd.DataFrame([{"setting": "fifth_wheel.bump_travel", "kind": "limit", "value": 0.03, "unit": "m",
                   "step": 1e-3, "step_label": "mm", "d_objective": -0.004, "relaxed": -0.004, "entries": 1,
                   "min_margin": 0.0005, "meaning": "fifth-wheel suspension within its 30 mm bump travel"}]
                 ).to_csv(d / "limit_sensitivity.csv", index=False)
    centres = 10 ** (np.arange(-10, 18) / 10)
    rows = []
    for design, scale in (("baseline", 1.0), ("chosen", 0.6)):
        for wt in ("none", "Wk"):
            for loc in ("seat", "cab"):
                for fc in centres:
                    rows.append({"design": design, "scenario": SCEN, "weighting": wt, "centre_hz": fc,
                                 "location": loc, "rms": scale * fc / (1 + fc**3)})
    pd.DataFrame(rows).to_csv(d / "bands.csv", index=False)
    modes = [{"design": dsg, "load_case": "laden", "mode": i + 1, "frequency_hz": f * fac,
              "damping_ratio": 0.1, "dominant_dof": dof, "energy_share": 0.9}
             for dsg, fac in (("baseline", 1.0), ("chosen", 0.8))
             for i, (f, dof) in enumerate([(1.17, "z_c"), (1.51, "z_s"), (9.1, "z_1")])]
    pd.DataFrame(modes).to_csv(d / "modes.csv", index=False)
    (d / "nlp").mkdir()
    pd.DataFrame({"start": [0, 1], "origin": ["baseline", "given-0"], "start_objective": [0.46, 0.40],
                  "objective": [0.29, 0.31], "feasible": [True, True], "converged": [True, False],
                  "status": ["Solve_Succeeded", "Maximum_Iterations_Exceeded"],
                  "iterations": [50, 200]}).to_csv(d / "nlp" / "history.csv", index=False)
    (d / "nlp" / "best.json").write_text(json.dumps({"status": "Solve_Succeeded", "objective": 0.29,
                                                     "iterations": 50, "wall_time_s": 3.0,
                                                     "message": "IPOPT converged from 1 of 2 starts."}))
    make_verification(d, chosen_hits=False)
    (d / "provenance.json").write_text(json.dumps({"created_utc": "2000-01-01T00:00:00+00:00",
                                                   "command": ["test"], "python": "3", "platform": "x",
                                                   "packages": {"numpy": "1"}, "git": {"commit": "abc"},
                                                   "wall_time_s": 6.0, "config": {"study": {"name": "x"}}}))
    return d


@pytest.fixture(scope="module")
def complete(tmp_path_factory):
    d = make_results(tmp_path_factory.mktemp("complete"))
    html, md = write_report(d)
    return d, html.read_text(), md.read_text()


def test_complete_report_has_every_section_figure_and_table(complete):
    d, html, md = complete
    for title in SECTIONS:
        assert f"<h2>{title}</h2>" in html
        assert f"## {title}" in md
    assert html.count(IMG) == N_FIGURES
    assert NOT_RUN not in html and NOT_RUN not in md
    # Tables: scenarios, constraints, variables, parameters, a_w, per scenario, other quantities,
    # front points, band sums, all margins, modes, NLP, provenance, packages.
    assert html.count("<table>") >= 14
    # Self-contained: no link to an outside file.
    assert not re.search(r'<img src="(?!data:)', html) and "<link" not in html


def test_markdown_links_saved_figures(complete):
    d, _, md = complete
    links = re.findall(r"!\[[^\]]*\]\((figures/[^)]+\.png)\)", md)
    assert len(links) == N_FIGURES
    for link in links:
        assert (d / link).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_conclusion_states_the_change(complete):
    _, html, md = complete
    head = md.split("## ")[0]
    assert "Seat a_w falls from 0.46 to 0.29 m/s² (-37.0 %)" in head
    assert "“a little uncomfortable” to “not uncomfortable”" in head
    # Active margins (within BINDING_TOL of zero), tightest first, each also said in words.
    assert "binding constraints: ride height (coupling_change.rise.unladen)." in head
    assert "What limits it: coupling height rise within 50 mm." in head
    assert "class='conclusion'" in html


def test_missing_parts_say_not_run(tmp_path):
    d = make_results(tmp_path)
    for part in ("grid", "pareto", "nlp", "verification"):
        shutil.rmtree(d / part)
    for f in ("bands.csv", "modes.csv", "provenance.json", "limit_sensitivity.csv"):
        (d / f).unlink()
    html, md = (p.read_text() for p in write_report(d))
    for title in SECTIONS:
        assert f"## {title}" in md
    for what in ("grid", "NLP refinement", "Pareto fronts", "band RMS", "modal analysis", "provenance record",
                 "parallel coordinates of the front designs", "time-domain verification"):
        assert f"{what}: {NOT_RUN}" in md, what
    assert html.count(IMG) == 2                      # a_w by location and margins remain


def test_empty_folder_still_reports(tmp_path):
    html, md = (p.read_text() for p in write_report(tmp_path))
    assert html.count(IMG) == 0
    assert f"Baseline evaluation {NOT_RUN}" in md
    with pytest.raises(ParameterError, match="results_dir"):
        write_report(tmp_path / "absent")


def test_number_formatting():
    assert fmt(0.461512) == "0.4615"
    assert fmt(120000.0) == "1.2e5"
    assert fmt(4.0e6) == "4e6"
    assert fmt(1.0e-8) == "1e-8"
    assert fmt(float("nan")) == "–"
    assert fmt(True) == "yes"


def test_constraint_names_grouped_in_words():
    names = ["axle_load.steer.laden", "axle_load.steer.unladen", "tyre_contact.trailer-2",
             "axle_load.gross.laden", "travel"]
    assert describe_constraints(names, ("laden", "unladen")) == \
        "axle load (steer, gross); tyre contact (trailer-2); travel"


def test_end_stop_warning_at_the_top(tmp_path):
    d = make_results(tmp_path)
    html, md = write_report(d)
    assert "Warning" not in md.read_text().split("## ")[0]
    make_verification(d, chosen_hits=True)
    html, md = write_report(d)
    head = md.read_text().split("**Conclusion.**")[0]
    assert "hits an end stop where the baseline does not" in head and "steer.suspension on laden:pothole@60" in head
    assert "class='warning'" in html.read_text()


def _tables(html: str) -> list[tuple[list[str], list[list[str]]]]:
    """(header, rows) of every HTML table, cell text without tags."""
    out = []
    for t in re.findall(r"<table>(.*?)</table>", html, re.S):
        header = [re.sub(r"<[^>]+>", "", h) for h in re.findall(r"<th>(.*?)</th>", t, re.S)]
        rows = [[re.sub(r"<[^>]+>", "", c) for c in re.findall(r"<td[^>]*>(.*?)</td>", r, re.S)]
                for r in re.findall(r"<tr>(.*?)</tr>", t.split("<tbody>")[1], re.S)]
        out.append((header, rows))
    return out


def test_variable_table_shows_the_levels_the_grid_ran(complete):
    # The variables carry levels = 3 ([design]); the grid stage ran 5 ([search.grid]).
    _, html, _ = complete
    header, rows = next(t for t in _tables(html) if t[0][0] == "variable")
    col = header.index("grid levels")
    assert {r[0]: r[col] for r in rows} == {"seat.stiffness": "5", "seat.damping": "5"}


def test_comfort_labels_only_where_a_person_sits(complete):
    _, html, md = complete
    labels = [label for label, _, _ in COMFORT_RANGES]
    tables = _tables(html)
    occupied = next(t for t in tables if t[0][0] == "occupied location")
    assert [r[0] for r in occupied[1]] == list(OCCUPIED_LOCATIONS)
    other = next(t for t in tables if t[0][0] == "other location")
    # The synthetic folder has a cab and a component: a_w and change only, no comfort words.
    assert [r[0] for r in other[1]] == ["cab", "component-1"]
    assert other[0] == ["other location", "baseline a_w (m/s²)", "chosen a_w (m/s²)", "change"]
    assert not any(label in cell for r in other[1] for cell in r for label in labels)


def test_numbers_share_one_format_per_column(complete):
    # Every numeric column of every table: the same number of decimals and the same notation.
    _, html, _ = complete
    checked = 0
    for header, rows in _tables(html):
        if header[:2] in (["quantity", "baseline"], ["NLP", "value"], ["constraint setting", "value"],
                          ["item", "value"]):
            continue                       # rows are different quantities: one format per row
        for j in range(len(header)):
            cells = [r[j] for r in rows if j < len(r) and re.fullmatch(r"[+\-−]?\d+(\.\d+)?(e-?\d+)?( %)?", r[j])]
            if len(cells) < 2:
                continue
            shapes = {(len(c.split("e")[0].split(".")[1]) if "." in c.split("e")[0] else 0, "e" in c) for c in cells}
            assert len(shapes) == 1, (header[j], cells)
            checked += 1
    assert checked >= 10


def test_column_format_rules():
    f = column_format([0.2906, 0.4615, 2.401])
    assert [f(v) for v in (0.2906, 2.401)] == ["0.291", "2.401"]       # 4 figures of the largest
    f = column_format([1.0, 1.0, 0.5])
    assert f(1.0) == "1.0" and f(0.5) == "0.5"                         # no padding zeros
    f = column_format([2000.0, 137.5, 1.0e6])                          # > 2 decades: scientific
    assert [f(v) for v in (2000.0, 137.5, 1.0e6)] == ["2.000e3", "1.375e2", "1.000e6"]
    assert column_format([1, 2, 30])(30) == "30"
    assert column_format([0.1, float("nan")])(float("nan")) == "–"


def _flat_front(d, spread):
    """Replace the synthetic front by one whose fifth-wheel stroke varies by ``spread`` (relative)."""
    front = pd.read_csv(d / "pareto" / "fifth_wheel_stroke_rms.csv")
    front["fifth_wheel_stroke_rms"] = 0.0332 * (1 + spread * np.linspace(1, 0, len(front)))
    front.to_csv(d / "pareto" / "fifth_wheel_stroke_rms.csv", index=False)
    return front


def test_front_within_evaluator_accuracy_is_no_trade_off(tmp_path):
    # As in a seat-only study, where the seat barely moves the fifth-wheel stroke (a front tens of
    # micrometres wide): a spread below EVALUATOR_ACCURACY is reported in words, not drawn.
    d = make_results(tmp_path)
    front = _flat_front(d, 0.5 * EVALUATOR_ACCURACY["fifth_wheel_stroke_rms"])
    assert not trade_off(front, "aw.seat", "fifth_wheel_stroke_rms")[0]
    html, md = (p.read_text() for p in write_report(d))
    assert "No trade-off: fifth_wheel_stroke_rms spans" in md
    assert "front_fifth_wheel_stroke_rms" not in html and not (d / "figures" / "front_fifth_wheel_stroke_rms.png").exists()
    assert "fifth-wheel stroke: no trade-off" in md.split("## ")[0]
    assert html.count(IMG) == N_FIGURES - 2          # neither the front nor its parallel coordinates
    # Four times the accuracy is a trade-off: the same folder draws it.
    _flat_front(d, 4 * EVALUATOR_ACCURACY["fifth_wheel_stroke_rms"])
    html, md = (p.read_text() for p in write_report(d))
    assert "No trade-off" not in md and html.count(IMG) == N_FIGURES


def test_front_quantities_within_evaluator_accuracy():
    """The accuracy EVALUATOR_ACCURACY claims for each front quantity holds: default grid against
    a 4,000-node reference at the baseline and random designs of the default design space (their
    mount damping ratios reach ~0.015, the hard case for the quadrature). Measured worst: seat
    4e-4, components 7e-5, RMS fifth-wheel stroke 1.1e-3, dlc_max 1.5e-3 (with the equivalent
    damping of the damper laws and friction, the default); the static coupling height change is
    identical on both grids."""
    from truckride.problem.design import DesignProblem
    from truckride.physics.response import FrequencyGrid
    p0 = DesignProblem()
    fine = DesignProblem(p0.variables, p0.scenarios, p0.objective, p0.constraints, p0.load_cases,
                         FrequencyGrid(panels=500, order=8))
    rng = np.random.default_rng(1)
    lo, hi = (np.array([getattr(v, a) for v in p0.variables]) for a in ("lower", "upper"))
    designs = [p0.baseline()] + [np.exp(rng.uniform(np.log(lo), np.log(hi))) for _ in range(15)]
    worst = {q: 0.0 for q in EVALUATOR_ACCURACY if q != "objective"}
    for x in designs:
        a, b = p0.evaluate(x), fine.evaluate(x)
        for q in worst:
            worst[q] = max(worst[q], abs(a[q] / b[q] - 1))
    for q, err in worst.items():
        assert err < EVALUATOR_ACCURACY[q], (q, err)


MARGIN_ORDER_SCRIPT = """
from truckride.report.sections import section_margins
m = {"margin.travel.seat.rebound": 0.5, "margin.travel.seat.bump": 0.5, "margin.axle_load.steer": 0.1,
     "margin.ride_height.coupling.low": 0.5, "margin.tyre_contact.steer": 0.5}
data = {"study": {"baseline": {"x": {}, "metrics": m}, "chosen": {"x": {}, "metrics": m}}}
s, _ = section_margins(data)
table = [b for b in s.blocks if isinstance(b, tuple) and b[0] == "details"][0][2][0]
print(",".join(r[0] for r in table.rows))
"""


def test_margin_table_order_of_ties_does_not_depend_on_the_hash_seed():
    """Equal margins keep the order the figure gives them, in every process: sorting a set of
    names instead put them in an order that changed with Python's hash seed, so two runs of the
    same study wrote different reports."""
    orders = {subprocess.run([sys.executable, "-c", MARGIN_ORDER_SCRIPT], capture_output=True, text=True,
                             env={**os.environ, "PYTHONHASHSEED": str(seed)}, check=True).stdout.strip()
              for seed in range(6)}
    assert orders == {"axle_load.steer,travel.seat.rebound,travel.seat.bump,ride_height.coupling.low,"
                      "tyre_contact.steer"}


def test_linearised_limits_read_as_one_short_row_each():
    """The acceptance's linearised limits in the constraint table: a row per limit with its
    name and bound, never the raw records (their design point and slopes ran to thousands of
    characters in one cell and pushed the table's values out of a browser's view)."""
    from truckride.report.document import Table
    from truckride.report.sections import section_problem
    limit = {"name": "vdv.seat.laden.speed-hump.30kmh", "value": 21.14, "limit": 10.0703, "unit": "m/s^1.75",
             "at": {f"x{i}": 1000.0 + i for i in range(12)}, "slope": {f"x{i}": 0.001 for i in range(12)},
             "meaning": "seat VDV over the speed hump at most the baseline's"}
    data = {"study": {"problem": {"constraints": {"sigma_factor": 3, "linearised_limits": [limit, limit]}}}}
    table = [b for b in section_problem(data).blocks if isinstance(b, Table)][0]
    rows = {r[0]: r[1] for r in table.rows}
    assert rows["linearised_limits[0]"] == rows["linearised_limits[1]"] == \
        "vdv.seat.laden.speed-hump.30kmh ≤ 10.07 m/s^1.75"
    assert all(len(str(v)) < 100 for v in rows.values())
    none = {"study": {"problem": {"constraints": {"linearised_limits": []}}}}
    assert [b for b in section_problem(none).blocks if isinstance(b, Table)][0].rows == [["linearised_limits", "none"]]
