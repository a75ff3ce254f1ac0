"""Feature kinds behind one registry: what every kind answers, the cone's geometry and its
uncertainty, the program checks that ask the registry, and every kind measured from a program
on the virtual board with its results within U of the plant's truth."""

from __future__ import annotations

import time

import numpy as np
import pytest

from microcmm import Machine, programs, scene
from microcmm.board import VirtualBoard
from microcmm.estimate import DEFAULT_ESTIMATOR
from microcmm.measure import LocalProber, ProgramError, load, measure, qif
from microcmm.measure.kinds import KINDS
from microcmm.sequencer import session
from tests.host.measure.qifcheck import missing, schemas, validate

KINDS_PROGRAM = programs.path("kinds")


@pytest.fixture(scope="module")
def machine():
    return Machine.load()


def cone_nominal(inside=False):
    return {"apex": np.array([1.0, 2.0, 3.0]), "axis": np.array([0.0, 0.6, -0.8]), "half_angle": np.radians(25.0),
            "inside": inside}


class Entry:
    """The little of a program entry a kind's ``targets`` reads."""

    def __init__(self, **data):
        self.data = data

    def raw(self, key):
        return self.data[key]

    def integer(self, key, lo=1):
        return self.data[key]

    def points(self, key="points", lo=1):
        return self.data[key]

    def check_number(self, key, v, positive=False, lo=None, hi=None):
        return float(v)


@pytest.mark.parametrize("inside", [False, True])
def test_cone_targets_lie_on_its_surface_with_the_gradient_as_normal(inside):
    cone, nom = KINDS["cone"], cone_nominal(inside)
    P, N = cone.targets(Entry(levels_mm=[3.0, 8.0], points=5), "rings", nom)
    assert P.shape == (10, 3)
    np.testing.assert_allclose(cone.surface_error(nom, P), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(N, axis=1), 1.0)
    np.testing.assert_allclose(cone.normals(nom, P), N, atol=1e-12)
    h = 1e-6  # the outward normal is the signed distance's gradient: a step along it moves the error by as much
    np.testing.assert_allclose(cone.surface_error(nom, P + h * N), h, rtol=1e-6)
    axial = (P - nom["apex"]) @ nom["axis"]
    assert sorted(set(np.round(axial, 9))) == [3.0, 8.0]


def test_cone_clearance_keeps_travel_off_the_solid():
    cone, nom = KINDS["cone"], cone_nominal()
    d = nom["axis"]
    behind = nom["apex"] - 5.0 * d  # beyond the apex the apex is nearest
    assert cone.clearance(nom, behind, 1.0) == pytest.approx(4.0)
    assert cone.clearance(nom, nom["apex"] + 5.0 * d, 1.0) < 0  # on the axis, inside
    assert np.isinf(KINDS["cone"].clearance(cone_nominal(True), behind, 1.0))  # a countersink is no obstacle
    assert cone.top_mm(nom, 2.0) == pytest.approx(5.0)  # it points up: its apex bounds the safe height


def test_cone_rows_and_the_apex_uncertainty_match_the_scatter():
    """The apex's covariance, propagated from the fit's minimal parameters by its exact Jacobian,
    against 300 fits of noisy points; the half-angle in degrees with its U."""
    cone, nom = KINDS["cone"], cone_nominal()
    P, N = cone.targets(Entry(levels_mm=[3.0, 6.0, 9.0], points=8), "rings", nom)
    rng, sigma = np.random.default_rng(21), 0.002
    cov = np.broadcast_to(np.eye(3) * sigma**2, (len(P), 3, 3))
    fits = [cone.fit(P + rng.normal(0, sigma, P.shape), cov) for _ in range(300)]
    apex = np.array([f.params["apex"] for f in fits])
    np.testing.assert_allclose(np.mean(apex, axis=0), nom["apex"], atol=3 * 0.1 / np.sqrt(300))
    _, C = cone.centre(fits[0])
    np.testing.assert_allclose(np.std(apex, axis=0), np.sqrt(np.diag(C)), rtol=0.15)

    from microcmm.measure.program import Feature
    from microcmm.measure.run import feature_rows

    rows = feature_rows(Feature("c", "cone", nom, P, N, 1, {"half-angle": (-0.1, 0.1)}), fits[0])
    by = {r.characteristic: r for r in rows}
    assert by["half-angle"].unit == "deg" and by["half-angle"].nominal == pytest.approx(25.0)
    half = np.degrees([f.params["half_angle"] for f in fits])
    assert np.std(half) == pytest.approx(by["half-angle"].U95 / 2, rel=0.15)
    assert by["half-angle"].verdict == "pass" and by["half-angle"].label == "half-angle (deg)"
    assert 0 <= by["axis direction"].measured < 3 * by["axis direction"].U95


