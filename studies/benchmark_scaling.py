"""How the compiled evaluator's time scales: frequencies, design elements, scenarios, batch size.

Writes ``results/benchmarks/scaling.md``, ``scaling.csv`` and ``scaling.provenance.json``:
the time of ``RideEvaluator.mean_squares`` (the scratch-array kernel of ``truckride.physics.kernel``,
``kernel="loop"``, whose cost model these sweeps test; the unrolled kernel that is the default
for r <= 6 and up to two speeds is measured in ``benchmark_evaluator.py``) against

* the number of frequencies nf (grids of 5-100 panels of 8 nodes),
* the number of design elements r = 1 ... 20,
* the number of scenarios (speeds, one road each; and roads at one speed),
* the batch size (designs per call),

each swept with the others at the default problem's values (r = 6, nf = 200, one scenario,
100 designs per call), with log-log slopes fitted by least squares. The kernel's cost model
is in ``truckride.physics.kernel``'s docstring: linear in nf, designs and speeds (plus a fixed cost per
call), and between r^1 and r^3 in r (the E y product dominates below r = 8, the LU above). The reference vehicle has 14 non-tyre elements, so the r sweep calls the kernel
directly on random, well-conditioned matrices of the evaluator's shapes (diagonally dominant,
so that, as for real designs, no row exchange is needed: the kernel's only data-dependent
branch skips them; otherwise its time does not depend on the values). Each r has its own
compiled kernel (``truckride.physics.kernel.get``); compilation happens before the timing.

Each point is timed ``--rounds`` times, the sweep's points alternating within a round;
the table gives the median and the range of the CPU time of the timing thread
(``time.thread_time``, which waits for a core on the shared machine do not inflate). BLAS on
one thread.
Usage: ``python studies/benchmark_scaling.py [--quick] [--out DIR]``.
"""
from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from truckride.physics import kernel  # noqa: E402

#: The kernel every sweep times: one implementation across the whole range of each sweep.
KERNEL = "loop"
from truckride.physics.model import RideModel  # noqa: E402
from truckride.provenance import provenance, write_json  # noqa: E402
from truckride.physics.response import FrequencyGrid, RideEvaluator  # noqa: E402
from truckride.physics.road import WONG_ROADS, get_road  # noqa: E402
from truckride.physics.vehicle import Vehicle  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DESIGN_ELEMENTS = ("seat", "cab.front_mount", "cab.rear_mount", "fifth_wheel",
                   "component-1.mount", "component-2.mount")
SPEED = 60 / 3.6


