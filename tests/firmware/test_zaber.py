"""The Zaber Binary protocol under the MicroPython unix port, against the chain emulator written
from Zaber's Binary Protocol Manual: renumbering, versions, homing, moves with the stage's own
speed and acceleration, error replies, a stop mid-move, and a reader that loses a byte and reads on."""

from __future__ import annotations

import json
import subprocess

import pytest

from microcmm.board.virtual import FIRMWARE, micropython
from tests.firmware.test_rp2 import HERE

HOME, RENUMBER, MOVE_ABSOLUTE, STOP, STATUS, POSITION, FIRMWARE_VERSION, ERROR = 1, 2, 20, 23, 54, 60, 51, 255


@pytest.fixture(scope="module")
def session():
    r = subprocess.run([micropython(), str(HERE / "mp" / "zaber_chain.py"), str(FIRMWARE)], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_the_chain_numbers_itself_answers_and_homes(session):
    s = session
    assert s["renumber"] == [[1, RENUMBER, 1], [2, RENUMBER, 2], [3, RENUMBER, 3]]
    assert s["firmware"] == [[k, FIRMWARE_VERSION, 623] for k in (1, 2, 3)]
    assert s["home_now"] == []  # a move's reply comes when it ends
    assert sorted(s["homed"]) == [[k, HOME, 0] for k in (1, 2, 3)]
    assert s["positions"] == [[k, POSITION, 0] for k in (1, 2, 3)]
    assert 0.1 < s["home_s"] < 2.0  # 15000 microsteps back to the sensor at 40000/s


def test_a_move_takes_the_stages_own_trapezoid(session):
    s = session
    assert s["move_now"] == [] and s["moved"] == [[2, MOVE_ABSOLUTE, 100_000]]
    v, a, d = 40_000, 200_000, 100_000
    assert s["move_s"] == pytest.approx(d / v + v / a, abs=0.05)  # cruise plus one ramp's worth


def test_errors_and_a_stop_mid_move(session):
    s = session
    assert s["too_far"] == [[3, ERROR, 20]]  # target position out of range: nothing moved
    assert s["unknown"] == [[1, ERROR, 64]]  # command invalid
    (device, command, where), = s["stopped"]
    assert (device, command) == (1, STOP) and 0 < where < 2_000_000  # where it stood when told
    assert s["after_stop"] == [] and s["status"] == [[1, STATUS, 0]]  # no move-done after a stop: idle


def test_a_lost_byte_costs_one_packet(session):
    s = session
    assert s["lost"] == [[1, POSITION, 0]] and s["lost_stats"] == {"packets": 1, "dropped_bytes": 5}
    assert s["negative"] == -12345  # signed 32-bit data, little-endian
