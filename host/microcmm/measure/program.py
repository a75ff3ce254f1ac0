"""Measurement programs: a TOML file listing features with their nominal geometry and where to
probe them, and characteristics derived from several features.

Checked whole before anything moves: an unknown feature kind, a missing or malformed field,
or an approach point the machine cannot reach is refused with the file, the line and the
field. The format is in ``host/docs/measuring.md``.
"""

from __future__ import annotations

import hashlib
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ProgramError, ReachError
from ..machinefile import Table
from ..sequencer import approach
from . import alignment, constructed, datums, geometric, layout, obstacles, run
from .alignment import Alignment, Placement
from .derived import DERIVED, measurable
from .kinds import KINDS
from .kinds.base import moved
from .obstacles import Obstacle
from .run import CLEAR_MARGIN
from .strategy import MAX_FEATURE_POINTS


@dataclass
class Settings:
    prepos_mm: float = 2.0  # start of the slow approach, before the nominal contact (mm)
    overtravel_mm: float = 1.5  # how far past the nominal contact the probe searches (mm)
    safe_z_mm: float | None = None  # clearance height for moves between features (mm, tip z)
    repeats: int = 1
    part_cte_per_K: float | None = None  # the part's expansion (1/K): sizes come back to 20 °C by it


@dataclass
class Acceptance:
    """An MPE statement: probing error P_FTU,MPE (mm); length error E_L,MPE = A + L / K (mm)."""

    length_repeats: int = 3
    mpe_probing_mm: float = 0.05
    mpe_length_a_mm: float = 0.1
    mpe_length_k: float = 200.0
    volume_mm: tuple | None = None  # (lo (3,), hi (3,)) mm: the measuring volume the MPE is stated for
    gauge: layout.StepGauge | None = None  # the ISO 10360-2 step gauge, placed at ``positions``
    positions: list = field(default_factory=list)  # [layout.Position]: where the operator places it
    mpe_r0_mm: float | None = None  # R0,MPE: the largest range of a length's repeats (mm), where stated
    # the test's own uncertainty (ISO/TS 23165): the gauge's expansion and temperature, its alignment
    gauge_cte_per_K: float = 11.5e-6  # steel
    gauge_cte_u_per_K: float = 1.0e-6  # standard uncertainty of that CTE
    gauge_temperature_C: float = 20.0  # the gauge's temperature during the test
    temperature_u_K: float = 0.1  # standard uncertainty of that temperature
    misalignment_mm: float = 0.0  # how far the gauge's far end may lie off the measuring line (0: face normals)
    locate: bool = True  # find the step gauge where the operator put it before its faces (measure.locate)

    def mpe_length(self, length_mm: float) -> float:
        """E0,MPE (mm) at a length (mm): ISO 10360-2's A + L/K, whose L/K is in µm with L in mm."""
        return self.mpe_length_a_mm + length_mm / self.mpe_length_k * 1e-3

    def test_u95(self, length_mm: float, certified_u_mm: float) -> dict:
        """The test's expanded uncertainty (k = 2, mm) at a length (ISO/TS 23165), and its parts (standard
        uncertainties, mm): the certificate's, the gauge's CTE times its departure from 20 °C, its
        temperature's through the CTE, and a misalignment's cosine error (rectangular)."""
        L = length_mm
        parts = {"certificate": certified_u_mm / 2,
                 "expansion": L * abs(self.gauge_temperature_C - 20.0) * self.gauge_cte_u_per_K,
                 "temperature": L * self.gauge_cte_per_K * self.temperature_u_K,
                 "alignment": (L - np.sqrt(max(L * L - self.misalignment_mm ** 2, 0.0))) / np.sqrt(3)}
        return {"U95_mm": 2 * float(np.sqrt(sum(v * v for v in parts.values()))), "parts_mm": parts}


