#!/usr/bin/env python3
"""The web UI's figures on the virtual board, in Debian's chromium (headless), in one run:

- state-to-screen latency: a state sample's controller tick (as wall time, the daemon's clock
  model) to its rendering in the page (measured in the page after the frame that shows it),
  median and p95, while the machine moves;
- the 3-D view with 10⁴ points: the time to draw them, and the page's frame times (p50, p95,
  max) while points keep arriving, beside the same with no points;
- the web server's CPU per connected page (its process's CPU time over a window, with 0, 1 and
  4 pages open: each page gets the machine's state at the daemon's 50 Hz, paced to 30/s).

    .venv/bin/python tools/bench_web.py [--seconds 15] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/ holds the rig's helpers
from microcmm import Machine, scene  # noqa: E402
from microcmm.board import VirtualBoard  # noqa: E402
from microcmm.board.virtual import free_port  # noqa: E402
from microcmm.daemon import open_session, zenoh_config  # noqa: E402
from microcmm.daemon.client import DaemonClient  # noqa: E402
from tests.host.daemon.test_daemon import spawn_daemon  # noqa: E402
from tests.host.web.rig import spawn_web  # noqa: E402
from tests.host.web.test_browser import ARGS  # noqa: E402


def cpu_s(pid: int) -> float:
    """User + system CPU time (s) of a process so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def pct(a, q) -> float:
    return float(np.percentile(a, q)) if len(a) else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=15.0, help="each measuring window (default 15)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium")
    if chromium is None:
        raise SystemExit("needs Debian's chromium (apt-get install chromium)")
    m = Machine.load()
    out: dict = {}
    zport = free_port()
    with tempfile.TemporaryDirectory() as tmp, VirtualBoard(scene.virtual_config(m, "prototype", scene.WORKPIECES,
                                                                                  5.0)) as board:
        d = spawn_daemon(board.url, zport, Path(tmp) / "j.db", "lab-1", "--quiet")
        web, url = spawn_web(zport, Path(tmp) / "out")
        try:
            with open_session(zenoh_config(connect=[f"tcp/127.0.0.1:{zport}"])) as s, sync_playwright() as pw:
                c = DaemonClient(s, "lab-1")
                deadline = time.monotonic() + 30
                while c.status()["link"] != "up" and time.monotonic() < deadline:
                    time.sleep(0.2)
                c.home()
                browser = pw.chromium.launch(executable_path=chromium, args=ARGS)
                # ---- CPU per page: 0, 1, 4 pages, the machine at rest (state at 50 Hz regardless)
                cpu = {}
                pages = []
                for n in (0, 1, 4):
                    while len(pages) < n:
                        p = browser.new_page()
                        p.goto(url)
                        p.wait_for_selector("[data-testid=machine-state]:has-text('lab-1')")
                        pages.append(p)
                    time.sleep(2)
                    t0, c0 = time.monotonic(), cpu_s(web.pid)
                    time.sleep(args.seconds)
                    cpu[n] = 100 * (cpu_s(web.pid) - c0) / (time.monotonic() - t0)
                out["server_cpu_percent"] = {str(k): round(v, 2) for k, v in cpu.items()}
                out["server_cpu_percent_per_page"] = round((cpu[4] - cpu[0]) / 4, 2)
                for p in pages[1:]:
                    p.close()
                page = pages[0]
                # ---- latency while moving: back and forth across the envelope
                page.evaluate("microcmm.latencies.length = 0")
                t_end = time.monotonic() + args.seconds
                k = 0
                while time.monotonic() < t_end:
                    c.move(m.envelope_centre + [0, 0, 10.0 if k % 2 else -10.0], tol_mm=0.05)
                    k += 1
                lat = np.array(page.evaluate("microcmm.latencies")) * 1e3
                out["latency_ms"] = {"n": len(lat), "median": round(pct(lat, 50), 1), "p95": round(pct(lat, 95), 1)}
                # ---- the 3-D view: no points, then 10^4
                page.click("button[data-tab=points]")
                out["view3d"] = {"0": frames(page, args.seconds / 3), "10000": None}
                rng = np.random.default_rng(1)
                u = rng.normal(size=(10_000, 3))
                P = scene.SPHERE_CENTRE + 10.0 * u / np.linalg.norm(u, axis=1, keepdims=True)
                pts = [{"id": i + 1, "time_s": time.time(), "point_mm": p.round(4).tolist(), "cov_mm2": [1e-6] * 9,
                        "feature": "bench", "program": "bench", "sigma_um": [1.0, 1.0, 1.0]} for i, p in enumerate(P)]
                draw_ms = page.evaluate("""pts => { const t0 = performance.now();
                    microcmm.handle({t: 'points', machine: 'lab-1', points: pts});
                    return new Promise(r => requestAnimationFrame(() => requestAnimationFrame(
                        () => r(performance.now() - t0)))); }""", pts)
                page.wait_for_function("document.getElementById('view3d').data[0].x.length >= 10000", timeout=60_000)
                page.evaluate("""() => { let n = 20000; microcmm.feed = setInterval(() => microcmm.handle({t: 'point',
                    machine: 'lab-1', id: ++n, time_s: Date.now() / 1000, point_mm: [-10 + Math.random(), -217.7,
                    -20], cov_mm2: [1e-6,0,0,0,1e-6,0,0,0,1e-6], feature: 'live', program: '', sigma_um: [1,1,1]}),
                    100); }""")
                out["view3d"]["10000"] = frames(page, args.seconds / 3)
                out["view3d"]["10000"]["first_draw_ms"] = round(draw_ms, 1)
                browser.close()
        finally:
            web.kill()
            d.kill()
    if args.json:
        print(json.dumps(out, indent=1))
        return
    lat = out["latency_ms"]
    print(f"state-to-screen latency ({lat['n']} samples, moving): median {lat['median']} ms, p95 {lat['p95']} ms")
    for n, f in out["view3d"].items():
        extra = f", first draw {f['first_draw_ms']} ms" if "first_draw_ms" in f else ""
        print(f"3-D view with {n:>5} points (+10 arriving/s): frame p50 {f['p50_ms']} ms, p95 {f['p95_ms']} ms, "
              f"max {f['max_ms']} ms{extra}")
    c = out["server_cpu_percent"]
    print(f"web server CPU: {c['0']} % with no page, {c['1']} % with 1, {c['4']} % with 4 "
          f"({out['server_cpu_percent_per_page']} % of a core per page)")


def frames(page, seconds: float) -> dict:
    """The page's animation-frame intervals (ms) over ``seconds``."""
    page.evaluate("microcmm.frameTimes.length = 0")
    time.sleep(seconds)
    f = np.array(page.evaluate("microcmm.frameTimes"))
    return {"n": len(f), "p50_ms": round(pct(f, 50), 1), "p95_ms": round(pct(f, 95), 1),
            "max_ms": round(float(f.max()) if len(f) else float("nan"), 1)}


if __name__ == "__main__":
    main()
