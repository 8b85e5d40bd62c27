"""The study-file schema: every section and key, with type, default, unit, allowed values and meaning.

One registry (:data:`SECTIONS`) drives validation (:func:`validate`), the reference page
``docs/study-file.md`` (:func:`markdown`) and the annotated template of ``truckride study init``
(:func:`template`).

A section is declared once, with :func:`register_section`::

    register_section(Section("uncertainty", "Parameter spread ...", keys=(
        Key("samples", "integer", 64, "Monte Carlo samples per design", check=at_least(1)),
    )))

Sections whose keys are the fields of a dataclass (``[constraints]``, ``[[scenarios]]``,
``[objective]``, ``[frequencies]``) are built by :func:`dataclass_keys` from the dataclass itself:
its fields, their defaults and their ``metadata`` ``"unit"`` and ``"doc"`` (else the class
docstring's Parameters entry), so the schema follows the code. Values of those sections are
checked in full by the dataclass when the problem is built; the schema checks their types.
"""
from __future__ import annotations

import dataclasses
import math
import re
import textwrap
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from truckride.errors import ParameterError, closest, unknown_name_error
from truckride.study.plausible import MAX_SPEED_KMH, check_speed


class _Missing:
    def __repr__(self):
        return "MISSING"


#: Default of a key that has none (the key is required where its section is given).
REQUIRED = _Missing()
#: Default of a key whose absence means "computed" (e.g. all variables); said in ``default_doc``.
COMPUTED = _Missing()

#: Type names, what they accept, and how to write them in words.
TYPES = {
    "string": "a string",
    "integer": "an integer",
    "number": "a finite number",
    "boolean": "true or false",
    "strings": "an array of strings",
    "numbers": "an array of numbers",
    "table": "a table",
    "any": "a value",
}


def _type_error(name: str, kind: str, value: Any) -> str | None:
    """Why ``value`` is not of ``kind`` (None when it is)."""
    isnum = isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind == "string" and not isinstance(value, str):
        return "must be a string (in quotes)"
    if kind == "integer" and (isinstance(value, bool) or not isinstance(value, int)):
        return "must be an integer"
    if kind == "number" and (not isnum or not math.isfinite(value)):
        return "must be a finite number"
    if kind == "boolean" and not isinstance(value, bool):
        return "must be true or false"
    if kind == "strings":
        if isinstance(value, str):
            return f"must be an array of strings, e.g. [{value!r}], not a single string"
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            return "must be an array of strings"
    if kind == "numbers":
        if not isinstance(value, list) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value):
            return "must be an array of finite numbers"
    if kind == "table" and not isinstance(value, dict):
        return "must be a table (key = value pairs)"
    return None


# --------------------------------------------------------------------------- value checks
def at_least(lo: float) -> Callable[[Any], str | None]:
    """A check: value >= lo."""
    return lambda v: None if v >= lo else f"must be >= {lo:g}"


def one_of(*choices: str) -> Callable[[Any], str | None]:
    """A check: value among ``choices``."""
    return lambda v: None if v in choices else f"must be one of {', '.join(map(repr, choices))}"


@dataclass(frozen=True)
class Key:
    """One key of a study-file section.

    Parameters
    ----------
    name : str
    type : str
        One of :data:`TYPES`; several alternatives joined by ``" or "`` (e.g.
        ``"integer or table"``).
    default : object
        The value used when the key is absent, or :data:`REQUIRED`, or :data:`COMPUTED`
        (then ``default_doc`` says what is used).
    doc : str
        Meaning, in one or two sentences.
    unit : str
        SI unit (empty for pure numbers and names).
    allowed : str
        Allowed values in words (shown in the docs and in errors).
    check : callable, optional
        ``check(value) -> None or reason``; run after the type check.
    example : object, optional
        Value the template writes (default: ``default``); :data:`COMPUTED` writes the key
        commented out.
    default_doc : str
        How a computed default is found.
    """

    name: str
    type: str
    default: Any
    doc: str
    unit: str = ""
    allowed: str = ""
    check: Callable[[Any], str | None] | None = None
    example: Any = None
    default_doc: str = ""

    def validate(self, where: str, value: Any) -> None:
        """Raise ParameterError for a value of the wrong type or outside the allowed values."""
        reasons = [_type_error(self.name, t.strip(), value) for t in self.type.split(" or ")]
        if all(r is not None for r in reasons):
            reason = reasons[0] if len(reasons) == 1 else f"must be {' or '.join(TYPES[t.strip()] for t in self.type.split(' or '))}"
            raise ParameterError(f"{where}.{self.name}", value, reason + (f" ({self.allowed})" if self.allowed else ""))
        if self.check is not None:
            why = self.check(value)
            if why:
                raise ParameterError(f"{where}.{self.name}", value, why)

    @property
    def template_value(self) -> Any:
        return self.default if self.example is None else self.example


