"""Mean-squares kernel with the per-frequency solve written out, for small r and few speeds.

The kernel of :mod:`truckride.physics.kernel` keeps I + Delta G and its factors in scratch
arrays, one vector lane per frequency, and loads and stores them at every elimination step:
measured, the factorisation and the solves then run at a fraction of the arithmetic rate and
take two thirds of a design's time. Here the elimination is generated as straight-line code
for a given number of design elements r and speeds n_s, every entry of the augmented matrix
[I + Delta G | Delta P0] a local variable. The loop over frequencies is then the only loop;
LLVM vectorises it (lanes are frequencies), the entries live in vector registers or their
spill slots, and only the inputs G and P0 and the solution y touch memory.

The arithmetic is Gaussian elimination with partial pivoting on the augmented matrix (Golub
and Van Loan, Matrix Computations, 4th ed., alg. 3.4.1 applied to [A | B], then back
substitution), the pivot the entry of largest |z|^2. Lanes pivot independently, so a row
exchange is a select: row k is compared with each row below it in turn and the two swap where
that row's entry is larger. The pivot is the largest entry, as with a single exchange; only the
order of the rows left below it differs, which changes rounding, not stability (every
multiplier still has |l| <= 1).

The straight-line code is generated as Python source, written to a cache folder and compiled
by numba with its on-disk cache, once per (r, n_s) and machine (``MAX_ELEMENTS`` gives the
times). Two LLVM limits are raised before compiling (``_configure_llvm``): the loop reads dozens
of input rows and writes the solution rows, and LLVM checks at run time, once per call, that they
do not overlap; by default it gives up vectorising beyond a few such checks.

Then, for a block of designs, H = Y0 - E y and its mean squares are formed (``outputs``), the
sum over the r elements written out for four outputs at a time.

Measured side by side (``studies/benchmark_evaluator.py``), the factorisation and solves take
about 0.4 of the time they take in :mod:`truckride.physics.kernel`, the whole kernel about 0.7.
Tried and dropped: one loop over designs around the frequency loop in one function (2.5x
slower than calling a function per design, for reasons LLVM does not report), and the solve and
the outputs in one compiled function (LLVM inlines the solve and optimises it again: 52 s more
to compile for (r, n_s) = (6, 2)).
"""
from __future__ import annotations

import hashlib
import importlib.util
import logging
import os
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np

from truckride.runlock import write_text_atomic

log = logging.getLogger(__name__)

#: Largest number of design elements and of speeds with a kernel of its own. The code grows as
#: r^3 + n_s r^2 lines and numba's compile time faster: measured here, (r, n_s) = (6, 1) 24 s,
#: (6, 2) 70 s, (8, 2) 380 s, once per machine. Larger problems use :mod:`truckride.physics.kernel`.
MAX_ELEMENTS = 6
MAX_SPEEDS = 2
#: Outputs per pass over the frequencies in H = Y0 - E y: each pass loads y once, so the loads
#: per multiply-add fall from about 1 to about 0.7 (counted: 4 outputs, 12 + 4 x 14 loads for 96).
#: Measured side by side against one output per pass, the whole kernel (in an earlier layout,
#: solve and outputs in one function): 1.07x (2 outputs: 1.10x,
#: within the noise of 4).
OUTPUT_BLOCK = 4
#: Designs solved before their outputs are formed: their y (32 x n_s x r x nf complex, 0.6 MB
#: for r = 6, one speed, 200 frequencies) stays in the L2 cache, and the two calls per block
#: cost about 10 us.
DESIGN_BLOCK = 32
#: Raised LLVM limits: run-time overlap checks per loop (defaults 8 and 128) and pointer groups.
_LLVM_OPTIONS = ("-runtime-memory-check-threshold=4096", "-vectorize-memory-check-threshold=100000",
                 "-memory-check-merge-threshold=4096")
#: Shapes of y kept per thread and kernel (one design and a full block are the usual two).
_KEPT_SHAPES = 4
_KERNELS: dict = {}
_LLVM_CONFIGURED = False


def applies(r: int, n_speed: int) -> bool:
    """True if (r, n_speed) has an unrolled kernel."""
    return 1 <= r <= MAX_ELEMENTS and 1 <= n_speed <= MAX_SPEEDS


def get(r: int, n_speed: int):
    """The compiled kernel for r design elements and n_speed speeds (``applies`` must hold).

    Same arguments and results as the kernels of :mod:`truckride.physics.kernel`.
    """
    return _compiled(r, n_speed)[1]


