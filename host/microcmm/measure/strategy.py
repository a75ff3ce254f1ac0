"""Where to probe a feature: surface points ``(n, 3)`` mm and their outward unit normals ``(n, 3)``.

The probe approaches each point along its inward direction (``-normal``). Every strategy
takes the feature's nominal geometry; all directions are unit vectors.
"""

from __future__ import annotations

import numpy as np

from ..fit.feature import perpendicular_frame

# ISO 10360-5 (probing error): 25 points on a hemisphere - the pole, then 4, 8, 4, 8 points
# at 22.5°, 45°, 67.5° and 90° from the pole, each ring turned 22.5° from the one before
ISO_RINGS = ((0.0, 1), (22.5, 4), (45.0, 8), (67.5, 4), (90.0, 8))
MAX_FEATURE_POINTS = 10_000  # a feature's targets: more is a typo (points = 1e8 hung the check for good)


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def sphere_iso10360_5(centre, radius, pole=(0, 0, 1)):
    """The 25 points of ISO 10360-5 on the hemisphere around ``pole``."""
    e1, e2 = perpendicular_frame(_unit(pole))
    normals = []
    for k, (polar_deg, count) in enumerate(ISO_RINGS):
        th = np.radians(polar_deg)
        az = np.radians(22.5 * k) + 2 * np.pi * np.arange(count) / count
        for a in az:
            normals.append(np.cos(th) * _unit(pole) + np.sin(th) * (np.cos(a) * e1 + np.sin(a) * e2))
    n = np.array(normals)
    return np.asarray(centre, float) + radius * n, n


def sphere_hemisphere(centre, radius, count: int, min_elevation_deg: float = 0.0, pole=(0, 0, 1)):
    """``count`` points spread evenly (a Fibonacci spiral) over the cap above ``min_elevation_deg``."""
    e1, e2 = perpendicular_frame(_unit(pole))
    lo = np.sin(np.radians(min_elevation_deg))  # height of the cap's rim over the equator, unit sphere
    h = 1 - (np.arange(count) + 0.5) / count * (1 - lo)  # equal areas: uniform in height
    az = np.arange(count) * np.pi * (3 - np.sqrt(5))
    r = np.sqrt(1 - h * h)
    n = h[:, None] * _unit(pole) + r[:, None] * (np.cos(az)[:, None] * e1 + np.sin(az)[:, None] * e2)
    return np.asarray(centre, float) + radius * n, n


def plane_grid(point, normal, size, counts):
    """A ``counts[0] × counts[1]`` grid of ``size`` (mm × mm) centred on ``point`` in the plane."""
    n = _unit(normal)
    e1, e2 = perpendicular_frame(n)
    u = np.linspace(-size[0] / 2, size[0] / 2, counts[0]) if counts[0] > 1 else np.zeros(1)
    v = np.linspace(-size[1] / 2, size[1] / 2, counts[1]) if counts[1] > 1 else np.zeros(1)
    uu, vv = (g.ravel() for g in np.meshgrid(u, v, indexing="ij"))
    P = np.asarray(point, float) + uu[:, None] * e1 + vv[:, None] * e2
    return P, np.broadcast_to(n, P.shape).copy()


def line_row(point, direction, normal, length, count):
    """``count`` points along ``direction`` over ``length`` (mm) centred on ``point``, on a face ``normal``."""
    t = np.linspace(-length / 2, length / 2, count)
    P = np.asarray(point, float) + t[:, None] * _unit(direction)
    return P, np.broadcast_to(_unit(normal), P.shape).copy()


def circle_ring(centre, axis, radius, count, inside: bool, start_deg: float = 0.0, level: float = 0.0):
    """``count`` points at equal angles on the circle; a bore's (``inside``) normals point inwards."""
    a = _unit(axis)
    e1, e2 = perpendicular_frame(a)
    t = np.radians(start_deg) + 2 * np.pi * np.arange(count) / count
    radial = np.cos(t)[:, None] * e1 + np.sin(t)[:, None] * e2
    P = np.asarray(centre, float) + level * a + radius * radial
    return P, -radial if inside else radial


def cylinder_rings(centre, axis, radius, count, levels, inside: bool):
    """A ring of ``count`` points at each of ``levels`` (mm along the axis from ``centre``), turned by half a step."""
    rings = [circle_ring(centre, axis, radius, count, inside, 180.0 / count * k, lv) for k, lv in enumerate(levels)]
    return np.concatenate([r[0] for r in rings]), np.concatenate([r[1] for r in rings])
