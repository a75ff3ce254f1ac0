"""The thesis's reference-motor method (thesis 4.3.1 eq. 4–9 and 5.3.1).

The motors are open-loop and inaccurate, so only one stationary motor's height ``z_ref``
is trusted; the other two pivot heights follow from the laser lengths and the leg angles by
the cosine rule, then the tip by trilateration. Each other pivot lies on its straight path,
so its height solves a quadratic whose two roots merge where that pivot is level with the
reference one: there ``∂z/∂l`` grows without bound (``∂dz/∂d = d/dz``), which is this
method's ill-conditioning. Implemented faithfully, to be compared, not to be trusted there.
"""

from __future__ import annotations

import numpy as np

from ..vec3 import dot
from .pivots import pair_index, pivot_positions
from .trilateration import trilaterate


def singular_height(z_ref, ref, j, origin, slope):
    """Height (mm) of pivot ``j`` nearest to the reference pivot: where the method is singular.

    The pivot paths lean a little, so this is a few mm from exact level (``z_j = z_ref``).
    """
    w = origin[..., j, :] - (origin[..., ref, :] + slope[..., ref, :] * np.asarray(z_ref)[..., None])
    s = slope[..., j, :]
    return -dot(s, w) / dot(s, s)


def height_on_path(l_ref, l_j, cos_b, w, s, hint):
    """Height (mm) of pivot j on its path ``origin_j + s z`` at the cosine-rule distance from the
    reference pivot, and the discriminant of its quadratic.

    ``l_ref``, ``l_j`` leg lengths (mm), ``cos_b`` cosine of the angle between them, ``w =
    origin_j − p_ref`` and ``s`` as 3-tuples of components, ``hint`` (mm) picks the nearer root.
    A negative discriminant is clamped to the double root. Plain arithmetic on scalars or arrays,
    real or complex: numpy runs it on arrays, numba compiles it for one draw.
    """
    d2 = l_ref * l_ref + l_j * l_j - 2.0 * l_ref * l_j * cos_b
    a = s[0] * s[0] + s[1] * s[1] + s[2] * s[2]
    b = s[0] * w[0] + s[1] * w[1] + s[2] * w[2]
    disc = b * b - a * (w[0] * w[0] + w[1] * w[1] + w[2] * w[2] - d2)
    root = np.sqrt(disc * (disc.real >= 0))
    hi, lo = (-b + root) / a, (-b - root) / a
    pick = abs(hi.real - hint) <= abs(lo.real - hint)
    return hi * pick + lo * (1 - pick), disc  # exact selection: x·1 + y·0


def heights_from_reference(z_ref, ref, l, origin, slope, cos_beta, z_hint):
    """All three pivot heights from the reference motor ``ref`` (0, 1, 2).

    z_ref ``(...)`` mm, l ``(..., 3)`` mm, z_hint ``(..., 3)`` mm picks the root of each
    quadratic (the nearer one). Returns ``(z (..., 3), discriminant (..., 3))``; a negative
    discriminant (lengths that do not fit at any height) was clamped to the double root.
    """
    z_ref = np.asarray(z_ref)
    dtype = np.result_type(z_ref, l, origin, slope, cos_beta, float)
    shape = np.broadcast_shapes(np.shape(l), np.shape(z_hint), z_ref.shape + (3,))
    z = np.array(np.broadcast_to(z_hint, shape), dtype=dtype)
    disc_all = np.zeros(shape, dtype=dtype)
    z[..., ref] = z_ref
    p_ref = origin[..., ref, :] + slope[..., ref, :] * z_ref[..., None]
    for j in range(3):
        if j == ref:
            continue
        w = origin[..., j, :] - p_ref
        s = slope[..., j, :]
        z[..., j], disc_all[..., j] = height_on_path(
            l[..., ref], l[..., j], cos_beta[..., pair_index(ref, j)], (w[..., 0], w[..., 1], w[..., 2]),
            (s[..., 0], s[..., 1], s[..., 2]), np.real(z[..., j]))
    return z, disc_all


def tip_from_reference(z_ref, ref, l, origin, slope, cos_beta, z_hint):
    """The reference-motor estimate: ``(z (..., 3), P (..., 3))`` in mm."""
    z, _ = heights_from_reference(z_ref, ref, l, origin, slope, cos_beta, z_hint)
    P, _ = trilaterate(pivot_positions(origin, slope, z), l)
    return z, P
