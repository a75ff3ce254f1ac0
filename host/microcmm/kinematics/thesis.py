"""The thesis's own formulations, one point at a time, kept as independent references.

They serve twice: as a second derivation the tests check the vectorised kinematics against
(a different formula for the same geometry), and as the per-point baselines of the
benchmarks, written the way the thesis wrote them (App. B-1, B-2): the DPKM closed form of
eq. 12–22, which divides by the pivots' height differences, and the IPKM by
``scipy.optimize.fsolve`` per point. Do not use them in the machine's paths.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import fsolve


def dpkm_closed_form(pivots, l):
    """Tip ``(x, y, z)`` mm from three pivots ``[(x, y, z)] * 3`` and lengths ``[l] * 3`` (eq. 12–22).

    Raises ZeroDivisionError where pivot a is level with pivot b or c: the formula's
    singularity. Of the two roots of eq. 22 the one below the pivots is returned.
    """
    (xa, ya, za), (xb, yb, zb), (xc, yc, zc) = pivots
    la, lb, lc = l
    ca = la * la - xa * xa - ya * ya - za * za
    cb = lb * lb - xb * xb - yb * yb - zb * zb
    cc = lc * lc - xc * xc - yc * yc - zc * zc
    dab, dca = zb - za, zc - za
    # eq. 17, 18: z = a x + b y + c, once through pivot b and once through pivot c
    a1, b1, c1 = (xa - xb) / dab, (ya - yb) / dab, -(cb - ca) / (2 * dab)
    a2, b2, c2 = (xa - xc) / dca, (ya - yc) / dca, -(cc - ca) / (2 * dca)
    A, B = (c2 - c1) / (a1 - a2), (b1 - b2) / (a1 - a2)  # eq. 19: x = A - B y
    F, D = a1 * A + c1, a1 * B - b1  # eq. 20: z = F - D y
    u = 1 + B * B + D * D  # eq. 21, 22
    v = -2 * B * (A - xa) - 2 * ya - 2 * D * (F - za)
    w = (A - xa) ** 2 + ya * ya + (F - za) ** 2 - la * la
    root = math.sqrt(v * v - 4 * u * w)
    candidates = [(-v + root) / (2 * u), (-v - root) / (2 * u)]
    points = [(A - B * y, y, F - D * y) for y in candidates]
    return min(points, key=lambda P: P[2])


def ipkm_fsolve(machine, P, z0=None):
    """Pivot heights ``(3,)`` mm for one tip ``P`` mm by ``fsolve`` on eq. 23–24, as the thesis did."""
    P = np.asarray(P, dtype=float)
    g, m = machine.origin[:, 0], machine.origin[:, 1]
    h, n = machine.slope[:, 0], machine.slope[:, 1]
    cb = machine.cos_beta

    def equations(z):
        u = [np.array([g[i] + h[i] * z[i], m[i] + n[i] * z[i], z[i]]) - P for i in range(3)]
        L = [math.sqrt(float(v @ v)) for v in u]
        return [float(u[i] @ u[(i + 1) % 3]) - L[i] * L[(i + 1) % 3] * cb[i] for i in range(3)]

    start = machine.neutral_z if z0 is None else z0
    return fsolve(equations, start, xtol=1e-13)
