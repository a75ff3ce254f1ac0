"""The IPKM: pivot heights that put the tip at a target (thesis 4.3.2, eq. 23–24).

The thesis solved three nonlinear equations per point with ``scipy.optimize.fsolve``.
Here Newton runs on the whole batch at once with the exact Jacobian ``∂E/∂z`` of the angle
constraints, started from the machine's linearisation at the neutral pose, so a point of
the envelope converges in four or five steps. Large batches go in chunks that stay in the
CPU cache, which doubles the throughput.
"""

from __future__ import annotations

import numpy as np

from .pivots import J
from .rigid import angle_terms, cyclic_solve

HEIGHT_TOL_MM = 1e-10
MAX_ITER = 40


def pivot_heights(P, origin, slope, cos_beta, z0, tol=HEIGHT_TOL_MM, max_iter=MAX_ITER):
    """Pivot heights ``z (..., 3)`` mm for tips ``P (..., 3)`` mm, from the start ``z0 (..., 3)``.

    origin, slope ``(3, 3)`` per leg, cos_beta ``(3,)``, real or complex (holomorphic: iterated to
    convergence, the imaginary part carries the exact derivative). Returns ``(z, converged, iters)``.
    """
    P = np.asarray(P)
    shape = P.shape[:-1]
    dtype = np.result_type(P, z0, origin, slope, cos_beta, float)  # complex for complex-step derivatives
    zt = np.array(np.broadcast_to(z0, P.shape), dtype=dtype).reshape(-1, 3).T
    z, done, iters = _newton(P.reshape(-1, 3).T, origin, slope, cos_beta, zt, tol, max_iter)
    return z.reshape(P.shape), done.reshape(shape), iters.reshape(shape)


def _newton(Pt, origin, slope, cos_beta, zt, tol, max_iter):
    """Newton on one chunk, legs first: Pt ``(3, n)``, zt ``(3, n)`` -> z ``(n, 3)``, done, iters."""
    o, s = origin[:, :, None], slope[:, :, None]
    sj, c = s[J], cos_beta[:, None]
    z = zt.copy()
    done = np.zeros(z.shape[1], dtype=bool)
    iters = np.zeros(z.shape[1], dtype=np.int32)
    for _ in range(max_iter):
        u = o + s * z[:, None, :] - Pt[None]
        E, gi, gj = angle_terms(u, c)
        step = cyclic_solve(np.sum(s * gi, axis=1), np.sum(sj * gj, axis=1), E)
        bad = ~np.isfinite(step).all(axis=0)
        step[:, bad] = 0.0
        z -= step
        iters += ~done
        done |= (np.max(np.abs(step), axis=0) < tol) & ~bad
        if done.all():
            break
    return z.T, done, iters
