"""The ISO 10360-2 layout of an acceptance test: one step gauge, placed by the operator at seven
positions (the four space diagonals of the measuring volume and three of the user's choice), its
five certified lengths each measured three times point to point between faces probed from
opposite sides (bidirectional, so the probing error is in every result): 105 length measuring
errors E0, each judged against E0,MPE; the range of each length's three results is R0.

The step gauge in a program (``[gauge]``): ``lengths_mm`` from face 0 to face k (certified),
``certified_u_mm`` (their expanded uncertainty, k = 2), ``tooth_mm`` (a tooth's size along the
gauge, across it and its height). Face 0 faces back along the gauge (``-axis``) at a position's
``origin_mm``; face k faces forward at ``origin + L_k axis``. Tooth 0 spans [0, w] along the gauge,
tooth k [L_k - w, L_k]; a tooth's height is along the perpendicular to the gauge nearest the
vertical (the web carrying the teeth runs below them, out of the probe's way, and is not
modelled). Each ``[[position]]`` names where the operator puts it: ``origin_mm``, ``axis``.

What the layout must be for a test to be ISO 10360-2:2009's (clause 6): five lengths, the
longest at least 66 % of the measuring volume's space diagonal and the shortest under 30 mm;
seven positions, four of them along the volume's space diagonals; three repeats.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .obstacles import Obstacle

N_LENGTHS, N_POSITIONS, N_REPEATS = 5, 7, 3  # ISO 10360-2:2009: 5 lengths × 7 positions × 3 repeats
LONGEST_SHARE = 0.66  # the longest length against the measuring volume's space diagonal
SHORTEST_MM = 30.0  # the shortest length is under this
DIAGONAL_TOL_DEG = 5.0  # a position "along a space diagonal" within this angle
MAX_ELEVATION_DEG = 60.0  # steeper, face 0 faces down under its tooth: a vertical stylus cannot touch it


@dataclass
class StepGauge:
    lengths_mm: np.ndarray  # (n,) certified, face 0 to face k, increasing
    certified_u_mm: float  # expanded uncertainty (k = 2) of each certified length
    tooth_mm: np.ndarray  # (3,) a tooth along the gauge, across it, its height
    line: int


@dataclass
class Position:
    name: str
    origin: np.ndarray  # (3,) mm: face 0's middle
    axis: np.ndarray  # (3,) unit: from face 0 to the last face
    line: int

    @property
    def axes(self) -> np.ndarray:
        """``(3, 3)`` the gauge's own x (along), y (across), z (its teeth's height) as unit rows."""
        up = np.array([0.0, 0.0, 1.0]) - self.axis[2] * self.axis
        up /= np.linalg.norm(up)
        return np.array([self.axis, np.cross(up, self.axis), up])


def read_gauge(t, ball_d_mm: float, prepos_mm: float) -> StepGauge:
    """``[gauge]`` (a ``program._Entry``), checked: increasing lengths, teeth apart far enough for the
    ball (``ball_d_mm``) to reach each forward face from its pre-position (``prepos_mm``)."""
    raw = t.raw("lengths_mm")
    if not isinstance(raw, list) or not raw:
        t.fail("lengths_mm", "must list the certified lengths (mm) from face 0 to each further face")
    L = np.array([t.check_number(f"lengths_mm[{k}]", v, positive=True) for k, v in enumerate(raw)])
    raw = t.raw("tooth_mm")
    if not isinstance(raw, list) or len(raw) != 3:
        t.fail("tooth_mm", f"must be [along, across, high] (mm), got {raw!r}")
    tooth = np.array([t.check_number(f"tooth_mm[{k}]", v, positive=True) for k, v in enumerate(raw)])
    u = t.number("certified_u_mm", lo=0.0)
    w = tooth[0]
    if L[0] < w:
        t.fail("lengths_mm", f"the first length ({L[0]:g} mm) is shorter than a tooth ({w:g} mm)")
    for k in range(len(L) - 1):
        gap = L[k + 1] - w - L[k]
        if gap < ball_d_mm + prepos_mm + 1.0:
            t.fail("lengths_mm", f"between faces {k + 1} and {k + 2} the gap ({gap:g} mm) does not take the "
                                 f"{ball_d_mm:g} mm ball and its {prepos_mm:g} mm pre-position")
    t.finish()
    return StepGauge(L, u, tooth, t.lines.entry("gauge"))


def read_position(t) -> Position:
    """A ``[[position]]`` (a ``program._Entry``): its name, ``origin_mm`` and ``axis``."""
    name, origin, axis = t.text("name"), t.vector("origin_mm"), t.vector("axis", unit=True)
    if np.degrees(np.arcsin(min(abs(axis[2]), 1.0))) > MAX_ELEVATION_DEG:
        t.fail("axis", f"more than {MAX_ELEVATION_DEG:g}° from the horizontal: face 0 would face down under its "
                       f"tooth, out of a vertical stylus's reach")
    t.finish()
    return Position(name, origin, axis, t.lines.entry("position", t.index))


def faces(gauge: StepGauge, pos: Position) -> list:
    """``[(name, point (3,), outward normal (3,))]`` mm: face 0, then each length's far face."""
    out = [(f"{pos.name}: face 0", pos.origin, -pos.axis)]
    out += [(f"{pos.name}: face {k + 1}", pos.origin + L * pos.axis, pos.axis) for k, L in enumerate(gauge.lengths_mm)]
    return out


