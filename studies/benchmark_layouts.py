"""Benchmark the generic assembly: the paper layout before and after it, and other layouts beside.

The vehicle layout became data through one generic assembly path (``truckride.physics.model.Assembly``).
This script measures, side by side in one run, what that costs the paper layout, against the
code of the revision before the change (``BASELINE_REVISION``, the revision
``tests/data/reference_model.npz`` was recorded at, exported with ``git archive``), and reports
the European layouts beside it:

* ``model``: ``RideModel(vehicle)``, the assembly of the element table and matrices;
* ``evaluator``: ``RideEvaluator.mean_squares`` of one design with the six default design
  elements (default grid, every output), the NLP's and the grid's inner kernel;
* ``problem``: ``DesignProblem.evaluate_batch`` of 64 designs of the default design space
  (statics with levelling, heights, mean squares, every margin), per design.

Each task runs in its own process, the two code versions alternating round by round so that a
change of machine load falls on both; the figure is the median over rounds of each round's
median. BLAS is pinned to one thread. The goal: the paper layout no more than 10 % slower.
``--quick`` times the first two tasks only.
Usage: ``python studies/benchmark_layouts.py [--quick] [--out DIR]``; ``--quick`` writes under
``results/_scratch/benchmarks/``.
"""
from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tarfile  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from io import BytesIO  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: The last revision of the main line with the fixed 3 + 2 axle, 2 component layout (``--baseline``
#: takes another).
BASELINE_REVISION = "ad3d9209994eca180cec2af12f61a354790cb3b3"
TASKS = ("model", "evaluator", "problem")
#: Vehicles timed with the current code: (label, laden, unladen, axle limits).
LAYOUTS = (("paper 6x4 + tandem", "reference", "unladen", "us-federal"),
           ("EU 4x2 + tri-axle", "eu-4x2-tri", "eu-4x2-tri-unladen", "eu-96-53"),
           ("EU 6x2 + tri-axle", "eu-6x2-tri", "eu-6x2-tri-unladen", "eu-96-53"))
N_DESIGNS = 64
SPEED = 60 / 3.6


def default_out(quick: bool) -> Path:
    """The results folder: ``results/benchmarks``, or under ``results/_scratch/`` for ``--quick``."""
    return ROOT / "results" / ("_scratch" if quick else "") / "benchmarks"


# --------------------------------------------------------------------------- worker
def _worker(task: str, laden: str, unladen: str, limits: str, repeats: int) -> dict:
    """Median time of ``task`` on the truckride found on sys.path (old or new code)."""
    import numpy as np
    try:                                         # the package as it is grouped now
        from truckride.physics.model import RideModel
        from truckride.physics.response import RideEvaluator
        from truckride.physics.road import get_road
        from truckride.physics.vehicle import Vehicle
        from truckride.problem.design import DesignLimits, DesignProblem
    except ImportError:                          # the baseline revision's flat modules
        from truckride.design import Constraints as DesignLimits
        from truckride.design import DesignProblem
        from truckride.model import RideModel
        from truckride.response import RideEvaluator
        from truckride.road import get_road
        from truckride.vehicle import Vehicle

    def load(name):
        return getattr(Vehicle, "embedded")(name) if hasattr(Vehicle, "embedded") else \
            {"reference": Vehicle.reference, "unladen": Vehicle.unladen}[name]()

    v, u = load(laden), load(unladen)
    comps = [f"{c.name}.mount" for c in v.components]
    if task == "model":
        fn, per = (lambda: RideModel(v)), 1
    elif task == "evaluator":
        ev = RideEvaluator(RideModel(v), design_elements=("seat", "cab.front_mount", "cab.rear_mount",
                                                          "fifth_wheel", *comps))
        road = get_road("rough-runway")
        dk, dc = np.zeros((1, len(ev.k0))), np.zeros((1, len(ev.k0)))
        fn, per = (lambda: ev.mean_squares([SPEED], [road], dk, dc)), 1
    else:
        kw = dict(load_cases={"laden": v, "unladen": u}, constraints=DesignLimits(axle_limits=limits))
        try:    # the linear model, as the baseline revision has it (no equivalent damping of damper laws)
            p = DesignProblem(**kw, rate_laws="linear")
        except TypeError:
            p = DesignProblem(**kw)
        rng = np.random.default_rng(0)
        lo = np.array([x.lower for x in p.variables])
        hi = np.array([x.upper for x in p.variables])
        X = lo * (hi / lo) ** rng.uniform(0, 1, (N_DESIGNS, len(lo)))
        fn, per = (lambda: p.evaluate_batch(X)), N_DESIGNS
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) / per)
    return {"median_s": float(np.median(times)), "n_dof": len(RideModel(v).dofs)}


