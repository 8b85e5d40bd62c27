"""The report's verdict on the time-domain check (truckride.study.verification.findings).

The inputs are small hand-made result tables, so every expected sentence follows from the
numbers written here: chosen/baseline - 1 on the roads, and the event comparison against
EVENT_WORSE_TOL.
"""
import json

import pandas as pd
import pytest

from truckride.study.verification import EVENT_WORSE_TOL, KEPT_SHARE_FLAG, findings


def _write(d, roads, events, flags=()):
    d.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(roads).to_csv(d / "roads.csv", index=False)
    pd.DataFrame(events).to_csv(d / "events.csv", index=False)
    (d / "verification.json").write_text(json.dumps({"status": "done", "flags": list(flags)}))


def _roads(lin_c, non_c):
    return [{"design": "baseline", "scenario": "laden:C@60", "aw_linear": 1.0, "aw_nonlinear": 1.0},
            {"design": "chosen", "scenario": "laden:C@60", "aw_linear": lin_c, "aw_nonlinear": non_c}]


def _events(vdv_c, peak_c):
    return [{"design": "baseline", "case": "laden:hump@30", "vdv": 10.0, "peak_acc": 40.0},
            {"design": "chosen", "case": "laden:hump@30", "vdv": vdv_c, "peak_acc": peak_c}]


def test_a_design_that_holds_draws_no_warning(tmp_path):
    # Linear -50 %, nonlinear -40 %: 80 % of the improvement kept, above KEPT_SHARE_FLAG.
    _write(tmp_path, _roads(0.5, 0.6), _events(9.0, 39.0))
    summary, warnings = findings(tmp_path)
    assert warnings == []
    assert "-40 %" in summary[0] and "-50 %" in summary[0]
    assert "on 1 of 1" in summary[1]


def test_lost_improvement_is_flagged(tmp_path):
    # Linear -50 %, nonlinear -20 %: 40 % kept, below the 50 % flag.
    assert KEPT_SHARE_FLAG == 0.5
    _write(tmp_path, _roads(0.5, 0.8), _events(9.0, 39.0))
    _, warnings = findings(tmp_path)
    assert len(warnings) == 1
    assert "laden:C@60 (-20 % against -50 % predicted)" in warnings[0]


def test_the_prediction_the_searches_used_is_the_one_compared(tmp_path):
    # Linear (no friction) -50 %, predicted (equivalent friction) -25 %, nonlinear -20 %: 80 %
    # of the predicted improvement kept, no warning; the summary quotes the predicted change.
    roads = _roads(0.5, 0.8)
    roads[0]["aw_predicted"], roads[1]["aw_predicted"] = 1.0, 0.75
    _write(tmp_path, roads, _events(9.0, 39.0))
    summary, warnings = findings(tmp_path)
    assert warnings == []
    assert "predicts -25 %" in summary[0]


@pytest.mark.parametrize("vdv_c, peak_c, worse", [
    (10.0 * (1 + EVENT_WORSE_TOL) * 1.01, 40.0, True),    # VDV just beyond the tolerance
    (10.0, 40.0 * (1 + EVENT_WORSE_TOL) * 1.01, True),    # peak just beyond it
    (10.0 * (1 + EVENT_WORSE_TOL) * 0.99, 40.0, False),   # within it
])
def test_events_worse_than_the_baseline_are_flagged(tmp_path, vdv_c, peak_c, worse):
    _write(tmp_path, _roads(0.5, 0.6), _events(vdv_c, peak_c))
    summary, warnings = findings(tmp_path)
    assert any("Events:" in w and "laden:hump@30" in w for w in warnings) == worse
    assert ("worse on laden:hump@30" in summary[1]) == worse


def test_new_end_stop_contacts_are_flagged(tmp_path):
    _write(tmp_path, _roads(0.5, 0.6), _events(9.0, 39.0), flags=["seat on laden:C@60 (2 impacts)"])
    _, warnings = findings(tmp_path)
    assert warnings == ["End stops: the chosen design hits an end stop where the baseline does not: "
                        "seat on laden:C@60 (2 impacts)."]


def test_no_verification_folder_says_nothing(tmp_path):
    assert findings(tmp_path / "missing") == ([], [])
