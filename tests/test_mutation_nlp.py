"""NLP option handling, start points and run messages, without building an NLP.

Written for the functions ``python studies/mutation.py nlp`` mutates by default (its SUBSETS
entry); each test says which kind of bug it guards against.
"""
import numpy as np
import pandas as pd
import pytest

from truckride.problem.design import DesignProblem, Scenario, Variable
from truckride.errors import ParameterError
from truckride.search.nlp import latin_hypercube_starts, solver_options
from truckride.search.nlp.driver import _casadi_error, _check_run_options, _message, _start_designs
from truckride.search.nlp.problem import _resolve_options


def _error(fn, *args, **kwargs) -> ParameterError:
    with pytest.raises(ParameterError) as err:
        fn(*args, **kwargs)
    return err.value


def test_resolve_options_defaults_and_errors():
    """Guards the option defaults (evaluator and Woodbury: analytic derivatives and CasADi's
    'qr'; direct: AD and LAPACK's QR) and each refusal, naming the field and value."""
    assert _resolve_options("evaluator", None, None) == ("qr", "analytic")
    assert _resolve_options("woodbury", None, None) == ("qr", "analytic")
    assert _resolve_options("direct", None, None) == ("lapackqr", "ad")
    assert _resolve_options("woodbury", "lapacklu", "ad") == ("lapacklu", "ad")
    err = _error(_resolve_options, "newton", None, None)
    assert err.field == "formulation" and err.value == "newton" and "woodbury" in err.allowed
    err = _error(_resolve_options, "woodbury", None, "numeric")
    assert err.field == "derivatives" and err.value == "numeric" and "analytic" in err.allowed
    err = _error(_resolve_options, "direct", None, "analytic")
    assert err.field == "derivatives" and err.value == "analytic" and "'woodbury' formulations only" in err.allowed
    err = _error(_resolve_options, "evaluator", None, "ad")
    assert err.field == "derivatives" and err.value == "ad" and "outside CasADi" in err.allowed
    for bad in ("no-such-solver", 3):
        err = _error(_resolve_options, "woodbury", bad, None)
        assert err.field == "linear_solver" and err.value == bad and "CasADi linear-solver plugin" in err.allowed


def test_solver_options_values():
    """Guards the IPOPT settings: iteration limit and tolerance as given, the constraint
    tolerance min(1e-8, 10 tol), limited-memory Hessian with 6 pairs in the extended augmented system, quiet, no exception on
    failure, overrides applied last."""
    o = solver_options(50, 1e-6)
    assert o["ipopt.max_iter"] == 50 and type(o["ipopt.max_iter"]) is int and o["ipopt.tol"] == 1e-6
    assert o["ipopt.constr_viol_tol"] == 1e-8
    assert solver_options(tol=1e-10)["ipopt.constr_viol_tol"] == pytest.approx(1e-9, rel=1e-12)
    assert o["ipopt.acceptable_constr_viol_tol"] == 1e-7
    assert o["ipopt.hessian_approximation"] == "limited-memory" and o["ipopt.limited_memory_max_history"] == 6
    assert o["ipopt.limited_memory_aug_solver"] == "extended"
    assert o["ipopt.print_level"] == 0 and o["ipopt.sb"] == "yes" and o["print_time"] is False
    assert o["error_on_fail"] is False
    assert solver_options(ipopt_options={"ipopt.max_iter": 7, "x": 1})["ipopt.max_iter"] == 7
    assert solver_options()["ipopt.max_iter"] == 200 and solver_options()["ipopt.tol"] == 1e-8


def test_latin_hypercube_starts():
    """Guards the start points: each variable's n values fall one in each of n equal strata of
    its unit interval (a Latin hypercube, McKay, Beckman and Conover 1979), mapped to the
    variable's scale; the seed fixes them; n <= 0 gives none."""
    p = DesignProblem([Variable("seat.stiffness", 4e3, 16e3, "log"), Variable("seat.damping", 400.0, 1600.0, "linear")],
                      [Scenario("smooth-highway", 60.0)])
    X = latin_hypercube_starts(p, 8, seed=3)
    assert X.shape == (8, 2)
    u = np.column_stack([np.log(X[:, 0] / 4e3) / np.log(4.0), (X[:, 1] - 400.0) / 1200.0])
    for j in range(2):
        assert sorted(np.floor(u[:, j] * 8).astype(int)) == list(range(8))
    np.testing.assert_array_equal(latin_hypercube_starts(p, 8, seed=3), X)
    assert not np.array_equal(latin_hypercube_starts(p, 8, seed=4), X)
    assert latin_hypercube_starts(p, 0).shape == (0, 2) and latin_hypercube_starts(p, -1).shape == (0, 2)


def test_casadi_error_keeps_the_informative_line():
    """Guards the error text: C++ source locations and the 'Error in Function' wrapper lines go,
    the first useful line stays; with nothing useful, the first line or the type's name."""
    exc = RuntimeError(".../casadi/core/function.cpp:1458: Error calling IpoptInterface::init\n"
                       "Error in Function::call for 'solver'\n"
                       ".../casadi/core/x.cpp:12: Linear solver 'foo' not found")
    assert _casadi_error(exc) == "Linear solver 'foo' not found"
    assert _casadi_error(RuntimeError("Error in Function::call for 'f'")) == "Error in Function::call for 'f'"
    assert _casadi_error(ValueError("")) == "ValueError"


