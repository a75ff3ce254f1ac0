"""Geometric tolerances to a datum system (ISO 1101): orientation, location and profile.

A tolerance is a zone of width ``zone_mm`` (a Ø where ``diameter``), about the feature's nominal
placed by its datum reference frame (:mod:`datums`); its value is the narrowest such zone that holds
the toleranced element, floating in whatever the frame leaves free:

- the element: a plane's points; an axis (a cylinder's, a cone's, a line's) as its least-squares
  line between the extreme projections of its points (the ends a CMM reports); a centre (a sphere's,
  a circle's, a point's) for location.
- **orientation** (parallelism 0°, perpendicularity 90°, angularity otherwise: the angle between the
  nominal element and the primary datum decides which, and a name that does not match is refused):
  the zone keeps its nominal orientation in the frame. A plane: two planes along its nominal normal;
  an axis: a Ø cylinder along its nominal direction, or two planes whose normal is the primary's
  direction made square to the axis.
- **position**: the zone also sits at the nominal location (the basic dimensions are the nominals in
  the frame, as a CAD model gives them). A centre: Ø (a circle's in its plane, a sphere's and a
  point's in space: SØ); an axis: a Ø cylinder about the nominal axis, both ends inside; a plane: two
  planes about its nominal. MMC or LMC adds the bonus of the feature's size departure from its
  maximum (least) material size, by its least-squares diameter and its diameter tolerance.
- **coaxiality** (an axis) and **concentricity** (a centre): position to the primary datum's axis,
  the nominal required coaxial with it.
- **symmetry** (ISO 1101 18.13): the derived median surface of two opposite planes (a slot's or a
  tab's faces, stated as their constructed mid-plane) between two planes symmetric about the primary
  datum's median plane or plane, the nominal required on it. The median points: each face's points
  and their counterparts on the other face's least-squares plane, along the nominal normal, halved.
- **profile of a surface**: twice the largest distance of the points from the nominal surface in
  the frame (an equal-bilateral zone), the frame's free motions held at the nominal.

Each value carries U (k = 2) by the points' covariances through everything it depends on, the
datums' points too (:func:`run.point_u95`), and a one-sided verdict: pass when value + U is within
the zone, fail when value − U is outside it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import datums as dat
from .kinds import KINDS
from .results import Row

ORIENTATION = ("parallelism", "perpendicularity", "angularity")
LOCATION = ("position", "coaxiality", "concentricity", "symmetry")
CHARACTERISTICS = (*ORIENTATION, *LOCATION, "profile")
PROFILE_KINDS = ("plane", "sphere", "cylinder", "cone", "circle")
MATERIAL = ("RFS", "MMC", "LMC")
AXIS_KINDS = ("cylinder", "cone", "line")
CENTRE_KINDS = ("sphere", "circle", "point")
ANGLE_TOL_DEG = 1e-6


@dataclass
class Tolerance:
    characteristic: str
    feature: str
    datums: tuple  # labels, in order of precedence
    zone_mm: float
    diameter: bool
    material: str  # RFS | MMC | LMC
    line: int

    @property
    def label(self) -> str:
        """The row's characteristic: ``position A|B|C`` (a feature may have several to other datums)."""
        return f"{self.characteristic} {'|'.join(self.datums)}".rstrip()


class ToleranceError(ValueError):
    """A tolerance its feature or datums cannot have: ``field`` (of the tolerance) and ``reason``."""

    def __init__(self, field: str, reason: str):
        self.field, self.reason = field, reason
        super().__init__(f"{field}: {reason}")


def default_diameter(char: str, feature, features: dict, datums: dict, labels) -> bool:
    """Whether a zone is a Ø when the program does not say: the location of an axis or a centre, and
    the orientation of an axis along its primary datum's direction (two planes cannot hold it there)."""
    if char in LOCATION:
        return feature.kind in CENTRE_KINDS + AXIS_KINDS
    if char in ORIENTATION and feature.kind in AXIS_KINDS and labels and labels[0] in datums:
        primary = dat.nominal_locus(features[datums[labels[0]].feature])[2]
        a = dat.nominal_locus(feature)[2]
        return primary is not None and float(np.linalg.norm(np.cross(primary, a))) < 1e-6 * np.linalg.norm(a)
    return False


