"""The CasADi/IPOPT search: the design problem as a smooth NLP with exact gradients.

The NLP is built from the same element table as the NumPy evaluator
(:class:`truckride.problem.design.DesignProblem`). With fixed geometry every connection vector d is
constant, so for a design x (the k and c of some non-tyre elements)

    K(x) = K_fixed + sum_e k_e d_e d_e^T,     C(x) = C_fixed + sum_e c_e d_e d_e^T,

while M, A and B (tyres only) stay constant. CasADi has no complex numbers, so each
frequency's complex solve (K - w^2 M + jw C) X = (B + jw A) b is done in real form
(real and imaginary parts as two real equations)::

    [[K - w^2 M, -w C], [w C, K - w^2 M]] [Xr; Xi] = [Fr; Fi],

with one right-hand side per speed (b holds the axle delays exp(-jw T_i), paper eq. 7).
Three exact formulations: ``"direct"`` solves this 34 x 34 system at every frequency;
``"woodbury"`` factorises the base vehicle's Z0 once, numerically, and leaves only the
r x r capacitance system of the r design elements symbolic (Woodbury identity, Golub and
Van Loan, Matrix Computations, sec. 2.1.4), in the same real form; ``"evaluator"`` (the
default, fastest) does that same update numerically in the compiled kernels of
``RideEvaluator`` (values and closed-form derivatives), handed to CasADi as a Callback,
so that only the statics and the margins are CasADi expressions. Each output is y = p(jw) (r_x X + r_u b), so its mean square on a scenario
is sum_f w_f G_road(f) |p|^2 |r_x X + r_u b|^2 (paper eq. 11), times |W(f)|^2 for the
ISO 2631-1 weighted accelerations: the quadrature of ``RideEvaluator.mean_squares``. The
statics K(x) X = f_gravity are symbolic too, since axle loads and static deflections depend
on k. Objective and margins follow ``DesignProblem._evaluate_block`` term by term; a margin
that the NumPy evaluator takes as a minimum over scenarios becomes one constraint g >= 0
per scenario. Optional upper bounds on quantities without a DesignLimits limit
(``UPPER_BOUNDS``: the components' a_w, the dynamic load coefficient) are built from the same
mean-square symbols and statics, so they share the objective's derivative path.

The per-frequency solve is one small MX function with a linear-solver plugin, mapped over
the frequency grid: the expression graph stays small, so building takes a fraction of a
second. Derivatives: with "woodbury", the sensitivities of every output's |z|^2 to each
element's k and c have a closed form from the same capacitance factorisation (see
``_woodbury_frequency``); they are chained with CasADi AD through the statics, square roots
and margins and handed to IPOPT as its gradient and Jacobian, several times cheaper than
forward AD through every frequency solve once per variable (kept as ``derivatives="ad"``, the
check). IPOPT (Waechter and Biegler, Math. Program. 106, 2006) works on variables scaled to
[0, 1], in log space where the variable says so, with a limited-memory Hessian.
"""
from __future__ import annotations

import collections
import math
import time
from typing import Any

import casadi as ca
import numpy as np
import pandas as pd

from truckride.problem.design import DesignProblem
from truckride.errors import ParameterError, unknown_name_error
from truckride.problem.margins import (FEASIBILITY_TOL, Margin, StaticView, Views, check_upper_bounds,
                                       outputs_needed)
from truckride.physics.model import GRAVITY, attitude, height_points
from truckride.search.nlp.kernels import (_design_rows, _Dynamics, _EvaluatorTerms, _fixed,
                                          _MeanSquaresCallback)
from truckride.physics.response import ACCELERATION

