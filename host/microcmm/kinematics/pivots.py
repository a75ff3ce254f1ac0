"""Pivots: where each leg's spherical joint sits for a pivot height.

The pivot of leg i runs on a straight, nearly vertical path,
``p_i(z) = (g_i + h_i z, m_i + n_i z, z)`` (thesis eq. 10–11), written here as
``origin_i + slope_i · z`` with ``origin_i = (g_i, m_i, 0)`` and ``slope_i = (h_i, n_i, 1)``.
"""

from __future__ import annotations

import numpy as np

# The three leg pairs (i, next(i)): ab, bc, ca. Angle beta_k is between legs I[k] and J[k].
I = np.array([0, 1, 2])
J = np.array([1, 2, 0])


def pivot_positions(origin, slope, z):
    """Pivot centres in mm: origin, slope ``(..., 3, 3)`` (leg, xyz), z ``(..., 3)`` mm -> ``(..., 3, 3)``."""
    return origin + slope * z[..., :, None]


def pair_index(i: int, j: int) -> int:
    """Index k of the angle beta_k between legs i and j (either order)."""
    return i if j == (i + 1) % 3 else j
