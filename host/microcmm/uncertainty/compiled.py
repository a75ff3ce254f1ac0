"""Compiled Monte-Carlo evaluation: an estimator over a batch of draws, one draw at a time.

In NumPy one draw through the trilateration estimator costs about sixty array passes over
the batch, each a pass through memory; numba compiles the same formulas
(``trilateration.frame_solve``, ``reference_motor.height_on_path``, ``estimators.leg_length``:
written once, as plain arithmetic, for both) into one loop that keeps a draw in registers.
The angle terms (sine, tangent, cosine) go through NumPy first, for its SIMD functions, in
the same precision as the NumPy path. The functions here
take the draws as ``SourceVector.draw`` makes them, so the compiled and the NumPy paths
evaluate the same estimator on the same numbers (equal to rounding; tests). ``COMPILED``
maps an estimator to its compiled form (trilateration, the reference-motor method); the
others (the fused estimator) run in NumPy.
"""

from __future__ import annotations

import numba
import numpy as np

from ..kinematics.pivots import pair_index, pivot_positions
from ..kinematics.reference_motor import height_on_path
from ..kinematics.trilateration import frame_point, frame_solve
from .estimators import ESTIMATORS, leg_length, trilateration
from .sources import split

_frame_solve = numba.njit(frame_solve, inline="always", cache=True)
_frame_point = numba.njit(frame_point, inline="always", cache=True)
_leg_length = numba.njit(leg_length, inline="always", cache=True)
_height_on_path = numba.njit(height_on_path, inline="always", cache=True)
_pair_index = numba.njit(pair_index, inline="always", cache=True)


@numba.njit(inline="always", cache=True)
def _tip(a, b, c, l0, l1, l2, out, k):
    x, y, h2, u, t, n = _frame_solve(a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2], l0, l1, l2)
    out[0, k], out[1, k], out[2, k] = _frame_point(a, x, y, np.sqrt(max(h2, 0.0)), u, t, n)


@numba.njit(inline="always", cache=True)
def _lengths(l, r, dead, laser, half_cosine, tan_abbe, abbe_offset, k):
    return (_leg_length(l[0], r[0], dead[0, k], laser[0, k], half_cosine[0, k], tan_abbe[0, k], abbe_offset),
            _leg_length(l[1], r[1], dead[1, k], laser[1, k], half_cosine[1, k], tan_abbe[1, k], abbe_offset),
            _leg_length(l[2], r[2], dead[2, k], laser[2, k], half_cosine[2, k], tan_abbe[2, k], abbe_offset))


@numba.njit(inline="always", cache=True)
def _shifted(base, shift, i, k):
    return (base[i, 0] + shift[0, i, k], base[i, 1] + shift[1, i, k], base[i, 2] + shift[2, i, k])


@numba.njit(cache=True)
def _trilaterate_draws(shift, dead, laser, half_cosine, tan_abbe, p0, l, r, abbe_offset, out):
    # the per-draw arrays are (3, n) leg-major ((3, 3, n) for the shifts): contiguous in the draw
    for k in range(out.shape[1]):
        ls = _lengths(l, r, dead, laser, half_cosine, tan_abbe, abbe_offset, k)
        _tip(_shifted(p0, shift, 0, k), _shifted(p0, shift, 1, k), _shifted(p0, shift, 2, k), ls[0], ls[1], ls[2],
             out, k)


@numba.njit(inline="always", cache=True)
def _on_path(o, slope, i, z):
    return (o[0] + slope[i, 0] * z, o[1] + slope[i, 1] * z, o[2] + slope[i, 2] * z)


@numba.njit(inline="always", cache=True)
def _height(j, ref, o, p_ref, slope, ls, cos_beta, z0, k):
    if j == ref:
        return z0[ref]
    w = (o[j][0] - p_ref[0], o[j][1] - p_ref[1], o[j][2] - p_ref[2])
    s = (slope[j, 0], slope[j, 1], slope[j, 2])
    return _height_on_path(ls[ref], ls[j], cos_beta[_pair_index(ref, j), k], w, s, z0[j])[0]


def _parts(draws):
    """Each source's draws ``(3, n)``, contiguous rows (SourceVector.draw), and the angle terms."""
    part = {name: e.T for name, e in split(draws).items()}
    shift = np.stack((part["pivot_x"], part["pivot_y"], part["pivot_z"]))
    return part, shift, np.sin(0.5 * part["cosine_angle"]), np.tan(part["abbe_angle"])


def _reading(pose):
    return np.asarray(pose.l, dtype=float), np.asarray(pose.r, dtype=float)


def trilateration_draws(machine, pose, draws, sources):
    """:func:`estimators.trilateration` at one point for draws ``(n, 24)``: tips ``(n, 3)`` mm.
    The pivot errors shift the pivots at the pose's heights."""
    part, shift, half_cosine, tan_abbe = _parts(draws)
    p0 = pivot_positions(machine.origin, machine.slope, np.asarray(pose.z, dtype=float))
    out = np.empty((3, draws.shape[0]))
    _trilaterate_draws(shift, part["dead_distance"], part["laser_reading"], half_cosine, tan_abbe, p0,
                       *_reading(pose), float(sources.abbe_offset), out)
    return out.T


@numba.njit(cache=True)
def _reference_kernel(ref, shift, dead, laser, half_cosine, tan_abbe, cos_beta, origin, slope, z0, l, r, abbe_offset,
                      out):
    """The reference-motor method for draws ``k``; ``ref`` an argument (not a closure's constant) so that
    the compiled kernel is cached on disk: a run compiles it once, not once per leg in every process."""
    for k in range(out.shape[1]):
        ls = _lengths(l, r, dead, laser, half_cosine, tan_abbe, abbe_offset, k)
        o = (_shifted(origin, shift, 0, k), _shifted(origin, shift, 1, k), _shifted(origin, shift, 2, k))
        p_ref = _on_path(o[ref], slope, ref, z0[ref])
        h = (_height(0, ref, o, p_ref, slope, ls, cos_beta, z0, k),
             _height(1, ref, o, p_ref, slope, ls, cos_beta, z0, k),
             _height(2, ref, o, p_ref, slope, ls, cos_beta, z0, k))
        p = (_on_path(o[0], slope, 0, h[0]), _on_path(o[1], slope, 1, h[1]), _on_path(o[2], slope, 2, h[2]))
        _tip(p[0], p[1], p[2], ls[0], ls[1], ls[2], out, k)


def reference_draws(ref: int):
    """:func:`estimators.reference_motor` ``(ref)`` at one point for draws ``(n, 24)``: tips ``(n, 3)`` mm."""

    def evaluate(machine, pose, draws, sources):
        part, shift, half_cosine, tan_abbe = _parts(draws)
        cos_beta = np.cos(machine.beta[:, None] + part["leg_angle"])
        out = np.empty((3, draws.shape[0]))
        _reference_kernel(ref, shift, part["dead_distance"], part["laser_reading"], half_cosine, tan_abbe, cos_beta,
                          machine.origin, machine.slope, np.asarray(pose.z, dtype=float), *_reading(pose),
                          float(sources.abbe_offset), out)
        return out.T

    return evaluate


COMPILED = {trilateration: trilateration_draws,
            **{ESTIMATORS[f"reference_{leg}"]: reference_draws(ref) for ref, leg in enumerate("abc")}}
