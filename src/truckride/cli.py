"""Command line of truckride.

Subcommands: ``statics``, ``modes``, ``parameters``, ``evaluate``, ``simulate``, ``profile``,
``study run|check|init|docs``, ``sensitivity``, ``report`` and ``demo``. Bad input ends with a one-line message and exit status 2, never a
traceback (a study that finds no feasible design exits with status 3); SIGTERM ends a run as Ctrl-C does (finished work kept, workers stopped).

The module imports nothing heavy at the top: loky worker processes re-import the main module
(this one, for the ``truckride`` command) before their parent watchdog starts.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import sys
import warnings
from pathlib import Path

from truckride import __version__
from truckride.errors import ParameterError, TruckrideError

DESCRIPTION = ("truckride: vertical ride comfort of a tractor semi-trailer (17-DOF model, ISO 2631-1) "
               "and the suspension settings that improve it.")
#: The study ``truckride demo`` runs (a study file shipped with the package).
DEMO_STUDY = "default_study"
#: Where ``truckride demo`` writes, relative to the working folder (quick runs beside it: the
#: two configurations differ, and a results folder holds one configuration).
DEMO_OUT = Path("truckride-results") / "default_study"
#: Significant digits of floats in JSON output: 15 (DBL_DIG, the digits any float64 keeps
#: through a decimal round trip), so 60 km/h prints as 60.0, not 60.00000000000001, and no
#: value moves by more than 5e-16 of itself.
JSON_DIGITS = 15


def _rounded(obj):
    """``obj`` with every float rounded to JSON_DIGITS significant digits (NaN/inf as null)."""
    if isinstance(obj, float):
        return float(f"{obj:.{JSON_DIGITS}g}") if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _rounded(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_rounded(v) for v in obj]
    if hasattr(obj, "item") and not isinstance(obj, (str, bytes)):  # numpy scalars
        return _rounded(obj.item())
    return obj


def _print_json(obj) -> None:
    print(json.dumps(_rounded(obj), indent=2, default=str))


def _vehicle(args):
    from truckride.study.plausible import warn_vehicle
    from truckride.physics.vehicle import Vehicle
    from truckride.physics.vehicle import EMBEDDED
    if args.vehicle is None:
        return Vehicle.reference()
    vehicle = Vehicle.load(args.vehicle)
    if args.vehicle not in EMBEDDED:
        warn_vehicle(vehicle, args.vehicle)
    return vehicle


def _print_table(df, floatfmt: str = "{:.4g}") -> None:
    import pandas as pd
    with pd.option_context("display.width", 200, "display.max_columns", 30, "display.max_rows", 200):
        print(df.to_string(float_format=lambda v: floatfmt.format(v)))


def _load_cases(args) -> dict:
    """Load cases for ``statics``: ``--load-case NAME=FILE`` (the first is the reference state),
    else the ``--vehicle`` alone, else the embedded laden reference and its unladen variant."""
    from truckride.physics.vehicle import Vehicle
    if args.load_case:
        out = {}
        for spec in args.load_case:
            name, sep, path = spec.partition("=")
            if not sep or not name or not path:
                raise ParameterError("--load-case", spec, "must be NAME=FILE or NAME=VEHICLE (an embedded "
                                     "vehicle: truckride vehicles lists them)")
            out[name] = Vehicle.load(path)
        return out
    if args.vehicle is not None:
        from truckride.physics.vehicle import EMBEDDED
        return {Path(args.vehicle).stem if args.vehicle not in EMBEDDED else args.vehicle: _vehicle(args)}
    return {"laden": Vehicle.reference(), "unladen": Vehicle.unladen()}


def cmd_statics(args) -> int:
    from truckride.problem.limits import axle_load_margins, limit_set
    from truckride.physics.model import RideModel
    cases = _load_cases(args)
    reference = RideModel(next(iter(cases.values())))
    results = {}
    for name, vehicle in cases.items():
        s = RideModel(vehicle).statics(reference=reference)
        limits = limit_set(args.limits).for_vehicle(vehicle)
        margins = axle_load_margins(s.axle_loads, limits)
        margins["clause"] = [limits.clauses.get(c, limits.source) for c in margins.index]
        results[name] = (s, limits, margins)
    if args.json:
        out = {}
        for name, (s, limits, margins) in results.items():
            out[name] = {**s.to_dict(), "limits": limits.name,
                         "axle_load_margins": margins.reset_index().to_dict(orient="records")}
        first = next(iter(out.values()))
        # The reference state's figures at the top level, every load case under "load_cases".
        _print_json({**first, "reference_state": next(iter(out)), "load_cases": out})
        return 0
    ref_name = next(iter(results))
    for name, (s, limits, margins) in results.items():
        what = "reference state: every element at its design position" if name == ref_name else \
            f"offsets and heights against the reference state '{ref_name}'"
        print(f"=== Load case {name} ({what})")
        print(f"Total mass {s.total_mass:.1f} kg, kingpin load {s.kingpin_load_N / 1e3:.2f} kN\n")
        print("Static axle loads")
        _print_table(s.axle_loads)
        print(f"\nAxle-load margins against {limits.name}, every check with its clause")
        _print_table(margins[["load_kg", "limit_kg", "margin_kg", "satisfied", "clause"]])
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


def cmd_vehicles(args) -> int:
    import pandas as pd
    from truckride.physics.model import RideModel
    from truckride.physics.vehicle import EMBEDDED, Vehicle
    rows = []
    for name, (file, what) in EMBEDDED.items():
        v = Vehicle.embedded(name)
        rows.append({"name": name, "layout": v.layout, "dofs": len(RideModel(v).dofs),
                     "mass_kg": v.total_mass, "description": what, "file": file})
    if args.json:
        _print_json(rows)
        return 0
    print("Embedded vehicles (--vehicle NAME, or a load case's vehicle in a study file)")
    _print_table(pd.DataFrame(rows).set_index("name"), "{:.0f}")
    return 0


def cmd_parameters(args) -> int:
    import pandas as pd
    vehicle = _vehicle(args)
    units = vehicle.units()
    rows = [{"name": n, "value": vehicle.get(n), "unit": units[n]} for n in vehicle.parameter_names()]
    if args.json:
        _print_json(rows)
        return 0
    print("Dotted parameter names (for Vehicle.replace, design variables and study files)")
    _print_table(pd.DataFrame(rows).set_index("name"), "{:.6g}")
    return 0


def cmd_modes(args) -> int:
    from truckride.physics.model import RideModel
    modes = RideModel(_vehicle(args)).modes()
    cols = ["frequency_hz", "damped_frequency_hz", "damping_ratio", "dominant_dof", "energy_share"]
    if args.json:
        _print_json(modes.reset_index().to_dict(orient="records"))
        return 0
    print("Modes of the 17-DOF model (undamped natural frequency |lambda|/2pi, damping ratio, "
          "DOF with the largest kinetic-energy share)")
    _print_table(modes[cols], "{:.3f}")
    return 0


def _road(args):
    from truckride.physics.road import custom_road, get_road, iso8608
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
    import pandas as pd
    from truckride.study.plausible import check_speed
    from truckride.physics.response import ride
    check_speed(args.speed, "--speed")
    result = ride(_vehicle(args), _road(args), args.speed)
    summary = result.summary()
    if args.json:
        _print_json(summary)
        return 0
    road = summary["road"]
    print(f"Road {road['name']} (Csp {road['csp']:.3g}, N {road['waviness']:g}) at {args.speed:g} km/h, "
          f"{result.frequencies.f_min:g}-{result.frequencies.f_max:g} Hz\n")
    acc = pd.DataFrame(summary["acceleration"]).T
    print("Vertical acceleration: ISO 2631-1 Wk-weighted a_w and unweighted RMS")
    _print_table(acc)
    print("\nStroke RMS (m)")
    _print_table(pd.Series(summary["stroke_rms_m"], name="rms_m").to_frame())
    print("\nDynamic tyre force")
    _print_table(pd.DataFrame(summary["tyre_force"]).T)
    return 0


def _event(text: str):
    """``kind:key=value,...`` (e.g. ``half_sine:position=5,height=0.1,length=3.7``) as an Event."""
    from truckride.physics.profiles import Event
    kind, _, rest = text.partition(":")
    spec = {"kind": kind.strip()}
    for item in filter(None, (p.strip() for p in rest.split(","))):
        key, eq, value = item.partition("=")
        try:
            spec[key.strip()] = float(value)
        except ValueError:
            raise ParameterError(f"--event {key.strip()}", value, "a number") from None
        if not eq:
            raise ParameterError("--event", item, "key=value pairs after kind:")
    return Event.from_dict(spec, "--event")


def cmd_simulate(args) -> int:
    import pandas as pd
    from truckride.physics import profiles
    from truckride.physics.nonlinear import simulate_nonlinear
    vehicle = _vehicle(args)
    if args.profile and args.event:
        raise ParameterError("--profile/--event", "both", "give a measured profile or events, not both")
    if args.profile:
        road, what = profiles.read_profile_csv(args.profile), f"profile {args.profile}"
    elif args.event:
        road = profiles.EventRoad([_event(e) for e in args.event], args.length)
        what = f"{len(args.event)} event(s) over {args.length:g} m"
    else:
        psd = _road(args)
        road, what = profiles.synthesised_input(psd, args.length, args.speed, seed=args.seed), \
            f"random road {psd.name} over {args.length:g} m (seed {args.seed})"
    r = simulate_nonlinear(vehicle, road, args.speed, linear=args.linear, tyre_lift_off=not args.linear)
    if args.out:
        from truckride.runlock import to_csv_atomic
        to_csv_atomic(r.signals, args.out)
    rows = {}
    for loc in r.weighted.columns:
        sh = r.shock(loc)
        rows[loc] = {"a_w": sh.a_w, "peak": r.peak(loc), "crest": sh.crest_factor, "VDV": sh.vdv, "MTVV": sh.mtvv,
                     "MTVV/a_w": sh.mtvv_ratio, "VDV ratio": sh.vdv_ratio, "basic method enough": sh.basic_method_sufficient}
    if args.json:
        print(json.dumps({"shock": rows, "impacts": r.impacts().reset_index().to_dict(orient="records"),
                          "loss_of_contact": r.loss_of_contact().to_dict(), "fs": r.fs,
                          "duration_s": r.duration}, indent=2, default=float))
        return 0
    print(f"{'Linear' if args.linear else 'Nonlinear'} model, {what} at {args.speed:g} km/h: "
          f"{r.duration:.4g} s at {r.fs:.4g} Hz\n")
    print("ISO 2631-1 measures (Wk; clause 6.3.3: basic method enough unless MTVV/a_w > 1.5, "
          "VDV ratio > 1.75 or crest > 9)")
    _print_table(pd.DataFrame(rows).T)
    if len(r.impacts()):
        print("\nEnd-stop impacts")
        _print_table(r.impacts())
    print("\nTyre loss-of-contact time fraction")
    _print_table(r.loss_of_contact().to_frame())
    if args.out:
        print(f"\ntime histories: {args.out}")
    return 0


def cmd_profile(args) -> int:
    from truckride.physics.profiles import classify_iso8608, iri, read_profile_csv
    p = read_profile_csv(args.file)
    fit = classify_iso8608(p)
    value = iri(p)
    out = {"length_m": p.length, "spacing_m": p.spacing, "iri_m_per_km": value, "csp": fit.csp,
           "waviness": fit.waviness, "gd_n0": fit.gd_n0, "iso8608_class": fit.road_class,
           "gd_n0_w2": fit.gd_n0_w2, "iso8608_class_w2": fit.class_w2, "fit_band": list(fit.band)}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"Profile {args.file}: {p.length:.6g} m at {p.spacing:.4g} m spacing")
    print(f"IRI (ASTM E1926 Golden Car, 80 km/h): {value:.3f} m/km")
    print(f"Welch PSD fit over {fit.band[0]:.3g}-{fit.band[1]:.3g} cycles/m: Csp {fit.csp:.4g} m^2/(cycles/m), "
          f"N {fit.waviness:.3f}; Gd(0.1) {fit.gd_n0:.4g} m^3, ISO 8608 class {fit.road_class} "
          f"(with w = 2: {fit.gd_n0_w2:.4g} m^3, class {fit.class_w2})")
    return 0


def _fmt_s(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def _check_study(path, quick: bool):
    """Load, validate and plan a study; returns (plan, estimate, rates)."""
    from truckride.study.runner import build_problem, estimate, load_study, measure_rates, plan
    cfg, base = load_study(path, quick)
    problem = build_problem(cfg, base)
    p = plan(cfg, problem, quick)
    rates = measure_rates(problem, nlp=p["nlp_starts"] > 0)
    return cfg, p, estimate(p, rates), rates


def _over_thresholds(est: dict) -> list[str]:
    """What makes a study one to confirm: its run time, its disk use, both or neither."""
    from truckride.study.runner import CONFIRM_ABOVE_BYTES, CONFIRM_ABOVE_S
    over = []
    if est["total_s"] > CONFIRM_ABOVE_S:
        over.append(f"{_fmt_s(est['total_s'])} on this machine (over the {_fmt_s(CONFIRM_ABOVE_S)} a study may "
                    "take unasked)")
    if est["grid_bytes"] > CONFIRM_ABOVE_BYTES:
        over.append(f"{est['grid_bytes'] / 1e9:.1f} GB of grid files (over the {CONFIRM_ABOVE_BYTES / 1e9:.0f} GB "
                    "a study may write unasked)")
    return over


def _confirm(path, quick: bool, yes: bool) -> None:
    if yes:
        return
    _, p, est, _ = _check_study(path, quick)
    over = _over_thresholds(est)
    if over:
        raise ParameterError("study", str(path), f"is estimated to need {' and '.join(over)}, with "
                             f"{p['grid_designs']} grid designs; check it with "
                             "`truckride study check`, then rerun with --yes")


def _run(path, args) -> int:
    from truckride.study.runner import run_study
    _confirm(path, args.quick, args.yes)
    result = run_study(path, out_dir=args.out, quick=args.quick, progress=not args.no_progress,
                       restart=args.restart, verbose=True)
    print(f"summary: {result.report_md}")
    if not result.feasible:
        m = result.chosen.metrics
        print(f"truckride: no feasible design exists within the study's limits and bounds: the least "
              f"infeasible ({result.chosen.source}) misses {m['binding']} by {-m['min_margin']:.3g} of "
              f"its limit (see the report)", file=sys.stderr)
        return 3
    return 0


def cmd_study_run(args) -> int:
    return _run(args.file, args)


def cmd_study_check(args) -> int:
    from truckride.study.runner import TYPICAL_ACCEPTANCE_ROUNDS, TYPICAL_IPOPT_ITERATIONS
    cfg, p, est, rates = _check_study(args.file, args.quick)
    name = cfg.get("study", {}).get("name", "study")
    print(f"{args.file}: valid study {name!r}{' (quick settings)' if args.quick else ''}")
    print(f"scenarios: {p['scenarios']}")
    print("designs per stage:")
    print("  baseline: 1")
    g = p["grid"]
    print(f"  grid: {p['grid_designs']}" + (f" ({g['method']}, n_jobs {g['n_jobs']})" if g["enabled"] else
                                            " (disabled)"))
    print(f"  NLP: {p['nlp_starts']} IPOPT start(s), max_iter {p['nlp']['max_iter']}")
    print(f"  Pareto: {p['pareto_fronts']} front(s), {p['pareto_solves']} IPOPT solves for the sweeps, "
          f"about {p['far_end_iterations']} SLSQP iterations for the far ends")
    if p["sim_s"]["verification"]:
        print(f"  time domain: {p['sim_s']['verification'] / 2:.0f} s of motion per design to verify, "
              f"{p['sim_s']['acceptance_round']:.0f} design-seconds per acceptance round")
    it = rates["s_per_iteration"]
    print(f"measured here: {rates['s_per_design'] * 1e3:.2f} ms per design evaluation "
          f"(+ {rates['s_per_batch'] * 1e3:.0f} ms per batch)"
          + (f", {it * 1e3:.1f} ms per IPOPT iteration (+ {rates['s_per_solve'] * 1e3:.0f} ms per solve)" if it else "")
          + f", {rates['s_per_sim_s']:.3f} s per simulated second per design in the time domain")
    print(f"estimated run time: {_fmt_s(est['total_s'])} (grid {_fmt_s(est['grid_s'])}, NLP {_fmt_s(est['nlp_s'])}, "
          f"acceptance {_fmt_s(est['acceptance_s'])} in {p['acceptance_rounds']} round(s), "
          f"Pareto {_fmt_s(est['pareto_s'])}, verification {_fmt_s(est['verification_s'])}, report "
          f"{_fmt_s(est['report_s'])}; IPOPT solves taken at min(max_iter, {TYPICAL_IPOPT_ITERATIONS}) "
          f"iterations, acceptance at up to {TYPICAL_ACCEPTANCE_ROUNDS} rounds"
          + (f"; not counted: {', '.join(p['uq_stages'])}" if p["uq_stages"] else "") + ")")
    print(f"grid files on disk (chunks and table): about {est['grid_bytes'] / 1e6:.1f} MB")
    over = _over_thresholds(est)
    if over:
        print(f"note: {' and '.join(over)}: `truckride study run` will ask for --yes")
    return 0


def _write_or_print(text: str, out, force: bool = False) -> int:
    if out is None:
        sys.stdout.write(text)
        return 0
    path = Path(out)
    if path.exists() and not force:
        raise ParameterError("--out", str(path), "exists; choose another file (or --force to replace it)")
    if path.parent.exists() and not path.parent.is_dir():
        raise ParameterError("--out", str(path), f"lies under {path.parent}, which is a file")
    from truckride.runlock import write_text_atomic
    try:
        write_text_atomic(path, text)
    except OSError as exc:
        raise ParameterError("--out", str(path), f"cannot be written: {exc.strerror}") from None
    print(f"wrote {path}")
    return 0


def cmd_study_init(args) -> int:
    from truckride.study import schema as study_schema
    return _write_or_print(study_schema.template(study_schema.TEMPLATE_QUICK), args.out, args.force)


def cmd_study_docs(args) -> int:
    from truckride.study import schema as study_schema
    return _write_or_print(study_schema.markdown(), args.out, force=True)



def cmd_sensitivity(args) -> int:
    import pandas as pd
    from truckride.study.uq import sensitivity_command
    out = sensitivity_command(args.file, out_dir=args.out, quick=args.quick, progress=not args.no_progress)
    sob = pd.read_csv(out / "sobol.csv")
    _print_table(sob.set_index(["output", "parameter"])[["S1", "S1_conf", "ST", "ST_conf", "explains_90"]])
    print(f"results: {out}")
    return 0


def cmd_report(args) -> int:
    from truckride.study.resultsdir import write_report_checked
    html, md = write_report_checked(args.dir)
    print(f"report: {html}")
    print(f"summary: {md}")
    return 0


def cmd_demo(args) -> int:
    from truckride.study.runner import packaged_study
    study = Path(args.study) if args.study.endswith(".toml") else packaged_study(args.study)
    if args.out is None:
        args.out = str(DEMO_OUT.with_name(DEMO_OUT.name + "_quick") if args.quick else DEMO_OUT)
    return _run(study, args)


def _run_options(p, out_help: str) -> None:
    p.add_argument("--out", metavar="DIR", help=out_help)
    p.add_argument("--quick", action="store_true", help="apply the study's [quick] settings (a smoke run)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars (summary lines stay)")
    p.add_argument("--restart", action="store_true",
                   help="discard the results already in the folder instead of resuming them")
    p.add_argument("--yes", action="store_true", help="run even when the estimated run time is long")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand; long because it declares them all in one place."""
    from truckride.physics.road import road_names
    parser = argparse.ArgumentParser(prog="truckride", description=DESCRIPTION,
                                     epilog="Every bad input ends with one line and exit status 2.")
    parser.add_argument("--version", action="version", version=f"truckride {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def vehicle_opt(p):
        p.add_argument("--vehicle", metavar="NAME|FILE",
                       help="an embedded vehicle ('reference', the default; 'truckride vehicles' lists them) "
                            "or a vehicle TOML file")
        p.add_argument("--json", action="store_true", help="print JSON instead of tables")

    p = sub.add_parser("statics", help="static axle loads, margins, ride heights, pitch and travel per load case")
    vehicle_opt(p)
    p.add_argument("--load-case", action="append", metavar="NAME=FILE",
                   help="a load case (repeat; the first is the reference state whose design heights the "
                        "file states); default: the embedded laden reference and its unladen variant")
    p.add_argument("--limits", default="us-federal",
                   help="axle-load limit set: us-federal (default), us-federal-bridge (with the 23 CFR "
                        "658.17(e) bridge formula over every axle group), eu-96-53 or eu-96-53-air")
    p.set_defaults(func=cmd_statics)

    p = sub.add_parser("vehicles", help="the embedded vehicles: name, layout, DOFs, mass")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_vehicles)

    p = sub.add_parser("parameters", help="every dotted parameter name with its value and unit")
    vehicle_opt(p)
    p.set_defaults(func=cmd_parameters)

    p = sub.add_parser("modes", help="natural frequencies, damping ratios and dominant DOFs")
    vehicle_opt(p)
    p.set_defaults(func=cmd_modes)

    p = sub.add_parser("evaluate", help="ride on a random road: a_w, comfort, strokes, tyre forces")
    vehicle_opt(p)
    p.add_argument("--road", metavar="NAME", help="road surface (default smooth-highway): "
                   + ", ".join(road_names()))
    p.add_argument("--iso8608", metavar="CLASS", help="ISO 8608 class A-H (geometric-mean value)")
    p.add_argument("--csp", type=float, help="road roughness coefficient Csp, m^2/(cycles/m)")
    p.add_argument("--waviness", type=float, help="road waviness N")
    p.add_argument("--speed", type=float, default=60.0, help="speed in km/h (default 60; at most 150)")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("simulate", help="time-domain simulation with the nonlinear elements (shocks, end stops)")
    vehicle_opt(p)
    p.add_argument("--road", help="Wong surface name or iso8608-A..H for a random profile (default smooth-highway)")
    p.add_argument("--iso8608", metavar="CLASS", help="ISO 8608 class A-H")
    p.add_argument("--csp", type=float, help="road roughness coefficient Csp, m^2/(cycles/m)")
    p.add_argument("--waviness", type=float, help="road waviness N")
    p.add_argument("--profile", metavar="CSV", help="measured profile: distance (m), elevation (m)")
    p.add_argument("--event", action="append", metavar="KIND:K=V,...",
                   help="event, e.g. half_sine:position=5,height=0.1,length=3.7 (repeatable; kinds half_sine, "
                        "trapezoid, pothole, step)")
    p.add_argument("--speed", type=float, default=60.0, help="speed in km/h (default 60)")
    p.add_argument("--length", type=float, default=1000.0, help="record length in m (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random profile")
    p.add_argument("--linear", action="store_true", help="ignore the nonlinear elements and tyre lift-off")
    p.add_argument("--out", metavar="CSV", help="write the time histories (every DOF, stroke, tyre force)")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("profile", help="IRI and ISO 8608 class of a measured profile CSV")
    p.add_argument("file", help="CSV of distance (m) and elevation (m)")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.set_defaults(func=cmd_profile)

    study = sub.add_parser("study", help="run, check or write a study file (see docs/study-file.md)")
    ssub = study.add_subparsers(dest="study_command", required=True, metavar="ACTION")
    p = ssub.add_parser("run", help="run a study file: grid, NLP, Pareto fronts and the report")
    p.add_argument("file", help="the study TOML file")
    _run_options(p, "results folder (default: the study's out_dir, else results/<name> beside the file)")
    p.set_defaults(func=cmd_study_run)

    p = ssub.add_parser("check", help="validate a study file; print designs per stage and the estimated run time")
    p.add_argument("file", help="the study TOML file")
    p.add_argument("--quick", action="store_true", help="check the study's [quick] settings")
    p.set_defaults(func=cmd_study_check)

    p = ssub.add_parser("init", help="write an annotated study file that runs as it is")
    p.add_argument("--out", metavar="FILE", help="file to write (default: print it)")
    p.add_argument("--force", action="store_true", help="replace an existing FILE")
    p.set_defaults(func=cmd_study_init)

    p = ssub.add_parser("docs", help="write the study-file reference (docs/study-file.md)")
    p.add_argument("--out", metavar="FILE", help="file to write (default: print it)")
    p.set_defaults(func=cmd_study_docs)

    p = sub.add_parser("sensitivity", help="Sobol' and Morris indices of a study's [sensitivity] parameters")
    p.add_argument("file", help="the study TOML file (with a [sensitivity] section)")
    p.add_argument("--out", help="results folder (default from the study file); CSVs go to <out>/sensitivity")
    p.add_argument("--quick", action="store_true", help="the study's quick settings")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (the summary lines stay)")
    p.set_defaults(func=cmd_sensitivity)

    p = sub.add_parser("report", help="write the HTML and Markdown report of a results folder")
    p.add_argument("dir", help="a results folder written by `truckride study run`")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("demo", help="the default end-to-end study on the reference vehicle")
    p.add_argument("--study", default=DEMO_STUDY, metavar="NAME_OR_FILE",
                   help="a study shipped with truckride (default_study, payload_eu_study) or a study file")
    _run_options(p, f"results folder (default ./{DEMO_OUT}, with --quick ./{DEMO_OUT}_quick)")
    p.set_defaults(func=cmd_demo)
    return parser


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C would raise KeyboardInterrupt."""


def _on_sigterm(signum, frame):
    raise _Terminated()


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"truckride: warning: {message}", file=sys.stderr)


def _log_to_stderr() -> logging.Handler | None:
    """Show the package's INFO messages on stderr as ``truckride: ...`` lines.

    The one such message today says that an evaluator kernel is being compiled (its first use
    on a machine waits 20-70 s for it); without a handler Python drops INFO records, and a
    first run would wait without saying why. None if the package's logger has handlers already.
    """
    package = logging.getLogger("truckride")
    if package.handlers:
        return None
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("truckride: %(message)s"))
    package.addHandler(handler)
    package.setLevel(logging.INFO)
    return handler


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    args = build_parser().parse_args(argv)
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    show = warnings.showwarning
    warnings.showwarning = _show_warning
    handler = _log_to_stderr()
    try:
        return args.func(args)
    except (TruckrideError, ValueError) as exc:
        # ParameterError is a ValueError; other ValueErrors are reported the same way, briefly.
        print(f"truckride: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into head and the like
        sys.stderr.close()
        return 0
    except OSError as exc:  # a file system refusal outside the checked paths: one line too
        print(f"truckride: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        term = isinstance(exc, _Terminated)
        print(f"truckride: {'terminated' if term else 'interrupted'} (finished work is kept; rerun to resume)",
              file=sys.stderr)
        return 143 if term else 130
    finally:
        signal.signal(signal.SIGTERM, previous)
        warnings.showwarning = show
        if handler is not None:
            logging.getLogger("truckride").removeHandler(handler)
            logging.getLogger("truckride").setLevel(logging.NOTSET)


if __name__ == "__main__":
    sys.exit(main())
