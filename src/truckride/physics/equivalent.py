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
#: reached in 5-8 evaluations (measured on the default problem) by the secant steps.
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
    delta, d_sigma, d_c = np.zeros(sigma.shape), np.zeros(sigma.shape), np.zeros(sigma.shape)
    for e, law in enumerate(terms.laws):
        if law.damper is not None:
            bilinear = law.damper.kind == "bilinear"
            unit, unit_slope = damper_damping(law.damper, sigma[..., e], 1.0)
            scale = c_linear[..., e] if bilinear else 1.0
            delta[..., e] += scale * unit - c_linear[..., e]
            d_sigma[..., e] += scale * unit_slope
            d_c[..., e] += (unit if bilinear else 0.0) - 1.0
        if law.friction is not None:
            c_f, slope = friction_damping(sigma[..., e], law.friction.force, law.friction.velocity_scale)
            delta[..., e] += c_f
            d_sigma[..., e] += slope
    return delta, d_sigma, d_c


def equivalent_mean_squares(evaluator, terms: RateTerms, speeds, roads, dk, dc, weighting: str = "Wk",
                            tol: float = TOLERANCE, max_iter: int = MAX_ITERATIONS):
    """Mean squares with each rate law's equivalent damping at its fixed point.

    Solves sigma = sqrt(h(c + delta(sigma))) for every design and speed-road pair, h the stroke
    velocities' mean squares and delta = c_eq - c (module docstring). For friction the map is
    increasing in sigma with slope c_eq / (2 (c + c_eq)) < 1/2 for a mean square inversely
    proportional to the damping, so the plain iteration from the linear model's sigma
    converges, but only halves the error per step where friction dominates, where
    sqrt(h) ~ sigma^(1/2). Steps on log(sqrt(h) / sigma) against log(sigma), first with that
    slope and then the secant's, one per element, make it superlinear.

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
    for j in range(npair):
        v, road = speeds[j:j + 1], [roads[j]]

        def evaluate(rows, delta):
            dcj = dc[rows].copy()
            dcj[:, terms.column] += delta
            a, b = evaluator.mean_squares(v, road, dk[rows], dcj, weighting)
            return a[:, 0, 0], b[:, 0, 0]

        a, b = evaluate(slice(None), np.zeros((nd, ne)))
        if ms is None:
            ms, msw = np.empty((nd, npair, a.shape[-1])), np.empty((nd, npair, b.shape[-1]))
        if ne == 0:
            ms[:, j], msw[:, j] = a, b
            continue
        sigma = np.sqrt(a[:, terms.output])                    # the linear model's
        previous = None                                         # (log sigma, log residual) of the last step
        active = np.arange(nd)
        for _ in range(max_iter):
            delta = damping_change(terms, sigma, c_lin[active])[0]
            a, b = evaluate(active, delta)
            image = np.sqrt(a[:, terms.output])
            done = np.all(np.abs(image - sigma) <= tol * np.maximum(image, 1e-300), axis=1)
            rows = active[done]
            ms[rows, j], msw[rows, j], c_eq[rows, j] = a[done], b[done], (c_lin[active] + delta)[done]
            # The residual in logs is nearly linear where friction dominates (c_eq ~ 1/sigma,
            # h ~ 1/c): secant steps on it, with the plain step where the secant fails. The
            # first step takes the friction-dominated slope 1/2 (measured: 6 evaluations
            # instead of 8 on the default problem).
            log_sigma, log_residual = np.log(sigma), np.log(image) - np.log(sigma)
            step = np.exp(log_sigma + 2.0 * log_residual)
            if previous is not None:
                u0, r0 = previous
                with np.errstate(divide="ignore", invalid="ignore"):   # a flat step: the plain one
                    slope = (log_residual - r0) / np.where(log_sigma != u0, log_sigma - u0, np.nan)
                    secant = log_sigma - log_residual / slope
                ok = np.isfinite(secant) & (slope < 0)
                step = np.where(ok, np.exp(np.where(ok, secant, 0.0)), image)
            step = np.where(np.isfinite(step) & (step > 0), step, image)
            keep = ~done
            if not keep.any():
                break
            previous = (log_sigma[keep], log_residual[keep])
            sigma, active = step[keep], active[keep]
        else:
            raise ConvergenceError(
                f"equivalent damping: the fixed point sigma = sqrt(h(c + c_eq(sigma))) of "
                f"{len(active)} design(s) did not converge to {tol:g} in {max_iter} evaluations "
                f"(speed {speeds[j]:g} m/s, road {getattr(roads[j], 'name', roads[j])})")
    return ms, msw, c_eq
