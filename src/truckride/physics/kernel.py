"""Compiled kernel of ``RideEvaluator.mean_squares``: designs x frequencies x scenarios.

For each design d, frequency f and speed v the Woodbury update of :mod:`truckride.physics.response`
needs ``y = (I + Delta G)^-1 Delta P0`` (an r x r complex solve, r design elements) and the
outputs ``H = Y0 - E y`` (n_out x r), whose squared magnitudes, weighted by the quadrature
weight times the road PSD, sum to each output's mean square (paper eq. 11). NumPy does the
r x r solves one LAPACK call per matrix (``numpy.linalg.solve`` on a stack), which costs a few
microseconds of call overhead per 6 x 6 matrix: more than the arithmetic. This kernel does
the same arithmetic compiled (numba), with the frequency as the innermost, contiguous index
so that every loop runs on SIMD vectors of frequencies, real and imaginary parts apart, and
the mean squares accumulated at once (H is never stored). The kernel is compiled once per
number of design elements r up to ``SPECIALISED_MAX`` (``get(r)``): with r a compile-time constant, the sum over the
design elements in E y is a fixed-length loop inside the loop over frequencies, so each
output's real and imaginary parts accumulate in vector registers and only |H|^2 is stored
(with r known only at run time, H is read and written once per design element: measured
side by side, the specialised kernel is about 1.15x faster in a batch). Alternatives measured
side by side and dropped: blocks of 8-100 frequencies, so that a block's factors stay in the
L1 cache, in the present layout or in a blocked one, and a fixed block width that the
compiler unrolls; all were slower, since the short loops no longer vectorise (the compiler
cannot prove the scratch arrays distinct from the inputs without long loops to amortise
its run-time checks).

The factorisation is Gaussian elimination with partial pivoting (Golub and Van Loan, Matrix
Computations, 4th ed., alg. 3.4.1), the row exchanges done lane by lane with selects (and
skipped at a step where no frequency needs one, the usual case for I + Delta G); the
pivot is the entry of largest |z|^2 (LAPACK's zgetrf uses |Re z| + |Im z|; the two may pick
different rows on near-ties, which changes only rounding). Results agree with the NumPy path
to rounding (tests/test_response.py).

Cost model, per design and one core (flops of real arithmetic, r design elements, nf
frequencies, ns speeds, nr roads, n_out outputs):

    t = t0 + n_design * nf * [ a r^2 + b r^3 + ns (c r^2 + e n_out r + g n_out nr) ]

with a ~ 10 (forming I + Delta G and the pivot search and exchanges), b ~ 8/3 (the LU),
c ~ 16 (right-hand side, exchanges, two triangular solves), e = 8 (the complex product E y)
and g ~ 4 (|H|^2 times the road weights, weighted and unweighted). For the default problem
(r = 6, nf = 200, n_out = 24, one road per speed) the E y product dominates: about 230 kflop
of 330 kflop per design-scenario. Measured (the same kernel on one output instead of 24),
the per-design part (I + Delta G, its LU and the solves) takes about half of the time for a
third of the flops: its loops load and store the factors once per update, so they run at
memory-port rather than arithmetic speed. ``results/benchmarks/scaling.md`` measures each
exponent.
"""
from __future__ import annotations

import numpy as np

from truckride.physics import kernel_unrolled

_KERNELS: dict = {}
#: Largest r with a kernel of its own; above it one kernel takes r at run time. Measured
#: (``results/benchmarks/scaling.md``): the unrolled sum pays up to r = 17 and costs about
#: 1.5x at r = 18-20.
SPECIALISED_MAX = 16
_ERROR: Exception | None = None


def flop_count(r: int, nf: int, n_speed: int = 1, n_out: int = 24, n_road: int = 1, n_acc: int = 7) -> int:
    """Real floating-point operations of the kernel for one design, counted loop by loop.

    Divisions count as one flop, comparisons and selects as none. For r = 6, nf = 200 and one
    road per speed: about 158 kflop per design (Delta, I + Delta G, the LU) plus 320 kflop per
    speed (solves, E y, |H|^2 and the two weighted sums), 477 kflop in all on one scenario.
    """
    tri = r * (r - 1) // 2
    per_design = nf * (r + r * r * 6 + r + r * 5 + tri * 6 + sum((r - k - 1) ** 2 for k in range(r)) * 8)
    per_speed = nf * (r * 6 + 2 * tri * 8 + r * 6 + n_out * r * 8 + n_out * 3 + 2 * n_road * (n_out + n_acc))
    return per_design + n_speed * per_speed


