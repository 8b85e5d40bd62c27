"""Benchmark the ride evaluator against a naive loop and python-control, side by side.

Writes ``results/benchmarks/evaluator.md``, ``evaluator.csv`` (one row per path and round)
and ``evaluator.provenance.json``. Paths, all on the reference vehicle, one road, one speed,
the default grid (200 frequencies), all 24 outputs:

* ``naive``: a Python loop solving the 17 x 17 complex system at each frequency (baseline);
* ``control``: python-control's frequency response of the same model in state-space form
  (34 states, 5 road inputs), then the axle delays and output rows (optional: needs
  ``pip install 'truckride[benchmark]'``);
* ``direct``: one batched 17 x 17 solve over all frequencies (``response.direct_transfer``);
* ``ride``: the top-level ``truckride.ride`` including the model build;
* ``evaluator`` / ``evaluator-numpy``: ``RideEvaluator.mean_squares`` for one design (Woodbury
  update, r = 6 design elements), compiled kernel and NumPy reference;
* ``batch`` / ``batch-numpy``: the same for 1,000 designs in one call, time per design;
* ``evaluator-loop`` / ``batch-loop``: the same with ``kernel="loop"`` (the scratch-array kernel
  of ``truckride.physics.kernel``, against the default unrolled one);
* ``batch-4``: 1,000 designs on four scenarios sharing two speeds, time per design-scenario.

Every path is timed once per round, the rounds alternate, and ratios are taken within a round,
so a load change on the shared machine hits all paths alike; the table gives the median and the
range over rounds of the CPU time of the timing thread (``time.thread_time``: on a shared
machine wall time also counts the waits for a core), with the wall-time median beside it. Each path's flops come from ``truckride.physics.kernel.flop_count`` (the kernel's own
count) for the evaluator rows, and the issue's limit of 25-50 us per design-scenario (about
250 kflop in compiled code) is set beside them, with the rate a one-thread BLAS dgemm reaches in
the same rounds as the machine's reachable flop rate. BLAS is pinned to one thread: per-core
figures.

Usage: ``python studies/benchmark_evaluator.py [--quick] [--rounds N] [--out DIR]``; ``--quick``
writes under ``results/_scratch/benchmarks`` unless ``--out`` is given.
"""
from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from truckride.physics import kernel  # noqa: E402
from truckride.physics.model import RideModel  # noqa: E402
from truckride.provenance import provenance, write_json  # noqa: E402
from truckride.physics.response import (FrequencyGrid, RideEvaluator, _output_operator, axle_delays,  # noqa: E402
                                        direct_transfer, naive_transfer, output_specs, ride)
from truckride.physics.road import get_road  # noqa: E402
from truckride.physics.vehicle import Vehicle  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DESIGN_ELEMENTS = ("seat", "cab.front_mount", "cab.rear_mount", "fifth_wheel",
                   "component-1.mount", "component-2.mount")
SPEED = 60 / 3.6
ROAD = "rough-runway"
#: Four scenarios sharing two speeds, as the default study has: each speed's factorisation
#: serves its roads, so the cost per design-scenario is lower than with one scenario.
SCENARIO_SPEEDS_KMH = (60.0, 90.0)
SCENARIO_ROADS = ("rough-runway", "iso8608-C")
#: Goals of the evaluator (per design-scenario, one core).
GOAL_BATCH_S, GOAL_SINGLE_S = 50e-6, 0.1e-3
#: The limit estimated from the flop count: 25-50 us per design-scenario in compiled code.
LIMIT_S = (25e-6, 50e-6)
#: Reference for the reachable flop rate: a one-thread BLAS matrix product of this order.
DGEMM_N = 400
DGEMM_PATH = f"dgemm-{DGEMM_N}"


