"""studies/placement_then_ride.py in quick mode: placement checked by statics, then the NLP."""
import json

import pandas as pd

from conftest import load_study


def test_placement_then_ride_quick(tmp_path):
    study = load_study("placement_then_ride")
    assert study.main(["--quick", "--out", str(tmp_path)]) == 0
    placement = json.loads((tmp_path / "placement.json").read_text())
    assert placement["status"] == "optimal"
    margins = pd.read_csv(tmp_path / "placement_margins.csv", header=[0, 1], index_col=0)
    # Placement maximises the smallest relative margin: it can only improve on the start.
    assert margins[("after", "relative_margin")].min() >= margins[("before", "relative_margin")].min() - 1e-9
    for name, (lo, hi) in study.DECK_RANGES.items():
        assert lo - 1e-9 <= placement["positions"][name] <= hi + 1e-9
    best = json.loads((tmp_path / "ride" / "best.json").read_text())
    assert best["objective"] <= best["baseline_objective"] + 1e-12
    assert min(best["margins"].values()) > -1e-6          # feasible when re-evaluated by NumPy
    assert "Step 2" in (tmp_path / "summary.md").read_text()
    comfort = pd.read_csv(tmp_path / "comfort.csv").set_index("location")
    # Comfort is labelled only at the seat (ISO 2631-1 clause 5.3): the payload carries nobody.
    from truckride.report.contract import NO_OCCUPANT
    assert comfort.loc["seat", "optimum_comfort"] != NO_OCCUPANT
    assert (comfort.loc[["cab", "trailer", "component-1", "component-2"], "optimum_comfort"] == NO_OCCUPANT).all()
