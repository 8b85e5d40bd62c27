"""The CasADi/IPOPT search: the design problem as a smooth NLP with exact gradients.

The NLP is built from the same element table as the NumPy evaluator
(:class:`truckride.design.DesignProblem`). With fixed geometry every connection vector d is
constant, so for a design x (the k and c of some non-tyre elements)

    K(x) = K_fixed + sum_e k_e d_e d_e^T,     C(x) = C_fixed + sum_e c_e d_e d_e^T,

while M, A and B (tyres only) stay constant. CasADi has no complex numbers, so each
frequency's complex solve (K - w^2 M + jw C) X = (B + jw A) b is done in real form
(REFERENCE section 7)::

    [[K - w^2 M, -w C], [w C, K - w^2 M]] [Xr; Xi] = [Fr; Fi],

with one right-hand side per speed (b holds the axle delays exp(-jw T_i), paper eq. 7).
Two exact formulations: ``"direct"`` solves this 34 x 34 system at every frequency;
``"woodbury"`` (the default, faster) factorises the base vehicle's Z0 once,
numerically, and leaves only the r x r capacitance system of the r design elements
symbolic (Woodbury identity, Golub and Van Loan, Matrix Computations, sec. 2.1.4), in the
same real form. Each output is y = p(jw) (r_x X + r_u b), so its mean square on a scenario
is sum_f w_f G_road(f) |p|^2 |r_x X + r_u b|^2 (paper eq. 11), times |W(f)|^2 for the
ISO 2631-1 weighted accelerations: the quadrature of ``RideEvaluator.mean_squares``. The
statics K(x) X = f_gravity are symbolic too, since axle loads and static deflections depend
on k. Objective and margins follow ``DesignProblem._evaluate_block`` term by term; a margin
that the NumPy evaluator takes as a minimum over scenarios becomes one constraint g >= 0
per scenario. Optional upper bounds on quantities without a Constraints limit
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

import hashlib
import json
import math
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pandas as pd

from truckride import iso2631
from truckride.design import DesignProblem, limit_checks
from truckride.errors import ParameterError, unknown_name_error
from truckride.model import GRAVITY
from truckride.provenance import write_json, write_provenance
from truckride.response import ACCELERATION, STROKE, TYRE_FORCE, output_specs
from truckride.vehicle import Vehicle

#: Formulations of the frequency solve: "woodbury" (an r x r capacitance system per frequency
#: about the base vehicle, r = number of design elements) or "direct" (the full real-form
#: 34 x 34 system per frequency). Both are exact; "direct" is the independent check.
FORMULATIONS = ("woodbury", "direct")
#: Default CasADi linear solvers: Householder QR, backward stable without pivoting. CasADi's
#: own sparse "qr" is the fastest plugin for the small capacitance systems, LAPACK's for the
#: dense 34 x 34 ones.
LINEAR_SOLVERS = {"woodbury": "qr", "direct": "lapackqr"}
#: A design counts as feasible when every NumPy-evaluated margin is >= -FEASIBILITY_TOL.
#: Margins are relative to their limits, so 1e-6 is one millionth of a limit; IPOPT stops
#: on a binding constraint to within its own tolerance, which is far smaller.
FEASIBILITY_TOL = 1e-6
#: Lower bound of every g in the NLP: a margin of 1e-7 rather than 0, so that IPOPT's own
#: relaxation of bounds (bound_relax_factor 1e-8) and its constraint tolerance still leave
#: the NumPy-evaluated margins >= 0; the objective changes by far less than any tolerance.
CONSTRAINT_BACKOFF = 1e-7
#: Quantities :class:`RideNLP` and :func:`optimise` accept in ``upper_bounds``, with the
#: constraints each becomes. Both are maxima in the NumPy evaluator (``aw.components`` over
#: the components, ``dlc_max`` over axles and scenarios); bounding every part separately keeps
#: the constraints smooth where the largest part changes.
UPPER_BOUNDS = {
    "aw.components": "one per component: scenario-weighted RMS a_w of the component <= bound",
    "dlc_max": "one per axle and scenario: RMS dynamic tyre force / static tyre load <= bound",
}
#: IPOPT defaults with upper bounds: slacks start 1e-4 rather than 1e-2 (bound_push) inside
#: their bounds. The margins are relative to their limits, and a bounded quantity can vary by
#: less than 1 % over the whole design space (the components' a_w of a two-variable problem
#: spans 0.3 %); from a start that breaks the bound, a slack pushed 1 % inside is out of the
#: constraint's reach and IPOPT stopped at "local infeasibility" where SLSQP found the optimum.
BOUND_IPOPT_OPTIONS = {"ipopt.slack_bound_push": 1e-4, "ipopt.slack_bound_frac": 1e-4}
#: How ``optimise`` runs starts in parallel.
WORKERS = ("threads", "processes")
#: IPOPT return statuses that mean convergence.
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: IPOPT return statuses that mean it could not run at all (bad options, internal errors).
FAILED = ("Invalid_Option", "Invalid_Problem_Definition", "Not_Enough_Degrees_Of_Freedom",
          "Unrecoverable_Exception", "NonIpopt_Exception_Thrown", "Insufficient_Memory", "Internal_Error")


# --------------------------------------------------------------------------- the NLP
class RideNLP:
    """Objective and constraints of a design problem as CasADi functions.

    Parameters
    ----------
    problem : DesignProblem
        A problem whose variables are all non-tyre elements' stiffness or damping
        (``problem.fast``).
    formulation : {"woodbury", "direct"}
        How each frequency's response is solved (see ``FORMULATIONS``).
    linear_solver : str, optional
        CasADi linear-solver plugin for the frequency and static solves (default
        ``LINEAR_SOLVERS[formulation]``).
    derivatives : {"analytic", "ad"}, optional
        How IPOPT's gradient and Jacobian are computed. "analytic" (default with "woodbury"):
        the mean squares' sensitivities in closed form at every frequency (see
        :func:`_woodbury_frequency`), chained with CasADi AD through the rest; about 3 times
        cheaper than "ad", CasADi's forward AD through the frequency solves (the only choice
        with "direct").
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

    Raises
    ------
    ParameterError
        If a variable is not a non-tyre element's k or c, for unknown options, or for an
        unknown upper-bound quantity or a bound that is not a finite number > 0.
    """

    def __init__(self, problem: DesignProblem, formulation: str = "woodbury", linear_solver: str | None = None,
                 derivatives: str | None = None, upper_bounds: dict | None = None):
        t0 = time.perf_counter()
        linear_solver, derivatives = _resolve_options(formulation, linear_solver, derivatives)
        upper_bounds = check_upper_bounds(upper_bounds)
        first = next(iter(problem.load_cases))
        mapping = problem.element_map(problem.base_model(first))
        bad = [n for n, m in zip(problem.names, mapping) if m is None]
        if bad:
            raise ParameterError("variable", bad[0], "the NLP needs every variable to be the stiffness or "
                                 "damping of a non-tyre element (e.g. 'seat.stiffness'); positions and "
                                 "tyre parameters are not supported")
        self.problem = problem
        self.formulation = formulation
        self.linear_solver = linear_solver
        self.derivatives = derivatives
        self.upper_bounds = upper_bounds
        n = len(problem.variables)
        x = ca.MX.sym("x", n)
        c = problem.constraints
        names: list[str] = []
        margin_of: list[str] = []
        g: list[ca.MX] = []
        aw2 = {loc: 0 for loc in problem.objective.locations}
        # The components of the first load case, as DesignProblem names aw.components' parts.
        components = [comp.name for comp in problem.load_cases[first].components]
        if "aw.components" in upper_bounds:
            aw2.update({comp: 0 for comp in components if comp not in aw2})
        # Mean squares enter the objective and constraints as symbols m; m(x) and, for analytic
        # derivatives, dm/dx are computed apart and substituted.
        m_syms, m_value, m_deriv = [], [], []

        def add(margin, value, label=None):
            name = margin if label is None else f"{margin}@{label}"
            if name in names:                    # two scenarios with the same label
                name = f"{name}#{sum(nm.startswith(name) for nm in names)}"
            names.append(name)
            margin_of.append(margin)
            g.append(value)

        for load_case in problem.load_cases:
            model = problem.base_model(load_case)
            table = model.table
            statics = _statics(model, problem, x, linear_solver)
            limits = c.axle_limits.for_vehicle(model.vehicle)
            for name, rows, limit in limit_checks(limits, [a.name for a in model.vehicle.axles]):
                load_kg = ca.sum1(statics["tyre_N"][rows]) / GRAVITY
                add(f"axle_load.{name}.{load_case}", (limit - load_kg) / limit)
            for e in problem.touched_elements(load_case):
                limit = c.static_deflection_m.get(table.kinds[e])
                if limit is not None:
                    add(f"static_deflection.{table.names[e]}.{load_case}",
                        (limit - statics["deflection"][e]) / limit)
            scen = [s for s in problem.scenarios if s.load_case == load_case]
            if not scen:
                continue
            dyn = _Dynamics(model, problem, scen, upper_bounds)
            m_value.append(dyn.mean_squares(x, formulation, linear_solver))
            if derivatives == "analytic":
                m_deriv.append(dyn.mean_squares_and_jacobian(x, linear_solver))
            msym = ca.MX.sym(f"ms_{load_case}", len(scen) * dyn.n_out)
            m_syms.append(msym)
            fw_static = statics["deflection"][table.index("fifth_wheel")]
            ks = c.sigma_factor
            for i, s in enumerate(scen):
                m = {key: msym[i * dyn.n_out + o] for o, key in enumerate(dyn.keys)}
                for loc in aw2:
                    aw2[loc] = aw2[loc] + s.weight * m[(ACCELERATION, loc)]
                fw = fw_static + ks * ca.sqrt(m[(STROKE, "fifth_wheel")])
                add("fifth_wheel_stroke", (c.fifth_wheel_stroke_m - fw) / c.fifth_wheel_stroke_m, s.label)
                seat = ks * ca.sqrt(m[(STROKE, "seat")])
                add("seat_travel", (c.seat_travel_m - seat) / c.seat_travel_m, s.label)
                for comp in model.vehicle.components:
                    travel = ks * ca.sqrt(m[(STROKE, f"{comp.name}.mount")])
                    add(f"component_travel.{comp.name}",
                        (c.component_travel_m - travel) / c.component_travel_m, s.label)
                if c.tyre_contact:
                    for t, axle in enumerate(model.vehicle.axles):
                        dlc = ca.sqrt(m[(TYRE_FORCE, axle.name)]) / statics["tyre_N"][t]
                        add(f"tyre_contact.{axle.name}", 1.0 - ks * dlc, s.label)
                if "dlc_max" in upper_bounds:
                    bound = upper_bounds["dlc_max"]
                    for t, axle in enumerate(model.vehicle.axles):
                        dlc = ca.sqrt(m[(TYRE_FORCE, axle.name)]) / statics["tyre_N"][t]
                        add(f"bound.dlc_max.{axle.name}", (bound - dlc) / bound, s.label)
                        margin_of[-1] = "bound.dlc_max"
        total_w = sum(s.weight for s in problem.scenarios)
        objective = sum(w * ca.sqrt(aw2[loc] / total_w) for loc, w in problem.objective.locations.items())
        if "aw.components" in upper_bounds:
            bound = upper_bounds["aw.components"]
            for comp in components:
                add(f"bound.aw.{comp}", (bound - ca.sqrt(aw2[comp] / total_w)) / bound)
                margin_of[-1] = "bound.aw.components"
        self.constraint_names = names
        self.margin_of = margin_of
        m = ca.vertcat(*m_syms)
        G = ca.vertcat(*g)
        terms = ca.Function("ride_terms", [x, m], [objective, G])
        self.function = ca.Function("ride_nlp", [x], terms(x, ca.vertcat(*m_value)), ["x"], ["objective", "g"])

        u = ca.MX.sym("u", n)
        xu = self.from_unit(u)
        J, Gu = self.function(xu)
        self.function_unit = ca.Function("ride_nlp_unit", [u], [J, Gu], ["u"], ["objective", "g"])
        self._u, self._J, self._G = u, J, Gu
        if derivatives == "analytic":
            # Chain rule: d[J; g]/dx = dH/dx + dH/dm dm/dx with H = terms, m = m(x).
            H = ca.vertcat(objective, G)
            terms_jac = ca.Function("ride_terms_jac", [x, m], [objective, G, ca.jacobian(H, x), ca.jacobian(H, m)])
            m_x = ca.vertcat(*[d[0] for d in m_deriv])
            dm_dx = ca.vertcat(*[d[1] for d in m_deriv])
            Jd, Gd, Hx, Hm = terms_jac(x, m_x)
            deriv = ca.Function("ride_nlp_derivatives", [x], [Jd, Gd, Hx + ca.mtimes(Hm, dm_dx)])
            Jd, Gd, full = deriv(xu)
            full = full * ca.repmat(self._dx_du(u, xu).T, full.shape[0], 1)
            self._dJ, self._dG = full[0, :].T, full[1:, :]
            self._Jd, self._Gd = Jd, Gd
        else:
            self._dJ, self._dG = ca.gradient(J, u), ca.jacobian(Gu, u)
            self._Jd, self._Gd = J, Gu
        self.build_time_s = time.perf_counter() - t0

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

    def evaluate(self, design) -> dict[str, Any]:
        """Objective, every g entry and every NumPy-style margin (min over scenarios) at a design.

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


