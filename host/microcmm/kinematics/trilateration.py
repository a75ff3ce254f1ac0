"""Trilateration: the tip from the three pivots and the three leg lengths (the DPKM).

Thesis eq. 12–22 divide by the pivots' height differences and break down where two pivots
are level, in the middle of the envelope. Here the solution is written in the frame the
three pivots span (e_x along p_a→p_b, e_y in their plane, e_z normal to it), which is
defined for any non-collinear pivots; of the two mirror solutions the one below the pivot
plane is the machine's (the tetrahedron hangs vertex down).
"""

from __future__ import annotations

import numpy as np

from ..vec3 import cross, dot, norm


def trilaterate(p, l):
    """Tip ``P`` (mm) from pivots ``p (..., 3, 3)`` mm and lengths ``l (..., 3)`` mm.

    Returns ``(P (..., 3), h2 (...))`` where ``h2`` is the squared height of the tip over the
    pivot plane; ``h2 < 0`` means the three spheres do not meet (then P is the foot point,
    for real input). Holomorphic in ``p`` and ``l``, so complex-step derivatives are exact.
    """
    p0, p1, p2 = p[..., 0, :], p[..., 1, :], p[..., 2, :]
    a, b = p1 - p0, p2 - p0
    d = norm(a)
    ex = a / d[..., None]
    i = dot(ex, b)
    t = b - i[..., None] * ex
    j = norm(t)
    ey = t / j[..., None]
    ez = cross(ex, ey)
    l0s, l1s, l2s = l[..., 0] ** 2, l[..., 1] ** 2, l[..., 2] ** 2
    x = (l0s - l1s + d * d) / (2 * d)
    y = (l0s - l2s + i * i + j * j) / (2 * j) - i * x / j
    h2 = l0s - x * x - y * y
    root = np.sqrt(h2) if np.iscomplexobj(h2) else np.sqrt(np.maximum(h2, 0.0))
    below = np.where(np.real(ez[..., 2]) > 0, -1.0, 1.0)
    h = below * root
    P = p0 + x[..., None] * ex + y[..., None] * ey + h[..., None] * ez
    return P, h2
