"""Minimum-zone (Chebyshev) form, as ISO 1101 defines form: the narrowest zone of the tolerance's own
shape that holds every point, beside least squares' max - min residual (always at least as wide).

- :func:`flatness` ``(n, 3)`` mm: two parallel planes. Exact: the zone is the width of the points'
  convex hull, which a vertex and a facet or two edges attain (the antipodal pairs); all are tried.
- :func:`straightness` ``(n, 2)`` mm, a line's points in its plane: two parallel lines. Exact: one
  side of the narrowest strip lies on an edge of the 2-D hull (rotating calipers).
- :func:`roundness` ``(n, 2)`` mm, a circle's points in its plane: two concentric circles. Not a linear
  programme: the radial deviations linearised about the centre make one (centre shift, inner and
  outer radius), solved and iterated from the least-squares centre until the centre moves less than
  1e-12 mm (the active set settles), then the zone evaluated exactly about that centre
  (:func:`chebyshev`, with a trust region). :func:`sphericity` (a sphere's form: two concentric
  spheres), :func:`cylindricity` (two coaxial cylinders: the axis's shift and tilt) and
  :func:`conicity` (two coaxial cones of one angle: the axis's shift and tilt, the angle) the same way.

Each returns a :class:`Zone`: its width (mm), the zone's geometry, and ``contacts``: the indices of
the points on its boundaries, which define it (a flatness zone has 4 or more, a roundness zone 4 or more
alternating between the circles).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import ConvexHull, QhullError

CONTACT_TOL = 1e-9  # mm: a point this close to a boundary touches it
ROUNDNESS_ITERATIONS = 60
FORM_GAIN_MM = 1e-10  # a form's zone is final once its linearised programme gains less (0.1 nm)


@dataclass
class Zone:
    width: float  # mm
    method: str  # "minimum zone"
    params: dict = field(default_factory=dict)  # the zone: normal and point, direction, or centre and radii (mm)
    contacts: tuple = ()  # indices of the points on the zone's boundaries


def _hull(points: np.ndarray):
    """The convex hull, or None where the points span less than the hull's dimension (a zone of 0)."""
    try:
        return ConvexHull(points)
    except (QhullError, ValueError):
        return None


def _zone(values: np.ndarray, params: dict) -> Zone:
    """The zone of the points' ``values`` (mm: signed distances, or radii) between their extremes; its
    contacts the points at either extreme."""
    lo, hi = float(values.min()), float(values.max())
    tol = CONTACT_TOL * max(1.0, float(np.max(np.abs(values))))
    contacts = tuple(int(i) for i in np.flatnonzero((values <= lo + tol) | (values >= hi - tol)))
    return Zone(hi - lo, "minimum zone", params, contacts)


def flatness(points) -> Zone:
    """Two parallel planes nearest each other holding ``points (n ≥ 3, 3)`` mm; params ``normal``, and
    ``point`` (on the zone's middle plane)."""
    P = np.asarray(points, dtype=float)
    c = P.mean(axis=0)
    hull = _hull(P - c)
    if hull is None:  # coplanar to the hull's precision: no thickness to find
        n = np.linalg.svd(P - c)[2][-1]
        d = (P - c) @ n
        return _zone(d, {"normal": n, "point": c})
    V = hull.points[hull.vertices]
    # a vertex against a facet: the facet's plane and the farthest vertex behind it
    eq = hull.equations  # (f, 4): unit outward normal, offset; n·x + offset ≤ 0 inside
    depth = -(V @ eq[:, :3].T + eq[:, 3])  # (v, f) ≥ 0
    k = int(np.argmin(depth.max(axis=0)))
    best_w, best_n = float(depth[:, k].max()), eq[k, :3]
    # two edges: the planes through each, normal to both, must both support the hull
    w, n = _edge_pairs(hull, V)
    if n is not None and w < best_w:
        best_w, best_n = w, n
    d = (P - c) @ best_n
    return _zone(d, {"normal": best_n, "point": c + best_n * 0.5 * (d.max() + d.min())})


