"""Line in 3-D: through the centroid along the largest singular vector (orthogonal regression)."""

from __future__ import annotations

import numpy as np

from .feature import Fit, as_points, parameter_covariance, perpendicular_frame, principal_axes


def fit_line(points, cov=None) -> Fit:
    """Line through ``(n ≥ 2, 3)`` points: params ``point`` (the centroid), unit ``direction``."""
    P = as_points(points, 2, "line")
    c, axes = principal_axes(P)
    d = axes[0]
    e1, e2 = perpendicular_frame(d)
    t = (P - c) @ d
    r1, r2 = (P - c) @ e1, (P - c) @ e2
    # two residual components per point; minimal parameters: shifts along e1, e2, tilts of d
    n = len(P)
    J = np.zeros((2 * n, 4))
    J[0::2, 0], J[1::2, 1] = -1.0, -1.0
    J[0::2, 2], J[1::2, 3] = -t, -t
    res2 = np.empty(2 * n)
    res2[0::2], res2[1::2] = r1, r2
    var = None
    if cov is not None:
        S = np.broadcast_to(np.asarray(cov, dtype=float), (n, 3, 3))
        var = np.empty(2 * n)
        var[0::2] = np.einsum("i,nij,j->n", e1, S, e1)
        var[1::2] = np.einsum("i,nij,j->n", e2, S, e2)
    C, cond = parameter_covariance(J, res2, var)
    return Fit("line", {"point": c, "direction": d}, np.hypot(r1, r2), C,
               ("shift_e1", "shift_e2", "tilt_e1", "tilt_e2"), cond, 2 * n - 4, {"frame": (e1, e2)})
