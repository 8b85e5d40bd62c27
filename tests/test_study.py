"""Study files end to end (truckride.study.runner): configuration checks, stages, results folder, report."""
import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from truckride.problem.design import DesignProblem
from truckride.errors import ParameterError
from truckride.study.runner import load_study, run_study

DEFAULT_STUDY = Path(__file__).resolve().parents[1] / "studies" / "default_study.toml"
IMG = '<img src="data:image/png;base64,'


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("default_quick")
    return run_study(DEFAULT_STUDY, out, quick=True, progress=False), out


def test_quick_default_study_writes_the_whole_folder(quick_run):
    result, out = quick_run
    assert result.report_html == out / "report.html" and result.report_md == out / "report.md"
    for f in ("study.json", "provenance.json", "bands.csv", "modes.csv", "grid/table.csv",
              "nlp/history.csv", "nlp/best.json", "constraints.csv", "limit_sensitivity.csv",
              "verification/roads.csv", "verification/events.csv", "verification/impacts.csv",
              "verification/worst_event.csv", "verification/verification.json"):
        assert (out / f).is_file(), f
    html = result.report_html.read_text()
    # a_w by location, shadow prices, four fronts, parallel coordinates, bands, verification,
    # margins, NLP starts.
    assert html.count(IMG) == 11
    assert "not run" not in html
    md = result.report_md.read_text()
    for link in re.findall(r"\((figures/[^)]+\.png)\)", md):
        assert (out / link).is_file()


def test_quick_study_improves_on_the_baseline_and_reports_it_faithfully(quick_run):
    result, out = quick_run
    study = json.loads((out / "study.json").read_text())
    base, chosen = study["baseline"]["metrics"], study["chosen"]["metrics"]
    assert study["chosen"]["source"] == "nlp"
    assert chosen["feasible"] and chosen["objective"] < base["objective"]
    # Independent re-evaluation of the chosen design from the study file's own problem.
    cfg, base_dir = load_study(DEFAULT_STUDY, quick=True)
    problem = DesignProblem.from_config({k: cfg[k] for k in ("load_cases", "design", "scenarios", "objective",
                                                             "constraints")}, base_dir)
    again = problem.evaluate(study["chosen"]["x"])
    assert again["aw.seat"] == pytest.approx(chosen["aw.seat"], rel=1e-12)
    assert again["min_margin"] >= -1e-6
    head = result.report_md.read_text().split("## ")[0]
    assert f"Seat a_w falls from {base['aw.seat']:.3g} to {chosen['aw.seat']:.3g} m/s²" in head


def test_quick_study_verification(quick_run):
    result, out = quick_run
    roads = pd.read_csv(out / "verification" / "roads.csv")
    study = json.loads((out / "study.json").read_text())
    assert study["stages"]["verification"]["status"] == "done"
    # every scenario for both designs, a_w linear being the frequency-domain value of the design
    assert len(roads) == 2 * len(study["problem"]["scenarios"])
    cfg, base_dir = load_study(DEFAULT_STUDY, quick=True)
    problem = DesignProblem.from_config({k: cfg[k] for k in ("load_cases", "design", "scenarios", "objective",
                                                             "constraints")}, base_dir)
    from truckride.physics.response import ride
    sc = problem.scenarios[0]
    lin = ride(problem.vehicle(study["chosen"]["x"], sc.load_case), sc.road, sc.speed_kmh, problem.frequencies)
    row = roads[(roads["design"] == "chosen") & (roads["scenario"] == sc.label)].iloc[0]
    assert row["aw_linear"] == pytest.approx(lin.weighted_rms("seat"), rel=1e-12)
    # a_w predicted is what the searches optimised: the problem's, with the seat friction's
    # equivalent damping (the study's problem has rate_laws="equivalent").
    assert problem.rate_laws == "equivalent"
    predicted = problem.evaluate(study["chosen"]["x"])[f"aw.seat@{sc.label}"]
    assert row["aw_predicted"] == pytest.approx(predicted, rel=1e-12)
    assert row["aw_predicted"] > 1.05 * row["aw_linear"]      # the friction stiffens the seat
    assert row["length_m"] == pytest.approx(400.0, rel=0.01)       # the quick record
    events = pd.read_csv(out / "verification" / "events.csv")
    assert set(events["event"]) == {"speed hump", "pothole"} and (events["peak_acc"] > 0).all()
    assert "Verification in the time domain" in result.report_md.read_text()


def test_verification_flags_and_options():
    from truckride.study.verification import flags, options
    imp = pd.DataFrame([{"design": "baseline", "case": "c", "element": "seat", "impacts": 0},
                        {"design": "chosen", "case": "c", "element": "seat", "impacts": 2},
                        {"design": "baseline", "case": "c", "element": "steer.suspension", "impacts": 1},
                        {"design": "chosen", "case": "c", "element": "steer.suspension", "impacts": 1}])
    assert flags(imp) == ["seat on c (2 impacts)"]
    with pytest.raises(ParameterError, match="verification key"):
        options({"lenght_m": 10.0})
    assert options({}, quick=True)["length_m"] == 400.0 and options({})["length_m"] == 1000.0
    with pytest.raises(ParameterError, match="speed_kmh"):
        options({"events": [{"kind": "step", "height": 0.01}]})


