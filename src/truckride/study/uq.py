"""Study stages for missions, uncertainty and sensitivity: ``[mission]``, ``[uncertainty]``,
``[search.robust]`` and ``[sensitivity]`` of a study file.

Results (relative to the results folder):

``exposure/exposure.csv``
    One row per design (baseline, chosen, robust): ``aw_eq``, ``a8``, the hours to the
    action and limit values, the Gaussian daily ``vdv`` and its hours, ``crest_factor_max``
    and ``vdv_required`` (:func:`truckride.problem.exposure.exposure_table`).
``exposure/legs.csv``
    Per design and leg: ``fraction``, ``aw`` (seat), ``crest_factor`` and ``vdv_rate`` of a
    time-domain record (:func:`truckride.physics.timedomain.simulate` over a synthesised profile).
``robust/``
    ``robust.json`` (:class:`truckride.search.robust.RobustResult`), ``samples.csv`` (the robust
    design on the optimisation sample), ``history.csv``, ``holdout.csv`` and
    ``holdout_summary.csv`` (:func:`truckride.search.robust.compare_on_holdout`).
``sensitivity/``
    ``sobol.csv``, ``morris.csv``, ``sensitivity.json`` (:class:`truckride.problem.sensitivity.SensitivityResult`).
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd

from truckride.search.candidate import Candidate
from truckride.runlock import to_csv_atomic
from truckride.errors import ParameterError, unknown_name_error
from truckride.provenance import write_json

#: Sections this module reads from a study file.
SECTIONS = ("mission", "uncertainty", "sensitivity")
#: A record for the crest factor: at least this long (s), as ISO 2631-1 clause 6.2.1 takes
#: the peak over the measurement period; 2 minutes hold ~200 cycles of the 1-2 Hz body modes.
CREST_RECORD_S = 120.0
#: Profile sample spacing (m): 0.05 m resolves road wavelengths down to 0.1 m (ISO 8608's
#: range ends at 0.1 m, n = 10 cycles/m).
CREST_SPACING_M = 0.05


def mission_of(cfg: dict):
    """The study's Mission, or None."""
    from truckride.problem.exposure import Mission
    return Mission.from_config(cfg["mission"]) if "mission" in cfg else None


def uncertainty_of(cfg: dict):
    from truckride.problem.uncertainty import Uncertainty
    return Uncertainty.from_config(cfg["uncertainty"]) if "uncertainty" in cfg else None


def check_sections(cfg: dict, robust_opts: dict | None = None) -> None:
    """Validate the sections early (before any stage runs), with ParameterError naming the field."""
    mission_of(cfg)
    unc = uncertainty_of(cfg)
    if "sensitivity" in cfg:
        from truckride.problem.sensitivity import parse_config
        parse_config(cfg["sensitivity"], cfg.get("uncertainty"))
    if robust_opts is not None and robust_opts.get("enabled") and "robust" in (cfg.get("search") or {}):
        from truckride.search.robust import STATISTICS
        if unc is None:
            raise ParameterError("search.robust", "enabled", "needs an [uncertainty] section with parameters")
        if robust_opts["statistic"] not in STATISTICS:
            raise unknown_name_error("search.robust.statistic", robust_opts["statistic"], STATISTICS)
        f = robust_opts["fraction"]
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not 0 < f <= 1:
            raise ParameterError("search.robust.fraction", f, "a share of the samples in (0, 1]")


def _leg_records(problem, mission, x, seed: int = 0) -> pd.DataFrame:
    """Seat a_w of each leg (frequency domain) and crest factor and VDV rate of a record."""
    from truckride.problem.design import DesignProblem
    from truckride.physics.model import RideModel
    from truckride.physics.road import synthesize_profile
    from truckride.physics.timedomain import minimum_duration, simulate
    scen = mission.scenarios()
    p = DesignProblem(problem.variables, scen, problem.objective, problem.constraints, problem.load_cases,
                      problem.frequencies, rate_laws=problem.rate_laws)
    ev = p.evaluate(x)
    rows = []
    for i, s in enumerate(scen):
        model = RideModel(p.vehicle(x, s.load_case))
        v = s.speed_kmh / 3.6
        length = max(CREST_RECORD_S, 1.05 * minimum_duration(model)) * v
        prof = synthesize_profile(s.road, length, CREST_SPACING_M, seed=seed + i)
        r = simulate(model, prof, s.speed_kmh)
        wk = problem.objective.weighting
        rows.append({"leg": s.label, "fraction": s.weight, "aw": ev[f"aw.seat@{s.label}"],
                     "aw_record": r.weighted_rms("seat", wk), "crest_factor": r.crest_factor("seat", wk),
                     "vdv_rate": r.vdv("seat", wk) ** 4 / r.duration})
    return pd.DataFrame(rows)


