"""The ``truckride`` command.

Subcommands: ``statics``, ``modes``, ``parameters``, ``evaluate``, ``study run``, ``report``
and ``demo``.
Bad input ends with a one-line message and exit status 2, never a traceback; a study that
finds no feasible design exits with status 3.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import pandas as pd

from truckride.errors import ParameterError, TruckrideError

DEFAULT_STUDY = "studies/default_study.toml"


def _vehicle(args):
    from truckride.vehicle import Vehicle
    if args.vehicle in (None, "reference"):
        return Vehicle.reference()
    if args.vehicle == "unladen":
        return Vehicle.unladen()
    return Vehicle.from_toml(args.vehicle)


def _print_table(df: pd.DataFrame, floatfmt: str = "{:.4g}") -> None:
    with pd.option_context("display.width", 200, "display.max_columns", 30, "display.max_rows", 200):
        print(df.to_string(float_format=lambda v: floatfmt.format(v)))


def _load_cases(args) -> dict:
    """Load cases for ``statics``: ``--load-case NAME=FILE`` (the first is the reference state),
    else the ``--vehicle`` alone, else the embedded laden reference and its unladen variant."""
    from truckride.vehicle import Vehicle
    if args.load_case:
        out = {}
        for spec in args.load_case:
            name, sep, path = spec.partition("=")
            if not sep or not name or not path:
                raise ParameterError("--load-case", spec, "must be NAME=FILE (or NAME=reference / NAME=unladen)")
            out[name] = (Vehicle.reference() if path == "reference" else Vehicle.unladen() if path == "unladen"
                         else Vehicle.from_toml(path))
        return out
    if args.vehicle is not None:
        return {Path(args.vehicle).stem if args.vehicle not in ("reference", "unladen") else args.vehicle:
                _vehicle(args)}
    return {"laden": Vehicle.reference(), "unladen": Vehicle.unladen()}


def cmd_statics(args) -> int:
    from truckride.limits import axle_load_margins, limit_set
    from truckride.model import RideModel
    cases = _load_cases(args)
    reference = RideModel(next(iter(cases.values())))
    results = {}
    for name, vehicle in cases.items():
        s = RideModel(vehicle).statics(reference=reference)
        limits = limit_set(args.limits).for_vehicle(vehicle)
        results[name] = (s, limits, axle_load_margins(s.axle_loads, limits))
    if args.json:
        out = {}
        for name, (s, limits, margins) in results.items():
            out[name] = {**s.to_dict(), "limits": limits.name,
                         "axle_load_margins": margins.reset_index().to_dict(orient="records")}
        first = next(iter(out.values()))
        # The reference state's figures at the top level, every load case under "load_cases".
        print(json.dumps({**first, "reference_state": next(iter(out)), "load_cases": out}, indent=2, default=float))
        return 0
    ref_name = next(iter(results))
    for name, (s, limits, margins) in results.items():
        what = "reference state: every element at its design position" if name == ref_name else \
            f"offsets and heights against the reference state '{ref_name}'"
        print(f"=== Load case {name} ({what})")
        print(f"Total mass {s.total_mass:.1f} kg, kingpin load {s.kingpin_load_N / 1e3:.2f} kN\n")
        print("Static axle loads")
        _print_table(s.axle_loads)
        print(f"\nAxle-load margins against {limits.name} ({limits.source})")
        _print_table(margins[["load_kg", "limit_kg", "margin_kg", "satisfied"]])
        print("\nRide heights above the road (m)")
        _print_table(s.heights.to_frame())
        print("\nPitch (degrees, nose-up positive): trailer deck against the road, cab against the tractor frame")
        _print_table(s.angles.to_frame(), "{:.3f}")
        print("\nStatic element forces (compression positive), offsets from the design position and the "
              "travel left to the bump and rebound stops (m)")
        el = s.elements[s.elements["kind"] != "beaming"]
        _print_table(el[["kind", "levelled", "force_N", "offset_m", "bump_travel_m", "rebound_travel_m"]])
        print()
    return 0


def cmd_parameters(args) -> int:
    vehicle = _vehicle(args)
    units = vehicle.units()
    rows = [{"name": n, "value": vehicle.get(n), "unit": units[n]} for n in vehicle.parameter_names()]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print("Dotted parameter names (for Vehicle.replace, design variables and study files)")
    _print_table(pd.DataFrame(rows).set_index("name"), "{:.6g}")
    return 0


def cmd_modes(args) -> int:
    from truckride.model import RideModel
    modes = RideModel(_vehicle(args)).modes()
    cols = ["frequency_hz", "damped_frequency_hz", "damping_ratio", "dominant_dof", "energy_share"]
    if args.json:
        print(modes.reset_index().to_json(orient="records", indent=2))
        return 0
    print("Modes of the 17-DOF model (undamped natural frequency |lambda|/2pi, damping ratio, "
          "DOF with the largest kinetic-energy share)")
    _print_table(modes[cols], "{:.3f}")
    return 0


def _road(args):
    from truckride.road import custom_road, get_road, iso8608
    given = [x is not None for x in (args.road, args.iso8608, args.csp)]
    if sum(given) > 1:
        raise ParameterError("road", "several", "give one of --road, --iso8608 or --csp/--waviness")
    if args.csp is not None or args.waviness is not None:
        if args.csp is None or args.waviness is None:
            raise ParameterError("--csp/--waviness", (args.csp, args.waviness), "give both")
        return custom_road(args.csp, args.waviness)
    if args.iso8608 is not None:
        return iso8608(args.iso8608)
    return get_road(args.road or "smooth-highway")


def cmd_evaluate(args) -> int:
    from truckride.response import ride
    result = ride(_vehicle(args), _road(args), args.speed)
    summary = result.summary()
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    road = summary["road"]
    print(f"Road {road['name']} (Csp {road['csp']:.3g}, N {road['waviness']:g}) at {args.speed:g} km/h, "
          f"{result.grid.f_min:g}-{result.grid.f_max:g} Hz\n")
    acc = pd.DataFrame(summary["acceleration"]).T
    print("Vertical acceleration: ISO 2631-1 Wk-weighted a_w and unweighted RMS")
    _print_table(acc)
    print("\nStroke RMS (m)")
    _print_table(pd.Series(summary["stroke_rms_m"], name="rms_m").to_frame())
    print("\nDynamic tyre force")
    _print_table(pd.DataFrame(summary["tyre_force"]).T)
    return 0


def cmd_study_run(args) -> int:
    from truckride.study import run_study
    result = run_study(args.file, out_dir=args.out, quick=args.quick, progress=not args.no_progress)
    print(f"report: {result.report_html}")
    print(f"summary: {result.report_md}")
    if not result.feasible:
        m = result.chosen["metrics"]
        print(f"truckride: no feasible design exists within the study's limits and bounds: the least "
              f"infeasible ({result.chosen['source']}) misses {m['binding']} by {-m['min_margin']:.3g} of "
              f"its limit (see the report)", file=sys.stderr)
        return 3
    return 0


def cmd_report(args) -> int:
    from truckride.report import write_report
    html, md = write_report(args.dir)
    print(f"report: {html}")
    print(f"summary: {md}")
    return 0


def cmd_demo(args) -> int:
    study = Path(args.study)
    if not study.is_file():
        raise ParameterError("study", str(study), "no such study file (run from the repository root)")
    args.file, args.out = str(study), args.out
    return cmd_study_run(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="truckride", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    def vehicle_opt(p):
        p.add_argument("--vehicle", metavar="FILE",
                       help="vehicle TOML file, or 'reference' (default) or 'unladen'")
        p.add_argument("--json", action="store_true", help="print JSON instead of tables")

    p = sub.add_parser("statics", help="static axle loads, margins, ride heights, pitch and travel per load case")
    vehicle_opt(p)
    p.add_argument("--load-case", action="append", metavar="NAME=FILE",
                   help="a load case (repeat; the first is the reference state whose design heights the "
                        "file states); default: the embedded laden reference and its unladen variant")
    p.add_argument("--limits", default="us-federal", help="axle-load limit set (us-federal, eu-96-53, ...)")
    p.set_defaults(func=cmd_statics)

    p = sub.add_parser("parameters", help="every dotted parameter name with its value and unit")
    vehicle_opt(p)
    p.set_defaults(func=cmd_parameters)

    p = sub.add_parser("modes", help="natural frequencies, damping ratios and dominant DOFs")
    vehicle_opt(p)
    p.set_defaults(func=cmd_modes)

    p = sub.add_parser("evaluate", help="ride on a random road: a_w, comfort, strokes, tyre forces")
    vehicle_opt(p)
    p.add_argument("--road", help="Wong surface name or iso8608-A..H (default smooth-highway)")
    p.add_argument("--iso8608", metavar="CLASS", help="ISO 8608 class A-H (geometric-mean value)")
    p.add_argument("--csp", type=float, help="road roughness coefficient Csp, m^2/(cycles/m)")
    p.add_argument("--waviness", type=float, help="road waviness N")
    p.add_argument("--speed", type=float, default=60.0, help="speed in km/h (default 60)")
    p.set_defaults(func=cmd_evaluate)

    study = sub.add_parser("study", help="run a study file").add_subparsers(dest="study_command", required=True)
    p = study.add_parser("run", help="run a study TOML: grid, NLP, Pareto fronts and the report")
    p.add_argument("file")
    p.add_argument("--out", help="results folder (default from the study file)")
    p.add_argument("--quick", action="store_true", help="the study's quick settings")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_study_run)

    p = sub.add_parser("report", help="write the HTML and Markdown report of a results folder")
    p.add_argument("dir")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("demo", help="the default end-to-end study on the reference vehicle")
    p.add_argument("--study", default=DEFAULT_STUDY)
    p.add_argument("--out", default=None)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (TruckrideError, ValueError) as exc:
        # ParameterError is a ValueError; other ValueErrors are reported the same way, briefly.
        print(f"truckride: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into head and the like
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print("truckride: interrupted (finished work is kept; rerun to resume)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
