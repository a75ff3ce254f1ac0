"""The controller keeps itself safe and running without the host's help: homing is bounded (a home
sensor that never switches faults within the travel), and line noise, 0x03 bytes included, never
drops it to the REPL (only mpremote's interrupt does: tests/firmware/test_flash.py)."""

from __future__ import annotations

import json
import os
import random
import subprocess
import time
from pathlib import Path

from cmmwire.table import DONE_FAULT, DONE_PROBE, FAULT_HOME, STATE_HOMED_A, STATE_HOMING, STATE_MOVING
from microcmm import Machine
from microcmm.board import VirtualBoard, sim_config
from microcmm.board.virtual import FIRMWARE, PROTOCOL, micropython
from microcmm.link import Link
from tests.firmware.conftest import configure, start

HERE = Path(__file__).resolve().parent

SPEED = 40_000  # steps/s, the motors' top speed


def test_homing_with_a_dead_home_sensor_faults_within_the_travel():
    m = Machine.load()
    span = int((m.motor.travel_max - m.motor.travel_min) / m.motor.microstep)
    cfg = sim_config(m, time_scale=10.0, power_up=[10.0, 10.0, 10.0], dead_home_sensors=[1])
    with VirtualBoard(cfg) as board, Link(board.url) as link:
        configure(link, deadman_ms=20_000)  # board time: 10x real, heartbeats every 50 ms real
        start_b = link.fresh("state").steps[1]
        assert link.command("home", axes=7, speed=SPEED) == 0
        fault = link.wait_for("fault", timeout=60)
        done = link.wait_for("move_done", timeout=5)
        assert fault.code == FAULT_HOME and "motor b" in fault.text, fault.fields
        assert done.reason == DONE_FAULT
        moved = start_b - done.steps[1]
        # the firmware's bound (span + span // 10 steps, integer) and at most a tick's steps more (a
        # tick on a loaded host may be long: 1 %); CI once stopped on the bound's very step
        assert span + span // 10 <= moved <= span * 1.11, (moved, span)
        first = link.fresh("state")
        time.sleep(0.3)
        later = link.fresh("state")
        assert later.steps == first.steps and not later.flags & (STATE_MOVING | STATE_HOMING)  # stopped
        assert not later.flags & (STATE_HOMED_A << 1)  # b is not homed
        assert link.command("home", axes=7, speed=SPEED) == 6  # the fault is latched until cleared


def test_a_mebibyte_of_line_noise_never_stops_the_controller():
    rng = random.Random(3)
    noise = rng.randbytes(1 << 20)
    assert noise.count(b"\x03") > 3000 and noise.count(b"\r\x03") > 5
    with start(5.0) as board, Link(board.url) as link:
        configure(link)
        boot = link.identity.boot
        replies = []
        link.on("heartbeat_reply", lambda m: replies.append(m.nonce))
        for k in range(0, len(noise), 8192):
            link.port.write(noise[k:k + 8192])
            link.poll(0.001)  # heartbeats go on between the chunks (a restart would raise LinkError here)
        last = (link._nonce + 1) & 0xFFFF  # the next heartbeat goes out behind all the noise: once it is
        # answered, the controller has read every byte (a command sent earlier would wait behind them)
        deadline = time.monotonic() + 60
        while not any(n >= last for n in replies) and time.monotonic() < deadline:
            link.poll(0.01)
        assert any(n >= last for n in replies), "the controller never answered after the noise"
        assert board.boots == 1 and board.proc.poll() is None, board.log.read_text()[-500:]
        assert link.command("clear_fault", code=0) == 0
        assert link.identity.boot == boot and link.proto.stats["resyncs"] == 0
        link.drain("stats")
        stats = link.wait_for("stats", timeout=5)
        assert stats.rx_errors > 100  # the noise was read, counted and skipped


def test_a_serial_line_nobody_drains_has_no_room_and_never_blocks_the_loop(tmp_path):
    """A starved relay once let the pty fill: the controller blocked in its write, stopped feeding
    the watchdog and was reset. The sim board now reports no room and the frame is dropped."""
    import pty
    import tty

    (tmp_path / "sim.json").write_text(json.dumps(sim_config(Machine.load())))
    master, slave = pty.openpty()
    tty.setraw(slave)
    try:
        r = subprocess.run([micropython(), str(HERE / "mp" / "sim_serial_full.py"), str(FIRMWARE),
                            str(tmp_path / "sim.json")], stdin=slave, stdout=slave, stderr=subprocess.PIPE,
                           text=True, timeout=30)
    finally:
        os.close(master)
        os.close(slave)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stderr.strip().splitlines()[-1])
    assert out["written"] >= 4096 and out["room"] == 0, out


