"""Estimators: readings -> tip, with every error source as an explicit input.

Each estimator is ``f(machine, pose, e, abbe_offset) -> P (..., 3)`` where ``pose`` holds the
true readings at a point and ``e`` a perturbation (dict name -> ``(..., 3)``, mm or rad,
broadcasting against the pose). They are built from the machine's own kinematic functions,
which are holomorphic, so the analytical model differentiates exactly these functions by
complex step and the Monte-Carlo samples exactly these functions. A new estimator (the
fused one) plugs in by being added to ESTIMATORS.

Leg length as measured: ``l = (d + δd) + (r + δr) + r (cos θ − 1) + offset · tan α``
(thesis eq. 36: dead distance, laser reading, cosine and Abbé errors), the cosine term
written ``−2 r sin²(θ/2)``, which is the same number without the cancellation of
``cos θ − 1`` (the Monte-Carlo draws are single precision, where that cancellation is total).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..kinematics.pivots import pivot_positions
from ..kinematics.reference_motor import heights_from_reference
from ..kinematics.trilateration import trilaterate


@dataclass
class Pose:
    """True readings at points: motor heights ``z``, leg lengths ``l``, laser readings ``r`` (mm, ``(..., 3)``)."""

    P: np.ndarray
    z: np.ndarray
    l: np.ndarray
    r: np.ndarray


def pose_at(machine, P) -> Pose:
    """The pose at tips ``P (..., 3)`` mm; refuses a point outside the workspace, naming the limit."""
    P = np.asarray(P, dtype=float)
    sol = machine.inverse(P, check=True)
    z, l = sol
    return Pose(P, z, l, machine.laser_reading(l))


def measured_lengths(machine, pose: Pose, e: dict, abbe_offset: float):
    """Leg lengths as the lasers report them under the errors ``e`` (mm)."""
    half = np.sin(0.5 * e["cosine_angle"])
    return (pose.l + e["dead_distance"] + e["laser_reading"] - 2.0 * pose.r * half * half
            + abbe_offset * np.tan(e["abbe_angle"]))


def pivot_origins(machine, e: dict):
    """Pivot path origins shifted by the pivot position errors: ``(..., 3, 3)``."""
    shift = np.stack((e["pivot_x"], e["pivot_y"], e["pivot_z"]), axis=-1)
    return machine.origin + shift


def trilateration(machine, pose: Pose, e: dict, abbe_offset: float):
    """All three motor heights trusted: the DPKM from the three pivots and lasers."""
    p = pivot_positions(pivot_origins(machine, e), machine.slope, pose.z)
    P, _ = trilaterate(p, measured_lengths(machine, pose, e, abbe_offset))
    return P


def reference_motor(ref: int):
    """The thesis's method with motor ``ref`` (0, 1, 2) as the stationary, trusted one."""

    def estimate(machine, pose: Pose, e: dict, abbe_offset: float):
        origin = pivot_origins(machine, e)
        l = measured_lengths(machine, pose, e, abbe_offset)
        cos_beta = np.cos(machine.beta + e["leg_angle"])
        z, _ = heights_from_reference(pose.z[..., ref], ref, l, origin, machine.slope, cos_beta, pose.z)
        P, _ = trilaterate(pivot_positions(origin, machine.slope, z), l)
        return P

    estimate.__name__ = f"reference_{'abc'[ref]}"
    return estimate


ESTIMATORS = {
    "trilateration": trilateration,
    "reference_a": reference_motor(0),
    "reference_b": reference_motor(1),
    "reference_c": reference_motor(2),
}
