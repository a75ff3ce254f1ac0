"""Point: one surface point probed ``n`` times; the feature is their mean."""

from __future__ import annotations

import numpy as np

from .feature import Fit, as_points


def fit_point(points, cov=None) -> Fit:
    """Mean of ``(n ≥ 1, 3)`` points (mm): params ``point``; residuals: distances from it (mm).

    Covariance of the mean: ``Σ covᵢ / n²`` from the points' covariances ``(n, 3, 3)`` or
    ``(3, 3)``; without them the scatter's ``S / n``, NaN for a single point (as every exactly
    determined fit without its points' covariances).
    """
    P = as_points(points, 1, "point")
    n = len(P)
    c = P.mean(axis=0)
    d = P - c
    if cov is not None:
        C = np.broadcast_to(np.asarray(cov, dtype=float), (n, 3, 3)).sum(axis=0) / n**2
    elif n >= 2:
        C = d.T @ d / (n - 1) / n
    else:
        C = np.full((3, 3), np.nan)
    return Fit("point", {"point": c}, np.linalg.norm(d, axis=1), C, ("x", "y", "z"), 1.0, 3 * (n - 1))