def check(tol: Tolerance, features: dict, datums: dict) -> None:
    """Refuse (:class:`ToleranceError`) a tolerance its feature's kind, its nominal or its datums cannot
    have: the one check a TOML program and a DMIS program both pass through."""
    f = features[tol.feature]
    if not tol.datums:
        if tol.characteristic != "profile":
            raise ToleranceError("datums", f"{tol.characteristic} is to a datum system: name one to three datums "
                                           "(only a profile may have none: its zone then floats)")
        _check_profile(f)
        return
    for lb in tol.datums:
        if lb not in datums:
            raise ToleranceError("datums", f"no datum '{lb}' (defined: {', '.join(datums) or 'none'})")
        if datums[lb].feature == tol.feature:
            raise ToleranceError("datums", f"datum '{lb}' is '{tol.feature}' itself")
    if len(set(tol.datums)) != len(tol.datums):
        raise ToleranceError("datums", "a datum appears twice")
    datum_feature = features[datums[tol.datums[0]].feature]
    primary = dat.nominal_locus(datum_feature)
    if primary[2] is None:
        raise ToleranceError("datums", f"the primary datum '{tol.datums[0]}' must give a direction (a plane or "
                                       f"an axis), not a {primary[0]}")
    _check_material(tol, f)
    if tol.characteristic == "symmetry":
        _check_symmetry(f, datum_feature, primary)
        return
    if not len(f.points) and not (tol.characteristic in ("position", "concentricity") and f.kind == "point"):
        raise ToleranceError("feature", f"'{f.name}' is constructed: it has no points for a zone to hold (a "
                                        "constructed point has a position; a constructed line or plane is a datum)")
    if tol.characteristic in ORIENTATION:
        _check_orientation(tol, f, primary)
    elif tol.characteristic == "position":
        if f.kind == "plane" and tol.diameter:
            raise ToleranceError("diameter", "a plane's position zone is two planes, not a Ø")
        if f.kind not in ("plane", *AXIS_KINDS, *CENTRE_KINDS):
            raise ToleranceError("feature", f"a {f.kind} has no position")
    elif tol.characteristic in ("coaxiality", "concentricity"):
        _check_coaxial(tol, f, datum_feature, primary)
    elif tol.characteristic == "profile":
        _check_profile(f)


def _check_profile(f) -> None:
    if f.kind not in PROFILE_KINDS:
        raise ToleranceError("feature", f"a profile of a surface is of a plane, sphere, cylinder, cone or circle, "
                                        f"not a {f.kind}")


def _check_material(tol: Tolerance, f) -> None:
    if tol.material not in MATERIAL:
        raise ToleranceError("material", f"must be one of {', '.join(MATERIAL)}, got {tol.material!r}")
    if tol.material == "RFS":
        return
    if tol.characteristic != "position" or f.kind not in ("circle", "cylinder", "sphere"):
        raise ToleranceError("material", f"{tol.material} applies to the position of a feature of size (a circle, "
                                         "a cylinder, a sphere)")
    if "diameter" not in f.tolerances:
        raise ToleranceError("material", f"{tol.material} needs the size limits of '{f.name}': its "
                                         "tolerance_mm.diameter")


def _check_orientation(tol: Tolerance, f, primary) -> None:
    if f.kind not in ("plane", *AXIS_KINDS):
        raise ToleranceError("feature", f"{tol.characteristic} is of a plane or an axis (a cylinder, a cone, a "
                                        f"line), not a {f.kind}")
    angle = element_angle_deg(f.kind, f.nominal, primary)
    if orientation_name(angle) != tol.characteristic:
        raise ToleranceError("characteristic", f"'{f.name}' stands at {angle:.6g}° to its primary datum nominally: "
                                               f"that is {orientation_name(angle)}, not {tol.characteristic}")
    if f.kind == "plane" and tol.diameter:
        raise ToleranceError("diameter", "a plane's orientation zone is two planes, not a Ø")
    if f.kind != "plane" and not tol.diameter:
        a = dat.nominal_locus(f)[2]
        if np.linalg.norm(np.cross(primary[2], a)) < 1e-6:
            raise ToleranceError("diameter", "an axis along its primary datum's direction needs a Ø zone "
                                             "(diameter = true)")


def _check_coaxial(tol: Tolerance, f, datum_feature, primary) -> None:
    want = AXIS_KINDS if tol.characteristic == "coaxiality" else CENTRE_KINDS
    if f.kind not in want:
        raise ToleranceError("feature", f"{tol.characteristic} is of a {' or '.join(want)}, not a {f.kind}")
    if primary[0] != "line":
        raise ToleranceError("datums", f"{tol.characteristic} is to a datum axis (a cylinder, a circle), not a "
                                       f"{primary[0]}")
    q, a = primary[1], primary[2] / np.linalg.norm(primary[2])
    loc = dat.nominal_locus(f)
    off = loc[1] - q - ((loc[1] - q) @ a) * a
    if np.linalg.norm(off) > 1e-9 or (f.kind in AXIS_KINDS and np.linalg.norm(np.cross(loc[2], a)) > 1e-9):
        raise ToleranceError("feature", f"'{f.name}' is not nominally coaxial with datum '{datum_feature.name}'")


