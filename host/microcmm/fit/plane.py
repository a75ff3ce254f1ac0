"""Plane: the least-squares plane through the centroid, normal = smallest singular vector."""

from __future__ import annotations

import numpy as np

from .feature import Fit, as_points, normal_variance, parameter_covariance, perpendicular_frame, principal_axes


def fit_plane(points, cov=None) -> Fit:
    """Plane through ``(n ≥ 3, 3)`` points: params ``point`` (the centroid), unit ``normal``."""
    P = as_points(points, 3, "plane")
    c, axes = principal_axes(P)
    n = axes[2]
    e1, e2 = perpendicular_frame(n)
    res = (P - c) @ n
    # minimal parameters: offset along n, tilts of n towards e1 and e2
    J = -np.stack((np.ones(len(P)), (P - c) @ e1, (P - c) @ e2), axis=1)
    C, cond = parameter_covariance(J, res, normal_variance(cov, np.broadcast_to(n, P.shape)))
    return Fit("plane", {"point": c, "normal": n}, res, C, ("offset", "tilt_e1", "tilt_e2"), cond, len(P) - 3,
               {"frame": (e1, e2)})
