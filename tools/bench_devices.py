#!/usr/bin/env python3
"""The thesis's devices: the Zaber chain's setpoint rate and trigger-to-stop latency at its baud
rates, the ILD 1302 digital driver's value rate and tick-stamp error, the controller loop's work
per tick on the virtual board with the devices' emulators beside the plain one, and the linux
board's loop jitter (how late each 1 ms tick starts) idle and with two busy processes beside it.

    .venv/bin/python tools/bench_devices.py [--ticks 10000] [--json]

The line figures run the firmware's drivers under the unix port against the emulators in simulated
time, the loop polled at 1 kHz up to 300 µs late; the stop latency runs from the controller's stop
(a broadcast) to the last moving stage standing (the controller's own reaction to the trigger, a tick,
comes on top: see tests/firmware/test_devices_board.py).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from microcmm import Machine
from microcmm.board import VirtualBoard, sim_config
from microcmm.board.pty_devices import LinuxRig
from microcmm.board.virtual import FIRMWARE, micropython
from microcmm.link import Link

ROOT = Path(__file__).resolve().parent.parent


def lines() -> dict:
    r = subprocess.run([micropython(), "-X", "heapsize=32M", str(ROOT / "tools" / "mp" / "bench_devices.py"),
                        str(FIRMWARE)], capture_output=True, text=True, timeout=600, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def loop_work(devices: str | None, seconds: float = 6.0) -> dict:
    """The controller's loop stats (µs) idle on a virtual board, with or without the devices."""
    with VirtualBoard(sim_config(Machine.load(), devices=devices)) as board, Link(board.url) as lk:
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            lk.poll(0.01)
        s = lk.fresh("stats", timeout=3)
        return {"loop_avg_us": s.loop_avg_us, "loop_max_us": s.loop_max_us}


def linux_jitter(ticks: int, busy: int = 0) -> dict:
    """The linux board's controller loop in this process on the devices' emulator: how late each
    tick starts (µs), with ``busy`` spinning processes beside it."""
    from cmmfw.app import LOOP_US, Controller
    from cmmfw.boards.linux import LinuxBoard

    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(busy)]
    try:
        with LinuxRig(sim_config(Machine.load(), devices="zaber-ild"), board=False) as rig:
            board = LinuxBoard(rig.board_config)
            ctl = Controller(board)
            late, next_tick = [], board.ticks_us()
            for _ in range(ticks):
                now = board.ticks_us()
                late.append(now - next_tick)
                ctl.tick(now)
                next_tick += LOOP_US
                board.sleep_until(next_tick)
            board.server.close()
    finally:
        for h in hogs:
            h.kill()
    late.sort()
    return {"busy": busy, "ticks": ticks, "late_p50_us": late[ticks // 2], "late_p99_us": late[ticks * 99 // 100],
            "late_max_us": late[-1]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=10_000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    r = {"lines": lines(), "loop": {"sim": loop_work(None), "sim-zaber-ild": loop_work("zaber-ild")},
         "linux": [linux_jitter(args.ticks), linux_jitter(args.ticks, busy=2)]}
    if args.json:
        print(json.dumps(r, indent=2))
        return
    for c in r["lines"]["chain"]:
        print(f"Zaber chain at {c['baud']:>6} baud: {c['setpoints_per_stage_hz']:6.1f} setpoints/s per stage; stop "
              f"to standing p50 {c['stop_ms_p50']:.2f} ms, max {c['stop_ms_max']:.2f} ms ({c['stops']} stops)")
    la = r["lines"]["lasers"]
    print(f"ILD digital at {la['baud']} baud: {la['values_per_s']:.1f} values/s per sensor; tick stamp error "
          f"p50 {la['stamp_error_us_p50']:.1f} µs, p99 {la['stamp_error_us_p99']:.1f} µs, max "
          f"{la['stamp_error_us_max']:.1f} µs (polls up to {la['poll_jitter_us']} µs late)")
    lp = r["loop"]
    print(f"controller loop work per tick, idle: plain sim board {lp['sim']['loop_avg_us']} µs avg "
          f"({lp['sim']['loop_max_us']} max); with the devices' emulators {lp['sim-zaber-ild']['loop_avg_us']} µs avg "
          f"({lp['sim-zaber-ild']['loop_max_us']} max) — the emulators' share included")
    for j in r["linux"]:
        print(f"linux board loop ({j['busy']} busy processes beside it, {j['ticks']} ticks): tick start late by p50 "
              f"{j['late_p50_us']} µs, p99 {j['late_p99_us']} µs, max {j['late_max_us']} µs")


if __name__ == "__main__":
    main()
