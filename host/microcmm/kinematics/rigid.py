"""The rigid tetrahedron: its constraints and the forward model (motors → legs → tip).

Two equivalent ways to state that the legs keep their angles:
- in the leg lengths, the cosine rule ``|p_i − p_j|² = l_i² + l_j² − 2 l_i l_j cos β_ij``;
- in the tip, ``(p_i − P)·(p_j − P) = |p_i − P| |p_j − P| cos β_ij`` (thesis eq. 23–24).
The forward model solves the first for ``l`` by Newton; the IPKM and the differential
kinematics use the second. Newton follows LinuxCNC's iterative kinematics: a tolerance, an
iteration limit and a per-point convergence flag, never a silent NaN.

Equation k couples legs I[k] = k and J[k] = k+1 only, so both Jacobians have the cyclic
pattern ``[[a0, b0, 0], [0, a1, b1], [b2, 0, a2]]``, solved in closed form. The hot loops
keep the leg axis first (``(3, ...)``) so that picking leg ``next(i)`` copies contiguous
blocks instead of gathering strided elements.
"""

from __future__ import annotations

import numpy as np

from .pivots import J

LENGTH_TOL_MM = 1e-10
MAX_ITER = 60


def cyclic_solve(a, b, r):
    """Solve ``a_k x_k + b_k x_{k+1} = r_k`` (k = 0, 1, 2 cyclically); arrays ``(3, ...)``."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    r0, r1, r2 = r
    det = a0 * a1 * a2 + b0 * b1 * b2
    t = r1 * a2 - b1 * r2
    return np.stack(((r0 * a1 * a2 - b0 * t), (a0 * t + r0 * b1 * b2),
                     (a0 * a1 * r2 + b0 * b2 * r1 - r0 * a1 * b2))) / det


def pivot_distances_sq(p):
    """Squared pivot distances of the pairs ab, bc, ca: ``(..., 3, 3) -> (..., 3)`` mm²."""
    d = p - np.roll(p, -1, axis=-2)
    return np.sum(d * d, axis=-1)


def leg_lengths(p, cos_beta, l0=None, tol=LENGTH_TOL_MM, max_iter=MAX_ITER):
    """Leg lengths (mm) of the rigid tetrahedron hung from pivots ``p (..., 3, 3)`` mm.

    Newton on the three cosine-rule equations, from ``l0 (..., 3)`` or, without it, from
    the equal-legs solution (which lies on the machine's branch of the up to four
    solutions of this perspective-three-point problem). Returns ``(l, converged, iters)``.
    """
    D2 = np.moveaxis(pivot_distances_sq(p), -1, 0)
    c = np.moveaxis(np.asarray(cos_beta), -1, 0)
    c = c.reshape(c.shape + (1,) * (D2.ndim - c.ndim))
    if l0 is None:
        l = np.broadcast_to(np.mean(np.sqrt(D2 / (2.0 - 2.0 * c)), axis=0), D2.shape).copy()
    else:
        dtype = np.result_type(l0, p, float)  # complex under complex step
        l = np.moveaxis(np.array(np.broadcast_to(l0, p.shape[:-1]), dtype=dtype), -1, 0)
    iters = np.zeros(D2.shape[1:], dtype=np.int32)
    done = np.zeros(D2.shape[1:], dtype=bool)
    for _ in range(max_iter):
        lj = l[J]
        g = l * l + lj * lj - 2.0 * l * lj * c - D2
        step = cyclic_solve(2.0 * (l - lj * c), 2.0 * (lj - l * c), g)
        l = l - step
        iters += ~done
        done |= np.max(np.abs(step), axis=0) < tol
        if done.all():
            break
    return np.moveaxis(l, 0, -1), done, iters


def length_sensitivity(p, slope, l, beta):
    """``(∂l/∂z, ∂l/∂β)``, each ``(..., 3, 3)``, of the rigid tetrahedron's leg lengths.

    From the cosine-rule system ``G_k = l_i² + l_j² − 2 l_i l_j cos β_k − D_k²(z) = 0``:
    ``∂l/∂z = G_l⁻¹ ∂D²/∂z`` and ``∂l/∂β = −G_l⁻¹ ∂G/∂β`` (exact, holomorphic). p ``(..., 3, 3)``
    mm, slope ``(3, 3)``, l ``(..., 3)`` mm, beta ``(..., 3)`` rad (pairs ab, bc, ca).
    """
    d = p - np.roll(p, -1, axis=-2)  # p_i - p_next(i)
    s = np.broadcast_to(slope, d.shape)
    same = np.moveaxis(2.0 * np.sum(d * s, axis=-1), -1, 0)  # ∂D²_k/∂z_k
    nxt = np.moveaxis(-2.0 * np.sum(d * np.roll(s, -1, axis=-2), axis=-1), -1, 0)  # ∂D²_k/∂z_next(k)
    lt = np.moveaxis(l, -1, 0)
    bt = np.moveaxis(np.broadcast_to(beta, np.shape(l)), -1, 0)
    c, lj = np.cos(bt), lt[J]
    a, b = 2.0 * (lt - lj * c), 2.0 * (lj - lt * c)
    dG_dbeta = 2.0 * lt * lj * np.sin(bt)
    zero = np.zeros_like(a + same)
    dz, db = [], []
    for m in range(3):
        rhs = zero.copy()
        rhs[m] = same[m]  # D²_m has z_m as its first pivot ...
        rhs[(m - 1) % 3] = nxt[(m - 1) % 3]  # ... and D²_(m-1) as its second
        dz.append(cyclic_solve(a, b, rhs))
        rhs = zero.copy()
        rhs[m] = -dG_dbeta[m]
        db.append(cyclic_solve(a, b, rhs))
    return tuple(np.moveaxis(np.stack(cols, axis=-1), 0, -2) for cols in (dz, db))


def angle_terms(u, cos_beta):
    """The tip form of the constraints and its derivatives, legs first.

    u ``(3, 3, ...)`` (leg, xyz) tip→pivot vectors in mm, cos_beta ``(3, ...)``. Returns
    ``(E, gi, gj)``: ``E (3, ...)`` = ``u_i·u_j − L_i L_j cos β`` (mm²) and its gradients
    ``∂E_k/∂u_i``, ``∂E_k/∂u_j`` ``(3, 3, ...)``. Then ``∂E/∂P = −(gi + gj)`` and
    ``∂E_k/∂z_i = slope_i·gi``, ``∂E_k/∂z_j = slope_j·gj``.
    """
    L = np.sqrt(np.sum(u * u, axis=1))
    uj, Lj = u[J], L[J]
    E = np.sum(u * uj, axis=1) - L * Lj * cos_beta
    gi = uj - (cos_beta * Lj / L)[:, None] * u
    gj = u - (cos_beta * L / Lj)[:, None] * uj
    return E, gi, gj


def constraint_jacobians(P, p, slope, cos_beta):
    """Exact ``∂E/∂P`` and ``∂E/∂z`` ``(..., 3, 3)`` of the angle constraints at ``(P, p)``.

    P ``(..., 3)``, p ``(..., 3, 3)`` mm, slope ``(3, 3)`` per leg, cos_beta ``(3,)``.
    """
    u = np.moveaxis(p - P[..., None, :], (-2, -1), (0, 1))
    c = np.reshape(cos_beta, (3,) + (1,) * (u.ndim - 2))
    s = np.reshape(slope, (3, 3) + (1,) * (u.ndim - 2))
    _, gi, gj = angle_terms(u, c)
    E_P = np.moveaxis(-(gi + gj), (0, 1), (-2, -1))
    a, b = np.sum(s * gi, axis=1), np.sum(s[J] * gj, axis=1)
    E_z = np.zeros(E_P.shape)
    k = np.arange(3)
    E_z[..., k, k] = np.moveaxis(a, 0, -1)
    E_z[..., k, J] = np.moveaxis(b, 0, -1)
    return E_P, E_z