#: How the mean squares and their derivatives are formed: "evaluator" (the default: the
#: Woodbury update done numerically by ``RideEvaluator.mean_squares`` and
#: ``mean_squares_gradient``, compiled, entering CasADi as a Callback), "woodbury" (the same
#: update as CasADi expressions: the r x r capacitance system symbolic about the base vehicle,
#: r = number of design elements) or "direct" (the full real-form 34 x 34 system per
#: frequency). All three are exact; "woodbury" and "direct" are the independent checks.
FORMULATIONS = ("evaluator", "woodbury", "direct")
#: Default CasADi linear solvers: Householder QR, backward stable without pivoting. CasADi's
#: own sparse "qr" is the fastest plugin for the small capacitance systems, LAPACK's for the
#: dense 34 x 34 ones.
LINEAR_SOLVERS = {"evaluator": "qr", "woodbury": "qr", "direct": "lapackqr"}
#: Lower bound of every g in the NLP: a margin of 1e-7 rather than 0, so that IPOPT's own
#: relaxation of bounds (bound_relax_factor 1e-8) and its constraint tolerance still leave
#: the NumPy-evaluated margins above -FEASIBILITY_TOL (truckride.problem.margins, 1e-9); the objective
#: changes by far less than any tolerance. Feasibility and "binding" are the catalogue's
#: (``truckride.problem.margins.is_feasible``, ``is_binding``).
CONSTRAINT_BACKOFF = 1e-7
assert CONSTRAINT_BACKOFF > 10 * FEASIBILITY_TOL  # the backoff must dominate the tolerance
#: IPOPT defaults with upper bounds: slacks start 1e-4 rather than 1e-2 (bound_push) inside
#: their bounds. The margins are relative to their limits, and a bounded quantity can vary by
#: less than 1 % over the whole design space (the components' a_w of a two-variable problem
#: spans 0.3 %); from a start that breaks the bound, a slack pushed 1 % inside is out of the
#: constraint's reach and IPOPT stopped at "local infeasibility" where SLSQP found the optimum.
BOUND_IPOPT_OPTIONS = {"ipopt.slack_bound_push": 1e-4, "ipopt.slack_bound_frac": 1e-4}
#: The evaluator Callbacks of the most recently built NLPs (see ``RideNLP.__init__``).
_RECENT_CALLBACKS: collections.deque = collections.deque(maxlen=64)


