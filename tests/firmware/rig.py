"""Moving the virtual board's machine to tips and reading it there, for end-to-end tests."""

from __future__ import annotations

import numpy as np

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
