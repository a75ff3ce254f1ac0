#!/usr/bin/env python3
"""A lab of machines on loopback: one zenoh router, N virtual boards (real time) with a daemon
each connected to it. Prints the command round trip through the router (``cmd/status``, answered
by the daemon; ``cmd/clear_fault``, through to the controller and back: median and p99), the
state rate end to end per machine for 1 and N machines, and each daemon's CPU at 50 Hz state.

    .venv/bin/python tools/bench_lab.py [--machines 4] [--json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from microcmm import Machine
from microcmm.board import VirtualBoard, sim_config
from microcmm.board.virtual import free_port
from microcmm.daemon import open_session, zenoh_config
from microcmm.daemon.client import DaemonClient, machines

TICKS = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far."""
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS


def round_trips(client: DaemonClient, verb: str, args: dict, n: int) -> dict:
    t = []
    for _ in range(n):
        t0 = time.perf_counter()
        client.ask(verb, args)
        t.append(time.perf_counter() - t0)
    return {"median_ms": float(np.median(t) * 1e3), "p99_ms": float(np.percentile(t, 99) * 1e3), "n": n}


def state_rates(s, ids, seconds: float = 5.0) -> dict:
    got = {mid: 0 for mid in ids}

    def count(smp):
        got[str(smp.key_expr).split("/")[1]] += 1

    sub = s.declare_subscriber("microcmm/*/telemetry/state", count)
    time.sleep(seconds)
    sub.undeclare()
    return {mid: got[mid] / seconds for mid in ids}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--machines", type=int, default=4)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    ids = [f"bench-{k + 1}" for k in range(args.machines)]
    out: dict = {"machines": args.machines}
    with contextlib.ExitStack() as stack, tempfile.TemporaryDirectory() as tmp:
        def spawn(*cmd):
            p = subprocess.Popen([sys.executable, "-m", "microcmm", *cmd], stdout=subprocess.PIPE, text=True)
            stack.callback(p.kill)
            p.stdout.readline()
            return p

        spawn("router", "--listen", endpoint)
        daemons = []
        for k, mid in enumerate(ids):
            board = stack.enter_context(VirtualBoard(sim_config(Machine.load(), time_scale=1.0, seed=k + 1)))
            daemons.append(spawn("daemon", "--board", board.url, "--id", mid, "--connect", endpoint, "--journal",
                                 f"{tmp}/{mid}.db", "--quiet", "--state-hz", "50"))
            if k == 0:
                s = stack.enter_context(open_session(zenoh_config(connect=[endpoint])))
                deadline = time.monotonic() + 30
                while machines(s) != ids[:1] and time.monotonic() < deadline:
                    time.sleep(0.2)
                one = DaemonClient(s, mid)
                stack.callback(one.close)
                out["status_round_trip"] = round_trips(one, "status", {}, 300)
                out["controller_round_trip"] = round_trips(one, "clear_fault", {"code": 0}, 300)
                out["state_hz_one_machine"] = state_rates(s, ids[:1])
        deadline = time.monotonic() + 60
        while machines(s) != ids and time.monotonic() < deadline:
            time.sleep(0.2)
        c0 = {d.pid: cpu_s(d.pid) for d in daemons}
        t0 = time.monotonic()
        out["state_hz_all_machines"] = state_rates(s, ids)
        wall = time.monotonic() - t0
        out["daemon_cpu_percent_at_50_hz"] = [100 * (cpu_s(d.pid) - c0[d.pid]) / wall for d in daemons]
    if args.json:
        print(json.dumps(out, indent=2))
        return
    for name in ("status_round_trip", "controller_round_trip"):
        r = out[name]
        print(f"{name:24s} median {r['median_ms']:.2f} ms, p99 {r['p99_ms']:.2f} ms ({r['n']} through the router)")
    print(f"state, 1 machine          {', '.join(f'{v:.1f}' for v in out['state_hz_one_machine'].values())} Hz")
    print(f"state, {args.machines} machines         "
          f"{', '.join(f'{v:.1f}' for v in out['state_hz_all_machines'].values())} Hz")
    print(f"daemon CPU at 50 Hz       {', '.join(f'{v:.1f}' for v in out['daemon_cpu_percent_at_50_hz'])} % of a core")


if __name__ == "__main__":
    main()
