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
#: Each module's last result (statuses, survivors, wall time), kept beside the report as
#: ``mutation.<module>.json`` so that it can be rewritten on a fresh clone.
STORE = REPORT.parent

#: Module -> the fast test files whose tests may kill its mutants (slow-marked tests excluded).
MODULES: dict[str, list[str]] = {
    "iso2631": ["tests/test_iso2631.py", "tests/test_survivors.py"],
    "road": ["tests/test_road.py", "tests/test_survivors.py"],
    "response": ["tests/test_response.py", "tests/test_mutation_response.py", "tests/test_survivors.py", "tests/test_properties.py",
                 "tests/test_architecture.py"],
    "model": ["tests/test_model.py", "tests/test_mutation_model.py", "tests/test_heights.py",
              "tests/test_properties.py", "tests/test_response.py"],
    "limits": ["tests/test_limits.py", "tests/test_mutation_limits.py"],
    "nondominated": ["tests/test_pareto.py", "tests/test_mutation_pareto.py", "tests/test_mutation_nondominated.py",
                     "tests/test_grid.py"],
    "pareto": ["tests/test_pareto.py", "tests/test_mutation_pareto.py", "tests/test_survivors.py"],
    "grid": ["tests/test_grid.py", "tests/test_mutation_grid.py", "tests/test_crash_safety.py", "tests/test_survivors.py"],
    "design": ["tests/test_design.py", "tests/test_mutation_design.py", "tests/test_survivors.py"],
    "nlp": ["tests/test_nlp.py", "tests/test_mutation_nlp.py", "tests/test_survivors.py"],
}
PHYSICS_FIRST = ("iso2631", "road", "response", "model", "limits", "nondominated", "pareto", "grid", "design",
                 "nlp")
#: Where each module lives in the package (dotted, under ``truckride``).
SOURCES = {"iso2631": "physics.iso2631", "road": "physics.road", "response": "physics.response",
           "model": "physics.model", "limits": "problem.limits", "design": "problem.design",
           "nondominated": "search.nondominated", "pareto": "search.pareto", "grid": "search.grid",
           "nlp": "search.nlp.driver"}


def source_path(module: str) -> str:
    """The module's file, relative to the project root."""
    return "src/truckride/" + SOURCES[module].replace(".", "/") + ".py"

#: Tests left out of every module's runs: they start worker processes (loky, dask). loky keeps
#: idle workers for 300 s as children of the process that started them, and when one started
#: in mutmut's own test runs exits, mutmut's wait for its next mutant process gets that pid
#: and stops with a KeyError (mutmut 3.10, workers/isolation.py); a dask cluster started in a
#: forked mutant process hangs there (mutmut waits for it for good). The tables they compare,
#: serial against parallel, or resumed against uninterrupted, are also compared by tests that stay.
DESELECT = (
    "tests/test_properties.py::test_grid_table_independent_of_chunk_size_and_workers",
    "tests/test_grid.py::test_dask_cluster_loky_and_sequential_give_identical_tables",
    "tests/test_grid.py::test_dask_worker_killed_mid_grid_gives_the_uninterrupted_table",
    "tests/test_nlp.py::test_default_problem_multistart_in_processes_beats_grid",
    "tests/test_nlp.py::test_parallel_starts_equal_serial",
)

#: mutmut mutation types left out: the string ones change string literals' case or wrap them
#: in "XX", which almost only rewords error messages and docstrings (the tests match messages
#: by the field name they must contain, not by their wording).
DISABLED = ("string",)

#: Modules whose every mutant does not fit in a session: the functions mutated by default
#: (``--all-functions`` for all), the ones whose bugs would change a result.
SUBSETS: dict[str, list[str]] = {
    # The evaluator's core: grid, outputs, the batched solve, the Woodbury design update, the
    # mean squares, and the result's PSD and RMS readers. Left out: band_rms (158 mutants; its
    # tests integrate bands afresh), psd_function, to_pandas, summary, naive_transfer (the
    # benchmark baseline), dof_specs, frequency_response, ride, kmh_to_ms, as_model.
    "response": ["FrequencyGrid.*", "output_specs", "axle_delays", "_output_operator", "direct_transfer",
                 "RideEvaluator.*", "RideResult.psd", "RideResult.rms", "RideResult.weighted_rms",
                 "RideResult._col", "output_locations"],
    # The front filter and the compromise picks. Left out: the epsilon-constraint sweep
    # (_bounded_columns, _pick_starts, _solve_nlp, _slsqp, _solve_slsqp, minimise_quantity,
    # epsilon_sweep), whose tests solve SLSQP and IPOPT sweeps for about 100 s per mutant.
    "pareto": ["grid_front", "_xy", "knee", "BaselinePosition.*", "baseline_position", "sweep_bounds",
               "sweep_front"],
    # Grid construction, chunk bookkeeping and the pick of the best row. Left out: run_grid and
    # the evaluation and result functions, whose tests evaluate grids for seconds per mutant.
    "grid": ["level_counts", "grid_levels", "grid_designs", "default_chunk_size", "_check_n_jobs",
             "_chunk_path", "_write_bytes_atomic", "_prepare_chunk_dir"],
    # The design space, scenarios, limits and objective with their validation, and the metric
    # path of a batch of designs (changes, statics, mean squares, the block of metrics). Left
    # out: the configuration round trip (from_config, to_config, __getstate__), the cached
    # lookups (base_model, _evaluator, catalogue, reference_state), whose tests build
    # problems for seconds per mutant, and _limit, which runs when the module is imported
    # (mutmut ties no test to it).
    "design": ["Variable.*", "Scenario.*", "DesignLimits.*", "_check_dlc", "Objective.*",
               "DesignProblem.check_bounds", "DesignProblem.as_array", "DesignProblem.element_map",
               "DesignProblem._changes", "DesignProblem._static_view", "DesignProblem._mean_squares",
               "DesignProblem._evaluate_block", "DesignProblem.evaluate_batch"],
    # The NLP's option handling, start points and messages; the formulation itself (RideNLP,
    # _Dynamics, the Woodbury frequency terms, optimise) builds CasADi functions for seconds to
    # minutes per test, and is checked against two independent paths (the NumPy evaluator and
    # the symbolic formulations) in tests/test_nlp.py instead.
    "nlp": ["latin_hypercube_starts", "_message", "_casadi_error", "_check_run_options", "_start_designs"],
}

