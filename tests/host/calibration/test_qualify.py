"""Probe qualification on the virtual board: a plant whose ball is 10 µm smaller than the machine
file says and whose probe pre-travels 2 µm measures a certified sphere about 14 µm small (the
virtual machine adds its own few µm); the qualification finds the effective ball, writes it into a
machine file, and with that file the same sphere measures true."""

from __future__ import annotations

import json

import pytest

from microcmm import Machine, scene
from microcmm.board import VirtualBoard
from microcmm.cli import main
from microcmm.measure import header

TRUE_BALL_MM, PRETRAVEL_MM = 3.990, 0.002
PROGRAM = f'''
name = "probe qualification"

[settings]
prepos_mm = 1.5
overtravel_mm = 1.5
safe_z_mm = -15.0

[[feature]]
name = "reference sphere"
kind = "sphere"
centre_mm = {scene.SPHERE_CENTRE}
diameter_mm = {scene.SPHERE_DIAMETER}
certified_diameter_mm = {scene.SPHERE_DIAMETER}
certified_u_mm = 0.0005
strategy = "hemisphere"
points = 10
min_elevation_deg = 15
'''


def test_a_qualified_probe_measures_a_certified_sphere_true(tmp_path, capsys):
    machine = Machine.load()
    prog = tmp_path / "qualify.toml"
    prog.write_text(PROGRAM)
    cfg = scene.virtual_config(machine, "design", [scene.WORKPIECES[0]], time_scale=8.0,
                               ball_diameter=TRUE_BALL_MM, pretravel=PRETRAVEL_MM)
    qualified = tmp_path / "qualified.toml"
    with VirtualBoard(cfg) as board:
        common = ["--board", board.url, "--home", "--journal", str(tmp_path / "j.db"), "--deadman-ms", "8000",
                  "--json"]
        assert main(["calibrate", "probe", str(prog), "--out", str(qualified), *common]) == 0
        q = json.loads(capsys.readouterr().out)
        assert main(["measure", str(prog), "--machine", str(qualified), *common]) == 0
        again = json.loads(capsys.readouterr().out)
    effective = TRUE_BALL_MM - 2 * PRETRAVEL_MM
    before = q["measured_diameter_mm"] - scene.SPHERE_DIAMETER
    # 14 µm small, give or take the virtual machine's own few µm (a qualification takes those in too)
    assert before == pytest.approx(effective - machine.probe.ball_diameter, abs=0.006), q
    assert q["effective_ball_diameter_mm"] == pytest.approx(effective, abs=0.006), q
    assert q["U_mm"] >= abs(q["effective_ball_diameter_mm"] - effective), q
    m2 = Machine.load(qualified)
    assert m2.probe.ball_diameter == pytest.approx(q["effective_ball_diameter_mm"])
    assert m2.probe.nominal_ball_diameter == machine.probe.ball_diameter
    assert header.probe_state(m2)["qualification"].startswith("qualified ")
    (d,) = [r for r in again["rows"] if r["characteristic"] == "diameter"]
    # the ball's error is gone: what is left is the run's own noise (10 points), within its U and a
    # third of what the stated ball gave (2.5 µm seen under load, against 10 µm before)
    assert abs(d["measured"] - scene.SPHERE_DIAMETER) < min(d["U95"], abs(before) / 3), (d, before)
    assert again["header"]["probe"]["ball_diameter_mm"] == pytest.approx(q["effective_ball_diameter_mm"])
    print(f"\nsphere diameter error {1e3 * before:+.1f} µm with the stated ball, "
          f"{1e3 * (d['measured'] - scene.SPHERE_DIAMETER):+.1f} µm qualified; effective ball "
          f"{q['effective_ball_diameter_mm']:.5f} mm (true {effective:.5f}, U {q['U_mm']:.5f})")
