"""Estimators: readings -> tip, with every error source as an explicit input.

Each estimator is ``f(machine, pose, e, sources) -> P (..., 3)`` where ``pose`` holds the
true readings at a point, ``e`` a perturbation (dict name -> ``(..., 3)``, mm or rad,
broadcasting against the pose) and ``sources`` the budget (the Abbé offset; the fused
estimator's weights). They are built from the machine's own kinematic functions, which are
holomorphic, so the analytical model differentiates exactly these functions by complex step
and the Monte-Carlo samples exactly these functions. A new estimator plugs in by being added
to ESTIMATORS.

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
from ..kinematics.rigid import leg_lengths, length_sensitivity
from ..kinematics.trilateration import trilaterate
from .sources import LABELS


@dataclass
class Pose:
    """True readings at points: pivot heights ``z``, leg lengths ``l``, laser readings ``r`` (mm, ``(..., 3)``)."""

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


def leg_length(l, r, dead, laser, half_cosine, tan_abbe, abbe_offset):
    """One leg's length as its laser reports it (mm), from the true length ``l`` and reading
    ``r`` (mm), the errors of dead distance and reading (mm), ``sin(θ/2)`` of the cosine-error
    angle and ``tan α`` of the Abbé angle, and the Abbé offset (mm). Plain arithmetic on
    scalars or arrays, shared with the compiled Monte-Carlo."""
    return l + dead + laser - 2.0 * r * half_cosine * half_cosine + abbe_offset * tan_abbe


def measured_lengths(machine, pose: Pose, e: dict, sources):
    """Leg lengths as the lasers report them under the errors ``e`` (mm)."""
    return leg_length(pose.l, pose.r, e["dead_distance"], e["laser_reading"], np.sin(0.5 * e["cosine_angle"]),
                      np.tan(e["abbe_angle"]), sources.abbe_offset)


def pivot_origins(machine, e: dict):
    """Pivot path origins shifted by the pivot position errors: ``(..., 3, 3)``."""
    shift = np.stack((e["pivot_x"], e["pivot_y"], e["pivot_z"]), axis=-1)
    return machine.origin + shift


def trilateration(machine, pose: Pose, e: dict, sources):
    """All three pivot heights trusted: the DPKM from the three pivots and lasers."""
    p = pivot_positions(pivot_origins(machine, e), machine.slope, pose.z)
    P, _ = trilaterate(p, measured_lengths(machine, pose, e, sources))
    return P


def trilateration_jacobian(machine, pose: Pose, sources):
    """``∂P/∂e`` ``(..., 3, 24)`` of :func:`trilateration` in closed form, by implicit differentiation.

    The tip satisfies ``|P − p_k|² = l_k²``; differentiating, ``A dP = (a_k · dp_k + l_k dl_k)_k``
    with the rows ``a_k = P − p_k``. A pivot error moves ``p_k`` along its axis; the laser
    reading, the dead distance and (through the Abbe offset) the Abbe angle move ``l_k``; the
    cosine error is second order (zero derivative at zero error); the angles between legs do not
    enter. Equal to the complex-step Jacobian (tests), at a fraction of its cost.
    """
    p = pivot_positions(machine.origin, machine.slope, pose.z)  # (..., 3 legs, 3)
    l = np.asarray(pose.l, dtype=float)
    P, _ = trilaterate(p, l)
    a = P[..., None, :] - p  # (..., leg, xyz)
    B = np.zeros(P.shape[:-1] + (3, len(LABELS)))
    legs = np.arange(3)
    col = {name: LABELS.index(f"{name} a") for name in ("pivot_x", "pivot_y", "pivot_z", "laser_reading",
                                                        "dead_distance", "abbe_angle")}
    for axis, name in enumerate(("pivot_x", "pivot_y", "pivot_z")):
        B[..., legs, col[name] + legs] = a[..., axis]
    B[..., legs, col["laser_reading"] + legs] = l
    B[..., legs, col["dead_distance"] + legs] = l
    B[..., legs, col["abbe_angle"] + legs] = l * sources.abbe_offset
    return np.linalg.solve(a, B)


trilateration.jacobian = trilateration_jacobian


def reference_motor(ref: int):
    """The thesis's method with motor ``ref`` (0, 1, 2) as the stationary, trusted one."""

    def estimate(machine, pose: Pose, e: dict, sources):
        origin = pivot_origins(machine, e)
        l = measured_lengths(machine, pose, e, sources)
        cos_beta = np.cos(machine.beta + e["leg_angle"])
        z, _ = heights_from_reference(pose.z[..., ref], ref, l, origin, machine.slope, cos_beta, pose.z)
        P, _ = trilaterate(pivot_positions(origin, machine.slope, z), l)
        return P

    estimate.__name__ = f"reference_{'abc'[ref]}"
    return estimate


