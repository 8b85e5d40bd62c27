"""Mutation testing of the core modules with mutmut 3; writes results/benchmarks/mutation.md.

Each module runs in its own scratch copy of the project (``results/_scratch/mutation/<module>``)
with a mutmut configuration that mutates that module only and draws its tests from the files
listed in ``MODULES``. mutmut records which of those tests call each function, and runs only
those (fast first, stopping at the first failure) for each of the function's mutants, in one
forked process at a time (``--max-children 1``: the machine is shared).

A mutant *survives* when every test that reaches it still passes. Survivors that cannot change
any result are listed with the reason in ``EQUIVALENT``; the score is killed / (mutants tested
- equivalent), as the project's goal counts it. Not part of CI: a full run takes about an hour
(the per-module wall times are in the report).

Usage::

    python studies/mutation.py                      # the physics modules, then the rest
    python studies/mutation.py iso2631 road         # some modules
    python studies/mutation.py --out results/_scratch/mutation.md iso2631   # a quick look

The report is rewritten with every module run so far (``results/_scratch/mutation/*.json``
keeps each module's last result), so modules can be run one at a time.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from truckride.provenance import provenance, write_json  # noqa: E402

SCRATCH = ROOT / "results" / "_scratch" / "mutation"
REPORT = ROOT / "results" / "benchmarks" / "mutation.md"

#: Module -> the fast test files whose tests may kill its mutants (slow-marked tests excluded).
MODULES: dict[str, list[str]] = {
    "iso2631": ["tests/test_iso2631.py", "tests/test_survivors.py"],
    "road": ["tests/test_road.py", "tests/test_survivors.py"],
    "response": ["tests/test_response.py", "tests/test_survivors.py", "tests/test_properties.py",
                 "tests/test_architecture.py"],
    "model": ["tests/test_model.py", "tests/test_properties.py", "tests/test_response.py"],
    "limits": ["tests/test_limits.py"],
    "pareto": ["tests/test_pareto.py", "tests/test_survivors.py"],
    "grid": ["tests/test_grid.py", "tests/test_crash_safety.py", "tests/test_survivors.py"],
    "design": ["tests/test_design.py", "tests/test_survivors.py"],
    "nlp": ["tests/test_nlp.py", "tests/test_survivors.py"],
}
PHYSICS_FIRST = ("iso2631", "road", "response", "model", "limits", "pareto", "grid", "design", "nlp")

#: mutmut mutation types left out: the string ones change string literals' case or wrap them
#: in "XX", which almost only rewords error messages and docstrings (the tests match messages
#: by the field name they must contain, not by their wording).
DISABLED = ("string",)

#: Surviving mutants that cannot change any result, by mutant name, with the reason.
EQUIVALENT: dict[str, str] = {
    # iso2631
    **{f"truckride.iso2631.x__log_mean__mutmut_{i}": "np.errstate only silences the warnings of the "
       "branch np.where discards; the values are the same" for i in (10, 11, 12, 13)},
    **{f"truckride.iso2631.x__log_mean__mutmut_{i}": "changes the inner np.where only where t == 0, "
       "where the outer np.where takes 1.0 instead" for i in (34, 35, 36)},
    "truckride.iso2631.x_third_octave_bands__mutmut_25": "starts the candidate bands one lower; the "
        "inclusion test rejects it (its centres lie below f_min)",
    "truckride.iso2631.x_third_octave_bands__mutmut_32": "one more candidate band above; the inclusion "
        "test rejects it",
    "truckride.iso2631.x_third_octave_bands__mutmut_39": "one more candidate band above; the inclusion "
        "test rejects it",
    "truckride.iso2631.x_band_rms_table__mutmut_16": "default bands to 81 Hz instead of 80: no band "
        "centre, exact or nominal, lies in (80, 81] Hz (the next band is at 100 Hz)",
    "truckride.iso2631.x_band_rms_table__mutmut_57": "the centre column is float already",
    "truckride.iso2631.x_comfort_label__mutmut_4": "positive=None is falsy like positive=False",
    "truckride.iso2631.x_needs_vdv__mutmut_4": "positive=None is falsy like positive=False",
    "truckride.iso2631.x_weighting_zpk__mutmut_70": "the poles come from np.roots of quadratics with "
        "complex roots: complex without the dtype",
    "truckride.iso2631.x_weighting_zpk__mutmut_72": "as mutant 70 (the dtype argument dropped)",
    "truckride.iso2631.x__real_array__mutmut_27": "for a 0-d array, boolean indexing gives a "
        "one-element array, so .flat[0] is the same value as float(arr)",
    "truckride.iso2631.x_weighting__mutmut_19": "as x__real_array mutant 27, for a 0-d array",
    "truckride.iso2631.xǁ_Integratorǁcumulative__mutmut_13": "x is clipped to the grid first, so "
        "searchsorted(side='right') - 1 >= 0 and the lower clip never binds",
    **{f"truckride.iso2631.x__band_edges__mutmut_{i}": "the lower/upper columns are converted without "
       "dtype; integer or float edges give the same integrals, and text fails as before" for i in (12, 13)},
    "truckride.iso2631.x_paper_band_mean_square__mutmut_19": "the centre column goes through _real_array, "
        "which converts to float anyway",
    # road
    "truckride.road.x__positive_array__mutmut_21": "as iso2631 x__real_array mutant 27, for a 0-d array",
    **{f"truckride.road.x__power_law_integral__mutmut_{i}": "every caller passes floats; an integer array "
       "would give the same values (the exponents are floats)" for i in (3, 5, 8, 10)},
    "truckride.road.x_synthesize_profile__mutmut_119": "admits bins of zero width, whose power is 0",
    "truckride.road.x_synthesize_profile__mutmut_96": "np.arange(m / 2 + 1) gives the same harmonics for "
        "even m and one more for odd m, which irfft(n=m) ignores",
    "truckride.road.x_synthesize_profile__mutmut_171": "dividing by +-1 is multiplying by it",
    "truckride.road.x_synthesize_profile__mutmut_182": "cos(phase) > 0 and >= 0 differ only at cos == 0, "
        "a phase the uniform draw hits with probability 0",
    "truckride.road.x_synthesize_profile__mutmut_77": "n_max >= and > the Nyquist bound differ only "
        "at n_max == nyquist * (1 + 1e-12) exactly",
    "truckride.iso2631.xǁ_Integratorǁcumulative__mutmut_24": "at a node f_i, side='left' takes segment "
        "i-1 up to its right end instead of segment i from its left end: the same integral (to rounding)",
}

#: What the figures of the last full report leave out, by module (printed under the table).
NOTES = {
    "iso2631": "The first run's survivors were run again after tests/test_iso2631.py gained the tests "
               "they pointed to (error fields and values, linear segments, band limits, the log-mean "
               "case): 209 of the 237 were killed.",
    "road": "Tests for this run's survivors were added afterwards (tests/test_road.py: the profile "
            "against a direct harmonic sum, error fields, sample limits); they have not been measured "
            "by a rerun yet.",
    "limits": "27 of the survivors are 'no tests': the EU and US limit sets are built when the module "
              "is imported, before mutmut's per-test bookkeeping starts. The group-spacing test added "
              "afterwards (tests/test_limits.py) has not been measured by a rerun yet.",
}

STATUS = re.compile(r"^\s*(\S+): (.+)$")


def _config(module: str) -> str:
    tests = ", ".join(json.dumps(t) for t in MODULES[module])
    return f"""[tool.mutmut]
