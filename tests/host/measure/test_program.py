"""Measurement programs: refused before any motion, with the line named; strategies' geometry."""

from __future__ import annotations

import json

import numpy as np
import pytest

from microcmm import Machine, programs
from microcmm.measure import ProgramError, load, strategy
from microcmm.measure.kinds import KINDS
from microcmm.measure.run import around, path_is_clear

DEMO_PROGRAM = programs.path("demo")

GOOD = DEMO_PROGRAM.read_text()


@pytest.fixture(scope="module")
def machine():
    return Machine.load()


def write(tmp_path, text):
    p = tmp_path / "prog.toml"
    p.write_text(text)
    return p


def line_of(text, needle, nth=0):
    return [k + 1 for k, ln in enumerate(text.split("\n")) if needle in ln][nth]


def test_the_demo_program_loads(machine):
    p = load(DEMO_PROGRAM, machine)
    assert [f.kind for f in p.features] == ["sphere", "plane", "plane"]
    assert p.n_points == 25 + 4 + 4
    assert p.derived[0].features == ("block face A", "block face B")
    assert p.features[0].tolerances == {"diameter": (-0.05, 0.05), "form": (-0.05, 0.05)}
    assert p.derived[0].tolerance == (-0.5, 0.5) and p.features[1].tolerances == {}


@pytest.mark.parametrize(("old", "new", "field", "why", "needle"), [
    ('kind = "plane"', 'kind = "planar"', "feature[1].kind", "unknown feature kind 'planar'", 'kind = "planar"'),
    ('strategy = "grid"', 'strategy = "spiral"', "feature[1].strategy", "unknown strategy", 'strategy = "spiral"'),
    ("diameter_mm = 20.0", "diameter_mm = -20.0", "feature[0].diameter_mm", "must be > 0", "diameter_mm"),
    ("normal = [1, 0, 0]", "normal = [1, 0]", "feature[2].normal", "list of 3 numbers", "normal = [1, 0]"),
    ("points = [2, 2]", "points = [2, 2.5]", "feature[1].points", "two positive integers", "points = [2, 2.5]"),
    ("points = [2, 2]", "points = [100000, 1000]", "feature[1].points", "over the 10000 points", "points = [1000"),
    ('strategy = "iso10360-5"', 'strategy = "hemisphere"\npoints = 100000000', "feature[0].points",
     "over the 10000 a feature may have", "points = 1000"),  # before: the check hung generating them
    ('between = ["block face A", "block face B"]', 'between = ["block face A", "block face C"]', "derived[0].between",
     "no feature called 'block face C'", "between = ["),
    ("diameter = 0.05, form", "radius = 0.05, form", "feature[0].tolerance_mm",
     "a sphere has no characteristic 'radius'", "tolerance_mm = {"),
    ("diameter = 0.05, form", "diameter = -0.05, form", "feature[0].tolerance_mm.diameter", "must be > 0",
     "tolerance_mm = {"),
    ("diameter = 0.05, form", "diameter = [0.05, -0.05], form", "feature[0].tolerance_mm.diameter",
     "lower limit must be below", "tolerance_mm = {"),
    ("tolerance_mm = 0.5 ", "tolerance_mm = [1, 2, 3] ", "derived[0].tolerance_mm", "± t or [lower, upper]",
     "tolerance_mm = [1, 2, 3]"),
    ("nominal_mm = 10.0\n", "", "derived[0].tolerance_mm", "needs the nominal_mm", "tolerance_mm = 0.5"),
])
def test_a_malformed_program_names_the_line_and_the_field(tmp_path, machine, old, new, field, why, needle):
    text = GOOD.replace(old, new, 1)
    with pytest.raises(ProgramError) as exc:
        load(write(tmp_path, text), machine)
    assert exc.value.field == field and why in exc.value.reason
    assert exc.value.line == line_of(text, needle)
    assert f"prog.toml:{exc.value.line}:" in str(exc.value)


def test_an_unknown_field_and_bad_toml_are_refused(tmp_path, machine):
    text = GOOD.replace('strategy = "iso10360-5"', 'strategy = "iso10360-5"\nstratgy = "x"')
    with pytest.raises(ProgramError, match="stratgy.*unknown field") as exc:
        load(write(tmp_path, text), machine)
    assert exc.value.line == line_of(text, "stratgy")
    with pytest.raises(ProgramError, match="not valid TOML") as exc:
        load(write(tmp_path, GOOD.replace("[[derived]]", "[[derived]")), machine)
    assert exc.value.line is not None


def test_an_unreachable_approach_is_refused_naming_the_feature(tmp_path, machine):
    text = GOOD.replace("centre_mm = [-10.0, -217.7315, -30.0]", "centre_mm = [-10.0, -217.7315, 400.0]")
    with pytest.raises(ProgramError, match="out of reach") as exc:
        load(write(tmp_path, text), machine)
    assert "reference sphere" in exc.value.field and exc.value.line == line_of(text, "[[feature]]")


def test_iso10360_5_points_and_the_hemisphere():
    c, R = np.array([1.0, 2.0, 3.0]), 10.0
    P, n = strategy.sphere_iso10360_5(c, R)
    assert P.shape == (25, 3)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
    np.testing.assert_allclose(P, c + R * n)
    polar = np.degrees(np.arccos(np.clip(n[:, 2], -1, 1)))
    assert sorted(np.round(polar, 6).tolist()) == sorted([0.0] + [22.5] * 4 + [45.0] * 8 + [67.5] * 4 + [90.0] * 8)
    P, n = strategy.sphere_hemisphere(c, R, 40, min_elevation_deg=20)
    assert np.all(n[:, 2] >= np.sin(np.radians(20)) - 1e-12)