# --------------------------------------------------------------------------- the NLP
class RideNLP:
    """Objective and constraints of a design problem as CasADi functions.

    Parameters
    ----------
    problem : DesignProblem
        A problem whose variables are all non-tyre elements' stiffness or damping
        (``problem.element_rates_only``).
    formulation : {"evaluator", "woodbury", "direct"}
        How each frequency's response is solved (see ``FORMULATIONS``). "evaluator" is about
        10 times faster per IPOPT iteration than "woodbury" (``studies/optimise_casadi.py``).
    linear_solver : str, optional
        CasADi linear-solver plugin for the frequency and static solves (default
        ``LINEAR_SOLVERS[formulation]``).
    derivatives : {"analytic", "ad"}, optional
        How IPOPT's gradient and Jacobian are computed. "analytic" (default with "evaluator"
        and "woodbury", the only choice with "evaluator"): the mean squares' sensitivities in
        closed form at every frequency (``RideEvaluator.mean_squares_gradient``, or
        :func:`_woodbury_frequency` as expressions), chained with CasADi AD through the rest;
        with "woodbury" about 3 times cheaper than "ad", CasADi's forward AD through the
        frequency solves (the only choice with "direct").
    upper_bounds : dict of str to float, optional
        Extra constraints ``quantity <= bound`` for quantities of ``UPPER_BOUNDS``, each
        entered as ``(bound - value) / bound >= 0`` like the other margins; e.g.
        ``{"aw.components": 0.7}`` (m/s^2) or ``{"dlc_max": 0.1}``. The values are the
        ``aw.<component>`` and ``dlc_max@<scenario>`` quantities of
        ``DesignProblem.evaluate_batch``; the g entries are named ``bound.aw.<component>``
        and ``bound.dlc_max.<axle>@<scenario>``, their ``margin_of`` is
        ``bound.<quantity>``.

    Attributes
    ----------
    function : casadi.Function
        ``[objective, g] = function(x)`` with x in the variables' units.
    function_unit : casadi.Function
        The same on the unit cube: ``function_unit(u)`` with ``x = from_unit(u)``.
    constraint_names : list of str
        Name of each entry of g: the NumPy margin name, with ``@<scenario label>`` for the
        per-scenario ones.
    margin_of : list of str
        The NumPy margin (``margin.<name>`` of ``evaluate_batch``) each g entry belongs to.
    upper_bounds : dict of str to float
        The validated ``upper_bounds`` (empty without any).
    build_time_s : float
        Wall time of the symbolic build.

    Notes
    -----
    With "evaluator" the functions call back into Python objects that the NLP owns. They stay
    valid while the NLP, or one of the 64 most recently built, exists; later calls of a
    function from an older, discarded NLP raise CasADi's "Callback object has been deleted".

    Raises
    ------
    ParameterError
        If a variable is not a non-tyre element's k or c, for unknown options, or for an
        unknown upper-bound quantity or a bound that is not a finite number > 0.
    """

    def __init__(self, problem: DesignProblem, formulation: str = "evaluator", linear_solver: str | None = None,
                 derivatives: str | None = None, upper_bounds: dict | None = None):
        t0 = time.perf_counter()
        linear_solver, derivatives = _resolve_options(formulation, linear_solver, derivatives)
        upper_bounds = check_upper_bounds(upper_bounds)
        mapping = problem.element_map(problem.base_model(problem.first_load_case))
        bad = [n for n, m in zip(problem.names, mapping) if m is None]
        if bad:
            raise ParameterError("variable", bad[0], "the NLP needs every variable to be the stiffness or "
                                 "damping of a non-tyre element (e.g. 'seat.stiffness'); positions and "
                                 "tyre parameters are not supported")
        if formulation != "evaluator":
            with_laws = [lc for lc in problem.load_cases if len(problem.rate_terms(lc))]
            if with_laws:
                raise ParameterError("formulation", formulation, "the symbolic formulations have no "
                                     "equivalent damping of damper laws and friction, which the load case "
                                     f"{with_laws[0]!r} needs (its vehicle has them); use "
                                     "formulation='evaluator', or a DesignProblem with rate_laws='linear'")
        self.problem = problem
        self.formulation = formulation
        self.linear_solver = linear_solver
        self.derivatives = derivatives
        self.upper_bounds = upper_bounds
        x = ca.MX.sym("x", len(problem.variables))
        catalogue = problem.catalogue(upper_bounds)
        terms = _SymbolicTerms(problem, catalogue, x, formulation, linear_solver, derivatives == "analytic")
        objective = sum(w * terms.aw[loc] for loc, w in problem.objective.locations.items())
        # One g entry per catalogue entry, in catalogue order: the margins themselves are
        # written once, in truckride.problem.margins.
        design = {n: x[j] for j, n in enumerate(problem.names)}
        g = [entry.margin(Views(terms.static, terms.sigma.get(entry.scenario.label) if entry.scenario else None,
                                terms.aw, design)) for entry in catalogue]
        #: The catalogue entry of every g entry.
        self.entries: list[Margin] = catalogue
        self.constraint_names = [entry.label for entry in catalogue]
        self.margin_of = [entry.name for entry in catalogue]
        self._build_functions(x, objective, ca.vertcat(*g), terms)
        # CasADi holds no reference to a Python Callback: the NLP keeps its own, and the last
        # few NLPs' are kept too, so that a function taken from a discarded NLP
        # (``RideNLP(p).gradient_function()``) still works.
        self._callbacks = terms.callbacks
        if terms.callbacks:
            _RECENT_CALLBACKS.append(terms.callbacks)
        self.build_time_s = time.perf_counter() - t0

    def _build_functions(self, x, objective, G, terms: _SymbolicTerms) -> None:
        """``function``, ``function_unit`` and the unit-cube derivatives IPOPT gets."""
        m = ca.vertcat(*terms.m_syms)
        ride_terms = ca.Function("ride_terms", [x, m], [objective, G])
        self.function = ca.Function("ride_nlp", [x], ride_terms(x, ca.vertcat(*terms.m_value)), ["x"],
                                    ["objective", "g"])
        u = ca.MX.sym("u", x.shape[0])
        xu = self.from_unit(u)
        J, Gu = self.function(xu)
        self.function_unit = ca.Function("ride_nlp_unit", [u], [J, Gu], ["u"], ["objective", "g"])
        self._u, self._J, self._G = u, J, Gu
        if self.derivatives == "analytic":
            # Chain rule: d[J; g]/dx = dH/dx + dH/dm dm/dx with H = terms, m = m(x).
            H = ca.vertcat(objective, G)
            terms_jac = ca.Function("ride_terms_jac", [x, m], [objective, G, ca.jacobian(H, x), ca.jacobian(H, m)])
            m_x = ca.vertcat(*[d[0] for d in terms.m_deriv])
            dm_dx = ca.vertcat(*[d[1] for d in terms.m_deriv])
            Jd, Gd, Hx, Hm = terms_jac(x, m_x)
            deriv = ca.Function("ride_nlp_derivatives", [x], [Jd, Gd, Hx + ca.mtimes(Hm, dm_dx)])
            Jd, Gd, full = deriv(xu)
            full = full * ca.repmat(self._dx_du(u, xu).T, full.shape[0], 1)
            self._dJ, self._dG = full[0, :].T, full[1:, :]
            self._Jd, self._Gd = Jd, Gd
        else:
            self._dJ, self._dG = ca.gradient(J, u), ca.jacobian(Gu, u)
            self._Jd, self._Gd = J, Gu

    @property
    def n_constraints(self) -> int:
        return len(self.constraint_names)

    def from_unit(self, u):
        """Design from unit-cube coordinates (symbolic or numeric): p = lower (upper/lower)^u on a
        log scale, lower + u (upper - lower) on a linear one."""
        parts = []
        for j, v in enumerate(self.problem.variables):
            if v.scale == "log":
                parts.append(v.lower * ca.exp(u[j] * math.log(v.upper / v.lower)))
            else:
                parts.append(v.lower + u[j] * (v.upper - v.lower))
        return ca.vertcat(*parts)

    def _dx_du(self, u, xu):
        """dx/du of :meth:`from_unit`, a column."""
        return ca.vertcat(*[xu[j] * math.log(v.upper / v.lower) if v.scale == "log" else
                            v.upper - v.lower + 0 * u[j] for j, v in enumerate(self.problem.variables)])

    def to_unit(self, design) -> np.ndarray:
        """Unit-cube coordinates of a design (dict or sequence in variable order)."""
        x = self.problem.as_array(design)
        return np.array([v.to_unit(xi) for v, xi in zip(self.problem.variables, x)], dtype=float)

    def casadi_values(self, design) -> dict[str, Any]:
        """The CasADi problem's values at a design: objective, every g entry and every
        NumPy-style margin (min over scenarios).

        Returns
        -------
        dict
            ``objective`` (float), ``g`` (Series by constraint name) and ``margins`` (Series by
            margin name, the minimum of its g entries, comparable with ``margin.<name>`` of
            ``DesignProblem.evaluate``).
        """
        J, G = self.function(self.problem.as_array(design))
        g = pd.Series(np.asarray(G).ravel(), index=self.constraint_names)
        margins = g.groupby(np.array(self.margin_of)).min()
        return {"objective": float(J), "g": g, "margins": margins}

    def gradient_function(self) -> ca.Function:
        """``[objective, g, d objective/du, dg/du] = f(u)`` on the unit cube: the derivatives
        IPOPT gets (see ``derivatives``)."""
        return ca.Function("ride_nlp_grad", [self._u], [self._Jd, self._Gd, self._dJ, self._dG])

    def solver(self, max_iter: int = 200, tol: float = 1e-8, ipopt_options: dict | None = None):
        """An IPOPT nlpsol on the unit cube: minimise the objective subject to g >= 0.

        Parameters
        ----------
        max_iter, tol : int, float
            IPOPT iteration limit and convergence tolerance.
        ipopt_options : dict, optional
            Extra nlpsol options, e.g. ``{"ipopt.mu_strategy": "adaptive"}``; they override
            the defaults here.
        """
        opts = solver_options(max_iter, tol, ipopt_options)
        if self.derivatives == "analytic":
            p = ca.MX.sym("p", 0, 1)
            opts.setdefault("grad_f", ca.Function("grad_f", [self._u, p], [self._Jd, self._dJ],
                                                  ["x", "p"], ["f", "grad_f_x"]))
            opts.setdefault("jac_g", ca.Function("jac_g", [self._u, p], [self._Gd, self._dG],
                                                 ["x", "p"], ["g", "jac_g_x"]))
        nlp = {"x": self._u, "f": self._J, "g": self._G}
        return ca.nlpsol("truckride_ipopt", "ipopt", nlp, opts)