@dataclass
class Feature:
    """One feature: nominal geometry (mm, unit vectors) and its probing targets."""

    name: str
    kind: str
    nominal: dict
    points: np.ndarray  # (n, 3) nominal surface points, mm
    normals: np.ndarray  # (n, 3) outward unit normals: the probe approaches along -normal
    line: int
    tolerances: dict = field(default_factory=dict)  # characteristic -> (lower, upper) deviation limits, mm
    part_nominal: dict | None = None  # the nominal in part coordinates, where the program places a part;
    # ``nominal``, ``points`` and ``normals`` are then placed on the machine by the program's [placement]
    position: int | None = None  # a face of the acceptance's step gauge at its position of this index

    def clearance(self, P, ball_r: float) -> np.ndarray:
        """Nominal clearance (mm) of ball centres ``P (..., 3)`` from this feature's solid."""
        return KINDS[self.kind].clearance(self.nominal, P, ball_r)


@dataclass
class Derived:
    """A characteristic of several features, e.g. a gauge block's length (a plane-plane distance)."""

    name: str
    kind: str
    features: tuple
    nominal: float | None
    line: int
    tolerance: tuple | None = None  # (lower, upper) deviation limits, mm
    certified: tuple | None = None  # (value, expanded U k = 2) mm of a calibrated artefact's length (a ball bar)


@dataclass
class Program:
    name: str
    source: str
    settings: Settings
    features: list[Feature]
    derived: list[Derived] = field(default_factory=list)
    acceptance: Acceptance | None = None
    part: str = ""  # what is measured (a part number, a drawing), for the report's header
    sha256: str = ""  # of the program file's bytes: which program exactly gave the results
    placement: Placement | None = None  # the part's nominal frame on the machine: nominals in part coordinates
    alignment: Alignment | None = None  # the part frame measured from features: results in part coordinates
    objects: list[Obstacle] = field(default_factory=list)  # what else stands on the table (fixtures)
    datums: dict = field(default_factory=dict)  # label -> datums.Datum
    geometric: list = field(default_factory=list)  # geometric.Tolerance, in the program's order
    constructions: list = field(default_factory=list)  # constructed.Construction, in the program's order


    @property
    def solids(self) -> list:
        """What travel keeps clear of: the nominal features and the declared objects."""
        return self.solids_at(None)

    def solids_at(self, position: int | None) -> list:
        """What travel keeps clear of with the acceptance's step gauge at ``position`` (None: off the
        table): the features on the table then, the declared objects, the gauge's teeth."""
        teeth = [] if position is None else layout.teeth(self.acceptance.gauge, self.acceptance.positions[position])
        return [*(f for f in self.features if f.position in (None, position)), *self.objects, *teeth]

    @property
    def n_points(self) -> int:
        return self.settings.repeats * sum(len(f.points) for f in self.features)


class _Lines:
    """Line numbers of tables, array-of-tables entries and their keys in the program's text."""

    def __init__(self, text: str):
        self.lines = text.split("\n")

    def entry(self, array: str, index: int = 0) -> int:
        """The line (1-based) of the ``index``-th ``[[array]]``, or of ``[array]`` when there is none;
        0 for the top level (``array`` "")."""
        if not array:
            return 0
        seen = -1
        for k, ln in enumerate(self.lines):
            if re.match(rf"\s*\[\[\s*{re.escape(array)}\s*\]\]", ln):
                seen += 1
                if seen == index:
                    return k + 1
        for k, ln in enumerate(self.lines):
            if re.match(rf"\s*\[\s*{re.escape(array)}\s*\]", ln):
                return k + 1
        return 0

    def key(self, array: str, index: int, key: str) -> int | None:
        start = self.entry(array, index)
        for k in range(start, len(self.lines)):
            ln = self.lines[k]
            if re.match(r"\s*\[", ln):
                break
            if re.match(rf"\s*{re.escape(key)}\s*=", ln):
                return k + 1
        return start or None


