#!/usr/bin/env python3
"""Daemon figures on loopback against the virtual board (real time): command round trip
(zenoh query -> daemon -> controller -> acknowledgement -> reply), state telemetry rate end to
end at 750 Hz, and probed points per minute (coordinated strategy).

    .venv/bin/python tools/bench_daemon.py [--probes 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np
import zenoh

from microcmm import Machine
from microcmm.board import VirtualBoard, sim_config
from microcmm.board.virtual import free_port
from microcmm.daemon import zenoh_config

CENTRE = [14.4187, -217.7315, -30.0]


def ask(s, key, payload=None):
    (r,) = list(s.get(key, payload=None if payload is None else json.dumps(payload), timeout=5))
    return json.loads(r.ok.payload.to_string())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--probes", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    port = free_port()
    cfg = sim_config(Machine.load(), workpieces=[{"kind": "sphere", "centre": CENTRE, "radius": 10.0}],
                     laser_noise=0.005)
    out = {}
    with VirtualBoard(cfg) as board, tempfile.TemporaryDirectory() as tmp:
        d = subprocess.Popen([sys.executable, "-m", "microcmm", "daemon", "--board", board.url, "--id", "bench",
                              "--listen", f"tcp/127.0.0.1:{port}", "--state-hz", "750", "--journal",
                              f"{tmp}/j.db"], stdout=subprocess.PIPE, text=True)
        d.stdout.readline()
        try:
            with zenoh.open(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"])) as s:
                deadline = time.monotonic() + 15
                while time.monotonic() < deadline:  # until the daemon answers and its link is up
                    replies = list(s.get("microcmm/bench/cmd/status", timeout=2))
                    if replies and json.loads(replies[0].ok.payload.to_string())["ok"]["link"] == "up":
                        break
                    time.sleep(0.1)
                for verb, payload in (("clear_fault", {}), ("status", None)):
                    lat = []
                    for _ in range(100):
                        t = time.perf_counter()
                        ask(s, f"microcmm/bench/cmd/{verb}", payload)
                        lat.append((time.perf_counter() - t) * 1e3)
                    out[f"{verb}_round_trip_ms"] = {"p50": float(np.percentile(lat, 50)),
                                                   "p99": float(np.percentile(lat, 99))}
                got = []
                sub = s.declare_subscriber("microcmm/bench/telemetry/state", lambda smp: got.append(time.monotonic()))
                time.sleep(5.0)
                sub.undeclare()
                out["state_hz_end_to_end"] = (len(got) - 1) / (got[-1] - got[0])
                done = []
                ev = s.declare_subscriber("microcmm/bench/events/action",
                                          lambda smp: done.append(json.loads(smp.payload.to_string())))
                # the coordinated strategy: approach the sphere's top and four points at 45°, retracting between
                normals = [np.array([0, 0, 1.0])] + [np.array([np.cos(a) / 2 ** 0.5, np.sin(a) / 2 ** 0.5, 2 ** -0.5])
                                                     for a in np.linspace(0, 2 * np.pi, args.probes)[:-1]]
                ask(s, "microcmm/bench/cmd/move", {"target_mm": [44.4187, -217.7315, -5.0], "tol_mm": 0.05})
                t0 = None
                for n in normals:
                    reply = ask(s, "microcmm/bench/cmd/probe", {"point_mm": (np.array(CENTRE) + 10 * n).tolist(),
                                                               "direction": (-n).tolist(), "prepos_mm": 4.0})
                    t0 = t0 or time.monotonic()
                last = reply["accepted"]
                while not any(e["action"] == last and e["state"] != "started" for e in done):
                    time.sleep(0.1)
                started = [e for e in done if e["verb"] == "probe" and e["state"] == "started"]
                finished = [e for e in done if e["verb"] == "probe" and e["state"] == "done"]
                ev.undeclare()
                span = time.monotonic() - t0
                out["probed_points_per_minute_coordinated"] = 60 * len(finished) / span
                out["probes"] = {"started": len(started), "done": len(finished)}
        finally:
            d.send_signal(signal.SIGTERM)
            d.wait(10)
    if args.json:
        print(json.dumps(out, indent=2))
        return
    c, st = out["clear_fault_round_trip_ms"], out["status_round_trip_ms"]
    print(f"command round trip (zenoh -> controller -> reply): p50 {c['p50']:.2f} ms, p99 {c['p99']:.2f} ms; "
          f"status (from the daemon's snapshot): p50 {st['p50']:.2f} ms, p99 {st['p99']:.2f} ms")
    print(f"state telemetry end to end: {out['state_hz_end_to_end']:.0f} Hz (750 asked)")
    print(f"probed points per minute, coordinated strategy: {out['probed_points_per_minute_coordinated']:.1f} "
          f"({out['probes']['done']} points, real time)")


if __name__ == "__main__":
    main()