class _SymbolicTerms:
    """The symbols the objective and margins are written in, for every load case and scenario.

    Mean squares enter as symbols m (``m_syms``); their values m(x) (``m_value``) and, with
    analytic derivatives, (m(x), dm/dx) (``m_deriv``) are built apart and substituted.
    ``static`` holds each load case's symbolic statics, ``sigma`` each scenario's RMS strokes
    and tyre forces, ``aw`` the scenario-weighted a_w of every location the problem needs.
    """

    def __init__(self, problem: DesignProblem, catalogue, x, formulation: str, linear_solver: str,
                 analytic: bool):
        aw_locations = dict.fromkeys(problem.objective.locations)
        if any(m.kind == "aggregate" for m in catalogue):
            aw_locations.update(dict.fromkeys(c.name for c in problem.base_vehicle.components))
        aw2 = {loc: 0 for loc in aw_locations}
        self.m_syms, self.m_value, self.m_deriv, self.callbacks = [], [], [], []
        self.static, self.sigma = {}, {}
        for load_case in problem.load_cases:
            model = problem.base_model(load_case)
            self.static[load_case] = _static_view(model, problem, load_case, x, linear_solver)
            scen = [s for s in problem.scenarios if s.load_case == load_case]
            if not scen:
                continue
            needed = outputs_needed(catalogue, load_case) | {(ACCELERATION, loc) for loc in aw_locations}
            dyn = _Dynamics(model, problem, scen, needed)
            if formulation == "evaluator":
                numeric = _EvaluatorTerms(dyn, load_case)
                both = _MeanSquaresCallback(f"ms_jac_{load_case}", numeric, jacobian=True)
                values = _MeanSquaresCallback(f"ms_{load_case}", numeric, jacobian=False, partner=both)
                self.callbacks += [values, both]        # CasADi keeps no reference to them
                self.m_value.append(values(x))
                self.m_deriv.append(tuple(both(x)))
            else:
                self.m_value.append(dyn.mean_squares(x, formulation, linear_solver))
                if analytic:
                    self.m_deriv.append(dyn.mean_squares_and_jacobian(x, linear_solver))
            msym = ca.MX.sym(f"ms_{load_case}", len(scen) * dyn.n_out)
            self.m_syms.append(msym)
            for i, s in enumerate(scen):
                m = {key: msym[i * dyn.n_out + o] for o, key in enumerate(dyn.keys)}
                for loc in aw2:
                    aw2[loc] = aw2[loc] + s.weight * m[(ACCELERATION, loc)]
                self.sigma[s.label] = {key: ca.sqrt(val) for key, val in m.items() if key[0] != ACCELERATION}
        total_w = sum(s.weight for s in problem.scenarios)
        self.aw = {loc: ca.sqrt(aw2[loc] / total_w) for loc in aw2}