def _edge_pairs(hull, V: np.ndarray) -> tuple[float, np.ndarray | None]:
    """The narrowest width (mm) and its normal among pairs of hull edges whose two planes, normal to
    both edges, support the hull on opposite sides (inf, None if none does)."""
    idx = {int(v): k for k, v in enumerate(hull.vertices)}
    edges = {tuple(sorted((idx[int(s[i])], idx[int(s[(i + 1) % 3])]))) for s in hull.simplices for i in range(3)}
    E = np.array(sorted(edges))
    a, d = V[E[:, 0]], V[E[:, 1]] - V[E[:, 0]]
    best_w, best_n = np.inf, None
    scale = float(np.max(np.abs(V)))
    tol = 1e-12 * scale

    def at(p, side):
        return np.abs(p - side) <= tol

    for i in range(len(E)):  # one edge against all others, vectorised
        n = np.cross(d[i], d)  # (e, 3)
        norm = np.linalg.norm(n, axis=1)
        ok = norm > 1e-12 * scale * scale
        if not ok.any():
            continue
        n = n[ok] / norm[ok, None]
        proj = V @ n.T  # (v, e')
        lo, hi = proj.min(axis=0), proj.max(axis=0)
        p_i, p_j = np.einsum("k,ek->e", a[i], n), np.einsum("ek,ek->e", a[ok], n)
        valid = (at(p_i, lo) & at(p_j, hi)) | (at(p_i, hi) & at(p_j, lo))
        if valid.any():
            width = np.where(valid, hi - lo, np.inf)
            k = int(np.argmin(width))
            if width[k] < best_w:
                best_w, best_n = float(width[k]), n[k]
    return best_w, best_n


def straightness(points) -> Zone:
    """Two parallel lines nearest each other holding ``points (n ≥ 2, 2)`` mm (a line's points in
    its plane); params ``direction`` (unit, 2-D) and ``point`` (on the middle line)."""
    Q = np.asarray(points, dtype=float)
    c = Q.mean(axis=0)
    hull = _hull(Q - c)
    if hull is None:  # collinear
        u = np.linalg.svd(Q - c)[2][0]
        m = np.array([-u[1], u[0]])
        d = (Q - c) @ m
        return _zone(d, {"direction": u, "point": c})
    V = hull.points[hull.vertices]
    best = (np.inf, None)
    for i in range(len(V)):  # each hull edge as one side of the strip
        e = V[(i + 1) % len(V)] - V[i]
        m = np.array([-e[1], e[0]]) / np.linalg.norm(e)
        w = float(np.ptp(V @ m))
        if w < best[0]:
            best = (w, m)
    m = best[1]
    d = (Q - c) @ m
    return _zone(d, {"direction": np.array([m[1], -m[0]]), "point": c + m * 0.5 * (d.max() + d.min())})


SENSES = {"range": ([-1.0, 1.0], np.ptp), "upper": ([0.0, 1.0], np.max), "lower": ([-1.0, 0.0], lambda r: -np.min(r))}