def _check_symmetry(f, datum_feature, primary) -> None:
    if getattr(f, "how", "") != "midplane":
        raise ToleranceError("feature", f"symmetry is of a median plane: '{f.name}' must be the constructed "
                                        "mid-plane of two opposite planes (how = \"midplane\"), not a "
                                        f"{'constructed ' if not len(f.points) else ''}{f.kind}")
    if primary[0] != "plane":
        raise ToleranceError("datums", f"symmetry is to a datum plane or median plane, not a {primary[0]}")
    n, d = f.nominal["normal"], primary[2] / np.linalg.norm(primary[2])
    if np.linalg.norm(np.cross(n, d)) > 1e-9 or abs((f.nominal["point"] - primary[1]) @ d) > 1e-9:
        raise ToleranceError("feature", f"'{f.name}' is not nominally on datum '{datum_feature.name}''s median plane")


def median_points(feature, by_name: dict) -> np.ndarray:
    """``(n_a + n_b, 3)`` mm: the derived median surface of a mid-plane's two faces (its parents' results
    in ``by_name``), each face's points paired with their crossing of the other face's fitted plane
    along the mid-plane's nominal normal."""
    n, faces = feature.nominal["normal"], [by_name[p] for p in feature.parents]
    out = []
    for this, other in (faces, faces[::-1]):
        q, m = other.fit.params["point"], other.fit.params["normal"]
        s = ((q - this.points) @ m) / (n @ m)
        out.append(this.points + 0.5 * s[:, None] * n)
    return np.vstack(out)


def element_angle_deg(kind: str, nominal: dict, datum_locus: tuple) -> float:
    """The nominal angle (deg, 0…90) between the toleranced element and the primary datum: planes by
    their normals, axes by their directions, a plane and an axis by 90° less the normal's angle."""
    _, _, d = dat.locus(kind, nominal)
    dk, _, dd = datum_locus
    c = abs(float(d @ dd)) / np.linalg.norm(d) / np.linalg.norm(dd)
    between = np.degrees(np.arccos(np.clip(c, 0.0, 1.0)))
    element_is_plane = kind == "plane"
    return float(between if element_is_plane == (dk == "plane") else 90.0 - between)


def orientation_name(angle_deg: float) -> str:
    return ("parallelism" if angle_deg < ANGLE_TOL_DEG else "perpendicularity" if angle_deg > 90 - ANGLE_TOL_DEG
            else "angularity")


def axis_ends(result) -> np.ndarray:
    """``(2, 3)`` mm: the fitted axis between the extreme projections of the feature's points."""
    p, d = result.fit.params["point"], result.fit.params["direction"]
    s = (result.points - p) @ d
    return p + np.outer([s.min(), s.max()], d)


def _square(v, u) -> np.ndarray:
    """``v (..., 3)`` less its component along the unit ``u``."""
    return v - (v @ u)[..., None] * u


def orientation(tol: Tolerance, feature, result, frame: dat.Frame, primary_dir) -> tuple[float, str]:
    """The orientation zone's value (mm) and how it was found."""
    if feature.kind == "plane":
        X, d = frame.to_program(result.points), feature.nominal["normal"]
        return _planes(X, d, frame), "two planes at the nominal orientation"
    E = frame.to_program(axis_ends(result))
    a = dat.locus(feature.kind, feature.nominal)[2]
    a = a / np.linalg.norm(a)
    if tol.diameter:
        return _cylinder(E, a, frame), "a Ø cylinder at the nominal direction, the axis's ends inside"
    n = _square(primary_dir, a)
    return _planes(E, n / np.linalg.norm(n), frame), "two planes square to the primary's direction"


def _planes(X, n, frame: dat.Frame) -> float:
    """Width (mm) of the two planes of normal ``n`` holding ``X (m, 3)``."""
    return _narrowest(lambda D: np.ptp(X @ D.T, axis=0), n, frame)


def _cylinder(E, a, frame: dat.Frame) -> float:
    """Ø (mm) of the cylinder along ``a`` holding the two ends ``E (2, 3)``: their distance across it."""
    v = E[1] - E[0]
    return _narrowest(lambda D: np.linalg.norm(v - (D @ v)[:, None] * D, axis=-1), a, frame)