def _resolve_options(formulation, linear_solver, derivatives) -> tuple[str, str]:
    """Check the RideNLP options; fill in the default linear solver and derivatives."""
    if formulation not in FORMULATIONS:
        raise unknown_name_error("formulation", formulation, FORMULATIONS)
    derivatives = ("ad" if formulation == "direct" else "analytic") if derivatives is None else derivatives
    if derivatives not in ("analytic", "ad"):
        raise unknown_name_error("derivatives", derivatives, ("analytic", "ad"))
    if derivatives == "ad" and formulation == "evaluator":
        raise ParameterError("derivatives", derivatives, "the 'evaluator' formulation computes its "
                             "derivatives in closed form outside CasADi; use derivatives='analytic', "
                             "or 'ad' with the 'woodbury' or 'direct' formulation")
    if derivatives == "analytic" and formulation == "direct":
        raise ParameterError("derivatives", derivatives, "closed-form sensitivities exist for the "
                             "'evaluator' and 'woodbury' formulations only; use derivatives='ad' "
                             "with 'direct'")
    linear_solver = LINEAR_SOLVERS[formulation] if linear_solver is None else linear_solver
    if not isinstance(linear_solver, str) or not ca.has_linsol(linear_solver):
        raise ParameterError("linear_solver", linear_solver, "must be a CasADi linear-solver plugin "
                             "available here, e.g. 'lapackqr', 'lapacklu', 'qr' or 'csparse'")
    return linear_solver, derivatives


