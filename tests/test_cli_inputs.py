"""The command line on bad and implausible input, its help, JSON, progress, study check and report checks."""
import json
import shutil
from pathlib import Path

import pytest

from truckride import __version__
from truckride.cli import build_parser, main
from truckride.physics.road import road_names
from truckride.study.runner import run_study
from truckride.physics.vehicle import Vehicle

STUDIES = Path(__file__).resolve().parents[1] / "studies"


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(code, err, *fragments):
    assert code == 2, err
    assert err.startswith("truckride: error:") and err.count("\n") == 1 and "Traceback" not in err, err
    for f in fragments:
        assert f in err, err


# --------------------------------------------------------------------------- help and version
def test_version_and_help(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0 and capsys.readouterr().out.strip() == f"truckride {__version__}"
    parser = build_parser()
    top = parser.format_help()
    assert "``" not in top and ":func:" not in top
    sub = parser._subparsers._group_actions[0].choices
    evaluate = sub["evaluate"].format_help()
    assert all(name in evaluate for name in road_names())
    demo = sub["demo"].format_help()
    for opt in ("--out", "--quick", "--study", "--no-progress", "--restart", "--yes"):
        assert opt in demo
    # Every option and positional of every command has a help text.
    parsers = [sub[c] for c in sub if c != "study"]
    parsers += list(sub["study"]._subparsers._group_actions[0].choices.values())
    for p in parsers:
        for action in p._actions:
            assert action.help, f"{p.prog}: {action.dest} has no help"


def test_json_floats_are_rounded(capsys):
    code, out, _ = run(capsys, "evaluate", "--speed", "60", "--json")
    assert code == 0
    assert "00000000000" not in out and "99999999999" not in out
    data = json.loads(out)
    assert data["speed_kmh"] == 60.0

    def floats(o):
        if isinstance(o, float):
            yield o
        elif isinstance(o, dict):
            for v in o.values():
                yield from floats(v)
        elif isinstance(o, list):
            for v in o:
                yield from floats(v)
    assert all(float(f"{v:.15g}") == v for v in floats(data))


# --------------------------------------------------------------------------- vehicle files
def test_non_utf8_and_folder_vehicle_files(capsys, tmp_path):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(Vehicle.reference().to_toml_string().replace("[seat]", "# Sitz f\u00fcr Fahrer\n[seat]")
                    .encode("latin-1"))
    one_line_error(*run(capsys, "statics", "--vehicle", bad)[::2], str(bad), "is not UTF-8")
    one_line_error(*run(capsys, "statics", "--vehicle", tmp_path)[::2], str(tmp_path), "is a folder")
    from truckride.errors import ParameterError
    with pytest.raises(ParameterError, match="is not UTF-8"):
        Vehicle.from_toml(bad)


def test_implausible_inputs(capsys, tmp_path):
    one_line_error(*run(capsys, "evaluate", "--speed", "1e6")[::2], "plausible range is 0-150 km/h")
    heavy = tmp_path / "heavy.toml"
    heavy.write_text(Vehicle.reference().replace({"component-1.mass": 1e9}).to_toml_string())
    code, out, err = run(capsys, "statics", "--vehicle", heavy)
    assert code == 0
    assert "truckride: warning:" in err and "component-1.mass = 1e+09 kg" in err and "0-40000 kg" in err


# --------------------------------------------------------------------------- study files
BAD_STUDIES = [
    ("", "is empty"),
    ("[study]\nname = '../../etc'\n", "must be a plain folder name"),
    ("[design]\nfactors = [2.0]\n", "design.factors = [2.0]"),
    ("[load_cases]\nladen = 3\n", "load_cases.laden = 3"),
    ("[design]\nnames = \"seat.stiffness\"\n", "not a single string"),
    ("[search.nlp]\nn_starts = -3\n", "search.nlp.n_starts = -3"),
    ("[[scenarios]]\nroad = 'smooth-highway'\nspeed_kmh = 1e6\n", "plausible range"),
    ("[study\n", "not valid TOML"),
]


@pytest.mark.parametrize("text,fragment", BAD_STUDIES)
@pytest.mark.parametrize("action", ["run", "check"])
def test_bad_study_files_are_one_line(capsys, tmp_path, text, fragment, action):
    f = tmp_path / "s.toml"
    f.write_text(text)
    one_line_error(*run(capsys, "study", action, f, *(["--out", tmp_path / "o"] if action == "run" else []))[::2],
                   fragment)
    assert not (tmp_path / "o").exists()


def test_out_dir_errors_are_one_line(capsys, tmp_path):
    (tmp_path / "afile").write_text("x")
    study = STUDIES / "default_study.toml"
    one_line_error(*run(capsys, "study", "run", study, "--yes", "--out", tmp_path / "afile")[::2], "is a file")
    one_line_error(*run(capsys, "study", "run", study, "--yes", "--out", tmp_path / "afile" / "sub")[::2],
                   "lies under")
    one_line_error(*run(capsys, "study", "run", study, "--yes", "--out", tmp_path)[::2],
                   "not a truckride results folder")


def test_study_check_and_the_confirmation_threshold(capsys, tmp_path):
    import tomllib

    from truckride.study.runner import FAR_END_STARTS, TYPICAL_FAR_END_ITERATIONS
    code, out, _ = run(capsys, "study", "check", STUDIES / "default_study.toml")
    assert code == 0
    raw = tomllib.loads((STUDIES / "default_study.toml").read_text())
    grid, nlp, par = (raw["search"][s] for s in ("grid", "nlp", "pareto"))
    assert f"scenarios: {len(raw['scenarios'])}" in out
    assert f"grid: {grid['levels'] ** len(grid['variables'])} (full" in out       # 3^6 = 729
    assert f"NLP: {nlp['n_starts']} IPOPT start(s)" in out
    solves = len(par["fronts"]) * par["sweep_points"] * par["n_starts"]
    far_end = len(par["fronts"]) * min(TYPICAL_FAR_END_ITERATIONS, FAR_END_STARTS * min(par.get("max_iter", 200), 100))
    assert (f"Pareto: {len(par['fronts'])} front(s), {solves} IPOPT solves for the sweeps, "
            f"about {far_end} SLSQP iterations for the far ends") in out
    assert "estimated run time:" in out and "ms per design evaluation" in out
    assert "will ask for --yes" not in out
    # A file that sets only its name runs the default grid: 12 variables at 3 levels, whose
    # files (2 x 531441 designs x about 2.2 kB in .npz) are over the 1 GB limit whatever this
    # machine's speed.
    f = tmp_path / "named.toml"
    f.write_text("[study]\nname = 'named'\n")
    code, out, _ = run(capsys, "study", "check", f)
    assert code == 0 and "grid: 531441" in out and "GB of grid files" in out and "will ask for --yes" in out
    one_line_error(*run(capsys, "study", "run", f, "--out", tmp_path / "o")[::2], "rerun with --yes", "531441",
                   "GB of grid files")
    assert not (tmp_path / "o").exists()


def test_the_run_time_threshold_asks_on_the_estimate_alone(capsys, tmp_path, monkeypatch):
    """The time threshold reads the estimate from measured rates: with the rates fixed, a
    study just over CONFIRM_ABOVE_S is refused without --yes and one just under runs."""
    from truckride.study import runner
    f = tmp_path / "s.toml"
    f.write_text("[study]\nname = 'small'\n[load_cases]\nladen = 'reference'\n"
                 "[design]\nnames = ['seat.damping', 'seat.stiffness']\nlevels = 3\n"
                 "[[scenarios]]\nroad = 'smooth-highway'\nspeed_kmh = 60.0\n"
                 "[search.nlp]\nenabled = false\n[search.pareto]\nenabled = false\n")
    n_designs = 9
    for factor, asks in ((1.01, True), (0.99, False)):
        # The grid alone takes the estimate across the threshold (the report adds REPORT_S, the
        # time domain nothing at a rate of 0).
        rates = {"s_per_design": (factor * runner.CONFIRM_ABOVE_S - runner.REPORT_S) / n_designs,
                 "s_per_batch": 0.0, "npz_bytes_per_design": 1.0, "csv_bytes_per_design": 1.0,
                 "s_per_iteration": None, "s_per_solve": 0.0, "s_per_sim_s": 0.0}
        monkeypatch.setattr(runner, "measure_rates", lambda problem, nlp=True, rates=rates: rates)
        code, out, _ = run(capsys, "study", "check", f)
        assert code == 0 and ("will ask for --yes" in out) == asks, out
        if asks:
            one_line_error(*run(capsys, "study", "run", f, "--out", tmp_path / "o")[::2], "rerun with --yes",
                           "15 min")
    assert not (tmp_path / "o").exists()
    code, out, _ = run(capsys, "study", "run", f, "--out", tmp_path / "o", "--no-progress")
    assert code == 0 and (tmp_path / "o" / "report.html").is_file()


def test_estimate_adds_each_chunk_and_solve_fixed_cost():
    """The estimate's cost model, against the same sums written out: chunks x fixed cost +
    designs x per-design cost over the workers, and per IPOPT solve its set-up plus
    min(max_iter, TYPICAL_IPOPT_ITERATIONS) iterations."""
    import math

    from truckride.search.grid import TAIL_MIN_CHUNK, default_chunk_size
    from truckride.study.runner import TYPICAL_IPOPT_ITERATIONS, estimate
    from truckride.study.runner import FAR_END_LINE_SEARCH, REPORT_S
    rates = {"s_per_design": 3e-4, "s_per_batch": 0.02, "npz_bytes_per_design": 2000.0,
             "csv_bytes_per_design": 5000.0, "s_per_iteration": 0.01, "s_per_solve": 0.1, "s_per_sim_s": 0.05}
    p = {"scenarios": 4, "grid_designs": 531441, "nlp_starts": 4, "pareto_solves": 52, "far_end_iterations": 240,
         "variables": 12,
         "sim_s": {"verification": 400.0, "acceptance_once": 200.0, "acceptance_round": 500.0}, "acceptance_rounds": 2,
         "grid": {"n_jobs": 1}, "nlp": {"n_jobs": 1, "max_iter": 200}, "pareto": {"n_jobs": 1, "max_iter": 10}}
    est = estimate(p, rates)
    # The time domain at its rate; each acceptance round also solves the NLP again.
    assert est["verification_s"] == pytest.approx(400.0 * 0.05, rel=1e-12)
    assert est["acceptance_s"] == pytest.approx((200.0 + 2 * 500.0) * 0.05 + 2 * est["nlp_s"], rel=1e-12)
    assert est["total_s"] == pytest.approx(est["grid_s"] + est["nlp_s"] + est["pareto_s"] + est["acceptance_s"]
                                           + est["verification_s"] + REPORT_S, rel=1e-12)
    # Equal chunks, the last two chunks' designs in four (grid.chunk_starts).
    size = default_chunk_size(531441, 4)
    assert size >= TAIL_MIN_CHUNK
    chunks = math.ceil(531441 / size) + 2
    assert est["grid_s"] == pytest.approx(chunks * 0.02 + 531441 * 3e-4, rel=1e-12)
    assert est["nlp_s"] == pytest.approx(4 * (0.1 + TYPICAL_IPOPT_ITERATIONS * 0.01), rel=1e-12)
    # Sweeps as IPOPT solves; far ends as SLSQP iterations of a 13-design Jacobian batch and
    # one line-search design each.
    far = 240 * ((0.02 + 13 * 3e-4) + FAR_END_LINE_SEARCH * (0.02 + 3e-4))
    assert est["pareto_s"] == pytest.approx(52 * (0.1 + 10 * 0.01) + far, rel=1e-12)
    assert est["grid_bytes"] == pytest.approx(531441 * 2 * 2000.0)       # over CSV_MAX_DESIGNS: npz twice
    small = estimate({**p, "grid_designs": 729}, rates)
    assert small["grid_bytes"] == pytest.approx(729 * (2000.0 + 2 * 5000.0))   # chunks carry CSV rows


def test_plan_counts_the_time_domain_design_seconds():
    """The simulated design-seconds of the verification and the acceptance, against the sums
    written out: each scenario road over its length at its speed, each event (with the
    wheelbase and the settling time) in each load case; an acceptance round adds the chosen
    design and, for the VDV limits, the forward differences of every variable over the events."""
    from truckride.study.runner import TYPICAL_ACCEPTANCE_ROUNDS, build_problem, load_study, plan
    from truckride.study.verification import EVENT_START_M
    cfg, base = load_study(STUDIES / "default_study.toml")
    problem = build_problem(cfg, base)
    p = plan(cfg, problem)
    roads = sum(1000.0 / (sc.speed_kmh / 3.6) for sc in problem.scenarios)
    wb = problem.base_vehicle.axles[-1].x - problem.base_vehicle.axles[0].x
    hump = (EVENT_START_M + 3.7 + wb) / (30 / 3.6) + 3.0
    pothole = (EVENT_START_M + 1.0 + wb) / (60 / 3.6) + 3.0
    events = 2 * (hump + pothole)                                   # laden and unladen
    assert p["sim_s"]["verification"] == pytest.approx(2 * (roads + events), rel=1e-12)
    assert p["sim_s"]["acceptance_once"] == pytest.approx(roads + events, rel=1e-12)
    assert p["sim_s"]["acceptance_round"] == pytest.approx(roads + events + 13 * events, rel=1e-12)
    assert p["acceptance_rounds"] == TYPICAL_ACCEPTANCE_ROUNDS and p["uq_stages"] == []
    off = plan({**cfg, "acceptance": {"events": False}, "verification": {"length_m": 500.0}}, problem)
    assert off["sim_s"]["acceptance_round"] == pytest.approx(roads / 2 + events, rel=1e-12)
    none = plan({**cfg, "verification": {"enabled": False}}, problem)
    assert none["sim_s"]["verification"] == 0 and none["acceptance_rounds"] == 0
    robust, _ = load_study(STUDIES / "robust_study.toml")
    assert plan(robust, build_problem(robust, base))["uq_stages"] == ["robust", "exposure", "sensitivity"]


def test_study_init_writes_a_file_that_checks(capsys, tmp_path):
    f = tmp_path / "new.toml"
    code, out, _ = run(capsys, "study", "init", "--out", f)
    assert code == 0 and f.is_file()
    one_line_error(*run(capsys, "study", "init", "--out", f)[::2], "exists")
    code, out, _ = run(capsys, "study", "check", f, "--quick")
    assert code == 0 and "valid study 'my_study'" in out


def test_no_progress_keeps_the_summary_lines(capsys, tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("[study]\nname = 'small'\n[load_cases]\nladen = 'reference'\n"
                 "[design]\nnames = ['seat.damping']\nlevels = 3\n"
                 "[[scenarios]]\nroad = 'smooth-highway'\nspeed_kmh = 60.0\n"
                 "[search.nlp]\nenabled = false\n[search.pareto]\nenabled = false\n")
    code, out, err = run(capsys, "study", "run", f, "--out", tmp_path / "o", "--no-progress")
    assert code == 0
    assert "small: baseline objective" in out and "grid: 3 designs" in out and "report:" in out
    assert "chunk/s" not in err and "it/s" not in err and "%|" not in err


# --------------------------------------------------------------------------- report
@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    run_study({"study": {"name": "r"}, "load_cases": {"laden": "reference"},
               "design": {"names": ["seat.damping", "seat.stiffness"], "levels": 2},
               "scenarios": [{"road": "smooth-highway", "speed_kmh": 60.0}],
               "search": {"nlp": {"enabled": False}, "pareto": {"enabled": False}}}, out, progress=False)
    return out


def test_report_refuses_what_is_not_a_results_folder(capsys, tmp_path):
    one_line_error(*run(capsys, "report", tmp_path)[::2], "not a truckride results folder")
    (tmp_path / "notes.txt").write_text("x")
    one_line_error(*run(capsys, "report", tmp_path)[::2], "not a truckride results folder")
    one_line_error(*run(capsys, "report", tmp_path / "absent")[::2], "no such folder")


@pytest.mark.parametrize("damage,name,fragment", [
    (lambda d: (d / "study.json").write_text('{"name": "r", "stag'), "study.json", "is corrupt"),
    (lambda d: (d / "study.json").write_text("[]"), "study.json", "is corrupt"),
    (lambda d: (d / "grid" / "table.csv").write_bytes((d / "grid" / "table.csv").read_bytes()[:-40]),
     "table.csv", "truncated"),
    (lambda d: (d / "grid" / "table.csv").write_text(
        "\n".join((d / "grid" / "table.csv").read_text().splitlines()[:2]) + "\n"), "table.csv", "1 rows"),
    (lambda d: (d / "grid" / "table.csv").unlink(), "table.csv", "is missing"),
])
def test_report_refuses_corrupt_inputs_naming_the_file(capsys, tmp_path, results, damage, name, fragment):
    d = tmp_path / "copy"
    shutil.copytree(results, d)
    before = (d / "report.html").read_bytes()
    damage(d)
    code, _, err = run(capsys, "report", d)
    one_line_error(code, err, name, fragment)
    assert (d / "report.html").read_bytes() == before


def test_report_is_never_rebuilt_from_less(capsys, tmp_path, results):
    d = tmp_path / "copy"
    shutil.copytree(results, d)
    code, out, _ = run(capsys, "report", d)           # the same inputs: rebuilt
    assert code == 0 and "report:" in out
    before = (d / "report.html").read_bytes()
    study = json.loads((d / "study.json").read_text())
    study["stages"]["grid"] = {"status": "skipped", "reason": "disabled in the study file"}
    (d / "study.json").write_text(json.dumps(study))
    one_line_error(*run(capsys, "report", d)[::2], "built from less", "grid")
    assert (d / "report.html").read_bytes() == before


def test_measured_rates_on_a_linear_variable_from_zero():
    """The per-design rate is timed on designs spread over each variable's own scale: a damping
    on a linear scale from zero (an undamped seat allowed) gives finite, positive rates, where
    spreading in log space would have made NaN designs and refused them."""
    import dataclasses

    import numpy as np

    from truckride.physics.vehicle import Vehicle
    from truckride.problem.design import DesignProblem, default_variables
    from truckride.study.runner import measure_rates
    seat_k, seat_c = default_variables(Vehicle.reference(), ["seat.stiffness", "seat.damping"])
    problem = DesignProblem(variables=[seat_k, dataclasses.replace(seat_c, scale="linear", lower=0.0)],
                            rate_laws="linear")
    rates = measure_rates(problem, nlp=False)
    assert 0 < rates["s_per_design"] < 1 and np.isfinite(rates["s_per_batch"])