@dataclass(frozen=True)
class Section:
    """One section of a study file.

    Parameters
    ----------
    name : str
        Dotted TOML name: ``"study"``, ``"search.grid"``.
    doc : str
        What the section is for.
    keys : tuple of Key, or a callable returning them
        A callable is called when first needed (sections derived from dataclasses).
    kind : {"table", "array", "map"}
        ``"table"``: ``[name]`` with the keys; ``"array"``: ``[[name]]``, each entry with the
        keys; ``"map"``: ``[name]`` with free names, each value checked by ``keys[0]``.
    template : list of dict, optional
        Entries the template writes for an ``"array"`` section, or the example pairs of a
        ``"map"`` section (one dict).
    in_template : bool
        Written by ``truckride study init``.
    """

    name: str
    doc: str
    keys: tuple | Callable[[], tuple] = ()
    kind: str = "table"
    template: list | None = None
    in_template: bool = True
    alternative_to: str = ""

    def key_list(self) -> tuple[Key, ...]:
        return tuple(self.keys() if callable(self.keys) else self.keys)

    def key(self, name: str) -> Key:
        for k in self.key_list():
            if k.name == name:
                return k
        raise KeyError(name)

    def defaults(self) -> dict[str, Any]:
        """Key -> default for the keys that have one (None for computed defaults)."""
        return {k.name: (None if k.default is COMPUTED else k.default) for k in self.key_list()
                if k.default is not REQUIRED}


#: Every section, by dotted name, in the order the docs and the template show them.
SECTIONS: dict[str, Section] = {}


def register_section(section: Section, replace: bool = False) -> Section:
    """Declare a study-file section (validation, docs and template pick it up).

    Raises
    ------
    ValueError
        If the name is taken and ``replace`` is False.
    """
    if section.name in SECTIONS and not replace:
        raise ValueError(f"study-file section {section.name!r} is already registered")
    if section.kind not in ("table", "array", "map"):
        raise ValueError(f"section kind {section.kind!r}: must be table, array or map")
    SECTIONS[section.name] = section
    return section


# --------------------------------------------------------------------------- dataclass-derived keys
_ANNOTATION_TYPES = {"float": "number", "int": "integer", "bool": "boolean", "str": "string", "dict": "table"}
_UNIT_SUFFIXES = {"_m": "m", "_kmh": "km/h", "_s": "s", "_hz": "Hz", "_kg": "kg", "_n": "N"}


def _numpydoc_params(doc: str | None) -> dict[str, str]:
    """Parameter name -> description from a numpydoc ``Parameters`` section."""
    out: dict[str, str] = {}
    if not doc:
        return out
    lines = textwrap.dedent("\n".join(doc.splitlines()[1:])).splitlines()
    try:
        i = next(j for j, ln in enumerate(lines) if ln.strip() == "Parameters") + 2
    except StopIteration:
        return out
    names: list[str] = []
    while i < len(lines):
        ln = lines[i]
        if ln and not ln.startswith(" "):
            if i + 1 < len(lines) and set(lines[i + 1].strip()) == {"-"}:
                break  # the next section
            names = [n.strip() for n in ln.split(":")[0].split(",")]
            for n in names:
                out[n] = ""
        elif ln.strip() and names:
            for n in names:
                out[n] = (out[n] + " " + ln.strip()).strip()
        i += 1
    return out