def available() -> bool:
    """True if numba is importable (the kernels compile on first use)."""
    global _ERROR
    if _ERROR is None and not _KERNELS:
        try:
            import numba  # noqa: F401
        except ImportError as exc:  # pragma: no cover - depends on the installation
            _ERROR = exc
    return _ERROR is None


def get(r: int, n_speed: int | None = None):
    """The compiled kernel for ``r`` design elements, or None if numba is not installed.

    With ``n_speed`` given and (r, n_speed) small enough, the kernel of
    :mod:`truckride.physics.kernel_unrolled`, whose per-frequency solve is written out for that
    r and number of speeds (measured side by side, about 1.4x faster in a batch:
    ``results/benchmarks/evaluator.md``). Otherwise this module's: each r up to
    ``SPECIALISED_MAX`` has its own kernel, compiled on first use and cached on disk by numba
    (the cache key includes r): with r a compile-time constant the loop over the design
    elements in E y has a fixed length, so each output is summed in registers (see the module
    docstring). Larger r share one kernel that reads r from the designs.
    """
    if n_speed is not None and kernel_unrolled.applies(r, n_speed) and available():
        return kernel_unrolled.get(r, n_speed)
    key = int(r) if r <= SPECIALISED_MAX else 0
    if key not in _KERNELS and available():
        _KERNELS[key] = _build(key)
    return _KERNELS.get(key)


#: The steps the kernels share (set by :func:`_lanes`, read by the kernels as globals).
_lane_form = _lane_factorise = _lane_exchange = _lane_solve = None