def check_upper_bounds(upper_bounds) -> dict[str, float]:
    """Validated ``upper_bounds`` (see :class:`RideNLP`): a dict of float by quantity name.

    Raises
    ------
    ParameterError
        For a name not in ``UPPER_BOUNDS`` or a bound that is not a finite number > 0 (the
        constraints are scaled by the bound).
    """
    if upper_bounds is None:
        return {}
    if not isinstance(upper_bounds, dict):
        raise ParameterError("upper_bounds", upper_bounds, "must be a dict of quantity name -> bound")
    out = {}
    for name, bound in upper_bounds.items():
        if name not in UPPER_BOUNDS:
            raise unknown_name_error("upper bound quantity", name, UPPER_BOUNDS)
        if isinstance(bound, bool) or not isinstance(bound, (int, float, np.floating, np.integer)) \
                or not math.isfinite(bound) or bound <= 0:
            raise ParameterError(f"upper_bounds.{name}", bound, "must be a finite number > 0")
        out[name] = float(bound)
    return out


def bound_margins(metrics, upper_bounds: dict) -> dict:
    """NumPy margins of the upper bounds, ``(bound - value) / bound`` by ``bound.<quantity>``.

    ``metrics`` is ``DesignProblem.evaluate`` or ``evaluate_batch`` output, whose
    ``aw.components`` and ``dlc_max`` are the maxima of the parts the NLP bounds one by one.
    """
    return {f"bound.{name}": (b - metrics[name]) / b for name, b in upper_bounds.items()}