source_paths = ["src"]
only_mutate = ["src/truckride/{module}.py"]
pytest_add_cli_args_test_selection = [{tests}]
pytest_add_cli_args = ["-m", "not slow", "-p", "no:cacheprovider"]
also_copy = ["studies"]
disable_mutation_types = [{", ".join(json.dumps(t) for t in DISABLED)}]

[tool.pytest.ini_options]
testpaths = ["tests"]
markers = ["slow: long-running checks (deselect with -m 'not slow')"]
"""


def _workdir(module: str) -> Path:
    work = SCRATCH / module
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in ("src", "tests", "studies"):
        shutil.copytree(ROOT / name, work / name, ignore=ignore)
    (work / "pyproject.toml").write_text(_config(module))
    return work


def _mutmut(work: Path, *args: str, log=None) -> str:
    exe = Path(sys.executable).with_name("mutmut")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}   # mutmut sets the path itself
    env.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    out = subprocess.run([str(exe), *args], cwd=work, env=env, text=True, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT)
    if log is not None:
        log.write(out.stdout)
    return out.stdout


#: Run inside a module's scratch copy: every mutant's status and, for those not killed, its diff.
_COLLECT = r"""
import json, sys
from mutmut.__main__ import collect_source_file_mutation_data
from mutmut.mutation.diff_apply import get_diff_for_mutant
from mutmut.stats import status_by_exit_code
mutants, _ = collect_source_file_mutation_data(mutant_names=[])
out = {}
for m, name, code in mutants:
    status = status_by_exit_code[code]
    diff = "" if status == "killed" else get_diff_for_mutant(name, path=m.path)
    out[name] = [status, diff]
