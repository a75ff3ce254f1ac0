"""Running a program: travel between approaches clear of the nominal features, probe every
point, fit every feature, derive the characteristics.

The runner drives a *prober*: anything with ``where() -> (3,)``, ``move(P, tol)`` and
``probe(point, direction, prepos_mm, overtravel_mm, feature) -> Measured``, whether the
Sequencer on a local link (:class:`LocalProber`) or a daemon over zenoh
(:class:`microcmm.measure.remote.DaemonProber`). The prober journals each point before it
returns it.
"""

from __future__ import annotations

import getpass
import time
from dataclasses import dataclass, field, replace

import numpy as np

from .. import thermal
from ..fit import UnderConstrained
from ..journal import journal_thermal, probed_point
from ..sequencer import approach
from . import alignment, constructed, geometric, header, results
from .derived import DERIVED
from .kinds import KINDS

TRAVEL_TOL = 0.5  # mm: clearance moves need no laser correction
CLEAR_MARGIN = 1.0  # mm between the ball and a nominal feature on a travel move: the machine errs by tenths
LEAD_IN_MM = (2.0, 4.0, 8.0, 16.0, 32.0)  # how far out along a probing line a descent may end, nearest first


@dataclass
class Measured:
    hit: bool
    point: np.ndarray | None  # (3,) mm, surface point (ball radius compensated)
    cov: np.ndarray | None  # (3, 3) mm²
    journal_id: int | None = None
    # (9,): motor and laser readings (mm) at the trigger and each motor's direction of approach (±1, 0 not
    # known), where the prober gives them
    readings: np.ndarray | None = None
    thermal: dict | None = None  # "leg_C", "part_C" (°C), "leg_correction_mm" (3,): where the machine corrects


@dataclass
class FeatureResult:
    feature: object
    points: np.ndarray  # (n, 3) mm, the hits
    covs: np.ndarray  # (n, 3, 3) mm²
    missed: int
    fit: object | None
    error: str | None = None
    readings: np.ndarray | None = None  # (n, 9): each hit's readings and directions (Measured's), where given
    # each hit's "leg_C", "part_C" (n,) °C, "leg_correction_mm" (n, 3), "part_scale" (n,): where corrected
    thermal: dict | None = None


@dataclass
class Results:
    program: object
    features: list[FeatureResult]
    rows: list = field(default_factory=list)
    header: object = None  # ``header.Header``: who, when, on what; set by whoever ran the program
    frame: tuple | None = None  # ``(R, t)``: the part on the machine, where the program places one
    part_features: list | None = None  # the features in part coordinates, where the program places a part

    def as_dict(self) -> dict:
        return {"program": self.program.name, "header": None if self.header is None else self.header.as_dict(),
                "thermal": thermal_summary(self.features),
                "rows": [r.as_dict() for r in self.rows],
                "features": [{"name": f.feature.name, "kind": f.feature.kind, "points": len(f.points),
                              "missed": f.missed, "error": f.error,
                              "rms_mm": None if f.fit is None else f.fit.rms} for f in self.features]}


class LocalProber:
    """The Sequencer on a controller link; points journaled when ``journal`` is given."""

    def __init__(self, sequencer, journal=None, program: str = ""):
        self.seq, self.journal, self.program = sequencer, journal, program
        self.run_id: int | None = None

    def begin_run(self, program, operator: str, serial: str) -> int | None:
        """A run record in the journal (None without one): its points will carry its id."""
        if self.journal is not None:
            self.run_id = self.journal.begin_run(program.name, program.sha256, self.seq.m.sha256, operator, serial)
        return self.run_id

    def end_run(self, state: str, note: str = "") -> None:
        if self.journal is not None and self.run_id is not None:
            self.journal.end_run(self.run_id, state, note)
        self.run_id = None

    def where(self):
        return self.seq.where()[0]

    def move(self, P, tol):
        self.seq.move_to(P, tol=tol)

    def probe(self, point, direction, prepos_mm, overtravel_mm, feature=""):
        r = self.seq.probe(point, direction, prepos_mm, overtravel_mm)
        if not r.hit:
            return Measured(False, None, None)
        jid = None
        if self.journal is not None:
            point = probed_point(r, self.seq.estimator, self.seq.m.sha256, self.program, feature)
            point.run_id = self.run_id
            jid = self.journal.record(point)
        return Measured(True, r.point, r.cov, jid, None if r.readings is None else np.concatenate(r.readings),
                        journal_thermal(r.thermal or {}) or None)


