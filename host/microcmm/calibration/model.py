"""The calibration model: what the machine reads at a reference pose, and the tip it reports.

Both functions are holomorphic in θ, so the calibration's Jacobians are exact complex-step
derivatives, like the error model's.
"""

from __future__ import annotations

import numpy as np

from ..kinematics.ipkm import pivot_heights
from ..kinematics.pivots import pivot_positions
from ..kinematics.trilateration import trilaterate
from .parameters import Geometry


def predict_readings(theta, home: float, P, z_start, directions=0.0):
    """Motor and laser readings ``(z_read, r_read)`` ``(N, 3)`` mm at tips ``P (N, 3)`` for θ, each motor
    having come in ``directions`` (±1 ``(N, 3)``; 0: not known, the middle of its backlash).

    ``z_start`` (N, 3): heights to start the IPKM from (the measured readings will do).
    """
    g = Geometry(theta, home)
    z, converged, _ = pivot_heights(P, g.origin, g.slope, g.cos_beta, z_start)
    if not np.all(converged):
        raise ArithmeticError(f"IPKM did not converge at {int(np.sum(~converged))} reference poses")
    u = pivot_positions(g.origin, g.slope, z) - P[..., None, :]
    l = np.sqrt(np.sum(u * u, axis=-1))
    return g.motor_reading(z, directions), g.laser_reading(l)


def estimate_tips(theta, home: float, z_read, r_read, directions=0.0):
    """Tips (mm) the machine reports from its readings under θ (the motors' ``directions`` of approach
    as :func:`predict_readings` takes them): trilateration, all heights trusted."""
    g = Geometry(theta, home)
    P, _ = trilaterate(pivot_positions(g.origin, g.slope, g.pivot_height(z_read, directions)),
                       g.leg_length(r_read))
    return P


def reading_covariance(theta, home: float, z_read, r_read, sigma_motor: float, sigma_laser: float):
    """Covariance ``(N, 3, 3)`` mm² of reported tips from the readings' noise alone (complex step)."""
    step, cols = 1e-30, []
    for k in range(6):
        z, r = z_read.astype(complex), r_read.astype(complex)
        (z if k < 3 else r)[:, k % 3] += 1j * step
        cols.append(estimate_tips(theta, home, z, r).imag / step)
    J = np.stack(cols, axis=-1)
    s2 = np.array([sigma_motor ** 2] * 3 + [sigma_laser ** 2] * 3)
    return np.einsum("nik,k,njk->nij", J, s2, J)