#: Surviving mutants that cannot change any result, by mutant name, with the reason.
EQUIVALENT: dict[str, str] = {
    # iso2631
    **{f"truckride.physics.iso2631.x__log_mean__mutmut_{i}": "np.errstate only silences the warnings of the "
       "branch np.where discards; the values are the same" for i in (10, 11, 12, 13)},
    **{f"truckride.physics.iso2631.x__log_mean__mutmut_{i}": "changes the inner np.where only where t == 0, "
       "where the outer np.where takes 1.0 instead" for i in (34, 35, 36)},
    "truckride.physics.iso2631.x_third_octave_bands__mutmut_25": "starts the candidate bands one lower; the "
        "inclusion test rejects it (its centres lie below f_min)",
    "truckride.physics.iso2631.x_third_octave_bands__mutmut_32": "one more candidate band above; the inclusion "
        "test rejects it",
    "truckride.physics.iso2631.x_third_octave_bands__mutmut_39": "one more candidate band above; the inclusion "
        "test rejects it",
    "truckride.physics.iso2631.x_band_rms_table__mutmut_16": "default bands to 81 Hz instead of 80: no band "
        "centre, exact or nominal, lies in (80, 81] Hz (the next band is at 100 Hz)",
    "truckride.physics.iso2631.x_band_rms_table__mutmut_57": "the centre column is float already",
    "truckride.physics.iso2631.x_comfort_label__mutmut_4": "positive=None is falsy like positive=False",
    "truckride.physics.iso2631.x_needs_vdv__mutmut_4": "positive=None is falsy like positive=False",
    "truckride.physics.iso2631.x_weighting_zpk__mutmut_70": "the poles come from np.roots of quadratics with "
        "complex roots: complex without the dtype",
    "truckride.physics.iso2631.x_weighting_zpk__mutmut_72": "as mutant 70 (the dtype argument dropped)",
    "truckride.physics.iso2631.x__real_array__mutmut_27": "for a 0-d array, boolean indexing gives a "
        "one-element array, so .flat[0] is the same value as float(arr)",
    "truckride.physics.iso2631.x_weighting__mutmut_19": "as x__real_array mutant 27, for a 0-d array",
    "truckride.physics.iso2631.xǁ_Integratorǁcumulative__mutmut_13": "x is clipped to the grid first, so "
        "searchsorted(side='right') - 1 >= 0 and the lower clip never binds",
    **{f"truckride.physics.iso2631.x__band_edges__mutmut_{i}": "the lower/upper columns are converted without "
       "dtype; integer or float edges give the same integrals, and text fails as before" for i in (12, 13)},
    "truckride.physics.iso2631.x_paper_band_mean_square__mutmut_19": "the centre column goes through _real_array, "
        "which converts to float anyway",
    # road
    "truckride.physics.road.x__positive_array__mutmut_21": "as iso2631 x__real_array mutant 27, for a 0-d array",
    **{f"truckride.physics.road.x__power_law_integral__mutmut_{i}": "every caller passes floats; an integer array "
       "would give the same values (the exponents are floats)" for i in (3, 5, 8, 10)},
    "truckride.physics.road.x_synthesize_profile__mutmut_119": "admits bins of zero width, whose power is 0",
    "truckride.physics.road.x_synthesize_profile__mutmut_96": "np.arange(m / 2 + 1) gives the same harmonics for "
        "even m and one more for odd m, which irfft(n=m) ignores",
    "truckride.physics.road.x_synthesize_profile__mutmut_171": "dividing by +-1 is multiplying by it",
    "truckride.physics.road.x_synthesize_profile__mutmut_182": "cos(phase) > 0 and >= 0 differ only at cos == 0, "
        "a phase the uniform draw hits with probability 0",
    "truckride.physics.road.x_synthesize_profile__mutmut_77": "n_max >= and > the Nyquist bound differ only "
        "at n_max == nyquist * (1 + 1e-12) exactly",
    # model
    **{f"truckride.physics.model.xǁRideModelǁmodes__mutmut_{i}": "> and >= (<= and <) differ only for an "
       "eigenvalue whose imaginary part is exactly 1e-9 max|lambda|" for i in (8, 22)},
    **{f"truckride.physics.model.xǁRideModelǁmodes__mutmut_{i}": "a threshold of 1e-9 / max|lambda| instead of "
       "1e-9 max|lambda|: LAPACK returns the real eigenvalues of a real matrix with imaginary part exactly "
       "0 and the damped ones far above either threshold" for i in (9, 23)},
    **{f"truckride.physics.model.xǁRideModelǁmodes__mutmut_{i}": "sorting the rows as tuples: their first items, "
       "the natural frequencies, are distinct, so the order is the same" for i in (51, 53)},
    "truckride.physics.model.xǁRideModelǁstatics__mutmut_14": "solves the statics of the vehicle itself again "
        "instead of reusing them: the same X_ref",
    "truckride.physics.model.xǁRideModelǁstatics__mutmut_25": "static_offset does not read its table argument",
    **{f"truckride.physics.model.x_solve_statics__mutmut_{i}": "k converted without dtype: every caller passes "
       "float stiffnesses, and integers would give the same solve" for i in (6, 8)},
    **{f"truckride.physics.model.x_beam_mode_shape__mutmut_{i}": "xi converted without dtype: multiplied by the "
       "float BETA_L at once, so integer positions give the same floats" for i in (4, 6)},
    **{f"truckride.physics.model.x_mass_matrix__mutmut_{i}": "the diagonal is a list of float masses already"
       for i in (5, 7)},
    **{f"truckride.physics.model.x\u01c1ElementTable\u01c1__init____mutmut_{i}": "a list of Python bools makes a "
       "bool array without the dtype" for i in (22, 24)},
    **{f"truckride.physics.model.x\u01c1ElementTable\u01c1assemble__mutmut_{i}": "k or c converted without dtype: "
       "callers pass float arrays, and integers would give the same products" for i in (6, 8, 14, 16)},
    "truckride.physics.model.x__frame_point__mutmut_7": "flips the sign of the beaming coordinate in every frame "
        "point (all go through here): a change of coordinates q -> -q that no result depends on",
    "truckride.physics.model.x_solve_statics__mutmut_78": "k / free instead of k * free: the same where free = 1; "
        "the levelled rows it makes infinite (free = 0) are overwritten by the valve forces just below",
    # response
    "truckride.physics.response.x\u01c1FrequencyGrid\u01c1fine__mutmut_8": "drops the order argument, whose default "
        "is the same PANEL_ORDER",
    **{f"truckride.physics.response.x\u01c1RideEvaluator\u01c1{f}__mutmut_{i}": "speeds converted without dtype: "
       "integer speeds give the same values (every use divides or multiplies by floats); only the "
       "cache key's bytes differ" for f in ("transfer", "road_weights") for i in (4, 6)},
    **{f"truckride.physics.response.x\u01c1RideEvaluator\u01c1absolute_to_delta__mutmut_{i}": "k or c converted "
       "without dtype: subtracting the float base values gives floats anyway" for i in (3, 5, 8, 10)},
    **{f"truckride.physics.response.x\u01c1RideEvaluator\u01c1{f}__mutmut_{i}": "the cache is cleared at 64 or 65 "
       "entries instead of above 64: a memory bound only, the values are recomputed the same"
       for f in ("road_weights",) for i in (10, 11)},
    "truckride.physics.response.x\u01c1RideEvaluator\u01c1_road_weights__mutmut_12": "stacks the 1-D per-road "
        "weights along axis +1 instead of -1: for 1-D arrays the same axis",
    "truckride.physics.response.x\u01c1RideEvaluator\u01c1mean_squares__mutmut_1": "a default block of 17 designs "
        "instead of 16: the blocks only bound the memory, each design's values are the same",
    **{f"truckride.physics.response.x\u01c1RideEvaluator\u01c1mean_squares__mutmut_{i}": "speeds converted without "
       "dtype, as in transfer: the same values" for i in (5, 7)},
    **{f"truckride.physics.response.x\u01c1RideEvaluator\u01c1{f}__mutmut_{i}": "the cache is cleared at 64 or 65 "
       "entries instead of above 64: a memory bound only, the values are recomputed the same"
       for f, ids in (("_base_response", (3, 4)), ("_road_weights_split", (4, 5)),
                      ("mean_squares_gradient", (52, 53))) for i in ids},
    **{f"truckride.physics.response.x\u01c1RideEvaluator\u01c1mean_squares_gradient__mutmut_{i}": "speeds, dk or dc "
       "converted without dtype: integer input gives the same values (every use multiplies or divides "
       "by floats, and _check_design converts the design anew)" for i in (4, 6, 32, 34, 43, 45)},
    **{f"truckride.physics.response.x\u01c1RideEvaluator\u01c1mean_squares_gradient__mutmut_{i}": "reshapes one "
       "design's (r,) changes with None (no change) or (1, -2) (NumPy takes any negative length as the "
       "unknown one): _check_design makes them (1, r) either way" for i in (28, 37, 39, 48)},
    **{f"truckride.physics.response.x\u01c1RideEvaluator\u01c1_check_design__mutmut_{i}": "skips the fast path "
       "(float64 arrays of the right shape returned as they are): the general path converts and checks "
       "them to the same arrays" for i in (10, 12, 14, 15, 16, 17)},
    **{f"truckride.physics.response.x\u01c1RideEvaluator\u01c1_check_design__mutmut_{i}": "dk or dc converted "
       "without dtype: only integer designs differ, and every use promotes them to float or complex"
       for i in (29, 31, 39, 41)},
    **{f"truckride.physics.response.x\u01c1RideEvaluator\u01c1_base_response__mutmut_{i}": "np.transpose without "
       "axes reverses them, which for these 3-D arrays is (2, 1, 0)" for i in (17, 19, 25, 27)},
    **{f"truckride.physics.response.x_direct_transfer__mutmut_{i}": "frequencies converted without dtype: "
       "integer frequencies give the same values (s = 2j pi f is complex)" for i in (8, 10)},
    **{f"truckride.physics.response.x\u01c1RideEvaluator\u01c1mean_squares__mutmut_{i}": "blocks of one design "
       "stepping by one (range without a step) or a block running to the end (hi = None): the blocks "
       "overlap or grow, each design's values are the same" for i in (65, 67)},
    "truckride.physics.response.x\u01c1RideEvaluator\u01c1_transfer__mutmut_3": "r = None skips the shortcut "
        "for an evaluator without design elements; the general path solves the empty update to the "
        "same base response",
    "truckride.physics.response.x\u01c1RideEvaluator\u01c1_use_compiled__mutmut_21": "kernel='compiled' with no "
        "design elements takes the run-time-r kernel instead of the NumPy path: with r = 0 it returns "
        "the base response, the same values",
    "truckride.physics.response.x\u01c1RideEvaluator\u01c1_gradient_kernel__mutmut_7": "asks whether a kernel "
        "for r = 2 instead of 1 can be had: only numba's presence decides either",
    "truckride.physics.response.x\u01c1RideEvaluator\u01c1__init____mutmut_134": "marks the outputs without a "
        "weighted column with -2 instead of -1: the kernels test a >= 0",
    "truckride.physics.iso2631.xǁ_Integratorǁcumulative__mutmut_24": "at a node f_i, side='left' takes segment "
        "i-1 up to its right end instead of segment i from its left end: the same integral (to rounding)",
    # nondominated
    "truckride.search.nondominated.x_non_dominated_mask__mutmut_1": "a default block of 513 rows instead of "
        "512: the block only bounds the memory; every block size gives the same mask (tests compare "
        "blocks 1 to 512 against the pairwise definition)",
    "truckride.search.nondominated.x_non_dominated_mask__mutmut_43": "breaks ties in the coordinate sum by the "
        "columns in the other order: any order puts a dominator first (at the first column where the two "
        "differ, the dominator's value is the smaller), which is all the sweep needs",
    "truckride.search.nondominated.x_non_dominated_mask__mutmut_81": "ok = instead of ok &=: ok is all True "
        "just above, so both give the same array",
    "truckride.search.nondominated.x_non_dominated_mask__mutmut_107": "assigns None instead of False into a "
        "boolean array, which NumPy stores as False",
    # pareto
    **{f"truckride.search.pareto.x_knee__mutmut_{i}": "a span of 2 instead of 1 where an axis is constant: "
       "its scaled values are 0 either way (0 / 1 = 0 / 2)" for i in (32, 36)},
    **{f"truckride.search.pareto.x_knee__mutmut_{i}": "adds u[a] instead of subtracting it: a is the least-x "
       "extreme, so u[a] = 0 exactly" for i in (55, 82)},
    **{f"truckride.search.pareto.x_knee__mutmut_{i}": "changes the flip of the normal, which never happens: "
       "with a = (0, v_a) and b = (u_b, 0) after scaling, the normal's product with the ideal point's "
       "direction is u_b v_a / |b - a| > 0 whenever a != b" for i in (76, 78, 79)},
    "truckride.search.pareto.x_knee__mutmut_88": ">= instead of > 1e-12: differs only where the largest "
        "distance is exactly 1e-12",
    "truckride.search.pareto.x_sweep_front__mutmut_4": "astype(None) makes bound_met float64, and pandas' & "
        "counts a non-zero float as True, as astype(bool) does: the same rows for the bool (or 0/1) column "
        "epsilon_sweep writes",
    # grid
    **{f"truckride.search.grid.x_grid_designs__mutmut_{i}": "the product of the levels converted without "
       "dtype: Variable.level_values returns float arrays, so the array is float64 anyway" for i in (30, 32)},
    **{f"truckride.search.grid.x_grid_designs__mutmut_{i}": "changes the empty-grid error, which cannot be "
       "raised: every variable has >= 1 level (Variable and level_counts check it), so a full grid has a "
       "row and a one-at-a-time grid its base row" for i in range(74, 81)},
    **{f"truckride.search.grid.x__prepare_chunk_dir__mutmut_{i}": "the manifest's JSON indentation: "
       "whitespace only, read back by json.loads to the same dict" for i in (41, 43, 44)},
    "truckride.search.grid.x__check_n_jobs__mutmut_27": "n_jobs >= 0 instead of > 0: n_jobs = 0 is refused "
        "just above, so the two agree for every value that reaches the line",
    # design
    **{f"truckride.problem.design.x\u01c1Variable\u01c1{fn}__mutmut_{i}": "the value converted without dtype: "
       "integers and floats give the same arithmetic, and text fails in it as before"
       for fn in ("to_unit", "from_unit") for i in (3, 5)},
    "truckride.problem.design.x\u01c1DesignProblem\u01c1_static_view__mutmut_40": "static_offset does not "
        "read its table argument (the offset is the reference extension less the extension)",
    **{f"truckride.problem.design.x\u01c1DesignProblem\u01c1_evaluate_block__mutmut_{i}": "each margin is "
       "already a float array or number; without dtype np.asarray keeps it as it is" for i in (121, 123)},
    **{f"truckride.problem.design.x\u01c1DesignProblem\u01c1_evaluate_block__mutmut_{i}": "the binding names "
       "as a str array instead of objects: pandas stores the column as objects either way" for i in (145, 147)},
    "truckride.problem.design.x\u01c1DesignProblem\u01c1_evaluate_block__mutmut_150": "evaluate_batch drops the "
        "block's feasible column and recomputes it from min_margin",
    "truckride.problem.design.x\u01c1DesignProblem\u01c1_static_view__mutmut_77": "the height points' keys "
        "taken from the positions dict, which has the same keys",
    "truckride.problem.design.x\u01c1DesignProblem\u01c1_static_view__mutmut_76": "the height points' keys "
        "taken from the second design: every design has the same points",
    **{f"truckride.problem.design.x\u01c1DesignProblem\u01c1as_array__mutmut_{i}": "a design kept in its own "
       "dtype: integer designs give the same arithmetic (every later step converts to float)" for i in (18, 20)},
    **{f"truckride.problem.design.x\u01c1DesignProblem\u01c1evaluate_batch__mutmut_{i}": "designs kept in "
       "their own dtype: integer designs give the same arithmetic" for i in (5, 7)},
    **{f"truckride.problem.design.x\u01c1DesignProblem\u01c1evaluate_batch__mutmut_{i}": "pandas' copy flag "
       "changes only whether the table shares the value array's memory" for i in (44, 47, 48)},
    "truckride.problem.design.x\u01c1DesignProblem\u01c1evaluate_batch__mutmut_1": "a default block of 4097 "
        "designs instead of 4096: blocks only bound the memory",
    "truckride.problem.design.x\u01c1DesignProblem\u01c1evaluate_batch__mutmut_21": "blocks started at every "
        "design instead of every chunk-th: they overlap and rewrite the same values, only slower",
    **{f"truckride.problem.design.x\u01c1DesignProblem\u01c1check_bounds__mutmut_{i}": "differs only for a "
       "value exactly at a bound plus or minus its tolerance (1e-9 of the larger bound)" for i in (15, 17)},
    # nlp
    **{f"truckride.search.nlp.driver.x__start_designs__mutmut_{i}": "given starts converted without dtype: "
       "DesignProblem.as_array converts them to float next, and fails alike on text" for i in (20, 22)},
    "truckride.search.nlp.driver.x_latin_hypercube_starts__mutmut_2": "n = 0 then reaches the sampler, "
        "whose 0 points give the same empty (0, n_variables) array",
}