def compiled_module(r: int, n_speed: int):
    """The generated module for (r, n_speed): its ``solve`` and ``outputs`` are the two steps."""
    return _compiled(r, n_speed)[0]


def _compiled(r, n_speed):
    key = (int(r), int(n_speed))
    if key not in _KERNELS:
        module = _load(*key)
        _KERNELS[key] = module, _kernel(module.solve, module.outputs, *key)
    return _KERNELS[key]


def _configure_llvm():
    global _LLVM_CONFIGURED
    if not _LLVM_CONFIGURED:
        import llvmlite.binding as llvm

        for option in _LLVM_OPTIONS:
            llvm.set_option("", option)
        _LLVM_CONFIGURED = True


def cache_dir() -> Path:
    """Folder of the generated sources (numba caches their machine code beside them).

    ``TRUCKRIDE_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/truckride`` or ``~/.cache/truckride``,
    else a folder under the system's temporary directory if the home folder is not writable.
    """
    env = os.environ.get("TRUCKRIDE_CACHE_DIR")
    base = Path(env) if env else Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "truckride"
    folder = base / "kernels"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        if not os.access(folder, os.W_OK):
            raise PermissionError(folder)
    except OSError:
        folder = Path(tempfile.gettempdir()) / f"truckride-{os.getuid() if hasattr(os, 'getuid') else 'user'}" / "kernels"
        folder.mkdir(parents=True, exist_ok=True)
    return folder


def _load(r: int, n_speed: int):
    """Write the kernel's source (named by its hash, so a changed generator makes a new file)
    and import it; numba compiles it, or loads it from its cache."""
    text = source(r, n_speed)
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    name = f"truckride_ms_r{r}_s{n_speed}_{digest}"
    path = cache_dir() / f"{name}.py"
    if not path.exists():
        write_text_atomic(path, text)  # a parallel worker never imports half a file
    _configure_llvm()
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    if not any((path.parent / "__pycache__").glob(f"{name}.*.nbi")):
        # Measured on a 2 GHz Xeon: (r, n_speed) = (6, 1) 24 s, (6, 2) 70 s.
        log.info("compiling the evaluator kernel for %d design elements and %d speed(s): up to a "
                 "minute or two, once per machine (cached in %s)", r, n_speed, path.parent)
    return module


def _kernel(solve, outputs, r: int, n_speed: int):
    """The two compiled steps as one kernel with the arguments of :mod:`truckride.physics.kernel`'s,
    run over blocks of ``DESIGN_BLOCK`` designs (their y stays in the caches).

    The y arrays are kept per thread and shape (threads may share the kernel; numba releases
    the GIL): measured, allocating the two 10 kB arrays of one design cost 3 us of a 70 us call,
    and the two 0.3 MB arrays of a full block go to mmap, about 30 us.
    """
    scratch = threading.local()

    def y_arrays(n, nf):
        kept = getattr(scratch, "y", None)
        if kept is None:
            kept = scratch.y = {}
        y = kept.get((n, nf))
        if y is None:
            if len(kept) >= _KEPT_SHAPES:
                kept.clear()
            y = kept[n, nf] = np.empty((n, n_speed, r, nf)), np.empty((n, n_speed, r, nf))
        return y

    def mean_squares(w, Gr, Gi, Er, Ei, Y0r, Y0i, P0r, P0i, q, qw, acc, dk, dc, ms, msw):
        nd, nf = dk.shape[0], w.shape[0]
        if dk.shape[1] != r or Y0r.shape[0] != n_speed:
            raise ValueError(f"dk, Y0: the kernel was generated for r = {r} and {n_speed} speed(s)")
        yr, yi = y_arrays(min(nd, DESIGN_BLOCK), nf)
        if nd <= DESIGN_BLOCK:
            # One block: the arrays as they are, without the loop's eight slices. Measured with
            # the slices, a one-design call took 0.11 ms against 0.10; a no-op call's dispatch
            # differs by only 0.1 us (1.74 against 1.85 us), so the slicing is the cost.
            singular = solve(w, Gr, Gi, P0r, P0i, dk, dc, yr, yi)
            if singular < 0:
                outputs(Er, Ei, Y0r, Y0i, q, qw, acc, yr, yi, ms, msw)
            return singular
        for lo in range(0, nd, DESIGN_BLOCK):
            hi = min(lo + DESIGN_BLOCK, nd)
            n = hi - lo
            singular = solve(w, Gr, Gi, P0r, P0i, dk[lo:hi], dc[lo:hi], yr[:n], yi[:n])
            if singular >= 0:
                return lo + singular
            outputs(Er, Ei, Y0r, Y0i, q, qw, acc, yr[:n], yi[:n], ms[lo:hi], msw[lo:hi])
        return -1

    return mean_squares


