"""Features as wireframes for the web page's 3-D view: polylines (mm) of a nominal or fitted feature.

The page draws lines only (WebGL lines stay fast with 10⁴ points beside them); the geometry is
computed here, in NumPy, so the page holds no mathematics. Each function returns a list of
``(n, 3)`` arrays; the unbounded kinds (plane, line, cylinder, cone) are sized to the
points that were probed on them.
"""

from __future__ import annotations

import numpy as np

from ...fit.feature import perpendicular_frame

N = 48  # vertices per circle


def circle(centre, normal, radius: float) -> np.ndarray:
    """``(N + 1, 3)`` mm: a closed circle."""
    e1, e2 = perpendicular_frame(np.asarray(normal, dtype=float) / np.linalg.norm(normal))
    t = np.linspace(0.0, 2 * np.pi, N + 1)[:, None]
    return np.asarray(centre, dtype=float) + radius * (np.cos(t) * e1 + np.sin(t) * e2)


def sphere(centre, radius: float) -> list[np.ndarray]:
    return [circle(centre, n, radius) for n in np.eye(3)]


def plane(point, normal, points) -> list[np.ndarray]:
    """The square around ``points`` ``(n, 3)`` in the plane, with its normal as a short stroke."""
    e1, e2 = perpendicular_frame(np.asarray(normal, dtype=float) / np.linalg.norm(normal))
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    c = np.asarray(point, dtype=float)
    h = max(float(np.abs((P - c) @ np.column_stack((e1, e2))).max()) if len(P) else 0.0, 1.0) * 1.2
    corners = [c + h * (s1 * e1 + s2 * e2) for s1, s2 in ((-1, -1), (1, -1), (1, 1), (-1, 1), (-1, -1))]
    return [np.array(corners), np.array([c, c + h * np.asarray(normal, dtype=float) / np.linalg.norm(normal)])]


def cylinder(point, direction, radius: float, points) -> list[np.ndarray]:
    """Its two end circles over the points' axial extent and four lines between them."""
    d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    t = (P - point) @ d if len(P) else np.array([-1.0, 1.0])
    ends = [np.asarray(point, dtype=float) + s * d for s in (t.min() - 0.5, t.max() + 0.5)]
    rings = [circle(e, d, radius) for e in ends]
    return rings + [np.array([rings[0][k], rings[1][k]]) for k in range(0, N, N // 4)]


def line(point, direction, points) -> list[np.ndarray]:
    d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    t = (P - point) @ d if len(P) else np.array([-5.0, 5.0])
    return [np.array([point + (t.min() - 1) * d, point + (t.max() + 1) * d])]


def cone(apex, direction, half_angle: float, points) -> list[np.ndarray]:
    """Its circles at the points' nearest and farthest axial distance from the apex, and four
    lines from the apex to the far circle; ``half_angle`` rad."""
    d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    t = (P - apex) @ d if len(P) else np.array([1.0, 5.0])
    rings = [circle(apex + s * d, d, s * np.tan(half_angle)) for s in (max(t.min(), 0.0), t.max() + 0.5)]
    return rings + [np.array([apex, rings[1][k]]) for k in range(0, N, N // 4)]


def as_json(lines: list[np.ndarray]) -> list[list[list[float]]]:
    return [np.round(L, 5).tolist() for L in lines]
