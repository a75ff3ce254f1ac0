"""The controller on the virtual board: handshake, motion, limits, probe, safety (real firmware,
real MicroPython unix port, real serial over a socket)."""

from __future__ import annotations

import os
import time

import pytest

import cmmwire
from cmmwire.table import (
    DONE_COMPLETE,
    DONE_FAULT,
    DONE_PROBE,
    STATE_FAULT,
    STATE_HOMED_A,
    STATE_MOVING,
    STATE_TRIGGERED,
)
from microcmm.link import Link
from tests import load
from tests.firmware.conftest import DEADMAN_MS, MM, configure, goto, open_link


def segment(link, steps, duration_us=1_000_000, accel_us=200_000, decel_us=200_000, flags=0, segment_id=1):
    return link.command("segment", segment_id=segment_id, start_tick=0, duration_us=duration_us, accel_us=accel_us,
                        decel_us=decel_us, steps=steps, flags=flags)


def test_handshake_names_the_board(board):
    with Link(board.url) as lk:
        ident = lk.identity
        assert ident.board == "sim" and ident.table_hash == cmmwire.TABLE_HASH
        assert ident.step_fm == [99_218_750] * 3 and ident.loop_hz == 1000


def test_commands_need_configuration_and_reboot_forgets_it(board):
    board.reboot()
    time.sleep(1.0)
    with Link(board.url) as lk:
        assert lk.identity.config_crc == 0
        assert segment(lk, [100, 100, 100]) == 11  # not configured
        configure(lk)
        assert segment(lk, [100, 100, 100], segment_id=2) == 0


def test_segment_moves_all_axes_together_on_the_profile(link):
    goto(link, [0.0, 0.0, 0.0])
    start = link.fresh("state").steps
    steps = [20_000, -4_000, 12_000]
    link.drain("state")
    assert segment(link, steps, segment_id=7) == 0
    done = link.wait_for("move_done", where=lambda m: m.segment_id == 7, timeout=5)
    assert done.reason == DONE_COMPLETE
    assert done.steps == [start[i] + steps[i] for i in range(3)]
    states = [m for m in link.drain("state") if m.flags & STATE_MOVING]
    assert len(states) > 50
    for m in states:  # the three axes are at the same fraction of their moves at every instant
        frac = [(m.steps[i] - start[i]) / steps[i] for i in range(3)]
        assert max(frac) - min(frac) < 2e-3
    t = [m.tick for m in states]
    assert t[-1] - t[0] == pytest.approx(1_000_000, abs=40_000)
    # trapezoid with 0.2 s ramps: a quarter of the way at 0.325 s (area 0.1 + 0.125 of 0.8)
    quarter = min(states, key=lambda m: abs((m.steps[0] - start[0]) / steps[0] - 0.25))
    assert quarter.tick - t[0] == pytest.approx(300_000, abs=40_000)


def test_limits_refuse_before_moving(link):
    pos = link.fresh("state").steps
    assert segment(link, [int(200 * MM), 0, 0]) == 5  # beyond the configured travel
    assert segment(link, [int(30 * MM), 0, 0], duration_us=1_000_000) == 3  # 30 mm/s > 4 mm/s
    assert segment(link, [1000, 0, 0], accel_us=0) == 3  # no ramp: infinite acceleration
    time.sleep(0.1)
    link.drain("state")
    assert link.fresh("state").steps == pos


