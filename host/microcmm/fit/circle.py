"""Circle in 3-D: the least-squares plane, then the geometric circle of the points projected on it.

This two-step fit is what CMM software reports as a circle (roundness is measured in the
circle's plane) and what the NIST ATS references are; the full 3-D orthogonal-distance
minimiser differs from it by a few µm on short arcs only.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import block_diag

from .feature import Fit, as_points, normal_variance, parameter_covariance
from .plane import fit_plane
from .sphere import geometric_nsphere


def fit_circle(points, cov=None, tol: float = 1e-14) -> Fit:
    """Circle through ``(n ≥ 3, 3)`` points: params ``centre`` (3,), unit ``normal``, ``radius``, ``diameter``.

    Residuals are radial, in the plane (mm); the out-of-plane scatter is ``extra["flatness"]``.
    ``cov`` is over (tilt_e1, tilt_e2, offset) of the plane and (centre_e1, centre_e2, radius)
    in the plane's frame ``extra["frame"]`` (e1, e2): the two steps' parameters decouple to first order.
    """
    P = as_points(points, 3, "circle")
    plane = fit_plane(P, cov)
    c0, n = plane.params["point"], plane.params["normal"]
    e1, e2 = plane.extra["frame"]
    Q = np.stack(((P - c0) @ e1, (P - c0) @ e2), axis=1)
    c2, R, res, u, J = geometric_nsphere(Q, tol)
    radial = u[:, :1] * e1 + u[:, 1:] * e2  # the residual directions in 3-D
    C2, cond2 = parameter_covariance(J, res, normal_variance(cov, radial))
    C = block_diag(plane.cov[[1, 2, 0]][:, [1, 2, 0]], C2)
    centre = c0 + c2[0] * e1 + c2[1] * e2
    return Fit("circle", {"centre": centre, "normal": n, "radius": R, "diameter": 2 * R}, res, C,
               ("tilt_e1", "tilt_e2", "offset", "centre_e1", "centre_e2", "radius"), max(plane.condition, cond2),
               len(P) - 3, {"frame": (e1, e2), "flatness": plane.form})
