"""Statistical linearisation of Coulomb friction for the frequency-domain ride model.

The linear model (paper eq. 3) has no place for the Coulomb friction of a seat's scissor
linkage or a cab mount's bushes (``friction`` in a vehicle's ``[nonlinear]`` table,
:mod:`truckride.physics.nonlinear`). Left out, a soft seat looks far better than it rides: its
friction holds it nearly rigid when the relative motion is small. Statistical (equivalent)
linearisation replaces the friction force F_c tanh(v / v_s) across an element whose stroke
velocity v is a zero-mean Gaussian process of standard deviation sigma by the viscous
damping that minimises the mean-square force error, c_eq = E[dF/dv] (Kazakov's rule for
Gaussian response; J. B. Roberts and P. D. Spanos, *Random Vibration and Statistical
Linearization*, Wiley, 1990, ch. 5):

    c_eq(sigma) = (F_c / v_s) E[sech^2(v / v_s)],   v ~ N(0, sigma^2).

It tends to F_c / v_s (the regularised law's viscous slope) for sigma << v_s and to
sqrt(2 / pi) F_c / sigma (ideal Coulomb friction) for sigma >> v_s. sigma is itself the RMS
stroke velocity of the linear model with c + c_eq(sigma) on the element: a fixed point per
design, road, speed and load (:func:`equivalent_mean_squares`). The friction's damping
therefore differs between scenarios, and each speed-road pair is solved on its own.

Only the friction is linearised here. End stops stay out of the frequency domain (the travel
limits keep the stroke clear of them, ``truckride.problem.margins``), and the bilinear damper
laws are built with the element's linear damping as their mean coefficient
(:class:`truckride.physics.nonlinear.DamperLaw`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from truckride.errors import ConvergenceError
from truckride.physics.model import RideModel
from truckride.physics.response import OutputSpec

__all__ = [
    "FRICTION_MODELS",
    "STROKE_VELOCITY",
    "FrictionTerms",
    "equivalent_damping",
    "equivalent_mean_squares",
    "friction_terms",
    "velocity_outputs",
]

#: How the frequency-domain model treats the vehicle's Coulomb friction: ``"equivalent"``
#: (statistical linearisation, this module) or ``"linear"`` (left out: the paper's model).
FRICTION_MODELS = ("equivalent", "linear")
#: Output quantity of an element's stroke velocity (m/s), the argument of its friction law.
STROKE_VELOCITY = "stroke_velocity"
#: Relative tolerance of the fixed point on sigma: far below any figure the tool reports, and
#: reached in 5-8 evaluations (measured on the default problem) by the secant steps.
TOLERANCE = 1e-12
MAX_ITERATIONS = 60

# Trapezoid nodes of the Gaussian expectation (equivalent_damping). The integrands are
# analytic in a strip of half-width pi/2 (the poles of sech^2), so the trapezoid rule's error
# is about exp(-2 pi (pi/2) / h) = 1e-17 for h = 0.25 (L. N. Trefethen and J. A. C. Weideman,
# SIAM Review 56, 2014, sec. 5); the ranges cut the Gaussian at 9 sigma and sech^2 at
# 4 exp(-40), both below 1e-17.
_H = 0.25
_Z = np.arange(-9.0, 9.0 + _H / 2, _H)
_U = np.arange(-20.0, 20.0 + _H / 2, _H)
_SQRT_2PI = np.sqrt(2.0 * np.pi)


def equivalent_damping(sigma, force, velocity_scale) -> tuple[np.ndarray, np.ndarray]:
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


@dataclass(frozen=True)
class FrictionTerms:
    """The friction elements an evaluator linearises (:func:`friction_terms`).

    ``column`` is each element's place among the evaluator's design elements (its dc column),
    ``output`` the place of its stroke velocity among the evaluator's outputs.
    """

    names: tuple[str, ...]
    column: np.ndarray
    output: np.ndarray
    force: np.ndarray
    velocity_scale: np.ndarray

    def __len__(self) -> int:
        return len(self.names)


def velocity_outputs(model: RideModel, names) -> list[OutputSpec]:
    """Stroke-velocity outputs v = s (d^T X) of the named elements (for ``RideEvaluator``)."""
    zero_u = np.zeros(len(model.inputs))
    by_name = {e.name: e for e in model.elements}
    return [OutputSpec(STROKE_VELOCITY, n, by_name[n].d, zero_u, (0.0, 1.0, 0.0), "m/s") for n in names]


def friction_laws(model: RideModel) -> dict:
    """Element name -> Friction of the model's vehicle (its ``[nonlinear]`` table), in table order."""
    from truckride.physics.nonlinear import parse_nonlinear

    laws = parse_nonlinear(getattr(model.vehicle, "nonlinear", None), model)
    return {n: laws[n].friction for n in model.table.names if n in laws and laws[n].friction is not None}


