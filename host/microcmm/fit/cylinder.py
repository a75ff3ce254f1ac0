"""Cylinder: geometric fit of the distance to the axis by Gauss–Newton (Shakarji 1998).

Minimal parameters per step: shifts of the axis point along the frame (e1, e2) perpendicular
to the axis, tilts of the axis towards e1 and e2, and the radius. The seed tries each
principal direction of the points as the axis (a long cylinder's is its largest, a short
one's its smallest) and keeps the best converged fit.
"""

from __future__ import annotations

import numpy as np

from .feature import (
    Fit,
    about_axis,
    as_points,
    best_of_seeds,
    normal_variance,
    parameter_covariance,
    perpendicular_frame,
    principal_axes,
    seeds,
)
from .sphere import algebraic_sphere

MAX_ITER = 200
SEED_ITER = 6


def _axis_residuals(Q, x0, d):
    """Distances to the axis through ``x0`` along ``d``, their unit directions, the Jacobian ``(n, 5)``."""
    t, rho, u, (e1, e2) = about_axis(Q, x0, d)
    a1, a2 = u @ e1, u @ e2
    J = np.column_stack((-a1, -a2, -t * a1, -t * a2, -np.ones(len(Q))))
    return rho, u, J, (e1, e2)


def _seed(Q, d):
    """Axis point, direction, radius from the direction ``d``: the algebraic circle across it."""
    e1, e2 = perpendicular_frame(d)
    c2, R = algebraic_sphere(np.stack((Q @ e1, Q @ e2), axis=1))
    return c2[0] * e1 + c2[1] * e2, d, R


def _iterate(Q, x0, d, R, tol, max_iter):
    """Gauss–Newton steps; the axis point is kept at the centroid's (the origin's) foot on the axis.

    Returns ``(x0, d, R, converged)``.
    """
    for _ in range(max_iter):
        rho, _, J, (e1, e2) = _axis_residuals(Q, x0, d)
        step, *_ = np.linalg.lstsq(J, -(rho - R), rcond=None)
        x0 = x0 + step[0] * e1 + step[1] * e2
        d = d + step[2] * e1 + step[3] * e2
        d /= np.linalg.norm(d)
        x0 = x0 - (x0 @ d) * d
        R += step[4]
        if np.max(np.abs(step)) <= tol * max(abs(R), 1.0):
            return x0, d, R, True
    return x0, d, R, False


def _sum_sq(Q, x0, d, R):
    return float(np.sum((_axis_residuals(Q, x0, d)[0] - R) ** 2))


def fit_cylinder(points, cov=None, tol: float = 1e-13, axis=None) -> Fit:
    """Cylinder through ``(n ≥ 5, 3)`` points: params ``point`` (the centroid's foot on the axis),
    unit ``direction``, ``radius``, ``diameter`` (mm); residuals radial (mm). ``axis (3,)``: a
    direction to start from besides the principal ones (the nominal's)."""
    P = as_points(points, 5, "cylinder")
    shift, axes = principal_axes(P)
    Q = P - shift
    # a few steps from each principal direction, then the best one to convergence
    x0, d, R = best_of_seeds([_seed(Q, d0) for d0 in seeds(axes, axis)], lambda p, n: _iterate(Q, *p, tol, n),
                             lambda p: _sum_sq(Q, *p), "cylinder", SEED_ITER, MAX_ITER)
    rho, u, J, frame = _axis_residuals(Q, x0, d)
    res = rho - R
    C, cond = parameter_covariance(J, res, normal_variance(cov, u))
    return Fit("cylinder", {"point": x0 + shift, "direction": d, "radius": R, "diameter": 2 * R}, res, C,
               ("shift_e1", "shift_e2", "tilt_e1", "tilt_e2", "radius"), cond, len(P) - 5, {"frame": frame})