def dataclass_keys(cls, examples: dict | None = None, checks: dict | None = None) -> tuple[Key, ...]:
    """Keys for the fields of dataclass ``cls``: defaults, and ``metadata`` unit and doc.

    Parameters
    ----------
    cls : dataclass type
    examples : dict, optional
        Template values by field name (required fields need one).
    checks : dict, optional
        Extra value checks by field name.
    """
    examples, checks = examples or {}, checks or {}
    params = _numpydoc_params(cls.__doc__)
    keys = []
    for f in dataclasses.fields(cls):
        if not f.init or f.name.startswith("_"):
            continue
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            default = REQUIRED
        ann = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "any")
        kind = _ANNOTATION_TYPES.get(ann.strip(), "any")
        unit = f.metadata.get("unit", "")
        if not unit:
            unit = next((u for s, u in _UNIT_SUFFIXES.items() if f.name.endswith(s)), "")
        doc = re.sub(r"``([^`]+)``", r"`\1`", f.metadata.get("doc") or params.get(f.name, ""))
        allowed = f.metadata.get("allowed", "")
        keys.append(Key(f.name, kind, default, doc, unit=unit, allowed=allowed, check=checks.get(f.name),
                        example=examples.get(f.name)))
    return tuple(keys)


# --------------------------------------------------------------------------- validation
def _section_names() -> list[str]:
    return list(SECTIONS)


def _walk(raw: dict, prefix: str, where: str, out: dict) -> None:
    """Collect ``dotted section name -> value``, rejecting names that are no section."""
    names = _section_names()
    for key, value in raw.items():
        name = f"{prefix}{key}"
        if name in SECTIONS:
            out[name] = value
        elif any(s.startswith(name + ".") for s in names) and isinstance(value, dict):
            _walk(value, name + ".", where, out)
        elif any(s.startswith(name + ".") for s in names):
            raise ParameterError(f"{where}[{name}]", value, "must be a table of sections")
        else:
            choices = [s for s in names if s.startswith(prefix)] if prefix else \
                sorted({s.split(".")[0] for s in names} | {"quick"})
            label = f"{where}section" if not prefix else f"{where}[{prefix.rstrip('.')}] section"
            raise unknown_name_error(label, name, choices)


def _check_table(section: Section, value: Any, where: str) -> None:
    label = f"{where}{section.name}"
    if not isinstance(value, dict):
        raise ParameterError(label, value, "must be a table ([" + section.name + "] with key = value lines)")
    keys = {k.name: k for k in section.key_list()}
    for name, v in value.items():
        if name not in keys:
            raise unknown_name_error(f"{label} key", name, keys)
        keys[name].validate(label, v)


_EXTENSIONS_LOADED = False


def _register_extensions() -> None:
    """Register the sections other modules declare (``truckride.study.uq``: mission, uncertainty,
    robust search, sensitivity; ``truckride.study.verification``: the time-domain check) on first
    use, so that importing the schema stays light."""
    global _EXTENSIONS_LOADED
    if not _EXTENSIONS_LOADED:
        _EXTENSIONS_LOADED = True
        from truckride.study import acceptance, uq, verification
        uq.register_sections()
        verification.register_sections()
        acceptance.register_sections()