class _Entry(Table):
    """A Table whose refusals name the program's line: the top level (``array`` ""), a table
    (``[settings]``) or the ``index``-th entry of an array of tables (``[[feature]]``)."""

    def __init__(self, data, where, source, lines: _Lines, array: str, index: int = 0):
        super().__init__(data, where, source)
        self.lines, self.array, self.index = lines, array, index

    def fail(self, key: str, reason: str):
        line = self.lines.key(self.array, self.index, re.split(r"[\[.]", key)[0])
        raise ProgramError(self.source, line, f"{self.where}.{key}" if self.where else key, reason)

    def table(self, key: str) -> _Entry:
        t = super().table(key)
        return _Entry(t.data, t.where, self.source, self.lines, key)

    def vector(self, key: str, unit: bool = False) -> np.ndarray:
        v = np.array(self._list(key, self.raw(key), 3, 1.0, False, None, None))
        if unit:
            if np.linalg.norm(v) == 0:
                self.fail(key, "must not be the zero vector")
            v = v / np.linalg.norm(v)
        return v

    def integer(self, key: str, lo: int = 1) -> int:
        v = self.raw(key)
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            self.fail(key, f"must be an integer ≥ {lo}, got {v!r}")
        return v

    def points(self, key: str = "points", lo: int = 1) -> int:
        """A feature's point count: an integer ≥ ``lo`` and at most MAX_FEATURE_POINTS."""
        v = self.integer(key, lo)
        if v > MAX_FEATURE_POINTS:
            self.fail(key, f"{v} points is over the {MAX_FEATURE_POINTS} a feature may have (at a few seconds a "
                           f"touch, {MAX_FEATURE_POINTS} points is already hours of probing)")
        return v

    def flag(self, key: str, default: bool) -> bool:
        if key not in self.data:
            return default
        v = self.raw(key)
        if not isinstance(v, bool):
            self.fail(key, f"must be true or false, got {v!r}")
        return v


def load(path, machine) -> Program:
    """Read and check a program against ``machine``; raises ProgramError naming the line."""
    source = str(path)
    try:
        raw = Path(path).read_bytes()
        text = raw.decode("utf-8")
        data = tomllib.loads(text)
    except OSError as exc:
        raise ProgramError(source, None, "-", f"cannot read: {exc.strerror}") from exc
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        found = re.search(r"at line (\d+)", str(exc))  # tomllib says where only in its message
        line = int(found.group(1)) if found else None
        raise ProgramError(source, line, "-", f"not valid TOML: {exc}") from exc
    lines = _Lines(text)
    root = _Entry(data, "", source, lines, "")
    name = root.text("name", default=Path(path).stem)
    part = root.text("part", default="")
    settings = _settings(root)
    if not isinstance(data.get("feature", []), list) or not (data.get("feature") or data.get("position")):
        root.fail("feature", "a program needs at least one [[feature]] (or a step gauge's [[position]])")
    place = _placement(root.table("placement")) if "placement" in data else None
    features = [_feature(_Entry(d, f"feature[{k}]", source, lines, "feature", k), place) for k, d in
                enumerate(data.get("feature", []))]
    root.used.add("feature")
    acceptance = _acceptance(root.table("acceptance")) if "acceptance" in data else None
    gauge_features, gauge_derived = _gauge(root, acceptance, machine.probe.ball_diameter, settings)
    features += gauge_features
    names = [f.name for f in features]
    for k, f in enumerate(features):
        if names.index(f.name) != k:
            raise ProgramError(source, f.line, f"feature[{k}].name", f"'{f.name}' is used twice")
    by_name = {f.name: f for f in features}
    constructions = []
    for k, d in enumerate(data.get("constructed", [])):
        c = _construction(_Entry(d, f"constructed[{k}]", source, lines, "constructed", k), by_name)
        constructions.append(c)
        by_name[c.name] = constructed.feature(c, by_name)
    derived = [_derived(_Entry(d, f"derived[{k}]", source, lines, "derived", k), list(by_name),
                        [f.kind for f in by_name.values()])
               for k, d in enumerate(data.get("derived", []))] + gauge_derived
    root.used.update(("derived", "constructed"))
    objects = [obstacles.read(_Entry(d, f"object[{k}]", source, lines, "object", k))
               for k, d in enumerate(data.get("object", []))]
    root.used.add("object")
    ball = machine.probe.ball_diameter / 2
    for ob in objects:
        if settings.safe_z_mm is not None and settings.safe_z_mm < ob.top_mm + ball + CLEAR_MARGIN:
            _Entry(data["settings"], "settings", source, lines, "settings").fail(
                "safe_z_mm", f"{settings.safe_z_mm:g} mm does not clear object '{ob.name}' (its top at "
                             f"{ob.top_mm:g} mm, the ball's radius {ball:g} mm and {CLEAR_MARGIN:g} mm margin)")
    aligned = None
    if "alignment" in data:
        if place is None:
            root.fail("alignment", "an alignment needs a [placement]: the nominals are then in part coordinates")
        aligned = _alignment(root.table("alignment"), {f.name: f for f in features})
    datum_list = [_datum(_Entry(d, f"datum[{k}]", source, lines, "datum", k), by_name)
                  for k, d in enumerate(data.get("datum", []))]
    datum_map = {}
    for k, d in enumerate(datum_list):
        if d.label in datum_map:
            raise ProgramError(source, d.line, f"datum[{k}].label", f"datum '{d.label}' is defined twice")
        datum_map[d.label] = d
    geometric = [_geometric(_Entry(d, f"geometric[{k}]", source, lines, "geometric", k), by_name, datum_map)
                 for k, d in enumerate(data.get("geometric", []))]
    seen = set()
    for k, g in enumerate(geometric):
        if (g.feature, g.label) in seen:
            raise ProgramError(source, g.line, f"geometric[{k}]", f"{g.label} of '{g.feature}' is stated twice")
        seen.add((g.feature, g.label))
    root.used.update(("datum", "geometric"))
    root.finish()
    program = Program(name, source, settings, features, derived, acceptance, part, hashlib.sha256(raw).hexdigest(),
                      place, aligned, objects, datum_map, geometric, constructions)
    check_reach(program, machine)
    return program


