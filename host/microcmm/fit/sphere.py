"""Sphere (and, in the plane, circle): geometric fit by Gauss–Newton, seeded by the algebraic fit.

The same code fits an n-sphere in any dimension: a sphere on points ``(n, 3)``, a circle on
points projected into their plane ``(n, 2)`` (the circle and cylinder fits use it so).
"""

from __future__ import annotations

import numpy as np

from .feature import Fit, UnderConstrained, as_points, normal_variance, parameter_covariance

MAX_ITER = 100


def algebraic_sphere(P):
    """Linear least squares on ``|p|² = 2 c·p + (R² − |c|²)``: the seed (biased on a cap)."""
    A = np.column_stack((2 * P, np.ones(len(P))))
    sol, *_ = np.linalg.lstsq(A, np.sum(P * P, axis=1), rcond=None)
    c = sol[:-1]
    return c, float(np.sqrt(max(sol[-1] + c @ c, 0.0)))


def _residuals(Q, c, R):
    """Signed distances ``(n,)``, outward unit vectors ``(n, d)`` and the Jacobian ``(n, d+1)``."""
    v = Q - c
    dist = np.sqrt(np.sum(v * v, axis=1))
    u = v / dist[:, None]
    return dist - R, u, np.column_stack((-u, -np.ones(len(Q))))


def geometric_nsphere(Q, tol: float = 1e-14):
    """Centre ``(d,)``, radius, residuals ``(n,)``, unit normals ``(n, d)``, Jacobian of points ``(n, d)``.

    ``Q`` should be centred near the origin (the caller subtracts the centroid): fewer digits lost.
    """
    c, R = algebraic_sphere(Q)
    for _ in range(MAX_ITER):
        res, _, J = _residuals(Q, c, R)
        step, *_ = np.linalg.lstsq(J, -res, rcond=None)
        c, R = c + step[:-1], R + step[-1]
        if np.max(np.abs(step)) <= tol * max(abs(R), 1.0):
            break
    else:
        raise UnderConstrained("the fit did not converge: the points do not determine a sphere or circle")
    res, u, J = _residuals(Q, c, R)
    return c, R, res, u, J


def fit_sphere(points, cov=None, tol: float = 1e-14) -> Fit:
    """Sphere through ``(n ≥ 4, 3)`` points: params ``centre`` (3,), ``radius``, ``diameter`` (mm)."""
    P = as_points(points, 4, "sphere")
    shift = P.mean(axis=0)
    c, R, res, u, J = geometric_nsphere(P - shift, tol)
    C, cond = parameter_covariance(J, res, normal_variance(cov, u))
    return Fit("sphere", {"centre": c + shift, "radius": R, "diameter": 2 * R}, res, C,
               ("centre_x", "centre_y", "centre_z", "radius"), cond, len(P) - 4)
