"""The analytical model (AM): ``Λ_P = J Λ_p Jᵀ`` (thesis eq. 32).

``J`` is the exact first derivative of the estimator function itself with respect to each of
the 24 error sources, taken by complex step: ``∂P/∂e_k = Im f(e + i h u_k) / h`` is exact to
rounding for holomorphic ``f`` (no subtractive cancellation, so ``h`` can be 1e-30 and need
not be tuned), and every kinematic function of the machine is written to be holomorphic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..batch import chunked
from .estimators import Pose
from .sources import LABELS, SIZE, SourceVector, split

STEP = 1e-30
CHUNK = 2048


@dataclass
class AMResult:
    """AM at points ``(...)``: tip ``P (..., 3)``, ``J (..., 3, 24)``, ``cov (..., 3, 3)`` (mm, mm²)."""

    P: np.ndarray
    J: np.ndarray
    cov: np.ndarray
    sources: SourceVector

    @property
    def sigma(self):
        """Standard deviation per axis ``(..., 3)`` mm."""
        return np.sqrt(np.diagonal(self.cov, axis1=-2, axis2=-1))

    @property
    def sigma_vol(self):
        """Volumetric standard deviation ``sqrt(σx² + σy² + σz²)`` ``(...)`` mm."""
        return np.sqrt(np.trace(self.cov, axis1=-2, axis2=-1))

    @property
    def variance_parts(self):
        """Each source's variance per axis ``(..., 3, 24)`` mm²; sums to the diagonal of ``cov``."""
        return self.J ** 2 * self.sources.sigma ** 2

    @property
    def shares(self):
        """Each source's share of the volumetric variance ``(..., 24)``; sums to 1."""
        parts = self.variance_parts.sum(axis=-2)
        return parts / parts.sum(axis=-1, keepdims=True)

    def grouped_shares(self):
        """Shares summed per source kind (pivot_x, …, leg_angle): dict name -> ``(...)``."""
        shares = self.shares
        out = {}
        for k, label in enumerate(LABELS):
            name = label.split()[0]
            out[name] = out.get(name, 0.0) + shares[..., k]
        return out


def jacobian(estimator, machine, pose: Pose, sources: SourceVector):
    """``∂P/∂e`` ``(..., 3, 24)`` at the poses: the estimator's own closed form where it has one
    (``estimator.jacobian``), else by complex step on ``estimator``."""
    if hasattr(estimator, "jacobian"):
        return estimator.jacobian(machine, pose, sources)
    return complex_step_jacobian(estimator, machine, pose, sources)


def complex_step_jacobian(estimator, machine, pose: Pose, sources: SourceVector):
    """``∂P/∂e`` ``(..., 3, 24)`` by complex step: exact to rounding for a holomorphic estimator."""

    def part(P, z, l, r):
        n = P.shape[0]
        e = np.zeros((SIZE, n, SIZE), dtype=complex)
        e[np.arange(SIZE), :, np.arange(SIZE)] = 1j * STEP
        out = estimator(machine, Pose(P, z, l, r), split(e), sources)  # (24, n, 3)
        return (np.moveaxis(out.imag, 0, -1) / STEP,)

    (J,) = chunked(part, pose.P, pose.z, pose.l, pose.r, chunk=CHUNK)
    return J


def analytical(estimator, machine, pose: Pose, sources: SourceVector) -> AMResult:
    """The AM covariance of ``estimator`` at the poses under the budget ``sources``."""
    J = jacobian(estimator, machine, pose, sources)
    cov = np.einsum("...ik,k,...jk->...ij", J, sources.sigma ** 2, J)
    P = estimator(machine, pose, split(np.zeros(pose.P.shape[:-1] + (SIZE,))), sources)
    return AMResult(P, J, cov, sources)