def _settings(root: _Entry) -> Settings:
    if "settings" not in root.data:
        return Settings()
    t = root.table("settings")
    s = Settings()
    if "prepos_mm" in t.data:
        s.prepos_mm = t.number("prepos_mm", positive=True)
    if "overtravel_mm" in t.data:
        s.overtravel_mm = t.number("overtravel_mm", positive=True)
    if "safe_z_mm" in t.data:
        s.safe_z_mm = t.number("safe_z_mm")
    if "part_cte_per_K" in t.data:
        s.part_cte_per_K = t.number("part_cte_per_K", lo=0.0, hi=1e-3)
    if "repeats" in t.data:
        v = t.raw("repeats")
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            t.fail("repeats", f"must be an integer ≥ 1, got {v!r}")
        s.repeats = v
    t.finish()
    return s


def _acceptance(t) -> Acceptance:
    a = Acceptance()
    if "length_repeats" in t.data:
        v = t.raw("length_repeats")
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            t.fail("length_repeats", f"must be an integer ≥ 1, got {v!r}")
        a.length_repeats = v
    for key in ("mpe_probing_mm", "mpe_length_a_mm", "mpe_length_k", "mpe_r0_mm", "gauge_cte_per_K"):
        if key in t.data:
            setattr(a, key, t.number(key, positive=True))
    for key in ("gauge_cte_u_per_K", "temperature_u_K", "misalignment_mm"):
        if key in t.data:
            setattr(a, key, t.number(key, lo=0.0))
    a.locate = t.flag("locate", True)
    if "gauge_temperature_C" in t.data:
        a.gauge_temperature_C = t.number("gauge_temperature_C", lo=-50.0, hi=100.0)
    if ("volume_lo_mm" in t.data) != ("volume_hi_mm" in t.data):
        t.fail("volume_hi_mm" if "volume_lo_mm" in t.data else "volume_lo_mm",
               "the measuring volume needs both corners, volume_lo_mm and volume_hi_mm")
    if "volume_lo_mm" in t.data:
        lo, hi = t.vector("volume_lo_mm"), t.vector("volume_hi_mm")
        if not np.all(lo < hi):
            t.fail("volume_hi_mm", f"must be above volume_lo_mm in every coordinate, got {hi.tolist()} and "
                                   f"{lo.tolist()}")
        a.volume_mm = (lo, hi)
    t.finish()
    return a


