"""The NLP's frequency kernels: each scenario's mean squares as CasADi expressions.

Each frequency's complex solve (K - w^2 M + jw C) X = (B + jw A) b in real form, mapped over
the frequency grid: ``"direct"`` solves the 34 x 34 real system at every frequency,
``"woodbury"`` factorises the base vehicle's Z0 once, numerically, and leaves only the r x r
capacitance system of the r design elements symbolic (Woodbury identity, Golub and Van Loan,
Matrix Computations, sec. 2.1.4). The mean square of an output on a scenario is
sum_f w_f G_road(f) |p|^2 |r_x X + r_u b|^2 (paper eq. 11), times |W(f)|^2 for the ISO 2631-1
weighted accelerations: the quadrature of ``RideEvaluator.mean_squares``. With "woodbury" the
sensitivities of every |z|^2 to each element's k and c have a closed form from the same
factorisation (``_woodbury_frequency``).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from truckride.physics import iso2631
from truckride.physics.equivalent import damping_change, equivalent_mean_squares
from truckride.problem.design import DesignProblem
from truckride.physics.response import ACCELERATION, output_specs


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


class _Dynamics:
    """Numeric data of one load case's scenarios: outputs, speeds, axle delays, weights.

    The mean square of output o on scenario j is ``sum(power[o] * Q[j][o])`` over the
    (frequency, speed) columns of the mapped per-frequency ``power`` = |r_x X + r_u b|^2.
    """

    def __init__(self, model, problem: DesignProblem, scen, needed: set):
        self.model, self.problem, self.scen = model, problem, scen
        grid = problem.frequencies
        f = grid.f
        self.w = w = 2 * np.pi * f
        self.speeds = speeds = sorted({sc.speed_kmh for sc in scen})
        self.specs = specs = [o for o in output_specs(model) if (o.quantity, o.location) in needed]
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

    One function because the values and their closed-form derivatives share every
    intermediate of the capacitance solve.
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


class _EvaluatorTerms:
    """One load case's mean squares m(x) and dm/dx from the NumPy evaluator, for a Callback.

    ``RideEvaluator.mean_squares_gradient`` gives the values with their closed-form
    derivatives (:mod:`truckride.physics.response`): the same Woodbury update as
    ``"woodbury"``, done numerically, compiled when numba is installed. IPOPT asks for f and g
    at a trial point and, once it accepts the point (nearly always the first trial: from the
    default problem's baseline, 25 evaluations of f for 24 iterations), for grad f and the
    Jacobian of g there. So every request computes both, in one kernel call, and the last
    result is kept, per thread (threads that each run an nlpsol share this object): the
    derivative requests at that x cost nothing, and the values are one function of x
    whichever request came first.
    """

    def __init__(self, dyn: _Dynamics, load_case: str):
        import threading

        problem, scen = dyn.problem, dyn.scen
        self.ev, kcol, ccol = problem._evaluator(load_case)
        self.weighting = problem.objective.weighting
        self.speeds = np.array([sc.speed_kmh / 3.6 for sc in scen])
        self.roads = [sc.road for sc in scen]
        labels = [(o.quantity, o.location) for o in self.ev.specs]
        acc_labels = [(ACCELERATION, loc) for loc in self.ev.acceleration_labels]
        # Each needed output's column in [ms, msw] side by side, in the NLP's order (dyn.keys).
        self.columns = np.array([len(labels) + acc_labels.index(k) if k[0] == ACCELERATION else labels.index(k)
                                 for k in dyn.keys])
        r = len(self.ev.design_index)
        self.problem, self.load_case, self.n_x = problem, load_case, len(kcol)
        # Column of d(dk, dc) that each variable moves.
        self.dcol = np.array([k if k >= 0 else r + c for k, c in zip(kcol, ccol)])
        self.n_m = len(scen) * len(dyn.keys)
        self.laws = problem.rate_terms(load_case)
        if len(self.laws):      # per scenario: the velocity-only evaluator and the first guess
            self.iteration = [problem.rate_iteration(load_case, [(i, sc)]) for i, sc in enumerate(scen)]
        self._r = r
        self._last = threading.local()

    def _design(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The design elements' changes from the base (dk, dc), each (r,), as the NumPy
        evaluator forms them."""
        ev, k, c = self.problem._changes(self.load_case, x[None])
        dk, dc = ev.absolute_to_delta(k[0], c[0])
        return dk, dc

    def _select(self, ms, msw):
        """(n_pair, ...) arrays -> the NLP's scenario-major vector (or rows)."""
        both = np.concatenate([ms, msw], axis=1)[:, self.columns]
        return both.reshape((self.n_m,) + ms.shape[2:])

    def values(self, x: np.ndarray) -> np.ndarray:
        """m(x) (see ``values_and_jacobian``)."""
        return self.values_and_jacobian(x)[0]

    def values_and_jacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """m(x) and dm/dx from the gradient kernel, cached for the last x of this thread."""
        last = self._last
        if getattr(last, "x", None) is not None and np.array_equal(last.x, x):
            return last.m, last.J
        dk, dc = self._design(x)
        if len(self.laws):
            ms, msw, dms, dmsw = self._equivalent_gradient(dk, dc)
        else:
            ms, msw, dms, dmsw = self.ev.mean_squares_gradient(self.speeds, self.roads, dk, dc, self.weighting)
        last.x, last.m, last.J = x.copy(), self._select(ms, msw), self._select(dms, dmsw)[:, self.dcol]
        return last.m, last.J

    def _equivalent_gradient(self, dk, dc):
        """``mean_squares_gradient`` with the rate laws linearised at their fixed point, per scenario.

        The laws' damping change delta(sigma, c) moves with the design: with
        sigma^2 = h(d + E delta) (d the design's (dk, dc), E placing delta in the law elements'
        dc columns), (2 diag(sigma) - H_E diag(delta_sigma)) dsigma = (H + H_E diag(delta_c) E^T) dd,
        H = dh/dd, H_E its law columns, delta_sigma and delta_c the partial derivatives
        (``damping_change``; implicit function theorem). Every mean square m then changes by
        dm/dd + (dm/dd)_E (diag(delta_sigma) dsigma/dd + diag(delta_c) E^T).
        """
        laws, n = self.laws, len(self.speeds)
        cols = self._r + laws.column
        c_lin = laws.c0 + dc[laws.column]
        ms, msw = np.empty((n, self.ev.n_outputs)), np.empty((n, len(self.ev.acceleration_labels)))
        dms, dmsw = np.empty(ms.shape + (2 * self._r,)), np.empty(msw.shape + (2 * self._r,))
        own = np.zeros((len(laws), 2 * self._r))                            # E^T: each element's own c
        own[np.arange(len(laws)), cols] = 1.0
        for j in range(n):
            v, road = self.speeds[j:j + 1], self.roads[j:j + 1]
            c_eq = equivalent_mean_squares(self.ev, laws, v, road, dk[None], dc[None], self.weighting,
                                           **self.iteration[j])[2][0, 0]
            dcj = dc.copy()
            dcj[laws.column] += c_eq - c_lin
            a, b, da, db = self.ev.mean_squares_gradient(v, road, dk, dcj, self.weighting)
            sigma = np.sqrt(a[0, laws.output])
            _, d_sigma, d_c = damping_change(laws, sigma, c_lin)
            H = da[0, laws.output]                                            # (n_law, 2r)
            rhs = H + (H[:, cols] * d_c[None, :]) @ own
            dsigma = np.linalg.solve(np.diag(2.0 * sigma) - H[:, cols] * d_sigma[None, :], rhs)
            ddelta = d_sigma[:, None] * dsigma + d_c[:, None] * own           # (n_law, 2r)
            ms[j], msw[j] = a[0], b[0]
            dms[j] = da[0] + da[0][:, cols] @ ddelta
            dmsw[j] = db[0] + db[0][:, cols] @ ddelta
        return ms, msw, dms, dmsw


class _MeanSquaresCallback(ca.Callback):
    """CasADi Callback of :class:`_EvaluatorTerms`: x -> m, or x -> (m, dm/dx) with ``jacobian``.

    The values callback hands CasADi its Jacobian from the other one (``get_jacobian``), so
    CasADi's own derivatives through it (the nlpsol's Lagrangian gradient) work too.
    """

    def __init__(self, name: str, terms: _EvaluatorTerms, jacobian: bool, partner=None):
        ca.Callback.__init__(self)
        self.terms, self.jacobian, self.partner = terms, jacobian, partner
        self.construct(name, {})

    def has_jacobian(self):
        return self.partner is not None

    def get_jacobian(self, name, inames, onames, opts):
        x = ca.MX.sym("x", self.terms.n_x)
        nominal = ca.MX.sym("m", self.terms.n_m)
        return ca.Function(name, [x, nominal], [self.partner(x)[1]], inames, onames, opts)

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 2 if self.jacobian else 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.terms.n_x, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.terms.n_m, self.terms.n_x if i else 1)

    def has_eval_buffer(self):
        return True

    def eval_buffer(self, arg, res):
        """Read x and write the results in place (CasADi's buffers: no DM conversions, which
        cost about 3 times the whole call otherwise)."""
        x = np.frombuffer(arg[0], dtype=np.float64)
        if self.jacobian:
            m, J = self.terms.values_and_jacobian(x)
            # Dense (n_m, n_x) output, stored column-major by CasADi.
            np.frombuffer(res[1], dtype=np.float64).reshape(self.terms.n_x, self.terms.n_m)[:] = J.T
        else:
            m = self.terms.values(x)
        np.frombuffer(res[0], dtype=np.float64)[:] = m
        return 0