def stage_exposure(problem, mission, designs: dict, out: Path, progress: bool = False) -> dict:
    """Daily exposure of each design on the mission (``exposure/``)."""
    from truckride.problem import exposure as ex
    t0 = time.perf_counter()
    (out / "exposure").mkdir(parents=True, exist_ok=True)
    legs, aw, cf = [], [], []
    for name, x in designs.items():
        t = _leg_records(problem, mission, problem.as_array(x))
        legs.append(t.assign(design=name))
        aw.append(t["aw"].to_numpy())
        cf.append(t["crest_factor"].to_numpy())
    table = ex.exposure_table(np.array(aw), mission, np.array(cf), list(designs))
    table.index.name = "design"
    to_csv_atomic(table, out / "exposure" / "exposure.csv")
    to_csv_atomic(pd.concat(legs, ignore_index=True), out / "exposure" / "legs.csv", index=False)
    info = {"status": "done", "hours": mission.hours, "objective": mission.objective,
            "designs": {d: {"a8": float(table.loc[d, "a8"]), "aw_eq": float(table.loc[d, "aw_eq"]),
                            "hours_to_eav": float(table.loc[d, "hours_to_eav"])} for d in table.index},
            "wall_time_s": time.perf_counter() - t0}
    if progress:
        for d in table.index:
            print(f"exposure {d}: a_w,eq {table.loc[d, 'aw_eq']:.3g} m/s^2, A(8) {table.loc[d, 'a8']:.3g} m/s^2, "
                  f"action value after {table.loc[d, 'hours_to_eav']:.3g} h", flush=True)
    return info


def stage_robust(problem, uncertainty, opts: dict, chosen: Candidate | None, baseline: Candidate, out: Path,
                 progress: bool = False) -> tuple[dict, Candidate | None]:
    """The robust NLP from the nominal optimum and the baseline, then the held-out comparison."""
    from truckride.search.robust import compare_on_holdout, optimise_robust
    t0 = time.perf_counter()
    starts = [problem.as_array(chosen.x)] if chosen else []
    starts.append(problem.baseline())
    starts = starts[:max(int(opts["n_starts"]), 1)]
    if progress:
        print(f"robust NLP: {uncertainty.n_samples} samples, {opts['statistic']}, fraction {opts['fraction']:g}, "
              f"{len(starts)} start(s)", flush=True)
    res = optimise_robust(problem, uncertainty, opts["statistic"], opts["k"], opts["fraction"], starts=starts,
                          max_iter=opts["max_iter"])
    designs = {"baseline": baseline.x}
    if chosen:
        designs["nominal"] = chosen.x
    designs["robust"] = res.best.x
    per, summary = compare_on_holdout(problem, uncertainty, designs)
    res.save(out / "robust", per, summary)
    if progress:
        print(f"  {res.message}", flush=True)
    info = {"status": "done", "success": res.success, "statistic": res.statistic, "iterations": res.iterations,
            "message": res.message, "solver_status": res.status, "n_samples": uncertainty.n_samples,
            "n_holdout": uncertainty.n_holdout, "wall_time_s": time.perf_counter() - t0,
            "holdout": summary.set_index("design")[["aw.seat.mean", "aw.seat.worst", "violation_rate"]]
            .to_dict(orient="index")}
    robust = res.best if res.success else None
    return info, robust