def _gauge(root: _Entry, acceptance: Acceptance | None, ball_d_mm: float, settings: Settings) -> tuple[list, list]:
    """``[gauge]`` and its ``[[position]]``s into ``acceptance``; their faces as point features (at
    their position) and each position's lengths as distances certified by the gauge's certificate."""
    data = root.data
    if "gauge" not in data and "position" not in data:
        return [], []

    present = "gauge" if "gauge" in data else "position"

    def refuse(key, reason):  # at the line of the table there is: a table is not a key of the top level
        raise ProgramError(root.source, root.lines.entry(present) or None, key, reason)

    if acceptance is None:
        refuse(present, "a step gauge belongs to an [acceptance] test")
    if "gauge" not in data or not isinstance(data.get("position"), list) or not data["position"]:
        refuse("position" if "gauge" in data else "gauge", "a step gauge needs its [gauge] and at least one "
                                                           "[[position]]")
    g = layout.read_gauge(root.table("gauge"), ball_d_mm, settings.prepos_mm)
    root.used.add("position")
    acceptance.gauge = g
    acceptance.positions = [layout.read_position(_Entry(d, f"position[{k}]", root.source, root.lines, "position", k))
                            for k, d in enumerate(data["position"])]
    features, derived = [], []
    for k, pos in enumerate(acceptance.positions):
        faces = layout.faces(g, pos)
        features += [Feature(name, "point", {"point": p, "normal": n}, p[None, :], n[None, :], pos.line, position=k)
                     for name, p, n in faces]
        derived += [Derived(layout.length_name(pos, L), "distance", (faces[0][0], faces[j + 1][0]), float(L), pos.line,
                            certified=(float(L), g.certified_u_mm)) for j, L in enumerate(g.lengths_mm)]
    return features, derived


def _placement(t: _Entry) -> Placement:
    """``[placement]``: the part's origin and its z and x axes in machine coordinates."""
    origin, z = t.vector("origin_mm"), t.vector("z_axis", unit=True)
    x = t.vector("x_axis", unit=True) if "x_axis" in t.data else np.array([1.0, 0.0, 0.0])
    if np.linalg.norm(np.cross(z, x)) < 0.1:
        t.fail("x_axis", "must not be (nearly) parallel to z_axis")
    t.finish()
    return alignment.placement(origin, z, x)


def _alignment(t: _Entry, features: dict) -> Alignment:
    """``[alignment]``: primary and secondary features with a direction, origin features fixing all three."""

    def feature(key, value):
        if not isinstance(value, str) or value not in features:
            t.fail(key, f"no feature called {value!r}")
        return features[value]

    def direction(key):
        f = feature(key, t.raw(key))
        d = KINDS[f.kind].datum(f.part_nominal)[2]
        if d is None:
            t.fail(key, f"a {f.kind} has no direction to align an axis with (a plane, line, circle, cylinder or "
                        f"cone has)")
        return f.name, d

    (primary, d1), (secondary, d2) = direction("primary"), direction("secondary")
    if not alignment.independent_secondary(d1, d2):
        t.fail("secondary", f"its direction is (nearly) parallel to the primary's ('{primary}')")
    origin = t.raw("origin")
    if not isinstance(origin, list) or not origin:
        t.fail("origin", "must list the features that fix the origin, e.g. [plane, line, point]")
    names = [feature(f"origin[{k}]", v).name for k, v in enumerate(origin)]
    spec = Alignment(primary, secondary, names)
    fixed = alignment.origin_coverage(spec, features)
    if fixed < 3:
        t.fail("origin", f"these features fix {fixed} of the origin's 3 coordinates (a plane fixes one, a line "
                         f"two across it, a centre all three; each only where the ones before left it free)")
    t.finish()
    return spec


