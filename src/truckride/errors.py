"""Exceptions raised for bad input.

Every message names the field, the offending value and what is allowed, so a user
sees at once what to fix.
"""
from __future__ import annotations

import difflib
from collections.abc import Iterable


class TruckrideError(Exception):
    """Base class of all truckride errors."""


class ParameterError(TruckrideError, ValueError):
    """A parameter, option or input value is not allowed.

    Parameters
    ----------
    field : str
        Dotted name of the offending field, e.g. ``"seat.stiffness"``.
    value : object
        The value that was given.
    allowed : str
        What would have been accepted, in words.
    """

    def __init__(self, field: str, value: object, allowed: str):
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field} = {value!r}: {allowed}")


def closest(name: str, choices: Iterable[str]) -> str:
    """Return a 'did you mean' hint for ``name`` among ``choices`` (may be empty)."""
    choices = list(choices)
    match = difflib.get_close_matches(name, choices, n=1, cutoff=0.5)
    return f" (did you mean {match[0]!r}?)" if match else ""


def unknown_name_error(field: str, name: str, choices: Iterable[str]) -> ParameterError:
    """Build the error for a name that is not among ``choices``, suggesting the closest."""
    choices = sorted(choices)
    shown = ", ".join(choices) if len(choices) <= 30 else ", ".join(choices[:30]) + ", ..."
    return ParameterError(field, name, f"unknown name{closest(name, choices)}; valid names: {shown}")


class ConvergenceError(TruckrideError, RuntimeError):
    """An iterative solution (e.g. the equivalent friction damping's fixed point) did not converge."""