def path_is_clear(a, b, solids, ball_r: float) -> bool:
    """Whether the straight move ``a → b`` keeps the ball clear of every solid (a nominal feature, a
    declared object: anything with ``clearance(P, ball_r)``)."""
    P = a + np.linspace(0, 1, 65)[:, None] * (b - a)
    return all(np.min(s.clearance(P, ball_r)) >= CLEAR_MARGIN for s in solids)


def around(a, b, feature, solids, ball_r, depth: int = 3):
    """Waypoints ``[(3,), ...]`` from ``a`` to ``b`` round a feature's solid (a sphere, a boss, a cone),
    clear of every solid, or None: each split pushes the chord's middle out to the ends' distance
    from the feature's centre or axis (plus the margin)."""
    if path_is_clear(a, b, solids, ball_r):
        return [b]
    detour = KINDS[feature.kind].detour(feature.nominal)
    if depth == 0 or detour is None:
        return None
    c, axis = detour
    mid = 0.5 * (a + b) - c
    if axis is not None:  # out from the axis, not from the centre
        c = c + (mid @ axis) * axis
        mid = 0.5 * (a + b) - c
    r = max(np.linalg.norm(a - c), np.linalg.norm(b - c)) + CLEAR_MARGIN
    if np.linalg.norm(mid) < 1e-9 * r:  # a and b opposite: over the top
        chord = (b - a) / np.linalg.norm(b - a)
        mid = np.array([0.0, 0.0, 1.0]) - chord[2] * chord
        if np.linalg.norm(mid) < 1e-9:
            return None
    via = c + r * mid / np.linalg.norm(mid)
    first, second = around(a, via, feature, solids, ball_r, depth - 1), around(via, b, feature, solids,
                                                                               ball_r, depth - 1)
    return None if first is None or second is None else first + second


def descent(target, normal, solids, ball_r: float, safe_z: float):
    """Waypoints ``[(3,), ...]`` from the safe height down to an approach start ``target``: straight down
    where that is clear, else down to a lead-in further out along the probing line (``normal``, outward)
    and in along it (a face turned down, under its own edge); None when neither is clear."""
    over = target.copy()
    over[2] = max(safe_z, target[2])
    if path_is_clear(over, target, solids, ball_r):
        return [over, target]
    for k in LEAD_IN_MM:
        lead = target + k * np.asarray(normal, dtype=float)
        above = lead.copy()
        above[2] = max(safe_z, lead[2])
        if path_is_clear(above, lead, solids, ball_r) and path_is_clear(lead, target, solids, ball_r):
            return [above, lead, target]
    return None


def hop(a, b, solids, ball_r: float, safe_z: float):
    """Waypoints ``[(3,), ...]`` from ``a`` to ``b`` over what stands between them: up to the lowest
    height (in 2 mm steps, below the safe height) from which across and down are clear; None when only
    the safe height is."""
    for z in np.arange(max(a[2], b[2]), safe_z, 2.0):
        up, over = a.copy(), b.copy()
        up[2] = over[2] = z
        if all(path_is_clear(p, q, solids, ball_r) for p, q in ((a, up), (up, over), (over, b))):
            return [up, over, b]
    return None


def travel(prober, here, target, program, feature, ball_r, solids, normal, near: bool = False):
    """Go to ``target``, an approach start along ``normal`` (outward). Within a feature (``feature`` not
    None) straight or round it where that keeps clear of ``solids``; between features that ``solids``
    model whole (``near``: faces of a step gauge, its teeth solids) over them (:func:`hop`); otherwise
    up to the safe height, across, and down (:func:`descent`)."""
    route = around(here, target, feature, solids, ball_r) if feature is not None else None
    if route is None and near:
        route = hop(here, target, solids, ball_r, program.settings.safe_z_mm)
    if route is None:
        up = here.copy()
        up[2] = max(program.settings.safe_z_mm, here[2], target[2])
        route = [up, *(descent(target, normal, solids, ball_r, up[2]) or [target])]
    for P in route[:-1] if route[-1] is target else route:
        prober.move(P, TRAVEL_TOL)  # the probe's own move to its start is the last leg


