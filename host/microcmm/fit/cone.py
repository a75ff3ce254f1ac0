"""Cone: geometric fit of the orthogonal distance to the surface by Gauss–Newton (Shakarji 1998).

The cone is an axis point ``x0``, a unit direction ``d`` along which it widens, its half-angle
``psi`` (rad) and ``s``, the orthogonal distance from ``x0`` to the surface. A point at axial
position ``t = (p - x0)·d`` and radial distance ``rho`` lies ``e = rho cos(psi) - t sin(psi) - s``
off it (the NIST ATS parameterisation). Minimal parameters per step: shifts of ``x0`` along the
frame (e1, e2) perpendicular to the axis, tilts of the axis towards e1 and e2, ``psi`` and ``s``.
The axis point is kept at the centroid's foot on the axis, as NIST reports it.
"""

from __future__ import annotations

import numpy as np

from .cylinder import _seed as cylinder_seed
from .feature import (
    Fit,
    UnderConstrained,
    about_axis,
    as_points,
    best_of_seeds,
    normal_variance,
    parameter_covariance,
    principal_axes,
    seeds,
)

MAX_ITER = 200
SEED_ITER = 8


def _residuals(Q, x0, d, psi, s):
    """Orthogonal distances ``(n,)`` to the cone, their unit directions ``(n, 3)`` and the Jacobian ``(n, 6)``."""
    t, rho, u, (e1, e2) = about_axis(Q, x0, d)
    a1, a2 = u @ e1, u @ e2
    c, sn = np.cos(psi), np.sin(psi)
    e = rho * c - t * sn - s
    J = np.column_stack((-c * a1, -c * a2, -(c * t + sn * rho) * a1, -(c * t + sn * rho) * a2,
                         -rho * sn - t * c, -np.ones(len(Q))))
    normal = c * u - sn * d  # the surface normal, outwards
    return e, normal, J, (e1, e2)


def _seed(Q, d):
    """From the direction ``d``: the axis of the points' projection, then ``rho = b + t tan(psi)``."""
    x0, d, _ = cylinder_seed(Q, d)
    x0 = x0 - (x0 @ d) * d
    t, rho, _, _ = about_axis(Q, x0, d)
    m, b = np.polyfit(t, rho, 1)
    psi = np.arctan(m)
    return x0, d, psi, b * np.cos(psi)


def _iterate(Q, x0, d, psi, s, tol, max_iter):
    for _ in range(max_iter):
        e, _, J, (e1, e2) = _residuals(Q, x0, d, psi, s)
        step, *_ = np.linalg.lstsq(J, -e, rcond=None)
        x0 = x0 + step[0] * e1 + step[1] * e2
        d = d + step[2] * e1 + step[3] * e2
        d /= np.linalg.norm(d)
        shift = x0 @ d  # back to the origin's (the centroid's) foot: s follows along the surface
        x0 = x0 - shift * d
        psi += step[4]
        s += step[5] - shift * np.sin(psi)
        if np.max(np.abs(step)) <= tol * max(abs(s), 1.0):
            return x0, d, psi, s, True
    return x0, d, psi, s, False


def _sum_sq(Q, x0, d, psi, s):
    return float(np.sum(_residuals(Q, x0, d, psi, s)[0] ** 2))


def fit_cone(points, cov=None, tol: float = 1e-13, axis=None) -> Fit:
    """Cone through ``(n ≥ 6, 3)`` points: params ``point`` (the centroid's foot on the axis), unit
    ``direction`` (the cone widens along it), ``half_angle`` (rad), ``apex_angle_deg`` (the full
    angle), ``distance`` (orthogonal, ``point`` to the surface, mm), ``apex`` (3,) mm and
    ``radius`` at ``point`` (mm); residuals orthogonal (mm). ``axis (3,)``: a direction to start
    from besides the principal ones (the nominal's: two rings of points spread about as far along
    the axis as across it have no principal direction near the axis)."""
    P = as_points(points, 6, "cone")
    centroid, axes = principal_axes(P)
    Q = P - centroid
    x0, d, psi, s = best_of_seeds([_seed(Q, d0) for d0 in seeds(axes, axis)], lambda p, n: _iterate(Q, *p, tol, n),
                                  lambda p: _sum_sq(Q, *p), "cone", SEED_ITER, MAX_ITER)
    if not 0 < abs(psi) < np.pi / 2:
        raise UnderConstrained("the cone fit did not converge: the points do not determine a cone")
    if psi < 0:  # the same cone, widening the other way
        d, psi = -d, -psi
    e, normal, J, frame = _residuals(Q, x0, d, psi, s)
    C, cond = parameter_covariance(J, e, normal_variance(cov, normal))
    radius = s / np.cos(psi)
    point = x0 + centroid
    return Fit("cone", {"point": point, "direction": d, "half_angle": psi, "apex_angle_deg": np.degrees(2 * psi),
                        "distance": s, "radius": radius, "apex": point - radius / np.tan(psi) * d}, e, C,
               ("shift_e1", "shift_e2", "tilt_e1", "tilt_e2", "half_angle", "distance"), cond, len(P) - 6,
               {"frame": frame})
