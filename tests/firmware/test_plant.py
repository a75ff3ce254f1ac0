"""The sim plant's physics against the host's independent kinematics, and its workpieces."""

from __future__ import annotations

import json
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np

from microcmm import Machine
from microcmm.board import sim_config
from microcmm.board.virtual import FIRMWARE, micropython
from microcmm.calibration import faults

HERE = Path(__file__).resolve().parent


def run_plant(tmp_path, probe_points=(), machine=None, **kw):
    m = machine or Machine.load()
    cfg = {**sim_config(m, laser_noise=0.0, **kw), "probe_points": [list(p) for p in probe_points]}
    (tmp_path / "cfg.json").write_text(json.dumps(cfg))
    r = subprocess.run([micropython(), str(HERE / "mp" / "plant_checks.py"), str(FIRMWARE), str(tmp_path / "cfg.json")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    return m, json.loads(r.stdout.strip().splitlines()[-1])


def test_plant_kinematics_agree_with_the_host(tmp_path):
    m, out = run_plant(tmp_path, lag_frames=0)
    for pose in out["poses"]:
        z = m.motor.home + np.array(pose["steps"]) * m.motor.microstep
        P, l = m.forward(z, check=False)
        np.testing.assert_allclose(pose["tip"], P, atol=1e-9)  # two independent implementations
        np.testing.assert_allclose(pose["legs"], l, atol=1e-9)
        r = l - m.dead_distance
        codes = np.array(pose["codes"])
        inside = (r >= 0) & (r <= m.laser.range)
        expect = np.round((r / m.laser.range + 0.01) / 1.02 * 16368)
        assert np.all(codes[inside] == expect[inside])  # noise-free: the 14-bit code of the true reading
        assert np.all(codes[~inside] == 16371)  # out of range: the sensor's error code


def test_the_plant_reads_through_the_true_machines_reading_model(tmp_path):
    """A true machine's whole reading model reaches the twin: its motor offsets (where its home sensors
    switch), its stages' maps and backlash, its lasers' scale, offset and maps, so a calibration can be
    tried on every parameter it identifies."""
    nominal = Machine.load()
    true = nominal.copy_with(readings=replace(
        nominal.readings, motor_offset=(0.2, -0.15, 0.1), laser_scale=(1.002, 0.998, 1.0015),
        laser_offset=(0.05, -0.04, 0.03), motor_map2=(0.03, -0.02, 0.01), motor_map3=(-0.01, 0.02, 0.015),
        laser_map2=(0.04, -0.03, 0.02), laser_map3=(0.02, 0.01, -0.03), motor_backlash=(0.004, 0.002, 0.006)))
    # counts as homed: the carriages powered up where the sensors switch, so a count is a reading
    m, out = run_plant(tmp_path, machine=true, lag_frames=0, power_up=list(true.readings.motor_offset))
    assert out["home"] == [[True] * 3, [False] * 3], out["home"]  # switching at home + offset, not at home
    last, d = np.zeros(3), np.ones(3)  # the plant starts as if it had come up
    for pose in out["poses"]:
        steps = np.array(pose["steps"])
        d = np.where(steps != last, np.sign(steps - last), d)
        last = steps
        z = true.pivot_height(true.motor.home + steps * m.motor.microstep, d)
        pivots = np.array(pose["pivots"])
        assert np.abs(pivots[:, 2] - z).max() < 1e-9, (pivots[:, 2], z)
        unmapped = replace(true.readings, motor_map2=(0.0,) * 3, motor_map3=(0.0,) * 3, motor_backlash=(0.0,) * 3)
        assert np.abs(pivots[:, 2] - true.copy_with(readings=unmapped).pivot_height(
            true.motor.home + steps * m.motor.microstep)).max() > 1e-3  # the maps and backlash are in it
        codes = np.array(pose["codes"])
        r = true.laser_reading(np.array(pose["legs"]))
        inside = codes != 16371
        expect = np.round((r / m.laser.range + 0.01) / 1.02 * 16368)
        assert inside.any() and np.all(codes[inside] == expect[inside]), (codes, expect)
        off = np.round(((np.array(pose["legs"]) - m.dead_distance) / m.laser.range + 0.01) / 1.02 * 16368)
        assert np.all(np.abs(codes[inside] - off[inside]) > 5)  # the scale, offset and maps are in the codes


def test_the_lasers_noise_is_standard_normal(tmp_path):
    """The lasers' noise comes from a table of 4096 normal deviates (Box–Muller's 14 float allocations a
    draw were most of an idle twin's garbage): the table has mean 0 and variance 1 (float32), and
    20000 draws hold the normal's shares within 1, 2 and 3 σ to their sampling error (about 3.5σ)."""
    _, out = run_plant(tmp_path)
    n = out["normal"]
    assert abs(n["table"][0]) < 1e-6 and abs(n["table"][1] - 1.0) < 1e-6, n["table"]
    assert abs(n["mean"]) < 0.03 and abs(n["var"] - 1.0) < 0.035, n
    for got, want in zip(n["within"], (0.6827, 0.9545, 0.9973), strict=True):
        assert abs(got - want) < 3.5 * np.sqrt(want * (1 - want) / 20000) + 2e-3, (n["within"], got, want)
    assert n["distinct"] > 3500, n["distinct"]  # the draws reach (nearly) every entry of the table


def test_plant_motor_errors_move_the_tip(tmp_path):
    m, out = run_plant(tmp_path, motor_scale=(1.001, 1.0, 1.0), backlash=(0.005, 0.0, 0.0))
    z = m.motor.home + np.array(out["poses"][2]["steps"]) * m.motor.microstep
    P, _ = m.forward(z, check=False)
    assert 0.05 < np.linalg.norm(np.array(out["poses"][2]["tip"]) - P) < 2.0


def test_workpiece_clearances(tmp_path):
    _, out = run_plant(tmp_path)
    c = out["clearance"]
    np.testing.assert_allclose(c["sphere"][:2], [15 - 10 - 2, 13 - 10 - 2])
    np.testing.assert_allclose(c["plane"][:2], [15 - 5 - 2, 12 - 5 - 2])
    assert c["block"][2] == 5 - 2 and c["block"][3] < 0  # above the block; inside it
    # turned 90° about its centre (5, 10): it spans x -5..15, y 5..15; (20, 0, 0) is 5 off in x and y
    np.testing.assert_allclose(c["turned"][4], np.hypot(5, 5) - 2, atol=1e-9)
    np.testing.assert_allclose(c["ring"][4], 25 - 20 - 2)
    assert c["ring"][0] > 1e6  # above the ring's height: not in contact
    np.testing.assert_allclose(c["gauge"][4], 20 - 15 - 2)  # outside a ring gauge of 15 mm outer radius
    # a 90° cone pointing up from z = 20: inside below the apex, on its side at (20, 0, 0), the apex
    # the nearest point above and beside it
    h = np.sqrt(0.5)
    np.testing.assert_allclose(c["cone"], [-5 * h - 2, (5 - 8) * h - 2, np.sqrt(15**2 + 125) - 2,
                                           (np.hypot(5, 10) - 5) * h - 2, -2, -10 * h - 2], atol=1e-9)


def test_a_warming_plant_expands_its_legs_and_workpieces(tmp_path):
    m, out = run_plant(tmp_path, lag_frames=0, thermal={"start_C": 19.0, "ramp_K_per_h": 2.0, "part_cte_per_K": 1e-5,
                                                        "sensor_offset_K": 0.25})
    cold, warm = out["thermal"]
    assert (cold["T"], warm["T"]) == (19.0, 21.0)
    assert cold["sensors"] == [19.25, 19.25] and warm["sensors"] == [21.25, 21.25]  # each channel, its offset
    a = m.thermal.leg_cte_per_K
    np.testing.assert_allclose(warm["dead"], m.dead_distance * (1 + a * 1.0), rtol=1e-12)
    np.testing.assert_allclose(cold["dead"], m.dead_distance * (1 - a * 1.0), rtol=1e-12)
    np.testing.assert_allclose(warm["legs"], cold["legs"], atol=1e-12)  # the tip hangs where it did
    # the lasers read the legs less their (longer) fixed parts: 2 K · α · d ≈ 17.6 µm less, in 14-bit codes
    shorter_codes = 2 * a * m.dead_distance / m.laser.range / 1.02 * 16368
    np.testing.assert_allclose(np.subtract(cold["codes"], warm["codes"]), shorter_codes, atol=1)
    # the sphere (radius 10 at 20 °C) grew by 2 K · 1e-5 · 10 mm: the ball 15 mm from its centre is nearer it
    np.testing.assert_allclose(cold["clearance"] - warm["clearance"], 10 * 1e-5 * 2, rtol=1e-9)


def test_the_plants_laser_linearity_is_the_hosts_fault_model(tmp_path):
    """One fault model on both sides: the plant's lasers (MicroPython) read what
    ``Faults.readings`` (the host's simulations) says they read, per laser, amplitude and phase."""
    f = faults.none()
    f = replace(f, linearity_mm=np.array([0.2, -0.05, 0.1]), linearity_phase=np.array([0.3, 2.0, 4.0]))
    m, out = run_plant(tmp_path, lag_frames=0, **{k: v for k, v in f.plant().items()
                                                  if k in ("laser_linearity", "linearity_phase")})
    for pose in out["poses"]:
        r = np.array(pose["legs"]) - m.dead_distance
        _, r_read = f.readings(m, np.zeros(3), r, np.random.default_rng(0))
        inside = (r_read >= 0) & (r_read <= m.laser.range)
        expect = np.round((r_read / m.laser.range + 0.01) / 1.02 * 16368)
        assert np.all(np.array(pose["codes"])[inside] == expect[inside]), (pose["codes"], expect)
        assert np.any(np.abs(expect - np.round((r / m.laser.range + 0.01) / 1.02 * 16368)) > 10)  # it matters


def test_the_plants_step_gauge_is_where_the_host_puts_it(tmp_path):
    """A step gauge along a space diagonal, placed by the operator: the plant's turned blocks are the
    host's teeth (one clearance on both sides, to the last digit), on the table only while placed."""
    from microcmm.measure import layout

    gauge = layout.StepGauge(np.array([10.0, 30.0]), 0.0, np.array([5.0, 10.0, 8.0]), 0)
    pos = layout.Position("diagonal", np.array([0.0, -200.0, -20.0]), np.array([1.0, 1.0, 0.8]) / np.sqrt(2.64), 0)
    teeth = layout.teeth(gauge, pos)
    rng = np.random.default_rng(3)
    P = np.concatenate([pos.origin + rng.uniform(-8, 38, (40, 1)) * pos.axis + rng.normal(0, 4, (40, 3)),
                        pos.origin + [[-3.5 * a for a in pos.axis]]])  # in, near and off the teeth; face 0's start
    _, out = run_plant(tmp_path, probe_points=P, workpieces=[{"kind": "sphere", "centre": [0, 0, 0], "radius": 1}],
                       placements=[layout.workpieces(gauge, pos)])
    off, placed, again = out["placed"]
    assert len(off) == len(again) == 1 and len(placed) == 4  # the sphere; the sphere and three teeth
    host = np.array([t.clearance(P, 2.0) for t in teeth])
    np.testing.assert_allclose(np.array(placed[1:]), host, atol=1e-9)
    assert np.any(host < 0) and np.any(host > 0)  # the points were in and out of teeth
    np.testing.assert_allclose(host.min(axis=0)[-1], 3.5 - 2.0, atol=1e-9)  # face 0's approach start: prepos off
