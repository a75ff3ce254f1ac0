"""Geometric tolerances to datums (ISO 1101, ISO 5459): each characteristic against the value its
known true geometry gives in closed form, the minimax datum against a linear programme solved
independently, U against the scatter of repeated noisy measurements, and the program's refusals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linprog

from microcmm import Machine
from microcmm.measure import ProgramError, evaluate, load, run
from microcmm.measure import datums as dat
from microcmm.measure.kinds import KINDS
from microcmm.measure.run import FeatureResult, _part_view, _rows

PROGRAM = Path(__file__).parent / "programs" / "datums.toml"
PHI, ALPHA, THETA, BETA = 2e-3, 1e-3, 1e-3, 1.5e-3  # rad: the side's, the bore's, the step's, the slope's tilts
BORE_SHIFT = np.array([0.01, -0.02, 0.0])  # mm
BORE_DIAMETER = 4.03  # mm (nominal 4, limits 0 … +0.05: maximum material 4.00)
ORIGIN = np.array([35.0, -213.2315, -31.0])  # the program's placement (its axes the machine's)


@pytest.fixture(scope="module")
def machine():
    return Machine.load()


@pytest.fixture(scope="module")
def program(machine):
    return load(PROGRAM, machine)


@pytest.fixture
def few_draws(monkeypatch):
    """Tests of values, not of U: a few Monte Carlo draws make U (ZONE_DRAWS is tested below)."""
    monkeypatch.setattr(run, "ZONE_DRAWS", 8)


def _rot(axis: str, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])}[axis]


def true_part_points(f) -> np.ndarray:
    """The feature's targets (part mm) on its true surface: each turned about its nominal centre."""
    part = f.part_nominal
    targets = f.points - ORIGIN  # the placement: axes square, this origin
    if f.name in ("top", "front"):
        return targets
    c = part.get("point", part.get("centre"))
    if f.name == "side":
        return (targets - c) @ _rot("y", PHI).T + c
    if f.name == "step":
        return (targets - c) @ _rot("y", THETA).T + c + [0, 0, 0.004]
    if f.name == "slope":
        return (targets - c) @ _rot("x", BETA).T + c
    assert f.name == "bore", f.name
    v = targets - c
    along = (v @ [0, 0, 1])[:, None] * np.array([0, 0, 1.0])
    v = along + (v - along) * BORE_DIAMETER / 4.0
    return v @ _rot("x", ALPHA).T + c + BORE_SHIFT


def measured(program, sigma: float = 0.0, rng=None, change=None) -> list[FeatureResult]:
    """FeatureResults on the machine from the true part points (``change(f, P)`` applied), noise σ mm."""
    part = [true_part_points(f) if change is None else change(f, true_part_points(f)) for f in program.features]
    return measured_at(program, part, sigma, rng)


def by(rows):
    return {(r.feature, r.characteristic): r for r in rows}


def test_each_characteristic_is_its_true_geometrys_closed_form(program, few_draws):
    rows = by(evaluate(program, measured(program)).rows)
    assert rows[("step", "parallelism A")].measured == pytest.approx(4 * np.sin(THETA), abs=1e-10)
    assert rows[("side", "perpendicularity A")].measured == pytest.approx(6 * np.sin(PHI), abs=1e-10)
    assert rows[("bore", "perpendicularity A")].measured == pytest.approx(5 * np.sin(ALPHA), abs=1e-10)
    step_e = 0.004 + 2 * np.sin(THETA)  # the step's largest distance from its nominal plane
    assert rows[("step", "profile A|B|C")].measured == pytest.approx(2 * step_e, abs=1e-10)
    assert rows[("step", "position A")].measured == pytest.approx(2 * step_e, abs=1e-10)
    # B, a secondary turning only about A, touches the side's outermost point: the frame's origin moves
    # 3 sin φ along x; the bore's ends, 2.5 mm either side of its centre, lean by α in y
    dx, dy = BORE_SHIFT[0] - 3 * np.sin(PHI), -BORE_SHIFT[1] + 2.5 * np.sin(ALPHA)
    pos = rows[("bore", "position A|B|C")]
    assert pos.measured == pytest.approx(2 * np.hypot(dx, dy), abs=1e-9)
    assert pos.tolerance == pytest.approx((0.0, 0.05 + BORE_DIAMETER - 4.0), abs=1e-9)  # MMC's bonus
    assert "bonus 0.0300 mm" in pos.note and "A: top, minimax" in pos.note, pos.note
    assert pos.note.startswith("⌖ Ø0.05 Ⓜ A B C;"), pos.note  # the drawing's feature control frame
    assert rows[("step", "parallelism A")].note.startswith("∥ 0.01 A;"), rows[("step", "parallelism A")].note
    # angularity: the slope's normal kept at its nominal 60° to A; turning it about A only widens
    slope = next(f for f in program.features if f.name == "slope")
    n = slope.part_nominal["normal"]
    direct = float(np.ptp(true_part_points(slope) @ n))
    assert rows[("slope", "angularity A")].measured == pytest.approx(direct, abs=1e-10)
    assert direct == pytest.approx(4 * np.sin(BETA), rel=0.05)
    for key, verdict in [(("step", "parallelism A"), "pass"), (("bore", "perpendicularity A"), "pass"),
                         (("side", "perpendicularity A"), "fail")]:  # 12 µm in a 10 µm zone
        assert rows[key].verdict == verdict, (key, rows[key])


