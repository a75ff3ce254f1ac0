"""Kinematic calibration end to end on the virtual board: the machine moves to planned poses,
its own readings (step counts, laser codes) and a reference instrument (the plant's ground
truth plus 1 µm noise, standing in for the master CMM) feed the calibration, and held-out
poses show the gain."""

from __future__ import annotations

import numpy as np

from microcmm import Machine
from microcmm.board import VirtualBoard, sim_config
from microcmm.calibration import kinematic, model, planning, simulate
from microcmm.calibration.parameters import NAMES, apply, vector
from microcmm.link import Link
from tests.firmware.conftest import MM
from tests.firmware.rig import POWER_UP, Rig, tour


def test_kinematic_calibration_on_the_virtual_board():
    m = Machine.load()
    theta = simulate.true_theta(m, seed=5)
    for name in ("laser_scale", "laser_offset"):  # the plant's lasers have no scale or offset error
        for k in range(3):
            theta[NAMES.index(f"{name} {'abc'[k]}")] = 1.0 if name == "laser_scale" else 0.0
    true = apply(m, theta)
    offset = np.array([theta[NAMES.index(f"motor_offset {k}")] for k in "abc"])
    scale = np.array(true.readings.motor_scale)
    cfg = sim_config(true, laser_noise=0.01, time_scale=20.0, power_up=(offset + POWER_UP * scale).tolist())
    rng = np.random.default_rng(3)
    with VirtualBoard(cfg) as board, Link(board.url) as link:
        # dead-man 30 s of board time: 1.5 s of real time at 20x, so a busy test process is not a silent host
        assert link.command("configure", deadman_ms=30_000, state_period_ms=10, laser_batch=25, laser_period_us=1333,
                            travel_min=[-int(140 * MM)] * 3, travel_max=[int(140 * MM)] * 3,
                            speed_max=[int(4 * MM)] * 3, accel_max=[int(20 * MM)] * 3) == 0
        rig = Rig(link, board, m, rng)
        poses = planning.plan(m, 24)["poses_mm"]
        held = planning.candidates(m, 12, seed=21)
        rows = []
        for P in np.concatenate([tour(poses), tour(held)]):
            rig.move_to(P)
            rows.append(rig.observe())
    z, r, ref = (np.array(x) for x in zip(*rows, strict=True))
    n = len(poses)
    obs = kinematic.Observations(z[:n], r[:n], ref[:n], 2e-4, 2e-3, 1e-3)
    cal = kinematic.calibrate(m, obs)
    assert cal.chi2_dof < 5
    home = m.motor.home
    before = model.estimate_tips(vector(m), home, z[n:], r[n:]) - ref[n:]
    after = model.estimate_tips(cal.theta, home, z[n:], r[n:]) - ref[n:]
    rms = lambda e: float(np.sqrt(np.mean(np.sum(e * e, axis=-1))))  # noqa: E731
    print(f"held-out rms volumetric error: before {rms(before):.4f} mm, after {rms(after):.4f} mm")
    assert rms(before) / rms(after) >= 10, (rms(before), rms(after))
    C = cal.tip_covariance(home, z[n:], r[n:]) + model.reading_covariance(cal.theta, home, z[n:], r[n:], 2e-4, 2e-3)
    predicted = float(np.sqrt(np.mean(np.trace(C, axis1=-2, axis2=-1))))
    assert rms(after) < 3 * predicted + 2e-3, (rms(after), predicted)  # the 1 µm reference noise adds to it