json.dump(out, sys.stdout)
"""


def _function_of(name: str) -> str:
    """The function (or method) a mutant name such as ``truckride.m.xǁCǁf__mutmut_3`` mutates."""
    last = name.split(".")[-1].rsplit("__mutmut_", 1)[0]
    return last.split("ǁ")[-1] if "ǁ" in last else last[2:]


def _line_of(module: str, name: str, diff: str) -> int | None:
    """Line of the original source a mutant changes: its diff's first removed line, searched
    from the mutated function's ``def`` on."""
    source = (ROOT / "src" / "truckride" / f"{module}.py").read_text().splitlines()
    removed = [ln[1:].strip() for ln in diff.splitlines() if ln.startswith("-") and not ln.startswith("---")]
    if not removed:
        return None
    func = _function_of(name)
    starts = [i for i, ln in enumerate(source) if re.match(rf"\s*(async\s+)?def {re.escape(func)}\(", ln)]
    for start in starts or [0]:
        for j in range(start, len(source)):
            if source[j].strip() == removed[0]:
                return j + 1
    return None


def collect_module(module: str, wall: float) -> dict:
    work = SCRATCH / module
    exe = Path(sys.executable)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([str(exe), "-c", _COLLECT], cwd=work, env=env, text=True, capture_output=True,
                         check=True)
    data = json.loads(out.stdout)
    statuses = {name: sd[0] for name, sd in data.items()}
    survivors = []
    for name, (status, diff) in sorted(data.items()):
        if status != "killed":
            survivors.append({"name": name, "status": status, "line": _line_of(module, name, diff),
                              "diff": "\n".join(ln for ln in diff.splitlines()
                                                if ln[:1] in "+-" and ln[:3] not in ("+++", "---"))})
    result = {"module": module, "wall_s": wall, "statuses": statuses, "survivors": survivors,
              "tests": MODULES[module]}
    (SCRATCH / f"{module}.json").write_text(json.dumps(result, indent=1))
    return result