def _run(src: Path, task: str, layout: tuple, repeats: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(src)}
    cmd = [sys.executable, __file__, "--worker", task, *layout[1:], str(repeats)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _export_baseline(dest: Path, revision: str) -> Path | None:
    """The baseline revision's ``src/`` under ``dest``, or None without git history."""
    try:
        data = subprocess.run(["git", "archive", revision, "src"], cwd=ROOT, capture_output=True,
                              check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    with tarfile.open(fileobj=BytesIO(data)) as tar:
        tar.extractall(dest, filter="data")
    return dest / "src"


# --------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--worker"]:
        task, laden, unladen, limits, repeats = argv[1:6]
        print(json.dumps(_worker(task, laden, unladen, limits, int(repeats))))
        return 0
    import numpy as np
    import pandas as pd
    from truckride.provenance import provenance, write_json

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=None, help="output folder (default results/benchmarks; "
                        "--quick: results/_scratch/benchmarks)")
    parser.add_argument("--quick", action="store_true", help="one round, few repeats, no problem task")
    parser.add_argument("--baseline", default=BASELINE_REVISION, help="git revision of the baseline code")
    args = parser.parse_args(argv)
    out = Path(args.out) if args.out else default_out(args.quick)
    out.mkdir(parents=True, exist_ok=True)
    rounds, repeats = (1, 2) if args.quick else (5, 15)
    tasks = TASKS[:2] if args.quick else TASKS
    t_start = time.perf_counter()
    load = os.getloadavg()[0]
    new_src = ROOT / "src"
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        old_src = _export_baseline(Path(tmp), args.baseline)
        paper = LAYOUTS[0]
        for task in tasks:
            old, new = [], []
            for _ in range(rounds):
                if old_src is not None:
                    old.append(_run(old_src, task, paper, repeats)["median_s"])
                new.append(_run(new_src, task, paper, repeats)["median_s"])
            rows.append({"layout": paper[0], "task": task, "code": "baseline",
                         "median_ms": float(np.median(old)) * 1e3 if old else float("nan")})
            rows.append({"layout": paper[0], "task": task, "code": "generic",
                         "median_ms": float(np.median(new)) * 1e3})
        for layout in LAYOUTS[1:]:
            for task in tasks:
                times = [_run(new_src, task, layout, repeats) for _ in range(rounds)]
                rows.append({"layout": layout[0], "task": task, "code": "generic",
                             "median_ms": float(np.median([t["median_s"] for t in times])) * 1e3,
                             "n_dof": times[0]["n_dof"]})
    df = pd.DataFrame(rows)
    paper_rows = df[df["layout"] == LAYOUTS[0][0]].pivot(index="task", columns="code", values="median_ms")
    paper_rows = paper_rows.reindex(list(tasks))
    paper_rows["ratio"] = paper_rows["generic"] / paper_rows["baseline"]
    df.to_csv(out / "layouts.csv", index=False)
    lines = [
        "# Layouts benchmark",
        "",
        f"Generic assembly against the fixed-layout code of {args.baseline[:10]}, side by side in one run "
        f"({rounds} alternating round(s) of {repeats} repeats per task, each task in its own process); BLAS on one "
        f"thread; load average at start {load:.2f}. Command: `python studies/benchmark_layouts.py"
        f"{' --quick' if args.quick else ''}`.",
        "",
        "## The paper layout (17 DOFs), before and after",
        "",
        "| task | baseline (ms) | generic (ms) | ratio |",
        "|---|---|---|---|",
    ]
    for task, r in paper_rows.iterrows():
        lines.append(f"| {task} | {r['baseline']:.3f} | {r['generic']:.3f} | {r['ratio']:.3f} |")
    # The goal is on the evaluator (one design's mean squares, and a design of evaluate_batch);
    # building the model happens once per vehicle and load case and is reported beside it.
    hot = paper_rows.loc[[t for t in ("evaluator", "problem") if t in paper_rows.index], "ratio"]
    worst = float(hot.max()) if len(hot) else float("nan")
    build = float(paper_rows["ratio"].get("model", float("nan")))
    lines += ["", f"* Evaluator, largest ratio {worst:.3f} (evaluator, problem): goal (at most 1.10) "
              f"{'met' if worst <= 1.10 else 'NOT met'}. Model build (once per vehicle and load case, not "
              f"per design): ratio {build:.3f}." if np.isfinite(worst) else
              "* No baseline (no git history): ratios not measured.", "",
              "## Other layouts (generic code)", "", "| layout | DOFs | task | median (ms) |", "|---|---|---|---|"]
    for r in df[df["layout"] != LAYOUTS[0][0]].itertuples():
        lines.append(f"| {r.layout} | {int(r.n_dof)} | {r.task} | {r.median_ms:.3f} |")
    lines += ["", "`model` builds the model, `evaluator` is one design's mean squares (six design elements "
              "plus one per component), `problem` is one design of `DesignProblem.evaluate_batch` "
              f"over {N_DESIGNS} (statics, heights, mean squares of every scenario, every margin).", ""]
    (out / "layouts.md").write_text("\n".join(lines))
    write_json(out / "layouts.provenance.json", provenance(
        {"baseline_revision": args.baseline, "rounds": rounds, "repeats": repeats, "n_designs": N_DESIGNS},
        time.perf_counter() - t_start))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
