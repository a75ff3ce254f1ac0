"""What else stands on the table: fixtures, clamps, other parts, declared in a program as
``[[object]]`` so that travel keeps clear of them and the safe height clears them. Machine
coordinates (mm): an object is where it stands, whatever part frame the program uses.

``box``: an axis-aligned block ``lo_mm``..``hi_mm`` (a vice jaw, a gauge block); ``post``: a
vertical cylinder standing on ``base_mm`` (the centre of its foot), ``diameter_mm``, ``height_mm``
(a clamp bolt, a column).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

OBSTACLE_KINDS = ("box", "post")


@dataclass
class Obstacle:
    name: str
    kind: str
    lo: np.ndarray  # (3,) mm: a box's low corner; a post's foot centre
    hi: np.ndarray  # (3,) mm: a box's high corner; a post's top centre
    radius: float  # mm, a post's
    line: int
    axes: np.ndarray | None = None  # (3, 3): a box turned about its centre, its own x, y, z as unit rows

    @property
    def top_mm(self) -> float:
        if self.axes is None:
            return float(self.hi[2])
        return float(0.5 * (self.lo[2] + self.hi[2]) + 0.5 * (self.hi - self.lo) @ np.abs(self.axes[:, 2]))

    def clearance(self, P, ball_r: float) -> np.ndarray:
        """Clearance (mm) of ball centres ``P (..., 3)`` from the object (< 0: the ball is in it)."""
        P = np.asarray(P, dtype=float)
        if self.axes is not None:  # the points in the box's own axes, about its centre
            mid = 0.5 * (self.lo + self.hi)
            P = mid + (P - mid) @ self.axes.T
        if self.kind == "box":
            d = np.maximum(np.maximum(self.lo - P, P - self.hi), 0.0)
            inside = np.minimum(P - self.lo, self.hi - P).min(axis=-1)
            return np.where(np.any(d > 0, axis=-1), np.linalg.norm(d, axis=-1), -inside) - ball_r
        radial = np.hypot(P[..., 0] - self.lo[0], P[..., 1] - self.lo[1]) - self.radius
        axial = np.maximum(self.lo[2] - P[..., 2], P[..., 2] - self.hi[2])
        outside = np.hypot(np.maximum(radial, 0.0), np.maximum(axial, 0.0))
        return np.where((radial > 0) | (axial > 0), outside, np.maximum(radial, axial)) - ball_r


def read(t) -> Obstacle:
    """An ``[[object]]`` entry (``program._Entry``)."""
    name, kind = t.text("name"), t.text("kind")
    if kind not in OBSTACLE_KINDS:
        t.fail("kind", f"unknown object kind '{kind}' (one of {', '.join(OBSTACLE_KINDS)})")
    if kind == "box":
        lo, hi = t.vector("lo_mm"), t.vector("hi_mm")
        if not np.all(lo < hi):
            t.fail("hi_mm", f"must be above lo_mm in every coordinate, got {hi.tolist()} and {lo.tolist()}")
        ob = Obstacle(name, kind, lo, hi, 0.0, 0)
    else:
        base = t.vector("base_mm")
        ob = Obstacle(name, kind, base, base + [0.0, 0.0, t.number("height_mm", positive=True)],
                      t.number("diameter_mm", positive=True) / 2, 0)
    t.finish()
    ob.line = t.lines.entry("object", t.index)
    return ob
