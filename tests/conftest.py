"""Shared test helpers."""
import importlib.util
from pathlib import Path

STUDIES = Path(__file__).resolve().parents[1] / "studies"


def load_study(name: str):
    """Import ``studies/<name>.py`` as a module (the scripts are not a package)."""
    spec = importlib.util.spec_from_file_location(f"study_{name}", STUDIES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def assert_error_names(err, field: str, value, words: str) -> None:
    """A ParameterError names ``field``, carries the offending ``value`` (same type; ``"nan"``
    for NaN) and states the rule with ``words``."""
    import math
    assert err.field == field
    if value == "nan":
        assert math.isnan(err.value)
    else:
        assert err.value == value and type(err.value) is type(value)
    assert words in err.allowed