def test_a_turn_about_the_primary_is_free_unless_a_secondary_clocks_it(program, few_draws):
    """The side turned about z: perpendicular to A alone the zone turns with it (0); as datum B its
    minimax normal follows the turn, so the frame A|B|C turns too."""
    def twist(f, P):
        if f.name != "side":
            return P
        c = np.array([0.0, -5.0, -4.0])
        g = np.array([[np.cos(3e-3), -np.sin(3e-3), 0], [np.sin(3e-3), np.cos(3e-3), 0], [0, 0, 1]])
        return (P - c) @ g.T + c

    feats = measured(program, change=twist)
    rows = by(evaluate(program, feats).rows)
    assert rows[("side", "perpendicularity A")].measured == pytest.approx(6 * np.sin(PHI), abs=2e-7)
    _, _, part = _part_view(program, feats)
    by_name = {r.feature.name: r for r in part}
    frame = dat.frame(("A", "B", "C"), program.datums, {n: r.feature for n, r in by_name.items()}, by_name)
    assert np.degrees(np.arctan2(frame.R[1, 0], frame.R[0, 0])) == pytest.approx(np.degrees(3e-3), abs=1e-6)
    assert frame.free_rotation is None and len(frame.free_translations) == 0
    only_a = dat.frame(("A",), program.datums, {n: r.feature for n, r in by_name.items()}, by_name)
    assert only_a.free_rotation is not None and len(only_a.free_translations) == 2


def test_the_minimax_datum_is_the_linear_programmes_tangent_plane(program):
    """A top with a high corner (outward, +z): the datum touches the material's outside and its largest
    distance to the points is least; solved again by HiGHS as z_i ≤ a x_i + b y_i + c, minimise the
    largest a x_i + b y_i + c − z_i (vertical distances: the tilt is µrad, the cosine 1 − 1e-10)."""
    rng = np.random.default_rng(7)

    def bumpy(f, P):
        if f.name != "top":
            return P
        dz = rng.uniform(-2e-3, 0, len(P))
        dz[0] = 5e-3  # the high corner
        return P + np.outer(dz, [0, 0, 1])

    feats = measured(program, change=bumpy)
    _, _, part = _part_view(program, feats)
    by_name = {r.feature.name: r for r in part}
    top = by_name["top"].points
    n = len(top)
    # variables a, b, c, h
    A_ub = np.vstack((np.column_stack((-top[:, 0], -top[:, 1], -np.ones(n), np.zeros(n))),
                      np.column_stack((top[:, 0], top[:, 1], np.ones(n), -np.ones(n)))))
    b_ub = np.concatenate((-top[:, 2], top[:, 2]))
    lp = linprog([0, 0, 0, 1], A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * 4, method="highs")
    a, b, c, _ = lp.x
    normal = np.array([-a, -b, 1.0]) / np.linalg.norm([-a, -b, 1.0])
    features = {k: r.feature for k, r in by_name.items()}
    mm = dat.frame(("A",), program.datums, features, by_name)
    np.testing.assert_allclose(mm.R[:, 2], normal, atol=1e-9)
    assert (mm.R @ [0, 0, 0] + mm.t)[2] == pytest.approx(c, abs=1e-9)  # the plane's height at the origin
    ls = dat.frame(("A",), {"A": dat.Datum("A", "top", "least-squares", 0)}, features, by_name)
    assert np.linalg.norm(ls.R[:, 2] - normal) > 1e-4  # least squares tilts elsewhere: the criterion matters


