"""Trilateration: the tip from the three pivots and the three leg lengths (the DPKM).

Thesis eq. 12–22 divide by the pivots' height differences and break down where two pivots
are level, in the middle of the envelope. Here the solution is written in the frame the
three pivots span (e_x along p_a→p_b, e_y in their plane, e_z normal to it), which is
defined for any non-collinear pivots; of the two mirror solutions the one below the pivot
plane is the machine's (the tetrahedron hangs vertex down).

The arithmetic runs on contiguous component arrays (one copy in, one out): on the
``(..., 3, 3)`` layout every operation would stride across memory, three times slower.
"""

from __future__ import annotations

import numpy as np


def frame_solve(ax, ay, az, bx, by, bz, cx, cy, cz, l0, l1, l2):
    """The tip in the pivots' frame, from pivot and length components (mm).

    Returns ``(x, y, h2, u, t, n)``: the tip is ``a + x u + y t ± sqrt(h2) n`` with ``u, t, n``
    the frame's unit axes (3-tuples). Pure arithmetic on scalars or arrays, real or complex,
    so numpy runs it on component arrays and numba compiles it for one draw at a time
    (``uncertainty.compiled``): one formula for both.
    """
    ux, uy, uz = bx - ax, by - ay, bz - az  # a -> b
    vx, vy, vz = cx - ax, cy - ay, cz - az  # a -> c
    d = np.sqrt(ux * ux + uy * uy + uz * uz)
    ux, uy, uz = ux / d, uy / d, uz / d  # e_x
    i = ux * vx + uy * vy + uz * vz
    tx, ty, tz = vx - i * ux, vy - i * uy, vz - i * uz
    j = np.sqrt(tx * tx + ty * ty + tz * tz)
    tx, ty, tz = tx / j, ty / j, tz / j  # e_y
    nx, ny, nz = uy * tz - uz * ty, uz * tx - ux * tz, ux * ty - uy * tx  # e_z
    l0s, l1s, l2s = l0 * l0, l1 * l1, l2 * l2
    x = (l0s - l1s + d * d) / (2 * d)
    y = (l0s - l2s + i * i + j * j) / (2 * j) - i * x / j
    return x, y, l0s - x * x - y * y, (ux, uy, uz), (tx, ty, tz), (nx, ny, nz)


def frame_point(a, x, y, root, u, t, n):
    """The tip ``a + x u + y t ∓ root n`` (3-tuple, mm) of :func:`frame_solve`'s frame: the one
    below the pivot plane (the tetrahedron hangs vertex down), chosen without a branch
    (``root − 2 root`` is ``−root`` exactly). Plain arithmetic, shared with the compiled Monte-Carlo."""
    h = root - 2.0 * root * (n[2].real > 0)
    return (a[0] + x * u[0] + y * t[0] + h * n[0], a[1] + x * u[1] + y * t[1] + h * n[1],
            a[2] + x * u[2] + y * t[2] + h * n[2])


def trilaterate(p, l):
    """Tip ``P`` (mm) from pivots ``p (..., 3, 3)`` mm and lengths ``l (..., 3)`` mm.

    Returns ``(P (..., 3), h2 (...))`` where ``h2`` is the squared height of the tip over the
    pivot plane; ``h2 < 0`` means the three spheres do not meet (then P is the foot point,
    for real input). Holomorphic in ``p`` and ``l``, so complex-step derivatives are exact.
    """
    shape = np.broadcast_shapes(np.shape(p)[:-2], np.shape(l)[:-1])
    pc = np.ascontiguousarray(np.moveaxis(np.broadcast_to(p, shape + (3, 3)), (-2, -1), (0, 1)))
    lc = np.ascontiguousarray(np.moveaxis(np.broadcast_to(l, shape + (3,)), -1, 0))
    (ax, ay, az), (bx, by, bz), (cx, cy, cz) = pc
    x, y, h2, u, t, n = frame_solve(ax, ay, az, bx, by, bz, cx, cy, cz, *lc)
    root = np.sqrt(h2) if np.iscomplexobj(h2) else np.sqrt(np.maximum(h2, 0.0))
    return np.stack(frame_point((ax, ay, az), x, y, root, u, t, n), axis=-1), h2
