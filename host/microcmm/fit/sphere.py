"""Sphere: geometric (orthogonal-distance) fit by Gauss–Newton, seeded by the algebraic fit."""

from __future__ import annotations

import numpy as np

from .feature import Fit, UnderConstrained, as_points, normal_variance, parameter_covariance

MAX_ITER = 100


def algebraic_sphere(P):
    """Linear least squares on ``|p|² = 2 c·p + (R² − |c|²)``: the seed (biased on a cap)."""
    A = np.column_stack((2 * P, np.ones(len(P))))
    sol, *_ = np.linalg.lstsq(A, np.sum(P * P, axis=1), rcond=None)
    c = sol[:3]
    return c, float(np.sqrt(max(sol[3] + c @ c, 0.0)))


def fit_sphere(points, cov=None, tol: float = 1e-14) -> Fit:
    """Sphere through ``(n ≥ 5, 3)`` points: params ``centre`` (3,), ``radius``, ``diameter`` (mm)."""
    P = as_points(points, 5, "sphere")
    shift = P.mean(axis=0)  # work about the centroid: fewer digits lost on far-away parts
    Q = P - shift
    c, R = algebraic_sphere(Q)
    for _ in range(MAX_ITER):
        v = Q - c
        dist = np.sqrt(np.sum(v * v, axis=1))
        u = v / dist[:, None]
        res = dist - R
        J = np.column_stack((-u, -np.ones(len(Q))))
        step, *_ = np.linalg.lstsq(J, -res, rcond=None)
        c, R = c + step[:3], R + step[3]
        if np.max(np.abs(step)) <= tol * max(R, 1.0):
            break
    else:
        raise UnderConstrained("the sphere fit did not converge: the points do not determine a sphere")
    v = Q - c
    dist = np.sqrt(np.sum(v * v, axis=1))
    u = v / dist[:, None]
    res = dist - R
    J = np.column_stack((-u, -np.ones(len(Q))))
    C, cond = parameter_covariance(J, res, normal_variance(cov, u))
    return Fit("sphere", {"centre": c + shift, "radius": R, "diameter": 2 * R}, res, C,
               ("centre_x", "centre_y", "centre_z", "radius"), cond, len(P) - 4)