def control_transfer_factory(model: RideModel, specs):
    """H_y(f) through python-control, or None if it is not installed.

    M x'' + C x' + K x = B u + A u' in first-order form with v = x' - M^-1 A u (so that u'
    drops out): x' = v + M^-1 A u, v' = M^-1 (-K x - C v + (B - C M^-1 A) u), output x. The
    state-space frequency response X/u (17 x 5 per frequency) is then combined with the axle
    delays b_i = exp(-s T_i) and the output rows exactly as in ``direct_transfer``.
    """
    try:
        import control
    except ImportError:
        return None
    n = model.M.shape[0]
    Minv = np.linalg.inv(model.M)
    MA = Minv @ model.A
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ model.K, -Minv @ model.C]])
    b = np.vstack([MA, Minv @ (model.B - model.C @ MA)])
    c = np.hstack([np.eye(n), np.zeros((n, n))])
    sys_ = control.ss(a, b, c, np.zeros((n, model.B.shape[1])))

    def transfer(f, speed):
        w = 2 * np.pi * np.asarray(f, dtype=float)
        s = 1j * w
        resp = sys_.frequency_response(w, squeeze=False)
        data = resp.frdata if hasattr(resp, "frdata") else resp.fresp  # fresp before control 0.10.2
        G = np.moveaxis(data, -1, 0)                                    # (nf, 17, 5)
        bdel = np.exp(-s[:, None] * axle_delays(model, speed)[None])    # (nf, 5)
        X = np.einsum("fij,fj->fi", G, bdel)
        ox, ou = _output_operator(specs, s)
        return np.einsum("foi,fi->fo", ox, X) + np.einsum("foi,fi->fo", ou, bdel)

    return transfer, control.__version__


def _time(fn, inner: int) -> tuple[float, float]:
    """Wall and CPU time (of this thread: BLAS and the kernel run on it alone) per call."""
    t0, c0 = time.perf_counter(), time.thread_time()
    for _ in range(inner):
        fn()
    return (time.perf_counter() - t0) / inner, (time.thread_time() - c0) / inner