def chebyshev(residuals, x0, step: float, iterations: int = ROUNDNESS_ITERATIONS, sense: str = "range",
              gain_mm: float = -1.0):
    """The parameters ``x`` (p,) that make the range of ``residuals(x) -> (r (n,), J (n, p))`` least
    (``sense`` "range"; "upper": the largest residual least, a circumscribed envelope; "lower": the
    smallest residual largest, an inscribed one): the bounds linearised about ``x`` are a linear
    programme (shift δ, lower and upper bound; HiGHS), solved, and iterated from ``x0`` until the
    shift is below 1e-12 of ``step`` (mm: how far the parameters may move in one step at first), or
    (``gain_mm`` ≥ 0) once the programme itself gains no more than ``gain_mm`` (the point is
    stationary to that); a step that does not improve the true objective is halved (a trust region),
    so the iteration settles on the active set. A form's zone stops at :data:`FORM_GAIN_MM`: halving
    the region on to 1e-12 of it cost some 40 programmes a sphere's zone, for gains below what HiGHS
    resolves; an envelope or a datum's iterates to the end (the tests prove its balance to 1e-9)."""
    from scipy.optimize import linprog

    weights, objective = SENSES[sense]
    x = np.asarray(x0, dtype=float)
    r, J = residuals(x)
    value, bound = float(objective(r)), step
    for _ in range(iterations):
        n, q = J.shape
        ones, zeros = np.ones(n), np.zeros(n)
        # variables (δ, lo, hi): r + Jδ ≥ lo and r + Jδ ≤ hi
        A = np.vstack([np.column_stack([-J, ones, zeros]), np.column_stack([J, zeros, -ones])])
        sol = linprog(np.r_[np.zeros(q), weights], A_ub=A, b_ub=np.r_[r, -r],
                      bounds=[(-bound, bound)] * q + [(None, None)] * 2, method="highs")
        if not sol.success:
            raise ArithmeticError(f"minimum zone: the linearised programme failed ({sol.message})")
        if value - sol.fun <= gain_mm:  # the linearised programme gains (almost) nothing: stationary
            break
        dx = sol.x[:q]
        r_new, J_new = residuals(x + dx)
        # strictly better: where the bounds are flat to first order in some direction (two opposite
        # contacts), the programme's step runs to the trust region's edge there, and only a step that
        # gains more than that costs at second order may be taken
        if float(objective(r_new)) < value:
            x, r, J, value = x + dx, r_new, J_new, float(objective(r_new))
            if np.linalg.norm(dx) < 1e-12 * step:
                break
        else:
            bound /= 2
            if bound < 1e-12 * step:
                break
    return x


def roundness(points, centre=None) -> Zone:
    """Two concentric circles nearest each other holding ``points (n ≥ 4, 2)`` mm (a circle's points in
    its plane), from ``centre`` (2,) (default: the points' least-squares circle); params ``centre``,
    ``r_inner``, ``r_outer`` (mm)."""
    Q = np.asarray(points, dtype=float)
    c0 = _ls_centre(Q) if centre is None else np.asarray(centre, dtype=float)
    c = chebyshev(lambda c: _radial(Q, c), c0, float(np.max(np.linalg.norm(Q - c0, axis=1))), gain_mm=FORM_GAIN_MM)
    r = np.linalg.norm(Q - c, axis=1)
    return _zone(r, {"centre": c, "r_inner": float(r.min()), "r_outer": float(r.max())})


def sphericity(points, centre) -> Zone:
    """Two concentric spheres nearest each other holding ``points (n ≥ 5, 3)`` mm (a sphere's form by
    the minimum zone), from ``centre`` (3,) (its least-squares one); params as :func:`roundness`'s."""
    P = np.asarray(points, dtype=float)
    c0 = np.asarray(centre, dtype=float)
    c = chebyshev(lambda c: _radial(P, c), c0, float(np.max(np.linalg.norm(P - c0, axis=1))), gain_mm=FORM_GAIN_MM)
    r = np.linalg.norm(P - c, axis=1)
    return _zone(r, {"centre": c, "r_inner": float(r.min()), "r_outer": float(r.max())})


def _radial(P, c) -> tuple[np.ndarray, np.ndarray]:
    """Distances ``(n,)`` of ``P (n, d)`` from ``c (d,)`` and their derivatives by ``c`` ``(n, d)``."""
    v = P - c
    r = np.linalg.norm(v, axis=1)
    return r, -v / r[:, None]


