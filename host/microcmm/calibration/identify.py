"""Parameter identification with a master CMM, as in thesis chapter 6.

- Pivot paths (6.2.2): for each leg and motor position, the centres of a reference ball on the
  runner-block holder at ≥ 8 swivel positions lie on a sphere around the pivot: a sphere fit
  gives the pivot; at ≥ 6 motor positions, lines ``x = g + h z``, ``y = m + n z`` through the
  pivots give the path, and the pivots' heights against the motor readings give the motor's
  offset and scale.
- Dead distances (6.2.4, Table C-1): the IPKM gives the leg lengths at reference tips,
  ``d_i = l_i − r_i``.
- Angles between legs (6.2.3, Table 4): lines fitted to points along each leg's axis.
Every result carries its standard uncertainty from the fits' covariances.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..fit import fit_line, fit_sphere
from ..kinematics.pivots import pair_index

LEGS = "abc"


@dataclass
class PivotPath:
    """One leg's identified path and motor relation, with standard uncertainties."""

    g: float
    h: float
    m: float
    n: float
    sigma: dict  # g, h, m, n
    residual_sigma: tuple  # (x, y) mm, thesis 6.2.2
    motor_offset: float
    motor_scale: float
    motor_sigma: dict
    pivots: np.ndarray  # (k, 3) fitted pivot centres
    pivot_sigma: np.ndarray  # (k, 3)


def _weighted_line(z, v, w):
    """Weighted straight line ``v = a + b z``: ``(a, b, cov (2, 2), residual σ)``."""
    A = np.column_stack((np.ones_like(z), z))
    W = np.sqrt(w)
    coef, *_ = np.linalg.lstsq(A * W[:, None], v * W, rcond=None)
    res = v - A @ coef
    dof = len(z) - 2
    s2 = float(np.sum(w * res ** 2) / dof) if dof > 0 else 0.0
    cov = np.linalg.inv((A * w[:, None]).T @ A) * max(s2, 1.0) if dof > 0 else np.full((2, 2), np.inf)
    return coef[0], coef[1], cov, float(np.sqrt(np.mean(res ** 2)))


def pivot_path(motor_mm, balls, home: float, min_swivel: int = 8, min_positions: int = 6) -> PivotPath:
    """Identify one leg's path from ball centres (mm) measured at swivel positions.

    motor_mm ``(k,)`` motor readings; balls: a list of ``(s_j, 3)`` arrays of ball centres, one
    per motor position. Raises ValueError naming what is short.
    """
    motor_mm = np.asarray(motor_mm, dtype=float)
    if len(motor_mm) < min_positions:
        raise ValueError(f"pivot path needs ≥ {min_positions} motor positions, got {len(motor_mm)}")
    centres, sig = [], []
    for k, b in enumerate(balls):
        if len(b) < min_swivel:
            raise ValueError(f"motor position {motor_mm[k]:g} mm: ≥ {min_swivel} swivel positions needed, "
                             f"got {len(b)}")
        f = fit_sphere(b)
        centres.append(f.params["centre"])
        sig.append(np.sqrt(np.diag(f.cov)[:3]))
    P, S = np.array(centres), np.array(sig)
    z = P[:, 2]
    g, h, cgh, rx = _weighted_line(z, P[:, 0], 1 / np.maximum(S[:, 0], 1e-9) ** 2)
    m, n, cmn, ry = _weighted_line(z, P[:, 1], 1 / np.maximum(S[:, 1], 1e-9) ** 2)
    # pivot height against the motor reading: z = home + offset + scale (reading − home)
    off, scale, cz, _ = _weighted_line(motor_mm - home, z - home, 1 / np.maximum(S[:, 2], 1e-9) ** 2)
    return PivotPath(g, h, m, n, {"g": np.sqrt(cgh[0, 0]), "h": np.sqrt(cgh[1, 1]), "m": np.sqrt(cmn[0, 0]),
                                  "n": np.sqrt(cmn[1, 1])}, (rx, ry), off, scale,
                     {"motor_offset": np.sqrt(cz[0, 0]), "motor_scale": np.sqrt(cz[1, 1])}, P, S)


def dead_distances(machine, P_ref, r_read) -> dict:
    """``d_i = l_i − r_i`` from reference tips ``P_ref (k, 3)`` and laser readings ``(k, 3)`` (mm).

    Returns per leg the mean, the standard deviation of one pose and that of the mean, and the
    pivot heights the IPKM implies (to compare with the motors' own, thesis 6.2.8).
    """
    P_ref, r_read = np.asarray(P_ref, dtype=float), np.asarray(r_read, dtype=float)
    if len(P_ref) < 2:
        raise ValueError("dead distances need at least 2 reference tips")
    z, l = machine.inverse(P_ref, check=True)  # an unreachable reference tip is refused, named
    d = l - r_read
    return {"dead_distance": d.mean(axis=0), "sigma_single": d.std(axis=0, ddof=1),
            "sigma_mean": d.std(axis=0, ddof=1) / np.sqrt(len(d)), "per_pose": d, "z_ipkm": z}


def leg_angles(points_by_leg) -> dict:
    """Angles β_ab, β_bc, β_ca (rad) between lines fitted to points along each leg, and their σ.

    points_by_leg: three ``(k_i ≥ 3, 3)`` arrays (legs a, b, c), mm.
    """
    fits = [fit_line(p) for p in points_by_leg]
    dirs = []
    for f in fits:
        d = f.params["direction"]
        dirs.append(d if d[2] > 0 else -d)  # tip -> pivot: upwards
    beta, sigma = np.zeros(3), np.zeros(3)
    for i in range(3):
        j = (i + 1) % 3
        k = pair_index(i, j)
        c = float(dirs[i] @ dirs[j])
        beta[k] = np.arccos(np.clip(c, -1, 1))
        var = 0.0
        for a, b, f in ((i, j, fits[i]), (j, i, fits[j])):
            e1, e2 = f.extra["frame"]
            sign = 1.0 if f.params["direction"] @ dirs[a] > 0 else -1.0
            g = sign * np.array([dirs[b] @ e1, dirs[b] @ e2])  # ∂cos β / ∂ (tilt_e1, tilt_e2)
            var += g @ f.cov[2:, 2:] @ g
        sigma[k] = np.sqrt(var) / np.sin(beta[k])
    return {"beta": beta, "sigma": sigma, "directions": np.array(dirs), "fits": fits}
