"""Datums and datum reference frames (ISO 5459): what a geometric tolerance is measured from.

A datum is a feature named by a label (A, B, C); a tolerance names a datum system, one to three
labels in order of precedence. Each datum is associated to its feature's points, constrained by
the datums before it:

- a plane by ISO 5459's default, ``minimax`` (outside the material, the largest distance to the
  points the smallest): the outer face of the minimum zone for a primary; for a secondary the
  normal turns only about the primary's direction, keeping its nominal angle to it (the narrowest
  zone found over that turn); for a tertiary the normal is fixed by the two before it and the plane
  touches the material's outermost point. ``least-squares`` (the fit's plane) on request.
- a datum of size by ISO 5459's default too, ``minimax``: a hole's (``inside``) largest inscribed, a
  shaft's or a ball's smallest circumscribed cylinder, circle or sphere (:mod:`fit.envelope`); a
  secondary axis the primary orients (parallel to its direction) keeps that direction, and its
  envelope is then the circle of its points projected across it. ``least-squares`` on request.
- a cone's axis, a line, a point by least squares (their minimax association is not built); the
  report names the criterion used.

The frame is the rigid motion ``(R, t)`` that takes the datums' nominal loci onto the associated
ones: a program point ``p`` lies at ``R p + t`` on the machine. The primary's direction and the
first later direction not parallel to it fix the rotation (Gram–Schmidt, as the alignment does);
each datum then fixes the origin along the directions it constrains that are still free. What no
datum fixes is left free, and said: ``free_translations`` (rows, program coordinates) and
``free_rotation`` (the primary's nominal direction, when nothing clocks the frame about it). A
tolerance zone may float in what is free.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from ..fit import envelope
from ..fit import zone as zones
from ..fit.feature import perpendicular_frame
from .alignment import origin_rows, triad
from .kinds import KINDS

CRITERIA = ("minimax", "least-squares")
ROUND_MINIMAX = ("cylinder", "circle", "sphere")  # the datums of size a minimax envelope associates
DATUM_KINDS = ("plane", "cylinder", "circle", "cone", "line", "sphere", "point")
TURN_SEARCH_RAD = np.radians(10.0)  # a secondary plane's minimax normal is sought this far about its fit's


@dataclass
class Datum:
    label: str
    feature: str
    criterion: str  # "minimax" | "least-squares"
    line: int


@dataclass
class Frame:
    """A datum reference frame: program -> machine ``x = R p + t`` and what it leaves free."""

    R: np.ndarray  # (3, 3)
    t: np.ndarray  # (3,) mm
    free_translations: np.ndarray  # (k, 3) orthonormal program directions no datum fixes
    free_rotation: np.ndarray | None  # (3,) program direction the frame may turn about, or None
    notes: list[str]

    def to_program(self, P) -> np.ndarray:
        """Machine points ``(..., 3)`` mm in program coordinates through the frame."""
        return (np.asarray(P, dtype=float) - self.t) @ self.R

    def fixed(self, v) -> np.ndarray:
        """``v (..., 3)`` less its components along the free translations (the zone floats there)."""
        F = self.free_translations
        return np.asarray(v, dtype=float) - (np.asarray(v, dtype=float) @ F.T) @ F


def locus(kind: str, geom: dict) -> tuple[str, np.ndarray, np.ndarray | None]:
    """``(plane | line | point, point (3,) mm, direction (3,) or None)`` a datum of this kind gives;
    a circle is an axis (its centre and normal), as a datum of size is."""
    if kind == "circle":
        return "line", geom["centre"], geom.get("normal", geom.get("axis"))
    return KINDS[kind].datum(geom)


def nominal_locus(feature) -> tuple[str, np.ndarray, np.ndarray | None]:
    return locus(feature.kind, feature.nominal)


def _outward(n, nominal_n) -> np.ndarray:
    return n if n @ nominal_n >= 0 else -n


def _tangent(P, n) -> np.ndarray:
    """A point of the plane with outward normal ``n`` touching the outermost of ``P (m, 3)``."""
    c = P.mean(axis=0)
    return c + (float(np.max(P @ n)) - c @ n) * n


def turned(n0, axis, phi) -> np.ndarray:
    """``n0`` turned by ``phi`` rad (a scalar, or ``(k,)``: then ``(k, 3)``) about the unit ``axis``
    (Rodrigues)."""
    c, s = np.cos(phi)[..., None], np.sin(phi)[..., None]
    return n0 * c + np.cross(axis, n0) * s + axis * (axis @ n0) * (1 - c)


def narrowest_turn(widths, d0, axis) -> tuple[np.ndarray, float]:
    """The direction ``(3,)`` among ``d0`` turned about ``axis`` (within ±10°) where ``widths(D (k, 3))
    -> (k,)`` (mm, a zone's width for each direction) is least, and that width. A scan in 0.25° steps,
    then Brent's method within the best step's neighbours: a zone's width is a maximum of sinusoids
    in the turn, smooth between its breakpoints."""
    at = lambda phi: float(widths(turned(d0, axis, np.atleast_1d(phi)))[0])  # noqa: E731 - Brent's objective
    grid = np.linspace(-TURN_SEARCH_RAD, TURN_SEARCH_RAD, 81)
    w = widths(turned(d0, axis, grid))
    k = int(np.argmin(w))
    step = grid[1] - grid[0]
    best = minimize_scalar(at, bounds=(grid[k] - step, grid[k] + step), method="bounded", options={"xatol": 1e-12})
    phi = best.x if best.fun <= w[k] else grid[k]
    return turned(d0, axis, np.asarray(phi)), min(float(best.fun), float(w[k]))


def associate(datum: Datum, feature, result, R_so_far) -> tuple[str, np.ndarray, np.ndarray | None, str]:
    """The datum's associated locus on the machine ``(locus, point (3,), direction (3,) or None, note)``,
    constrained by the rotation the datums before it fixed (``R_so_far``: None for a primary, else
    ``(R, turn_free)``)."""
    kind, nom = feature.kind, feature.nominal
    fitted = locus(kind, result.fit.params)
    if datum.criterion == "minimax" and kind in ROUND_MINIMAX:
        return _round(datum, feature, result, fitted, R_so_far)
    if fitted[0] != "plane" or datum.criterion == "least-squares":
        d = fitted[2]
        if d is not None:
            d = _outward(d, nominal_locus(feature)[2])
        return fitted[0], fitted[1], d, f"{datum.label}: {feature.name}, least-squares {fitted[0]}"
    P, n_nom = result.points, nom["normal"]
    if R_so_far is None:
        n = _outward(zones.flatness(P).params["normal"], n_nom)
        how = "minimax (outer face of the minimum zone)"
    else:
        R, turn_free = R_so_far
        n0 = R @ n_nom
        if turn_free is not None and np.linalg.norm(np.cross(n0, turn_free)) > 1e-9:
            n0 = turned(n0, turn_free, np.asarray(_phase(_outward(fitted[2], n0), n0, turn_free)))
            n, _ = narrowest_turn(lambda D: np.ptp(P @ D.T, axis=0), n0, turn_free)
            how = "minimax, its normal turned only about the primary's"
        else:
            n = n0
            how = "minimax, its normal fixed by the datums before it"
    return "plane", _tangent(P, n), n, f"{datum.label}: {feature.name}, {how}"


def envelope_of(kind: str, points, point, direction, inside: bool, held: bool = False):
    """``(point (3,), direction (3,) or None, Envelope)``: the minimax circle (in the plane across
    ``direction``), cylinder or sphere of ``points (n, 3)`` mm, from a least-squares ``point`` and
    ``direction``; ``inside`` the largest inscribed, else the smallest circumscribed; ``held`` keeps a
    cylinder's ``direction`` (its envelope then the circle of its points projected across it)."""
    P = np.asarray(points, dtype=float)
    if kind == "sphere":
        e = envelope.round_envelope(P, point, inside)
        return e.params["centre"], None, e
    if kind == "circle" or held:
        E = np.vstack(perpendicular_frame(direction))
        e = envelope.round_envelope((P - point) @ E.T, np.zeros(2), inside)
        return point + e.params["centre"] @ E, direction, e
    e = envelope.cylinder_envelope(P, point, direction, inside)
    return e.params["point"], e.params["direction"], e


def _round(datum: Datum, feature, result, fitted, R_so_far) -> tuple[str, np.ndarray, np.ndarray | None, str]:
    """A datum of size by ISO 5459's minimax: a hole's largest inscribed, a shaft's or a ball's smallest
    circumscribed circle, cylinder or sphere. An axis the datums before it orient (parallel to the
    primary's direction, or with the whole rotation fixed) keeps that direction."""
    inside = bool(feature.nominal.get("inside", False))
    nominal_dir = nominal_locus(feature)[2]
    d, held = fitted[2], False
    if R_so_far is not None and nominal_dir is not None:
        R, turn_free = R_so_far
        d_fixed = R @ nominal_dir
        if turn_free is None or np.linalg.norm(np.cross(d_fixed, turn_free)) < 1e-9:
            d, held = d_fixed, True
    point, d, e = envelope_of(feature.kind, result.points, fitted[1], d, inside, held)
    how = f"{e.method} {feature.kind}, Ø {2 * e.radius:.4f} mm" + (", its axis held by the datums before it"
                                                                   if held else "")
    note = f"{datum.label}: {feature.name}, minimax ({how})"
    if feature.kind == "sphere":
        return "point", point, None, note
    return "line", point, _outward(d, nominal_dir), note


def _phase(d, n0, axis) -> float:
    """The turn (rad) about ``axis`` that brings ``n0`` nearest the fitted direction ``d``."""
    a = n0 - (n0 @ axis) * axis
    b = d - (d @ axis) * axis
    return float(np.arctan2(np.cross(a, b) @ axis, a @ b))


def frame(system: tuple[str, ...], datums: dict, features: dict, results: dict) -> Frame:
    """The datum reference frame of ``system`` (labels in precedence) from ``datums`` (label ->
    :class:`Datum`), the program's ``features`` (name -> Feature, nominals in program coordinates) and
    the measured ``results`` (name -> FeatureResult in the same coordinates)."""
    nominal = [nominal_locus(features[datums[lb].feature]) for lb in system]
    primary_dir = nominal[0][2]
    measured, notes = [], []
    R, turn_free, second = None, None, None
    for k, lb in enumerate(system):
        d = datums[lb]
        loc = associate(d, features[d.feature], results[d.feature], None if k == 0 else (R, turn_free))
        measured.append(loc)
        notes.append(loc[3])
        if k == 0:
            R = _rotation_onto(primary_dir, loc[2])
            turn_free = loc[2]
        elif turn_free is not None and loc[2] is not None and \
                np.linalg.norm(np.cross(nominal[k][2], primary_dir)) > 0.1:
            second = k
            R = triad(measured[0][2], loc[2]) @ triad(primary_dir, nominal[k][2]).T
            turn_free = None
    rows, rhs, fixed = [], [], np.zeros((0, 3))
    for (kind, q_nom, d_nom), (_, q, _, _) in zip(nominal, measured, strict=True):
        a = origin_rows(kind, d_nom, fixed)
        if len(a):
            fixed = np.vstack((fixed, a))
            rows.append(a)
            rhs.append(a @ (R.T @ q - q_nom))
    t = R @ (np.vstack(rows).T @ np.concatenate(rhs)) if rows else np.zeros(3)
    free = _complement(fixed)
    if second is None and len(system) > 1:
        notes.append("nothing clocks the frame about the primary: it may turn about it")
    return Frame(R, t, free, primary_dir if turn_free is not None else None, notes)


def _rotation_onto(a, b) -> np.ndarray:
    """The smallest rotation ``(3, 3)`` taking unit ``a`` onto unit ``b``."""
    v, c = np.cross(a, b), float(a @ b)
    if np.linalg.norm(v) < 1e-15:
        if c > 0:
            return np.eye(3)
        u = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        u /= np.linalg.norm(u)
        return 2 * np.outer(u, u) - np.eye(3)  # half a turn about a direction across a
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def _complement(rows) -> np.ndarray:
    """Orthonormal rows ``(3 - k, 3)`` spanning what ``rows (k, 3)`` (orthonormal) do not."""
    if len(rows) == 0:
        return np.eye(3)
    _, s, vt = np.linalg.svd(np.vstack((rows, np.zeros((3, 3)))))
    return vt[len(rows):]