def _designs(ev: RideEvaluator, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    r = len(ev.design_index)
    k = ev.k0 * np.exp(rng.uniform(np.log(0.25), np.log(4), (n, r)))
    c = ev.c0 * np.exp(rng.uniform(np.log(0.25), np.log(4), (n, r)))
    return ev.absolute_to_delta(k, c)


def _timer(fn, min_time: float = 0.02) -> float:
    """CPU seconds per call: enough calls to fill ``min_time``."""
    fn()
    n, t = 1, 0.0
    while True:
        t0 = time.thread_time()
        for _ in range(n):
            fn()
        t = time.thread_time() - t0
        if t >= min_time:
            return t / n
        n *= 2


def _synthetic_call(r: int, nd: int, nf: int = 200, n_out: int = 24, n_acc: int = 7):
    """A kernel call on random inputs of the evaluator's shapes with r design elements."""
    compiled = kernel.get(r)
    rng = np.random.default_rng(r)
    w = 2 * np.pi * np.geomspace(0.1, 50, nf)
    G = 0.1 * (rng.standard_normal((r, r, nf)) + 1j * rng.standard_normal((r, r, nf))) / r
    E = rng.standard_normal((n_out, r, nf)) + 1j * rng.standard_normal((n_out, r, nf))
    Y0 = rng.standard_normal((1, n_out, nf)) + 1j * rng.standard_normal((1, n_out, nf))
    P0 = rng.standard_normal((1, r, nf)) + 1j * rng.standard_normal((1, r, nf))
    q = rng.random((1, 1, nf))
    acc = np.where(np.arange(n_out) < n_acc, np.arange(n_out), -1).astype(np.int64)
    dk, dc = rng.random((nd, r)), rng.random((nd, r)) / 100
    ms, msw = np.empty((nd, 1, 1, n_out)), np.empty((nd, 1, 1, n_acc))
    parts = [np.ascontiguousarray(z) for x in (G, E, Y0, P0) for z in (x.real, x.imag)]

    def call():
        compiled(w, *parts, q, q, acc, dk, dc, ms, msw)
    return call


def _fit(x, t) -> float:
    return float(np.polyfit(np.log(x), np.log(t), 1)[0])


def default_out(quick: bool) -> Path:
    """The results folder: ``results/<name>``, or under ``results/_scratch/`` for ``--quick``, so
    that a quick run never overwrites the committed results."""
    return ROOT / "results" / ("_scratch" if quick else "") / "benchmarks"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one round, fewer points")
    parser.add_argument("--rounds", type=int, default=None, help="rounds per sweep (default 5)")
    parser.add_argument("--out", type=Path, default=None,
                        help="output folder (default results/benchmarks; --quick: results/_scratch/benchmarks)")
    args = parser.parse_args(argv)
    if not kernel.available():
        print("numba is not installed: nothing to measure", file=sys.stderr)
        return 1
    out = args.out or default_out(args.quick)
    out.mkdir(parents=True, exist_ok=True)
    rounds = args.rounds or (1 if args.quick else 5)
    t_start = time.perf_counter()
    load_start = os.getloadavg()
    model = RideModel(Vehicle.reference())
    road = get_road("rough-runway")
    nd = 100

    sweeps = {}
    # Frequencies.
    panels = (5, 10, 25, 50, 100) if not args.quick else (5, 25, 50)
    evs = {p: RideEvaluator(model, FrequencyGrid(panels=p), DESIGN_ELEMENTS) for p in panels}
    sweeps["frequencies"] = [(p * 8, (lambda ev=evs[p], d=_designs(evs[p], nd):
                                      ev.mean_squares([SPEED], [road], *d, kernel=KERNEL)), nd) for p in panels]
    # Design elements (synthetic inputs, see the docstring).
    rs = range(1, 21) if not args.quick else (1, 2, 4, 8, 16, 20)
    sweeps["design elements r"] = [(r, _synthetic_call(r, nd), nd) for r in rs]
    # Scenarios: speeds with one road each, and roads at one speed.
    ev = RideEvaluator(model, FrequencyGrid(), DESIGN_ELEMENTS)
    dk, dc = _designs(ev, nd)
    roads = list(WONG_ROADS.values())
    counts = (1, 2, 4, 8, 16) if not args.quick else (1, 4, 16)
    sweeps["speeds (one road each)"] = [
        (n, (lambda n=n: ev.mean_squares(np.linspace(10, 30, n), [road], dk, dc, kernel=KERNEL)), nd * n) for n in counts]
    sweeps["roads (one speed)"] = [
        (n, (lambda n=n: ev.mean_squares([SPEED], roads[:n], dk, dc, kernel=KERNEL)), nd * n)
        for n in range(1, len(roads) + 1)]
    # Batch size.
    big_dk, big_dc = _designs(ev, 10_000)
    sizes = (1, 10, 100, 1000, 10_000) if not args.quick else (1, 100, 1000)
    sweeps["designs per call"] = [
        (n, (lambda n=n: ev.mean_squares([SPEED], [road], big_dk[:n], big_dc[:n], kernel=KERNEL)), n) for n in sizes]

    records = []
    for rnd in range(rounds):
        for sweep, points in sweeps.items():
            for x, fn, work in points:
                t = _timer(fn)
                records.append({"sweep": sweep, "x": x, "round": rnd, "seconds_per_call": t,
                                "design_scenarios": work, "us_per_design_scenario": t / work * 1e6})
    df = pd.DataFrame(records)
    df.to_csv(out / "scaling.csv", index=False, float_format="%.6g")

    cmd = "python studies/benchmark_scaling.py" + (" " + " ".join(sys.argv[1:]) if argv is None and sys.argv[1:] else "")
    lines = ["# Evaluator scaling (compiled scratch-array kernel, `kernel=\"loop\"`)", "",
             f"Command: `{cmd}`. {rounds} round(s); 1-minute load average {load_start[0]:.2f} at the start, "
             f"{os.getloadavg()[0]:.2f} at the end (2 shared cores). Times are CPU time of the timing thread; the "
             "slopes come from points measured side by side. BLAS on one thread. Defaults when not swept: r = 6, "
             "200 frequencies, one scenario, 100 designs per call. Cost model: `truckride.physics.kernel` docstring.", ""]
    slopes = {}
    for sweep in sweeps:
        d = df[df["sweep"] == sweep].groupby("x")
        med = d["seconds_per_call"].median()
        lo, hi = d["seconds_per_call"].min(), d["seconds_per_call"].max()
        per = d["us_per_design_scenario"].median()
        x = med.index.to_numpy(dtype=float)
        slope = _fit(x, med.to_numpy())
        upper = x >= np.median(x)
        slope_hi = _fit(x[upper], med.to_numpy()[upper]) if upper.sum() >= 2 else slope
        slopes[sweep] = (slope, slope_hi)
        lines += [f"## Time against {sweep}", "",
                  f"Fitted log-log slope of the time per call: **{slope:.2f}** over the whole range, "
                  f"{slope_hi:.2f} over its upper half.", "",
                  "| x | CPU ms per call, median | range (ms) | CPU us per design-scenario |", "|---:|---:|---:|---:|"]
        for xv in med.index:
            lines.append(f"| {xv} | {med[xv] * 1e3:.3f} | {lo[xv] * 1e3:.3f}-{hi[xv] * 1e3:.3f} | {per[xv]:.1f} |")
        lines.append("")
    r_flops = {r: kernel.flop_count(r, 200) for r in (1, 6, 20)}
    lines += ["## Reading", "",
              "* Frequencies, speeds and designs enter linearly (slopes near 1 above a fixed cost per call).",
              f"* Design elements: the flop count grows from {r_flops[1] / 1e3:.0f} kflop (r = 1) through "
              f"{r_flops[6] / 1e3:.0f} (r = 6) to {r_flops[20] / 1e3:.0f} (r = 20) per design-scenario "
              f"(`truckride.physics.kernel.flop_count`: log-log slope {_fit([1, 6, 20], list(r_flops.values())):.2f}); "
              "the E y product (8 n_out r flops per frequency) dominates while r^2 < 3 n_out (r < 8 for "
              "24 outputs), the LU's 8 r^3 / 3 beyond; lane-by-lane row exchanges, where a frequency needs "
              "one, add time of order r^3 that the flop count leaves out.",
              f"* Up to r = {kernel.SPECIALISED_MAX} every r has a kernel of its own (`kernel.get(r)`, r a "
              "compile-time constant, so each output's sum over the design elements stays in registers); "
              f"above it one kernel reads r at run time. The step between r = {kernel.SPECIALISED_MAX} and "
              f"{kernel.SPECIALISED_MAX + 1} in the table is that switch.",
              "* Extra roads at the same speed cost only the weighted sums over frequency.", ""]
    (out / "scaling.md").write_text("\n".join(lines))
    write_json(out / "scaling.provenance.json", provenance(
        {"rounds": rounds, "quick": args.quick, "slopes": slopes, "loadavg_start": list(load_start),
         "loadavg_end": list(os.getloadavg())}, time.perf_counter() - t_start))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