#: What the figures of the last full report leave out, by module (printed under the table).
NOTES = {
    "design": "First run on the subset below, then two reruns of the survivors as tests were added "
              "(the metric block against single-scenario problems, rebuilt vehicles and the other statics "
              "path). The survivor `xs = per[1][1]` of `_static_view` pointed to a real bug: a batch of "
              "rebuilt designs took every design's pitch between the first design's point positions (a "
              "cab mount position as a variable gave -0.47 instead of -0.59 degrees). It is fixed, so that "
              "mutant no longer exists in the code (its line shows as None), and "
              "tests/test_mutation_design.py::test_rebuild_path_batch_equals_designs_one_by_one fails on "
              "the old line. The _limit mutants have no tests because _limit runs at import; it is out of "
              "the subset from now on.",
    "iso2631": "From the run at commit 7895e1d (its per-mutant statuses were not kept, only the counts "
               "and the survivors): the first run's survivors were run again after tests/test_iso2631.py "
               "gained the tests they pointed to (error fields and values, linear segments, band limits, "
               "the log-mean case): 209 of the 237 were killed.",
    "road": "A full second run, after tests/test_road.py gained the tests the first run's 95 survivors "
            "pointed to (the profile against a direct harmonic sum, error fields, sample limits); the "
            "first run scored 80.8 %.",
    "limits": "A full second run with tests/test_mutation_limits.py (every validation error's field, value "
              "and rule; the EU builder called directly, since the built-in sets are made at import, "
              "before mutmut's per-test bookkeeping; spacing tolerance edges); the first run scored 66.2 %.",
    "response": "The whole subset, closed-form gradient included (1031 mutants). The first run, with "
                "the tests written against an earlier partial run, left 2 non-equivalent survivors, "
                "both killed on the rerun: a sum instead of a difference in the base response's "
                "delays (a delay common to every axle only turns the phase, so the new test compares "
                "complex transfer functions after shifting the x origin) and the output labels. The "
                "one left is a crash, not a survivor: swapaxes(q, 2, 2) leaves the road weights in the "
                "wrong layout, and the kernel (bounds checks off) reads past them.",
    "nondominated": "The first run (without tests/test_mutation_nondominated.py) left 4 non-equivalent "
                    "survivors, all killed on the rerun with it (boolean and integer objectives, None and "
                    "text in a list of rows, a dominator whose rounded coordinate sum ties in a later "
                    "block). 9 of the first run's 14.7 min went to one mutant (the block loop without its "
                    "step: the same mask, but each row starts a block of its own) running until mutmut's "
                    "time limit; it counts as killed (timeout).",
    "pareto": "The first run (with tests/test_mutation_pareto.py's first eight tests) left 38 survivors, "
              "29 of them not equivalent; the rerun after that file gained the tests they pointed to (the "
              "knee against a cross-product definition where the largest bulge is not the point nearest "
              "the ideal one, with offset axes, degenerate fronts and dominated rows; the baseline on "
              "empty and one-point fronts; the best point at an equal other value in any row order and "
              "with a relative tolerance; NaN-free sweep bounds from None and text) killed them all.",
    "grid": "The first run of the subset below left 15 survivors, 13 of them equivalent (7 on the "
            "empty-grid error that no grid can reach); the other 2 were killed on the rerun after "
            "tests/test_mutation_grid.py gained the tests they pointed to (the design limit is inclusive; "
            "an unknown core count is one core). Both runs shared the 2 cores with another module's "
            "mutation run.",
    "model": "First run, with tests/test_mutation_model.py's first five tests (energy shares against a "
             "second eigensolver, the overdamped pair, the statics fields and reference, cab points) and "
             "tests/test_heights.py. The tests added after it for its survivors (travel names and "
             "levelling against the vehicle file, element kinds and parameter names, each axle's own "
             "equilibrium, the bodies' reference lines, statics without levelling, assemble's arguments, "
             "the default model, beaming positions) have not been measured: a rerun of the survivors was "
             "stopped half-way, and showed that mutmut ties a test only to the functions it calls itself, not "
             "to those a shared (module-scoped) fixture calls, so the element-table tests now build their own "
             "model. 3 survivors are left "
             "on purpose: modes() pairs the real eigenvalues of overdamped modes by sorting, and only one "
             "overdamped mode is tested (mutants 29, 35, 37).",
}

