#!/usr/bin/env python3
"""Start-up time of the command line: how long ``microcmm --help``, ``--version``, ``proto info``
and ``machine`` take from exec to exit, for this tree and (``--before REV``) for an earlier
commit's ``host/`` and ``protocol/``, run alternately in one session so the machine's load is
shared. ``--daemon`` adds the client commands ``status`` and ``where`` against a daemon (of this
tree) on a virtual board, homed.

    .venv/bin/python tools/bench_cli.py [--before REV] [--daemon] [--runs 7] [--json]

Each figure is the median wall time of ``--runs`` runs (seconds), output discarded.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
COMMANDS = (["--help"], ["--version"], ["proto", "info"], ["machine"])


def tree_at(rev: str, into: Path) -> Path:
    """``host/`` and ``protocol/`` of commit ``rev``, unpacked into ``into``."""
    archive = into / "tree.tar"
    with open(archive, "wb") as f:
        subprocess.run(["git", "-C", str(ROOT), "archive", rev, "host", "protocol"], stdout=f, check=True)
    with tarfile.open(archive) as t:
        t.extractall(into, filter="data")
    return into


def once(tree: Path, argv) -> float | None:
    """Seconds from exec to exit; None where that tree has no such command (--version before it existed)."""
    env = dict(os.environ, PYTHONPATH=f"{tree / 'host'}{os.pathsep}{tree / 'protocol'}")
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "microcmm", *argv], env=env, stdout=subprocess.DEVNULL,
                       stderr=subprocess.PIPE, text=True, cwd=tempfile.gettempdir())
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        if tree == ROOT:
            raise SystemExit(f"microcmm {' '.join(argv)} failed: {r.stderr.strip()[-300:]}")
        return None
    return dt


@contextlib.contextmanager
def daemon(tmp: Path):
    """A homed daemon ``bench`` on a virtual board; yields its zenoh endpoint."""
    from microcmm import Machine
    from microcmm.board import VirtualBoard, sim_config
    from microcmm.board.virtual import free_port
    from microcmm.daemon import open_session, zenoh_config
    from microcmm.daemon.client import DaemonClient

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    with VirtualBoard(sim_config(Machine.load(), time_scale=5.0)) as board:
        d = subprocess.Popen([sys.executable, "-m", "microcmm", "daemon", "--board", board.url, "--id", "bench",
                              "--listen", endpoint, "--journal", str(tmp / "bench.db"), "--deadman-ms", "2500",
                              "--quiet"], stdout=subprocess.PIPE, text=True)
        try:
            d.stdout.readline()
            with open_session(zenoh_config(connect=[endpoint])) as s, DaemonClient(s, "bench") as c:
                deadline = time.monotonic() + 30
                while c.status()["link"] != "up" and time.monotonic() < deadline:
                    time.sleep(0.2)
                c.home()
            yield endpoint
        finally:
            d.kill()
            d.wait()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", help="an earlier commit to compare with (e.g. 158a918)")
    ap.add_argument("--daemon", action="store_true", help="also status and where against a daemon")
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp, contextlib.ExitStack() as stack:
        trees = {"now": ROOT}
        if args.before:
            trees[args.before] = tree_at(args.before, Path(tmp))
        commands = list(COMMANDS)
        if args.daemon:
            ep = stack.enter_context(daemon(Path(tmp)))
            commands += [["status", "bench", "--connect", ep], ["where", "bench", "--connect", ep]]
        times = {name: {" ".join(c[:2]): [] for c in commands} for name in trees}
        for _ in range(args.runs):
            for c in commands:
                for name, tree in trees.items():  # alternated: both see the same load
                    times[name][" ".join(c[:2])].append(once(tree, c))
    result = {name: {c: None if None in v else statistics.median(v) for c, v in per.items()}
              for name, per in times.items()}
    if args.json:
        print(json.dumps(result, indent=2))
        return
    names = list(result)
    print(f"microcmm start-up, median of {args.runs} runs (s)")
    print(f"{'command':<14}" + "".join(f"{n:>12}" for n in names) + ("   ratio" if len(names) == 2 else ""))
    for c in result["now"]:
        row = [result[n][c] for n in names]
        ratio = f"   {row[1] / row[0]:.1f}x" if len(row) == 2 and None not in row else ""
        print(f"{c:<14}" + "".join("           —" if v is None else f"{v:>12.3f}" for v in row) + ratio)


if __name__ == "__main__":
    main()