def source(r: int, n_speed: int) -> str:
    """Python source of the two compiled steps for r design elements and n_speed speeds."""
    lines = [_HEADER.format(r=r, ns=n_speed)]
    add = lines.append
    ind = " " * 8
    add("def solve_design(w, Gr, Gi, P0r, P0i, dkd, dcd, yr, yi, pmin):")
    add(f'    """y = (I + Delta G)^-1 Delta P0 of one design at {n_speed} speed(s) into (yr, yi)'
        ' (n_speed, r, nf); pmin[f] is the smallest |pivot|^2 (0 where singular)."""')
    add("    nf = w.shape[0]")
    for i in range(r):
        add(f"    k{i} = dkd[{i}]")
        add(f"    c{i} = dcd[{i}]")
    add("    for f in range(nf):")
    add(ind + "wf = w[f]")
    for i in range(r):
        add(ind + f"d{i} = wf * c{i}")
    # A = I + Delta G and B = Delta P0, Delta_i = dk_i + j w dc_i (real part k_i, imaginary d_i).
    for i in range(r):
        for j in range(r):
            one = " + 1.0" if i == j else ""
            add(ind + f"gr = Gr[{i}, {j}, f]")
            add(ind + f"gi = Gi[{i}, {j}, f]")
            add(ind + f"a{i}_{j}r = k{i} * gr - d{i} * gi{one}")
            add(ind + f"a{i}_{j}i = k{i} * gi + d{i} * gr")
        for s in range(n_speed):
            add(ind + f"pr = P0r[{s}, {i}, f]")
            add(ind + f"pi = P0i[{s}, {i}, f]")
            add(ind + f"b{i}_{s}r = k{i} * pr - d{i} * pi")
            add(ind + f"b{i}_{s}i = k{i} * pi + d{i} * pr")
    for k in range(r):
        add(ind + f"m = a{k}_{k}r * a{k}_{k}r + a{k}_{k}i * a{k}_{k}i")
        cols = [f"a{{}}_{j}{p}" for j in range(k, r) for p in "ri"] + \
               [f"b{{}}_{s}{p}" for s in range(n_speed) for p in "ri"]
        for i in range(k + 1, r):
            add(ind + f"mi = a{i}_{k}r * a{i}_{k}r + a{i}_{k}i * a{i}_{k}i")
            add(ind + "sw = mi > m")
            add(ind + "m = mi if sw else m")
            upper, lower = [c.format(k) for c in cols], [c.format(i) for c in cols]
            # One select of the two rows as tuples: numba types it once, LLVM splits it.
            add(ind + f"{', '.join(upper + lower)} = ({', '.join(lower + upper)}) "
                      f"if sw else ({', '.join(upper + lower)})")
        add(ind + ("pm = m" if k == 0 else "pm = m if m < pm else pm"))
        add(ind + "m = 1.0 if m == 0.0 else m")
        add(ind + f"u{k}r = a{k}_{k}r / m")
        add(ind + f"u{k}i = -a{k}_{k}i / m")
        for i in range(k + 1, r):
            add(ind + f"lr = a{i}_{k}r * u{k}r - a{i}_{k}i * u{k}i")
            add(ind + f"li = a{i}_{k}r * u{k}i + a{i}_{k}i * u{k}r")
            targets = [(f"a{i}_{j}", f"a{k}_{j}") for j in range(k + 1, r)] + \
                      [(f"b{i}_{s}", f"b{k}_{s}") for s in range(n_speed)]
            for t, p in targets:
                add(ind + f"{t}r -= lr * {p}r - li * {p}i")
                add(ind + f"{t}i -= lr * {p}i + li * {p}r")
    add(ind + "pmin[f] = pm")
    for i in range(r - 1, -1, -1):
        for s in range(n_speed):
            add(ind + f"xr = b{i}_{s}r")
            add(ind + f"xi = b{i}_{s}i")
            for j in range(i + 1, r):
                add(ind + f"xr -= a{i}_{j}r * x{j}_{s}r - a{i}_{j}i * x{j}_{s}i")
                add(ind + f"xi -= a{i}_{j}r * x{j}_{s}i + a{i}_{j}i * x{j}_{s}r")
            add(ind + f"x{i}_{s}r = xr * u{i}r - xi * u{i}i")
            add(ind + f"x{i}_{s}i = xr * u{i}i + xi * u{i}r")
            add(ind + f"yr[{s}, {i}, f] = x{i}_{s}r")
            add(ind + f"yi[{s}, {i}, f] = x{i}_{s}i")
    add("")
    add("")
    add(_SOLVE)

    # H = Y0 - E y for OUTPUT_BLOCK outputs at a time (then one at a time for the rest), the sum
    # over the r elements written out: y is loaded once per block, H stays in registers.
    def block(width, pad, tag):
        # Names differ between the two loops (tag): a name shared by two loops makes numba
        # carry its last value from one to the other, and LLVM then cannot vectorise either.
        out = []
        for b in range(width):
            out.append(f"{pad}{tag}r{b} = Y0r[s, o + {b}, f]")
            out.append(f"{pad}{tag}i{b} = Y0i[s, o + {b}, f]")
        for e in range(r):
            out.append(f"{pad}{tag}yr = yr[d, s, {e}, f]")
            out.append(f"{pad}{tag}yi = yi[d, s, {e}, f]")
            for b in range(width):
                h, er, ei = f"{tag}r{b}", f"Er[o + {b}, {e}, f]", f"Ei[o + {b}, {e}, f]"
                out.append(f"{pad}{h} = {h} - {er} * {tag}yr + {ei} * {tag}yi")
                h = f"{tag}i{b}"
                out.append(f"{pad}{h} = {h} - {er} * {tag}yi - {ei} * {tag}yr")
        for b in range(width):
            out.append(f"{pad}pw[{b}, f] = {tag}r{b} * {tag}r{b} + {tag}i{b} * {tag}i{b}")
        return "\n".join(out)

    add(_OUTPUTS.format(ob=OUTPUT_BLOCK, eyb=block(OUTPUT_BLOCK, " " * 20, "h"),
                          ey1=block(1, " " * 20, "g")))
    return "\n".join(lines)