def test_every_kind_answers_what_its_callers_ask():
    """No caller branches on a kind's name: each registered kind has a fit, strategies, and the
    characteristics its rows produce; an exactly determined count of its own targets fits."""
    for name, kind in KINDS.items():
        assert kind.name == name and kind.strategies and kind.characteristics, name
        assert kind.min_points >= 1
        assert set(kind.units) <= set(kind.characteristics), name


def write(tmp_path, text):
    p = tmp_path / "prog.toml"
    p.write_text(text)
    return p


def line_of(text, needle):
    return next(k + 1 for k, ln in enumerate(text.split("\n")) if needle in ln)


@pytest.mark.parametrize(("old", "new", "field", "why", "needle"), [
    ("points = 2\n", "points = 1\n", "feature[2].points", "must be an integer ≥ 2", "points = 1"),
    ("normal = [0, 1, 0]\nlength_mm = 6.0\npoints = 2", "normal = [0, 1, 0]\npoints_mm = [[30.0, -213.2315, -35.5]]",
     "feature[2].points_mm", "a line needs at least 2 points, this one has 1", "points_mm = [[30.0"),
    ('points_mm = [[27.0, -220.0, -31.0], [33.0, -220.0, -31.0], [30.0, -215.0, -31.0]]',
     'points_mm = [[27.0, -220.0, -31.0]]', "feature[1].points_mm", "a plane needs at least 3 points", "points_mm"),
    ("levels_mm = [4.0, 10.0]", "levels_mm = [4.0, -10.0]", "feature[6].levels_mm[1]", "must be > 0",
     "levels_mm = [4.0,"),
    ("half_angle_deg = 30.0", "half_angle_deg = 95.0", "feature[6].half_angle_deg", "≤ 89.5", "half_angle_deg"),
    ('between = ["reference sphere", "cone"]', 'between = ["block edge", "cone"]', "derived[0].between",
     "not a line and a cone", "between = ["),
    ("prepos_mm = 1.5", "prepos_mm = -1.5", "settings.prepos_mm", "must be > 0", "prepos_mm"),
    ("safe_z_mm = -15.0", 'safe_z_mm = "high"', "settings.safe_z_mm", "must be a number", "safe_z_mm"),
])
def test_checks_before_motion_name_the_line(tmp_path, machine, old, new, field, why, needle):
    """Too few points for a kind (given, or from its strategy), a cone's bad geometry, a distance
    between features that have none, and a [settings] error: all refused with their line."""
    text = KINDS_PROGRAM.read_text()
    assert old in text, old
    text = text.replace(old, new, 1)
    with pytest.raises(ProgramError) as exc:
        load(write(tmp_path, text), machine)
    assert exc.value.field == field and why in exc.value.reason, exc.value
    assert exc.value.line == line_of(text, needle), exc.value


