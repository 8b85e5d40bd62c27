"""Benchmark global sensitivity and the robust NLP, each beside its baseline in one run.

Writes ``results/benchmarks/uq.md`` and ``uq.json``:

* Sobol' indices of the 12 default design parameters (stiffness and damping of seat, cab
  mounts, fifth wheel and component mounts, uniform +-20 %) at N = 1024 base points:
  N (d + 2) = 14,336 evaluations through the batched evaluator (``evaluate_batch``), wall
  time; beside it, the same outputs of a few samples one vehicle at a time (the path
  masses and tyres take), per evaluation.
* The robust NLP over 32 samples (payload, driver, tyre and axle-damper spread; mean seat
  a_w, every constraint on every sample) against the nominal NLP from the same start:
  build time, wall time and IPOPT iterations.

Usage: ``python studies/benchmark_uq.py [--quick] [--out DIR]``; ``--quick`` (N = 64, 4
samples) writes under ``results/_scratch/benchmarks`` unless ``--out`` is given.
"""
from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from truckride.problem.design import DesignProblem  # noqa: E402
from truckride.search.nlp import optimise  # noqa: E402
from truckride.provenance import provenance, write_json  # noqa: E402
from truckride.search.robust import optimise_robust  # noqa: E402
from truckride.problem.sensitivity import VehicleFunction, analyse  # noqa: E402
from truckride.problem.uncertainty import Distribution, Uncertainty  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=None)
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    out = Path(args.out or ("results/_scratch/benchmarks" if args.quick else "results/benchmarks"))
    out.mkdir(parents=True, exist_ok=True)
    n_base = 64 if args.quick else 1024
    n_samples = 4 if args.quick else 32
    load0 = os.getloadavg()[0]

    # The linear model, comparable with earlier runs of this benchmark (rate_laws="equivalent"
    # solves a fixed point per sample and scenario: truckride.physics.equivalent).
    problem = DesignProblem(rate_laws="linear")
    dists = [Distribution(n, "uniform", {"lower": 0.8, "upper": 1.2}, relative=True) for n in problem.names]
    t0 = time.perf_counter()
    f = VehicleFunction(problem, problem.baseline(), dists)
    setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = analyse(f, dists, n_base=n_base, morris_trajectories=None)
    t_sobol = time.perf_counter() - t0
    f2 = VehicleFunction(problem, problem.baseline(), dists, n_jobs=2)
    t0 = time.perf_counter()
    res2 = analyse(f2, dists, n_base=n_base, morris_trajectories=None)
    t_sobol2 = time.perf_counter() - t0
    same = float((res2.sobol[["S1", "ST"]] - res.sobol[["S1", "ST"]]).abs().max().max())
    slow = VehicleFunction(problem, problem.baseline(), dists, force_per_vehicle=True)
    U = np.random.default_rng(0).random((8, len(dists)))
    t0 = time.perf_counter()
    slow(U)
    per_vehicle = (time.perf_counter() - t0) / len(U)
    n_eval = res.info["n_evaluations"]

    unc = Uncertainty((
        Distribution("trailer_frame.mass", "triangular", {"lower": 0.8, "mode": 1.0, "upper": 1.0}, relative=True,
                     load_cases=("laden",)),
        Distribution("seat.mass", "normal", {"mean": 100.0, "std": 15.0}, bounds=(60.0, 140.0)),
        Distribution("steer.tire_stiffness", "uniform", {"lower": 0.9, "upper": 1.1}, relative=True),
        Distribution("drive-1.suspension_damping", "triangular", {"lower": 0.7, "mode": 1.0, "upper": 1.0},
                     relative=True)), n_samples=n_samples)
    start = problem.baseline()
    t0 = time.perf_counter()
    nom = optimise(problem, starts=[start])
    t_nom = time.perf_counter() - t0
    t0 = time.perf_counter()
    rob = optimise_robust(problem, unc, starts=[start])
    t_rob = time.perf_counter() - t0

    figures = {
        "sobol": {"parameters": len(dists), "n_base": n_base, "evaluations": n_eval, "wall_time_s": t_sobol,
                  "setup_s": setup, "per_evaluation_ms": 1e3 * res.info["sobol_eval_time_s"] / n_eval,
                  "per_vehicle_evaluation_ms": 1e3 * per_vehicle, "path": "batched" if f.batched else "per vehicle",
                  "explains_90_aw_seat": res.explaining("aw.seat"), "wall_time_2_workers_s": t_sobol2,
                  "max_index_difference_2_workers": same},
        "robust": {"n_samples": n_samples, "wall_time_s": t_rob, "build_time_s": rob.build_time_s,
                   "iterations": rob.iterations, "status": rob.status, "statistic": rob.statistic,
                   "success": rob.success, "satisfied_fraction": rob.satisfied_fraction},
        "nominal": {"wall_time_s": t_nom, "iterations": nom.iterations, "status": nom.status,
                    "objective": nom.best.objective, "build_time_s": nom.info["build_time_s"]},
        "loadavg_start": load0, "quick": args.quick,
    }
    write_json(out / "uq.json", {**figures, "provenance": provenance()})
    s, r, n = figures["sobol"], figures["robust"], figures["nominal"]
    lines = [
        "# Sensitivity and robust-NLP benchmark", "",
        f"Command: `python studies/benchmark_uq.py{' --quick' if args.quick else ''}`; load average at start "
        f"{load0:.2f} (2 cores shared with other work, so the figures are upper bounds); BLAS on one "
        f"thread. The 12 parameters are the default design's rates, uniform +-20 %; outputs seat a_w and "
        f"the active margins.", "",
        "| what | figure |", "|---|---|",
        f"| Sobol' indices, {s['parameters']} parameters, N = {n_base} ({n_eval} evaluations, batched) | "
        f"{s['wall_time_s']:.1f} s wall, one process ({s['per_evaluation_ms']:.3f} ms per evaluation) |",
        f"| the same with 2 workers (joblib) | {t_sobol2:.1f} s wall, {s['wall_time_s'] / t_sobol2:.2f}x; "
        f"indices equal to {same:.0e} |",
        f"| the same evaluations one vehicle at a time (masses, positions, tyres) | {s['per_vehicle_evaluation_ms']:.0f} ms "
        f"per evaluation, {s['per_vehicle_evaluation_ms'] / s['per_evaluation_ms']:.0f}x the batched |",
        f"| nominal NLP, one start from the baseline | {n['wall_time_s']:.1f} s, {n['iterations']} iterations, {n['status']} |",
        f"| robust NLP, {n_samples} samples, same start | {r['wall_time_s']:.1f} s ({r['build_time_s']:.1f} s build), "
        f"{r['iterations']} iterations, {r['status']}; {r['wall_time_s'] / n['wall_time_s']:.1f}x the nominal |",
        "", f"Seat a_w: >= 90 % of the variance from {', '.join(s['explains_90_aw_seat'])}.",
    ]
    (out / "uq.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