def test_a_long_tick_latches_the_crossing_and_places_its_frames(tmp_path):
    """A starved board's loop once ran a tick of about a second: its latch held the steps of the
    tick's end and its frames the machine after the jump, and two points of the thousand-point
    lab run came out 0.6 and 1.0 mm high. The sim board now behaves as the hardware does: the IRQ
    latches the counts of the crossing, the lasers measure at their own instants (lengths
    interpolated along the tick's move: no kinematics per frame, so a late tick costs no more)."""
    m = Machine.load()
    home = m.forward([m.motor.home] * 3, check=False)[0]
    plane = {"kind": "plane", "point": [0.0, 0.0, float(home[2]) + 3.0], "normal": [0.0, 0.0, -1.0]}
    cfg = sim_config(m, workpieces=[plane], laser_noise=0.0, lag_frames=0)
    (tmp_path / "sim.json").write_text(json.dumps(cfg))
    r = subprocess.run([micropython(), str(HERE / "mp" / "sim_long_tick.py"), str(FIRMWARE),
                        str(tmp_path / "sim.json")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["penetration_now"] > 0.5  # the tick's end is far past the surface (a second at 1 mm/s)
    assert abs(out["pen_at_latch"] - out["pretravel"]) < 2e-3, out["pen_at_latch"]  # mm: the crossing
    tick, steps, frame = out["latch"]
    assert 1000 < tick < 1000 + 1000000
    assert out["frames"] >= 750 and out["code_spread"] > 5  # a second at 750 Hz, the lasers moving
    assert out["wrong"] <= 1, out["wrong"]  # each frame where the machine was at its tick (± a code, 6 µm)
    assert out["latch_frame_tick"] <= tick < out["next_frame_tick"]  # the latch names its frame
    # a second tick as long with the board's own FIFO: only the newest frames, the older ones lost
    # (their indices skipped, which the controller counts), never a second's worth made at once
    first, last, n = out["newest"]
    assert n == out["fifo"] and last - first == n - 1, out["newest"]
    assert first > out["last"] + 1, (first, out["last"])


def test_a_contact_in_a_search_segments_last_tick_is_the_searchs(tmp_path):
    """A starved board's tick runs up to 200 ms of board time, a third of a search segment: a contact
    inside a segment's last tick, with none queued behind it (the host sends the search a segment at
    a time), came after the segment's end had been told and latched "probe trigger outside an armed
    move" (an I++ bore measured beside a busy suite, the lab tier's plain twin). It is the search's."""
    cfg = sim_config(Machine.load(), laser_noise=0.0, lag_frames=0, power_up=[150.0] * 3)  # mid-travel
    (tmp_path / "sim.json").write_text(json.dumps(cfg))
    r = subprocess.run([micropython(), str(HERE / "mp" / "search_end_contact.py"), str(FIRMWARE), str(PROTOCOL.parent),
                        str(tmp_path / "sim.json")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["codes"] == [0, 0] and out["penetration"] > 0, out
    told = [t for t in out["told"] if t[0] in ("move_done", "probe_event", "fault")]
    assert out["fault"] == 0 and not [t for t in told if t[0] == "fault"], told
    assert [t[:3] for t in told] == [["move_done", DONE_PROBE, 7], ["probe_event", None, 7]], told


def test_an_idle_loop_ticks_as_seldom_as_its_board_allows(tmp_path):
    """Nothing moving, armed or owed, the sim board's loop ticks every 5 ms (woken for each state on
    its schedule): an idle virtual board took half a core at 5x, and the suite's boards idle most of
    the time. Once a segment is queued, every tick is the loop's 1 ms again."""
    cfg = sim_config(Machine.load(), power_up=[150.0] * 3)
    (tmp_path / "sim.json").write_text(json.dumps(cfg))
    r = subprocess.run([micropython(), str(HERE / "mp" / "loop_ticks.py"), str(FIRMWARE), str(PROTOCOL.parent),
                        str(tmp_path / "sim.json")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["code"] == [0] and out["idle_tick_us"] == 5000, out
    asked = out["asked"]
    gaps = [b - a for a, b in zip(asked, asked[1:], strict=False)]
    idle, moving = gaps[:38], gaps[40:]
    assert max(idle) == 5000 and idle.count(5000) >= len(idle) // 2, idle
    assert moving == [out["loop_us"]] * len(moving), moving
    due = [t for t in out["states"] if t <= asked[39]][1:]  # after the first, sent at the loop's start
    # each state on its schedule: within a period of the one before (a tick is never late for it)
    assert len(due) >= 10 and all(b - a == out["period_us"] for a, b in zip(due, due[1:], strict=False)), due
