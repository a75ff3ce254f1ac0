"""Locating the step gauge where the operator put it, before its faces are measured (ISO 10360-2
as a lab runs it: a gauge placed by hand is millimetres and degrees off the position a program
names, and a face probed at its nominal from a short pre-position is missed, or the travel
between faces runs into a tooth).

Stages of touches, each from far enough out for what is not known yet, travel keeping clear of
the teeth grown by the same margin (:func:`stages`):

1. tooth 0: face 0 (along the gauge), its side (across) and its top (its height): face 0's middle,
   the gauge's axis still the nominal's;
2. the side and top of the farthest tooth the axis's tilt cannot take off its faces: the axis's
   two tilts, and so on out to the last tooth, each solve by least squares over every touch so far
   (with the shipped gauge: teeth 0, 3 and 5, seven touches).

The gauge's roll about its own axis is not touched: the faces' middles lie on the axis, so it moves
no measured point (the teeth's y axis stays horizontal, as :class:`layout.Position` makes it). The
located position replaces the program's (:func:`retarget`): the faces are probed at their located
nominals and travel clears the located teeth.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.optimize import least_squares

from ..errors import MicroCMMError
from . import datums as dat
from . import layout
from .obstacles import Obstacle
from .run import approach, leave, out_of, travel

PLACED_MM = 2.0  # how far the operator may put face 0's middle from the position (any way)
PLACED_DEG = 3.0  # and the gauge's axis from the position's
LOCATED_MM = 0.5  # what a stage leaves unknown at tooth 0, beyond the axis's tilt
TOUCH_MM = 0.1  # how far off a locating touch may be (an uncalibrated machine, locally)
EDGE_MM = 0.5  # a touch this near a face's edge may take the edge (a chamfer, a burr)


def turned(axis, rotvec) -> np.ndarray:
    """``axis (3,)`` turned by the rotation vector ``rotvec (3,)`` (rad), unit."""
    axis, rotvec = np.asarray(axis, dtype=float), np.asarray(rotvec, dtype=float)
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-15:
        return axis / np.linalg.norm(axis)
    out = dat.turned(axis, rotvec / angle, np.asarray(angle))
    return out / np.linalg.norm(out)


def touches(gauge: layout.StepGauge, pos: layout.Position, tooth: int) -> list:
    """``[(name, what, point (3,), outward normal (3,), along (mm))]``: tooth ``tooth``'s side (+y)
    and top (+z) at their middles, and with tooth 0 face 0 first (``what``: "face 0", "side", "top")."""
    w, across, height = gauge.tooth_mm
    s = 0.5 * w if tooth == 0 else float(gauge.lengths_mm[tooth - 1]) - 0.5 * w
    x, y, z = pos.axes
    mid = pos.origin + s * x
    out = [] if tooth else [(f"{pos.name}: locate face 0", "face 0", pos.origin, -x, 0.0)]
    return [*out, (f"{pos.name}: locate tooth {tooth} side", "side", mid + 0.5 * across * y, y, s),
            (f"{pos.name}: locate tooth {tooth} top", "top", mid + 0.5 * height * z, z, s)]


def solve(gauge: layout.StepGauge, pos: layout.Position, contacts: list, tilt: bool) -> layout.Position:
    """The position (face 0's middle, the axis) that puts each contact ``(what, point (3,))`` on its
    face of the gauge (least squares): face 0 at 0 along, a side at half the tooth's width across, a
    top at half its height up; the axis turned only where ``tilt`` (then five touches or more)."""
    _, across, height = gauge.tooth_mm
    x0, (_, y0, z0) = pos.axis, pos.axes
    want = {"face 0": (0, 0.0), "side": (1, 0.5 * across), "top": (2, 0.5 * height)}

    def moved(v) -> layout.Position:
        axis = turned(x0, v[3] * y0 + v[4] * z0) if tilt else x0
        return replace(pos, origin=pos.origin + v[:3], axis=axis)

    def residuals(v):
        p = moved(v)
        A = p.axes
        return [A[want[what][0]] @ (c - p.origin) - want[what][1] for what, c in contacts]

    n = 5 if tilt else 3
    v = least_squares(residuals, np.zeros(n), x_scale=[1, 1, 1, 0.01, 0.01][:n], xtol=1e-12, ftol=1e-12).x
    return moved(v)


def stages(gauge: layout.StepGauge) -> list:
    """``[(tooth, margin(along mm) -> mm, tilted)]``: the teeth touched in turn, how far off each
    touch may find its face (where it starts and how far it searches), whether the axis is solved.
    After tooth 0, each stage takes the farthest tooth that the tilt still unknown cannot take off
    its faces (the ball's centre more than half a tooth's height or width, less ``EDGE_MM``, from
    its face's middle touches an edge, or nothing); the tilt then left is what the touches' own
    errors make of the baseline from tooth 0's middle."""
    w = gauge.tooth_mm[0]
    reach = 0.5 * min(gauge.tooth_mm[1:]) - EDGE_MM
    middle = lambda j: 0.5 * w if j == 0 else float(gauge.lengths_mm[j - 1]) - 0.5 * w  # noqa: E731
    placed = np.sin(np.radians(PLACED_DEG))
    # a touch runs along the nominal axes and meets a face turned by up to PLACED_DEG: 1/cos further
    # (a gauge 2 mm off along its axis and 3° turned put face 0 2.0027 mm along the first touch)
    oblique = 1.0 / np.cos(np.radians(PLACED_DEG))
    out, j, unknown = [(0, lambda along: (PLACED_MM + along * placed) * oblique, False)], 0, placed
    while j < len(gauge.lengths_mm):
        far = [i for i in range(j + 1, len(gauge.lengths_mm) + 1) if LOCATED_MM + middle(i) * unknown <= reach]
        j = max(far or [j + 1])
        out.append((j, lambda along, u=unknown: LOCATED_MM + along * u, True))
        unknown = min(unknown, 2 * TOUCH_MM / (middle(j) - middle(0)))
    return out


def grown_teeth(gauge: layout.StepGauge, pos: layout.Position, margin) -> list[Obstacle]:
    """The teeth at ``pos``, each grown by ``margin(along mm)`` (mm) every way: where the real ones may be."""
    out = []
    for k, t in enumerate(layout.teeth(gauge, pos)):
        m = margin(0.0 if k == 0 else float(gauge.lengths_mm[k - 1]))
        out.append(replace(t, lo=t.lo - m, hi=t.hi + m))
    return out


def locate(prober, program, k: int, here, ball_r: float):
    """Find the step gauge the operator put at position ``k``; returns ``(layout.Position, where the
    tip is (3,), the contacts [(name, point (3,))])``. A missed touch raises :class:`LocateError`."""
    acc, s = program.acceptance, program.settings
    gauge, pos = acc.gauge, acc.positions[k]
    contacts, found = [], []
    for tooth, margin, tilted in stages(gauge):
        solids = [*(f for f in program.features if f.position is None), *program.objects,
                  *grown_teeth(gauge, pos, margin)]
        for name, what, p, n, along in touches(gauge, pos, tooth):
            m = margin(along)
            start, _ = approach(p, -n, ball_r, s.prepos_mm + m, s.overtravel_mm + m)
            travel(prober, here, start, program, None, ball_r, solids, n, near=bool(found))  # over the teeth
            hit = prober.probe(p, -n, s.prepos_mm + m, s.overtravel_mm + m, name)
            here = out_of(prober, start, n, solids, ball_r, s.safe_z_mm)
            if not hit.hit:
                raise LocateError(f"{name}: no contact within {m + s.overtravel_mm:.1f} mm of where the "
                                  f"position puts it (the gauge is more than {PLACED_MM:g} mm or {PLACED_DEG:g}° "
                                  "off, or not there)")
            contacts.append((what, np.asarray(hit.point, dtype=float)))
            found.append((name, np.asarray(hit.point, dtype=float)))
        pos = solve(gauge, acc.positions[k], contacts, tilted)
    return pos, leave(prober, program, here), found


class LocateError(MicroCMMError):
    """The gauge was not found where the operator was asked to put it."""


def retarget(program, k: int, pos: layout.Position):
    """The program with position ``k`` at ``pos``: its faces' nominals (same names) and its teeth."""
    acc = program.acceptance
    faces = {name: (p, n) for name, p, n in layout.faces(acc.gauge, pos)}
    features = [replace(f, nominal={"point": faces[f.name][0], "normal": faces[f.name][1]},
                        points=faces[f.name][0][None, :], normals=faces[f.name][1][None, :])
                if f.position == k else f for f in program.features]
    positions = [pos if j == k else p for j, p in enumerate(acc.positions)]
    return replace(program, features=features, acceptance=replace(acc, positions=positions))