def _feature(t: _Entry, place: Placement | None) -> Feature:
    name = t.text("name")
    kind_name = t.text("kind")
    if kind_name not in KINDS:
        t.fail("kind", f"unknown feature kind '{kind_name}' (one of {', '.join(KINDS)})")
    kind = KINDS[kind_name]
    nominal = kind.nominal(t)
    if "points_mm" in t.data:
        P = t.raw("points_mm")
        if not isinstance(P, list) or not P:
            t.fail("points_mm", "must be a list of [x, y, z] points")
        P = np.array([t._list(f"points_mm[{i}]", p, 3, 1.0, False, None, None) for i, p in enumerate(P)])
        N = kind.normals(nominal, P)
    else:
        how = t.text("strategy", default=kind.strategies[0])
        if how not in kind.strategies:
            t.fail("strategy", f"unknown strategy '{how}' for a {kind_name} (one of {', '.join(kind.strategies)})")
        P, N = kind.targets(t, how, nominal)
    if len(P) < kind.min_points:  # repeats probe the same places again: they determine nothing more
        t.fail("points_mm" if "points_mm" in t.data else "points",
               f"a {kind_name} needs at least {kind.min_points} points, this one has {len(P)}")
    tolerances = _tolerances(t, kind)
    t.finish()
    line = t.lines.entry("feature", t.index)
    if place is None:
        return Feature(name, kind_name, nominal, P, N, line, tolerances)
    return Feature(name, kind_name, moved(nominal, place.R, place.t), P @ place.R.T + place.t, N @ place.R.T, line,
                   tolerances, nominal)


def _limits(t: _Entry, key: str, value) -> tuple[float, float]:
    """A tolerance: ``t`` (± t mm) or ``[lower, upper]`` (mm, limits of the deviation)."""
    if isinstance(value, list):
        if len(value) != 2:
            t.fail(key, f"a tolerance is ± t or [lower, upper] (mm), got {value!r}")
        lo, hi = (t.check_number(f"{key}[{i}]", v) for i, v in enumerate(value))
        if not lo < hi:
            t.fail(key, f"the lower limit must be below the upper one, got {value!r}")
        return lo, hi
    tol = t.check_number(key, value, positive=True)
    return -tol, tol


def _tolerances(t: _Entry, kind) -> dict:
    """``tolerance_mm = {characteristic = ± t or [lower, upper], ...}`` of a feature, each in its
    characteristic's unit (mm; deg for an angle)."""
    if "tolerance_mm" not in t.data:
        return {}
    table, names = t.raw("tolerance_mm"), ", ".join(kind.characteristics)
    if not isinstance(table, dict):
        t.fail("tolerance_mm", f"must be a table of characteristics ({names})")
    out = {}
    for name, value in table.items():
        if name not in kind.characteristics:
            t.fail("tolerance_mm", f"a {kind.name} has no characteristic '{name}' (it has {names})")
        out[name] = _limits(t, f"tolerance_mm.{name}", value)
    return out


def _derived(t: _Entry, names: list[str], kinds: list[str]) -> Derived:
    name = t.text("name")
    kind = t.text("kind")
    if kind not in DERIVED:
        t.fail("kind", f"unknown derived characteristic '{kind}' (one of {', '.join(DERIVED)})")
    between = _features(t, "between", names)
    a, b = (kinds[names.index(n)] for n in between)
    if not measurable(a, b):
        t.fail("between", f"a distance is between two planes or two features with a centre, not a {a} and a {b}")
    nominal = t.number("nominal_mm") if "nominal_mm" in t.data else None
    tolerance = _limits(t, "tolerance_mm", t.raw("tolerance_mm")) if "tolerance_mm" in t.data else None
    if tolerance is not None and nominal is None:
        t.fail("tolerance_mm", "a tolerance needs the nominal_mm it is about")
    certified = None
    if "certified_mm" in t.data:
        certified = (t.number("certified_mm", positive=True),
                     t.number("certified_u_mm", lo=0.0) if "certified_u_mm" in t.data else 0.0)
    elif "certified_u_mm" in t.data:
        t.fail("certified_u_mm", "an uncertainty needs the certified_mm it is about")
    t.finish()
    return Derived(name, kind, tuple(between), nominal, t.lines.entry("derived", t.index), tolerance, certified)