def _lanes():
    """The factorisation and solve both kernels share, compiled inline into each (numba
    ``inline="always"``: the kernel stays one function, so its frequency loops still vectorise,
    see :func:`_build`). Lanes are frequencies: each array's last index."""
    global _lane_form, _lane_factorise, _lane_exchange, _lane_solve
    if _lane_form is not None:
        return
    import numba

    opts = dict(inline="always", fastmath={"reassoc", "contract", "arcp"}, boundscheck=False, nogil=True)

    @numba.njit(**opts)
    def form(dkd, dcd, w, Gr, Gi, dr, di, Ar, Ai):
        """Delta = dk + j w dc into (dr, di) and A = I + Delta G into (Ar, Ai)."""
        r, nf = dr.shape
        for i in range(r):
            a, b = dkd[i], dcd[i]
            for f in range(nf):
                dr[i, f] = a
                di[i, f] = w[f] * b
        for i in range(r):
            for j in range(r):
                for f in range(nf):
                    Ar[i, j, f] = dr[i, f] * Gr[i, j, f] - di[i, f] * Gi[i, j, f]
                    Ai[i, j, f] = dr[i, f] * Gi[i, j, f] + di[i, f] * Gr[i, j, f]
            for f in range(nf):
                Ar[i, i, f] += 1.0

    @numba.njit(**opts)
    def factorise(Ar, Ai, big, piv, swaps, ok):
        """P A = L U in place, lane by lane (Golub and Van Loan, alg. 3.4.1), the pivots'
        reciprocals on the diagonal; ok[f] = 0 where a pivot is exactly zero."""
        r, nf = piv.shape
        for f in range(nf):
            ok[f] = 1.0
        for k in range(r):
            # Pivot of largest |z|^2 (no square root needed to compare).
            for f in range(nf):
                big[f] = Ar[k, k, f] * Ar[k, k, f] + Ai[k, k, f] * Ai[k, k, f]
                piv[k, f] = k
            for i in range(k + 1, r):
                for f in range(nf):
                    m2 = Ar[i, k, f] * Ar[i, k, f] + Ai[i, k, f] * Ai[i, k, f]
                    if m2 > big[f]:
                        big[f] = m2
                        piv[k, f] = i
            # Row exchanges, skipped where no frequency needs one (the usual case: the
            # diagonal of I + Delta G dominates), which leaves the arithmetic unchanged.
            swaps[k] = False
            for f in range(nf):
                if piv[k, f] != k:
                    swaps[k] = True
            for i in range(k + 1, r if swaps[k] else 0):
                for j in range(r):
                    for f in range(nf):
                        sw = piv[k, f] == i
                        ar, ai, xr, xi = Ar[k, j, f], Ai[k, j, f], Ar[i, j, f], Ai[i, j, f]
                        Ar[k, j, f] = xr if sw else ar
                        Ai[k, j, f] = xi if sw else ai
                        Ar[i, j, f] = ar if sw else xr
                        Ai[i, j, f] = ai if sw else xi
            # The pivot's reciprocal replaces it: the solves multiply by it.
            for f in range(nf):
                pr, pi = Ar[k, k, f], Ai[k, k, f]
                n2 = pr * pr + pi * pi
                if n2 == 0.0:
                    ok[f] = 0.0
                    n2, pr, pi = 1.0, 1.0, 0.0
                Ar[k, k, f] = pr / n2
                Ai[k, k, f] = -pi / n2
            for i in range(k + 1, r):
                for f in range(nf):
                    lr = Ar[i, k, f] * Ar[k, k, f] - Ai[i, k, f] * Ai[k, k, f]
                    li = Ar[i, k, f] * Ai[k, k, f] + Ai[i, k, f] * Ar[k, k, f]
                    Ar[i, k, f] = lr
                    Ai[i, k, f] = li
                for j in range(k + 1, r):
                    for f in range(nf):
                        lr, li = Ar[i, k, f], Ai[i, k, f]
                        Ar[i, j, f] -= lr * Ar[k, j, f] - li * Ai[k, j, f]
                        Ai[i, j, f] -= lr * Ai[k, j, f] + li * Ar[k, j, f]

    @numba.njit(**opts)
    def exchange(piv, swaps, k, br, bi):
        """Step k's row exchange applied to a vector (r, nf): entries k and piv[k] swap, lane
        by lane with selects; nothing where no lane exchanges at that step."""
        r, nf = br.shape
        for i in range(k + 1, r if swaps[k] else 0):
            for f in range(nf):
                sw = piv[k, f] == i
                ar, ai, xr, xi = br[k, f], bi[k, f], br[i, f], bi[i, f]
                br[k, f] = xr if sw else ar
                bi[k, f] = xi if sw else ai
                br[i, f] = ar if sw else xr
                bi[i, f] = ai if sw else xi

    @numba.njit(**opts)
    def solve(Ar, Ai, piv, swaps, br, bi):
        """b <- A^-1 b in place from ``factorise``'s factors: exchanges, L, then U."""
        r, nf = br.shape
        for k in range(r):
            _lane_exchange(piv, swaps, k, br, bi)
        for i in range(1, r):
            for j in range(i):
                for f in range(nf):
                    br[i, f] -= Ar[i, j, f] * br[j, f] - Ai[i, j, f] * bi[j, f]
                    bi[i, f] -= Ar[i, j, f] * bi[j, f] + Ai[i, j, f] * br[j, f]
        for i in range(r - 1, -1, -1):
            for j in range(i + 1, r):
                for f in range(nf):
                    br[i, f] -= Ar[i, j, f] * br[j, f] - Ai[i, j, f] * bi[j, f]
                    bi[i, f] -= Ar[i, j, f] * bi[j, f] + Ai[i, j, f] * br[j, f]
            for f in range(nf):
                xr = br[i, f] * Ar[i, i, f] - bi[i, f] * Ai[i, i, f]
                xi = br[i, f] * Ai[i, i, f] + bi[i, f] * Ar[i, i, f]
                br[i, f] = xr
                bi[i, f] = xi

    # Module globals, not closure variables of the kernels: numba keys a cached closure on
    # its variables, and a dispatcher pickles differently in every process, so each process
    # would compile the kernels anew; globals are not part of the key.
    _lane_form, _lane_factorise, _lane_exchange, _lane_solve = form, factorise, exchange, solve


