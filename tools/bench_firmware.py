#!/usr/bin/env python3
"""Firmware figures under the MicroPython unix port: loop rate and jitter, probe
trigger-to-latch latency, step rate per axis and laser batches per second on the sim board, and
the share of a core an idle virtual board takes at its time scales (what the suite's boards cost).

    .venv/bin/python tools/bench_firmware.py [--ticks 20000] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import tempfile
import time
from pathlib import Path

from microcmm import Machine
from microcmm.board import VirtualBoard, sim_config
from microcmm.board.virtual import FIRMWARE, PROTOCOL, micropython
from microcmm.link import Link

ROOT = Path(__file__).resolve().parent.parent
MM = 1 / 0.09921875e-3


def loop_timing(ticks: int) -> dict:
    cfg = sim_config(Machine.load())
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump(cfg, f)
    r = subprocess.run([micropython(), str(ROOT / "tools" / "mp" / "bench_loop.py"), str(FIRMWARE),
                        str(PROTOCOL.parent), f.name, str(ticks)], capture_output=True, text=True, timeout=600,
                       check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def on_board(probes: int = 5) -> dict:
    sphere = {"kind": "sphere", "centre": [14.4187, -217.7315, -30.0], "radius": 10.0}
    cfg = sim_config(Machine.load(), workpieces=[sphere], power_up=[150.0] * 3, laser_noise=0.002)
    out = {}
    with VirtualBoard(cfg) as board, Link(board.url) as lk:
        assert lk.command("configure", deadman_ms=500, state_period_ms=10, laser_batch=25, laser_period_us=1333,
                          travel_min=[-int(150 * MM)] * 3, travel_max=[int(150 * MM)] * 3,
                          speed_max=[int(4 * MM)] * 3, accel_max=[int(20 * MM)] * 3) == 0
        lk.drain()
        t0 = time.monotonic()
        while time.monotonic() - t0 < 10:
            lk.poll(0.005)
        batches = lk.drain("laser_batch")
        span = (batches[-1].first_tick - batches[0].first_tick) / 1e6
        out["laser_batches_per_s"] = (len(batches) - 1) / span
        out["laser_frames_lost"] = sum(b.overflow for b in batches)
        out["link_lost_frames"] = lk.proto.stats["lost"]
        # the fastest segment the limits allow: 4 mm/s
        steps = int(8 * MM)
        assert lk.command("segment", segment_id=1, start_tick=0, duration_us=2_200_000, accel_us=200_000,
                          decel_us=200_000, steps=[steps, steps, steps], flags=0) == 0
        lk.wait_for("move_done", timeout=5)
        states = lk.drain("state")
        rates = [(b.steps[0] - a.steps[0]) / ((b.tick - a.tick) / 1e6) for a, b in zip(states, states[1:], strict=False)
                 if b.tick > a.tick]
        out["max_step_rate_per_axis"] = max(rates)
        lat = []
        for k in range(probes):
            back = lk.fresh("state").steps
            assert lk.command("segment", segment_id=10 + k, start_tick=0, duration_us=3_000_000, accel_us=200_000,
                              decel_us=200_000, steps=[-back[i] for i in range(3)], flags=0) == 0
            lk.wait_for("move_done", where=lambda m, k=k: m.segment_id == 10 + k, timeout=5)
            assert lk.command("arm_probe", expiry_ms=20_000) == 0
            assert lk.command("segment", segment_id=20 + k, start_tick=0, duration_us=12_000_000, accel_us=300_000,
                              decel_us=300_000, steps=[-int(12 * MM)] * 3, flags=1) == 0
            ev = lk.wait_for("probe_event", timeout=20)
            lat.append((ev.latch_tick - ev.trigger_tick) & 0xFFFFFFFF)
        out["trigger_to_latch_us"] = {"max": max(lat), "mean": sum(lat) / len(lat), "n": len(lat)}
        stats = lk.wait_for("stats", timeout=3)
        out["stats"] = stats.fields
    return out


def idle_cpu(scales=(1.0, 5.0, 10.0), seconds: float = 10.0) -> dict:
    """The share of one core (0..1) an idle virtual board's process takes over ``seconds``, per time scale."""
    def cpu_s(pid: int) -> float:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime

    out = {}
    for scale in scales:
        with VirtualBoard(sim_config(Machine.load(), time_scale=scale)) as board:
            time.sleep(2.0)  # past its boot
            c0 = cpu_s(board.proc.pid)
            time.sleep(seconds)
            out[f"{scale:g}x"] = (cpu_s(board.proc.pid) - c0) / seconds
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=20_000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    r = {"loop": loop_timing(args.ticks), "board": on_board(), "idle_cpu": idle_cpu()}
    if args.json:
        print(json.dumps(r, indent=2))
        return
    lp, b = r["loop"], r["board"]
    print(f"loop: {lp['rate_hz']:.0f} Hz (target 1000), tick start late by max {lp['late_max_us']} µs, "
          f"99.9th percentile {lp['late_p999_us']} µs; work per tick avg {lp['work_avg_us']:.0f} µs, "
          f"99.9th {lp['work_p999_us']} µs, max {lp['work_max_us']} µs")
    t = b["trigger_to_latch_us"]
    print(f"probe trigger to latch: max {t['max']} µs, mean {t['mean']:.0f} µs over {t['n']} probes")
    print(f"max step rate per axis (at the 4 mm/s limit): {b['max_step_rate_per_axis']:.0f} steps/s")
    print(f"laser batches: {b['laser_batches_per_s']:.2f} /s sustained (30 expected), {b['laser_frames_lost']} "
          f"frames lost, {b['link_lost_frames']} link frames lost")
    print("an idle virtual board's share of a core: " + ", ".join(f"{k} {v:.0%}" for k, v in r["idle_cpu"].items()))


if __name__ == "__main__":
    main()
