"""The controller's heap on a starved host: bounded, flat, and a reset that says why.

A busy lab PC starves the twin's process (here: SIGSTOP, as a loaded scheduler does, and a host that
stops reading its serial port). Before, a 1.5 s stall at 5x made 5600 laser frames in one tick and the
controller died of MemoryError (a 16 kB list) or of its watchdog. The soak runs the board on a Pico's
heap (the launcher's HEAP_BYTES) through stalls and reading pauses, and counts: no fault, no reset, the
heap's free figure the same at the end as at the start, what the host did not read dropped and counted
(by the relay, as a USB host that stops reading loses a device's data, and by the host's frame counter).
The transmit queue's own bound is tested in tests/protocol/test_reliable.py.
The default tier runs one minute of board time on the plain twin, the lab tier five minutes through the
device emulators, and `make soak` an hour on the plain twin.
"""

from __future__ import annotations

import os
import signal
import time

import pytest

from microcmm import Machine
from microcmm.board import VirtualBoard, sim_config
from microcmm.link import Link
from tests.firmware.conftest import NEUTRAL


def soak(board, board_s: float, scale: float, stall_s: float = 1.0, deaf_s: float = 5.0):
    """Run ``board`` until its stats say ``board_s`` s of board time passed; every 8 s of real time its
    process is stopped for ``stall_s`` and, every other time, the host reads nothing for ``deaf_s``
    (a starved board's world waits, so board time is the measure). Returns the stats and faults."""
    stats, faults = [], []
    link = Link(board.url).open()
    link.on("stats", lambda m: stats.append(m.fields))
    link.on("fault", lambda m: faults.append(m.text))
    allowed = 1.5 * board_s + 30  # the board must keep two thirds of real time, its stalls included
    deadline = time.monotonic() + allowed
    elapsed = lambda: (stats[-1]["tick"] - stats[0]["tick"]) / 1e6 if stats else 0.0  # noqa: E731
    k = 0
    try:
        while elapsed() < board_s and time.monotonic() < deadline:
            link.poll(8.0 if k % 2 == 0 else 8.0 - deaf_s)
            os.kill(board.proc.pid, signal.SIGSTOP)
            time.sleep(stall_s)
            os.kill(board.proc.pid, signal.SIGCONT)
            if k % 2 == 1:
                time.sleep(deaf_s)  # the host does not read: the relay drops, the controller's queue fills
            k += 1
        link.poll(1.0)
        lost = link.proto.all_stats()["lost"]
    finally:
        link.close()
    assert elapsed() >= board_s, f"{elapsed():.0f} s of board time in {allowed:.0f} s"
    return stats, faults, lost


def flat(stats, share: float = 0.2):
    """Mean heap free (bytes) after collection in the first and last ``share`` of the run."""
    n = max(1, int(len(stats) * share))
    first = sum(s["heap_free"] for s in stats[:n]) / n
    last = sum(s["heap_free"] for s in stats[-n:]) / n
    return first, last


# the limits lie beyond soak()'s own deadline (1.5 s of real time per s of board time, + 30 s); CI's
# busy 2 cores ran the device emulators at about 1x, so the lab tier's soak is five minutes of board time
LAB = pytest.mark.lab, pytest.mark.timeout(540)
HOUR = pytest.mark.soak, pytest.mark.timeout(5500)  # an hour of board time: `make soak`, not CI (31 min there)


@pytest.mark.parametrize("devices, scale, board_s", [
    (None, 5.0, 60.0), pytest.param(None, 5.0, 3600.0, marks=HOUR), pytest.param("zaber-ild", 4.0, 300.0, marks=LAB),
], ids=["sim", "sim-1h", "zaber-ild-5min"])
def test_a_starved_board_keeps_its_heap_and_runs_on(devices, scale, board_s):
    cfg = sim_config(Machine.load(), laser_noise=0.002, time_scale=scale, power_up=NEUTRAL, devices=devices)
    with VirtualBoard(cfg) as board:
        stats, faults, lost = soak(board, board_s, scale)
        resets, boots, dropped = board.watchdog_resets, board.boots, board.dropped_to_host
    first, last = flat(stats)
    print(f"{devices or 'sim'}: {board_s:.0f} s of board time, {len(stats)} stats; heap free {first / 1024:.0f} kB "
          f"(first fifth) → {last / 1024:.0f} kB (last), least {min(s['heap_low'] for s in stats) / 1024:.0f} kB; "
          f"{stats[-1]['gc_count']} collections; frames dropped {stats[-1]['tx_dropped']} (controller), {lost} lost "
          f"(host), {dropped} B (relay); laser frames lost {stats[-1]['laser_lost']}; faults {faults}, watchdog "
          f"resets {resets}, boots {boots}")
    assert not faults, faults
    assert resets == 0 and boots == 1, f"watchdog resets {resets}, boots {boots}"
    # 1 Hz, less the deaf spells (a third of the board time at 5x) and what a starved host did not read
    # in time (the relay drops it): 1353 in an hour beside four busy processes
    assert len(stats) >= 0.25 * board_s, f"{len(stats)} stats in {board_s:.0f} s of board time"
    assert abs(last - first) < 0.05 * first, (first, last)  # nothing accumulates
    # the link came back after every deaf spell: stats kept coming to the end (loopback TCP buffers the
    # stream of a 5 s deaf spell whole; the queue's own drops are tested in tests/protocol)
    gaps = [(b["tick"] - a["tick"]) / 1e6 for a, b in zip(stats, stats[1:], strict=False)]
    assert max(gaps) < min(0.5 * board_s, 120.0), max(gaps)


def test_a_reset_leaves_its_cause_for_the_next_identity(caplog):
    """An exception in the loop: main.py writes it with the heap figures, the watchdog then resets the
    unix port's REPL and adds its own line; the next identity says both, once."""
    with VirtualBoard(sim_config(Machine.load(), time_scale=5.0, power_up=NEUTRAL)) as board:
        with Link(board.url) as link:
            assert link.proto.identity.reset == ""  # power-up
            board.hang("crash")
            deadline = time.monotonic() + 10
            while board.boots < 2 and time.monotonic() < deadline:
                time.sleep(0.05)
        assert board.watchdog_resets == 1 and board.boots == 2, (board.watchdog_resets, board.boots)
        with Link(board.url) as link:
            reset = link.proto.identity.reset
        assert reset.startswith("exception: RuntimeError('crash asked for on the truth port'"), reset
        assert "B free after it" in reset and "; then watchdog: not fed for" in reset, reset
        assert any("the watchdog reset the controller" in r.getMessage() and "exception: RuntimeError" in r.getMessage()
                   for r in caplog.records), caplog.text
        board.reboot()  # a power cycle: no record, and the old one was read once
        deadline = time.monotonic() + 10
        while board.boots < 3 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.5)
        with Link(board.url, timeout=10) as link:
            assert link.proto.identity.reset == "", link.proto.identity.reset