def _history(**changes):
    base = dict(status=["Solve_Succeeded", "Solve_Succeeded", "Infeasible_Problem_Detected"],
                converged=[True, True, False], feasible=[True, True, False], start_feasible=[True, False, True],
                failed=[False, False, False], objective=[0.30, 0.28, 0.5], origin=["baseline", "lhs", "lhs"],
                binding=["seat stroke", "fifth wheel stroke", "tyre contact"], min_margin=[0.1, 0.0, -0.2])
    base.update(changes)
    return pd.DataFrame(base)


def test_run_messages():
    """Guards the account of a multi-start run: converged, stopped at max_iter, not converged,
    none feasible, failed; the share of infeasible starts; the status counts."""
    m = _message(_history(), 1, 0.35, 200)
    assert m.startswith("IPOPT converged from 2 of 3 starts, 2 feasible; best objective 0.28 m/s^2 "
                        "(baseline 0.35, -20.0 %) from start 1 (lhs), status Solve_Succeeded, "
                        "closest constraint fifth wheel stroke (margin 0)")
    assert m.endswith("; 1 of 3 start points broke a limit before IPOPT began. Statuses: Solve_Succeeded x2, Infeasible_Problem_Detected x1.")
    h = _history(converged=[False] * 3, status=["Maximum_Iterations_Exceeded"] * 3, start_feasible=[True] * 3)
    m = _message(h, 0, 0.30, 50)
    assert m.startswith("IPOPT stopped at max_iter=50 before converging (no start converged); the best "
                        "feasible end point is reported, not an optimum: best objective 0.3 m/s^2 (baseline 0.3, +0.0 %)")
    assert "infeasible" not in m and m.endswith("Statuses: Maximum_Iterations_Exceeded x3.")
    h = _history(converged=[False] * 3, status=["Restoration_Failed"] * 3)
    assert _message(h, 0, 0.3, 50).startswith("IPOPT did not converge from any start; the best feasible end point")
    h = _history(feasible=[False] * 3)
    assert _message(h, 2, 0.3, 50).startswith("no feasible design found from 3 starts: the least violated end "
                                              "point has min margin -0.2 (tyre contact); the constraints may be "
                                              "impossible to satisfy within the bounds")
    h = _history(failed=[True, False, True], status=["Invalid_Number_Detected", "x", "solver failed: boom"])
    assert _message(h, 0, 0.3, 50).startswith("solver failed: IPOPT returned Invalid_Number_Detected (on 2 of 3 "
                                              "starts); no design was optimised")
    assert _message(h, 2, 0.3, 50).startswith("solver failed: boom (on 2 of 3 starts)")


def test_latin_hypercube_default_seed_is_zero():
    """Guards the documented default seed (0): a changed default would silently change every
    study's start points."""
    p = DesignProblem([Variable("seat.stiffness", 4e3, 16e3, "log")], [Scenario("smooth-highway", 60.0)])
    np.testing.assert_array_equal(latin_hypercube_starts(p, 5), latin_hypercube_starts(p, 5, seed=0))


def test_run_options_accept_the_documented_edges():
    """Guards the edges of optimise's checks: n_jobs = -1 (all cores) and max_iter = 0 (evaluate
    the starts only) are allowed; n_jobs = 0 or -2 and n_starts = 0 are not, and each refusal
    names the field, the value and the rule."""
    _check_run_options(1, -1, 0, 1e-8)
    _check_run_options(1, 1, 0, 1e-8)
    for args, field, value, rule in (((0, 1, 10, 1e-8), "n_starts", 0, "integer >= 1"),
                                     ((1, 0, 10, 1e-8), "n_jobs", 0, "-1: all cores"),
                                     ((1, -2, 10, 1e-8), "n_jobs", -2, "-1: all cores"),
                                     ((1, 1, -1, 1e-8), "max_iter", -1, "integer >= 0"),
                                     ((1, 1, 10, 0.0), "tol", 0.0, "finite number > 0")):
        err = _error(_check_run_options, *args)
        assert (err.field, err.value) == (field, value) and rule in err.allowed


def test_start_designs_from_the_seed_and_the_given_points():
    """Guards the start list: the baseline then n - 1 Latin hypercube points drawn with the
    run's seed, labelled one each; given starts kept as given; an empty set of given starts
    refused with the field named."""
    p = DesignProblem([Variable("seat.stiffness", 4e3, 16e3, "log"), Variable("seat.damping", 400.0, 1600.0, "linear")],
                      [Scenario("smooth-highway", 60.0)])
    X0, names = _start_designs(p, 4, None, seed=7)
    assert names == ["baseline", "lhs-0", "lhs-1", "lhs-2"]
    np.testing.assert_array_equal(X0[0], p.baseline())
    np.testing.assert_array_equal(X0[1:], latin_hypercube_starts(p, 3, seed=7))
    assert not np.array_equal(_start_designs(p, 4, None, seed=8)[0], X0)
    given = [[5e3, 500.0], [6e3, 700.0]]
    X1, names1 = _start_designs(p, 4, given, seed=7)
    np.testing.assert_array_equal(X1, np.array(given))
    assert names1 == ["given-0", "given-1"]
    err = _error(_start_designs, p, 4, np.empty((0, 2)), 7)
    assert (err.field, err.value) == ("starts", "an empty array") and "at least one design" in err.allowed