def _narrowest(widths, d, frame: dat.Frame) -> float:
    """``widths(d)`` (mm), or their least over the turns about the frame's free axis where it has one."""
    w = frame.free_rotation
    if w is not None and np.linalg.norm(np.cross(d, w)) > 1e-9:
        return dat.narrowest_turn(widths, d, w)[1]
    return float(widths(d[None])[0])


def location(tol: Tolerance, feature, result, frame: dat.Frame, reference=None) -> tuple[float, str]:
    """The position zone's value (mm) about the nominal (``reference``: the datum axis's nominal
    ``(point, direction)`` instead, for coaxiality and concentricity) and how it was found."""
    nom = feature.nominal
    if feature.kind == "plane":  # (a symmetry's median points stand in result.points)
        e = (frame.to_program(result.points) - nom["point"]) @ nom["normal"]
        if np.linalg.norm(frame.fixed(nom["normal"])) < 1e-9:  # free along its normal: the zone floats
            return float(np.ptp(e)), "two planes, floating along the normal (no datum fixes it)"
        return 2 * float(np.max(np.abs(e))), "two planes about the nominal"
    if feature.kind in AXIS_KINDS:
        q, a = reference if reference is not None else dat.locus(feature.kind, nom)[1:]
        a = a / np.linalg.norm(a)
        dev = frame.fixed(_square(frame.to_program(axis_ends(result)) - q, a))
        return 2 * float(np.max(np.linalg.norm(dev, axis=-1))), "a Ø cylinder about the true axis, both ends inside"
    c = frame.to_program(dat.locus(feature.kind, result.fit.params)[1])
    if reference is not None:
        q, a = reference
        dev = _square(c - q, a / np.linalg.norm(a))
    else:
        dev = c - dat.locus(feature.kind, nom)[1]
        if feature.kind == "circle":
            dev = _square(dev, nom["axis"] if "axis" in nom else nom["normal"])
    return 2 * float(np.linalg.norm(frame.fixed(dev))), "Ø about the true position" if feature.kind == "circle" \
        else "SØ about the true position"


SYMBOLS = {"parallelism": "∥", "perpendicularity": "⟂", "angularity": "∠", "position": "⌖", "coaxiality": "◎",
           "concentricity": "◎", "symmetry": "⌯", "profile": "⌓"}
MATERIAL_SYMBOLS = {"MMC": " Ⓜ", "LMC": " Ⓛ", "RFS": ""}


def frame_text(tol: Tolerance, kind: str) -> str:
    """The tolerance as a drawing's feature control frame writes it: ``⌖ Ø0.05 Ⓜ A B C``; a sphere's
    or a point's position zone is SØ."""
    sign = ("SØ" if kind in ("sphere", "point") and tol.characteristic == "position" else "Ø") if tol.diameter else ""
    return f"{SYMBOLS[tol.characteristic]} {sign}{tol.zone_mm:g}{MATERIAL_SYMBOLS[tol.material]} {' '.join(tol.datums)}"


def bonus(tol: Tolerance, feature, result) -> float:
    """The material condition's bonus (mm): how far the feature's size departs from its maximum (MMC)
    or least (LMC) material size; 0 at RFS or beyond that size. The size is the envelope's the
    condition is about (ASME Y14.5's actual envelopes): at MMC the mating one (a hole's largest
    inscribed, a shaft's smallest circumscribed), at LMC the minimum-material one (the other way)."""
    if tol.material == "RFS":
        return 0.0
    lo, hi = feature.tolerances["diameter"]
    inside = bool(feature.nominal.get("inside", False))
    maximum_material = feature.nominal["diameter"] + (lo if inside else hi)
    least_material = feature.nominal["diameter"] + (hi if inside else lo)
    size = mating_diameter(feature, result, inside == (tol.material == "MMC"))
    limit = maximum_material if tol.material == "MMC" else least_material
    return max(0.0, float(size - limit) if inside == (tol.material == "MMC") else float(limit - size))


def mating_diameter(feature, result, inscribed: bool) -> float:
    """The diameter (mm) of a circle's, cylinder's or sphere's inscribed or circumscribed envelope."""
    _, point, direction = dat.locus(feature.kind, result.fit.params)
    return 2 * dat.envelope_of(feature.kind, result.points, point, direction, inscribed)[2].radius


def profile(feature, result, frame: dat.Frame) -> float:
    """Twice the largest distance (mm) of the points from the nominal surface placed by the frame."""
    e = KINDS[feature.kind].surface_error(feature.nominal, frame.to_program(result.points))
    return 2 * float(np.max(np.abs(e)))