def solver_options(max_iter: int = 200, tol: float = 1e-8, ipopt_options: dict | None = None) -> dict:
    """nlpsol options: quiet IPOPT, limited-memory Hessian, tight constraint tolerances."""
    opts = {
        "ipopt.max_iter": int(max_iter),
        "ipopt.tol": float(tol),
        # Margins are relative to their limits; the defaults (1e-4, acceptable 1e-2) would
        # accept designs that break a limit by up to 1 %.
        "ipopt.constr_viol_tol": min(1e-8, 10 * float(tol)),
        "ipopt.acceptable_constr_viol_tol": 1e-7,
        "ipopt.hessian_approximation": "limited-memory",
        # IPOPT's own BFGS memory of 6 pairs. Measured against 20 on the default problem's 8
        # starts (the baseline and 7 Latin-hypercube points): 190 against 197 iterations, and
        # about 23 % less CPU time, since each iteration's back-solves grow with the memory;
        # the payload, robust and EU 4x2 studies' problems take as few or fewer iterations.
        "ipopt.limited_memory_max_history": 6,
        # The BFGS pairs enter the augmented system as extra rows ("extended": one MUMPS
        # factorisation and solve per step) rather than by Sherman-Morrison (one back-solve
        # per pair and step, each paying MUMPS's call overhead). Measured on the same 8
        # starts: the same iterates to rounding and about 30 % less CPU time.
        "ipopt.limited_memory_aug_solver": "extended",
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": False,
        "error_on_fail": False,
    }
    opts.update(ipopt_options or {})
    return opts


class _CasadiOps:
    """The few elementwise functions the shared formulas call, on CasADi symbols."""

    arctan = staticmethod(ca.atan)


def _static_view(model, problem: DesignProblem, load_case: str, x: ca.MX, linear_solver: str) -> StaticView:
    """Symbolic statics of a load case, levelling included (``truckride.physics.model.solve_statics``):
    the saddle system [[K(x), C^T], [C, 0]] [X; mu] = [f; 0] with K over the non-levelled
    elements, then offsets, tyre loads and heights as :meth:`DesignProblem._static_view`."""
    table = model.table
    free = np.where(table.levelled, 0.0, 1.0)
    K = ca.DM(table.assemble(_fixed(table.k, problem, model, "k") * free, table.c)[0])
    for j, e in _design_rows(problem, model, "k"):
        if free[e]:
            K = K + x[j] * ca.DM(np.outer(table.D[e], table.D[e]))
    n, C = table.D.shape[1], table.valve_rows
    f = ca.DM(model.gravity_load())
    if len(C):
        # Constraint rows scaled by the base stiffness scale, as in solve_statics (conditioning).
        sc = float(np.abs(np.diag(table.assemble(table.k * free, table.c)[0])).mean())
        A = ca.blockcat([[K, sc * ca.DM(C.T)], [sc * ca.DM(C), ca.DM.zeros(len(C), len(C))]])
        X = ca.solve(A, ca.vertcat(f, ca.DM.zeros(len(C))), linear_solver)[:n]
    else:
        X = ca.solve(K, f, linear_solver)
    ext = ca.mtimes(ca.DM(table.D), X)
    ext_ref = problem._reference_extension(load_case)
    offset = {name: -(ext[i] - ext_ref[i]) for i, name in enumerate(table.names)}
    # Tyre stiffnesses are never design variables, so the tyre forces are k_t times extension.
    tyre_N = {a.name: -table.k[table.index(f"{a.name}.tire")] * ext[table.index(f"{a.name}.tire")]
              for a in model.vehicle.axles}
    ref, X_ref = problem.reference_state
    there = height_points(ref.vehicle)
    heights, xs = {}, {}
    for name, (row, xp, _) in height_points(model.vehicle).items():
        heights[name] = there[name][2] + ca.mtimes(ca.DM(row).T, X) - float(there[name][0] @ X_ref)
        xs[name] = xp
    angles = {k: v * (180.0 / math.pi) for k, v in attitude(heights, xs, ops=_CasadiOps).items()}
    return StaticView(offset=offset, tyre_N=tyre_N, load_kg={a: v / GRAVITY for a, v in tyre_N.items()},
                      heights=heights, angles_deg=angles)
