"""Architecture rules that a newcomer relies on."""
import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "truckride"
PHYSICS = ("vehicle", "model", "road", "iso2631", "response", "kernel", "timedomain", "limits")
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
    import truckride
    r = truckride.ride(truckride.Vehicle.reference(), "smooth-highway", 60)
    assert r.weighted_rms("seat") > 0
