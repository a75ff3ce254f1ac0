"""The ISO 10360-2 layout of the shipped acceptance test, and what a program's step gauge may be:
the layout checked against the standard's (5 lengths × 7 positions × 3 repeats, four space
diagonals, the longest ≥ 66 % of the volume's diagonal), a malformed gauge or position refused
naming its line and field, and the travel that reaches a face turned down."""

from __future__ import annotations

import numpy as np
import pytest

from microcmm import Machine
from microcmm.measure import ProgramError, layout, load
from microcmm.measure.run import descent, hop
from microcmm.programs import path

MACHINE = Machine.load()
TEXT = path("iso10360").read_text()
HEAD, *POSITIONS = TEXT.split("[[position]]")


def program(tmp_path, text: str):
    f = tmp_path / "acc.toml"
    f.write_text(text)
    return load(f, MACHINE)


def refused(tmp_path, text: str) -> ProgramError:
    with pytest.raises(ProgramError) as err:
        program(tmp_path, text)
    return err.value


def test_the_shipped_acceptance_is_the_standards_layout():
    p = load(path("iso10360"), MACHINE)
    acc = p.acceptance
    lay = layout.conformance(acc)
    assert lay["conforms"], lay["deviations"]
    assert (lay["lengths"], lay["positions"], lay["repeats"], lay["measurements"]) == (5, 7, 3, 105)
    assert acc.gauge.lengths_mm.max() >= 0.66 * lay["space_diagonal_mm"] and acc.gauge.lengths_mm.min() < 30
    gauge = [f for f in p.features if f.position is not None]
    assert len(gauge) == 7 * 6 and len(p.derived) == 7 * 5
    for d in p.derived:  # each length from face 0 to a forward face, certified
        a, b = (next(f for f in p.features if f.name == n) for n in d.features)
        assert a.position == b.position and d.certified == (d.nominal, acc.gauge.certified_u_mm)
        np.testing.assert_allclose(np.linalg.norm(b.points[0] - a.points[0]), d.nominal, rtol=1e-12)
        np.testing.assert_allclose(a.normals[0], -b.normals[0])  # bidirectional: faces probed from either side
    diagonals = layout.space_diagonals(*acc.volume_mm)
    along = np.abs(np.array([q.axis for q in acc.positions]) @ diagonals.T).max(axis=0)
    assert np.all(along > np.cos(np.radians(1.0))), along


def test_a_reduced_layout_says_how_it_is_not_the_standards(tmp_path):
    p = program(tmp_path, HEAD.replace("length_repeats = 3", "length_repeats = 2") + "[[position]]" + POSITIONS[0])
    lay = layout.conformance(p.acceptance)
    assert not lay["conforms"]
    assert "1 positions, not 7" in lay["deviations"] and "2 repeats, not 3" in lay["deviations"]
    assert sum("space diagonal" in d for d in lay["deviations"]) == 3, lay["deviations"]  # only the first is there


@pytest.mark.parametrize("edit, field, words", [
    (lambda t: t.replace("[acceptance]", "[acceptance_]").split("[acceptance_]")[0] + t[t.index("[[feature]]"):],
     "gauge", "belongs to an [acceptance]"),
    (lambda t: t.replace("[gauge]", "[gauge_]").split("[gauge_]")[0] + "[[position]]" + t.split("[[position]]")[1],
     "gauge", "needs its [gauge]"),
    (lambda t: t.replace("[10.0, 30.0, 55.0", "[10.0, 18.0, 55.0"), "gauge.lengths_mm", "does not take the"),
    (lambda t: t.replace("tooth_mm = [5.0, 10.0, 8.0]", "tooth_mm = [5.0, 10.0]"), "gauge.tooth_mm",
     "[along, across, high]"),
    (lambda t: t.replace("axis = [100, 100, 80]", "axis = [0, 0, 1]", 1), "position[0].axis", "vertical stylus"),
    (lambda t: t.replace("volume_hi_mm = [64.4, -167.7, 40.0]", ""), "acceptance.volume_hi_mm", "both corners"),
    (lambda t: t.replace("overtravel_mm = 1.5", "overtravel_mm = 1.5\nsafe_z_mm = 20.0"), "settings.safe_z_mm",
     "does not clear '1 space diagonal +x+y: tooth 5'"),
    (lambda t: t.replace("origin_mm = [-19.45, -251.55, -27.08]", "origin_mm = [75.0, -240.0, -27.08]"),
     "feature '1 space diagonal +x+y: face 5' point 1", "out of reach"),
])
def test_a_malformed_gauge_or_position_is_refused_naming_line_and_field(tmp_path, edit, field, words):
    err = refused(tmp_path, edit(TEXT))
    assert err.field == field and words in err.reason, str(err)
    assert err.line and str(err).startswith(f"{tmp_path / 'acc.toml'}:{err.line}: "), str(err)


def test_a_face_turned_down_is_reached_along_its_probing_line():
    """Face 0 of a gauge on a space diagonal faces down under its own tooth: straight down from the
    safe height the ball would clip the tooth, so the descent ends further out along the probing
    line and comes in along it; a face turned up is reached straight down; the hop between two faces
    goes over the tooth between them, lower than the safe height."""
    p = load(path("iso10360"), MACHINE)
    acc, ball = p.acceptance, MACHINE.probe.ball_diameter / 2
    pos, solids, safe = acc.positions[0], p.solids_at(0), p.settings.safe_z_mm
    (_, p0, n0), (_, p1, n1), (_, p2, n2) = layout.faces(acc.gauge, pos)[:3]
    start0, start1, start2 = (q + (ball + p.settings.prepos_mm) * n for q, n in ((p0, n0), (p1, n1), (p2, n2)))
    above = start0.copy()
    above[2] = safe
    teeth = layout.teeth(acc.gauge, pos)
    assert min(t.clearance(above + np.linspace(0, 1, 65)[:, None] * (start0 - above), ball).min() for t in teeth) < 1
    route = descent(start0, n0, solids, ball, safe)
    assert len(route) == 3 and route[0][2] == safe and np.allclose(np.cross(route[1] - start0, n0), 0)
    assert (route[1] - start0) @ n0 > 0  # out along the probing line
    assert len(descent(start1, n1, solids, ball, safe)) == 2  # a face turned up: straight down
    over = hop(start1, start2, solids, ball, safe)
    assert over is not None and start2[2] < over[0][2] < safe - 2  # over the tooth, not up to the safe height
    assert np.all(np.array([t.clearance(np.array(over), ball) for t in teeth]) >= 1.0)