def test_rings_grids_and_given_points():
    P, n = strategy.cylinder_rings([0, 0, 0], [0, 0, 1], 5.0, 6, [-3.0, 0.0, 3.0], inside=True)
    assert P.shape == (18, 3) and sorted(set(np.round(P[:, 2], 9))) == [-3.0, 0.0, 3.0]
    np.testing.assert_allclose(np.einsum("ij,ij->i", n, P - [0, 0, 1] * P[:, 2:]), -5.0)  # a bore: inwards
    P, n = strategy.plane_grid([0, 0, 5], [0, 0, 1], (4.0, 2.0), (3, 2))
    assert P.shape == (6, 3) and np.allclose(P[:, 2], 5.0) and np.ptp(P[:, :2], axis=0).tolist() in ([4, 2], [2, 4])
    nom = {"centre": np.zeros(3), "axis": np.array([0, 0, 1.0]), "inside": False}
    np.testing.assert_allclose(KINDS["cylinder"].normals(nom, [[3.0, 0, 7.0]]), [[1.0, 0, 0]])


def test_travel_goes_round_a_sphere_not_through_it(machine):
    from microcmm.measure.program import Feature

    nominal = {"centre": np.zeros(3), "diameter": 20.0}
    f = Feature("s", "sphere", nominal, np.zeros((1, 3)), np.zeros((1, 3)), 1)
    a, b = np.array([13.5, 0, 0]), np.array([-13.5, 0, 0])
    assert not path_is_clear(a, b, [f], 2.0)
    route = around(a, b, f, [f], 2.0)
    full = np.array([a, *route])
    for p, q in zip(full[:-1], full[1:], strict=True):
        assert path_is_clear(p, q, [f], 2.0)
    assert route[-1] is b


def test_the_cli_checks_a_program_and_names_the_line(tmp_path, capsys):
    from microcmm.cli import main

    assert main(["measure", str(DEMO_PROGRAM), "--check", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == {"program": "demo: reference sphere and gauge block", "points": 33,
                                                   "features": ["reference sphere", "block face A", "block face B"],
                                                   "valid": True}
    bad = write(tmp_path, GOOD.replace('kind = "sphere"', 'kind = "torus"'))
    assert main(["measure", str(bad), "--check", "--json"]) == 2
    err = json.loads(capsys.readouterr().out)
    line = line_of(GOOD, 'kind = "sphere"')
    assert err["type"] == "ProgramError" and f"prog.toml:{line}:" in err["error"]
    assert main(["measure", str(DEMO_PROGRAM)]) == 2  # neither a board nor a daemon: said, nothing moves
    assert "--board URL or --daemon" in capsys.readouterr().err


def test_an_acceptance_error_names_its_line(tmp_path, machine):
    """[acceptance] is read like every other table: a bad value is refused with its line."""
    text = programs.path("iso10360").read_text().replace("length_repeats = 3", "length_repeats = 0")
    with pytest.raises(ProgramError) as exc:
        load(write(tmp_path, text), machine)
    assert exc.value.field == "acceptance.length_repeats" and "integer ≥ 1" in exc.value.reason
    assert exc.value.line == line_of(text, "length_repeats = 0")


def test_a_run_that_measured_nothing_exits_non_zero_and_says_so(tmp_path, capsys):
    """The demo's block face on an empty table: every probing misses, and the run is refused (exit 2),
    not reported as a 4-point run that exits 0; the journal holds no point."""
    from microcmm.board import VirtualBoard, sim_config
    from microcmm.cli import main
    from microcmm.journal import Journal
    from tests import load as suite_load
    from tests.host.measure.test_runs import FACE_A

    prog = tmp_path / "face.toml"
    prog.write_text(programs.path("demo").read_text().split("[[feature]]")[0] + FACE_A)
    with VirtualBoard(sim_config(Machine.load(), time_scale=8.0)) as board:
        rc = main(["measure", str(prog), "--board", board.url, "--journal", str(tmp_path / "j.db"),
                   "--deadman-ms", str(suite_load.deadman_ms(8.0)), "--home", "--json"])
    said = capsys.readouterr()
    said = json.loads(said.out)["error"] if said.out.strip() else said.err  # --json: the refusal as JSON
    assert rc == 2 and "the run measured nothing: all 4 probings found no surface" in said, said
    with Journal(tmp_path / "j.db") as j:
        assert j.points() == []


def test_the_length_mpe_follows_iso10360_units(machine):
    """E0,MPE = A + L/K with L/K in µm for L in mm: the shipped A = 100 µm, K = 200 give 100.55 µm
    at 110 mm (read in mm throughout, the length term came to 550 µm)."""
    acc = load(programs.path("iso10360"), machine).acceptance
    assert (acc.mpe_length_a_mm, acc.mpe_length_k) == (0.1, 200.0)
    assert acc.mpe_length(110.0) == pytest.approx(0.10055, abs=1e-12)
    assert acc.mpe_length(0.0) == pytest.approx(0.1)