def _build(R: int):
    """The kernel for R design elements, or for any number (taken from ``dk``) if R = 0.

    One compiled loop nest on purpose: numba vectorises the frequency loops only while the
    scratch arrays stay in one function (split into called functions, it cannot prove they do
    not alias). The shared steps (:func:`_lanes`) are therefore inlined into it by numba, not
    called: measured against the hand-written nest, the same bits and the same speed.
    """
    import numba

    _lanes()      # defines the _lane_* helpers the kernel inlines

    # reassoc: the sums over frequency may be vectorised; contract: fused multiply-adds;
    # arcp: x / y as x * (1 / y). All change rounding only; no "fast" flag assumes away NaN.
    @numba.njit(cache=True, fastmath={"reassoc", "contract", "arcp"}, boundscheck=False, nogil=True)
    def mean_squares(w, Gr, Gi, Er, Ei, Y0r, Y0i, P0r, P0i, q, qw, acc, dk, dc, ms, msw):
        """Mean squares ``ms`` and weighted ``msw`` of every design (see the module docstring)."""
        nd, r = dk.shape
        if R and r != R:
            raise ValueError("dk, dc: the kernel was compiled for another number of design elements")
        ns, no, nf = Y0r.shape
        nr = q.shape[1]
        Ar = np.empty((r, r, nf))
        Ai = np.empty((r, r, nf))
        dr = np.empty((r, nf))
        di = np.empty((r, nf))
        br = np.empty((r, nf))
        bi = np.empty((r, nf))
        ok = np.empty(nf)
        pw = np.empty(nf)
        hr = np.empty(nf if R == 0 else 0)
        hi = np.empty(nf if R == 0 else 0)
        big = np.empty(nf)
        piv = np.empty((r, nf), np.int64)
        swaps = np.empty(r, np.bool_)
        first_singular = -1
        for d in range(nd):
            _lane_form(dk[d], dc[d], w, Gr, Gi, dr, di, Ar, Ai)
            _lane_factorise(Ar, Ai, big, piv, swaps, ok)
            for f in range(nf):
                if ok[f] == 0.0 and first_singular < 0:
                    first_singular = d
            for s in range(ns):
                for i in range(r):
                    for f in range(nf):
                        br[i, f] = dr[i, f] * P0r[s, i, f] - di[i, f] * P0i[s, i, f]
                        bi[i, f] = dr[i, f] * P0i[s, i, f] + di[i, f] * P0r[s, i, f]
                _lane_solve(Ar, Ai, piv, swaps, br, bi)
                for o in range(no):
                    if R:
                        # H = Y0 - E y, frequency by frequency with the sum over the R design
                        # elements (a fixed-length loop, unrolled) held in registers: the loop
                        # over frequencies is vectorised and stores only |H|^2.
                        for f in range(nf):
                            xr, xi = Y0r[s, o, f], Y0i[s, o, f]
                            for e in range(R):
                                xr = xr - Er[o, e, f] * br[e, f]
                                xr = xr + Ei[o, e, f] * bi[e, f]
                                xi = xi - Er[o, e, f] * bi[e, f]
                                xi = xi - Ei[o, e, f] * br[e, f]
                            pw[f] = xr * xr + xi * xi
                    else:
                        # r known at run time: H accumulated in memory, one pass per element.
                        for f in range(nf):
                            hr[f] = Y0r[s, o, f]
                            hi[f] = Y0i[s, o, f]
                        for e in range(r):
                            for f in range(nf):
                                hr[f] = hr[f] - Er[o, e, f] * br[e, f] + Ei[o, e, f] * bi[e, f]
                                hi[f] = hi[f] - Er[o, e, f] * bi[e, f] - Ei[o, e, f] * br[e, f]
                        for f in range(nf):
                            pw[f] = hr[f] * hr[f] + hi[f] * hi[f]
                    a = acc[o]
                    for ro in range(nr):
                        t = 0.0
                        for f in range(nf):
                            t += pw[f] * q[s, ro, f]
                        ms[d, s, ro, o] = t
                        if a >= 0:
                            t = 0.0
                            for f in range(nf):
                                t += pw[f] * qw[s, ro, f]
                            msw[d, s, ro, a] = t

        return first_singular

    return mean_squares