def test_probe_trigger_latches_stops_and_reports(link, board):
    goto(link, [0.0, 0.0, 0.0])  # tip at z = -9.3; the sphere's top at -20, the ball's bottom at -11.3
    assert link.command("arm_probe", expiry_ms=20_000) == 0
    down = [-int(15 * MM)] * 3
    speed_us = int(15e6)  # about 1 mm/s down
    assert segment(link, down, duration_us=speed_us, accel_us=500_000, decel_us=500_000, flags=1,
                   segment_id=3) == 0
    done = link.wait_for("move_done", where=lambda m: m.segment_id == 3, timeout=20)
    assert done.reason == DONE_PROBE
    ev = link.wait_for("probe_event", timeout=5)
    latency = (ev.latch_tick - ev.trigger_tick) & 0xFFFFFFFF
    # latched in the very tick whose steps made the contact: within one 1 ms tick, or, on a host
    # whose cores are all busy (the unix port is descheduled), within the stretched tick (10.7 ms seen at a
    # load average of 4.7 on two cores: the bound widens with the load, as the suite's others do)
    tick_us = 10_000 * load.stretch() if load.busy() else 1100
    assert 0 <= latency <= tick_us, (latency, os.getloadavg())
    per_tick = max(abs(d) for d in down) * 2 * tick_us // speed_us + 2  # steps in one (stretched) tick, peak speed
    moved = [abs(done.steps[i] - ev.steps[i]) for i in range(3)]
    assert max(moved) <= per_tick, f"{moved} steps after the trigger, {per_tick} in a tick"  # stopped within it
    assert 1 <= ev.before <= 4 and len(ev.samples) % 3 == 0 and len(ev.samples) >= 15
    truth = board.truth()
    overtravel = truth["max_penetration"] - 1e-3  # past the trigger point (pre-travel 1 µm)
    assert 0 <= overtravel < 0.01  # at 1 mm/s: µm, far below the TP8's 5.5 mm
    link.drain("state")
    assert link.fresh("state").flags & STATE_TRIGGERED, "standing at the contact: triggered"
    assert segment(link, [int(2 * MM)] * 3, segment_id=5) == 0  # the retract
    link.wait_for("move_done", where=lambda m: m.segment_id == 5, timeout=10)
    link.drain("state")
    assert not link.fresh("state").flags & STATE_TRIGGERED, "off the contact the probe is no longer triggered"


def test_trigger_outside_an_armed_move_is_a_fault(link):
    goto(link, [-7.0, -7.0, -7.0])  # 1.7 mm above the sphere (contact near -8.7 mm)
    assert segment(link, [-int(4 * MM)] * 3, duration_us=3_000_000, accel_us=500_000, decel_us=500_000,
                   segment_id=4) == 0  # not armed: runs into the sphere
    done = link.wait_for("move_done", where=lambda m: m.segment_id == 4, timeout=8)
    assert done.reason == DONE_FAULT
    fault = link.wait_for("fault", where=lambda m: m.code == 4)
    assert "outside an armed move" in fault.text
    assert link.fresh("state").flags & STATE_FAULT
    assert segment(link, [10, 10, 10], segment_id=5) == 6  # refused while latched
    assert link.command("clear_fault", code=0) == 0
    goto(link, [0.0, 0.0, 0.0])


def test_dead_man_stops_a_silent_host(board):
    lk = open_link(board, deadman_ms=200)
    try:
        goto(lk, [10.0, 10.0, 10.0])
        assert segment(lk, [int(10 * MM)] * 3, duration_us=4_000_000, accel_us=500_000, decel_us=500_000,
                       segment_id=9) == 0
        lk.heartbeat = False
        t_quiet = time.monotonic()
        time.sleep(0.6)  # no byte from the host for 600 ms
        fault = lk.wait_for("fault", where=lambda m: m.code == 1, timeout=3)
        assert "dead-man" in fault.text
        assert lk.wait_for("move_done", where=lambda m: m.segment_id == 9).reason == DONE_FAULT
        assert time.monotonic() - t_quiet < 1.5
        lk.heartbeat = True
        a = lk.fresh("state").steps
        time.sleep(0.2)
        lk.drain("state")
        assert lk.fresh("state").steps == a  # it stays stopped
        assert lk.command("clear_fault", code=0) == 0
    finally:
        lk.close()


def test_estop_stops_and_latches_until_cleared(link):
    goto(link, [10.0, 10.0, 10.0])
    d = int(5 * MM)
    assert segment(link, [d, d, d], duration_us=3_000_000, accel_us=300_000, decel_us=300_000, segment_id=11) == 0
    time.sleep(0.3)
    assert link.command("estop", reason=1) == 0
    assert link.wait_for("move_done", where=lambda m: m.segment_id == 11).reason == DONE_FAULT
    assert link.wait_for("fault", where=lambda m: m.code == 2)
    assert segment(link, [1, 1, 1], segment_id=12) == 6
    assert link.command("clear_fault", code=0) == 0
    assert segment(link, [1, 1, 1], segment_id=13) == 0


def test_homing_finds_the_sensor(fast_link, fast_board):
    assert fast_link.command("home", axes=7, speed=int(4 * MM)) == 0
    fast_link.wait_for("move_done", timeout=30)
    st = fast_link.fresh("state")
    assert st.steps == [0, 0, 0] and st.flags & (7 * STATE_HOMED_A) == 7 * STATE_HOMED_A
    truth = fast_board.truth()
    # the slow second approach (4/20 mm/s) puts the zero within a few µm of the sensor's edge (home height):
    # one tick of travel; a starved process's tick may stretch to 200 ms of board time (MAX_GAP_US), 40 µm
    off = [abs(p[2] - 150.0) for p in truth["pivots"]]
    assert max(off) < (0.045 if load.busy() else 0.01), f"zero {off} mm from the sensor's edge"