FUSED_STEPS = 4  # Gauss–Newton steps from the motors' own heights: converged to rounding in the envelope


def angle_sigma(machine, budget_sigma: float) -> float:
    """σ (rad) of the angles between legs as the fused estimator weighs them: the budget's, or where a
    calibration replaced it (σ 0 in the budget), the largest of the calibration's own σ of the angles."""
    if budget_sigma > 0:
        return budget_sigma
    cal = machine.calibration or {}
    names = list(cal.get("parameters", []))
    sig = [np.sqrt(cal["covariance"][names.index(n), names.index(n)]) for n in ("beta ab", "beta bc", "beta ca")
           if n in names]
    return max([s for s in sig if s > 0], default=1e-6)  # an angle known to a µrad: as good as exact here


def fused(machine, pose: Pose, e: dict, sources):
    """All six observations on the rigid body, weighted by their uncertainties.

    Unknowns: the pivot heights z and the angles between legs β. Observations: the motors'
    heights (σ of the budget's pivot_z), the three laser lengths (σ of laser_reading and
    dead_distance together) and the angles as identified (σ of leg_angle); the lengths follow
    from (z, β) by the rigid tetrahedron. Gauss–Newton, a fixed number of steps so that the
    function stays holomorphic for the error model; the tip from the adjusted pivots and lengths.
    With well-known angles the lasers pin the heights down; with poorly known ones this
    tends to trilateration, never worse.
    """
    origin = pivot_origins(machine, e)
    l_meas = measured_lengths(machine, pose, e, sources)
    beta_meas = machine.beta + e["leg_angle"]
    sig = dict(zip(LABELS, sources.sigma, strict=True))
    w = np.array([1 / sig["pivot_z a"] ** 2] * 3 + [1 / angle_sigma(machine, sig["leg_angle ab"]) ** 2] * 3)
    w_l = 1.0 / (sig["laser_reading a"] ** 2 + sig["dead_distance a"] ** 2)
    z = np.asarray(pose.z) + 0.0 * l_meas  # the working dtype and shape: complex under complex step
    beta = beta_meas + 0.0 * z
    l = None
    for _ in range(FUSED_STEPS):
        p = pivot_positions(origin, machine.slope, z)
        l, _, _ = leg_lengths(p, np.cos(beta), l)
        Gz, Gb = length_sensitivity(p, machine.slope, l, beta)
        G = np.concatenate((Gz, Gb), axis=-1)  # ∂l/∂(z, β) (..., 3, 6)
        x = np.concatenate((z - pose.z, beta - beta_meas), axis=-1)
        N = np.eye(6) * w + w_l * np.swapaxes(G, -1, -2) @ G
        g = w * x + w_l * np.einsum("...ki,...k->...i", G, l - l_meas)
        dx = np.linalg.solve(N, g[..., None])[..., 0]
        z, beta = z - dx[..., :3], beta - dx[..., 3:]
    p = pivot_positions(origin, machine.slope, z)
    l, _, _ = leg_lengths(p, np.cos(beta), l)
    P, _ = trilaterate(p, l)
    return P


ESTIMATORS = {
    "fused": fused,
    "trilateration": trilateration,
    "reference_a": reference_motor(0),
    "reference_b": reference_motor(1),
    "reference_c": reference_motor(2),
}