def _features(t: _Entry, key: str, names, count: int | None = 2, what: str = "two features") -> list[str]:
    """``key = ["a", "b", …]``: ``count`` (any number where None) of the features ``names``."""
    got = t.raw(key)
    if not (isinstance(got, list) and (count is None or len(got) == count) and all(isinstance(x, str) for x in got)):
        t.fail(key, f"must name {what}, got {got!r}")
    for n in got:
        if n not in names:
            t.fail(key, f"no feature called '{n}'")
    return got


def _construction(t: _Entry, features: dict) -> constructed.Construction:
    """``[[constructed]] name, how = "intersection" | "midplane" | "projection", from = [a, b]``, or
    ``how = "best-fit", kind = "circle" | "plane" | "line", from = [a, b, c, …]`` (through their centres)."""
    name = t.text("name")
    if name in features:
        t.fail("name", f"'{name}' is used twice")
    how = t.text("how")
    if how not in constructed.HOW:
        t.fail("how", f"must be one of {', '.join(constructed.HOW)}, got {how!r}")
    if how == "best-fit":
        kind, parents = t.text("kind"), _features(t, "from", features, None, "the features it is fitted through")
        why = constructed.best_fit_problem(kind, [features[n].kind for n in parents])
        if why:
            t.fail("kind" if kind not in constructed.BEST_FIT else "from", why)
    else:
        parents = _features(t, "from", features)
        loci = [datums.nominal_locus(features[n])[0] for n in parents]
        kind = constructed.result_kind(how, loci)
        if kind is None:
            t.fail("from", f"the {how} of a {loci[0]} and a {loci[1]} is not built (two planes intersect in a line, "
                           "a line and a plane in a point; a mid-plane is of two planes; a point is projected onto "
                           "a plane)")
    c = constructed.Construction(name, how, tuple(parents), kind, t.lines.entry("constructed", t.index))
    try:
        constructed.feature(c, features)
    except ArithmeticError as exc:
        t.fail("from", f"nominally {exc}")
    t.finish()
    return c


def _datum(t: _Entry, features: dict) -> datums.Datum:
    """``[[datum]] label = "A", feature = "...", criterion = "minimax" | "least-squares"``."""
    label = t.text("label")
    if not re.fullmatch(r"[A-Z]{1,2}", label):
        t.fail("label", f"a datum's label is one or two capital letters (A, B, AA), got {label!r}")
    name = t.text("feature")
    if name not in features:
        t.fail("feature", f"no feature called '{name}'")
    kind = features[name].kind
    if kind not in datums.DATUM_KINDS:
        t.fail("feature", f"a {kind} cannot be a datum (a datum is a {', '.join(datums.DATUM_KINDS)})")
    minimax = kind in ("plane", *datums.ROUND_MINIMAX) and len(features[name].points) > 0
    criterion = t.text("criterion", default="minimax" if minimax else "least-squares")
    if criterion not in datums.CRITERIA:
        t.fail("criterion", f"must be one of {', '.join(datums.CRITERIA)}, got {criterion!r}")
    if criterion == "minimax" and not minimax:
        what = f"a {kind}" if len(features[name].points) else f"a constructed {kind} (it has no points)"
        t.fail("criterion", f"the minimax association of {what} is not built: criterion = 'least-squares'")
    t.finish()
    return datums.Datum(label, name, criterion, t.lines.entry("datum", t.index))


