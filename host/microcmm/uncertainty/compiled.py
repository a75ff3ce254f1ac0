"""Compiled Monte-Carlo evaluation: an estimator over a batch of draws, one draw at a time.

In NumPy one draw through the trilateration estimator costs about sixty array passes over
the batch, each a pass through memory, and a transcendental per angle; numba compiles the
same formulas (``trilateration.frame_solve``, ``estimators.leg_length``: written once, as
plain arithmetic, for both) into one loop that keeps a draw in registers. The functions here
take the draws as ``SourceVector.draw`` makes them, so the compiled and the NumPy paths
evaluate the same estimator on the same numbers (equal to rounding; tests). ``COMPILED``
maps an estimator to its compiled form; the others run in NumPy.
"""

from __future__ import annotations

import numba
import numpy as np

from ..kinematics.pivots import pivot_positions
from ..kinematics.trilateration import frame_solve
from .estimators import leg_length, trilateration
from .sources import split

_frame_solve = numba.njit(frame_solve, inline="always", cache=True)
_leg_length = numba.njit(leg_length, inline="always", cache=True)


@numba.njit(cache=True)
def _trilaterate_draws(shift, dead, laser, half_cosine, tan_abbe, p0, l, r, abbe_offset, out):
    # every argument but p0, l, r is (3, n), leg-major; a draw's pivots and lengths stay in
    # registers and, without branches, the loop runs several draws at once in SIMD lanes
    for k in range(out.shape[1]):
        a = (p0[0, 0] + shift[0, 0, k], p0[0, 1] + shift[1, 0, k], p0[0, 2] + shift[2, 0, k])
        b = (p0[1, 0] + shift[0, 1, k], p0[1, 1] + shift[1, 1, k], p0[1, 2] + shift[2, 1, k])
        c = (p0[2, 0] + shift[0, 2, k], p0[2, 1] + shift[1, 2, k], p0[2, 2] + shift[2, 2, k])
        l0 = _leg_length(l[0], r[0], dead[0, k], laser[0, k], half_cosine[0, k], tan_abbe[0, k], abbe_offset)
        l1 = _leg_length(l[1], r[1], dead[1, k], laser[1, k], half_cosine[1, k], tan_abbe[1, k], abbe_offset)
        l2 = _leg_length(l[2], r[2], dead[2, k], laser[2, k], half_cosine[2, k], tan_abbe[2, k], abbe_offset)
        x, y, h2, u, t, n = _frame_solve(a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2], l0, l1, l2)
        h = np.sqrt(max(h2, 0.0))
        h -= 2.0 * h * (n[2] > 0)  # below the pivot plane
        out[0, k] = a[0] + x * u[0] + y * t[0] + h * n[0]
        out[1, k] = a[1] + x * u[1] + y * t[1] + h * n[1]
        out[2, k] = a[2] + x * u[2] + y * t[2] + h * n[2]


def trilateration_draws(machine, pose, draws, sources):
    """:func:`estimators.trilateration` at one point for draws ``(n, 24)``: tips ``(n, 3)`` mm.

    The angle terms go through NumPy first (its SIMD sine and tangent, in the draws' single
    precision as in the NumPy path); the pivot errors shift the pivots at the pose's heights.
    """
    part = {name: e.T for name, e in split(draws).items()}  # (3, n), contiguous rows (SourceVector.draw)
    p0 = pivot_positions(machine.origin, machine.slope, np.asarray(pose.z, dtype=float))
    out = np.empty((3, draws.shape[0]))
    shift = np.stack((part["pivot_x"], part["pivot_y"], part["pivot_z"]))
    _trilaterate_draws(shift, part["dead_distance"], part["laser_reading"], np.sin(0.5 * part["cosine_angle"]),
                       np.tan(part["abbe_angle"]), p0, np.asarray(pose.l, dtype=float),
                       np.asarray(pose.r, dtype=float), float(sources.abbe_offset), out)
    return out.T


COMPILED = {trilateration: trilateration_draws}
