"""The unrolled mean-squares kernel (truckride.physics.kernel_unrolled): its generated solve
against LAPACK on matrices that need row exchanges, its choice, and its cache folder."""
import numpy as np
import pytest

from truckride.physics import kernel, kernel_unrolled
from truckride.physics.model import RideModel
from truckride.physics.response import RideEvaluator
from truckride.physics.road import get_road
from truckride.physics.vehicle import Vehicle

pytestmark = pytest.mark.skipif(not kernel.available(), reason="numba is not installed")


@pytest.mark.parametrize("r, n_speed", [(3, 2), (1, 1)])
def test_generated_solve_equals_lapack_where_rows_must_swap(r, n_speed):
    """``solve`` on random complex G, Delta and P0: (I + Delta G) y = Delta P0 at every lane,
    compared with numpy.linalg.solve (LAPACK zgesv, an independent path). Random matrices with
    Delta of order 1 are far from diagonally dominant, so most lanes exchange rows at some
    step; a wrong exchange or a missed one in the generated code gives errors of order 1.
    The bound 1e-10 sits well above the rounding of a well-conditioned 3 x 3 solve (~1e-15
    times its condition number, which the random draws keep below ~1e4 at the checked lanes)."""
    rng = np.random.default_rng(5)
    nf, nd = 64, 5
    w = np.linspace(0.5, 300.0, nf)
    Gr, Gi = rng.standard_normal((2, r, r, nf))
    P0r, P0i = rng.standard_normal((2, n_speed, r, nf))
    dk = rng.standard_normal((nd, r))
    dc = rng.standard_normal((nd, r)) / w.mean()
    yr = np.empty((nd, n_speed, r, nf))
    yi = np.empty_like(yr)
    solve = kernel_unrolled.compiled_module(r, n_speed).solve
    assert solve(w, Gr, Gi, P0r, P0i, dk, dc, yr, yi) == -1
    G = Gr + 1j * Gi
    swapped = 0
    for d in range(nd):
        delta = dk[d][:, None] + 1j * w[None, :] * dc[d][:, None]             # (r, nf)
        A = np.moveaxis(np.eye(r)[:, :, None] + delta[:, None, :] * G, -1, 0)  # (nf, r, r)
        B = np.moveaxis(delta[None] * (P0r + 1j * P0i), -1, 0)                 # (nf, n_speed, r)
        ref = np.linalg.solve(A, np.swapaxes(B, 1, 2))                         # (nf, r, n_speed)
        got = np.moveaxis(yr[d] + 1j * yi[d], -1, 0)                           # (nf, n_speed, r)
        keep = np.linalg.cond(A) < 1e4
        np.testing.assert_allclose(got[keep], np.swapaxes(ref, 1, 2)[keep], rtol=1e-10,
                                   atol=1e-10 * np.abs(ref).max())
        if r > 1:
            swapped += int(np.sum(np.abs(A[:, 1:, 0]).max(axis=1) > np.abs(A[:, 0, 0])))
    if r > 1:
        assert swapped > nf, "the draws should need row exchanges at many lanes"


def test_generated_solve_reports_a_singular_design():
    """A design whose I + Delta G has a zero column at one lane: the kernel names that design
    (the second), not a NaN in its results."""
    r, nf = 2, 8
    w = np.linspace(1.0, 8.0, nf)
    Gr = np.zeros((r, r, nf))
    Gi = np.zeros((r, r, nf))
    Gr[0, 0] = 1.0                                  # A = I + diag(delta) G: A_00 = 1 + delta_0
    P0r, P0i = np.ones((1, r, nf)), np.zeros((1, r, nf))
    dk = np.array([[0.5, 0.0], [-1.0, 0.0]])        # design 1: A_00 = 0, column 0 all zero
    dc = np.zeros((2, r))
    y = np.empty((2, 1, r, nf))
    assert kernel_unrolled.compiled_module(r, 1).solve(w, Gr, Gi, P0r, P0i, dk, dc, y, y.copy()) == 1