def out_of(prober, here, normal, solids, ball_r: float, safe_z: float) -> np.ndarray:
    """Leave an approach start ``here`` (3,) mm the way a descent would come in: a face turned down
    (its solid above) out along its probing line (``normal``, outward) first; returns where the tip is."""
    route = descent(here, normal, solids, ball_r, max(safe_z, here[2]))
    if route is not None and len(route) == 3:
        here = route[1]
        prober.move(here, TRAVEL_TOL)
    return here


def probe_feature(prober, program, feature, here, ball_r, on_point=None, near: bool = False):
    """Probe every point of ``feature`` (``repeats`` times); returns (FeatureResult, where the tip is).
    ``near``: the tip is at another face of the same step gauge, whose teeth travel hops over."""
    s = program.settings
    solids = program.solids_at(feature.position)
    pts, covs, readings, temps, missed = [], [], [], [], 0
    for _ in range(s.repeats):
        for p, n in zip(feature.points, feature.normals, strict=True):
            start, _ = approach(p, -n, ball_r, s.prepos_mm, s.overtravel_mm)
            first = not len(pts) + missed
            travel(prober, here, start, program, None if first else feature, ball_r, solids, n, near and first)
            m = prober.probe(p, -n, s.prepos_mm, s.overtravel_mm, feature.name)
            here = start
            if m.hit:
                pts.append(m.point)
                covs.append(m.cov)
                readings.append(m.readings)
                temps.append(m.thermal)
            else:
                missed += 1
            if on_point:
                on_point(feature, m)
    here = out_of(prober, here, n, solids, ball_r, s.safe_z_mm)
    R = np.array(readings).reshape(-1, 9) if all(r is not None for r in readings) else None
    return feature_result(program, feature, pts, covs, missed, R, temps), here


def leave(prober, program, here) -> np.ndarray:
    """Up to the safe height from ``here`` (3,) mm, out of the way; returns where the tip is then."""
    safe = program.settings.safe_z_mm
    if safe is None or here[2] >= safe:
        return here
    up = np.array([here[0], here[1], safe])
    prober.move(up, TRAVEL_TOL)
    return up


def feature_result(program, feature, points, covs, missed: int, readings=None, temps=()) -> FeatureResult:
    """The feature fitted from its hits ``points (n, 3)`` mm, ``covs (n, 3, 3)`` mm², brought to 20 °C
    first where the program gives the part's coefficient (``[settings] part_cte_per_K``) and every hit
    its part temperature (``temps``: each hit's thermal record, :data:`journal.THERMAL_KEYS`)."""
    P, C = np.array(points, dtype=float).reshape(-1, 3), np.array(covs, dtype=float).reshape(-1, 3, 3)
    th = None
    if len(temps) and all(t for t in temps):
        th = {"leg_C": np.array([t["leg_C"] for t in temps]), "part_C": np.array([t["part_C"] for t in temps]),
              "leg_correction_mm": np.array([t["leg_correction_mm"] for t in temps])}
        cte = program.settings.part_cte_per_K
        th["part_scale"] = np.ones(len(P)) if cte is None else thermal.part_scale(th["part_C"], cte)
        c = part_centre(program)  # the part expands about its middle: sizes, distances and forms scale
        P = c + (P - c) * th["part_scale"][:, None]
    try:
        return FeatureResult(feature, P, C, missed, KINDS[feature.kind].fit(P, C, feature.nominal), readings=readings,
                             thermal=th)
    except UnderConstrained as exc:
        return FeatureResult(feature, P, C, missed, None, str(exc), readings, th)


def part_centre(program) -> np.ndarray:
    """``(3,)`` mm: the middle of every nominal point of the program, about which the part expands."""
    return np.concatenate([np.asarray(f.points, dtype=float).reshape(-1, 3) for f in program.features]).mean(axis=0)