def floating_profile(feature, result) -> float:
    """A profile without datums (ISO 1101: the zone floats, its shape and size the nominal's): twice the
    least, over every rigid motion of the points, of their largest distance (mm) from the nominal surface;
    the minimax by the linearised programme iterated to its active set (:func:`fit.zone.chebyshev`) from
    the points where they are. Motions the surface does not see (a sphere's turns) are left where they are."""
    from ..fit import zone

    P = np.asarray(result.points, dtype=float)
    centre = P.mean(axis=0)
    arm = max(float(np.max(np.linalg.norm(P - centre, axis=-1))), 1.0)  # turns in mm at the points: one scale
    kind, nom = KINDS[feature.kind], feature.nominal

    def error(x):  # x: a turn about the points' centre (rotation vector × arm, mm), then a shift (mm)
        return kind.surface_error(nom, _turned(P, centre, x[:3] / arm) + x[3:])

    def both_sides(x):  # |e| ≤ s as a range: the range of (e, −e) is 2 max |e|
        e, h = error(x), 1e-6
        J = np.column_stack([(error(x + h * d) - error(x - h * d)) / (2 * h) for d in np.eye(6)])
        return np.r_[e, -e], np.vstack((J, -J))

    x = zone.chebyshev(both_sides, np.zeros(6), step=0.1 * arm)
    return 2 * float(np.max(np.abs(error(x))))


def _turned(P, centre, w) -> np.ndarray:
    """Points ``(n, 3)`` turned by the rotation vector ``w`` (rad) about ``centre`` (Rodrigues)."""
    angle = float(np.linalg.norm(w))
    if angle < 1e-15:
        return P.copy()
    k = w / angle
    v = P - centre
    return (centre + v * np.cos(angle) + np.cross(k, v) * np.sin(angle)
            + np.outer(v @ k, k) * (1 - np.cos(angle)))


def rows(program, by_name: dict, with_bonus: bool = True) -> list[Row]:
    """One row per geometric tolerance of ``program``, from ``by_name`` (feature name -> FeatureResult,
    features and points in program coordinates); ``with_bonus``: the material conditions' bonus in the zones
    (its envelope is a linear programme the U's draws, which need only the values, skip)."""
    out, frames = [], {}
    for tol in program.geometric:
        needed = [tol.feature, *(program.datums[lb].feature for lb in tol.datums)]
        missing = sorted({n for n in needed if by_name[n].fit is None})
        row = Row(tol.feature, tol.label, 0.0, None, None, "", (0.0, tol.zone_mm), zone=True, by_draws=True)
        if missing:
            row.note = f"not determined: {', '.join(missing)}"
        elif not tol.datums:
            row.measured = floating_profile(by_name[tol.feature].feature, by_name[tol.feature])
            row.note = f"{frame_text(tol, '').rstrip()}; no datums: the zone floats (minimax over the part's motions)"
            row.tolerance = (0.0, tol.zone_mm)
        else:
            if tol.datums not in frames:
                features = {n: r.feature for n, r in by_name.items()}
                frames[tol.datums] = dat.frame(tol.datums, program.datums, features, by_name)
            row.measured, row.note, extra = _value(tol, program, by_name, frames[tol.datums], with_bonus)
            row.tolerance = (0.0, tol.zone_mm + extra)
        out.append(row)
    return out


def _value(tol: Tolerance, program, by_name: dict, frame: dat.Frame,
           with_bonus: bool = True) -> tuple[float, str, float]:
    """``(value mm, note, bonus mm)`` of one tolerance in its datum reference ``frame``."""
    f, res = by_name[tol.feature].feature, by_name[tol.feature]
    primary = dat.nominal_locus(by_name[program.datums[tol.datums[0]].feature].feature)
    extra = bonus(tol, f, res) if tol.characteristic == "position" and with_bonus else 0.0
    if tol.characteristic in ORIENTATION:
        value, how = orientation(tol, f, res, frame, primary[2])
    elif tol.characteristic == "position":
        value, how = location(tol, f, res, frame)
    elif tol.characteristic in ("coaxiality", "concentricity"):
        value, how = location(tol, f, res, frame, primary[1:])
    elif tol.characteristic == "symmetry":
        value = location(tol, f, replace(res, points=median_points(f, by_name)), frame)[0]
        how = "two planes about the datum's median plane, holding the faces' median points"
    else:
        value, how = profile(f, res, frame), "twice the largest distance from the nominal surface"
    parts = [frame_text(tol, f.kind), how, *frame.notes]
    if extra:
        envelope = "mating" if tol.material == "MMC" else "minimum-material"
        parts.append(f"bonus {extra:.4f} mm from the {envelope} envelope's size")
    return value, "; ".join(parts), extra
