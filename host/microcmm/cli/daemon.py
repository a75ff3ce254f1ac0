"""``microcmm daemon`` (bridge one machine to zenoh) and ``microcmm monitor`` (watch machines)."""

from __future__ import annotations

import json
import signal
import sys
import threading
import time

import numpy as np
import zenoh

from ..daemon import Daemon, open_session, zenoh_config
from ..daemon.schema import state_words
from ..daemon.service import machine_key
from ..machine import Machine
from .screen import Screen


def register(sub) -> None:
    from . import add_common

    p = sub.add_parser("daemon", help="run the host daemon for one machine: controller link <-> zenoh")
    p.add_argument("--board", required=True, help="pyserial URL of the controller (/dev/ttyACM0, socket://…)")
    p.add_argument("--id", default=None, help="machine id in the zenoh keys (default: the machine file's name)")
    p.add_argument("--listen", action="append", help="zenoh endpoint to listen on (default tcp/127.0.0.1:7447)")
    p.add_argument("--connect", action="append", help="zenoh endpoint to connect to")
    p.add_argument("--zenoh-config", help="a zenoh JSON5 configuration file (TLS, users, ACL), used as given")
    p.add_argument("--state-hz", type=float, default=50.0, help="telemetry state rate (default %(default)s)")
    p.add_argument("--strategy", choices=("coordinated", "sequential"), default="coordinated",
                   help="how moves go: all motors along the Cartesian path, or one at a time (thesis 5.3.1)")
    p.add_argument("--raw-lasers", action="store_true", help="also publish the raw laser batches (telemetry/laser)")
    p.add_argument("--journal", default=None, help="SQLite journal of measured points (default: <id>-journal.db)")
    p.add_argument("--no-configure", action="store_true", help="leave the controller's configuration as it is")
    p.add_argument("--speed", type=float, default=3.0, help="travel speed, mm/s (default %(default)s)")
    p.add_argument("--probe-speed", type=float, default=1.0, help="probing speed, mm/s (default %(default)s)")
    p.add_argument("--quiet", action="store_true", help="no operator lines (link, homing, faults) on stderr")
    p.add_argument("--deadman-ms", type=int, default=500,
                   help="the controller stops when the host is silent this long (default %(default)s)")
    add_common(p)
    p.set_defaults(run=run_daemon, render=None)

    p = sub.add_parser("router", help="a zenoh router for a lab of machines: daemons and monitors --connect to it")
    p.add_argument("--listen", action="append", help="endpoint to listen on (default tcp/127.0.0.1:7447)")
    p.add_argument("--zenoh-config", help="a zenoh JSON5 configuration file (TLS, users, ACL), used as given")
    p.set_defaults(run=run_router, render=None)

    p = sub.add_parser("monitor", help="watch machines on zenoh: state, events, machines appearing and vanishing")
    p.add_argument("machine_id", nargs="?", default="*")
    p.add_argument("--connect", action="append", help="zenoh endpoint (default tcp/127.0.0.1:7447)")
    p.add_argument("--zenoh-config")
    p.add_argument("--count", type=int, default=0, help="exit after this many lines (0: run until Ctrl-C)")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.set_defaults(run=run_monitor, render=None)


def _stop_on_signals() -> threading.Event:
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


def run_daemon(args) -> None:
    m = Machine.load(args.machine)
    # connected to a router, a daemon listens on nothing unless told: several run on one host
    default = None if args.zenoh_config or args.connect else ["tcp/127.0.0.1:7447"]
    cfg = zenoh_config(listen=args.listen or default, connect=args.connect, config_file=args.zenoh_config)
    mid = machine_key(args.id or m.name)
    daemon = Daemon(args.board, m, mid, cfg, state_hz=args.state_hz, journal=args.journal or f"{mid}-journal.db",
                    speed_mm_s=args.speed, probe_speed_mm_s=args.probe_speed, deadman_ms=args.deadman_ms,
                    raw_lasers=args.raw_lasers, strategy=args.strategy, verbose=not args.quiet)
    daemon.configure = not args.no_configure
    stop = _stop_on_signals()
    print(json.dumps({"machine": daemon.id, "prefix": daemon.prefix, "board": args.board}), flush=True)
    daemon.run(stop)
    return None


def run_router(args) -> None:
    """Route until SIGINT/SIGTERM (zenoh-python's router mode: zenohd is not needed)."""
    listen = args.listen or (None if args.zenoh_config else ["tcp/127.0.0.1:7447"])
    cfg = zenoh_config(listen=listen, config_file=args.zenoh_config, mode="router")
    stop = _stop_on_signals()
    with open_session(cfg, wait_s=0):
        print(json.dumps({"router": (listen or ["as configured"])[0]}), flush=True)
        stop.wait()
    return None


STATE_EVERY_S = 0.5  # a person reads the state twice a second; --json gets every sample
NO_MACHINE_S = 3.0