def test_kernel_choice_and_bounds():
    """``kernel.get`` gives the unrolled kernel only within (MAX_ELEMENTS, MAX_SPEEDS), the
    scratch-array one otherwise or without a speed count, and the same object each time."""
    assert kernel_unrolled.applies(1, 1) and kernel_unrolled.applies(kernel_unrolled.MAX_ELEMENTS, kernel_unrolled.MAX_SPEEDS)
    assert not kernel_unrolled.applies(kernel_unrolled.MAX_ELEMENTS + 1, 1)
    assert not kernel_unrolled.applies(2, kernel_unrolled.MAX_SPEEDS + 1)
    assert not kernel_unrolled.applies(0, 1)
    unrolled = kernel.get(1, 1)
    assert unrolled is kernel.get(1, 1)
    assert unrolled is not kernel.get(1) and kernel.get(1) is kernel.get(1, kernel_unrolled.MAX_SPEEDS + 1)


def test_loop_kernel_is_chosen_by_name():
    """kernel="loop" runs the scratch-array kernel even where the unrolled one applies; both
    give the reference numbers (1e-12: both exact to rounding)."""
    model = RideModel(Vehicle.reference())
    ev = RideEvaluator(model, design_elements=["seat"])
    rng = np.random.default_rng(2)
    dk = ev.k0 * (np.exp(rng.uniform(-1.4, 1.4, (4, 1))) - 1)
    dc = ev.c0 * (np.exp(rng.uniform(-1.4, 1.4, (4, 1))) - 1)
    road = [get_road("smooth-highway")]
    calls = []
    real = kernel.get
    try:
        kernel.get = lambda r, n_speed=None: calls.append(n_speed) or real(r, n_speed)
        loop = ev.mean_squares([20.0], road, dk, dc, kernel="loop")
        fast = ev.mean_squares([20.0], road, dk, dc, kernel="compiled")
    finally:
        kernel.get = real
    assert calls == [None, 1]
    ref = ev.mean_squares([20.0], road, dk, dc, kernel="numpy")
    for a, b, c in zip(loop, fast, ref):
        np.testing.assert_allclose(a, c, rtol=1e-12, atol=0)
        np.testing.assert_allclose(b, c, rtol=1e-12, atol=0)


def test_cache_folder(tmp_path, monkeypatch):
    """TRUCKRIDE_CACHE_DIR names the folder; the generated source is written there under a
    name that carries its hash, so a changed generator never reads a stale file."""
    monkeypatch.setenv("TRUCKRIDE_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(kernel_unrolled, "_KERNELS", {})
    kernel_unrolled.compiled_module(1, 2)
    files = list((tmp_path / "kernels").glob("truckride_ms_r1_s2_*.py"))
    assert len(files) == 1
    assert files[0].read_text() == kernel_unrolled.source(1, 2)


def test_kept_y_arrays_follow_the_designs(monkeypatch):
    """The y arrays the kernel keeps per thread and shape: calls of changing size and designs
    on one evaluator, from one thread and from two at once, each give the NumPy reference of
    their own designs (1e-12), also when fewer shapes are kept than the calls use; a changed
    design changes the numbers."""
    import threading

    model = RideModel(Vehicle.reference())
    ev = RideEvaluator(model, design_elements=["seat", "cab.front_mount"])
    rng = np.random.default_rng(4)
    n = 2 * kernel_unrolled.DESIGN_BLOCK + 3
    dk = ev.k0 * (np.exp(rng.uniform(-1.4, 1.4, (n, 2))) - 1)
    dc = ev.c0 * (np.exp(rng.uniform(-1.4, 1.4, (n, 2))) - 1)
    road = [get_road("rough-runway")]
    ref = ev.mean_squares([20.0], road, dk, dc, kernel="numpy")
    blocks = [slice(0, 1), slice(1, 2), slice(0, n), slice(2, 5), slice(3, 4), slice(5, 5 + kernel_unrolled.DESIGN_BLOCK)]

    def check(failures):
        for b in blocks:
            got = ev.mean_squares([20.0], road, dk[b], dc[b])
            for a, want in zip(got, ref):
                if not np.allclose(a, want[b], rtol=1e-12, atol=0):
                    failures.append(b)

    for kept in (kernel_unrolled._KEPT_SHAPES, 1):
        monkeypatch.setattr(kernel_unrolled, "_KEPT_SHAPES", kept)
        failures = []
        check(failures)
        threads = [threading.Thread(target=check, args=(failures,)) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert failures == []
    first, second = ev.mean_squares([20.0], road, dk[:1], dc[:1]), ev.mean_squares([20.0], road, dk[1:2], dc[1:2])
    assert not np.allclose(first[0], second[0], rtol=1e-6, atol=0)