def default_out(quick: bool) -> Path:
    """The results folder: ``results/<name>``, or under ``results/_scratch/`` for ``--quick``, so
    that a quick run never overwrites the committed results."""
    return ROOT / "results" / ("_scratch" if quick else "") / "benchmarks"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None,
                        help="output folder (default results/benchmarks; --quick: results/_scratch/benchmarks)")
    parser.add_argument("--quick", action="store_true", help="3 rounds and a batch of 100")
    parser.add_argument("--rounds", type=int, default=None, help="rounds of all paths (default 15)")
    args = parser.parse_args(argv)
    out = args.out or default_out(args.quick)
    out.mkdir(parents=True, exist_ok=True)
    rounds = args.rounds or (3 if args.quick else 15)
    n_batch = 100 if args.quick else 1000
    t_start = time.perf_counter()
    load_start = os.getloadavg()

    model = RideModel(Vehicle.reference())
    grid = FrequencyGrid()
    road = get_road(ROAD)
    specs = output_specs(model)
    ev = RideEvaluator(model, grid, DESIGN_ELEMENTS)
    rng = np.random.default_rng(0)
    k = ev.k0 * np.exp(rng.uniform(np.log(0.25), np.log(4), (n_batch, len(DESIGN_ELEMENTS))))
    c = ev.c0 * np.exp(rng.uniform(np.log(0.25), np.log(4), (n_batch, len(DESIGN_ELEMENTS))))
    dk, dc = ev.absolute_to_delta(k, c)
    scenario_speeds = [v / 3.6 for v in SCENARIO_SPEEDS_KMH]
    scenario_roads = [get_road(name) for name in SCENARIO_ROADS]
    ctl = control_transfer_factory(model, specs)
    compiled = kernel.available()

    # The paths agree before they are timed.
    H_naive = naive_transfer(model, grid.f, SPEED, specs)
    scale = np.abs(H_naive).max()
    agreement = {"direct": float(np.abs(direct_transfer(model, grid.f, SPEED, specs) - H_naive).max() / scale),
                 "evaluator": float(np.abs(ev.transfer([SPEED])[0, 0] - H_naive).max() / scale)}
    if ctl is not None:
        agreement["control"] = float(np.abs(ctl[0](grid.f, SPEED) - H_naive).max() / scale)
    if compiled:
        b = ev.mean_squares([SPEED], [road], dk, dc, kernel="numpy")
        for name in ("compiled", "loop"):
            a = ev.mean_squares([SPEED], [road], dk, dc, kernel=name)
            agreement[f"{name} vs numpy mean squares"] = float(max(np.max(np.abs(x / y - 1)) for x, y in zip(a, b)))

    paths = [("naive", "per-frequency 17x17 solve loop (baseline)", 1, 1,
              lambda: naive_transfer(model, grid.f, SPEED, specs), 2)]
    if ctl is not None:
        paths.append(("control", f"python-control {ctl[1]} state-space frequency response + delays", 1, 1,
                      lambda: ctl[0](grid.f, SPEED), 2))
    paths += [
        ("direct", "batched 17x17 solve", 1, 1, lambda: direct_transfer(model, grid.f, SPEED, specs), 5),
        ("ride", "truckride.ride incl. model build", 1, 1, lambda: ride(model.vehicle, road, 60.0, grid), 5),
    ]
    if compiled:
        paths.append(("evaluator", "RideEvaluator, one design, compiled kernel", 1, 1,
                      lambda: ev.mean_squares([SPEED], [road], dk[:1], dc[:1], kernel="compiled"), 50))
    paths.append(("evaluator-numpy", "RideEvaluator, one design, NumPy reference", 1, 1,
                  lambda: ev.mean_squares([SPEED], [road], dk[:1], dc[:1], kernel="numpy"), 10))
    if compiled:
        paths.append(("evaluator-loop", "RideEvaluator, one design, scratch-array kernel", 1, 1,
                      lambda: ev.mean_squares([SPEED], [road], dk[:1], dc[:1], kernel="loop"), 50))
        paths.append(("batch", f"RideEvaluator, {n_batch} designs in one call, compiled, per design", n_batch, 1,
                      lambda: ev.mean_squares([SPEED], [road], dk, dc, kernel="compiled"), 1))
        paths.append(("batch-loop", f"RideEvaluator, {n_batch} designs in one call, scratch-array kernel, per design",
                      n_batch, 1, lambda: ev.mean_squares([SPEED], [road], dk, dc, kernel="loop"), 1))
        paths.append(("batch-4", f"RideEvaluator, {n_batch} designs x 4 scenarios ({' and '.join(SCENARIO_ROADS)} at "
                      f"{' and '.join(f'{v:g}' for v in SCENARIO_SPEEDS_KMH)} km/h, one call), compiled, per design-scenario",
                      4 * n_batch, 1, lambda: ev.mean_squares(scenario_speeds, scenario_roads, dk, dc), 1))
    paths.append(("batch-numpy", f"RideEvaluator, {n_batch} designs in one call, NumPy, per design", n_batch, 1,
                  lambda: ev.mean_squares([SPEED], [road], dk, dc, kernel="numpy"), 1))
    for p in paths:               # warm up: compilation, caches, imports
        p[4]()
    # The machine's reachable arithmetic rate, measured in the same rounds: one-thread dgemm.
    ga, gb = rng.random((DGEMM_N, DGEMM_N)), rng.random((DGEMM_N, DGEMM_N))
    ga @ gb

    records = []
    for rnd in range(rounds):
        for name, what, per, _, fn, inner in paths:
            wall, cpu = _time(fn, inner)
            records.append({"round": rnd, "path": name, "seconds": wall / per, "cpu_seconds": cpu / per,
                            "load1": os.getloadavg()[0]})
        wall, cpu = _time(lambda: ga @ gb, 5)
        records.append({"round": rnd, "path": DGEMM_PATH, "seconds": wall, "cpu_seconds": cpu,
                        "load1": os.getloadavg()[0]})
    tracemalloc.start()
    ev.mean_squares([SPEED], [road], dk, dc)
    peak_mb = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()

    df = pd.DataFrame(records)
    naive = df[df["path"] == "naive"].set_index("round")["cpu_seconds"]
    df["speedup_vs_naive"] = df["round"].map(naive) / df["cpu_seconds"]
    df.to_csv(out / "evaluator.csv", index=False, float_format="%.6g")
    flops = kernel.flop_count(len(DESIGN_ELEMENTS), grid.n, 1, len(specs), 1, len(ev.acceleration_labels))
    summary = {}
    for name, what, *_ in paths:
        d = df[df["path"] == name]
        summary[name] = {"what": what, "median_s": d["cpu_seconds"].median(), "min_s": d["cpu_seconds"].min(),
                         "max_s": d["cpu_seconds"].max(), "wall_s": d["seconds"].median(), "speedup": d["speedup_vs_naive"].median(),
                         "speedup_min": d["speedup_vs_naive"].min(), "speedup_max": d["speedup_vs_naive"].max()}

    cmd = "python studies/benchmark_evaluator.py" + (" " + " ".join(sys.argv[1:]) if argv is None and sys.argv[1:] else "")
    lines = [
        "# Evaluator benchmark", "",
        f"Command: `{cmd}`. Reference vehicle, {ROAD} at 60 km/h, default grid ({grid.n} frequencies, "
        f"{grid.f_min:g}-{grid.f_max:g} Hz), {len(specs)} outputs (accelerations, strokes, tyre forces), "
        f"r = {len(DESIGN_ELEMENTS)} design elements; BLAS on one thread. {rounds} rounds, every path once "
        f"per round; 1-minute load average {load_start[0]:.2f} at the start, {os.getloadavg()[0]:.2f} at the "
        "end (2 cores, shared). Times are CPU time of the timing thread (`time.thread_time`), which "
        "waiting for a core does not inflate; wall time beside it. Ratios are taken within a round.",
        "",
        "| path | what | CPU median (ms) | CPU range (ms) | wall median (ms) | speed-up vs naive, median (range) |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for name, s in summary.items():
        lines.append(f"| {name} | {s['what']} | {s['median_s'] * 1e3:.4f} | {s['min_s'] * 1e3:.4f}-"
                     f"{s['max_s'] * 1e3:.4f} | {s['wall_s'] * 1e3:.4f} | "
                     f"{s['speedup']:.1f}x ({s['speedup_min']:.1f}-{s['speedup_max']:.1f}) |")
    ok = lambda flag: "met" if flag else "NOT met"  # noqa: E731
    gemm = df[df["path"] == DGEMM_PATH].set_index("round")["cpu_seconds"]
    gemm_rate = 2 * DGEMM_N**3 / gemm
    if compiled:
        def share(path):
            t = df[df["path"] == path].set_index("round")["cpu_seconds"]
            return (flops / t) / gemm_rate
        batch_share, single_share = share("batch"), share("evaluator")
    lines += ["", "## Against the goals and the flop-count limit", ""]
    if compiled:
        single, batch = summary["evaluator"]["median_s"], summary["batch"]["median_s"]
        batch4 = summary["batch-4"]["median_s"]

        def ratio(a, b):
            """Median over rounds of b's time over a's: a's speed-up on b."""
            t = df.pivot(index="round", columns="path", values="cpu_seconds")
            return (t[b] / t[a]).median()
        lines += [
            f"* One design: {single * 1e3:.4f} ms CPU, {summary['evaluator']['wall_s'] * 1e3:.4f} ms wall (goal <= {GOAL_SINGLE_S * 1e3:g} ms: {ok(single <= GOAL_SINGLE_S)}, {single / GOAL_SINGLE_S:.2f}x the goal), "
            f"{summary['evaluator']['speedup']:.0f}x the naive loop, "
            + (f"{ratio('evaluator', 'control'):.0f}x python-control's frequency response, " if "control" in summary else "")
            + f"{summary['evaluator-numpy']['median_s'] / single:.1f}x the NumPy reference path.",
            f"* Batch of {n_batch}: {batch * 1e6:.1f} us CPU per design-scenario, "
            f"{summary['batch']['wall_s'] * 1e6:.1f} us wall (goal <= {GOAL_BATCH_S * 1e6:g} us: "
            f"{ok(batch <= GOAL_BATCH_S)}, {batch / GOAL_BATCH_S:.2f}x the goal), {summary['batch-numpy']['median_s'] / batch:.1f}x the NumPy reference "
            f"path; peak traced memory {peak_mb:.1f} MiB.",
            f"* Four scenarios on two speeds (the default study's shape), batch of {n_batch}: {batch4 * 1e6:.1f} us CPU "
            f"per design-scenario (goal <= {GOAL_BATCH_S * 1e6:g} us: {ok(batch4 <= GOAL_BATCH_S)}): each speed's "
            "factorisation serves its roads.",
            f"* Unrolled against scratch-array kernel (`truckride.physics.kernel_unrolled` against "
            f"`truckride.physics.kernel`, median of the ratios within a round): {ratio('batch', 'batch-loop'):.2f}x in "
            f"the batch, {ratio('evaluator', 'evaluator-loop'):.2f}x for one design.",
            f"* Flops: the kernel does {flops / 1e3:.0f} kflop per design-scenario (`truckride.physics.kernel.flop_count`; "
            "the issue's 250 kflop counted the solve and E y only), so the batch runs at "
            f"{flops / batch / 1e9:.1f} GFlop/s and the single design at {flops / single / 1e9:.1f} GFlop/s. The "
            f"issue's limit of {LIMIT_S[0] * 1e6:.0f}-{LIMIT_S[1] * 1e6:.0f} us per design-scenario (5-10 GFlop/s on "
            f"250 kflop) puts the batch at {batch / LIMIT_S[1]:.2f}-{batch / LIMIT_S[0]:.2f} times the limit.",
            f"* Reachable rate: a one-thread BLAS dgemm of order {DGEMM_N}, timed in the same rounds, ran at "
            f"{gemm_rate.median() / 1e9:.1f} GFlop/s (median; {gemm_rate.min() / 1e9:.1f}-{gemm_rate.max() / 1e9:.1f}). "
            f"Within a round the batch kernel reached {batch_share.median() * 100:.0f} % of it and the single design "
            f"{single_share.median() * 100:.0f} %. The factorisation now keeps its entries in registers "
            "(`truckride.physics.kernel_unrolled`); what remains is mostly H = Y0 - E y, about one load per "
            f"multiply-add. Meeting the batch goal needs {flops / GOAL_BATCH_S / 1e9:.1f} GFlop/s, "
            f"{flops / GOAL_BATCH_S / gemm_rate.median() * 100:.0f} % of the dgemm rate.",
        ]
    else:
        lines.append("* numba is not installed: only the NumPy reference path was measured.")
    if ctl is None:
        lines.append("* python-control is not installed (`pip install 'truckride[benchmark]'`): no `control` row.")
    lines += ["", "Agreement (max relative difference, before timing): "
              + "; ".join(f"{k} {v:.1e}" for k, v in agreement.items()) + ".", ""]
    (out / "evaluator.md").write_text("\n".join(lines))
    write_json(out / "evaluator.provenance.json", provenance(
        {"road": ROAD, "speed_kmh": 60, "n_batch": n_batch, "rounds": rounds, "compiled": compiled,
         "control": None if ctl is None else ctl[1], "loadavg_start": list(load_start),
         "loadavg_end": list(os.getloadavg())}, time.perf_counter() - t_start))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