def test_a_bore_datum_is_its_largest_inscribed_cylinder_held_square_to_the_primary(program, few_draws):
    """Datum D the bore, secondary to the top A: three points of each ring a third of a turn apart on
    a circle moved by 8 and −5 µm, the others out in the material by 2 to 15 µm, most on one side
    (where least squares follows them). ISO 5459's minimax datum is the largest inscribed cylinder with
    its axis held square to A: the frame's origin moves by that circle's shift, to a nanometre; least
    squares' is microns off. The position's MMC bonus comes from that envelope's size too."""
    rng = np.random.default_rng(3)
    shift, R = np.array([0.008, -0.005, 0.0]), 2.015

    def lobed(f, P):
        if f.name != "bore":
            return P
        c = f.part_nominal["centre"]
        v = f.points - ORIGIN - c
        u = v * [1.0, 1.0, 0.0] / np.linalg.norm(v[:, :2], axis=1)[:, None]
        out = 0.002 + 0.013 * (1 + u[:, 0]) / 2 * rng.uniform(0.8, 1.0, len(v))  # most on the +x side
        bump = np.where(np.arange(len(v)) % 8 % 3 == 0, 0.0, out)
        return c + shift + v * [0, 0, 1.0] + (R + bump)[:, None] * u

    feats = measured(program, change=lobed)
    _, _, part = _part_view(program, feats)
    by_name = {r.feature.name: r for r in part}
    features = {k: r.feature for k, r in by_name.items()}
    for criterion, off in (("minimax", 1e-9), ("least-squares", None)):
        datums = {"A": program.datums["A"], "D": dat.Datum("D", "bore", criterion, 0)}
        frame = dat.frame(("A", "D"), datums, features, by_name)
        moved = frame.R @ features["bore"].part_nominal["centre"] + frame.t - features["bore"].part_nominal["centre"]
        if off is not None:
            np.testing.assert_allclose(moved[:2], shift[:2], atol=off, err_msg=str(frame.notes))
            assert "D: bore, minimax (maximum inscribed cylinder, Ø 4.0300 mm, its axis held by the datums " \
                   "before it)" in frame.notes, frame.notes
        else:
            assert np.linalg.norm(moved[:2] - shift[:2]) > 1e-3, moved  # the criterion matters
    assert len(frame.free_translations) == 0 and frame.free_rotation is not None
    # the position's MMC bonus from the same envelope (the hole's mating size, 4.030), not least squares'
    pos = by(evaluate(program, feats).rows)[("bore", "position A|B|C")]
    assert features["bore"].part_nominal is not None and by_name["bore"].fit.params["diameter"] > 2 * R + 2e-3
    assert pos.tolerance == pytest.approx((0.0, 0.05 + 2 * R - 4.0), abs=1e-9), pos
    assert "bonus 0.0300 mm from the mating envelope's size" in pos.note, pos.note


def test_u_matches_the_scatter_of_repeated_measurements(program):
    """U (k = 2) by Monte Carlo draws about one noisy measurement against the scatter of 100 others.
    Drawn about noisy points, an extreme several points share (B's outermost row, a range's ends)
    reads as one point's, so U may stand up to about a third above the scatter; never far below."""
    sigma = 0.001
    u = by(evaluate(program, measured(program, sigma, np.random.default_rng(11))).rows)
    keys = [k for k, r in u.items() if r.zone]  # the geometric tolerances and the tolerated forms
    assert len(keys) == len(program.geometric) + 1 and ("top", "flatness") in keys, keys
    rng = np.random.default_rng(12)
    samples = np.array([[by(_rows(program, measured(program, sigma, rng), zones=False))[k].measured for k in keys]
                        for _ in range(100)])
    ratios = {k: u[k].U95 / 2 / spread for k, spread in zip(keys, samples.std(axis=0), strict=True)}
    print("\nstated U/2 over the scatter of 100 repetitions: " + ", ".join(f"{k[0]} {k[1]} {r:.2f}"
                                                                      for k, r in ratios.items()))
    assert all(0.8 <= r <= 1.45 for r in ratios.values()), ratios


def test_a_zone_verdict_is_one_sided(program, few_draws):
    rows = by(evaluate(program, measured(program, 0.0005, np.random.default_rng(3))).rows)
    side = rows[("side", "perpendicularity A")]  # 12 µm against 10 µm
    assert side.measured > side.tolerance[1] and side.verdict in ("fail", "inconclusive")
    assert side.measured - side.U95 > side.tolerance[1] or side.verdict == "inconclusive"
    step = rows[("step", "parallelism A")]  # 4 µm against 10 µm: pass needs value + U ≤ 10 µm
    assert step.verdict == ("pass" if step.measured + step.U95 <= 0.01 else "inconclusive"), step