def thermal_summary(features: list[FeatureResult]) -> dict | None:
    """The temperatures over a run and the corrections they brought (ranges over its hits), or None
    where nothing was corrected: legs and part (°C), the laser correction (µm), the part's scale (ppm)."""
    th = [f.thermal for f in features if f.thermal is not None and len(f.points)]
    if not th:
        return None
    cat = {k: np.concatenate([t[k].ravel() for t in th]) for k in th[0]}
    span = lambda v: [float(np.min(v)), float(np.max(v))]  # noqa: E731
    return {"leg_C": span(cat["leg_C"]), "part_C": span(cat["part_C"]),
            "leg_correction_um": span(1e3 * cat["leg_correction_mm"]),
            "part_scale_ppm": span(1e6 * (cat["part_scale"] - 1))}


def measure(program, prober, ball_r: float, on_point=None, error_model=None, on_feature=None, operator=None,
            serial: str = "") -> Results:
    """Run ``program`` on ``prober``; ``on_point(feature, Measured)`` after each approach (progress),
    ``on_feature(FeatureResult)`` after each feature's fit (its rows can be shown as they come).

    ``error_model``: ``(machine, estimator, budget)`` the points were computed with; with it every
    U also covers the budget's errors as shared by all points (see :func:`evaluate`), and the
    results carry their ``header`` (``operator``, default the login name; the part's ``serial``).

    The run is a record in the prober's journal (where it keeps one: ``begin_run``/``end_run``), ended
    complete, interrupted (Ctrl-C, a stop) or failed (an error, named), so that a report made later
    from the journal is made from this run alone and says how it ended.
    """
    started = time.time()
    operator = operator or getpass.getuser()
    run_id = prober.begin_run(program, operator, serial)
    state, note = "failed", ""
    try:
        here = np.asarray(prober.where(), dtype=float)
        out = []
        for f in program.features:
            r, here = probe_feature(prober, program, f, here, ball_r, on_point)
            out.append(r)
            if on_feature:
                on_feature(r)
        leave(prober, program, here)  # the probe clear of the table for whatever comes next
        state = "complete"
    except KeyboardInterrupt:
        state, note = "interrupted", "stopped by the operator (Ctrl-C)"
        raise
    except BaseException as exc:
        note = f"{type(exc).__name__}: {exc}"[:500]
        raise
    finally:
        prober.end_run(state, note)
    res = evaluate(program, out, error_model)
    if error_model is not None:
        machine, estimator, budget = error_model
        res.header = header.make(program, machine, started, time.time(), operator, serial, estimator, budget,
                                 thermal_summary(out), run=run_id, run_state=state)
    return res


def feature_rows(feature, fit) -> list:
    """The rows (``results.Row``) of one fitted feature with the program's tolerances attached."""
    rows = KINDS[feature.kind].rows(feature, fit)
    units = KINDS[feature.kind].units
    for r in rows:
        r.tolerance = feature.tolerances.get(r.characteristic)
        r.unit = units.get(r.characteristic, "mm")
    return rows


def minimum_zone(kind: str, points, fit, nominal):
    """The minimum zone (``fit.zone.Zone``) of a plane's flatness, a circle's roundness (in its fitted
    plane, from its least-squares centre), a line's straightness (in the plane of its direction and
    its nominal surface normal), a sphere's form, a cylinder's cylindricity and a cone's form (from their
    least squares fits); None where the points are too few for the zone to be more than its fit's range."""
    from ..fit import zone

    P = np.asarray(points, dtype=float)
    if kind == "plane":
        return zone.flatness(P)
    if kind == "circle":
        e1, e2 = fit.extra["frame"]
        c = fit.params["centre"]
        return zone.roundness(np.column_stack([(P - c) @ e1, (P - c) @ e2]), centre=np.zeros(2))
    if kind == "line":
        d, n = fit.params["direction"], nominal["normal"]
        n = n - (n @ d) * d
        return zone.straightness(np.column_stack([(P - fit.params["point"]) @ d, P @ (n / np.linalg.norm(n))]))
    if kind == "sphere" and len(P) > 4:
        return zone.sphericity(P, fit.params["centre"])
    if kind == "cylinder" and len(P) > 5:
        return zone.cylindricity(P, fit.params["point"], fit.params["direction"])
    if kind == "cone" and len(P) > 6:
        return zone.conicity(P, fit.params["apex"], fit.params["direction"], fit.params["half_angle"])
    return None


