#!/usr/bin/env python3
"""The dead-man under load: a daemon at real time with the shipped dead-man (500 ms) keeps its
controller fed through a long run of moves while busy processes load every core. Prints the
controller's dead-man trips (faults 1), the longest host silence it saw while moving (its stats'
host_gap_max_ms), the moves run and the controller's heap at the start and the end.

    .venv/bin/python tools/soak_deadman.py [--minutes 10] [--load 4] [--time-scale 1] [--json]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time

from microcmm import Machine
from microcmm.board import VirtualBoard, sim_config
from microcmm.board.virtual import free_port
from microcmm.daemon import open_session, zenoh_config
from microcmm.daemon.client import DaemonClient, DaemonError

# two tips above the demo's reference sphere's table, 30 mm apart (mm)
TIPS = ([44.4187, -217.7315, -5.0], [14.4187, -217.7315, -5.0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="real minutes of moves")
    ap.add_argument("--load", type=int, default=4, help="busy processes beside it")
    ap.add_argument("--time-scale", type=float, default=1.0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.load)]
    port, faults, stats = free_port(), [], []
    try:
        with tempfile.TemporaryDirectory() as tmp, \
                VirtualBoard(sim_config(Machine.load(), laser_noise=0.005, time_scale=args.time_scale)) as board:
            d = subprocess.Popen([sys.executable, "-m", "microcmm", "daemon", "--board", board.url, "--id", "soak",
                                  "--listen", f"tcp/127.0.0.1:{port}", "--journal", f"{tmp}/soak.db", "--quiet"],
                                 stdout=subprocess.PIPE, text=True)
            try:
                d.stdout.readline()
                with open_session(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"])) as s, \
                        DaemonClient(s, "soak", action_timeout_s=300) as c:
                    s.declare_subscriber("microcmm/soak/events/fault",
                                         lambda smp: faults.append(json.loads(smp.payload.to_string())))
                    s.declare_subscriber("microcmm/soak/telemetry/stats",
                                         lambda smp: stats.append(json.loads(smp.payload.to_string())["controller"]))
                    deadline = time.monotonic() + 60
                    while c.status().get("link") != "up" and time.monotonic() < deadline:
                        time.sleep(0.2)
                    c.home()
                    t0, moves, failed = time.monotonic(), 0, []
                    while time.monotonic() - t0 < 60 * args.minutes:
                        try:
                            c.move(TIPS[moves % 2], tol_mm=0.05)
                        except DaemonError as exc:  # a trip fails the move: count it, recover, go on
                            failed.append(str(exc))
                            c.clear_fault()
                            if c.status().get("needs_homing"):
                                c.home()
                        moves += 1
                    took = time.monotonic() - t0
            finally:
                d.terminate()
                d.wait(timeout=10)
            resets = board.watchdog_resets
    finally:
        for p in busy:
            p.kill()
    trips = [f for f in faults if f.get("code") == 1]
    out = {"minutes": round(took / 60, 1), "load": args.load, "time_scale": args.time_scale, "moves": moves,
           "moves_failed": len(failed), "first_failure": failed[0] if failed else None,
           "deadman_trips": len(trips), "faults": len(faults), "watchdog_resets": resets,
           "host_gap_max_ms": max(s["host_gap_max_ms"] for s in stats),
           "heap_free_kB": [round(stats[0]["heap_free"] / 1024), round(stats[-1]["heap_free"] / 1024)]}
    if args.json:
        print(json.dumps(out))
        return
    print(f"{out['minutes']} min of moves beside {args.load} busy processes, at {args.time_scale:g}x: "
          f"{moves} moves ({len(failed)} failed), dead-man trips {len(trips)} (faults {len(faults)}), "
          f"watchdog resets {resets}; "
          f"longest host silence while moving {out['host_gap_max_ms']} ms (dead-man 500 ms); controller heap "
          f"{out['heap_free_kB'][0]} → {out['heap_free_kB'][1]} kB free")


if __name__ == "__main__":
    main()