def validate(raw: dict, where: str = "") -> dict[str, Any]:
    """Check a parsed study file against the schema (``[quick]`` too, as a partial study).

    Returns
    -------
    dict
        Dotted section name -> the section's value as given.

    Raises
    ------
    ParameterError
        Naming the first offending section or key, its value and what is allowed.
    """
    _register_extensions()
    if not isinstance(raw, dict):
        raise ParameterError(where or "study file", raw, "must be a table of sections")
    raw = dict(raw)
    quick = raw.pop("quick", None)
    found: dict[str, Any] = {}
    _walk(raw, "", where, found)
    for name, value in found.items():
        section = SECTIONS[name]
        if section.kind == "table":
            _check_table(section, value, where)
        elif section.kind == "array":
            if isinstance(value, dict):
                raise ParameterError(f"{where}{name}", value,
                                     f"must be an array of tables: write [[{name}]] for each entry")
            if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
                raise ParameterError(f"{where}{name}", value, f"must be an array of tables ([[{name}]] entries)")
            for i, entry in enumerate(value):
                _check_table(dataclasses.replace(section, name=f"{name}[{i}]"), entry, where)
                for k in section.key_list():
                    if k.default is REQUIRED and k.name not in entry:
                        raise ParameterError(f"{where}{name}[{i}].{k.name}", None, f"is required ({k.doc})")
        else:  # map
            if not isinstance(value, dict):
                raise ParameterError(f"{where}{name}", value, f"must be a table of name = value pairs ([{name}])")
            vkey = section.key_list()[0]
            for n, v in value.items():
                dataclasses.replace(vkey, name=n).validate(f"{where}{name}", v)
    for name, section in SECTIONS.items():
        if section.alternative_to and name in found and section.alternative_to in found:
            raise ParameterError(f"{where}[{name}]", "given with [" + section.alternative_to + "]",
                                 "give one of the two: they both define the design variables")
    if quick is not None:
        if where:
            raise ParameterError(f"{where}quick", quick, "[quick] cannot be nested")
        if not isinstance(quick, dict):
            raise ParameterError("quick", quick, "must be a table of overrides ([quick.search.grid] and so on)")
        validate(quick, "quick.")
    return found