def write(tmp_path, old, new):
    text = PROGRAM.read_text()
    assert old in text, old
    p = tmp_path / "prog.toml"
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.mark.parametrize("old, new, field, why", [
    ('characteristic = "parallelism"', 'characteristic = "perpendicularity"', "characteristic",
     "that is parallelism"),
    ('datums = ["A"]\nzone_mm = 0.01', 'datums = ["D"]\nzone_mm = 0.01', "datums", "no datum 'D'"),
    ('material = "MMC"', 'material = "LMC"\nmaterial2 = 1', "material2", "unknown"),
    ('tolerance_mm = { diameter = [0.0, 0.05] }', '', "material", "tolerance_mm.diameter"),
    ('label = "A"\nfeature = "top"', 'label = "A"\nfeature = "top"\ncriterion = "mode"', "criterion",
     "minimax, least-squares"),
    ('label = "B"', 'label = "A"', "label", "defined twice"),
    ('characteristic = "angularity"', 'characteristic = "roundness"', "characteristic", "tolerance_mm"),
    ('feature = "step"\ndatums = ["A"]\nzone_mm = 0.01', 'feature = "top"\ndatums = ["A"]\nzone_mm = 0.01',
     "datums", "'top' itself"),
    ('zone_mm = 0.02\ndiameter = true', 'zone_mm = 0.02\ndiameter = false', "diameter", "needs a Ø zone"),
    ('feature = "step"\ndatums = ["A"]', 'feature = "step"\ndatums = []', "datums", "only a profile may have none"),
])
def test_a_bad_tolerance_is_refused_with_its_line(tmp_path, machine, old, new, field, why):
    with pytest.raises(ProgramError) as e:
        load(write(tmp_path, old, new), machine)
    assert field in e.value.field and why in e.value.reason, str(e.value)
    assert e.value.line, str(e.value)


def test_the_report_and_qif_carry_each_tolerance(program, machine, tmp_path, few_draws):
    import xml.etree.ElementTree as ET

    from microcmm.measure import header, qif, report
    from tests.host.measure.qifcheck import missing, schemas, validate

    res = evaluate(program, measured(program, 0.0005, np.random.default_rng(5)))
    res.header = header.make(program, machine, 1.8e9, 1.8e9 + 60, operator="test")
    report.write(res, machine, tmp_path, budget="prototype")
    md = (tmp_path / "report.md").read_text()
    row = next(r for r in res.rows if r.characteristic == "position A|B|C")
    assert f"| bore | position A\\|B\\|C | 0.0000 | {row.measured:.4f} |" in md, md
    assert f"≤ {row.tolerance[1]:.4f}" in md and "value + U is within it" in md  # the zone with its bonus; the rule
    root = ET.parse(qif.write(res, machine, tmp_path / "datums.qif")).getroot()
    q = f"{{{qif.NS}}}"
    by_id = {e.get("id"): e for e in root.iter() if e.get("id")}
    labels = {e.get("id"): e.findtext(f"{q}DatumLabel") for e in root.iter(f"{q}DatumDefinition")}
    assert sorted(labels.values()) == ["A", "B", "C"], labels
    for d in root.iter(f"{q}DatumDefinition"):  # each datum on its feature's nominal
        assert by_id[d.find(f"{q}FeatureNominalIds/{q}Id").text].tag.endswith("FeatureNominal")
    pos = next(root.iter(f"{q}PositionCharacteristicDefinition"))
    assert float(pos.findtext(f"{q}ToleranceValue")) == 0.05 and pos.findtext(f"{q}MaterialCondition") == "MAXIMUM"
    assert pos.find(f"{q}ZoneShape/{q}DiametricalZone") is not None
    drf = by_id[pos.findtext(f"{q}DatumReferenceFrameId")]
    order = [(labels[d.findtext(f"{q}SimpleDatum/{q}DatumDefinitionId")],
              d.findtext(f"{q}Precedence/{q}PrecedenceEnum")) for d in drf.iter(f"{q}Datum")]
    assert order == [("A", "PRIMARY"), ("B", "SECONDARY"), ("C", "TERTIARY")], order
    bonus = float(next(root.iter(f"{q}PositionCharacteristicMeasurement")).findtext(f"{q}Bonus"))
    assert bonus == pytest.approx(row.tolerance[1] - 0.05, abs=1e-12)  # the zone with its bonus
    for char in ("parallelism", "perpendicularity", "angularity", "profile"):
        n = sum(1 for t in program.geometric if t.characteristic == char)
        assert n and len(list(root.iter(f"{q}{qif.GEOMETRIC[char]}CharacteristicDefinition"))) == n, char
    assert not [e.text for e in root.iter(f"{q}WhatToMeasure") if "A" in e.text.split(":")[0]]  # none user-defined
    why = missing()
    if why:
        pytest.skip(f"QIF not validated: {why}")
    r = validate(schemas(tmp_path), tmp_path / "datums.qif")
    assert r.returncode == 0, r.stdout + r.stderr