def with_noise_floor(rows, f: FeatureResult, zones: bool = True) -> list:
    """``rows`` with each form row as ISO 1101 defines it where this project computes it (the minimum
    zone of a plane, a circle, a line, a sphere, a cylinder; least squares' range in the note) and with
    its noise floor from ``f``'s points (their σ along the feature's normals).

    A form the program tolerates (a drawing's ⏥, ○, ⌭ …) is a zone like any geometric tolerance: its U
    by draws of the points (:func:`drawn_u95`, which computes its minimum zone even where ``zones`` is
    False) and ISO 14253-1's one-sided verdict. An untoleranced form states its noise floor only: its U
    would cost every measurement the draws."""
    forms = [r for r in rows if r.characteristic in results.FORMS]
    if forms and len(f.points):
        floor = results.noise_floor(f.covs, KINDS[f.feature.kind].normals(f.feature.nominal, f.points))
        toleranced = any(r.tolerance is not None for r in forms)
        zone = minimum_zone(f.feature.kind, f.points, f.fit, f.feature.nominal) \
            if (zones or toleranced) and len(f.points) > 2 else None
        for r in forms:
            words = [r.note]
            if zone is not None:
                words = [f"minimum zone; least squares {r.measured * 1e3:.1f} µm"]
                r.measured = zone.width
                r.zone = r.by_draws = r.tolerance is not None
            r.noise_floor = floor
            r.note = "; ".join(x for x in (*words, f"noise floor {floor * 1e3:.1f} µm") if x)
    return rows


def _machine_rows(program, features: list[FeatureResult], zones: bool = True) -> list:
    """The rows of fitted features and of the derived characteristics, in the fits' coordinates."""
    rows = []
    by_name = {f.feature.name: f for f in features}
    for f in features:
        if f.fit is None:
            rows.append(results.Row(f.feature.name, f.feature.kind, None, None, None, f"not determined: {f.error}"))
        else:
            rows.extend(with_noise_floor(feature_rows(f.feature, f.fit), f, zones))
    for c in program.constructions:
        feature = constructed.feature(c, {n: r.feature for n, r in by_name.items()})
        empty = (np.zeros((0, 3)), np.zeros((0, 3, 3)), 0)
        if any(by_name[n].fit is None for n in c.parents):
            by_name[c.name] = FeatureResult(feature, *empty, None, "a feature it is made of was not determined")
            rows.append(results.Row(c.name, c.kind, None, None, None, f"not determined: {by_name[c.name].error}"))
            continue
        geometry = constructed.measured(c, by_name, feature.nominal)
        by_name[c.name] = FeatureResult(feature, *empty, geometry)
        rows.extend(constructed.rows(c, feature, geometry))
    made = {c.name for c in program.constructions}
    for d in program.derived:
        a, b = (by_name[n].fit for n in d.features)
        if a is None or b is None:
            rows.append(results.Row(d.name, d.kind, d.nominal, None, None, "a feature was not determined",
                                    d.tolerance))
        else:
            row = DERIVED[d.kind](d, a, b)
            row.tolerance = d.tolerance
            row.by_draws = any(n in made for n in d.features)
            rows.append(row)
    return rows + geometric.rows(program, by_name, with_bonus=zones)


ALIGNMENT = "alignment"  # the rows of the measured part frame: its origin and rotation on the machine


