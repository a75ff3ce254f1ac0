"""Pose planning: choose reference poses that make every parameter identifiable.

Greedy D-optimal design over candidate poses spread through the envelope: each step adds the
pose that most increases ``log det(JᵀJ)`` of the identifiable parameters (scaled by their
prior uncertainties). Reported with the observability index O1 of Borm and Menq,
``(σ1 σ2 … σp)^(1/p) / √N``, the smallest singular value and the condition number, and the
tip accuracy the calibration would then reach.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import qmc

from .kinematic import PRIORITY, Observations, Problem, identifiable, tip_covariance
from .model import predict_readings, reading_covariance
from .parameters import NAMES, SCALES, vector


def candidates(machine, n: int = 300, seed: int = 0) -> np.ndarray:
    """Candidate reference tips ``(n, 3)`` mm: a scrambled Halton set over the work envelope."""
    lo, hi = machine.envelope_bounds
    return lo + qmc.Halton(d=3, seed=seed).random(n) * (hi - lo)


def _problem(machine, P, sigma_motor, sigma_laser, sigma_ref) -> Problem:
    theta = vector(machine)
    z, r = predict_readings(theta, machine.motor.home, P, machine.inverse(P, check=False)[0])
    return Problem(machine, Observations(z, r, P, sigma_motor, sigma_laser, sigma_ref))


def indices(J) -> dict:
    sv = np.linalg.svd(J, compute_uv=False)
    n_poses = J.shape[0] // 6
    return {"O1": float(np.exp(np.mean(np.log(sv))) / np.sqrt(n_poses)), "sigma_min": float(sv[-1]),
            "condition": float(sv[0] / sv[-1])}


def plan(machine, n_poses: int = 30, sigma_motor=1.25e-3, sigma_laser=10e-3, sigma_ref=1e-3, n_candidates=300,
         seed=0) -> dict:
    """Choose ``n_poses`` reference tips; returns them with the indices and predicted accuracy."""
    P = candidates(machine, n_candidates, seed)
    prob = _problem(machine, P, sigma_motor, sigma_laser, sigma_ref)
    J = prob.jacobian(prob.theta0)
    keep, dropped = identifiable(J, PRIORITY)
    keep = np.sort(keep)
    if 6 * n_poses <= len(keep):  # the calibration would refuse them: no degree of freedom left
        raise ValueError(f"{n_poses} poses give {6 * n_poses} readings for the {len(keep)} parameters poses can "
                         f"identify: a calibration needs at least {len(keep) // 6 + 1} (more to check its fit)")
    rows = J[:, keep].reshape(len(P), 6, len(keep))
    info = np.einsum("nik,nil->nkl", rows, rows)
    chosen, A = [], 1e-9 * np.eye(len(keep))
    for _ in range(n_poses):
        best, best_val = None, -np.inf
        for k in range(len(P)):
            if k in chosen:
                continue
            val = np.linalg.slogdet(A + info[k])[1]
            if val > best_val:
                best, best_val = k, val
        chosen.append(best)
        A = A + info[best]
    chosen = np.array(chosen)
    Js = rows[chosen].reshape(-1, len(keep))
    cov = np.linalg.inv(Js.T @ Js) * np.outer(SCALES[keep], SCALES[keep])
    predicted = predict_accuracy(machine, keep, cov, sigma_motor, sigma_laser)
    return {"poses_mm": P[chosen], "keep": [NAMES[k] for k in keep], "not_identifiable": [NAMES[k] for k in dropped],
            "indices": indices(Js), "predicted": predicted, "cov": cov, "keep_index": keep}


def predict_accuracy(machine, keep, cov, sigma_motor, sigma_laser, n: int = 200) -> dict:
    """Tip σ (mm) over envelope points after calibration: parameter covariance plus reading noise."""
    theta, home = vector(machine), machine.motor.home
    P = candidates(machine, n, seed=7)
    z, r = predict_readings(theta, home, P, machine.inverse(P, check=False)[0])
    C = tip_covariance(theta, keep, cov, home, z, r) + reading_covariance(theta, home, z, r, sigma_motor, sigma_laser)
    vol = np.sqrt(np.trace(C, axis1=-2, axis2=-1))
    return {"sigma_vol_mean_mm": float(vol.mean()), "sigma_vol_max_mm": float(vol.max())}