# --------------------------------------------------------------------------- TOML writing
def toml_value(value: Any) -> str:
    """A value as TOML text (strings, numbers, booleans, arrays and inline tables)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        text = repr(value)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_bare(k)} = {toml_value(v)}" for k, v in value.items()) + " }"
    return toml_value(str(value))


def _bare(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else toml_value(key)


def _default_text(k: Key) -> str:
    if k.default is REQUIRED:
        return "required"
    if k.default is COMPUTED or k.default is None:
        return k.default_doc or "computed"
    if hasattr(k.default, "name") and not isinstance(k.default, (str, dict)):
        return str(k.default.name)
    return toml_value(k.default)


def _comment(text: str, width: int = 96) -> list[str]:
    return ["# " + ln for ln in textwrap.wrap(text, width - 2)] if text else []


def _key_lines(k: Key) -> list[str]:
    facts = [f"default {_default_text(k)}"]
    if k.unit:
        facts.append(f"unit {k.unit}")
    if k.allowed:
        facts.append(k.allowed)
    lines = _comment(f"{k.doc} ({'; '.join(facts)})")
    value = k.template_value
    if value is COMPUTED or value is None or value is REQUIRED:
        lines.append(f"# {k.name} = ...")
    else:
        lines.append(f"{k.name} = {toml_value(value)}")
    return lines


def template(quick: dict | None = None) -> str:
    """The annotated study file of ``truckride study init``: every section, every key explained.

    Parameters
    ----------
    quick : dict, optional
        ``[quick]`` overrides to append (as dotted sections).
    """
    _register_extensions()
    out = ["# A truckride study file, written by `truckride study init`.",
           "# Check it with `truckride study check FILE`, run it with `truckride study run FILE`.",
           "# Every key is optional unless marked required; the full reference is docs/study-file.md.",
           ""]
    for section in SECTIONS.values():
        if not section.in_template:
            continue
        out += _comment(section.doc)
        if section.kind == "array":
            for entry in section.template or [{}]:
                out.append(f"[[{section.name}]]")
                for k in section.key_list():
                    if k.name in entry:
                        out += _comment(k.doc + (f" (unit {k.unit})" if k.unit else ""))
                        out.append(f"{k.name} = {toml_value(entry[k.name])}")
                    else:
                        out += _key_lines(k)
                out.append("")
            continue
        out.append(f"[{section.name}]")
        if section.kind == "map":
            out += _comment(section.key_list()[0].doc)
            for name, value in (section.template or [{}])[0].items():
                out.append(f"{_bare(name)} = {toml_value(value)}")
        else:
            for k in section.key_list():
                out += _key_lines(k)
        out.append("")
    if quick:
        out += _comment("Quick mode (`--quick`): these tables are merged over the ones above, key by key.")
        for name, table in quick.items():
            out.append(f"[quick.{name}]")
            out += [f"{_bare(k)} = {toml_value(v)}" for k, v in table.items()]
            out.append("")
    return "\n".join(out).rstrip() + "\n"


def _md_cell(text: str) -> str:
    # "<name>" outside code spans would read as an HTML tag.
    parts = str(text).replace("|", "\\|").replace("\n", " ").split("`")
    return "`".join(p if i % 2 else p.replace("<", "&lt;").replace(">", "&gt;") for i, p in enumerate(parts))


def markdown() -> str:
    """The reference page ``docs/study-file.md`` (generated: edit the schema, not the page)."""
    _register_extensions()
    out = ["# The study file",
           "",
           "<!-- Generated from src/truckride/study/schema.py by `truckride study docs --out "
           "docs/study-file.md`; edit the schema, not this page. -->",
           "",
           "A study file is a TOML file that `truckride study run FILE` turns into a results folder "
           "and a report: a baseline evaluation, a grid of designs, an IPOPT refinement, Pareto fronts "
           "and the details of the chosen design. `truckride study init` writes an annotated example, "
           "`truckride study check FILE` validates one and estimates its run time. Every section and "
           "key is optional unless marked *required*; an empty file is an error. Paths are relative to "
           "the study file's folder. Units are SI unless a key says otherwise.",
           "",
           "A `[quick]` table may hold any of the sections below (`[quick.search.grid]`, ...); with "
           "`--quick` they are merged over the main ones key by key (tables merged, other values "
           "replaced), for a fast smoke run.",
           ""]
    for section in SECTIONS.values():
        head = {"table": f"[{section.name}]", "array": f"[[{section.name}]]", "map": f"[{section.name}]"}
        out += [f"## `{head[section.kind]}`", "", section.doc, ""]
        if section.kind == "array":
            out += [f"Each `[[{section.name}]]` entry has the keys below.", ""]
        if section.kind == "map":
            k = section.key_list()[0]
            out += [f"Each line is `name = value`: {k.doc} ({k.allowed or TYPES.get(k.type, k.type)}).", ""]
            if section.template:
                out += ["```toml", f"[{section.name}]"] + [f"{_bare(n)} = {toml_value(v)}"
                                                          for n, v in section.template[0].items()] + ["```", ""]
            continue
        out += ["| key | type | default | unit | allowed | meaning |", "|---|---|---|---|---|---|"]
        for k in section.key_list():
            out.append("| " + " | ".join(_md_cell(c) for c in (
                f"`{k.name}`", k.type, _default_text(k), k.unit or "–", k.allowed or "–", k.doc or "–")) + " |")
        out.append("")
    return "\n".join(out).rstrip() + "\n"


def section_names(kind: str | None = None) -> Iterable[str]:
    """Registered section names (of one kind)."""
    return [n for n, s in SECTIONS.items() if kind is None or s.kind == kind]


def defaults(name: str) -> dict[str, Any]:
    """Defaults of a registered table section (None for computed ones)."""
    return SECTIONS[name].defaults()


__all__ = ["COMPUTED", "Key", "REQUIRED", "SECTIONS", "Section", "at_least", "dataclass_keys", "defaults",
           "markdown", "one_of", "register_section", "template", "toml_value", "validate"]


# --------------------------------------------------------------------------- the built-in sections
#: Study names become folder names: letters, digits, '.', '_' and '-', starting with a letter
#: or digit, so a name can neither hold a path separator nor be '..'.
NAME_PATTERN = r"[A-Za-z0-9][A-Za-z0-9._-]{0,79}"
def _fronts() -> tuple[str, ...]:
    """Quantities a Pareto front can trade against comfort (``truckride.search.pareto.FRONT_QUANTITIES``)."""
    from truckride.search.pareto import FRONT_QUANTITIES
    return tuple(FRONT_QUANTITIES)


def _name_check(v: str) -> str | None:
    return None if re.fullmatch(NAME_PATTERN, v) and ".." not in v else \
        "must be a plain folder name: letters, digits, '.', '_' and '-' (no '/' or '..'), at most 80 characters"


def _n_jobs_check(v: int) -> str | None:
    return None if v != 0 else "must be >= 1 workers, or negative as in joblib (-1: all cores)"


def _factors_check(v: list) -> str | None:
    if len(v) != 2:
        return f"must hold two numbers [lower, upper], got {len(v)}"
    return None if 0 < v[0] < v[1] else "must satisfy 0 < lower < upper"


def _fronts_check(v: list) -> str | None:
    fronts = _fronts()
    bad = [f for f in v if f not in fronts]
    return f"holds {bad[0]!r}{closest(bad[0], fronts)}; fronts are {', '.join(fronts)}" if bad else None


def _speed_check(v: float) -> str | None:
    try:
        check_speed(v)
    except ParameterError as exc:
        return exc.allowed
    return None


def _levels_check(v) -> str | None:
    if isinstance(v, dict):
        bad = [n for n, c in v.items() if isinstance(c, bool) or not isinstance(c, int) or c < 1]
        return f"[{bad[0]!r}] must be an integer >= 1" if bad else None
    return None if v >= 1 else "must be >= 1"


def _fixed(keys, fixes: dict) -> tuple:
    """Keys with schema-side facts added; a dataclass's own doc and unit win over ``fixes``."""
    out = []
    for k in keys:
        fix = dict(fixes.get(k.name, {}))
        if k.doc and "doc" in fix:
            del fix["doc"]
        if k.unit and "unit" in fix:
            del fix["unit"]
        out.append(dataclasses.replace(k, **fix))
    return tuple(out)