CONSTRUCTED = """
[[constructed]]
name = "edge"
how = "intersection"
from = ["side", "front"]

[[constructed]]
name = "corner"
how = "intersection"
from = ["edge", "top"]

[[constructed]]
name = "bore foot"
how = "intersection"
from = ["bore", "top"]

[[constructed]]
name = "middle"
how = "midplane"
from = ["top", "step"]

[[datum]]
label = "D"
feature = "middle"

[[geometric]]
characteristic = "parallelism"
feature = "top"
datums = ["D"]
zone_mm = 0.01

[[geometric]]
characteristic = "position"
feature = "bore foot"
datums = ["A", "B", "C"]
zone_mm = 0.1

[[derived]]
name = "corner to foot"
kind = "distance"
between = ["corner", "bore foot"]
nominal_mm = 7.0710678118654755
"""


def test_constructed_features_are_their_parents_closed_forms(tmp_path, machine, few_draws):
    """The side and the front meet in an edge, the edge meets the top in a corner at (4 tan φ, 0, 0);
    the bore's axis meets the top at its shift less 4 tan α in y; the top and the step's mid-plane
    lies half the step's offset up and half its tilt over; each is a datum, has a position, stands
    in a distance, with U from its parents' points."""
    path = tmp_path / "constructed.toml"
    path.write_text(PROGRAM.read_text() + CONSTRUCTED)
    program = load(path, machine)
    res = evaluate(program, measured(program, 0.0002, np.random.default_rng(8)))
    rows = by(res.rows)
    exact = by(evaluate(program, measured(program)).rows)
    assert exact[("corner", "x")].measured == pytest.approx(4 * np.tan(PHI), abs=1e-9)
    assert exact[("corner", "y")].measured == pytest.approx(0.0, abs=1e-9)
    foot = (-5 + BORE_SHIFT[0], -5 + BORE_SHIFT[1] - 4 * np.tan(ALPHA))
    assert [exact[("bore foot", a)].measured for a in "xy"] == pytest.approx(foot, abs=1e-9)
    assert exact[("middle", "position along the normal")].measured == pytest.approx(0.002, abs=1e-9)
    assert exact[("middle", "angle")].measured == pytest.approx(np.degrees(THETA / 2), abs=1e-7)
    assert exact[("top", "parallelism D")].measured == pytest.approx(8 * np.sin(THETA / 2), abs=1e-9)
    dev = (BORE_SHIFT[0] - 3 * np.sin(PHI), -BORE_SHIFT[1] + 4 * np.tan(ALPHA))
    assert exact[("bore foot", "position A|B|C")].measured == pytest.approx(2 * np.hypot(*dev), abs=1e-9)
    L = np.hypot(4 * np.tan(PHI) - foot[0], foot[1])
    assert exact[("corner to foot", "distance")].measured == pytest.approx(L, abs=1e-9)
    for key in [("corner", "x"), ("bore foot", "position A|B|C"), ("corner to foot", "distance"),
                ("middle", "angle")]:
        assert rows[key].U95 is not None and rows[key].U95 > 0, rows[key]
    assert "constructed: intersection of edge and top" in rows[("corner", "x")].note
    # in QIF: each constructed feature's characteristics of the measured features it is made of
    root, nominal_of = _valid_qif(res, program, machine, tmp_path, "constructed.qif")
    nominal = {e.get("id"): e for e in root.iter() if e.tag.endswith("CharacteristicNominal")}
    items = {e.findtext("{*}Name"): nominal[e.findtext("{*}CharacteristicNominalId")] for e in root.iter()
             if e.tag.endswith("CharacteristicItem")}

    def made_of(name):
        return sorted(nominal_of[i.text] for i in items[name].findall("{*}FeatureNominalIds/{*}Id"))

    assert made_of("bore foot: position A|B|C") == ["bore", "top"]
    assert items["bore foot: position A|B|C"].tag.endswith("PositionCharacteristicNominal")
    assert made_of("corner to foot: distance") == ["bore", "front", "side", "top"]