def _resolve_options(formulation, linear_solver, derivatives) -> tuple[str, str]:
    """Check the RideNLP options; fill in the default linear solver and derivatives."""
    if formulation not in FORMULATIONS:
        raise unknown_name_error("formulation", formulation, FORMULATIONS)
    derivatives = ("analytic" if formulation == "woodbury" else "ad") if derivatives is None else derivatives
    if derivatives not in ("analytic", "ad"):
        raise unknown_name_error("derivatives", derivatives, ("analytic", "ad"))
    if derivatives == "analytic" and formulation != "woodbury":
        raise ParameterError("derivatives", derivatives, "closed-form sensitivities exist for the "
                             "'woodbury' formulation only; use derivatives='ad' with 'direct'")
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
        # A BFGS memory of 20 instead of 6 about halves the iterations on the default
        # 12-variable problem (25-35 instead of 35-55 from the same starts).
        "ipopt.limited_memory_max_history": 20,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": False,
        "error_on_fail": False,
    }
    opts.update(ipopt_options or {})
    return opts


def _statics(model, problem: DesignProblem, x: ca.MX, linear_solver: str) -> dict:
    """Symbolic statics K(x) X = f_gravity: element deflections and tyre loads (N)."""
    table = model.table
    K = ca.DM(table.assemble(_fixed(table.k, problem, model, "k"), table.c)[0])
    for j, e in _design_rows(problem, model, "k"):
        K = K + x[j] * ca.DM(np.outer(table.D[e], table.D[e]))
    disp = ca.solve(K, ca.DM(model.gravity_load()), linear_solver)
    ext = ca.mtimes(ca.DM(table.D), disp)
    tyres = np.where(table.kinds == "tire")[0]
    # Tyre stiffnesses are never design variables, so the tyre forces are k_t times extension.
    tyre_N = -ca.DM(table.k[tyres]) * ext[tyres.tolist()]
    return {"deflection": -ext, "tyre_N": tyre_N}


def _design_rows(problem: DesignProblem, model, which: str) -> list[tuple[int, int]]:
    """(variable column, element row) of the variables that set an element's k or c."""
    mapping = problem.element_map(model)
    return [(j, model.table.index(m[0])) for j, m in enumerate(mapping) if m[1] == which]


def _fixed(values: np.ndarray, problem, model, which: str) -> np.ndarray:
    """Element k or c with the design elements' entries zeroed (they enter symbolically)."""
    out = values.copy()
    for _, e in _design_rows(problem, model, which):
        out[e] = 0.0
    return out


def _needed_outputs(model, problem: DesignProblem, upper_bounds=()):
    """The output specs the objective, constraints and upper bounds use."""
    want = {(ACCELERATION, loc) for loc in problem.objective.locations}
    want |= {(STROKE, "fifth_wheel"), (STROKE, "seat")}
    want |= {(STROKE, f"{comp.name}.mount") for comp in model.vehicle.components}
    if problem.constraints.tyre_contact or "dlc_max" in upper_bounds:
        want |= {(TYRE_FORCE, a.name) for a in model.vehicle.axles}
    if "aw.components" in upper_bounds:
        want |= {(ACCELERATION, comp.name) for comp in model.vehicle.components}
    return [o for o in output_specs(model) if (o.quantity, o.location) in want]