def _scenario_keys():
    from truckride.problem.design import Scenario
    from truckride.physics.road import road_names
    keys = dataclass_keys(Scenario, examples={"road": "smooth-highway", "speed_kmh": 60.0},
                          checks={"speed_kmh": _speed_check})
    fixes = {"road": dict(type="string or table",
                          allowed="a road name (" + ", ".join(road_names()) + ") or a table "
                                  "{ csp = m^2/(cycles/m), waviness = N, name = \"...\" }"),
             "speed_kmh": dict(unit="km/h", allowed=f"0 < speed <= {MAX_SPEED_KMH:g}", doc="Vehicle speed."),
             "load_case": dict(allowed="a name of [load_cases]")}
    return _fixed(keys, fixes)


def _objective_keys():
    from truckride.problem.design import Objective
    fixes = {"locations": dict(allowed="location = weight >= 0; locations: seat, cab, engine, tractor, trailer, "
                                       "component-1, component-2", doc="Locations whose a_w the objective sums, "
                                                                       "with their weights."),
             "weighting": dict(allowed="\"Wk\" (vertical, seated) or \"Wd\" (horizontal)",
                               doc="ISO 2631-1 frequency weighting of the accelerations.")}
    return _fixed(dataclass_keys(Objective), fixes)


def _constraints_keys():
    from truckride.problem.design import DesignLimits
    fixes = {"axle_limits": dict(type="string or table",
                                 allowed="\"us-federal\" (23 CFR 658.17), \"eu-96-53\" (Directive 96/53/EC) or "
                                         "a table of limits (see truckride.problem.limits)")}
    return _fixed(dataclass_keys(DesignLimits), fixes)


def _grid_keys():
    from truckride.physics.response import FrequencyGrid
    units = {"f_min": "Hz", "f_max": "Hz"}
    return tuple(dataclasses.replace(k, unit=units.get(k.name, k.unit)) for k in dataclass_keys(FrequencyGrid))


