"""A study with no feasible design: least-infeasible designs, a plain report, exit status 3."""
import tomllib
from pathlib import Path

import pytest

from truckride.cli import main

DEFAULT_STUDY = Path(__file__).resolve().parents[1] / "studies" / "default_study.toml"


@pytest.fixture(scope="module")
def infeasible(tmp_path_factory):
    """The default study in quick mode on an ISO 8608 class D road at 80 km/h: the seat, the
    cab mounts and the tyres run out of travel and contact for every design in the bounds."""
    tmp = tmp_path_factory.mktemp("infeasible")
    text = DEFAULT_STUDY.read_text()
    cfg = tomllib.loads(text)
    assert cfg["load_cases"] == {"laden": "reference", "unladen": "unladen"}
    study = tmp / "rough.toml"
    start = text.index("[[scenarios]]")
    end = text.index("[objective]")
    study.write_text(text[:start] + '[[scenarios]]\nroad = "iso8608-D"\nspeed_kmh = 80.0\nload_case = "laden"\n\n'
                     + text[end:])
    out = tmp / "out"
    return study, out


def test_no_feasible_design_exits_3_with_one_line(infeasible, capsys):
    study, out = infeasible
    code = main(["study", "run", str(study), "--quick", "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 3
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("truckride: no feasible design exists")
    md = (out / "report.md").read_text()
    # Said plainly at the top, naming what cannot be met; never "not run" for searches that ran.
    head = md.split("## ")[0]
    assert "**No feasible design.**" in head and "least-infeasible" in head
    assert "travel" in head and "% of the limit over" in head
    assert "search not run" not in md
    html = (out / "report.html").read_text()
    assert "class='infeasible'" in html and "class='conclusion'" not in html