class _Dynamics:
    """Numeric data of one load case's scenarios: outputs, speeds, axle delays, weights.

    The mean square of output o on scenario j is ``sum(power[o] * Q[j][o])`` over the
    (frequency, speed) columns of the mapped per-frequency ``power`` = |r_x X + r_u b|^2.
    """

    def __init__(self, model, problem: DesignProblem, scen, upper_bounds=()):
        self.model, self.problem, self.scen = model, problem, scen
        grid = problem.grid
        f = grid.f
        self.w = w = 2 * np.pi * f
        self.speeds = speeds = sorted({sc.speed_kmh for sc in scen})
        self.specs = specs = _needed_outputs(model, problem, upper_bounds)
        self.keys = [(o.quantity, o.location) for o in specs]
        self.n_out = no = len(specs)
        T = np.array([(model.axle_x - model.axle_x[0]) / (v / 3.6) for v in speeds])     # (ns, 5)
        self.b = np.exp(-1j * w[:, None, None] * T.T[None])                               # (nf, 5, ns)
        nf, ns = len(f), len(speeds)
        poly = np.array([o.poly for o in specs])
        # |p(jw)|^2 of y = p(s) (r_x X + r_u U): the polynomial factor moves into the weights.
        p2 = (poly[None, :, 0] - poly[None, :, 2] * w[:, None] ** 2) ** 2 + (poly[None, :, 1] * w[:, None]) ** 2
        acc = np.array([o.quantity == ACCELERATION for o in specs])
        W2 = np.abs(iso2631.weighting(f, problem.objective.weighting)) ** 2
        self.Q = []
        for sc in scen:
            q = grid.weights * np.asarray(sc.road.temporal_psd(f, sc.speed_kmh / 3.6))    # (nf,)
            qo = q[:, None] * p2 * np.where(acc[None, :], W2[:, None], 1.0)              # (nf, no)
            Q = np.zeros((no, nf, ns))
            Q[:, :, speeds.index(sc.speed_kmh)] = qo.T
            self.Q.append(Q.reshape(no, nf * ns))                                         # column f * ns + speed

    def mean_squares(self, x, formulation: str, linear_solver: str) -> ca.MX:
        """Mean squares, scenario-major (n_scenario * n_out), as an expression of x."""
        if formulation == "woodbury":
            power = _woodbury_frequency(self, x, linear_solver, derivative=False)
        else:
            power = _direct_frequency(self, x, linear_solver)
        return ca.vertcat(*[ca.sum2(power * ca.DM(Q)) for Q in self.Q])

    def mean_squares_and_jacobian(self, x, linear_solver: str) -> tuple[ca.MX, ca.MX]:
        """Mean squares and their Jacobian with respect to x from closed-form sensitivities."""
        power, dpower, dq_dx = _woodbury_frequency(self, x, linear_solver, derivative=True)
        nq = dq_dx.shape[0]
        # dpower columns: (f * ns + speed) * nq + q; sum over frequencies and speeds with Q.
        total = _column_sums(self.Q[0].shape[1], nq)
        ms, dms = [], []
        for Q in self.Q:
            ms.append(ca.sum2(power * ca.DM(Q)))
            dms.append(ca.mtimes(ca.mtimes(dpower * ca.DM(np.repeat(Q, nq, axis=1)), total), ca.DM(dq_dx)))
        return ca.vertcat(*ms), ca.vertcat(*dms)


def _column_sums(blocks: int, size: int) -> ca.DM:
    """Sparse (blocks * size, size) stack of identities: sums every size-th column."""
    rows = np.arange(blocks * size)
    cols = np.tile(np.arange(size), blocks)
    order = np.lexsort((rows, cols))                 # column-major, as CasADi stores
    colind = np.searchsorted(cols[order], np.arange(size + 1))
    sp = ca.Sparsity(blocks * size, size, colind.tolist(), rows[order].tolist())
    return ca.DM(sp, np.ones(blocks * size))


def _road_terms(model, specs, w, b):
    """Numeric per-frequency terms: force F = (B + jw A) b (nf, 17, ns), road part r_u b (nf, no, ns)."""
    s = 1j * w
    F = np.einsum("ij,fjs->fis", model.B, b) + s[:, None, None] * np.einsum("ij,fjs->fis", model.A, b)
    U = np.einsum("oj,fjs->fos", np.array([o.row_u for o in specs]), b)
    return F, U


def _hstack(a: np.ndarray) -> ca.DM:
    """(nf, m, k) -> DM (m, nf * k): the layout of a mapped function's inputs."""
    return ca.DM(np.hstack(list(a)))


def _direct_frequency(dyn: _Dynamics, x, linear_solver):
    """|r_x X + r_u b|^2 (n_out, nf * ns) from the full real-form 34 x 34 solve at every frequency."""
    model, problem, specs, w, b = dyn.model, dyn.problem, dyn.specs, dyn.w, dyn.b
    table = model.table
    n = table.D.shape[1]
    no, ns = len(specs), b.shape[2]
    Rx = np.array([o.row_x for o in specs])
    xs = ca.MX.sym("x", x.shape[0])
    ws = ca.MX.sym("w")
    rhs = ca.MX.sym("rhs", 2 * n, ns)
    ub = ca.MX.sym("ub", 2 * no, ns)
    K0, C0, _, _ = table.assemble(_fixed(table.k, problem, model, "k"), _fixed(table.c, problem, model, "c"))
    K, C = ca.DM(K0), ca.DM(C0)
    for j, e in _design_rows(problem, model, "k"):
        K = K + xs[j] * ca.DM(np.outer(table.D[e], table.D[e]))
    for j, e in _design_rows(problem, model, "c"):
        C = C + xs[j] * ca.DM(np.outer(table.D[e], table.D[e]))
    Zr = K - ws**2 * ca.DM(model.M)
    Zi = ws * C
    X = ca.solve(ca.blockcat([[Zr, -Zi], [Zi, Zr]]), rhs, linear_solver)
    zr = ca.mtimes(ca.DM(Rx), X[:n, :]) + ub[:no, :]
    zi = ca.mtimes(ca.DM(Rx), X[n:, :]) + ub[no:, :]
    one = ca.Function("ride_frequency", [xs, ws, rhs, ub], [zr**2 + zi**2])
    F, U = _road_terms(model, specs, w, b)
    return one.map(len(w))(x, ca.DM(w).T, _hstack(np.concatenate([F.real, F.imag], axis=1)),
                           _hstack(np.concatenate([U.real, U.imag], axis=1)))


