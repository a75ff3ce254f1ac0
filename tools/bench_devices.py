#!/usr/bin/env python3
"""The thesis's devices: the Zaber chain's setpoint rate and trigger-to-stop latency at its baud
rates, the ILD 1302 digital driver's value rate and tick-stamp error, and the controller loop's
work per tick on the virtual board with the devices' emulators beside the plain one.

    .venv/bin/python tools/bench_devices.py [--json]

The line figures run the firmware's drivers under the unix port against the emulators in simulated
time, the loop polled at 1 kHz up to 300 µs late; the stop latency runs from the controller's stop
(a broadcast) to the last moving stage standing (the controller's own reaction to the trigger, a tick,
comes on top: see tests/firmware/test_devices_board.py).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time
from pathlib import Path

from microcmm import Machine
from microcmm.board import VirtualBoard, sim_config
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    r = {"lines": lines(), "loop": {"sim": loop_work(None), "sim-zaber-ild": loop_work("zaber-ild")}}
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


if __name__ == "__main__":
    main()
