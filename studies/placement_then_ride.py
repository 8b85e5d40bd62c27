"""Place the payload components for legal axle loads, then tune the ride with them placed.

Step 1 (cvxpy, HiGHS): choose the component positions on the trailer deck that maximise the
smallest relative axle-load margin under a limit set (``truckride.search.placement``).
Step 2 (CasADi/IPOPT): with the components where step 1 put them, find the best-comfort seat,
cab-mount, fifth-wheel and component-mount settings (``truckride.search.nlp``).

Writes ``results/placement_then_ride/``: placement margins before and after, the ride optimum
(``best.toml``, ``best.json``), ``summary.md`` and ``provenance.json``.
Usage: ``python studies/placement_then_ride.py [--quick] [--out DIR] [--limits NAME]``.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import pandas as pd

from truckride.problem.design import DesignProblem, default_variables
from truckride.report.contract import comfort_at
from truckride.problem.limits import axle_load_margins, limit_set
from truckride.physics.model import RideModel
from truckride.search.nlp import optimise
from truckride.search.placement import place_components
from truckride.provenance import write_json, write_provenance
from truckride.physics.vehicle import Vehicle
#: half of the 3.0-17.6 m deck, component 2 in the rear half, clear of the kingpin area.
DECK_RANGES = {"component-1": (5.0, 10.0), "component-2": (10.5, 16.5)}
QUICK_VARIABLES = ("seat.stiffness", "seat.damping", "component-1.stiffness", "component-2.stiffness")

ROOT = Path(__file__).resolve().parents[1]


def _margins_table(vehicle: Vehicle, limits) -> pd.DataFrame:
    return axle_load_margins(RideModel(vehicle).statics().axle_loads, limit_set(limits).for_vehicle(vehicle))


def default_out(quick: bool) -> Path:
    """The results folder: ``results/<name>``, or under ``results/_scratch/`` for ``--quick``, so
    that a quick run never overwrites the committed results."""
    return ROOT / "results" / ("_scratch" if quick else "") / "placement_then_ride"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=None, help="output folder (default results/placement_then_ride; "
                        "--quick: results/_scratch/placement_then_ride)")
    parser.add_argument("--limits", default="us-federal")
    parser.add_argument("--quick", action="store_true", help="4 variables, one start (for tests)")
    args = parser.parse_args(argv)
    out = Path(args.out) if args.out else default_out(args.quick)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    laden, unladen = Vehicle.reference(), Vehicle.unladen()
    before = _margins_table(laden, args.limits)
    placed = place_components(laden, ranges=DECK_RANGES, limits=args.limits)
    positions = {f"{name}.x": x for name, x in placed.positions.items()}
    after = placed.margins
    pd.concat({"before": before, "after": after}, axis=1).to_csv(out / "placement_margins.csv")

    load_cases = {"laden": placed.vehicle, "unladen": unladen.replace(positions)}
    names = QUICK_VARIABLES if args.quick else None
    variables = default_variables(placed.vehicle, **({"names": names} if names else {}))
    problem = DesignProblem(variables, load_cases=load_cases)
    result = optimise(problem, n_starts=1 if args.quick else 6, seed=0, max_iter=40 if args.quick else 200)
    result.save(out / "ride")
    baseline = problem.evaluate(problem.baseline())
    best = result.best.metrics

    rows = []
    for loc in ("seat", "cab", "trailer", "component-1", "component-2"):
        rows.append({"location": loc, "baseline_aw": baseline[f"aw.{loc}"], "optimum_aw": best[f"aw.{loc}"],
                     "baseline_comfort": comfort_at(loc, baseline[f"aw.{loc}"]),
                     "optimum_comfort": comfort_at(loc, best[f"aw.{loc}"])})
    comfort = pd.DataFrame(rows)
    comfort.to_csv(out / "comfort.csv", index=False)
    write_json(out / "placement.json", {"status": placed.status, "message": placed.message,
                                        "positions": placed.positions, "min_margin": placed.min_margin,
                                        "limits": placed.limits.name if hasattr(placed.limits, "name") else args.limits})
    lines = [
        "# Component placement, then ride optimisation",
        "",
        f"Limit set `{args.limits}`. Deck ranges: "
        + ", ".join(f"{n} {lo:g}-{hi:g} m" for n, (lo, hi) in DECK_RANGES.items()) + ".",
        "",
        "## Step 1: placement (cvxpy, HiGHS)",
        "",
        f"Status **{placed.status}**: {placed.message}",
        "",
        "| component | before (m) | after (m) |",
        "|---|---|---|",
    ]
    for c in laden.components:
        lines.append(f"| {c.name} | {c.x:.3f} | {placed.positions.get(c.name, c.x):.3f} |")
    lines += ["", "| check | load before (kg) | margin before (kg) | load after (kg) | margin after (kg) |",
              "|---|---|---|---|---|"]
    for check in before.index:
        lines.append(f"| {check} | {before.loc[check, 'load_kg']:.0f} | {before.loc[check, 'margin_kg']:.0f} | "
                     f"{after.loc[check, 'load_kg']:.0f} | {after.loc[check, 'margin_kg']:.0f} |")
    lines += ["", f"Smallest relative margin: {before['relative_margin'].min():.4f} before, "
              f"{placed.min_margin:.4f} after (checked by the model's statics).", "",
              "## Step 2: ride optimisation with the components placed (CasADi/IPOPT)", "",
              f"{result.message}", "",
              f"Objective (seat a_w, scenario-weighted): {baseline['objective']:.4f} -> {result.best.objective:.4f} m/s^2 "
              f"({100 * (result.best.objective / baseline['objective'] - 1):+.1f} %); IPOPT status {result.status}; "
              f"binding: {', '.join(result.binding) or 'none'}.", "",
              "Comfort (ISO 2631-1 Annex C.2.3) is labelled where a person sits, the seat (clause 5.3); "
              "elsewhere a_w is a figure to compare designs by.", "",
              "| location | baseline a_w (m/s^2) | optimum a_w (m/s^2) | baseline comfort | optimum comfort |",
              "|---|---|---|---|---|"]
    for r in comfort.itertuples():
        lines.append(f"| {r.location} | {r.baseline_aw:.4f} | {r.optimum_aw:.4f} | {r.baseline_comfort} | "
                     f"{r.optimum_comfort} |")
    lines += ["", "| parameter | baseline | optimum |", "|---|---|---|"]
    for name, x0 in zip(problem.names, problem.baseline()):
        lines.append(f"| {name} | {x0:.4g} | {result.best.x[name]:.4g} |")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    write_provenance(out, {"limits": args.limits, "deck_ranges": DECK_RANGES, "quick": args.quick,
                           "problem": problem.to_config()}, time.perf_counter() - t0)
    print(f"wrote {out}/summary.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