_HEADER = '''"""Generated by truckride.physics.kernel_unrolled for r = {r}, n_s = {ns}: do not edit."""
import numba
import numpy as np

# The flags of truckride.physics.kernel (rounding changes only); error_model "numpy": a division
# raises no exception, so the frequency loop has no branch out of it and vectorises.
OPTIONS = dict(cache=True, fastmath={{"reassoc", "contract", "arcp"}}, boundscheck=False, nogil=True,
               error_model="numpy")


@numba.njit(**OPTIONS)'''

_SOLVE = '''@numba.njit(**OPTIONS)
def solve(w, Gr, Gi, P0r, P0i, dk, dc, yr, yi):
    """y of every design into (yr, yi) (n_design, n_speed, r, nf); the first singular design, or -1."""
    nf = w.shape[0]
    pmin = np.empty(nf)
    for d in range(dk.shape[0]):
        solve_design(w, Gr, Gi, P0r, P0i, dk[d], dc[d], yr[d], yi[d], pmin)
        for f in range(nf):
            if pmin[f] == 0.0:
                return d
    return -1


'''

_OUTPUTS = '''@numba.njit(**OPTIONS)
def road_sums(pw, q, qw, acc, s, o, width, d, ms, msw):
    \"\"\"ms and msw of outputs o .. o + width - 1 from their |H|^2 in pw (paper eq. 11).\"\"\"
    nr, nf = q.shape[1], q.shape[2]
    for b in range(width):
        a = acc[o + b]
        for ro in range(nr):
            t = 0.0
            for f in range(nf):
                t += pw[b, f] * q[s, ro, f]
            ms[d, s, ro, o + b] = t
            if a >= 0:
                t = 0.0
                for f in range(nf):
                    t += pw[b, f] * qw[s, ro, f]
                msw[d, s, ro, a] = t


@numba.njit(**OPTIONS)
def outputs(Er, Ei, Y0r, Y0i, q, qw, acc, yr, yi, ms, msw):
    \"\"\"Mean squares ms and weighted msw of every design from its y (``solve``).\"\"\"
    nd, ns = yr.shape[0], yr.shape[1]
    no, nf = Y0r.shape[1], Y0r.shape[2]
    pw = np.empty(({ob}, nf))
    for d in range(nd):
        for s in range(ns):
            for o in range(0, no - no % {ob}, {ob}):
                for f in range(nf):
{eyb}
                road_sums(pw, q, qw, acc, s, o, {ob}, d, ms, msw)
            for o in range(no - no % {ob}, no):
                for f in range(nf):
{ey1}
                road_sums(pw, q, qw, acc, s, o, 1, d, ms, msw)
'''
