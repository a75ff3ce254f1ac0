"""The result of a feature fit and the covariance propagation all fits share."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import MicroCMMError

# a fit whose normal matrix is worse conditioned than this (relative to the feature's own
# size) cannot tell its parameters apart: a small cap of a sphere, a short arc
CONDITION_LIMIT = 1e8


class UnderConstrained(MicroCMMError, ValueError):
    """The points do not determine the feature (too few, or too small a part of it)."""


@dataclass
class Fit:
    """A fitted feature.

    ``params``: the feature's parameters (mm, unit vectors); ``residuals (n,)`` signed
    orthogonal distances (mm; a line's are distances, ≥ 0); ``cov``: covariance of the
    minimal parameters named in ``cov_names`` (mm², rad², mm·rad); ``condition``: of the
    scaled normal matrix.
    """

    kind: str
    params: dict
    residuals: np.ndarray
    cov: np.ndarray
    cov_names: tuple
    condition: float
    dof: int
    extra: dict = field(default_factory=dict)

    @property
    def rms(self) -> float:
        return float(np.sqrt(np.mean(self.residuals ** 2)))

    @property
    def form(self) -> float:
        """Form error: max − min of the residuals (mm)."""
        return float(self.residuals.max() - self.residuals.min())

    @property
    def sigma(self) -> dict:
        """Standard uncertainty of each minimal parameter."""
        return dict(zip(self.cov_names, np.sqrt(np.diag(self.cov)).tolist(), strict=True))


def parameter_covariance(J, residuals, point_var=None, rows_per_point: int = 1):
    """Covariance of the parameters of a least-squares fit with residual Jacobian ``J (m, p)``.

    Without point uncertainties the residual variance is estimated from the fit
    (``s² = Σr² / (m − p)``, ``cov = s² (JᵀJ)⁻¹``); with them, each residual's variance
    ``point_var (m,)`` propagates: ``cov = (JᵀJ)⁻¹ Jᵀ diag(var) J (JᵀJ)⁻¹``. An exactly determined
    fit (``m = p``: a 2-point line, a 4-point sphere) has zero residuals and the covariance the
    points give it; without their variances it has no estimate, and its covariance is NaN.
    Returns ``(cov, condition)``; raises UnderConstrained if the normal matrix is singular.
    """
    m, p = J.shape
    if m < p:
        raise UnderConstrained(f"{m} residuals cannot determine {p} parameters")
    scale = np.sqrt(np.sum(J * J, axis=0))
    if np.any(scale == 0):
        raise UnderConstrained("a parameter does not influence any residual")
    Js = J / scale
    sv = np.linalg.svd(Js, compute_uv=False)
    condition = float(sv[0] / sv[-1]) ** 2 if sv[-1] > 0 else np.inf
    if condition > CONDITION_LIMIT:
        raise UnderConstrained(f"the points do not determine the feature (condition {condition:.3g})")
    N_inv = np.linalg.inv(Js.T @ Js) / np.outer(scale, scale)
    if point_var is None:
        s2 = float(residuals @ residuals) / (m - p) if m > p else np.nan
        return s2 * N_inv, condition
    middle = J.T @ (J * point_var[:, None])
    return N_inv @ middle @ N_inv, condition


def normal_variance(cov_points, normals):
    """Variance of each point along its residual direction: ``nᵀ Σ n`` for ``(n, 3, 3)``, ``(n, 3)``."""
    if cov_points is None:
        return None
    cov_points = np.broadcast_to(np.asarray(cov_points, dtype=float), normals.shape + (3,))
    return np.einsum("ni,nij,nj->n", normals, cov_points, normals)


def as_points(points, minimum: int, kind: str) -> np.ndarray:
    """Points as a finite ``(n, 3)`` float array, at least ``minimum`` of them."""
    P = np.asarray(points, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"{kind} fit needs points of shape (n, 3), got {P.shape}")
    if not np.isfinite(P).all():
        raise ValueError(f"{kind} fit: points contain NaN or infinity")
    if len(P) < minimum:
        raise UnderConstrained(f"a {kind} needs at least {minimum} points, got {len(P)}")
    return P


def principal_axes(P):
    """Centroid ``(3,)`` and principal directions (rows, largest spread first) of points ``(n, 3)``."""
    c = P.mean(axis=0)
    _, _, vt = np.linalg.svd(P - c, full_matrices=False)
    return c, vt


def seeds(axes, axis=None) -> list[np.ndarray]:
    """Directions ``(3,)`` an axial fit starts from: the principal ``axes`` (rows) and ``axis`` when given."""
    out = [a.copy() for a in axes]
    return out if axis is None else [*out, np.asarray(axis, dtype=float) / np.linalg.norm(axis)]


def perpendicular_frame(d):
    """Two unit vectors completing the unit vector ``d (3,)`` to a right-handed frame."""
    a = np.eye(3)[np.argmin(np.abs(d))]
    e1 = np.cross(d, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(d, e1)


def about_axis(Q, x0, d):
    """Points ``(n, 3)`` about the axis through ``x0`` along the unit ``d``: axial positions ``t (n,)``,
    radial distances ``rho (n,)`` mm, unit radial directions ``(n, 3)`` and the frame ``(e1, e2)``."""
    v = Q - x0
    t = v @ d
    w = v - t[:, None] * d
    rho = np.sqrt(np.sum(w * w, axis=1))
    return t, rho, w / rho[:, None], perpendicular_frame(d)


def best_of_seeds(starts, iterate, sum_sq, kind: str, seed_iter: int, max_iter: int) -> tuple:
    """A few Gauss–Newton steps from each start, then the best (least ``sum_sq``) to convergence.

    ``iterate(params, n)`` returns ``(*params, converged)``. UnderConstrained if it does not converge."""
    trials = [iterate(p, seed_iter) for p in starts]
    *params, done = min(trials, key=lambda t: sum_sq(t[:-1]))
    if not done:
        *params, done = iterate(params, max_iter)
    if not done:
        raise UnderConstrained(f"the {kind} fit did not converge: the points do not determine a {kind}")
    return tuple(params)
