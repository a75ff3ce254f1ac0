"""Batched 3-vector and 3×3 helpers on arrays of shape ``(..., 3)`` / ``(..., 3, 3)``.

Every function here is written with plain arithmetic (no ``abs``, ``conj`` or
``np.linalg.norm``), so it is holomorphic and the error model can differentiate any
estimator built from it by complex step. The explicit 3×3 solve exists because
``np.linalg.solve`` loops LAPACK over a batch of tiny matrices and is about 20× slower
than Cramer's rule written out on component arrays.
"""

from __future__ import annotations

import numpy as np


def dot(a, b):
    """Dot product over the last axis: ``(..., 3), (..., 3) -> (...)``."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def norm(a):
    """Euclidean length over the last axis (holomorphic: no conjugate): ``(..., 3) -> (...)``."""
    return np.sqrt(dot(a, a))


def cross(a, b):
    """Cross product over the last axis: ``(..., 3), (..., 3) -> (..., 3)``."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


def det3(m):
    """Determinant of ``(..., 3, 3)`` matrices -> ``(...)``."""
    return dot(m[..., 0, :], cross(m[..., 1, :], m[..., 2, :]))


def inv3(m):
    """Inverse of ``(..., 3, 3)`` matrices by the adjugate (rows r0, r1, r2 -> columns r1×r2, …)."""
    r0, r1, r2 = m[..., 0, :], m[..., 1, :], m[..., 2, :]
    adj_t = np.stack((cross(r1, r2), cross(r2, r0), cross(r0, r1)), axis=-1)
    return adj_t / dot(r0, cross(r1, r2))[..., None, None]


def solve3(m, b):
    """Solve ``m x = b`` for ``(..., 3, 3)`` matrices and ``(..., 3)`` right-hand sides."""
    r0, r1, r2 = m[..., 0, :], m[..., 1, :], m[..., 2, :]
    c0, c1, c2 = cross(r1, r2), cross(r2, r0), cross(r0, r1)
    det = dot(r0, c0)
    x = b[..., 0, None] * c0 + b[..., 1, None] * c1 + b[..., 2, None] * c2
    return x / det[..., None]


def matvec(m, v):
    """``(..., 3, 3) @ (..., 3) -> (..., 3)`` without the matmul broadcasting overhead."""
    return np.einsum("...ij,...j->...i", m, v)