def test_quick_study_fronts(quick_run):
    result, out = quick_run
    study = json.loads((out / "study.json").read_text())
    assert set(result.fronts) == {"fifth_wheel_stroke_rms", "coupling_height_change", "aw.components", "dlc_max"}
    for other, front in result.fronts.items():
        saved = pd.read_csv(out / "pareto" / f"{other}.csv")
        assert len(saved) == len(front)
        on = saved[saved["on_front"]]
        # Along the front comfort worsens as the other quantity improves.
        on = on.sort_values(other)
        assert np.all(np.diff(on["aw.seat"].to_numpy()) <= 1e-12)
        assert (saved["source"] == "nlp").any()
        # Every epsilon point kept meets its bound and the original constraints.
        sweep = pd.read_csv(out / "pareto" / "sweeps" / f"{other}.csv")
        kept = saved[(saved["source"] == "nlp") & saved["bound"].notna()]
        assert np.all(kept[other] <= kept["bound"] * (1 + 1e-6))
        assert np.all(kept["min_margin"] >= -1e-6)
        assert len(sweep) == 2                                  # quick: two bounds per front
        info = study["fronts"][other]
        assert info["knee"][other] >= on[other].min() - 1e-12


def test_unknown_keys_name_the_closest(tmp_path):
    with pytest.raises(ParameterError, match="did you mean 'search'"):
        load_study({"serch": {}})
    with pytest.raises(ParameterError, match="did you mean 'n_starts'"):
        load_study({"search": {"nlp": {"n_start": 2}}})
    with pytest.raises(ParameterError, match="did you mean 'dlc_max'"):
        load_study({"search": {"pareto": {"fronts": ["dlc"]}}})
    with pytest.raises(ParameterError, match="did you mean 'description'"):
        load_study({"study": {"descripton": "x"}})
    with pytest.raises(ParameterError, match="did you mean 'variables'"):
        load_study({"quick": {"search": {"grid": {"variabels": []}}}})
    bad = tmp_path / "bad.toml"
    bad.write_text("[study\nname = 1")
    with pytest.raises(ParameterError, match="not valid TOML"):
        load_study(bad)


def test_quick_overrides_merge_key_by_key():
    cfg, _ = load_study(DEFAULT_STUDY, quick=True)
    full, _ = load_study(DEFAULT_STUDY)
    assert cfg["search"]["nlp"]["n_starts"] == 1 and full["search"]["nlp"]["n_starts"] == 4
    assert cfg["search"]["grid"]["method"] == full["search"]["grid"]["method"] == "full"
    assert "quick" not in cfg and cfg["scenarios"] == full["scenarios"]


def test_stages_can_be_switched_off(tmp_path):
    cfg = {"study": {"name": "baseline_only"},
           "load_cases": {"laden": "reference"},
           "variables": [{"name": "seat.damping", "lower": 300.0, "upper": 1200.0, "scale": "log", "levels": 3}],
           "scenarios": [{"road": "smooth-highway", "speed_kmh": 60.0, "load_case": "laden"}],
           "search": {"grid": {"enabled": False}, "nlp": {"enabled": False}, "pareto": {"enabled": True}}}
    result = run_study(cfg, tmp_path, progress=False)
    study = json.loads((tmp_path / "study.json").read_text())
    assert study["stages"]["grid"]["status"] == "skipped" and study["stages"]["nlp"]["status"] == "skipped"
    assert result.chosen.source == "baseline"              # the only candidate
    md = result.report_md.read_text()
    assert "grid (disabled in the study file): not run" in md
    assert "NLP refinement (disabled in the study file): not run" in md
    assert "Pareto fronts: not run" in md


STUDY_FILES = sorted((Path(__file__).resolve().parents[1] / "studies").glob("*.toml"))


@pytest.mark.parametrize("path", [p for p in STUDY_FILES if p.name != "default_study.toml"],
                         ids=lambda p: p.stem)
def test_every_example_study_runs_in_quick_mode(path, tmp_path):
    """Each example study file runs end to end in its quick mode and reports a feasible choice."""
    result = run_study(path, tmp_path, quick=True, progress=False)
    study = json.loads((tmp_path / "study.json").read_text())
    assert study["baseline"]["metrics"]["feasible"]            # the example starts legal
    assert study["chosen"]["metrics"]["objective"] <= study["baseline"]["metrics"]["objective"]
    html = result.report_html.read_text()
    assert html.count(IMG) >= 6 and "<table" in html


def test_a_grid_saved_as_npz_is_checked_and_reported(tmp_path, monkeypatch):
    """A grid over CSV_MAX_DESIGNS saves table.npz, not table.csv: the run's results check
    counts its rows, the report reads it, and a truncated or stale table.npz is refused by
    name. (A 3^12 default grid, 531441 designs, failed at its report on this before.)"""
    import truckride.search.grid as grid_mod
    from truckride.study.resultsdir import check_results
    monkeypatch.setattr(grid_mod, "CSV_MAX_DESIGNS", 4)
    cfg = {"study": {"name": "npz"}, "load_cases": {"laden": "reference"},
           "design": {"names": ["seat.damping", "seat.stiffness"], "levels": 3},
           "scenarios": [{"road": "smooth-highway", "speed_kmh": 60.0}],
           "search": {"nlp": {"enabled": False}, "pareto": {"enabled": False}}}
    result = run_study(cfg, tmp_path, progress=False)
    assert (tmp_path / "grid" / "table.npz").is_file() and not (tmp_path / "grid" / "table.csv").exists()
    rows = check_results(tmp_path)["rows"]
    assert rows["grid/table.npz"] == 9 and "grid/table.csv" not in rows
    assert "Grid (full): 9 designs" in result.report_html.read_text()
    study = json.loads((tmp_path / "study.json").read_text())
    study["stages"]["grid"]["n_designs"] = 10
    (tmp_path / "study.json").write_text(json.dumps(study))
    with pytest.raises(ParameterError, match="table.npz.*9 rows where study.json records 10"):
        check_results(tmp_path)
    data = (tmp_path / "grid" / "table.npz").read_bytes()
    (tmp_path / "grid" / "table.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(ParameterError, match="table.npz.*corrupt or truncated"):
        check_results(tmp_path)