def _coaxial(P, point, direction):
    """The radial distances of ``P (n, 3)`` from an axis moved from ``point``, ``direction`` by ``x`` =
    (a, b) across itself and (α, β) of tilt per mm along it, in the frame of its start: ``(axis(x) ->
    (point, direction), residuals(x) -> (r (n,), J (n, 4)))``; the derivatives are −u·e and −s u·e (u the
    radial unit vector, s the point's place along the axis)."""
    from .feature import perpendicular_frame

    p0, d0 = np.asarray(point, dtype=float), np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    e1, e2 = perpendicular_frame(d0)

    def axis(x):
        d = d0 + x[2] * e1 + x[3] * e2
        return p0 + x[0] * e1 + x[1] * e2, d / np.linalg.norm(d)

    def residuals(x):
        p, d = axis(x)
        v = P - p
        s = v @ d
        w = v - s[:, None] * d
        r = np.linalg.norm(w, axis=1)
        u = w / r[:, None]
        return r, -np.column_stack([u @ e1, u @ e2, s * (u @ e1), s * (u @ e2)])

    return axis, residuals


def cylindricity(points, point, direction) -> Zone:
    """Two coaxial cylinders nearest each other holding ``points (n ≥ 6, 3)`` mm, from the axis
    ``point``, ``direction`` (the least-squares cylinder's); params ``point``, ``direction``,
    ``r_inner``, ``r_outer``: the axis moves and tilts (:func:`_coaxial`)."""
    P = np.asarray(points, dtype=float)
    axis, residuals = _coaxial(P, point, direction)
    x = chebyshev(residuals, np.zeros(4), float(np.max(np.linalg.norm(P - np.asarray(point, dtype=float), axis=1))),
                  gain_mm=FORM_GAIN_MM)
    p, d = axis(x)
    r = residuals(x)[0]
    return _zone(r, {"point": p, "direction": d, "r_inner": float(r.min()), "r_outer": float(r.max())})


def conicity(points, apex, direction, half_angle) -> Zone:
    """Two coaxial cones of one angle, offset along their normals, nearest each other holding ``points
    (n ≥ 7, 3)`` mm (a cone's form by the minimum zone), from the least-squares cone's ``apex``,
    ``direction`` (widening) and ``half_angle`` (rad); params ``apex``, ``direction``, ``half_angle``,
    ``e_inner``, ``e_outer`` (the zone's normal offsets from that cone, mm). The axis moves across itself
    at the apex and tilts, the angle opens: five parameters (the apex along the axis is the offset,
    which the zone's width does not see); the normal distances' derivatives by central differences."""
    from .feature import perpendicular_frame

    P = np.asarray(points, dtype=float)
    a0, d0 = np.asarray(apex, dtype=float), np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    e1, e2 = perpendicular_frame(d0)
    size = float(np.max(np.linalg.norm(P - a0, axis=1)))

    def cone(x):  # x: apex shift (mm), tilt (mm at ``size``), the angle's opening (mm at ``size``)
        d = d0 + (x[2] * e1 + x[3] * e2) / size
        return a0 + x[0] * e1 + x[1] * e2, d / np.linalg.norm(d), half_angle + x[4] / size

    def normal_distance(x):
        a, d, t = cone(x)
        v = P - a
        s = v @ d
        return np.linalg.norm(v - s[:, None] * d, axis=1) * np.cos(t) - s * np.sin(t)

    def residuals(x, h=1e-7):
        J = np.column_stack([(normal_distance(x + h * k) - normal_distance(x - h * k)) / (2 * h) for k in np.eye(5)])
        return normal_distance(x), J

    x = chebyshev(residuals, np.zeros(5), 0.1 * size, gain_mm=FORM_GAIN_MM)
    a, d, t = cone(x)
    e = normal_distance(x)
    return _zone(e, {"apex": a, "direction": d, "half_angle": float(t), "e_inner": float(e.min()),
                     "e_outer": float(e.max())})


def _ls_centre(Q: np.ndarray) -> np.ndarray:
    """The algebraic (Kåsa) circle's centre: a start near the minimum zone's for a round feature."""
    A = np.column_stack([2 * Q, np.ones(len(Q))])
    sol, *_ = np.linalg.lstsq(A, np.sum(Q * Q, axis=1), rcond=None)
    return sol[:2]