def gradient():
    """The compiled kernel of ``RideEvaluator.mean_squares_gradient``, or None without numba.

    One design, in the layout of the mean-squares kernel: the frequency is the innermost,
    contiguous index, real and imaginary parts apart, so every loop runs on SIMD vectors of
    frequencies. I + Delta G is factorised P A = L U as there (Golub and Van Loan, Matrix
    Computations, 4th ed., alg. 3.4.1, row exchanges lane by lane with selects); then per
    speed y = A^-1 Delta P0 and D X = P0 - G y, and per output the row W_o = E_o A^-1 =
    (E_o U^-1 L^-1) P by a forward and a backward substitution on row vectors, so W is never
    stored. Each output's |H|^2 and its derivatives by each element's dk and dc follow (the
    formulas are in ``RideEvaluator.mean_squares_gradient``). Per frequency that is about
    8/3 r^3 + 8 n_out r^2 real flops for the factors and W, and 8 ns (2 r^2 + n_out r) for
    the solves and H, and 12 n_out r per speed-road pair.
    """
    if "gradient" not in _KERNELS and available():
        _KERNELS["gradient"] = _build_gradient()
    return _KERNELS.get("gradient")


def _build_gradient():
    """Compile the gradient kernel (see :func:`gradient`); one loop nest with the shared steps
    inlined, as in :func:`_build`."""
    import numba

    _lanes()      # defines the _lane_* helpers the kernel inlines

    # The same fastmath flags as the mean-squares kernel: rounding changes only.
    @numba.njit(cache=True, fastmath={"reassoc", "contract", "arcp"}, boundscheck=False, nogil=True)
    def mean_squares_gradient(w, Gr, Gi, Er, Ei, Y0r, Y0i, P0r, P0i, q, qw, pair_speed, acc, dk, dc,
                              ms, msw, dms, dmsw):
        """Accumulate ms, msw (n_pair, n_out / n_acc) and their derivatives (..., 2 r); returns
        the first frequency index where I + Delta G is singular, or -1."""
        r = dk.shape[0]
        ns, no, nf = Y0r.shape
        n_pair = q.shape[0]
        Ar = np.empty((r, r, nf))
        Ai = np.empty((r, r, nf))
        dr = np.empty((r, nf))
        di = np.empty((r, nf))
        yr = np.empty((ns, r, nf))
        yi = np.empty((ns, r, nf))
        xr = np.empty((ns, r, nf))             # D X = P0 - G y
        xi = np.empty((ns, r, nf))
        tr = np.empty((r, nf))                 # one row of W = E A^-1
        ti = np.empty((r, nf))
        hr = np.empty(nf)
        hi = np.empty(nf)
        pw = np.empty(nf)
        gk = np.empty(nf)
        gc = np.empty(nf)
        big = np.empty(nf)
        ok = np.empty(nf)
        piv = np.empty((r, nf), np.int64)
        swaps = np.empty(r, np.bool_)
        ms[:] = 0.0
        msw[:] = 0.0
        dms[:] = 0.0
        dmsw[:] = 0.0
        _lane_form(dk, dc, w, Gr, Gi, dr, di, Ar, Ai)
        _lane_factorise(Ar, Ai, big, piv, swaps, ok)
        for f in range(nf):
            if ok[f] == 0.0:
                return f
        # Per speed: y = A^-1 Delta P0 and D X = P0 - G y.
        for u in range(ns):
            for i in range(r):
                for f in range(nf):
                    yr[u, i, f] = dr[i, f] * P0r[u, i, f] - di[i, f] * P0i[u, i, f]
                    yi[u, i, f] = dr[i, f] * P0i[u, i, f] + di[i, f] * P0r[u, i, f]
            _lane_solve(Ar, Ai, piv, swaps, yr[u], yi[u])
            for i in range(r):
                for f in range(nf):
                    xr[u, i, f] = P0r[u, i, f]
                    xi[u, i, f] = P0i[u, i, f]
                for j in range(r):
                    for f in range(nf):
                        xr[u, i, f] -= Gr[i, j, f] * yr[u, j, f] - Gi[i, j, f] * yi[u, j, f]
                        xi[u, i, f] -= Gr[i, j, f] * yi[u, j, f] + Gi[i, j, f] * yr[u, j, f]
        for o in range(no):
            # W_o = E_o A^-1 = (E_o U^-1 L^-1) P: t U = E_o (forward), then v L = t (backward,
            # L unit lower), then v P, the exchanges applied last to first.
            for j in range(r):
                for f in range(nf):
                    tr[j, f] = Er[o, j, f]
                    ti[j, f] = Ei[o, j, f]
                for i in range(j):
                    for f in range(nf):
                        tr[j, f] -= tr[i, f] * Ar[i, j, f] - ti[i, f] * Ai[i, j, f]
                        ti[j, f] -= tr[i, f] * Ai[i, j, f] + ti[i, f] * Ar[i, j, f]
                for f in range(nf):
                    ar = tr[j, f] * Ar[j, j, f] - ti[j, f] * Ai[j, j, f]
                    ai = tr[j, f] * Ai[j, j, f] + ti[j, f] * Ar[j, j, f]
                    tr[j, f] = ar
                    ti[j, f] = ai
            for j in range(r - 2, -1, -1):
                for i in range(j + 1, r):
                    for f in range(nf):
                        tr[j, f] -= tr[i, f] * Ar[i, j, f] - ti[i, f] * Ai[i, j, f]
                        ti[j, f] -= tr[i, f] * Ai[i, j, f] + ti[i, f] * Ar[i, j, f]
            for k in range(r - 1, -1, -1):
                _lane_exchange(piv, swaps, k, tr, ti)
            a = acc[o]
            for u in range(ns):
                # H = Y0 - E y for this output and speed.
                for f in range(nf):
                    hr[f] = Y0r[u, o, f]
                    hi[f] = Y0i[u, o, f]
                for e in range(r):
                    for f in range(nf):
                        hr[f] -= Er[o, e, f] * yr[u, e, f] - Ei[o, e, f] * yi[u, e, f]
                        hi[f] -= Er[o, e, f] * yi[u, e, f] + Ei[o, e, f] * yr[u, e, f]
                for f in range(nf):
                    pw[f] = hr[f] * hr[f] + hi[f] * hi[f]
                for p in range(n_pair):
                    if pair_speed[p] == u:
                        t = 0.0
                        for f in range(nf):
                            t += q[p, f] * pw[f]
                        ms[p, o] = t
                        if a >= 0:
                            t = 0.0
                            for f in range(nf):
                                t += qw[p, f] * pw[f]
                            msw[p, a] = t
                for e in range(r):
                    # g = -conj(H) W_oe (D X)_e: d|H|^2/d dk = 2 Re g, d/d dc = 2 Re(j w g) = -2 w Im g.
                    for f in range(nf):
                        vr = tr[e, f] * xr[u, e, f] - ti[e, f] * xi[u, e, f]
                        vi = tr[e, f] * xi[u, e, f] + ti[e, f] * xr[u, e, f]
                        gk[f] = -2.0 * (hr[f] * vr + hi[f] * vi)
                        gc[f] = 2.0 * w[f] * (hr[f] * vi - hi[f] * vr)
                    for p in range(n_pair):
                        if pair_speed[p] == u:
                            t, t2 = 0.0, 0.0
                            for f in range(nf):
                                t += q[p, f] * gk[f]
                                t2 += q[p, f] * gc[f]
                            dms[p, o, e] = t
                            dms[p, o, r + e] = t2
                            if a >= 0:
                                t, t2 = 0.0, 0.0
                                for f in range(nf):
                                    t += qw[p, f] * gk[f]
                                    t2 += qw[p, f] * gc[f]
                                dmsw[p, a, e] = t
                                dmsw[p, a, r + e] = t2
        return -1

    return mean_squares_gradient
