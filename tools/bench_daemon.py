#!/usr/bin/env python3
"""Daemon figures on loopback against the virtual board (real time): command round trip
(zenoh query -> daemon -> controller -> acknowledgement -> reply), state telemetry rate end to
end at 750 Hz, and probed points per minute on the 25-point sphere program, coordinated and
sequential strategies in one run.

    .venv/bin/python tools/bench_daemon.py [--time-scale 1] [--json]
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import replace

import numpy as np

from microcmm import Machine, programs, scene
from microcmm.board import VirtualBoard
from microcmm.board.virtual import free_port
from microcmm.daemon import open_session, zenoh_config
from microcmm.measure import load, measure
from microcmm.measure.remote import DaemonProber

DEMO_PROGRAM = programs.path("demo")


def ask(s, key, payload=None):
    (r,) = list(s.get(key, payload=None if payload is None else json.dumps(payload), timeout=5))
    return json.loads(r.ok.payload.to_string())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--time-scale", type=float, default=1.0, help="virtual board time per real time (1: real time)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    port = free_port()
    m = Machine.load()
    cfg = scene.virtual_config(m, "prototype", scene.WORKPIECES, args.time_scale)
    demo = load(DEMO_PROGRAM, m)
    sphere = replace(demo, features=demo.features[:1], derived=[])
    out = {}
    with VirtualBoard(cfg) as board, tempfile.TemporaryDirectory() as tmp:
        d = subprocess.Popen([sys.executable, "-m", "microcmm", "daemon", "--board", board.url, "--id", "bench",
                              "--listen", f"tcp/127.0.0.1:{port}", "--state-hz", "750", "--journal",
                              f"{tmp}/j.db", "--deadman-ms", str(int(1000 * args.time_scale))],
                             stdout=subprocess.PIPE, text=True)
        d.stdout.readline()
        try:
            with open_session(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"])) as s:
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
                prober = DaemonProber(s, "bench", program="bench", timeout_s=300)
                prober.home()
                for strategy in ("coordinated", "sequential"):  # the 25-point ISO 10360-5 sphere, each way
                    prober.strategy = {"strategy": strategy}
                    t0 = time.monotonic()
                    res = measure(sphere, prober, m.probe.ball_diameter / 2)
                    span = time.monotonic() - t0
                    n = len(res.features[0].points)
                    out[f"points_per_minute_{strategy}"] = 60 * n / span
                    out[f"sphere_form_um_{strategy}"] = 1e3 * res.features[0].fit.form
                prober.close()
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
    clock = "real time" if args.time_scale == 1 else f"board clock {args.time_scale:g}x real time"
    for k in ("coordinated", "sequential"):
        print(f"25-point sphere program, {k} strategy: {out[f'points_per_minute_{k}']:.1f} points per minute "
              f"({clock}), form {out[f'sphere_form_um_{k}']:.1f} µm")


if __name__ == "__main__":
    main()