def stage_sensitivity(problem, cfg: dict, design, mission, out: Path, progress: bool = False) -> dict:
    from truckride.problem.sensitivity import parse_config, run_sensitivity
    t0 = time.perf_counter()
    opts, dists = parse_config(cfg.get("sensitivity"), cfg.get("uncertainty"),
                               problem.base_vehicle)
    res = run_sensitivity(problem, design, opts, dists, mission, out / "sensitivity", progress)
    if progress:
        for o, names in res.info["explains_90"].items():
            print(f"  {o}: >= 90 % of the variance from {', '.join(names)}", flush=True)
    return {"status": "done", "n_evaluations": res.info["n_evaluations"], "path": res.info["path"],
            "explains_90": res.info["explains_90"], "wall_time_s": time.perf_counter() - t0}


def run_stages(cfg: dict, problem, robust_opts: dict, baseline: Candidate, chosen: Candidate | None, out: Path,
               stages: dict, progress: bool = False) -> None:
    """Robust search, exposure and sensitivity, as the study file asks; entries go into ``stages``."""
    mission = mission_of(cfg)
    unc = uncertainty_of(cfg)
    robust = None
    if unc is not None and robust_opts.get("enabled") and "robust" in (cfg.get("search") or {}):
        if problem.element_rates_only:
            stages["robust"], robust = stage_robust(problem, unc, robust_opts, chosen, baseline, out, progress)
        else:
            stages["robust"] = {"status": "skipped", "reason": "a variable is not an element stiffness or damping"}
    if mission is not None:
        designs = {"baseline": baseline.x}
        if chosen:
            designs["chosen"] = chosen.x
        if robust:
            designs["robust"] = robust.x
        stages["exposure"] = stage_exposure(problem, mission, designs, out, progress)
    sens = cfg.get("sensitivity")
    if sens is not None and sens.get("enabled", True):
        stages["sensitivity"] = stage_sensitivity(problem, cfg, (chosen or baseline).x, mission, out, progress)
    write_json(out / "uq_stages.json", {k: stages[k] for k in ("robust", "exposure", "sensitivity") if k in stages})


def sensitivity_command(path, out_dir=None, quick: bool = False, progress: bool = True) -> Path:
    """``truckride sensitivity FILE``: Sobol' and Morris indices at the study's baseline design."""
    from truckride.problem.design import DesignProblem
    from truckride.provenance import write_provenance
    from truckride.study.runner import PROBLEM_KEYS, load_study
    cfg, base_dir = load_study(path, quick)
    if "sensitivity" not in cfg and "uncertainty" not in cfg:
        raise ParameterError("sensitivity", None, "the study file needs a [sensitivity] section (or "
                             "[uncertainty] parameters to take the ranges from)")
    problem = DesignProblem.from_config({k: cfg[k] for k in PROBLEM_KEYS if k in cfg}, base_dir)
    mission = mission_of(cfg)
    if mission is not None:
        problem = mission.apply(problem)
    name = cfg.get("study", {}).get("name", "study")
    if out_dir is None:
        meta = cfg.get("study", {})
        out_dir = Path(meta["out_dir"]) if "out_dir" in meta else Path("results") / name
        if not out_dir.is_absolute():
            out_dir = base_dir / out_dir
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    info = stage_sensitivity(problem, cfg, problem.baseline(), mission, out, progress)
    write_provenance(out / "sensitivity", config=cfg, wall_time_s=time.perf_counter() - t0, sensitivity=info)
    return out / "sensitivity"


