"""The board contract (firmware/cmmfw/boards/base.py): every board, chosen by its board.json as a
flash names it, passes the same checks under the unix port (the rp2 board with its hardware
modules stood in); a board.json naming no known board is refused by name."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cmmwire.table import FAULT_LASER
from microcmm import Machine
from microcmm.board import sim_config
from microcmm.board.pty_devices import LinuxRig
from microcmm.board.virtual import FIRMWARE, PROTOCOL, micropython
from tests import load

HERE = Path(__file__).resolve().parent
RP2 = {"board": "rp2", "machine": {"microstep": 0.09921875e-3, "home": 150.0, "travel_max": 450.0, "max_speed": 4.0},
       "pins": {"step": [2, 4, 6], "dir": [3, 5, 7], "home": [10, 11, 12], "probe": 15}}


def contract(folder: Path, interpreter: str | None = None) -> subprocess.CompletedProcess:
    """The contract script on the board ``folder`` names (under the unix port, or ``interpreter``);
    its serial input a pipe that stays open (a closed one reads as the host unplugging the board)."""
    rd, wr = os.pipe()
    try:
        return subprocess.run([interpreter or micropython(), str(HERE / "mp" / "board_contract.py"),
                               str(HERE / "standins"), str(FIRMWARE), str(PROTOCOL.parent), str(folder)],
                              capture_output=True, text=True, timeout=60, stdin=rd)
    finally:
        os.close(rd)
        os.close(wr)


RP2_DEVICES = {"board": "rp2-zaber-ild", "machine": {"microstep": 0.09921875e-3, "home": 150.0, "travel_max": 450.0,
                                                    "max_speed": 4.0}, "laser": {"range": 100.0},
               "pins": {"zaber_tx": 0, "zaber_rx": 1, "laser_rx": [5, 6, 7], "probe": 15}}


def settings(tmp_path, board: str) -> Path:
    if board == "rp2-zaber-ild":  # the stand-ins' devices: the emulators on a plant (standins/bench.py)
        (tmp_path / "board.json").write_text(json.dumps(RP2_DEVICES))
        (tmp_path / "standin_devices.json").write_text(json.dumps(sim_config(Machine.load(), devices="zaber-ild")))
    elif board.startswith("sim"):  # named by board.json, as any board; the launcher's sim.json would do too
        devices = "zaber-ild" if board == "sim-zaber-ild" else None
        cfg = sim_config(Machine.load(), devices=devices)
        (tmp_path / "board.json").write_text(json.dumps({"board": board, **cfg}))
    else:
        (tmp_path / "board.json").write_text(json.dumps(RP2))
    return tmp_path


@pytest.mark.parametrize("board", ["sim", "sim-zaber-ild", "rp2", "rp2-zaber-ild", "linux"])
def test_every_board_keeps_the_contract(board, tmp_path):
    if board == "linux":  # CPython, its devices on the emulator's pseudo-terminals
        with LinuxRig(sim_config(Machine.load(), devices="zaber-ild"), board=False) as rig:
            (tmp_path / "board.json").write_text(json.dumps(rig.board_config))
            r = contract(tmp_path, sys.executable)
    else:
        r = contract(settings(tmp_path, board))
    assert r.returncode == 0, r.stdout + r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["name"] == board and out["is_board"] and out["missing"] == []
    for key in ("step_fm", "travel_min", "travel_max", "speed_max", "accel_max"):
        assert len(out[key]) == 3 and all(isinstance(v, int) for v in out[key]), (key, out[key])
    assert all(lo < hi for lo, hi in zip(out["travel_min"], out["travel_max"], strict=True))
    assert all(v > 0 for v in out["step_fm"] + out["speed_max"] + out["accel_max"]) and out["laser_period_us"] > 0
    assert out["slept_us"] >= 3000  # sleep_until waits for its tick
    # an idle loop's tick: the hardware boards' receivers hold 2 ms (a PIO's FIFO), the sim boards' far more
    assert out["idle_tick_us"] == (5000 if board.startswith("sim") else 1000), out["idle_tick_us"]
    assert all(isinstance(h, bool) for h in out["home"])
    assert out["steps"] == [120, 40, 7] and out["zeroed"] == [120, 0, 7], out
    # a serial chain: its replies within some packets' time (a loaded PC's scheduler stretches it)
    assert out["settled_us"] < 200000 * load.loaded(3), out["settled_us"]
    # a stand-in sensor's line loses bytes only while this process is starved past its buffer (a real
    # receiver's FIFO empties every tick): the board must then say garbled, and say nothing else
    lost = out.get("overruns", [0, 0, 0])
    unexplained = [f for f in out["faults"] if not (f[0] == FAULT_LASER and lost[f[1]] and "garbled" in f[2])]
    assert unexplained == [] and out.get("homed", [True] * 3) == [True] * 3, (lost, out)
    frames = out["frames"]
    assert frames, "no laser frame in 200 ms"
    assert [f[0] for f in frames] == list(range(frames[0][0], frames[0][0] + len(frames)))  # consecutive
    assert all(b[1] - a[1] == out["laser_period_us"] for a, b in zip(frames, frames[1:], strict=False))
    assert all(len(f[2]) == 3 and all(0 <= c <= 16383 for c in f[2]) for f in frames)
    assert out["latch"] is None  # no trigger happened
    assert out["room"] > 0 and out["read"] == 0
    assert all(t is None or -40 < t < 125 for t in out["temperatures"]) and out["temperatures"]


def test_a_board_json_naming_no_board_is_refused_by_its_field(tmp_path):
    (tmp_path / "board.json").write_text(json.dumps({"board": "zaber-ild"}))
    r = contract(tmp_path)
    assert r.returncode != 0
    known = "linux, rp2, rp2-zaber-ild, sim, sim-zaber-ild"
    assert f"board.json: field 'board': one of {known}, got 'zaber-ild'" in r.stdout + r.stderr, r.stdout