def friction_terms(evaluator, laws: dict) -> FrictionTerms:
    """The terms of ``laws`` (name -> Friction) on an evaluator built with their elements as
    design elements and their ``velocity_outputs`` among its outputs."""
    names = tuple(laws)
    labels = [o.label for o in evaluator.specs]
    return FrictionTerms(
        names=names,
        column=np.array([evaluator.design_elements.index(n) for n in names], dtype=int),
        output=np.array([labels.index(f"{STROKE_VELOCITY}:{n}") for n in names], dtype=int),
        force=np.array([laws[n].force for n in names], dtype=float),
        velocity_scale=np.array([laws[n].velocity_scale for n in names], dtype=float))


def equivalent_mean_squares(evaluator, terms: FrictionTerms, speeds, roads, dk, dc, weighting: str = "Wk",
                            tol: float = TOLERANCE, max_iter: int = MAX_ITERATIONS):
    """Mean squares with each friction element's equivalent damping at its fixed point.

    Solves sigma = sqrt(h(c + c_eq(sigma))) for every design and speed-road pair, h the stroke
    velocity's mean square (module docstring). The map is increasing in sigma with slope
    c_eq / (2 (c + c_eq)) < 1/2 for a mean square inversely proportional to the damping, so the
    plain iteration from the linear model's sigma converges. Where friction dominates,
    sqrt(h) ~ sigma^(1/2) and the plain iteration only halves the error per step; steps on
    log(sqrt(h) / sigma) against log(sigma), first with that slope and then the secant's, one
    per friction element, make it superlinear.

    Parameters
    ----------
    evaluator : RideEvaluator
        Built with the friction elements among its design elements and their stroke velocities
        among its outputs (:func:`friction_terms`).
    terms : FrictionTerms
    speeds : array_like (n_pair,)
        m/s, one per pair.
    roads : list of RoadPSD (n_pair,)
    dk, dc : ndarray (n_design, r)
        The designs' changes from the base, without friction.
    weighting : {"Wk", "Wd"}

    Returns
    -------
    ms : ndarray (n_design, n_pair, n_out)
    msw : ndarray (n_design, n_pair, n_acc)
        As ``RideEvaluator.mean_squares`` gives them, at the equivalent damping.
    c_eq : ndarray (n_design, n_pair, n_friction)
        Each friction element's equivalent damping (N s/m).

    Raises
    ------
    ConvergenceError
        If the fixed point is not reached to ``tol`` in ``max_iter`` evaluations.
    """
    speeds = np.atleast_1d(np.asarray(speeds, dtype=float))
    dk, dc = np.atleast_2d(dk), np.atleast_2d(dc)
    nd, npair, nf = len(dk), len(speeds), len(terms)
    ms = msw = None
    c_eq = np.zeros((nd, npair, nf))
    for j in range(npair):
        v, road = speeds[j:j + 1], [roads[j]]

        def evaluate(rows, ceq):
            dcj = dc[rows].copy()
            dcj[:, terms.column] += ceq
            a, b = evaluator.mean_squares(v, road, dk[rows], dcj, weighting)
            return a[:, 0, 0], b[:, 0, 0]

        a, b = evaluate(slice(None), np.zeros((nd, nf)))
        if ms is None:
            ms, msw = np.empty((nd, npair, a.shape[-1])), np.empty((nd, npair, b.shape[-1]))
        if nf == 0:
            ms[:, j], msw[:, j] = a, b
            continue
        sigma = np.sqrt(a[:, terms.output])                    # the linear model's: the largest
        previous = None                                         # (sigma, residual) of the last step
        active = np.arange(nd)
        for _ in range(max_iter):
            ceq = equivalent_damping(sigma, terms.force, terms.velocity_scale)[0]
            a, b = evaluate(active, ceq)
            image = np.sqrt(a[:, terms.output])
            residual = image - sigma
            done = np.all(np.abs(residual) <= tol * np.maximum(image, 1e-300), axis=1)
            rows = active[done]
            ms[rows, j], msw[rows, j], c_eq[rows, j] = a[done], b[done], ceq[done]
            # The residual in logs is nearly linear where friction dominates (c_eq ~ 1/sigma,
            # h ~ 1/c): secant steps on it, with the plain step where the secant fails.
            log_sigma, log_residual = np.log(sigma), np.log(image) - np.log(sigma)
            # The first step takes the friction-dominated slope 1/2 of that line (measured: 6
            # evaluations instead of 8 on the default problem); later ones the secant's.
            step = np.exp(log_sigma + 2.0 * log_residual)
            if previous is not None:
                u0, r0 = previous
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
                f"equivalent friction damping: the fixed point sigma = sqrt(h(c + c_eq(sigma))) of "
                f"{len(active)} design(s) did not converge to {tol:g} in {max_iter} evaluations "
                f"(speed {speeds[j]:g} m/s, road {getattr(roads[j], 'name', roads[j])})")
    return ms, msw, c_eq