@pytest.mark.parametrize("old, new, field, why", [
    ('from = ["side", "front"]', 'from = ["side", "nowhere"]', "from", "no feature called 'nowhere'"),
    ('from = ["side", "front"]', 'from = ["side", "bore"]', "from", "the line is parallel to the plane"),
    ('from = ["side", "front"]', 'from = ["top", "step"]', "from", "the two planes are parallel"),
    ('from = ["top", "step"]', 'from = ["top", "bore"]', "from", "is not built"),
    ('feature = "top"\ndatums = ["D"]', 'feature = "middle"\ndatums = ["A"]', "feature", "is constructed"),
    ('label = "D"\nfeature = "middle"', 'label = "D"\nfeature = "middle"\ncriterion = "minimax"', "criterion",
     "the minimax association of a constructed"),
])
def test_a_bad_construction_is_refused_with_its_line(tmp_path, machine, old, new, field, why):
    text = PROGRAM.read_text() + CONSTRUCTED
    assert old in text, old
    p = tmp_path / "bad.toml"
    p.write_text(text.replace(old, new, 1))
    with pytest.raises(ProgramError) as e:
        load(p, machine)
    assert field in e.value.field and why in e.value.reason and e.value.line, str(e.value)


def _turned_off(P, seed: int):
    """Points ``(n, 3)`` moved rigidly off where they were: a turn of a few mrad about a far point and a
    shift of tenths of a mm (a part whose profile has no datum to hold it)."""
    rng = np.random.default_rng(seed)
    R = _rot("x", rng.uniform(2e-3, 5e-3)) @ _rot("y", rng.uniform(-5e-3, -2e-3))
    return (P - [5.0, -3.0, 2.0]) @ R.T + [5.0, -3.0, 2.0] + rng.uniform(-0.3, 0.3, 3)


def _floating(kind: str, nominal: dict, P) -> float:
    from microcmm.measure import geometric
    from microcmm.measure.program import Feature

    f = Feature("f", kind, nominal, P, np.zeros_like(P), 1, {}, nominal)
    return geometric.floating_profile(f, FeatureResult(f, P, None, 0, None))


def test_a_profile_without_datums_floats_to_its_minimum_zone():
    """ISO 1101's profile without a datum: the zone is the nominal surface's, wherever the part lies.
    A perfect sphere moved off its nominal: 0 (held at its nominal it would be twice the shift); a
    cylinder with three lobes of ε: 2ε however it lies; a plane: its minimum-zone flatness."""
    from microcmm.fit import zone

    rng = np.random.default_rng(7)
    u = rng.normal(size=(40, 3))
    u[:, 2] = np.abs(u[:, 2])  # the upper half, as a sphere is probed
    ball = {"centre": np.zeros(3), "diameter": 10.0}
    on = 5.0 * u / np.linalg.norm(u, axis=-1)[:, None]
    assert _floating("sphere", ball, _turned_off(on, 1)) < 1e-7
    theta, h, eps = np.linspace(0, 2 * np.pi, 36, endpoint=False), np.tile([-4.0, 0.0, 4.0], 12), 0.003
    r = 3.0 + eps * np.cos(3 * theta)
    lobed = np.column_stack((r * np.cos(theta), r * np.sin(theta), h))
    bore = {"point": np.zeros(3), "centre": np.zeros(3), "direction": np.array([0, 0, 1.0]),
            "axis": np.array([0, 0, 1.0]), "diameter": 6.0, "inside": False}
    assert _floating("cylinder", bore, _turned_off(lobed, 2)) == pytest.approx(2 * eps, rel=1e-4)
    face = np.column_stack((rng.uniform(-5, 5, (30, 2)), rng.normal(0, 0.002, 30)))
    plane = {"point": np.zeros(3), "normal": np.array([0, 0, 1.0])}
    assert _floating("plane", plane, _turned_off(face, 3)) == pytest.approx(zone.flatness(face).width, abs=1e-7)