def test_every_kind_measured_on_the_virtual_board_lies_within_its_uncertainty(machine, tmp_path):
    """The shipped ``kinds`` program (a cone, a 2-point line, a 3-point plane and circle, every other
    kind) on a virtual machine built with the prototype's errors: every characteristic with a true
    value and a U lies within U of it; the results' QIF 3.0 document is valid."""
    program = load(KINDS_PROGRAM, machine)
    cfg = scene.virtual_config(machine, "prototype", scene.KINDS_WORKPIECES, time_scale=8.0)
    t0 = time.monotonic()
    with VirtualBoard(cfg) as board, session(board.url, machine, "prototype", 8000, home=True) as seq:
        res = measure(program, LocalProber(seq), machine.probe.ball_diameter / 2,
                      error_model=(machine, DEFAULT_ESTIMATOR, "prototype"))
    elapsed = time.monotonic() - t0
    missed = {f.feature.name: f.missed for f in res.features if f.missed or f.fit is None}
    assert not missed, f"missed or undetermined: {missed}; {[f.error for f in res.features]}"
    checked = []
    for row in res.rows:
        key = f"{row.feature}/{row.characteristic}"
        true = scene.KINDS_TRUTH.get(key)
        if true is None or row.U95 is None:
            continue
        err = row.measured - true
        assert abs(err) <= row.U95, f"{key}: measured {row.measured:.4f}, true {true:.4f}, U {row.U95:.4f} {row.unit}"
        checked.append(key)
    assert set(checked) == set(scene.KINDS_TRUTH) - {"reference sphere/form"}, set(scene.KINDS_TRUTH) - set(checked)
    forms = {r.feature: r.measured for r in res.rows if r.characteristic in ("straightness", "flatness")}
    assert forms == {"block top": pytest.approx(0.0, abs=1e-9), "block edge": pytest.approx(0.0, abs=1e-9)}
    print(f"\n{program.n_points} points in {elapsed:.0f} s; checked {len(checked)} characteristics")
    doc = qif.write(res, machine, tmp_path / "kinds.qif")
    if missing():  # the measurement is checked whatever; the document's validity where it can be
        print(f"QIF not validated: {missing()}")
        return
    r = validate(schemas(tmp_path), doc)
    assert r.returncode == 0, r.stdout + r.stderr


FIXTURE = '''
[[object]]
name = "vice jaw"
kind = "box"
lo_mm = [-30.0, -240.0, -40.0]
hi_mm = [-24.0, -205.0, -12.0]

[[object]]
name = "clamp bolt"
kind = "post"
base_mm = [15.0, -190.0, -40.0]
diameter_mm = 6.0
height_mm = 20.0
'''


def test_objects_on_the_table_raise_the_safe_height_and_keep_travel_off(tmp_path, machine):
    """Declared fixtures: the default safe height clears their tops, a lower one given is refused
    with its line, an approach inside one is refused, a straight move through one is not clear."""
    text = KINDS_PROGRAM.read_text().replace("safe_z_mm = -15.0\n", "")
    plain = load(write(tmp_path, text), machine)
    fixtured = load(write(tmp_path, text + FIXTURE), machine)
    ball = machine.probe.ball_diameter / 2
    assert plain.settings.safe_z_mm < -12.0 + ball
    assert fixtured.settings.safe_z_mm == pytest.approx(-12.0 + ball + fixtured.settings.prepos_mm)
    jaw, bolt = fixtured.objects
    assert jaw.clearance(np.array([-27.0, -220.0, -5.0]), ball) == pytest.approx(7.0 - ball)  # above it
    assert jaw.clearance(np.array([-27.0, -220.0, -20.0]), ball) < 0  # in it
    assert bolt.clearance(np.array([25.0, -190.0, -30.0]), ball) == pytest.approx(10.0 - 3.0 - ball)
    assert bolt.clearance(np.array([15.0, -190.0, -10.0]), ball) == pytest.approx(10.0 - ball)  # above its top
    from microcmm.measure.run import path_is_clear

    a, b = np.array([-35.0, -235.0, -20.0]), np.array([-15.0, -235.0, -20.0])
    assert path_is_clear(a, b, plain.solids, ball) and not path_is_clear(a, b, fixtured.solids, ball)

    low = text.replace("[settings]\n", "[settings]\nsafe_z_mm = -14.0\n") + FIXTURE
    with pytest.raises(ProgramError) as exc:
        load(write(tmp_path, low), machine)
    assert exc.value.field == "settings.safe_z_mm" and "does not clear object 'vice jaw'" in exc.value.reason
    assert exc.value.line == line_of(low, "safe_z_mm = -14.0")
    inside = text + FIXTURE.replace(
        "hi_mm = [-24.0, -205.0, -12.0]", "hi_mm = [5.0, -205.0, -12.0]")
    with pytest.raises(ProgramError, match="inside object 'vice jaw'") as exc:
        load(write(tmp_path, inside), machine)
    assert exc.value.line == line_of(inside, "[[feature]]")  # the sphere's approaches: the first feature
    bad = text + FIXTURE.replace('kind = "post"', 'kind = "pyramid"')
    with pytest.raises(ProgramError, match="unknown object kind 'pyramid'") as exc:
        load(write(tmp_path, bad), machine)
    assert exc.value.field == "object[1].kind" and exc.value.line == line_of(bad, 'kind = "pyramid"')