def _part_frame(program, features: list[FeatureResult]):
    """``(R, t, rows)``: the part frame (measured by the alignment, else the nominal placement) and the
    alignment's own rows; ``R`` None when an alignment feature was not determined."""
    place = program.placement
    if program.alignment is None:
        return place.R, place.t, []
    spec = program.alignment
    by_name = {f.feature.name: f for f in features}
    used = {spec.primary, spec.secondary, *spec.origin}
    missing = sorted(n for n in used if by_name[n].fit is None)
    labels = [*(f"origin {a}" for a in "xyz"), "rotation"]
    if missing:
        return None, None, [results.Row(ALIGNMENT, c, None, None, None, f"not determined: {', '.join(missing)}")
                            for c in labels]
    feats = {n: by_name[n].feature for n in used}
    R, t = alignment.frame(spec, feats, {n: by_name[n].fit for n in used})
    rows = [results.Row(ALIGNMENT, labels[k], float(place.t[k]), float(t[k]), None, "part origin, machine mm")
            for k in range(3)]
    rows.append(results.Row(ALIGNMENT, "rotation", 0.0, alignment.rotation_deg(place.R.T @ R), None,
                            "from the nominal placement", unit="deg"))
    return R, t, rows


def _in_part(f: FeatureResult, R, t) -> FeatureResult:
    """A feature's points and fit in part coordinates, against its nominal there."""
    feature = replace(f.feature, nominal=f.feature.part_nominal)
    P, C = alignment.to_part(f.points, f.covs, R, t)
    if f.fit is None:
        return FeatureResult(feature, P, C, f.missed, None, f.error)
    return FeatureResult(feature, P, C, f.missed, KINDS[feature.kind].fit(P, C, feature.nominal))


def _part_view(program, features: list[FeatureResult], zones: bool = True):
    """``(rows, frame, part_features)``: every row, and where the program places a part the frame
    ``(R, t)`` and the features in part coordinates (None where the alignment was not determined)."""
    if program.placement is None:
        return _machine_rows(program, features, zones), None, None
    R, t, rows = _part_frame(program, features)
    if R is None:
        part = [FeatureResult(replace(f.feature, nominal=f.feature.part_nominal), f.points, f.covs, f.missed, None,
                              "the alignment was not determined") for f in features]
        return rows + _machine_rows(program, part, zones), None, None
    part = [_in_part(f, R, t) for f in features]
    return rows + _machine_rows(program, part, zones), (R, t), part


def _rows(program, features: list[FeatureResult], zones: bool = True) -> list:
    """Every row: in machine coordinates, or in part coordinates where the program places a part
    (through its measured alignment, with the alignment's own rows first). ``zones`` False: forms are
    least squares' range (the U loops below, which never use a form's value, skip their zones' LPs)."""
    return _part_view(program, features, zones)[0]


def point_u95(program, features: list[FeatureResult], n_rows: int) -> list:
    """Each of the ``n_rows`` rows' U (k = 2) from every point's own covariance, through everything the
    row depends on (the alignment's fits as well as its own): each point moves by ± one σ along each
    principal direction of its covariance, its feature is fitted again, every row follows; the
    changes add in quadrature (central differences; the points are independent)."""
    var = np.zeros(n_rows)
    for i, f in enumerate(features):
        if f.fit is None:
            continue
        kind = KINDS[f.feature.kind]
        for k, C in enumerate(f.covs):
            lam, vec = np.linalg.eigh(C)
            for s, v in zip(np.sqrt(np.clip(lam, 0, None)), vec.T, strict=True):
                rows = []
                for sign in (1, -1):  # only this point's feature is fitted again
                    P = f.points.copy()
                    P[k] += sign * s * v
                    moved = FeatureResult(f.feature, P, f.covs, f.missed, kind.fit(P, f.covs, f.feature.nominal))
                    rows.append(_rows(program, [*features[:i], moved, *features[i + 1:]], zones=False))
                var += np.square([0.0 if u.measured is None or d.measured is None else 0.5 * (u.measured - d.measured)
                                  for u, d in zip(*rows, strict=True)])
    return [results.K95 * float(np.sqrt(v)) for v in var]


ZONE_DRAWS = 100  # Monte Carlo draws for a zone's U: its standard deviation to about 7 %