def length_name(pos: Position, L: float) -> str:
    return f"{pos.name}: {L:g} mm"


def teeth(gauge: StepGauge, pos: Position) -> list[Obstacle]:
    """The gauge's teeth at ``pos``: boxes turned to the gauge's axes, that travel keeps clear of."""
    w, A = gauge.tooth_mm[0], pos.axes
    half = 0.5 * gauge.tooth_mm
    spans = [(0.0, w)] + [(L - w, L) for L in gauge.lengths_mm]
    out = []
    for k, (s0, s1) in enumerate(spans):
        mid = pos.origin + 0.5 * (s0 + s1) * pos.axis
        out.append(Obstacle(f"{pos.name}: tooth {k}", "box", mid - half, mid + half, 0.0, pos.line, A))
    return out


def workpieces(gauge: StepGauge, pos: Position) -> list[dict]:
    """The teeth as the virtual board's plant holds them (``block`` workpieces with their ``axes``)."""
    return [{"kind": "block", "lo": t.lo.tolist(), "hi": t.hi.tolist(), "axes": t.axes.ravel().tolist()}
            for t in teeth(gauge, pos)]


def space_diagonals(lo, hi) -> np.ndarray:
    """``(4, 3)`` unit directions of a box's space diagonals (each pointing up)."""
    d = np.asarray(hi, dtype=float) - np.asarray(lo, dtype=float)
    out = np.array([[sx * d[0], sy * d[1], d[2]] for sx in (1, -1) for sy in (1, -1)])
    return out / np.linalg.norm(out, axis=1)[:, None]


def conformance(acceptance) -> dict:
    """Whether the test's layout (``program.Acceptance``: its gauge, positions, repeats, volume) is
    ISO 10360-2:2009's, and each way it is not (``deviations``)."""
    gauge, positions, why = acceptance.gauge, acceptance.positions, []
    if gauge is None:
        return {"standard": "ISO 10360-2:2009", "conforms": False,
                "deviations": ["no [gauge] at [[position]]s: lengths where the program put them"]}
    L = gauge.lengths_mm
    if len(L) != N_LENGTHS:
        why.append(f"{len(L)} lengths, not {N_LENGTHS}")
    if len(positions) != N_POSITIONS:
        why.append(f"{len(positions)} positions, not {N_POSITIONS}")
    if acceptance.length_repeats != N_REPEATS:
        why.append(f"{acceptance.length_repeats} repeats, not {N_REPEATS}")
    if L.min() >= SHORTEST_MM:
        why.append(f"the shortest length {L.min():g} mm is not under {SHORTEST_MM:g} mm")
    diagonal = None
    if acceptance.volume_mm is None:
        why.append("no measuring volume (volume_lo_mm, volume_hi_mm) to check the lengths and diagonals against")
    else:
        lo, hi = acceptance.volume_mm
        diagonal = float(np.linalg.norm(hi - lo))
        if L.max() < LONGEST_SHARE * diagonal:
            why.append(f"the longest length {L.max():g} mm is under {100 * LONGEST_SHARE:.0f} % of the measuring "
                       f"volume's space diagonal ({diagonal:.1f} mm)")
        axes = np.array([p.axis for p in positions]).reshape(-1, 3)
        for k, d in enumerate(space_diagonals(lo, hi)):
            if not np.any(np.abs(axes @ d) >= np.cos(np.radians(DIAGONAL_TOL_DEG))):
                why.append(f"no position along the volume's space diagonal {k + 1} "
                           f"({', '.join(f'{v:+.3f}' for v in d)})")
    return {"standard": "ISO 10360-2:2009", "conforms": not why, "deviations": why,
            "lengths": len(L), "positions": len(positions), "repeats": acceptance.length_repeats,
            "measurements": len(L) * len(positions) * acceptance.length_repeats,
            "space_diagonal_mm": diagonal}
