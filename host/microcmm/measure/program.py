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

from ..errors import MicroCMMError, ReachError
from ..machinefile import Table
from ..sequencer import approach
from .derived import DERIVED, measurable
from .kinds import KINDS


class ProgramError(MicroCMMError, ValueError):
    """A measurement program is malformed or asks for something the machine cannot do."""

    def __init__(self, source: str, line: int | None, field: str, reason: str):
        self.source, self.line, self.field, self.reason = source, line, field, reason
        where = f"{source}:{line}" if line else source
        super().__init__(f"{where}: field '{field}': {reason}")


@dataclass
class Settings:
    prepos_mm: float = 2.0  # start of the slow approach, before the nominal contact (mm)
    overtravel_mm: float = 1.5  # how far past the nominal contact the probe searches (mm)
    safe_z_mm: float | None = None  # clearance height for moves between features (mm, tip z)
    repeats: int = 1


@dataclass
class Acceptance:
    """An MPE statement: probing error P_FTU,MPE (mm); length error E_L,MPE = A + L / K (mm)."""

    length_repeats: int = 3
    mpe_probing_mm: float = 0.05
    mpe_length_a_mm: float = 0.1
    mpe_length_k: float = 200.0

    def mpe_length(self, length_mm: float) -> float:
        return self.mpe_length_a_mm + length_mm / self.mpe_length_k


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


@dataclass
class Derived:
    """A characteristic of several features, e.g. a gauge block's length (a plane-plane distance)."""

    name: str
    kind: str
    features: tuple
    nominal: float | None
    line: int
    tolerance: tuple | None = None  # (lower, upper) deviation limits, mm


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
    if "feature" not in data or not isinstance(data["feature"], list) or not data["feature"]:
        root.fail("feature", "a program needs at least one [[feature]]")
    features = [_feature(_Entry(d, f"feature[{k}]", source, lines, "feature", k)) for k, d in
                enumerate(root.raw("feature"))]
    names = [f.name for f in features]
    for k, f in enumerate(features):
        if names.index(f.name) != k:
            raise ProgramError(source, f.line, f"feature[{k}].name", f"'{f.name}' is used twice")
    derived = [_derived(_Entry(d, f"derived[{k}]", source, lines, "derived", k), names, [f.kind for f in features])
               for k, d in enumerate(data.get("derived", []))]
    root.used.add("derived")
    acceptance = _acceptance(root.table("acceptance")) if "acceptance" in data else None
    root.finish()
    program = Program(name, source, settings, features, derived, acceptance, part, hashlib.sha256(raw).hexdigest())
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
    for key in ("mpe_probing_mm", "mpe_length_a_mm", "mpe_length_k"):
        if key in t.data:
            setattr(a, key, t.number(key, positive=True))
    t.finish()
    return a


def _feature(t: _Entry) -> Feature:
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
    return Feature(name, kind_name, nominal, P, N, t.lines.entry("feature", t.index), tolerances)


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
    between = t.raw("between")
    if not (isinstance(between, list) and len(between) == 2 and all(isinstance(b, str) for b in between)):
        t.fail("between", f"must name two features, got {between!r}")
    for b in between:
        if b not in names:
            t.fail("between", f"no feature called '{b}'")
    a, b = (kinds[names.index(n)] for n in between)
    if not measurable(a, b):
        t.fail("between", f"a distance is between two planes or two features with a centre, not a {a} and a {b}")
    nominal = t.number("nominal_mm") if "nominal_mm" in t.data else None
    tolerance = _limits(t, "tolerance_mm", t.raw("tolerance_mm")) if "tolerance_mm" in t.data else None
    if tolerance is not None and nominal is None:
        t.fail("tolerance_mm", "a tolerance needs the nominal_mm it is about")
    t.finish()
    return Derived(name, kind, tuple(between), nominal, t.lines.entry("derived", t.index), tolerance)


def check_reach(program: Program, machine) -> None:
    """Every approach's start and end, and the clearance moves above each start, within the
    machine's limits, or a ProgramError naming the point. Sets the default safe height: above
    every start and every solid's top (a sphere's, a pointed cone's) by the pre-position distance."""
    s, ball = program.settings, machine.probe.ball_diameter / 2
    ends = [(f, k, approach(p, -n, ball, s.prepos_mm, s.overtravel_mm))
            for f in program.features for k, (p, n) in enumerate(zip(f.points, f.normals, strict=True))]
    if s.safe_z_mm is None:
        tops = [KINDS[f.kind].top_mm(f.nominal, ball) for f in program.features]
        s.safe_z_mm = max([e[2][0][2] for e in ends] + [z for z in tops if z is not None]) + s.prepos_mm
    for f, k, (start, end) in ends:
        above = np.array([start[0], start[1], max(start[2], s.safe_z_mm)])
        for P, what in ((start, "approach start"), (end, "approach end"), (above, "clearance move")):
            try:
                machine.inverse(P)
            except ReachError as exc:
                raise ProgramError(program.source, f.line, f"feature '{f.name}' point {k + 1}",
                                   f"{what} ({P[0]:.3f}, {P[1]:.3f}, {P[2]:.3f}) mm is out of reach: {exc}") from None