def test_the_clock_model_follows_the_controller(fast_board):
    """The virtual board's clock runs 10x real time: the model sees the rate, and maps a state's tick
    onto a host time that its reception follows by the link's one-way latency, within the
    uncertainty the model states itself."""
    import numpy as np

    with Link(fast_board.url) as lk:
        # each state's reception, stamped where the link reads it (as the model's own samples are):
        # the model is judged against that, not against when this loop got round to the state
        stamps = []
        lk.handlers.setdefault("state", []).append(lambda m: stamps.append((m.tick, time.monotonic())))
        # a loaded PC delays some samples by tenths of a second: a longer look, a wider bound
        deadline = time.monotonic() + 3.0 * load.loaded(2.0)
        while time.monotonic() < deadline:
            lk.poll(0.001)
            lk.drain()
        # the rate against the states' own: in each tenth of the look the least delayed reception (as NTP
        # filters its samples), a line through those; a starved twin's world waits, so a busy PC's board
        # runs under its 10x (8.1x seen beside two xdist workers) and the model must see that, not 10x
        T, R = np.array(stamps[len(stamps) // 20:]).T  # past the first (a link that just opened)
        late = R - (T - T[0]) / 10e6
        quiet = [k[np.argmin(late[k])] for k in np.array_split(np.arange(len(T)), 10)]
        seen = 1.0 / np.polyfit(T[quiet], R[quiet], 1)[0]
        assert lk.clock.rate == pytest.approx(seen, rel=0.01 * load.loaded(2.0)), (lk.clock.rate, seen)
        assert load.busy() or lk.clock.rate == pytest.approx(10e6, rel=0.02), lk.clock.rate
        stamps.clear()
        while len(stamps) < 20:
            lk.poll(0.01)
        gaps = []
        for tick, received in stamps[:20]:
            t, u = lk.clock.host_time(tick)
            gaps.append(received - t)
        # a reception follows its tick: a gap is the one-way latency less the model's error, so never
        # below -2u; the latency is what the slowest clock query took one way, half its round trip
        # (idle a millisecond), and on a busy PC the reading loop's own lateness besides (two busy
        # cores: CI saw 54-82 ms gaps with u 15 ms, a fresh clone 90 and 190 ms with u 33 and 42 ms)
        latency = float(max(half for _, _, half in lk.clock.brackets))
        assert min(gaps) >= -2 * u - 0.001, (min(gaps), u)
        bound = (latency + 2 * u + 0.01) * load.loaded(4.0)
        assert np.median(gaps) <= bound, (np.median(gaps), latency, u, bound)


def test_a_jog_leaves_the_end_of_travel_it_stands_on_and_stops_at_the_one_it_runs_into(link):
    """Homing leaves the carriages at the bottom of their travel: the jog up from there must run,
    and a jog down past it must stop with a soft-limit fault."""
    goto(link, [0.0, 0.0, 0.0])
    pos = link.fresh("state").steps
    lo = [pos[0], -int(150 * MM), -int(150 * MM)]
    code = link.command("configure", deadman_ms=DEADMAN_MS, state_period_ms=10, laser_batch=25, laser_period_us=1333,
                        travel_min=lo, travel_max=[int(150 * MM)] * 3, speed_max=[int(4 * MM)] * 3,
                        accel_max=[int(20 * MM)] * 3)
    assert code == 0, cmmwire.ERRORS[code]
    try:
        assert link.command("jog", speed=[int(1 * MM), 0, 0], duration_ms=300) == 0
        done = link.wait_for("move_done", timeout=3)
        assert done.reason == DONE_COMPLETE, done
        up = link.fresh("state").steps[0]
        assert up - pos[0] == pytest.approx(0.3 * MM, rel=0.02)
        assert link.command("jog", speed=[-int(1 * MM), 0, 0], duration_ms=2000) == 0
        done = link.wait_for("move_done", timeout=5)
        assert done.reason == DONE_FAULT, done
        assert pos[0] - 0.01 * MM <= link.fresh("state").steps[0] < up  # stopped at the limit, not past it
        assert link.fresh("state").flags & STATE_FAULT
    finally:
        link.command("clear_fault", code=0)
        configure(link)
