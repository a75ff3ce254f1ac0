#!/usr/bin/env python3
"""The I++ DME server's throughput on the virtual board, side by side in one run:

- transactions per second for ``Get(X(), Y(), Z())`` (TCP, the core, a daemon query, the lasers)
  and for ``IsHomed()`` (the server alone, no machine);
- ``PtMeas`` points per minute round a ring through ``ippd``, beside the same points probed
  through the daemon's client library directly (what ``microcmm measure --daemon`` does),
  blocks of each alternating.

    .venv/bin/python tools/bench_ipp.py [--gets 200] [--rounds 2] [--time-scale 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from microcmm import Machine
from microcmm.board import VirtualBoard, sim_config
from microcmm.board.virtual import free_port
from microcmm.daemon import open_session, zenoh_config
from microcmm.daemon.client import DaemonClient
from microcmm.ippdme.client import Client

RING_MM = {"radius": 8.0, "z0": 42.0, "z1": 48.0}  # MachineCsy mm above the envelope's minimum corner


def start(cmd: list[str]) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-m", "microcmm", *cmd], stdout=subprocess.PIPE, text=True)
    if not p.stdout.readline():
        raise SystemExit(f"{' '.join(cmd)} exited with {p.wait()}")
    return p


def ring_points(m: Machine, n: int = 8):
    """I++ nominal points on the ring's wall and their IJK (out of the material), and the same in
    machine mm with the probing direction (into the material)."""
    o, c = m.ipp_origin_mm, m.envelope_centre - m.ipp_origin_mm
    z = (RING_MM["z0"] + RING_MM["z1"]) / 2
    a = 2 * np.pi * np.arange(n) / n
    ipp = np.stack([c[0] + RING_MM["radius"] * np.cos(a), c[1] + RING_MM["radius"] * np.sin(a), np.full(n, z)], 1)
    ijk = np.stack([-np.cos(a), -np.sin(a), np.zeros(n)], 1)
    return c, z, ipp, ijk, ipp + o, -ijk


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gets", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=2, help="blocks of eight points per path")
    ap.add_argument("--time-scale", type=float, default=5.0, help="virtual board time per real time")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    m = Machine.load()
    c, z, ipp, ijk, P, d = ring_points(m)
    o = m.ipp_origin_mm
    ring = {"kind": "ring", "centre": [o[0] + c[0], o[1] + c[1], 0.0], "radius": RING_MM["radius"],
            "z0": o[2] + RING_MM["z0"], "z1": o[2] + RING_MM["z1"]}
    zport, iport = free_port(), free_port()
    tmp = Path(tempfile.mkdtemp())
    cfg = sim_config(m, workpieces=[ring], laser_noise=0.001, time_scale=args.time_scale)
    out = {"time_scale": args.time_scale}
    with VirtualBoard(cfg) as board:
        procs = [start(["daemon", "--board", board.url, "--id", "bench", "--listen", f"tcp/127.0.0.1:{zport}",
                        "--journal", str(tmp / "j.db"), "--deadman-ms", str(int(500 * args.time_scale)),
                        "--quiet"])]
        procs.append(start(["ippd", "bench", "--connect", f"tcp/127.0.0.1:{zport}", "--bind",
                            f"127.0.0.1:{iport}", "--quiet"]))
        try:
            with Client("127.0.0.1", iport) as ipc, \
                    open_session(zenoh_config(connect=[f"tcp/127.0.0.1:{zport}"])) as s, \
                    DaemonClient(s, "bench") as dc:
                tag = iter(range(1, 99_999))

                def t(cmd: str):
                    return ipc.transact(f"{next(tag):05d} {cmd}")

                for cmd in ("StartSession()", "Home()", f"GoTo(X({c[0]}), Y({c[1]}), Z({z - 25}))",
                            f"GoTo(X({c[0]}), Y({c[1]}), Z({z}))", "SetProp(Tool.PtMeasPar.Approach(2))"):
                    t(cmd)
                for name, cmd in (("get_xyz_per_s", "Get(X(), Y(), Z())"), ("is_homed_per_s", "IsHomed()")):
                    t0 = time.perf_counter()
                    for _ in range(args.gets):
                        t(cmd)
                    out[name] = round(args.gets / (time.perf_counter() - t0), 1)
                ipp_s = direct_s = 0.0
                for _ in range(args.rounds):
                    t0 = time.perf_counter()
                    for p, v in zip(ipp, ijk, strict=True):
                        t(f"PtMeas(X({p[0]:.4f}), Y({p[1]:.4f}), Z({p[2]:.4f}), IJK({v[0]:.6f}, {v[1]:.6f}, 0))")
                    ipp_s += time.perf_counter() - t0
                    t0 = time.perf_counter()
                    for p, v in zip(P, d, strict=True):
                        dc.probe(p, v, prepos_mm=2.0, overtravel_mm=2.0)
                    direct_s += time.perf_counter() - t0
                n = args.rounds * len(P)
                out["ptmeas_points_per_min"] = round(60 * n / ipp_s, 1)
                out["daemon_probe_points_per_min"] = round(60 * n / direct_s, 1)
                out["ipp_over_direct_time"] = round(ipp_s / direct_s, 3)
                t("EndSession()")
        finally:
            for p in procs:
                p.kill()
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:30s} {v}")


if __name__ == "__main__":
    main()