STATUS = re.compile(r"^\s*(\S+): (.+)$")


def _config(module: str) -> str:
    tests = ", ".join(json.dumps(t) for t in MODULES[module])
    deselect = "".join(f', "--deselect", {json.dumps(t)}' for t in DESELECT)
    return f"""[tool.mutmut]
source_paths = ["src"]
only_mutate = ["{source_path(module)}"]
pytest_add_cli_args_test_selection = [{tests}]
pytest_add_cli_args = ["-m", "not slow", "-p", "no:cacheprovider"{deselect}]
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
    diff = "" if status in ("killed", "not checked", "skipped") else get_diff_for_mutant(name, path=m.path)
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
    source = (ROOT / source_path(module)).read_text().splitlines()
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
        if status not in ("killed", "not checked", "skipped"):     # the last two were not run
            survivors.append({"name": name, "status": status, "line": _line_of(module, name, diff),
                              "diff": "\n".join(ln for ln in diff.splitlines()
                                                if ln[:1] in "+-" and ln[:3] not in ("+++", "---"))})
    functions_file = work / "functions.json"
    result = {"module": module, "wall_s": wall, "statuses": statuses, "survivors": survivors,
              "tests": MODULES[module],
              "functions": json.loads(functions_file.read_text()) if functions_file.exists() else [],
              "load_average": os.getloadavg()}
    (SCRATCH / f"{module}.json").write_text(json.dumps(result, indent=1))
    return result


def rerun_survivors(module: str) -> dict:
    """Run a module's surviving mutants again against the current tests (after new tests were
    written for them), in its scratch copy; mutmut adds the new tests to its coverage map."""
    work = SCRATCH / module
    if not (work / "mutants").is_dir():
        raise SystemExit(f"{module}: no finished run in {work} to rerun; run the module first")
    previous = _load_results()[module]
    # Timeouts count as killed (a mutant that makes the tests run past mutmut's limit, such as
    # an endless or quadratic loop) and would only use up that limit again.
    names = [s["name"] for s in previous["survivors"] if s["name"] not in EQUIVALENT and s["status"] != "timeout"]
    if not names:
        return previous
    shutil.copytree(ROOT / "tests", work / "tests", dirs_exist_ok=True,
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    # The test files or deselections may have changed since the first run (a new
    # tests/test_mutation_<module>.py): mutmut reads its test selection from this file.
    (work / "pyproject.toml").write_text(_config(module))
    t0 = time.perf_counter()
    with open(work / "mutmut-rerun.log", "w") as log:
        _mutmut(work, "run", "--max-children", "1", *names, log=log)
    rerun = time.perf_counter() - t0
    (work / "rerun_s.txt").write_text(f"{rerun}\n")
    result = merge_rerun(previous, collect_module(module, previous["wall_s"]), rerun, names)
    (SCRATCH / f"{module}.json").write_text(json.dumps(result, indent=1))
    return result


def merge_rerun(previous: dict, rerun_result: dict, rerun_s: float, names) -> dict:
    """The first run's statuses with those of the rerun mutants ``names`` replaced (mutmut
    leaves the mutants it was not asked to run unchecked); the equivalent survivors are not
    rerun and keep their first-run entries."""
    names = set(names)
    result = dict(rerun_result)
    result["statuses"] = {n: (rerun_result["statuses"][n] if n in names else st)
                          for n, st in previous["statuses"].items()}
    result["survivors"] = sorted([s for s in previous["survivors"] if s["name"] not in names] +
                                 [s for s in rerun_result["survivors"] if s["name"] in names],
                                 key=lambda s: s["name"])
    result["first_run_killed"] = (previous.get("first_run_killed")
                                  or sum(st in ("killed", "timeout") for st in previous["statuses"].values()))
    result["rerun_s"] = rerun_s + previous.get("rerun_s", 0.0)
    result["rerun_survivors"] = len(names)
    result["functions"] = previous.get("functions", [])
    result["load_average"] = previous.get("load_average")
    return result


def mutant_patterns(module: str, functions) -> list[str]:
    """mutmut name patterns for some functions of a module: ``f`` for a function, ``C.m`` for a
    method (``C.*`` for all of a class's)."""
    out = []
    for fn in functions:
        if "." in fn:
            cls, meth = fn.split(".", 1)
            out.append(f"truckride.{SOURCES[module]}.x\u01c1{cls}\u01c1{meth}__mutmut_*")
        else:
            out.append(f"truckride.{SOURCES[module]}.x_{fn}__mutmut_*")
    return out


def run_module(module: str, functions=None) -> dict:
    work = _workdir(module)
    patterns = mutant_patterns(module, functions) if functions else []
    t0 = time.perf_counter()
    with open(work / "mutmut.log", "w") as log:
        _mutmut(work, "run", "--max-children", "1", *patterns, log=log)
    wall = time.perf_counter() - t0
    (work / "wall_s.txt").write_text(f"{wall}\n")
    (work / "functions.json").write_text(json.dumps(list(functions or [])))
    return collect_module(module, wall)


def _load_results() -> dict[str, dict]:
    """Each module's last result: the committed one, or a newer one of this checkout's runs."""
    results = {p.name.split(".")[1]: json.loads(p.read_text()) for p in sorted(STORE.glob("mutation.*.json"))
               if p.name.split(".")[1] in MODULES}
    results.update({p.stem: json.loads(p.read_text()) for p in sorted(SCRATCH.glob("*.json"))})
    return {m: _current_names(m, r) for m, r in results.items()}


def _current_names(module: str, res: dict) -> dict:
    """A stored result with its mutant names under the module's current dotted path (runs made
    before the package was grouped name ``truckride.<module>``)."""
    old, new = f"truckride.{module}.", f"truckride.{SOURCES[module]}."
    if old == new:
        return res
    rename = lambda n: new + n[len(old):] if n.startswith(old) else n  # noqa: E731
    res = dict(res)
    res["statuses"] = {rename(n): st for n, st in res.get("statuses", {}).items()}
    res["survivors"] = [{**sv, "name": rename(sv["name"])} for sv in res.get("survivors", [])]
    return res


def _in_subset(res: dict) -> list[str]:
    """Names of the mutants a run was asked for (its functions' mutants, or all)."""
    import fnmatch
    pats = mutant_patterns(res["module"], res["functions"]) if res.get("functions") else ["*"]
    return [n for n in res.get("statuses", {}) if any(fnmatch.fnmatch(n, pt) for pt in pats)]


def _partial(res: dict) -> int:
    """How many of the mutants a run was asked for it left unchecked (it was stopped early)."""
    return sum(res["statuses"][n] == "not checked" for n in _in_subset(res))


def _score(res: dict) -> dict:
    counts: dict[str, int] = dict(res.get("counts", {}))    # a result kept as counts only
    for s in res.get("statuses", {}).values():
        counts[s] = counts.get(s, 0) + 1
    n = sum(counts.values())
    killed = counts.get("killed", 0) + counts.get("timeout", 0)
    skipped = counts.get("skipped", 0) + counts.get("not checked", 0)
    tested = n - skipped
    equivalent = sum(1 for s in res["survivors"] if s["name"] in EQUIVALENT)
    live = tested - equivalent
    return {"mutants": n, "tested": tested, "killed": killed, "equivalent": equivalent,
            "survived": tested - killed - equivalent,
            "score": 100.0 * killed / live if live else float("nan"), "counts": counts}


def write_report(results: dict[str, dict], out: Path) -> None:
    lines = ["# Mutation testing (mutmut 3)", "",
             "Command: `make mutation` (`python studies/mutation.py`); one module at a time, one mutant "
             "process at a time (`--max-children 1`) on this shared 2-core machine. Each mutant runs the "
             "fast tests (not `slow`) of the listed files that reach the mutated function, fastest first, "
             "until one fails. Score = killed / (tested - equivalent); equivalent mutants are named below "
             "with the reason. mutmut's string mutations (case changes, 'XX' wrapping) are switched off: "
             "they reword messages and docstrings. Tests that start worker processes are left out of every run "
             f"({', '.join(f'`{t.split(chr(58) * 2)[1]}`' for t in DESELECT)}: mutmut 3.10 stops when an idle "
             "loky worker of its own test run exits). Wall times depend on the other work on this shared "
             "2-core machine: the load-average column is the 5-minute load average when the module's run "
             "ended (iso2631: 10-14 during its run).", "",
             "| module | mutants | killed | survived | equivalent | score | wall time | load average | test files |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    total = {"tested": 0, "killed": 0, "survived": 0, "equivalent": 0, "wall": 0.0}
    for module in PHYSICS_FIRST:
        if module not in results:
            continue
        res, sc = results[module], _score(results[module])
        total["tested"] += sc["tested"]
        total["killed"] += sc["killed"]
        total["survived"] += sc["survived"]
        total["equivalent"] += sc["equivalent"]
        total["wall"] += res["wall_s"]
        tests = ", ".join(Path(t).name for t in res["tests"])
        wall = f"{res['wall_s'] / 60:.1f} min"
        if res.get("rerun_s"):
            wall += f" + {res['rerun_s'] / 60:.1f} min (rerun of {res['rerun_survivors']} survivor{'s' if res['rerun_survivors'] != 1 else ''})"
            total["wall"] += res["rerun_s"]
        killed = str(sc["killed"])
        if "first_run_killed" in res:
            killed += f" (first run {res['first_run_killed']})"
        load = res.get("load_average")
        # The 5-minute load average when the run ended (recorded since the iso2631 run).
        load = f"{load[1]:.1f}" if load else ("10-14" if res.get("kept_from") else "not recorded")
        mutants = str(sc["mutants"])
        if res.get("functions"):
            mutants = f"{len(_in_subset(res))} of {sc['mutants']} (subset)"
        if "statuses" in res and _partial(res):
            mutants += f", {sc['tested']} run"
        lines.append(f"| {module} | {mutants} | {killed} | {sc['survived']} | {sc['equivalent']} "
                     f"| {sc['score']:.1f} % | {wall} | {load} | {tests} |")
    live = total["killed"] + total["survived"]
    lines.append(f"| **all run** | {total['tested']} | {total['killed']} | {total['survived']} "
                 f"| {total['equivalent']} | {100.0 * total['killed'] / live if live else float('nan'):.1f} % "
                 f"| {total['wall'] / 60:.1f} min | |")
    lines += [""] + [f"- {m}: {NOTES[m]}" for m in PHYSICS_FIRST if m in results and m in NOTES]
    lines += [f"- {m}: only the mutants of {', '.join(f'`{f}`' for f in results[m]['functions'])} "
              f"(`python studies/mutation.py {m} --functions {' '.join(results[m]['functions'])}`; "
              f"`--all-functions` for all)." for m in PHYSICS_FIRST if results.get(m, {}).get("functions")]
    missing = [m for m in PHYSICS_FIRST if m not in results]
    fits, acc = [], 0.0
    for m in PHYSICS_FIRST:
        if m in results and acc + results[m]["wall_s"] <= 3600 and not ("statuses" in results[m]
                                                                         and _partial(results[m])):
            acc += results[m]["wall_s"]
            fits.append(m)
    lines += ["", f"Within about an hour on this machine: {', '.join(fits)} ({acc / 60:.0f} min of first runs; "
              f"`make mutation MODULES=\"{' '.join(fits)}\"`)."]
    if missing:
        lines += ["", f"Not run in this report: {', '.join(missing)} (`make mutation MODULES=\"{' '.join(missing)}\"`). "
                  "Their building blocks have tests written against the kinds of mutant the runs above "
                  "left (tests/test_mutation_<module>.py), not yet measured."]
    lines += ["", "## Survivors", "",
              "Every mutant that no test killed, with its file and line (`mutmut show <name>` in the "
              "module's scratch copy prints the whole diff).", ""]
    for module in PHYSICS_FIRST:
        if module not in results:
            continue
        live_surv = [s for s in results[module]["survivors"] if s["name"] not in EQUIVALENT]
        survived = [s for s in live_surv if s["status"] != "timeout"]
        lines.append(f"### {module} ({len(survived)})")
        lines.append("")
        if not survived:
            lines += ["None." if not live_surv else "None. Mutants that ran past mutmut's time limit (counted "
                      "as killed):", ""]
        for s in live_surv:
            diff = s["diff"].replace("`", "'").replace("\n", " / ")
            status = "timeout (counted as killed)" if s["status"] == "timeout" else s["status"]
            lines.append(f"- `{source_path(module)}:{s['line']}` {status}: `{diff}` ({s['name']})")
        lines.append("")
    lines += ["## Equivalent mutants", ""]
    eq = [(m, s) for m in PHYSICS_FIRST if m in results for s in results[m]["survivors"]
          if s["name"] in EQUIVALENT]
    if not eq:
        lines.append("None.")
    for module, s in eq:
        diff = s["diff"].replace("`", "'").replace("\n", " / ")
        lines.append(f"- `{source_path(module)}:{s['line']}` `{diff}`: {EQUIVALENT[s['name']]}")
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
    ap.add_argument("--functions", nargs="+", metavar="NAME",
                    help="mutate only these functions (f, or C.m for a method, C.* for a class); "
                         "default: the module's SUBSETS entry, if any")
    ap.add_argument("--all-functions", action="store_true", help="ignore SUBSETS: every function")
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
                res = run_module(m, args.functions or SUBSETS.get(m) if not args.all_functions else None)
            sc = _score(res)
            print(f"{m}: {sc['killed']}/{sc['tested']} killed, {len(res['survivors'])} left, "
                  f"{res['wall_s']:.0f} s", flush=True)
    results = _load_results()
    write_report(results, args.out)
    if args.out == REPORT:           # the committed report: keep the results it was written from
        STORE.mkdir(parents=True, exist_ok=True)
        for m, res in results.items():
            write_json(STORE / f"mutation.{m}.json", res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
