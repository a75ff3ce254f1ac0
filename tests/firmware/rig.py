"""Moving the virtual board's machine to tips and reading it there, for end-to-end tests."""

from __future__ import annotations

import numpy as np

from microcmm.sequencer import Sequencer

POWER_UP = 150.0  # the carriages start near the neutral pose; the host assumes exactly 150 mm above home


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
    """Open-loop moves by the nominal IPKM (no correction: the point is to see the machine's errors)."""

    def __init__(self, link, board, machine, rng):
        self.board, self.m, self.rng = board, machine, rng
        self.seq = Sequencer(link, machine, speed_mm_s=3.8, zero_mm=machine.motor.home + POWER_UP)

    def move_to(self, P):
        z, _ = self.m.inverse(P)
        self.seq.run_to_steps(self.seq.steps_for(z), self.seq.speed)

    def observe(self, frames=40):
        """Motor and laser readings (mm) and the reference tip: the plant's truth plus 1 µm noise."""
        z, r = self.seq.read(frames)
        return z, r, np.array(self.board.truth()["tip"]) + self.rng.normal(0, 1e-3, 3)
