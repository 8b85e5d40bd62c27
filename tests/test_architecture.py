"""Architecture rules that a newcomer relies on."""
import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "truckride"
PHYSICS = ("vehicle", "model", "road", "iso2631", "response", "kernel", "timedomain", "limits", "exposure",
           "uncertainty", "nonlinear", "profiles")
FORBIDDEN = {"joblib", "casadi", "cvxpy", "matplotlib", "dask", "distributed"}


@pytest.mark.parametrize("module", PHYSICS)
def test_physics_modules_import_no_search_or_plot_library(module):
    path = SRC / f"{module}.py"
    if not path.exists():
        pytest.skip(f"{module}.py not present")
    tree = ast.parse(path.read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            imported.add(node.module.split(".")[0])
    assert not imported & FORBIDDEN, f"{module} imports {imported & FORBIDDEN}"


def test_top_level_ride():
    """The top-level entry point gives the seat a_w of an independent computation (a dense
    solve per frequency, adaptive quadrature, the Annex A weighting written out again:
    tests/independent.py). The default grid is within 4e-4 of a 20,000-point reference
    (tests/test_response.py::test_default_grid_accuracy), hence 1e-3."""
    import independent
    import truckride
    r = truckride.ride(truckride.Vehicle.reference(), "smooth-highway", 60)
    road = truckride.road.get_road("smooth-highway")
    expected = independent.seat_aw(r.model, road.csp, road.waviness, 60 / 3.6)
    assert r.weighted_rms("seat") == pytest.approx(expected, rel=1e-3)