def _woodbury_frequency(dyn: _Dynamics, x, linear_solver, derivative: bool):
    """|r_x X + r_u b|^2 (n_out, nf * ns) by the Woodbury identity about the base vehicle.

    With Z = Z0 + D^T Delta D, Delta = diag(dk + jw dc) over the r design elements (rows D),
    X = X0 - Z0^-1 D^T y with (I + Delta G) y = Delta D X0 and G = D Z0^-1 D^T (Golub and
    Van Loan, Matrix Computations, sec. 2.1.4): exact, and only the r x r capacitance system
    L = I + Delta G (2r x 2r in real form) depends on the design; Z0 is factorised once,
    numerically. z = r_x X + r_u b = z0 - E y with E = r_x Z0^-1 D^T.

    With ``derivative``, also the closed-form sensitivities: dL = dDelta G gives
    dy = L^-1 dDelta (D X) with D X = P0 - G y, so dz/dDelta_e = -W[:, e] (D X)[e, :] with
    W = E L^-1, and d|z|^2 = 2 Re(conj(z) dz), dDelta_e = d(dk_e) + jw d(dc_e). Returns then
    (power, dpower, dq_dx): dpower (n_out, nf * ns * 2r) by q = (dk, dc) of the elements, and
    the constant dq/dx (2r, n_var).
    """
    model, problem, specs, w, b = dyn.model, dyn.problem, dyn.specs, dyn.w, dyn.b
    table = model.table
    mapping = problem.element_map(model)
    elements = sorted({m[0] for m in mapping}, key=table.names.index)
    rows = [table.index(e) for e in elements]
    r, no, ns = len(rows), len(specs), b.shape[2]
    D = table.D[rows]
    dk = [0.0] * r
    dc = [0.0] * r
    dq_dx = np.zeros((2 * r, x.shape[0]))
    for j, (e, which) in enumerate(mapping):
        i = elements.index(e)
        if which == "k":
            dk[i] = x[j] - table.k[rows[i]]
            dq_dx[i, j] = 1.0
        else:
            dc[i] = x[j] - table.c[rows[i]]
            dq_dx[r + i, j] = 1.0

    s = 1j * w
    Z0 = model.K[None] + s[:, None, None] * model.C[None] + (s**2)[:, None, None] * model.M[None]
    F, U = _road_terms(model, specs, w, b)
    sol = np.linalg.solve(Z0, np.concatenate([F, np.broadcast_to(D.T, (len(w),) + D.T.shape)], axis=2))
    X0, ZD = sol[..., :ns], sol[..., ns:]
    Rx = np.array([o.row_x for o in specs])
    G, P0, E, z0 = D @ ZD, D @ X0, Rx @ ZD, Rx @ X0 + U

    # One frequency in real form: L = I + Delta G, R = Delta P0, z = z0 - E y.
    sk, sc, sw = ca.MX.sym("dk", r), ca.MX.sym("dc", r), ca.MX.sym("w")
    Gr, Gi = ca.MX.sym("Gr", r, r), ca.MX.sym("Gi", r, r)
    Pr, Pi = ca.MX.sym("Pr", r, ns), ca.MX.sym("Pi", r, ns)
    Er, Ei = ca.MX.sym("Er", no, r), ca.MX.sym("Ei", no, r)
    zr0, zi0 = ca.MX.sym("zr", no, ns), ca.MX.sym("zi", no, ns)
    a, bw = ca.repmat(sk, 1, r), sw * ca.repmat(sc, 1, r)
    Lr, Li = ca.DM.eye(r) + a * Gr - bw * Gi, a * Gi + bw * Gr
    a2, b2 = ca.repmat(sk, 1, ns), sw * ca.repmat(sc, 1, ns)
    L = ca.blockcat([[Lr, -Li], [Li, Lr]])
    R = ca.vertcat(a2 * Pr - b2 * Pi, a2 * Pi + b2 * Pr)
    # The real form of L^-1 is the inverse of L's real form: one factorisation gives y and L^-1.
    S = ca.solve(L, ca.horzcat(R, ca.DM.eye(2 * r)) if derivative else R, linear_solver)
    yr, yi = S[:r, :ns], S[r:, :ns]
    zr = zr0 - ca.mtimes(Er, yr) + ca.mtimes(Ei, yi)
    zi = zi0 - ca.mtimes(Er, yi) - ca.mtimes(Ei, yr)
    outputs = [zr**2 + zi**2]
    if derivative:
        Ar, Ai = S[:r, ns:ns + r], S[r:, ns:ns + r]
        Wr = ca.mtimes(Er, Ar) - ca.mtimes(Ei, Ai)
        Wi = ca.mtimes(Er, Ai) + ca.mtimes(Ei, Ar)
        Xr = Pr - (ca.mtimes(Gr, yr) - ca.mtimes(Gi, yi))                 # D X, real and imaginary
        Xi = Pi - (ca.mtimes(Gr, yi) + ca.mtimes(Gi, yr))
        cols = []
        for k in range(ns):
            pr, pi = ca.repmat(Xr[:, k].T, no, 1), ca.repmat(Xi[:, k].T, no, 1)
            dzr, dzi = -(Wr * pr - Wi * pi), -(Wr * pi + Wi * pr)
            zrk, zik = ca.repmat(zr[:, k], 1, r), ca.repmat(zi[:, k], 1, r)
            cols += [2 * (zrk * dzr + zik * dzi), 2 * sw * (zik * dzr - zrk * dzi)]
        outputs.append(ca.horzcat(*cols))
    one = ca.Function("ride_frequency", [sk, sc, sw, Gr, Gi, Pr, Pi, Er, Ei, zr0, zi0], outputs)
    out = one.map(len(w))(ca.vertcat(*dk), ca.vertcat(*dc), ca.DM(w).T, _hstack(G.real), _hstack(G.imag),
                          _hstack(P0.real), _hstack(P0.imag), _hstack(E.real), _hstack(E.imag),
                          _hstack(z0.real), _hstack(z0.imag))
    return (out[0], out[1], dq_dx) if derivative else out


# --------------------------------------------------------------------------- solving
_WORKER_CACHE: dict[str, tuple[RideNLP, Any]] = {}
#: Solvers kept per process; sweeps that change a limit build a new one each time.
_CACHE_SIZE = 8