def test_a_profile_without_datums_in_a_program_is_a_row_with_its_u(tmp_path, machine, few_draws):
    text = PROGRAM.read_text() + ('\n[[geometric]]\ncharacteristic = "profile"\nfeature = "side"\ndatums = []\n'
                                  'zone_mm = 0.02\n')
    p = tmp_path / "floating.toml"
    p.write_text(text)
    program = load(p, machine)
    rows = by(evaluate(program, measured(program, 0.0005, np.random.default_rng(8))).rows)
    row, held = rows[("side", "profile")], rows[("side", "perpendicularity A")]
    # the side is flat, turned by φ: its 12 µm out of square to A is no profile error once the zone floats
    assert row.measured < 0.004 < held.measured and row.U95 is not None, (row, held)
    assert "floats" in row.note and row.note.startswith("⌓ 0.02;") and row.verdict == "pass", row


BOLT = """name = "bolt circle"
[settings]
prepos_mm = 0.6
overtravel_mm = 0.6
safe_z_mm = -15.0
[placement]
origin_mm = [35.0, -213.2315, -31.0]
z_axis = [0, 0, 1]
x_axis = [1, 0, 0]
""" + "".join(f"""
[[feature]]
name = "h{k}"
kind = "circle"
centre_mm = [{6 * np.cos(k * np.pi / 2):.6f}, {6 * np.sin(k * np.pi / 2):.6f}, -2.0]
axis = [0, 0, 1]
diameter_mm = 2.0
inside = true
points = 4
""" for k in range(4)) + """
[[constructed]]
name = "bolt circle"
how = "best-fit"
kind = "circle"
from = ["h0", "h1", "h2", "h3"]
"""


def test_a_best_fit_circle_through_holes_is_their_bolt_circle(tmp_path, machine, few_draws):
    """Four holes truly on a Ø 12.02 circle about (5, −3) µm: the best-fit circle of their centres has
    that diameter and centre (part mm), U from the holes' points; too few holes, or a plane among them,
    is refused with its line."""
    path = tmp_path / "bolt.toml"
    path.write_text(BOLT)
    program = load(path, machine)
    shift, grow = np.array([0.005, -0.003, 0.0]), 6.01 / 6.0

    def truly(f, P):  # each hole moved to where the larger, shifted pattern puts it
        c = f.part_nominal["centre"]
        return P - c + c * [grow, grow, 1.0] + shift

    part = [truly(f, f.points - ORIGIN) for f in program.features]
    rows = by(evaluate(program, measured_at(program, part, 0.0002, np.random.default_rng(9))).rows)
    exact = by(evaluate(program, measured_at(program, part)).rows)
    assert exact[("bolt circle", "diameter")].measured == pytest.approx(12.02, abs=1e-9)
    assert [exact[("bolt circle", f"centre {a}")].measured for a in "xyz"] == pytest.approx([0.005, -0.003, -2.0],
                                                                                           abs=1e-9)
    d = rows[("bolt circle", "diameter")]
    assert d.U95 is not None and 0 < d.U95 < 0.01 and "best fit" in d.note, d
    for old, new, why in (('from = ["h0", "h1", "h2", "h3"]', 'from = ["h0", "h1"]', "at least 3"),
                          ('kind = "circle"\nfrom', 'kind = "sphere"\nfrom', "a best fit is a circle")):
        bad = tmp_path / "bad.toml"
        bad.write_text(BOLT.replace(old, new))
        with pytest.raises(ProgramError) as e:
            load(bad, machine)
        assert why in e.value.reason and e.value.line, str(e.value)


def measured_at(program, part_points, sigma: float = 0.0, rng=None) -> list[FeatureResult]:
    """FeatureResults at these part points (the placement's origin added back), noise σ mm."""
    out = []
    for f, P in zip(program.features, part_points, strict=True):
        P = P + ORIGIN
        if sigma:
            P = P + rng.normal(0, sigma, P.shape)
        C = np.broadcast_to(np.eye(3) * max(sigma, 1e-7) ** 2, (len(P), 3, 3)).copy()
        out.append(FeatureResult(f, P, C, 0, KINDS[f.kind].fit(P, C, f.nominal)))
    return out


def _face(name: str, x: float, sign: int) -> str:
    return f"""
[[feature]]
name = "{name}"
kind = "plane"
point_mm = [{x}, -5.0, -4.0]
normal = [{sign}, 0, 0]
size_mm = [6.0, 6.0]
points = [3, 3]
"""


