"""Full kinematic calibration: every geometric parameter at once, by Levenberg–Marquardt.

Observations at N reference poses: the machine's motor and laser readings and the tip as a
reference instrument measured it. The model predicts the readings at the reference tip
(IPKM under θ); residuals are weighted by the stated uncertainties of the readings and of the
reference tip (errors in variables: the tip's covariance goes through ``∂readings/∂P``).
Parameters the poses cannot tell apart are found by a rank test on the scaled Jacobian, held
at their prior values and reported, never returned as meaningless numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from .model import estimate_tips, predict_readings
from .parameters import MAPS, NAMES, SCALES, SIZE, UNITS, vector

STEP = 1e-30
RANK_TOL = 1e-6  # a column whose part outside the others' span is below this (relative) adds nothing


@dataclass
class Observations:
    """Readings and reference tips at N poses (mm) with their standard uncertainties (mm)."""

    z_read: np.ndarray  # (N, 3) motor readings
    r_read: np.ndarray  # (N, 3) laser readings
    P_ref: np.ndarray  # (N, 3) reference tip positions
    sigma_motor: float
    sigma_laser: float
    sigma_ref: float
    pose_ids: list = field(default_factory=list)

    def __post_init__(self):
        for name in ("z_read", "r_read", "P_ref"):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.ndim != 2 or a.shape[1] != 3 or not np.isfinite(a).all():
                raise ValueError(f"observations: {name} must be finite, shape (N, 3), got {a.shape}")
            setattr(self, name, a)
        if not (len(self.z_read) == len(self.r_read) == len(self.P_ref)):
            raise ValueError("observations: readings and reference tips differ in number")
        for name in ("sigma_motor", "sigma_laser", "sigma_ref"):
            if not getattr(self, name) > 0:
                raise ValueError(f"observations: {name} must be > 0")

    @property
    def n(self) -> int:
        return len(self.P_ref)


def complex_step(fn, x, scales):
    """Jacobian ``(m, p)`` of ``fn`` at ``x`` w.r.t. ``x_k / scales_k``, exact by complex step."""
    cols = []
    for k in range(len(x)):
        xc = x.astype(complex)
        xc[k] += 1j * STEP
        cols.append(fn(xc).imag / STEP * scales[k])
    return np.stack(cols, axis=-1)


class Problem:
    """The weighted residuals of one set of observations as a function of θ."""

    def __init__(self, machine, obs: Observations, theta0=None):
        self.machine, self.obs, self.home = machine, obs, machine.motor.home
        self.theta0 = vector(machine) if theta0 is None else np.asarray(theta0, dtype=float)
        self.whiten = self._weights(self.theta0)

    def readings(self, theta):
        z, r = predict_readings(theta, self.home, self.obs.P_ref, self.obs.z_read)
        return np.concatenate((z, r), axis=-1)  # (N, 6)

    def _weights(self, theta):
        """Per pose, the inverse Cholesky factor of the readings' covariance incl. the reference's."""
        o = self.obs
        G = self._reading_jacobian(theta)
        C = np.einsum("nik,njk->nij", G, G) * o.sigma_ref ** 2
        C += np.diag([o.sigma_motor ** 2] * 3 + [o.sigma_laser ** 2] * 3)
        return np.linalg.inv(np.linalg.cholesky(C))

    def _reading_jacobian(self, theta):
        """∂readings/∂P_ref ``(N, 6, 3)`` by complex step on the tips."""
        o, cols = self.obs, []
        for k in range(3):
            P = o.P_ref.astype(complex)
            P[:, k] += 1j * STEP
            z, r = predict_readings(theta.astype(complex), self.home, P, o.z_read)
            cols.append(np.concatenate((z, r), axis=-1).imag / STEP)
        return np.stack(cols, axis=-1)

    def residuals(self, theta):
        """Whitened residuals ``(6N,)``: measured minus predicted readings."""
        d = np.concatenate((self.obs.z_read, self.obs.r_read), axis=-1) - self.readings(theta)
        return np.einsum("nij,nj->ni", self.whiten, d).ravel()

    def jacobian(self, theta, keep=None):
        """``∂residuals/∂(θ/SCALES)`` ``(6N, p)`` for the parameters ``keep`` (all by default)."""
        keep = np.arange(SIZE) if keep is None else keep

        def fn(sub):
            t = theta.astype(sub.dtype)
            t[keep] = sub
            return self.residuals(t)

        return complex_step(fn, theta[keep], SCALES[keep])


def identifiable(J, order=None, tol: float = RANK_TOL):
    """Columns of ``J`` that add rank, taken greedily in ``order``; the rest with their dependence.

    Returns ``(keep, dropped)``: ``dropped`` maps a column to the kept columns it is (nearly) a
    combination of, with coefficients, so the report can say what only their sum pins down.
    A column test alone misses a dependence spread over many columns, some with small weights
    (each adds a little, none nearly nothing): the kept columns' smallest singular value (columns
    scaled to unit length) is checked after it, and the latest column in ``order`` that takes part
    in a null direction is dropped until none is left.
    """
    order = list(range(J.shape[1])) if order is None else list(order)
    keep, dropped = [], {}
    Q = np.zeros((J.shape[0], 0))
    for k in order:
        col = J[:, k]
        norm = np.linalg.norm(col)
        if norm == 0:
            dropped[k] = {}
            continue
        rest = col - Q @ (Q.T @ col)
        rest -= Q @ (Q.T @ rest)  # twice: one Gram–Schmidt pass loses orthogonality over hundreds of columns
        if np.linalg.norm(rest) < tol * norm:
            dropped[k] = None
            continue
        keep.append(k)
        Q = np.column_stack((Q, rest / np.linalg.norm(rest)))
    while len(keep) > 1:
        Jk = J[:, keep] / np.linalg.norm(J[:, keep], axis=0)
        _, s, vt = np.linalg.svd(Jk, full_matrices=False)
        if s[-1] >= tol * s[0]:
            break
        v = np.abs(vt[-1])
        dropped[keep.pop(max(i for i in range(len(keep)) if v[i] > 0.1 * v.max()))] = None
    for k in [k for k, combo in dropped.items() if combo is None]:
        coef, *_ = np.linalg.lstsq(J[:, keep], J[:, k], rcond=None)
        dropped[k] = {keep[i]: float(c) for i, c in enumerate(coef) if abs(c) > 1e-3}
    return np.array(keep), dropped


@dataclass
class Calibration:
    """The outcome: θ̂, its covariance (identified parameters), what could not be identified."""

    theta: np.ndarray
    theta0: np.ndarray
    keep: np.ndarray
    cov: np.ndarray  # (p, p) over NAMES[keep], in UNITS
    dropped: dict
    residuals_before: np.ndarray  # (N, 6) readings residuals (mm) at θ0
    residuals_after: np.ndarray
    chi2_dof: float
    condition: float
    singular_values: np.ndarray
    nfev: int

    @property
    def names(self):
        return [NAMES[k] for k in self.keep]

    @property
    def sigma(self):
        return np.sqrt(np.diag(self.cov))

    @property
    def correlations(self):
        s = self.sigma
        return self.cov / np.outer(s, s)

    def not_identifiable(self) -> list[str]:
        """Sentences naming each parameter held at its prior value, and why."""
        out = []
        for k, combo in self.dropped.items():
            if combo:
                terms = " + ".join(f"{c:+.3g}·{NAMES[j]}" for j, c in combo.items())
                out.append(f"{NAMES[k]}: cannot be told apart from {', '.join(NAMES[j] for j in combo)} (its effect is "
                           f"{terms}, in units of their prior uncertainties); held at {self.theta0[k]:.6g} {UNITS[k]}")
            else:
                out.append(f"{NAMES[k]}: no pose is sensitive to it; held at {self.theta0[k]:.6g} {UNITS[k]}")
        return out

    def tip_covariance(self, home: float, z_read, r_read):
        """Covariance ``(N, 3, 3)`` mm² of tips reported from these readings, from θ̂'s uncertainty."""
        return tip_covariance(self.theta, self.keep, self.cov, home, z_read, r_read)

    def full_covariance(self) -> np.ndarray:
        """Covariance over all SIZE parameters in UNITS, zero for those held fixed."""
        C = np.zeros((SIZE, SIZE))
        C[np.ix_(self.keep, self.keep)] = self.cov
        return C