def _problem_key(problem: DesignProblem, settings: dict) -> str:
    text = json.dumps([problem.to_config(), settings], sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _solver_for(problem: DesignProblem, settings: dict):
    """The RideNLP and its nlpsol for a problem, built once per process; and the build time
    (0 when cached)."""
    key = _problem_key(problem, settings)
    if key in _WORKER_CACHE:
        return _WORKER_CACHE[key] + (0.0,)
    t0 = time.perf_counter()
    nlp = RideNLP(problem, settings["formulation"], settings["linear_solver"], settings["derivatives"],
                  settings.get("upper_bounds"))
    solver = nlp.solver(settings["max_iter"], settings["tol"], settings["ipopt_options"])
    while len(_WORKER_CACHE) >= _CACHE_SIZE:
        _WORKER_CACHE.pop(next(iter(_WORKER_CACHE)))
    _WORKER_CACHE[key] = (nlp, solver)
    return nlp, solver, time.perf_counter() - t0


_THREAD_SOLVERS: dict[tuple[str, int], Any] = {}


def _thread_solvers(problem: DesignProblem, settings: dict, n: int) -> tuple[list, float]:
    """``n`` nlpsol instances of one RideNLP, one per thread, built (once per process) in the
    calling thread; and the build time (0 when all were cached).

    An nlpsol keeps its work arrays with it, so threads never share one; the symbolic RideNLP
    they are built from is shared.
    """
    t0 = time.perf_counter()
    key = _problem_key(problem, settings)
    nlp, first, _ = _solver_for(problem, settings)
    solvers = [first]
    for slot in range(1, n):
        if (key, slot) not in _THREAD_SOLVERS:
            if len(_THREAD_SOLVERS) >= _CACHE_SIZE * 4:
                _THREAD_SOLVERS.clear()
            _THREAD_SOLVERS[(key, slot)] = nlp.solver(settings["max_iter"], settings["tol"],
                                                      settings["ipopt_options"])
        solvers.append(_THREAD_SOLVERS[(key, slot)])
    return solvers, time.perf_counter() - t0


def _solve_starts_threaded(problem: DesignProblem, U0: np.ndarray, settings: dict, n_threads: int) -> list:
    """Every start on ``n_threads`` threads of this process, each pulling the next start.

    CasADi releases the GIL while an nlpsol runs (measured: ``studies/optimise_casadi.py``),
    so the threads solve in parallel without worker processes to start or problems to pickle.
    """
    import threading

    n_threads = max(1, min(n_threads, len(U0)))
    t0 = time.perf_counter()
    try:
        solvers, build = _thread_solvers(problem, settings, n_threads)
    except RuntimeError as exc:
        return [_failed_start(u0, exc, time.perf_counter() - t0) for u0 in U0]
    runs: list = [None] * len(U0)
    lock = threading.Lock()
    todo = iter(range(len(U0)))

    def worker(solver):
        while True:
            with lock:
                i = next(todo, None)
            if i is None:
                return
            runs[i] = _run_solver(solver, U0[i], time.perf_counter())
            runs[i]["build_time_s"] = 0.0

    threads = [threading.Thread(target=worker, args=(sv,), daemon=True) for sv in solvers]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    first = min(range(len(runs)), key=lambda i: (runs[i]["thread_start_s"], i))
    runs[first]["build_time_s"] = build
    return runs


def _failed_start(u0, exc, elapsed) -> dict:
    out = _empty_run(u0)
    out.update(status="solver failed", error=f"solver failed: {_casadi_error(exc)}", time_s=elapsed)
    return out


def _empty_run(u0) -> dict:
    return {"u": np.asarray(u0, dtype=float), "status": "", "iterations": 0, "nlp_objective": math.nan,
            "error": None, "pid": os.getpid(), "build_time_s": math.nan,
            "n_f": 0, "n_g": 0, "n_grad_f": 0, "n_jac_g": 0}


def _run_solver(solver, u0, t0: float) -> dict:
    """One IPOPT run from ``u0``; CasADi errors become a "solver failed: ..." status."""
    out = _empty_run(u0)
    out["thread_start_s"] = t0
    try:
        t1 = time.perf_counter()
        sol = solver(x0=u0, lbx=0.0, ubx=1.0, lbg=CONSTRAINT_BACKOFF, ubg=math.inf)
        stats = solver.stats()
        out.update(u=np.asarray(sol["x"]).ravel(), status=str(stats.get("return_status", "unknown")),
                   iterations=int(stats.get("iter_count", 0)), nlp_objective=float(sol["f"]),
                   solve_time_s=time.perf_counter() - t1,
                   **{f"n_{k}": int(stats.get(f"n_call_nlp_{k}", 0)) for k in ("f", "g", "grad_f", "jac_g")})
    except RuntimeError as exc:
        out.update(status="solver failed", error=f"solver failed: {_casadi_error(exc)}")
    out["time_s"] = time.perf_counter() - t0
    return out


def _solve_start(problem: DesignProblem, u0: np.ndarray, settings: dict) -> dict:
    """Solve from one start (unit-cube coordinates); picklable entry point for worker processes.

    CasADi errors become a "solver failed: ..." status instead of an exception.
    """
    t0 = time.perf_counter()
    out = _empty_run(u0)
    try:
        nlp, solver, out["build_time_s"] = _solver_for(problem, settings)
        t1 = time.perf_counter()
        sol = solver(x0=u0, lbx=0.0, ubx=1.0, lbg=CONSTRAINT_BACKOFF, ubg=math.inf)
        stats = solver.stats()
        out.update(u=np.asarray(sol["x"]).ravel(), status=str(stats.get("return_status", "unknown")),
                   iterations=int(stats.get("iter_count", 0)), nlp_objective=float(sol["f"]),
                   solve_time_s=time.perf_counter() - t1,
                   **{f"n_{k}": int(stats.get(f"n_call_nlp_{k}", 0)) for k in ("f", "g", "grad_f", "jac_g")})
    except RuntimeError as exc:
        out.update(status="solver failed", error=f"solver failed: {_casadi_error(exc)}")
    out["time_s"] = time.perf_counter() - t0
    return out


def _casadi_error(exc: Exception) -> str:
    """The informative line of a CasADi error, without the C++ source locations."""
    lines = [re.sub(r"^.*?\.[ch]pp:\d+:\s*", "", ln).strip() for ln in str(exc).splitlines()]
    useful = [ln for ln in lines if ln and not ln.startswith(("Error in Function", "Error calling"))]
    return useful[0] if useful else next((ln for ln in lines if ln), type(exc).__name__)


@dataclass
class NLPResult:
    """Outcome of :func:`optimise`.

    Attributes
    ----------
    x : dict of str to float
        The best design by variable name.
    vehicle : Vehicle
        ``problem.vehicle(x)`` (first load case).
    toml : str
        That vehicle as TOML.
    objective : float
        NumPy-evaluated objective of the best design.
    margins : dict of str to float
        Every constraint margin of the best design, NumPy-evaluated (``DesignProblem.evaluate``).
    metrics : dict
        The full NumPy evaluation of the best design.
    status : str
        IPOPT return status of the best start (e.g. "Solve_Succeeded",
        "Infeasible_Problem_Detected", "Maximum_Iterations_Exceeded"), or
        "solver failed: <reason>" when CasADi raised an error.
    iterations : int
        IPOPT iterations of the best start.
    wall_time_s : float
        Total wall time, build included.
    success : bool
        The best start converged and its design is feasible when re-evaluated.
    message : str
        What happened, in words.
    history : pandas.DataFrame
        One row per start: start and end design (``start.<name>``, ``end.<name>``), NumPy
        objective and min margin of both, ``feasible`` and ``start_feasible`` (NumPy
        re-evaluation, within ``FEASIBILITY_TOL``), IPOPT ``status``, ``iterations``, calls of
        the objective, constraints, gradient and Jacobian (``n_f``, ``n_g``, ``n_grad_f``,
        ``n_jac_g``), ``time_s``, ``build_time_s`` (0 when the process had the solver cached)
        and the worker ``pid``.
    baseline_objective : float
        Objective of ``problem.baseline()``.
    info : dict
        Settings, build time, load average and other run metadata.
    """

    x: dict
    vehicle: Vehicle
    toml: str
    objective: float
    margins: dict
    metrics: dict
    status: str
    iterations: int
    wall_time_s: float
    success: bool
    message: str
    history: pd.DataFrame
    baseline_objective: float
    info: dict = field(default_factory=dict)
    problem_config: dict = field(default_factory=dict, repr=False)

    @property
    def binding(self) -> list[str]:
        """Margins within 1e-4 of their limit at the best design."""
        return sorted(n for n, m in self.margins.items() if abs(m) <= 1e-4)

    def to_dict(self) -> dict:
        """JSON-ready summary (no history)."""
        return {"x": self.x, "objective": self.objective, "baseline_objective": self.baseline_objective,
                "status": self.status, "iterations": self.iterations, "wall_time_s": self.wall_time_s,
                "success": self.success, "message": self.message, "binding": self.binding,
                "margins": self.margins, "metrics": self.metrics, "info": self.info}

    def save(self, out_dir: str | Path) -> Path:
        """Write best.toml, best.json, history.csv and provenance.json into ``out_dir``."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        self.vehicle.to_toml(out / "best.toml", header=(
            f"Best design of the CasADi/IPOPT search (truckride.nlp): objective {self.objective:.6g} m/s^2 "
            f"(baseline {self.baseline_objective:.6g}), status {self.status}."))
        write_json(out / "best.json", self.to_dict())
        self.history.to_csv(out / "history.csv", index=False)
        write_provenance(out, config=self.problem_config, wall_time_s=self.wall_time_s, nlp=self.info)
        return out


def latin_hypercube_starts(problem: DesignProblem, n: int, seed: int = 0) -> np.ndarray:
    """``n`` designs from a Latin hypercube on the unit cube (scipy.stats.qmc), in variable units."""
    from scipy.stats import qmc
    if n <= 0:
        return np.empty((0, len(problem.variables)))
    u = qmc.LatinHypercube(d=len(problem.variables), seed=seed).random(n)
    return np.column_stack([v.from_unit(u[:, j]) for j, v in enumerate(problem.variables)])


def optimise(problem: DesignProblem, n_starts: int = 8, starts=None, seed: int = 0, n_jobs: int = 1,
             max_iter: int = 200, tol: float = 1e-8, ipopt_options: dict | None = None,
             formulation: str = "woodbury", linear_solver: str | None = None,
             derivatives: str | None = None, upper_bounds: dict | None = None,
             workers: str = "threads") -> NLPResult:
    """Minimise the problem's objective subject to its constraints with IPOPT, multi-start.

    Parameters
    ----------
    problem : DesignProblem
        Variables must be non-tyre elements' k or c (``problem.fast``).
    n_starts : int
        Number of starts when ``starts`` is None: the baseline plus ``n_starts - 1`` Latin
        hypercube points.
    starts : array_like (n, n_var), optional
        Start designs in variable units (e.g. the best grid points), used instead.
    seed : int
        Seed of the Latin hypercube.
    n_jobs : int
        Starts run at once (-1: one per core).
    workers : {"threads", "processes"}
        With ``n_jobs > 1``: "threads" (default) runs the starts on threads of this process,
        one nlpsol each from one symbolic build (CasADi releases the GIL while IPOPT runs);
        "processes" on joblib's loky worker processes, each building its own solver once and
        keeping it for later calls. Threads start in no time and pickle nothing: measured in
        ``studies/optimise_casadi.py``.
    max_iter, tol : int, float
        IPOPT iteration limit and tolerance.
    ipopt_options : dict, optional
        Extra nlpsol/IPOPT options (override the defaults of :func:`solver_options` and,
        with ``upper_bounds``, of ``BOUND_IPOPT_OPTIONS``).
    formulation, linear_solver, derivatives : str, optional
        Passed to :class:`RideNLP`.
    upper_bounds : dict of str to float, optional
        Extra constraints ``quantity <= bound`` (``UPPER_BOUNDS``, e.g.
        ``{"aw.components": 0.7}``), passed to :class:`RideNLP`. A design is then feasible
        only if it also meets them when re-evaluated: their NumPy margins
        (``bound.<quantity>``, see :func:`bound_margins`) join ``margins`` and the history's
        ``min_margin``, ``binding`` and ``feasible``.

    Returns
    -------
    NLPResult
        The best start's design re-evaluated by the NumPy evaluator, with one history row per
        start. Infeasible starts, an empty feasible set and solver failures end with a status
        and a message, not an exception.

    Raises
    ------
    ParameterError
        For a problem the NLP cannot express, bad options, or starts outside the bounds.
    """
    t0 = time.perf_counter()
    for name, value, ok in (("n_starts", n_starts, isinstance(n_starts, int) and n_starts >= 1),
                            ("n_jobs", n_jobs, isinstance(n_jobs, int) and (n_jobs >= 1 or n_jobs == -1)),
                            ("max_iter", max_iter, isinstance(max_iter, int) and max_iter >= 0),
                            ("tol", tol, isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0)):
        if isinstance(value, bool) or not ok:
            raise ParameterError(name, value, {"n_starts": "must be an integer >= 1",
                                               "n_jobs": "must be an integer >= 1 (or -1: all cores)",
                                               "max_iter": "must be an integer >= 0",
                                               "tol": "must be a finite number > 0"}[name])
    _resolve_options(formulation, linear_solver, derivatives)
    upper_bounds = check_upper_bounds(upper_bounds)
    if workers not in WORKERS:
        raise unknown_name_error("workers", workers, WORKERS)
    if n_jobs == -1:
        n_jobs = os.cpu_count() or 1
    if not problem.fast:
        RideNLP(problem, formulation, linear_solver, derivatives)     # raises the clear ParameterError
    if starts is None:
        X0 = np.vstack([problem.baseline()[None], latin_hypercube_starts(problem, n_starts - 1, seed)])
        origin = ["baseline"] + [f"lhs-{i}" for i in range(n_starts - 1)]
    else:
        X0 = np.atleast_2d(problem.as_array(np.asarray(starts, dtype=float)))
        if X0.shape[0] == 0:
            raise ParameterError("starts", "an empty array", "must hold at least one design")
        problem.check_bounds(X0)
        origin = [f"given-{i}" for i in range(len(X0))]
    U0 = np.clip(np.column_stack([v.to_unit(X0[:, j]) for j, v in enumerate(problem.variables)]), 0.0, 1.0)
    settings = {"formulation": formulation, "linear_solver": linear_solver, "derivatives": derivatives,
                "max_iter": max_iter, "tol": float(tol),
                "ipopt_options": {**(BOUND_IPOPT_OPTIONS if upper_bounds else {}), **(ipopt_options or {})},
                "upper_bounds": upper_bounds}

    t_solve = time.perf_counter()
    if n_jobs == 1:
        runs = [_solve_start(problem, u0, settings) for u0 in U0]
    elif workers == "threads":
        runs = _solve_starts_threaded(problem, U0, settings, n_jobs)
    else:
        from joblib import Parallel, delayed
        runs = Parallel(n_jobs=n_jobs, backend="loky")(delayed(_solve_start)(problem, u0, settings) for u0 in U0)
    solve_wall = time.perf_counter() - t_solve
    builds = [r["build_time_s"] for r in runs if r["build_time_s"] > 0]
    build_time = max(builds) if builds else 0.0

    # Re-evaluate every start and end point with the NumPy evaluator.
    X1 = np.column_stack([v.from_unit(np.clip(np.array([r["u"][j] for r in runs]), 0.0, 1.0))
                          for j, v in enumerate(problem.variables)])
    ev0 = problem.evaluate_batch(X0)
    ev1 = problem.evaluate_batch(X1)
    worst0, worst1 = _worst_margin(ev0, upper_bounds), _worst_margin(ev1, upper_bounds)
    rows = []
    for i, r in enumerate(runs):
        row = {"start": i, "origin": origin[i]}
        row.update({f"start.{n}": X0[i, j] for j, n in enumerate(problem.names)})
        row.update({f"end.{n}": X1[i, j] for j, n in enumerate(problem.names)})
        row.update(start_objective=ev0.loc[i, "objective"], start_min_margin=worst0[0][i],
                   start_feasible=bool(worst0[0][i] >= -FEASIBILITY_TOL),
                   objective=ev1.loc[i, "objective"], nlp_objective=r["nlp_objective"],
                   min_margin=worst1[0][i], binding=worst1[1][i],
                   feasible=bool(worst1[0][i] >= -FEASIBILITY_TOL),
                   status=r["error"] or r["status"], converged=r["status"] in CONVERGED,
                   failed=bool(r["error"]) or r["status"] in FAILED,
                   iterations=r["iterations"], time_s=r["time_s"], build_time_s=r["build_time_s"],
                   n_f=r["n_f"], n_g=r["n_g"], n_grad_f=r["n_grad_f"], n_jac_g=r["n_jac_g"], pid=r["pid"])
        rows.append(row)
    history = pd.DataFrame(rows)

    ran = history[~history["failed"]]
    feasible = ran[ran["feasible"]]
    if len(feasible):
        # Prefer converged feasible ends; a feasible end of an unconverged run is still a design.
        conv = feasible[feasible["converged"]]
        best = int((conv if len(conv) else feasible)["objective"].idxmin())
    elif len(ran):
        best = int(ran["min_margin"].idxmax())
    else:
        best = 0
    br = history.loc[best]
    x_best = {n: float(X1[best, j]) for j, n in enumerate(problem.names)}
    metrics = {k: (v.item() if hasattr(v, "item") else v) for k, v in ev1.iloc[best].to_dict().items()}
    margins = {k[len("margin."):]: float(v) for k, v in metrics.items() if k.startswith("margin.")}
    margins.update({k: float(v) for k, v in bound_margins(metrics, upper_bounds).items()})
    baseline_obj = float(problem.evaluate(problem.baseline())["objective"])
    success = bool(br["feasible"] and br["converged"] and not br["failed"])
    message = _message(history, best, baseline_obj, max_iter)
    vehicle = problem.vehicle(x_best)
    try:
        load = os.getloadavg()
    except OSError:
        load = None
    info = {"n_starts": len(history), "n_jobs": n_jobs, "workers": workers if n_jobs > 1 else "none", "seed": seed, "max_iter": max_iter, "tol": tol,
            "formulation": formulation, "linear_solver": linear_solver, "derivatives": derivatives,
            "ipopt_options": settings["ipopt_options"], "upper_bounds": upper_bounds,
            "build_time_s": build_time, "solve_wall_time_s": solve_wall, "best_start": best,
            "loadavg": load, "casadi": ca.__version__}
    return NLPResult(x=x_best, vehicle=vehicle, toml=vehicle.to_toml_string(), objective=float(br["objective"]),
                     margins=margins, metrics=metrics, status=str(br["status"]), iterations=int(br["iterations"]),
                     wall_time_s=time.perf_counter() - t0, success=success, message=message, history=history,
                     baseline_objective=baseline_obj, info=info, problem_config=problem.to_config())


def _worst_margin(ev: pd.DataFrame, upper_bounds: dict) -> tuple[np.ndarray, np.ndarray]:
    """Smallest margin of each row of an ``evaluate_batch`` table and its name, the upper
    bounds' margins included."""
    worst = ev["min_margin"].to_numpy(dtype=float).copy()
    binding = ev["binding"].to_numpy(dtype=object).copy()
    for name, value in bound_margins(ev, upper_bounds).items():
        value = value.to_numpy(dtype=float)
        lower = value < worst
        worst[lower], binding[lower] = value[lower], name
    return worst, binding


def _message(history: pd.DataFrame, best: int, baseline_obj: float, max_iter: int) -> str:
    """A plain-words account of the multi-start run."""
    n = len(history)
    br = history.loc[best]
    counts = history["status"].value_counts()
    statuses = ", ".join(f"{s} x{c}" for s, c in counts.items())
    n_conv = int(history["converged"].sum())
    n_feas = int(history["feasible"].sum())
    n_bad_start = int((~history["start_feasible"]).sum())
    starts = f"; {n_bad_start} of {n} starts were infeasible" if n_bad_start else ""
    if br["failed"]:
        status = str(br["status"])
        text = (status if status.startswith("solver failed") else f"solver failed: IPOPT returned {status}")
        text += f" (on {int(history['failed'].sum())} of {n} starts); no design was optimised"
    elif br["feasible"]:
        head = (f"best objective {br['objective']:.6g} m/s^2 (baseline {baseline_obj:.6g}, "
                f"{100 * (br['objective'] / baseline_obj - 1):+.1f} %) from start {best} ({br['origin']}), "
                f"status {br['status']}, closest constraint {br['binding']} (margin {br['min_margin']:.2g})")
        if br["converged"]:
            text = f"IPOPT converged from {n_conv} of {n} starts, {n_feas} feasible; {head}"
        elif str(br["status"]) == "Maximum_Iterations_Exceeded":
            text = (f"IPOPT stopped at max_iter={max_iter} before converging (no start converged); "
                    f"the best feasible end point is reported, not an optimum: {head}")
        else:
            text = f"IPOPT did not converge from any start; the best feasible end point is reported: {head}"
    else:
        text = (f"no feasible design found from {n} starts: the least violated end point has min margin "
                f"{br['min_margin']:.3g} ({br['binding']}); the constraints may be impossible to "
                f"satisfy within the bounds")
    return f"{text}{starts}. Statuses: {statuses}."