def _design_keys():
    from truckride.problem.design import DEFAULT_FACTORS, DEFAULT_VARIABLE_NAMES
    return (
        Key("names", "strings", COMPUTED, "Dotted vehicle parameters to tune (`truckride parameters` lists them).",
            default_doc="the 12 stiffness and damping rates of " + ", ".join(
                sorted({n.rsplit('.', 1)[0] for n in DEFAULT_VARIABLE_NAMES})),
            example=["seat.stiffness", "seat.damping", "fifth_wheel.stiffness", "fifth_wheel.damping"]),
        Key("factors", "numbers", list(DEFAULT_FACTORS),
            "Bounds as factors of the first load case's value, [lower, upper], on a log scale.",
            allowed="two numbers, 0 < lower < upper", check=_factors_check),
        Key("levels", "integer", 3, "Grid levels of each variable (geometric spacing).", allowed=">= 1",
            check=at_least(1)),
    )


def _register_builtin() -> None:
    """Declare the built-in sections and their keys; long because it is the schema itself."""
    register_section(Section("study", "Name, description and results folder of the study.", keys=(
        Key("name", "string", "study", "Name of the study; the default results folder is results/<name>.",
            example="my_study",
            allowed="letters, digits, '.', '_', '-'", check=_name_check),
        Key("description", "string", "", "One or two sentences shown at the top of the report."),
        Key("out_dir", "string", COMPUTED, "Results folder, relative to the study file's folder "
            "(`--out` overrides it).", default_doc="results/<name> beside the study file"),
    )))
    register_section(Section(
        "load_cases", "The vehicles every design is applied to (the same hardware carries each load).",
        kind="map", template=[{"laden": "reference", "unladen": "unladen"}],
        keys=(Key("*", "string", {"laden": "reference", "unladen": "unladen"},
                  "a load-case name and its vehicle",
                  allowed="an embedded vehicle (\"reference\", \"unladen\", \"eu-4x2-tri\", ...: `truckride "
                          "vehicles` lists them) or a vehicle TOML file relative to the study file"),)))
    register_section(Section(
        "design", "The design variables given by name, with bounds as factors of the baseline values. "
        "Use either [design] or [[variables]].", keys=_design_keys, alternative_to="variables"))
    register_section(Section(
        "variables", "The design variables one by one, with bounds in the parameter's SI unit "
        "(`truckride parameters` lists names and units). Use either [design] or [[variables]].",
        kind="array", in_template=False, keys=(
            Key("name", "string", REQUIRED, "Dotted vehicle parameter, e.g. seat.stiffness."),
            Key("lower", "number", REQUIRED, "Lower bound.", unit="the parameter's unit"),
            Key("upper", "number", REQUIRED, "Upper bound (> lower).", unit="the parameter's unit"),
            Key("scale", "string", "log", "Spacing of grid levels and the NLP's scaling.",
                allowed="\"log\" or \"linear\"", check=one_of("log", "linear")),
            Key("levels", "integer", 3, "Grid levels.", allowed=">= 1", check=at_least(1)),
        )))
    register_section(Section(
        "scenarios", "Roads, speeds and load cases the designs are evaluated on; the objective "
        "weights them.", kind="array", keys=_scenario_keys,
        template=[{"road": "smooth-highway", "speed_kmh": 60.0, "load_case": "laden", "weight": 1.0},
                  {"road": "smooth-highway", "speed_kmh": 60.0, "load_case": "unladen", "weight": 0.5}]))
    register_section(Section("objective", "What is minimised: the scenario-weighted RMS of ISO 2631-1 "
                             "a_w, summed over locations with weights.", keys=_objective_keys))
    register_section(Section("constraints", "Limits every feasible design meets (margins >= 0).",
                             keys=_constraints_keys))
    register_section(Section("frequencies", "The frequency grid the responses are integrated on (advanced).",
                             keys=_grid_keys, in_template=False))
    register_section(Section("model", "How the frequency-domain model takes the vehicles' nonlinear laws.", keys=(
        Key("rate_laws", "string", "equivalent", "\"equivalent\": the damper laws and friction of the vehicle "
            "files' [nonlinear] tables enter as their equivalent damping at each design and scenario "
            "(statistical linearisation, docs/physics.md); \"linear\": each element's linear damping alone, "
            "as in the paper's model.", allowed="\"equivalent\" or \"linear\"",
            check=one_of("equivalent", "linear")),
    ), in_template=False))
    common = (
        Key("n_jobs", "integer", 1, "Worker processes (joblib, loky).", allowed="1, 2, ...; -1: all cores",
            check=_n_jobs_check),
    )
    register_section(Section("search.grid", "The grid stage: every combination of levels (or one variable "
                             "at a time), evaluated in checkpointed chunks.", keys=(
        Key("enabled", "boolean", True, "Run this stage."),
        Key("method", "string", "full", "Full factorial or one variable at a time.",
            allowed="\"full\" or \"oat\"", check=one_of("full", "oat")),
        Key("levels", "integer or table", COMPUTED, "Levels per variable: one count for all, or a table "
            "by variable name.", default_doc="each variable's own levels", check=_levels_check,
            example=2),
        Key("variables", "strings", COMPUTED, "The variables the grid varies; the others stay at their "
            "baseline values.", default_doc="all design variables",
            example=["seat.stiffness", "seat.damping", "fifth_wheel.stiffness"]),
        *common)))
    register_section(Section("search.nlp", "The IPOPT refinement from the best grid designs, the baseline "
                             "and Latin-hypercube points.", keys=(
        Key("enabled", "boolean", True, "Run this stage (only when every variable is an element stiffness "
            "or damping)."),
        Key("n_starts", "integer", 4, "Number of IPOPT starts.", allowed=">= 1", check=at_least(1),
            example=2),
        Key("from_grid_best", "integer", 3, "How many of the best feasible grid designs start the NLP.",
            allowed=">= 0", check=at_least(0), example=1),
        Key("max_iter", "integer", 200, "IPOPT iteration limit per start.", allowed=">= 1", check=at_least(1)),
        *common,
        Key("seed", "integer", 0, "Seed of the Latin-hypercube starts.", allowed=">= 0", check=at_least(0)),
    )))
    def pareto_keys():
        return (
            Key("enabled", "boolean", True, "Run this stage (needs a feasible design)."),
            Key("fronts", "strings", list(_fronts()), "Quantities traded against comfort.",
                allowed=", ".join(_fronts()), check=_fronts_check, example=["fifth_wheel_stroke_rms"]),
            Key("sweep_points", "integer", 5, "Epsilon bounds per front, between its two ends.", allowed=">= 0",
                check=at_least(0), example=3),
            Key("n_starts", "integer", 2, "Starts per bound.", allowed=">= 1", check=at_least(1)),
            Key("max_iter", "integer", 200, "Iteration limit per solve.", allowed=">= 1", check=at_least(1)),
            *common,
            Key("method", "string", "auto", "Solver of the sweep: IPOPT (\"nlp\"), SLSQP, or IPOPT where the "
                "quantity is available to it (\"auto\").", allowed="\"auto\", \"nlp\" or \"slsqp\"",
                check=one_of("auto", "nlp", "slsqp")),
            Key("comfort", "string", COMPUTED, "The comfort axis of the fronts.",
                default_doc="\"aw.seat\" for a seat-only objective, else \"objective\"",
                allowed="\"aw.seat\" or \"objective\"", check=one_of("aw.seat", "objective")),
        )

    register_section(Section("search.pareto", "Pareto fronts of comfort against other quantities "
                             "(epsilon-constraint sweeps between the comfort optimum and each quantity's least).",
                             keys=pareto_keys))


#: ``[quick]`` overrides the template writes: a run of a few seconds.
TEMPLATE_QUICK = {
    "search.grid": {"levels": 2, "variables": ["seat.stiffness", "seat.damping"]},
    "search.nlp": {"n_starts": 1, "from_grid_best": 1, "max_iter": 15},
    "search.pareto": {"sweep_points": 1, "n_starts": 1, "max_iter": 15},
}

_register_builtin()