# preference when parameters cannot be told apart: keep the physical one, drop the redundant; the
# devices' maps are not in it (held at the file's) unless a calibration is asked to map (it appends them)
PRIORITY = [NAMES.index(n) for n in NAMES if not n.startswith(("laser_offset", *MAPS))] + \
    [NAMES.index(n) for n in NAMES if n.startswith("laser_offset")]


DISTINCT_MM = 0.5  # reference tips closer than this are the same pose measured again


def distinct_poses(P) -> list[list[int]]:
    """The poses ``(N, 3)`` mm grouped by place: indices of poses within :data:`DISTINCT_MM` of each other."""
    groups: list[list[int]] = []
    for k, p in enumerate(np.asarray(P)):
        for g in groups:
            if np.linalg.norm(P[g[0]] - p) < DISTINCT_MM:
                g.append(k)
                break
        else:
            groups.append([k])
    return groups


def calibrate(machine, obs: Observations, max_nfev: int = 200) -> Calibration:
    """Identify θ from the observations; start (and prior) from the machine's own parameters."""
    prob = Problem(machine, obs)
    theta0 = prob.theta0
    J0 = prob.jacobian(theta0)
    keep, dropped = identifiable(J0, PRIORITY)
    keep = np.sort(keep)
    places = distinct_poses(obs.P_ref)
    if 6 * len(places) <= len(keep):  # a pose seen again adds noise samples, not geometry
        repeats = [f"{obs.pose_ids[g[0]] if obs.pose_ids else g[0]} ×{len(g)}" for g in places if len(g) > 1]
        raise ValueError(f"{obs.n} poses at {len(places)} distinct places give {6 * len(places)} independent "
                         f"readings for {len(keep)} parameters: nothing is left to check the fit; add poses "
                         f"(`microcmm calibrate plan`)" + (f"; repeated: {', '.join(repeats[:5])}" if repeats else ""))
    scale = SCALES[keep]

    def fun(x):
        t = theta0.copy()
        t[keep] = theta0[keep] + x * scale
        return prob.residuals(t)

    def jac(x):
        t = theta0.copy()
        t[keep] = theta0[keep] + x * scale
        return prob.jacobian(t, keep)

    sol = least_squares(fun, np.zeros(len(keep)), jac=jac, method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12,
                        max_nfev=max_nfev)
    theta = theta0.copy()
    theta[keep] = theta0[keep] + sol.x * scale
    J = jac(sol.x)
    sv = np.linalg.svd(J, compute_uv=False)
    cov_x = np.linalg.inv(J.T @ J)
    cov = cov_x * np.outer(scale, scale)
    dof = J.shape[0] - J.shape[1]
    measured = np.concatenate((obs.z_read, obs.r_read), axis=-1)
    return Calibration(theta, theta0, keep, cov, dropped, measured - prob.readings(theta0),
                       measured - prob.readings(theta), float(sol.fun @ sol.fun) / dof if dof > 0 else float("nan"),
                       float(sv[0] / sv[-1]), sv, sol.nfev)


def tip_covariance(theta, keep, cov, home: float, z_read, r_read):
    """Covariance ``(N, 3, 3)`` mm² of reported tips due to the uncertainty ``cov`` of θ[keep] (complex step)."""

    def fn(sub):
        t = theta.astype(sub.dtype)
        t[keep] = sub
        return estimate_tips(t, home, z_read, r_read)

    J = complex_step(fn, theta[keep], np.ones(len(keep)))  # (N, 3, p)
    return np.einsum("nik,kl,njl->nij", J, cov, J)
