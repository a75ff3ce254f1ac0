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

POWER_UP = 150.0  # the carriages start near the neutral pose; the host assumes exactly 150 mm above home


def laser_mm(codes, range_mm):
    return (np.asarray(codes) * 1.02 / 16368 - 0.01) * range_mm


def tour(P):
    """The poses in nearest-neighbour order from the neutral one: less travel, a shorter test."""
    left, out, here = list(range(len(P))), [], P.mean(axis=0)
    while left:
        k = min(left, key=lambda i: np.linalg.norm(P[i] - here))
        left.remove(k)
        out.append(P[k])
        here = P[k]
    return np.array(out)


class Rig:
    def __init__(self, link, board, machine, rng):
        self.link, self.board, self.m, self.rng = link, board, machine, rng
        self.seg = 1000

    def motor_reading(self, steps):
        return self.m.motor.home + POWER_UP + np.asarray(steps) * self.m.motor.microstep

    def move_to(self, P):
        z, _ = self.m.inverse(P)
        target = np.round((z - self.m.motor.home - POWER_UP) / self.m.motor.microstep).astype(int)
        pos = np.array(self.link.fresh("state").steps)
        steps = (target - pos).tolist()
        dist = max(abs(s) for s in steps) / MM
        duration = int(max(dist / 3.8, 0.2) * 1e6) + 400_000
        self.seg += 1
        assert self.link.command("segment", segment_id=self.seg, start_tick=0, duration_us=duration,
                                 accel_us=200_000, decel_us=200_000, steps=steps, flags=0) == 0
        self.link.wait_for("move_done", where=lambda msg: msg.segment_id == self.seg, timeout=duration / 1e6 + 5)

    def observe(self, frames=40):
        self.link.fresh("laser_batch")
        codes = []
        while len(codes) < frames:
            b = self.link.wait_for("laser_batch")
            codes += [b.samples[k:k + 3] for k in range(0, len(b.samples), 3)]
        r = laser_mm(np.array(codes[:frames]), self.m.laser.range).mean(axis=0)
        steps = self.link.fresh("state").steps
        truth = self.board.truth()
        return self.motor_reading(steps), r, np.array(truth["tip"]) + self.rng.normal(0, 1e-3, 3)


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