def run_monitor(args) -> None:
    endpoints = args.connect or (None if args.zenoh_config else ["tcp/127.0.0.1:7447"])
    cfg = zenoh_config(connect=endpoints, config_file=args.zenoh_config)
    who = "*" if args.machine_id == "*" else machine_key(args.machine_id)
    stop = _stop_on_signals()
    lines = 0
    where = ", ".join(endpoints or ["the configured endpoints"])

    screen = Screen(where) if sys.stdout.isatty() and not (args.json or args.count) else None

    def show(kind, machine, payload):
        nonlocal lines
        if args.json:
            print(json.dumps({"kind": kind, "machine": machine, "data": payload}), flush=True)
        elif screen is not None:
            screen.update(kind, machine, payload, _words(kind, payload))
        else:
            print(f"{time.strftime('%H:%M:%S')} {machine}: {_words(kind, payload)}", flush=True)
        lines += 1
        if args.count and lines >= args.count:
            stop.set()

    if screen is not None:
        with screen:
            _watch(args, cfg, who, where, stop, show, screen)
    else:
        if not args.json:
            print(f"connecting to {where} …", flush=True)
        _watch(args, cfg, who, where, stop, show, None)
    sys.stdout.flush()
    return None


def _watch(args, cfg, who, where, stop, show, screen) -> None:
    """The monitor's loop: liveliness, state, events and points of the machines ``who``."""
    last_point: dict[str, int] = {}  # machine -> id of the last point shown
    last_state: dict[str, float] = {}  # machine -> when its state was last shown
    seen, t0, said_none = set(), time.monotonic(), False
    waiting = None if args.json or screen else (lambda exc: print(f"nothing answers at {where} yet; still trying "
                                                                   f"(Ctrl-C stops)", flush=True))
    with open_session(cfg, None, stop, waiting) as s:
        handlers = [  # a machine appears before anything it says: liveliness is read first
            ("alive", s.liveliness().declare_subscriber(f"microcmm/{who}/alive", history=True,
                                                       handler=zenoh.handlers.RingChannel(64))),
            ("state", s.declare_subscriber(f"microcmm/{who}/telemetry/state", zenoh.handlers.RingChannel(256))),
            ("event", s.declare_subscriber(f"microcmm/{who}/events/*", zenoh.handlers.RingChannel(256))),
            ("point", s.declare_subscriber(f"microcmm/{who}/points", zenoh.handlers.RingChannel(256))),
        ]
        while not stop.is_set():
            idle = True
            for kind, sub in handlers:
                sample = sub.try_recv()
                while sample is not None and not stop.is_set():
                    idle = False
                    machine = str(sample.key_expr).split("/")[1]
                    if kind == "alive":
                        seen.add(machine)
                        show("appeared" if sample.kind == zenoh.SampleKind.PUT else "vanished", machine, {})
                    else:
                        data = json.loads(sample.payload.to_string())
                        if kind == "point":
                            for missed in _missed_points(s, machine, last_point.get(machine), data["id"]):
                                show("point", machine, missed)
                            last_point[machine] = data["id"]
                        now = time.monotonic()
                        if kind == "state" and machine not in seen:
                            pass  # its liveliness is on the way: the machine appears first
                        elif kind != "state" or args.json or now - last_state.get(machine, 0.0) >= STATE_EVERY_S:
                            last_state[machine] = now if kind == "state" else last_state.get(machine, 0.0)
                            show(str(sample.key_expr).split("/")[-1] if kind == "event" else kind, machine, data)
                    sample = sub.try_recv()
            if screen is not None:
                screen.tick()
            elif not seen and not said_none and not args.json and time.monotonic() - t0 > NO_MACHINE_S:
                print(f"no machine seen on {where} (is `microcmm daemon` running, and its link up?)", flush=True)
                said_none = True
            if idle:
                time.sleep(0.01)
        for _, sub in handlers:
            sub.undeclare()


def _words(kind: str, payload: dict) -> str:
    """One monitor line in words: the state, a point with its σ, an event."""
    if kind == "state":
        return state_words(payload)
    if kind == "point":
        sig = np.sqrt(np.diag(np.reshape(payload["cov_mm2"], (3, 3)))) * 1e3
        at = ", ".join(f"{v:.4f}" for v in payload["point_mm"])
        return (f"point {payload['id']} {payload['feature']!r} at ({at}) mm, "
                f"σ ({', '.join(f'{v:.1f}' for v in sig)}) µm")
    if kind in ("appeared", "vanished"):
        return f"machine {kind}"
    if kind == "link":
        extra = payload.get("why") or payload.get("position", "")
        return f"link {payload['link']} ({extra})"
    if kind == "fault":
        return f"FAULT {payload.get('code')} ({payload.get('name', '')}): {payload.get('text', '')}"
    if kind == "action":
        tail = payload.get("error") or ""
        return f"action {payload['action']} {payload['verb']} {payload['state']}{': ' + tail if tail else ''}"
    if kind == "move_done":
        return f"move done (segment {payload['segment_id']}, reason {payload['reason']})"
    if kind == "probe_event":
        return f"probe triggered at tick {payload['trigger_tick']}"
    return f"{kind} {payload}"


def _missed_points(session, machine: str, last: int | None, now: int) -> list[dict]:
    """Points between ``last`` and ``now`` this monitor did not receive live (it was too slow, the
    daemon's DROP left them out): fetched from the daemon's journal through points/history."""
    if last is None or now <= last + 1:
        return []
    replies = list(session.get(f"microcmm/{machine}/points/history", timeout=2))
    if not replies or replies[0].ok is None:
        return []
    return [p for p in json.loads(replies[0].ok.payload.to_string()) if last < p["id"] < now]
