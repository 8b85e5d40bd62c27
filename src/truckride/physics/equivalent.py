"""Statistical linearisation of damper laws and friction for the frequency-domain ride model.

The linear model (paper eq. 3) has one viscous coefficient per element. The vehicle's
``[nonlinear]`` table (:mod:`truckride.physics.nonlinear`) may give an element a damper law
F_d(v) (bilinear or tabulated, of the compression velocity v) in place of that coefficient, and
Coulomb friction F_c tanh(v / v_s), e.g. a seat's scissor linkage. Left out, a soft seat looks
far better than it rides (its friction holds it nearly rigid when the relative motion is
small), and the axle dampers' high-speed branch is missed on rough roads. Statistical
(equivalent) linearisation replaces the element's force law F(v) by the viscous damping that
minimises the mean-square force error for a zero-mean Gaussian stroke velocity of standard
deviation sigma, c_eq = E[F'(v)] (Kazakov's rule; J. B. Roberts and P. D. Spanos, *Random
Vibration and Statistical Linearization*, Wiley, 1990, ch. 5):

- friction: (F_c / v_s) E[sech^2(v / v_s)], from F_c / v_s (sigma << v_s) to
  sqrt(2 / pi) F_c / sigma (sigma >> v_s, ideal Coulomb friction);
- a piecewise-linear damper law of slopes s_p between breakpoints a_p < b_p:
  sum_p s_p (Phi(b_p / sigma) - Phi(a_p / sigma)), Phi the standard normal distribution. A
  bilinear law scales with the element's linear damping c (its mean coefficient), a table
  does not (it replaces c).

sigma is itself the RMS stroke velocity of the linear model with c_eq on the element: a fixed
point per design, road, speed and load (:func:`equivalent_mean_squares`). The elements'
damping therefore differs between scenarios, and each speed-road pair is solved on its own.
End stops stay out of the frequency domain: the travel limits keep the strokes clear of them
(``truckride.problem.margins``), and the time-domain verification checks them.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.special import ndtr

from truckride.errors import ConvergenceError
from truckride.physics.model import RideModel
from truckride.physics.response import OutputSpec

__all__ = [
    "RATE_LAW_MODELS",
    "STROKE_VELOCITY",
    "RateTerms",
    "damper_damping",
    "damping_change",
    "equivalent_mean_squares",
    "friction_damping",
    "rate_laws",
    "rate_terms",
    "velocity_outputs",
]

#: How the frequency-domain model treats the vehicle's damper laws and friction: ``"equivalent"``
#: (statistical linearisation, this module) or ``"linear"`` (each element's linear damping
#: alone: the paper's model).
RATE_LAW_MODELS = ("equivalent", "linear")
#: Output quantity of an element's stroke velocity (m/s), the argument of its rate law.
STROKE_VELOCITY = "stroke_velocity"
#: Relative tolerance of the fixed point on sigma: far below any figure the tool reports, and
#: reached in about 6 evaluations per design and scenario (measured on the default problem).
TOLERANCE = 1e-12
MAX_ITERATIONS = 60

# Trapezoid nodes of the Gaussian expectation (friction_damping). The integrands are
# analytic in a strip of half-width pi/2 (the poles of sech^2), so the trapezoid rule's error
# is about exp(-2 pi (pi/2) / h) = 1e-17 for h = 0.25 (L. N. Trefethen and J. A. C. Weideman,
# SIAM Review 56, 2014, sec. 5); the ranges cut the Gaussian at 9 sigma and sech^2 at
# 4 exp(-40), both below 1e-17.
_H = 0.25
_Z = np.arange(-9.0, 9.0 + _H / 2, _H)
_U = np.arange(-20.0, 20.0 + _H / 2, _H)
_SQRT_2PI = np.sqrt(2.0 * np.pi)


def friction_damping(sigma, force, velocity_scale) -> tuple[np.ndarray, np.ndarray]:
    """Equivalent viscous damping of friction F_c tanh(v / v_s) under Gaussian v, and its slope.

    Parameters
    ----------
    sigma : array_like
        RMS stroke velocity (m/s, > 0).
    force, velocity_scale : float or array_like
        F_c (N) and v_s (m/s), broadcast against ``sigma``.

    Returns
    -------
    c_eq : ndarray
        (F_c / v_s) E[sech^2(v / v_s)] (N s/m), module docstring.
    dc_dsigma : ndarray
        d c_eq / d sigma (N s^2/m^2), for the fixed point's derivatives.
    """
    sigma = np.asarray(sigma, dtype=float)
    force, vs = np.asarray(force, dtype=float), np.asarray(velocity_scale, dtype=float)
    s = np.broadcast_to(sigma / vs, np.broadcast_shapes(sigma.shape, force.shape, vs.shape))
    e, de = np.empty(s.shape), np.empty(s.shape)
    narrow = s <= 1.0
    # sigma <= v_s: in z = v / sigma, E = int sech^2(s z) phi(z) dz.
    sn = s[narrow][..., None]
    phi = np.exp(-0.5 * _Z**2) / _SQRT_2PI
    sech2 = 1.0 / np.cosh(sn * _Z) ** 2
    e[narrow] = _H * np.sum(sech2 * phi, axis=-1)
    de[narrow] = _H * np.sum(-2.0 * _Z * np.tanh(sn * _Z) * sech2 * phi, axis=-1)
    # sigma > v_s: in u = v / v_s, E = int sech^2(u) phi(u / s) / s du (the Gaussian is the wide one).
    sw = s[~narrow][..., None]
    g = np.exp(-0.5 * (_U / sw) ** 2) / (_SQRT_2PI * sw)
    sech2u = 1.0 / np.cosh(_U) ** 2
    e[~narrow] = _H * np.sum(sech2u * g, axis=-1)
    de[~narrow] = _H * np.sum(sech2u * g * ((_U / sw) ** 2 - 1.0) / sw, axis=-1)
    return force / vs * e, force / vs**2 * de


def damper_damping(law, sigma, c_linear: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """E[F_d'(v)] of a damper law (``nonlinear.DamperLaw``) under Gaussian v, and its slope.

    Parameters
    ----------
    law : DamperLaw
        Piecewise linear in v: its table or bilinear points and the slopes beyond them.
    sigma : array_like
        RMS stroke velocity (m/s, > 0).
    c_linear : float
        The element's linear damping, which a bilinear law scales with (module docstring).

    Returns
    -------
    c_eq, dc_dsigma : ndarray
        sum_p s_p (Phi(b_p / sigma) - Phi(a_p / sigma)) (N s/m) and its derivative in sigma,
        sum_p s_p (a_p phi(a_p / sigma) - b_p phi(b_p / sigma)) / sigma^2.
    """
    sigma = np.asarray(sigma, dtype=float)[..., None]
    v, F = law.tabulated(c_linear)
    lo, hi = law.slopes(c_linear)
    slopes = np.concatenate([[lo], np.diff(F) / np.diff(v), [hi]])          # one per piece
    # The standard normal at each breakpoint; clipped so that v / sigma stays finite for any sigma.
    x = np.clip(v / np.maximum(sigma, 1e-300), -40.0, 40.0)
    cdf = np.concatenate([np.zeros(sigma.shape), ndtr(x), np.ones(sigma.shape)], axis=-1)
    xphi = np.concatenate([np.zeros(sigma.shape), x * np.exp(-0.5 * x**2) / _SQRT_2PI, np.zeros(sigma.shape)],
                          axis=-1)
    c_eq = np.sum(slopes * np.diff(cdf, axis=-1), axis=-1)
    # d Phi(a / sigma) / d sigma = -(a / sigma) phi(a / sigma) / sigma.
    dc = -np.sum(slopes * np.diff(xphi, axis=-1), axis=-1) / sigma[..., 0]
    return c_eq, dc


@dataclass(frozen=True)
class RateTerms:
    """The elements with a damper law or friction that an evaluator linearises (:func:`rate_terms`).

    ``column`` is each element's place among the evaluator's design elements (its dc column),
    ``output`` the place of its stroke velocity among the evaluator's outputs, ``c0`` its
    linear damping in the evaluator's base model, ``laws`` its ``nonlinear.ElementLaw``.
    """

    names: tuple[str, ...]
    column: np.ndarray
    output: np.ndarray
    c0: np.ndarray
    laws: tuple

    def __len__(self) -> int:
        return len(self.names)

    @cached_property
    def tables(self) -> dict:
        """The laws as arrays over the elements, for ``damping_change`` in one pass: damper
        breakpoints (n, P, padded by repeating the last, a piece of no width) and slopes
        (n, P + 1) at c = 1 for bilinear laws, which ``scale`` marks; friction force and
        velocity scale (0 and 1 without friction)."""
        n = len(self.laws)
        pts = [law.damper.tabulated(1.0) if law.damper is not None else (np.zeros(1), np.zeros(1))
               for law in self.laws]
        width = max(len(v) for v, _ in pts) if n else 1
        V, S = np.zeros((n, width)), np.zeros((n, width + 1))
        for e, (law, (v, F)) in enumerate(zip(self.laws, pts)):
            if law.damper is None:
                continue
            lo, hi = law.damper.slopes(1.0)
            V[e] = np.concatenate([v, np.full(width - len(v), v[-1])])
            S[e] = np.concatenate([[lo], np.diff(F) / np.diff(v), np.zeros(width - len(v)), [hi]])
        return {"V": V, "S": S,
                "damper": np.array([law.damper is not None for law in self.laws]),
                "scale": np.array([law.damper is not None and law.damper.kind == "bilinear" for law in self.laws]),
                "force": np.array([law.friction.force if law.friction is not None else 0.0 for law in self.laws]),
                "vs": np.array([law.friction.velocity_scale if law.friction is not None else 1.0
                                for law in self.laws])}


def velocity_outputs(model: RideModel, names) -> list[OutputSpec]:
    """Stroke-velocity outputs v = s (d^T X) of the named elements (for ``RideEvaluator``)."""
    zero_u = np.zeros(len(model.inputs))
    by_name = {e.name: e for e in model.elements}
    return [OutputSpec(STROKE_VELOCITY, n, by_name[n].d, zero_u, (0.0, 1.0, 0.0), "m/s") for n in names]


def rate_laws(model: RideModel) -> dict:
    """Element name -> ElementLaw of the model's vehicle elements with a damper law or friction,
    in element-table order."""
    from truckride.physics.nonlinear import parse_nonlinear

    laws = parse_nonlinear(getattr(model.vehicle, "nonlinear", None), model)
    return {n: laws[n] for n in model.table.names
            if n in laws and (laws[n].damper is not None or laws[n].friction is not None)}


def rate_terms(evaluator, laws: dict) -> RateTerms:
    """The terms of ``laws`` (name -> ElementLaw) on an evaluator built with their elements as
    design elements and their ``velocity_outputs`` among its outputs."""
    names = tuple(laws)
    labels = [o.label for o in evaluator.specs]
    column = np.array([evaluator.design_elements.index(n) for n in names], dtype=int)
    return RateTerms(names=names, column=column,
                     output=np.array([labels.index(f"{STROKE_VELOCITY}:{n}") for n in names], dtype=int),
                     c0=np.asarray(evaluator.c0, dtype=float)[column], laws=tuple(laws[n] for n in names))


def damping_change(terms: RateTerms, sigma, c_linear):
    """Each element's equivalent damping minus its linear one, with both derivatives.

    Parameters
    ----------
    terms : RateTerms
    sigma : ndarray (..., n_elements)
        RMS stroke velocities (m/s).
    c_linear : ndarray (..., n_elements)
        The elements' linear damping (N s/m) in each design.

    Returns
    -------
    delta, d_sigma, d_c : ndarray (..., n_elements)
        c_eq - c, d(c_eq - c)/d sigma and d(c_eq - c)/d c (a bilinear law scales with c, a
        table replaces it: -1, friction adds to it: 0).
    """
    sigma, c_linear = np.asarray(sigma, dtype=float), np.asarray(c_linear, dtype=float)
    t = terms.tables
    # Damper laws (damper_damping, all elements at once): E[F'] at c = 1 for bilinear laws.
    x = np.clip(t["V"] / np.maximum(sigma, 1e-300)[..., None], -40.0, 40.0)                 # (..., n, P)
    edge = np.zeros(x.shape[:-1] + (1,))
    cdf = np.concatenate([edge, ndtr(x), edge + 1.0], axis=-1)
    xphi = np.concatenate([edge, x * np.exp(-0.5 * x**2) / _SQRT_2PI, edge], axis=-1)
    unit = np.sum(t["S"] * np.diff(cdf, axis=-1), axis=-1)
    unit_slope = -np.sum(t["S"] * np.diff(xphi, axis=-1), axis=-1) / sigma
    scale = np.where(t["scale"], c_linear, 1.0)
    damper = t["damper"]
    delta = np.where(damper, scale * unit - c_linear, 0.0)
    d_sigma = np.where(damper, scale * unit_slope, 0.0)
    d_c = np.where(damper, np.where(t["scale"], unit, 0.0) - 1.0, 0.0)
    friction = t["force"] > 0
    if friction.any():
        c_f, slope = friction_damping(sigma[..., friction], t["force"][friction], t["vs"][friction])
        delta[..., friction] += c_f
        d_sigma[..., friction] += slope
    return delta, d_sigma, d_c


def _broyden_step(u, g, B, previous):
    """The next log sigma by Broyden's method on g(u) = log sqrt(h) - u, u = log sigma.

    ``B`` (n, m, m) approximates dg/du per design. It starts as diag(a - 1), a the map's slope
    in logs: 1/2 for friction (its limit where friction dominates, c_eq ~ 1/sigma and
    h ~ 1/c), 0 for a damper law alone, so the first step is u + g / (1 - a) (measured: 6
    evaluations instead of 8 on the default problem). Each step then updates it by the rank-one
    "good" Broyden formula B += (dg - B du) du^T / (du^T du) (C. G. Broyden, Math. Comp. 19,
    1965, 577-593; J. E. Dennis and R. B. Schnabel, Numerical Methods for Unconstrained
    Optimization and Nonlinear Equations, SIAM, 1996, sec. 8.1), which learns the coupling of
    the elements, and steps u - B^-1 g. Designs where it fails take the plain step u + g.
    """
    if previous is not None:
        du, dg = u - previous[0], g - previous[1]
        nrm = np.einsum("nm,nm->n", du, du)
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = (dg - np.einsum("nij,nj->ni", B, du)) / np.where(nrm > 0, nrm, np.inf)[:, None]
        B = B + corr[:, :, None] * du[:, None, :]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        try:
            step = u - np.linalg.solve(B, g[..., None])[..., 0]
        except np.linalg.LinAlgError:
            step = np.full_like(u, np.nan)
    ok = np.all(np.isfinite(step), axis=1, keepdims=True)
    return np.where(ok, step, u + g), B


def equivalent_mean_squares(evaluator, terms: RateTerms, speeds, roads, dk, dc, weighting: str = "Wk",
                            tol: float = TOLERANCE, max_iter: int = MAX_ITERATIONS, iterate_with=None,
                            sigma_start=None):
    """Mean squares with each rate law's equivalent damping at its fixed point.

    Solves sigma = sqrt(h(c + delta(sigma))) for every design and speed-road pair, h the stroke
    velocities' mean squares and delta = c_eq - c (module docstring). For friction the map is
    increasing in sigma with slope c_eq / (2 (c + c_eq)) < 1/2 for a mean square inversely
    proportional to the damping, so the plain iteration from the linear model's sigma
    converges, but only halves the error per step where friction dominates, where
    sqrt(h) ~ sigma^(1/2). Broyden's method on the residual in logs makes it fast
    (``_broyden_step``).

    Parameters
    ----------
    evaluator : RideEvaluator
        Built with the law elements among its design elements and their stroke velocities
        among its outputs (:func:`rate_terms`).
    terms : RateTerms
    speeds : array_like (n_pair,)
        m/s, one per pair.
    roads : list of RoadPSD (n_pair,)
    dk, dc : ndarray (n_design, r)
        The designs' changes from the base, with the linear damping.
    weighting : {"Wk", "Wd"}
    iterate_with : RideEvaluator, optional
        The same vehicle and design elements with the law elements' stroke velocities as its
        only outputs, in ``terms`` order (``standard_outputs=False``): the iterations use it,
        and ``evaluator`` gives the outputs once at the fixed point (27 % less per iteration
        at r = 11, measured). Its velocities equal ``evaluator``'s bit for bit.
    sigma_start : array_like (n_pair, n_elements), optional
        First guess of sigma for every design, e.g. the baseline design's fixed point (the same
        for every design, so that a design's result does not depend on the others in the batch
        or on earlier calls). Default: the linear model's sigma.

    Returns
    -------
    ms : ndarray (n_design, n_pair, n_out)
    msw : ndarray (n_design, n_pair, n_acc)
        As ``RideEvaluator.mean_squares`` gives them, at the equivalent damping.
    c_eq : ndarray (n_design, n_pair, n_elements)
        Each law element's equivalent damping (N s/m).

    Raises
    ------
    ConvergenceError
        If the fixed point is not reached to ``tol`` in ``max_iter`` evaluations.
    """
    speeds = np.atleast_1d(np.asarray(speeds, dtype=float))
    dk, dc = np.atleast_2d(dk), np.atleast_2d(dc)
    nd, npair, ne = len(dk), len(speeds), len(terms)
    c_lin = terms.c0 + dc[:, terms.column]                         # (nd, ne)
    ms = msw = None
    c_eq = np.zeros((nd, npair, ne))
    first_slope = np.array([0.5 if law.friction is not None else 0.0 for law in terms.laws])
    fast = iterate_with if iterate_with is not None else evaluator
    velocity = np.arange(ne) if iterate_with is not None else terms.output
    for j in range(npair):
        v, road = speeds[j:j + 1], [roads[j]]

        def evaluate(ev, rows, delta):
            dcj = dc[rows].copy()
            dcj[:, terms.column] += delta
            a, b = ev.mean_squares(v, road, dk[rows], dcj, weighting)
            return a[:, 0, 0], b[:, 0, 0]

        if ne == 0:
            a, b = evaluate(evaluator, slice(None), np.zeros((nd, 0)))
            if ms is None:
                ms, msw = np.empty((nd, npair, a.shape[-1])), np.empty((nd, npair, b.shape[-1]))
            ms[:, j], msw[:, j] = a, b
            continue
        if sigma_start is None:
            sigma = np.sqrt(evaluate(fast, slice(None), np.zeros((nd, ne)))[0][:, velocity])   # the linear model's
        else:
            sigma = np.broadcast_to(np.asarray(sigma_start, dtype=float)[j], (nd, ne)).copy()
        previous = None                                         # (log sigma, residual) of the last step
        B = np.broadcast_to(np.diag(first_slope - 1.0), (nd, ne, ne)).copy()
        active = np.arange(nd)
        for _ in range(max_iter):
            delta = damping_change(terms, sigma, c_lin[active])[0]
            image = np.sqrt(evaluate(fast, active, delta)[0][:, velocity])
            done = np.all(np.abs(image - sigma) <= tol * np.maximum(image, 1e-300), axis=1)
            rows = active[done]
            if done.any():                                      # every output, once, at the fixed point
                a, b = evaluate(evaluator, rows, delta[done])
                if ms is None:
                    ms, msw = np.empty((nd, npair, a.shape[-1])), np.empty((nd, npair, b.shape[-1]))
                ms[rows, j], msw[rows, j], c_eq[rows, j] = a, b, (c_lin[active] + delta)[done]
            keep = ~done
            if not keep.any():
                break
            u, g = np.log(sigma[keep]), np.log(image[keep]) - np.log(sigma[keep])
            step, B = _broyden_step(u, g, B[keep], None if previous is None else
                                    (previous[0][keep], previous[1][keep]))
            previous = (u, g)
            sigma, active = np.exp(step), active[keep]
        else:
            raise ConvergenceError(
                f"equivalent damping: the fixed point sigma = sqrt(h(c + c_eq(sigma))) of "
                f"{len(active)} design(s) did not converge to {tol:g} in {max_iter} evaluations "
                f"(speed {speeds[j]:g} m/s, road {getattr(roads[j], 'name', roads[j])})")
    return ms, msw, c_eq
