"""Virtual boards for the firmware tests: the real firmware under the MicroPython unix port."""

from __future__ import annotations

import pytest

import cmmwire
from microcmm import Machine
from microcmm.board import VirtualBoard, sim_config
from microcmm.link import Link

MM = 1 / 0.09921875e-3  # steps per mm
NEUTRAL = [150.0] * 3  # power-up heights above home (mm): the neutral pose, motors at 300 mm
# a reference sphere (on its stem) below the neutral tip (14.42, -217.73, -9.34): Ø 20 mm, top at z = -20
SPHERE = {"kind": "sphere", "centre": [14.4187, -217.7315, -30.0], "radius": 10.0}


def start(scale: float, workpieces=(SPHERE,)):
    m = Machine.load()
    return VirtualBoard(sim_config(m, workpieces=list(workpieces), laser_noise=0.002, time_scale=scale,
                                   power_up=NEUTRAL))


@pytest.fixture(scope="module")
def board():
    """Real time, for timing and latency checks."""
    with start(1.0) as b:
        yield b


@pytest.fixture(scope="module")
def fast_board():
    """Ten times real time, for long moves; nothing on the table to run into."""
    with start(10.0, workpieces=()) as b:
        yield b


# the dead-man only where a test is about it: a host stalled by a busy machine (CI runs with other
# processes) must not latch a fault in a test of something else
DEADMAN_MS = 2000


def configure(link, deadman_ms=DEADMAN_MS, state_period_ms=10):
    code = link.command("configure", deadman_ms=deadman_ms, state_period_ms=state_period_ms, laser_batch=25,
                        laser_period_us=1333, travel_min=[-int(150 * MM)] * 3, travel_max=[int(150 * MM)] * 3,
                        speed_max=[int(4 * MM)] * 3, accel_max=[int(20 * MM)] * 3)
    assert code == 0, cmmwire.ERRORS[code]


def goto(link, offset_mm, speed_mm_s=3.0, segment_id=100, flags=0, timeout_scale=1.0):
    """Move every motor to ``offset_mm`` (3) from its power-up height with a trapezoid; returns move_done."""
    pos = link.fresh("state").steps
    steps = [int(round(offset_mm[i] * MM)) - pos[i] for i in range(3)]
    dist = max(abs(s) for s in steps) / MM
    duration = max(int(dist / speed_mm_s * 1e6) + 400_000, 500_000)
    code = link.command("segment", segment_id=segment_id, start_tick=0, duration_us=duration, accel_us=200_000,
                        decel_us=200_000, steps=steps, flags=flags)
    assert code == 0, cmmwire.ERRORS[code]
    return link.wait_for("move_done", where=lambda m: m.segment_id == segment_id,
                         timeout=duration / 1e6 * timeout_scale + 5)


def open_link(b, **kw):
    lk = Link(b.url).open()
    lk.command("clear_fault", code=0)
    configure(lk, **kw)
    return lk


@pytest.fixture
def link(board):
    lk = open_link(board)
    yield lk
    lk.close()


@pytest.fixture
def fast_link(fast_board):
    lk = open_link(fast_board, deadman_ms=10_000)  # 1 s of real time at 10x
    yield lk
    lk.close()