def register_sections() -> bool:
    """Declare ``[mission]``, ``[uncertainty]``, ``[search.robust]`` and ``[sensitivity]`` in the
    study-file schema registry (``truckride.study.schema``) where the package has one.

    The schema checks the keys and their types; the values in full (distributions, legs,
    fractions) are checked by :func:`check_sections`, which names the field. Idempotent.
    Returns False where there is no registry.
    """
    try:
        from truckride.study import schema as ss
    except ImportError:
        return False
    from truckride.problem.exposure import MISSION_OBJECTIVES
    from truckride.search.robust import ROBUST_DEFAULTS, STATISTICS
    from truckride.problem.sensitivity import SENSITIVITY_DEFAULTS
    from truckride.problem.uncertainty import METHODS
    Key, Section = ss.Key, ss.Section
    ss.register_section(Section("mission", "A driver's day: legs (road, speed, load case, share of the time) "
                                "and hours; daily exposure A(8) and optionally the objective.", keys=(
        Key("hours", "number", 8.0, "Daily driving time.", unit="h", allowed="0 < hours <= 24"),
        Key("objective", "string", "none", "What the mission makes the objective.",
            allowed=", ".join(MISSION_OBJECTIVES), check=ss.one_of(*MISSION_OBJECTIVES)),
        Key("legs", "any", ss.REQUIRED, "[[mission.legs]]: road, speed_kmh, load_case, fraction (adding up to 1)."),
    ), in_template=False), replace=True)
    ss.register_section(Section("uncertainty", "Distributions of vehicle parameters and their seeded sample.", keys=(
        Key("method", "string", "sobol", "Sampling of the unit cube.", allowed=", ".join(METHODS),
            check=ss.one_of(*METHODS)),
        Key("seed", "integer", 0, "Seed of the sample (the held-out sample uses seed + 1).", check=ss.at_least(0)),
        Key("n_samples", "integer", 16, "Samples the robust NLP averages over.", check=ss.at_least(1)),
        Key("n_holdout", "integer", 256, "Fresh samples the designs are compared on.", check=ss.at_least(1)),
        Key("parameters", "any", ss.REQUIRED, "[[uncertainty.parameters]]: name, distribution and its "
            "parameters, relative, bounds, load_cases (truckride.problem.uncertainty)."),
    ), in_template=False), replace=True)
    ss.register_section(Section("search.robust", "The robust NLP over the [uncertainty] sample.", keys=(
        Key("enabled", "boolean", True, "Run this stage (needs [uncertainty])."),
        Key("statistic", "string", ROBUST_DEFAULTS["statistic"], "Minimise the mean or mean + k std.",
            allowed=", ".join(STATISTICS), check=ss.one_of(*STATISTICS)),
        Key("k", "number", ROBUST_DEFAULTS["k"], "Weight of the standard deviation.", check=ss.at_least(0)),
        Key("fraction", "number", ROBUST_DEFAULTS["fraction"], "Share of the samples every constraint holds on "
            "(below 1: CVaR approximation).", allowed="0 < fraction <= 1"),
        Key("max_iter", "integer", ROBUST_DEFAULTS["max_iter"], "IPOPT iteration limit.", check=ss.at_least(1)),
        Key("n_starts", "integer", ROBUST_DEFAULTS["n_starts"], "Starts: the nominal optimum, the baseline.",
            check=ss.at_least(1)),
        Key("seed", "integer", 0, "Reserved for start sampling.", check=ss.at_least(0)),
    ), in_template=False), replace=True)
    d = SENSITIVITY_DEFAULTS
    ss.register_section(Section("sensitivity", "Sobol' and Morris indices of seat a_w, the mission a_w and "
                                "the active margins.", keys=(
        Key("enabled", "boolean", True, "Run this stage in `study run`."),
        Key("parameters", "any", ss.COMPUTED, "[[sensitivity.parameters]] like the uncertainty ones, or \"all\".",
            default_doc="the [uncertainty] parameters"),
        Key("all_factor", "number", d["all_factor"], "Relative spread of parameters = \"all\".", allowed="(0, 1)"),
        Key("n_base", "integer", d["n_base"], "Saltelli base points N (N (d + 2) evaluations).",
            allowed="a power of 2"),
        Key("n_jobs", "integer", d["n_jobs"], "Worker processes.", check=ss.at_least(1)),
        Key("seed", "integer", d["seed"], "Seed of the samples and bootstrap.", check=ss.at_least(0)),
        Key("morris_trajectories", "integer", d["morris_trajectories"], "Morris trajectories r (0: none).",
            check=ss.at_least(0)),
        Key("morris_levels", "integer", d["morris_levels"], "Morris grid levels.", check=ss.at_least(2)),
        Key("num_resamples", "integer", d["num_resamples"], "Bootstrap resamples.", check=ss.at_least(1)),
        Key("conf_level", "number", d["conf_level"], "Confidence level of the intervals.", allowed="(0, 1)"),
        Key("active_tol", "number", d["active_tol"], "Margins within this of their limit count as active."),
        Key("outputs", "strings", ss.COMPUTED, "Margin names to analyse.", default_doc="the active margins"),
    ), in_template=False), replace=True)
    return True


register_sections()