def _geometric(t: _Entry, features: dict, known: dict) -> geometric.Tolerance:
    """``[[geometric]]``: a characteristic of a feature to a datum system, in a zone (mm)."""
    char = t.text("characteristic")
    if char not in geometric.CHARACTERISTICS:
        t.fail("characteristic", f"unknown geometric characteristic '{char}' (one of "
                                 f"{', '.join(geometric.CHARACTERISTICS)}; flatness, straightness and roundness "
                                 "are a feature's tolerance_mm)")
    name = t.text("feature")
    if name not in features:
        t.fail("feature", f"no feature called '{name}'")
    labels = t.raw("datums") if "datums" in t.data else []
    fewest = 0 if char == "profile" else 1  # a profile without datums floats
    if not (isinstance(labels, list) and fewest <= len(labels) <= 3 and all(isinstance(x, str) for x in labels)):
        t.fail("datums", f"must name one to three datums in order of precedence, e.g. [\"A\", \"B\"] (only a "
                         f"profile may have none: its zone floats), got {labels!r}")
    zone = t.number("zone_mm", positive=True)
    diameter = t.flag("diameter", geometric.default_diameter(char, features[name], features, known, labels))
    tol = geometric.Tolerance(char, name, tuple(labels), zone, diameter, t.text("material", default="RFS"),
                              t.lines.entry("geometric", t.index))
    try:
        geometric.check(tol, features, known)
    except geometric.ToleranceError as exc:
        t.fail(exc.field, exc.reason)
    t.finish()
    return tol


def check_reach(program: Program, machine) -> None:
    """Every approach's start and end, and the clearance moves above each start, within the
    machine's limits and outside every declared object, or a ProgramError naming the point. Sets
    the default safe height: above every start, every solid's top (a sphere's, a pointed cone's)
    and every object by the pre-position distance; a safe height given lower than an object is refused."""
    s, ball = program.settings, machine.probe.ball_diameter / 2
    ends = [(f, k, approach(p, -n, ball, s.prepos_mm, s.overtravel_mm))
            for f in program.features for k, (p, n) in enumerate(zip(f.points, f.normals, strict=True))]
    tops = [KINDS[f.kind].top_mm(f.nominal, ball) for f in program.features]
    tops += [ob.top_mm + ball for ob in program.objects]
    acc = program.acceptance
    teeth = [t for pos in acc.positions for t in layout.teeth(acc.gauge, pos)] if acc is not None else []
    if s.safe_z_mm is None:
        s.safe_z_mm = max([e[2][0][2] for e in ends] + [z for z in tops if z is not None]
                          + [t.top_mm + ball + CLEAR_MARGIN - s.prepos_mm for t in teeth]) + s.prepos_mm
    for t in teeth:
        if s.safe_z_mm < t.top_mm + ball + CLEAR_MARGIN:
            raise ProgramError(program.source, t.line, "settings.safe_z_mm",
                               f"{s.safe_z_mm:g} mm does not clear '{t.name}' (its top at {t.top_mm:.3f} mm, the "
                               f"ball's radius {ball:g} mm and {CLEAR_MARGIN:g} mm margin)")
    for f, k, (start, end) in ends:
        where = f"feature '{f.name}' point {k + 1}"
        _check_points(program, machine, f.line, where, [(start, "approach start"), (end, "approach end")], ball)
        route = run.descent(start, f.normals[k], program.solids_at(f.position), ball, s.safe_z_mm)
        if route is None:
            raise ProgramError(program.source, f.line, where,
                               f"no clear way down to its approach start ({start[0]:.3f}, {start[1]:.3f}, "
                               f"{start[2]:.3f}) mm, straight or along its probing line")
        _check_points(program, machine, f.line, where, [(P, "clearance move") for P in route[:-1]], ball)


def _check_points(program: Program, machine, line: int, where: str, points: list, ball: float) -> None:
    """Each ``(P (3,) mm, what)`` within the machine's limits and outside every declared object."""
    for P, what in points:
        try:
            machine.inverse(P)
        except ReachError as exc:
            raise ProgramError(program.source, line, where,
                               f"{what} ({P[0]:.3f}, {P[1]:.3f}, {P[2]:.3f}) mm is out of reach: {exc}") from None
        for ob in program.objects:
            if ob.clearance(P, ball) < 0:
                raise ProgramError(program.source, line, where,
                                   f"{what} ({P[0]:.3f}, {P[1]:.3f}, {P[2]:.3f}) mm is inside object '{ob.name}'")