def drawn_u95(program, features: list[FeatureResult], n_rows: int, draws: int | None = None, seed: int = 0) -> list:
    """Each of the ``n_rows`` rows' U (k = 2) as twice the standard deviation of its value over ``draws``
    (None: :data:`ZONE_DRAWS`) sets of points, each point drawn from its own covariance, every feature fitted again (GUM
    Supplement 1, seeded: the same points give the same U). For what is a maximum or a range (a
    geometric tolerance's zone, a minimax datum), whose value one extreme point sets: central
    differences (:func:`point_u95`) count every point near an extreme as if it alone were there, and
    overstate U by up to 1.6 times."""
    rng, draws = np.random.default_rng(seed), draws or ZONE_DRAWS
    roots = [np.einsum("nij,nj->nij", vec, np.sqrt(np.clip(lam, 0, None)))
             for lam, vec in (np.linalg.eigh(f.covs) for f in features)]  # (n, 3, 3): C = L Lᵀ
    values = np.full((draws, n_rows), np.nan)
    for k in range(draws):
        shifts = [np.einsum("nij,nj->ni", L, rng.standard_normal((len(L), 3))) for L in roots]
        rows = _rows(program, _refit(features, shifts), zones=False)
        values[k] = [np.nan if r.measured is None else r.measured for r in rows]
    return [results.K95 * float(np.std(v, ddof=1)) if np.all(np.isfinite(v)) else None for v in values.T]


def _refit(features: list[FeatureResult], shifts) -> list[FeatureResult]:
    """The features fitted again with every point moved by ``shifts`` (one (n_f, 3) array per feature)."""
    return [FeatureResult(f.feature, f.points + d, f.covs, f.missed, KINDS[f.feature.kind].fit(f.points + d, f.covs,
                                                                                     f.feature.nominal))
            if f.fit is not None else f for f, d in zip(features, shifts, strict=True)]


def systematic_u95(program, features: list[FeatureResult], machine, estimator: str, budget: str) -> list:
    """Each characteristic's U (k = 2) from the budget's errors taken as shared by every point of the
    measurement: each source moves all points at once by its one-σ effect there (the AM's
    Jacobian at each point), every feature is fitted again, and the characteristics' changes add
    in quadrature (central differences; the fits are smooth)."""
    from ..uncertainty import ESTIMATORS, analytical, pose_at
    from ..uncertainty.report import sources

    sv = sources(machine, budget)
    J = [analytical(ESTIMATORS[estimator], machine, pose_at(machine, f.points), sv).J * sv.sigma
         if len(f.points) else np.zeros((0, 3, len(sv.sigma))) for f in features]  # (n_f, 3, 24) mm per σ
    var = 0.0
    for k in range(len(sv.sigma)):
        up = _rows(program, _refit(features, [j[:, :, k] for j in J]), zones=False)
        down = _rows(program, _refit(features, [-j[:, :, k] for j in J]), zones=False)
        half = [0.0 if u.measured is None or d.measured is None else 0.5 * (u.measured - d.measured)
                for u, d in zip(up, down, strict=True)]
        var = var + np.square(half)
    return [results.K95 * float(np.sqrt(v)) for v in var]


def evaluate(program, features: list[FeatureResult], error_model=None) -> Results:
    """Characteristic rows of fitted features and the derived characteristics.

    U is propagated from the points' covariances as independent (with an alignment by
    :func:`point_u95`, through the alignment too; a geometric tolerance's by :func:`drawn_u95`,
    through its datums); with ``error_model``
    ``(machine, estimator, budget)`` it is the larger of that and :func:`systematic_u95`: shared
    errors cancel in a length but do not average out in a location, so neither alone is safe.
    """
    rows, frame, part = _part_view(program, features)
    if program.alignment is not None:  # the alignment's uncertainty enters every row in part coordinates
        for row, u in zip(rows, point_u95(program, features, len(rows)), strict=True):
            if not row.by_draws and (row.U95 is not None or row.feature == ALIGNMENT):
                row.U95 = u
    if any(row.by_draws for row in rows):
        for row, u in zip(rows, drawn_u95(program, features, len(rows)), strict=True):
            if row.by_draws and row.measured is not None:
                row.U95 = u
    if error_model is not None:
        for row, u_sys in zip(rows, systematic_u95(program, features, *error_model), strict=True):
            if row.U95 is not None:
                row.U95 = max(row.U95, u_sys)
    return Results(program, features, rows, frame=frame, part_features=part)