def rerun_survivors(module: str) -> dict:
    """Run a module's surviving mutants again against the current tests (after new tests were
    written for them), in its scratch copy; mutmut adds the new tests to its coverage map."""
    work = SCRATCH / module
    previous = json.loads((SCRATCH / f"{module}.json").read_text())
    names = [s["name"] for s in previous["survivors"]]
    shutil.copytree(ROOT / "tests", work / "tests", dirs_exist_ok=True,
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    t0 = time.perf_counter()
    with open(work / "mutmut-rerun.log", "w") as log:
        _mutmut(work, "run", "--max-children", "1", *names, log=log)
    rerun = time.perf_counter() - t0
    (work / "rerun_s.txt").write_text(f"{rerun}\n")
    result = merge_rerun(previous, collect_module(module, previous["wall_s"]), rerun)
    (SCRATCH / f"{module}.json").write_text(json.dumps(result, indent=1))
    return result


def merge_rerun(previous: dict, rerun_result: dict, rerun_s: float) -> dict:
    """The first run's statuses with those of the rerun survivors replaced (mutmut leaves the
    mutants it was not asked to run unchecked)."""
    names = {s["name"] for s in previous["survivors"]}
    result = dict(rerun_result)
    result["statuses"] = {n: (rerun_result["statuses"][n] if n in names else st)
                          for n, st in previous["statuses"].items()}
    result["survivors"] = [s for s in rerun_result["survivors"] if s["name"] in names]
    result["first_run_killed"] = sum(st == "killed" for st in previous["statuses"].values())
    result["rerun_s"] = rerun_s
    result["rerun_survivors"] = len(names)
    return result


def run_module(module: str) -> dict:
    work = _workdir(module)
    t0 = time.perf_counter()
    with open(work / "mutmut.log", "w") as log:
        _mutmut(work, "run", "--max-children", "1", log=log)
    wall = time.perf_counter() - t0
    (work / "wall_s.txt").write_text(f"{wall}\n")
    return collect_module(module, wall)


def _score(res: dict) -> dict:
    counts: dict[str, int] = {}
    for s in res["statuses"].values():
        counts[s] = counts.get(s, 0) + 1
    killed = counts.get("killed", 0) + counts.get("timeout", 0)
    skipped = counts.get("skipped", 0) + counts.get("not checked", 0)
    tested = len(res["statuses"]) - skipped
    equivalent = sum(1 for s in res["survivors"] if s["name"] in EQUIVALENT)
    live = tested - equivalent
    return {"mutants": len(res["statuses"]), "tested": tested, "killed": killed, "equivalent": equivalent,
            "survived": tested - killed - equivalent,
            "score": 100.0 * killed / live if live else float("nan"), "counts": counts}


def write_report(results: dict[str, dict], out: Path) -> None:
    lines = ["# Mutation testing (mutmut 3)", "",
             "Command: `make mutation` (`python studies/mutation.py`); one module at a time, one mutant "
             "process at a time (`--max-children 1`) on this shared 2-core machine. Each mutant runs the "
             "fast tests (not `slow`) of the listed files that reach the mutated function, fastest first, "
             "until one fails. Score = killed / (tested - equivalent); equivalent mutants are named below "
             "with the reason. mutmut's string mutations (case changes, 'XX' wrapping) are switched off: "
             "they reword messages and docstrings. Wall times are with the machine's load average at "
             "10-14 from other work (2 cores), so a quiet machine is faster.", "",
             "| module | mutants | killed | survived | equivalent | score | wall time | test files |",
             "|---|---:|---:|---:|---:|---:|---:|---|"]
    total = {"mutants": 0, "killed": 0, "survived": 0, "equivalent": 0, "wall": 0.0}
    for module in PHYSICS_FIRST:
        if module not in results:
            continue
        res, sc = results[module], _score(results[module])
        total["mutants"] += sc["mutants"]
        total["killed"] += sc["killed"]
        total["survived"] += sc["survived"]
        total["equivalent"] += sc["equivalent"]
        total["wall"] += res["wall_s"]
        tests = ", ".join(Path(t).name for t in res["tests"])
        wall = f"{res['wall_s'] / 60:.1f} min"
        if res.get("rerun_s"):
            wall += f" + {res['rerun_s'] / 60:.1f} min (rerun of {res['rerun_survivors']} survivors)"
            total["wall"] += res["rerun_s"]
        killed = str(sc["killed"])
        if "first_run_killed" in res:
            killed += f" (first run {res['first_run_killed']})"
        lines.append(f"| {module} | {sc['mutants']} | {killed} | {sc['survived']} | {sc['equivalent']} "
                     f"| {sc['score']:.1f} % | {wall} | {tests} |")
    live = total["killed"] + total["survived"]
    lines.append(f"| **all run** | {total['mutants']} | {total['killed']} | {total['survived']} "
                 f"| {total['equivalent']} | {100.0 * total['killed'] / live if live else float('nan'):.1f} % "
                 f"| {total['wall'] / 60:.1f} min | |")
    lines += [""] + [f"- {m}: {NOTES[m]}" for m in PHYSICS_FIRST if m in results and m in NOTES]
    missing = [m for m in PHYSICS_FIRST if m not in results]
    fits, acc = [], 0.0
    for m in PHYSICS_FIRST:
        if m in results and acc + results[m]["wall_s"] <= 3600:
            acc += results[m]["wall_s"]
            fits.append(m)
    lines += ["", f"Within about an hour on this machine: {', '.join(fits)} ({acc / 60:.0f} min of first runs; "
              f"`make mutation MODULES=\"{' '.join(fits)}\"`)."]
    if missing:
        lines += ["", f"Not run in this report: {', '.join(missing)} (`make mutation MODULES=\"{' '.join(missing)}\"`)."]
    lines += ["", "## Survivors", "",
              "Every mutant that no test killed, with its file and line (`mutmut show <name>` in the "
              "module's scratch copy prints the whole diff).", ""]
    for module in PHYSICS_FIRST:
        if module not in results:
            continue
        live_surv = [s for s in results[module]["survivors"] if s["name"] not in EQUIVALENT]
        lines.append(f"### {module} ({len(live_surv)})")
        lines.append("")
        if not live_surv:
            lines += ["None.", ""]
        for s in live_surv:
            diff = s["diff"].replace("`", "'").replace("\n", " / ")
            lines.append(f"- `src/truckride/{module}.py:{s['line']}` {s['status']}: `{diff}` ({s['name']})")
        lines.append("")
    lines += ["## Equivalent mutants", ""]
    eq = [(m, s) for m in PHYSICS_FIRST if m in results for s in results[m]["survivors"]
          if s["name"] in EQUIVALENT]
    if not eq:
        lines.append("None.")
    for module, s in eq:
        diff = s["diff"].replace("`", "'").replace("\n", " / ")
        lines.append(f"- `src/truckride/{module}.py:{s['line']}` `{diff}`: {EQUIVALENT[s['name']]}")
    lines.append("")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines))
    write_json(out.with_suffix(".provenance.json"),
               provenance({"modules": {m: MODULES[m] for m in results}}, total["wall"]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("modules", nargs="*", help=f"default: {' '.join(PHYSICS_FIRST)}")
    ap.add_argument("--out", type=Path, default=REPORT)
    ap.add_argument("--report-only", action="store_true", help="rewrite the report from earlier runs")
    ap.add_argument("--rerun-survivors", action="store_true",
                    help="run the modules' surviving mutants again against the current tests")
    ap.add_argument("--collect-only", action="store_true",
                    help="re-read the modules' finished mutmut runs (after editing EQUIVALENT)")
    args = ap.parse_args(argv)
    modules = args.modules or list(PHYSICS_FIRST)
    for m in modules:
        if m not in MODULES:
            ap.error(f"unknown module {m!r}; choose from {', '.join(MODULES)}")
    SCRATCH.mkdir(parents=True, exist_ok=True)
    if not args.report_only:
        for m in modules:
            if args.collect_only:
                res = collect_module(m, float((SCRATCH / m / "wall_s.txt").read_text()))
            elif args.rerun_survivors:
                res = rerun_survivors(m)
            else:
                res = run_module(m)
            sc = _score(res)
            print(f"{m}: {sc['killed']}/{sc['tested']} killed, {len(res['survivors'])} left, "
                  f"{res['wall_s']:.0f} s", flush=True)
    results = {p.stem: json.loads(p.read_text()) for p in SCRATCH.glob("*.json")}
    write_report(results, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
