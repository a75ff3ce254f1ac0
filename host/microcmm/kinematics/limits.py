"""Reach: which of the machine's limits a pose breaks, per point and per leg.

A pose is reachable when the kinematic solution converged and every leg keeps its motor
inside the travel, its length inside the leg limits, its laser reading inside the
measuring range and its spherical joint inside the swing limit (measured from the neutral
pose, where the joints sit centred).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ReachError
from ..vec3 import cross, dot, norm

LEGS = "abc"
EDGE_TOL_MM = 1e-9  # a pose exactly on a limit is inside it, whatever the last bit says


def joint_swing(u, u_neutral):
    """Swing angle (rad) of each joint: unit leg directions ``u (..., 3, 3)`` against neutral ones."""
    return np.arctan2(norm(cross(u, u_neutral)), dot(u, u_neutral))


class Reach:
    """Per-point limit report; arrays of shape ``(...)`` or ``(..., 3)`` (per leg).

    Attributes: ``converged`` ``(...)``, ``z`` (pivot heights), ``l`` (leg lengths), ``motor`` and
    ``reading`` (the motors' and the lasers' readings there, through the machine's calibrated reading
    model: the travel and the lasers' range bound readings) in mm, ``swing`` in rad, all ``(..., 3)``,
    and ``iterations`` ``(...)``.
    """

    def __init__(self, machine, z, l, swing, converged, iterations):
        self.z, self.l, self.swing = z, l, swing
        self.motor, self.reading = machine.motor_reading(z), machine.laser_reading(l)
        self.converged, self.iterations = converged, iterations
        m = machine
        # (name, values (..., 3), lower, upper, unit, display factor)
        self._limits = (
            ("motor", self.motor, m.motor.travel_min, m.motor.travel_max, "mm", 1.0),
            ("leg length", l, m.leg_min, m.leg_max, "mm", 1.0),
            ("laser reading", self.reading, 0.0, m.laser.range, "mm", 1.0),
            ("joint swing", swing, -math.inf, m.swing_limit, "°", 180 / math.pi),
        )

    def broken(self) -> dict[str, np.ndarray]:
        """Each limit by name (``"motor b max"``, ``"laser reading a min"``) -> where broken ``(...)``."""
        out = {"convergence": ~np.asarray(self.converged)}
        tol = EDGE_TOL_MM
        for name, values, lo, hi, _, _ in self._limits:
            for leg in range(3):
                if lo > -math.inf:
                    out[f"{name} {LEGS[leg]} min"] = values[..., leg] < lo - tol
                out[f"{name} {LEGS[leg]} max"] = values[..., leg] > hi + tol
        return out

    @property
    def ok(self):
        """True where the pose converged and breaks no limit: shape ``(...)``."""
        return ~np.any(np.stack(list(self.broken().values())), axis=0)

    def violations(self, index=()) -> list[str]:
        """The limits broken at one point, as sentences (empty when it is reachable)."""
        out = []
        if not np.asarray(self.converged)[index]:
            out.append(f"kinematics did not converge in {int(np.asarray(self.iterations)[index])} iterations")
        for name, values, lo, hi, unit, f in self._limits:
            for leg in range(3):
                v = values[index + (leg,)]
                if not lo - EDGE_TOL_MM <= v <= hi + EDGE_TOL_MM:
                    span = f"{lo * f:g}…{hi * f:g}" if lo > -math.inf else f"≤ {hi * f:g}"
                    out.append(f"{name} {LEGS[leg]} {v * f:.3f} {unit} outside {span} {unit}")
        return out

    def check(self, what: str) -> None:
        """Raise :class:`ReachError` naming the first unreachable point and the limits it breaks."""
        ok = np.asarray(self.ok)
        if ok.all():
            return
        index = tuple(int(i) for i in np.argwhere(~ok)[0])
        broken = self.violations(index)
        where = f" (point {index}, {int((~ok).sum())} unreachable in all)" if index else ""
        raise ReachError(f"{what} is unreachable{where}: " + "; ".join(broken), broken)
