"""Minimax association of round features (ISO 5459's default for a datum of size, ISO 14405's GX/GN
sizes): the largest circle, cylinder or sphere inscribed in a hole's points, the smallest one
circumscribed about a shaft's or a ball's.

Each is a Chebyshev problem in the feature's location (a centre; an axis's shift and tilt), the
points' radial distances linearised about it: the inscribed envelope makes the smallest of them
largest, the circumscribed one the largest smallest (:func:`zone.chebyshev`'s ``lower`` and
``upper`` senses), iterated from the least-squares feature to its active set. The contacts —
the points on the envelope, 3 or more for a circle, 4 or more for a sphere or a cylinder in general
position — define it. An inscribed envelope exists only where the points enclose it: points on an
arc of less than a half turn let it grow without bound, and that is refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .zone import CONTACT_TOL, _coaxial, _radial, chebyshev

INSCRIBED, CIRCUMSCRIBED = "maximum inscribed", "minimum circumscribed"


@dataclass
class Envelope:
    method: str  # INSCRIBED | CIRCUMSCRIBED
    radius: float  # mm
    params: dict  # ``centre`` (a circle's (2,) in its plane, a sphere's (3,)), or ``point`` and ``direction``
    contacts: tuple  # indices of the points on the envelope


def _envelope(r: np.ndarray, inside: bool, params: dict, size: float) -> Envelope:
    radius = float(r.min() if inside else r.max())  # the envelope's: no point inside a hole's, none outside
    if inside and radius > 10.0 * size:
        raise ArithmeticError("the points do not enclose an inscribed envelope (an arc of less than a half "
                              "turn): no maximum inscribed feature")
    tol = CONTACT_TOL * max(1.0, radius)
    contacts = tuple(int(i) for i in np.flatnonzero(np.abs(r - radius) <= tol))
    return Envelope(INSCRIBED if inside else CIRCUMSCRIBED, radius, params, contacts)


def _sense(inside: bool) -> str:
    return "lower" if inside else "upper"


def round_envelope(points, centre, inside: bool) -> Envelope:
    """The inscribed (``inside``: a hole) or circumscribed circle of ``points (n ≥ 3, 2)`` mm in their
    plane, or sphere of ``points (n ≥ 4, 3)``, from the least-squares ``centre``; params ``centre``."""
    Q = np.asarray(points, dtype=float)
    c0 = np.asarray(centre, dtype=float)
    size = float(np.max(np.linalg.norm(Q - c0, axis=1)))
    c = chebyshev(lambda c: _radial(Q, c), c0, size, sense=_sense(inside))
    e = _envelope(np.linalg.norm(Q - c, axis=1), inside, {"centre": c}, size)
    exact = _circumcentre(Q[list(e.contacts)], c, e.radius)
    if exact is not None:
        r = np.linalg.norm(Q - exact, axis=1)
        if (r.min() >= e.radius - 1e-12) if inside else (r.max() <= e.radius + 1e-12):  # no worse: it holds
            return _envelope(r, inside, {"centre": exact}, size)
    return e


def _circumcentre(C: np.ndarray, c: np.ndarray, radius: float):
    """The point equidistant from the contacts ``C (k ≤ d + 1, d)`` in their affine hull (where the
    optimality condition puts the centre: a weighted mean of its contacts), or None where they do not
    fix one. The iteration settles the radius to rounding but may leave the centre a few 1e-7 mm along
    a direction the bounds are flat in (two opposite contacts); this is the exact centre."""
    if not 2 <= len(C) <= C.shape[1] + 1:
        return None
    E = C[1:] - C[0]  # (k-1, d): the hull's directions
    A = 2 * E @ E.T
    if np.linalg.matrix_rank(A) < len(E):
        return None
    a = np.linalg.solve(A, np.sum(E * E, axis=1))
    centre = C[0] + a @ E
    return centre if np.linalg.norm(centre - c) < 1e-6 * max(1.0, radius) else None


def cylinder_envelope(points, point, direction, inside: bool) -> Envelope:
    """The inscribed (``inside``: a bore) or circumscribed cylinder of ``points (n ≥ 5, 3)`` mm, from the
    least-squares axis ``point``, ``direction``; params ``point``, ``direction`` (unit)."""
    P = np.asarray(points, dtype=float)
    size = float(np.max(np.linalg.norm(P - np.asarray(point, dtype=float), axis=1)))
    axis, residuals = _coaxial(P, point, direction)
    x = chebyshev(residuals, np.zeros(4), size, sense=_sense(inside))
    p, d = axis(x)
    return _envelope(residuals(x)[0], inside, {"point": p, "direction": d}, size)
