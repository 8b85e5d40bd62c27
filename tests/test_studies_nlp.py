"""studies/optimise_casadi.py in --quick mode: it runs and writes its files."""
import json

import numpy as np
import pandas as pd

from conftest import load_study


def _load():
    return load_study("optimise_casadi")


def test_quick_study_writes_comparison(tmp_path):
    summary = _load().main(["--quick", "--out", str(tmp_path)])
    for name in ("comparison.md", "comparison.csv", "parameters.csv", "aw.csv", "margins.csv",
                 "provenance.json", "nlp/best.toml", "nlp/best.json", "nlp/history.csv", "nlp/provenance.json"):
        assert (tmp_path / name).is_file(), name
    comp = pd.read_csv(tmp_path / "comparison.csv")
    assert list(comp["method"]) == ["baseline", "NLP (IPOPT), 1 start", "NLP (IPOPT), 2 starts",
                                    "differential evolution", "grid"]
    assert comp["feasible"].all()
    nlp_obj = comp.loc[comp["method"].str.startswith("NLP"), "objective_ms2"].min()
    # A converged NLP must beat the 125-point grid, whose feasible points are feasible designs.
    assert nlp_obj <= comp.loc[comp["method"] == "grid", "objective_ms2"].iloc[0]
    assert nlp_obj < summary["baseline_objective"]
    aw = pd.read_csv(tmp_path / "aw.csv")
    # ISO 2631-1 comfort labels only where someone sits: the seat, not the engine or the payload.
    from truckride.physics.iso2631 import comfort_label
    from truckride.report.contract import NO_OCCUPANT
    aw = aw.set_index("location")
    assert aw.loc["seat", "optimum_comfort"] == comfort_label(aw.loc["seat", "optimum_aw_ms2"])
    assert (aw.drop(index="seat")["optimum_comfort"] == NO_OCCUPANT).all() and len(aw) > 1
    text = (tmp_path / "comparison.md").read_text()
    assert "differential evolution" in text and "Target" in text and "Binding at the optimum" in text
    # The best design of every method is saved and re-evaluates to the reported objective.
    designs = pd.read_csv(tmp_path / "designs.csv").set_index("method")
    study = _load()
    problem = study.build_problem(True)
    for method in ("differential evolution", "grid", "NLP (IPOPT), 2 starts"):
        x = designs.loc[method, problem.names].to_numpy(dtype=float)
        reported = comp.loc[comp["method"] == method, "objective_ms2"].iloc[0]
        assert problem.evaluate(x)["objective"] == reported
    drivers = pd.read_csv(tmp_path / "multistart.csv")
    assert set(drivers["state"]) == {"cold", "warm"} and (drivers["wall_time_s"] > 0).all()
    # The evaluator (default) and the symbolic Woodbury formulation, side by side: the same
    # NLP, so the same optimum to IPOPT's tolerance.
    assert set(drivers["formulation"]) == {"evaluator", "woodbury"}
    np.testing.assert_allclose(drivers["objective"], drivers["objective"].iloc[0], rtol=1e-7)
    prov = json.loads((tmp_path / "provenance.json").read_text())
    assert prov["study"] == "optimise_casadi" and prov["arguments"]["quick"] is True