SLOT = """name = "slotted block"
[settings]
prepos_mm = 0.6
overtravel_mm = 0.6
[placement]
origin_mm = [35.0, -213.2315, -31.0]
z_axis = [0, 0, 1]
x_axis = [1, 0, 0]
""" + _face("left", -8.0, -1) + _face("right", 8.0, 1) + _face("slot left", -2.0, 1) \
    + _face("slot right", 2.0, -1) + """
[[constructed]]
name = "outside middle"
how = "midplane"
from = ["left", "right"]

[[constructed]]
name = "slot middle"
how = "midplane"
from = ["slot left", "slot right"]

[[datum]]
label = "A"
feature = "outside middle"

[[geometric]]
characteristic = "symmetry"
feature = "slot middle"
datums = ["A"]
zone_mm = 0.02
"""


def test_a_slots_symmetry_is_its_median_points_about_the_datum_median_plane(tmp_path, machine, few_draws):
    """The block's outer faces both c to +x (datum A, their median plane, at x = c); the slot's both e
    to +x and its left face sheared by t along z (x = −2 + e + t (z + 4)): the median points lie at
    x = e + t (z + 4) / 2, z + 4 over ±3 mm, so the symmetry is 2 (e − c + 1.5 t). Its U comes from
    all four faces' points; a plane, or a mid-plane off the datum, is refused with its line."""
    path = tmp_path / "slot.toml"
    path.write_text(SLOT)
    program = load(path, machine)
    c, e, t = 0.003, 0.010, 0.001  # mm, mm, mm/mm

    def truly(f, P):
        P = P.copy()
        P[:, 0] += c if f.name in ("left", "right") else e
        if f.name == "slot left":
            P[:, 0] += t * (P[:, 2] + 4.0)
        return P

    part = [truly(f, f.points - ORIGIN) for f in program.features]
    exact = by(evaluate(program, measured_at(program, part)).rows)
    row = exact[("slot middle", "symmetry A")]
    assert row.measured == pytest.approx(2 * (e - c + 1.5 * t), abs=1e-9), row
    assert row.note.startswith("⌯ 0.02 A"), row.note
    res = evaluate(program, measured_at(program, part, 0.0002, np.random.default_rng(4)))
    r = by(res.rows)[("slot middle", "symmetry A")]
    assert r.U95 is not None and 0 < r.U95 < 0.005 and r.verdict == "pass", r
    _symmetry_in_qif(res, program, machine, tmp_path)
    for old, new, why in (('feature = "slot middle"\ndatums', 'feature = "slot left"\ndatums', "median plane"),
                          ('from = ["left", "right"]', 'from = ["left", "slot left"]', "not nominally on")):
        bad = tmp_path / "bad.toml"
        bad.write_text(SLOT.replace(old, new))
        with pytest.raises(ProgramError) as err:
            load(bad, machine)
        assert why in err.value.reason and err.value.line, str(err.value)


def _valid_qif(res, program, machine, tmp_path, name: str):
    """``(root, {nominal id: feature name})`` of the run's QIF document, schema-valid where it can be
    checked here."""
    import xml.etree.ElementTree as ET

    from microcmm.measure import header, qif
    from tests.host.measure.qifcheck import missing, schemas, validate

    res.header = header.make(program, machine, 1.8e9, 1.8e9 + 60, operator="test")
    path = qif.write(res, machine, tmp_path / name)
    if missing() is None:
        r = validate(schemas(tmp_path), path)
        assert r.returncode == 0, r.stdout + r.stderr
    root = ET.parse(path).getroot()
    q = f"{{{qif.NS}}}"
    return root, {e.findtext(f"{q}FeatureNominalId"): e.findtext(f"{q}FeatureName") for e in root.iter()
                  if e.tag.endswith("FeatureItem")}


def _symmetry_in_qif(res, program, machine, tmp_path):
    """The symmetry of a constructed mid-plane to a constructed datum in QIF: a Symmetry characteristic
    of the slot's two faces, its datum A on the outer two."""
    from microcmm.measure import qif

    root, nominal_of = _valid_qif(res, program, machine, tmp_path, "slot.qif")
    q = f"{{{qif.NS}}}"
    sym = next(root.iter(f"{q}SymmetryCharacteristicNominal"))
    assert sorted(nominal_of[i.text] for i in sym.iter(f"{q}Id")) == ["slot left", "slot right"]
    datum = next(root.iter(f"{q}DatumDefinition"))
    assert sorted(nominal_of[i.text] for i in datum.iter(f"{q}Id")) == ["left", "right"]
